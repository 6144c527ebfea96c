"""Real-time process setup and the controller's periodic loop with per-cycle instrumentation.

``configure_realtime(cpu, priority)`` applies, each where permitted, SCHED_FIFO, CPU pinning,
``mlockall(MCL_CURRENT | MCL_FUTURE)``, a frozen and disabled garbage collector and a
no-idle-states request for the loop's CPU only (its ``pm_qos_resume_latency_us`` set to ``n/a``;
unpinned: a 0 us ``/dev/cpu_dma_latency`` request, held open for as long as the settings live);
whatever is not permitted is reported with a warning and the process carries on without it.

``PeriodicLoop`` runs a cycle function on an absolute deadline grid ``D_k = t0 + k P``:

1. sleep (``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)``) until ``D_k - spin``, then spin on
   ``time.monotonic_ns()`` until ``D_k`` (the sleep absorbs most of the period, the spin the
   kernel's wake-up jitter; spin / P is the CPU the loop burns idle, 15 % for 300 us of 2 ms);
2. call ``cycle_fn(cycle)``; the function marks the end of each named stage with
   ``cycle.mark("ik")`` (the time since the previous mark, or the cycle's start, is that stage's);
3. record wake latency ``w_k - D_k``, compute time ``e_k - w_k`` and stage times into
   preallocated ring buffers (no allocation per cycle).

Overrun policy: if a cycle ends at ``e_k >= D_k + P`` the deadlines it covered are *missed*:
``m = floor((e_k - D_k) / P)`` of them. They are counted (``deadline_misses``, per cycle in the
ring), not run back to back to catch up: the next deadline is realigned to the first grid point
after ``e_k``, ``D_{k+1} = D_k + (m + 1) P``, keeping the grid's phase. A cycle that only wakes
late (preempted while asleep) runs at once and counts the same way when it ends past ``D_k + P``.

The bare loop (``cycle_fn=None``) has the same scheduling with no work: the machine's floor.
Summaries (``LoopStats``) give p50 / p99 / p999 / max of the wake latency, the compute time, each
stage, the period between wakes and the spin time, over the cycles still in the ring; the cycle
and miss counts are totals.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import math
import os
import resource
import struct
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: stage names of the controller cycle (the cycle function may declare others)
DEFAULT_STAGES: tuple[str, ...] = ("bus_read", "estimation", "rca", "ik", "bus_write", "publish")
DEFAULT_SPIN_S = 300e-6
DEFAULT_CAPACITY = 1 << 16  # cycles kept in the ring buffers (131 s at 2 ms)

_MCL_CURRENT, _MCL_FUTURE = 1, 2
_CLOCK_MONOTONIC, _TIMER_ABSTIME = 1, 1
_DMA_LATENCY = "/dev/cpu_dma_latency"
_CPU_RESUME_LATENCY = "/sys/devices/system/cpu/cpu{cpu}/power/pm_qos_resume_latency_us"
_NO_IDLE = "n/a"  # written there: the CPU polls when idle, it never halts (0 means no constraint)
_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30

# ---------------------------------------------------------------------------------------------
# real-time configuration
# ---------------------------------------------------------------------------------------------

_libc: ctypes.CDLL | None
try:
    _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
except OSError:  # pragma: no cover - every Linux has a libc
    _libc = None


@dataclass
class RealtimeSettings:
    """What ``configure_realtime`` applied (and what it could not), plus how to undo it."""

    policy: str = "SCHED_OTHER"
    priority: int = 0
    cpus: tuple[int, ...] = ()
    mlockall: bool = False
    gc_frozen: bool = False
    dma_latency_us: int | None = None  # the value held in /dev/cpu_dma_latency, None if not held
    idle_poll_cpu: int | None = None  # the CPU whose idle states are off (it polls), None if none
    timer_slack_ns: int | None = None  # prctl(PR_SET_TIMERSLACK) applied, None if not
    warnings: list[str] = field(default_factory=list)
    _dma_fd: int | None = field(default=None, repr=False)
    _prev_affinity: set[int] | None = field(default=None, repr=False)
    _prev_sched: tuple[int, int] | None = field(default=None, repr=False)
    _gc_was_enabled: bool = field(default=True, repr=False)
    _prev_slack_ns: int | None = field(default=None, repr=False)
    _prev_resume_latency: str | None = field(default=None, repr=False)

    @property
    def fifo(self) -> bool:
        return self.policy == "SCHED_FIFO"

    def as_dict(self) -> dict[str, Any]:
        return {
            "policy": self.policy,
            "priority": self.priority,
            "cpus": list(self.cpus),
            "mlockall": self.mlockall,
            "gc_frozen": self.gc_frozen,
            "dma_latency_us": self.dma_latency_us,
            "idle_poll_cpu": self.idle_poll_cpu,
            "timer_slack_ns": self.timer_slack_ns,
            "warnings": list(self.warnings),
        }

    def restore(self) -> None:
        """Undo what was applied: scheduler, affinity, memory lock, gc, the DMA latency request."""
        if self._prev_sched is not None:
            policy, prio = self._prev_sched
            try:
                os.sched_setscheduler(0, policy, os.sched_param(prio))
            except OSError:
                pass
            self._prev_sched = None
        if self._prev_affinity is not None:
            try:
                os.sched_setaffinity(0, self._prev_affinity)
            except OSError:
                pass
            self._prev_affinity = None
        if self.mlockall and _libc is not None:
            _libc.munlockall()
            self.mlockall = False
        if self.gc_frozen:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self.gc_frozen = False
        if self._prev_slack_ns is not None and _libc is not None:
            _libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(self._prev_slack_ns), 0, 0, 0)
            self._prev_slack_ns = self.timer_slack_ns = None
        if self._dma_fd is not None:
            os.close(self._dma_fd)
            self._dma_fd = None
            self.dma_latency_us = None
        if self.idle_poll_cpu is not None and self._prev_resume_latency is not None:
            set_cpu_resume_latency(self.idle_poll_cpu, self._prev_resume_latency)
            self.idle_poll_cpu = self._prev_resume_latency = None
        self.policy, self.priority = "SCHED_OTHER", 0


def _warn(settings: RealtimeSettings, text: str) -> None:
    settings.warnings.append(text)
    warnings.warn(text, RuntimeWarning, stacklevel=3)


def cpu_resume_latency(cpu: int) -> str | None:
    """The CPU's idle-state constraint as sysfs shows it ('0': none, 'n/a': no idle states, or
    a latency in us); None where the file is missing or unreadable."""
    try:
        with open(_CPU_RESUME_LATENCY.format(cpu=cpu)) as f:
            return f.read().strip()
    except OSError:
        return None


def set_cpu_resume_latency(cpu: int, value: str) -> str | None:
    """Write the CPU's idle-state constraint; returns None on success, else the reason."""
    try:
        with open(_CPU_RESUME_LATENCY.format(cpu=cpu), "w") as f:
            f.write(value)
        return None
    except OSError as exc:
        return exc.strerror or str(exc)


