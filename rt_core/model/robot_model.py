"""The Lola-like robot's kinematic model (pinocchio) and the name and ordering conventions shared by
all processes.

Both MuJoCo and pinocchio load the same MJCF file (``rt_core/model/lola.xml``). They order the 24
actuated joints identically (depth-first over the body tree: pelvis, right leg, left leg, right arm,
left arm, head). Their free-flyer conventions differ only in the quaternion order:

    MuJoCo qpos[3:7] = (w, x, y, z),    pinocchio q[3:7] = (x, y, z, w).

pinocchio's MJCF parser gives the free flyer position limits of +-1.01 (translation included);
they are replaced here by +-inf for the translation and +-1 for the quaternion.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from rt_core.model.spec import JOINTS
from rt_core.model.ssv_model import MODEL_DIR, SSV, SSVModel, load_ssv_model

MJCF_FILE = MODEL_DIR / "lola.xml"
SSV_FILE = MODEL_DIR / "lola_ssv.toml"

LEG_JOINTS = ("hip_rot", "hip_add", "hip_flex", "knee", "ankle_add", "ankle_flex", "toe_flex")
ARM_JOINTS = ("shoulder_flex", "shoulder_add", "elbow")
ACTUATED_JOINTS: tuple[str, ...] = (
    ("pelvis_rot", "pelvis_add")
    + tuple(f"r_{j}" for j in LEG_JOINTS)
    + tuple(f"l_{j}" for j in LEG_JOINTS)
    + tuple(f"r_{j}" for j in ARM_JOINTS)
    + tuple(f"l_{j}" for j in ARM_JOINTS)
    + ("head_pan", "head_tilt")
)
N_ACTUATED = len(ACTUATED_JOINTS)  # 24
SIDES = ("r", "l")


def joint_speed_limits() -> np.ndarray:
    """Servo speed limit (rad/s) of each actuated joint, in ACTUATED_JOINTS order, from the model's
    joint table (``rt_core.model.build_mjcf.JOINTS``; the parameter sheet's 4-9 rad/s). One source
    for the simulator's servo emulation and the IK's rate limits."""

    def base(name: str) -> str:
        b = name[2:] if name[:2] in ("r_", "l_") else name
        return {"toe_flex": "toe"}.get(b, b)

    return np.array([JOINTS[base(n)].speed for n in ACTUATED_JOINTS])


def _joint_spec(name: str):
    b = name[2:] if name[:2] in ("r_", "l_") else name
    return JOINTS[{"toe_flex": "toe"}.get(b, b)]


def servo_stiffness() -> np.ndarray:
    """Position gain kp (N m/rad) of each actuated joint's servo, in ACTUATED_JOINTS order, from the
    model's joint table (``rt_core.model.build_mjcf.JOINTS``): the gains the servos are configured
    with, which the controller needs to predict their deflection under load
    (``rt_core.controller.servo_ff``)."""
    return np.array([_joint_spec(n).kp for n in ACTUATED_JOINTS])


def mujoco_to_pin_q(qpos: np.ndarray) -> np.ndarray:
    """MuJoCo qpos (pos, quat wxyz, joints) -> pinocchio q (pos, quat xyzw, joints)."""
    q = np.array(qpos, dtype=float, copy=True)
    q[3:7] = qpos[[4, 5, 6, 3]]
    return q


def pin_to_mujoco_q(q: np.ndarray) -> np.ndarray:
    """pinocchio q (pos, quat xyzw, joints) -> MuJoCo qpos (pos, quat wxyz, joints)."""
    qpos = np.array(q, dtype=float, copy=True)
    qpos[3:7] = q[[6, 3, 4, 5]]
    return qpos


@dataclass
class RobotModel:
    """pinocchio model of the robot plus its SSV collision model and the body tree."""

    model: pin.Model
    ssv: SSVModel
    mjcf_path: Path

    @classmethod
    def load(cls, mjcf_path: str | Path = MJCF_FILE, ssv_path: str | Path = SSV_FILE) -> RobotModel:
        model = pin.buildModelFromMJCF(str(mjcf_path))
        ff = model.joints[model.getJointId("root")]
        lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
        lo[ff.idx_q : ff.idx_q + 3], hi[ff.idx_q : ff.idx_q + 3] = -np.inf, np.inf
        lo[ff.idx_q + 3 : ff.idx_q + 7], hi[ff.idx_q + 3 : ff.idx_q + 7] = -1.0, 1.0
        model.lowerPositionLimit, model.upperPositionLimit = lo, hi
        names = [model.names[i] for i in range(2, model.njoints)]
        if tuple(names) != ACTUATED_JOINTS:
            raise ValueError(f"{mjcf_path}: joint order {names} differs from {ACTUATED_JOINTS}")
        parent_of = _body_parents(model)
        ssv = load_ssv_model(ssv_path, parent_of=parent_of)
        return cls(model=model, ssv=ssv, mjcf_path=Path(mjcf_path))

    # -- structure ----------------------------------------------------------------------------
    @cached_property
    def body_parent(self) -> dict[str, str | None]:
        return _body_parents(self.model)

    def frame_id(self, name: str) -> int:
        fid = self.model.getFrameId(name)
        if fid >= self.model.nframes:
            raise KeyError(f"no frame {name!r} in the robot model")
        return fid

    def joint_q_index(self, name: str) -> int:
        """Index of an actuated joint's angle in the configuration vector q."""
        return self.model.joints[self.model.getJointId(name)].idx_q

    def joint_v_index(self, name: str) -> int:
        """Index of an actuated joint's rate in the velocity vector v."""
        return self.model.joints[self.model.getJointId(name)].idx_v

    @property
    def mass(self) -> float:
        return float(sum(i.mass for i in self.model.inertias))

    @property
    def joint_lower(self) -> np.ndarray:
        """Lower limits of the 24 actuated joints (rad), in ACTUATED_JOINTS order."""
        return self.model.lowerPositionLimit[7:].copy()

    @property
    def joint_upper(self) -> np.ndarray:
        return self.model.upperPositionLimit[7:].copy()

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def world_ssvs(self, data: pin.Data) -> list[SSV]:
        """Every SSV element of the robot in world coordinates; ``data.oMf`` must be up to date."""
        out: list[SSV] = []
        for name, seg in self.ssv.segments.items():
            M = data.oMf[self.frame_id(name)]
            out.extend(s.transformed(M.rotation, M.translation) for s in seg.ssvs)
        return out

    def standing_height(self) -> float:
        """Top of the collision model above the soles in the zero pose (m)."""
        q = self.neutral()
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        sole_z = data.oMf[self.frame_id("r_sole")].translation[2]
        top = max(float(np.max(s.points[:, 2]) + s.radius) for s in self.world_ssvs(data))
        return top - sole_z


def _body_parents(model: pin.Model) -> dict[str, str | None]:
    """Each BODY frame's parent body, following the joint tree (the root body has parent None)."""
    body_of_joint: dict[int, str] = {}
    for f in model.frames:
        if f.type == pin.FrameType.BODY:
            body_of_joint.setdefault(f.parentJoint, f.name)
    parents: dict[str, str | None] = {}
    for f in model.frames:
        if f.type != pin.FrameType.BODY:
            continue
        j = f.parentJoint
        # a fixed body merged into its joint's body: not our case
        if body_of_joint.get(j) != f.name:
            parents[f.name] = body_of_joint[j]
            continue
        pj = model.parents[j]
        parents[f.name] = body_of_joint.get(pj) if pj > 0 else None
    return parents
