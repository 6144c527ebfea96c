"""The SSTA's entry (``SSTA.plan``): a walk's footholds around an obstacle set, once per step.

The footholds of the steps not yet planned and their crossing swings change so that the feet
approximately avoid the obstacles' boxes; the RCA does the rest. A re-planning looks a horizon
ahead (HORIZON_DISTANCE of path, at least HORIZON_STEPS steps) and is fitted by ``Fitter``; walks
without forward progress are not adapted (``SSTA.unadapted``). docs/rca.md, "SSTA".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from functools import cached_property

import numpy as np

from planner.obstacle_boxes import ObstacleSet
from planner.ssta.adapt import AdaptedSwing, adapt_swing, warm_up
from planner.ssta.fitter import Fitter
from planner.ssta.limits import SSTALimits
from planner.ssta.path import WalkPath
from planner.ssta.result import Crossing, SSTAResult
from rt_core.walking.step_plan import SIDE_NAMES
from rt_core.walking.step_sequence import (
    OTHER,
    SIDES,
    SOLE_HALF_WIDTH,
    SOLE_HEEL,
    SOLE_TOE,
    Foothold,
    Landing,
    WalkCommand,
    plan_landings,
)
from rt_core.walking.swing import SwingSupportPoints

#: adapted swings an SSTA keeps (``SSTA.adapted_swing``)
ADAPTED_KEPT = 16
#: the look-ahead horizon (``SSTA.horizon``): path length (m) ahead of the front foot within which
#: a re-planning looks for obstacles, and beyond which the walk to the goal follows the commanded
#: footholds; at least HORIZON_STEPS commanded steps (docs/rca.md, "SSTA")
HORIZON_DISTANCE = 3.0
HORIZON_STEPS = 8.0


def _moved(pts: SwingSupportPoints, t_liftoff: float, t_touchdown: float) -> SwingSupportPoints:
    """The support points moved in time to lift off at t_liftoff (and touch down at t_touchdown,
    which differs from the moved touchdown by rounding at most)."""
    shift = t_liftoff - pts.t_liftoff
    return SwingSupportPoints(
        t_liftoff,
        t_touchdown,
        pts.start,
        pts.end,
        {c: tuple((t + shift, v) for t, v in ps) for c, ps in pts.interior.items()},
    )


class SSTA:
    """Plans the footholds of a walk around an obstacle set (docs/rca.md, "SSTA")."""

    def __init__(
        self,
        command: WalkCommand,
        initial_feet: dict[str, Foothold],
        limits: SSTALimits | None = None,
        horizon: float | None = None,
    ) -> None:
        """``horizon``: the look-ahead in progress units (commanded steps); None: HORIZON_DISTANCE
        of path, at least HORIZON_STEPS steps; math.inf: the whole walk."""
        self.command = command
        self.initial_feet = {s: initial_feet[s] for s in SIDES}
        self.limits = limits or SSTALimits()
        self.path = WalkPath(command, self.initial_feet)
        self.goal = float(command.n_steps)
        if horizon is None:
            horizon = (
                max(HORIZON_DISTANCE / command.step_length, HORIZON_STEPS)
                if command.step_length > 0.0
                else math.inf
            )
        if (
            isinstance(horizon, bool)
            or not isinstance(horizon, (int, float))
            or math.isnan(horizon)
            or horizon < HORIZON_STEPS
        ):
            raise ValueError(
                f"SSTA horizon: must be at least {HORIZON_STEPS} commanded steps (or inf), "
                f"got {horizon!r}"
            )
        self.horizon = float(horizon)
        warm_up(self.limits.enter_fraction)
        if self.applicable:
            self.step_reach  # on a turning path a few ms of bisection: here, not in the first plan
        self._adapted: dict[tuple, AdaptedSwing] = {}

    @cached_property
    def step_reach(self) -> float:
        """The longest step in progress units (``WalkPath.step_reach``; forward walks only:
        ``applicable``)."""
        return self.path.step_reach(self.limits.longest_step)

    def adapted_swing(
        self, pts: SwingSupportPoints, crossing: Crossing, stance: tuple[float, float]
    ) -> AdaptedSwing:
        """``adapt_swing`` of the nominal swing ``pts``, kept for the same swing, box and strategy.

        The fitter builds and checks every crossing swing it plans (on the step's swing time from
        t = 0), and the planner builds the one of the step it plans: the adapted profiles depend on
        the shares of the swing time only, so the second is the first moved to its lift-off time.
        The newest ADAPTED_KEPT results are kept."""
        T = pts.t_touchdown - pts.t_liftoff
        key = (
            round(T, 9),
            pts.start,
            pts.end,
            tuple(v for _, v in pts.interior.get("z", ())),
            crossing.side,
            crossing.strategy,
            crossing.dy,
            crossing.dz,
            crossing.limit,
            crossing.box,
            stance,
        )
        unit = self._adapted.get(key)
        if unit is None:
            unit = adapt_swing(_moved(pts, 0.0, T), crossing, self.limits, stance)
            if len(self._adapted) >= ADAPTED_KEPT:
                self._adapted.pop(next(iter(self._adapted)))
            self._adapted[key] = unit
        if pts.t_liftoff == 0.0 and unit.points.t_touchdown == pts.t_touchdown:
            return unit
        return replace(unit, points=_moved(unit.points, pts.t_liftoff, pts.t_touchdown))

    @property
    def applicable(self) -> bool:
        """Only forward walks are adapted (a backward walk or stepping in place passes no box)."""
        return self.command.step_length > 0.0

    def nominal(self) -> SSTAResult:
        """The commanded walk unchanged: plan_landings, landing k at progress k + 1, the closing one
        at n."""
        landings, progress = self.nominal_walk
        return SSTAResult(list(landings), list(progress))

    @cached_property
    def nominal_walk(self) -> tuple[tuple[Landing, ...], tuple[float, ...]]:
        """The commanded landings and their progress, built once: the fitter's walk beyond the
        horizon re-uses them (the same objects), so a long walk's tail costs no path evaluations."""
        landings = plan_landings(self.command, self.initial_feet)
        progress = [float(k + 1) for k in range(self.command.n_steps)] + [self.goal]
        return tuple(landings), tuple(progress)

    def plan(
        self,
        obstacles: ObstacleSet,
        committed: Sequence[Landing] = (),
        committed_progress: Sequence[float] = (),
    ) -> SSTAResult:
        """Every landing of the walk: ``committed`` (already planned, kept as they are) and the
        rest.

        ``committed_progress`` gives each committed landing's progress u (from an earlier result).
        """
        if len(committed) != len(committed_progress):
            raise ValueError(
                f"committed: {len(committed)} landings but {len(committed_progress)} progress "
                "values"
            )
        if not self.applicable:
            return self.unadapted(obstacles, len(committed))
        if not committed and len(obstacles) == 0:
            return self.nominal()
        fit = Fitter(self, obstacles, list(committed), [float(u) for u in committed_progress])
        return fit.run()

    def unadapted(self, obstacles: ObstacleSet, n_committed: int = 0) -> SSTAResult:
        """A walk the SSTA does not adapt (no forward progress: in place, sideways, turning on the
        spot, backward): the commanded landings, up to the first one not yet committed whose sole,
        or the way its foot sweeps from where it stood, comes within the foothold margin of an
        obstacle's box (below ``leg_height``). There the walk ends instead: that foot closes beside
        the other one (or steps in place) and the robot stands, decision too_large.

        The check, per landing, in the landing's own frame (TCP at the origin, x along the sole):
        the box of every obstacle (``ObstacleSet.boxes``, tight around its SSVs) against the
        rectangle that holds the sole where it lifts off and where it lands, grown by the margin.
        """
        res = self.nominal()
        if len(obstacles) == 0:
            return res
        landings, progress = res.landings, res.progress
        feet = dict(self.initial_feet)
        for k, landing in enumerate(landings):
            start = feet[landing.side]
            feet[landing.side] = landing.foothold
            if k < n_committed:
                continue
            hit = self.blocking(obstacles, start, landing.foothold)
            if hit is None:
                continue
            other = OTHER[landing.side]
            close = Landing(
                landing.side, self.path.beside(feet[other], landing.side), landing.step_height
            )
            if (
                self.blocking(obstacles, start, close.foothold) is not None
                or k == len(landings) - 1
            ):  # the closing step: in place
                close = Landing(landing.side, start, landing.step_height)
            out = SSTAResult(landings[:k] + [close], progress[:k] + [progress[k - 1] if k else 0.0])
            reason = (
                f"stops: the SSTA adapts forward walks only, and step {k} would put the "
                f"{SIDE_NAMES[landing.side]} foot within the foothold margin of {hit}"
            )
            out.add_note(k, hit, "too_large", reason)
            return out
        return res

    def blocking(self, obstacles: ObstacleSet, start: Foothold, end: Foothold) -> str | None:
        """The id of the first obstacle whose box meets the sole's sweep from ``start`` to ``end``
        (``unadapted``), or None."""
        b = obstacles.boxes(end.x, end.y, end.yaw)
        idx = np.flatnonzero(self.meets_sweep(b, start, end))
        return obstacles.ids[int(idx[0])] if idx.size else None

    def meets_sweep(self, b: np.ndarray, start: Foothold, end: Foothold) -> np.ndarray:
        """Which boxes ``b`` ((n, 6) xmin, xmax, ymin, ymax, zmin, zmax in the frame of ``end``,
        ``ObstacleSet.boxes``) meet the rectangle that holds the sole at ``start`` and at ``end``,
        grown by the foothold margin, below ``leg_height``."""
        c, s = math.cos(end.yaw), math.sin(end.yaw)
        xs, ys = [SOLE_HEEL, SOLE_TOE], [-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH]
        dyaw = start.yaw - end.yaw
        c0, s0 = math.cos(dyaw), math.sin(dyaw)
        sx, sy = (
            c * (start.x - end.x) + s * (start.y - end.y),
            -s * (start.x - end.x) + c * (start.y - end.y),
        )
        for px in (SOLE_HEEL, SOLE_TOE):  # the start sole's corners in the end sole's frame
            for py in (-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH):
                xs.append(sx + c0 * px - s0 * py)
                ys.append(sy + s0 * px + c0 * py)
        m = self.limits.foothold_margin
        return (
            (b[:, 0] < max(xs) + m)
            & (b[:, 1] > min(xs) - m)
            & (b[:, 2] < max(ys) + m)
            & (b[:, 3] > min(ys) - m)
            & (b[:, 4] <= self.limits.leg_height)
            & (b[:, 5] > 0.0)
        )
