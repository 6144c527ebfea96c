"""The walk's path: walking frames F(u) along the commanded walk, and where a foot may stand.

u is the progress in commanded steps: F(k) for integer k are the frames of ``plan_landings``,
between them the frame moves along the chord and turns linearly. A foot of side sigma at progress
u stands at o(u) + R(psi(u)) (0, sigma w/2 + delta), yaw psi(u). It may not stand in (u_f, u_b)
of a box taken in F(u*): on a straight path (TCP at x = (u - u*) L, sole x in [-0.08, 0.205])
u_f = u* + (x0 - m_f - 0.205) / L and u_b = u* + (x1 + m_f + 0.08) / L, on a turning path by
bisection on the sole's corners (docs/rca.md, "SSTA").
"""

from __future__ import annotations

import math

import numpy as np

from planner.obstacle_boxes import Box, ObstacleSet
from rt_core.walking.step_sequence import (
    OTHER,
    SIDE_SIGN,
    SIDES,
    SOLE_HALF_WIDTH,
    SOLE_HEEL,
    SOLE_TOE,
    Foothold,
    WalkCommand,
)


def rot(psi: float, x: float, y: float) -> tuple[float, float]:
    """(x, y) turned by psi: R(psi) (x, y)."""
    c, s = math.cos(psi), math.sin(psi)
    return (c * x - s * y, s * x + c * y)


