"""A real process group under test, for fault injection: ``lola launch`` in a subprocess, this
process as an extra zenoh peer of the group (it listens on nothing), signals to one child.

``FaultRun`` starts the launcher in ``tmp_path`` (it writes ``runs/current`` there), finds its
children by their module in ``/proc/<pid>/cmdline``, learns group time 0 from the launcher's
``lola/sys/start`` and collects every step plan (raw msgpack maps) and status message, so that a
test can aim a fault at a phase of the walk (e.g. mid-swing of step 2) and read the recording
afterwards. Everything asserted comes from the recording (the simulator's truth, the report)
and from the launcher's exit status and message.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh

from deploy.procfs import cpu_seconds, group_processes, process_module
from rt_core.zenoh_config import one_host_config

ROOT = Path(__file__).resolve().parents[1]
LOLA = [sys.executable, "-m", "deploy.cli"]
MODULES = {
    "recorder": "deploy.record.recorder",
    "simhost": "simhost.main",
    "controller": "rt_core.controller.main",
    "planner": "planner.main",
    "perception": "perception_stub.main",
}

#: for the modules whose tests run a realtime group and judge its walk: a test that fails an
#: assertion runs again, twice at most (pytest-rerunfailures; each rerun is listed in the summary).
#: The 2-core VM's speed varies by a factor of two over minutes (the loop's compute p50 0.5-1.1 ms
#: in the same suite run, no other process busy): on its slow stretches the realistic plant's
#: walk landed a foot early or 20 mm off, or fell after a 100 ms stall: 3 of the 20-odd realtime
#: tests of one fresh-clone suite run (docs/reliability.md, "Fault injection"). Errors that are
#: not assertions are never rerun.
REALTIME_RERUNS = pytest.mark.flaky(reruns=2, only_rerun=["AssertionError"])

#: a short straight walk: 4 steps and the closing step, the flat scenario's step length and time
SHORT_WALK = """
name = "short"
description = "fault-injection walk: 4 steps on flat ground"
[walk]
steps = 4
step_length = 0.30
step_time = 1.0
"""


def deadline_miss(statuses: list[dict], before: float = float("inf")) -> str | None:
    """The first controller status (group time before ``before``) saying that a plan missed its
    deadline and the robot stands; None if there is none."""
    for m in statuses:
        if (
            m.get("process") == "controller"
            and "missed its deadline" in (m.get("detail") or "")
            and m["t"] < before
        ):
            return m["detail"]
    return None


def children_of(pid: int) -> dict[str, int]:
    """role -> pid of the launcher's live children (by module name)."""
    out: dict[str, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) != pid or fields[0] in ("Z", "X"):
                continue
            cmd = (stat.parent / "cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError):
            continue
        if b"--standby" in cmd:  # the launcher's spare recorder: not (yet) a member of the group
            continue
        for role, module in MODULES.items():
            if module.encode() in cmd:
                out[role] = int(stat.parent.name)
    return out


class FaultRun:
    def __init__(
        self, tmp_path: Path, *args: str, scenario: str = SHORT_WALK, duration: float | None = None
    ) -> None:
        self.tmp = tmp_path
        self.record = tmp_path / "run.mcap"
        scen = tmp_path / "short.toml"
        scen.write_text(scenario)
        argv = [*LOLA, "launch", str(scen), "--record", str(self.record), "--json", *args]
        if duration is not None:
            argv += ["--duration", str(duration)]
        self.proc = subprocess.Popen(
            argv,
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        self.session: Any = None
        self.t0_wall: float | None = None
        self.plans: dict[int, dict] = {}
        self.plan_log: list[dict] = []
        self.status: list[dict] = []
        self.plan_stats: list[dict] = []  # the planner's own timing of each plan it sent
        self.stopped: list[int] = []  # pids this run SIGSTOPped (continued on close)
        self.out = self.err = ""
        self.returncode: int | None = None

    # -- joining -----------------------------------------------------------------------------------
    def join(self, timeout: float = 120.0) -> None:
        """Until the group runs: the run directory exists, this peer hears the start message."""
        deadline = time.monotonic() + timeout
        current = self.tmp / "runs" / "current"
        while not current.exists():
            self._alive(deadline)
            time.sleep(0.05)
        run_dir = Path(current.read_text().strip())
        self.run_dir = run_dir
        # this peer listens on nothing: it must connect once every role listens, or it misses the
        # early messages
        roles = ("launcher", "controller", "planner", "simhost", "perception", "recorder")
        while not all((run_dir / f"{r}.zsock").exists() for r in roles):
            self._alive(deadline)
            time.sleep(0.05)
        self.session = zenoh.open(one_host_config(run_dir, "faulttest", listen=False))
        self.session.declare_subscriber("lola/sys/start", self._on_start)
        self.session.declare_subscriber("lola/plan/step", self._on_plan)
        self.session.declare_subscriber("lola/sys/status/*", self._on_status)
        self.session.declare_subscriber("lola/plan/stats", self._on_plan_stats)
        while self.t0_wall is None:
            self._alive(deadline)
            time.sleep(0.02)

    def _alive(self, deadline: float) -> None:
        if self.proc.poll() is not None:
            self.finish()
            raise AssertionError(
                f"the launcher ended while starting ({self.returncode}):\n{self.err}"
            )
        if time.monotonic() > deadline:
            raise AssertionError("the group did not start in time")

    def _on_start(self, sample: Any) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        self.t0_wall = float(m["t0_wall"])

    def _on_plan(self, sample: Any) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        self.plans.setdefault(int(m["index"]), m)
        self.plan_log.append(m)

    def _on_status(self, sample: Any) -> None:
        self.status.append(msgpack.unpackb(sample.payload.to_bytes()))

    def _on_plan_stats(self, sample: Any) -> None:
        self.plan_stats.append(msgpack.unpackb(sample.payload.to_bytes()))

    def deadline_missed(self) -> str | None:
        """The controller's status that a plan missed its deadline (it stands), as this peer
        heard it; None if none did."""
        return deadline_miss(list(self.status))

    def timing(self) -> str:
        """The planner's timing of every plan it sent, as it published it (request -> sent, of
        it computing), for a report of a run the machine was too busy for."""
        return ", ".join(
            f"{int(m['step_index'])}: {1e3 * m['latency']:.0f}/{1e3 * m['plan_time']:.0f} ms"
            for m in list(self.plan_stats)
        )

    # -- time and waiting --------------------------------------------------------------------------
    def now(self) -> float:
        """Group time (s since t0)."""
        assert self.t0_wall is not None
        return time.time() - self.t0_wall

    def until(self, cond: Callable[[], bool], timeout: float = 30.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}")
            if self.proc.poll() is not None and not cond():
                self.finish()
                raise AssertionError(
                    f"the launcher ended ({self.returncode}) while waiting for {what}:\n{self.err}"
                )
            time.sleep(0.002)

    def until_time(self, t: float) -> None:
        self.until(
            lambda: self.now() >= t,
            timeout=max(1.0, t - self.now() + 30.0),
            what=f"group time {t:.2f} s",
        )

    def plan(self, index: int, timeout: float = 30.0) -> dict:
        self.until(lambda: index in self.plans, timeout, f"plan {index}")
        return self.plans[index]

    # -- faults ------------------------------------------------------------------------------------
    def pid(self, role: str) -> int:
        pids = children_of(self.proc.pid)
        assert role in pids, f"no {role} among the launcher's children {pids}"
        return pids[role]

    def kill(self, role: str) -> int:
        pid = self.pid(role)
        os.kill(pid, signal.SIGKILL)
        return pid

    def pause(self, role: str, seconds: float) -> tuple[float, float]:
        """SIGSTOP the role's process for ``seconds``, then SIGCONT; returns both group times."""
        pid = self.pid(role)
        self.stopped.append(pid)
        os.kill(pid, signal.SIGSTOP)
        t_stop = self.now()
        time.sleep(seconds)
        os.kill(pid, signal.SIGCONT)
        self.stopped.remove(pid)
        return t_stop, self.now()

    def pause_group(self, seconds: float) -> int:
        """SIGSTOP every process of the group (the launcher's descendants, the bridge included) for
        ``seconds``, then SIGCONT them all: a stall of the whole machine, as a VM host makes them.
        Returns the number of processes stopped."""
        from deploy.procfs import child_pids

        pids, todo = [], [self.proc.pid]
        while todo:
            kids = child_pids(todo.pop())
            pids += kids
            todo += kids
        self.stopped += pids
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        time.sleep(seconds)
        for pid in pids:
            os.kill(pid, signal.SIGCONT)
            self.stopped.remove(pid)
        return len(pids)

    @contextlib.contextmanager
    def paused(self, role: str):
        """The role's process SIGSTOPped for the duration of the block."""
        pid = self.pid(role)
        self.stopped.append(pid)
        os.kill(pid, signal.SIGSTOP)
        try:
            yield
        finally:
            os.kill(pid, signal.SIGCONT)
            self.stopped.remove(pid)

    def put(self, key: str, msg: dict) -> None:
        self.session.put(key, msgpack.packb(msg, use_bin_type=True))

    # -- the end -----------------------------------------------------------------------------------
    def finish(self, timeout: float = 120.0) -> int:
        if self.returncode is None:
            try:
                self.out, self.err = self.proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.out, self.err = self.proc.communicate()
            self.returncode = self.proc.returncode
        self.close()
        return self.returncode

    def close(self) -> None:
        for pid in self.stopped:
            try:
                os.kill(pid, signal.SIGCONT)
            except OSError:
                pass
        self.stopped.clear()
        if self.proc.poll() is None:  # a test that failed half-way: stop the group as Ctrl-C does
            self.proc.send_signal(signal.SIGINT)
            try:
                self.out, self.err = self.proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.out, self.err = self.proc.communicate()
        if self.session is not None:
            self.session.close()
            self.session = None


# ---- reading a run back (the simulator's truth, the report, the statuses) ------------------------


class Outcome:
    """What a finished run recorded: the report (all segments) and the raw channels of interest."""

    def __init__(self, run: FaultRun) -> None:
        from deploy.record.mcap_read import Recording, recording_segments
        from deploy.report.build import build_report

        self.run = run
        self.returncode = run.returncode
        self.err = run.err
        self.report = build_report(run.record)
        self.truth: list[dict] = []
        self.events: list[dict] = []
        self.status: list[dict] = []
        self.telemetry: list[dict] = []
        for seg in recording_segments(run.record):
            for m in Recording(seg).messages():
                if m.topic == "lola/sim/truth":
                    self.truth.append(m.data)
                elif m.topic == "lola/sim/events":
                    self.events.append(m.data)
                elif m.topic.startswith("lola/sys/status/"):
                    self.status.append(m.data)
                elif m.topic == "lola/ctrl/telemetry":
                    self.telemetry.append(m.data)

    @property
    def walking(self) -> dict:
        return self.report["walking"]

    def details(self, process: str) -> list[str]:
        return [m.get("detail") or "" for m in self.status if m.get("process") == process]

    def final_status(self, process: str) -> dict:
        return [m for m in self.status if m.get("process") == process][-1]

    def touchdowns(self, after: float = -1.0) -> list[float]:
        return [e["t"] for e in self.events if e["kind"] == "touchdown" and e["t"] > after]

    def fell(self) -> bool:
        return any(t["fell"] for t in self.truth) or any(e["kind"] == "fall" for e in self.events)

    def base(self, t0: float, t1: float) -> list[list[float]]:
        """True base positions recorded in [t0, t1]."""
        return [t["base"]["pos"] for t in self.truth if t0 <= t["t"] <= t1]

    def stands_still(self, t0: float, t1: float, tol: float = 0.005) -> bool:
        """The true base moved less than ``tol`` (m) over [t0, t1] and is at walking height."""
        pos = self.base(t0, t1)
        if len(pos) < 3:
            return False
        xs, ys, zs = zip(*pos)
        return max(xs) - min(xs) < tol and max(ys) - min(ys) < tol and min(zs) > 0.9

    def standing_since(self) -> float:
        """When the controller reported standing still
        (its status detail; the truth is checked apart)."""
        for d in self.details("controller"):
            if d.startswith("standing still since t = "):
                return float(d.split("t = ", 1)[1].split(" ", 1)[0])
        raise AssertionError(
            f"the controller never reported standing: {self.details('controller')}"
        )

    def spurious_fallback(self, before: float) -> str | None:
        """A plan-deadline fallback before ``before`` (group time): the machine was too loaded for
        the run to test its fault (the fallback stands the robot; nothing after it is the fault's
        doing)."""
        return deadline_miss(self.status, before)

    def d_obstacle(self, t0: float = -1.0, t1: float = 1e9) -> list[float]:
        """The controller's least robot-obstacle SSV distance per cycle in [t0, t1] (1000: none)."""
        out = []
        for b in self.telemetry:
            out += [d for t, d in zip(b["t_cycle"], b["d_obstacle"]) if t0 <= t <= t1]
        return out


def _cpu_jiffies() -> list[int]:
    """The machine's CPU time so far by kind (/proc/stat's first line: user nice system idle
    iowait irq softirq steal ...), in clock ticks."""
    return [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]


def _cpu_by_process() -> dict[int, tuple[str, float]]:
    """pid -> (module or program, CPU seconds used so far) of every process."""
    out = {}
    for d in Path("/proc").glob("[0-9]*"):
        cpu = cpu_seconds(int(d.name))
        if cpu is not None:
            out[int(d.name)] = (process_module(int(d.name)), cpu)
    return out


def _machine_during(before: tuple, after: tuple, group: set[int]) -> str:
    """How busy the machine was between two ``(_cpu_jiffies(), _cpu_by_process())`` readings, how
    much time its VM host took away (steal), and the busiest processes outside the group (a
    process an earlier test left running would show here)."""
    d = [b - a for a, b in zip(before[0], after[0])]
    total = sum(d[:8]) or 1
    busy = total - d[3] - d[4]
    others = sorted(
        (
            (cpu - before[1].get(pid, ("", 0.0))[1], name)
            for pid, (name, cpu) in after[1].items()
            if pid not in group and pid != os.getpid()
        ),
        reverse=True,
    )[:3]
    return (
        f"machine busy {100 * busy / total:.0f} %, steal {100 * d[7] / total:.0f} %, "
        f"load average {os.getloadavg()[0]:.1f}; busiest outside the group: "
        + ", ".join(f"{Path(name).name} {cpu:.1f} s" for cpu, name in others)
    )


def trial(
    tmp_path: Path, body: Callable[[FaultRun], float], *args: str, attempts: int = 2, **kw
) -> Outcome:
    """Run the group, let ``body`` inject its fault (it returns the group time of the fault), and
    read the run back. A run in which a plan came too late *before* the fault (the shared 2-core
    machine was too busy: the controller stood the robot, and the walk may have ended before the
    fault could be aimed at it) is run again, up to ``attempts`` runs in all: such a run cannot
    tell anything about the fault. The message of the last refusal names each refused run's plan
    timing and how busy the machine was."""
    refused: list[str] = []
    for k in range(attempts):
        d = tmp_path / f"try{k}"
        d.mkdir()
        run = FaultRun(d, *args, **kw)
        cpu = (_cpu_jiffies(), _cpu_by_process())
        group: set[int] = {run.proc.pid}
        try:
            run.join()
            group |= set(group_processes(run.proc.pid))
            aimed = ""
            try:
                t_fault = body(run)
            except AssertionError as exc:
                if run.deadline_missed() is None:
                    raise
                t_fault = float("inf")  # the walk stopped before the fault could be aimed
                aimed = f" (the fault was not injected: {str(exc).splitlines()[0]})"
            run.finish()
        finally:
            run.close()
        out = Outcome(run)
        why = out.spurious_fallback(before=t_fault)
        if why is None:
            return out
        refused.append(
            f"run {k + 1}: {why}{aimed}; plans (request -> sent/computing) {run.timing()}; "
            f"{_machine_during(cpu, (_cpu_jiffies(), _cpu_by_process()), group)}"
        )
    raise AssertionError(
        f"the machine is too loaded: plans came late before the fault in {attempts} runs:\n"
        + "\n".join(refused)
    )
