"""Conservative SSV approximations of real objects, and a Monte-Carlo measure of their excess.

A fit is conservative (the union of its SSVs contains the object); its excess eps is the
one-sided Hausdorff distance from the SSV set to the object. Every candidate's core lies inside
(the polygon: just around) the object, which gives eps in closed form; the fitter picks, among
the candidates with at most ``max_ssvs`` SSVs, the smallest eps (fewest SSVs on ties), or the
fewest SSVs that reach ``target_excess``. Candidates, in the object's local frame: a box's slabs
(rectangles, r = a_k / n) or axis capsule; a prism's slabs along x or z, or a capsule; a
cylinder's axis capsule (best eps = (sqrt 2 - 1) R), or for a squat one a sphere or an n-gon; a
sphere's point. ``evaluate_fit`` measures coverage and excess by sampling, independently of the
construction. Each candidate's bound, and the paper's hand-made SSVs measured: docs/perception.md,
"What perception senses"."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rt_core.model.ssv_model import SSV
from rt_core.world.objects import RealObject, local_signed_distance, prism_triangle_yz


class FitError(ValueError):
    """Bad fitting options."""


@dataclass(frozen=True)
class Fit:
    """A conservative SSV approximation: ``ssvs`` (world frame, or local for ``fit_local``),
    ``max_excess`` eps (m, exact bound of how far the set reaches beyond the object), ``method``."""

    ssvs: tuple[SSV, ...]
    max_excess: float
    method: str


def _rectangle(centre: np.ndarray, u: np.ndarray, v: np.ndarray, r: float) -> list[SSV]:
    """Two triangle-SSVs over the rectangle centre +- u +- v."""
    c00, c10, c11, c01 = centre - u - v, centre + u - v, centre + u + v, centre - u + v
    return [
        SSV("triangle", np.array([c00, c10, c11]), r),
        SSV("triangle", np.array([c00, c11, c01]), r),
    ]


def _box_candidates(size: tuple[float, ...], max_ssvs: int) -> list[Fit]:
    half = np.array(size) / 2.0
    centre = np.array([0.0, 0.0, half[2]])
    axes = np.eye(3)
    out: list[Fit] = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        # capsule along k
        r = math.hypot(half[i], half[j])
        seg = np.array([centre - half[k] * axes[k], centre + half[k] * axes[k]])
        out.append(Fit((SSV("line", seg, r),), r, f"capsule along {'xyz'[k]}"))
        # rectangle slabs along k
        for n in range(1, max_ssvs // 2 + 1):
            r = half[k] / n
            parts: list[SSV] = []
            for s in range(n):
                c = centre + (-half[k] + r * (2 * s + 1)) * axes[k]
                parts += _rectangle(c, half[i] * axes[i], half[j] * axes[j], r)
            out.append(Fit(tuple(parts), r, f"{n} rectangle slab(s) across {'xyz'[k]}"))
    return out


def _prism_candidates(size: tuple[float, ...], max_ssvs: int) -> list[Fit]:
    d, w, h = size
    tri = prism_triangle_yz(size)
    out: list[Fit] = []
    for n in range(1, max_ssvs + 1):
        r = d / (2 * n)
        parts = []
        for s in range(n):
            x = -d / 2 + r * (2 * s + 1)
            parts.append(SSV("triangle", np.column_stack([np.full(3, x), tri]), r))
        out.append(Fit(tuple(parts), r, f"{n} triangle slab(s) across x"))
    # capsule along x through the centre of the cross-section's smallest enclosing circle
    if h <= w / 2.0:  # right or obtuse apex: the base is the circle's diameter
        zc, r = 0.0, w / 2.0
    else:  # acute: the circumcircle, centre on the axis at (h^2 - w^2/4) / (2 h)
        zc = (h * h - w * w / 4.0) / (2.0 * h)
        r = h - zc
    seg = np.array([[-d / 2, 0.0, zc], [d / 2, 0.0, zc]])
    out.append(Fit((SSV("line", seg, r),), r, "capsule along x"))
    # horizontal rectangle slabs: slab [z0, z1] lies in the box of the slab's bottom width
    for n in range(1, max_ssvs // 2 + 1):
        r = h / (2 * n)
        parts = []
        eps = 0.0
        for s in range(n):
            z0, zm = 2 * r * s, 2 * r * s + r
            w0, wm = w * (1.0 - z0 / h), w * (1.0 - zm / h)
            parts += _rectangle(
                np.array([0.0, 0.0, zm]),
                np.array([d / 2, 0.0, 0.0]),
                np.array([0.0, w0 / 2, 0.0]),
                r,
            )
            eps = max(eps, r + (w0 - wm) / 2.0)
        out.append(Fit(tuple(parts), eps, f"{n} rectangle slab(s) across z"))
    return out


def _cylinder_candidates(size: tuple[float, ...], max_ssvs: int) -> list[Fit]:
    R, h = size
    out: list[Fit] = []
    if h >= 2.0 * R:
        r = R * math.sqrt(2.0)
        if h > 2.0 * R:
            seg = np.array([[0.0, 0.0, R], [0.0, 0.0, h - R]])
            out.append(Fit((SSV("line", seg, r),), r - R, "capsule on the axis"))
        else:
            out.append(
                Fit((SSV("point", np.array([[0.0, 0.0, R]]), r),), r - R, "sphere at the centre")
            )
    else:
        r = math.hypot(R, h / 2.0)
        out.append(
            Fit(
                (SSV("point", np.array([[0.0, 0.0, h / 2.0]]), r),),
                r - h / 2.0,
                "sphere at the centre",
            )
        )
    n = max_ssvs + 2
    if n >= 4:
        rc = R / math.cos(math.pi / n)  # circumradius of the regular n-gon whose incircle is R
        ang = 2.0 * math.pi * np.arange(n) / n
        poly = np.column_stack([rc * np.cos(ang), rc * np.sin(ang), np.full(n, h / 2.0)])
        parts = tuple(
            SSV("triangle", np.array([poly[0], poly[k], poly[k + 1]]), h / 2.0)
            for k in range(1, n - 1)
        )
        out.append(Fit(parts, rc - R + h / 2.0, f"{n}-gon at mid-height"))
    return out


def fit_local(
    shape: str, size: Sequence[float], max_ssvs: int = 2, target_excess: float = 0.0
) -> Fit:
    """The best conservative fit of a shape in its local frame (see the module docstring)."""
    if isinstance(max_ssvs, bool) or not isinstance(max_ssvs, int) or max_ssvs < 1:
        raise FitError(f"max_ssvs must be an integer >= 1, got {max_ssvs!r}")
    if not (
        isinstance(target_excess, (int, float))
        and math.isfinite(target_excess)
        and target_excess >= 0.0
    ):
        raise FitError(f"target_excess must be a finite number >= 0 (m), got {target_excess!r}")
    size = tuple(float(s) for s in size)
    if shape == "box":
        cands = _box_candidates(size, max_ssvs)
    elif shape == "prism":
        cands = _prism_candidates(size, max_ssvs)
    elif shape == "cylinder":
        cands = _cylinder_candidates(size, max_ssvs)
    elif shape == "sphere":
        cands = [Fit((SSV("point", np.array([[0.0, 0.0, size[0]]]), size[0]),), 0.0, "sphere")]
    else:
        raise FitError(f"unknown shape {shape!r}")
    cands = [c for c in cands if len(c.ssvs) <= max_ssvs]
    good = [c for c in cands if c.max_excess <= target_excess + 1e-12]
    if good:
        return min(good, key=lambda c: (len(c.ssvs), c.max_excess))
    return min(cands, key=lambda c: (round(c.max_excess, 12), len(c.ssvs)))


def fit_object(obj: RealObject, max_ssvs: int = 2, target_excess: float = 0.0) -> Fit:
    """The best conservative fit of ``obj`` in the world frame at its pose at ``appear_at``."""
    f = fit_local(obj.shape, obj.size, max_ssvs, target_excess)
    R, t = obj.rotation, obj.position
    return Fit(tuple(s.transformed(R, t) for s in f.ssvs), f.max_excess, f.method)


# ---- point-to-SSV distances (vectorised) ---------------------------------------------------------


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|p - (a + t (b - a))| with t = clamp((p - a).(b - a) / |b - a|^2, 0, 1)."""
    ab = b - a
    L2 = float(ab @ ab)
    t = np.zeros(len(p)) if L2 == 0.0 else np.clip(((p - a) @ ab) / L2, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _point_triangle(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance to the filled triangle: to its plane where the projection falls inside (all three
    barycentric coordinates >= 0), otherwise to the nearest edge."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    n2 = float(n @ n)
    edges = np.min(
        [_point_segment(p, a, b), _point_segment(p, b, c), _point_segment(p, c, a)], axis=0
    )
    if n2 <= 1e-300:
        return edges
    h = ((p - a) @ n) / n2
    proj = p - h[:, None] * n
    u = (np.cross(c - b, proj - b) @ n) / n2
    v = (np.cross(a - c, proj - c) @ n) / n2
    w = 1.0 - u - v
    inside = (u >= 0.0) & (v >= 0.0) & (w >= 0.0)
    return np.where(inside, np.abs(h) * math.sqrt(n2), edges)


def core_distance(points: np.ndarray, ssv: SSV) -> np.ndarray:
    """Distance from each point (N x 3) to the SSV's core (point, segment or triangle)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    if ssv.kind == "point":
        return np.linalg.norm(p - ssv.points[0], axis=1)
    if ssv.kind == "line":
        return _point_segment(p, ssv.points[0], ssv.points[1])
    return _point_triangle(p, ssv.points)


def ssv_set_distance(points: np.ndarray, ssvs: Sequence[SSV]) -> np.ndarray:
    """Signed distance of each point to the union of SSVs: min over SSVs of (core distance - r)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    return np.min([core_distance(p, s) - s.radius for s in ssvs], axis=0)


def ssv_set_bounds(ssvs: Sequence[SSV]) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (lo, hi) of a union of SSVs: core extremes -+ radius."""
    lo = np.min([s.points.min(axis=0) - s.radius for s in ssvs], axis=0)
    hi = np.max([s.points.max(axis=0) + s.radius for s in ssvs], axis=0)
    return lo, hi


# ---- Monte-Carlo evaluation ----------------------------------------------------------------------


@dataclass(frozen=True)
class FitReport:
    """Sampled quality of an SSV set for an object (see ``evaluate_fit``)."""

    coverage: float  # share of sampled object points inside the SSV set (1 = conservative)
    uncovered_max: float  # largest distance (m) of a sampled object point outside the set
    volume_excess: float  # V(SSV set above the footprint plane) / V(object) - 1
    mean_excess: float  # mean distance (m) of sampled SSV-set points to the object (0 inside)
    max_excess: float  # largest such distance among the samples (a lower bound of eps)
    samples: int


def evaluate_fit(
    obj: RealObject, ssvs: Sequence[SSV], samples: int = 40000, seed: int = 0
) -> FitReport:
    """Measure coverage and excess of ``ssvs`` (world frame) for ``obj`` at its appear_at pose.

    Object points are drawn uniformly in the object's bounding box and kept where the exact
    signed distance is <= 0; SSV-set points are drawn uniformly in the set's bounding box and kept
    where the set's signed distance is <= 0 and z is above the footprint plane.
    """
    if not ssvs:
        raise FitError("evaluate_fit needs at least one SSV")
    rng = np.random.default_rng(seed)
    half = obj.local_half_extents
    centre = np.array([0.0, 0.0, half[2]])
    q = centre + rng.uniform(-1.0, 1.0, (samples, 3)) * half
    q = q[local_signed_distance(obj.shape, obj.size, q) <= 0.0]
    inside_pts = obj.to_world(q)
    d_obj = ssv_set_distance(inside_pts, ssvs)
    coverage = float(np.mean(d_obj <= 1e-12))
    uncovered = float(max(0.0, d_obj.max()))

    lo, hi = ssv_set_bounds(ssvs)
    floor = float(obj.position[2])
    lo = lo.copy()
    lo[2] = max(lo[2], floor)
    box_volume = float(np.prod(hi - lo))
    p = lo + rng.uniform(0.0, 1.0, (samples, 3)) * (hi - lo)
    p = p[ssv_set_distance(p, ssvs) <= 0.0]
    volume = box_volume * len(p) / samples
    excess = np.maximum(obj.signed_distance(p), 0.0)
    return FitReport(
        coverage=coverage,
        uncovered_max=uncovered,
        volume_excess=volume / obj.volume - 1.0,
        mean_excess=float(excess.mean()) if len(excess) else 0.0,
        max_excess=float(excess.max()) if len(excess) else 0.0,
        samples=samples,
    )
