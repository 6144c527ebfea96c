"""The launcher: starts the process group, runs a scenario, stops everything cleanly, reports.

Order: recorder, simulator host, controller, planner, perception (each a child with its log in the
run directory). Once every child reports ``ready`` it publishes ``lola/run/info`` and
``lola/sys/start`` (``t0_wall`` ``START_DELAY`` ahead, repeated until all run, then every
``START_REPEAT`` for clients that join late), then supervises: the end of the duration, Ctrl-C
or SIGTERM stop the group cleanly (exit 0); a child that exits, fails or stops its heartbeat
stops it with a non-zero exit naming the child, after bringing the robot to rest where it can
(``_settle``); a dead or stalled recorder is replaced by its spare writing the next segment (at
most ``MAX_RECORDER_RESTARTS``). The stop goes to the controller first and to the recorder last;
the run directory (under /tmp: socket paths are limited to 107 bytes) is cleaned up, and
``runs/current`` names it while the group runs. Why this order and what the robot does in each
failure: docs/architecture.md, "Life cycle and clock", and docs/reliability.md."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deploy.record.mcap_read import segment_path as recording_segment
from deploy.record.recorder import RECORDER_NICE
from deploy.report.build import MISS_LATENCY
from rt_core import messages as msgs
from rt_core.bus.segment import new_run_id, segment_path
from rt_core.config import Config, save_config
from rt_core.controller.watchdog import STANDING_DETAIL
from rt_core.group import ENV_CERTS, ENV_ROUTER, GroupNode
from rt_core.process_startup import SINGLE_THREAD_BLAS
from rt_core.rt_loop import cpu_resume_latency, set_cpu_resume_latency

STARTUP_TIMEOUT = 90.0  # s: importing MuJoCo and pinocchio on a loaded 2-core machine takes a while
START_DELAY = 0.5  # s between the start message and group time 0
#: s per scenario object the start message comes earlier than that: perception publishes from it
#: on, and the controller applies the first snapshot's obstacles before its first cycle (about
#: 0.2 ms each, after the bridge has decoded the snapshot and piped them over; 1,000 objects:
#: 1 s; docs/world.md), at most START_DELAY_MAX: a process waiting for group time 0 sends no
#: heartbeat (HEARTBEAT_TIMEOUT)
START_DELAY_PER_OBJECT = 1.0e-3
START_DELAY_MAX = 3.0
#: s between repeats of the start message while the group runs: a client that joins late learns
#: t0 from it (docs/channels.md, "Clients from outside the group")
START_REPEAT = 1.0
STOP_GRACE = 5.0  # s
HEARTBEAT_TIMEOUT = 5.0  # s
# s: longest wait for the controller to stand after a planner or perception failure
SETTLE_TIMEOUT = 10.0
HOLD_OBSERVE = 1.5  # s the world runs on, servos holding, after the controller failed
# s the group runs on once the robot stands, so that the recording shows it at rest
SETTLE_LINGER = 0.4
MAX_RECORDER_RESTARTS = 3
CURRENT_FILE = Path("runs") / "current"
#: what the controller does without each process; the failure message says it
_SETTLE = {
    "planner": "the controller finishes its step and stands (no more plans)",
    "perception": "the controller finishes its step and stands once its obstacles are too old",
}


class LaunchError(RuntimeError):
    """The group could not run; the message names the process (``role``)."""

    def __init__(self, message: str, role: str | None = None) -> None:
        super().__init__(message)
        self.role = role


def exit_text(code: int) -> str:
    """'status 1' or 'signal SIGKILL' for a child's return code."""
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"status {code}"


@dataclass
class Child:
    role: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    state: str = "starting"
    detail: str = ""
    last_heartbeat: float = field(default_factory=time.monotonic)
    standing: bool = False  # the controller reported STANDING_DETAIL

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
    # a router's endpoints instead of the run directory
    router: list[str] = field(default_factory=list)
    certs: Path | None = None  # certificate directory for mutual TLS with the router
    #: the run's configuration, handed to every process (None: the scenario's defaults)
    config: Config | None = None
    plant: str = "realistic"  # the simulated plant's profile and seed (simhost.plant)
    plant_seed: int = 0
    objects: int = 0  # the scenario's real objects (the start's delay grows with them)
    viewer: float | None = None  # the simhost opens MuJoCo's viewer, synced at this rate (Hz)
    #: serve the Foxglove scene live from the recorder on this port (deploy.foxglove.live)
    foxglove: int | None = None
    #: called every supervision pass (50 ms) while the group runs, with its progress
    on_progress: Callable[[GroupProgress], None] | None = None

    @property
    def start_delay(self) -> float:
        """s between the start message and group time 0."""
        return min(START_DELAY_MAX, max(START_DELAY, START_DELAY_PER_OBJECT * self.objects))


