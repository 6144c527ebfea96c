"""One SSTA re-planning (``Fitter``): the landings from the committed feet to the goal, cluster by
cluster of obstacles in the path ahead.

Per cluster (nearest first, merged where no foothold fits between them) ``decide`` says how; the
fitter walks up in equal steps of at most one commanded step, crosses (beside: the blocked foot
from before the box to behind it; both_feet: stop, cross, land beside) or stops in front, and
builds and checks the crossing swings that lift off or land within the box's x range. Beyond the
horizon it rejoins the commanded landings (``_rejoin``). docs/rca.md, "SSTA".
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from planner.obstacle_boxes import Box, ObstacleSet
from planner.ssta.decide import Cluster, Decision, decide, over_instead
from planner.ssta.limits import EPS, PLATEAU_ALLOWANCE
from planner.ssta.path import rot
from planner.ssta.result import Crossing, SSTAResult
from planner.ssta.timing import designed_peak_acceleration, swing_window, toe_and_heel_shares
from rt_core.walking.step_plan import SIDE_NAMES
from rt_core.walking.step_sequence import (
    OTHER,
    SIDES,
    SOLE_HALF_WIDTH,
    SOLE_HEEL,
    SOLE_TOE,
    Foothold,
    Landing,
)
from rt_core.walking.swing import SwingSupportPoints

if TYPE_CHECKING:
    from planner.ssta.walk import SSTA

#: a step shorter than this (m) toward a target is not taken, and feet this close in progress
#: count as side by side: an obstacle that perception reports a few millimetres off from one
#: snapshot to the next must not make the robot add steps in place
SNAP_DISTANCE = 0.005
#: feet this close (m) before the stop in front of a box cross it from where they are when the
#: longest step still reaches behind it: a box that moves away must not make the robot creep after
#: it
CREEP_DISTANCE = 0.05

#: a crossing whose adapted swing still falls more than this (m) short of its strategy
#: (``adapt_swing``: clearance over the box, or the shift beside it), within its limit, is not
#: planned: the robot stops in front of the box instead (too_large)
SWING_SHORT_TOLERANCE = 0.001

#: m an obstacle may lie beside a lane in F(u*) on a turning path and still be checked against
#: each foothold (``WalkPath.lane_forbidden``): at 8 deg per step of 0.2 m a lane leaves the
#: frame's x axis by 6 cm within a step and a half of u*, the sole's toe turns by 3 cm more
TURN_LANE_PAD = 0.10
#: progress units of the foot's sweep before its zone and after it that ``Fitter._swing_box``
#: takes the strip from (its last foothold before the box and its first behind it lie within one
#: step of the zone's edges)
LANE_SWEEP = 1.0


def _zones_meet(a: Cluster, b: Cluster) -> bool:
    """No foothold fits between the two clusters: for some foot, b's zone starts before a's ends,
    or a foot blocked by one of them would stand between them within the other's zone."""
    fronts = [b.u_f[s] for s in SIDES if b.blocked[s]]
    backs = [a.u_b[s] for s in SIDES if a.blocked[s]]
    return bool(fronts and backs) and min(fronts) < max(backs) + EPS


