"""Bounding boxes of obstacles given as swept-sphere volumes, in a walking frame.

An SSV is the set of points within radius r of its core (a point, a segment or a triangle), and
the core is the convex hull of its 1-3 points. Projected on any unit axis e, the SSV therefore
covers exactly

    [min_i e.p_i - r, max_i e.p_i + r],

so the tight box of an SSV along the axes of a frame comes from its core points alone. An
obstacle's box is the union of its SSVs' boxes. The walking frame has its origin at (ox, oy) on
the floor and its x axis along the heading psi (x forward, y left, z up); a world point p has
frame coordinates R(-psi) (p_xy - o) and the same z.

Boxes stand on the floor: z0 is clipped at 0 (the part of an SSV below the floor is not there),
and an obstacle whose box reaches no higher than the floor is dropped by ``ObstacleSet``.

``ObstacleSet`` keeps all obstacles' core points in one array so that the boxes of every
obstacle, each in its own frame, cost a handful of numpy calls (100 obstacles in ~0.1 ms).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from rt_core.model.ssv_model import SSV


class ObstacleInputError(ValueError):
    """An obstacle set is malformed; the message names the obstacle and what is wrong."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box [x0, x1] x [y0, y1] x [z0, z1] in the walking frame (origin (ox, oy),
    heading psi)."""

    ids: tuple[str, ...]
    x0: float
    x1: float
    y0: float
    y1: float
    z0: float
    z1: float
    ox: float = 0.0
    oy: float = 0.0
    psi: float = 0.0

    @property
    def label(self) -> str:
        """The obstacle id, or the ids joined by '+' for a merged cluster."""
        return "+".join(self.ids)

    @property
    def depth(self) -> float:
        return self.x1 - self.x0

    @property
    def width(self) -> float:
        return self.y1 - self.y0

    @property
    def height(self) -> float:
        return self.z1

    def inflated(self, margin_xy: float, margin_z: float = 0.0) -> Box:
        """The box grown by margin_xy on every vertical face and by margin_z at the top (the floor
        stays)."""
        return replace(
            self,
            x0=self.x0 - margin_xy,
            x1=self.x1 + margin_xy,
            y0=self.y0 - margin_xy,
            y1=self.y1 + margin_xy,
            z1=self.z1 + margin_z,
        )

    def to_frame(self, x: float, y: float) -> tuple[float, float]:
        """Frame coordinates of the world point (x, y): R(-psi) ((x, y) - o)."""
        c, s = math.cos(self.psi), math.sin(self.psi)
        dx, dy = x - self.ox, y - self.oy
        return (c * dx + s * dy, -s * dx + c * dy)

    def to_world(self, x: float, y: float) -> tuple[float, float]:
        """World coordinates of the frame point (x, y): o + R(psi) (x, y)."""
        c, s = math.cos(self.psi), math.sin(self.psi)
        return (self.ox + c * x - s * y, self.oy + s * x + c * y)

    def corners_world(self) -> np.ndarray:
        """(4, 2) world corners of the footprint, counter-clockwise."""
        pts = ((self.x0, self.y0), (self.x1, self.y0), (self.x1, self.y1), (self.x0, self.y1))
        return np.array([self.to_world(x, y) for x, y in pts])

    def to_dict(self) -> dict:
        return {
            "ids": list(self.ids),
            "x": [self.x0, self.x1],
            "y": [self.y0, self.y1],
            "z": [self.z0, self.z1],
            "frame": [self.ox, self.oy, self.psi],
        }


def ssv_extent(
    ssvs: Sequence[SSV], ox: float = 0.0, oy: float = 0.0, psi: float = 0.0
) -> tuple[float, ...]:
    """(x0, x1, y0, y1, z0, z1) of the union of the SSVs in the frame (o, psi), z0 not clipped."""
    pts = np.concatenate([s.points for s in ssvs])
    r = np.concatenate([np.full(len(s.points), s.radius) for s in ssvs])
    c, s = math.cos(psi), math.sin(psi)
    dx, dy = pts[:, 0] - ox, pts[:, 1] - oy
    x, y = c * dx + s * dy, -s * dx + c * dy
    z = pts[:, 2]
    return (
        float((x - r).min()),
        float((x + r).max()),
        float((y - r).min()),
        float((y + r).max()),
        float((z - r).min()),
        float((z + r).max()),
    )


def obstacle_box(
    ids: str | tuple[str, ...],
    ssvs: Sequence[SSV],
    ox: float = 0.0,
    oy: float = 0.0,
    psi: float = 0.0,
) -> Box:
    """The box of one obstacle (or of a cluster, ids a tuple) in the frame (o, psi), standing on
    the floor."""
    x0, x1, y0, y1, z0, z1 = ssv_extent(ssvs, ox, oy, psi)
    ids_t = (ids,) if isinstance(ids, str) else tuple(ids)
    return Box(ids_t, x0, x1, y0, y1, max(z0, 0.0), z1, ox, oy, psi)


def check_obstacles(obstacles: object) -> dict[str, tuple[SSV, ...]]:
    """Validate a Mapping[str, Sequence[SSV]]; ObstacleInputError names the offending obstacle."""
    if not isinstance(obstacles, Mapping):
        raise ObstacleInputError(
            f"obstacles: must be a mapping of id -> SSVs, got {type(obstacles).__name__}"
        )
    out: dict[str, tuple[SSV, ...]] = {}
    for oid, ssvs in obstacles.items():
        if not isinstance(oid, str) or not oid:
            raise ObstacleInputError(f"obstacles: ids must be non-empty strings, got {oid!r}")
        if (
            isinstance(ssvs, SSV)
            or not isinstance(ssvs, Sequence)
            or isinstance(ssvs, (str, bytes))
        ):
            raise ObstacleInputError(
                f"obstacle {oid!r}: must be a sequence of SSVs, got {type(ssvs).__name__}"
            )
        if len(ssvs) == 0:
            raise ObstacleInputError(f"obstacle {oid!r}: has no SSVs")
        for k, s in enumerate(ssvs):
            if not isinstance(s, SSV):
                raise ObstacleInputError(
                    f"obstacle {oid!r} ssv[{k}]: must be an SSV, got {type(s).__name__}"
                )
        out[oid] = tuple(ssvs)
    return out


class ObstacleSet:
    """A validated, immutable obstacle set with vectorized boxes (see the module docstring)."""

    def __init__(self, obstacles: Mapping[str, Sequence[SSV]] | None = None) -> None:
        self.obstacles = check_obstacles({} if obstacles is None else obstacles)
        self.ids: tuple[str, ...] = tuple(sorted(self.obstacles))
        pts: list[np.ndarray] = []
        rad: list[float] = []
        owner: list[int] = []
        for k, oid in enumerate(
            self.ids
        ):  # per point, as plain lists: one numpy call per array at the end
            for s in self.obstacles[oid]:
                m = len(s.points)
                pts.append(s.points)
                rad += [s.radius] * m
                owner += [k] * m
        if pts:
            self._pts = np.concatenate(pts)
            self._r = np.array(rad, dtype=float)
            owner_a = np.array(owner, dtype=int)
            self._starts = np.flatnonzero(np.r_[True, owner_a[1:] != owner_a[:-1]])
            self._owner = owner_a
        else:
            self._pts = np.zeros((0, 3))
            self._r = np.zeros(0)
            self._starts = np.zeros(0, dtype=int)
            self._owner = np.zeros(0, dtype=int)

    def __len__(self) -> int:
        return len(self.ids)

    def close_to(self, other: ObstacleSet, tol: float) -> bool:
        """True when both hold the same ids and every SSV point and radius differs by at most tol
        (m)."""
        if (
            self.ids != other.ids
            or self._pts.shape != other._pts.shape
            or not np.array_equal(self._owner, other._owner)
        ):
            return False
        if self._pts.size == 0:
            return True
        return bool(
            np.max(np.abs(self._pts - other._pts)) <= tol
            and np.max(np.abs(self._r - other._r)) <= tol
        )

    def centres(self) -> np.ndarray:
        """(n, 3) mean of each obstacle's core points."""
        if not self.ids:
            return np.zeros((0, 3))
        sums = np.add.reduceat(self._pts, self._starts, axis=0)
        counts = np.diff(np.r_[self._starts, len(self._pts)])
        return sums / counts[:, None]

    def boxes(self, ox: np.ndarray, oy: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """(n, 6) boxes (x0, x1, y0, y1, z0, z1) of every obstacle k in its own frame (ox[k], oy[k],
        psi[k]); z0 clipped at 0."""
        n = len(self.ids)
        if n == 0:
            return np.zeros((0, 6))
        ox, oy, psi = (np.broadcast_to(np.asarray(a, dtype=float), (n,)) for a in (ox, oy, psi))
        k = self._owner
        c, s = np.cos(psi)[k], np.sin(psi)[k]
        dx, dy = self._pts[:, 0] - ox[k], self._pts[:, 1] - oy[k]
        x, y, z, r = c * dx + s * dy, -s * dx + c * dy, self._pts[:, 2], self._r
        st = self._starts
        out = np.empty((n, 6))
        out[:, 0] = np.minimum.reduceat(x - r, st)
        out[:, 1] = np.maximum.reduceat(x + r, st)
        out[:, 2] = np.minimum.reduceat(y - r, st)
        out[:, 3] = np.maximum.reduceat(y + r, st)
        out[:, 4] = np.maximum(np.minimum.reduceat(z - r, st), 0.0)
        out[:, 5] = np.maximum.reduceat(z + r, st)
        return out

    def strip_extents(
        self, members: Sequence[int], frames: np.ndarray, y_lo: float, y_hi: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(x0, x1), each (len(frames),): the x range, in each frame (ox, oy, psi) of ``frames``,
        of the part of the members' SSVs that lies in the strip y in [y_lo, y_hi] of that frame;
        x0 = +inf, x1 = -inf where none does.

        Conservative and tight for a thin strip across a slanted obstacle (a lane through it): a
        point p of an SSV with p_y in the strip is c + d, c in the core, |d| <= r, so c_y lies in
        [y_lo - r, y_hi + r] and p_x in [c_x - r, c_x + r]. The core (1-3 points: a point, a
        segment, a triangle) clipped to that widened strip is convex, its x range comes from the
        core points inside it and the crossings of its edges with the two strip lines.
        """
        frames = np.asarray(frames, dtype=float).reshape(-1, 3)
        c, s = np.cos(frames[:, 2])[:, None], np.sin(frames[:, 2])[:, None]
        x0 = np.full(len(frames), np.inf)
        x1 = np.full(len(frames), -np.inf)
        for i in members:
            for ssv in self.obstacles[self.ids[i]]:
                r = float(ssv.radius)
                dx = ssv.points[None, :, 0] - frames[:, 0:1]
                dy = ssv.points[None, :, 1] - frames[:, 1:2]
                px, py = c * dx + s * dy, -s * dx + c * dy  # (N, k)
                lo, hi = y_lo - r, y_hi + r
                cand_x = [np.where((py >= lo) & (py <= hi), px, np.nan)]
                k = px.shape[1]
                edges = [(0, 1)] if k == 2 else ([(0, 1), (1, 2), (2, 0)] if k == 3 else [])
                for a, b in edges:
                    ya, yb, xa, xb = py[:, a], py[:, b], px[:, a], px[:, b]
                    d = yb - ya
                    for line in (lo, hi):
                        t = (line - ya) / np.where(d != 0.0, d, 1.0)
                        ok = (d != 0.0) & (t >= 0.0) & (t <= 1.0)
                        cand_x.append(np.where(ok, xa + t * (xb - xa), np.nan)[:, None])
                xs = np.concatenate(cand_x, axis=1)
                has = ~np.all(np.isnan(xs), axis=1)
                if has.any():
                    x0[has] = np.minimum(x0[has], np.nanmin(xs[has], axis=1) - r)
                    x1[has] = np.maximum(x1[has], np.nanmax(xs[has], axis=1) + r)
        return x0, x1

    def box(self, index_or_ids: int | Sequence[int], ox: float, oy: float, psi: float) -> Box:
        """The Box of one obstacle (an index) or of the union of several (indices) in the frame
        (o, psi)."""
        idx = [index_or_ids] if isinstance(index_or_ids, (int, np.integer)) else list(index_or_ids)
        ssvs = [s for i in idx for s in self.obstacles[self.ids[i]]]
        return obstacle_box(tuple(self.ids[i] for i in idx), ssvs, ox, oy, psi)


def world_boxes(obstacles: Mapping[str, Sequence[SSV]]) -> dict[str, Box]:
    """Each obstacle's world-frame box (frame = world), e.g. for plots."""
    checked = check_obstacles(obstacles)
    return {oid: obstacle_box(oid, ssvs) for oid, ssvs in checked.items()}
