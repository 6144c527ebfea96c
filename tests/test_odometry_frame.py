"""The odometry frame (perception_stub.odometry_frame): the planar map D = P(T_est) P(T_true)^-1
against pinocchio's SE3 and MuJoCo's quaternions, its shift bound against sampled points, the
pairing of truth samples with batched estimates, and a lockstep run whose recorded obstacles sit,
relative to the robot's estimated base, where the true obstacles sit relative to its true base."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from perception_stub.odometry_frame import (
    REACH,
    EstimatePairing,
    FrameMap,
    MedianMap,
    quat_to_matrix,
)

Z = np.array([0.0, 0.0, 1.0])


def random_quat(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def mj_matrix(quat_wxyz) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat_wxyz, float) / np.linalg.norm(quat_wxyz))
    return out.reshape(3, 3)


def se3(pos, quat_wxyz) -> pin.SE3:
    w, x, y, z = quat_wxyz
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.asarray(pos, float))


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def planar(pos, quat_wxyz) -> pin.SE3:
    """The pose on the floor below a base pose: its heading (from MuJoCo's matrix) and (x, y, 0)."""
    M = mj_matrix(quat_wxyz)
    return pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, math.atan2(M[1, 0], M[0, 0])), np.r_[pos[:2], 0])


def in_heading_frame(p: np.ndarray, pos, quat_wxyz) -> np.ndarray:
    """Points relative to the planar pose below a base: horizontal offsets and height."""
    return np.array([planar(pos, quat_wxyz).actInv(x) for x in p])


def test_quaternions_give_mujocos_rotation_matrices() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = random_quat(rng) * rng.uniform(0.5, 2.0)  # not unit: normalized first
        np.testing.assert_allclose(quat_to_matrix(q), mj_matrix(q), atol=1e-12)


def test_the_map_is_pinocchios_planar_t_est_times_t_true_inverse() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        p_t, q_t = rng.normal(size=3), random_quat(rng)
        p_e, q_e = rng.normal(size=3), random_quat(rng)
        D = FrameMap.between(p_t, q_t, p_e, q_e)
        ref = planar(p_e, q_e) * planar(p_t, q_t).inverse()
        pts = rng.normal(size=(7, 3))
        np.testing.assert_allclose(D.apply(pts), [ref.act(p) for p in pts], atol=1e-12)


def test_a_point_keeps_its_place_relative_to_the_base_on_the_floor() -> None:
    """What the robot-mounted sensor preserves: relative to the estimated base's heading and
    position on the floor the point is where it is relative to the true base's; its height
    above the floor stays (neither the estimate's height nor its tilt moves it)."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        p_t, q_t = rng.normal(size=3), yaw_quat(rng.uniform(-3, 3))
        tilt = pin.Quaternion(pin.utils.rpyToMatrix(*rng.normal(scale=0.05, size=2), 0.0))
        q_e = yaw_quat(rng.uniform(-3, 3))
        q_e = (pin.Quaternion(*q_e) * tilt).normalized()  # w, x, y, z order of pinocchio's ctor
        q_e = np.array([q_e.w, q_e.x, q_e.y, q_e.z])
        p_e = rng.normal(size=3)
        D = FrameMap.between(p_t, q_t, p_e, q_e)
        p = rng.normal(size=(5, 3))
        np.testing.assert_allclose(
            in_heading_frame(D.apply(p), p_e, q_e), in_heading_frame(p, p_t, q_t), atol=1e-12
        )
        np.testing.assert_allclose(D.apply(p)[:, 2], p[:, 2], atol=1e-12)


def test_equal_poses_map_nothing() -> None:
    q = yaw_quat(0.7)
    D = FrameMap.between([1.0, 2.0, 0.9], q, [1.0, 2.0, 0.9], q)
    pts = np.array([[0.3, -1.0, 0.2], [4.0, 5.0, 6.0]])
    np.testing.assert_allclose(D.apply(pts), pts, atol=1e-12)
    assert D.shift(FrameMap.identity()) == pytest.approx(0.0, abs=1e-12)


def test_shift_bounds_every_point_near_the_base_and_is_exact_in_the_pure_cases() -> None:
    rng = np.random.default_rng(4)
    c = np.array([0.4, -0.3, 0.9])
    # a pure translation moves every point by the same length (its height is not the map's)
    a = FrameMap.between(c, yaw_quat(0.2), c + [0.01, -0.02, 0.005], yaw_quat(0.2))
    b = FrameMap.between(c, yaw_quat(0.2), c, yaw_quat(0.2))
    assert a.shift(b) == pytest.approx(math.sqrt(0.01**2 + 0.02**2), rel=1e-9)
    # a pure yaw about the centre moves a point REACH away from the axis by 2 sin(theta/2) REACH
    theta = 0.01
    r = FrameMap.between(c, yaw_quat(0.0), c, yaw_quat(theta))
    far = c + [REACH, 0.0, 0.0]
    moved = np.linalg.norm(r.apply(far[None])[0] - far)
    assert r.shift(FrameMap.between(c, yaw_quat(0), c, yaw_quat(0))) == pytest.approx(moved)
    # in general an upper bound, and within a factor of two of the sampled maximum
    for _ in range(20):
        d1 = FrameMap.between(c, random_quat(rng), c + rng.normal(scale=0.02, size=3), yaw_quat(0))
        q2 = random_quat(rng)
        d2 = FrameMap.between(c, q2, c + rng.normal(scale=0.02, size=3), q2)
        u = rng.normal(size=(2000, 3))
        u *= REACH * rng.uniform(0, 1, (2000, 1)) ** (1 / 3) / np.linalg.norm(u, axis=1)[:, None]
        pts = c + u
        sampled = np.max(np.linalg.norm(d1.apply(pts) - d2.apply(pts), axis=1))
        bound = d1.shift(d2)
        assert sampled <= bound + 1e-12
        assert bound <= 2.5 * sampled  # the bound is at most twice the true maximum


def drift(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A known estimate error at time t: a translation growing 10 mm/s and a yaw of 2 mrad/s."""
    return np.array([0.01 * t, -0.004 * t, 0.0]), yaw_quat(0.002 * t)


