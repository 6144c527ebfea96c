"""The controller process: the hard loop (``controller.period``: 2 ms, or 1 ms).

    python -m rt_core.controller.main --run-dir D --run-id ID --scenario S --mode M

Every cycle (``rt_core.rt_loop.PeriodicLoop``, group time t = (deadline - first deadline) * 1e-9
s): read the newest sensor state from the actuator bus, run the controller, write the joint
command, then pump the pipes to the zenoh bridge process (``bridge.py``) without blocking; a
frame is decoded or an obstacle change applied only while ``HOUSEKEEPING_BUDGET`` of the period
is left (at most ``HOUSEKEEPING_SHARE`` of it). Step i is requested ``controller.plan_lead``
before it starts (later than ``planner.plan_budget`` counts as late). A plan missing at its
boundary, obstacles older than ``OBSTACLE_MAX_AGE`` or a dead bridge make the robot finish its
step and stand (``_stand_fallback``; then the status detail starts with ``STANDING_DETAIL``); a
sensor state unchanged for ``STALE_HOLD_S`` holds the command, for ``STALE_FAIL_S`` ends the
process failed. Lockstep answers each new state instead of a timer. Why the loop has one thread
and no zenoh session: docs/architecture.md, "The hard loop"; the watchdogs: docs/reliability.md."""

from __future__ import annotations

from rt_core.process_startup import limit_blas_threads, start_process

# before numpy loads: no BLAS thread pool in the hard loop's process (it must run one thread)
limit_blas_threads()

import argparse
import collections
import dataclasses
import logging
import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from rt_core import messages as msgs
from rt_core.bus.segment import ShmBus, segment_path
from rt_core.config import add_config_argument, resolve_config
from rt_core.controller.pipe_link import LinkError, LoopEnd, decode_payload, make_pipes
from rt_core.controller.plan_reference import PlanQueue
from rt_core.controller.telemetry import TelemetryBuffer
from rt_core.controller.walking_controller import MODE_HOLD, WalkingController
from rt_core.controller.watchdog import STANDING_DETAIL, is_revision, plan_refusal
from rt_core.model.posture import standing_configuration, standing_targets
from rt_core.model.robot_model import RobotModel
from rt_core.rt_loop import PeriodicLoop, configure_realtime
from rt_core.walking.pattern import CoMState, WalkingPattern
from rt_core.walking.step_plan import StepPlan
from rt_core.walking.step_sequence import Foothold, StepSequence, walk_command_from_spec
from rt_core.world.scenario import load_scenario

log = logging.getLogger("lola.controller")
TELEMETRY_EVERY = 100  # cycles per telemetry message
STALE_HOLD_S = 0.010  # s of unchanged sensor state (5 cycles at 2 ms) before the command holds
STALE_FAIL_S = 0.5  # s of it before the controller ends
STAGES = ("bus_read", "control", "bus_write", "publish")
# s of the period that must be left to decode a frame or apply an obstacle: 0.7 ms, at most this
# share of a shorter period (a plan's decoding takes about 0.2 ms)
HOUSEKEEPING_BUDGET = 0.7e-3
HOUSEKEEPING_SHARE = 0.35
#: cycles in a row that may leave waiting frames undone for lack of time; the next one does one
#: unit (a frame or an obstacle change) anyway. On a core slowed to compute near the period, no
#: cycle had the budget left and a plan waited in the pipe past its deadline (the robot stood,
#: docs/reliability.md, "Fault injection"). A plan behind k units arrives within
#: (k + 1) x 11 cycles (22 ms each unit): before plan_lead (0.3 s) for up to 12 of them; forcing
#: costs at most one decode (0.2 ms) in eleven cycles.
HOUSEKEEPING_MAX_DEFER = 10
ALIVE_EVERY = 50  # cycles between "alive" frames to the bridge (its heartbeat follows the loop's)
#: ns before the first deadline the obstacles arrived since the start stop being applied
PRELOAD_MARGIN_NS = 30_000_000
# s after losing the bridge at the latest, the controller ends (standing by then)
BRIDGE_LOST_END_S = 5.0


