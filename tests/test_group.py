"""The process group with real processes: a run, Ctrl-C, a killed child; nothing left behind."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from deploy.launch import loop_cpu
from deploy.procfs import child_pids as _group_processes  # live children of a process
from deploy.report.build import build_report

ROOT = Path(__file__).resolve().parents[1]
LOLA = [sys.executable, "-m", "deploy.cli"]


def _cpu_list(text: str) -> set[int]:
    """'0-2,5' -> {0, 1, 2, 5} (the kernel's Cpus_allowed_list)."""
    out: set[int] = set()
    for part in text.strip().split(","):
        lo, _, hi = part.partition("-")
        out |= set(range(int(lo), int(hi or lo) + 1))
    return out


def _thread_cpus(pid: int) -> list[set[int]]:
    """The CPUs each thread of a process may run on."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            for line in (task / "status").read_text().splitlines():
                if line.startswith("Cpus_allowed_list:"):
                    out.append(_cpu_list(line.split(":", 1)[1]))
        except OSError:  # the thread ended
            pass
    return out


def _leftovers(launcher_pid: int) -> set[str]:
    """Actuator-bus files of this launcher's run (run ids start with the launcher's pid)."""
    return {p.name for p in Path("/dev/shm").glob(f"lola-bus-{launcher_pid}-*")}


def _topics(path: Path, topics: tuple[str, ...]) -> dict[str, list[dict]]:
    """The recorded messages of ``topics``, decoded (MCAP's reader and json, not the project's)."""
    import json

    from mcap.reader import make_reader

    out: dict[str, list[dict]] = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(topics)):
            out[channel.topic].append(json.loads(message.data))
    return out


def _start(tmp_path: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*LOLA, "launch", *args],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def _wait_running(tmp_path: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    """Until the launcher wrote runs/current and started its children, plus time to get going."""
    deadline = time.monotonic() + timeout
    while not (tmp_path / "runs" / "current").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.1)
    while len(_group_processes(proc.pid)) < 5:
        assert time.monotonic() < deadline
        time.sleep(0.1)
    # the children import for seconds on a loaded machine: wait for the loop itself, whose log
    # says what it applied just before its first cycle (rt_core/controller/main.py)
    current = (tmp_path / "runs" / "current").read_text().strip()
    ctrl_log = (
        Path(current if Path(current).is_absolute() else tmp_path / current) / "controller.log"
    )
    while not (ctrl_log.exists() and "before the first cycle" in ctrl_log.read_text()):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the controller loop did not start"
        time.sleep(0.1)


def test_a_realtime_run_records_and_leaves_nothing_behind(tmp_path):
    rec = tmp_path / "run.mcap"
    proc = _start(tmp_path, "flat", "--duration", "3", "--record", str(rec), "--json")
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    report = build_report(rec)
    assert report["mode"] == "realtime" and report["recording"]["complete"]
    # 3 s at 2 ms: every period run or counted as missed (a skipped cycle is a miss), a few lost
    # at start and stop allowed
    k = report["controller"]
    assert k["cycles"] + k["deadline_misses"] >= 1400, k
    assert not report["walking"]["fell"]
    assert report["planner"]["plans"] >= 2
    assert report["inputs"]["obstacle_messages"] > 0  # perception published while the group ran
    # the bridge publishes each telemetry batch's pose estimates beside it (lola/ctrl/pose)
    topics = _topics(rec, ("lola/ctrl/telemetry", "lola/ctrl/pose"))
    tel, pose = topics["lola/ctrl/telemetry"], topics["lola/ctrl/pose"]
    assert len(pose) == len(tel) >= 10
    for a, b in zip(tel, pose):
        assert a["t_cycle"] == b["t_cycle"]
        assert len(b["base_pos_est"]) == len(b["base_quat_est"]) == len(b["t_cycle"])
    for q in (q for b in pose for q in b["base_quat_est"]):
        assert abs(sum(x * x for x in q) - 1.0) < 1e-6
    assert _leftovers(proc.pid) == set()
    assert not (tmp_path / "runs" / "current").exists()


def test_ctrl_c_stops_cleanly_with_a_readable_recording(tmp_path):
    rec = tmp_path / "run.mcap"
    proc = _start(tmp_path, "flat", "--duration", "60", "--record", str(rec))
    _wait_running(tmp_path, proc)
    time.sleep(3.0)
    children = _group_processes(proc.pid)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert all(
        not Path(f"/proc/{pid}").exists()
        or Path(f"/proc/{pid}/stat").read_text().split()[2] in "ZX"
        for pid in children
    )
    assert _leftovers(proc.pid) == set()
    report = build_report(rec)
    assert report["controller"]["cycles"] > 0


def test_a_killed_child_ends_the_group_with_its_name(tmp_path):
    proc = _start(tmp_path, "flat", "--duration", "60", "--record", str(tmp_path / "run.mcap"))
    _wait_running(tmp_path, proc)
    time.sleep(2.0)
    planner = [
        pid
        for pid in _group_processes(proc.pid)
        if "planner.main" in Path(f"/proc/{pid}/cmdline").read_text()
    ]
    assert planner
    os.kill(planner[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "planner" in err
    assert _leftovers(proc.pid) == set()


def test_the_controller_loop_is_alone_in_its_process_and_its_bridge_dies_with_it(tmp_path):
    """The hard loop's process runs one thread (no zenoh, no decoder thread: nothing can hold its
    interpreter lock); zenoh lives in its bridge child, which ends when the loop is killed."""
    proc = _start(tmp_path, "flat", "--duration", "60", "--record", str(tmp_path / "run.mcap"))
    _wait_running(tmp_path, proc)
    time.sleep(2.0)
    ctrl = [
        pid
        for pid in _group_processes(proc.pid)
        if "rt_core.controller.main" in Path(f"/proc/{pid}/cmdline").read_text()
    ]
    assert ctrl
    threads = len(list(Path(f"/proc/{ctrl[0]}/task").iterdir()))
    bridge = [
        pid
        for pid in _group_processes(ctrl[0])
        if "rt_core.controller.bridge" in Path(f"/proc/{pid}/cmdline").read_text()
    ]
    assert bridge, "the controller has no bridge process"
    bridge_threads = len(list(Path(f"/proc/{bridge[0]}/task").iterdir()))
    cpu = loop_cpu()
    deadline = time.monotonic() + 60.0
    while cpu is not None and _thread_cpus(ctrl[0]) != [{cpu}] and time.monotonic() < deadline:
        time.sleep(0.2)  # the controller pins itself when the run starts
    time.sleep(0.5)
    placement = {
        pid: _thread_cpus(pid) for pid in [proc.pid, *_group_processes(proc.pid), bridge[0]]
    }
    names = {
        pid: Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")[:120] for pid in placement
    }
    os.kill(ctrl[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=60)
    assert threads == 1, f"the controller loop's process runs {threads} threads"
    assert bridge_threads > 1  # zenoh's runtime threads are there, in the bridge
    # the loop's CPU is the loop's alone: every other thread of the group is kept off it
    if cpu is not None:
        assert placement[ctrl[0]] == [{cpu}]
        others = {pid: cpus for pid, cpus in placement.items() if pid != ctrl[0]}
        # launcher, bridge, simhost, planner, perception, recorder (and its spare)
        assert len(others) >= 6
        for pid, cpus in others.items():
            assert cpus and all(cpu not in c for c in cpus), (names[pid], cpus)
    assert proc.returncode != 0 and "controller" in err
    deadline = time.monotonic() + 10.0
    while (
        Path(f"/proc/{bridge[0]}").exists()
        and Path(f"/proc/{bridge[0]}/stat").read_text().split()[2] not in "ZX"
    ):
        assert time.monotonic() < deadline, "the bridge outlived its controller"
        time.sleep(0.1)
    assert _leftovers(proc.pid) == set()
