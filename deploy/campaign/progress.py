"""The campaign's one-line progress display: scenes done, counts per class, elapsed and left.

Redrawn in place (carriage return) on stderr when it is a terminal; nothing at all when disabled
(``--json``, or stderr not a terminal: ``deploy.progress.wanted``), so that output holds only the
result.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from typing import TextIO

from deploy.campaign.classify import OUTCOMES
from deploy.progress import clock

SHORT = {
    "passed": "pass",
    "stopped_safely": "stop",
    "collided": "coll",
    "fell": "fell",
    "incomplete": "inc",
    "error": "err",
}


class Progress:
    def __init__(self, total: int, enabled: bool, stream: TextIO | None = None) -> None:
        self.total = total
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.done = 0
        self.counts: Counter[str] = Counter()
        self.t0 = time.monotonic()
        self._width = 0
        self.draw()

    def line(self) -> str:
        elapsed = time.monotonic() - self.t0
        left = elapsed / self.done * (self.total - self.done) if self.done else None
        counts = " ".join(f"{SHORT[k]} {self.counts[k]}" for k in OUTCOMES if self.counts[k])
        eta = f", ~{clock(left)} left" if left is not None and self.done < self.total else ""
        return f"campaign {self.done}/{self.total}  {counts or '-'}  {clock(elapsed)}{eta}"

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