class Fitter:
    """One re-planning: walks from the committed state to the goal, obstacle cluster by cluster."""

    def __init__(
        self, ssta: SSTA, obstacles: ObstacleSet, committed: list[Landing], progress: list[float]
    ) -> None:
        self.ssta, self.lim, self.path = ssta, ssta.limits, ssta.path
        self.obstacles = obstacles
        self.landings = list(committed)
        self.progress = list(progress)
        self.result = SSTAResult(self.landings, self.progress)
        feet = dict(ssta.initial_feet)
        u = {"r": 0.0, "l": 0.0}
        for land, p in zip(committed, progress):
            feet[land.side] = land.foothold
            u[land.side] = p
        self.feet, self.u = feet, u
        self.n_committed = len(committed)
        self.last = committed[-1].side if committed else OTHER[ssta.command.first_swing]
        # obstacles are looked for up to the horizon ahead of the front foot as planned so far
        # (fixed for this re-planning); with the goal within it, the fitting is the whole walk's
        self.u_ahead = max(u.values()) + ssta.horizon
        self.u_limit = min(self.goal_u, self.u_ahead)
        self.result.horizon = self.u_ahead if self.u_ahead < self.goal_u else math.inf
        self.work = self.result.work
        self.lam = ssta.step_reach  # the longest step in progress units
        self.step_height = ssta.command.step_height
        cmd = ssta.command
        # every step's swing time (StepSequence.from_landings)
        self.swing_time = cmd.step_time * (1.0 - cmd.ds_fraction)
        self._u_star_raw: np.ndarray | None = None
        self._table: tuple[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        self._cluster_cache: dict[tuple[tuple[int, ...], float], Cluster] = {}
        self._swing_boxes: dict[tuple, Box] = {}

    # -- landings ----------------------------------------------------------------------------------
    @property
    def next_side(self) -> str:
        return OTHER[self.last]

    def _land(
        self, side: str, u: float, foothold: Foothold | None = None, height: float | None = None
    ) -> int:
        if side == self.last:
            raise AssertionError("SSTA: the same foot would swing twice")
        f = foothold if foothold is not None else self.path.foothold(side, u)
        self.work["landed"] += 1
        self.landings.append(Landing(side, f, self.step_height if height is None else height))
        self.progress.append(u)
        self.feet[side], self.u[side], self.last = f, u, side
        return len(self.landings) - 1

    def _landing_of(self, side: str) -> int:
        """The index of the landing foot ``side`` stands on (-1: it has not moved yet)."""
        return max((i for i, land in enumerate(self.landings) if land.side == side), default=-1)

    def _land_beside(self, height: float | None = None) -> int:
        """The next foot lands beside the last one (same progress)."""
        s = self.next_side
        return self._land(s, self.u[self.last], self.path.beside(self.feet[self.last], s), height)

    @property
    def snap(self) -> float:
        """SNAP_DISTANCE in progress units."""
        return SNAP_DISTANCE / self.path.L

    def _side_by_side(self) -> bool:
        return abs(self.u["r"] - self.u["l"]) <= self.snap

    def _walk_to(self, target: float, snap: bool = True) -> None:
        """Equal steps of at most one commanded step until the last landing is at ``target``
        (none when it is less than SNAP_DISTANCE ahead, unless ``snap`` is False)."""
        u0 = self.u[self.last]
        gap = target - u0
        if gap <= (self.snap if snap else EPS):
            return
        k = max(1, math.ceil(gap - 1e-9))
        d = gap / k
        for j in range(1, k + 1):
            self._land(self.next_side, target if j == k else u0 + j * d)

    def _stop(self, cl: Cluster | None = None, height: float | None = None) -> int | None:
        """The next foot joins the last one: beside it, or, when beside it would be inside the
        foothold margin of ``cl``, at the margin's front edge u_f instead: behind the last foot
        (stepping back if it stands further ahead, staying if it stands there already). The last
        foot stands beside the box when it was planned before this re-planning (the box appeared or
        moved next to it since), when it passed beside the box before the other foot's crossing
        was found not to fly (``_swing_fault``), or on a turning path when the zones of the two
        feet differ (each foothold in its own frame, ``WalkPath.lane_forbidden``)."""
        if self._side_by_side():
            return None
        s = self.next_side
        if (
            cl is not None
            and cl.blocked[s]
            and cl.u_f[s] + EPS < self.u[self.last] < cl.u_b[s] - EPS
        ):
            if abs(self.u[s] - cl.u_f[s]) <= self.snap:
                return None
            return self._land(s, cl.u_f[s], height=height)
        return self._land_beside(height)

    # -- obstacles ---------------------------------------------------------------------------------
    def _clusters(self) -> Iterator[Cluster]:
        """The obstacles in the path ahead, merged where no foothold fits between them, nearest
        first (each cluster's box and limits built only when the caller gets to it)."""
        obs, path = self.obstacles, self.path
        n = len(obs)
        if n == 0:
            return
        u_rear = min(self.u.values())
        u_hi = min(max(self.goal_u, u_rear), self.u_ahead) + 4.0  # the horizon's end, or the goal's
        if path.straight:
            if self._u_star_raw is None:  # the obstacles' progress: fixed for the whole fitting
                c = obs.centres()
                ox0, oy0, psi0 = path.frame(0.0)
                ex, ey = rot(psi0, path.L, path.s)
                self._u_star_raw = ((c[:, 0] - ox0) * ex + (c[:, 1] - oy0) * ey) / (
                    ex * ex + ey * ey
                )
            u_star = self._u_star_raw
        else:
            c = obs.centres()
            grid = np.arange(max(u_rear - 2.0, 0.0), u_hi + 0.125, 0.125)
            fr = path.frames(grid)[:, :2]
            self.work["path_samples"] += len(grid)
            d2 = (c[:, None, 0] - fr[None, :, 0]) ** 2 + (c[:, None, 1] - fr[None, :, 1]) ** 2
            u_star = grid[np.argmin(d2, axis=1)]
        u_star = np.clip(u_star, u_rear - 2.0, u_hi)
        any_blocked, u_f, u_b = self._obstacle_table(u_star)
        ahead = any_blocked & (u_f < self.u_limit + EPS) & (u_b > u_rear + EPS)
        idx = np.flatnonzero(ahead)
        if idx.size == 0:
            return
        order = idx[np.argsort(u_f[idx], kind="stable")]
        groups: list[list[int]] = []
        end = -math.inf
        for k in order:
            if groups and u_f[k] < end + EPS:
                groups[-1].append(int(k))
                end = max(end, u_b[k])
            else:
                groups.append([int(k)])
                end = u_b[k]
        if path.straight:
            for g in groups:
                yield self._make_cluster(g, float(np.mean(u_star[g])))
            return
        # on a turning path the table's zones are estimates: neighbours whose exact zones
        # (``WalkPath.lane_forbidden``) overlap, for either foot, are one cluster
        i = 0
        while i < len(groups):
            g = list(groups[i])
            cl = self._make_cluster(g, float(np.mean(u_star[g])))
            while i + 1 < len(groups):
                nxt = self._make_cluster(groups[i + 1], float(np.mean(u_star[groups[i + 1]])))
                if not _zones_meet(cl, nxt):
                    break
                i += 1
                g = g + list(groups[i])
                cl = self._make_cluster(g, float(np.mean(u_star[g])))
            i += 1
            yield cl

    def _obstacle_table(self, u_star: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per obstacle, each boxed in the frame at its progress u_star: in some foot's path, and
        the straight-path limits u_f, u_b (an estimate on a turning path, refined per cluster).

        A function of u_star alone, which changes only when the walk's rear passes an obstacle by
        two steps (the clip in ``_clusters``): the last table is kept for the same u_star."""
        key = u_star.tobytes()
        if self._table is not None and self._table[0] == key:
            return self._table[1]
        obs, path, lim = self.obstacles, self.path, self.lim
        n = len(obs)
        if path.straight:  # F(u) = F(0) moved u chords: no loop over the obstacles
            ox0, oy0, psi0 = path.frame(0.0)
            ex, ey = rot(psi0, path.L, path.s)
            b = obs.boxes(ox0 + u_star * ex, oy0 + u_star * ey, np.full(n, psi0))
        else:
            frames = path.frames(u_star)
            self.work["path_samples"] += len(u_star)
            b = obs.boxes(frames[:, 0], frames[:, 1], frames[:, 2])
        m = lim.foothold_margin
        # on a turning path the lanes bend away from F(u*): an obstacle just beside a lane there
        # is a candidate, the cluster's footholds decide (``WalkPath.lane_forbidden``)
        pad = 0.0 if path.straight else TURN_LANE_PAD
        keep = (b[:, 5] > 1e-3) & (b[:, 4] <= lim.leg_height)
        blocked = {}
        for s in SIDES:
            y = path.lane(s)
            blocked[s] = (
                keep
                & (y + SOLE_HALF_WIDTH > b[:, 2] - m - pad)
                & (y - SOLE_HALF_WIDTH < b[:, 3] + m + pad)
            )
        L = path.L
        table = (
            blocked["r"] | blocked["l"],
            u_star + (b[:, 0] - m - SOLE_TOE) / L,
            u_star + (b[:, 1] + m - SOLE_HEEL) / L,
        )
        self._table = (key, table)
        return table

    def _make_cluster(self, members: list[int], u_star: float) -> Cluster:
        """The cluster of these obstacles at progress u_star (kept: the fitter asks for the same
        cluster again after each one it handles)."""
        key = (tuple(members), u_star)
        cl = self._cluster_cache.get(key)
        if cl is None:
            cl = self._cluster_cache[key] = self._build_cluster(members, u_star)
        return cl

    def _build_cluster(self, members: list[int], u_star: float) -> Cluster:
        ox, oy, psi = self.path.frame(u_star)
        box = self.obstacles.box(members, ox, oy, psi)
        m = self.lim.foothold_margin
        blocked, u_f, u_b = {}, {}, {}
        for s in SIDES:
            if not self.path.straight:  # each foothold in its own frame
                zone = self.path.lane_forbidden(s, self.obstacles, members, u_star, m)
                blocked[s] = zone is not None
                if zone is not None:
                    u_f[s], u_b[s] = zone
                continue
            y = self.path.lane(s)
            blocked[s] = (y + SOLE_HALF_WIDTH > box.y0 - m) and (y - SOLE_HALF_WIDTH < box.y1 + m)
            if blocked[s]:
                u_f[s], u_b[s] = self.path.forbidden(s, box, u_star, m)
        return Cluster(members, u_star, box, blocked, u_f, u_b)

    def _swing_box(self, cl: Cluster, side: str, dec: Decision) -> Box:
        """The box a crossing swing of foot ``side`` is built and checked against: on a straight
        path the cluster's; on a turning path (``lane_forbidden``) its part in the strip of F(u*)
        that the foot's sole sweeps, from its last foothold before the box to its first behind it
        (LANE_SWEEP units beyond each), plus the swing margin and a sideways swing's shift: a
        slanted obstacle is crossed where the foot passes it, as its footholds are placed."""
        box = cl.box
        if self.path.straight or not cl.blocked[side] or dec.strategy[side] == "none":
            return box
        key = (tuple(cl.members), cl.u_star, side, dec.strategy[side], dec.dy[side])
        got = self._swing_boxes.get(key)
        if got is not None:
            return got
        us = np.linspace(cl.u_f[side] - LANE_SWEEP, cl.u_b[side] + LANE_SWEEP, 33)
        lo, hi = self.path.sole_y_range(side, us, box)
        lo, hi = lo - self.lim.swing_margin, hi + self.lim.swing_margin
        if dec.strategy[side] == "sideways":
            shift = dec.dy[side] + math.copysign(2.0 * PLATEAU_ALLOWANCE, dec.dy[side])
            lo, hi = min(lo, lo + shift), max(hi, hi + shift)
        x0, x1 = self.obstacles.strip_extents(
            cl.members, np.array([[box.ox, box.oy, box.psi]]), lo, hi
        )
        got = box
        if x0[0] <= x1[0]:
            got = replace(box, x0=max(box.x0, float(x0[0])), x1=min(box.x1, float(x1[0])))
        self._swing_boxes[key] = got
        return got

    @property
    def goal_u(self) -> float:
        return self.ssta.goal

    # -- the walk ----------------------------------------------------------------------------------
    def run(self) -> SSTAResult:
        stopped = False
        if self.ssta.applicable:
            for _ in range(1000):
                cl = next((c for c in self._clusters() if self._pending(c)), None)
                if cl is None:
                    break
                self.result.clusters.append(cl.box)
                if not self._handle(cl):
                    stopped = True
                    break
            else:
                raise RuntimeError("SSTA: the obstacle handling did not terminate")
        if not stopped:
            if self.goal_u - self.u[self.last] > self.ssta.horizon + EPS:
                self._rejoin()
            else:
                self._walk_to(self.goal_u)
                self._stop()
        if not self.landings:  # nothing to do at all: keep the sequence valid with a step in place
            self._land(self.next_side, self.u[self.next_side], self.feet[self.next_side])
        return self.result

    def _status(self, cl: Cluster, side: str) -> str:
        """'free' (lane not blocked), 'before' (still to cross it) or 'passed'.

        A foot standing inside the forbidden zone (the obstacle moved or appeared next to it)
        counts as before the box while its progress is less than the zone's middle: it still has
        to get past the box, with its swing adapted, from where it stands.
        """
        if not cl.blocked[side]:
            return "free"
        u, lo, hi = self.u[side], cl.u_f[side], cl.u_b[side]
        if u <= lo + EPS:
            return "before"
        if u >= hi - EPS:
            return "passed"
        return "before" if u < 0.5 * (lo + hi) else "passed"

    def _pending(self, cl: Cluster) -> bool:
        return any(
            self._status(cl, s) == "before" and cl.u_f[s] < self.u_limit + EPS for s in SIDES
        )

    def _rejoin(self) -> None:
        """The walk to a goal beyond the horizon: equal steps (at most one commanded step, at least
        half of one) from the last landing to the first commanded landing p (at progress p, an
        integer) that the alternating feet reach with its own foot, then the commanded landings
        p .. n and the closing one, re-used as they are (``SSTA.nominal_walk``).

        The walk to the goal within the horizon spreads the last landing's offset from the commanded
        grid over all the remaining steps (``_walk_to``); over a long walk that makes every foothold
        depend on the goal hundreds of steps away and costs a landing per remaining step in every
        re-planning. Joining the grid within a few steps keeps both local: every re-planning from
        these landings (one step on) joins at the same p, and a walk that is on the grid already
        (no box crossed, or the feet at a commanded landing) continues with the commanded landings.
        """
        landings, progress = self.ssta.nominal_walk
        u0, a, b = self.u[self.last], self.next_side, self.last
        n = len(landings) - 1  # the closing landing is landings[n]
        for p in range(max(math.floor(u0 + EPS) + 1, 1), math.floor(u0) + 5):
            if p > n - 1:
                break
            gap = p - u0
            for k in range(max(1, math.ceil(gap - 1e-9)), math.floor(2.0 * gap + 1e-9) + 1):
                if (a if k % 2 else b) != landings[p - 1].side:
                    continue
                for j in range(1, k):
                    self._land(self.next_side, u0 + j * gap / k)
                self.landings.extend(landings[p - 1 :])
                self.progress.extend(progress[p - 1 :])
                end = landings[-1]
                self.feet[end.side], self.u[end.side], self.last = (
                    end.foothold,
                    progress[-1],
                    end.side,
                )
                self.feet[landings[-2].side], self.u[landings[-2].side] = (
                    landings[-2].foothold,
                    progress[-2],
                )
                return
        # the grid is not reachable (the goal too close to join it): the walk as within the horizon
        self._walk_to(self.goal_u)
        self._stop()

    def _handle(self, cl: Cluster) -> bool:
        """Plan the steps past one cluster; False when the walk stops in front of it. On a turning
        path a crossing with a sideways swing that cannot be flown is planned again stepping over
        (``over_instead``) before the walk stops."""
        dec = decide(cl, self.path, self.lim, self.lam, self._staggered(cl))
        alt = None if self.path.straight or dec.kind == "too_large" else over_instead(dec, self.lim)
        if alt is None:
            return self._handle_with(cl, dec)
        saved = self._save()
        if self._handle_with(cl, dec):
            return True
        self._restore(saved)
        return self._handle_with(cl, alt)

    def _save(self) -> tuple:
        r = self.result
        return (
            len(self.landings),
            dict(self.feet),
            dict(self.u),
            self.last,
            dict(r.crossings),
            {k: list(v) for k, v in r.entries.items()},
        )

    def _restore(self, saved: tuple) -> None:
        n, feet, u, last, crossings, entries = saved
        del self.landings[n:]
        del self.progress[n:]
        self.feet, self.u, self.last = feet, u, last
        self.result.crossings.clear()
        self.result.crossings.update(crossings)
        self.result.entries.clear()
        self.result.entries.update(entries)

    def _handle_with(self, cl: Cluster, dec: Decision) -> bool:
        status = {s: self._status(cl, s) for s in SIDES}
        before = [s for s in SIDES if status[s] == "before"]
        if dec.kind == "too_large":
            return self._stop_before(cl, dec)
        if len(before) == 2:
            return self._cross_both(cl, dec)
        f = before[0]
        return self._cross_one(cl, dec, f, passed_other=status[OTHER[f]] == "passed")

    def _crossing(self, step: int, side: str, cl: Cluster, dec: Decision) -> None:
        cr = self._crossing_of(step, side, cl, dec)
        if cr.strategy != "none":
            self.result.crossings[step] = cr
        self.result.add_entry(step, cr.entry())

    def _crossing_of(self, step: int, side: str, cl: Cluster, dec: Decision) -> Crossing:
        strat = dec.strategy[side]
        return Crossing(
            step,
            side,
            dec.kind,
            strat,
            dec.dy[side] if strat == "sideways" else 0.0,
            dec.dz if strat == "over" else 0.0,
            self._swing_box(cl, side, dec),
            dec.reason,
            dec.limit.get(side, math.inf),
        )

    def _swing_fault(
        self,
        side: str,
        start: Foothold,
        target: Foothold,
        stance: Foothold,
        cl: Cluster,
        dec: Decision,
    ) -> str | None:
        """Why the adapted swing of foot ``side`` from ``start`` to ``target`` past the box, beside
        ``stance``, cannot be flown, or None (a foot passing beside: None). The swing is built as
        the pattern will build it, on the step's swing time from t = 0 (the adapted profiles depend
        on the shares of the swing time only):

        - it falls short of its strategy (``adapt_swing``: clearance over the box or the shift
          beside it) by more than SWING_SHORT_TOLERANCE; a swing that lifts off and lands outside
          the box's x range (swing margin included) on a straight path is clear by construction
          (it is over the box's x range only on its plateau, within the limit: ``decide``);
        - its foot accelerates by more than ``max_swing_acceleration`` (in its designed profiles,
          ``designed_peak_acceleration``; the built spline rings a few per cent above it): the
          servos and the IK's rate limits do not follow such a swing, and the real foot leaves its
          path by centimetres where it passes closest to the box (a rise or shift-out squeezed
          into the start of the swing by a foothold just in front of the box)."""
        cr = self._crossing_of(-1, side, cl, dec)
        if cr.strategy == "none":
            return None
        pts = SwingSupportPoints.nominal(
            0.0, self.swing_time, start.pose6(), target.pose6(), self._height(dec, side)
        )
        what = f"the {SIDE_NAMES[side]} foot's {dec.strategy[side]} swing"
        l_in, l_out = toe_and_heel_shares(pts, cr.box, self.lim)
        if not (self.path.straight and 0.0 < l_in and l_out < 1.0):
            short = self.ssta.adapted_swing(pts, cr, (stance.x, stance.y)).short
            if short > SWING_SHORT_TOLERANCE:
                return (
                    f"{what} cannot clear the box from where it stands ({1e3 * short:.1f} mm "
                    f"short within its limit)"
                )
        window = swing_window(pts, cr, self.lim, (stance.x, stance.y))
        acc = designed_peak_acceleration(pts, cr, self.lim, window)
        if acc > self.lim.max_swing_acceleration:
            return (
                f"{what} would accelerate the foot by {acc:.0f} m/s^2 > "
                f"{self.lim.max_swing_acceleration:.0f} m/s^2 (the foot stands too close to the "
                f"box, or the step is too short in time, for its rise or shift)"
            )
        return None

    def _unswingable(
        self,
        swings: Sequence[tuple[str, Foothold, Foothold, Foothold]],
        cl: Cluster,
        dec: Decision,
    ) -> str | None:
        """Why one of the crossing swings (side, start, target, stance) cannot be flown, or
        None."""
        for side, start, target, stance in swings:
            why = self._swing_fault(side, start, target, stance, cl, dec)
            if why is not None:
                return why
        return None

    def _height(self, dec: Decision, side: str) -> float:
        """The landing's nominal apex: the over height for a foot stepping over, else the
        command's."""
        return dec.dz if dec.strategy[side] == "over" else self.step_height

    def _stop_before(self, cl: Cluster, dec: Decision) -> bool:
        sides = [s for s in SIDES if self._status(cl, s) == "before"]
        target = min(cl.u_f[s] for s in sides)
        if all(self._status(cl, s) in ("before", "free") for s in SIDES):
            self._walk_to(max(target, self.u[self.last]))
        return self._stuck(cl, dec.reason, "stops in front")

    def _staggered(self, cl: Cluster) -> bool:
        """Both feet blocked on a turning path, their zones' fronts more than SNAP_DISTANCE and at
        most one commanded step apart (a slanted obstacle, each foothold in its own frame): the
        feet stop at their own fronts (``_cross_both``)."""
        if self.path.straight or not all(cl.blocked.values()):
            return False
        stagger = max(cl.u_f.values()) - min(cl.u_f.values())
        return self.snap < stagger <= 1.0

    def _stop_staggered(self, cl: Cluster) -> str:
        """Walk up to a slanted obstacle (``_staggered``): the foot whose zone starts later (b)
        stands last, at its zone's front u_f[b] (within SNAP_DISTANCE), the other (a, the one to
        cross first) at or behind its own front; a crossing then spans max u_b - u_f[b]
        (``decide``). Feet that stand so already take no step. Returns a."""
        b = max(SIDES, key=lambda s: cl.u_f[s])
        a = OTHER[b]
        tb = cl.u_f[b]
        if self.last == b and abs(self.u[b] - tb) <= self.snap and self.u[a] <= cl.u_f[a] + EPS:
            return a
        if self.u[self.last] < cl.u_f[a]:
            self._walk_to(cl.u_f[a])
        if self.last == b:  # a comes up to b, but not into its own zone
            ua = min(self.u[b], cl.u_f[a])
            self._land(a, ua, self.path.beside(self.feet[b], a) if ua == self.u[b] else None)
        self._land(b, max(tb, self.u[b]))
        return a

    def _cross_both(self, cl: Cluster, dec: Decision) -> bool:
        lam, room = self.lam, self.lim.extra_room / self.path.L
        if self._staggered(cl) and all(self.u[s] <= cl.u_f[s] + EPS for s in SIDES):
            saved = self._save()
            a = self._stop_staggered(cl)
            b = OTHER[a]
            back = max(cl.u_b.values())
            u_cross = back + max(0.0, min(room, lam - (back - self.u[b])))
            fa = self.path.foothold(a, u_cross)
            why = self._unswingable(
                [
                    (a, self.feet[a], fa, self.feet[b]),
                    (b, self.feet[b], self.path.beside(fa, b), fa),
                ],
                cl,
                dec,
            )
            if why is not None:  # no staggered stop: the feet stop together before the front
                self._restore(saved)
                self._walk_to(max(min(cl.u_f.values()), self.u[self.last]))
                return self._stuck(cl, why)
            return self._cross_then_beside(cl, dec, a, b, u_cross, fa)
        front, back = min(cl.u_f.values()), max(cl.u_b.values())
        slack = lam - (back - front)
        u_now = self.u[self.last]
        u_stop = max(front - min(room, slack / 2.0), u_now)
        # close enough (within SNAP_DISTANCE, or CREEP_DISTANCE of a box that moved away) and the
        # longest step reaches behind the box from here: cross from where the feet stand. Beyond
        # the longest step's reach the feet move up however little it is (a step under
        # SNAP_DISTANCE rather than a crossing step longer than the longest step).
        reach = back - u_now <= lam + EPS
        if reach and u_stop - u_now <= max(self.snap, CREEP_DISTANCE / self.path.L):
            u_stop = u_now
        self._walk_to(u_stop, snap=reach)
        self._stop(cl)
        u_stop = self.u[self.last]
        a, b = self.next_side, self.last
        u_cross = back + max(0.0, min(room, lam - (back - u_stop)))
        fa = self.path.foothold(a, u_cross)
        why = self._unswingable(
            [(a, self.feet[a], fa, self.feet[b]), (b, self.feet[b], self.path.beside(fa, b), fa)],
            cl,
            dec,
        )
        if why is not None:
            return self._stuck(cl, why)
        return self._cross_then_beside(cl, dec, a, b, u_cross, fa)

    def _cross_then_beside(
        self, cl: Cluster, dec: Decision, a: str, b: str, u_cross: float, fa
    ) -> bool:
        """Foot a crosses to its foothold ``fa`` (at progress u_cross), then foot b lands beside
        it, each swing adapted to the cluster."""
        step_a = self._land(a, u_cross, fa, height=self._height(dec, a))
        self._crossing(step_a, a, cl, dec)
        step_b = self._land_beside(height=self._height(dec, b))
        self._crossing(step_b, b, cl, dec)
        return True

    def _cross_one(self, cl: Cluster, dec: Decision, f: str, passed_other: bool) -> bool:
        """Foot f still has to cross; the other foot g is free (beside) or already behind
        (mid-crossing)."""
        g = OTHER[f]
        lam, room = self.lam, self.lim.extra_room / self.path.L
        for _ in range(64):
            if self._status(cl, f) != "before":
                return True
            u_f, u_b = cl.u_f[f], cl.u_b[f]
            if self.next_side == f:
                u_g = self.u[g]
                if passed_other:  # land beside the other foot, or just behind the box
                    target = max(u_b, u_g)
                    if target - u_g > lam + EPS:
                        return self._stuck(
                            cl,
                            f"the {SIDE_NAMES[f]} foot cannot reach behind the box "
                            f"({(target - u_g) * self.path.L:.3f} m)",
                        )
                    to = (
                        self.path.beside(self.feet[g], f)
                        if target == u_g
                        else self.path.foothold(f, target)
                    )
                    return self._cross_to(cl, dec, f, target, to)
                reach = u_b - u_g
                if reach <= 1.0 + EPS or (reach <= lam + EPS and u_f - room < u_g):
                    target = max(
                        u_b + max(0.0, min(room, (1.0 if reach <= 1.0 else lam) - reach)), u_g
                    )
                    return self._cross_to(cl, dec, f, target, self.path.foothold(f, target))
                pre = min(u_g + 1.0, u_f - min(room, max(0.0, (2.0 * lam - (u_b - u_f)) / 2.0)))
                if pre < u_g - EPS:
                    return self._stuck(
                        cl, f"the {SIDE_NAMES[f]} foot cannot stand in front of the box"
                    )
                self._land(f, pre)
            else:
                u_ff = self.u[f]
                if passed_other:  # the other foot steps in place behind the box
                    self._land(g, self.u[g], self.feet[g])
                    continue
                span = u_b + room - u_ff
                if span <= 2.0 * lam + EPS and (span <= 2.0 + EPS or u_ff >= u_f - room - EPS):
                    mid = u_ff + span / 2.0
                    step = self._land(g, mid)
                    reason = f"{SIDE_NAMES[g]} foot lands beside the box"
                    self.result.add_note(step, cl.box.label, dec.kind, reason)
                else:
                    pre = u_f - min(room, max(0.0, (2.0 * lam - (u_b - u_f)) / 2.0))
                    self._land(g, min(u_ff + 1.0, max(pre, u_ff)))
        raise RuntimeError("SSTA: single-foot crossing did not converge")

    def _cross_to(self, cl: Cluster, dec: Decision, f: str, target: float, to: Foothold) -> bool:
        """Foot f crosses the box to ``to`` (at progress ``target``), or the walk stops in front
        of it when that swing cannot clear it."""
        why = self._unswingable([(f, self.feet[f], to, self.feet[OTHER[f]])], cl, dec)
        if why is not None:
            return self._stuck(cl, why)
        step = self._land(f, target, to, height=self._height(dec, f))
        self._crossing(step, f, cl, dec)
        return True

    def _stuck(self, cl: Cluster, why: str, what: str = "stops") -> bool:
        """The walk stops in front of ``cl`` (``_stop``); the stop's entry says why. False."""
        step = self._stop(cl)
        where = step if step is not None else len(self.landings)
        self.result.add_note(where, cl.box.label, "too_large", f"{what}: {why}")
        return False
