"""True geometry of the real objects in a scenario: box, triangular prism, cylinder, sphere.

Every object has a local frame whose origin is the centre of its footprint (the bottom face's
centre; for a sphere the point under its centre) and whose z axis is vertical; the local x axis is
turned by ``yaw`` (rad, about world z) from world x. In the local frame:

- box, size (depth d, width w, height h):      |x| <= d/2, |y| <= w/2, 0 <= z <= h
- prism, size (depth d, base width w, height h): an upright triangle in the y-z plane with base
  corners (y = -w/2, z = 0), (w/2, 0) and apex (0, h), extruded over |x| <= d/2
- cylinder, size (radius R, height h):          x^2 + y^2 <= R^2, 0 <= z <= h (vertical axis)
- sphere, size (radius R):                      |p - (0, 0, R)| <= R

An object exists for appear_at <= t < vanish_at and moves with constant velocity v from its
position at appear_at: p(t) = position + v (t - appear_at). Its yaw does not change.

``signed_distance`` is exact (Euclidean) for all four shapes, negative inside. It is the ground
truth for tests and for the simulator host's true clearance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from rt_core.model.ssv_model import SSV
from rt_core.plain import plain_repr

#: number of size entries of each shape
SIZE_LEN = {"box": 3, "prism": 3, "cylinder": 2, "sphere": 1}
SIZE_NAMES = {
    "box": ("depth", "width", "height"),
    "prism": ("depth", "base width", "height"),
    "cylinder": ("radius", "height"),
    "sphere": ("radius",),
}


class ObjectError(ValueError):
    """An object description is impossible; the message names the object and the field."""


def _finite(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation about z by ``yaw``: columns are the local x, y, z axes in the world frame."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class RealObject:
    """One real object: its shape, size (m), footprint-centre position (m, world), yaw (rad),
    lifetime [appear_at, vanish_at) (s), velocity (m/s, world) and an optional hand-made SSV
    approximation given in the world frame for the pose at ``appear_at``."""

    id: str
    shape: str
    size: tuple[float, ...]
    position: np.ndarray
    yaw: float = 0.0
    appear_at: float = 0.0
    vanish_at: float = math.inf
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ssv: tuple[SSV, ...] | None = None

    def __post_init__(self) -> None:
        where = f"object {self.id!r}"
        if not isinstance(self.id, str) or not self.id:
            raise ObjectError(f"object id must be a non-empty string, got {self.id!r}")
        if self.shape not in SIZE_LEN:
            raise ObjectError(
                f"{where} shape: must be one of {sorted(SIZE_LEN)}, got {self.shape!r}"
            )
        size = tuple(self.size)
        if len(size) != SIZE_LEN[self.shape]:
            raise ObjectError(
                f"{where} size: a {self.shape} needs {SIZE_LEN[self.shape]} numbers "
                f"({', '.join(SIZE_NAMES[self.shape])}), got {len(size)}"
            )
        for i, s in enumerate(size):
            if not _finite(s) or s <= 0.0:
                raise ObjectError(f"{where} size[{i}]: must be > 0, got {plain_repr(s)}")
        object.__setattr__(self, "size", tuple(float(s) for s in size))
        for name in ("position", "velocity"):
            v = np.array(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                got = plain_repr(getattr(self, name))
                raise ObjectError(f"{where} {name}: must be 3 finite numbers, got {got}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if not _finite(self.yaw):
            raise ObjectError(
                f"{where} yaw: must be a finite number (rad), got {plain_repr(self.yaw)}"
            )
        if not _finite(self.appear_at) or self.appear_at < 0.0:
            raise ObjectError(
                f"{where} appear_at: must be a finite number >= 0, got {plain_repr(self.appear_at)}"
            )
        if not (self.vanish_at == math.inf or _finite(self.vanish_at)):
            raise ObjectError(
                f"{where} vanish_at: must be a finite number, got {plain_repr(self.vanish_at)}"
            )
        if self.vanish_at <= self.appear_at:
            raise ObjectError(
                f"{where} vanish_at: must be later than appear_at "
                f"= {self.appear_at}, got {self.vanish_at}"
            )
        if self.ssv is not None:
            parts = tuple(self.ssv)
            if not parts or not all(isinstance(p, SSV) for p in parts):
                raise ObjectError(f"{where} ssv: must be a non-empty sequence of SSVs")
            object.__setattr__(self, "ssv", parts)
        object.__setattr__(self, "yaw", float(self.yaw))
        object.__setattr__(self, "appear_at", float(self.appear_at))
        object.__setattr__(self, "vanish_at", float(self.vanish_at))

    # ---- time ----------------------------------------------------------------------------------

    def exists_at(self, t: float) -> bool:
        """appear_at <= t < vanish_at."""
        return self.appear_at <= t < self.vanish_at

    def position_at(self, t: float) -> np.ndarray:
        """Footprint centre at time t: position + velocity (t - appear_at)."""
        return self.position + self.velocity * (t - self.appear_at)

    def at(self, t: float) -> RealObject:
        """The object as it is at time t (it must exist then): position and hand-made SSVs moved by
        v (t - appear_at), and appear_at = t, so that the result's motion continues the
        original's."""
        if not self.exists_at(t):
            raise ObjectError(
                f"object {self.id!r} does not exist at t = {t} (it "
                f"exists for {self.appear_at} <= t < {self.vanish_at})"
            )
        shift = self.velocity * (t - self.appear_at)
        ssv = None
        if self.ssv is not None:
            ssv = tuple(SSV(s.kind, s.points + shift, s.radius) for s in self.ssv)
        return replace(self, position=self.position + shift, appear_at=float(t), ssv=ssv)

    # ---- geometry ------------------------------------------------------------------------------

    @property
    def rotation(self) -> np.ndarray:
        """Local-to-world rotation (yaw about z)."""
        return yaw_matrix(self.yaw)

    @property
    def height(self) -> float:
        """Height of the object above its footprint (m)."""
        if self.shape == "sphere":
            return 2.0 * self.size[0]
        return self.size[-1]

    @property
    def volume(self) -> float:
        """Box d w h; prism d w h / 2; cylinder pi R^2 h; sphere 4/3 pi R^3."""
        s = self.size
        if self.shape == "box":
            return s[0] * s[1] * s[2]
        if self.shape == "prism":
            return 0.5 * s[0] * s[1] * s[2]
        if self.shape == "cylinder":
            return math.pi * s[0] ** 2 * s[1]
        return 4.0 / 3.0 * math.pi * s[0] ** 3

    @property
    def local_half_extents(self) -> np.ndarray:
        """Half extents of the local axis-aligned bounding box, centred at (0, 0, height/2)."""
        s = self.size
        if self.shape in ("box", "prism"):
            return np.array([s[0] / 2, s[1] / 2, s[2] / 2])
        return np.array([s[0], s[0], self.height / 2])

    def to_local(self, points: np.ndarray, t: float | None = None) -> np.ndarray:
        """World points (N x 3 or 3) into the local frame at time t (default: at appear_at)."""
        origin = self.position if t is None else self.position_at(t)
        return (np.asarray(points, dtype=float) - origin) @ self.rotation

    def to_world(self, points: np.ndarray, t: float | None = None) -> np.ndarray:
        """Local points (N x 3 or 3) into the world frame at time t (default: at appear_at)."""
        origin = self.position if t is None else self.position_at(t)
        return np.asarray(points, dtype=float) @ self.rotation.T + origin

    def signed_distance(self, points: np.ndarray, t: float | None = None) -> np.ndarray | float:
        """Exact signed Euclidean distance (m) from world points to the object, < 0 inside."""
        p = np.asarray(points, dtype=float)
        single = p.ndim == 1
        q = np.atleast_2d(self.to_local(p, t))
        d = local_signed_distance(self.shape, self.size, q)
        return float(d[0]) if single else d

    def contains(
        self, points: np.ndarray, t: float | None = None, tol: float = 0.0
    ) -> np.ndarray | bool:
        """True where signed_distance <= tol."""
        d = self.signed_distance(points, t)
        return d <= tol

    def to_dict(self) -> dict:
        """The object as a plain table in the scenario file's [[object]] format (msgpack-safe)."""
        out: dict = {
            "id": self.id,
            "shape": self.shape,
            "size": list(self.size),
            "position": self.position.tolist(),
            "yaw": self.yaw,
            "appear_at": self.appear_at,
        }
        if self.vanish_at != math.inf:
            out["vanish_at"] = self.vanish_at
        if np.any(self.velocity != 0.0):
            out["velocity"] = self.velocity.tolist()
        if self.ssv is not None:
            out["ssv"] = {
                "parts": [
                    {"type": s.kind, "points": s.points.tolist(), "radius": s.radius}
                    for s in self.ssv
                ]
            }
        return out

    def to_message(self, t: float) -> dict:
        """The object at time t as an item of a ``lola/world/objects`` snapshot (rt_core.messages):
        id, shape, size, position and hand-made SSV parts at t, yaw, and velocity if moving."""
        o = self.at(t)
        out: dict = {
            "id": o.id,
            "shape": o.shape,
            "size": list(o.size),
            "position": o.position.tolist(),
            "yaw": o.yaw,
        }
        if np.any(o.velocity != 0.0):
            out["velocity"] = o.velocity.tolist()
        if o.ssv is not None:
            out["ssv"] = [
                {"type": s.kind, "points": s.points.tolist(), "radius": s.radius} for s in o.ssv
            ]
        return out

    @classmethod
    def from_message(cls, item: Mapping, t: float) -> RealObject:
        """An object from an item of a validated ``lola/world/objects`` snapshot stamped t: it
        counts as appearing at t, at the item's position, and moves on with the item's velocity.

        The schema has checked what ``__post_init__`` checks (shape, size count and sign, finite
        position, velocity and yaw), so the object is built without checking again: 5,000 of them
        cost about 60 ms through ``__init__``."""
        ssv = item.get("ssv")
        velocity = item.get("velocity")
        position = np.array(item["position"], dtype=float)
        position.setflags(write=False)
        v = np.zeros(3) if velocity is None else np.array(velocity, dtype=float)
        v.setflags(write=False)
        obj = object.__new__(cls)
        for name, value in (
            ("id", item["id"]),
            ("shape", item["shape"]),
            ("size", tuple(float(s) for s in item["size"])),
            ("position", position),
            ("yaw", float(item.get("yaw") or 0.0)),
            ("appear_at", max(0.0, float(t))),
            ("vanish_at", math.inf),
            ("velocity", v),
            (
                "ssv",
                None
                if not ssv
                else tuple(
                    SSV.validated(p["type"], np.array(p["points"], dtype=float), float(p["radius"]))
                    for p in ssv
                ),
            ),
        ):
            object.__setattr__(obj, name, value)
        return obj


