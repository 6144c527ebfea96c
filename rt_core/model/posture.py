"""The robot's nominal posture and the standing configuration the walk starts and ends in."""

from __future__ import annotations

import numpy as np

from rt_core.model.ik import RMRC, IKParams, TaskTargets
from rt_core.model.robot_model import ACTUATED_JOINTS, RobotModel

#: the walking CoM height above the floor (m). 1.0 m left the legs too stretched for crossing an
#: obstacle: in exp1 and exp2 the second foot lifts off 0.44-0.55 m behind the stance foot, out of
#: reach at 1.0 m (the robot fell in both); at 0.97 m both walk through (0.95 m and lower make the
#: knees bend so far that the step over exp1's box fails again).
COM_HEIGHT = 0.97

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
    com_height: float = COM_HEIGHT,
    width: float = 0.22,
    com_x: float = 0.0,
    tol: float = 1e-10,
) -> np.ndarray:
    """Configuration q (pinocchio) with both soles flat at (0, +-width/2, 0), the torso upright and
    the CoM at (com_x, 0, com_height), found by iterating the RMRC to convergence."""
    ik = RMRC(robot, IKParams(gain=1.0 / 0.002 * 0.5, damping=1e-6, max_joint_rate=1e3))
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
