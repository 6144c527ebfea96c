"""The robot's nominal posture and the standing configuration the walk starts and ends in."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rt_core.config import default_config
from rt_core.model.ik import RMRC, TaskTargets
from rt_core.model.robot_model import ACTUATED_JOINTS, RobotModel

#: nominal angles (rad) of the redundant joints, right side; the left side follows by the mirror
#: rule of the model (left axes negated: pitch angles change sign, roll and yaw keep theirs)
NOMINAL_RIGHT = {"shoulder_flex": 0.0, "shoulder_add": -0.12, "elbow": -0.35}
PITCH = {"hip_flex", "knee", "ankle_flex", "toe_flex", "shoulder_flex", "elbow"}


def mirrored(name: str, right_value: float) -> float:
    """Angle of the left joint that mirrors ``right_value`` of the right one (pitch: negated)."""
    base = name[2:]
    return -right_value if base in PITCH else right_value


def nominal_joints() -> np.ndarray:
    q = np.zeros(len(ACTUATED_JOINTS))
    for i, n in enumerate(ACTUATED_JOINTS):
        if n[:2] in ("r_", "l_") and n[2:] in NOMINAL_RIGHT:
            v = NOMINAL_RIGHT[n[2:]]
            q[i] = v if n.startswith("r_") else mirrored(n, v)
    return q


def standing_targets(com_height: float, width: float, com_x: float = 0.0) -> TaskTargets:
    eye, zero = np.eye(3), np.zeros(3)
    return TaskTargets(
        com=np.array([com_x, 0.0, com_height]),
        com_vel=zero,
        torso_rot=eye,
        torso_omega=zero,
        foot_pos={"r": np.array([0.0, -width / 2, 0.0]), "l": np.array([0.0, width / 2, 0.0])},
        foot_rot={"r": eye, "l": eye},
        foot_vel={"r": zero, "l": zero},
        foot_omega={"r": zero, "l": zero},
    )


def standing_configuration(
    robot: RobotModel,
    com_height: float | None = None,
    width: float = 0.22,
    com_x: float = 0.0,
    tol: float = 1e-10,
) -> np.ndarray:
    """Configuration q (pinocchio) with both soles flat at (0, +-width/2, 0), the torso upright and
    the CoM at (com_x, 0, com_height), found by iterating the RMRC to convergence."""
    nominal = default_config().controller.ik
    com_height = default_config().robot.com_height if com_height is None else com_height
    # a stiff, lightly damped solver run to convergence (not the walking IK's tracking gains)
    params = replace(nominal, gain=1.0 / nominal.dt * 0.5, damping=1e-6, max_joint_rate=1e3)
    ik = RMRC(robot, params)
    ik.set_nominal_posture(nominal_joints())
    q = robot.neutral()
    q[7:] = nominal_joints()
    for name, v in (("hip_flex", -0.3), ("knee", 0.6), ("ankle_flex", -0.3)):
        q[robot.joint_q_index(f"r_{name}")] = v
        q[robot.joint_q_index(f"l_{name}")] = mirrored(f"l_{name}", v)
    q[2] = 1.0
    ik.q = q
    ref = standing_targets(com_height, width, com_x)
    for _ in range(500):
        ik.step(ref)
        if np.max(np.abs(ik.last_error)) < tol:
            break
    else:
        raise RuntimeError(
            f"standing configuration did not converge (error {np.max(np.abs(ik.last_error)):.2e})"
        )
    return ik.q.copy()
