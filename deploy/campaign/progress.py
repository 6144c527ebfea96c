"""The campaign's one-line progress display: scenes done, counts per class, elapsed and left.

Redrawn in place (carriage return) on a terminal; nothing at all when disabled (``--json``, or
stdout not a terminal), so piped output holds only the result.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from typing import TextIO

from deploy.campaign.classify import OUTCOMES

SHORT = {
    "passed": "pass",
    "stopped_safely": "stop",
    "collided": "coll",
    "fell": "fell",
    "incomplete": "inc",
    "error": "err",
}


def _clock(s: float) -> str:
    s = int(round(s))
    return (
        f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )


class Progress:
    def __init__(self, total: int, enabled: bool, stream: TextIO | None = None) -> None:
        self.total = total
        self.enabled = enabled
        self.stream = stream or sys.stdout
        self.done = 0
        self.counts: Counter[str] = Counter()
        self.t0 = time.monotonic()
        self._width = 0
        self.draw()

    def line(self) -> str:
        elapsed = time.monotonic() - self.t0
        left = elapsed / self.done * (self.total - self.done) if self.done else None
        counts = " ".join(f"{SHORT[k]} {self.counts[k]}" for k in OUTCOMES if self.counts[k])
        eta = f", ~{_clock(left)} left" if left is not None and self.done < self.total else ""
        return f"campaign {self.done}/{self.total}  {counts or '-'}  {_clock(elapsed)}{eta}"

    def draw(self) -> None:
        if not self.enabled:
            return
        text = self.line()
        pad = max(0, self._width - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._width = len(text)

    def update(self, outcome: str) -> None:
        self.done += 1
        self.counts[outcome] += 1
        self.draw()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
