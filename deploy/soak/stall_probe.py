"""Whole-machine stalls: a probe thread off the loop's CPU, and the loop's misses put down to them.

On the project's 2-vCPU VM the host stops the whole machine now and then, for milliseconds to
over a hundred: every process freezes at once, the loop skips the cycles in between, and these
skipped cycles are most of a 10-minute soak's deadline misses (docs/reliability.md has the
figures). They say nothing about the loop, so ``lola soak`` tells them apart:

- ``StallProbe``: a thread pinned to the CPUs other than the loop's, at the lowest SCHED_FIFO
  priority where permitted, that sleeps 1 ms at a time and records every wake-up more than
  ``gap`` (4 ms) late, as wall-clock intervals. As a real-time thread it is woken within about
  0.1 ms whatever else its CPU runs, so a 4 ms gap on the other CPU at the time the loop missed
  is the whole machine stopping, not the loop (without real-time priority, other load on its CPU
  delays it too);
- ``attribute_misses``: the loop's misses (skipped cycles and wake-ups more than 1 ms late, as
  ``deploy.report.build`` counts them) that fall within a probe gap (group time, +- one period) and
  those that do not.

The probe can only under-count stalls (a stall shorter than ``gap`` is not seen), so the misses
"outside stalls" are an upper bound of what the loop itself missed.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from deploy.report.build import MISS_LATENCY

GAP_S = 0.004
PERIOD = 0.002


class StallProbe(threading.Thread):
    """Records wake-up gaps longer than ``gap`` seconds as (wall start, wall end) intervals."""

    def __init__(
        self, cpus: set[int] | None = None, gap: float = GAP_S, tick: float = 0.001
    ) -> None:
        super().__init__(name="stall-probe", daemon=True)
        self.cpus, self.gap, self.tick = cpus, gap, tick
        self.gaps: list[tuple[float, float]] = []
        self.realtime = False
        self._stop_event = threading.Event()

    def run(self) -> None:
        tid = threading.get_native_id()
        if self.cpus:
            try:
                os.sched_setaffinity(tid, self.cpus)
            except OSError:
                pass  # anywhere is still a probe, only a less certain one
        # the lowest real-time priority: other work on its CPU cannot delay it (a wake-up a ms)
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(1))
            self.realtime = True
        except (OSError, AttributeError):
            # a normal thread: under load its own wake-ups can look like stalls
            self.realtime = False
        last = time.monotonic()
        while not self._stop_event.is_set():
            time.sleep(self.tick)
            now = time.monotonic()
            if now - last > self.gap + self.tick:
                wall = time.time()
                self.gaps.append((wall - (now - last), wall))
            last = now

    def stop(self) -> list[tuple[float, float]]:
        self._stop_event.set()
        self.join(timeout=1.0)
        return list(self.gaps)


@dataclass
class MissAttribution:
    total: int
    in_stalls: int
    stalls_seen: int  # probe gaps that overlap the run
    stalls_with_misses: int
    longest_stall_s: float

    @property
    def outside(self) -> int:
        return self.total - self.in_stalls


def miss_times(t_cycle: np.ndarray, cycle: np.ndarray, wake_latency: np.ndarray) -> np.ndarray:
    """Group times of the loop's deadline misses: each skipped cycle (a gap in the cycle numbers)
    and each wake-up later than MISS_LATENCY."""
    t_cycle, cycle, wake = (np.asarray(a, dtype=float) for a in (t_cycle, cycle, wake_latency))
    out = [t_cycle[wake > MISS_LATENCY]]
    if cycle.size > 1:
        gap = np.diff(cycle) - 1
        for i in np.flatnonzero(gap > 0):
            out.append(t_cycle[i] + PERIOD * np.arange(1, int(gap[i]) + 1))
    return np.sort(np.concatenate(out)) if out else np.zeros(0)


def attribute_misses(
    misses: np.ndarray,
    gaps_wall: list[tuple[float, float]],
    t0_wall: float,
    run_span: tuple[float, float] | None = None,
) -> MissAttribution:
    """Split the misses (group times) into those within a probe gap (wall times, group time 0 at
    ``t0_wall``; widened by one period each side) and the rest. ``run_span`` (group times of the
    loop's first and last cycle) leaves out the gaps before and after the loop ran."""
    misses = np.asarray(misses, dtype=float)
    spans = [(a - t0_wall - PERIOD, b - t0_wall + PERIOD) for a, b in gaps_wall]
    if run_span is not None:
        spans = [(a, b) for a, b in spans if b >= run_span[0] and a <= run_span[1]]
    inside = np.zeros(misses.size, dtype=bool)
    with_misses = 0
    for a, b in spans:
        hit = (misses >= a) & (misses <= b)
        with_misses += bool(hit.any())
        inside |= hit
    longest = max((b - a - 2 * PERIOD for a, b in spans), default=0.0)
    return MissAttribution(
        int(misses.size), int(inside.sum()), len(spans), with_misses, float(longest)
    )