@dataclass
class GroupProgress:
    """A running group as its telemetry and events show it: the controller's last cycle time (s),
    touchdowns, deadline misses so far (late or skipped cycles, as the report counts them), wall
    time since the start (s)."""

    t: float = 0.0
    steps_walked: int = 0
    misses: int = 0
    wall: float = 0.0
    _last_cycle: int | None = None

    def add_telemetry(self, tel: dict) -> None:
        cycles = np.asarray(tel["cycle"])
        if not cycles.size:
            return
        prev = self._last_cycle
        joined = cycles if prev is None else np.concatenate([[prev], cycles])
        self.misses += int(np.sum(np.maximum(np.diff(joined) - 1, 0)))
        self.misses += int(np.sum(np.asarray(tel["wake_latency"]) > MISS_LATENCY))
        self._last_cycle = int(cycles[-1])
        self.t = float(tel["t_cycle"][-1])


def child_env() -> dict[str, str]:
    return {**os.environ, **SINGLE_THREAD_BLAS}


def loop_cpu() -> int | None:
    """The CPU the controller's loop gets in realtime mode (the last one), None on one CPU."""
    n = os.cpu_count() or 1
    return n - 1 if n > 1 else None


def _keep_off_loop_cpu(pid: int) -> None:
    """Pin a group process (not the controller) to the CPUs other than the loop's.

    Unpinned, the simulator host ran on the loop's CPU while the loop slept, and every 0.1 s (its
    ground-truth pass) the loop lost 2.3-2.6 ms in whatever stage it was in: 17 of the 75 skipped
    cycles of a 20 s flat walk; with the truth pass every 0.5 s those stalls were gone. Children
    inherit the affinity (the controller's bridge is placed by the controller itself)."""
    cpu = loop_cpu()
    if cpu is None:
        return
    others = set(range(os.cpu_count() or 1)) - {cpu}
    try:  # every thread: Linux pins one task per call (threads started later inherit)
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        tids = [pid]
    try:
        for tid in tids:
            os.sched_setaffinity(tid, others)
    except OSError as exc:
        print(
            f"lola launch: cannot keep process {pid} off the loop's CPU {cpu}: {exc}",
            file=sys.stderr,
        )


