"""The perception process: plays a scenario's real objects on the bus and serves ``lola obstacle``.

    python -m perception_stub.main --run-dir DIR --scenario NAME_OR_PATH [--rate HZ] [--latency S]
                                   [--noise S] [--seed N] [--max-runtime N] [--start-timeout S]

A group member (role "perception") that publishes ``lola/world/objects`` (the true objects, for
the simulator host) and ``lola/env/obstacles`` (their SSVs as sensed, ``perception_stub.timeline``;
a full snapshot every ``--full-period``, the changes on ``lola/env/obstacles/changes`` in between)
at ``--rate`` and at once on a change, sleeping in between (it shares two cores with the 2 ms
loop). Requests arrive on a polled ring-channel queryable, so no callback works on zenoh's
threads; refusals are counted in the node's ``Rejections``. Times are group time. The options,
what is published when, and the service's rules: docs/perception.md."""

from __future__ import annotations

import argparse
import bisect
import logging
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from perception_stub.odometry_frame import EstimatePairing
from perception_stub.payloads import SnapshotPayloads
from perception_stub.requests import (
    KEY_REQUEST,
    MAX_RUNTIME_ITEMS,
    AddObject,
    AddSSV,
    Clear,
    ListItems,
    Remove,
    Reply,
    Request,
    encode_reply,
    parse_request,
)
from perception_stub.ssv_fit import FitError
from perception_stub.timeline import Timeline, TimelineError, content_time
from rt_core import messages as msgs
from rt_core.config import PerceptionParams, default_config
from rt_core.config.typed import param_range
from rt_core.messages import MessageError
from rt_core.model.ssv_model import SSV
from rt_core.world.objects import RealObject
from rt_core.world.pool_capacity import mocap_demand, mocap_slots, static_objects
from rt_core.world.scenario import ScenarioError, builtin_names, load_scenario

log = logging.getLogger("lola.perception")

ROLE = "perception"
SOURCE = "perception"
#: the parameters' ranges, declared once in the configuration (rt_core.config.perception)
MIN_RATE, MAX_RATE = param_range(PerceptionParams, "rate")  #: Hz
MAX_LATENCY = param_range(PerceptionParams, "latency")[1]  #: s
MAX_NOISE = param_range(PerceptionParams, "noise")[1]  #: m
MAX_FULL_PERIOD = param_range(PerceptionParams, "full_period")[1]  #: s
POLL_PERIOD = 0.01  #: s between polls of the request queue: the service's reply delay
MAX_REQUESTS_PER_POLL = 32  #: requests handled per wake-up; the rest wait (the ring holds 16 more)
REQUEST_QUEUE = 16  #: ring-channel size of the queryable
WORLD_LIMIT = 1000.0  #: m, a moving object farther than this from the origin has left the world
REJECTED_INTERVAL = 0.1  #: s, at most one lola/sys/rejected message per interval
_WAKE_MARGIN = 5e-4  #: s after a change time, so that the wake-up sees the change


