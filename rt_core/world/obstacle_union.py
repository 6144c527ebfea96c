"""The union over sources of idempotent snapshots (``lola/env/obstacles``, ``lola/world/objects``).

Every receiver keeps each source's newest accepted snapshot with its stamp and uses the union of
their items by id (docs/channels.md, "Snapshots from several sources"):

- a snapshot is accepted by ``ObstacleWatch``'s rule (out of order, stale on arrival, from the
  future: refused, and the caller counts it);
- a source whose newest snapshot is older than ``max_age`` expires (its items leave the union),
  unless it is the newest source: when every source is silent the set as a whole is stale, and
  the controller finishes its step and stands on what it last had (reliability.md);
- an id that two sources claim at once is a conflict: the source whose name sorts first keeps it
  (a rule that needs no history, so that every receiver decides alike); each conflict is reported
  once, when it begins (``Update.conflicts``, reason ``duplicate_id``).

The controller's bridge, the planner and the simulator host use ``SnapshotUnion``; the report
replays the recorded snapshots through it (``deploy/report/build.py``).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from rt_core.messages import KEY_OBSTACLES, KEY_WORLD_OBJECTS, MessageError, obstacle_ssvs
from rt_core.world.objects import RealObject
from rt_core.world.obstacle_watch import FUTURE_MARGIN, OBSTACLE_MAX_AGE, ObstacleWatch

T = TypeVar("T")


@dataclass(frozen=True)
class Held(Generic[T]):
    """A source's newest accepted snapshot: its stamp ``t`` (s, group time) and items by id."""

    t: float
    items: dict[str, T]


@dataclass(frozen=True)
class Update(Generic[T]):
    """The union after a change: ``items`` by id, conflicts that began, sources that expired."""

    items: dict[str, T]
    conflicts: list[MessageError] = field(default_factory=list)
    expired: list[str] = field(default_factory=list)


class SnapshotUnion(Generic[T]):
    """Each source's newest snapshot and the union of their items (module docstring).

    ``items_of(msg, now)`` turns a decoded, validated message into ``{id: item}``."""

    def __init__(
        self,
        items_of: Callable[[Mapping[str, Any], float], dict[str, T]],
        channel: str = KEY_OBSTACLES,
        max_age: float = OBSTACLE_MAX_AGE,
        future_margin: float = FUTURE_MARGIN,
    ) -> None:
        self.items_of = items_of
        self.channel = channel
        self.watch = ObstacleWatch(max_age, future_margin, channel)
        self.sources: dict[str, Held[T]] = {}
        self.conflicts = 0  # conflicts begun so far
        self._conflicting: set[tuple[str, str]] = set()  # (id, source that lost it)
        self._dirty = False
        self._expired: list[str] = []

    @property
    def max_age(self) -> float:
        return self.watch.max_age

    def offer(self, msg: Mapping[str, Any], now: float) -> MessageError | None:
        """Keep ``msg`` as its source's snapshot if ``ObstacleWatch`` accepts it at ``now``;
        otherwise the refusal (the caller counts it)."""
        err = self.watch.check(msg, now)
        if err is None:
            self.sources[str(msg["source"])] = Held(float(msg["t"]), self.items_of(msg, now))
            self._dirty = True
        return err

    def expire(self, now: float) -> list[str]:
        """Drop the sources older than ``max_age`` at ``now``, except the newest; their names."""
        if len(self.sources) < 2:
            return []
        newest = max(h.t for h in self.sources.values())
        gone = [
            s for s, h in self.sources.items() if h.t < newest and now - h.t > self.watch.max_age
        ]
        for s in gone:
            del self.sources[s]
        if gone:
            self._dirty = True
            self._expired += gone
        return gone

    def update(self, now: float) -> Update[T] | None:
        """The union, if a snapshot was accepted or a source expired since the last call (sources
        are expired at ``now`` first); None when nothing changed."""
        self.expire(now)
        if not self._dirty:
            return None
        self._dirty = False
        if len(self.sources) == 1:  # one source claims no id another claims: its items as they are
            items, conflicting = dict(next(iter(self.sources.values())).items), set()
        else:
            items, owner = self.union()
            conflicting = {
                (oid, s)
                for s in sorted(self.sources)
                for oid in self.sources[s].items
                if owner[oid] != s
            }
        conflicts = [
            MessageError(
                "duplicate_id",
                f"id {oid!r} of source {s!r} is claimed by source {owner[oid]!r} too: "
                f"{owner[oid]!r} keeps it (the source whose name sorts first)",
                self.channel,
            )
            for oid, s in sorted(conflicting - self._conflicting)
        ]
        self._conflicting = conflicting
        self.conflicts += len(conflicts)
        expired, self._expired = self._expired, []
        return Update(items, conflicts, expired)

    def union(self) -> tuple[dict[str, T], dict[str, str]]:
        """(items by id, the source each id comes from): sources in name order, the first claim of
        an id wins; within a source, the snapshot's order."""
        items: dict[str, T] = {}
        owner: dict[str, str] = {}
        for s in sorted(self.sources):
            for oid, item in self.sources[s].items.items():
                if oid not in owner:
                    owner[oid] = s
                    items[oid] = item
        return items, owner

    def ages(self, now: float) -> dict[str, float]:
        """s since each kept source's snapshot."""
        return {s: now - h.t for s, h in self.sources.items()}

    def age(self, now: float) -> float:
        """s since the newest accepted snapshot of any source (since the group's start if none)."""
        return self.watch.age(now)

    def stale(self, now: float) -> bool:
        """Every source silent for more than ``max_age`` (or none heard within it of the start)."""
        return self.watch.stale(now)

    @property
    def latest(self) -> float:
        return self.watch.latest


