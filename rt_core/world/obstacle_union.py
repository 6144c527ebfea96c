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

A source may also send changes of its set (``lola.obstacle_changes/1``: removed ids and added or
changed items, its sequence number ``seq`` and the ``base`` they apply to; its snapshots carry
``seq`` too). They are applied in O(changed) to that source's kept set, and only in sequence: a
change whose ``base`` is the seq the set is at is applied (the watch's age rules hold for it as
for a snapshot); one at or below that seq is a duplicate or came late, and is ignored; one that
skips a seq is a gap: the set stays as it was (consistent, and aging as any kept snapshot: a
source whose snapshots stop still expires), the gap is refused once (``bad_value``), and the
source's changes are dropped until its next snapshot, which resets the chain. A union changed
only by changes is updated for the ids they touch (``Update.changed``, ``Update.removed``).

The controller's bridge, the planner and the simulator host use ``SnapshotUnion``; the report
replays the recorded snapshots (and changes) through it (``deploy/report/build.py``).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from rt_core.messages import (
    KEY_OBSTACLE_CHANGES,
    KEY_OBSTACLES,
    KEY_WORLD_OBJECTS,
    MessageError,
    obstacle_ssvs,
)
from rt_core.messages.ssv import item_ssvs
from rt_core.world.objects import RealObject
from rt_core.world.obstacle_watch import FUTURE_MARGIN, OBSTACLE_MAX_AGE, ObstacleWatch

T = TypeVar("T")
CHANGES = "lola.obstacle_changes/1"  #: the schema of a change message


_NONE = object()


@dataclass(frozen=True)
class Held(Generic[T]):
    """A source's newest accepted snapshot: its stamp ``t`` (s, group time) and items by id."""

    t: float
    items: dict[str, T]


@dataclass(frozen=True)
class Update(Generic[T]):
    """The union after a change: ``items`` by id, conflicts that began, sources that expired.

    When only change messages made it, ``changed`` (id -> item, for each id whose item is new or
    another than before) and ``removed`` (ids that left the union) say exactly what differs from
    the union of the last update, and ``items`` is None if the caller asked for no copy
    (``update(now, items=False)``); otherwise ``changed`` and ``removed`` are None."""

    items: dict[str, T] | None
    conflicts: list[MessageError] = field(default_factory=list)
    expired: list[str] = field(default_factory=list)
    changed: dict[str, T] | None = None
    removed: list[str] | None = None


