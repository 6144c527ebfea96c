"""The perception process's two snapshots as payloads, from the encodings of unchanged objects.

Perception repeats the whole world at 20 Hz (``lola/world/objects`` for the simulator host,
``lola/env/obstacles`` for the controller and planner). Building and validating every object's
message item anew cost about 60 ms per publication with 1,000 objects and 450 ms with 5,000
(docs/world.md). Here each object's item is validated and encoded once and its bytes kept while
the object (the same ``RealObject``: the timeline replaces an object it changes) stays the same:

- ``lola/world/objects``: the item of a static object does not depend on t;
- ``lola/env/obstacles``: the item of a static object without sensing noise differs from one
  publication to the next only in its ``stamp``, its last field: the bytes before it are kept and
  the stamp's nine bytes (a msgpack float64) appended.

Moving objects and noisy SSVs are encoded anew each time, and every obstacle once the odometry
frame is re-mapped (``perception_stub.odometry_frame``). ``encode_items`` assembles the payload
byte for byte as ``messages.encode`` would write the whole message (``tests/test_crowd.py``
compares them), so receivers see no difference. What the items' checks across the list ask
(unique ids) holds by construction: the timeline's ids are unique and an SSV obstacle's id is
never a timeline object's (``PerceptionWorld``)."""

from __future__ import annotations

import bisect
from typing import TYPE_CHECKING

import msgpack
import numpy as np

from perception_stub.timeline import content_time
from rt_core import messages as msgs
from rt_core.world.pool_capacity import is_static

if TYPE_CHECKING:
    from perception_stub.main import PerceptionWorld

STAMP_BYTES = 9  #: a msgpack float64: 0xcb and eight bytes


class _Plan:
    """The timeline of one version as arrays: sorted ids, objects, lifetimes, and the kept bytes
    of each object's items (None: not kept)."""

    def __init__(self, timeline, old: _Plan | None) -> None:
        self.version = timeline.version
        self.frame_version = timeline.frame_version
        self.ids = list(timeline.sorted_ids())
        self.id_array = np.array(self.ids, dtype=str)
        self.objs = [timeline.get(i) for i in self.ids]
        self.appear = np.array([o.appear_at for o in self.objs], dtype=float)
        self.vanish = np.array([o.vanish_at for o in self.objs], dtype=float)
        self.world = np.full(len(self.ids), None, dtype=object)
        self.sensed = np.full(len(self.ids), None, dtype=object)
        if old is not None:  # keep what is still valid: the same object under the same id
            where = {oid: k for k, oid in enumerate(old.ids)}
            for k, (oid, o) in enumerate(zip(self.ids, self.objs)):
                j = where.get(oid)
                if j is not None and old.objs[j] is o:
                    self.world[k] = old.world[j]
                    if old.frame_version == self.frame_version:
                        self.sensed[k] = old.sensed[j]


