"""The planner's step service: answers "plan step i from this state" with a StepPlan, timed.

The controller asks for each step at a fixed lead time before the step boundary; the planner
must answer within the budget (10 control cycles = 20 ms, as in the paper). The same service
runs in-process (lockstep runs) and inside the planner process.

Obstacles (SSTA, ``planner.ssta``): ``set_obstacles`` replaces the obstacle set (world-frame SSVs).
When it differs from the one planned with, the footholds of the steps not yet planned are
re-planned around it before the next query that depends on them (``plan``, ``n_plans``,
``step_start``, ``sequence``); steps already planned never change, so re-planning starts from the
feet where the last planned step puts them. Sets within ``replan_tolerance`` of the one planned
with are not re-planned for, and footholds that a re-planning would move by less than
``keep_footholds`` (PlannerParams) stay where they were (the crossing swings follow the newest
boxes). A plan's ``plan_time`` includes the re-planning done
since the previous plan. With ``ssta=False`` the obstacles are kept but the walk is never adapted.
"""

from __future__ import annotations

import math
import operator
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from planner.corridor import Corridor
from planner.moving_obstacles import GRID, Schedule, has_motion, planned_volumes
from planner.obstacle_boxes import ObstacleSet
from planner.ssta import SSTA, AdaptedSwing, SSTALimits, SSTAResult
from rt_core.config import PatternParams, PlannerParams, default_config
from rt_core.model.obstacle_motion import motion_of
from rt_core.model.ssv_model import SSV
from rt_core.walking.pattern import CoMState, WalkingPattern
from rt_core.walking.step_plan import StepPlan, check_ssta_entries
from rt_core.walking.step_sequence import OTHER, SOLE_TOE, StepSequence, WalkCommand
from rt_core.walking.swing import SwingSupportPoints
from rt_core.walking.swing_blend import peak_acceleration


@dataclass
class PlanResult:
    plan: StepPlan
    plan_time: float  # s of computation (the step's plan and the SSTA re-planning done for it)


def _same_walk(new: SSTAResult, old: SSTAResult, first: int, keep: float) -> bool:
    """True when ``new`` differs from ``old`` after landing ``first`` only by footholds within
    ``keep`` (PlannerParams.keep_footholds; step heights too), with the same crossings."""
    if len(new.landings) != len(old.landings):
        return False
    for a, b in zip(new.landings[first:], old.landings[first:]):
        if a is b:  # the commanded tail beyond the horizon, re-used (``SSTA.nominal_walk``)
            continue
        fa, fb = a.foothold, b.foothold
        if (
            a.side != b.side
            or math.hypot(fa.x - fb.x, fa.y - fb.y) > keep
            or abs(fa.yaw - fb.yaw) > 1e-6
            or abs(a.step_height - b.step_height) > keep
        ):
            return False
    if new.crossings.keys() != old.crossings.keys():
        return False
    return all(
        (c.side, c.strategy, c.decision)
        == (old.crossings[i].side, old.crossings[i].strategy, old.crossings[i].decision)
        for i, c in new.crossings.items()
    )


def _same_step(a: StepPlan, b: StepPlan) -> bool:
    """The two plans of one step land the same foot at the same place, at the same time, over
    the same swing (1e-9)."""
    if (a.kind, a.swing, a.t_end, a.t_touchdown) != (b.kind, b.swing, b.t_end, b.t_touchdown):
        return False
    if any(abs(x - y) > 1e-9 for s in ("r", "l") for x, y in zip(a.feet_end[s], b.feet_end[s])):
        return False
    if (a.swing_traj is None) != (b.swing_traj is None):
        return False
    if a.swing_traj is not None:
        for t in np.linspace(a.t_liftoff, a.t_touchdown, 25):
            if np.max(np.abs(np.subtract(a.swing_traj.eval(t)[0], b.swing_traj.eval(t)[0]))) > 1e-9:
                return False
    return True


