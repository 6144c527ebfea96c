"""Distance gradients dd/dq of the engine against central finite differences through the kinematics,
against the frame-Jacobian formula J_p = J_v - [p - o]x J_w (LOCAL_WORLD_ALIGNED), and against the
rigid-body invariances of the floating base."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from deploy.bench.distance import standing_configuration
from rt_core.controller.distance.engine import DistanceEngine
from rt_core.controller.distance.pairs import OBSTACLE, SELF
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV

EPS = 1e-6


@pytest.fixture(scope="module")
def lola() -> RobotModel:
    return RobotModel.load()


def standing(robot: RobotModel) -> np.ndarray:
    """Knees slightly bent, feet flat, soles on z = 0: the benchmark's standing configuration."""
    return standing_configuration(robot)


def near_standing(robot: RobotModel, rng: np.random.Generator) -> np.ndarray:
    q = standing(robot)
    v = np.zeros(robot.model.nv)
    v[:6] = rng.normal(size=6) * 0.05
    v[6:] = rng.uniform(-0.15, 0.15, robot.model.nv - 6)
    return pin.integrate(robot.model, q, v)


def leg_obstacles(rng: np.random.Generator) -> dict[str, list[SSV]]:
    """Obstacles a few centimetres from shanks, feet and thighs of the standing robot."""
    j = lambda s: rng.normal(size=3) * s  # noqa: E731
    return {
        "bar": [SSV("line", np.array([[0.22, -0.3, 0.10], [0.22, 0.3, 0.13]]) + j(0.01), 0.05)],
        "ball": [SSV("point", np.array([[0.05, -0.28, 0.35]]) + j(0.01), 0.06)],
        "plate": [
            SSV(
                "triangle",
                np.array([[0.15, 0.05, 0.55], [0.2, 0.25, 0.5], [0.16, 0.15, 0.75]]) + j(0.01),
                0.02,
            )
        ],
    }


def finite_difference(eng: DistanceEngine, model: pin.Model, q: np.ndarray, base):
    """Central differences of d per tangent direction, with the one-sided ones to detect kinks, and
    the witness points at +-EPS to detect witness jumps."""
    P, nv = len(base), model.nv
    central, kink = np.zeros((P, nv)), np.zeros((P, nv), dtype=bool)
    for i in range(nv):
        dv = np.zeros(nv)
        dv[i] = EPS
        rp = eng.evaluate(pin.integrate(model, q, dv))
        rm = eng.evaluate(pin.integrate(model, q, -dv))
        assert len(rp) == len(rm) == P
        fwd, bwd = (rp.d - base.d) / EPS, (base.d - rm.d) / EPS
        central[:, i] = (rp.d - rm.d) / (2 * EPS)
        jump = (
            np.maximum(
                np.linalg.norm(rp.p1 - base.p1, axis=1), np.linalg.norm(rm.p1 - base.p1, axis=1)
            )
            > 1e-4
        )
        kink[:, i] = (np.abs(fwd - bwd) > 1e-4) | jump
    return central, kink


@pytest.mark.parametrize("seed", range(4))
def test_gradient_matches_finite_differences(lola, seed):
    rng = np.random.default_rng(seed)
    eng = DistanceEngine(lola, obstacle_activation=0.15)
    for oid, ssvs in leg_obstacles(rng).items():
        eng.set_obstacle(oid, ssvs)
    q = near_standing(lola, rng)
    res = eng.evaluate(q)
    assert res.obstacles_active == 3, "the obstacles must be active for the test to mean anything"
    central, kink = finite_difference(eng, lola.model, q, res)
    # pairs whose cores intersect have d = -(r1 + r2), constant: there the engine returns the
    # push-apart fallback direction, not a derivative (documented in
    # rt_core/controller/distance/witness.py)
    crossing = res.d <= -(res.r1 + res.r2) + 1e-9
    kink[crossing] = True
    compared = ~kink
    assert compared.mean() > 0.85, f"only {compared.mean():.0%} of the entries are away from kinks"
    err = np.abs(central - res.grad)[compared]
    assert err.max() < 1e-6, f"max |FD - grad| = {err.max():.2e}"
    # the gradients are not trivially zero: every pair depends on some joint
    assert np.all(np.abs(res.grad).max(axis=1) > 1e-3)


