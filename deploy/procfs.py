"""The group's processes as /proc shows them: children, the module each runs, resident memory,
CPU time."""

from __future__ import annotations

import os
from pathlib import Path


def child_pids(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is ``pid``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] not in ("Z", "X"):
            out.append(int(stat.parent.name))
    return out


def process_module(pid: int) -> str:
    """The module a group process runs (``python -m MODULE``), else its program."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "?"
    if b"-m" in argv[:-1]:
        return argv[argv.index(b"-m") + 1].decode()
    return argv[0].decode()


def rss_mb(pid: int) -> float | None:
    """The process's resident memory (VmRSS, MB); None when it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def sample_group(launcher_pid: int) -> dict[str, float]:
    """RSS (MB) of every descendant of the launcher, by module name."""
    out: dict[str, float] = {}
    todo = child_pids(launcher_pid)
    while todo:
        pid = todo.pop()
        rss = rss_mb(pid)
        if rss is not None:
            out[process_module(pid)] = rss
        todo += child_pids(pid)
    return out


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time (s) the process has used; None when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def group_processes(launcher_pid: int) -> dict[int, str]:
    """Every live descendant of the launcher: pid -> module name."""
    out: dict[int, str] = {}
    todo = child_pids(launcher_pid)
    while todo:
        pid = todo.pop()
        out[pid] = process_module(pid)
        todo += child_pids(pid)
    return out