class WalkPath:
    """The walking frames F(u) of a command, from the initial feet's midpoint (module docstring)."""

    def __init__(self, command: WalkCommand, initial_feet: dict[str, Foothold]) -> None:
        r, l = initial_feet["r"], initial_feet["l"]
        self.command = command
        self.L, self.s, self.theta, self.w = (
            command.step_length,
            command.sideways,
            command.turn,
            command.step_width,
        )
        psi0 = math.atan2(math.sin(r.yaw) + math.sin(l.yaw), math.cos(r.yaw) + math.cos(l.yaw))
        self._o = [((r.x + l.x) / 2.0, (r.y + l.y) / 2.0)]
        self._psi = [psi0]
        #: (ox, oy, psi, dx, dy) per commanded step, ``frames``
        self._table: tuple[np.ndarray, ...] | None = None

    @property
    def straight(self) -> bool:
        return self.theta == 0.0

    def _frame_k(self, k: int) -> tuple[float, float, float]:
        while len(self._o) <= k + 1:  # the recursion of plan_landings, bit for bit
            (ox, oy), psi = self._o[-1], self._psi[-1]
            dx, dy = rot(psi + self.theta / 2.0, self.L, self.s)
            self._o.append((ox + dx, oy + dy))
            self._psi.append(psi + self.theta)
        return (*self._o[k], self._psi[k])

    def frame(self, u: float) -> tuple[float, float, float]:
        """(ox, oy, psi) of F(u); before u = 0 the first chord is extended backwards."""
        k = max(int(math.floor(u)), 0)
        f = u - k
        ox, oy, psi = self._frame_k(k)
        if f == 0.0:
            return ox, oy, psi
        dx, dy = rot(psi + self.theta / 2.0, self.L, self.s)
        return ox + f * dx, oy + f * dy, psi + f * self.theta

    def frames(self, us: np.ndarray) -> np.ndarray:
        """(len(us), 3) array of ``frame(u)`` for every u, bit for bit: the frames F(k) and chords
        of the commanded steps are tabulated once (growing as the path is asked further), and the
        fractional part is the same multiply-add numpy does in IEEE double as Python does."""
        us = np.asarray(us, dtype=float)
        if us.size == 0:
            return np.zeros((0, 3))
        ks = np.maximum(np.floor(us), 0.0).astype(np.int64)
        need = int(ks.max()) + 1
        if self._table is None or len(self._table[0]) < need:
            n = max(need, 2 * (0 if self._table is None else len(self._table[0])), 64)
            self._frame_k(n)
            chords = [rot(p + self.theta / 2.0, self.L, self.s) for p in self._psi[:n]]
            self._table = (
                np.array([o[0] for o in self._o[:n]]),
                np.array([o[1] for o in self._o[:n]]),
                np.array(self._psi[:n]),
                np.array([c[0] for c in chords]),
                np.array([c[1] for c in chords]),
            )
        ox, oy, psi, dx, dy = self._table
        f = us - ks
        # f == 0: ox + 0 * dx is ox exactly, as ``frame`` returns it
        return np.column_stack([ox[ks] + f * dx[ks], oy[ks] + f * dy[ks], psi[ks] + f * self.theta])

    def lane(self, side: str) -> float:
        """Lateral TCP position of foot ``side`` in its own walking frame: sigma w/2 + delta."""
        sigma = SIDE_SIGN[side]
        return sigma * self.w / 2.0 + (self.s if sigma * self.s > 0.0 else 0.0)

    def foothold(self, side: str, u: float) -> Foothold:
        ox, oy, psi = self.frame(u)
        px, py = rot(psi, 0.0, self.lane(side))
        return Foothold(ox + px, oy + py, psi)

    def beside(self, other: Foothold, side: str) -> Foothold:
        """Foot ``side`` beside ``other`` at the step width, as plan_landings' closing step."""
        cx, cy = other.to_world(0.0, SIDE_SIGN[side] * self.w)
        return Foothold(cx, cy, other.yaw)

    def step_reach(self, longest_step: float) -> float:
        """The longest step in progress units: longest_step / L on a straight path (forward walks
        only).

        On a turning path a foot's step is not the progress it makes times L: the frame turns under
        the feet's lateral offsets, and the outer foot steps further (0.62 m for 2 units of 0.3 m
        at 0.15 rad per step). There it is the largest progress difference over which a step of
        either foot, measured forward in the frame of the other foot standing anywhere on the path,
        stays within longest_step (less 0.1 mm for the phases between the 32 sampled ones: the path
        repeats itself, moved rigidly, every commanded step, so a step's length depends only on its
        start's phase within a commanded step and on the progress difference); bisection per phase
        and foot.
        """
        lim = longest_step
        if self.straight:
            return lim / self.L
        top = lim / self.L
        reach = top
        for u0 in 1.0 + np.arange(32) / 32.0:
            for side in SIDES:
                st = self.foothold(OTHER[side], float(u0))
                c, sn = math.cos(st.yaw), math.sin(st.yaw)

                def ahead(d: float) -> float:
                    f = self.foothold(side, float(u0) + d)
                    return c * (f.x - st.x) + sn * (f.y - st.y)

                if ahead(top) <= lim - 1e-4:
                    continue
                a, b = 0.0, top
                for _ in range(40):
                    m = 0.5 * (a + b)
                    a, b = (m, b) if ahead(m) <= lim - 1e-4 else (a, m)
                reach = min(reach, a)
        return reach

    def sole_x_range(self, side: str, u: float, box: Box) -> tuple[float, float]:
        """(min, max) x of foot ``side``'s sole at progress u, in the box's frame."""
        f = self.foothold(side, u)
        c, s = math.cos(f.yaw - box.psi), math.sin(f.yaw - box.psi)
        tx, _ = box.to_frame(f.x, f.y)
        xs = [
            tx + c * px - s * py
            for px in (SOLE_HEEL, SOLE_TOE)
            for py in (-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH)
        ]
        return min(xs), max(xs)

    def sole_frames(self, side: str, us: np.ndarray) -> np.ndarray:
        """(len(us), 3): foot ``side``'s foothold (x, y, yaw) at every progress in ``us``, its
        own frame (TCP at the origin, x along the sole)."""
        fr = self.frames(us)
        y = self.lane(side)
        out = fr.copy()
        out[:, 0] -= np.sin(fr[:, 2]) * y
        out[:, 1] += np.cos(fr[:, 2]) * y
        return out

    def sole_meets(
        self, side: str, obstacles: ObstacleSet, members: list[int], us: np.ndarray, m: float
    ) -> np.ndarray:
        """Per progress in ``us``: foot ``side`` standing there comes within m of the members'
        SSVs, in the sole's own frame: the part of them within the sole's width plus m
        (``ObstacleSet.strip_extents``) reaches into the sole's length plus m."""
        x0, x1 = obstacles.strip_extents(
            members, self.sole_frames(side, us), -SOLE_HALF_WIDTH - m, SOLE_HALF_WIDTH + m
        )
        return (x1 > SOLE_HEEL - m) & (x0 < SOLE_TOE + m)

    def lane_forbidden(
        self, side: str, obstacles: ObstacleSet, members: list[int], u_star: float, m: float
    ) -> tuple[float, float] | None:
        """(u_f, u_b) of foot ``side`` for the members' SSVs (turning paths), each foothold taken
        in its own frame, or None when no foothold of that foot along the path comes within m.

        Where ``forbidden`` takes the box in F(u*) (its x range over the whole lane), this takes
        each candidate sole where it stands: a slanted obstacle is as deep as its part in the
        sole's width, and an obstacle beside the lane at u* that the turning lane meets further on
        counts. The zone is the hull of the grid points (LANE_GRID) within LANE_SPAN of u* whose
        sole meets it, its edges refined (``_first_free``)."""
        span = LANE_SPAN
        for _ in range(3):
            us = u_star + np.arange(-span, span + 0.5 * LANE_GRID, LANE_GRID)
            hit = self.sole_meets(side, obstacles, members, us, m)
            if not hit.any():
                return None
            i0, i1 = int(np.argmax(hit)), len(hit) - 1 - int(np.argmax(hit[::-1]))
            if i0 > 0 and i1 < len(hit) - 1:
                break
            span *= 2.0
        else:
            raise ValueError("SSTA: no foothold clears the obstacle along the path")

        def meets(u: np.ndarray) -> np.ndarray:
            return self.sole_meets(side, obstacles, members, u, m)

        front, back = _first_free(
            meets, [(float(us[i0 - 1]), float(us[i0])), (float(us[i1 + 1]), float(us[i1]))]
        )
        return front, back

    def sole_y_range(self, side: str, us: np.ndarray, box: Box) -> tuple[float, float]:
        """(min, max) y, in the box's frame, of foot ``side``'s sole corners at the progresses
        ``us``."""
        f = self.sole_frames(side, us)
        cb, sb = math.cos(box.psi), math.sin(box.psi)
        dx, dy = f[:, 0] - box.ox, f[:, 1] - box.oy
        ty = -sb * dx + cb * dy
        rel = f[:, 2] - box.psi
        ys = [
            ty + np.sin(rel) * px + np.cos(rel) * py
            for px in (SOLE_HEEL, SOLE_TOE)
            for py in (-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH)
        ]
        return float(np.min(ys)), float(np.max(ys))

    def forbidden(self, side: str, box: Box, u_star: float, m: float) -> tuple[float, float]:
        """(u_f, u_b): foot ``side`` may not stand at a progress in between, for the box taken in
        F(u_star) and the foothold margin m (module docstring)."""
        if self.straight:
            L = self.L
            return (u_star + (box.x0 - m - SOLE_TOE) / L, u_star + (box.x1 + m - SOLE_HEEL) / L)
        front = _bisect_edge(
            lambda u: self.sole_x_range(side, u, box)[1] - (box.x0 - m), u_star, -1.0
        )
        back = _bisect_edge(
            lambda u: (box.x1 + m) - self.sole_x_range(side, u, box)[0], u_star, +1.0
        )
        return front, back


