"""The controller process: ``python -m rt_core.main --run-dir D --run-id ID --scenario S --mode M``.

The hard 2 ms loop. Every cycle (``rt_core.rt_loop.PeriodicLoop``, absolute deadlines, SCHED_FIFO
where permitted): read the newest sensor state from the actuator bus, run the controller
(estimation, stabilizer, RCA, IK), write the joint command, then the cheap zenoh duties, all
non-blocking: take arrived step plans and the newest obstacle snapshot (decoded by the worker
thread), send the next plan request
when it is due, and every ``TELEMETRY_EVERY`` cycles one batched telemetry message (encoded
without re-validation: the fields are the controller's own arrays).

Group time t = (deadline - first deadline) * 1e-9 s; the first deadline is the launcher's t0.

Plans. Step i is requested ``PLAN_LEAD`` before its start (the end of plan i-1); it must arrive
within the planner budget (10 cycles). Safe fallback: if the current plan ends and the next one
has not arrived, the controller plans a standing phase itself from the last plan's end state
(the same preview-control code the planner uses): the robot finishes its step and stands. Later
plans are then ignored (the walk is over) and the status says why.

Decoding a plan message costs 1-2 ms of Python (29 KB of CoM knots, validated) and encoding a
telemetry batch a few hundred us, so both are done by a worker thread (``BusWorker``) at normal
priority on the other CPU, which hands finished ``StepPlan`` objects to the loop and sends what
the loop queued, through deques; the interpreter's switch interval is lowered to 200 us so the
loop thread gets the interpreter back quickly when it wakes.

Watchdog: when the sensor state has not changed for ``STALE_HOLD`` cycles (simhost stalled or
dead) the command switches to MODE_HOLD; after ``STALE_FAIL`` cycles the controller reports failed
and exits, so the launcher stops the group.

Lockstep: instead of the timer, the controller waits for each new state and answers it; t is
the state's simulation time.
"""

from __future__ import annotations

import argparse
import collections
import logging
import os
import sys
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from deploy.group import GroupNode
from planner.pattern import CoMState, WalkingPattern
from planner.service import PLAN_BUDGET_S, walk_command_from_spec
from planner.step_plan import StepPlan
from planner.step_sequence import Foothold, StepSequence
from rt_core import messages as msgs
from rt_core.controller import MODE_HOLD, WalkingController
from rt_core.plan_reference import PlanQueue
from rt_core.posture import COM_HEIGHT, standing_configuration, standing_targets
from rt_core.robot_model import RobotModel
from rt_core.rt_loop import PeriodicLoop, configure_realtime
from rt_core.scenario import load_scenario
from rt_core.shm_bus import ShmBus, segment_path
from rt_core.telemetry import TelemetryBuffer

log = logging.getLogger("lola.controller")
DT = 0.002
PLAN_LEAD = 0.1  # s before a step boundary
PLAN_BUDGET = PLAN_BUDGET_S  # 10 control cycles, as in the paper
TELEMETRY_EVERY = 100  # cycles per telemetry message
STALE_HOLD = 5  # cycles
STALE_FAIL = 250  # cycles (0.5 s)
STAGES = ("bus_read", "control", "bus_write", "publish")