class BridgeLink:
    """The loop's end of the bridge (``rt_core/controller/bridge.py``): the bridge process, its
    pipes, and what arrived from it, decoded only when the loop has time (``housekeeping``)."""

    def __init__(self, end: LoopEnd, proc: subprocess.Popen | None = None) -> None:
        self.proc = proc
        self.end = end
        self.plans: collections.deque = collections.deque()  # (arrival time, StepPlan)
        # (id, [SSV]) to set, (id, None) to remove
        self.obstacle_ops: collections.deque = collections.deque()
        self.start_msg: dict | None = None
        self.stop_reason = ""
        # (age, latest stamp) while the bridge says they are stale
        self.obstacles_stale: tuple | None = None
        self.bad_frames = 0
        self.deferred = 0  # cycles in a row that left waiting work undone
        self.forced = 0  # units done without the time budget (HOUSEKEEPING_MAX_DEFER)

    @classmethod
    def spawn(cls, run_dir: Path, loop_cpu: int | None = None) -> BridgeLink:
        """Start the bridge process on a pair of pipes, off the loop's CPU."""
        (down_r, down_w), (up_r, up_w) = make_pipes()
        argv = [
            sys.executable,
            "-m",
            "rt_core.controller.bridge",
            "--run-dir",
            str(run_dir),
            "--read-fd",
            str(up_r),
            "--write-fd",
            str(down_w),
        ]
        proc = subprocess.Popen(argv, pass_fds=(up_r, down_w), stdin=subprocess.DEVNULL)
        os.close(up_r)
        os.close(down_w)
        others = set(os.sched_getaffinity(0)) - {loop_cpu}
        if loop_cpu is not None and others:  # off the loop's CPU: that one is the loop's alone
            try:
                os.sched_setaffinity(proc.pid, others)
            except OSError as exc:
                log.warning("the bridge may share the loop's CPU: %s", exc)
        return cls(LoopEnd(down_r, up_w), proc)

    def send(self, frame: tuple) -> None:
        self.end.send(frame)

    def _handle(self, frame: tuple) -> None:
        kind = frame[0]
        if kind == "plan":
            self.plans.append((frame[1], frame[2]))
        elif kind == "obstacles":
            self.obstacle_ops.extend(frame[1].items())
            self.obstacle_ops.extend((oid, None) for oid in frame[2])
        elif kind == "start":
            self.start_msg = frame[1]
        elif kind == "stop":
            self.stop_reason = self.stop_reason or str(frame[1])
        elif kind == "obstacle_age":
            self.obstacles_stale = (frame[2], frame[3]) if frame[1] else None
        else:
            self.bad_frames += 1

    def housekeeping(self, time_left, apply_obstacle, budget: float = HOUSEKEEPING_BUDGET) -> None:
        """Pump the pipes; then, while ``time_left()`` (s) exceeds ``budget``, decode one frame at a
        time and apply obstacle changes one at a time (``apply_obstacle(id, ssvs or None)``).
        After ``HOUSEKEEPING_MAX_DEFER`` calls in a row that left work waiting, one unit is done
        whatever the time left: what waits still moves when no cycle has time to spare."""
        end = self.end
        end.pump()
        force = self.deferred >= HOUSEKEEPING_MAX_DEFER
        done = False
        while force or time_left() > budget:
            if not self._one_unit(apply_obstacle):
                break
            done = True
            if force:
                self.forced += 1
                force = False
        waiting = bool(self.obstacle_ops) or end.pending > 0
        self.deferred = self.deferred + 1 if waiting and not done else 0

    def _one_unit(self, apply_obstacle) -> bool:
        """Apply one obstacle change, else decode and handle one frame; False if none waits (or
        the link broke)."""
        if self.obstacle_ops:
            apply_obstacle(*self.obstacle_ops.popleft())
            return True
        end = self.end
        try:
            f = end.next_frame()
        except LinkError as exc:
            log.error("bridge link: %s", exc)
            end.peer_gone = True
            return False
        if f is None:
            return False
        try:
            self._handle(decode_payload(*f))
        except Exception as exc:  # noqa: BLE001 - a frame we cannot read is counted, not fatal
            self.bad_frames += 1
            log.error("bridge frame not readable: %s", exc)
        return True

    def wait_start(self, stop, apply_obstacle, timeout_s: float = 60.0) -> dict | None:
        """Outside the loop: block until the start message (or a stop, a dead bridge, ``stop()``),
        applying obstacle changes as they come."""
        deadline = time.monotonic() + timeout_s
        while (
            time.monotonic() < deadline
            and not stop()
            and not self.stop_reason
            and not self.end.peer_gone
        ):
            self.housekeeping(lambda: 1.0, apply_obstacle)
            if self.start_msg is not None:
                return self.start_msg
            time.sleep(0.005)
        return None

    def preload(self, until_ns: int, stop, apply_obstacle) -> None:
        """Between the start message and the first cycle: decode the frames and apply the obstacle
        changes that arrive until ``until_ns`` (monotonic). Perception publishes the world of group
        time 0 from the start message on, 0.5-3 s before it; a crowded world's first snapshot in
        the loop's slack would take hundreds of cycles, each of which rebuilds the distance
        engine's obstacle order (docs/world.md)."""
        applied = [0]

        def apply(oid: str, ssvs) -> None:
            apply_obstacle(oid, ssvs)
            applied[0] += 1

        while time.monotonic_ns() < until_ns and not stop() and not self.end.peer_gone:
            self.housekeeping(lambda: (until_ns - time.monotonic_ns()) * 1e-9, apply)
            time.sleep(0.002)
        log.info(
            "before the first cycle: %d obstacle change(s) applied, %d waiting",
            applied[0],
            len(self.obstacle_ops),
        )

    def close(self, state: str, detail: str) -> None:
        """Hand the bridge the final state and wait for it to publish it and end."""
        self.end.send(("close", state, detail), always=True)
        # a loaded machine can keep the bridge from reading for a second or more: the final
        # status must still reach it (the launcher reports a controller without one as killed)
        self.end.flush(3.0)
        self.end.close()
        if self.proc is None:
            return
        try:
            self.proc.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            log.warning("the bridge did not end: killing it")
            self.proc.kill()
            self.proc.wait()


