"""Resolved motion rate control (RMRC) with a weighted pseudoinverse, the paper's eq. (7)-(8).

    qdot = J_w# wdot_c - (E - J_w# J_w) y,      J_w# = W^-1 J_w^T (J_w W^-1 J_w^T + lambda^2 E)^-1

Task vector w (m = 18), in this order:
    w = [CoM position (3), torso orientation (3), right sole pose (6), left sole pose (6)]
with each sole pose as (position, orientation). Velocities of orientations are angular
velocities in the world frame; orientation errors are log3(R_ref R^T) (world frame).

wdot_c = wdot_ref + K (w_ref - w(q)) closes the loop on the IK's own kinematic model, so that
integration drift does not accumulate (the IK integrates its own reference configuration q_ref,
which is sent to the servos; sensors act through the stabilizer, which modifies w_ref).

n = 30 (6 floating-base + 24 joint rates). The toes and the head are not used by the tasks (their
Jacobian columns are zeroed); the null-space gradient y drives them, the pelvis and the arms to a
nominal posture, ``y_i = k_post (q_i - q_nominal,i)``. ``lambda`` is a small damping that keeps the
solution bounded near stretched-knee singularities. Joint rates are clamped to the servos' speed
limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from rt_core.config import IKParams, default_config
from rt_core.model.robot_model import ACTUATED_JOINTS, RobotModel, joint_speed_limits

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TASK_DIM = 18
SLICE_COM, SLICE_TORSO = slice(0, 3), slice(3, 6)
SLICE_FOOT = {"r": slice(6, 12), "l": slice(12, 18)}


@dataclass
class TaskTargets:
    """The task vector's reference at one instant: positions, rotations, rates (world frame)."""

    com: np.ndarray
    com_vel: np.ndarray
    torso_rot: np.ndarray
    torso_omega: np.ndarray
    foot_pos: dict[str, np.ndarray]
    foot_rot: dict[str, np.ndarray]
    foot_vel: dict[str, np.ndarray]  # linear
    foot_omega: dict[str, np.ndarray]


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return pin.rpy.rpyToMatrix(float(rpy[0]), float(rpy[1]), float(rpy[2]))


def rpy_rate_to_omega(rpy: np.ndarray, rpy_rate: np.ndarray) -> np.ndarray:
    """World angular velocity of R = Rz(y) Ry(p) Rx(r):
    omega = rdot Rz Ry e_x + pdot Rz e_y + ydot e_z."""
    r, p, y = rpy
    cy, sy, cp, sp = np.cos(y), np.sin(y), np.cos(p), np.sin(p)
    E = np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])
    return E @ rpy_rate


