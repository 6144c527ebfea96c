"""One start-up for every process of the group: logging, BLAS threads, the heap kept, CPU
placement and the garbage collector's policy (the hard loop's own real-time settings are
``rt_loop``'s).

``start_process(name, ...)`` at the top of a process's ``main``; ``heap_built()`` on what it
returns once the process has built what it keeps for its lifetime.

Garbage collection: CPython's full (generation 2) collection scans every tracked object. After
start-up a process holds tens of thousands of them (modules, models, lookup tables) that live as
long as it does, so a full collection costs tens of milliseconds at a moment set by allocation
counts. ``freeze_startup_heap()`` collects once and moves everything alive to the permanent
generation (``gc.freeze``): later collections scan only what the process made since, and
reference counting still frees frozen objects that become unreachable (only cycles among them
are never collected, and start-up objects do not become garbage). The policies:

- ``GcPolicy.AUTOMATIC``: CPython's default (perception, the recorder; the controller, whose loop
  freezes and disables the collector itself, ``rt_loop.configure_realtime``);
- ``GcPolicy.FROZEN``: the start-up heap frozen (the simhost, the controller's bridge);
- ``GcPolicy.COLLECT_WHEN_IDLE``: frozen, and automatic collection off; the process collects at
  moments it chooses (``collect_when_idle()``: the planner, after each answered request).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import enum
import gc
import logging
import os
from collections.abc import Iterable

log = logging.getLogger("lola.startup")

#: BLAS thread pools off: on two cores a pool thread only competes with the hard loop, and a BLAS
#: call split across threads makes the caller wait for the slowest of them
SINGLE_THREAD_BLAS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # mallopt parameters (malloc.h)


def keep_heap() -> bool:
    """Tell glibc's malloc never to give memory back to the kernel: no trimming of the heap's
    top (``M_TRIM_THRESHOLD`` at its maximum) and no mapping of its own for a large block
    (``M_MMAP_MAX`` 0), whatever the environment asked for. A group process allocates and frees
    the same sizes every cycle or message; memory given back is faulted in again at the next
    allocation, and under the loop's ``mlockall(MCL_FUTURE)`` locked synchronously. Inherited
    ``MALLOC_TRIM_THRESHOLD_=65536`` (dask's LocalCluster puts it into its parent's environment)
    made the 2 ms loop miss 40 and 854 of 4,400 deadlines where it missed 3-10 (docs/speed.md,
    "The heap"). True if glibc took both settings."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    return bool(mallopt(_M_TRIM_THRESHOLD, 2**31 - 1)) and bool(mallopt(_M_MMAP_MAX, 0))


class GcPolicy(enum.Enum):
    AUTOMATIC = "automatic"
    FROZEN = "frozen"
    COLLECT_WHEN_IDLE = "collect when idle"


def limit_blas_threads() -> None:
    """One BLAS thread, unless the environment says otherwise. BLAS reads these when numpy loads
    it: this process is limited only if this runs before numpy is imported (the launcher sets them
    for every child, ``SINGLE_THREAD_BLAS``); the processes it starts are limited either way."""
    for var, value in SINGLE_THREAD_BLAS.items():
        os.environ.setdefault(var, value)


def freeze_startup_heap() -> int:
    """Collect, then freeze what is alive; returns the number of objects frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def collect_when_idle() -> int:
    """A full collection at a moment the caller chose; returns the number of objects freed."""
    return gc.collect()


class ProcessStartup:
    """What ``start_process`` set up; ``heap_built()`` applies the collector policy."""

    def __init__(self, name: str, gc_policy: GcPolicy) -> None:
        self.name = name
        self.gc_policy = gc_policy

    def heap_built(self) -> None:
        """The process has built what it keeps: freeze it (FROZEN, COLLECT_WHEN_IDLE) and turn
        automatic collection off (COLLECT_WHEN_IDLE)."""
        if self.gc_policy is GcPolicy.AUTOMATIC:
            return
        freeze_startup_heap()
        if self.gc_policy is GcPolicy.COLLECT_WHEN_IDLE:
            gc.disable()


def start_process(
    name: str,
    *,
    gc_policy: GcPolicy = GcPolicy.AUTOMATIC,
    cpus: Iterable[int] | None = None,
    nice: int | None = None,
) -> ProcessStartup:
    """Set up a group process: BLAS threads (``limit_blas_threads``), the heap kept
    (``keep_heap``), log lines
    ``<time> <name> <level> <message>`` at INFO, the CPUs it runs on (None: as inherited; the
    launcher keeps every process but the controller off the loop's CPU) and its nice value (None:
    as inherited). Failing to pin or to renice is a warning, not an error."""
    limit_blas_threads()
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(message)s")
    if not keep_heap():
        log.warning("the %s's malloc may give memory back (no glibc mallopt)", name)
    if cpus is not None:
        cpus = set(cpus)
        try:
            os.sched_setaffinity(0, cpus)
        except OSError as exc:
            log.warning("cannot pin the %s to CPUs %s: %s", name, sorted(cpus), exc)
    if nice is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
        except OSError as exc:
            log.warning("the %s keeps its nice value (wanted %d): %s", name, nice, exc)
    return ProcessStartup(name, gc_policy)
