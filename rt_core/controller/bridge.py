"""The controller's bridge process: everything zenoh of the controller, so the hard loop has none.

    python -m rt_core.controller.bridge --run-dir D --read-fd R --write-fd W

The controller process (``main.py``) starts it with the two pipes of ``pipe_link.py``. It opens
the controller's group session (role ``controller``), decodes and validates plans and obstacle
snapshots (their union over sources: ``rt_core.world.obstacle_union``) and sends the loop only
changes (``("plan", ...)``, ``("obstacles", changed, removed)``, ``("obstacle_age", ...)``), and
publishes what the loop sends (status, plan requests, telemetry and its pose estimates,
rejections). It heartbeats only
while the loop is heard from (a frame within ``LOOP_SILENT_S``), ignores SIGINT and SIGTERM, and
ends when the loop closes its pipe, after publishing the loop's final status ("failed" if there
was none). The frames: docs/architecture.md, "The hard loop"."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time
from pathlib import Path

from rt_core import messages as msgs
from rt_core.controller.pipe_link import BridgeEnd
from rt_core.group import GroupNode
from rt_core.model.ssv_model import ssvs_key
from rt_core.process_startup import GcPolicy, start_process
from rt_core.walking.step_plan import StepPlan
from rt_core.world.obstacle_union import obstacle_union

log = logging.getLogger("lola.controller.bridge")
LOOP_SILENT_S = 1.0  # s without a frame from the loop: no more heartbeats
POLL_S = 0.002  # s, longest wait for the loop's frames per turn
#: the bridge's nice value: above the simulator, perception and recorder (nice 0) for CPU time,
#: because the plans the loop waits for are decoded here; still a normal (not real-time) process
BRIDGE_NICE = -10


class ObstacleDiff:
    """The changes between the obstacle sets sent so far and a new snapshot."""

    def __init__(self) -> None:
        self.sent: dict[str, tuple] = {}
        self._seen: dict[str, object] = {}  # id -> the SSVs last compared (a repeat's are these)

    def update(self, obstacles: dict[str, list]) -> tuple[dict[str, list], list[str]]:
        changed = {}
        seen = self._seen
        for oid, ssvs in obstacles.items():
            if seen.get(oid) is ssvs:  # the very tuple of a repeated snapshot: unchanged
                continue
            seen[oid] = ssvs
            k = ssvs_key(ssvs)
            if self.sent.get(oid) != k:
                changed[oid] = ssvs
                self.sent[oid] = k
        removed = [oid for oid in self.sent if oid not in obstacles]
        for oid in removed:
            del self.sent[oid]
            seen.pop(oid, None)
        return changed, removed

    def apply(self, put: dict[str, list], gone: list[str]) -> tuple[dict[str, list], list[str]]:
        """The same for an update that says what differs (``Update.changed``, ``removed``): only
        those ids are looked at, O(changed) instead of the whole set."""
        changed = {}
        for oid, ssvs in put.items():
            self._seen[oid] = ssvs
            k = ssvs_key(ssvs)
            if self.sent.get(oid) != k:
                changed[oid] = ssvs
                self.sent[oid] = k
        removed = [oid for oid in gone if self.sent.pop(oid, None) is not None]
        for oid in gone:
            self._seen.pop(oid, None)
        return changed, removed


class Bridge:
    def __init__(self, node: GroupNode, end: BridgeEnd) -> None:
        self.node = node
        self.end = end
        self.plan_sub = node.subscribe(msgs.KEY_PLAN_STEP, 16)
        # snapshots and changes in one queue, in the order each source sent them (a change read
        # before the snapshot it builds on would look like a gap); changes come 20 a second
        self.obstacle_sub = node.subscribe(msgs.KEY_OBSTACLES_ALL, 16)
        self.start_sub = node.subscribe(msgs.KEY_START, 8)
        self.stop_sub = node.subscribe(msgs.KEY_STOP, 8)
        self.diff = ObstacleDiff()
        self.union = obstacle_union()  # each source's newest snapshot; their union goes to the loop
        self.stale_sent = False  # the loop was last told: the obstacles are stale
        self.started = False
        self.stop_sent = False
        self.final: tuple[str, str] | None = None
        self.heard = time.monotonic()
        self._hb_next = 0.0
        self._hb_seq = 0

    def run(self) -> int:
        node, end = self.node, self.end
        while not end.peer_gone:
            for frame in end.receive(POLL_S):
                self.heard = time.monotonic()
                self._from_loop(frame)
            if end.peer_gone:
                break
            self._heartbeat()
            self._sys()
            self._plans()
            self._obstacles()
            self._obstacle_age()
        state, detail = self.final or (
            "failed",
            "the controller loop ended without a final status (killed?)",
        )
        node.close(state, detail)
        return 0 if self.final is not None else 1

    # -- loop -> group ----------------------------------------------------------------------------
    def _from_loop(self, frame: tuple) -> None:
        kind = frame[0]
        node = self.node
        if kind == "status":
            node.status(frame[1], frame[2])
        elif kind == "request":
            node.publish(msgs.KEY_PLAN_REQUEST, frame[1])
        elif kind == "telemetry":
            tel = frame[1]
            node.session.put(msgs.KEY_TELEMETRY, msgs.encode(tel, None, check=False))
            if tel.get("base_pos_est") is not None and tel.get("base_quat_est") is not None:
                pose = msgs.message(
                    "pose_estimate",
                    tel["t"],
                    **{k: tel[k] for k in ("t_cycle", "base_pos_est", "base_quat_est")},
                )
                node.session.put(msgs.KEY_POSE_ESTIMATE, msgs.encode(pose, None, check=False))
        elif kind == "close":
            self.final = (frame[1], frame[2])
        elif kind == "rejected":
            reason = frame[2] if frame[2] in msgs.REASONS else "invalid"
            node.rejections.add(msgs.MessageError(reason, str(frame[3]), frame[1]), frame[1])
        elif kind != "alive":
            log.warning("unknown frame from the controller loop: %r", kind)

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now >= self._hb_next and now - self.heard <= LOOP_SILENT_S:
            self._hb_next = now + 1.0
            self._hb_seq += 1
            node = self.node
            node.publish(
                msgs.sys_key("heartbeat", node.role),
                msgs.message(
                    "heartbeat", node.now(), process=node.role, pid=os.getppid(), seq=self._hb_seq
                ),
            )

    # -- group -> loop ----------------------------------------------------------------------------
    def _sys(self) -> None:
        node, end = self.node, self.end
        if not self.started:
            for m in node.receive(self.start_sub, msgs.KEY_START):
                node.t0_wall = float(m["t0_wall"])
                self.started = True
                end.send(("start", m))
                break
        if not self.stop_sent:
            for m in node.receive(self.stop_sub, msgs.KEY_STOP):
                self.stop_sent = True
                end.send(("stop", m.get("reason", "stop message")))
                break

    def _plans(self) -> None:
        while (sample := self.plan_sub.try_recv()) is not None:
            plan = self.node.rejections.decode(sample.payload.to_bytes(), msgs.KEY_PLAN_STEP)
            if isinstance(plan, StepPlan):
                self.end.send(("plan", time.monotonic(), plan))

    def _obstacles(self) -> None:
        """Every snapshot and change message offered to the union (each source's newest snapshot
        counts: a later one of the same source replaces it); the loop gets the union's changes."""
        rejections, now = self.node.rejections, self.node.now()
        while (s := self.obstacle_sub.try_recv()) is not None:
            key = str(s.key_expr)
            msg = rejections.decode(s.payload.to_bytes(), key)
            if msg is not None and (err := self.union.offer(msg, now)) is not None:
                rejections.add(err, err.channel or key)
        update = self.union.update(now, items=False)
        if update is None:
            return
        for err in update.conflicts:
            rejections.add(err, msgs.KEY_OBSTACLES)
        if update.changed is not None:  # made by change messages alone: O(changed)
            changed, removed = self.diff.apply(update.changed, update.removed)
        else:
            changed, removed = self.diff.update(update.items)
        if changed or removed:
            self.end.send(("obstacles", changed, removed))

    def _obstacle_age(self) -> None:
        """Tell the loop when its obstacles turn stale, and when they are fresh again."""
        if not self.started:
            return
        now = self.node.now()
        stale = self.union.stale(now)
        if stale != self.stale_sent:
            self.stale_sent = stale
            self.end.send(("obstacle_age", stale, self.union.age(now), self.union.latest))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bridge", description=__doc__.splitlines()[0])
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--read-fd", type=int, required=True)
    p.add_argument("--write-fd", type=int, required=True)
    args = p.parse_args(argv)
    # plans pass through here: under load, a fair share of a busy CPU made them 15 ms late (nice),
    # and no full collection of the start-up heap may delay one (frozen)
    startup = start_process("controller-bridge", gc_policy=GcPolicy.FROZEN, nice=BRIDGE_NICE)
    end = BridgeEnd(args.read_fd, args.write_fd)
    node = GroupNode("controller", args.run_dir)
    for sig in (signal.SIGINT, signal.SIGTERM):  # the loop decides when the controller ends
        signal.signal(sig, signal.SIG_IGN)
    try:
        bridge = Bridge(node, end)
        startup.heap_built()
        return bridge.run()
    except Exception as exc:  # noqa: BLE001 - reported, then the loop sees the pipe close
        log.exception("bridge failed")
        node.close("failed", f"controller bridge: {type(exc).__name__}: {exc}")
        return 1
    finally:
        end.close()


if __name__ == "__main__":
    sys.exit(main())
