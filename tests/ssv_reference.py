"""An independent, deliberately simple numpy reference for SSV core distances (tests only).

It shares no code with ``rt_core.controller.distance`` (which uses coal). Every routine is an
exhaustive feature enumeration whose correctness is easy to argue:

- point-segment: clamp the projection parameter to [0, 1];
- point-triangle: the plane projection if it falls inside the triangle (barycentric test),
  otherwise the nearest of the three edges (always the edges for a collinear triangle);
- segment-segment: the distance is a convex function of (s, t) on the unit square, so its minimum
  is either the interior stationary point or lies on the square's boundary, i.e. is an endpoint of
  one segment against the other segment; all five candidates are evaluated;
- segment-triangle: zero if the segment pierces the triangle, otherwise the closest pair involves
  a segment endpoint against the triangle or the segment against a triangle edge;
- triangle-triangle: two triangles meet iff an edge of one meets the other, and otherwise the
  closest pair is vertex-face or edge-edge, all of which the six edge-to-triangle distances cover.

The SSV distance is the core distance minus both radii.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def closest_point_segment(p: Array, a: Array, b: Array) -> tuple[float, Array]:
    """Closest point to ``p`` on segment ab, at t = clamp((p - a).(b - a) / |b - a|^2, 0, 1)."""
    ab = b - a
    L2 = float(ab @ ab)
    t = 0.0 if L2 == 0.0 else min(1.0, max(0.0, float((p - a) @ ab) / L2))
    c = a + t * ab
    return float(np.linalg.norm(p - c)), c


def closest_point_triangle(p: Array, tri: Array) -> tuple[float, Array]:
    """Closest point to ``p`` on the (filled) triangle ``tri`` (3 x 3)."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    n2 = float(n @ n)
    # a (nearly) collinear triangle is the union of its edges: its plane is rounding noise, and a
    # projection onto it lands anywhere (seen: 2 mm off for a vertex exactly on the point)
    L2 = max(float((b - a) @ (b - a)), float((c - b) @ (c - b)), float((a - c) @ (a - c)))
    if n2 > (1e-9 * L2) ** 2 and n2 > 1e-300:
        proj = p - (float((p - a) @ n) / n2) * n
        # barycentric coordinates of the projection by signed sub-areas
        u = float(np.cross(c - b, proj - b) @ n) / n2
        v = float(np.cross(a - c, proj - c) @ n) / n2
        w = 1.0 - u - v
        if u >= 0.0 and v >= 0.0 and w >= 0.0:
            return float(np.linalg.norm(p - proj)), proj
    best = (np.inf, a)
    for e0, e1 in ((a, b), (b, c), (c, a)):
        cand = closest_point_segment(p, e0, e1)
        if cand[0] < best[0]:
            best = cand
    return best


def closest_points_segments(
    a0: Array, a1: Array, b0: Array, b1: Array
) -> tuple[float, Array, Array]:
    """Closest points of segments a0a1 and b0b1 (distance, point on a, point on b)."""
    cands: list[tuple[float, Array, Array]] = []
    u, v, w0 = a1 - a0, b1 - b0, a0 - b0
    A, B, C = float(u @ u), float(u @ v), float(v @ v)
    D, E = float(u @ w0), float(v @ w0)
    den = A * C - B * B
    if den > 1e-14 * max(A * C, 1e-300):
        s = (B * E - C * D) / den
        t = (A * E - B * D) / den
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            pa, pb = a0 + s * u, b0 + t * v
            cands.append((float(np.linalg.norm(pa - pb)), pa, pb))
    for p in (a0, a1):
        d, c = closest_point_segment(p, b0, b1)
        cands.append((d, p, c))
    for p in (b0, b1):
        d, c = closest_point_segment(p, a0, a1)
        cands.append((d, c, p))
    return min(cands, key=lambda x: x[0])


def segment_triangle_intersection(a: Array, b: Array, tri: Array) -> Array | None:
    """Where segment ab pierces the triangle's interior or boundary, else None (non-coplanar)."""
    p0, p1, p2 = tri
    n = np.cross(p1 - p0, p2 - p0)
    da, db = float((a - p0) @ n), float((b - p0) @ n)
    if da * db > 0.0 or da == db:
        # both on one side, or parallel to the plane (the edge tests cover coplanar contact)
        return None
    x = a + (da / (da - db)) * (b - a)
    d, _ = closest_point_triangle(x, tri)
    scale = max(1.0, float(np.max(np.abs(tri))))
    return x if d <= 1e-12 * scale else None


def closest_points_segment_triangle(a: Array, b: Array, tri: Array) -> tuple[float, Array, Array]:
    x = segment_triangle_intersection(a, b, tri)
    if x is not None:
        return 0.0, x, x.copy()
    cands: list[tuple[float, Array, Array]] = []
    for p in (a, b):
        d, c = closest_point_triangle(p, tri)
        cands.append((d, p, c))
    for i in range(3):
        cands.append(closest_points_segments(a, b, tri[i], tri[(i + 1) % 3]))
    return min(cands, key=lambda x: x[0])


def closest_points_triangles(t1: Array, t2: Array) -> tuple[float, Array, Array]:
    cands: list[tuple[float, Array, Array]] = []
    for i in range(3):
        cands.append(closest_points_segment_triangle(t1[i], t1[(i + 1) % 3], t2))
        d, q, p = closest_points_segment_triangle(t2[i], t2[(i + 1) % 3], t1)
        cands.append((d, p, q))
    return min(cands, key=lambda x: x[0])


def core_closest_points(pa: Array, pb: Array) -> tuple[float, Array, Array]:
    """Core distance and closest points of two cores given as point arrays (1, 2 or 3 rows)."""
    pa, pb = np.asarray(pa, float), np.asarray(pb, float)
    ka, kb = len(pa), len(pb)
    if ka > kb:
        d, q, p = core_closest_points(pb, pa)
        return d, p, q
    if ka == 1:
        if kb == 1:
            return float(np.linalg.norm(pb[0] - pa[0])), pa[0], pb[0]
        if kb == 2:
            d, c = closest_point_segment(pa[0], pb[0], pb[1])
        else:
            d, c = closest_point_triangle(pa[0], pb)
        return d, pa[0], c
    if ka == 2:
        if kb == 2:
            return closest_points_segments(pa[0], pa[1], pb[0], pb[1])
        return closest_points_segment_triangle(pa[0], pa[1], pb)
    return closest_points_triangles(pa, pb)


def ssv_distance(pa: Array, ra: float, pb: Array, rb: float) -> float:
    """Signed SSV distance: core distance minus both radii."""
    return core_closest_points(pa, pb)[0] - ra - rb