def true_pose(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A base walking at 0.4 m/s and turning 0.2 rad/s."""
    return np.array([0.4 * t, 0.05 * math.sin(3 * t), 0.9]), yaw_quat(0.2 * t)


def estimated_pose(t: float) -> tuple[np.ndarray, np.ndarray]:
    """T_drift(t) T_true(t): the estimate whose map is the drift."""
    (dp, dq), (p, q) = drift(t), true_pose(t)
    T = se3(dp, dq) * se3(p, q)
    quat = pin.Quaternion(T.rotation)
    return T.translation.copy(), np.array([quat.w, quat.x, quat.y, quat.z])


def test_pairing_gives_the_drift_at_the_newest_truth_sample_whatever_comes_first() -> None:
    pairing = EstimatePairing()
    dt, batch = 0.002, 50
    # the truth samples (every 0.1 s) run ahead of the telemetry batches (0.1 s each)
    for t_truth in (0.0, 0.1, 0.2):
        pairing.add_truth(t_truth, *true_pose(t_truth))
    assert pairing.latest is None  # nothing to pair with yet
    for b in range(4):
        ts = (b * batch + np.arange(batch)) * dt
        poses = [estimated_pose(t) for t in ts]
        pairing.add_estimates(ts, [p for p, _ in poses], [q for _, q in poses])
        if b == 0:
            assert pairing.latest_t == pytest.approx(0.0)  # 0.1 needs the cycles after it
    assert pairing.latest_t == pytest.approx(0.2)
    assert pairing.paired == 3
    pairing.add_truth(0.3, *true_pose(0.3))  # its estimates came before it
    assert pairing.latest_t == pytest.approx(0.3)
    ref = se3(*drift(0.3))  # a planar drift: the planar map is all of it
    pts = np.array([[1.5, 0.2, 0.0], [0.1, -0.3, 0.5]])
    np.testing.assert_allclose(pairing.latest.apply(pts), [ref.act(p) for p in pts], atol=1e-6)


def test_a_truth_sample_between_cycles_is_paired_with_the_interpolated_estimate() -> None:
    pairing = EstimatePairing()
    ts = np.array([1.000, 1.002])
    pos = np.array([[1.0, 0.0, 0.9], [1.002, 0.0, 0.9]])  # 1 m/s forward
    pairing.add_estimates(ts, pos, [yaw_quat(0.0)] * 2)
    pairing.add_truth(1.0015, [0.5, 0.0, 0.9], yaw_quat(0.0))
    # the estimate at 1.0015 is 1.0015 m: the map shifts everything by 0.5015 m along x
    np.testing.assert_allclose(pairing.latest.t, [0.5015, 0.0, 0.0], atol=1e-12)


def test_old_truth_samples_are_dropped_not_paired_with_a_later_cycle() -> None:
    pairing = EstimatePairing()
    pairing.add_truth(0.5, [0.0, 0.0, 0.9], yaw_quat(0.0))
    pairing.add_estimates([1.0, 1.002], [[0.3, 0, 0.9], [0.3, 0, 0.9]], [yaw_quat(0)] * 2)
    assert pairing.latest is None and pairing.paired == 0


def test_the_median_drops_a_transient_and_follows_a_step_half_a_window_late() -> None:
    """Pairings every 0.1 s, window 1 s: a 50 mm, 0.3 s transient of the estimate leaves the map
    where it was; a lasting 10 mm step (and a heading step across +-pi) is the map once it fills
    more than half the window."""
    c = np.array([1.0, 2.0, 0.9])
    base = FrameMap.planar(math.pi - 0.01, (0.003, -0.002), c)
    jump = FrameMap.planar(math.pi - 0.01, (0.053, -0.002), c)
    after = FrameMap.planar(-math.pi + 0.01, (0.013, -0.002), c)  # 0.02 rad on, across the cut
    med = MedianMap(1.0)
    for k in range(10):
        v = med.add(0.1 * k, base)
    for k in range(10, 13):  # the transient
        v = med.add(0.1 * k, jump)
        assert v.shift(base) < 1e-12
    for k in range(13, 18):
        v = med.add(0.1 * k, base)
    seen = []
    for k in range(18, 30):
        v = med.add(0.1 * k, after)
        seen.append(v.shift(after) < 1e-9)
    # the window holds 11 pairings (t - 1 s to t): the median is the new map from the 6th on
    assert seen == [False] * 5 + [True] * 7, seen
    assert after.yaw == pytest.approx(-math.pi + 0.01)
    np.testing.assert_allclose(v.t, after.t, atol=1e-12)


def test_window_zero_is_the_newest_map() -> None:
    med = MedianMap(0.0)
    a = FrameMap.planar(0.1, (0.0, 0.0), np.zeros(3))
    b = FrameMap.planar(0.2, (1.0, 0.0), np.zeros(3))
    med.add(0.0, a)
    assert med.add(0.1, b).shift(b) < 1e-12
    with pytest.raises(ValueError, match="window"):
        MedianMap(-1.0)


# ---- a lockstep run ------------------------------------------------------------------------------


def _recorded(path) -> tuple[dict, dict, list]:
    """From the MCAP file (read with the mcap library and json, not the project's reader): the
    true base pose of every simulated cycle (time after the step -> pos, quat), the estimate of
    every controller cycle (cycle time -> pos, quat) and the obstacles messages."""
    import json

    from mcap.reader import make_reader

    truth, est, obstacles = {}, {}, []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic == "lola/sim/truth":
                s = json.loads(message.data).get("samples")  # None: none since the last
                for t, p, q in zip(*(s[k] for k in ("t", "base_pos", "base_quat"))) if s else ():
                    truth[round(t / 0.002)] = (np.array(p), np.array(q))
            elif channel.topic == "lola/ctrl/telemetry":
                m = json.loads(message.data)
                for t, p, q in zip(m["t_cycle"], m["base_pos_est"], m["base_quat_est"]):
                    est[round(t / 0.002)] = (np.array(p), np.array(q))
            elif channel.topic == "lola/env/obstacles":
                obstacles.append(json.loads(message.data))
    return truth, est, obstacles


def test_lockstep_odometry_frame_keeps_the_box_where_it_is_relative_to_the_robot(tmp_path) -> None:
    """exp1 on the realistic plant (noisy sensors, a drawn model error) with perception in the
    odometry frame: at every obstacles message the box's recorded SSV points, relative to the
    estimated base of that cycle on the floor, are within 3 mm of the scenario's box line relative
    to the true base (the 1 mm re-map tolerance, the pairing up to 0.1 s old), while the estimate
    itself is farther from the truth than that at some message (so the check can tell the frames
    apart)."""
    from deploy.lockstep import LockstepRun, RunOptions
    from rt_core.config import load_config
    from rt_core.world.scenario import load_scenario

    sc = load_scenario("exp1")
    cfg = load_config(sc.params).with_changes({"perception": {"frame": "odometry"}})
    rec = tmp_path / "exp1.mcap"
    summary = LockstepRun(
        RunOptions(
            sc, duration=7.0, record=rec, config=cfg, plant="realistic", plant_seed=3, scene=False
        )
    ).run()
    assert not summary.fell
    truth, est, obstacles = _recorded(rec)
    box = np.array([[1.20, -0.285, 0.07], [1.20, 0.065, 0.07]])
    rel_err, est_err = [], []
    for m in obstacles:
        k = round(m["t"] / 0.002)
        if k - 1 not in est or k - 1 not in truth:
            continue  # the messages before the first cycle: the world frame, est = start pose
        p_e, q_e = est[k - 1]  # the last estimate before cycle k's perception, of the state
        p_t, q_t = truth[k - 1]  # the host had at time (k - 1) dt
        (o,) = m["obstacles"]
        pts = np.asarray(o["parts"][0]["points"])
        rel_est = in_heading_frame(pts, p_e, q_e)
        rel_true = in_heading_frame(box, p_t, q_t)
        rel_err.append(np.max(np.linalg.norm(rel_est - rel_true, axis=1)))
        est_err.append(np.linalg.norm(p_e[:2] - p_t[:2]))
    assert len(rel_err) >= 3  # re-mapped (each re-map is one message: the box is static)
    assert max(rel_err) < 0.003, max(rel_err)
    assert max(est_err) > 0.003, max(est_err)
