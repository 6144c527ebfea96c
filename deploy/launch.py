"""The launcher: starts the process group, runs a scenario, stops everything cleanly, reports.

Order: recorder, simulator host, controller, planner, perception (each a child process with its
log in the run directory). The launcher waits until every child reports ``ready`` on
``lola/sys/status/<role>``, publishes the run's ``lola/run/info`` and then ``lola/sys/start`` with
``t0_wall`` a little in the future (repeated until all report ``running``), and supervises:

- the run ends after its duration: ``lola/sys/stop`` to everyone, then wait for their exit;
- Ctrl-C (SIGINT) or SIGTERM: the same clean stop; exit status 0 (a clean shutdown);
- a child exits before the end, or stops sending heartbeats: the group is stopped and the
  launcher exits non-zero, naming the process and showing the end of its log.

Children that do not exit within ``STOP_GRACE`` s get SIGTERM, then SIGKILL. Afterwards the run
directory's sockets and any actuator-bus files of this run are removed, so nothing is left
behind. The recorder is stopped last, so it records everybody's final status.

The run directory (zenoh unix sockets, logs) lives under /tmp because a unix socket path is
limited to 107 bytes; ``runs/current`` (in the working directory) holds its path while the group
runs, for ``lola obstacle``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from deploy.group import GroupNode
from rt_core import messages as msgs
from rt_core.shm_bus import new_run_id, segment_path

STARTUP_TIMEOUT = 90.0  # s: importing MuJoCo and pinocchio on a loaded 2-core machine takes a while
START_DELAY = 0.5  # s between the start message and group time 0
STOP_GRACE = 5.0  # s
HEARTBEAT_TIMEOUT = 5.0  # s
CURRENT_FILE = Path("runs") / "current"


class LaunchError(RuntimeError):
    """The group could not run; the message names the process."""


@dataclass
class Child:
    role: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    state: str = "starting"
    detail: str = ""
    last_heartbeat: float = field(default_factory=time.monotonic)

    def log_tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + line for line in lines[-n:])


@dataclass
class LaunchOptions:
    scenario: str
    scenario_name: str
    mode: str
    duration: float
    record: Path
    rca: bool = True
    ssta: bool = True
    steps_planned: int = 0
    machine: str = ""


#: BLAS thread pools off in every child: on two cores a pool thread only competes with the hard
#: loop, and a BLAS call split across threads makes the caller wait for the slowest of them
SINGLE_THREAD_BLAS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def child_env() -> dict[str, str]:
    return {**os.environ, **SINGLE_THREAD_BLAS}


class Launcher:
    def __init__(self, opts: LaunchOptions) -> None:
        self.opts = opts
        self.run_id = new_run_id()
        self.run_dir = Path(tempfile.mkdtemp(prefix=f"lola-{self.run_id}-"))
        self.children: list[Child] = []
        self.node: GroupNode | None = None
        self.interrupted = False
        self.failure: str | None = None

    # -- children ---------------------------------------------------------------------------------
    def _spawn(self, role: str, module: str, *args: str) -> None:
        log_path = self.run_dir / f"{role}.log"
        argv = [sys.executable, "-m", module, *args]
        child = Child(role, argv, log_path)
        with open(log_path, "wb") as log:
            child.proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                          start_new_session=True, env=child_env())
        self.children.append(child)

    def _start_children(self) -> None:
        o, d = self.opts, str(self.run_dir)
        self._spawn("recorder", "deploy.recorder", str(o.record), "--run-dir", d,
                    "--meta", f"scenario={o.scenario_name}", "--meta", f"mode={o.mode}")
        self._spawn("simhost", "simhost.main", "--run-dir", d, "--run-id", self.run_id, "--scenario", o.scenario,
                    "--mode", o.mode)
        ctrl = ["--run-dir", d, "--run-id", self.run_id, "--scenario", o.scenario, "--mode", o.mode]
        if o.mode == "realtime" and (os.cpu_count() or 1) > 1:
            ctrl += ["--cpu", str((os.cpu_count() or 2) - 1)]
        if not o.rca:
            ctrl.append("--no-rca")
        self._spawn("controller", "rt_core.main", *ctrl)
        planner = ["--run-dir", d, "--scenario", o.scenario] + ([] if o.ssta else ["--no-ssta"])
        if o.mode == "realtime" and (os.cpu_count() or 1) > 1:
            # the planner shares the controller's CPU: the SCHED_FIFO loop preempts it at once and
            # leaves most of that CPU idle, while the other CPU carries simhost, perception, recorder
            planner += ["--cpu", str((os.cpu_count() or 2) - 1)]
        self._spawn("planner", "planner.main", *planner)
        self._spawn("perception", "perception_stub.main", "--run-dir", d, "--scenario", o.scenario)

    def _poll_status(self, sub) -> None:
        for m in self.node.receive(sub, "lola/sys/**"):
            role = m.get("process")
            child = next((c for c in self.children if c.role == role), None)
            if child is None:
                continue
            if m["schema"].startswith("lola.status/"):
                child.state, child.detail = m["state"], m.get("detail") or ""
            elif child.role == "recorder" and child.state == "starting":
                child.state = "running"  # the recorder runs from its start; its heartbeat says so
            child.last_heartbeat = time.monotonic()

    def _check_children(self) -> None:
        for c in self.children:
            code = c.proc.poll()
            if code is not None and c.state not in ("stopped",):
                raise LaunchError(f"process {c.role} exited with status {code} "
                                  f"({c.detail or 'no detail'}); the end of its log {c.log_path}:\n{c.log_tail()}")
            if c.state == "failed":
                raise LaunchError(f"process {c.role} failed: {c.detail}; the end of its log {c.log_path}:\n{c.log_tail()}")
            if self._running and time.monotonic() - c.last_heartbeat > HEARTBEAT_TIMEOUT:
                raise LaunchError(f"process {c.role} sent no heartbeat for {HEARTBEAT_TIMEOUT:.0f} s (stalled)")

    # -- the run ----------------------------------------------------------------------------------
    def run(self) -> int:
        """Run the group; returns the exit status (0: ran and stopped cleanly)."""
        o = self.opts
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        self._running = False
        CURRENT_FILE.parent.mkdir(parents=True, exist_ok=True)
        tmp = CURRENT_FILE.with_name(f".current.{os.getpid()}")
        tmp.write_text(str(self.run_dir) + "\n")
        os.replace(tmp, CURRENT_FILE)  # atomic: a reader sees the old path or the new one, never half
        try:
            self.node = GroupNode("launcher", self.run_dir)
            for s in (signal.SIGINT, signal.SIGTERM):  # GroupNode installed its own handlers
                signal.signal(s, self._on_signal)
            sub = self.node.subscribe("lola/sys/**", 256)
            self._start_children()
            deadline = time.monotonic() + STARTUP_TIMEOUT
            while not all(c.state == "ready" or (c.role == "recorder" and c.state == "running") for c in self.children):
                self._poll_status(sub)
                self._check_children()
                if self.interrupted:
                    return self._stop("interrupted while starting")
                if time.monotonic() > deadline:
                    waiting = [c.role for c in self.children if c.state != "ready"]
                    raise LaunchError(f"processes not ready after {STARTUP_TIMEOUT:.0f} s: {', '.join(waiting)}")
                time.sleep(0.02)
            self.node.publish(msgs.KEY_RUN_INFO, msgs.message(
                "run_info", 0.0, scenario=o.scenario_name, mode=o.mode, rca=o.rca, ssta=o.ssta,
                steps_planned=o.steps_planned, duration=o.duration, machine=o.machine))
            t0 = time.time() + START_DELAY
            start = msgs.message("start", 0.0, t0_wall=t0, mode=o.mode, duration=o.duration)
            self.node.t0_wall = t0
            while not all(c.state == "running" for c in self.children):
                self.node.publish(msgs.KEY_START, start)
                time.sleep(0.05)
                self._poll_status(sub)
                self._check_children()
                if self.interrupted:
                    return self._stop("interrupted while starting")
            self._running = True
            for c in self.children:
                c.last_heartbeat = time.monotonic()
            end_wall = t0 + o.duration
            while time.time() < end_wall and not self.interrupted:
                self._poll_status(sub)
                self._check_children()
                self.node.tick()
                time.sleep(0.05)
            return self._stop("interrupted" if self.interrupted else "end of the run")
        except LaunchError as exc:
            self.failure = str(exc)
            self._stop(f"failure: {exc}".splitlines()[0])
            return 1
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            self._cleanup()

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.interrupted = True

    def _stop(self, reason: str) -> int:
        """Stop every child (the recorder last), escalating to SIGTERM and SIGKILL."""
        node = self.node
        others = [c for c in self.children if c.role != "recorder"]
        recorder = [c for c in self.children if c.role == "recorder"]
        for group in (others, recorder):
            if node is not None:
                try:
                    node.publish(msgs.KEY_STOP, msgs.message("stop", node.now(), reason=reason[:1000]))
                except Exception:
                    pass
            if group is recorder:
                for c in group:
                    if c.proc and c.proc.poll() is None:
                        c.proc.send_signal(signal.SIGINT)
            _wait_all(group, STOP_GRACE)
        return 0

    def _cleanup(self) -> None:
        for c in self.children:
            if c.proc and c.proc.poll() is None:
                c.proc.kill()
                c.proc.wait()
        if self.node is not None:
            try:
                self.node.session.close()
            except Exception:
                pass
        bus = segment_path(self.run_id)
        for p in (bus, bus.with_name(bus.name + ".to-ctrl"), bus.with_name(bus.name + ".to-sim")):
            p.unlink(missing_ok=True)
        for sock in self.run_dir.glob("*.zsock"):
            sock.unlink(missing_ok=True)
        if self.failure is None:  # on a failure the logs stay for the reader of the message
            shutil.rmtree(self.run_dir, ignore_errors=True)
        try:
            if CURRENT_FILE.read_text().strip() == str(self.run_dir):
                CURRENT_FILE.unlink()
        except OSError:
            pass


def _wait_all(children: list[Child], grace: float) -> None:
    deadline = time.monotonic() + grace
    for c in children:
        if c.proc is None:
            continue
        try:
            c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.terminate()
            try:
                c.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait()
