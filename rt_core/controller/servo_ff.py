"""Servo deflection feed-forward: command each joint where it has to be so that it ends up at the IK's angle.

The joints are position servos of finite stiffness: in steady state a servo that must deliver the
torque tau stands tau / kp behind its target (kp from ``robot_model.servo_stiffness``). Measured
on the flat walk (lockstep, ground truth): the stance knee carries about 100 N m and the stance
hip adduction about 50 N m in single support, i.e. 7 and 3 mrad of deflection; through the legs
that moved the swing foot against the stance foot by 3 mm inward (y) and 1.5 mm down at touchdown,
so every foot landed about 3 mm inside its foothold and 70-90 ms early. (Not fixed here: exp1's
over-step contacts the floor early at 0.5 m/s, which unloads the stance foot, and it slides 8-13 mm
back; see docs/control.md.)

The feed-forward is the static joint torque the servos must produce, from the model and the foot
F/T sensors (the floating-base equations of motion at rest, joint rows):

    tau = g(q) - sum_f J_f(q)^T w_f

with q the estimated configuration (measured joints, IMU orientation), J_f the LOCAL frame
Jacobian of foot f's sensor frame (at the ankle) and w_f its measured wrench (the load on the
foot, sensor frame), and g the joints' gravity torques of the links between the torso and the
sensors: the foot and toe below a sensor (1.8 kg) are in w_f already, for the stance foot as its
weight and for the swing foot as its weight and inertia, so both feet's wrenches always count.
The command is q_ik + gain * tau / kp. Against MuJoCo's actuator forces on the flat walk the
prediction is within 2-3 % for the stance leg (rms error 5-7 N m for the knees against 50-70 N m
rms; the swing leg's residual is its inertia).

Which joints, and how much (measured in lockstep, exp1 and the 13-step flat walk):
- only the roll and yaw joints of the legs and pelvis (hip adduction, hip rotation, pelvis
  adduction): their deflection is what put the feet 3 mm inside their footholds. Compensating the
  pitch joints (hip flexion, knee) too halved the lateral error as well but moved the forward one:
  the flat walk's touchdown error went to 7.1 / 3.8 mm (max / mean) against 2.7 / 1.9 mm with the
  roll joints only. The ankles are left out: their torque is the stabilizer's ankle compliance
  loop (``rt_core.controller.stabilizer``), which a stiffer ankle would make faster than it was tuned for;
- ``gain`` 0.5: with both feet on the floor a chain closes through the floor, and compensating
  the servos' compliance fully makes that chain as stiff as the contact (a loop gain of about
  kp / (kp + k_floor)); at 0.9 (hip, knee, pelvis joints) exp1 diverged within two steps;
- a first-order low-pass (``filter_hz``) on tau, so that an impact's force spike does not jerk the
  command within one cycle; ``max_offset`` bounds each joint's offset.

On by default (``ControllerParams.servo_ff.enabled``). It was off for a while: on the soak
scenario's circles (lockstep, the first 150 s, 149 steps) the touchdown error grew step after
step with it, mean 1.6, 3.1, 6.1, 10.1, 18.8 mm per 30 steps (max 35 mm), against a steady
3.1-3.3 mm without it. The cause was not here (its torques match MuJoCo's actuator forces on the
turning walk too: stance hip adduction -49.0 against -48.7 N m, rms error 0.3 N m, hip rotation
within 0.5 N m; there is no frame error for turned feet, the torques are joint-space and the
Jacobian and wrench both the sensor frame's) but in the foot placement: the stance feet creep
2-3 mrad in yaw per stance in the simulator (right foot +, left foot -), the foothold correction
corrected only the position, and on the circles with the feed-forward the creeps did not cancel
(+0.45 mrad per step net, against +0.04 without): the real walk turned 58 mrad away from the
IK's, each foot landed delta * |foothold - stance| off and the correction's offset hit its 50 mm
bound. The estimator was right throughout (true - estimated stance foot within 1-2 mm and
0.02 mrad). Since the foothold correction turns the references too (``rt_core.controller.foothold_correction``)
the soak's 150 s land within 1.4 / 1.3 mm (max / mean) with the feed-forward and 3.1 / 2.9 mm
without it; flat 3.0 / 2.0 mm, exp2 2.3 / 1.6 mm, exp1 15.7 / 7.7 mm, late box 8.8 / 2.2 mm
(docs/control.md has the table with and without).

With ``dynamic`` the torques are those of the IK's motion (rnea with its joint rates and their
difference quotient), which adds the swing leg's inertia; for the roll joints it is small.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from rt_core.config import ServoFFParams, default_config
from rt_core.model.robot_model import RobotModel, servo_stiffness


class ServoDeflectionFF:
    """The joint offsets that cancel the servos' predicted deflection (``update`` once per cycle)."""

    def __init__(
        self, robot: RobotModel, dt: float | None = None, params: ServoFFParams | None = None
    ) -> None:
        self.robot = robot
        self.params = params or default_config().controller.servo_ff
        dt = default_config().controller.period if dt is None else dt
        # the model without the masses below the F/T sensors (their load is in the measured wrench)
        self.model = robot.model.copy()
        for s in ("r", "l"):
            for j in (f"{s}_ankle_flex", f"{s}_toe_flex"):
                self.model.inertias[self.model.getJointId(j)] = pin.Inertia.Zero()
        self.data = self.model.createData()
        self.ft = {s: robot.frame_id(f"{s}_ft") for s in ("r", "l")}
        from rt_core.model.robot_model import ACTUATED_JOINTS

        mask = np.array(
            [any(k in n for k in self.params.joints) for n in ACTUATED_JOINTS], dtype=float
        )
        self.inv_kp = mask / servo_stiffness()
        self.zero = np.zeros(robot.model.nv)
        a = 2 * np.pi * self.params.filter_hz * dt
        self.alpha = a / (1 + a)
        self.dt = dt
        self._qdot_prev = None
        self.tau = None  # filtered joint torques (24)
        self.offset = np.zeros(len(self.inv_kp))

    def reset(self) -> None:
        self.tau = None
        self._qdot_prev = None
        self.offset[:] = 0.0

    def torques(
        self,
        q: np.ndarray,
        ft: dict[str, np.ndarray],
        v: np.ndarray | None = None,
        a: np.ndarray | None = None,
    ) -> np.ndarray:
        """Joint torques (24) at configuration q (pinocchio, full) under the feet's wrenches, with
        the velocity v and acceleration a (nv) of the motion, or at rest."""
        m, d = self.model, self.data
        tau = pin.rnea(m, d, q, self.zero if v is None else v, self.zero if a is None else a)[
            6:
        ].copy()
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        for fid, s in zip(self.ft.values(), self.ft):
            J = pin.getFrameJacobian(m, d, fid, pin.LOCAL)
            tau -= (J.T @ ft[s])[6:]
        return tau

    def update(
        self, q: np.ndarray, ft: dict[str, np.ndarray], qdot: np.ndarray | None = None
    ) -> np.ndarray:
        """The joint offsets (24, rad) to add to the IK's joint angles this cycle; ``qdot`` (nv) the
        IK's rates of this cycle (their difference to the last cycle's is the acceleration)."""
        p = self.params
        if not p.enabled:
            return self.offset
        v = a = None
        if p.dynamic and qdot is not None:
            v = qdot
            a = self.zero if self._qdot_prev is None else (qdot - self._qdot_prev) / self.dt
        tau = self.torques(q, ft, v, a)
        if not np.isfinite(
            tau
        ).all():  # a bad reading or IK step: keep the last offsets, not a poisoned filter
            return self.offset
        if v is not None:
            self._qdot_prev = qdot.copy()
        if self.tau is None:
            self.tau = tau
        else:
            self.tau += self.alpha * (tau - self.tau)
        np.clip(p.gain * self.tau * self.inv_kp, -p.max_offset, p.max_offset, out=self.offset)
        return self.offset
