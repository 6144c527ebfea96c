"""A deterministic lockstep run in one process: simulator host, controller and planner in turn.

Every control cycle: the simulator host's sensors go to the controller, its command goes back,
the physics advances by one cycle. The planner is asked for each step ``plan_lead`` before the
step boundary and answers at once (the in-process stand-in for the planner process). Everything
the process group would publish is written to the recording with the same schemas, so
``lola report`` reads lockstep and realtime runs alike.

Same scenario, same options -> the same trajectory, bit for bit: nothing here depends on wall
time (compute times are measured and recorded but never fed back). The recording's times are the
wall-clock time of the run's start (``epoch``) plus group time, as in the process group, and the
Foxglove scene is derived and recorded as the recorder process does (``deploy.foxglove.scene``).
With MuJoCo's viewer (``viewer``, ``simhost.viewer``) the run is paced to real time, so that it can
be watched; the viewer reads a copy of the state from its own thread and the trajectory stays the
same.

A pause (``RunOptions.pauses``) is a controller that stalls: for its cycles the controller is not
run and sends nothing (no command, no plan request, no telemetry) while the simulation steps on,
its servos playing the last command as the simulator host's do (``simhost.servo_command``); the
controller then resumes on its time grid, as a SIGSTOPped loop does.
"""

from __future__ import annotations

import bisect
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deploy.foxglove.scene import RECORDED_IN_SCENE, SceneDeriver
from deploy.machine import machine_name
from deploy.record.recorder import RunRecorder
from perception_stub.odometry_frame import FrameMap, MedianMap
from perception_stub.timeline import Timeline
from planner.service import StepPlanner
from rt_core import messages as msgs
from rt_core.bus.segment import new_run_id
from rt_core.config import Config, load_config
from rt_core.controller.plan_reference import PlanQueue
from rt_core.controller.telemetry import TelemetryBuffer
from rt_core.controller.walking_controller import WalkingController
from rt_core.model.posture import standing_configuration, standing_targets
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import ssvs_key
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import walk_command_from_spec
from rt_core.world.scenario import Scenario, resolve_plant
from simhost.host import SimHost
from simhost.plant import draw_plant
from simhost.samples import TruthSamples
from simhost.servo_command import ServoCommandPlayer

SIDE_NAME = {"r": "right", "l": "left"}
SCHEMA_OF_KEY = {s.key: s.id for s in msgs.SCHEMAS.values()}


@dataclass
class RunOptions:
    scenario: Scenario
    duration: float | None = None  # s; default: the walk plus stand_after
    record: Path | None = None
    rca: bool = True
    ssta: bool = True
    stand_after: float = 2.0
    #: s before a step boundary the next plan is requested; None: the configuration's
    plan_lead: float | None = None
    batch: int = 50  # cycles per telemetry message
    video: Path | None = None  # render the run to this MP4 file
    viewer: float | None = None  # open MuJoCo's viewer, synced at this rate (Hz)
    #: called about 5 times a second of wall time with the run's progress (``LockstepProgress``)
    on_progress: Callable[[LockstepProgress], None] | None = None
    #: the run's configuration; None: the shipped one with the scenario's [params]
    config: Config | None = None
    scene: bool = True  # record the Foxglove scene too (deploy.foxglove.scene)
    foxglove: int | None = None  # also serve it live over the Foxglove WebSocket on this port
    #: bytes of chunk index a recording segment may hold (None: the recorder's INDEX_BUDGET)
    index_budget: int | None = None

    def resolved_config(self) -> Config:
        """The configuration the run uses: ``config`` or the scenario's, with ``rca`` applied."""
        cfg = self.config or load_config(self.scenario.params)
        if self.rca != cfg.controller.rca.enabled:
            cfg = cfg.with_changes({"controller": {"rca": {"enabled": self.rca}}})
        return cfg

    #: the simulated plant's profile (ideal, realistic, harsh) and seed (simhost.plant); None: the
    #: scenario's [plant] table, else realistic and 0
    plant: str | None = None
    plant_seed: int | None = None
    #: controller stalls: (start s, length s) each; the cycles from the first at or after start,
    #: round(length / period) of them, are skipped by the controller
    pauses: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class LockstepProgress:
    """Where a lockstep run is: simulation time and length (s), touchdowns so far, steps planned,
    wall time since the start (s)."""

    t: float
    duration: float
    steps_walked: int
    steps_planned: int
    wall: float


