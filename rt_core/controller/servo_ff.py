"""Servo deflection feed-forward: command each joint where it has to be so that it ends up at the
IK's angle.

A position servo of stiffness kp that must deliver the torque tau stands tau / kp behind its
target. The feed-forward is the static joint torque from the model and the foot F/T sensors (the
floating-base equations of motion at rest, joint rows):

    tau = g(q) - sum_f J_f(q)^T w_f

q the estimated configuration, J_f the LOCAL Jacobian of foot f's sensor frame, w_f its measured
wrench (the feet below the sensors are in w_f already), g the gravity torques of the links between
torso and sensors. The command is q_ik + gain * tau / kp, low-passed (``filter_hz``) and bounded
per joint (``max_offset``); with ``dynamic`` the torques are those of the IK's motion (rnea with
its rates and their difference quotient). Only the legs' and pelvis' roll and yaw joints: the
ankles are the stabilizer's compliance loop, and the pitch joints moved the forward landing
error. ``gain`` < 1 because with both feet down a chain closes through the floor, which full
compensation makes as stiff as the contact. docs/control.md gives the measurements behind each
choice.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from rt_core.config import ServoFFParams, default_config
from rt_core.model.robot_model import RobotModel, servo_stiffness


class ServoDeflectionFF:
    """The joint offsets that cancel the servos' predicted deflection
    (``update`` once per cycle)."""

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
        # the F/T frames' parent joints and placements in them: a sensor wrench w (its frame) acts
        # on the joint as jMf.act(w), which rnea takes as an external force (fext)
        frames = {s: self.model.frames[f] for s, f in self.ft.items()}
        self._ft_joint = {s: int(f.parentJoint) for s, f in frames.items()}
        self._ft_placement = {s: f.placement for s, f in frames.items()}
        self._fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            self._fext.append(pin.Force.Zero())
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
        the velocity v and acceleration a (nv) of the motion, or at rest:
        tau = rnea(q, v, a) - sum_f J_f^T w_f, one rnea pass with the wrenches as external forces
        on the F/T frames' joints (J_f^T w_f = J_j^T jMf.act(w_f), J_f LOCAL)."""
        m, d, fext = self.model, self.data, self._fext
        for s, j in self._ft_joint.items():
            fext[j] = self._ft_placement[s].act(pin.Force(ft[s]))
        tau = pin.rnea(m, d, q, self.zero if v is None else v, self.zero if a is None else a, fext)[
            6:
        ].copy()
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
