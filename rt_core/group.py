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

Where the session goes (``session_config``): by default the one-host configuration in the run
directory. With a router endpoint (``router=`` or the environment variable ``LOLA_ROUTER``,
comma-separated) the process is a client of that router instead; with a certificate directory as
well (``certs=`` or ``LOLA_CERTS``, made by ``lola certs``) the client uses mutual TLS with the
role's certificate (``secure_client_config``; the router's access control then grants what the
role may do). The environment variables reach every process of a group, also those whose command
line has no ``--router``/``--certs`` options (``lola launch --router ... --certs ...`` sets them
for its children); an explicit argument wins over the environment.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from rt_core import messages as msgs
from rt_core.zenoh_config import (
    ZenohConfigError,
    client_config,
    one_host_config,
    secure_client_config,
)

log = logging.getLogger("lola.group")

#: environment variables that move a process's session from the run directory to a router
ENV_ROUTER = "LOLA_ROUTER"  # router endpoint(s), comma-separated, e.g. tls/10.0.0.5:7447
ENV_CERTS = "LOLA_CERTS"  # certificate directory (lola certs): mutual TLS as the process's role


def router_endpoints(router: str | Sequence[str] | None = None) -> list[str]:
    """The router endpoints given, else those of ``LOLA_ROUTER`` (comma-separated); [] for none."""
    if router is None:
        router = os.environ.get(ENV_ROUTER, "")
    if isinstance(router, str):
        router = router.split(",")
    return [r.strip() for r in router if r and r.strip()]


def session_config(
    role: str,
    run_dir: str | Path,
    *,
    listen: bool | None = None,
    router: str | Sequence[str] | None = None,
    certs: str | Path | None = None,
) -> zenoh.Config:
    """The zenoh configuration of ``role``: one host (run directory), a router, or a TLS router.

    ``router`` and ``certs`` default to ``LOLA_ROUTER`` and ``LOLA_CERTS``. Refused
    (``ZenohConfigError``): certificates without a router (they name no endpoint), and a ``tls/``
    router without certificates (mutual TLS needs the role's certificate).
    """
    endpoints = router_endpoints(router)
    if certs is None:
        certs = os.environ.get(ENV_CERTS) or None
    if not endpoints:
        if certs is not None:
            raise ZenohConfigError(
                f"a certificate directory ({certs}) needs a "
                f"router endpoint (--router or {ENV_ROUTER})"
            )
        return one_host_config(Path(run_dir), role, listen=listen)
    if certs is not None:
        return secure_client_config(endpoints, certs, role)
    if any(ep.startswith("tls/") for ep in endpoints):
        raise ZenohConfigError(
            f"router {', '.join(endpoints)}: a tls/ endpoint needs a certificate directory "
            f"(--certs or {ENV_CERTS})"
        )
    return client_config(endpoints)


def add_session_arguments(parser: argparse.ArgumentParser) -> None:
    """``--router`` and ``--certs`` for a process's command line (defaults: the environment)."""
    parser.add_argument(
        "--router",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"a multi-host group: the router's endpoint, e.g. tls/10.0.0.5:7447 (repeatable; "
        f"default ${ENV_ROUTER}); without it the group is on this host (run directory)",
    )
    parser.add_argument(
        "--certs",
        type=Path,
        default=None,
        metavar="DIR",
        help=f"certificate directory of 'lola certs' for mutual TLS with the router "
        f"(default ${ENV_CERTS})",
    )


class GroupNode:
    def __init__(
        self,
        role: str,
        run_dir: str | Path,
        *,
        listen: bool | None = None,
        router: str | Sequence[str] | None = None,
        certs: str | Path | None = None,
    ) -> None:
        self.role = role
        self.run_dir = Path(run_dir)
        self.session = zenoh.open(
            session_config(role, self.run_dir, listen=listen, router=router, certs=certs)
        )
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

    def publish_payload(self, key: str, payload: bytes) -> None:
        """Put a payload already encoded and checked (``messages.encode_items``) on ``key``."""
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key)
        pub.put(payload)

    def receive(self, sub, key: str) -> list:
        """Every pending sample of ``sub`` decoded; malformed ones are counted, logged, left out."""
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
            self.publish(
                key,
                msgs.message(
                    "heartbeat", self.now(), process=self.role, pid=os.getpid(), seq=self._hb_seq
                ),
            )
        for m in self.receive(self._stop, msgs.KEY_STOP):
            self.stop_requested = True
            self.stop_reason = self.stop_reason or m.get("reason", "stop message")

    def wait_start(self, timeout_s: float = 60.0) -> dict | None:
        """Wait for the launcher's start message and return it; None on a stop or timeout."""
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
    parser.add_argument(
        "--run-dir", type=Path, required=True, help="the group's run directory (zenoh sockets)"
    )
