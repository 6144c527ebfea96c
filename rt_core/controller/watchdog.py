"""The controller's input watchdogs: how old its obstacles are, and which arriving plans it must not use.

Policy (docs/reliability.md, "Watchdogs and safe behaviour"):

- Obstacles. Perception publishes a snapshot at 10-30 Hz (20 Hz by default) and on every change.
  The controller keeps using the last obstacles it has while they age; when the newest accepted
  snapshot is older than ``OBSTACLE_MAX_AGE`` (perception silent, dead or cut off) the controller
  finishes the step in progress and stands: no new step starts on obstacles it no longer sees
  refreshed. The walk does not resume when perception comes back (a new walk needs a new
  command). A snapshot is refused (counted as rejected input, ``bad_value``) when it is older
  than the newest one of its source (out of order: it would bring back obstacles that have
  moved), older than ``OBSTACLE_MAX_AGE`` on arrival (stale), or stamped more than
  ``FUTURE_MARGIN`` ahead of the group clock (it would keep the obstacles "fresh" for ever and
  make every real snapshot look out of order). An equal stamp is a duplicate and harmless
  (snapshots are idempotent).
- Plans. The controller takes step plans in order: the next index only (a duplicate or
  out-of-order plan is refused), and only one that starts where the previous plan ends (a stale
  plan, e.g. one replayed from another walk, would otherwise make the plan queue raise and end
  the loop). Refused plans are counted as rejected input; the plan that is still missing at the
  step boundary makes the controller stand (``rt_core/controller/main.py``, ``_stand_fallback``).

Why the obstacle policy is in the controller and not in the planner: the controller is the one
process that must stay up for the robot to stay up, it already owns the fallback that stands the
robot when plans stop, and only it knows the step boundaries as they are executed; a planner-side
rule would not act when the planner is the process that is dead or late, and the plans already
queued in the controller would still be walked. The age is measured in the controller's bridge
(which decodes the snapshots) on the group's wall clock (``GroupNode.now``, the clock perception
stamps with), in realtime and in lockstep mode alike; the loop is told when the obstacles turn
stale or fresh again and applies the policy at the next step boundary.

Times are group time in s (s since the launcher's t0); no zenoh here, the loop process imports it.
"""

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
            why = f"t: {t:.3f} s is older than the newest snapshot of source {src!r} ({prev:.3f} s): out of order"
        elif now - t > self.max_age:
            why = f"t: {t:.3f} s is {now - t:.3f} s old on arrival (at most {self.max_age:g} s): stale"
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
