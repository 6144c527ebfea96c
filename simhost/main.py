"""The simulator host process: ``python -m simhost.main --run-dir D --run-id ID --scenario S``.

It creates the actuator bus (shared memory), emulates the robot in MuJoCo (the plant of
``--plant``/``--plant-seed`` or the scenario's [plant] table, ``simhost.plant``) and publishes
ground truth on zenoh. Real objects arrive as ``lola/world/objects`` snapshots (the perception
stub plays the scenario's timeline); the union over their sources (``rt_core.world.obstacle_union``)
is placed in the obstacle pool.

- realtime: the physics advances one control cycle (2 ms) per period of its own periodic loop,
  with the newest command on the bus, and catches up with the wall clock after a late period
  (the world does not pause when the host is slow); the state is published after every cycle;
- lockstep: state k is published, the host waits for the command that answers it, steps, and
  publishes state k + 1: simulation time then runs as fast as the controller answers.

Command loss (a dead or stalled controller): from the first cycle without a new command the
servos play the last command's horizon of set points (the plan's joint reference the controller
sent with it), then ramp its last rates to zero in ``simulator.stop_time`` and hold there
(``simhost.servo_command``); a command without a horizon (``controller.horizon = 0``) has its
own rates ramped to zero at once. Only a
position command is played: a controller that was itself holding stays held. Truth (10 Hz) and
events go to ``lola/sim/truth`` and ``lola/sim/events``, with every cycle's true joint state in
``samples``.

``--viewer HZ``: MuJoCo's viewer on the world, synced by a thread of its own (``simhost.viewer``),
opened before the host reports ready (a viewer that cannot open fails the start).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
import traceback

import numpy as np

from rt_core import messages as msgs
from rt_core.bus.layout import (
    HORIZON_KNOTS,
    MODE_HOLD,
    STATUS_FALLEN,
    STATUS_RUNNING,
    STATUS_SERVO_ON,
)
from rt_core.bus.segment import ShmBus
from rt_core.config import add_config_argument, resolve_config
from rt_core.group import GroupNode, add_session_arguments
from rt_core.model.posture import standing_configuration
from rt_core.model.robot_model import RobotModel
from rt_core.process_startup import GcPolicy, start_process
from rt_core.rt_loop import PeriodicLoop
from rt_core.world.obstacle_union import newest_per_source, world_union
from rt_core.world.scenario import PLANT_PROFILES, load_scenario, resolve_plant
from simhost.host import SimHost
from simhost.plant import draw_plant
from simhost.samples import TruthSamples
from simhost.servo_command import ServoCommandPlayer

log = logging.getLogger("lola.simhost")
CATCH_UP = 10  # most physics cycles run in one period to catch up with the wall clock


class SimProcess:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.node = GroupNode("simhost", args.run_dir, router=args.router, certs=args.certs)
        scenario = load_scenario(args.scenario)
        self.config = cfg = resolve_config(args.config, scenario.params)
        self.dt = cfg.controller.period
        self.truth_every = max(1, round(cfg.simulator.truth_interval / self.dt))  # cycles
        self.player = ServoCommandPlayer(self.dt, cfg.simulator.stop_time)
        robot = RobotModel.load()
        self.q0 = standing_configuration(
            robot, com_height=cfg.robot.com_height, width=scenario.walk.step_width
        )
        plant = resolve_plant(scenario, args.plant, args.plant_seed)
        self.plant = draw_plant(plant.profile, plant.seed)
        log.info("plant %s, seed %d", plant.profile, plant.seed)
        self.host = SimHost(
            self.q0, known_objects=tuple(scenario.objects), params=cfg.simulator, plant=self.plant
        )
        # the world at t = 0 before the clock starts: the first snapshot then changes nothing
        # (enabling thousands of objects takes 0.1-0.2 s, which must not stall the running world)
        self.host.set_objects([o.at(0.0) for o in scenario.objects if o.exists_at(0.0)])
        self.viewer = None
        if args.viewer is not None:
            from simhost.viewer import SimViewer, ViewerError

            sim = self.host.sim
            try:
                self.viewer = SimViewer(sim.model, sim.data, self.host.use_lock(), args.viewer)
            except ViewerError as exc:  # the launcher names the process and this detail
                log.error("%s", exc)
                self.node.close("failed", str(exc))
                raise SystemExit(1) from None
        self.bus = ShmBus.create(args.run_id, lockstep=args.mode == "lockstep", period_s=self.dt)
        self.side = self.bus.sim_side()
        self.objects_sub = self.node.subscribe(msgs.KEY_WORLD_OBJECTS, 16)
        self.world = world_union()  # the real objects: the union over the sources' snapshots
        self._refused: set[str] = set()  # the world's objects without a slot, logged once
        self._events_done = 0
        self._cycle = 0
        self._last_truth: dict | None = None
        self.samples = TruthSamples(self.truth_every)
        self.catch_up_cycles = 0
        self._fill_state()
        self.side.publish_state()

    # -- state and command ------------------------------------------------------------------------
    def _fill_state(self) -> None:
        s = self.host.sensors()
        st = self.side.state
        st["sim_time"] = self.host.time
        st["q"][:] = s.q
        st["qd"][:] = s.qd
        st["foot_ft"][0] = s.ft["r"]
        st["foot_ft"][1] = s.ft["l"]
        st["imu_quat"][:] = s.imu_quat
        st["gyro"][:] = s.gyro
        st["accel"][:] = s.accel
        status = STATUS_RUNNING | STATUS_SERVO_ON
        if self.host.truth.fell:
            status |= STATUS_FALLEN
        st["status"] = status

    def _step(self) -> None:
        self.side.read_command()
        cmd = self.side.command
        if int(cmd["counter"]) == 0:  # no command yet: hold the initial posture
            q, qd, mode = self.q0[7:], np.zeros(24), MODE_HOLD
        else:  # a command not followed by a newer one: its horizon, then a stop
            n = min(int(cmd["horizon_n"]), HORIZON_KNOTS)
            q, qd, mode = self.player.targets(
                cmd["q_ref"],
                cmd["qd_ref"],
                int(cmd["mode"]),
                self.side.command_stale,
                cmd["q_horizon"][:n],
                float(cmd["horizon_dt"]),
            )
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            q, qd, mode = self.host.sim.target, np.zeros(24), MODE_HOLD
        self._last_truth = self.host.step(np.array(q), np.array(qd), mode)
        self.samples.add(self.host.sim)
        self._fill_state()
        self.side.publish_state()
        self._cycle += 1

    # -- zenoh side ------------------------------------------------------------------------------
    def _sync_objects(self) -> None:
        node, key = self.node, msgs.KEY_WORLD_OBJECTS
        t = node.now()
        for snap in newest_per_source(node.receive(self.objects_sub, key)):
            if (err := self.world.offer(snap, t)) is not None:
                node.rejections.add(err, key)
        update = self.world.update(t)
        if update is not None:
            for err in update.conflicts:
                node.rejections.add(err, key)
            refused = set(self.host.set_objects(list(update.items.values())))
            for why in sorted(refused - self._refused):  # each once, not at every snapshot
                log.error("world snapshot: %s", why)
            self._refused = refused

    def _publish_truth(self) -> None:
        tr = self._last_truth
        if tr is None:
            return
        tm = self.host.truth
        t = self.host.time  # group time of the simulation (realtime: it tracks the wall clock)
        ids = self.host.pool.ids
        contacts = [
            {"a": a, "b": b, "kind": "obstacle" if (a in ids or b in ids) else "self"}
            for a, b in tr["contacts"]
        ]
        clearance = min(tm.interval_min_clearance, msgs.NO_DISTANCE)
        tm.interval_min_clearance = np.inf
        samples = self.samples.flush()
        self.node.publish(
            msgs.KEY_TRUTH,
            msgs.message(
                "sim_truth",
                t,
                base={"pos": tr["base_pos"], "quat": tr["base_quat"]},
                contacts=contacts[: msgs.MAX_CONTACTS],
                clearance=clearance,
                fell=bool(tr["fell"]),
                **({"samples": samples} if samples is not None else {}),
            ),
        )
        for ev in tm.events_log[self._events_done :]:
            body = {k: v for k, v in ev.items() if k != "t"}
            self.node.publish(msgs.KEY_EVENTS, msgs.message("sim_event", ev["t"], **body))
        self._events_done = len(tm.events_log)

    def _housekeeping(self) -> None:
        self._sync_objects()
        self._publish_truth()
        self.node.tick()

    # -- loops -------------------------------------------------------------------------------------
    def run(self) -> int:
        node = self.node
        node.status("ready")
        if node.wait_start() is None:
            return 0
        node.status("running")
        if self.args.mode == "lockstep":
            while not node.stop_requested:
                if not self.side.wait_command(answering=self.side.state_counter, timeout_s=0.05):
                    node.tick()
                    continue
                self._step()
                if self._cycle % self.truth_every == 0:
                    self._housekeeping()
        else:
            loop = PeriodicLoop(self.dt, stages=("step",), capacity=1024)
            start = time.monotonic_ns() + int(max(0.0, -node.now()) * 1e9)

            def cycle(ctx) -> None:
                if node.stop_requested:
                    loop.stop()
                    return
                # the world does not wait: after a late wake-up or an overrun, physics catches up
                # with the wall clock (at most CATCH_UP cycles at once, then it lags and says so)
                behind = node.now() - self.host.time
                n = 1 + min(CATCH_UP - 1, max(0, int(behind / self.dt) - 1))
                for _ in range(n):
                    self._step()
                    if self._cycle % self.truth_every == 0:
                        self._housekeeping()
                self.catch_up_cycles += n - 1

            stats = loop.run(cycle, start_ns=start)
            log.info(
                "simhost loop: %d cycles, %d deadline misses, %d physics cycles run to catch up, "
                "simulation %.3f s behind the wall clock at the end",
                stats.cycles,
                stats.deadline_misses,
                self.catch_up_cycles,
                node.now() - self.host.time,
            )
        self._publish_truth()
        return 0

    def close(self, state: str = "stopped", detail: str = "") -> None:
        try:
            if self.viewer is not None:
                self.viewer.close()
                log.info("viewer closed after %d syncs", self.viewer.syncs)
            self.side.close()
            self.bus.close()
        finally:
            self.node.close(state, detail)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="simhost", description=__doc__.splitlines()[0])
    p.add_argument("--run-dir", required=True)
    p.add_argument("--run-id", required=True)
    p.add_argument("--scenario", default="flat")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    add_config_argument(p)
    p.add_argument(
        "--plant",
        choices=PLANT_PROFILES,
        default=None,
        help="plant profile (default: the scenario's [plant] table, else ideal)",
    )
    p.add_argument(
        "--plant-seed", type=int, default=None, help="plant seed (default: the scenario's, else 0)"
    )
    p.add_argument(
        "--viewer",
        type=float,
        default=None,
        metavar="HZ",
        help="open MuJoCo's viewer on the world, synced HZ times a second (needs a display)",
    )
    add_session_arguments(p)
    args = p.parse_args(argv)
    # a full collection of the start-up heap would stall the world's clock
    startup = start_process("simhost", gc_policy=GcPolicy.FROZEN)
    proc = SimProcess(args)
    try:
        startup.heap_built()
        code = proc.run()
    except Exception as exc:
        traceback.print_exc()
        proc.close("failed", f"{type(exc).__name__}: {exc}")
        return 1
    proc.close()
    return code


if __name__ == "__main__":
    sys.exit(main())