class SnapshotUnion(Generic[T]):
    """Each source's newest snapshot and the union of their items (module docstring).

    ``items_of(msg, now)`` turns a decoded, validated message into ``{id: item}``;
    ``changes_of(msg, now)``, for a channel with change messages, turns one into
    ``({id: item} added or changed, [removed ids])``."""

    def __init__(
        self,
        items_of: Callable[[Mapping[str, Any], float], dict[str, T]],
        channel: str = KEY_OBSTACLES,
        max_age: float = OBSTACLE_MAX_AGE,
        future_margin: float = FUTURE_MARGIN,
        changes_of: Callable[[Mapping[str, Any], float], tuple[dict[str, T], list[str]]]
        | None = None,
    ) -> None:
        self.items_of = items_of
        self.changes_of = changes_of
        self.channel = channel
        self.watch = ObstacleWatch(max_age, future_margin, channel)
        self.sources: dict[str, Held[T]] = {}
        self.conflicts = 0  # conflicts begun so far
        self._conflicting: set[tuple[str, str]] = set()  # (id, source that lost it)
        self._dirty = False  # the union must be made anew (a snapshot, an expiry)
        self._touched: set[str] = set()  # ids that change messages touched since the last update
        self._items: dict[str, T] = {}  # the union of the last update
        self._owner: dict[str, str] = {}  # its source of each id
        self._expired: list[str] = []
        #: source -> the seq its kept set is at (sources whose snapshots carry one)
        self.applied: dict[str, int] = {}
        self.waiting: set[str] = set()  #: sources whose changes wait for a snapshot (a gap)
        self.applied_changes = 0  #: change messages applied
        self.gaps = 0  #: gaps found (each refused once)
        self.duplicates = 0  #: change messages at or below their source's seq, ignored
        self.dropped = 0  #: change messages dropped: after a gap, or before any snapshot

    @property
    def max_age(self) -> float:
        return self.watch.max_age

    def offer(self, msg: Mapping[str, Any], now: float) -> MessageError | None:
        """Keep ``msg`` as its source's snapshot if ``ObstacleWatch`` accepts it at ``now``, or
        apply it if it is a change message in sequence; otherwise the refusal, if any (the caller
        counts it)."""
        if msg.get("schema") == CHANGES and self.changes_of is not None:
            return self._offer_changes(msg, now)
        src, seq = str(msg["source"]), msg.get("seq")
        last, held = self.applied.get(src), self.sources.get(src)
        if seq is not None and last is not None and int(seq) <= last and held is not None:
            if float(msg["t"]) <= held.t:  # the held set has gone past it (a restarted source's
                self.duplicates += 1  # seq starts anew, but its time goes on)
                return None
        err = self.watch.check(msg, now)
        if err is None:
            self.sources[src] = Held(float(msg["t"]), self.items_of(msg, now))
            self._dirty = True
            self.waiting.discard(src)
            if seq is None:
                self.applied.pop(src, None)
            else:
                self.applied[src] = int(seq)
        return err

    def _offer_changes(self, msg: Mapping[str, Any], now: float) -> MessageError | None:
        """Apply one change message to its source's kept set, in sequence (module docstring)."""
        src, seq, base = str(msg["source"]), int(msg["seq"]), int(msg["base"])
        last = self.applied.get(src)
        if last is not None and seq <= last:
            self.duplicates += 1
            return None
        held = self.sources.get(src)
        if last is None or held is None or src in self.waiting:
            self.dropped += 1  # no snapshot yet, or a gap: the next snapshot resets the chain
            return None
        why = None
        if base != last:
            why = f"base {base} skips past the held set's seq {last}: a gap"
        else:
            gone = [r for r in msg["removed"] if r not in held.items]
            if gone:
                why = f"removed: {gone[0]!r} is not in the set at seq {last}"
        if why is None:
            err = self.watch.check(msg, now)
            if err is not None:
                self.waiting.add(src)
                self.dropped += 1
                err.channel = KEY_OBSTACLE_CHANGES
                return err
            put, removed = self.changes_of(msg, now)  # type: ignore[misc]
            items = held.items  # the source's own dict (never handed out): changed in place
            for oid in removed:
                del items[oid]
            items.update(put)
            self.sources[src] = Held(float(msg["t"]), items)
            self.applied[src] = seq
            self.applied_changes += 1
            self._touched.update(removed)
            self._touched.update(put)
            return None
        self.waiting.add(src)
        self.gaps += 1
        self.dropped += 1
        return MessageError(
            "bad_value",
            f"changes seq {seq} of source {src!r}: {why}; its changes wait for its next "
            "snapshot (the set kept meanwhile is the last consistent one)",
            KEY_OBSTACLE_CHANGES,
        )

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
            self.applied.pop(s, None)
            self.waiting.discard(s)
        if gone:
            self._dirty = True
            self._expired += gone
        return gone

    def update(self, now: float, items: bool = True) -> Update[T] | None:
        """The union, if a snapshot was accepted, a change applied or a source expired since the
        last call (sources are expired at ``now`` first); None when nothing changed. With
        ``items=False`` an update made only by changes carries no copy of the whole union."""
        self.expire(now)
        if not self._dirty:
            return self._update_touched(items) if self._touched else None
        self._dirty = False
        self._touched.clear()
        if len(self.sources) == 1:  # one source claims no id another claims: its items as they are
            ((src, held),) = self.sources.items()
            union, conflicting = dict(held.items), set()
            owner = dict.fromkeys(union, src)
        else:
            union, owner = self.union()
            conflicting = {
                (oid, s)
                for s in sorted(self.sources)
                for oid in self.sources[s].items
                if owner[oid] != s
            }
        self._items, self._owner = union, owner
        conflicts = self._begun(conflicting - self._conflicting)
        self._conflicting = conflicting
        expired, self._expired = self._expired, []
        return Update(dict(union), conflicts, expired)

    def _update_touched(self, items: bool) -> Update[T]:
        """The union after changes only: each touched id's owner found anew (the first source
        in name order that holds it), in O(touched x sources)."""
        touched, self._touched = self._touched, set()
        union, owner, order = self._items, self._owner, sorted(self.sources)
        changed: dict[str, T] = {}
        removed: list[str] = []
        begun: set[tuple[str, str]] = set()
        ended: set[tuple[str, str]] = set()
        was = self._conflicting
        for oid in touched:
            holders = [s for s in order if oid in self.sources[s].items]
            losers = set(holders[1:])
            for s in order:  # this id's conflicts anew: the ones that began, the ones that ended
                pair = (oid, s)
                if s in losers:
                    if pair not in was:
                        begun.add(pair)
                elif pair in was:
                    ended.add(pair)
            if not holders:
                if oid in union:
                    del union[oid]
                    del owner[oid]
                    removed.append(oid)
                continue
            item = self.sources[holders[0]].items[oid]
            if union.get(oid, _NONE) is not item:
                union[oid] = item
                changed[oid] = item
            owner[oid] = holders[0]
        self._conflicting = (was - ended) | begun
        conflicts = self._begun(begun)
        expired, self._expired = self._expired, []
        return Update(dict(union) if items else None, conflicts, expired, changed, removed)

    def _begun(self, pairs: set[tuple[str, str]]) -> list[MessageError]:
        """The conflicts that began, counted and as errors (``duplicate_id``)."""
        owner = self._owner
        out = [
            MessageError(
                "duplicate_id",
                f"id {oid!r} of source {s!r} is claimed by source {owner[oid]!r} too: "
                f"{owner[oid]!r} keeps it (the source whose name sorts first)",
                self.channel,
            )
            for oid, s in sorted(pairs)
        ]
        self.conflicts += len(out)
        return out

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


def changed_ssvs(msg: Mapping[str, Any], _now: float) -> tuple[dict[str, tuple], list[str]]:
    """A change message's obstacles (id -> SSVs) and removed ids. Not through ``obstacle_ssvs``,
    whose memory of the last snapshot's parts a change message would replace."""
    return {o["id"]: item_ssvs(o) for o in msg["obstacles"]}, list(msg["removed"])


def obstacle_union(**kw: Any) -> SnapshotUnion:
    """The union of ``lola/env/obstacles`` snapshots and changes: obstacle id -> its SSVs."""
    return SnapshotUnion(
        lambda msg, _now: obstacle_ssvs(msg), KEY_OBSTACLES, changes_of=changed_ssvs, **kw
    )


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
