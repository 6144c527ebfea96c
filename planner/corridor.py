"""The ground the SSTA's feet can reach along a walk, and the obstacles on it.

The SSTA lands every foot on its lane of the walk's path (``WalkPath.lane``, TCP at +-w/2 from
the centre line, in the walking frame F(u)) or beside the other foot, and an obstacle counts only
where its box comes within the foothold margin of a sole (``planner.ssta``: ``Fitter``'s table,
``SSTA.blocking``). An obstacle farther than

    R = max_s |lane(s)| + max(SOLE_TOE, SOLE_HALF_WIDTH) + foothold_margin + SLACK

from the path's centre line (from ENDS behind its start to ENDS beyond its goal) therefore never
changes a decision, and the planner leaves it out of the obstacle set it plans with
(``StepPlanner.set_obstacles``), so that its work does not grow with the world beyond the path.

The test is conservative and vectorized. The centre line is a polyline of the frames' origins
(one segment on a straight path, segments of at most R/4 on a turning one). A grid of cells of
side h = R/2 over its bounding box grown by R + h holds each cell centre's distance to the
polyline (computed once per walk); an obstacle (its SSVs' axis-aligned box, centre c and
horizontal half-diagonal r) is kept when d(cell of c) - h/sqrt(2) - r <= R, and one whose centre
lies outside the grid (farther than R + h from the line) only when r > h, after the exact
distance. Walks the SSTA does not adapt (no forward progress) keep every obstacle.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence

import numpy as np

from planner.ssta.path import WalkPath
from rt_core.model.ssv_model import SSV
from rt_core.walking.step_sequence import SOLE_HALF_WIDTH, SOLE_TOE

#: m added to the reach: turned soles, the swing's sideways shift stays within it
SLACK = 0.3
#: m of path before the start and after the goal that the feet can reach (a sole, its margin)
ENDS = 1.0


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(p),) distance of each point p to the polyline of segments a[k] -> b[k] (2-D)."""
    out = np.full(len(p), np.inf)
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    for k0 in range(0, len(a), 256):  # chunks: at most len(p) x 256 at once
        sa, sab, sL = a[k0 : k0 + 256], ab[k0 : k0 + 256], L2[k0 : k0 + 256]
        ap = p[:, None, :] - sa[None, :, :]
        t = np.clip(np.einsum("ijk,jk->ij", ap, sab) / sL, 0.0, 1.0)
        d = ap - t[..., None] * sab[None, :, :]
        out = np.minimum(out, np.sqrt(np.einsum("ijk,ijk->ij", d, d)).min(axis=1))
    return out


class Corridor:
    """Which obstacles the SSTA of a walk can meet (see the module docstring)."""

    def __init__(self, path: WalkPath, goal: float, foothold_margin: float) -> None:
        self.reach = R = (
            max(abs(path.lane("r")), abs(path.lane("l")))
            + max(SOLE_TOE, SOLE_HALF_WIDTH)
            + foothold_margin
            + SLACK
        )
        L = math.hypot(path.L, path.s)
        ends = ENDS / L if L > 0.0 else 0.0
        if path.straight:
            us = np.array([-ends, goal + ends])
        else:
            n = max(2, int(math.ceil((goal + 2 * ends) * L / (R / 4.0))) + 1)
            us = np.linspace(-ends, goal + ends, n)
        xy = path.frames(us)[:, :2]  # before u = 0 the first chord extended backwards
        self._a, self._b = xy[:-1], xy[1:]
        self.h = h = R / 2.0
        lo = xy.min(axis=0) - (R + h)
        hi = xy.max(axis=0) + (R + h)
        self._lo = lo
        self._shape = np.maximum(np.ceil((hi - lo) / h).astype(int), 1)
        gx = lo[0] + h * (np.arange(self._shape[0]) + 0.5)
        gy = lo[1] + h * (np.arange(self._shape[1]) + 0.5)
        cells = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
        self._dist = _segment_distance(cells, self._a, self._b).reshape(self._shape)
        self._last: dict[str, tuple[tuple[SSV, ...], bool]] = {}

    def near(self, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
        """Boolean mask of the boxes (horizontal centre (n, 2), half-diagonal (n,)) that may come
        within the reach of the feet."""
        R, h = self.reach, self.h
        ij = np.floor((centre - self._lo) / h).astype(np.int64)
        inside = np.all((ij >= 0) & (ij < self._shape), axis=1)
        keep = np.zeros(len(centre), dtype=bool)
        k = np.flatnonzero(inside)
        keep[k] = self._dist[ij[k, 0], ij[k, 1]] - h / math.sqrt(2.0) - half[k] <= R
        big = np.flatnonzero(~inside & (half > h))
        if big.size:
            keep[big] = _segment_distance(centre[big], self._a, self._b) - half[big] <= R
        return keep

    def keep(self, obstacles: Mapping[str, Sequence[SSV]]) -> dict[str, Sequence[SSV]]:
        """The obstacles (id -> world-frame SSVs) that the feet may meet, in their order. An
        obstacle whose SSVs are the very objects of the last call (a repeated snapshot's:
        ``messages.obstacle_ssvs``; SSVs are immutable) keeps that call's answer."""
        if not obstacles:
            self._last = {}
            return {}
        last, answers = self._last, {}
        todo = []
        for oid, ssvs in obstacles.items():
            k = last.get(oid)
            if k is not None and len(ssvs) == len(k[0]) and all(map(operator.is_, ssvs, k[0])):
                answers[oid] = k
            else:
                todo.append(oid)
        if todo:
            fresh = self._near_of({oid: obstacles[oid] for oid in todo})
            for oid in todo:
                answers[oid] = (tuple(obstacles[oid]), fresh[oid])
        self._last = answers
        return {oid: ssvs for oid, ssvs in obstacles.items() if answers[oid][1]}

    def _near_of(self, obstacles: Mapping[str, Sequence[SSV]]) -> dict[str, bool]:
        """Per obstacle: may the feet meet it (vectorized over all of them)."""
        ids = list(obstacles)
        groups = list(obstacles.values())
        ssvs = [s for g in groups for s in g]
        pts = [s.points for s in ssvs]
        n_pts = np.fromiter((len(p) for p in pts), dtype=np.int64, count=len(pts))
        r = np.repeat(np.fromiter((s.radius for s in ssvs), dtype=float, count=len(ssvs)), n_pts)
        xy = np.concatenate(pts)[:, :2]
        owner = np.repeat(
            np.repeat(
                np.arange(len(groups)),
                np.fromiter((len(g) for g in groups), dtype=np.int64, count=len(groups)),
            ),
            n_pts,
        )
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        lo = np.minimum.reduceat(xy - r[:, None], starts, axis=0)
        hi = np.maximum.reduceat(xy + r[:, None], starts, axis=0)
        near = self.near((lo + hi) / 2.0, np.hypot(*((hi - lo) / 2.0).T))
        present = owner[starts]  # obstacles without SSVs have no row: ObstacleSet refuses them
        keep = np.ones(len(ids), dtype=bool)
        keep[present] = near
        return dict(zip(ids, keep.tolist()))
