"""The controller's input watchdogs: how old its obstacles are, and which arriving plans it refuses.

Obstacles: when the newest accepted snapshot is older than ``OBSTACLE_MAX_AGE`` the controller
finishes the step in progress and stands (no new step on obstacles it no longer sees refreshed);
a snapshot older than the newest of its source, stale on arrival or stamped more than
``FUTURE_MARGIN`` ahead is refused (an equal stamp is a harmless duplicate). Plans: only the next
index, and only one that starts where the previous plan ends. The bridge measures the age on the
group's wall clock (``GroupNode.now``); the loop applies the policy at the next step boundary.
Why in the controller and not the planner: docs/reliability.md, "Watchdogs and safe behaviour".
Times are group time in s; no zenoh here, the loop process imports it. The obstacle rule
(``ObstacleWatch``) lives in ``rt_core.world.obstacle_watch``: the planner applies it too."""

from __future__ import annotations

import math
from typing import Any

from rt_core.messages import KEY_PLAN_STEP, MessageError
from rt_core.world.obstacle_watch import FUTURE_MARGIN, OBSTACLE_MAX_AGE, ObstacleWatch

#: s: a plan must start this close to the end of the previous one
PLAN_CONTINUITY = 1e-6
#: the controller's status detail once the robot stands still at the end of its plans (the walk's
#: own standing phase or the fallback's); the launcher waits for it before stopping a failed group
STANDING_DETAIL = "standing still"


def is_revision(plan: Any, last: Any | None) -> bool:
    """``plan`` replaces ``last``: the same step, a higher revision, the same start (the planner
    re-planned a step not yet begun for obstacles it saw after sending it)."""
    return (
        last is not None
        and plan.index == last.index
        and getattr(plan, "revision", 0) > getattr(last, "revision", 0)
        and math.isclose(plan.t_start, last.t_start, rel_tol=0.0, abs_tol=PLAN_CONTINUITY)
    )


def plan_refusal(plan: Any, last: Any | None) -> MessageError | None:
    """Why the controller must not queue ``plan`` after ``last`` (None: it may), for plans with
    ``index``, ``t_start`` and ``t_end``; a revision of ``last`` (``is_revision``) is judged by
    the caller, who knows whether ``last`` has begun."""
    expected = last.index + 1 if last is not None else 0
    if plan.index != expected:
        kind = "a duplicate" if plan.index < expected else "out of order"
        return MessageError(
            "bad_value", f"index: {plan.index}, expected {expected}: {kind}", KEY_PLAN_STEP
        )
    if last is not None and not math.isclose(
        plan.t_start, last.t_end, rel_tol=0.0, abs_tol=PLAN_CONTINUITY
    ):
        return MessageError(
            "bad_value",
            f"t_start: {plan.t_start:.6f} s, but plan {last.index} ends at "
            f"{last.t_end:.6f} s: stale or not of this walk",
            KEY_PLAN_STEP,
        )
    return None


__all__ = [
    "FUTURE_MARGIN",
    "OBSTACLE_MAX_AGE",
    "PLAN_CONTINUITY",
    "STANDING_DETAIL",
    "ObstacleWatch",
    "is_revision",
    "plan_refusal",
]