class PerceptionWorld:
    """What the perception process holds: the timeline (scenario and run-time objects) and the
    SSV-only obstacles; it builds the two snapshots and applies requests.

    A run-time object is added to the timeline appearing at the request's arrival; removing an
    object ends it now (or deletes it if it has not appeared yet). An object stays on the
    timeline until perception has stopped sensing it (vanish_at + latency), so its id cannot be
    reused before then; afterwards it is purged and the id is free again.
    """

    def __init__(
        self,
        timeline: Timeline,
        max_runtime: int = MAX_RUNTIME_ITEMS,
        pool_headroom: int | None = None,
    ) -> None:
        """``pool_headroom``: the simulator's mocap slots per shape beyond the scenario's
        (``simulator.runtime_slots``); a run-time object that would find none free is refused
        (``rt_core.world.pool_capacity``). None: no such limit (no simulator to fill)."""
        if isinstance(max_runtime, bool) or not isinstance(max_runtime, int) or max_runtime < 0:
            raise ValueError(f"max_runtime must be an integer >= 0, got {max_runtime!r}")
        self.timeline = timeline
        self.max_runtime = max_runtime
        self.scenario_ids: set[str] = {o.id for o in timeline.objects}
        self.static_ids = {o.id for o in static_objects(timeline.objects)}
        self.pool_headroom = pool_headroom
        self.pool_slots = (
            None if pool_headroom is None else mocap_slots(timeline.objects, pool_headroom)
        )
        self.runtime_ids: set[str] = set()
        self.ssv_obstacles: dict[str, tuple[SSV, ...]] = {}
        self._kept_for: tuple[int, tuple] = (-1, ())

    # ---- checks --------------------------------------------------------------------------------

    def check_messages(self) -> None:
        """Every object, at its appearance, must fit the channels' schemas (sizes <= 100 m, speeds
        <= 100 m/s, ...): better a clear error at start than a failed publish in the run."""
        for o in self.timeline.objects:
            t = o.appear_at
            msgs.validate(
                msgs.message("world_objects", t, source=SOURCE, objects=[o.to_message(t)]),
                msgs.KEY_WORLD_OBJECTS,
            )
            parts = [msgs.ssv_part(s) for s in self.timeline.true_ssvs(o.id, t)]
            msgs.validate(
                msgs.message(
                    "obstacles",
                    t,
                    source=SOURCE,
                    obstacles=[{"id": o.id, "parts": parts, "stamp": t}],
                ),
                msgs.KEY_OBSTACLES,
            )

    # ---- snapshots -----------------------------------------------------------------------------

    def world_message(self, t: float) -> dict:
        """The world snapshot published at t: the world as it is at t, before group time 0 as it
        is at 0 (``content_time``)."""
        return msgs.message(
            "world_objects",
            t,
            source=SOURCE,
            **self.timeline.world_message_fields(content_time(t)),
        )

    def obstacles_message(self, t: float) -> dict:
        """The obstacles snapshot published at t, its content as at ``content_time(t)``."""
        tc = content_time(t)
        items = self.timeline.snapshot(tc).message_fields()["obstacles"]
        # SSV obstacles are given, not sensed: no latency, no noise, geometry current (stamp = t)
        items += [
            {
                "id": i,
                "parts": [msgs.ssv_part(s) for s in self.timeline.in_frame(parts)],
                "stamp": tc,
            }
            for i, parts in self.ssv_obstacles.items()
        ]
        items.sort(key=lambda o: o["id"])
        return msgs.message("obstacles", t, source=SOURCE, obstacles=items)

    def _kept(self) -> tuple[list[float], list[RealObject], list[RealObject]]:
        """For the timeline's version: the true appearance and vanishing times (sorted), the
        objects that vanish at all and the moving ones (a world of thousands of static objects
        is not walked at every wake-up)."""
        tl = self.timeline
        if self._kept_for[0] != tl.version:
            objs = tl.objects
            times = sorted(
                {x for o in objs for x in (o.appear_at, o.vanish_at) if math.isfinite(x)}
            )
            ending = [o for o in objs if math.isfinite(o.vanish_at)]
            moving = [o for o in objs if np.any(o.velocity != 0.0)]
            self._kept_for = (tl.version, (times, ending, moving))
        return self._kept_for[1]

    def next_change(self, t: float) -> float:
        """The earliest true or perceived appearance or vanishing strictly after t (inf if none)."""
        best = self.timeline.next_change(t)
        times = self._kept()[0]
        k = bisect.bisect_right(times, t)
        return min(best, times[k]) if k < len(times) else best

    def purge(self, t: float) -> None:
        """Forget objects no longer sensed (vanish_at + latency <= t): their ids are free again."""
        latency = self.timeline.latency
        for o in self._kept()[1]:
            if o.vanish_at + latency <= t:
                # ending at appear_at deletes it from the timeline
                self.timeline.end(o.id, o.appear_at)
                self.runtime_ids.discard(o.id)

    def housekeeping(self, t: float) -> bool:
        """Purge, and end moving objects that have left the world (``WORLD_LIMIT``), which the
        channels' coordinate bounds would otherwise reject. Returns True when the published
        snapshots change."""
        self.purge(t)
        changed = False
        for o in self._kept()[2]:
            if o.exists_at(t):
                p = o.position_at(t)
                if float(np.max(np.abs(p))) > WORLD_LIMIT:
                    log.warning(
                        "object %r left the world (position %s m): it vanishes now",
                        o.id,
                        np.round(p, 1).tolist(),
                    )
                    self.timeline.end(o.id, t)
                    changed = True
        return changed

    # ---- requests ------------------------------------------------------------------------------

    def _object(self, oid: str):
        for o in self.timeline.objects:
            if o.id == oid:
                return o
        return None

    def _id_in_use(self, oid: str, t: float) -> str | None:
        """Why ``oid`` cannot be a new id now, or None."""
        if oid in self.ssv_obstacles:
            return f"id {oid!r} is already used by an SSV obstacle"
        o = self._object(oid)
        if o is None:
            return None
        if o.vanish_at <= t:
            until = o.vanish_at + self.timeline.latency
            return (
                f"id {oid!r} left the world at t = {o.vanish_at:.3f} s but perception "
                f"senses it until t = {until:.3f} s (latency); retry after that"
            )
        origin = "scenario" if oid in self.scenario_ids else "run-time"
        return f"id {oid!r} is already used by a {origin} {o.shape}"

    def runtime_count(self) -> int:
        return len(self.runtime_ids) + len(self.ssv_obstacles)

    def _check_new(self, oid: str, t: float) -> MessageError | None:
        why = self._id_in_use(oid, t)
        if why:
            return MessageError("duplicate_id", why)
        if self.runtime_count() >= self.max_runtime:
            fading = [
                o for o in self.timeline.objects if o.id in self.runtime_ids and o.vanish_at <= t
            ]
            note = ""
            if fading:
                until = max(o.vanish_at for o in fading) + self.timeline.latency
                note = (
                    f" ({len(fading)} removed but still sensed "
                    f"until t = {until:.3f} s because of the latency)"
                )
            return MessageError(
                "too_many",
                f"at most {self.max_runtime} run-time objects and SSV obstacles "
                f"at a time, and {self.runtime_count()} are held{note}; remove "
                "some first (lola obstacle remove ID, lola obstacle clear)",
            )
        return None

    def handle(self, req: Request, t: float) -> tuple[Reply, bool]:
        """Apply one validated request at group time t:
        (the reply, whether the snapshots changed)."""
        self.purge(t)  # an id whose object perception no longer senses is free
        if isinstance(req, AddObject):
            return self._add_object(req, t)
        if isinstance(req, AddSSV):
            err = self._check_new(req.id, t)
            if err:
                return Reply.refused(req.op, err, t), False
            self.ssv_obstacles[req.id] = req.parts
            kinds = ", ".join(p.kind for p in req.parts)
            return Reply(
                True,
                req.op,
                f"added SSV obstacle {req.id!r} ({kinds}) at t = {t:.3f} s",
                t,
                ids=(req.id,),
            ), True
        if isinstance(req, Remove):
            return self._remove(req, t)
        if isinstance(req, Clear):
            return self._clear(req, t)
        if isinstance(req, ListItems):
            items = self.list_items(t)
            return Reply(
                True,
                req.op,
                f"{len(items)} obstacle(s) at t = {t:.3f} s",
                t,
                ids=tuple(i["id"] for i in items),
                items=tuple(items),
            ), False
        raise TypeError(f"not a request: {req!r}")

    def _check_slot(self, shape: str, t: float) -> MessageError | None:
        """Why the simulator could not hold one more run-time ``shape`` now, or None."""
        if self.pool_slots is None:
            return None
        held = mocap_demand(self.timeline.objects, t, self.static_ids - self.runtime_ids)[shape]
        n = self.pool_slots[shape]
        if held < n:
            return None
        return MessageError(
            "too_many",
            f"the simulator's obstacle pool has {n} {shape} slot(s) for run-time and moving "
            f"objects and all are taken ({held} held or still to appear); remove one first "
            "(lola obstacle remove ID), or give the group more (lola launch --set "
            f"simulator.runtime_slots=N; now {self.pool_headroom} per shape)",
        )

    def _add_object(self, req: AddObject, t: float) -> tuple[Reply, bool]:
        err = self._check_new(req.obj.id, t) or self._check_slot(req.obj.shape, t)
        if err:
            return Reply.refused(req.op, err, t), False
        obj = replace(req.obj, appear_at=max(0.0, t))
        try:
            self.timeline.add(obj)
        except (TimelineError, FitError) as exc:
            return Reply.refused(
                req.op, MessageError("bad_value", f"object {obj.id!r}: {exc}"), t
            ), False
        self.runtime_ids.add(obj.id)
        parts = len(self.timeline.true_ssvs(obj.id, obj.appear_at))
        sensed = (
            f", sensed from t = {obj.appear_at + self.timeline.latency:.3f} s"
            if self.timeline.latency
            else ""
        )
        detail = (
            f"added {obj.shape} {obj.id!r} at t = {t:.3f} s ({parts} fitted SSV part(s){sensed})"
        )
        return Reply(True, req.op, detail, t, ids=(obj.id,)), True

    def _end(self, oid: str, t: float) -> None:
        self.timeline.end(oid, t)
        if self._object(oid) is None:  # it had not appeared yet: deleted
            self.runtime_ids.discard(oid)

    def _remove(self, req: Remove, t: float) -> tuple[Reply, bool]:
        oid = req.id
        if oid in self.ssv_obstacles:
            del self.ssv_obstacles[oid]
            return Reply(
                True, req.op, f"removed SSV obstacle {oid!r} at t = {t:.3f} s", t, ids=(oid,)
            ), True
        o = self._object(oid)
        if o is not None and o.vanish_at > t:
            origin = "scenario" if oid in self.scenario_ids else "run-time"
            self._end(oid, t)
            return Reply(
                True, req.op, f"removed {origin} {o.shape} {oid!r} at t = {t:.3f} s", t, ids=(oid,)
            ), True
        if o is not None:
            why = f"object {oid!r} has already left the world at t = {o.vanish_at:.3f} s"
        else:
            known = sorted(self.known_ids(t))
            shown = ", ".join(repr(k) for k in known[:10]) + (", ..." if len(known) > 10 else "")
            why = f"id: no obstacle {oid!r} (known: {shown or 'none'})"
        return Reply.refused(req.op, MessageError("bad_value", why), t), False

    def known_ids(self, t: float) -> set[str]:
        """Ids that a remove request can name now: SSV obstacles and objects not yet gone."""
        return set(self.ssv_obstacles) | {o.id for o in self.timeline.objects if o.vanish_at > t}

    def _clear(self, req: Clear, t: float) -> tuple[Reply, bool]:
        ids = sorted(self.ssv_obstacles)
        self.ssv_obstacles.clear()
        for o in self.timeline.objects:
            if o.vanish_at > t and (
                o.id in self.runtime_ids or (req.all and o.id in self.scenario_ids)
            ):
                self._end(o.id, t)
                ids.append(o.id)
        ids.sort()
        what = "every obstacle" if req.all else "the run-time obstacles"
        detail = f"cleared {what}: {len(ids)} removed at t = {t:.3f} s" + (
            f" ({', '.join(ids)})" if ids else ""
        )
        return Reply(True, req.op, detail[: msgs.MAX_DETAIL_LEN], t, ids=tuple(ids)), bool(ids)

    def list_items(self, t: float) -> list[dict[str, Any]]:
        """Everything held now, sorted by id: real objects with their state and pose, SSV obstacles,
        each with the SSVs perception reports for it now."""
        sensed = {o.id: o for o in self.timeline.snapshot(t).obstacles}
        items: list[dict[str, Any]] = []
        for o in self.timeline.objects:
            state = "pending" if t < o.appear_at else ("present" if t < o.vanish_at else "vanished")
            at = (
                min(max(t, o.appear_at), o.vanish_at)
                if math.isfinite(o.vanish_at)
                else max(t, o.appear_at)
            )
            item: dict[str, Any] = {
                "id": o.id,
                "kind": "object",
                "origin": "scenario" if o.id in self.scenario_ids else "runtime",
                "state": state,
                "shape": o.shape,
                "size": list(o.size),
                "position": o.position_at(at).tolist(),
                "yaw": o.yaw,
                "appear_at": o.appear_at,
            }
            if np.any(o.velocity != 0.0):
                item["velocity"] = o.velocity.tolist()
            if math.isfinite(o.vanish_at):
                item["vanish_at"] = o.vanish_at
            if o.id in sensed:
                item["parts"] = [msgs.ssv_part(s) for s in sensed[o.id].ssvs]
            items.append(item)
        for oid, parts in self.ssv_obstacles.items():
            items.append(
                {
                    "id": oid,
                    "kind": "ssv",
                    "origin": "runtime",
                    "state": "present",
                    "parts": [msgs.ssv_part(s) for s in parts],
                }
            )
        items.sort(key=lambda i: i["id"])
        return items