class Launcher:
    def __init__(self, opts: LaunchOptions) -> None:
        self.opts = opts
        self.run_id = new_run_id()
        self.run_dir = Path(tempfile.mkdtemp(prefix=f"lola-{self.run_id}-"))
        self.children: list[Child] = []
        self.node: GroupNode | None = None
        self.interrupted = False
        self.failure: str | None = None
        self.completed = False  # the run went on to its end (possibly with a restarted recorder)
        self.segments: list[Path] = [opts.record]  # the recording's files, in order
        self.recorder_restarts: list[str] = []  # what happened to each recorder that was replaced
        self._sub = None
        self._new_recorder: Child | None = None
        self._standby: Child | None = None  # the spare recorder of the next segment
        self._run_info: dict | None = None
        self._env = child_env()
        # the loop's CPU idle setting before the run: the controller turns its idle states off and
        # back on, but a controller killed with -9 cannot, so the cleanup puts it back
        lc = loop_cpu() if opts.mode == "realtime" else None
        self._loop_cpu_idle = (lc, cpu_resume_latency(lc)) if lc is not None else None
        if opts.router:  # every child's GroupNode opens its session as a client of this router
            self._env[ENV_ROUTER] = ",".join(opts.router)
            if opts.certs is not None:
                self._env[ENV_CERTS] = str(Path(opts.certs).resolve())

    # -- children ---------------------------------------------------------------------------------
    def _spawn(
        self, role: str, module: str, *args: str, log_name: str | None = None, member: bool = True
    ) -> Child:
        log_path = self.run_dir / (log_name or f"{role}.log")
        argv = [sys.executable, "-m", module, *args]
        child = Child(role, argv, log_path)
        with open(log_path, "wb") as log:
            child.proc = subprocess.Popen(
                argv,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL if member else subprocess.PIPE,
                start_new_session=True,
                env=self._env,
            )
        if self.opts.mode == "realtime":
            if role != "controller":
                _keep_off_loop_cpu(child.proc.pid)
            else:  # it inherited the launcher's affinity (off the loop's CPU): it pins itself
                try:
                    os.sched_setaffinity(child.proc.pid, range(os.cpu_count() or 1))
                except OSError as exc:
                    print(
                        f"lola launch: cannot give the controller every CPU: {exc}", file=sys.stderr
                    )
        if member:
            self.children.append(child)
        else:  # a spare: its imports (a second of CPU) must take nothing from the walking group
            try:  # (set from here: a preexec_fn is unsafe with the launcher's zenoh threads)
                os.setpriority(os.PRIO_PROCESS, child.proc.pid, 19)
            except OSError:
                pass
        return child

    def _spawn_recorder(self, n: int, standby: bool = False) -> Child:
        """The recorder of segment ``n``; a standby waits (imported, connected) until needed."""
        o = self.opts
        return self._spawn(
            "recorder",
            "deploy.record.recorder",
            str(o.record),
            "--segment",
            str(n),
            "--run-dir",
            str(self.run_dir),
            "--meta",
            f"scenario={o.scenario_name}",
            "--meta",
            f"mode={o.mode}",
            "--meta",
            f"run_id={self.run_id}",
            "--meta",
            f"plant={o.plant}",
            "--meta",
            f"plant_seed={o.plant_seed}",
            *self._config_args(),
            *(["--standby"] if standby else []),
            *(["--foxglove", str(o.foxglove)] if o.foxglove is not None else []),
            log_name="recorder.log" if n == 0 else f"recorder.{n}.log",
            member=not standby,
        )

    def _config_args(self) -> list[str]:
        """``--config FILE`` of the run's configuration, written once into the run directory."""
        if self.opts.config is None:
            return []
        path = self.run_dir / "config.json"
        if not path.exists():
            save_config(self.opts.config, path)
        return ["--config", str(path)]

    def _start_children(self) -> None:
        o, d = self.opts, str(self.run_dir)
        self._spawn_recorder(0)
        self._standby = self._spawn_recorder(1, standby=True)
        self._spawn(
            "simhost",
            "simhost.main",
            "--run-dir",
            d,
            "--run-id",
            self.run_id,
            "--scenario",
            o.scenario,
            "--mode",
            o.mode,
            *self._config_args(),
            "--plant",
            o.plant,
            "--plant-seed",
            str(o.plant_seed),
            *(["--viewer", str(o.viewer)] if o.viewer is not None else []),
        )
        ctrl = ["--run-dir", d, "--run-id", self.run_id, "--scenario", o.scenario, "--mode", o.mode]
        ctrl += self._config_args()
        if o.mode == "realtime" and loop_cpu() is not None:
            ctrl += ["--cpu", str(loop_cpu())]
        if not o.rca:
            ctrl.append("--no-rca")
        self._spawn("controller", "rt_core.controller.main", *ctrl)
        # the planner, like every process but the controller, stays off the loop's CPU (_spawn):
        # the loop spins before each deadline and evicts its caches every 2 ms, and a plan took
        # three times as long beside it (docs/architecture.md, "The hard loop")
        planner = ["--run-dir", d, "--scenario", o.scenario] + ([] if o.ssta else ["--no-ssta"])
        planner += self._config_args()
        self._spawn("planner", "planner.main", *planner)
        self._spawn(
            "perception",
            "perception_stub.main",
            "--run-dir",
            d,
            "--scenario",
            o.scenario,
            *self._config_args(),
        )

    def _poll_status(self, sub) -> None:
        for m in self.node.receive(sub, "lola/sys/**"):
            role = m.get("process")
            child = next((c for c in self.children if c.role == role), None)
            if child is None:
                continue
            if m["schema"].startswith("lola.status/"):
                child.state, child.detail = m["state"], m.get("detail") or ""
                if child.detail.startswith(STANDING_DETAIL):
                    child.standing = True
            elif child.role == "recorder" and child.state == "starting":
                child.state = "running"  # the recorder runs from its start; its heartbeat says so
            child.last_heartbeat = time.monotonic()

    def _check_children(self) -> None:
        for c in list(self.children):
            code = c.proc.poll()
            why = None
            if code is not None and c.state not in ("stopped",):
                why = (
                    f"process {c.role} exited with {exit_text(code)} "
                    f"({c.detail or 'no detail'}); the end of its log {c.log_path}:\n{c.log_tail()}"
                )
            elif c.state == "failed":
                why = (
                    f"process {c.role} failed: {c.detail}; the "
                    f"end of its log {c.log_path}:\n{c.log_tail()}"
                )
            elif self._running and time.monotonic() - c.last_heartbeat > HEARTBEAT_TIMEOUT:
                why = f"process {c.role} sent no heartbeat for {HEARTBEAT_TIMEOUT:.0f} s (stalled)"
            if why is None:
                continue
            if (
                c.role == "recorder"
                and self._running
                and len(self.recorder_restarts) < MAX_RECORDER_RESTARTS
            ):
                self._restart_recorder(c, why.split(";")[0])
                continue
            raise LaunchError(why, c.role)

    def _child(self, role: str) -> Child | None:
        return next((c for c in self.children if c.role == role), None)

    # -- the recorder -----------------------------------------------------------------------------
    def _restart_recorder(self, old: Child, why: str) -> None:
        """Replace a dead or stalled recorder by a new one writing the next segment file."""
        if old.proc.poll() is None:  # stalled: it must not write again (and its socket must go)
            old.proc.kill()
            old.proc.wait()
        self.children.remove(old)
        t = self.node.now() if self.node is not None else 0.0
        (self.run_dir / "recorder.zsock").unlink(missing_ok=True)  # the dead peer's socket file
        self.segments = self._recorded_segments()  # the dead one may have started new segments
        n = len(self.segments)
        while recording_segment(self.opts.record, n).exists():
            n += 1
        self.segments.append(recording_segment(self.opts.record, n))
        new, self._standby = self._standby, None
        if new is not None and new.proc.poll() is None:  # the spare, imported and connected: go
            try:
                new.proc.stdin.write(f"{n}\n".encode())
                new.proc.stdin.flush()
                self.children.append(new)
            except OSError:
                new = None
            else:
                try:  # it imported at the lowest priority; it records at the recorder's
                    os.setpriority(os.PRIO_PROCESS, new.proc.pid, RECORDER_NICE)
                except OSError as exc:
                    print(
                        f"lola launch: the new recorder keeps the lowest CPU priority: {exc}",
                        file=sys.stderr,
                    )
        else:
            new = None
        if new is None:  # no spare (or it died): a new recorder from scratch
            new = self._spawn_recorder(n)
        note = f"{why} at t = {t:.2f} s; a new recorder records into {self.segments[-1]}"
        self.recorder_restarts.append(note)
        print(f"lola launch: {note}", file=sys.stderr, flush=True)
        new.state = "starting"
        # time to import and join
        new.last_heartbeat = time.monotonic() + STARTUP_TIMEOUT - HEARTBEAT_TIMEOUT
        self._new_recorder = new
        if len(self.recorder_restarts) < MAX_RECORDER_RESTARTS:
            self._standby = self._spawn_recorder(n + 1, standby=True)

    def _recorded_segments(self) -> list[Path]:
        """The recording's files so far: those named as segments that carry this run's id (a
        recorder starts a new segment itself when its index budget is reached)."""
        from deploy.record.mcap_read import recording_segments

        found = recording_segments(self.opts.record) if self.opts.record.exists() else []
        return found if len(found) >= len(self.segments) else list(self.segments)

    def _repair_cut_segments(self) -> None:
        """Rewrite every segment cut short (its recorder was killed) with a summary, so that
        indexed readers (Foxglove's) open it too (deploy.record.repair)."""
        from deploy.record.repair import repair

        for path in self.segments:
            try:
                if path.exists() and repair(path) is not None:
                    print(
                        f"lola launch: {path} was cut short: rewritten with its index",
                        file=sys.stderr,
                    )
            except Exception as exc:  # noqa: BLE001 - the cut file still reads as it is
                print(f"lola launch: {path}: cannot repair it: {exc}", file=sys.stderr)

    def _recorder_joined(self) -> None:
        """Once a restarted recorder runs: the run's info again and a launcher status for it."""
        new = self._new_recorder
        if new is None or new.state != "running" or self.node is None:
            return
        self._new_recorder = None
        new.last_heartbeat = time.monotonic()
        if self._run_info is not None:
            self.node.publish(msgs.KEY_RUN_INFO, self._run_info)
        self.node.status("running", f"recorder restarted: {self.recorder_restarts[-1]}")

    # -- bringing the robot to rest before a failure stop -----------------------------------------
    def _settle(self, role: str | None) -> str:
        """Before stopping a failed group: let the robot come to rest where that is possible.
        Returns a note for the failure message ('' when there was nothing to wait for)."""
        if not self._running or self.interrupted or self.node is None:
            return ""
        ctrl, sim = self._child("controller"), self._child("simhost")
        if ctrl is None or sim is None:
            return ""

        def alive(c: Child) -> bool:
            return c.proc.poll() is None and c.state != "failed"

        if role in _SETTLE:
            deadline = time.monotonic() + SETTLE_TIMEOUT
            t0 = self.node.now()
            while time.monotonic() < deadline and not self.interrupted:
                self._poll_status(self._sub)
                if ctrl.standing:
                    waited = self.node.now() - t0
                    time.sleep(SETTLE_LINGER)
                    return (
                        f"{_SETTLE[role]}: it stood still "
                        f"{waited:.1f} s later, then the group stopped"
                    )
                if not (alive(ctrl) and alive(sim)):
                    return (
                        f"{_SETTLE[role]}, but the "
                        f"{'controller' if not alive(ctrl) else 'simhost'} ended first"
                    )
                self.node.tick()
                time.sleep(0.05)
            return f"{_SETTLE[role]}, but it did not report standing within {SETTLE_TIMEOUT:.0f} s"
        if role == "controller" and alive(sim):
            end = time.monotonic() + HOLD_OBSERVE
            while time.monotonic() < end and not self.interrupted and alive(sim):
                self._poll_status(self._sub)
                self.node.tick()
                time.sleep(0.05)
            return (
                "the simulator's servos held the last command "
                f"for {HOLD_OBSERVE:.1f} s before the stop"
            )
        return ""

    # -- the run ----------------------------------------------------------------------------------
    def run(self) -> int:
        """Run the group; returns the exit status (0: ran and stopped cleanly)."""
        o = self.opts
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        self._running = False
        CURRENT_FILE.parent.mkdir(parents=True, exist_ok=True)
        tmp = CURRENT_FILE.with_name(f".current.{os.getpid()}")
        tmp.write_text(str(self.run_dir) + "\n")
        # atomic: a reader sees the old path or the new one, never half
        os.replace(tmp, CURRENT_FILE)
        if o.mode == "realtime":  # the launcher too (its zenoh threads inherit): unpinned, it ran
            _keep_off_loop_cpu(os.getpid())  # on the loop's CPU at 7 % of it
        try:
            self.node = GroupNode("launcher", self.run_dir, router=o.router or None, certs=o.certs)
            for s in (signal.SIGINT, signal.SIGTERM):  # GroupNode installed its own handlers
                signal.signal(s, self._on_signal)
            sub = self._sub = self.node.subscribe("lola/sys/**", 256)
            self._start_children()
            deadline = time.monotonic() + STARTUP_TIMEOUT
            while not all(
                c.state == "ready" or (c.role == "recorder" and c.state == "running")
                for c in self.children
            ):
                self._poll_status(sub)
                self._check_children()
                if self.interrupted:
                    return self._stop("interrupted while starting")
                if time.monotonic() > deadline:
                    waiting = [c.role for c in self.children if c.state != "ready"]
                    raise LaunchError(
                        f"processes not ready after {STARTUP_TIMEOUT:.0f} s: {', '.join(waiting)}"
                    )
                time.sleep(0.02)
            self._run_info = msgs.message(
                "run_info",
                0.0,
                scenario=o.scenario_name,
                mode=o.mode,
                rca=o.rca,
                ssta=o.ssta,
                steps_planned=o.steps_planned,
                duration=o.duration,
                machine=o.machine,
            )
            self.node.publish(msgs.KEY_RUN_INFO, self._run_info)
            t0 = time.time() + o.start_delay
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
            repeat = time.monotonic() + START_REPEAT
            watch = self._watch() if o.on_progress is not None else None
            while time.time() < end_wall and not self.interrupted:
                self._poll_status(sub)
                self._check_children()
                self._recorder_joined()
                if watch is not None:
                    o.on_progress(watch())
                self.node.tick()
                if time.monotonic() >= repeat:  # for late joiners: the group's t0
                    repeat += START_REPEAT
                    self.node.publish(msgs.KEY_START, start)
                time.sleep(0.05)
            self.completed = True
            code = self._stop("interrupted" if self.interrupted else "end of the run")
            self.segments = self._recorded_segments()
            if self.recorder_restarts:
                self._repair_cut_segments()
                self.failure = (
                    f"process recorder was replaced {len(self.recorder_restarts)} time(s) "
                    f"(control was not affected, the run went on to its end): "
                    + "; ".join(self.recorder_restarts)
                    + f". The recording is in {len(self.segments)} segments: "
                    + ", ".join(str(p) for p in self.segments)
                    + f" ('lola report {self.segments[0]}' reads them all)"
                )
                return 1
            return code
        except LaunchError as exc:
            note = self._settle(exc.role)
            msg = str(exc)
            if note:  # what the robot did, before the end of the log
                head, sep, tail = msg.partition("; the end of its log")
                msg = f"{head}; {note}{sep}{tail}"
            self.failure = msg
            self._stop(f"failure: {msg.splitlines()[0]}"[:1000])
            if self.recorder_restarts:
                self.failure += (
                    "\n(the recorder was replaced before: "
                    + "; ".join(self.recorder_restarts)
                    + ")"
                )
            return 1
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            self._cleanup()

    def _watch(self) -> Callable[[], GroupProgress]:
        """A poll of the controller's telemetry and the simulator's events for ``on_progress``."""
        node, progress = self.node, GroupProgress()
        tel_sub = node.subscribe(msgs.KEY_TELEMETRY, 64)
        ev_sub = node.subscribe(msgs.KEY_EVENTS, 256)
        t_start = time.monotonic()

        def poll() -> GroupProgress:
            for tel in node.receive(tel_sub, msgs.KEY_TELEMETRY):
                progress.add_telemetry(tel)
            events = node.receive(ev_sub, msgs.KEY_EVENTS)
            progress.steps_walked += sum(1 for e in events if e.get("kind") == "touchdown")
            progress.wall = time.monotonic() - t_start
            return progress

        return poll

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.interrupted = True

    def _stop(self, reason: str) -> int:
        """Stop every child (controller first, recorder last), escalating to SIGTERM, SIGKILL."""
        node = self.node
        controller = [c for c in self.children if c.role == "controller"]
        others = [c for c in self.children if c.role not in ("recorder", "controller")]
        recorder = [c for c in self.children if c.role == "recorder"]
        for group in (controller, others, recorder):
            if not group:
                continue
            # the stop message reaches everyone at once: the controller gets SIGTERM
            if group is controller:
                for c in group:
                    if c.proc and c.proc.poll() is None:
                        c.proc.send_signal(signal.SIGTERM)
                _wait_all(group, STOP_GRACE)
                continue
            if node is not None:
                try:
                    node.publish(
                        msgs.KEY_STOP, msgs.message("stop", node.now(), reason=reason[:1000])
                    )
                except Exception:
                    pass
            if group is recorder:
                for c in group:
                    if c.proc and c.proc.poll() is None:
                        c.proc.send_signal(signal.SIGINT)
            _wait_all(group, STOP_GRACE)
        return 0

    def _cleanup(self) -> None:
        spare, self._standby = self._standby, None
        # end of its stdin: it ends without a file
        if spare is not None and spare.proc.poll() is None:
            try:
                spare.proc.stdin.close()
                spare.proc.wait(timeout=STOP_GRACE)
            except (OSError, subprocess.TimeoutExpired):
                spare.proc.kill()
                spare.proc.wait()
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
        if self._loop_cpu_idle is not None:
            cpu, before = self._loop_cpu_idle
            if before is not None and cpu_resume_latency(cpu) != before:
                set_cpu_resume_latency(cpu, before)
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
