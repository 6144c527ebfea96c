"""Membership of the process group: the life cycle every process follows, on its own zenoh session.

Life cycle (``lola/sys/status/<role>`` carries each state change):

    starting -> ready -> running -> stopping -> stopped        (or failed, with a detail)

1. a process opens its session (one-host configuration in the run directory), sets itself up
   and reports ``ready``;
2. the launcher, once every process is ready, publishes ``lola/sys/start`` with ``t0_wall``, the
   wall-clock time of group time 0 (repeated until all report running); each process waits for it
   (``wait_start``) and reports ``running``;
3. it runs until ``stop_requested``: a ``lola/sys/stop`` message, SIGTERM or SIGINT;
4. it reports ``stopping``, cleans up, reports ``stopped`` with its rejected-input counts, and
   closes its session (a zenoh session left open hangs the interpreter at exit).

A heartbeat (``lola/sys/heartbeat/<role>``) goes out about once a second (``tick``).

Subscriptions use ring-channel handlers polled with ``try_recv()``: no Python callback runs in a
process's hard loop, and a slow reader loses the oldest messages, never blocks a writer.
"""

from __future__ import annotations

import logging
import os
import signal
import time
from pathlib import Path
from typing import Any

import zenoh

from deploy.zenoh_config import one_host_config
from rt_core import messages as msgs

log = logging.getLogger("lola.group")


class GroupNode:
    def __init__(self, role: str, run_dir: str | Path, *, listen: bool | None = None) -> None:
        self.role = role
        self.run_dir = Path(run_dir)
        self.session = zenoh.open(one_host_config(self.run_dir, role, listen=listen))
        self.rejections = msgs.Rejections(process=role)
        self.stop_requested = False
        self.stop_reason = ""
        self.t0_wall: float | None = None
        self._hb_seq = 0
        self._hb_next = 0.0
        self._publishers: dict[str, Any] = {}
        self._sys = self.subscribe(msgs.KEY_START, 8)
        self._stop = self.subscribe(msgs.KEY_STOP, 8)
        self._closed = False
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)

    # -- plumbing -------------------------------------------------------------------------------
    def _on_signal(self, signum: int, _frame: object) -> None:
        self.stop_requested = True
        self.stop_reason = self.stop_reason or f"signal {signal.Signals(signum).name}"

    def subscribe(self, key: str, size: int = 64):
        """A subscriber with a ring channel of ``size`` samples; poll it with ``try_recv()``."""
        return self.session.declare_subscriber(key, zenoh.handlers.RingChannel(size))

    def publish(self, key: str, msg: dict) -> None:
        """Validate, encode and put ``msg`` on ``key`` (one declared publisher per key)."""
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key)
        pub.put(msgs.encode(msg, key))

    def receive(self, sub, key: str) -> list:
        """Every pending sample of ``sub`` decoded; malformed ones are counted and logged, not returned."""
        out = []
        while True:
            sample = sub.try_recv()
            if sample is None:
                return out
            decoded = self.rejections.decode(sample.payload.to_bytes(), str(sample.key_expr) or key)
            if decoded is not None:
                out.append(decoded)

    def now(self) -> float:
        """Group time (s since t0_wall; before the start: negative or 0)."""
        return time.time() - self.t0_wall if self.t0_wall is not None else 0.0

    def status(self, state: str, detail: str = "") -> None:
        body: dict[str, Any] = {"process": self.role, "state": state}
        if detail:
            body["detail"] = detail[: msgs.MAX_DETAIL_LEN]
        if state in ("stopped", "failed"):
            body["rejected"] = self.rejections.as_dict()
        key = msgs.sys_key("status", self.role)
        self.publish(key, msgs.message("status", self.now(), **body))

    def tick(self) -> None:
        """Heartbeat about once a second, and watch for a stop message; call it often."""
        now = time.monotonic()
        if now >= self._hb_next:
            self._hb_next = now + 1.0
            self._hb_seq += 1
            key = msgs.sys_key("heartbeat", self.role)
            self.publish(key, msgs.message("heartbeat", self.now(), process=self.role, pid=os.getpid(), seq=self._hb_seq))
        for m in self.receive(self._stop, msgs.KEY_STOP):
            self.stop_requested = True
            self.stop_reason = self.stop_reason or m.get("reason", "stop message")

    def wait_start(self, timeout_s: float = 60.0) -> dict | None:
        """Block until the launcher's start message (or a stop); returns it, None on stop/timeout."""
        deadline = time.monotonic() + timeout_s
        while not self.stop_requested and time.monotonic() < deadline:
            for m in self.receive(self._sys, msgs.KEY_START):
                self.t0_wall = float(m["t0_wall"])
                return m
            self.tick()
            time.sleep(0.005)
        return None

    def close(self, state: str = "stopped", detail: str = "") -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.status(state, detail)
            time.sleep(0.05)  # let the last status leave before the session goes
        finally:
            self.session.close()


def run_dir_arg(parser) -> None:
    parser.add_argument("--run-dir", type=Path, required=True, help="the group's run directory (zenoh sockets)")
