"""Snapshots that repeat the last one of their source: decoded from it, not again.

Perception repeats ``lola/world/objects`` and ``lola/env/obstacles`` at 20 Hz, and a static
world's snapshot differs from its predecessor only in the message's ``t`` and, for obstacles, in
each item's ``stamp``: msgpack float64s (0xcb and eight bytes) after the keys ``t`` and ``stamp``.
``Repeats`` keeps, per channel and source, the last payload the fast path decoded and its result.
A payload of the same length whose bytes differ from it only within those floats (one vectorized
comparison) is the same snapshot at another time: its result is the kept one with the new ``t``
and stamps, each checked as the schema checks a time (finite, within its bounds). Anything else
(another length, a changed byte elsewhere, a bad time) is decoded in full. A 1,000-obstacle
snapshot then costs a receiver well under a millisecond instead of 3-8 ms (docs/world.md).

A snapshot is kept only when its ``stamp`` markers are exactly one per item (a marker's bytes
appearing by chance inside another value would make a window where none is: such a snapshot is
decoded in full every time), and ``t`` is looked for only in the head, right after the schema.
``codec.REPEATS`` switches it off (``lola bench messages`` times the full decoding).
"""

from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass

import numpy as np

from rt_core.messages.keys import KEY_OBSTACLES, KEY_WORLD_OBJECTS

_T = b"\xa1t\xcb"  #: fixstr "t", float64
_STAMP = re.compile(re.escape(b"\xa5stamp\xcb"))  #: fixstr "stamp", float64
_SOURCE = b"\xa6source"
#: the channels whose snapshots repeat, and whether their items carry stamps
CHANNELS = {KEY_WORLD_OBJECTS: None, KEY_OBSTACLES: "obstacles"}
TIME_BOUND = 1.0e10  #: s, |t| and |stamp| (the schemas' ``_time``)
#: an obstacle item's fields, in the schema's order; only standing ones (velocity None) repeat
_ITEM = ["id", "parts", "velocity", "stamp"]


@dataclass
class _Kept:
    payload: np.ndarray  # uint8 view of the payload
    result: dict
    windows: np.ndarray  # start of each float64's eight bytes: t first, then the stamps


def _source(payload: bytes, after: int) -> bytes | None:
    """The raw bytes of the ``source`` string, the field after ``t`` (None: not found)."""
    k = payload.find(_SOURCE, after, after + 16)
    if k < 0 or k + 8 > len(payload):
        return None
    head = payload[k + 7]
    if 0xA0 <= head <= 0xBF:
        return payload[k + 8 : k + 8 + (head & 0x1F)]
    if head == 0xD9:
        return payload[k + 9 : k + 9 + payload[k + 8]]
    return None


class Repeats:
    """The last fast-decoded snapshot per (channel, source) and its result."""

    def __init__(self) -> None:
        self._kept: dict[tuple[str, bytes], _Kept] = {}
        self._lock = threading.Lock()
        self.hits = 0

    @staticmethod
    def _where(payload: bytes) -> tuple[int, bytes] | None:
        """(where t's eight bytes start, the source's bytes), or None."""
        t = payload.find(_T, 0, 64)
        if t < 0:
            return None
        src = _source(payload, t + 11)
        return None if src is None else (t + 3, src)

    def lookup(self, key: str, payload: bytes) -> dict | None:
        """The decoded snapshot if ``payload`` repeats the kept one, else None."""
        if key not in CHANNELS:
            return None
        where = self._where(payload)
        if where is None:
            return None
        with self._lock:
            kept = self._kept.get((key, where[1]))
            if kept is None or len(payload) != len(kept.payload):
                return None
            now = np.frombuffer(payload, dtype=np.uint8)
            diff = np.flatnonzero(now != kept.payload)
            w = kept.windows
            if diff.size:
                k = np.searchsorted(w, diff, side="right") - 1
                if not bool(np.all((k >= 0) & (diff - w[np.maximum(k, 0)] < 8))):
                    return None
            times = now[w[:, None] + np.arange(8)].view(">f8").ravel().astype(float)
            if not (np.all(np.isfinite(times)) and np.all(np.abs(times) <= TIME_BOUND)):
                return None
            old = kept.result
            out = dict(old)
            out["t"] = float(times[0])
            field = CHANNELS[key]
            if field is not None:  # standing obstacle items: id, parts, stamp (``keep`` checked)
                out[field] = [
                    {"id": it["id"], "parts": it["parts"], "velocity": None, "stamp": s}
                    for it, s in zip(old[field], times[1:].tolist())
                ]
            else:
                out["objects"] = list(old["objects"])
            kept.payload, kept.result = now.copy(), out
            self.hits += 1
        return out

    def keep(self, key: str, payload: bytes, result: dict) -> None:
        """Keep a fully decoded snapshot of ``key`` as its source's last."""
        if key not in CHANNELS or type(result) is not dict:
            return
        where = self._where(payload)
        if where is None or not math.isfinite(result.get("t", math.nan)):
            return
        windows = [where[0]]
        field = CHANNELS[key]
        if field is not None:
            stamps = [m.end() for m in _STAMP.finditer(payload, where[0] + 8)]
            items = result[field]
            if len(stamps) != len(items) or any(
                list(it) != _ITEM or it["velocity"] is not None for it in items
            ):
                return  # a chance marker, or another item layout: decoded in full every time
            windows += stamps
        top = dict(result)  # the caller's own dict and list may change: not these
        list_field = field or "objects"
        top[list_field] = list(result[list_field])
        kept = _Kept(
            np.frombuffer(payload, dtype=np.uint8).copy(), top, np.asarray(windows, dtype=np.int64)
        )
        with self._lock:
            self._kept[(key, where[1])] = kept

    def clear(self) -> None:
        with self._lock:
            self._kept.clear()


#: the process's snapshots (``codec.decode``)
REPEATS = Repeats()
