"""The actuator bus over zenoh, for a simulator on another host: the same two ends as over shared
memory.

``ZenohSimSide`` and ``ZenohControllerSide`` have the attributes and methods of
``sides.SimSide`` and ``sides.ControllerSide`` (``state``, ``command``, ``publish_state``,
``read_command``, ``wait_command``, ``read_state``, ``wait_state``, ``publish_command``, the
staleness counters, ``close``), so the controller and the simhost run unchanged on either bus.

Wire format: one msgpack map per record on ``lola/bus/<run_id>/state`` and
``lola/bus/<run_id>/command``::

    {"schema": "lola.bus/1", "block": "state" | "command", "layout": <64-bit layout hash>,
     "t": <sender's time.time(), s>, "rec": <the record's bytes, little-endian, C layout>}

The record travels as raw bytes of the same structured dtype as in shared memory (no per-field
encoding), and the receiver checks schema, block, layout hash and length, naming what differs.

Receiving: each side subscribes with a ``RingChannel`` (the newest few samples, older dropped)
and polls it with ``try_recv()``; no Python callback ever runs. ``read_*`` drains the ring and
keeps the newest record. ``wait_*`` polls every ``poll_s`` (zenoh has no wake-up file
descriptor); that is this transport's latency floor on top of the network.

Lost messages: before the first exchange both sides call ``wait_peer()`` (true once the peer's
subscriber is known, so nothing published afterwards is dropped for lack of a route). A
lockstep simhost that times out waiting for a command calls ``republish_state()``, which resends
the last state unchanged; the controller sees the same counter again, not a new state.

``state_age_ns`` only means something when both hosts' monotonic clocks agree (one host);
across hosts use ``state_stale``.
"""

from __future__ import annotations

import time
from typing import Any

import msgpack
import numpy as np
import zenoh

from rt_core.bus.errors import BusError, BusLayoutError
from rt_core.bus.layout import DEFAULT_LAYOUT, STATUS_LOCKSTEP, BusLayout
from rt_core.bus.segment import check_run_id
from rt_core.bus.sides import BlockReader, ControllerEndReads, SimEndReads, new_record

SCHEMA = "lola.bus/1"
KEY_PREFIX = "lola/bus"
DEFAULT_RING = 8
DEFAULT_POLL_S = 50e-6


def bus_keys(run_id: str) -> tuple[str, str]:
    """(state key, command key) of a run."""
    check_run_id(run_id)
    return f"{KEY_PREFIX}/{run_id}/state", f"{KEY_PREFIX}/{run_id}/command"


def encode_record(block: str, layout_hash: int, record_bytes: np.ndarray) -> bytes:
    """The msgpack message carrying one record (see the module docstring)."""
    return msgpack.packb(
        {
            "schema": SCHEMA,
            "block": block,
            "layout": layout_hash,
            "t": time.time(),
            "rec": record_bytes.tobytes(),
        },
        use_bin_type=True,
    )