PROGRESS_EVERY = 100  # cycles between two looks at the wall clock for ``on_progress``
PROGRESS_PERIOD = 0.2  # s of wall time between two ``on_progress`` calls
PACE_SLACK = 0.005  # s the paced run may be ahead of the wall clock before it sleeps


@dataclass
class RunSummary:
    cycles: int = 0
    fell: bool = False
    wall_time: float = 0.0
    record: str | None = None
    touchdowns: list = field(default_factory=list)
    paused_cycles: int = 0  # cycles the controller skipped (RunOptions.pauses)

    def touchdown_of(self, step):
        """The simulator's touchdown of ``step``'s swing foot nearest its planned time."""
        return min(
            (td for td in self.touchdowns if td.side == step.swing),
            key=lambda td: abs(td.t_contact - step.t_touchdown),
        )


class LockstepRun:
    def __init__(self, opts: RunOptions, robot: RobotModel | None = None) -> None:
        self.opts = opts
        self.robot = robot or RobotModel.load()
        walk = opts.scenario.walk
        self.config = cfg = opts.resolved_config()
        self.dt = cfg.controller.period
        self.plan_lead = cfg.controller.plan_lead if opts.plan_lead is None else opts.plan_lead
        self.planner = StepPlanner(walk_command_from_spec(walk), ssta=opts.ssta, config=cfg.planner)
        z_c = self.planner.pattern.params.z_c
        width = walk.step_width
        self.q0 = standing_configuration(self.robot, com_height=z_c, width=width)
        self.plant_spec = resolve_plant(opts.scenario, opts.plant, opts.plant_seed)
        self.plant = draw_plant(self.plant_spec.profile, self.plant_spec.seed)
        self.host = SimHost(
            self.q0,
            known_objects=tuple(opts.scenario.objects),
            params=cfg.simulator,
            plant=self.plant,
        )
        self.queue = PlanQueue(standing_targets(z_c, width), np.zeros(2))
        self.controller = WalkingController(self.robot, self.queue, cfg.controller)
        self.controller.start(self.q0)
        meta = {
            "scenario": opts.scenario.name,
            "mode": "lockstep",
            "plant": self.plant_spec.profile,
            "plant_seed": str(self.plant_spec.seed),
            "run_id": new_run_id(),
        }
        self.epoch = time.time()  # group time 0 on the wall clock: the recording's time base
        self.scene = self.live = None
        if opts.record and opts.scene or opts.foxglove is not None:
            self.scene = SceneDeriver(epoch=self.epoch)
        if opts.foxglove is not None:
            from deploy.foxglove.live import LiveServer

            self.live = LiveServer(opts.foxglove)
        self.recorder = (
            RunRecorder(
                opts.record,
                metadata=meta,
                config=cfg,
                epoch=self.epoch,
                **({"index_budget": opts.index_budget} if opts.index_budget else {}),
                attachments=self.scene.attachments() if self.scene and opts.scene else (),
                latched=self.scene.latched if self.scene and opts.scene else None,
                leave_out=RECORDED_IN_SCENE if self.scene and opts.scene else None,
            )
            if opts.record
            else None
        )
        self.samples = TruthSamples(opts.batch)
        self._next_plan = 0
        self._plan_state: CoMState | None = None  # the CoM state the last plan started from
        self._objects_on = None
        self._objects_next = -math.inf
        self._change_times = sorted(
            {x for o in opts.scenario.objects for x in (o.appear_at, o.vanish_at)} - {math.inf}
        )
        sensing = cfg.perception  # as the group's perception process senses
        self.timeline = Timeline.from_scenario(
            opts.scenario,
            latency=sensing.latency,
            noise_std=sensing.noise,
            seed=sensing.seed,
            velocity_window=sensing.velocity_window,
        )
        self._sensed: tuple | None = None
        self._obstacle_ssvs: list = []
        #: the odometry frame (``perception.frame``): the newest pairing of a true base pose with
        #: the controller's estimate of it, made at the group's truth rate as its perception
        #: process gets them (``perception_stub.odometry_frame``); None: the world frame
        self._odometry = sensing.frame == "odometry"
        self._frame_pair: FrameMap | None = None
        self._frame_median = MedianMap(sensing.frame_window)
        self._truth_every = max(1, round(cfg.simulator.truth_interval / self.dt))
        self.video = None
        if opts.video is not None:
            from simhost.video import VideoRecorder

            self.video = VideoRecorder(self.host.sim.model, opts.video)
        self.viewer = None  # opened by run()
        self._perceive_every = max(1, int(round(1.0 / (sensing.rate * self.dt))))
        # what perception sees at the start shapes the walk (SSTA)
        self._perceive(0.0, record=False)
        last = self.planner.sequence[-1]
        self.duration = (
            opts.duration if opts.duration is not None else last.t_end + opts.stand_after
        )
        self.steps_planned = sum(1 for s in self.planner.sequence.steps if s.swing is not None)
        self.paused = self._paused_cycles(opts.pauses)
        #: called with the cycle index at the top of every cycle (``deploy.fault_campaign`` forks
        #: the run there); the run ends before cycle ``end_cycle`` when it is set
        self.on_cycle = None
        self.end_cycle: int | None = None
        self.player = ServoCommandPlayer(self.dt, cfg.simulator.stop_time)

    def _paused_cycles(self, pauses) -> frozenset[int]:
        out: set[int] = set()
        for start, length in pauses:
            if start < 0 or length < 0:
                raise ValueError(f"a pause needs start >= 0 and length >= 0, got {start}, {length}")
            k0 = int(np.ceil(start / self.dt - 1e-9))
            out.update(range(k0, k0 + int(round(length / self.dt))))
        out.discard(0)  # the first cycle gives the servos their first command
        return frozenset(out)

    # -- recording -------------------------------------------------------------------------------
    def _write(self, key: str, body: dict, t: float) -> None:
        self._emit(key, {"schema": SCHEMA_OF_KEY[key], "t": t, **body}, t)

    def _emit(self, key: str, msg: dict, t: float) -> None:
        """Record ``msg`` (group time ``t``) and the scene's messages it gives."""
        wall = self.epoch + t
        if self.recorder is not None and not self.recorder.write(key, msg, wall):
            return
        if self.scene is not None:  # the message as built here (the recorder validated it)
            self._derived(self.scene.feed(key, msg, wall))

    def _derived(self, items: list) -> None:
        for item in items:
            if self.recorder is not None and self.opts.scene:
                self.recorder.add_derived(*item)
            if self.live is not None:
                self.live.log(*item)

    def _log_line(self, line: tuple) -> None:
        if self.scene is not None:
            self._derived(self.scene.log_lines([line]))

    def _request_plans(self, t: float) -> None:
        """Plan step i once t reaches its start minus the lead (step 0 at once)."""
        while self._next_plan < self.planner.n_plans:
            i = self._next_plan
            if i > 0 and t < self.planner.step_start(i) - self.plan_lead - 1e-9:
                return
            state = None if i == 0 else CoMState.of_plan_end(self.queue.last)
            res = self.planner.plan(i, state)
            self.queue.push(res.plan)
            self._next_plan += 1
            self._plan_state = state
            self._record_plan(res, t)

    def _revise_queued(self, t: float) -> None:
        """The last plan, re-planned for the obstacles just seen (as the planner process does):
        a queued plan while its revision can still reach the controller within the planner's
        budget, the running one from a revision time after that (``StepPlanner.revise``)."""
        last = self.queue.last
        if last is None or last.index != self._next_plan - 1:
            return
        res = self.planner.revise(last, self._plan_state, t)
        if res is not None:
            self.queue.replace_last(res.plan)
            self._record_plan(res, t)

    def _record_plan(self, res, t: float) -> None:
        i = res.plan.index
        self._emit(msgs.KEY_PLAN_STEP, res.plan.to_msg(stamp=t), t)
        self._write(
            msgs.KEY_PLAN_STATS,
            {
                "step_index": i,
                "plan_time": res.plan_time,
                "latency": res.plan_time,
                "late": res.plan_time > self.config.planner.plan_budget,
            },
            t,
        )

    def _perceive(self, t: float, record: bool = True) -> None:
        """The perception stub's snapshot, to the controller (RCA) and planner (SSTA) on change;
        in the odometry frame re-mapped as the perception process does (``_follow_estimate``)."""
        if self._frame_pair is not None:
            self.timeline.follow_frame(self._frame_pair, self.config.perception.frame_tolerance)
        snap = self.timeline.snapshot(t)
        key = tuple((o.id, ssvs_key(o.ssvs)) for o in snap.obstacles)
        if key == self._sensed:
            return
        if record:
            self._sensed = key
        obstacles = {o.id: o.moving_ssvs for o in snap.obstacles}
        self._obstacle_ssvs = [s for ssvs in obstacles.values() for s in ssvs]
        self.controller.set_obstacles(obstacles)
        self.planner.set_obstacles(obstacles)
        if record:
            self._revise_queued(t)
        self._write(msgs.KEY_OBSTACLES, {"source": "perception", **snap.message_fields()}, t)

    def _sync_objects(self, t: float) -> None:
        # the set can change only at an appearance or vanishing: a crowded world is not walked
        # every cycle
        if self._objects_on is not None and t < self._objects_next:
            return
        times = self._change_times
        k = bisect.bisect_right(times, t)
        self._objects_next = times[k] if k < len(times) else math.inf
        objs = tuple(o for o in self.opts.scenario.objects if o.exists_at(t))
        ids = tuple(o.id for o in objs)
        if ids != self._objects_on:
            self.host.set_objects([o.at(t) for o in objs])
            self._objects_on = ids
            self._record_objects(t, objs)
        elif (
            objs
            and int(round(t / self.dt)) % self._perceive_every == 0
            and any(np.any(o.velocity) for o in objs)
        ):
            self._record_objects(t, objs)  # moving objects: at the perception's rate

    def _record_objects(self, t: float, objs: tuple) -> None:
        """The true objects for the scene (the group's perception publishes them to the simulator
        on lola/world/objects; here the host is set directly and the channel is not recorded)."""
        if self.scene is not None:
            msg = msgs.message(
                "world_objects", t, source="scenario", objects=[o.to_message(t) for o in objs]
            )
            self._derived(self.scene.feed(msgs.KEY_WORLD_OBJECTS, msg, self.epoch + t))

    # -- the run -----------------------------------------------------------------------------------
    def run(self) -> RunSummary:
        """The run; with ``viewer``, MuJoCo's viewer is open while it lasts (``ViewerError`` when
        it cannot open)."""
        if self.opts.viewer is not None:
            from simhost.viewer import SimViewer

            sim = self.host.sim
            self.viewer = SimViewer(sim.model, sim.data, self.host.use_lock(), self.opts.viewer)
        try:
            return self._run()
        finally:
            if self.viewer is not None:
                self.viewer.close()

    def _run(self) -> RunSummary:
        o = self.opts
        if self.recorder is not None:
            self._write(
                msgs.KEY_RUN_INFO,
                {
                    "scenario": o.scenario.name,
                    "mode": "lockstep",
                    "rca": o.rca,
                    "ssta": o.ssta,
                    "steps_planned": self.steps_planned,
                    "duration": self.duration,
                    "machine": machine_name(),
                },
                0.0,
            )
        n_cycles = int(round(self.duration / self.dt))
        tel = TelemetryBuffer(o.batch)
        handler = None
        if self.scene is not None:  # the run's log lines, as foxglove.Log
            from deploy.foxglove.logs import RecorderLogHandler

            handler = RecorderLogHandler(self._log_line)
            logging.getLogger().addHandler(handler)
        self._log_line(
            (
                self.epoch,
                2,
                "lockstep",
                f"lockstep run of {o.scenario.name}: {self.duration:.2f} s, plant "
                f"{self.plant_spec.profile} (seed {self.plant_spec.seed}), rca {o.rca}, "
                f"ssta {o.ssta}",
                "",
            )
        )
        try:
            summary = self._cycles(tel, n_cycles)
        finally:
            if handler is not None:
                logging.getLogger().removeHandler(handler)
        return summary

    def _cycles(self, tel: TelemetryBuffer, n_cycles: int) -> RunSummary:
        o = self.opts
        ctrl, host = self.controller, self.host
        wall0 = time.perf_counter()
        n_events = 0
        last_progress = -PROGRESS_PERIOD
        summary = RunSummary()
        cmd, stale = None, 0
        for k in range(n_cycles):
            if self.on_cycle is not None:
                self.on_cycle(k)
            if self.end_cycle is not None and k >= self.end_cycle:
                break
            t = k * self.dt
            paused = k in self.paused and cmd is not None
            if k % self._perceive_every == 0:
                self._perceive(t)
            if not paused:
                self._request_plans(t)
            self._sync_objects(t)
            s = host.sensors()  # published every cycle, read or not
            if paused:  # the controller is stalled: the servos play its last command
                stale += 1
                summary.paused_cycles += 1
                q, qd, mode = self.player.targets(
                    cmd.q, cmd.qd, cmd.mode, stale, cmd.horizon, cmd.horizon_dt
                )
                truth = host.step(q, qd, mode)
            else:
                pair = self._odometry and k % self._truth_every == 0
                if pair:  # the true pose the sensors show, before the step
                    base = host.sim.data.qpos[:7].copy()
                c0 = time.perf_counter()
                cmd = ctrl.cycle(t, s.q, s.qd, s.ft, s.imu_quat, s.gyro)
                compute = time.perf_counter() - c0
                stale = 0
                if pair:
                    eq = ctrl.last_estimate.q  # pinocchio's quaternion: x, y, z, w
                    self._frame_pair = self._frame_median.add(
                        t,
                        FrameMap.between(base[:3], base[3:7], eq[:3], (eq[6], eq[3], eq[4], eq[5])),
                    )
                truth = host.step(cmd.q, cmd.qd, cmd.mode)
                tel.add(k, t, ctrl, compute)
            self.samples.add(host.sim)
            if self.video is not None and self.video.due(host.sim.data.time):
                self.video.capture(host.sim.data, self._obstacle_ssvs, self._footholds(t))
            if tel.full():
                self._write(msgs.KEY_TELEMETRY, tel.flush(), t)
                self._write_truth(truth, t)
            n_events = self._write_events(n_events, t)
            summary.cycles = k + 1
            if truth["fell"]:
                break
            if self.viewer is not None:  # watched: not ahead of real time
                ahead = t - (time.perf_counter() - wall0)
                if ahead > PACE_SLACK:
                    time.sleep(ahead)
            if o.on_progress is not None and k % PROGRESS_EVERY == 0:
                wall = time.perf_counter() - wall0
                if wall - last_progress >= PROGRESS_PERIOD:
                    last_progress = wall
                    o.on_progress(
                        LockstepProgress(
                            t, self.duration, len(host.truth.touchdowns), self.steps_planned, wall
                        )
                    )
        if tel.n:
            self._write(msgs.KEY_TELEMETRY, tel.flush(), t)
        self._write_truth(truth, t)
        self._write_events(n_events, t)
        summary.wall_time = time.perf_counter() - wall0
        summary.fell = host.truth.fell
        summary.touchdowns = host.truth.touchdowns
        self._log_line(
            (
                self.epoch + (summary.cycles - 1) * self.dt,
                4 if summary.fell else 2,
                "lockstep",
                f"{summary.cycles} cycles in {summary.wall_time:.1f} s wall time"
                + (", the robot fell" if summary.fell else ""),
                "",
            )
        )
        if self.video is not None:
            self.video.close()
        if self.recorder is not None:
            self.recorder.close()
            summary.record = str(o.record)
        if self.live is not None:
            self.live.close()
        return summary

    def _footholds(self, t: float) -> list:
        """Every landing of the walk as last planned, for the video (read without re-planning:
        the planner's lazy refresh must happen when it would without a video)."""
        from simhost.video import Foothold

        out = []
        for s in self.planner.pattern.sequence.steps:
            if s.swing is not None:
                f = s.feet_end[s.swing]
                out.append(Foothold(s.swing, f.x, f.y, f.yaw, walked=s.t_touchdown <= t))
        return out

    def _write_truth(self, truth: dict, t: float) -> None:
        tm = self.host.truth
        ids = self._object_ids()
        contacts = [
            {
                "a": a,
                "b": b,
                "kind": "obstacle"
                if (a in ids or b in ids or a.startswith("pool") or b.startswith("pool"))
                else "self",
            }
            for a, b in truth["contacts"]
        ]
        clearance = min(tm.interval_min_clearance, msgs.NO_DISTANCE)
        tm.interval_min_clearance = np.inf
        samples = self.samples.flush()
        self._write(
            msgs.KEY_TRUTH,
            {
                "base": {"pos": truth["base_pos"], "quat": truth["base_quat"]},
                "contacts": contacts,
                "clearance": clearance,
                "fell": truth["fell"],
                **({"samples": samples} if samples is not None else {}),
            },
            t,
        )

    def _object_ids(self) -> set[str]:
        return {o.id for o in self.opts.scenario.objects}

    def _write_events(self, done: int, t: float) -> int:
        tm = self.host.truth
        events = tm.events_log
        for ev in events[done:]:
            self._write(msgs.KEY_EVENTS, ev, ev["t"])
        return len(events)
