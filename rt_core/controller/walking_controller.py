"""The walking controller's cycle: estimation, stabilization, (collision avoidance,) inverse
kinematics.

One call of ``WalkingController.cycle`` is one 2 ms control cycle:

1. bus read: the sensor state (joint angles and rates, foot F/T, IMU);
2. estimation: floating base, contacts, CoM and measured ZMP (``BaseEstimator``);
3. reference: the ideal task-space reference w0(t) of the current step plan, with the foot-placement
   correction (``rt_core.controller.foothold_correction``);
4. stabilization: w0 is modified with the sensor data (``Stabilizer``);
5. RCA: distances of every collision pair on the IK's reference configuration and, when RCA is
   on, the swing foot's modified reference w1 (``rt_core.controller.rca``); with RCA off the
   distances are still computed (for telemetry and the report) but w1 = w0;
6. IK: RMRC integrates the reference configuration; its joint angles, plus the servos' predicted
   deflection under load (``rt_core.controller.servo_ff``) and, on fast swings, under the motion's
   inertia (``rt_core.controller.swing_ff``), and its rates are the command, with the plan's joint
   reference for the next ``horizon`` s (``rt_core.controller.horizon``), which the servos play
   while no newer command arrives. After skipped cycles the IK goes on from where that horizon
   took the servos.

Any non-finite sensor value or IK result switches the command to MODE_HOLD (servos hold their
last targets) and is counted, so a bad reading never reaches the actuators.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pinocchio as pin

from rt_core.config import ControllerParams, default_config
from rt_core.controller.estimator import BaseEstimate, BaseEstimator
from rt_core.controller.foothold_correction import FootholdCorrection
from rt_core.controller.horizon import CommandHorizon, Now
from rt_core.controller.plan_reference import peak_swing_descent
from rt_core.controller.rca import ReactiveCollisionAvoidance
from rt_core.controller.reference import ReferenceSample
from rt_core.controller.servo_ff import ServoDeflectionFF
from rt_core.controller.stabilizer import Stabilizer
from rt_core.controller.swing_ff import SwingInertiaFF
from rt_core.model.ik import RMRC
from rt_core.model.posture import nominal_joints
from rt_core.model.robot_model import RobotModel

MODE_OFF, MODE_POSITION, MODE_HOLD = 0, 1, 2
STAGES = ("bus_read", "estimation", "reference", "stabilizer", "rca", "ik")
#: the cycle's stages one by one (``stage_detail_s``; ``lola bench loop``): STAGES' reference is
#: reference + footholds, its ik is ik + feedforward (the servo and swing feed-forwards)
DETAIL_STAGES = (
    "check",
    "estimation",
    "reference",
    "footholds",
    "stabilizer",
    "rca",
    "ik",
    "feedforward",
)


class ReferenceSource(Protocol):
    def __call__(self, t: float) -> ReferenceSample: ...


@dataclass
class Command:
    q: np.ndarray
    qd: np.ndarray
    mode: int
    #: joint targets (n x 24) at horizon_dt, 2 horizon_dt, ... after this cycle's (none: 0 rows)
    horizon: np.ndarray | None = None
    horizon_dt: float = 0.0


@dataclass
class WalkingController:
    robot: RobotModel
    reference: ReferenceSource
    params: ControllerParams = field(default_factory=lambda: default_config().controller)

    def __post_init__(self) -> None:
        p = self.params
        self.ik = RMRC(self.robot, p.ik)
        self.ik.set_nominal_posture(nominal_joints())
        self.estimator = BaseEstimator(self.robot, dt=p.period, params=p.estimator)
        self.stabilizer = Stabilizer(dt=p.period, params=p.stabilizer)
        self.footholds = FootholdCorrection(params=p.footholds)
        self.rca = ReactiveCollisionAvoidance(self.robot, p.rca)
        self.servo_ff = ServoDeflectionFF(self.robot, dt=p.period, params=p.servo_ff)
        self.swing_ff = SwingInertiaFF(self.robot, dt=p.period, params=p.swing_ff)
        self.horizon = (
            CommandHorizon(self.robot, p, self.reference)
            if p.horizon > 0 and hasattr(self.reference, "peek")
            else None
        )
        self._horizon_played = False  # the last command's horizon may have been played since
        self.horizon_resyncs = 0  # gaps after which the IK went on along the horizon
        self.stage_s = np.zeros(len(STAGES))
        self.stage_detail_s = np.zeros(len(DETAIL_STAGES))
        self.bad_inputs = 0
        self.last_estimate: BaseEstimate | None = None
        self._t_estimate: float | None = None
        self.last_reference: ReferenceSample | None = None
        self._hold_q: np.ndarray | None = None
        self.last_command: Command | None = None  # what the last cycle returned (telemetry)
        # (a plan, its swing's peak descent speed)
        self._descent: tuple[object, float] = (None, 0.0)
        # set by the collision avoidance (RCA) when it runs; neutral values without it
        self.e_F = np.zeros(6)  # w1_F - w0_F of the swing foot
        self.min_obstacle_distance = np.inf
        self.min_self_distance = np.inf
        self.active_pairs = 0

    def set_obstacles(self, obstacles: dict) -> None:
        """The obstacle set as SSVs by id (world frame); replaces the previous set."""
        self.rca.set_obstacles(obstacles)

    def update_obstacle(self, obstacle_id: str, ssvs: list | None) -> None:
        """Add or move one obstacle (SSVs in the world frame), or remove it (``ssvs`` None)."""
        self.rca.update_obstacle(obstacle_id, ssvs)

    def start(self, q0: np.ndarray) -> None:
        """Begin from the configuration the robot stands in (pinocchio convention)."""
        self.ik.q = q0.copy()
        self.estimator.initialize(q0)
        self.stabilizer.reset()
        self.servo_ff.reset()
        self.swing_ff.reset()
        self._hold_q = q0[7:].copy()
        self._t_estimate = None  # time of the last estimate (skipped cycles make gaps)
        if self.horizon is not None:
            self.horizon.reset(q0)
        self._horizon_played = False

    def commands_held(self) -> None:
        """The servos were sent hold commands (the loop's own, e.g. without sensor state): after
        the gap the IK goes on from where it stopped, not along the last horizon."""
        self._horizon_played = False

    def _follow_horizon(self, t_last: float, elapsed: float) -> None:
        """After ``elapsed`` s since the last cycle (at ``t_last``) the servos played the last
        command's horizon for the cycles in between: move the IK's configuration by the
        shadow's motion over them (up to the horizon's end)."""
        skipped = int(round(elapsed / self.params.period)) - 1
        if skipped <= 0 or self.horizon is None or not self._horizon_played:
            return
        t_cmd = t_last + self.params.period
        dq = self.horizon.motion(t_cmd, t_cmd + skipped * self.params.period)
        self.ik.q = pin.integrate(self.robot.model, self.ik.q, dq)
        self.horizon_resyncs += 1

    def cycle(
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        ft: dict[str, np.ndarray],
        imu_quat: np.ndarray,
        gyro: np.ndarray,
    ) -> Command:
        cmd = self.last_command = self._cycle(t, q, qd, ft, imu_quat, gyro)
        return cmd

    def _cycle(
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        ft: dict[str, np.ndarray],
        imu_quat: np.ndarray,
        gyro: np.ndarray,
    ) -> Command:
        clock = time.perf_counter
        t0 = clock()
        # one sum is finite iff every term is (or it overflowed: a reading of 1e308 is bad too)
        inputs_ok = math.isfinite(
            float(q.sum() + qd.sum() + imu_quat.sum() + gyro.sum() + ft["r"].sum() + ft["l"].sum())
        )
        t1 = clock()
        if not inputs_ok:
            self.bad_inputs += 1
            self._horizon_played = False
            return Command(self._hold_q, np.zeros_like(self._hold_q), MODE_HOLD)
        elapsed = None if self._t_estimate is None else t - self._t_estimate
        if elapsed is not None:
            self._follow_horizon(self._t_estimate, elapsed)
        est = self.estimator.update(q, qd, ft, imu_quat, gyro, elapsed=elapsed)
        self._t_estimate = t
        t2 = clock()
        ref = self.reference(t)
        t2r = clock()
        if ref.plan is not None and ref.plan is not self._descent[0]:  # once per plan (50 us)
            self._descent = (ref.plan, peak_swing_descent(ref.plan))
        descent = self._descent[1] if ref.plan is not None else 0.0
        planned = ref.targets  # w0, before the foothold correction
        ref = self.footholds.apply(
            t, ref, ref.plan, est.sole_pos, est.sole_rot, est.contact, descent
        )
        t3 = clock()
        # the stabilizer compares the estimate with the references: in the references' frame
        mod = self.stabilizer.apply(
            ref.targets, ref.zmp, ref.support, self.footholds.to_reference_frame(est), ft
        )
        t4 = clock()
        mod = self.rca.apply(
            t, ref.plan, ref.swing, mod, self.ik, self.footholds.world_to_reference()
        )
        rca = self.rca
        self.e_F = rca.state.e
        self.min_obstacle_distance, self.min_self_distance = rca.min_obstacle, rca.min_self
        self.active_pairs = rca.active_pairs
        t5 = clock()
        q_prev = self.ik.q
        qdot = self.ik.step(mod)
        t5i = clock()
        # the servos' deflection under load, fed forward
        # (the IK's q is where the joints should end up)
        q_cmd = self.ik.q[7:] + self.servo_ff.update(est.q, ft, qdot)
        # the inertia feed-forward: fast swings only, while the swing foot is in the air
        swing = ref.swing if ref.support != "double" else None
        if swing is not None and (est.contact[swing] or descent < self.swing_ff.params.min_descent):
            swing = None
        if swing is not None and self.swing_ff.params.enabled:
            # the next cycle's kinematics now (the RCA and the IK use them as they are): the
            # swing feed-forward reads its stance sole's Jacobian from them
            self.ik.prepare()
            q_cmd = q_cmd + self.swing_ff.update(self.ik.q, qdot, swing, self.ik.data)
        else:
            q_cmd = q_cmd + self.swing_ff.update(self.ik.q, qdot, swing)
        ok = math.isfinite(float(q_cmd.sum() + qdot.sum()))
        horizon = None
        if ok and self.horizon is not None:
            now = Now(self.ik.q, qdot, self.swing_ff.offset, planned, mod)
            horizon = self.horizon.update(t, q_cmd, now)
        t6 = clock()
        self.stage_s[:] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)
        self.stage_detail_s[:] = (
            t1 - t0,
            t2 - t1,
            t2r - t2,
            t3 - t2r,
            t4 - t3,
            t5 - t4,
            t5i - t5,
            t6 - t5i,
        )
        self.last_estimate, self.last_reference = est, ref
        if not ok:
            self.bad_inputs += 1
            self.ik.q = q_prev
            self._horizon_played = False
            return Command(self._hold_q, np.zeros_like(self._hold_q), MODE_HOLD)
        self._hold_q = q_cmd
        self._horizon_played = horizon is not None and len(horizon) > 0
        h = self.horizon.h if horizon is not None else 0.0
        return Command(self._hold_q, qdot[6:].copy(), MODE_POSITION, horizon, h)