class StepPlanner:
    """Plans one step per request from the walk command and the newest obstacle set."""

    def __init__(
        self,
        command: WalkCommand,
        params: PatternParams | None = None,
        t0: float = 0.0,
        ssta: bool = True,
        limits: SSTALimits | None = None,
        horizon: float | None = None,
        config: PlannerParams | None = None,
    ) -> None:
        """``horizon``: the SSTA's look-ahead in commanded steps (``planner.ssta.SSTA``; None: its
        default)."""
        self.config = config or default_config().planner
        self.pattern = WalkingPattern(command, params or self.config.pattern, t0=t0)
        self.plan_times: list[float] = []
        self.ssta_enabled = bool(ssta)
        self._t0 = self.pattern.sequence[0].t_start
        self.ssta = SSTA(
            command,
            self.pattern.sequence.initial_feet,
            limits
            or SSTALimits.for_com_height(
                self.pattern.params.z_c,
                foothold_margin=self.config.foothold_margin,
                swing_margin=self.config.swing_margin,
                max_swing_acceleration=self.config.max_swing_acceleration,
            ),
            horizon,
        )
        #: the obstacles the feet can meet (``planner.corridor``); None: every obstacle counts
        self.corridor = (
            Corridor(self.ssta.path, self.ssta.goal, self.ssta.limits.foothold_margin)
            if self.ssta.applicable
            else None
        )
        self.obstacles_given = 0  #: obstacles in the last set, before the corridor's choice
        self._given: Mapping[str, Sequence[SSV]] | None = None  # the last set, as given
        self._obstacles = ObstacleSet()
        self._planned_obstacles = ObstacleSet()
        #: the steps the moving obstacles' schedule holds: the most ever planned (a revision
        #: re-plans the last one without taking it out of the schedule), and that count when
        #: their volumes were swept (None: no moving obstacle)
        self._scheduled = 0
        self._swept_for: int | None = None
        #: the schedule built for a count of scheduled steps (``_schedule``)
        self._schedule_of: tuple[int, Schedule] | None = None
        self._result: SSTAResult = self.ssta.nominal()
        self._planned = 0  # steps 0 .. _planned - 1 have been planned and are fixed
        self._replanned_at = 0  # _planned at the last re-planning
        self._pending_time = 0.0
        self.replans = 0
        #: revisions the controller did not take (``plan``'s ``held_feet`` showed the old landing)
        self.refused_revisions = 0
        #: the last revision sent: (its step, the plan it replaced, the walk before it)
        self._unrevised: tuple[int, StepPlan, tuple] | None = None
        self._adapted: dict[tuple[int, int], AdaptedSwing] = {}

    # -- obstacles ---------------------------------------------------------------------------------
    def set_obstacles(self, obstacles: Mapping[str, Sequence[SSV]]) -> None:
        """Replace the obstacle set (id -> world-frame SSVs); ObstacleInputError names bad input.

        Only the obstacles the feet can meet are kept (``planner.corridor``: the others never
        change a decision, and a world of thousands then costs the SSTA what its path's costs).
        Takes effect for the steps not yet planned, at the next query.
        """
        given = self._given
        if (
            given is not None
            and isinstance(obstacles, Mapping)
            and given.keys() == obstacles.keys()
            and all(map(operator.is_, given.values(), obstacles.values()))
        ):
            return  # the very SSVs of the last set (a repeated snapshot: messages.obstacle_ssvs)
        self._given = None  # a set that fails its check is not the last good one
        t = time.perf_counter()
        self._obstacles = self._planned_set(obstacles)
        self._given = obstacles  # only once it passed: a refused set leaves both as they were
        self.obstacles_given = len(obstacles)
        self._pending_time += time.perf_counter() - t

    def _planned_set(self, obstacles: Mapping[str, Sequence[SSV]]) -> ObstacleSet:
        """The set the SSTA plans with: moving obstacles as the volumes they sweep while the
        feet can reach them (``planner.moving_obstacles``, for the schedule of the steps planned
        now), then only those the feet can meet (the corridor)."""
        moving = isinstance(obstacles, Mapping) and has_motion(obstacles)
        if moving:
            lim = self.ssta.limits
            obstacles = planned_volumes(
                obstacles,
                self._schedule(),
                SOLE_TOE + lim.max_sideways + lim.foothold_margin,
            )
        self._scheduled = max(self._scheduled, self._planned)
        self._swept_for = self._scheduled if moving else None
        kept = obstacles
        if self.corridor is not None:
            try:
                kept = self.corridor.keep(obstacles)
            except (TypeError, AttributeError, ValueError, IndexError):
                kept = obstacles  # malformed: ObstacleSet says what is wrong
        return ObstacleSet(kept)

    def _schedule(self) -> Schedule:
        """The feet over time as ``planner.moving_obstacles`` reads them: the steps planned so
        far (each from its start to its touchdown), then the commanded walk on from the last
        planned landing, one commanded step per step time to the goal or the SSTA's horizon
        (whichever comes first: beyond it nothing is planned), then standing.

        Built once per count of scheduled steps: a revision of the last planned step (a stop
        instead of a step beside, or back) must not change the volumes it was planned around,
        else the next report re-plans it back and the step flips with every report."""
        if self._schedule_of is not None and self._schedule_of[0] == self._scheduled:
            return self._schedule_of[1]
        schedule = self._build_schedule()
        self._schedule_of = (self._scheduled, schedule)
        return schedule

    def _build_schedule(self) -> Schedule:
        seq, cmd, path = self.pattern.sequence, self.ssta.command, self.ssta.path
        n = min(self._scheduled, len(seq.steps) - 1)
        rows = []
        feet = dict(seq.initial_feet)
        t = seq.steps[0].t_start
        for st in seq.steps[:n]:
            if st.swing is None:
                rows.append((st.t_start, st.t_end, feet["r"], feet["r"], feet["l"]))
            else:
                rows.append((st.t_start, st.t_end, st.swing_from, st.swing_to, st.stance_foot))
            feet, t = dict(st.feet_end), st.t_end
        u = self._result.progress[n - 1] if 0 < n <= len(self._result.progress) else 0.0
        side = self._result.landings[n - 1].side if 0 < n <= len(self._result.landings) else None
        goal = min(self.ssta.goal, u + self.ssta.horizon)  # what the SSTA looks at
        while u < goal:
            side = OTHER[side] if side is not None else (cmd.first_swing or "r")
            u = min(u + 1.0, goal)
            to = path.foothold(side, u)
            rows.append((t, t + cmd.step_time, feet[side], to, feet[OTHER[side]]))
            feet[side], t = to, t + cmd.step_time
        rows.append((t, t + cmd.step_time, feet["r"], feet["r"], feet["l"]))
        xy = lambda f: (f.x, f.y)  # noqa: E731
        return Schedule(
            np.array([r[0] for r in rows]),
            np.array([r[1] for r in rows]),
            np.array([xy(r[2]) for r in rows]),
            np.array([xy(r[3]) for r in rows]),
            np.array([xy(r[4]) for r in rows]),
        )

    def _follow_schedule(self) -> None:
        """A moving obstacle's volume was swept for the schedule of fewer planned steps: again.
        The schedule never loses a step: a revision that re-plans the step last planned must
        not change the volumes it re-plans around (else each revision would call for another)."""
        if self._swept_for is not None and self._planned > self._swept_for and self._given:
            self._obstacles = self._planned_set(self._given)

    def _note_unsafe_stop(self, res: SSTAResult) -> None:
        """A walk that stops (a too_large entry) with moving obstacles about: when one of them
        comes to the standing feet within the SSTA's horizon (its box within the foothold margin
        of a sole, ``SSTA.meets_sweep``, sampled every GRID s), the stop's entry says which, and
        when: the reason for a collision that no step could avoid, since the SSTA steps neither
        back nor aside."""
        stops = [e for k in sorted(res.entries) for e in res.entries[k]]
        stops = [e for e in stops if e["decision"] == "too_large"]
        stand = self.pattern.sequence[-1]
        if not stops or not self._given or stand.swing is not None:
            return
        t0 = stand.t_start
        horizon = self.ssta.horizon * self.ssta.command.step_time
        times = np.arange(math.ceil(t0 / GRID), math.floor((t0 + horizon) / GRID) + 1) * GRID
        first = None
        for oid, ssvs in self._given.items():
            m = motion_of(ssvs)
            if m is None:
                continue
            box = ObstacleSet({oid: m.at(t0)})
            for f in stand.feet_end.values():
                # the box moves rigidly: in the foot's frame by R(-yaw) v (t - t0)
                c, s = math.cos(f.yaw), math.sin(f.yaw)
                v = m.velocity
                vx, vy = c * v[0] + s * v[1], -s * v[0] + c * v[1]
                b = np.repeat(box.boxes(f.x, f.y, f.yaw), len(times), axis=0)
                b[:, :2] += vx * (times - t0)[:, None]
                b[:, 2:4] += vy * (times - t0)[:, None]
                k = np.flatnonzero(self.ssta.meets_sweep(b, f, f))
                if k.size and (first is None or times[k[0]] < first[1]):
                    first = (oid, float(times[k[0]]), m.speed)
        if first is not None:
            oid, t, v = first
            stops[0]["reason"] = (
                stops[0].get("reason", "stops")
                + f"; {oid} moves into the standing robot at t = {t:.1f} s ({v:.2f} m/s): no"
                " stop is safe from it"
            )

    @property
    def obstacles(self) -> ObstacleSet:
        return self._obstacles

    def _refresh(self, advance: bool = False) -> None:
        """Re-plan when the obstacle set moved, or (``advance``: for the step about to be planned)
        when the last re-planning looked only a horizon ahead (``SSTAResult.horizon``) and a step
        has
        been planned since: the horizon moves with the walk, so an obstacle that stands still is
        still seen a horizon ahead of the step planned. The other queries do not move it: a step's
        start time depends on the steps planned only, and a re-planning with the obstacles the next
        ``set_obstacles`` replaces would be wasted."""
        if not self.ssta_enabled:
            return
        self._follow_schedule()
        moved = not self._obstacles.close_to(self._planned_obstacles, self.config.replan_tolerance)
        if not moved and not (
            advance and self._result.horizon != math.inf and self._planned != self._replanned_at
        ):
            return
        t = time.perf_counter()
        obstacles = self._obstacles
        seq = self.pattern.sequence
        n_land = len(seq.steps) - 1  # every step but the final standing phase lands a foot
        k = self._planned
        if k <= n_land:  # the standing phase is not planned yet: the rest of the walk may change
            res = self.ssta.plan(obstacles, self._result.landings[:k], self._result.progress[:k])
            if _same_walk(res, self._result, k, self.config.keep_footholds):
                res.landings[:], res.progress[:] = self._result.landings, self._result.progress
            if res.landings != self._result.landings:
                cmd = self.ssta.command
                self.pattern.set_sequence(
                    StepSequence.from_landings(
                        seq.initial_feet,
                        res.landings,
                        cmd.step_time,
                        cmd.ds_fraction,
                        cmd.start_time,
                        cmd.stop_time,
                        t0=self._t0,
                    )
                )
            self._result = res
            if self._swept_for is not None:
                self._note_unsafe_stop(res)
            self.replans += 1
        self._replanned_at = k
        self._planned_obstacles = obstacles
        self._pending_time += time.perf_counter() - t

    # -- queries ----------------------------------------------------------------------------------
    @property
    def sequence(self) -> StepSequence:
        """The step sequence as planned with the newest obstacle set."""
        self._refresh()
        return self.pattern.sequence

    @property
    def n_plans(self) -> int:
        self._refresh()
        return self.pattern.n_plans

    def step_start(self, index: int) -> float:
        self._refresh()
        return self.pattern.sequence[index].t_start

    def ssta_result(self) -> SSTAResult:
        """Footholds, their progress and the SSTA modifications of the current sequence."""
        self._refresh()
        return self._result

    def swing_points(self, index: int) -> SwingSupportPoints | None:
        """The support points step ``index`` is planned with (SSTA-adapted for crossing steps)."""
        return self._swing(index)[0]

    def _swing(self, index: int) -> tuple[SwingSupportPoints | None, AdaptedSwing | None]:
        self._refresh()
        pts = self.pattern.default_swing(index)
        cr = self._result.crossings.get(index)
        if pts is None or cr is None:
            return pts, None
        key = (self.replans, index)
        adapted = self._adapted.get(key)
        if adapted is None:
            st = self.pattern.sequence[index].stance_foot
            adapted = self.ssta.adapted_swing(pts, cr, (st.x, st.y))
            self._adapted = {key: adapted}
        return adapted.points, adapted

    def ssta_entries(self, index: int) -> list[dict]:
        """The SSTA decisions that plan ``index`` carries; a crossing's dy_m / dz_m are the shift or
        height its swing support points were actually given (``AdaptedSwing``)."""
        entries = [dict(e) for e in self._result.entries.get(index, [])]
        adapted = self._swing(index)[1]
        if adapted is not None:
            side = "left" if self._result.crossings[index].side == "l" else "right"
            for e in entries:
                if e[side] != "none":
                    e["dy_m"], e["dz_m"] = float(adapted.dy), float(adapted.dz)
        return check_ssta_entries(entries)

    def plan(
        self,
        index: int,
        state: CoMState | None = None,
        held_feet: Mapping[str, Sequence[float]] | None = None,
    ) -> PlanResult:
        """The plan of step ``index`` from the CoM ``state`` at its start. ``held_feet`` (side ->
        x, y; the plan request's feet): where the controller's plans put the feet at that start.
        When they show that the controller kept the plan the last revision was to replace (it
        came too late), the planner goes back to the walk before that revision."""
        t0 = time.perf_counter()
        earlier, self._pending_time = self._pending_time, 0.0
        self._take_back_refused_revision(index, held_feet)
        self._refresh(advance=True)
        self._pending_time = 0.0  # counted in this call's own time
        return self._plan(index, state, t0, earlier)

    def _take_back_refused_revision(
        self, index: int, held_feet: Mapping[str, Sequence[float]] | None
    ) -> None:
        un, self._unrevised = self._unrevised, None
        if held_feet is None or un is None or un[0] != index - 1:
            return
        old = un[1]

        def at(feet: Mapping[str, Sequence[float]]) -> bool:
            return all(
                math.hypot(held_feet[s][0] - feet[s][0], held_feet[s][1] - feet[s][1]) <= 1e-6
                for s in ("r", "l")
            )

        revised = self.pattern.sequence[index - 1].feet_end
        if at(old.feet_end) and not at({s: (f.x, f.y) for s, f in revised.items()}):
            self._result, seq, self._planned_obstacles = un[2]
            self.pattern.set_sequence(seq)
            self._planned = index
            self.refused_revisions += 1

    def revise(
        self, plan: StepPlan, state: CoMState | None, now: float | None = None
    ) -> PlanResult | None:
        """A new plan of ``plan``'s step (the last one planned) when the obstacles changed it, else
        None. ``state`` is the CoM state the plan started from (its request's); ``now`` the
        group's time (None: before the step begins).

        Steps already planned are fixed because the controller holds them, with two exceptions.
        A queued plan whose step has not begun can still be replaced
        (``rt_core.controller.watchdog.plan_refusal``), so an obstacle seen after that plan was
        sent still shapes the step that reaches it. And once the step has begun (``now`` +
        plan_budget after its start), if the sole's way from lift-off to its landing comes within
        the foothold margin of an obstacle's box, its landing is re-planned too, from t_r = that
        time on the dt grid (``WalkingPattern.revise_step``): the swing foot turns to the new
        landing (a shorter step, a stop, a raised swing) if the turn needs no more acceleration than
        ``revise_max_swing_acceleration``; otherwise the step stays as it was and the steps after
        it follow the new obstacles."""
        index = plan.index
        if not (self.ssta_enabled and self.config.revise_plans) or index != self._planned - 1:
            return None
        self._follow_schedule()
        moved = not self._obstacles.close_to(self._planned_obstacles, self.config.replan_tolerance)
        if not moved:
            return None
        dt = self.pattern.params.dt
        t_r = plan.t_start
        if now is not None and now + self.config.plan_budget > plan.t_start:
            t_r = plan.t_start + dt * math.ceil((now + self.config.plan_budget - plan.t_start) / dt)
            if plan.swing is None or t_r >= plan.t_touchdown - dt:
                return None
        if t_r > plan.t_start:  # a foot in the air turns only if it would meet an obstacle
            step = self.pattern.sequence[index]
            if self.ssta.blocking(self._obstacles, step.swing_from, step.swing_to) is None:
                return None
        t0 = time.perf_counter()
        earlier, self._pending_time = self._pending_time, 0.0
        kept = (self._result, self.pattern.sequence, self._planned_obstacles)
        self._planned = index
        self._refresh()
        self._pending_time = 0.0
        if t_r > plan.t_start:
            res = self._revise_begun(plan, t_r, t0, earlier)
            if res is None:  # the step stays: plan the rest of the walk after it as it is
                self._result, seq, self._planned_obstacles = kept
                self.pattern.set_sequence(seq)
                self._planned = index + 1
                self._refresh()
                self._pending_time += time.perf_counter() - t0 + earlier
            else:
                self._unrevised = (index, plan, kept)
            return res
        res = self._plan(index, state, t0, earlier)
        new = res.plan
        if _same_step(new, plan):  # the queued plan stays; the later steps follow the new obstacles
            self.plan_times.pop()
            return None
        new.revision = plan.revision + 1
        self._unrevised = (index, plan, kept)
        return res

    def _revise_begun(
        self, plan: StepPlan, t_r: float, t0: float, earlier: float
    ) -> PlanResult | None:
        """``revise`` of a step that has begun (see there); None when it stays as it was."""
        index = plan.index
        step = self.pattern.sequence[index]
        if step.swing != plan.swing or (
            index not in self._result.crossings
            and all(
                abs(a - b) <= 1e-9
                for s in ("r", "l")
                for a, b in zip(step.feet_end[s].pose6(), plan.feet_end[s])
            )
        ):
            return None
        try:
            new = self.pattern.revise_step(plan, t_r, self.swing_points(index))
        except ValueError:  # its times changed (steps added before it cannot be): it stays
            return None
        if peak_acceleration(new.swing_traj, t_r) > self.config.revise_max_swing_acceleration:
            return None
        new.ssta = self.ssta_entries(index)
        self._planned = index + 1  # fixed again: the controller holds it
        dt = time.perf_counter() - t0 + earlier
        self.plan_times.append(dt)
        return PlanResult(new, dt)

    def _plan(self, index, state, t0: float, earlier: float) -> PlanResult:
        n = self.pattern.n_plans
        if (
            isinstance(index, bool)
            or not isinstance(index, (int, np.integer))
            or not 0 <= index < n
        ):
            raise ValueError(f"plan: index must be an integer in [0, {n - 1}], got {index!r}")
        index = int(index)
        plan = self.pattern.plan_step(index, state, self.swing_points(index))
        plan.ssta = self.ssta_entries(index)
        self._planned = max(self._planned, index + 1)
        dt = time.perf_counter() - t0 + earlier
        self.plan_times.append(dt)
        return PlanResult(plan, dt)