class BusWorker(threading.Thread):
    """The loop's zenoh side, off the hard loop: decodes arriving step plans into ``plans``
    ((arrival time, plan) pairs) and encodes and sends what the loop queued in ``outbox``
    ((key, message, validate) triples). Both deques are thread-safe for one producer and one consumer."""

    def __init__(self, node: GroupNode) -> None:
        super().__init__(name="bus-worker", daemon=True)
        self.node = node
        self.sub = node.subscribe(msgs.KEY_PLAN_STEP, 16)
        self.obstacle_sub = node.subscribe(msgs.KEY_OBSTACLES, 4)
        self.plans: collections.deque = collections.deque()
        self.obstacles: collections.deque = collections.deque(maxlen=1)  # the newest snapshot only
        self.outbox: collections.deque = collections.deque()
        self.running = True
        self.loop_cpus: tuple[int, ...] = ()
        self.go = threading.Event()  # set by the loop at the end of each cycle
        self._last_obstacles: tuple | None = None

    def send(self, key: str, msg: dict, validate: bool = True) -> None:
        self.outbox.append((key, msg, validate))

    def _flush(self) -> bool:
        sent = False
        while self.outbox:
            key, msg, validate = self.outbox.popleft()
            self.node.session.put(key, msgs.encode(msg, key if validate else None, check=validate))
            sent = True
        return sent

    def run(self) -> None:
        # off the loop's CPU and real-time class: this thread must never delay the loop thread
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            cpus = set(range(os.cpu_count() or 1)) - set(self.loop_cpus)
            if cpus:
                os.sched_setaffinity(0, cpus)
        except (OSError, AttributeError) as exc:
            log.warning("plan receiver keeps the loop's scheduling: %s", exc)
        # Work only right after a loop cycle ended, one received sample at a time: a C call such as
        # msgpack's unpack (0.7 ms for a plan) holds the interpreter lock and cannot be interrupted,
        # so it must run while the loop thread sleeps (about 1.4 ms of each 2 ms period).
        while self.running:
            if not self.go.wait(0.05):
                continue
            self.go.clear()
            sample = self.sub.try_recv()
            if sample is not None:
                plan = self.node.rejections.decode(sample.payload.to_bytes(), msgs.KEY_PLAN_STEP)
                if plan is not None:
                    self.plans.append((time.monotonic(), plan))
            else:  # at most one decode per sleep window: an obstacle snapshot when no plan came
                snap = None
                while (s := self.obstacle_sub.try_recv()) is not None:
                    snap = s  # only the newest counts (snapshots are idempotent)
                if snap is not None:
                    msg = self.node.rejections.decode(snap.payload.to_bytes(), msgs.KEY_OBSTACLES)
                    if msg is not None:
                        obstacles = msgs.obstacle_ssvs(msg)
                        key = _obstacle_key(obstacles)
                        if key != self._last_obstacles:  # perception repeats its snapshot at 20 Hz:
                            self._last_obstacles = key  # hand the loop only what changed
                            self.obstacles.append(obstacles)
            self._flush()
        self._flush()


