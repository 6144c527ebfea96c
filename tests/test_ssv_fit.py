"""True object geometry and conservative SSV fits, checked against independent references.

References: coal's exact distances (a tiny sphere against coal shapes built here from the object or
the SSV), closed-form plane/axis formulas written in this file, and samplers of the object's volume
and surface written here from the shape definitions (not from the fitter).
"""

from __future__ import annotations

import math

import coal
import numpy as np
import pytest

from perception_stub.ssv_fit import FitError, evaluate_fit, fit_local, fit_object
from rt_core.model.ssv_model import SSV
from rt_core.world.objects import ObjectError, RealObject
from rt_core.world.scenario import load_scenario

RNG_SEED = 1234


# ---- independent references ----------------------------------------------------------------------


def _rot(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _tf(R: np.ndarray, t: np.ndarray) -> coal.Transform3s:
    tf = coal.Transform3s()
    tf.setTransform(np.ascontiguousarray(R, dtype=float), np.ascontiguousarray(t, dtype=float))
    return tf


def _convex(verts: np.ndarray) -> coal.Convex:
    v = coal.StdVec_Vec3s()
    for p in verts:
        v.append(np.array(p, dtype=float))
    hull = coal.Convex.convexHull(v, False, None)
    return hull


def _frame_z(axis: np.ndarray) -> np.ndarray:
    z = axis / np.linalg.norm(axis)
    h = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(h, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def coal_ssv_distance(p: np.ndarray, ssv: SSV) -> float:
    """Distance of point p to the SSV, computed by coal
    (core shape with swept sphere or capsule)."""
    probe = coal.Sphere(1e-12)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    pts = ssv.points
    if ssv.kind == "point":
        shape, tf = coal.Sphere(ssv.radius), _tf(np.eye(3), pts[0])
    elif ssv.kind == "line":
        L = float(np.linalg.norm(pts[1] - pts[0]))
        shape, tf = (
            coal.Capsule(ssv.radius, L),
            _tf(_frame_z(pts[1] - pts[0]), 0.5 * (pts[0] + pts[1])),
        )
    else:
        c = pts.mean(axis=0)
        v = coal.StdVec_Vec3s()
        for q in pts - c:
            v.append(np.array(q, dtype=float))
        tris = coal.StdVec_Triangle()
        tris.append(coal.Triangle(0, 1, 2))
        shape = coal.Convex(v, tris)
        shape.setSweptSphereRadius(ssv.radius)
        tf = _tf(np.eye(3), c)
    return coal.distance(probe, _tf(np.eye(3), p), shape, tf, req, res)


def in_ssv_set(p: np.ndarray, ssvs, tol: float = 1e-9) -> bool:
    return min(coal_ssv_distance(p, s) for s in ssvs) <= tol


def prism_vertices(size) -> np.ndarray:
    d, w, h = size
    return np.array(
        [[sx * d / 2, y, z] for sx in (-1, 1) for (y, z) in ((-w / 2, 0), (w / 2, 0), (0, h))]
    )


def box_vertices(size) -> np.ndarray:
    d, w, h = size
    return np.array(
        [[sx * d / 2, sy * w / 2, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0, h)]
    )


def local_inside(shape: str, size, q: np.ndarray) -> np.ndarray:
    """Inclusion written from the shape definitions (plane and axis inequalities)."""
    x, y, z = q.T
    if shape == "box":
        d, w, h = size
        return (abs(x) <= d / 2) & (abs(y) <= w / 2) & (z >= 0) & (z <= h)
    if shape == "prism":
        d, w, h = size
        return (abs(x) <= d / 2) & (z >= 0) & (abs(y) <= w / 2 * (1 - z / h))
    if shape == "cylinder":
        R, h = size
        return (x * x + y * y <= R * R) & (z >= 0) & (z <= h)
    R = size[0]
    return x * x + y * y + (z - R) ** 2 <= R * R


def local_bbox(shape: str, size) -> tuple[np.ndarray, np.ndarray]:
    if shape in ("box", "prism"):
        d, w, h = size
        return np.array([-d / 2, -w / 2, 0]), np.array([d / 2, w / 2, h])
    R = size[0]
    h = size[1] if shape == "cylinder" else 2 * R
    return np.array([-R, -R, 0]), np.array([R, R, h])


def sample_inside(shape, size, n, rng) -> np.ndarray:
    lo, hi = local_bbox(shape, size)
    q = lo + rng.uniform(0, 1, (4 * n, 3)) * (hi - lo)
    return q[local_inside(shape, size, q)][:n]


def sample_surface(shape, size, n, rng) -> np.ndarray:
    """Points on the true surface, including edges and corners."""
    if shape == "box":
        V = box_vertices(size)
        pts = [V]
        q = sample_inside(shape, size, n, rng)
        lo, hi = local_bbox(shape, size)
        k = rng.integers(0, 3, len(q))
        side = rng.integers(0, 2, len(q))
        q[np.arange(len(q)), k] = np.where(side == 1, hi[k], lo[k])
        pts.append(q)
        return np.vstack(pts)
    if shape == "prism":
        d, w, h = size
        V = prism_vertices(size)
        s = rng.uniform(0, 1, n)
        x = rng.uniform(-d / 2, d / 2, n)
        face = rng.integers(0, 4, n)
        a, b = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        flip = a + b > 1
        a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
        tri_y = -w / 2 * (1 - a - b) + w / 2 * a
        tri_z = h * b
        y = np.select(
            [face == 0, face == 1, face == 2],
            [-w / 2 + w * s, -w / 2 * (1 - s), w / 2 * (1 - s)],
            tri_y,
        )
        z = np.select([face == 0, face == 1, face == 2], [np.zeros(n), h * s, h * s], tri_z)
        x = np.where(face == 3, np.sign(rng.uniform(-1, 1, n)) * d / 2, x)
        return np.vstack([V, np.column_stack([x, y, z])])
    if shape == "cylinder":
        R, h = size
        phi = rng.uniform(0, 2 * np.pi, n)
        rho = np.where(rng.uniform(0, 1, n) < 0.5, R, R * np.sqrt(rng.uniform(0, 1, n)))
        z = np.where(rho == R, rng.uniform(0, h, n), np.where(rng.uniform(0, 1, n) < 0.5, 0.0, h))
        rim = np.column_stack(
            [R * np.cos(phi), R * np.sin(phi), np.where(rng.uniform(0, 1, n) < 0.5, 0.0, h)]
        )
        return np.vstack(
            [np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z]), rim[: n // 4]]
        )
    R = size[0]
    u = rng.normal(size=(n, 3))
    return R * u / np.linalg.norm(u, axis=1, keepdims=True) + [0, 0, R]


SHAPES = [
    RealObject("exp1_box", "box", (0.08, 0.35, 0.161), [1.2, -0.11, 0.0]),
    RealObject("cube", "box", (0.2, 0.2, 0.2), [0.4, 0.3, 0.0], yaw=0.7),
    RealObject("slab", "box", (0.6, 0.3, 0.05), [0.0, 0.0, 0.1], yaw=-1.2),
    RealObject("exp2_prism", "prism", (0.09, 0.13, 0.30), [1.2, 0.0, 0.0]),
    RealObject("ridge", "prism", (1.0, 0.1, 0.1), [0.5, 0.2, 0.0], yaw=0.4),
    RealObject("wedge", "prism", (0.2, 0.4, 0.1), [0.5, 0.2, 0.0], yaw=2.0),
    RealObject("post", "cylinder", (0.05, 1.0), [1.0, 0.0, 0.0]),
    RealObject("can", "cylinder", (0.05, 0.1), [1.0, 0.5, 0.0]),
    RealObject("disk", "cylinder", (0.3, 0.05), [1.0, 0.5, 0.0]),
    RealObject("ball", "sphere", (0.1,), [1.0, -0.5, 0.0]),
]


def world(obj: RealObject, q: np.ndarray) -> np.ndarray:
    return q @ _rot(obj.yaw).T + obj.position


# ---- true geometry -------------------------------------------------------------------------------


def coal_object(obj: RealObject):
    R = _rot(obj.yaw)
    if obj.shape == "box":
        d, w, h = obj.size
        return coal.Box(d, w, h), _tf(R, obj.position + R @ [0, 0, h / 2])
    if obj.shape == "prism":
        return _convex(prism_vertices(obj.size)), _tf(R, obj.position)
    if obj.shape == "cylinder":
        r, h = obj.size
        return coal.Cylinder(r, h), _tf(R, obj.position + [0, 0, h / 2])
    return coal.Sphere(obj.size[0]), _tf(R, obj.position + [0, 0, obj.size[0]])


@pytest.mark.parametrize("obj", SHAPES, ids=lambda o: o.id)
def test_signed_distance_outside_matches_coal(obj: RealObject) -> None:
    rng = np.random.default_rng(RNG_SEED)
    lo, hi = local_bbox(obj.shape, obj.size)
    q = lo - 0.3 + rng.uniform(0, 1, (300, 3)) * (hi - lo + 0.6)
    q = q[~local_inside(obj.shape, obj.size, q)]
    p = world(obj, q)
    shape, tf = coal_object(obj)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    ref = np.array(
        [coal.distance(coal.Sphere(1e-12), _tf(np.eye(3), x), shape, tf, req, res) for x in p]
    )
    got = obj.signed_distance(p)
    assert np.all(got > 0)
    np.testing.assert_allclose(got, ref, atol=1e-6)


@pytest.mark.parametrize("obj", SHAPES, ids=lambda o: o.id)
def test_signed_distance_inside_is_minus_depth(obj: RealObject) -> None:
    """Inside, -sdf is the distance to the nearest face: checked by the faces' own equations."""
    rng = np.random.default_rng(RNG_SEED + 1)
    q = sample_inside(obj.shape, obj.size, 300, rng)
    x, y, z = q.T
    if obj.shape == "box":
        d, w, h = obj.size
        depth = np.min([d / 2 - abs(x), w / 2 - abs(y), z, h - z], axis=0)
    elif obj.shape == "prism":
        d, w, h = obj.size
        L = math.hypot(w / 2, h)  # the slanted faces: h |y| + (w/2) z = (w/2) h
        slanted = ((w / 2) * h - h * abs(y) - (w / 2) * z) / L
        depth = np.min([d / 2 - abs(x), z, slanted], axis=0)
    elif obj.shape == "cylinder":
        R, h = obj.size
        depth = np.min([R - np.hypot(x, y), z, h - z], axis=0)
    else:
        R = obj.size[0]
        depth = R - np.linalg.norm(q - [0, 0, R], axis=1)
    np.testing.assert_allclose(obj.signed_distance(world(obj, q)), -depth, atol=1e-12)


def test_object_validation_names_the_field() -> None:
    with pytest.raises(ObjectError, match=r"object 'b' size\[1\]: must be > 0"):
        RealObject("b", "box", (0.1, -0.2, 0.3), [0, 0, 0])
    with pytest.raises(ObjectError, match=r"object 'c' size: a cylinder needs 2"):
        RealObject("c", "cylinder", (0.1, 0.2, 0.3), [0, 0, 0])
    with pytest.raises(ObjectError, match=r"vanish_at: must be later"):
        RealObject("s", "sphere", (0.1,), [0, 0, 0], appear_at=2.0, vanish_at=1.0)
    with pytest.raises(ObjectError, match=r"position: must be 3 finite"):
        RealObject("s", "sphere", (0.1,), [0, 0, float("nan")])


def test_motion_and_lifetime() -> None:
    o = RealObject(
        "m",
        "sphere",
        (0.1,),
        [1.0, 0.0, 0.0],
        appear_at=2.0,
        vanish_at=5.0,
        velocity=[0.5, -0.1, 0.0],
    )
    assert (
        not o.exists_at(1.999) and o.exists_at(2.0) and o.exists_at(4.999) and not o.exists_at(5.0)
    )
    np.testing.assert_allclose(o.position_at(4.0), [2.0, -0.2, 0.0])
    moved = o.at(4.0)
    # the moved object's surface passes through the point 0.1 beyond its centre at t = 4
    assert moved.signed_distance(np.array([2.1, -0.2, 0.1])) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(moved.position_at(5.0), o.position_at(5.0))
    with pytest.raises(ObjectError, match="does not exist"):
        o.at(6.0)


# ---- fits cover the object -----------------------------------------------------------------------


@pytest.mark.parametrize("max_ssvs", [1, 2, 4])
@pytest.mark.parametrize("obj", SHAPES, ids=lambda o: o.id)
def test_fit_covers_sampled_object_points(obj: RealObject, max_ssvs: int) -> None:
    fit = fit_object(obj, max_ssvs=max_ssvs)
    assert 1 <= len(fit.ssvs) <= max_ssvs
    rng = np.random.default_rng(RNG_SEED + max_ssvs)
    q = np.vstack(
        [
            sample_inside(obj.shape, obj.size, 150, rng),
            sample_surface(obj.shape, obj.size, 150, rng),
        ]
    )
    p = world(obj, q)
    outside = [x for x in p if not in_ssv_set(x, fit.ssvs)]
    assert not outside, f"{len(outside)} of {len(p)} object points outside the fit {fit.method}"


@pytest.mark.parametrize("obj", SHAPES, ids=lambda o: o.id)
def test_fit_excess_bound_holds_and_is_reached(obj: RealObject) -> None:
    """Points drawn in the SSV set (core point + a vector of length <= r) lie within eps of the
    object, and the farthest of many such points comes close to eps."""
    fit = fit_object(obj, max_ssvs=4)
    rng = np.random.default_rng(RNG_SEED + 7)
    pts = []
    for s in fit.ssvs:
        n = 4000
        if s.kind == "point":
            core = np.repeat(s.points, n, axis=0)
        elif s.kind == "line":
            t = rng.uniform(0, 1, (n, 1))
            core = s.points[0] + t * (s.points[1] - s.points[0])
        else:
            a, b = rng.uniform(0, 1, (2, n))
            flip = a + b > 1
            a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
            core = (
                s.points[0]
                + a[:, None] * (s.points[1] - s.points[0])
                + b[:, None] * (s.points[2] - s.points[0])
            )
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        pts.append(core + s.radius * u)  # on the sphere of radius r around a core point
    d = obj.signed_distance(np.vstack(pts))
    assert d.max() <= fit.max_excess + 1e-9
    assert d.max() >= 0.85 * fit.max_excess


def test_sphere_fit_is_exact_and_exp2_fit_is_the_papers_triangle() -> None:
    ball = SHAPES[-1]
    f = fit_object(ball)
    assert (
        f.max_excess == 0.0 and f.ssvs[0].kind == "point" and f.ssvs[0].radius == pytest.approx(0.1)
    )
    tri = load_scenario("exp2").objects[0]
    f = fit_object(tri, max_ssvs=1)
    assert f.ssvs[0].kind == "triangle" and f.ssvs[0].radius == pytest.approx(0.045)
    hand = tri.ssv[0].points
    assert sorted(map(tuple, np.round(f.ssvs[0].points, 12))) == sorted(
        map(tuple, np.round(hand, 12))
    )


def test_more_ssvs_never_increase_the_excess() -> None:
    for obj in SHAPES:
        e = [fit_object(obj, max_ssvs=m).max_excess for m in (1, 2, 3, 4, 6)]
        assert all(a >= b - 1e-12 for a, b in zip(e, e[1:])), (obj.id, e)


def test_target_excess_picks_the_fewest_ssvs() -> None:
    box = SHAPES[0]  # 0.08 deep: one rectangle across x has eps 0.04, two have 0.02
    assert len(fit_object(box, max_ssvs=4, target_excess=0.05).ssvs) == 2
    assert len(fit_object(box, max_ssvs=4, target_excess=0.03).ssvs) == 4
    assert len(fit_object(box, max_ssvs=4, target_excess=0.0).ssvs) == 4


def test_fit_options_are_checked() -> None:
    with pytest.raises(FitError, match="max_ssvs"):
        fit_local("box", (1, 1, 1), max_ssvs=0)
    with pytest.raises(FitError, match="target_excess"):
        fit_local("box", (1, 1, 1), target_excess=float("nan"))
    with pytest.raises(FitError, match="unknown shape"):
        fit_local("torus", (1, 1))


# ---- the paper's hand-made SSVs ------------------------------------------------------------------


def test_exp1_hand_made_line_ssv_covers_the_box_with_a_thin_margin() -> None:
    """The box and the capsule are convex, so the box is inside iff its 8 corners are."""
    box = load_scenario("exp1").objects[0]
    (ssv,) = box.ssv
    corners = world(box, box_vertices(box.size))
    d = np.array([coal_ssv_distance(c, ssv) for c in corners])
    assert np.all(d <= 0.0)
    top = d[corners[:, 2] > 0.1]
    assert top.max() == pytest.approx(math.hypot(0.04, 0.091) - 0.10, abs=1e-9)  # -0.6 mm
    assert evaluate_fit(box, box.ssv, samples=20000).coverage == 1.0
    # 1 mm lower, the top edges would stick out
    lowered = SSV("line", ssv.points - [0, 0, 0.001], ssv.radius)
    assert max(coal_ssv_distance(c, lowered) for c in corners) > 0.0
    assert evaluate_fit(box, (lowered,), samples=20000).coverage < 1.0


def test_exp2_hand_made_triangle_ssv_covers_the_prism() -> None:
    prism = load_scenario("exp2").objects[0]
    corners = world(prism, prism_vertices(prism.size))
    assert max(coal_ssv_distance(c, prism.ssv[0]) for c in corners) <= 1e-12


# ---- evaluate_fit against closed forms -----------------------------------------------------------


def test_evaluate_fit_coverage_and_volume_against_closed_forms() -> None:
    R = 0.1
    ball = RealObject("b", "sphere", (R,), [0.3, 0.2, 0.0])
    centre = np.array([[0.3, 0.2, R]])
    small = evaluate_fit(ball, (SSV("point", centre, 0.9 * R),), samples=60000, seed=3)
    assert small.coverage == pytest.approx(0.9**3, abs=0.01)
    assert small.uncovered_max == pytest.approx(0.1 * R, rel=0.05)
    big = evaluate_fit(ball, (SSV("point", centre, 1.2 * R),), samples=60000, seed=4)
    cap_h = 0.2 * R  # the part of the big sphere below the floor is a cap of height 0.2 R
    v_above = 4 / 3 * math.pi * (1.2 * R) ** 3 - math.pi * cap_h**2 * (3 * 1.2 * R - cap_h) / 3
    assert big.coverage == 1.0
    assert big.volume_excess == pytest.approx(v_above / (4 / 3 * math.pi * R**3) - 1, abs=0.03)
    assert big.max_excess == pytest.approx(0.2 * R, rel=0.05)


def test_ssv_set_distance_matches_coal() -> None:
    """The fitter's own point-to-SSV distance (used by evaluate_fit and the timeline tests)."""
    from perception_stub.ssv_fit import ssv_set_distance

    rng = np.random.default_rng(RNG_SEED + 9)
    ssvs = [
        SSV("point", rng.normal(size=(1, 3)) * 0.2, 0.05),
        SSV("line", rng.normal(size=(2, 3)) * 0.2, 0.03),
        SSV("triangle", rng.normal(size=(3, 3)) * 0.2, 0.02),
    ]
    p = rng.normal(size=(200, 3)) * 0.3
    for s in ssvs:
        ref = np.array([coal_ssv_distance(x, s) for x in p])
        outside = ref > 0  # coal's separated-case distances are exact
        np.testing.assert_allclose(ssv_set_distance(p, [s])[outside], ref[outside], atol=1e-9)
    ref = np.array([min(coal_ssv_distance(x, s) for s in ssvs) for x in p])
    outside = ref > 0
    np.testing.assert_allclose(ssv_set_distance(p, ssvs)[outside], ref[outside], atol=1e-9)
