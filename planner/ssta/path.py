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

from planner.obstacle_boxes import Box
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
