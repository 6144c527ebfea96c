"""The RCA's costs, projection, re-planning against analytic references and finite differences."""

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from params import CONFIG

from rt_core.controller.rca import (
    Potential,
    ReactiveCollisionAvoidance,
    decay_quintic,
    plan_decay,
)
from rt_core.model.ik import RMRC, SLICE_FOOT
from rt_core.model.posture import nominal_joints, standing_configuration
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


@pytest.mark.parametrize(
    "pot", [Potential(0.1, 2.0, 0.5), Potential(0.05, 0.7, 0.2), Potential(0.2, 1.0, 0.8)]
)
def test_potential_is_c2_with_the_slope_s0_at_contact(pot):
    da, s0, tc = pot.activation, pot.slope, pot.join
    H, dH = pot.value_and_slope(np.array([0.0, da, 2 * da]))
    assert dH[0] == pytest.approx(-s0)
    assert H[1] == 0.0 and dH[1] == 0.0 and H[2] == 0.0
    # continuity of H, H' and H'' at the joint t_c d_a and at d_a (one-sided finite differences)
    h = 1e-6
    for x in (tc * da, da):
        Hl, dHl = pot.value_and_slope(np.array([x - h, x - 2 * h]))
        Hr, dHr = pot.value_and_slope(np.array([x + h, x + 2 * h]))
        # both sides extrapolated to x agree (a jump would show; the O(h^2) rest is ~1e-10)
        assert Hl[0] + h * dHl[0] == pytest.approx(Hr[0] - h * dHr[0], abs=1e-9)
        curv_l = (dHl[0] - dHl[1]) / h
        curv_r = (dHr[1] - dHr[0]) / h
        assert dHl[0] + h * curv_l == pytest.approx(dHr[0] - h * curv_r, abs=1e-8)
        assert curv_l == pytest.approx(curv_r, rel=1e-3, abs=1e-3)
    # the slope is the derivative of the value (central differences), also for penetration d < 0
    d = np.linspace(-0.05, 1.5 * da, 301)
    Hp, _ = pot.value_and_slope(d + 1e-7)
    Hm, _ = pot.value_and_slope(d - 1e-7)
    _, dH = pot.value_and_slope(d)
    np.testing.assert_allclose((Hp - Hm) / 2e-7, dH, atol=1e-5)
    assert np.all(np.diff(pot.value_and_slope(d)[0]) <= 1e-15)  # H never increases with distance


@settings(max_examples=200, deadline=None)
@given(e0=st.floats(-0.2, 0.2), v0=st.floats(-2.0, 2.0), T=st.floats(0.02, 0.5))
def test_replanning_reaches_zero_exactly_and_never_overshoots(e0, v0, T):
    c = plan_decay(np.array([e0]), np.array([v0]), np.zeros(1), T)[0]
    s = np.linspace(0.0, T, 400)
    e = np.polynomial.polynomial.polyval(s, c)
    de = np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyder(c))
    dde = np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyder(c, 2))
    assert e[0] == pytest.approx(e0, abs=1e-12)
    assert abs(e[-1]) < 1e-9 and abs(de[-1]) < 1e-7 and abs(dde[-1]) < 1e-5
    if e0 != 0.0:
        assert np.all(e * math.copysign(1.0, e0) >= -1e-12)  # no zero crossing
    else:
        assert np.all(np.abs(e) < 1e-9)


def test_decay_quintic_matches_the_textbook_blend_from_rest():
    T, e0 = 0.3, 0.07
    c = decay_quintic(e0, 0.0, 0.0, T)
    for u in (0.1, 0.5, 0.9):
        s = u * T
        assert np.polynomial.polynomial.polyval(s, c) == pytest.approx(
            e0 * (1 - 10 * u**3 + 15 * u**4 - 6 * u**5)
        )


def _setup(robot):
    q0 = standing_configuration(robot)
    ik = RMRC(robot)
    ik.set_nominal_posture(nominal_joints())
    ik.q = q0.copy()
    return q0, ik