# ---- the process ---------------------------------------------------------------------------------


class PerceptionProcess:
    """The loop of a running perception process on a GroupNode."""

    def __init__(
        self,
        node: Any,
        world: PerceptionWorld,
        rate: float | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        payloads: SnapshotPayloads | None = None,
        full_period: float | None = None,
        frame: str | None = None,
        frame_tolerance: float | None = None,
        frame_window: float | None = None,
    ) -> None:
        """``clock`` and ``sleep`` schedule the loop (monotonic s); tests pass simulated ones.
        ``payloads``: the world's, made (and filled) before the start. ``rate`` (Hz),
        ``full_period`` (s between full obstacle snapshots, changes in between; 0: snapshots
        only), ``frame``, ``frame_tolerance`` and ``frame_window`` (the odometry frame:
        ``_follow_estimate``)
        default to the shipped configuration's ``perception`` values."""
        shipped = default_config().perception
        rate = shipped.rate if rate is None else rate
        full_period = shipped.full_period if full_period is None else full_period
        frame = shipped.frame if frame is None else frame
        if frame not in PerceptionParams.FRAMES:
            raise ValueError(f"frame must be one of {PerceptionParams.FRAMES}, got {frame!r}")
        self.frame_tolerance = (
            shipped.frame_tolerance if frame_tolerance is None else frame_tolerance
        )
        #: the odometry frame: true and estimated base poses paired (None: the world frame)
        window = shipped.frame_window if frame_window is None else frame_window
        self.pairing = EstimatePairing(window) if frame == "odometry" else None
        self.remaps = 0  #: changes of the odometry frame's map
        if not (MIN_RATE <= rate <= MAX_RATE):
            raise ValueError(f"rate must be in [{MIN_RATE:g}, {MAX_RATE:g}] Hz, got {rate!r}")
        if not (0.0 <= full_period <= MAX_FULL_PERIOD):
            raise ValueError(
                f"full_period must be in [0, {MAX_FULL_PERIOD:g}] s, got {full_period!r}"
            )
        self.full_period = full_period
        self.seq = -1  # of the last obstacles message (snapshot or changes)
        self._last_full = -math.inf  # group time of the last full snapshot
        self.changes = 0  # change messages published
        self.node = node
        self.world = world
        self.period = 1.0 / rate
        self._clock = clock
        self._sleep = sleep
        self.published = 0
        self.requests = 0
        self._last_rejected_msg = -math.inf
        self._queryable = None
        self.payloads = payloads or SnapshotPayloads(world, SOURCE)

    def publish(self, t: float) -> None:
        """Both snapshots at t, from the kept encodings of unchanged objects
        (``perception_stub.payloads``: the same bytes as encoding the whole messages); with a
        ``full_period``, the obstacles as changes since the last publication, a full snapshot
        (numbered as the changes) once per period (docs/channels.md, "Changes of obstacle sets")."""
        node, pay = self.node, self.payloads
        node.publish_payload(msgs.KEY_WORLD_OBJECTS, pay.world_payload(t))
        if self.full_period <= 0.0:
            node.publish_payload(msgs.KEY_OBSTACLES, pay.obstacles_payload(t))
        elif self.seq < 0 or t - self._last_full >= self.full_period - 1e-9:
            self.seq += 1
            self._last_full = t
            node.publish_payload(msgs.KEY_OBSTACLES, pay.obstacles_payload(t, self.seq))
        else:
            self.seq += 1
            node.publish_payload(
                msgs.KEY_OBSTACLE_CHANGES, pay.changes_payload(t, self.seq, self.seq - 1)
            )
            self.changes += 1
        self.published += 1

    def _follow_estimate(self) -> bool:
        """The odometry frame: take the simulator's true base poses and the controller's estimates
        that arrived, and re-map the obstacles when the newest pairing moves a point within
        ``REACH`` of the robot by more than ``frame_tolerance`` (True: re-mapped)."""
        node, pairing = self.node, self.pairing
        for m in node.receive(self._truth_sub, msgs.KEY_TRUTH):
            pairing.add_truth(m["t"], m["base"]["pos"], m["base"]["quat"])
        for m in node.receive(self._estimate_sub, msgs.KEY_POSE_ESTIMATE):
            pairing.add_estimates(m["t_cycle"], m["base_pos_est"], m["base_quat_est"])
        if pairing.latest is None or not self.world.timeline.follow_frame(
            pairing.latest, self.frame_tolerance
        ):
            return False
        self.remaps += 1
        return True

    def _reject(self, err: MessageError, t: float) -> None:
        self.node.rejections.add(err, KEY_REQUEST)
        now = self._clock()
        if now - self._last_rejected_msg >= REJECTED_INTERVAL:
            self._last_rejected_msg = now
            err.channel = err.channel or KEY_REQUEST
            self.node.publish(
                msgs.sys_key("rejected", self.node.role),
                self.node.rejections.rejected_message(t, err),
            )

    def serve(self, t: float) -> bool:
        """Serve queued requests (<= MAX_REQUESTS_PER_POLL); True if one changed the snapshots."""
        changed = False
        for _ in range(MAX_REQUESTS_PER_POLL):
            query = self._queryable.try_recv()
            if query is None:
                break
            self.requests += 1
            with query:  # drops (finalizes) the query on exit, even when replying fails
                try:
                    req = parse_request(query.payload)
                except MessageError as err:
                    reply = Reply.refused("?", err, t)
                    self._reject(err, t)
                else:
                    reply, ch = self.world.handle(req, t)
                    changed |= ch
                    if not reply.ok:
                        self._reject(
                            MessageError(reply.reason or "bad_value", reply.detail, KEY_REQUEST), t
                        )
                try:
                    payload = encode_reply(reply)
                except MessageError as err:  # e.g. a list too long for one reply: say so instead
                    payload = encode_reply(Reply.refused(reply.op, err, t))
                try:
                    query.reply(KEY_REQUEST, payload)
                except Exception as exc:  # the asker may be gone; the request still took effect
                    log.warning("could not send the reply to a %s request: %s", reply.op, exc)
        return changed

    def run(self) -> None:
        """Publish and serve until the node's stop_requested."""
        import zenoh

        node = self.node
        self._queryable = node.session.declare_queryable(
            KEY_REQUEST, zenoh.handlers.RingChannel(REQUEST_QUEUE), complete=True
        )
        if self.pairing is not None:
            self._truth_sub = node.subscribe(msgs.KEY_TRUTH, 16)
            # the pose estimates, not the whole telemetry: a second subscriber of the 80 kB
            # telemetry batches starved the controller bridge's links (docs/perception.md)
            self._estimate_sub = node.subscribe(msgs.KEY_POSE_ESTIMATE, 64)
        try:
            t_prev = node.now()
            self.publish(t_prev)
            next_pub = self._clock() + self.period
            while not node.stop_requested:
                node.tick()
                t = node.now()
                changed = self.serve(t)
                if self.pairing is not None:
                    changed |= self._follow_estimate()
                if self.world.next_change(t_prev) <= t:
                    changed = True
                now = self._clock()
                if changed or now >= next_pub:
                    # at the publication rate only: it walks every object
                    self.world.housekeeping(t)
                    self.publish(t)
                    next_pub = (
                        now + self.period
                        if changed or now - next_pub > self.period
                        else next_pub + self.period
                    )
                t_prev = t
                wake = min(next_pub, now + POLL_PERIOD)
                change_in = self.world.next_change(t) - node.now()
                if change_in < POLL_PERIOD:
                    wake = min(wake, self._clock() + max(0.0, change_in) + _WAKE_MARGIN)
                self._sleep(max(0.0, wake - self._clock()))
        finally:
            try:
                self._queryable.undeclare()
            except Exception:  # the session may already be closing
                pass


