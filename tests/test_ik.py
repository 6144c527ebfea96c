"""RMRC inverse kinematics on the kinematic model, checked with MuJoCo's forward kinematics."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from params import CONFIG

from rt_core.model.ik import RMRC, rpy_rate_to_omega, rpy_to_matrix
from rt_core.model.posture import nominal_joints, standing_configuration, standing_targets
from rt_core.model.robot_model import RobotModel, pin_to_mujoco_q


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


def _mujoco_site(robot, q, site):
    m = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
    d = mujoco.MjData(m)
    d.qpos[:] = pin_to_mujoco_q(q)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
    return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy(), d.subtree_com[0].copy()


def test_standing_configuration_meets_its_targets_in_mujoco(robot):
    q = standing_configuration(robot, com_height=1.0, width=0.22)
    for side, y in (("r", -0.11), ("l", 0.11)):
        pos, rot, com = _mujoco_site(robot, q, f"{side}_sole")
        np.testing.assert_allclose(pos, [0.0, y, 0.0], atol=1e-8)
        np.testing.assert_allclose(rot, np.eye(3), atol=1e-8)
    np.testing.assert_allclose(com, [0.0, 0.0, 1.0], atol=1e-8)
    lo, hi = robot.joint_lower, robot.joint_upper
    assert np.all(q[7:] > lo) and np.all(q[7:] < hi)


def test_rmrc_tracks_a_moving_swing_foot_and_com(robot):
    """A swing-like motion: the left foot moves on a smooth curve while the CoM sways; the tracking
    error of every task (measured by MuJoCo's kinematics) stays within a millimetre."""
    q0 = standing_configuration(robot, com_height=1.0)
    ik = RMRC(robot, CONFIG.controller.ik)
    ik.set_nominal_posture(nominal_joints())
    ik.q = q0.copy()
    dt, T = 0.002, 1.0

    def ref_at(t):
        s, ds = np.sin(np.pi * t / T), np.pi / T * np.cos(np.pi * t / T)
        ref = standing_targets(1.0, 0.22)
        ref.com = np.array([0.0, -0.06 * s, 1.0])
        ref.com_vel = np.array([0.0, -0.06 * ds, 0.0])
        ref.foot_pos["l"] = np.array([0.15 * (1 - np.cos(np.pi * t / T)), 0.11, 0.08 * s])
        ref.foot_vel["l"] = np.array([0.15 * np.pi / T * np.sin(np.pi * t / T), 0.0, 0.08 * ds])
        rpy = np.array([0.0, 0.1 * s, 0.2 * s])
        ref.foot_rot["l"] = rpy_to_matrix(rpy)
        ref.foot_omega["l"] = rpy_rate_to_omega(rpy, np.array([0.0, 0.1 * ds, 0.2 * ds]))
        return ref

    worst = 0.0
    for k in range(int(T / dt)):
        ik.step(ref_at(k * dt))
        if k % 25 == 0:  # ik.q now realizes the reference of the next cycle
            nxt = ref_at((k + 1) * dt)
            pos, rot, com = _mujoco_site(robot, ik.q, "l_sole")
            r_pos, r_rot, _ = _mujoco_site(robot, ik.q, "r_sole")
            worst = max(
                worst,
                np.linalg.norm(pos - nxt.foot_pos["l"]),
                np.linalg.norm(pin.log3(rot.T @ nxt.foot_rot["l"])),
                np.linalg.norm(com - nxt.com),
                np.linalg.norm(r_pos - nxt.foot_pos["r"]),
            )
    assert worst < 1e-3, worst


def test_rpy_rate_to_omega_matches_finite_differences():
    rng = np.random.default_rng(3)
    for _ in range(20):
        rpy = rng.uniform(-0.8, 0.8, 3)
        rate = rng.normal(size=3)
        h = 1e-6
        R0, R1 = rpy_to_matrix(rpy - h * rate), rpy_to_matrix(rpy + h * rate)
        omega_fd = pin.log3(R1 @ R0.T) / (2 * h)
        np.testing.assert_allclose(rpy_rate_to_omega(rpy, rate), omega_fd, atol=1e-6)
