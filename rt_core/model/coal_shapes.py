"""coal geometry for SSVs: one shape per SSV, placed in the SSV's frame by a rigid transform.

- point    -> ``Sphere(r)`` centred on the point;
- line     -> ``Capsule(r, L)``: coal's capsule lies along its local z axis, centred at the origin,
  and takes the *full* core length L = |b - a|; it is placed at (a + b)/2 with z along b - a;
- triangle -> a 3-vertex ``Convex`` with ``setSweptSphereRadius(r)`` (``TriangleP`` has no
  distance in coal), vertices given relative to the centroid, which is the shape's placement.

Nearly degenerate cores are replaced by the lower-dimensional core, with a distance error of at
most ``DEGENERATE_LENGTH`` (1 um): a line shorter than that becomes a sphere at its midpoint
(error <= L/2), a triangle whose height over its longest edge is below it becomes the capsule of
that edge (error <= the height). Why (coal's failures on such cores), its accuracy and costs:
docs/model.md, "SSVs in coal"."""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np

from rt_core.model.ssv_model import SSV

#: cores shorter / thinner than this (m) are treated as the lower-dimensional core (error <= this)
DEGENERATE_LENGTH = 1e-6


@dataclass(frozen=True)
class CoalSSV:
    """An SSV as a coal shape: ``geometry`` placed by ``placement`` (4 x 4) in the SSV's frame."""

    kind: str  # the SSV's own kind (point | line | triangle)
    geometry: coal.CollisionGeometry
    placement: np.ndarray  # 4 x 4 homogeneous transform, shape frame -> SSV frame
    radius: float
    core_points: np.ndarray  # k x 3, SSV frame (the original core vertices)


def _frame_along(axis: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector ``axis``."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _placed(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = R, t
    return H


def _sphere(center: np.ndarray, r: float) -> tuple[coal.CollisionGeometry, np.ndarray]:
    return coal.Sphere(r), _placed(np.eye(3), center)


def _convex(p: np.ndarray, r: float) -> tuple[coal.CollisionGeometry, np.ndarray]:
    """A triangle Convex (vertices relative to their centroid, the placement) swept by r."""
    c = p.mean(axis=0)
    verts = coal.StdVec_Vec3s()
    for v in p - c:
        verts.append(np.array(v, dtype=float))
    tris = coal.StdVec_Triangle()
    tris.append(coal.Triangle(0, 1, 2))
    shape = coal.Convex(verts, tris)
    shape.setSweptSphereRadius(r)
    return shape, _placed(np.eye(3), c)


def _capsule(a: np.ndarray, b: np.ndarray, r: float) -> tuple[coal.CollisionGeometry, np.ndarray]:
    L = float(np.linalg.norm(b - a))
    if L < DEGENERATE_LENGTH:
        return _sphere(0.5 * (a + b), r)
    return coal.Capsule(r, L), _placed(_frame_along(b - a), 0.5 * (a + b))


def _triangle(p: np.ndarray, r: float) -> tuple[coal.CollisionGeometry, np.ndarray]:
    edges = [(0, 1), (1, 2), (2, 0)]
    lengths = [float(np.linalg.norm(p[j] - p[i])) for i, j in edges]
    longest = int(np.argmax(lengths))
    area2 = float(np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0])))
    if area2 < DEGENERATE_LENGTH * max(lengths[longest], DEGENERATE_LENGTH):
        i, j = edges[longest]
        return _capsule(p[i], p[j], r)
    return _convex(p, r)


def coal_ssv(ssv: SSV) -> CoalSSV:
    """The coal shape and its placement for one SSV (points and radius already validated by SSV)."""
    p = np.asarray(ssv.points, dtype=float)
    r = float(ssv.radius)
    if ssv.kind == "point":
        geom, H = _sphere(p[0], r)
    elif ssv.kind == "line":
        geom, H = _capsule(p[0], p[1], r)
    elif ssv.kind == "triangle":
        geom, H = _triangle(p, r)
    else:  # SSV.__post_init__ already rejects this
        raise ValueError(f"unknown SSV kind {ssv.kind!r}")
    geom.computeLocalAABB()
    return CoalSSV(kind=ssv.kind, geometry=geom, placement=H, radius=r, core_points=p.copy())


def transform_of(H: np.ndarray) -> coal.Transform3s:
    """A coal transform from a 4 x 4 homogeneous matrix."""
    tf = coal.Transform3s()
    tf.setTransform(np.ascontiguousarray(H[:3, :3]), np.ascontiguousarray(H[:3, 3]))
    return tf
