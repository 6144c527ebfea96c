"""Where the SSTA plans a moving obstacle: the volume it sweeps while the feet can reach it.

A moving obstacle (``MovingSSVs``: SSVs at ``stamp``, velocity v) is at c(t) = c0 + v (t - stamp)
(c0 the mean of its core points; rho the largest horizontal distance of its SSVs from c0). The
robot's feet over time come from its ``Schedule``: the steps already planned (fixed, as sent to
the controller), then the commanded walk from the last of them on, one commanded step per step
time up to the goal, then standing. At time t the feet can reach the disc of radius
``reach`` around the swing foot's way (the segment from its lift-off to its touchdown foothold)
and around the stance foot; the obstacle *meets* the feet at t when

    dist(c(t), feet(t)) <= rho + reach.

The SSTA plans the obstacle as the volume it sweeps over the window W of times it meets the feet
(``MovingSSVs.sweep``), from the start of the step in progress at its stamp on, sampled on a grid
of absolute times (``GRID``), so that the next report of the same motion (a later stamp, the
parts moved by v times the difference) gives the same volume to rounding, and the planner does
not re-plan for it (``replan_tolerance``) within the step: the part of W before the stamp, at
most one step time, is kept for that stability (and stays on the safe side). An obstacle
that never meets the feet is planned where it is at the end of the schedule, out of their way.
The schedule changes only when a step is planned (once per step): the window does not depend on
the re-planned steps it would move. A robot the SSTA stops stands where the schedule walks on;
an obstacle that would come to the standing robot later is not something steps can avoid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from rt_core.model.obstacle_motion import MovingSSVs, motion_of
from rt_core.model.ssv_model import SSV

#: s, the sampling of the meeting window, on absolute times k * GRID
GRID = 0.05


@dataclass(frozen=True)
class Schedule:
    """The feet over time: per step k over [t0[k], t1[k]) the swing foot's way a[k] -> b[k] and
    the stance foot s[k] (x, y); after the last step the feet stand at a[-1] = b[-1] and s[-1]."""

    t0: np.ndarray
    t1: np.ndarray
    a: np.ndarray  # (n, 2)
    b: np.ndarray  # (n, 2)
    s: np.ndarray  # (n, 2)

    @property
    def end(self) -> float:
        return float(self.t1[-1])

    def step_start(self, t: float) -> float:
        """The start of the step in progress at t (the first step's before it)."""
        k = int(np.searchsorted(self.t0, t, side="right")) - 1
        return float(self.t0[max(k, 0)])

    def distance(self, t: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Horizontal distance of each point c[j] (m, 2) from the feet at t[j] (their ways)."""
        k = np.clip(np.searchsorted(self.t1, t, side="right"), 0, len(self.t1) - 1)
        a, b, s = self.a[k], self.b[k], self.s[k]
        ab = b - a
        n2 = np.einsum("ij,ij->i", ab, ab)
        f = np.clip(np.einsum("ij,ij->i", c - a, ab) / np.where(n2 > 0.0, n2, 1.0), 0.0, 1.0)
        on_way = np.linalg.norm(c - (a + f[:, None] * ab), axis=1)
        return np.minimum(on_way, np.linalg.norm(c - s, axis=1))


def meeting_window(
    obstacle: MovingSSVs, schedule: Schedule, reach: float, t_from: float
) -> tuple[float, float] | None:
    """[t_a, t_b] (on the GRID) of the times from ``t_from`` to the schedule's end at which the
    obstacle meets the feet (module docstring), or None."""
    pts = np.concatenate([s.points for s in obstacle])
    rad = np.concatenate([np.full(len(s.points), s.radius) for s in obstacle])
    c0 = pts[:, :2].mean(axis=0)
    rho = float(np.max(np.linalg.norm(pts[:, :2] - c0, axis=1) + rad))
    k0, k1 = math.floor(t_from / GRID), math.ceil(schedule.end / GRID)
    if k1 < k0:
        return None
    t = np.arange(k0, k1 + 1) * GRID
    c = c0 + np.outer(t - obstacle.stamp, obstacle.velocity[:2])
    meets = np.flatnonzero(schedule.distance(t, c) <= rho + reach)
    if meets.size == 0:
        return None
    return float(t[meets[0]]), float(t[meets[-1]])


def planned_volumes(
    obstacles: Mapping[str, Sequence[SSV]], schedule: Schedule, reach: float
) -> dict[str, Sequence[SSV]]:
    """The obstacle set the SSTA plans with: standing obstacles as they are, each moving one as
    the volume it sweeps over its meeting window (from the start of the step in progress at its
    stamp), or where it is at the schedule's end when it does not meet the feet."""
    out: dict[str, Sequence[SSV]] = {}
    for oid, ssvs in obstacles.items():
        m = motion_of(ssvs)
        if m is None:
            out[oid] = ssvs
            continue
        w = meeting_window(m, schedule, reach, schedule.step_start(m.stamp))
        out[oid] = m.at(max(schedule.end, m.stamp)) if w is None else m.sweep(*w)
    return out


def has_motion(obstacles: Mapping[str, Sequence[SSV]]) -> bool:
    return any(motion_of(s) is not None for s in obstacles.values())