class SnapshotPayloads:
    """Builds the payloads of a ``PerceptionWorld``'s snapshots, keeping unchanged items."""

    def __init__(self, world: PerceptionWorld, source: str) -> None:
        self.world = world
        self.source = source
        self._plan: _Plan | None = None
        self._ssv_items: dict[str, tuple[object, int, bytes]] = {}  # parts, frame version, bytes
        self.encoded = 0  #: items encoded anew (the rest came from the kept bytes)
        self.changed_items = 0  #: items sent in change messages
        self._sent: dict[str, bytes] = {}  # id -> item bytes (no stamp) of the last set sent

    def _current(self) -> _Plan:
        tl = self.world.timeline
        if self._plan is None or self._plan.version != tl.version:
            self._plan = _Plan(tl, self._plan)
        elif self._plan.frame_version != tl.frame_version:  # re-mapped: every SSV moved
            self._plan.sensed[:] = None
            self._plan.frame_version = tl.frame_version
        return self._plan

    def world_payload(self, t: float) -> bytes:
        """The ``lola/world/objects`` payload at group time t (content as at ``content_time``)."""
        plan = self._current()
        tc = content_time(t)
        idx = np.flatnonzero((plan.appear <= tc) & (tc < plan.vanish))
        items = plan.world[idx]
        for j in np.flatnonzero(np.equal(items, None)):
            k = idx[j]
            o = plan.objs[k]
            head = msgs.message("world_objects", t, source=self.source, objects=[])
            head["objects"] = [o.to_message(tc)]
            items[j] = msgs.encode_item(head, msgs.KEY_WORLD_OBJECTS, "objects")
            self.encoded += 1
            if is_static(o):
                plan.world[k] = items[j]
        head = msgs.message("world_objects", t, source=self.source, objects=[])
        return msgs.encode_items(head, msgs.KEY_WORLD_OBJECTS, "objects", items.tolist())

    def _encode(self, item: dict, t: float) -> bytes:
        """The bytes of one obstacles item without its stamp's nine."""
        head = msgs.message("obstacles", t, source=self.source, obstacles=[item])
        b = msgs.encode_item(head, msgs.KEY_OBSTACLES, "obstacles")
        self.encoded += 1
        stamp = msgpack.packb(float(item["stamp"]))
        if len(stamp) != STAMP_BYTES or not b.endswith(stamp):
            raise AssertionError("an obstacles item must end with its stamp")  # the schema's order
        return b[:-STAMP_BYTES]

    def obstacle_items(self, t: float) -> tuple[list[str], list[bytes], list[bytes]]:
        """The obstacles at group time t, sorted by id: their ids, the bytes of each item without
        its stamp (the very bytes object while the item is unchanged) and each stamp's bytes. The
        timeline's objects are as sensed at t - latency, the SSV obstacles are stamped t."""
        w, tl = self.world, self.world.timeline
        plan = self._current()
        tc = content_time(t)
        stamp = tc - tl.latency
        s_stamp, s_now = msgpack.packb(float(stamp)), msgpack.packb(float(tc))
        idx = np.flatnonzero((plan.appear <= stamp) & (stamp < plan.vanish))
        items = plan.sensed[idx]
        noiseless = tl.noise_std == 0.0
        for j in np.flatnonzero(np.equal(items, None)):
            k = idx[j]
            o, oid = plan.objs[k], plan.ids[k]
            items[j] = self._encode(tl.sensed(oid, stamp).to_message(), t)
            if noiseless and is_static(o):
                plan.sensed[k] = items[j]
        ids, body = plan.id_array[idx].tolist(), items.tolist()
        stamps = [s_stamp] * len(body)
        if not w.ssv_obstacles:
            return ids, body, stamps
        given = []
        for oid in sorted(w.ssv_obstacles):
            parts = w.ssv_obstacles[oid]
            k = self._ssv_items.get(oid)
            if k is None or k[0] is not parts or k[1] != tl.frame_version:
                mapped = tl.in_frame(parts)
                item = {"id": oid, "parts": [msgs.ssv_part(p) for p in mapped], "stamp": tc}
                k = self._ssv_items[oid] = (parts, tl.frame_version, self._encode(item, t))
            given.append((oid, k[2]))
        if len(self._ssv_items) > len(given):
            self._ssv_items = {i: k for i, k in self._ssv_items.items() if i in w.ssv_obstacles}
        # each SSV obstacle where its id falls among the sensed ones (ids are distinct)
        for oid, b in reversed(given):
            at = bisect.bisect_left(ids, oid)
            ids.insert(at, oid)
            body.insert(at, b)
            stamps.insert(at, s_now)
        return ids, body, stamps

    def obstacles_payload(self, t: float, seq: int | None = None) -> bytes:
        """The ``lola/env/obstacles`` payload at group time t (``obstacle_items``); ``seq``: the
        source's sequence number, for a source that sends changes too."""
        ids, body, stamps = self.obstacle_items(t)
        self._sent = dict(zip(ids, body))
        return self._snapshot(t, seq, body, stamps)

    def _snapshot(self, t: float, seq: int | None, body: list[bytes], stamps: list[bytes]) -> bytes:
        head = msgs.message("obstacles", t, source=self.source, obstacles=[])
        if seq is not None:
            head = msgs.message("obstacles", t, source=self.source, seq=seq, obstacles=[])
        if len(set(stamps)) == 1:  # one stamp: joined in one go (1,000 items: 0.1 ms)
            joined = [stamps[0].join(body) + stamps[0]]
        else:
            joined = [b + st for b, st in zip(body, stamps)]
        return msgs.encode_items(head, msgs.KEY_OBSTACLES, "obstacles", joined, len(body))

    def changes_payload(self, t: float, seq: int, base: int) -> bytes:
        """The ``lola/env/obstacle_changes`` payload at group time t: what differs from the set
        of the last payload (``obstacles_payload`` or this): the items whose bytes differ (their
        stamp aside; a static object's are the kept ones) and the ids gone. Unchanged items are
        not sent, so a receiver keeps their earlier stamp. O(n) here, at the sender; the
        receivers' work is O(changed)."""
        ids, body, stamps = self.obstacle_items(t)
        sent = self._sent
        put = [b + st for oid, b, st in zip(ids, body, stamps) if sent.get(oid) != b]
        now = dict(zip(ids, body))
        removed = [oid for oid in sent if oid not in now]
        self._sent = now
        self.changed_items += len(put)
        head = msgs.message(
            "obstacle_changes",
            t,
            source=self.source,
            seq=seq,
            base=base,
            removed=sorted(removed),
            obstacles=[],
        )
        return msgs.encode_items(head, msgs.KEY_OBSTACLE_CHANGES, "obstacles", put)