# ---- command line --------------------------------------------------------------------------------


def _bounded(name: str, lo: float, hi: float):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"{name} must be in [{lo:g}, {hi:g}], got {text}")
        return v

    return parse


def _count(name: str, lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name} must be in [{lo}, {hi}], got {v}")
        return v

    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m perception_stub.main", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "--run-dir", type=Path, required=True, help="the group's run directory (zenoh sockets)"
    )
    p.add_argument(
        "--scenario",
        required=True,
        help=f"scenario file or built-in name ({', '.join(builtin_names())})",
    )
    p.add_argument(
        "--rate",
        type=_bounded("--rate", MIN_RATE, MAX_RATE),
        default=None,
        help=(
            f"publication rate in Hz, {MIN_RATE:g}-{MAX_RATE:g}; also on every change "
            "(default: the configuration's perception.rate)"
        ),
    )
    p.add_argument(
        "--full-period",
        type=_bounded("--full-period", 0.0, MAX_FULL_PERIOD),
        default=None,
        help=(
            "s between full obstacle snapshots; the publications in between send the changes "
            "(lola/env/obstacles/changes); 0: a full snapshot every time (default: "
            "perception.full_period)"
        ),
    )
    p.add_argument(
        "--latency",
        type=_bounded("--latency", 0.0, MAX_LATENCY),
        default=None,
        help=(
            "sensing latency in s: obstacles are reported "
            "as the world was this long ago (default: perception.latency)"
        ),
    )
    p.add_argument(
        "--noise",
        type=_bounded("--noise", 0.0, MAX_NOISE),
        default=None,
        help=(
            "std in m of the noise on SSV core points; radii "
            "grow by 3 std to stay conservative (default: perception.noise)"
        ),
    )
    p.add_argument(
        "--seed",
        type=_count("--seed", 0, 2**63 - 1),
        default=None,
        help="seed of the noise (default: perception.seed)",
    )
    p.add_argument(
        "--max-runtime",
        type=_count("--max-runtime", 0, 10_000),
        default=None,
        help="run-time objects and SSV obstacles held at once (default: the simulator's "
        "run-time slots, 4 x simulator.runtime_slots)",
    )
    from rt_core.config import add_config_argument

    add_config_argument(p)
    p.add_argument(
        "--start-timeout",
        type=_bounded("--start-timeout", 0.1, 3600.0),
        default=60.0,
        help="s to wait for the launcher's start message (default 60)",
    )
    from rt_core.group import add_session_arguments

    add_session_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Exit status: 0 stopped cleanly, 1 failed while running, 2 bad arguments or scenario."""
    args = build_parser().parse_args(argv)
    from rt_core.process_startup import start_process

    start_process("perception")
    from rt_core.config import ConfigError, resolve_config
    from rt_core.group import GroupNode
    from rt_core.zenoh_config import ZenohConfigError

    try:
        node = GroupNode(ROLE, args.run_dir, router=args.router, certs=args.certs)
    except ZenohConfigError as exc:
        print(f"perception: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # zenoh.ZError: e.g. the socket is held by another perception process
        print(f"perception: cannot join the group in {args.run_dir}: {exc}", file=sys.stderr)
        return 1
    try:
        node.status("starting")
        try:
            scenario = load_scenario(args.scenario)
            # the command line's options (named as the parameters) over the run's configuration
            names = [f.name for f in fields(PerceptionParams)]
            given = {k: getattr(args, k, None) for k in names if getattr(args, k, None) is not None}
            cfg = resolve_config(
                args.config, scenario.params, {"perception": given} if given else None
            )
            slots, sensing = cfg.simulator.runtime_slots, cfg.perception
            timeline = Timeline.from_scenario(
                scenario,
                latency=sensing.latency,
                noise_std=sensing.noise,
                seed=sensing.seed,
                velocity_window=sensing.velocity_window,
            )
            max_runtime = 4 * slots if args.max_runtime is None else args.max_runtime
            world = PerceptionWorld(timeline, max_runtime, pool_headroom=slots)
            world.check_messages()
            # the objects there at the start encoded before it (5,000: about 0.3 s)
            payloads = SnapshotPayloads(world, SOURCE)
            payloads.world_payload(0.0)
            payloads.obstacles_payload(0.0)
        except (ScenarioError, TimelineError, FitError, MessageError, ConfigError) as exc:
            print(f"perception: scenario {args.scenario}: {exc}", file=sys.stderr)
            node.close("failed", f"scenario {args.scenario}: {exc}")
            return 2
        node.status("ready", f"scenario {scenario.name}: {len(scenario.objects)} object(s)")
        start = node.wait_start(args.start_timeout)
        if start is None:
            if node.stop_requested:
                node.close("stopped", f"stopped before the start ({node.stop_reason})")
                return 0
            node.close("failed", f"no start message within {args.start_timeout:g} s")
            print(f"perception: no start message within {args.start_timeout:g} s", file=sys.stderr)
            return 1
        node.status("running")
        proc = PerceptionProcess(
            node,
            world,
            sensing.rate,
            payloads=payloads,
            full_period=sensing.full_period,
            frame=sensing.frame,
            frame_tolerance=sensing.frame_tolerance,
            frame_window=sensing.frame_window,
        )
        proc.run()
        node.status("stopping", node.stop_reason)
        log.info(
            "stopping (%s): %d publications (%d of obstacle changes), %d requests, %d rejected%s",
            node.stop_reason,
            proc.published,
            proc.changes,
            proc.requests,
            node.rejections.total,
            ""
            if proc.pairing is None
            else f", odometry frame re-mapped {proc.remaps} times ({proc.pairing.paired} pairings)",
        )
        node.close("stopped")
        return 0
    except Exception as exc:
        log.exception("perception failed")
        node.close("failed", f"{type(exc).__name__}: {exc}")
        return 1
    finally:
        node.close()  # a no-op after the close above; closes the session on any other way out


if __name__ == "__main__":
    sys.exit(main())