class ControllerProcess:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.stop_requested = False
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)
        self.link = BridgeLink.spawn(args.run_dir, args.cpu if args.mode == "realtime" else None)
        self.t0_wall: float | None = None
        self.bridge_lost_at: float | None = None
        scenario = load_scenario(args.scenario)
        overrides = {"controller": {"rca": {"enabled": False}}} if args.no_rca else None
        self.config = cfg = resolve_config(args.config, scenario.params, overrides)
        self.dt = cfg.controller.period
        self.stale_hold = max(1, round(STALE_HOLD_S / self.dt))  # cycles
        self.stale_fail = max(1, round(STALE_FAIL_S / self.dt))
        self.housekeeping_budget = min(HOUSEKEEPING_BUDGET, HOUSEKEEPING_SHARE * self.dt)
        self.plan_lead = cfg.controller.plan_lead
        self.plan_budget = cfg.planner.plan_budget
        self.com_height = com_height = cfg.robot.com_height
        self.command = walk_command_from_spec(scenario.walk)
        # the stand fallback's preview gains (cached), computed here rather than in the loop when it
        # is needed
        WalkingPattern(self.command, cfg.planner.pattern)
        robot = RobotModel.load()
        self.q0 = standing_configuration(
            robot, com_height=com_height, width=scenario.walk.step_width
        )
        self.queue = PlanQueue(standing_targets(com_height, scenario.walk.step_width), np.zeros(2))
        self.ctrl = WalkingController(robot, self.queue, cfg.controller)
        self.ctrl.start(self.q0)
        self.bus = _attach(args.run_id, timeout_s=30.0)
        self.side = self.bus.controller_side()
        self.tel = TelemetryBuffer(TELEMETRY_EVERY)
        self.next_request = 0  # index of the next step to request
        self.requested_at: dict[int, float] = {}
        self.last_plan: StepPlan | None = None
        self.fallback = False
        self.late_plans = 0
        self.revisions = 0  # queued plans replaced by the planner's revision before their step
        self.late_revisions = 0  # revisions that came after their step had begun (not used)
        self.plan_latency: list[
            tuple[float, float]
        ] = []  # (request -> loop, bridge -> loop) per plan, s
        self.failed = ""
        self.standing = False  # STANDING_DETAIL reported

    # -- plans ------------------------------------------------------------------------------------
    def _request(self, i: int, t: float) -> None:
        prev = self.last_plan
        if prev is None:
            com = {"pos": [0.0, 0.0, self.com_height], "vel": [0.0] * 3, "acc": [0.0] * 3}
        else:
            (x, xd, xdd), (y, yd, ydd) = prev.com_end_state()
            com = {"pos": [x, y, prev.com.z], "vel": [xd, yd, 0.0], "acc": [xdd, ydd, 0.0]}
        feet = (
            prev.feet_end
            if prev is not None
            else {s: (0.0, (-1 if s == "r" else 1) * 0.11, 0, 0, 0, 0) for s in "rl"}
        )
        pose = lambda p6: {"pos": list(p6[:3]), "quat": _yaw_quat(p6[5])}  # noqa: E731
        swing = "right" if i % 2 == 0 else "left"
        msg = msgs.message(
            "plan_request",
            t,
            step_index=i,
            t_boundary=prev.t_end if prev else 0.0,
            swing=swing,
            com=com,
            feet={"right": pose(feet["r"]), "left": pose(feet["l"])},
        )
        self.link.send(("request", msg))
        self.requested_at[i] = t
        self.next_request = i + 1

    def _plans(self, t: float) -> None:
        while self.link.plans:
            at_bridge, plan = self.link.plans.popleft()
            if self.fallback or not isinstance(plan, StepPlan):
                continue
            if is_revision(plan, self.last_plan):
                # the revised plan equals the one it replaces before t_revision (the step's start
                # unless the step had begun when the planner revised it): taken before then
                if t < plan.t_revision - self.dt and self.queue.last is self.last_plan:
                    self.queue.replace_last(plan)
                    self.last_plan = plan
                    self.revisions += 1
                else:
                    self.late_revisions += 1  # too late: the step goes on with the plan it has
                continue
            refused = plan_refusal(plan, self.last_plan)
            if refused is not None:  # a duplicate, out of order or stale plan: counted, not used
                self.link.send(("rejected", refused.channel, refused.reason, refused.detail))
                continue
            asked = self.requested_at.get(plan.index, t)
            # request -> in the loop, and of it the bridge's decoding, the pipe and the loop's
            # pickup
            self.plan_latency.append((t - asked, time.monotonic() - at_bridge))
            if t - asked > self.plan_budget + 1e-9:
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
        cur = self.queue.current
        if (
            self.link.obstacles_stale is not None
            and not self.fallback
            and cur is not None
            and cur.kind != "stand"
            and t >= cur.t_end - self.plan_lead
        ):
            # no new step on obstacles that are not refreshed
            age, latest = self.link.obstacles_stale
            self.queue.plans.clear()
            self._stand_fallback(
                cur,
                f"obstacles {age:.2f} s old at t = {t:.3f} s (the newest snapshot is of "
                f"t = {latest:.3f} s): finishing step {cur.index} and standing",
            )
            return
        if (
            lp.kind != "stand"
            and self.next_request == lp.index + 1
            and t >= lp.t_end - self.plan_lead
        ):
            self._request(lp.index + 1, t)
        if (
            lp.kind != "stand"
            and not self.fallback
            and t >= lp.t_end - self.dt
            and not self.queue.plans
        ):
            self._stand_fallback(lp)  # the next plan is not here at the boundary
        if lp.kind == "stand" and not self.standing and t >= lp.t_end:
            self.standing = True
            why = "after the plan fallback" if self.fallback else "at the end of the walk"
            self.link.send(
                ("status", "running", f"{STANDING_DETAIL} since t = {lp.t_end:.3f} s, {why}")
            )

    def _stand_fallback(self, last: StepPlan, why: str | None = None) -> None:
        """Finish the step and stand: a standing phase planned here from the last plan's end."""
        feet = {
            s: Foothold(last.feet_end[s][0], last.feet_end[s][1], last.feet_end[s][5]) for s in "rl"
        }
        c = self.command
        seq = StepSequence.from_landings(
            feet, [], c.step_time, c.ds_fraction, c.start_time, 1.5, t0=last.t_end
        )
        # the planner's pattern parameters at the CoM height walked so far: with the defaults the
        # CoM reference jumped 3 cm up at the boundary (1.00 instead of 0.97 m) and jolted the robot
        pattern = WalkingPattern(
            c, dataclasses.replace(self.config.planner.pattern, z_c=float(last.com.z)), sequence=seq
        )
        plan = pattern.plan_step(0, CoMState.of_plan_end(last))
        self.queue.push(plan)
        self.fallback = True
        self.last_plan = plan
        why = why or f"plan {last.index + 1} missed its deadline: standing"
        log.warning("%s", why)
        self.link.send(("status", "running", why))

    # -- one cycle --------------------------------------------------------------------------------
    def _on_signal(self, signum: int, _frame: object) -> None:
        self.stop_requested = True
        self.link.stop_reason = self.link.stop_reason or f"signal {signal.Signals(signum).name}"

    def _apply_obstacle(self, oid: str, ssvs) -> None:
        self.ctrl.update_obstacle(oid, ssvs)

    def _bridge_gone(self, t: float) -> None:
        """No bridge: no more plans, no reports. The walk goes on to the end of the plans it has,
        the plan-missing fallback stands the robot, and once it stands the controller ends as
        failed."""
        if self.bridge_lost_at is None:
            self.bridge_lost_at = t
            log.error(
                "the controller's bridge process ended (exit %s) "
                "at t = %.3f s: finishing the step and standing",
                self.link.proc.poll(),
                t,
            )
        lp = self.last_plan
        standing = (
            lp is None
            or (lp.kind == "stand" and t >= lp.t_end)
            or t >= self.bridge_lost_at + BRIDGE_LOST_END_S
        )
        if standing:
            self.failed = (
                "the controller's bridge process ended at t = "
                f"{self.bridge_lost_at:.3f} s; the robot stopped and stands"
            )

    def _stopping(self) -> bool:
        return self.stop_requested or bool(self.link.stop_reason)

    def cycle(
        self, t: float, mark=lambda s: None, wake_latency: float = 0.0, time_left=lambda: 1.0
    ) -> None:
        side = self.side
        side.read_state()  # the newest state; a stale one is counted by side.state_stale
        st = side.state
        mark("bus_read")
        c0 = time.perf_counter()
        if side.state_stale >= self.stale_fail:
            self.failed = (
                f"no sensor state for {side.state_stale} cycles: the simulator host stalled or died"
            )
        if side.state_stale >= self.stale_hold or int(st["counter"]) == 0:
            side.command["mode"] = MODE_HOLD
            side.command["horizon_n"] = 0
            side.publish_command()
            self.ctrl.commands_held()
            # still hear a stop
            self.link.housekeeping(time_left, self._apply_obstacle, self.housekeeping_budget)
            return
        ft = {"r": st["foot_ft"][0], "l": st["foot_ft"][1]}
        cmd = self.ctrl.cycle(t, st["q"], st["qd"], ft, st["imu_quat"], st["gyro"])
        compute = time.perf_counter() - c0
        mark("control")
        side.command["q_ref"][:] = cmd.q
        side.command["qd_ref"][:] = cmd.qd
        side.command["mode"] = cmd.mode
        n = 0 if cmd.horizon is None else len(cmd.horizon)
        if n:
            side.command["q_horizon"][:n] = cmd.horizon
        side.command["horizon_n"] = n
        side.command["horizon_dt"] = cmd.horizon_dt
        side.publish_command()
        mark("bus_write")
        self._plans(t)
        k = int(round(t / self.dt))
        self.tel.add(k, t, self.ctrl, compute, wake_latency)
        # the fields are the controller's own arrays: sent without re-validation
        if self.tel.full():
            self.link.send(("telemetry", msgs.message("telemetry", t, **self.tel.flush())))
        elif k % ALIVE_EVERY == 0:
            self.link.send(("alive",))
        self.link.housekeeping(time_left, self._apply_obstacle, self.housekeeping_budget)
        if self.link.end.peer_gone and not self.failed:
            self._bridge_gone(t)
        mark("publish")

    # -- loops ------------------------------------------------------------------------------------
    def run(self) -> int:
        link = self.link
        link.send(("status", "ready", ""))
        start = link.wait_start(lambda: self.stop_requested, self._apply_obstacle)
        if start is None:
            if link.end.peer_gone:
                self.failed = "the controller's bridge process ended before the start"
            return 1 if self.failed else 0
        self.t0_wall = float(start["t0_wall"])
        settings = (
            configure_realtime(self.args.cpu, self.args.priority)
            if self.args.mode == "realtime"
            else None
        )
        link.send(
            ("status", "running", "" if settings is None else f"realtime: {settings.as_dict()}")
        )
        duration = float(start["duration"])
        if self.args.mode == "lockstep":
            last = 0
            while not self._stopping() and not self.failed:
                if not self.side.wait_state(newer_than=last, timeout_s=0.1):
                    link.housekeeping(lambda: 1.0, self._apply_obstacle)
                    if link.end.peer_gone:
                        self.failed = "the controller's bridge process ended"
                    continue
                last = int(self.side.state["counter"])
                t = float(self.side.state["sim_time"])
                self.cycle(t)
                if t >= duration:
                    break
        else:
            loop = PeriodicLoop(self.dt, stages=STAGES)
            period_ns = int(round(self.dt * 1e9))
            first = time.monotonic_ns() + int(max(0.0, self.t0_wall - time.time()) * 1e9)
            link.preload(first - PRELOAD_MARGIN_NS, self._stopping, self._apply_obstacle)
            self.ctrl.rca.engine.evaluate(self.q0)  # the obstacles' order built before the loop

            def cycle(ctx) -> None:
                if self._stopping() or self.failed:
                    loop.stop()
                    return
                t = (ctx.deadline_ns - first) * 1e-9
                next_deadline = ctx.deadline_ns + period_ns
                self.cycle(
                    t,
                    ctx.mark,
                    (ctx.wake_ns - ctx.deadline_ns) * 1e-9,
                    lambda: (next_deadline - time.monotonic_ns()) * 1e-9,
                )

            stats = loop.run(cycle, start_ns=first)
            log.info(
                "controller loop: %d cycles, %d deadline misses, wake p99 %.0f us, "
                "compute p99 %.0f us; stages (p99/max us): %s",
                stats.cycles,
                stats.deadline_misses,
                stats.wake_latency_us["p99"],
                stats.compute_us["p99"],
                ", ".join(f"{k} {v['p99']:.0f}/{v['max']:.0f}" for k, v in stats.stage_us.items()),
            )
            if settings is not None:
                settings.restore()
        if self.tel.n:
            t_last = float(self.tel.t[self.tel.n - 1])  # the last recorded cycle's time
            link.send(("telemetry", msgs.message("telemetry", t_last, **self.tel.flush())))
        return 1 if self.failed else 0

    def close(self, state: str = "stopped", detail: str = "") -> None:
        if self.plan_latency:
            total, tail = (np.array(x) * 1e3 for x in zip(*self.plan_latency))
            log.info(
                "plan latency, request -> in the loop: p50 %.1f ms, max %.1f ms; "
                "of it bridge -> loop: p50 %.1f ms, max %.1f ms (%d plans)",
                np.median(total),
                total.max(),
                np.median(tail),
                tail.max(),
                len(total),
            )
        if self.link.forced:
            log.warning(
                "%d frames or obstacle changes handled without the time to spare for them "
                "(the loop was overloaded: %d cycles in a row without time left for them)",
                self.link.forced,
                HOUSEKEEPING_MAX_DEFER,
            )
        if self.late_plans and not detail:
            total, tail = max(self.plan_latency)
            detail = (
                f"{self.late_plans} plans arrived after the {self.plan_budget * 1e3:.0f} "
                f"ms budget (latest {total * 1e3:.0f} ms after its request, "
                f"{tail * 1e3:.1f} ms of it from the bridge to the loop)"
            )
        if self.link.end.dropped:
            detail = (
                detail + "; " if detail else ""
            ) + f"{self.link.end.dropped} frames to the bridge dropped"
        try:
            self.side.close()
            self.bus.close()
        finally:
            self.link.close("failed" if self.failed else state, self.failed or detail)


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
            raise TimeoutError(
                f"no actuator bus {path} after {timeout_s:.0f} s: is the simulator host running?"
            )
        time.sleep(0.05)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="controller", description=__doc__.splitlines()[0])
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--run-id", required=True)
    p.add_argument("--scenario", default="flat")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    add_config_argument(p)
    p.add_argument("--cpu", type=int, default=None, help="pin the loop to this CPU")
    p.add_argument(
        "--priority", type=int, default=80, help="SCHED_FIFO priority where permitted (0: none)"
    )
    p.add_argument(
        "--no-rca",
        action="store_true",
        help="reactive collision avoidance off (distances still computed)",
    )
    args = p.parse_args(argv)
    # the collector, CPU and SCHED_FIFO of the loop: configure_realtime when it starts (run)
    start_process("controller")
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
