"""The walking-pattern generator: one ``StepPlan`` per step, from the step sequence, the swing
support points and the CoM state at the step boundary.

Per step i (``WalkingPattern.plan_step``):
1. the ZMP reference of the whole sequence is sampled every dt over the step and the preview
   horizon beyond it (the future footholds are known at planning time; after the walk's end the
   reference holds the feet's midpoint); with the optional three-mass correction
   (PatternParams.foot_mass > 0) the feet's share of the ZMP is subtracted from it and the
   preview controller plans on the body's height;
2. the preview controller (``com_preview``) runs from the boundary state, the previous plan's end
   CoM (x, x', x''), (y, y', y''), giving the CoM knots of the step; chaining plans this way gives
   exactly the trajectory of one uninterrupted preview run;
3. in the final standing phase the residual motion is removed by ``settle_correction`` so that the
   last plan ends at rest with the CoM exactly over the feet's midpoint;
4. the swing foot's trajectory is built from ``default_swing(i)`` or from edited support points
   (SSTA), and everything is packed into a StepPlan.

All phase durations must be whole multiples of the controller period dt, so that every plan's
CoM knots fall on the controller's 2 ms grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rt_core.config import PatternParams, default_config
from rt_core.walking.com_preview import (
    CoMTrajectory,
    PreviewGains,
    preview_gains,
    run_preview_axes,
    settle_correction,
    three_mass_body_height,
    three_mass_offset_rows,
)
from rt_core.walking.step_plan import StepPlan
from rt_core.walking.step_sequence import Foothold, StepSequence, WalkCommand, plan_sequence
from rt_core.walking.swing import SwingSupportPoints, SwingTrajectory
from rt_core.walking.swing_blend import blend_swing


def preview_height(p: PatternParams) -> float:
    """The cart-table height of the preview controller: z_c, or the three-mass body height."""
    if p.foot_mass == 0.0:
        return p.z_c
    return three_mass_body_height(p.total_mass, p.foot_mass, p.z_c, p.ankle_height)


@dataclass(frozen=True)
class CoMState:
    """Horizontal CoM state at a step boundary: (position, velocity, acceleration) in x and y."""

    x: tuple[float, float, float]
    y: tuple[float, float, float]

    def __post_init__(self) -> None:
        for name in ("x", "y"):
            v = tuple(float(a) for a in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(a) for a in v):
                raise ValueError(
                    f"CoMState.{name}: need 3 finite numbers "
                    f"(position, velocity, acceleration), got {v}"
                )
            object.__setattr__(self, name, v)

    @classmethod
    def at_rest(cls, x: float, y: float) -> CoMState:
        return cls((x, 0.0, 0.0), (y, 0.0, 0.0))

    @classmethod
    def from_vectors(cls, pos, vel, acc) -> CoMState:
        """From 3-vectors of CoM position, velocity and acceleration
        (as in lola.plan_request's com); z is ignored."""
        return cls((pos[0], vel[0], acc[0]), (pos[1], vel[1], acc[1]))

    @classmethod
    def of_plan_end(cls, plan: StepPlan) -> CoMState:
        xs, ys = plan.com_end_state()
        return cls(xs, ys)


class WalkingPattern:
    """Plans a walk step by step (see the module docstring)."""

    def __init__(
        self,
        command: WalkCommand,
        params: PatternParams | None = None,
        initial_feet: dict[str, Foothold] | None = None,
        sequence: StepSequence | None = None,
        t0: float = 0.0,
    ) -> None:
        """``t0``: the walk's start on the group's clock (all plan times are absolute)."""
        self.command = command
        self.params = params or default_config().planner.pattern
        p = self.params
        self.gains: PreviewGains = preview_gains(
            preview_height(p), p.dt, p.preview_horizon, p.zmp_weight, p.jerk_weight, p.g
        )
        self.sequence = (
            sequence if sequence is not None else plan_sequence(command, initial_feet, t0)
        )
        self._check_grid(self.sequence)
        self._last: StepPlan | None = None
        self._default_traj: dict[int, SwingTrajectory] = {}

    def _check_grid(self, seq: StepSequence) -> None:
        dt = self.params.dt
        for s in seq.steps:
            for what, span in (
                ("double support", s.t_liftoff - s.t_start),
                ("step", s.t_end - s.t_start),
                ("ZMP blend", s.t_zmp_blend_end - s.t_start),
            ):
                k = span / dt
                if abs(k - round(k)) > 1e-6:
                    raise ValueError(
                        f"step {s.index}: the {what} time {span:.6f} s is not a "
                        f"whole multiple of the controller period {dt} s (choose "
                        "step_time, ds_fraction, start_time, stop_time accordingly)"
                    )

    def set_sequence(self, sequence: StepSequence) -> None:
        """Replace the step sequence (e.g. after SSTA moved footholds) for the later plans."""
        self._check_grid(sequence)
        self.sequence = sequence
        self._default_traj.clear()

    # -- per step -------------------------------------------------------------------------------
    @property
    def n_plans(self) -> int:
        return len(self.sequence)

    def initial_state(self) -> CoMState:
        """The CoM at rest over the initial feet's midpoint."""
        return CoMState.at_rest(*self.sequence[0].zmp_from)

    def default_swing(self, index: int) -> SwingSupportPoints | None:
        """The nominal swing support points of step ``index`` (None for the standing phase)."""
        s = self.sequence[index]
        if s.swing is None:
            return None
        return SwingSupportPoints.nominal(
            s.t_liftoff, s.t_touchdown, s.swing_from.pose6(), s.swing_to.pose6(), s.step_height
        )

    def plan_step(
        self, index: int, state: CoMState | None = None, swing: SwingSupportPoints | None = None
    ) -> StepPlan:
        """The plan of step ``index`` from the CoM ``state`` at its start.

        ``state`` None: the initial rest state for step 0, else the end of the plan this generator
        made for step index - 1. ``swing`` None: ``default_swing(index)``.
        """
        if (
            isinstance(index, bool)
            or not isinstance(index, (int, np.integer))
            or not 0 <= index < self.n_plans
        ):
            raise ValueError(
                f"plan_step: index must be an integer in [0, {self.n_plans - 1}], got {index!r}"
            )
        step = self.sequence[int(index)]
        # plans only look ahead: the walk's length must not grow the cache (6.7 kB per step)
        for old in [j for j in self._default_traj if j < index]:
            del self._default_traj[old]
        if state is None:
            if index == 0:
                state = self.initial_state()
            elif self._last is not None and self._last.index == index - 1:
                state = CoMState.of_plan_end(self._last)
            else:
                raise ValueError(
                    f"plan_step: no state given for step {index} "
                    f"and step {index - 1} was not planned last"
                )
        dt = self.params.dt
        n = int(round((step.t_end - step.t_start) / dt))
        N = self.gains.horizon_samples
        ts = step.t_start + dt * np.arange(n + N)
        ref = self.sequence.zmp_reference(ts)
        traj = None
        if step.swing is not None:
            nominal = self.default_swing(index)
            pts = swing if swing is not None else nominal
            if (
                abs(pts.t_liftoff - step.t_liftoff) > 1e-9
                or abs(pts.t_touchdown - step.t_touchdown) > 1e-9
            ):
                raise ValueError(
                    f"plan_step: swing support points span [{pts.t_liftoff}, {pts.t_touchdown}], "
                    f"step {index} swings over [{step.t_liftoff}, {step.t_touchdown}]"
                )
            # the nominal swing was usually built already, for the previous plan's ZMP preview
            traj = (
                self._default_trajectory(int(index))
                if pts == nominal
                else SwingTrajectory.from_points(pts)
            )
        elif swing is not None:
            raise ValueError(f"plan_step: step {index} is the standing phase and has no swing")
        if self.params.foot_mass > 0.0:
            ref = ref - self._three_mass_offset(ts, ref, int(index), traj)
        X, _ = run_preview_axes(self.gains, (state.x, state.y), ref, n)
        xs, ys = X[:, :, 0], X[:, :, 1]
        if step.kind == "stand":
            xs = settle_correction(xs, dt, step.zmp_to[0])
            ys = settle_correction(ys, dt, step.zmp_to[1])
        return self._packed(step, traj, xs, ys)

    def revise_step(
        self, old: StepPlan, t_r: float, swing: SwingSupportPoints | None = None
    ) -> StepPlan:
        """Step ``old.index`` re-planned from ``t_r`` on (a step that has begun; ``t_r`` on the
        dt grid, before its touchdown), for the sequence as it is now: the same times and feet,
        but where the swing foot lands (and so the ZMP reference after it).

        Before t_r the plan is ``old``: its CoM knots, its swing. From t_r the preview controller
        runs on from old's CoM state at t_r with the new ZMP reference (chaining preview runs so
        gives exactly the uninterrupted run's continuation where the reference did not change),
        and the swing turns into the new one by touchdown (``swing_blend.blend_swing``).
        ValueError when the sequence's step differs from ``old`` in anything but its landing."""
        step = self.sequence[old.index]
        same = (
            step.kind in ("walk", "close")
            and old.swing is not None
            and (step.stance, step.swing) == (old.stance, old.swing)
            and all(
                abs(a - b) <= 1e-9
                for a, b in (
                    (step.t_start, old.t_start),
                    (step.t_liftoff, old.t_liftoff),
                    (step.t_touchdown, old.t_touchdown),
                    (step.t_end, old.t_end),
                    (step.t_zmp_blend_end, old.t_zmp_blend_end),
                    *zip(step.zmp_from, old.zmp_from),
                    *zip(step.zmp_to, old.zmp_to),
                )
            )
        )
        if not same:
            raise ValueError(
                f"revise_step: step {old.index} of the sequence differs from the plan in more "
                "than its landing"
            )
        dt = self.params.dt
        k = int(round((t_r - step.t_start) / dt))
        n = int(round((step.t_end - step.t_start) / dt))
        if (
            abs(step.t_start + k * dt - t_r) > 1e-9
            or not 0 < k
            or step.t_start + k * dt >= (step.t_touchdown - 1e-9)
        ):
            raise ValueError(
                f"revise_step: t_r = {t_r} must be on the {dt} s grid within step {old.index}'s "
                f"[t_start, t_touchdown) = [{step.t_start}, {step.t_touchdown})"
            )
        pts = swing if swing is not None else self.default_swing(old.index)
        new_swing = SwingTrajectory.from_points(pts)
        traj = blend_swing(old.swing_traj, new_swing, t_r)
        N = self.gains.horizon_samples
        ts = step.t_start + dt * np.arange(k, n + N)
        ref = self.sequence.zmp_reference(ts)
        if self.params.foot_mass > 0.0:
            ref = ref - self._three_mass_offset(ts, ref, int(old.index), traj)
        x_old, y_old = np.asarray(old.com.x), np.asarray(old.com.y)
        X, _ = run_preview_axes(self.gains, (x_old[k], y_old[k]), ref, n - k)
        xs = np.vstack([x_old[:k], X[:, :, 0]])
        ys = np.vstack([y_old[:k], X[:, :, 1]])
        return self._packed(step, traj, xs, ys, revision=old.revision + 1, t_revision=t_r)

    def _packed(self, step, traj, xs: np.ndarray, ys: np.ndarray, **revision) -> StepPlan:
        """The StepPlan of sequence step ``step`` with swing ``traj`` and CoM knots ``xs``,
        ``ys`` (kept as the last plan made); ``revision``: StepPlan's revision and t_revision."""
        # evaluated by the receiver
        com = CoMTrajectory(step.t_start, self.params.dt, xs, ys, self.params.z_c, lazy=True)
        plan = StepPlan(
            step.index,
            step.kind,
            step.stance,
            step.swing,
            step.t_start,
            step.t_liftoff,
            step.t_touchdown,
            step.t_end,
            {s: f.pose6() for s, f in step.feet_start.items()},
            {s: f.pose6() for s, f in step.feet_end.items()},
            step.step_height,
            traj,
            com,
            step.zmp_from,
            step.zmp_to,
            step.t_zmp_blend_end,
            **revision,
        )
        self._last = plan
        return plan

    def _three_mass_offset(
        self, ts: np.ndarray, ref: np.ndarray, index: int, traj: SwingTrajectory | None
    ) -> np.ndarray:
        """The feet's ZMP share delta over the samples ts (three-mass model, PatternParams).

        The current step uses its own (possibly edited) swing trajectory, later steps their
        nominal ones. The body's horizontal position in delta needs the CoM, which is not known
        yet: the ZMP reference stands in for it (the CoM stays within a few cm of it; the error
        this makes in delta is about m_f/(M g) * 5 cm * |z_f''| ~ 2 mm).
        """
        p = self.params
        K = ts.size
        pos = np.zeros((2, 3, K))  # (foot r/l, coordinate x/y/z, sample)
        acc = np.zeros((2, 3, K))
        steps = self.sequence.steps
        # samples [first[j], first[j + 1]) fall in step j
        # (ts ascending; before step ``index``: in it)
        first = np.searchsorted(ts, [s.t_start for s in steps], side="left")
        for j in range(index, len(steps)):
            lo = 0 if j == index else int(first[j])
            hi = K if j == len(steps) - 1 else int(first[j + 1])
            if lo >= K:
                break
            if hi <= lo:
                continue
            s = steps[j]
            t = ts[lo:hi]
            for k, side in enumerate(("r", "l")):
                if side == s.swing:
                    tr = traj if j == index else self._default_trajectory(int(j))
                    for c in range(3):
                        pos[k, c, lo:hi], acc[k, c, lo:hi] = tr.curves[c].value_acc(t)
                else:
                    f = s.feet_start[side] if s.swing is not None else s.feet_end[side]
                    pos[k, 0, lo:hi], pos[k, 1, lo:hi] = f.x, f.y
        pos[:, 2] += p.ankle_height
        return three_mass_offset_rows(p.total_mass, p.foot_mass, ref, p.z_c, pos, acc, p.g)

    def _default_trajectory(self, index: int) -> SwingTrajectory:
        tr = self._default_traj.get(index)
        if tr is None:
            tr = SwingTrajectory.from_points(self.default_swing(index))
            self._default_traj[index] = tr
        return tr

    def plan_all(self) -> list[StepPlan]:
        """Every plan of the walk in order, each starting from the previous one's end state."""
        plans: list[StepPlan] = []
        state = self.initial_state()
        for i in range(self.n_plans):
            plan = self.plan_step(i, state)
            state = CoMState.of_plan_end(plan)
            plans.append(plan)
        return plans


def plan_walk(command: WalkCommand, params: PatternParams | None = None) -> list[StepPlan]:
    """Convenience: all plans of a walk from the default standing start."""
    return WalkingPattern(command, params).plan_all()
