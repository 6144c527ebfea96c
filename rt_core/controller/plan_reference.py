"""The controller's reference source: a queue of step plans sampled at the controller's time.

Turns the planner's ``TaskReference`` (poses as x, y, z, roll, pitch, yaw and their rates) into
the IK's ``TaskTargets`` (positions, rotation matrices, linear and angular velocities). Before
the first plan and after the last one the robot stands: the reference holds the end of the last
plan (or the standing targets it started from).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from rt_core.controller.reference import ReferenceSample
from rt_core.model.ik import TaskTargets, rpy_rate_to_omega, rpy_to_matrix

SUPPORT = {"double": "double", "right": "r", "left": "l"}
EYE = np.eye(3)
ZERO = np.zeros(3)


def targets_from_reference(ref) -> TaskTargets:
    """rt_core.walking.step_plan.TaskReference -> rt_core.model.ik.TaskTargets
    (torso upright, facing the feet's mean yaw)."""
    pos, rot, vel, omega = {}, {}, {}, {}
    for s in ("r", "l"):
        pose, rate = ref.foot(s)
        pos[s] = np.asarray(pose[:3], dtype=float)
        rot[s] = rpy_to_matrix(pose[3:])
        vel[s] = np.asarray(rate[:3], dtype=float)
        omega[s] = rpy_rate_to_omega(pose[3:], rate[3:])
    yaw = _mean_angle(ref.r_foot[5], ref.l_foot[5])
    yaw_rate = 0.5 * (ref.r_foot_rate[5] + ref.l_foot_rate[5])
    torso_rot = rpy_to_matrix(np.array([0.0, 0.0, yaw]))
    return TaskTargets(
        com=np.asarray(ref.com_pos, dtype=float),
        com_vel=np.asarray(ref.com_vel, dtype=float),
        torso_rot=torso_rot,
        torso_omega=np.array([0.0, 0.0, yaw_rate]),
        foot_pos=pos,
        foot_rot=rot,
        foot_vel=vel,
        foot_omega=omega,
    )


def peak_swing_descent(plan, samples: int = 41) -> float:
    """The largest downward speed (m/s) of ``plan``'s swing foot, sampled over its swing from the
    swing's height quintic; 0 without a swing.

    Tells the fast crossing swings from the ordinary ones: exp1's step over the 0.2 m box descends
    at up to 1.6 m/s, the late box's two crossing swings at 0.52 and 0.81 m/s, every other swing
    of exp1, exp2, late_box, the flat walk and the soak at 0.45 m/s or less (0.22 m/s on a
    straight walk)."""
    if plan is None or plan.swing is None or plan.swing_traj is None:
        return 0.0
    z = plan.swing_traj.curves[2]  # the sole's piecewise quintics are x, y, z, roll, pitch, yaw
    return float(
        max(
            0.0,
            -min(
                z.eval(float(t))[1] for t in np.linspace(plan.t_liftoff, plan.t_touchdown, samples)
            ),
        )
    )


def _mean_angle(a: float, b: float) -> float:
    return float(a + 0.5 * np.arctan2(np.sin(b - a), np.cos(b - a)))


class PlanQueue:
    """Step plans in time order; ``__call__(t)`` samples the one whose span holds t."""

    def __init__(self, standing: TaskTargets, standing_zmp: np.ndarray) -> None:
        self.plans: deque = deque()
        self.current = None
        feet6 = {s: np.concatenate([standing.foot_pos[s], np.zeros(3)]) for s in ("r", "l")}
        self._hold = ReferenceSample(
            standing, np.asarray(standing_zmp, dtype=float), "double", feet6=feet6
        )
        self._changed: float | None = None  # earliest instant whose reference changed

    def _change(self, t: float) -> None:
        self._changed = t if self._changed is None else min(self._changed, t)

    def take_change(self) -> float | None:
        """The earliest instant whose reference changed (a plan pushed or replaced) since the
        last call, or None (the command horizon rebuilds its knots from there)."""
        t, self._changed = self._changed, None
        return t

    def push(self, plan) -> None:
        if self.plans and plan.t_start < self.plans[-1].t_end - 1e-9:
            raise ValueError(
                f"plan {plan.index} starts at {plan.t_start} before the queued plan ends"
            )
        self.plans.append(plan)
        self._change(plan.t_start)

    @property
    def last(self):
        """The plan queued last, or the current one when none is queued (None before any)."""
        return self.plans[-1] if self.plans else self.current

    def replace_last(self, plan) -> None:
        """Put a revision of ``last`` in its place (``StepPlanner.revise``: it equals ``last``
        before its ``t_revision``, so a running plan is replaced without a jump)."""
        if self.plans:
            self.plans[-1] = plan
        else:
            self.current = plan
        self._change(plan.t_revision)

    def plan_at(self, t: float):
        """The plan ``__call__(t)`` would sample (None: standing before any), without advancing
        the queue."""
        plan = self.current
        for p in self.plans:
            if t < p.t_start - 1e-9:
                break
            plan = p
        return plan

    def peek(self, t: float) -> TaskTargets:
        """The task targets at t as ``__call__`` would give them, without advancing the queue."""
        plan = self.plan_at(t)
        if plan is None:
            return self._hold.targets
        return targets_from_reference(plan.sample(t))

    def __call__(self, t: float) -> ReferenceSample:
        while self.plans and t >= self.plans[0].t_start - 1e-9:  # queued plans never overlap (push)
            self.current = self.plans.popleft()
        plan = self.current
        if plan is None:
            return self._hold
        r = plan.sample(t)
        sample = ReferenceSample(
            targets_from_reference(r),
            np.asarray(r.zmp_ref, dtype=float),
            SUPPORT[r.support],
            plan.index,
            plan.swing,
            plan,
            feet6={"r": np.asarray(r.r_foot, dtype=float), "l": np.asarray(r.l_foot, dtype=float)},
        )
        if t >= plan.t_end:
            self._hold = sample
        return sample
