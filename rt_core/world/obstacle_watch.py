"""Which obstacle snapshots a receiver may use: the newest stamp per source, with age limits.

A snapshot older than the newest of its source (out of order), older than ``OBSTACLE_MAX_AGE``
on arrival (stale) or stamped more than ``FUTURE_MARGIN`` ahead of the receiver's clock is
refused; an equal stamp is a harmless duplicate. The controller's bridge and the planner apply
the same rule, so that the SSTA never plans (nor revises a step in the air) around a snapshot the
controller refuses; the simulator host applies it to ``lola/world/objects``. What a receiver
does with the accepted snapshots of several sources: ``rt_core.world.obstacle_union``. Times are
group time in s (docs/reliability.md, "Watchdogs and safe behaviour").
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rt_core.messages import KEY_OBSTACLES, MessageError

#: s: obstacles older than this stop the walk at the next step boundary (10 periods at 20 Hz,
#: 5 at perception's slowest rate of 10 Hz; a 200 ms perception stall does not stop the walk)
OBSTACLE_MAX_AGE = 0.5
#: s a snapshot may be stamped ahead of the receiver's clock (clock differences on one host are ms)
FUTURE_MARGIN = 0.25


class ObstacleWatch:
    """The newest snapshot stamp per source; refuses out-of-order, stale and future snapshots."""

    def __init__(
        self,
        max_age: float = OBSTACLE_MAX_AGE,
        future_margin: float = FUTURE_MARGIN,
        channel: str = KEY_OBSTACLES,
    ) -> None:
        self.max_age = max_age
        self.future_margin = future_margin
        self.channel = channel
        self.newest: dict[str, float] = {}
        self.latest = 0.0  # the newest accepted stamp over all sources; 0 = the group's start

    def check(self, msg: Mapping[str, Any], now: float) -> MessageError | None:
        """None and the stamp recorded if the snapshot ``msg`` (decoded) may be used at group time
        ``now``; otherwise the reason (``bad_value`` on the watch's channel)."""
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
            return MessageError("bad_value", why, self.channel)
        self.newest[src] = t
        self.latest = max(self.latest, t)
        return None

    def age(self, now: float) -> float:
        """s since the newest accepted snapshot (since the group's start if none came)."""
        return now - self.latest

    def stale(self, now: float) -> bool:
        return self.age(now) > self.max_age