@dataclass
class RMRC:
    """The IK integrator: holds its reference configuration q and advances it cycle by cycle."""

    robot: RobotModel
    params: IKParams = field(default_factory=lambda: default_config().controller.ik)

    def __post_init__(self) -> None:
        m = self.robot.model
        self.data = m.createData()
        self.nv = m.nv
        self.fid = {s: self.robot.frame_id(f"{s}_sole") for s in ("r", "l")}
        self.torso_fid = self.robot.frame_id("torso")
        self._task_frames = (self.torso_fid, *self.fid.values())
        w = np.ones(self.nv)
        w[:6] = self.params.weight_base
        self.free_cols = np.zeros(self.nv, dtype=bool)  # joints left to the null space only
        self.nominal = np.zeros(len(ACTUATED_JOINTS))
        self.posture_mask = np.zeros(self.nv)
        for i, name in enumerate(ACTUATED_JOINTS):
            v = self.robot.joint_v_index(name)
            if name.startswith("pelvis"):
                w[v] = self.params.weight_pelvis
                self.posture_mask[v] = 1.0
            elif "shoulder" in name or "elbow" in name:
                w[v] = self.params.weight_arm
                self.posture_mask[v] = 1.0
            elif "toe" in name or name.startswith("head"):
                self.free_cols[v] = True
                self.posture_mask[v] = 1.0
            else:
                w[v] = self.params.weight_leg
        self.w_inv = 1.0 / w
        self.lower, self.upper = m.lowerPositionLimit, m.upperPositionLimit
        p = self.params
        self.rate_limit = (
            np.full(len(ACTUATED_JOINTS), p.max_joint_rate)
            if p.max_joint_rate is not None
            else p.speed_fraction * joint_speed_limits()
        )
        self.J = np.zeros((TASK_DIM, self.nv))
        self.q = self.robot.neutral()

    def set_nominal_posture(self, q_joints: np.ndarray) -> None:
        """Joint angles (24) that the redundant joints (pelvis, arms, toes, head) are pulled to."""
        self.nominal = np.asarray(q_joints, dtype=float).copy()

    def task_values(self, q: np.ndarray | None = None) -> dict:
        """Current task quantities of configuration q (default: the reference configuration)."""
        q = self.q if q is None else q
        m, d = self.robot.model, self.data
        pin.framesForwardKinematics(m, d, q)
        com = pin.centerOfMass(m, d, q, False)
        return {
            "com": com.copy(),
            "torso_rot": d.oMf[self.torso_fid].rotation.copy(),
            "foot_pos": {s: d.oMf[f].translation.copy() for s, f in self.fid.items()},
            "foot_rot": {s: d.oMf[f].rotation.copy() for s, f in self.fid.items()},
        }

    def prepare(self) -> None:
        """Kinematics of the reference configuration q: joint Jacobians (``data.J``, also what the
        distance engine reads), frame placements, the task Jacobian ``J`` (18 x nv) and
        ``A = J W^-1 J^T + lambda^2 E``. Once per q: a second call for the same q (the same array)
        does nothing (``step`` and the RCA call it; the controller calls it right after the step,
        so that the swing feed-forward reads these Jacobians)."""
        if getattr(self, "_prepared_for", None) is self.q:
            return
        m, d, q, p = self.robot.model, self.data, self.q, self.params
        pin.computeJointJacobians(m, d, q)
        for f in self._task_frames:  # the frames the tasks read (the model has many more)
            pin.updateFramePlacement(m, d, f)
        J = self.J
        # from the kinematics just computed (the q variants run them twice more); the CoM too
        J[SLICE_COM] = pin.jacobianCenterOfMass(m, d, False)
        self.com = d.com[0].copy()
        J[SLICE_TORSO] = pin.getFrameJacobian(m, d, self.torso_fid, LWA)[3:]
        for s, sl in SLICE_FOOT.items():
            J[sl] = pin.getFrameJacobian(m, d, self.fid[s], LWA)
        J[:, self.free_cols] = 0.0
        self.JWi = J * self.w_inv  # J W^-1
        A = self.JWi @ J.T
        A.flat[:: TASK_DIM + 1] += p.damping**2
        self.A = A
        self._prepared_for = q

    def pinv_transpose_times(self, g: np.ndarray) -> np.ndarray:
        """(J_w#)^T g = A^-1 J W^-1 g for a joint-space vector g (nv): its task-space image (18)."""
        return np.linalg.solve(self.A, self.JWi @ g)

    def step(self, ref: TaskTargets, wdot_extra: np.ndarray | None = None) -> np.ndarray:
        """Advance q by one cycle toward ``ref``; ``wdot_extra`` (18) is added to the task velocity
        (the RCA's modification enters here). Returns the joint rates used (nv)."""
        if getattr(self, "_prepared_for", None) is not self.q:
            self.prepare()
        m, d, q, p, J = self.robot.model, self.data, self.q, self.params, self.J
        err = np.empty(TASK_DIM)
        vel = np.empty(TASK_DIM)
        err[SLICE_COM] = ref.com - self.com
        vel[SLICE_COM] = ref.com_vel
        err[SLICE_TORSO] = pin.log3(ref.torso_rot @ d.oMf[self.torso_fid].rotation.T)
        vel[SLICE_TORSO] = ref.torso_omega
        for s, sl in SLICE_FOOT.items():
            M = d.oMf[self.fid[s]]
            err[sl.start : sl.start + 3] = ref.foot_pos[s] - M.translation
            err[sl.start + 3 : sl.stop] = pin.log3(ref.foot_rot[s] @ M.rotation.T)
            vel[sl.start : sl.start + 3] = ref.foot_vel[s]
            vel[sl.start + 3 : sl.stop] = ref.foot_omega[s]
        wdot = vel + p.gain * err
        if wdot_extra is not None:
            wdot += wdot_extra
        y = np.zeros(self.nv)
        y[6:] = p.posture_gain * self.posture_mask[6:] * (q[7:] - self.nominal)
        # J# wdot - (E - J# J) y = J# (wdot + J y) - y, with J# = W^-1 J^T A^-1: one solve
        qdot = self.JWi.T @ np.linalg.solve(self.A, wdot + J @ y) - y
        np.clip(qdot[6:], -self.rate_limit, self.rate_limit, out=qdot[6:])
        q_next = pin.integrate(m, q, qdot * p.dt)
        q_next[7:] = np.clip(q_next[7:], self.lower[7:], self.upper[7:])
        self.q = q_next
        self.last_error = err
        return qdot