class ControllerProcess:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.node = GroupNode("controller", args.run_dir)
        scenario = load_scenario(args.scenario)
        self.command = walk_command_from_spec(scenario.walk)
        robot = RobotModel.load()
        self.q0 = standing_configuration(robot, com_height=args.com_height, width=scenario.walk.step_width)
        self.queue = PlanQueue(standing_targets(args.com_height, scenario.walk.step_width), np.zeros(2))
        self.ctrl = WalkingController(robot, self.queue)
        self.ctrl.rca.params.enabled = not args.no_rca
        self.ctrl.start(self.q0)
        self.bus = _attach(args.run_id, timeout_s=30.0)
        self.side = self.bus.controller_side()
        self.worker = BusWorker(self.node)
        self.tel = TelemetryBuffer(TELEMETRY_EVERY)
        self.next_request = 0  # index of the next step to request
        self.requested_at: dict[int, float] = {}
        self.last_plan: StepPlan | None = None
        self.fallback = False
        self.late_plans = 0
        self.failed = ""

    # -- plans ------------------------------------------------------------------------------------
    def _request(self, i: int, t: float) -> None:
        prev = self.last_plan
        if prev is None:
            com = {"pos": [0.0, 0.0, self.args.com_height], "vel": [0.0] * 3, "acc": [0.0] * 3}
        else:
            (x, xd, xdd), (y, yd, ydd) = prev.com_end_state()
            com = {"pos": [x, y, prev.com.z], "vel": [xd, yd, 0.0], "acc": [xdd, ydd, 0.0]}
        feet = prev.feet_end if prev is not None else {s: (0.0, (-1 if s == "r" else 1) * 0.11, 0, 0, 0, 0) for s in "rl"}
        pose = lambda p6: {"pos": list(p6[:3]), "quat": _yaw_quat(p6[5])}  # noqa: E731
        swing = "right" if i % 2 == 0 else "left"
        msg = msgs.message("plan_request", t, step_index=i, t_boundary=prev.t_end if prev else 0.0, swing=swing,
                           com=com, feet={"right": pose(feet["r"]), "left": pose(feet["l"])})
        self.worker.send(msgs.KEY_PLAN_REQUEST, msg)
        self.requested_at[i] = t
        self.next_request = i + 1

    def _plans(self, t: float) -> None:
        while self.worker.plans:
            _, plan = self.worker.plans.popleft()
            if self.fallback or not isinstance(plan, StepPlan):
                continue
            expected = self.last_plan.index + 1 if self.last_plan is not None else 0
            if plan.index != expected:
                continue  # a duplicate or out-of-order plan: ignore it
            asked = self.requested_at.get(plan.index, t)
            if t - asked > PLAN_BUDGET + 1e-9:
                self.late_plans += 1
            if self.last_plan is not None and plan.t_start < t - 1e-9 and t > self.last_plan.t_end:
                continue  # arrived after its start: the fallback has taken over
            self.queue.push(plan)
            self.last_plan = plan
        lp = self.last_plan
        if lp is None:
            if self.next_request == 0:
                self._request(0, t)
            return
        if lp.kind != "stand" and self.next_request == lp.index + 1 and t >= lp.t_end - PLAN_LEAD:
            self._request(lp.index + 1, t)
        if lp.kind != "stand" and not self.fallback and t >= lp.t_end - DT and not self.queue.plans:
            self._stand_fallback(lp)  # the next plan is not here at the boundary

    def _stand_fallback(self, last: StepPlan) -> None:
        """Finish the step and stand: a standing phase planned here from the last plan's end."""
        feet = {s: Foothold(last.feet_end[s][0], last.feet_end[s][1], last.feet_end[s][5]) for s in "rl"}
        c = self.command
        seq = StepSequence.from_landings(feet, [], c.step_time, c.ds_fraction, c.start_time, 1.5, t0=last.t_end)
        pattern = WalkingPattern(c, sequence=seq)
        plan = pattern.plan_step(0, CoMState.of_plan_end(last))
        self.queue.push(plan)
        self.fallback = True
        self.last_plan = plan
        log.warning("step plan %d missing at t = %.3f s: finishing the step and standing", last.index + 1, last.t_end)
        self.node.status("running", f"plan {last.index + 1} missed its deadline: standing")

    # -- one cycle --------------------------------------------------------------------------------
    def cycle(self, t: float, mark=lambda s: None, wake_latency: float = 0.0) -> None:
        side = self.side
        if self.worker.obstacles:
            self.ctrl.set_obstacles(self.worker.obstacles.popleft())
        side.read_state()  # the newest state; a stale one is counted by side.state_stale
        st = side.state
        mark("bus_read")
        c0 = time.perf_counter()
        if side.state_stale >= STALE_FAIL:
            self.failed = f"no sensor state for {side.state_stale} cycles: the simulator host stalled or died"
        if side.state_stale >= STALE_HOLD or int(st["counter"]) == 0:
            side.command["mode"] = MODE_HOLD
            side.publish_command()
            return
        ft = {"r": st["foot_ft"][0], "l": st["foot_ft"][1]}
        cmd = self.ctrl.cycle(t, st["q"], st["qd"], ft, st["imu_quat"], st["gyro"])
        compute = time.perf_counter() - c0
        mark("control")
        side.command["q_ref"][:] = cmd.q
        side.command["qd_ref"][:] = cmd.qd
        side.command["mode"] = cmd.mode
        side.publish_command()
        mark("bus_write")
        self._plans(t)
        k = int(round(t / DT))
        self.tel.add(k, t, self.ctrl, compute, wake_latency)
        if self.tel.full():  # the fields are the controller's own arrays: sent without re-validation
            self.worker.send(msgs.KEY_TELEMETRY, msgs.message("telemetry", t, **self.tel.flush()), validate=False)
        if k % 25 == 0:
            self.node.tick()
        mark("publish")
        self.worker.go.set()

    # -- loops ------------------------------------------------------------------------------------
    def run(self) -> int:
        node = self.node
        node.status("ready")
        start = node.wait_start()
        if start is None:
            return 0
        settings = configure_realtime(self.args.cpu, self.args.priority) if self.args.mode == "realtime" else None
        node.status("running", "" if settings is None else f"realtime: {settings.as_dict()}")
        sys.setswitchinterval(2e-4)
        if settings is not None and settings.cpus:
            self.worker.loop_cpus = tuple(settings.cpus)
        self.worker.start()
        duration = float(start["duration"])
        if self.args.mode == "lockstep":
            last = 0
            while not node.stop_requested and not self.failed:
                if not self.side.wait_state(newer_than=last, timeout_s=0.1):
                    node.tick()
                    continue
                last = int(self.side.state["counter"])
                t = float(self.side.state["sim_time"])
                self.cycle(t)
                if t >= duration:
                    break
        else:
            loop = PeriodicLoop(DT, stages=STAGES)
            first = time.monotonic_ns() + int(max(0.0, -node.now()) * 1e9)

            def cycle(ctx) -> None:
                if node.stop_requested or self.failed:
                    loop.stop()
                    return
                t = (ctx.deadline_ns - first) * 1e-9
                self.cycle(t, ctx.mark, (ctx.wake_ns - ctx.deadline_ns) * 1e-9)

            stats = loop.run(cycle, start_ns=first)
            log.info("controller loop: %d cycles, %d deadline misses, wake p99 %.0f us, compute p99 %.0f us; "
                     "stages (p99/max us): %s", stats.cycles, stats.deadline_misses, stats.wake_latency_us["p99"],
                     stats.compute_us["p99"],
                     ", ".join(f"{k} {v['p99']:.0f}/{v['max']:.0f}" for k, v in stats.stage_us.items()))
            if settings is not None:
                settings.restore()
        if self.tel.n:
            t_last = float(self.tel.t[self.tel.n - 1])  # the last recorded cycle's time
            self.worker.send(msgs.KEY_TELEMETRY, msgs.message("telemetry", t_last, **self.tel.flush()))
        return 1 if self.failed else 0

    def close(self, state: str = "stopped", detail: str = "") -> None:
        self.worker.running = False
        if self.worker.is_alive():
            self.worker.join(timeout=1.0)
        if self.late_plans and not detail:
            detail = f"{self.late_plans} plans arrived after the {PLAN_BUDGET * 1e3:.0f} ms budget"
        try:
            self.side.close()
            self.bus.close()
        finally:
            self.node.close("failed" if self.failed else state, self.failed or detail)


