"""Counting and logging rejected input per channel and reason (``Rejections``)."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from rt_core.messages.codec import decode, message
from rt_core.messages.errors import MessageError
from rt_core.messages.limits import MAX_DETAIL_LEN

log = logging.getLogger("rt_core.messages")


@dataclass
class Rejections:
    """Counts rejected input per channel and reason, and logs it without flooding the log.

    The first rejection of each (channel, reason) is logged at once; later ones at most once
    per ``log_interval`` seconds, with the number suppressed in between. Thread-safe: zenoh
    callbacks run on zenoh's threads.
    """

    process: str = ""
    log_interval: float = 1.0
    logger: logging.Logger = field(default=log)
    _counts: dict[str, dict[str, int]] = field(default_factory=dict, init=False)
    _last_log: dict[tuple[str, str], float] = field(default_factory=dict, init=False)
    _suppressed: dict[tuple[str, str], int] = field(default_factory=dict, init=False)
    _last: MessageError | None = field(default=None, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)

    def add(self, error: MessageError, channel: str | None = None) -> int:
        """Count one rejection; returns the total so far."""
        ch = channel or error.channel or "?"
        with self._lock:
            per = self._counts.setdefault(ch, {})
            per[error.reason] = per.get(error.reason, 0) + 1
            self._last = error
            k = (ch, error.reason)
            now = time.monotonic()
            last = self._last_log.get(k)
            if last is not None and now - last < self.log_interval:
                self._suppressed[k] = self._suppressed.get(k, 0) + 1
                return self._total_locked()
            self._last_log[k] = now
            more = self._suppressed.pop(k, 0)
            total = self._total_locked()
        extra = f" ({more} more since the last report)" if more else ""
        self.logger.warning(
            "%srejected input on %s: %s: %s%s",
            f"{self.process}: " if self.process else "",
            ch,
            error.reason,
            error.detail,
            extra,
        )
        return total

    def decode(self, payload: bytes | bytearray | memoryview, key: str) -> Any | None:
        """``decode(payload, key)``; a rejection is counted and logged, and None returned."""
        try:
            return decode(payload, key)
        except MessageError as err:
            self.add(err, key)
            return None

    def count(self, channel: str | None = None, reason: str | None = None) -> int:
        with self._lock:
            return sum(
                n
                for ch, per in self._counts.items()
                if channel in (None, ch)
                for r, n in per.items()
                if reason in (None, r)
            )

    def _total_locked(self) -> int:
        return sum(n for per in self._counts.values() for n in per.values())

    @property
    def total(self) -> int:
        with self._lock:
            return self._total_locked()

    @property
    def last(self) -> MessageError | None:
        return self._last

    def as_dict(self) -> dict[str, dict[str, int]]:
        """channel -> reason -> count, the form of the status message's ``rejected`` field."""
        with self._lock:
            return {ch: dict(per) for ch, per in self._counts.items()}

    def rejected_message(self, t: float, error: MessageError) -> dict:
        """The ``lola/sys/rejected/<process>`` message for ``error``."""
        return message(
            "rejected",
            t,
            process=self.process,
            channel=(error.channel or "?")[:256],
            reason=error.reason,
            detail=error.detail[:MAX_DETAIL_LEN],
            total=self.total,
        )
