"""The SSV distance engine against the independent numpy reference (tests/ssv_reference.py).

Geometry tests put arbitrary SSVs on two robot segments (torso and pelvis, whose frames coincide
in the zero joint pose) of an in-memory SSV model, place the robot's base at a random pose, and
compare every returned quantity with the reference evaluated on the world-frame cores. Each case
is checked both as a self pair and as a segment-obstacle pair.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ssv_reference import closest_point_segment, core_closest_points

from rt_core.controller.distance.engine import DistanceEngine
from rt_core.controller.distance.pairs import OBSTACLE, SELF
from rt_core.model.coal_shapes import DEGENERATE_LENGTH
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV, BoundingLine, Segment, SSVModel

KPOINTS = {"point": 1, "line": 2, "triangle": 3}
TOL = 1e-8


@pytest.fixture(scope="module")
def lola() -> RobotModel:
    return RobotModel.load()


def two_segment_robot(base: RobotModel, a: list[SSV], b: list[SSV]) -> RobotModel:
    """The robot with only torso (SSVs a) and pelvis (SSVs b), self-paired; torso also meets
    obstacles."""
    ssv = SSVModel(
        segments={"torso": Segment("torso", tuple(a)), "pelvis": Segment("pelvis", tuple(b))},
        self_pairs=(("torso", "pelvis"),),
        obstacle_segments=("torso",),
        bbl=BoundingLine("torso", np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])),
    )
    return RobotModel(model=base.model, ssv=ssv, mjcf_path=base.mjcf_path)


def base_pose_q(robot: RobotModel, M: pin.SE3) -> np.ndarray:
    """Zero joint angles, free flyer at M (pinocchio quaternion order x, y, z, w)."""
    q = robot.neutral()
    q[:7] = pin.SE3ToXYZQUAT(M)
    return q


def world(s: SSV, M: pin.SE3) -> SSV:
    return s.transformed(M.rotation, M.translation)


def degeneracy(s: SSV) -> float:
    """The documented extra error of a nearly degenerate core (rt_core.model.coal_shapes): the
    length of a line, or the height of a triangle over its longest edge, when below
    DEGENERATE_LENGTH."""
    p = s.points
    if s.kind == "line":
        L = float(np.linalg.norm(p[1] - p[0]))
        return L if L < DEGENERATE_LENGTH else 0.0
    if s.kind == "triangle":
        longest = max(float(np.linalg.norm(p[j] - p[i])) for i, j in ((0, 1), (1, 2), (2, 0)))
        h = float(np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]))) / max(longest, 1e-300)
        return h if h < DEGENERATE_LENGTH else 0.0
    return 0.0


def _as_line(s: SSV) -> SSV:
    """A degenerate triangle as the line of its longest edge; anything else unchanged."""
    if s.kind != "triangle" or degeneracy(s) == 0.0 and _triangle_height(s) > 0.0:
        return s
    p = s.points
    i, j = max(((0, 1), (1, 2), (2, 0)), key=lambda e: float(np.linalg.norm(p[e[1]] - p[e[0]])))
    return SSV("line", np.array([p[i], p[j]]), s.radius)


def _triangle_height(s: SSV) -> float:
    p = s.points
    longest = max(float(np.linalg.norm(p[j] - p[i])) for i, j in ((0, 1), (1, 2), (2, 0)))
    return float(np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]))) / max(longest, 1e-300)


#: GJK (pairs with a triangle) stops short near touching, nearly coplanar cores: a line from
#: (6e-8, 0, 0) to a vertex of a triangle in the plane x = 0 came out 3e-8 m apart, not 0
GJK_TOUCHING = 1e-7


def gjk_touching(a: SSV, b: SSV) -> float:
    """The extra error allowed where coal uses GJK (a triangle is involved)."""
    return GJK_TOUCHING if "triangle" in (a.kind, b.kind) else 0.0


def near_parallel(a: SSV, b: SSV) -> float:
    """The documented extra error of coal's analytic capsule-capsule distance for nearly parallel
    lines (angle below about 1e-5 rad, treated as parallel): (L_a + L_b) sin(angle). A triangle
    degenerate to a line (height below DEGENERATE_LENGTH) is computed as its longest edge, so it
    counts as that line here."""
    a, b = _as_line(a), _as_line(b)
    if a.kind != "line" or b.kind != "line":
        return 0.0
    u, v = a.points[1] - a.points[0], b.points[1] - b.points[0]
    La, Lb = float(np.linalg.norm(u)), float(np.linalg.norm(v))
    if La == 0.0 or Lb == 0.0:
        return 0.0
    s = float(np.linalg.norm(np.cross(u, v))) / (La * Lb)
    return (La + Lb) * s if s < 1e-4 else 0.0


def check_pair(res, i: int, A: list[SSV], B: list[SSV]) -> None:
    """Pair i of ``res`` is the minimum over the element pairs of A x B (world SSVs)."""
    refs = [
        (core_closest_points(a.points, b.points)[0] - a.radius - b.radius, a, b)
        for a in A
        for b in B
    ]
    d_ref, a, b = min(refs, key=lambda x: x[0])
    tol = (
        TOL
        + max(degeneracy(s) for s in A)
        + max(degeneracy(s) for s in B)
        + max(near_parallel(sa, sb) for sa in A for sb in B)
        + max(gjk_touching(sa, sb) for sa in A for sb in B)
    )
    d, n, p1, p2 = res.d[i], res.n[i], res.p1[i], res.p2[i]
    assert (
        np.isfinite(d)
        and np.all(np.isfinite(n))
        and np.all(np.isfinite(p1))
        and np.all(np.isfinite(p2))
    )
    assert d == pytest.approx(d_ref, abs=tol)
    assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(p2 - p1, d * n, atol=1e-12)
    # the element pair that realizes d (ties: any of them) and its core points
    tied = [(ra, rb) for dr, ra, rb in refs if abs(dr - d_ref) <= 2 * tol]
    c1, c2 = res.c1[i], res.c2[i]
    core_ref = d_ref + a.radius + b.radius
    if (
        core_ref > 1e-6
    ):  # separated cores: c1, c2 are a closest pair of the cores, n points from 1 to 2
        assert any(
            _on_core(c1, ra) < 1e-7 + tol
            and _on_core(c2, rb) < 1e-7 + tol
            and res.r1[i] == ra.radius
            and res.r2[i] == rb.radius
            for ra, rb in tied
        ), "witness points are not on the cores of a minimizing element pair"
        assert np.linalg.norm(c2 - c1) == pytest.approx(core_ref, abs=tol)
        np.testing.assert_allclose(n, (c2 - c1) / np.linalg.norm(c2 - c1), atol=1e-7)
    else:  # (nearly) intersecting cores: d >= -(r1 + r2), the normal still exists (checked above)
        assert d >= -(res.r1[i] + res.r2[i]) - 1e-15


def _on_core(p: np.ndarray, s: SSV) -> float:
    return core_closest_points(p[None], s.points)[0]


def evaluate_both(base: RobotModel, A: list[SSV], B: list[SSV], M: pin.SE3):
    """A on the torso and B on the pelvis (link frame) give the self pair; B placed in the world
    by M gives the obstacle pair. Returns the result and the world SSVs."""
    eng = DistanceEngine(two_segment_robot(base, A, B), obstacle_activation=100.0)
    eng.set_obstacle("B", [world(b, M) for b in B])
    res = eng.evaluate(base_pose_q(base, M))
    assert list(res.kind) == [SELF, OBSTACLE]
    assert res.names(0) == ("torso", "pelvis") and res.names(1) == ("torso", "B")
    return res, [world(a, M) for a in A], [world(b, M) for b in B]


# -- hypothesis strategies -------------------------------------------------------------------
coord = st.floats(-0.4, 0.4, allow_nan=False, allow_infinity=False)
radius = st.floats(0.0, 0.15, allow_nan=False, allow_infinity=False)


@st.composite
def ssv_strategy(draw, kind: str | None = None) -> SSV:
    kind = kind or draw(st.sampled_from(sorted(KPOINTS)))
    pts = np.array([[draw(coord) for _ in range(3)] for _ in range(KPOINTS[kind])])
    return SSV(kind, pts, draw(radius))


@st.composite
def pose_strategy(draw) -> pin.SE3:
    q = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
    if np.linalg.norm(q) < 1e-3:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    t = np.array([draw(st.floats(-2, 2)) for _ in range(3)])
    return pin.SE3(pin.Quaternion(q / np.linalg.norm(q)).matrix(), t)


KIND_PAIRS = [
    (a, b)
    for i, a in enumerate(("point", "line", "triangle"))
    for b in ("point", "line", "triangle")[i:]
]


@pytest.mark.parametrize("ka,kb", KIND_PAIRS)
@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_random_element_pairs_match_reference(lola, ka, kb, data):
    a = data.draw(ssv_strategy(ka))
    b = data.draw(ssv_strategy(kb))
    M = data.draw(pose_strategy())
    res, A, B = evaluate_both(lola, [a], [b], M)
    check_pair(res, 0, A, B)
    check_pair(res, 1, A, B)
    np.testing.assert_allclose(res.d[0], res.d[1], atol=1e-12)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    A=st.lists(ssv_strategy(), min_size=1, max_size=3),
    B=st.lists(ssv_strategy(), min_size=1, max_size=3),
    M=pose_strategy(),
)
def test_segment_distance_is_minimum_over_element_pairs(lola, A, B, M):
    res, Aw, Bw = evaluate_both(lola, A, B, M)
    check_pair(res, 0, Aw, Bw)
    check_pair(res, 1, Aw, Bw)


def P(*rows) -> np.ndarray:
    return np.array(rows, dtype=float)


TRI = P([0, 0, 0], [0.3, 0, 0], [0, 0.3, 0])
SPECIAL = {
    # parallel and collinear cores
    "parallel lines": (
        SSV("line", P([0, 0, 0], [0.3, 0, 0]), 0.02),
        SSV("line", P([0.1, 0, 0.1], [0.5, 0, 0.1]), 0.03),
    ),
    "parallel lines penetrating": (
        SSV("line", P([0, 0, 0], [0.3, 0, 0]), 0.05),
        SSV("line", P([0.1, 0, 0.06], [0.5, 0, 0.06]), 0.05),
    ),
    "collinear overlapping lines": (
        SSV("line", P([0, 0, 0], [0.3, 0, 0]), 0.02),
        SSV("line", P([0.1, 0, 0], [0.5, 0, 0]), 0.03),
    ),
    "collinear disjoint lines": (
        SSV("line", P([0, 0, 0], [0.3, 0, 0]), 0.02),
        SSV("line", P([0.4, 0, 0], [0.5, 0, 0]), 0.03),
    ),
    "line parallel to triangle": (
        SSV("line", P([0.05, 0.05, 0.1], [0.2, 0.05, 0.1]), 0.02),
        SSV("triangle", TRI, 0.03),
    ),
    "coplanar parallel triangles": (
        SSV("triangle", TRI, 0.02),
        SSV("triangle", TRI + [0.4, 0, 0], 0.03),
    ),
    "stacked parallel triangles": (
        SSV("triangle", TRI, 0.02),
        SSV("triangle", TRI + [0.05, 0.05, 0.04], 0.03),
    ),
    # touching (d = 0) and penetrating with separate cores
    "touching spheres": (SSV("point", P([0, 0, 0]), 0.1), SSV("point", P([0.25, 0, 0]), 0.15)),
    "touching sphere and triangle": (
        SSV("point", P([0.1, 0.1, 0.12]), 0.1),
        SSV("triangle", TRI, 0.02),
    ),
    "penetrating capsules": (
        SSV("line", P([0, 0, 0], [0.3, 0, 0]), 0.1),
        SSV("line", P([0.15, -0.2, 0.05], [0.15, 0.2, 0.05]), 0.1),
    ),
    # intersecting cores: d = -(r1 + r2), normal must still exist
    "coincident spheres": (
        SSV("point", P([0.1, 0.1, 0.1]), 0.05),
        SSV("point", P([0.1, 0.1, 0.1]), 0.02),
    ),
    "sphere on a line": (
        SSV("point", P([0.1, 0, 0]), 0.05),
        SSV("line", P([0, 0, 0], [0.3, 0, 0]), 0.02),
    ),
    "line nearly along a degenerate triangle": (
        SSV("line", P([0, 0, 1.1920929e-07], [0.25, 0, 0]), 0.0),
        SSV("triangle", P([0, 0, 0], [0, 0, 0], [0.25, 0, 0]), 0.0),
    ),
    "crossing lines": (
        SSV("line", P([0, 0, 0], [0.3, 0, 0]), 0.05),
        SSV("line", P([0.15, -0.1, 0], [0.15, 0.1, 0]), 0.02),
    ),
    "point inside triangle": (SSV("point", P([0.1, 0.1, 0]), 0.05), SSV("triangle", TRI, 0.02)),
    "line through triangle": (
        SSV("line", P([0.1, 0.1, -0.1], [0.1, 0.1, 0.1]), 0.05),
        SSV("triangle", TRI, 0.02),
    ),
    "point on a vertex of a collinear triangle": (
        SSV("point", P([0, 0, 0]), 0.0),
        SSV("triangle", P([0, 0.375, 0], [0, 0, 0], [0, 0.25, 0]), 0.0),
    ),
    "line nearly in a triangle's plane, touching a vertex": (
        SSV("line", P([5.96046448e-08, 0, 0], [0, 0, 0.25]), 0.0),
        SSV("triangle", P([0, 0, 0], [0, 0, 0.25], [0, 0.25, 0]), 0.0),
    ),
    "line in triangle plane": (
        SSV("line", P([0.05, 0.05, 0], [0.1, 0.05, 0]), 0.05),
        SSV("triangle", TRI, 0.02),
    ),
    "crossing triangles": (
        SSV("triangle", TRI, 0.01),
        SSV("triangle", P([0.1, 0.1, -0.1], [0.1, 0.1, 0.1], [0.2, 0.05, 0]), 0.01),
    ),
    "coplanar overlapping triangles": (
        SSV("triangle", TRI, 0.01),
        SSV("triangle", TRI + [0.05, 0.05, 0], 0.01),
    ),
    # degenerate cores
    "zero-length line": (
        SSV("line", P([0, 0, 0], [0, 0, 0]), 0.05),
        SSV("line", P([0.2, -0.1, 0], [0.2, 0.1, 0]), 0.02),
    ),
    "nearly zero-length line": (
        SSV("line", P([0, 0, 0], [1e-12, 0, 0]), 0.05),
        SSV("triangle", TRI + [0, 0, 0.2], 0.02),
    ),
    "collinear triangle": (
        SSV("triangle", P([0, 0, 0], [0.1, 0, 0], [0.3, 0, 0]), 0.02),
        SSV("line", P([0.2, -0.1, 0.1], [0.2, 0.1, 0.1]), 0.02),
    ),
    "nearly collinear triangle": (
        SSV("triangle", P([0, 0, 0], [0.1, 1e-7, 0], [0.3, 0, 0]), 0.02),
        SSV("point", P([0.2, 0.1, 0.0]), 0.02),
    ),
    "point triangle": (
        SSV("triangle", P([0.1, 0.1, 0.1], [0.1, 0.1, 0.1], [0.1, 0.1, 0.1]), 0.02),
        SSV("triangle", TRI, 0.02),
    ),
    "zero radii": (SSV("line", P([0, 0, 0.1], [0.3, 0, 0.1]), 0.0), SSV("triangle", TRI, 0.0)),
}


@pytest.mark.parametrize("name", sorted(SPECIAL))
def test_special_cases(lola, name):
    a, b = SPECIAL[name]
    M = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.5, 1.2), np.array([0.4, -0.3, 1.1]))
    for first, second in ((a, b), (b, a)):
        res, A, B = evaluate_both(lola, [first], [second], M)
        check_pair(res, 0, A, B)
        check_pair(res, 1, A, B)


def test_intersecting_cores_normal_is_push_apart_direction(lola):
    """With crossing cores the normal is the centroid direction, and the gradient is finite."""
    a = SSV("line", P([0, 0, 0], [0.3, 0, 0]), 0.05)
    b = SSV("line", P([0.15, -0.1, 0.0], [0.15, 0.1, 0.0]), 0.02)  # crosses a at (0.15, 0, 0)
    res, _, _ = evaluate_both(lola, [a], [b], pin.SE3.Identity())
    np.testing.assert_allclose(res.d, [-0.07, -0.07], atol=1e-12)
    # centroids (0.15, 0, 0) and (0.15, 0, 0) coincide -> z; contact point at the crossing
    np.testing.assert_allclose(res.n[0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(res.p1[0], [0.15, 0, 0.05], atol=1e-9)
    assert np.all(np.isfinite(res.grad))


def test_analytic_sphere_pair_and_gradient_sign(lola):
    """Two spheres 0.5 m apart along x: d = 0.5 - 0.1 - 0.2, n = +x, p1 = (0.1, 0, 0)."""
    a = SSV("point", P([0, 0, 0]), 0.1)
    b = SSV("point", P([0.5, 0, 0]), 0.2)
    res, _, _ = evaluate_both(lola, [a], [b], pin.SE3.Identity())
    np.testing.assert_allclose(res.d, [0.2, 0.2], atol=1e-15)
    np.testing.assert_allclose(res.n, [[1, 0, 0], [1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(res.p1[1], [0.1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(res.p2[1], [0.3, 0, 0], atol=1e-15)
    # moving the base (both torso and pelvis) along +x: self distance unchanged, obstacle distance
    # -1
    assert res.grad[0, 0] == pytest.approx(0.0, abs=1e-15)
    assert res.grad[1, 0] == pytest.approx(-1.0, abs=1e-15)


# -- the real model: hierarchy and API ---------------------------------------------------------
def random_configuration(robot: RobotModel, rng: np.random.Generator) -> np.ndarray:
    q = robot.neutral()
    q[7:] = rng.uniform(robot.joint_lower, robot.joint_upper)
    q[:3] = [rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0.9, 1.1)]
    quat = rng.normal(size=4) * [0.1, 0.1, 1.0, 0.1] + [0, 0, 0, 1.0]
    q[3:7] = quat / np.linalg.norm(quat)
    return q


def random_obstacle(rng: np.random.Generator, spread: float) -> list[SSV]:
    out = []
    for _ in range(rng.integers(1, 3)):
        kind = ("point", "line", "triangle")[rng.integers(3)]
        c = np.array(
            [rng.uniform(-spread, spread), rng.uniform(-spread, spread), rng.uniform(0.0, 1.8)]
        )
        pts = c + rng.normal(size=(KPOINTS[kind], 3)) * 0.15
        out.append(SSV(kind, pts, float(rng.uniform(0.0, 0.12))))
    return out


def world_segments(robot: RobotModel, data: pin.Data) -> dict[str, list[SSV]]:
    out = {}
    for name, seg in robot.ssv.segments.items():
        M = data.oMf[robot.frame_id(name)]
        out[name] = [s.transformed(M.rotation, M.translation) for s in seg.ssvs]
    return out


def set_distance(A: list[SSV], B: list[SSV]) -> float:
    return min(
        core_closest_points(a.points, b.points)[0] - a.radius - b.radius for a in A for b in B
    )


@pytest.mark.parametrize("seed,count", [(s, 40) for s in range(5)] + [(s, 7) for s in range(5, 9)])
def test_bbl_check_never_drops_a_pair_within_activation(lola, seed, count):
    """41 obstacles use the broadphase tree, 8 (at most 15 shapes) the direct collide() per
    shape."""
    rng = np.random.default_rng(seed)
    eng = DistanceEngine(lola, obstacle_activation=0.15)
    q = random_configuration(lola, rng)
    obstacles = {f"o{i}": random_obstacle(rng, 1.2 if count > 10 else 0.9) for i in range(count)}
    obstacles["far"] = [SSV("point", P([3.0, 3.0, 0.5]), 0.2)]  # always skipped
    for oid, ssvs in obstacles.items():
        eng.set_obstacle(oid, ssvs)
    res = eng.evaluate(q)
    data = lola.model.createData()
    pin.framesForwardKinematics(lola.model, data, q)
    segs = world_segments(lola, data)

    # the BBL: the torso-fixed axis, radius = max over core vertices of (distance to the axis + r)
    M = data.oMf[lola.frame_id(lola.ssv.bbl.segment)]
    axis = lola.ssv.bbl.points @ M.rotation.T + M.translation
    np.testing.assert_allclose(res.bbl_points, axis, atol=1e-12)
    r_ref = max(
        closest_point_segment(v, axis[0], axis[1])[0] + s.radius
        for ssvs in segs.values()
        for s in ssvs
        for v in s.points
    )
    assert res.bbl_radius == pytest.approx(r_ref, abs=1e-12)

    # brute force: every (obstacle segment, obstacle) pair
    got = {res.names(i): res.d[i] for i in range(len(res)) if res.kind[i] == OBSTACLE}
    bbl = SSV("line", axis, res.bbl_radius)
    n_near = 0
    for oid, ssvs in obstacles.items():
        d_bbl = set_distance([bbl], ssvs)
        for seg in lola.ssv.obstacle_segments:
            d = set_distance(segs[seg], ssvs)
            assert d >= d_bbl - 1e-9, "the BBL does not enclose the segment"
            if d < eng.activation:
                n_near += 1
                assert (seg, oid) in got, f"pair {seg}-{oid} at {d:.4f} m was dropped"
            if (seg, oid) in got:
                assert got[(seg, oid)] == pytest.approx(d, abs=TOL)
        # exactly the obstacles within the activation distance of the BBL are active
        assert ((lola.ssv.obstacle_segments[0], oid) in got) == (d_bbl < eng.activation)
    assert 0 < res.obstacles_active < len(obstacles)  # the check both keeps and skips obstacles
    assert n_near > 0

    # self pairs: every one evaluated, each the minimum over its elements
    assert res.n_self == len(lola.ssv.self_pairs)
    for i, (a, b) in enumerate(lola.ssv.self_pairs):
        assert res.names(i) == (a, b)
        assert res.d[i] == pytest.approx(set_distance(segs[a], segs[b]), abs=TOL)


def test_cached_tree_cull_equals_the_exact_query_along_a_walk(lola):
    """The tree's candidates are reused while the BBL stays inside the cached query capsule: along
    a walk (base moving 2.4 m forward, legs and arms moving) past 200 obstacles (tree mode), the
    active obstacles are those of an uncached query in every configuration, and also those within
    the activation distance of the BBL by an independent distance; the tree was queried far less
    often than once per evaluation, but more than once, and obstacles entered and left the active
    set."""
    rng = np.random.default_rng(11)
    eng = DistanceEngine(lola, obstacle_activation=0.05)
    ref = DistanceEngine(lola, obstacle_activation=0.05)
    for i in range(200):
        c = np.array([rng.uniform(-0.5, 3.0), rng.uniform(-0.9, 0.9), rng.uniform(0.0, 1.6)])
        ssvs = [SSV("point", c[None, :], float(rng.uniform(0.01, 0.08)))]
        eng.set_obstacle(f"o{i}", ssvs)
        ref.set_obstacle(f"o{i}", ssvs)
    q0 = random_configuration(lola, np.random.default_rng(1))
    q0[7:] = 0.0
    u = np.zeros(lola.model.nv)
    data = lola.model.createData()
    seen: set = set()
    changes, last = 0, None
    for k in range(300):
        u[6:] = 0.97 * u[6:] + rng.normal(size=lola.model.nv - 6) * 0.03
        q = pin.integrate(lola.model, q0, u)
        q[0] += 0.008 * k
        q[7:] = np.clip(q[7:], lola.joint_lower, lola.joint_upper)
        pin.computeJointJacobians(lola.model, data, q)
        res = eng.evaluate_data(data, (0.02, 0.05))
        ref._broadphase.cache = None  # the reference queries the tree every time
        full = ref.evaluate_data(data)
        active = {res.obstacle_ids[j] for j in res.second[res.kind == OBSTACLE]}
        assert active == {full.obstacle_ids[j] for j in full.second[full.kind == OBSTACLE]}
        np.testing.assert_array_equal(res.d, full.d)
        axis = full.bbl_points
        bbl = SSV("line", axis, full.bbl_radius)
        for i in rng.choice(200, 10, replace=False):  # spot checks by the independent distance
            d_bbl = set_distance([bbl], ref._obstacles[f"o{i}"].ssvs)
            if abs(d_bbl - eng.activation) > 1e-6:
                assert (f"o{i}" in active) == (d_bbl < eng.activation)
        seen |= active
        changes += last is not None and active != last
        last = active
    assert 1 < eng.cull_queries < 300 / 5, eng.cull_queries
    assert ref.cull_queries == 300
    assert len(seen) > 5 and changes > 5


def test_obstacle_set_add_move_remove_clear(lola):
    eng = DistanceEngine(lola)
    q = lola.neutral()
    q[2] = 1.0
    assert len(eng.evaluate(q)) == len(lola.ssv.self_pairs)
    near = [SSV("point", P([0.25, -0.09, 0.1]), 0.05)]  # in front of the right foot
    eng.set_obstacle("ball", near)
    res = eng.evaluate(q)
    assert res.obstacles_total == 1 and res.obstacles_active == 1
    assert [res.names(i)[1] for i in range(len(res)) if res.kind[i] == OBSTACLE] == ["ball"] * 8
    data = lola.model.createData()
    pin.framesForwardKinematics(lola.model, data, q)
    segs = world_segments(lola, data)

    def closest(ssvs: list[SSV]) -> float:
        return min(set_distance(segs[s], ssvs) for s in lola.ssv.obstacle_segments)

    assert res.d[res.kind == OBSTACLE].min() == pytest.approx(closest(near), abs=TOL)
    # moved (set again under the same id): the distances follow the new position
    moved = [SSV("point", P([0.30, -0.09, 0.1]), 0.05)]
    eng.set_obstacle("ball", moved)
    res = eng.evaluate(q)
    assert res.obstacle_ids == ("ball",)
    assert res.d[res.kind == OBSTACLE].min() == pytest.approx(closest(moved), abs=TOL)
    assert closest(moved) > closest(near) + 0.01
    # far away: skipped by the BBL check
    eng.set_obstacle("far", [SSV("line", P([3, 0, 0.1], [3, 1, 0.1]), 0.1)])
    res = eng.evaluate(q)
    assert res.obstacles_total == 2 and res.obstacles_active == 1
    eng.remove_obstacle("ball")
    res = eng.evaluate(q)
    assert res.obstacles_active == 0 and len(res) == len(lola.ssv.self_pairs)
    with pytest.raises(KeyError, match="no obstacle 'ball'"):
        eng.remove_obstacle("ball")
    eng.remove_obstacle("ball", missing_ok=True)
    eng.set_obstacle("ball", near)
    eng.clear_obstacles()
    res = eng.evaluate(q)
    assert res.obstacles_total == 0 and eng.obstacle_ids == ()


def test_moving_obstacles_do_not_keep_their_old_shapes_alive(lola):
    """coal's binding keeps every object registered in its AABB tree alive until the tree dies;
    the engine rebuilds the tree, so 40 obstacles moved 3,000 times (the tree path: more than
    DIRECT_CULL_MAX_SHAPES shapes) leave only a bounded number of dead objects alive, and the
    distances still equal those of a new engine given the final obstacle set."""
    import gc
    import weakref

    rng = np.random.default_rng(7)
    eng = DistanceEngine(lola, obstacle_activation=0.15)
    q = random_configuration(lola, rng)
    obstacles = {f"o{i}": random_obstacle(rng, 1.2) for i in range(40)}
    for oid, ssvs in obstacles.items():
        eng.set_obstacle(oid, ssvs)
    eng.evaluate(q)
    dropped = []
    for k in range(3000):
        oid = f"o{k % 40}"
        dropped += [
            weakref.ref(o) for o in eng._obstacles[oid].objects
        ]  # the shapes this move replaces
        obstacles[oid] = [
            s.transformed(np.eye(3), rng.normal(0.0, 0.01, 3)) for s in obstacles[oid]
        ]
        eng.set_obstacle(oid, obstacles[oid])
        if k % 7 == 0:
            eng.evaluate(q)
    res = eng.evaluate(q)
    gc.collect()
    alive = sum(w() is not None for w in dropped)
    n_shapes = sum(len(v) for v in obstacles.values())
    assert alive <= 2 * n_shapes + 64, f"{alive} of {len(dropped)} replaced shapes still alive"
    fresh = DistanceEngine(lola, obstacle_activation=0.15)
    for oid, ssvs in obstacles.items():
        fresh.set_obstacle(oid, ssvs)
    ref = fresh.evaluate(q)
    got = {res.names(i): res.d[i] for i in range(len(res))}
    want = {ref.names(i): ref.d[i] for i in range(len(ref))}
    assert got.keys() == want.keys() and any(k[1].startswith("o") for k in got)
    for k, d in want.items():
        assert got[k] == pytest.approx(d, abs=1e-12)


def _bad_ssv(**fields) -> SSV:
    s = SSV("point", P([0, 0, 0]), 0.1)
    for k, v in fields.items():
        object.__setattr__(s, k, v)
    return s


@pytest.mark.parametrize(
    "oid,ssvs,match",
    [
        ("", [SSV("point", P([0, 0, 0]), 0.1)], "obstacle id must be a non-empty string"),
        (3, [SSV("point", P([0, 0, 0]), 0.1)], "obstacle id must be a non-empty string"),
        ("x", [], "ssvs must be a non-empty list of SSV"),
        ("x", SSV("point", P([0, 0, 0]), 0.1), "ssvs must be a non-empty list of SSV"),
        ("x", [{"type": "point"}], r"ssv\[0\]: must be an SSV, got dict"),
        ("x", [_bad_ssv(radius=-0.1)], r"ssv\[0\].radius: must be a finite number >= 0, got -0.1"),
        (
            "x",
            [_bad_ssv(radius=math.inf)],
            r"ssv\[0\].radius: must be a finite number >= 0, got inf",
        ),
        ("x", [_bad_ssv(points=P([math.nan, 0, 0]))], r"ssv\[0\].points: must be finite"),
        (
            "x",
            [_bad_ssv(points=P([0, 0, 0], [1, 0, 0]))],
            r"ssv\[0\].points: a point needs shape \(1, 3\), got \(2, 3\)",
        ),
        ("x", [_bad_ssv(kind="box")], r"ssv\[0\].kind: must be point, line or triangle, got 'box'"),
    ],
)
def test_set_obstacle_rejects_bad_input(lola, oid, ssvs, match):
    eng = DistanceEngine(lola)
    with pytest.raises(ValueError, match=match):
        eng.set_obstacle(oid, ssvs)
    assert eng.obstacle_ids == ()


def test_bad_arguments(lola):
    with pytest.raises(ValueError, match="obstacle_activation must be a finite number > 0"):
        DistanceEngine(lola, obstacle_activation=-0.1)
    with pytest.raises(ValueError, match="obstacle_activation must be a finite number > 0"):
        DistanceEngine(lola, obstacle_activation=math.nan)
    eng = DistanceEngine(lola)
    with pytest.raises(ValueError, match=r"q must have shape \(31,\), got \(30,\)"):
        eng.evaluate(np.zeros(30))
    q = lola.neutral()
    q[9] = math.nan
    with pytest.raises(ValueError, match=r"q must be finite.*\[9\]"):
        eng.evaluate(q)


def test_evaluate_data_matches_evaluate(lola):
    """The controller's entry (its own data after computeJointJacobians) gives the same arrays."""
    rng = np.random.default_rng(7)
    eng = DistanceEngine(lola)
    for i in range(5):
        eng.set_obstacle(f"o{i}", random_obstacle(rng, 0.5))
    q = random_configuration(lola, rng)
    data = lola.model.createData()
    pin.computeJointJacobians(lola.model, data, q)
    a = eng.evaluate_data(data)
    b = eng.evaluate(q)
    for f in ("kind", "first", "second", "d", "p1", "p2", "n", "grad"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.obstacles_active > 0
    assert a.grad.shape == (len(a), lola.model.nv)
    assert len(a.labels()) == len(a)


@pytest.mark.parametrize("detail", [None, (100.0, 100.0)])
def test_results_follow_the_robot_after_penetration(lola, detail):
    """Regression: coal's GJK results keep a negative minimum unless cleared. The same triangle pair
    evaluated penetrating, then apart, then penetrating again must follow the reference each time
    (also in the RCA's detail mode, here with every pair detailed)."""
    a = SSV("triangle", P([0, 0, 0], [0.3, 0, 0], [0, 0.3, 0]), 0.03)
    b = SSV("triangle", P([0.1, 0.1, 0.02], [0.4, 0.1, 0.02], [0.1, 0.4, 0.05]), 0.02)
    robot = two_segment_robot(lola, [a], [a])
    eng = DistanceEngine(robot, obstacle_activation=100.0)
    eng.set_obstacle("b", [b])
    data = robot.model.createData()
    for z in (0.0, 0.5, 0.01, 1.0, -0.02, 0.3):
        M = pin.SE3(np.eye(3), np.array([0.0, 0.0, z]))
        pin.computeJointJacobians(robot.model, data, base_pose_q(lola, M))
        res = eng.evaluate_data(data, detail)
        check_pair(res, 1, [world(a, M)], [b])


def test_model_without_self_pairs(lola):
    ssv = SSVModel(
        segments={"torso": Segment("torso", (SSV("point", P([0, 0, 0]), 0.1),))},
        self_pairs=(),
        obstacle_segments=("torso",),
        bbl=BoundingLine("torso", P([0, 0, -1], [0, 0, 1])),
    )
    eng = DistanceEngine(RobotModel(model=lola.model, ssv=ssv, mjcf_path=lola.mjcf_path))
    q = base_pose_q(lola, pin.SE3.Identity())
    res = eng.evaluate(q)
    assert len(res) == 0 and res.p1.shape == (0, 3) and res.grad.shape == (0, lola.model.nv)
    eng.set_obstacle("o", [SSV("point", P([0.3, 0, 0]), 0.1)])
    res = eng.evaluate(q)
    assert len(res) == 1 and res.d[0] == pytest.approx(0.1, abs=1e-15)


def test_bench_scene_and_output(lola):
    """``lola bench distance``: standing pose with flat feet on the floor, the Exp. 1 line 0.05 m in
    front of the toes (and so active), and the JSON fields the contract names."""
    from deploy.bench import distance as bench

    q = bench.standing_configuration(lola)
    data = lola.model.createData()
    pin.framesForwardKinematics(lola.model, data, q)
    for side in ("r", "l"):
        M = data.oMf[lola.frame_id(f"{side}_sole")]
        assert M.translation[2] == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(M.rotation, np.eye(3), atol=1e-12)
    assert q[lola.joint_q_index("r_knee")] == pytest.approx(0.4) and q[
        lola.joint_q_index("l_knee")
    ] == pytest.approx(-0.4)
    assert np.all(q[7:] >= lola.joint_lower) and np.all(q[7:] <= lola.joint_upper)
    (line,) = bench.exp1_obstacle(lola, q)
    assert line.radius == 0.10 and np.all(line.points[:, 2] == 0.07)
    toes = max(
        float(
            np.max(
                (
                    s.points @ data.oMf[lola.frame_id(seg)].rotation.T
                    + data.oMf[lola.frame_id(seg)].translation
                )[:, 0]
            )
        )
        + s.radius
        for seg in ("r_foot", "r_toe", "l_foot", "l_toe")
        for s in lola.ssv.segments[seg].ssvs
    )
    assert line.points[0, 0] - line.radius - toes == pytest.approx(0.05, abs=1e-12)
    out = bench.run(evals=3, keep_gc=True, counts=(0, 1, 10))
    assert [r["obstacles"] for r in out["results"]] == [0, 1, 10]
    for r in out["results"]:
        assert {"obstacles", "median_us", "p99_us", "max_us", "active_pairs"} <= set(r)
    one = out["results"][1]
    assert one["active_obstacles"] == 1 and one["active_pairs"] == len(lola.ssv.self_pairs) + 8
    assert 0.05 <= one["min_obstacle_distance_m"] < 0.06
    assert {"cpu", "cores"} <= set(out["machine"])