def point_jacobian(robot: RobotModel, data: pin.Data, frame: str, p: np.ndarray) -> np.ndarray:
    """Translational Jacobian of the point p (world) fixed in ``frame``: J_v - [p - o]x J_w."""
    fid = robot.frame_id(frame)
    J = pin.getFrameJacobian(robot.model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    r = p - data.oMf[fid].translation
    return J[:3] - pin.skew(r) @ J[3:]


@pytest.mark.parametrize("seed", range(3))
def test_gradient_matches_frame_jacobian_formula(lola, seed):
    rng = np.random.default_rng(100 + seed)
    eng = DistanceEngine(lola)
    for oid, ssvs in leg_obstacles(rng).items():
        eng.set_obstacle(oid, ssvs)
    q = near_standing(lola, rng)
    res = eng.evaluate(q)
    data = lola.model.createData()
    pin.computeJointJacobians(lola.model, data, q)
    pin.updateFramePlacements(lola.model, data)
    for i in range(len(res)):
        a, b = res.names(i)
        ref = -res.n[i] @ point_jacobian(lola, data, a, res.p1[i])
        if res.kind[i] == SELF:
            ref += res.n[i] @ point_jacobian(lola, data, b, res.p2[i])
        np.testing.assert_allclose(res.grad[i], ref, atol=1e-12, err_msg=f"pair {a}-{b}")


def test_floating_base_invariances(lola):
    """Moving the whole robot rigidly leaves self distances unchanged (zero base gradient); a base
    translation v (base frame) changes an obstacle distance by -n . (R v)."""
    rng = np.random.default_rng(5)
    eng = DistanceEngine(lola)
    for oid, ssvs in leg_obstacles(rng).items():
        eng.set_obstacle(oid, ssvs)
    q = near_standing(lola, rng)
    res = eng.evaluate(q)
    R = pin.Quaternion(q[6], q[3], q[4], q[5]).matrix()  # pinocchio q[3:7] = (x, y, z, w)
    np.testing.assert_allclose(res.grad[res.kind == SELF, :6], 0.0, atol=1e-12)
    obs = res.kind == OBSTACLE
    np.testing.assert_allclose(res.grad[obs, :3], -res.n[obs] @ R, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_detail_mode_equals_the_full_evaluation(lola, seed):
    """``evaluate_data(data, detail=(d_self, d_obstacle))`` along a random motion past obstacles at
    the legs: the same distances and pair set as the full evaluation, witness points, normals and
    gradients and radii for exactly the pairs closer than their bound (equal to the full ones),
    NaN rows for the others. The bounds are chosen so that both kinds of rows occur (else the test
    says so)."""
    rng = np.random.default_rng(100 + seed)
    eng = DistanceEngine(lola, obstacle_activation=0.06)
    for oid, ssvs in leg_obstacles(rng).items():
        eng.set_obstacle(oid, ssvs)
    # and one whose core crosses the shanks' cores in the first pose (the intersecting-cores
    # fallback)
    data = lola.model.createData()
    q = standing(lola)
    pin.framesForwardKinematics(lola.model, data, q)
    M = data.oMf[lola.frame_id("r_shank")]
    mid = (lola.ssv.segments["r_shank"].ssvs[0].points @ M.rotation.T + M.translation).mean(axis=0)
    eng.set_obstacle("rod", [SSV("line", np.array([mid - [0, 0.3, 0], mid + [0, 0.3, 0]]), 0.01)])
    detail = (0.05, 0.06)
    v = np.zeros(lola.model.nv)
    seen_detailed = seen_plain = seen_crossing = 0
    for _ in range(
        40
    ):  # from standing, a smooth random motion: bounded joint rates, steps of 20 ms
        pin.computeJointJacobians(lola.model, data, q)
        full = eng.evaluate_data(data)
        det = eng.evaluate_data(data, detail)
        for f in ("kind", "first", "second", "d"):
            np.testing.assert_array_equal(getattr(det, f), getattr(full, f), err_msg=f)
        assert det.bbl_radius == full.bbl_radius and det.obstacles_active == full.obstacles_active
        bound = np.where(full.kind == SELF, detail[0], detail[1])
        rows = np.flatnonzero(full.d < bound)
        np.testing.assert_array_equal(det.detailed, rows)
        plain = np.setdiff1d(np.arange(len(full)), rows)
        for f in ("p1", "p2", "n", "grad", "r1", "r2"):
            np.testing.assert_allclose(
                getattr(det, f)[rows], getattr(full, f)[rows], rtol=0, atol=1e-12, err_msg=f
            )
            assert np.isnan(getattr(det, f)[plain]).all(), f
        assert det.n_self == full.n_self == int(np.count_nonzero(full.kind == SELF))
        seen_detailed += rows.size
        seen_plain += plain.size
        seen_crossing += int(np.count_nonzero(np.isclose(full.d, -(full.r1 + full.r2))))
        v[6:] = np.clip(v[6:] + rng.normal(size=lola.model.nv - 6) * 0.5, -3.0, 3.0)
        v[:6] = rng.normal(size=6) * 0.1
        q = pin.integrate(lola.model, q, v * 0.02)
    assert seen_detailed > 0 and seen_plain > 0 and seen_crossing > 0


def test_detail_mode_skips_the_bbl_without_obstacles(lola):
    eng = DistanceEngine(lola)
    data = lola.model.createData()
    pin.computeJointJacobians(lola.model, data, standing(lola))
    full = eng.evaluate_data(data)
    det = eng.evaluate_data(data, (0.02, 0.03))
    assert np.isnan(det.bbl_radius) and np.isnan(det.bbl_points).all()
    assert full.bbl_radius > 0.2  # the full evaluation does compute it
    np.testing.assert_array_equal(det.d, full.d)