def test_projection_is_the_transposed_pseudoinverse(robot):
    """(J#)^T g from the IK's factorization equals the explicit W^-1 J^T (J W^-1 J^T)^-1 formula."""
    _, ik = _setup(robot)
    ik.prepare()
    J, Winv = ik.J, np.diag(ik.w_inv)
    A = J @ Winv @ J.T + ik.params.damping**2 * np.eye(18)
    Jpinv = Winv @ J.T @ np.linalg.inv(A)
    g = np.random.default_rng(1).normal(size=robot.model.nv)
    np.testing.assert_allclose(ik.pinv_transpose_times(g), Jpinv.T @ g, rtol=1e-9, atol=1e-12)


def test_obstacle_gradient_pushes_the_swing_foot_away(robot):
    """A small sphere just in front of the right foot's toe: the avoidance velocity of the right
    foot points away from it (against the obstacle's direction), and its cost gradient matches
    finite differences of H through the kinematics."""
    q0, ik = _setup(robot)
    rca = ReactiveCollisionAvoidance(robot, CONFIG.controller.rca)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    toe = data.oMf[robot.frame_id("r_sole")].translation + np.array([0.25, 0.0, 0.03])
    rca.set_obstacles({"ball": [SSV("point", toe[None, :], 0.03)]})
    ik.prepare()
    res = rca.engine.evaluate_data(ik.data)
    g = rca.cost_gradient(res, ik.q)
    assert rca.active_pairs >= 1

    def H(q):
        r = rca.engine.evaluate(q)
        total = 0.0
        for kind, pot in ((0, rca.self_potential), (1, rca.obstacle_potential)):
            m = r.kind == kind
            total += pot.value_and_slope(r.d[m])[0].sum()
        return total

    rng = np.random.default_rng(0)
    for _ in range(3):
        dv = rng.normal(size=robot.model.nv)
        dv /= np.linalg.norm(dv)
        h = 1e-6
        fd = (
            H(pin.integrate(robot.model, q0, h * dv)) - H(pin.integrate(robot.model, q0, -h * dv))
        ) / (2 * h)
        assert g @ dv == pytest.approx(fd, rel=1e-4, abs=1e-7)
    v = -ik.pinv_transpose_times(g)[SLICE_FOOT["r"]][:3]
    assert v[0] < 0 and np.linalg.norm(v) > 0.05  # pushed back, away from the obstacle ahead


def _reference_cost_gradient(rca, res, q):
    """grad_q H from a full evaluation, summed over every pair with the vectorized potentials
    (zero slope beyond d_a) plus the limit term: no pair selection at all."""
    g = rca.limit_gradient(q)
    for kind, pot in ((0, rca.self_potential), (1, rca.obstacle_potential)):
        m = res.kind == kind
        g = g + pot.value_and_slope(res.d[m])[1] @ res.grad[m]
    return g


