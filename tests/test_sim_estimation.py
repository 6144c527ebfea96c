"""Simulator host sensors and the base estimator, against MuJoCo's ground truth."""

import mujoco
import numpy as np
import pytest
from params import CONFIG

from rt_core.controller.estimator import BaseEstimator
from rt_core.model.ik import RMRC
from rt_core.model.posture import nominal_joints, standing_configuration, standing_targets
from rt_core.model.robot_model import RobotModel, mujoco_to_pin_q
from rt_core.walking.step_sequence import smoothstep5
from simhost.simulator import Simulator


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


def _true_cop(sim: Simulator) -> np.ndarray:
    """Centre of pressure of all floor contacts, from MuJoCo's contact forces (world frame)."""
    m, d = sim.model, sim.data
    num, fz = np.zeros(2), 0.0
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        if "floor" not in (
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, c.geom1),
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, c.geom2),
        ):
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        normal_world = c.frame[:3] * f6[0]
        num += c.pos[:2] * abs(normal_world[2])
        fz += abs(normal_world[2])
    return num / fz


def test_standing_sensors_and_estimate_match_the_truth(robot):
    q0 = standing_configuration(robot, com_x=0.01)
    sim = Simulator()
    sim.reset(q0)
    est = BaseEstimator(robot)
    est.initialize(q0)
    for _ in range(500):  # 1 s: let the contacts settle
        sim.apply_command(q0[7:], np.zeros(24))
        sim.step()
        s = sim.read_sensors()
        e = est.update(s.q, s.qd, s.ft, s.imu_quat, s.gyro)
    # both feet carry the weight of everything above the F/T sensors
    above = robot.mass - 2 * (1.5 + 0.3)
    assert s.ft["r"][2] + s.ft["l"][2] == pytest.approx(above * 9.81, rel=0.01)
    assert e.contact == {"r": True, "l": True}
    np.testing.assert_allclose(e.zmp, _true_cop(sim), atol=3e-3)
    true_q = mujoco_to_pin_q(sim.data.qpos)
    np.testing.assert_allclose(e.q[:3], true_q[:3], atol=2e-3)
    np.testing.assert_allclose(np.abs(e.q[3:7] @ true_q[3:7]), 1.0, atol=1e-8)


class WeightShift:
    """The standing robot in MuJoCo shifting its CoM over the right foot (1.2 s, quintic blend)
    under the IK, with a base estimator beside it; ``step(k, lift=...)`` runs cycle k."""

    def __init__(self, robot):
        q0 = standing_configuration(robot)
        self.sim = Simulator()
        self.sim.reset(q0)
        self.ik = RMRC(robot)
        self.ik.set_nominal_posture(nominal_joints())
        self.ik.q = q0.copy()
        self.est = BaseEstimator(robot)
        self.est.initialize(q0)
        self.ref = standing_targets(CONFIG.robot.com_height, 0.22)

    def step(
        self,
        k: int,
        lift_after: float = np.inf,
        estimate: bool = True,
        elapsed: float | None = None,
    ):
        """Cycle k: the reference, an estimate (unless skipped), the IK, one physics step."""
        t = k * 0.002
        b = smoothstep5(t / 1.2)
        self.ref.com = np.array([0.0, -0.105 * b, CONFIG.robot.com_height])
        if t > lift_after:
            self.ref.foot_pos["l"] = np.array([0.0, 0.11, min(0.03, 0.1 * (t - lift_after))])
        s = self.sim.read_sensors()
        e = (
            self.est.update(s.q, s.qd, s.ft, s.imu_quat, s.gyro, elapsed=elapsed)
            if estimate
            else None
        )
        qdot = self.ik.step(self.ref)
        self.sim.apply_command(self.ik.q[7:], qdot[6:])
        self.sim.step()
        return e


def test_estimate_follows_a_weight_shift_onto_one_foot(robot):
    """Shift the CoM over the right foot and lift the left: the estimated base follows the
    true one and the contact flags follow the true floor contacts."""
    rig = WeightShift(robot)
    worst = 0.0
    for k in range(1000):
        qpos = rig.sim.data.qpos[:3].copy()  # the truth the estimate of this cycle is compared with
        e = rig.step(k, lift_after=1.4)
        worst = max(worst, np.linalg.norm(e.q[:3] - qpos))
    assert e.contact == {"r": True, "l": False}
    assert worst < 0.01


def test_velocity_after_skipped_cycles_uses_the_elapsed_time(robot):
    """A stalled loop skips cycles: the estimate after the gap must difference over the gap's
    length. Mid weight shift, 10 cycles are skipped (the simulation runs on); the base velocity
    then estimated with ``elapsed`` matches MuJoCo's, while one differenced over a nominal
    period reads the gap's motion as a velocity several times too large."""
    results = {}
    for mode in ("elapsed", "nominal"):
        rig = WeightShift(robot)
        gap, last = range(300, 311), 0
        for k in range(312):
            skip = k in gap
            rig.step(
                k,
                estimate=not skip,
                elapsed=(k - last) * 0.002 if mode == "elapsed" and not skip else None,
            )
            if not skip:
                last = k
        results[mode] = (rig.est.velocity.copy(), rig.sim.data.qvel[:3].copy())
    v_est, v_true = results["elapsed"]
    assert np.linalg.norm(v_true[:2]) > 0.05  # mid-shift: the base is moving
    assert np.linalg.norm(v_est - v_true) < 0.25 * np.linalg.norm(v_true)
    v_nominal, _ = results["nominal"]
    assert np.linalg.norm(v_nominal - v_true) > 1.0 * np.linalg.norm(v_true)


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        return int(f.read().split("VmRSS:")[1].split()[0]) / 1024


def test_estimator_updates_do_not_grow_the_process(robot):
    """The realtime controller's resident memory grew 40 kB/s (22 MB in the 10-minute soak): the
    estimator built pinocchio's base quaternion with pin.Quaternion(R), whose binding leaks 64
    bytes per call (measured: 6.4 MB per 100,000 calls). 40,000 updates (80 s of the loop) must
    leave the resident size within 1 MB after a warm-up (the leak: 2.5 MB)."""
    q0 = standing_configuration(robot)
    sim = Simulator()
    sim.reset(q0)
    est = BaseEstimator(robot)
    est.initialize(q0)
    s = sim.read_sensors()
    for _ in range(2000):
        est.update(s.q, s.qd, s.ft, s.imu_quat, s.gyro)
    before = _rss_mb()
    for _ in range(40000):
        est.update(s.q, s.qd, s.ft, s.imu_quat, s.gyro)
    assert _rss_mb() - before < 1.0