def _obstacle_key(obstacles: dict) -> tuple:
    """A comparable form of an obstacle set (ids, SSV kinds, points, radii)."""
    return tuple((oid, tuple((s.kind, s.points.tobytes(), s.radius) for s in ssvs)) for oid, ssvs in sorted(obstacles.items()))


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def _attach(run_id: str, timeout_s: float) -> ShmBus:
    """Attach to the simhost's bus, waiting for it to appear."""
    deadline = time.monotonic() + timeout_s
    path = segment_path(run_id)
    while True:
        if path.exists():
            try:
                return ShmBus.attach(run_id)
            except Exception:
                if time.monotonic() > deadline:
                    raise
        elif time.monotonic() > deadline:
            raise TimeoutError(f"no actuator bus {path} after {timeout_s:.0f} s: is the simulator host running?")
        time.sleep(0.05)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="controller", description=__doc__.splitlines()[0])
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--run-id", required=True)
    p.add_argument("--scenario", default="flat")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--com-height", type=float, default=COM_HEIGHT, help="walking CoM height, m")
    p.add_argument("--cpu", type=int, default=None, help="pin the loop to this CPU")
    p.add_argument("--priority", type=int, default=80, help="SCHED_FIFO priority where permitted (0: none)")
    p.add_argument("--no-rca", action="store_true", help="reactive collision avoidance off (distances still computed)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s controller %(levelname)s %(message)s")
    proc = ControllerProcess(args)
    try:
        code = proc.run()
    except Exception as exc:
        traceback.print_exc()
        proc.failed = proc.failed or f"{type(exc).__name__}: {exc}"
        code = 1
    proc.close()
    return code


if __name__ == "__main__":
    sys.exit(main())
