"""The progress line of long commands (``lola launch``, ``soak``, ``campaign``, ``fuzz``).

One line on stderr, redrawn in place (carriage return) at most ``MIN_INTERVAL`` apart, and cleared
when the work ends, so that what follows (the report) starts on a clean line. Shown only where a
person watches: stderr is a terminal and the command is not in ``--json`` mode; ``--progress`` /
``--no-progress`` force it either way. Stdout never carries it, so piped output holds only the
result.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import TextIO

MIN_INTERVAL = 0.2  # s between two redraws


def add_progress_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="a progress line on stderr (default: when stderr is a terminal and not --json)",
    )


def wanted(args: argparse.Namespace, stream: TextIO | None = None) -> bool:
    """Whether to show progress for these arguments (``--progress``, ``--json``) on ``stream``."""
    forced = getattr(args, "progress", None)
    if forced is not None:
        return bool(forced)
    if getattr(args, "json", False):
        return False
    stream = stream or sys.stderr
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # closed or not a file
        return False


def clock(s: float) -> str:
    """``m:ss`` or ``h:mm:ss``."""
    s = int(round(s))
    return (
        f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )


class ProgressLine:
    """A line redrawn in place on ``stream`` (stderr); nothing at all when not ``enabled``."""

    def __init__(self, enabled: bool, stream: TextIO | None = None) -> None:
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.t0 = time.monotonic()
        self._last = -MIN_INTERVAL
        self._width = 0

    @property
    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def show(self, text: str, force: bool = False) -> None:
        """Draw ``text`` unless the last draw was less than ``MIN_INTERVAL`` ago."""
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < MIN_INTERVAL:
            return
        self._last = now
        pad = max(0, self._width - len(text))
        try:
            self.stream.write("\r" + text + " " * pad)
            self.stream.flush()
        except (OSError, ValueError):  # the terminal went away: stop drawing
            self.enabled = False
        self._width = len(text)

    def close(self, keep: bool = False) -> None:
        """End the line: kept (a newline after it) or cleared."""
        if not self.enabled or not self._width:
            return
        try:
            self.stream.write("\n" if keep else "\r" + " " * self._width + "\r")
            self.stream.flush()
        except (OSError, ValueError):
            pass
        self._width = 0


def run_text(
    name: str,
    t: float,
    duration: float,
    steps: int,
    steps_planned: int,
    wall: float,
    misses: int | None = None,
) -> str:
    """The progress of a run: simulation time, steps walked, misses (realtime) or speed."""
    text = f"{name}  t {t:5.1f}/{duration:.1f} s  steps {steps}/{steps_planned}"
    if misses is not None:
        text += f"  misses {misses}"
    elif wall > 0.5:
        text += f"  {t / wall:.1f}x real time"
    return text + f"  {clock(wall)}"
