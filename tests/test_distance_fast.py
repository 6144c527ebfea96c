"""The distance engine on pinocchio GeometryModels (issue 16) against the implementation it
replaced (tests/old_distance: one coal call per element pair, witness points assembled in numpy),
on sampled poses with obstacles; its compiled loops against its numpy path; its views of the
result vectors against the bindings; and the stale-witness bug of the old implementation, which
this one does not have."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from deploy.bench.distance import exp1_obstacle, random_obstacles, standing_configuration
from rt_core.controller.distance import views
from rt_core.controller.distance.engine import DistanceEngine
from rt_core.controller.distance.fast import _fast
from rt_core.model.robot_model import RobotModel
from tests.old_distance.engine import DistanceEngine as OldEngine

FIELDS = ("d", "p1", "p2", "n", "grad", "r1", "r2")
TOL = 1e-12  # m (and m per unit of q): rounding of placements computed in another order


@pytest.fixture(scope="module")
def lola() -> RobotModel:
    return RobotModel.load()


def _fresh_old(old: OldEngine) -> None:
    """Clear every coal result of the old engine, so that its witness points are those of this
    configuration (see test_witness_points_follow_a_growing_distance)."""
    for blk in [old._fixed.block] + [o.block for o in old._obstacles.values()]:
        for r in blk.results[:-1]:
            r.clear()


def _poses(robot: RobotModel, n: int, seed: int, spread: float) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    q0 = standing_configuration(robot)
    scale = np.array([1, 1, 0.1, 0.3, 0.3, 1.0])
    return [
        pin.integrate(
            robot.model,
            q0,
            np.r_[
                rng.normal(0, spread, 6) * scale, rng.uniform(-spread, spread, robot.model.nv - 6)
            ],
        )
        for _ in range(n)
    ]


def _evaluate(eng, q: np.ndarray, detail):
    if detail is None:
        return eng.evaluate(q)
    pin.computeJointJacobians(eng.model, eng.data, q)
    return eng.evaluate_data(eng.data, detail)


def _assert_same(a, b, tol: float = TOL) -> None:
    for f in ("kind", "first", "second"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.obstacles_active == b.obstacles_active and a.element_pairs == b.element_pairs
    if a.detailed is None or b.detailed is None:
        assert a.detailed is None and b.detailed is None
    else:
        np.testing.assert_array_equal(a.detailed, b.detailed)
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=f)
        m = ~np.isnan(x)
        np.testing.assert_allclose(x[m], y[m], rtol=0, atol=tol, err_msg=f)
    if np.isnan(b.bbl_radius):
        assert np.isnan(a.bbl_radius)
    else:
        assert a.bbl_radius == pytest.approx(b.bbl_radius, abs=TOL)
        np.testing.assert_allclose(a.bbl_points, b.bbl_points, rtol=0, atol=TOL)


@pytest.mark.parametrize("detail", [None, (0.05, 0.15)])
@pytest.mark.parametrize("spread", [0.05, 0.5])
def test_matches_the_old_implementation_on_sampled_poses(lola, detail, spread):
    """Near standing (0.05: no contact) and far from it (0.5: self-penetrations, the contact
    fallback), 31 obstacles of which the Exp. 1 line is near the toes."""
    q0 = standing_configuration(lola)
    new, old = DistanceEngine(lola), OldEngine(lola)
    for i, ssvs in enumerate([exp1_obstacle(lola, q0)] + random_obstacles(30, q0[:3], seed=3)):
        new.set_obstacle(f"o{i}", ssvs)
        old.set_obstacle(f"o{i}", ssvs)
    contacts = 0
    for q in _poses(lola, 60, seed=int(spread * 100), spread=spread):
        _fresh_old(old)
        a, b = _evaluate(new, q, detail), _evaluate(old, q, detail)
        _assert_same(a, b)
        contacts += int((a.d < 0).any())
    if spread > 0.1:
        assert contacts > 0  # the contact fallback was exercised


@pytest.mark.skipif(_fast is None, reason="compiled loops not built (python -m deploy.build_ext)")
@pytest.mark.parametrize("detail", [None, (0.05, 0.15)])
def test_compiled_loops_match_the_numpy_path(lola, detail):
    q0 = standing_configuration(lola)
    fast, slow = DistanceEngine(lola), DistanceEngine(lola)
    slow.use_fast = False
    for i, ssvs in enumerate([exp1_obstacle(lola, q0)] + random_obstacles(30, q0[:3], seed=4)):
        fast.set_obstacle(f"o{i}", ssvs)
        slow.set_obstacle(f"o{i}", ssvs)
    for q in _poses(lola, 40, seed=5, spread=0.3):
        _assert_same(_evaluate(fast, q, detail), _evaluate(slow, q, detail), tol=1e-14)


def test_views_read_what_the_bindings_return(lola):
    """The layout probe found the result and placement layouts here, and the views show exactly
    the bindings' values after an evaluation; the bindings' path gives the same results."""
    assert views.probe() is not None
    eng = DistanceEngine(lola)
    q0 = standing_configuration(lola)
    eng.set_obstacle("line", exp1_obstacle(lola, q0))
    res = eng.evaluate(q0)
    nar = eng._last_layout.narrow
    assert nar.view is not None and views.check_results(nar.view, nar.gd, every=True)
    np.testing.assert_array_equal(nar.view, views.read_results(nar.gd))
    oMi = views.placements_view(eng.data)
    assert oMi is not None
    for j, M in enumerate(eng.data.oMi):
        np.testing.assert_array_equal(oMi[j, :9].reshape(3, 3).T, M.rotation)
        np.testing.assert_array_equal(oMi[j, 9:], M.translation)
    # without the views (another coal or pinocchio build): the bindings, the same results
    nar.view = None
    eng._data_views[id(eng.data)] = eng._last_view = (eng.data, None, eng.data.J)
    _assert_same(eng.evaluate(q0), res, tol=1e-14)  # the numpy path: rounding only


def test_witness_points_follow_a_growing_distance(lola):
    """coal keeps a GJK result's nearest points while a later call's distance is larger, unless the
    result is cleared; the old engine cleared only after contacts, so its witness points, normals
    and gradients of GJK pairs (the feet's triangles) were those of the closest configuration seen
    so far. pinocchio clears each result before computing it."""
    q0 = standing_configuration(lola)
    new, old = DistanceEngine(lola), OldEngine(lola)
    ssvs = exp1_obstacle(lola, q0)
    new.set_obstacle("line", ssvs)
    old.set_obstacle("line", ssvs)
    back = q0.copy()
    back[0] -= 0.02  # the robot 2 cm further from the obstacle
    for eng in (new, old):
        eng.evaluate(q0)
    a, b = new.evaluate(back), old.evaluate(back)
    np.testing.assert_allclose(a.d, b.d, rtol=0, atol=TOL)  # the distances agree
    stale = np.abs(a.p1 - b.p1).max(axis=1) > 1e-3  # the old witness points stayed behind
    assert stale.any()
    _fresh_old(old)
    _assert_same(new.evaluate(back), old.evaluate(back))
    # the new witness points are those of a fresh engine at this configuration
    fresh = DistanceEngine(lola)
    fresh.set_obstacle("line", ssvs)
    _assert_same(new.evaluate(back), fresh.evaluate(back), tol=0.0)


@pytest.mark.skipif(_fast is None, reason="compiled loops not built (python -m deploy.build_ext)")
def test_compiled_cull_matches_the_independent_core_distance():
    """The broadphase's compiled exact test (``Cores``): an obstacle is active iff one of its
    shapes' cores is closer to the BBL axis segment than the inflated radius plus its radius, by
    the independent reference distance (tests/ssv_reference.py), on random points, lines and
    triangles (flat and thin ones included) and random axis segments."""
    from ssv_reference import core_closest_points

    from rt_core.controller.distance.broadphase import Cores
    from rt_core.controller.distance.obstacles import Obstacle
    from rt_core.model.coal_shapes import coal_ssv
    from rt_core.model.ssv_model import SSV

    rng = np.random.default_rng(11)
    checked = 0
    for trial in range(300):
        obstacles = []
        for i in range(int(rng.integers(1, 5))):
            ssvs = []
            for _ in range(int(rng.integers(1, 3))):
                kind = ("point", "line", "triangle")[int(rng.integers(0, 3))]
                k = {"point": 1, "line": 2, "triangle": 3}[kind]
                pts = rng.normal(size=(k, 3)) * 0.5
                if kind == "triangle" and trial % 5 == 0:  # a thin one
                    pts[2] = pts[0] + 0.5 * (pts[1] - pts[0]) + 1e-4 * rng.normal(size=3)
                ssvs.append(SSV(kind, pts, float(rng.uniform(0.0, 0.2))))
            obstacles.append(
                Obstacle(f"o{i}", tuple(ssvs), [coal_ssv(s) for s in ssvs], [], [], None)
            )
        ends = rng.normal(size=(2, 3)) * 0.6
        radius = float(rng.uniform(0.0, 0.6))
        got = Cores(obstacles).active(ends, radius)
        for ob in obstacles:
            gaps = [
                core_closest_points(ends, np.asarray(s.points))[0] - s.radius - radius
                for s in ob.ssvs
            ]
            if min(abs(g) for g in gaps) < 1e-6:  # on the boundary: either answer is right
                continue
            checked += 1
            assert (ob in got) == (min(gaps) < 0.0), (trial, ob.oid, gaps)
    assert checked > 500