def decode_record(payload: bytes, block: str, layout_hash: int, out: np.ndarray) -> None:
    """Check a message and copy its record into ``out`` (uint8, the record's size).

    Raises ``BusLayoutError`` naming what is wrong: not msgpack, not a map, wrong schema or
    block, another layout hash, a record of the wrong length.
    """
    n = out.size
    try:
        msg = msgpack.unpackb(
            payload,
            raw=False,
            max_bin_len=len(payload),
            max_str_len=64,
            max_array_len=0,
            max_map_len=8,
            max_ext_len=0,
            strict_map_key=True,
        )
    except Exception as exc:  # msgpack raises several types (ExtraData, ValueError, ...)
        raise BusLayoutError(
            f"{block} message is not valid msgpack of the bus ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(msg, dict):
        raise BusLayoutError(f"{block} message is a {type(msg).__name__}, not a map")
    if msg.get("schema") != SCHEMA:
        raise BusLayoutError(
            f"{block} message schema {msg.get('schema')!r}, this build reads {SCHEMA!r}"
        )
    if msg.get("block") != block:
        raise BusLayoutError(f"message for block {msg.get('block')!r} arrived on the {block} key")
    if msg.get("layout") != layout_hash:
        got = msg.get("layout")
        got_text = f"{got:#018x}" if isinstance(got, int) else repr(got)
        raise BusLayoutError(
            f"{block} message layout hash {got_text} differs from this build's "
            f"{layout_hash:#018x}: the two sides were built with different field lists or joint "
            "orders"
        )
    rec = msg.get("rec")
    if not isinstance(rec, bytes) or len(rec) != n:
        size = len(rec) if isinstance(rec, (bytes, str)) else type(rec).__name__
        raise BusLayoutError(f"{block} message record is {size} bytes, the layout's record is {n}")
    out[:] = np.frombuffer(rec, np.uint8)


class _Endpoint:
    """A zenoh session with one publisher (our block) and one ring-channel subscriber (the
    peer's)."""

    def __init__(
        self,
        run_id: str,
        config: zenoh.Config,
        out_block: str,
        in_block: str,
        layout: BusLayout,
        ring: int,
        poll_s: float,
    ) -> None:
        if not isinstance(ring, int) or ring < 1:
            raise ValueError(f"ring must be a positive int, got {ring!r}")
        if not (isinstance(poll_s, (int, float)) and 0 < poll_s <= 0.1):
            raise ValueError(f"poll_s must be in (0, 0.1] s, got {poll_s!r}")
        keys = dict(zip(("state", "command"), bus_keys(run_id)))
        self.layout = layout
        self._hash = layout.layout_hash
        self._out_block, self._in_block = out_block, in_block
        dtypes = {"state": layout.state_dtype, "command": layout.command_dtype}
        self._poll_s = poll_s
        self.session = zenoh.open(config)
        try:
            self._pub = self.session.declare_publisher(
                keys[out_block],
                congestion_control=zenoh.CongestionControl.DROP,
                express=True,
                priority=zenoh.Priority.REAL_TIME,
            )
            self._sub = self.session.declare_subscriber(
                keys[in_block], zenoh.handlers.RingChannel(ring)
            )
        except BaseException:
            self.session.close()
            raise
        self.out_record, self._out_bytes = new_record(dtypes[out_block])
        self._reader = BlockReader(self._fetch, dtypes[in_block])
        self._closed = False

    def _fetch(self, dst: np.ndarray) -> int:
        """Drain the ring; decode the newest sample into ``dst``. 1 if one arrived, 0 if none."""
        newest = None
        while (sample := self._sub.try_recv()) is not None:
            newest = sample
        if newest is None:
            return 0
        decode_record(newest.payload.to_bytes(), self._in_block, self._hash, dst)
        return 1

    def _send(self) -> None:
        self._pub.put(encode_record(self._out_block, self._hash, self._out_bytes))

    def _wait(self, ok: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        reader = self._reader
        while True:
            reader.refresh()
            if reader.counter and ok():
                reader.stale = 0
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                reader.stale += 1
                return False
            time.sleep(min(self._poll_s, remaining))

    def wait_peer(self, timeout_s: float = 10.0) -> bool:
        """Wait until the peer's subscriber to our block is known (then nothing we publish lacks a
        route)."""
        deadline = time.monotonic() + timeout_s
        while not self._pub.matching_status.matching:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.001)
        return True

    def close(self) -> None:
        """Undeclare the subscriber and publisher and close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._sub.undeclare()
            self._pub.undeclare()
        finally:
            self.session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ZenohSimSide(_Endpoint, SimEndReads):
    """The simhost's end over zenoh (see ``sides.SimSide``)."""

    def __init__(
        self,
        run_id: str,
        config: zenoh.Config,
        *,
        lockstep: bool = False,
        layout: BusLayout = DEFAULT_LAYOUT,
        ring: int = DEFAULT_RING,
        poll_s: float = DEFAULT_POLL_S,
    ) -> None:
        super().__init__(run_id, config, "state", "command", layout, ring, poll_s)
        self.lockstep = bool(lockstep) and "status" in layout.state_dtype.names
        self._counter = 0

    @property
    def state(self) -> np.ndarray:
        return self.out_record

    def publish_state(self, wake: bool = True) -> int:
        """Stamp (counter, publish_ns, STATUS_LOCKSTEP) and send ``state``; ``wake`` is implied."""
        self._counter += 1
        st = self.out_record
        st["counter"] = self._counter
        st["publish_ns"] = time.monotonic_ns()
        if self.lockstep:
            st["status"] |= STATUS_LOCKSTEP
        self._send()
        return self._counter

    def republish_state(self) -> None:
        """Resend the last published state unchanged (same counter), e.g. after a lost message."""
        if self._counter:
            self._send()

    def read_command(self) -> bool:
        return self._reader.read()

    def wait_command(self, answering: int | None = None, timeout_s: float = 0.1) -> bool:
        """As ``sides.SimSide.wait_command``: a command answering ``answering``, or any new one."""
        r = self._reader
        if answering is None:
            last = r.counter
            return self._wait(lambda: r.counter != last, timeout_s)
        return self._wait(lambda: int(r.record["state_counter"]) >= answering, timeout_s)


class ZenohControllerSide(_Endpoint, ControllerEndReads):
    """The controller's end over zenoh (see ``sides.ControllerSide``)."""

    def __init__(
        self,
        run_id: str,
        config: zenoh.Config,
        *,
        layout: BusLayout = DEFAULT_LAYOUT,
        ring: int = DEFAULT_RING,
        poll_s: float = DEFAULT_POLL_S,
    ) -> None:
        super().__init__(run_id, config, "command", "state", layout, ring, poll_s)
        self._counter = 0

    @property
    def command(self) -> np.ndarray:
        return self.out_record

    @property
    def lockstep(self) -> bool:
        """From the newest state's status word (the simhost sets STATUS_LOCKSTEP)."""
        st = self._reader.record
        return "status" in st.dtype.names and bool(int(st["status"]) & STATUS_LOCKSTEP)

    def state_age_ns(self) -> int:
        """Time since the simhost published the state in ``state``; meaningful on one host only."""
        return time.monotonic_ns() - int(self._reader.record["publish_ns"])

    def read_state(self) -> bool:
        return self._reader.read()

    def wait_state(self, newer_than: int | None = None, timeout_s: float = 0.1) -> bool:
        r = self._reader
        last = r.counter if newer_than is None else newer_than
        return self._wait(lambda: r.counter > last, timeout_s)

    def publish_command(self, wake: bool = True) -> int:
        """Stamp (counter, state_counter, heartbeat) and send ``command``; return the counter."""
        self._counter += 1
        c = self.out_record
        c["counter"] = self._counter
        c["state_counter"] = self._reader.counter
        c["heartbeat"] = time.monotonic_ns()
        self._send()
        return self._counter


__all__ = [
    "SCHEMA",
    "KEY_PREFIX",
    "bus_keys",
    "encode_record",
    "decode_record",
    "ZenohSimSide",
    "ZenohControllerSide",
    "BusError",
    "BusLayoutError",
]
