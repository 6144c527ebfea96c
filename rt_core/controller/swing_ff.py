"""Single-support inertia feed-forward: on fast swings the joints are commanded ahead by their inertial torque / kp.

A position servo of stiffness kp that must accelerate its load stands tau / kp off its target. In
single support the joint torques of the IK's motion (q, v the reference configuration and rates,
a their difference quotient) follow from the floating-base equations with the stance foot's
wrench f as the only external force: with b = rnea(q, v, a) and J = [J_b J_j] the stance sole's
LOCAL Jacobian (J_b the 6 x 6 base block),

    base rows:   b_b = J_b^T f          ->  f = J_b^-T b_b
    joint rows:  tau = b_j - J_j^T f

and the feed-forward is the dynamic part only, tau_dyn = tau(q, v, a) - tau(q, 0, 0) (the static
part is the servo deflection feed-forward's business, ``rt_core.controller.servo_ff``). It
covers the swing leg's inertia and its reaction on the pelvis, which the stance hip carries. The
command is q_ik + gain * tau_dyn / kp on the legs' and pelvis' joints (not the stance ankle: its
torque is the stabilizer's ankle compliance loop) while the swing foot is in the air; the offset
decays (``t_leak``) once the foot is measured or planned on the floor.

Only on fast swings (``min_descent``: the planned swing's peak descent speed, the controller gates
it with ``plan_reference.peak_swing_descent``). Measured in lockstep (ground truth):

- exp1's 0.565 m step over the 0.2 m box descends at up to 1.6 m/s; in the last 60 ms before
  contact both hips ran ahead of their targets (the swing hip 8-12 mrad as it decelerated the
  leg, the stance hip 5 mrad and its rotation 10 mrad under the reaction), which put the foot 13 mm
  behind the IK's at contact (3.8 mm lower): once it was on the floor, the servos pushed the legs
  apart by those 13 mm, the unloaded stance foot slid 10 mm back, and the over-step landed 15.7 mm
  off. With this feed-forward (and the early-contact hold, ``rt_core.controller.foothold_correction``) it
  lands 6.6 mm off, the stance foot moves 2 mm.
- on every swing (not gated) it moved the flat walk's landings back by 0.8 mm per step (11.0 mm
  max after 12 steps against 5.7 mm) and the soak's circles drifted (60 s: 12.7 mm max against
  4.1 mm); a rigid-body prediction of 2-3 mrad on those swings is not worth what it does to the
  stance foot. On the fast swing its offsets reach 8 mrad (hip flexion) and 9 mrad (stance hip
  rotation).
- the gate, 0.5 m/s: it takes in the late box's two crossing swings (0.52, 0.81 m/s; the left
  foot's landed 8.5 mm short without, the walk's max 8.8 -> 5.3 mm) and leaves out every ordinary
  swing (0.22 m/s straight, at most 0.45 m/s on exp1's and exp2's sideways steps); at 0.4 m/s
  exp1's sideways step after the over-step came in too and exp1 went from 3.5 to 6.6 mm.
  (Measured with the servo feed-forward and the yaw-correcting foot placement on.)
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

    def update(self, q: np.ndarray, qdot: np.ndarray, swing: str | None) -> np.ndarray:
        """``q`` the IK's configuration, ``qdot`` (nv) its rates of this cycle, ``swing`` the side
        whose foot is in the air (None: both on the floor)."""
        p = self.params
        prev, self._qdot_prev = self._qdot_prev, qdot.copy()
        if not p.enabled:
            return self.offset
        if swing is None or prev is None:
            self.tau *= 0.0
            self.offset -= self.dt / p.t_leak * self.offset
            return self.offset
        a = (qdot - prev) / self.dt
        m, d = self.model, self.data
        stance = "l" if swing == "r" else "r"
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        J = pin.getFrameJacobian(m, d, self.sole[stance], pin.LOCAL)
        b = pin.rnea(m, d, q, qdot, a) - pin.rnea(m, d, q, self.zero, self.zero)
        f = np.linalg.solve(J[:, :6].T, b[:6])
        tau = b[6:] - J[:, 6:].T @ f
        if not np.isfinite(tau).all():
            return self.offset
        self.tau += self.alpha * (tau - self.tau)
        np.clip(
            p.gain * self.tau * self.inv_kp[swing], -p.max_offset, p.max_offset, out=self.offset
        )
        return self.offset