def _keep_cpu_out_of_idle(s: RealtimeSettings, cpu: int) -> bool:
    """Turn the pinned CPU's idle states off (it polls when the loop sleeps); True on success.

    Why per CPU and not ``/dev/cpu_dma_latency``: on a virtual machine the host preempts a vCPU
    that is busy, and a polling vCPU always looks busy; with every CPU polling the host must take
    one of them, often the loop's (measured: docs/architecture.md, "The hard loop")."""
    prev = cpu_resume_latency(cpu)
    if prev is None:
        return False
    err = set_cpu_resume_latency(cpu, _NO_IDLE)
    if err is not None:
        _warn(
            s,
            f"{_CPU_RESUME_LATENCY.format(cpu=cpu)} not writable ({err}): "
            f"the loop's CPU may enter idle states while the loop sleeps",
        )
        return True  # reported; no global request instead (it would make every CPU poll)
    s._prev_resume_latency, s.idle_poll_cpu = prev, cpu
    return True


def configure_realtime(
    cpu: int | None,
    priority: int,
    *,
    lock_memory: bool = True,
    freeze_gc: bool = True,
    dma_latency: bool = True,
) -> RealtimeSettings:
    """Make this process real-time where permitted; return what was applied.

    - ``priority`` in 1..99 requests SCHED_FIFO at that priority (``os.sched_setscheduler``,
      with SCHED_RESET_ON_FORK so that children start unprivileged); 0 keeps the normal
      scheduler (the comparison case);
    - ``cpu`` pins the process to that CPU (``os.sched_setaffinity``); None leaves it free;
    - ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page faults on the loop's memory later;
    - ``gc.freeze()`` then ``gc.disable()``: no collector pauses in the loop (a periodic loop that
      allocates little does not need it; call ``gc.collect()`` outside the hard loop if needed);
    - no idle states on the loop's CPU (whose exit latency would add to every wake-up, and
      whose halt lets a VM host take the vCPU): pinned, that CPU's ``pm_qos_resume_latency_us``
      is set to ``n/a`` (restored by ``restore``; the launcher restores it after a kill -9);
      unpinned, or where that file does not exist, ``/dev/cpu_dma_latency`` is opened and
      written with 0 (kept open, for every CPU);
    - timer slack 1 ns (``prctl(PR_SET_TIMERSLACK)``): a SCHED_OTHER thread's timers otherwise
      fire up to 50 us late by design (SCHED_FIFO threads have none); this matters for the
      fallback, whose sleep must end before the spin window does.

    Not permitted (no CAP_SYS_NICE / RLIMIT_RTPRIO, memlock limit, no access to the device) gives
    a RuntimeWarning, an entry in ``warnings`` and the normal behaviour for that item.
    """
    if isinstance(priority, bool) or not isinstance(priority, int):
        raise TypeError(f"priority must be an int, got {priority!r}")
    hi = os.sched_get_priority_max(os.SCHED_FIFO)
    if not 0 <= priority <= hi:
        raise ValueError(
            f"priority must be 0 (no SCHED_FIFO) or 1..{hi} (SCHED_FIFO), got {priority}"
        )
    allowed = os.sched_getaffinity(0)
    if cpu is not None:
        if isinstance(cpu, bool) or not isinstance(cpu, int):
            raise TypeError(f"cpu must be an int or None, got {cpu!r}")
        if cpu not in allowed:
            raise ValueError(f"cpu {cpu} is not one this process may run on: {sorted(allowed)}")
    s = RealtimeSettings()
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            s._prev_affinity = allowed
        except OSError as exc:
            _warn(
                s,
                f"CPU pinning to {cpu} not permitted "
                f"({exc.strerror}); running on {sorted(allowed)}",
            )
    s.cpus = tuple(sorted(os.sched_getaffinity(0)))
    if priority > 0:
        prev = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        try:
            # SCHED_RESET_ON_FORK: helper processes this one starts begin under SCHED_OTHER
            # instead of inheriting a real-time priority they were not designed for
            os.sched_setscheduler(
                0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority)
            )
            s._prev_sched = prev
            s.policy, s.priority = "SCHED_FIFO", priority
        except OSError as exc:
            _warn(
                s,
                f"SCHED_FIFO priority {priority} not permitted ({exc.strerror}): needs root, "
                f"CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority}; running under SCHED_OTHER",
            )
    if lock_memory:
        if _libc is None:
            _warn(s, "mlockall unavailable (no libc); memory may page-fault")
        elif _libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            _warn(
                s,
                f"mlockall(MCL_CURRENT|MCL_FUTURE) failed ({os.strerror(err)}): raise "
                "RLIMIT_MEMLOCK (ulimit -l) or grant CAP_IPC_LOCK; memory may page-fault",
            )
        else:
            s.mlockall = True
    if freeze_gc:
        s._gc_was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        s.gc_frozen = True
    if _libc is not None:
        prev_slack = _libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if prev_slack >= 0 and _libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(1), 0, 0, 0) == 0:
            s._prev_slack_ns, s.timer_slack_ns = prev_slack, 1
    if dma_latency and not (cpu is not None and s.cpus == (cpu,) and _keep_cpu_out_of_idle(s, cpu)):
        try:
            fd = os.open(_DMA_LATENCY, os.O_WRONLY | os.O_CLOEXEC)
        except OSError as exc:
            _warn(
                s,
                f"{_DMA_LATENCY} not writable ({exc.strerror}): deep CPU idle states stay allowed",
            )
        else:
            try:
                os.write(fd, struct.pack("<i", 0))
                s._dma_fd, s.dma_latency_us = fd, 0
            except OSError as exc:
                os.close(fd)
                _warn(s, f"writing 0 to {_DMA_LATENCY} failed ({exc.strerror})")
    return s