#: the grid (progress units) on which ``WalkPath.lane_forbidden`` looks for a sole meeting an
#: obstacle, and how far from u* it looks first (widened twice when the obstacle reaches its end)
LANE_GRID = 1.0 / 16.0
LANE_SPAN = 2.0
#: points per refinement of a zone's edge (two refinements: the edge within 1/16/16/16 units)
LANE_REFINE = 17


def _first_free(meets, edges: list[tuple[float, float]]) -> list[float]:
    """Per edge (free, bad) between a progress where the sole is clear and one where it meets the
    obstacle, the free progress next to it, by two grids of LANE_REFINE points each (all edges in
    one call of ``meets`` per grid): within 2.5e-4 progress units (0.1 mm at L = 0.35 m)."""
    n = LANE_REFINE
    for _ in range(2):
        grids = [np.linspace(free, bad, n) for free, bad in edges]
        hit = meets(np.concatenate(grids)).reshape(len(edges), n)
        js = [int(np.argmax(h)) for h in hit]  # the first sample that meets (bad itself does)
        edges = [(float(g[j - 1]), float(g[j])) for g, j in zip(grids, js)]
    return [free for free, _ in edges]


def _bisect_edge(f, u0: float, direction: float, span: float = 1.0, iters: int = 48) -> float:
    """The root of a function f(u) that is <= 0 on the feasible side, searched from u0 toward
    ``direction``.

    direction -1: the largest u <= (about) u0 with f(u) <= 0 (f increasing); +1: the smallest u with
    f(u) <= 0 beyond u0 (f decreasing). The bracket is widened by ``span`` until it holds.
    """
    a = u0
    for _ in range(64):
        b = a + direction * span
        if f(b) <= 0.0:
            break
        a = b
    else:
        raise ValueError("SSTA: no foothold clears the box along the path")
    if f(a) <= 0.0:  # already feasible at u0: widen the other way until infeasible
        lo = a
        for _ in range(64):
            hi = lo - direction * span
            if f(hi) > 0.0:
                a, b = hi, lo
                break
            lo = hi
        else:
            return a
    # now f(a) > 0 >= f(b)
    for _ in range(iters):
        m = 0.5 * (a + b)
        if f(m) <= 0.0:
            b = m
        else:
            a = m
    return b