def test_gradient_from_the_detailed_pairs_equals_the_full_gradient(robot):
    """Along a random motion of the legs past obstacles: the RCA's cycle evaluates witness points
    and gradients only of the pairs inside their activation distance (``RCA.detail``); its cost
    gradient equals the gradient over all pairs of a full evaluation to 1e-12, every pair it left
    out is at or beyond its activation distance, and the swing-leg clearance test agrees with a
    name-based reference. Cycles with and without active pairs and with the joint-limit term both
    occur."""
    from rt_core.controller.distance.pairs import OBSTACLE, SELF

    q, ik = _setup(robot)
    rca = ReactiveCollisionAvoidance(robot, CONFIG.controller.rca)
    rng = np.random.default_rng(3)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    toe = data.oMf[robot.frame_id("r_sole")].translation
    rca.set_obstacles(
        {
            "ball": [SSV("point", (toe + [0.30, 0.0, 0.05])[None, :], 0.03)],
            "bar": [SSV("line", np.array([[0.24, -0.3, 0.12], [0.24, 0.3, 0.12]]), 0.03)],
        }
    )
    q0, u = q, np.zeros(robot.model.nv)
    counts = {"active": 0, "quiet": 0, "limit": 0}
    # a smooth excursion about the standing pose (mean-reverting, 0.07 rad rms)
    for _ in range(200):
        u[6:] = 0.9 * u[6:] + rng.normal(size=robot.model.nv - 6) * 0.03
        q = pin.integrate(robot.model, q0, u)
        q[7:] = np.clip(
            q[7:], robot.model.lowerPositionLimit[7:], robot.model.upperPositionLimit[7:]
        )
        ik.q = q
        ik.prepare()
        det = rca.engine.evaluate_data(ik.data, rca.detail)
        full = rca.engine.evaluate_data(ik.data)
        g = rca.cost_gradient(det, q)
        np.testing.assert_allclose(g, _reference_cost_gradient(rca, full, q), rtol=0, atol=1e-12)
        da = np.where(
            full.kind == SELF, rca.params.self_pairs.activation, rca.params.obstacle.activation
        )
        left_out = np.setdiff1d(np.arange(len(full)), det.detailed)
        assert np.all(full.d[left_out] >= da[left_out])
        assert rca._g_zero == (not np.any(g))
        for side in ("r", "l"):
            near = [
                full.segment_names[full.first[i]]
                for i in range(len(full))
                if full.kind[i] == OBSTACLE and full.d[i] < rca.params.obstacle.activation
            ]
            assert rca._swing_clear(det, side) == (not any(n.startswith(side + "_") for n in near))
        counts["active"] += rca.active_pairs > 0
        counts["quiet"] += rca._g_zero
        counts["limit"] += bool(np.any(rca.limit_gradient(q)))
    assert min(counts.values()) > 5, counts


def test_distances_are_taken_with_the_robot_where_it_stands_in_the_world(robot):
    """The IK's frame is the world moved by the foothold correction's map M (p -> R p + t): the RCA
    compares the IK's robot with world obstacles after moving it back by M^-1. Independent
    reference: the same distances and cost gradient with the robot in the IK's frame and the
    obstacle moved into it by M instead."""
    from rt_core.controller.foothold_correction import Motion

    q0, ik = _setup(robot)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    toe = data.oMf[robot.frame_id("r_sole")].translation + np.array([0.24, -0.01, 0.03])
    world_map = Motion(0.02, np.array((0.015, -0.01, 0.0)))
    ball = [SSV("point", toe[None, :], 0.03)]
    moved = [SSV("point", world_map(toe)[None, :], 0.03)]
    a = ReactiveCollisionAvoidance(robot, CONFIG.controller.rca)
    b = ReactiveCollisionAvoidance(robot, CONFIG.controller.rca)
    a.set_obstacles({"ball": ball})
    b.set_obstacles({"ball": moved})
    ik.prepare()
    ra = a.engine.evaluate_data(a._world_data(ik.q, world_map))
    rb = b.engine.evaluate_data(ik.data)
    np.testing.assert_allclose(ra.d, rb.d, atol=1e-9)
    assert ra.d[ra.n_self :].min() < CONFIG.controller.rca.obstacle.activation
    np.testing.assert_allclose(a.cost_gradient(ra, ik.q), b.cost_gradient(rb, ik.q), atol=1e-8)
    # the map moves the distance: without it the same obstacle is measured elsewhere
    rc = a.engine.evaluate_data(ik.data)
    assert abs(rc.d[rc.n_self :].min() - ra.d[ra.n_self :].min()) > 1e-3


def test_a_margin_shifts_the_potential_by_its_width():
    """H with margin m at d is H without it at d - m, and it acts from d_a + m on."""
    plain, wide = Potential(0.03, 1.0, 0.5), Potential(0.03, 1.0, 0.5, margin=0.01)
    d = np.linspace(-0.02, 0.06, 81)
    np.testing.assert_allclose(wide.value_and_slope(d)[0], plain.value_and_slope(d - 0.01)[0])
    assert wide.reach == pytest.approx(0.04)
    assert wide.slope_at(0.035) < 0.0 == plain.slope_at(0.035)
    assert wide.slope_at(0.01) == pytest.approx(-1.0)