# ---------------------------------------------------------------------------------------------
# absolute sleep
# ---------------------------------------------------------------------------------------------


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def make_sleep_until() -> Callable[[int], None]:
    """``sleep_until(t_ns)``: sleep until CLOCK_MONOTONIC reaches ``t_ns``
    (the clock of time.monotonic_ns).

    Uses ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` through ctypes (which releases the
    GIL), retried on EINTR with the same absolute deadline; falls back to ``time.sleep``.
    """
    fn = getattr(_libc, "clock_nanosleep", None) if _libc is not None else None
    if fn is None:  # pragma: no cover - glibc and musl have it

        def sleep_until_fallback(t_ns: int) -> None:
            dt = t_ns - time.monotonic_ns()
            if dt > 0:
                time.sleep(dt * 1e-9)

        return sleep_until_fallback
    fn.argtypes = (ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p)
    fn.restype = ctypes.c_int
    ts = _Timespec()
    ref = ctypes.byref(ts)
    eintr = 4

    def sleep_until(t_ns: int) -> None:
        ts.tv_sec, ts.tv_nsec = divmod(t_ns, 1_000_000_000)
        while fn(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ref, None) == eintr:
            pass

    return sleep_until


# ---------------------------------------------------------------------------------------------
# statistics
# ---------------------------------------------------------------------------------------------

