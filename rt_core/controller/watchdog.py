"""The controller's input watchdogs: how old its obstacles are, and which arriving plans it refuses.

Obstacles: when the newest accepted snapshot is older than ``OBSTACLE_MAX_AGE`` the controller
finishes the step in progress and stands (no new step on obstacles it no longer sees refreshed);
a snapshot older than the newest of its source, stale on arrival or stamped more than
``FUTURE_MARGIN`` ahead is refused (an equal stamp is a harmless duplicate). Plans: only the next
index, and only one that starts where the previous plan ends. The bridge measures the age on the
group's wall clock (``GroupNode.now``); the loop applies the policy at the next step boundary.
Why in the controller and not the planner: docs/reliability.md, "Watchdogs and safe behaviour".
Times are group time in s; no zenoh here, the loop process imports it."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rt_core.messages import KEY_OBSTACLES, KEY_PLAN_STEP, MessageError

#: s: obstacles older than this stop the walk at the next step boundary (10 periods at 20 Hz,
#: 5 at perception's slowest rate of 10 Hz; a 200 ms perception stall does not stop the walk)
OBSTACLE_MAX_AGE = 0.5
#: s a snapshot may be stamped ahead of the receiver's clock (clock differences on one host are ms)
FUTURE_MARGIN = 0.25
#: s: a plan must start this close to the end of the previous one
PLAN_CONTINUITY = 1e-6
#: the controller's status detail once the robot stands still at the end of its plans (the walk's
#: own standing phase or the fallback's); the launcher waits for it before stopping a failed group
STANDING_DETAIL = "standing still"


class ObstacleWatch:
    """The newest snapshot stamp per source; refuses out-of-order, stale and future snapshots."""

    def __init__(
        self, max_age: float = OBSTACLE_MAX_AGE, future_margin: float = FUTURE_MARGIN
    ) -> None:
        self.max_age = max_age
        self.future_margin = future_margin
        self.newest: dict[str, float] = {}
        self.latest = 0.0  # the newest accepted stamp over all sources; 0 = the group's start

    def check(self, msg: Mapping[str, Any], now: float) -> MessageError | None:
        """None and the stamp recorded if the snapshot ``msg`` (decoded) may be used at group time
        ``now``; otherwise the reason (``bad_value`` on ``lola/env/obstacles``)."""
        src, t = str(msg["source"]), float(msg["t"])
        prev = self.newest.get(src)
        why = None
        if t > now + self.future_margin:
            why = f"t: {t:.3f} s is {t - now:.3f} s ahead of the group clock (now {now:.3f} s)"
        elif prev is not None and t < prev:
            why = (
                f"t: {t:.3f} s is older than the newest snapshot "
                f"of source {src!r} ({prev:.3f} s): out of order"
            )
        elif now - t > self.max_age:
            why = (
                f"t: {t:.3f} s is {now - t:.3f} s old on "
                f"arrival (at most {self.max_age:g} s): stale"
            )
        if why is not None:
            return MessageError("bad_value", why, KEY_OBSTACLES)
        self.newest[src] = t
        self.latest = max(self.latest, t)
        return None

    def age(self, now: float) -> float:
        """s since the newest accepted snapshot (since the group's start if none came)."""
        return now - self.latest

    def stale(self, now: float) -> bool:
        return self.age(now) > self.max_age


def plan_refusal(plan: Any, last: Any | None) -> MessageError | None:
    """Why the controller must not queue ``plan`` after ``last`` (None: it may), for plans with
    ``index``, ``t_start`` and ``t_end``."""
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
