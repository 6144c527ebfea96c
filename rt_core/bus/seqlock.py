"""A sequence-locked block (one writer, any number of readers) and the fences it needs.

Protocol::

    writer: seq += 1 (odd) ; fence ; copy payload ; fence ; seq += 1 (even)
    reader: s1 = seq ; fence ; copy payload ; fence ; s2 = seq ; retry if s1 odd or s1 != s2

Memory ordering. The writer's three stores must become visible in program order (store-store)
and the reader's three loads must be performed in program order (load-load).

- *Compiler*: each step above is a separate call from the interpreter into numpy's C code
  (``UINT64_setitem``/``getitem`` for the counter, a ``memmove`` for the payload) through
  function pointers; a C compiler cannot move memory accesses across such an opaque call, so the
  machine instructions are issued in program order. The counter is an aligned 8-byte word,
  accessed by one ``mov``/``ldr``/``str``: single-copy atomic on x86-64 and aarch64.
- *x86-64* (TSO): stores are not reordered with other stores and loads are not reordered with
  other loads, which is all a seqlock needs; no fence instruction is required.
- *aarch64* (weakly ordered): both reorderings happen, so every ``fence`` above is a real
  ``dmb ish`` issued by libatomic's ``atomic_thread_fence(memory_order_seq_cst)`` through ctypes.
  Without libatomic the bus refuses to open on a weakly ordered machine.

``LOLA_BUS_FENCE=always`` forces the libatomic fence on x86-64 too (the tests use it to exercise
that path); ``auto`` (default) picks as above.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import mmap
import os
import platform
from collections.abc import Callable

import numpy as np

from rt_core.bus.errors import BusError
from rt_core.bus.layout import CACHE_LINE

_TSO_MACHINES = {"x86_64", "amd64", "i386", "i686"}
_SEQ_CST = 5  # __ATOMIC_SEQ_CST


def _no_fence() -> None:
    """x86-64: TSO keeps store-store and load-load order; the opaque C calls keep the compiler's."""


def select_fence(mode: str | None = None) -> Callable[[], None]:
    """The fence for this machine and ``mode`` (default ``$LOLA_BUS_FENCE`` or ``auto``)."""
    mode = (mode or os.environ.get("LOLA_BUS_FENCE", "auto")).lower()
    if mode not in ("auto", "always"):
        raise BusError(f"LOLA_BUS_FENCE must be 'auto' or 'always', got {mode!r}")
    machine = platform.machine().lower()
    if mode == "auto" and machine in _TSO_MACHINES:
        return _no_fence
    name = ctypes.util.find_library("atomic") or "libatomic.so.1"
    try:
        fn = ctypes.CDLL(name).atomic_thread_fence
    except (OSError, AttributeError) as exc:
        raise BusError(
            f"machine {machine!r} is weakly ordered (or LOLA_BUS_FENCE=always) and libatomic's "
            f"atomic_thread_fence is not available ({exc}); install libatomic1"
        ) from None
    fn.argtypes = (ctypes.c_int,)
    fn.restype = None

    def fence() -> None:
        """Full barrier (dmb ish on aarch64, mfence on x86-64)."""
        fn(_SEQ_CST)

    return fence


class SeqlockBlock:
    """One sequence-locked block inside a buffer: an 8-byte seq word, then the payload at +64.

    Exactly one writer per block. ``seq`` is 0 before the first write, odd during a write and
    2 n after the n-th write.
    """

    def __init__(
        self,
        buf: memoryview | mmap.mmap,
        offset: int,
        dtype: np.dtype,
        fence: Callable[[], None] | None = None,
    ) -> None:
        if offset % CACHE_LINE:
            raise ValueError(f"block offset {offset} is not a multiple of {CACHE_LINE}")
        self.dtype = dtype
        self.nbytes = dtype.itemsize
        self._seq = np.ndarray((1,), dtype="<u8", buffer=buf, offset=offset)
        self._payload = np.ndarray(
            (dtype.itemsize,), dtype=np.uint8, buffer=buf, offset=offset + CACHE_LINE
        )
        self._fence = fence or select_fence()
        self._wseq = int(self._seq[0]) & ~1

    @property
    def seq(self) -> int:
        return int(self._seq[0])

    def write(self, src: np.ndarray) -> None:
        """Publish ``src`` (uint8 view of a record, ``nbytes`` long) under the sequence lock."""
        s = self._wseq
        self._seq[0] = s + 1
        self._fence()
        self._payload[:] = src
        self._fence()
        self._seq[0] = s + 2
        self._wseq = s + 2

    def read_into(self, dst: np.ndarray, max_retries: int = 1000) -> int:
        """Copy a consistent payload into ``dst`` (uint8, ``nbytes``); return the seq it was read
        at.

        Returns 0 when nothing was written yet and -1 when no consistent copy was obtained in
        ``max_retries`` attempts (the writer died mid-write or is preempted in its write window);
        ``dst`` may then hold a torn copy and must not be used.
        """
        seq, fence, payload = self._seq, self._fence, self._payload
        for attempt in range(max_retries):
            s1 = int(seq[0])
            if s1 & 1:
                if attempt > 32:
                    os.sched_yield()  # let a preempted writer on this CPU finish
                continue
            if s1 == 0:
                return 0
            fence()
            dst[:] = payload
            fence()
            if int(seq[0]) == s1:
                return s1
        return -1

    def release(self) -> None:
        """Drop the views on the buffer (needed before the mmap can be closed)."""
        self._seq = None  # type: ignore[assignment]
        self._payload = None  # type: ignore[assignment]