PCT_KEYS = ("p50", "p99", "p999", "max")


def percentiles_us(values_ns: np.ndarray) -> dict[str, float]:
    """{"p50", "p99", "p999", "max"} of nanosecond values, in microseconds (NaN when empty)."""
    if values_ns.size == 0:
        return {k: math.nan for k in PCT_KEYS}
    p = np.percentile(values_ns, [50.0, 99.0, 99.9]) * 1e-3
    return {
        "p50": float(p[0]),
        "p99": float(p[1]),
        "p999": float(p[2]),
        "max": float(values_ns.max()) * 1e-3,
    }


@dataclass
class LoopStats:
    """Summary of a loop run; ``as_dict`` gives the report's ``controller`` section and more."""

    cycles: int
    deadline_misses: int
    overruns: int  # cycles that ended past the next deadline
    period_s: float
    spin_s: float
    elapsed_s: float
    window: int  # cycles in the ring (the percentiles' sample)
    wake_latency_us: dict[str, float]
    compute_us: dict[str, float]
    period_us: dict[str, float]
    spin_us: dict[str, float]
    stage_us: dict[str, dict[str, float]]
    spin_fraction: float  # CPU time spent spinning / elapsed

    def as_dict(self) -> dict[str, Any]:
        return {
            "cycles": self.cycles,
            "deadline_misses": self.deadline_misses,
            "overruns": self.overruns,
            "period_s": self.period_s,
            "spin_s": self.spin_s,
            "elapsed_s": self.elapsed_s,
            "window": self.window,
            "wake_latency_us": self.wake_latency_us,
            "compute_us": self.compute_us,
            "period_us": self.period_us,
            "spin_us": self.spin_us,
            "stage_us": self.stage_us,
            "spin_fraction": self.spin_fraction,
        }


# ---------------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------------


class Cycle:
    """Handed to the cycle function each cycle: its index and deadline, and ``mark(stage)``."""

    __slots__ = ("index", "deadline_ns", "wake_ns", "_clock", "_stage_index", "_row", "_last")

    def __init__(
        self, clock: Callable[[], int], stage_index: dict[str, int], row: np.ndarray
    ) -> None:
        self.index = 0
        self.deadline_ns = 0
        self.wake_ns = 0
        self._clock = clock
        self._stage_index = stage_index
        self._row = row
        self._last = 0

    def mark(self, stage: str) -> None:
        """End of ``stage``: the time since the previous mark (or the cycle's start) goes to it."""
        now = self._clock()
        try:
            self._row[self._stage_index[stage]] += now - self._last
        except KeyError:
            raise KeyError(
                f"unknown stage {stage!r}; the loop declares {list(self._stage_index)}"
            ) from None
        self._last = now

    def split(self, stage: str, parts: Sequence[tuple[str, float]]) -> None:
        """End of ``stage``, whose time is partly accounted to the sub-stages ``parts`` ((stage,
        seconds) measured inside it): ``stage`` gets the rest."""
        now = self._clock()
        idx, row = self._stage_index, self._row
        inner = 0
        for name, sec in parts:
            ns = int(sec * 1e9)
            row[idx[name]] += ns
            inner += ns
        row[idx[stage]] += now - self._last - inner
        self._last = now


CycleFn = Callable[[Cycle], Any]