# ---- exact signed distances in the local frame ---------------------------------------------------


def _box_sdf(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Box centred at the origin: with e = |q| - half, sdf = |max(e, 0)| + min(max_i e_i, 0)."""
    e = np.abs(q) - half
    return np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)


def _extrusion_sdf(d2: np.ndarray, x: np.ndarray, half_depth: float) -> np.ndarray:
    """Exact sdf of a 2D shape (2D sdf ``d2``) extruded over |x| <= half_depth."""
    e = np.stack([d2, np.abs(x) - half_depth], axis=1)
    return np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)


def _point_segment_2d(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _triangle_sdf_2d(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Signed distance to a filled counter-clockwise triangle: the nearest edge's distance, negated
    when p is on the inner side of all three edges."""
    dist = np.min([_point_segment_2d(p, tri[i], tri[(i + 1) % 3]) for i in range(3)], axis=0)
    inside = np.ones(len(p), dtype=bool)
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        cross = (b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0])
        inside &= cross >= 0.0
    return np.where(inside, -dist, dist)


def prism_triangle_yz(size: tuple[float, ...]) -> np.ndarray:
    """The prism's cross-section in the local (y, z) plane, anticlockwise: base corners, apex."""
    _, w, h = size
    return np.array([[-w / 2, 0.0], [w / 2, 0.0], [0.0, h]])


def local_signed_distance(shape: str, size: tuple[float, ...], q: np.ndarray) -> np.ndarray:
    """Exact signed distance of local points q (N x 3) to the shape of the given size."""
    if shape == "box":
        half = np.array(size) / 2.0
        return _box_sdf(q - [0.0, 0.0, half[2]], half)
    if shape == "prism":
        d2 = _triangle_sdf_2d(q[:, 1:3], prism_triangle_yz(size))
        return _extrusion_sdf(d2, q[:, 0], size[0] / 2.0)
    if shape == "cylinder":
        r, h = size
        rho = np.hypot(q[:, 0], q[:, 1])
        e = np.stack([rho - r, np.abs(q[:, 2] - h / 2.0) - h / 2.0], axis=1)
        return np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)
    if shape == "sphere":
        r = size[0]
        return np.linalg.norm(q - [0.0, 0.0, r], axis=1) - r
    raise ObjectError(f"unknown shape {shape!r}")
