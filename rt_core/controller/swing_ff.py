"""Single-support inertia feed-forward: on fast swings the joints are commanded ahead by their
inertial torque / kp.

A position servo of stiffness kp that must accelerate its load stands tau / kp off its target. In
single support the joint torques of the IK's motion (q, v the reference configuration and rates,
a their difference quotient) follow from the floating-base equations with the stance foot's
wrench f as the only external force: with b = rnea(q, v, a) and J = [J_b J_j] the stance sole's
LOCAL Jacobian (J_b the 6 x 6 base block),

    base rows:   b_b = J_b^T f          ->  f = J_b^-T b_b
    joint rows:  tau = b_j - J_j^T f

and the feed-forward is the dynamic part only, tau_dyn = tau(q, v, a) - tau(q, 0, 0) (the static
part is ``rt_core.controller.servo_ff``'s). The command is q_ik + gain * tau_dyn / kp on the legs'
and pelvis' joints (not the stance ankle: the stabilizer's compliance loop) while the swing foot
is in the air; the offset decays (``t_leak``) once the foot is on the floor. Only on swings whose
planned peak descent reaches ``controller.fast_swing_descent``: on every swing it made ordinary
walks drift (docs/control.md has the measurements).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from rt_core.config import SwingFFParams, default_config
from rt_core.model.robot_model import ACTUATED_JOINTS, LEG_JOINTS, RobotModel, servo_stiffness


class SwingInertiaFF:
    """Joint offsets (24) in single support; ``update`` once per cycle after the IK step."""

    def __init__(
        self, robot: RobotModel, dt: float | None = None, params: SwingFFParams | None = None
    ) -> None:
        self.params = params or default_config().controller.swing_ff
        dt = default_config().controller.period if dt is None else dt
        self.model = robot.model
        self.data = robot.model.createData()
        self.dt = dt
        inv_kp = 1.0 / servo_stiffness()
        p = self.params

        def on(name: str, swing: str) -> bool:
            if name.startswith("pelvis"):
                return p.pelvis
            joints = p.swing_joints if name[:2] == f"{swing}_" else p.stance_joints
            return name[2:] in LEG_JOINTS and name[2:] in joints

        self.inv_kp = {
            s: np.array([inv_kp[k] if on(n, s) else 0.0 for k, n in enumerate(ACTUATED_JOINTS)])
            for s in ("r", "l")
        }
        self.sole = {s: robot.frame_id(f"{s}_sole") for s in ("r", "l")}
        a = 2 * np.pi * self.params.filter_hz * dt
        self.alpha = a / (1 + a)
        self.zero = np.zeros(robot.model.nv)
        self.offset = np.zeros(len(ACTUATED_JOINTS))
        self.tau = np.zeros(len(ACTUATED_JOINTS))
        self._qdot_prev: np.ndarray | None = None

    def reset(self) -> None:
        self.offset[:] = 0.0
        self.tau[:] = 0.0
        self._qdot_prev = None

    def dynamic_torques(
        self,
        q: np.ndarray,
        qdot: np.ndarray,
        a: np.ndarray,
        swing: str,
        kinematics: pin.Data | None = None,
    ) -> np.ndarray:
        """tau_dyn (24) of the motion (q, qdot, a) with ``swing``'s foot in the air (the
        module's equations); ``kinematics``: a pinocchio Data with this q's joint Jacobians and
        the stance sole's placement already computed (the cycle's), else they are computed."""
        m, d = self.model, self.data
        stance = "l" if swing == "r" else "r"
        if kinematics is None:
            pin.computeJointJacobians(m, d, q)
            pin.updateFramePlacement(m, d, self.sole[stance])
            kinematics = d
        J = pin.getFrameJacobian(m, kinematics, self.sole[stance], pin.LOCAL)
        b = pin.rnea(m, d, q, qdot, a) - pin.rnea(m, d, q, self.zero, self.zero)
        f = np.linalg.solve(J[:, :6].T, b[:6])
        return b[6:] - J[:, 6:].T @ f

    def offsets_of(self, tau: np.ndarray, swing: str) -> np.ndarray:
        """The joint offsets (24, rad) the torques ``tau`` call for (gain, 1 / kp, bound)."""
        p = self.params
        return np.clip(p.gain * tau * self.inv_kp[swing], -p.max_offset, p.max_offset)

    def update(
        self, q: np.ndarray, qdot: np.ndarray, swing: str | None, kinematics: pin.Data | None = None
    ) -> np.ndarray:
        """``q`` the IK's configuration, ``qdot`` (nv) its rates of this cycle, ``swing`` the side
        whose foot is in the air (None: both on the floor); ``kinematics``: data on which
        ``computeJointJacobians`` and the stance sole's placement were computed for q (the IK's,
        prepared for its next cycle), else they are computed here."""
        p = self.params
        prev, self._qdot_prev = self._qdot_prev, qdot.copy()
        if not p.enabled:
            return self.offset
        if swing is None or prev is None:
            self.tau *= 0.0
            self.offset -= self.dt / p.t_leak * self.offset
            return self.offset
        tau = self.dynamic_torques(q, qdot, (qdot - prev) / self.dt, swing, kinematics)
        if not np.isfinite(tau).all():
            return self.offset
        self.tau += self.alpha * (tau - self.tau)
        np.clip(
            p.gain * self.tau * self.inv_kp[swing], -p.max_offset, p.max_offset, out=self.offset
        )
        return self.offset