class PeriodicLoop:
    """Absolute-deadline periodic loop: sleep, spin, run, record; see the module docstring."""

    def __init__(
        self,
        period_s: float,
        *,
        stages: Sequence[str] = DEFAULT_STAGES,
        spin_s: float = DEFAULT_SPIN_S,
        capacity: int = DEFAULT_CAPACITY,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep_until: Callable[[int], None] | None = None,
    ) -> None:
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a positive number of seconds, got {period_s!r}")
        if not (isinstance(spin_s, (int, float)) and 0 <= spin_s < period_s):
            raise ValueError(f"spin_s must be in [0, period_s = {period_s}), got {spin_s!r}")
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be a positive int, got {capacity!r}")
        stages = tuple(stages)
        if len(set(stages)) != len(stages) or not all(isinstance(s, str) and s for s in stages):
            raise ValueError(f"stage names must be distinct non-empty strings, got {list(stages)}")
        self.period_ns = int(round(period_s * 1e9))
        self.spin_ns = int(round(spin_s * 1e9))
        self.stages = stages
        self.capacity = capacity
        self._clock = clock
        self._sleep_until = sleep_until or make_sleep_until()
        self.deadline_ns = np.zeros(capacity, np.int64)
        self.wake_ns = np.zeros(capacity, np.int64)
        self.end_ns = np.zeros(capacity, np.int64)
        self.spin_ns_ring = np.zeros(capacity, np.int64)
        self.missed = np.zeros(capacity, np.int32)
        self.stage_ns = np.zeros((capacity, max(1, len(stages))), np.int64)
        for a in (
            self.deadline_ns,
            self.wake_ns,
            self.end_ns,
            self.spin_ns_ring,
            self.missed,
            self.stage_ns,
        ):
            # touch every page now: np.zeros maps lazily, first writes in the loop would fault
            a.fill(0)
        self._stage_index = {s: i for i, s in enumerate(stages)}
        self.cycles = 0
        self.deadline_misses = 0
        self.overruns = 0
        self.start_ns = 0
        self.stop_ns = 0
        self._stop = False

    def stop(self) -> None:
        """Ask the loop to return after the current cycle (safe from a signal handler)."""
        self._stop = True

    def run(
        self,
        cycle_fn: CycleFn | None,
        *,
        cycles: int | None = None,
        duration_s: float | None = None,
        start_ns: int | None = None,
    ) -> LoopStats:
        """Run until ``cycles`` cycles, ``duration_s`` seconds or ``stop()``; return the summary.

        ``start_ns`` is the first deadline (CLOCK_MONOTONIC ns); default: one period from now.
        ``cycle_fn=None`` is the bare loop.
        """
        if cycles is not None and (
            isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 0
        ):
            raise ValueError(f"cycles must be a non-negative int, got {cycles!r}")
        if duration_s is not None and not (
            isinstance(duration_s, (int, float)) and duration_s >= 0
        ):
            raise ValueError(
                f"duration_s must be a non-negative number of seconds, got {duration_s!r}"
            )
        clock, sleep_until = self._clock, self._sleep_until
        P, spin, cap = self.period_ns, self.spin_ns, self.capacity
        deadline_a, wake_a, end_a, spin_a, missed_a, stage_a = (
            self.deadline_ns,
            self.wake_ns,
            self.end_ns,
            self.spin_ns_ring,
            self.missed,
            self.stage_ns,
        )
        ctx = Cycle(clock, self._stage_index, stage_a[0])
        now = clock()
        D = now + P if start_ns is None else int(start_ns)
        self.start_ns = D
        end_by = None if duration_s is None else D + int(duration_s * 1e9)
        limit = self.cycles + cycles if cycles is not None else None
        self._stop = False
        while not self._stop:
            if limit is not None and self.cycles >= limit:
                break
            if end_by is not None and D >= end_by:
                break
            wake_target = D - spin
            if clock() < wake_target:
                sleep_until(wake_target)
            slept = clock()
            now = slept
            while now < D:
                now = clock()
            i = self.cycles % cap
            row = stage_a[i]
            row[:] = 0
            ctx.index, ctx.deadline_ns, ctx.wake_ns = self.cycles, D, now
            ctx._row, ctx._last = row, now
            if cycle_fn is not None:
                cycle_fn(ctx)
            end = clock()
            deadline_a[i], wake_a[i], end_a[i], spin_a[i] = D, now, end, now - slept
            missed = (end - D) // P if end >= D + P else 0
            missed_a[i] = missed
            if missed:
                self.deadline_misses += missed
                self.overruns += 1
            D += (missed + 1) * P
            self.cycles += 1
        self.stop_ns = clock()
        return self.stats()

    # -- summaries ----------------------------------------------------------------------------
    def _window(self) -> np.ndarray:
        """Ring indices of the cycles still recorded, oldest first."""
        n = min(self.cycles, self.capacity)
        first = self.cycles - n
        return (np.arange(first, self.cycles) % self.capacity) if n else np.zeros(0, np.int64)

    def stats(self) -> LoopStats:
        idx = self._window()
        wake, deadline, end = self.wake_ns[idx], self.deadline_ns[idx], self.end_ns[idx]
        spin = self.spin_ns_ring[idx]
        elapsed = max(1, self.stop_ns - self.start_ns)
        return LoopStats(
            cycles=self.cycles,
            deadline_misses=self.deadline_misses,
            overruns=self.overruns,
            period_s=self.period_ns * 1e-9,
            spin_s=self.spin_ns * 1e-9,
            elapsed_s=elapsed * 1e-9,
            window=idx.size,
            wake_latency_us=percentiles_us(wake - deadline),
            compute_us=percentiles_us(end - wake),
            period_us=percentiles_us(np.diff(wake)),
            spin_us=percentiles_us(spin),
            stage_us={s: percentiles_us(self.stage_ns[idx, j]) for j, s in enumerate(self.stages)},
            spin_fraction=float(spin.sum()) / elapsed if idx.size else 0.0,
        )