def newest_per_source(snaps: list[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Of a batch of decoded snapshots, each source's newest (the highest ``t``, the later one of
    equal stamps), in the order of their sources' first appearance: the others are superseded
    before they could be used, so they are neither offered nor refused. The simulator host reads
    its world snapshots so: perception publishes from the start message on, half a second before
    the simulation's first cycle, and the queued early ones would count as stale."""
    out: dict[str, Mapping[str, Any]] = {}
    for m in snaps:
        s = str(m["source"])
        if s not in out or float(m["t"]) >= float(out[s]["t"]):
            out[s] = m
    return list(out.values())


def obstacle_union(**kw: Any) -> SnapshotUnion:
    """The union of ``lola/env/obstacles`` snapshots: obstacle id -> its SSVs."""
    return SnapshotUnion(lambda msg, _now: obstacle_ssvs(msg), KEY_OBSTACLES, **kw)


def world_union(**kw: Any) -> SnapshotUnion:
    """The union of ``lola/world/objects`` snapshots: object id -> ``RealObject``, which counts as
    appearing when its snapshot arrived (``RealObject.from_message``). The object built for an
    item is kept per source with that item: a repeated snapshot shares its items with its
    predecessor (``messages.repeats``), and then gets the same objects (a static object is the
    same at any time; a moving one's item changes with every snapshot), which the simulator's pool
    finds unchanged at once: 5,000 objects are not built anew 20 times a second."""
    kept: dict[str, dict[str, tuple[Mapping, RealObject]]] = {}
    last_items: dict[str, tuple[list, dict[str, RealObject]]] = {}  # source -> its last snapshot

    def items_of(msg: Mapping[str, Any], now: float) -> dict[str, RealObject]:
        src, objects = str(msg["source"]), msg["objects"]
        whole = last_items.get(src)
        if whole is not None and len(whole[0]) == len(objects):
            if all(map(operator.is_, objects, whole[0])):  # every item the last one's
                return dict(whole[1])
        last, mine, out = kept.get(src, {}), {}, {}
        for o in objects:
            k = last.get(o["id"])
            if k is None or k[0] is not o:
                k = (o, RealObject.from_message(o, now))
            mine[o["id"]] = k
            out[o["id"]] = k[1]
        kept[src] = mine
        last_items[src] = (list(objects), out)
        return dict(out)

    return SnapshotUnion(items_of, KEY_WORLD_OBJECTS, **kw)