# ---------------------------------------------------------------------------------------------
# one measurement: set up, run, restore
# ---------------------------------------------------------------------------------------------


def _steal_ticks(cpus: Sequence[int]) -> int:
    """Sum of the steal column of /proc/stat for ``cpus`` (clock ticks), -1 if unreadable."""
    try:
        with open("/proc/stat") as f:
            rows = {ln.split()[0]: ln.split() for ln in f if ln.startswith("cpu")}
        return sum(int(rows[f"cpu{c}"][8]) for c in cpus)
    except (OSError, KeyError, IndexError, ValueError):
        return -1


@dataclass
class LoopReport:
    """A measured loop: its statistics, the real-time settings it ran under, and who took the CPU.

    ``preemptions`` counts involuntary context switches of this process during the run (the
    guest kernel gave the CPU to someone else); ``voluntary_switches`` is about one per cycle (the
    sleep). ``steal_ms`` is the hypervisor's steal time on the loop's CPUs, as far as the guest
    is told; a stall that shows in neither was the host's or the hardware's.
    """

    stats: LoopStats
    realtime: dict[str, Any]
    preemptions: int = 0
    voluntary_switches: int = 0
    steal_ms: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return {
            "realtime": self.realtime,
            **self.stats.as_dict(),
            "preemptions": self.preemptions,
            "voluntary_switches": self.voluntary_switches,
            "steal_ms": self.steal_ms,
        }


def measure_loop(
    cycle_fn: CycleFn | None,
    period_s: float,
    duration_s: float,
    *,
    stages: Sequence[str] = DEFAULT_STAGES,
    spin_s: float = DEFAULT_SPIN_S,
    cpu: int | None = None,
    priority: int = 0,
    lock_memory: bool = True,
    warmup_cycles: int = 50,
) -> LoopReport:
    """Run ``cycle_fn`` (None: the bare loop) every ``period_s`` for ``duration_s`` and summarise.

    Applies ``configure_realtime(cpu, priority)`` for the measurement and restores the process
    afterwards. ``warmup_cycles`` run first (same settings) and are not counted, so first-call
    costs (imports, caches) do not show up as the worst case.
    """
    settings = configure_realtime(cpu, priority, lock_memory=lock_memory)
    try:
        if warmup_cycles:
            PeriodicLoop(period_s, stages=stages, spin_s=spin_s, capacity=warmup_cycles).run(
                cycle_fn, cycles=warmup_cycles
            )
        cap = max(16, int(duration_s / period_s) + 16)
        loop = PeriodicLoop(period_s, stages=stages, spin_s=spin_s, capacity=cap)
        cpus = settings.cpus or tuple(sorted(os.sched_getaffinity(0)))
        ru0, steal0 = resource.getrusage(resource.RUSAGE_SELF), _steal_ticks(cpus)
        stats = loop.run(cycle_fn, duration_s=duration_s)
        ru1, steal1 = resource.getrusage(resource.RUSAGE_SELF), _steal_ticks(cpus)
        tick = os.sysconf("SC_CLK_TCK")
        return LoopReport(
            stats=stats,
            realtime=settings.as_dict(),
            preemptions=ru1.ru_nivcsw - ru0.ru_nivcsw,
            voluntary_switches=ru1.ru_nvcsw - ru0.ru_nvcsw,
            steal_ms=(steal1 - steal0) * 1e3 / tick if steal0 >= 0 and steal1 >= 0 else math.nan,
        )
    finally:
        settings.restore()
