"""The actuator bus: a POSIX shared-memory segment between the controller and the simhost.

This is the robot's hardware interface. One segment (a file in ``/dev/shm``, which is what
``shm_open`` creates on Linux) holds a versioned header and two blocks, each guarded by its own
sequence lock and each written by exactly one process:

- the **state block**, written by the simhost every 2 ms (sensor data, ``STATE_FIELDS``);
- the **command block**, written by the controller (joint targets, ``COMMAND_FIELDS``).

Segment layout (byte offsets; all little-endian)::

    0                    header (HEADER_DTYPE, padded to HEADER_SIZE = 256)
    256                  state block:   seq (u64) | pad to 64 | payload (state dtype) | pad to 64
    256 + state_size     command block: seq (u64) | pad to 64 | payload (command dtype) | pad to 64

The layout is defined from field lists (name, dtype, shape) and is self-describing: the header
carries a magic, a layout version and a 64-bit hash of the field names, dtypes, shapes, offsets
and the joint order; the side that attaches checks all of them and refuses a segment that
differs, naming what differs.

Sequence lock (one writer per block)::

    writer: seq += 1 (odd) ; fence ; copy payload ; fence ; seq += 1 (even)
    reader: s1 = seq ; fence ; copy payload ; fence ; s2 = seq ; retry if s1 odd or s1 != s2

Memory ordering. The protocol needs the writer's three stores to become visible in program
order (store-store) and the reader's three loads to be performed in program order (load-load).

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

Wake-up: two named FIFOs next to the segment (``<segment>.to-ctrl``, ``<segment>.to-sim``). A
writer publishes, then writes one byte to its peer's FIFO (non-blocking; a full FIFO is ignored,
the data is in the block); a waiting reader polls the FIFO, drains it and re-reads the block until
the counter it waits for has arrived, so spurious or coalesced wake-ups are harmless. Both ends
open the FIFO ``O_RDWR | O_NONBLOCK`` (Linux never blocks such an open), so start order does not
matter.

Use:

- *lockstep*: the simhost publishes state k, waits for a command whose ``state_counter`` is k
  (``SimSide.wait_command(answering=k)``), steps, publishes k+1; the controller waits for a state
  newer than the last one it answered (``ControllerSide.wait_state(newer_than=k)``);
- *free-running*: the simhost steps on its own clock and publishes; the controller reads the newest
  state on its own timer (``read_state()``) and watches ``state_stale`` (consecutive reads that
  saw no new state) and ``state_age_ns()``, so its watchdog can act.

Creation and cleanup: the creating side (normally the simhost) builds the segment under a
temporary name and hard-links it into place, so an attaching side never sees a half-written
header. A segment left by a killed run (its creator, identified by pid and process start time,
is gone) is detected, reported with a warning and replaced; a live one is refused. The creator
unlinks the segment and the FIFOs on ``close()``, at interpreter exit and on SIGTERM. Names carry
a run id (``lola-bus-<run_id>``) so parallel runs do not collide.
"""

from __future__ import annotations

import atexit
import ctypes
import ctypes.util
import hashlib
import math
import mmap
import multiprocessing as mp
import os
import platform
import re
import select
import signal
import threading
import time
import uuid
import warnings
import weakref
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rt_core.model.robot_model import ACTUATED_JOINTS, N_ACTUATED

# ---------------------------------------------------------------------------------------------
# contract constants
# ---------------------------------------------------------------------------------------------

MAGIC = b"LOLABUS1"
#: bump when the meaning of the header or of a field changes without changing names/shapes
LAYOUT_VERSION = 1
HEADER_SIZE = 256
CACHE_LINE = 64
DEFAULT_SHM_DIR = Path("/dev/shm")

#: command ``mode`` word (same values as rt_core.controller.walking_controller.MODE_*)
MODE_OFF = 0  # servo off / damping
MODE_POSITION = 1  # position control on q_ref (with qd_ref as rate feed-forward)
MODE_HOLD = 2  # hold the last position targets

#: state ``status`` word: bit flags set by the simhost
STATUS_RUNNING = 1 << 0  # the simulation is stepping
STATUS_SERVO_ON = 1 << 1  # actuators follow commands (not in MODE_OFF)
STATUS_FALLEN = 1 << 2  # the robot has fallen (ground truth)
STATUS_LOCKSTEP = 1 << 3  # the simhost runs in lockstep with the controller

#: header ``state`` word
_HDR_READY = 1
_HDR_CLOSED = 2

#: free-running default: the simhost's publication period
DEFAULT_PERIOD_S = 0.002


@dataclass(frozen=True)
class Field:
    """One field of a block: name, numpy dtype string (explicit little-endian), shape, unit/meaning."""

    name: str
    dtype: str
    shape: tuple[int, ...] = ()
    doc: str = ""


STATE_FIELDS: tuple[Field, ...] = (
    Field("counter", "<u8", (), "state number, 1, 2, ... (set by publish_state)"),
    Field(
        "publish_ns",
        "<i8",
        (),
        "writer's CLOCK_MONOTONIC at publication, ns (set by publish_state)",
    ),
    Field("sim_time", "<f8", (), "simulation time, s"),
    Field("q", "<f8", (N_ACTUATED,), "joint angles, rad, in ACTUATED_JOINTS order"),
    Field("qd", "<f8", (N_ACTUATED,), "joint rates, rad/s"),
    Field(
        "foot_ft",
        "<f8",
        (2, 6),
        "rows right, left foot; (fx, fy, fz, tx, ty, tz) in the foot frame, N and N m",
    ),
    Field("imu_quat", "<f8", (4,), "IMU orientation quaternion (w, x, y, z), world <- IMU"),
    Field("gyro", "<f8", (3,), "IMU angular rate, rad/s, IMU frame"),
    Field("accel", "<f8", (3,), "IMU specific force, m/s^2, IMU frame"),
    Field("status", "<u4", (), "STATUS_* bit flags"),
)

COMMAND_FIELDS: tuple[Field, ...] = (
    Field("counter", "<u8", (), "command number, 1, 2, ... (set by publish_command)"),
    Field(
        "state_counter",
        "<u8",
        (),
        "counter of the state this command answers (set by publish_command)",
    ),
    Field(
        "heartbeat",
        "<i8",
        (),
        "controller's CLOCK_MONOTONIC at publication, ns (set by publish_command)",
    ),
    Field("q_ref", "<f8", (N_ACTUATED,), "joint position targets, rad"),
    Field("qd_ref", "<f8", (N_ACTUATED,), "joint rate targets, rad/s"),
    Field("mode", "<u4", (), "MODE_OFF, MODE_POSITION or MODE_HOLD"),
)

HEADER_DTYPE = np.dtype(
    [
        ("magic", "S8"),
        ("version", "<u4"),
        ("header_size", "<u4"),
        ("layout_hash", "<u8"),
        ("total_size", "<u8"),
        ("state_offset", "<u8"),
        ("state_size", "<u8"),
        ("command_offset", "<u8"),
        ("command_size", "<u8"),
        ("creator_pid", "<u8"),
        ("creator_start", "<u8"),  # /proc/<pid>/stat starttime (clock ticks since boot)
        ("state", "<u4"),  # _HDR_READY / _HDR_CLOSED
        ("lockstep", "<u4"),
        ("period_ns", "<u8"),
        ("run_id", "S64"),
    ]
)
assert HEADER_DTYPE.itemsize <= HEADER_SIZE


class BusError(RuntimeError):
    """The actuator bus cannot be created, attached or used."""


class BusLayoutError(BusError):
    """The segment (or message) was written with another layout: magic, version, hash or size differ."""


class BusInUseError(BusError):
    """A segment with this run id belongs to a live process."""


class StaleSegmentError(BusError):
    """The segment's creator is gone: the segment is left over from a killed run."""


# ---------------------------------------------------------------------------------------------
# layout
# ---------------------------------------------------------------------------------------------


def _round_up(n: int, to: int) -> int:
    return (n + to - 1) // to * to


def block_dtype(fields: Sequence[Field]) -> np.dtype:
    """Structured dtype of a block's payload, C-aligned (every field at its natural alignment)."""
    names = [f.name for f in fields]
    if len(set(names)) != len(names):
        raise ValueError(f"field names must be unique, got {names}")
    for f in fields:
        if not re.fullmatch(r"[a-z_][a-z0-9_]*", f.name):
            raise ValueError(f"field name {f.name!r} must match [a-z_][a-z0-9_]*")
        dt = np.dtype(f.dtype)
        if dt.kind not in "uif" or dt.byteorder == ">":
            raise ValueError(
                f"field {f.name!r}: dtype {f.dtype!r} must be a little-endian int/uint/float"
            )
    return np.dtype([(f.name, f.dtype, f.shape) for f in fields], align=True)


@dataclass(frozen=True)
class BusLayout:
    """Both blocks' field lists, their dtypes, the segment's offsets and the layout hash."""

    state_fields: tuple[Field, ...] = STATE_FIELDS
    command_fields: tuple[Field, ...] = COMMAND_FIELDS
    joints: tuple[str, ...] = ACTUATED_JOINTS

    def __post_init__(self) -> None:
        for block, fields, needed in (
            ("state", self.state_fields, ("counter", "publish_ns")),
            ("command", self.command_fields, ("counter", "state_counter", "heartbeat")),
        ):
            dt = block_dtype(fields)
            for name in needed:
                if name not in dt.names or dt[name].shape != () or dt[name].kind not in "ui":
                    raise ValueError(f"{block} block needs a scalar integer field {name!r}")

    @property
    def state_dtype(self) -> np.dtype:
        return block_dtype(self.state_fields)

    @property
    def command_dtype(self) -> np.dtype:
        return block_dtype(self.command_fields)

    @property
    def state_size(self) -> int:
        """Bytes of the state block: the seq word's cache line plus the payload rounded up to lines."""
        return CACHE_LINE + _round_up(self.state_dtype.itemsize, CACHE_LINE)

    @property
    def command_size(self) -> int:
        return CACHE_LINE + _round_up(self.command_dtype.itemsize, CACHE_LINE)

    @property
    def state_offset(self) -> int:
        return HEADER_SIZE

    @property
    def command_offset(self) -> int:
        return HEADER_SIZE + self.state_size

    @property
    def total_size(self) -> int:
        return HEADER_SIZE + self.state_size + self.command_size

    def describe(self) -> str:
        """Canonical text of the layout; its SHA-256 gives ``layout_hash``."""
        lines = [f"version={LAYOUT_VERSION}", "joints=" + ",".join(self.joints)]
        for block, dt in (("state", self.state_dtype), ("command", self.command_dtype)):
            for name in dt.names:
                sub, offset = dt.fields[name][0], dt.fields[name][1]
                base = sub.base if sub.shape else sub
                lines.append(f"{block}.{name}:{base.str}:{list(sub.shape)}@{offset}")
            lines.append(f"{block}.itemsize={dt.itemsize}")
        return "\n".join(lines)

    @property
    def layout_hash(self) -> int:
        return int.from_bytes(hashlib.sha256(self.describe().encode()).digest()[:8], "little")


DEFAULT_LAYOUT = BusLayout()

# ---------------------------------------------------------------------------------------------
# memory fences
# ---------------------------------------------------------------------------------------------

_TSO_MACHINES = {"x86_64", "amd64", "i386", "i686"}
_SEQ_CST = 5  # __ATOMIC_SEQ_CST


def _no_fence() -> None:
    """x86-64: TSO keeps store-store and load-load order; the opaque C calls keep the compiler's."""


def _select_fence(mode: str | None = None) -> Callable[[], None]:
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


# ---------------------------------------------------------------------------------------------
# sequence-locked block
# ---------------------------------------------------------------------------------------------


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
        self._fence = fence or _select_fence()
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
        """Copy a consistent payload into ``dst`` (uint8, ``nbytes``); return the seq it was read at.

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


def new_record(dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """A private zero record (0-d structured array) and its uint8 byte view."""
    rec = np.zeros((), dtype=dtype)
    return rec, rec.reshape(1).view(np.uint8)


class BlockReader:
    """Reads the newest record of one block into a private snapshot; counts stale and failed reads.

    ``stale`` is the number of consecutive ``read()`` calls that found no record newer than the
    last one delivered (0 right after a new one): a watchdog acts when it exceeds its limit.
    """

    def __init__(self, fetch: Callable[[np.ndarray], int], dtype: np.dtype) -> None:
        self.record, self._bytes = new_record(dtype)
        self._scratch, self._scratch_bytes = new_record(dtype)
        self._scratch_counter = self._scratch["counter"]  # 0-d view, read every cycle
        self._fetch = fetch
        self.counter = 0  # counter of the record in ``record`` (0: none yet)
        self.stale = 0
        self.failed_reads = 0  # reads that found no consistent copy (writer stuck mid-write)

    def refresh(self) -> bool:
        """Fetch the newest record; True if its counter differs from the delivered one."""
        seq = self._fetch(self._scratch_bytes)
        if seq <= 0:
            if seq < 0:
                self.failed_reads += 1
            return False
        counter = int(self._scratch_counter)
        if counter == self.counter:
            return False
        self._bytes[:] = self._scratch_bytes
        self.counter = counter
        return True

    def read(self) -> bool:
        """One periodic read: True if a new record arrived; updates ``stale``."""
        if self.refresh():
            self.stale = 0
            return True
        self.stale += 1
        return False


# ---------------------------------------------------------------------------------------------
# wake-up FIFOs
# ---------------------------------------------------------------------------------------------


class _Fifo:
    """One direction of wake-up: a named FIFO opened O_RDWR | O_NONBLOCK."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd = os.open(path, os.O_RDWR | os.O_NONBLOCK | os.O_CLOEXEC)
        self._poll = select.poll()
        self._poll.register(self.fd, select.POLLIN)

    def signal(self) -> None:
        try:
            os.write(self.fd, b"\x01")
        except BlockingIOError:
            pass  # full: the peer has wake-ups pending anyway

    def wait(self, timeout_ns: int) -> bool:
        """Wait up to ``timeout_ns`` for a byte; drain all pending bytes. True if woken."""
        ms = max(0, -(-timeout_ns // 1_000_000))
        if not self._poll.poll(ms):
            return False
        self.drain()
        return True

    def drain(self) -> None:
        try:
            while os.read(self.fd, 4096):
                pass
        except BlockingIOError:
            pass

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


# ---------------------------------------------------------------------------------------------
# the two sides
# ---------------------------------------------------------------------------------------------


def _wait_until(reader: BlockReader, fifo: _Fifo, ok: Callable[[], bool], timeout_s: float) -> bool:
    """Refresh ``reader`` until ``ok()``; between attempts sleep on the FIFO. False on timeout."""
    deadline = time.monotonic_ns() + int(timeout_s * 1e9)
    while True:
        reader.refresh()
        if reader.counter and ok():
            reader.stale = 0
            return True
        remaining = deadline - time.monotonic_ns()
        if remaining <= 0:
            reader.stale += 1
            return False
        fifo.wait(remaining)


class SimEndReads:
    """What every simhost end (shared memory here, zenoh in ``bus_zenoh``) reads the same way:
    the newest command from its ``BlockReader`` (``_reader``) and its own state counter."""

    _reader: BlockReader
    _counter: int

    @property
    def command(self) -> np.ndarray:
        """The private snapshot of the newest command."""
        return self._reader.record

    @property
    def command_stale(self) -> int:
        """Consecutive reads without a new command (watchdog input)."""
        return self._reader.stale

    @property
    def command_failed_reads(self) -> int:
        return self._reader.failed_reads

    @property
    def state_counter(self) -> int:
        """Counter of the last published state."""
        return self._counter


class ControllerEndReads:
    """What every controller end reads the same way: the newest state from its ``_reader``."""

    _reader: BlockReader

    @property
    def state(self) -> np.ndarray:
        """The private snapshot of the newest state."""
        return self._reader.record

    @property
    def state_stale(self) -> int:
        """Consecutive ``read_state()`` calls without a new state (watchdog input)."""
        return self._reader.stale

    @property
    def state_failed_reads(self) -> int:
        return self._reader.failed_reads


class SimSide(SimEndReads):
    """The simhost's end: writes the state block, reads the command block.

    Fill ``state`` (a 0-d structured array: ``state["q"][:] = ...``, ``state["sim_time"] = t``),
    then ``publish_state()``. ``command`` is the private snapshot of the newest command.
    """

    def __init__(self, bus: ShmBus) -> None:
        self._bus = bus
        self._block = SeqlockBlock(
            bus._mm, bus.layout.state_offset, bus.layout.state_dtype, bus._fence
        )
        self._cmd_block = SeqlockBlock(
            bus._mm, bus.layout.command_offset, bus.layout.command_dtype, bus._fence
        )
        self.state, self._state_bytes = new_record(bus.layout.state_dtype)
        self._stamp_counter, self._stamp_time = self.state["counter"], self.state["publish_ns"]
        self._reader = BlockReader(self._cmd_block.read_into, bus.layout.command_dtype)
        self._wake_peer = _Fifo(bus.fifo_to_ctrl)
        self._woken = _Fifo(bus.fifo_to_sim)
        self._counter = self._block.seq // 2  # resume numbering if a simhost re-attaches
        self._lockstep = bus.lockstep and "status" in bus.layout.state_dtype.names

    def publish_state(self, wake: bool = True) -> int:
        """Stamp ``state`` (counter, publish_ns, STATUS_LOCKSTEP), publish it, wake the controller.

        Returns the new state counter.
        """
        self._counter += 1
        self._stamp_counter[()] = self._counter
        self._stamp_time[()] = time.monotonic_ns()
        if self._lockstep:
            self.state["status"] |= STATUS_LOCKSTEP
        self._block.write(self._state_bytes)
        if wake:
            self._wake_peer.signal()
        return self._counter

    def republish_state(self) -> None:
        """Offer the last published state again (same counter); here only the wake-up is repeated."""
        self._wake_peer.signal()

    def read_command(self) -> bool:
        """Read the newest command into ``command``; True if it is new (``command_stale`` counts misses)."""
        return self._reader.read()

    def wait_command(self, answering: int | None = None, timeout_s: float = 0.1) -> bool:
        """Wait for a command answering state ``answering`` (lockstep) or for any new command.

        True when ``command["state_counter"] >= answering`` (or, with ``answering=None``, when a
        command newer than the last delivered one arrived); False after ``timeout_s``.
        """
        if answering is None:
            last = self._reader.counter
            return _wait_until(
                self._reader, self._woken, lambda: self._reader.counter != last, timeout_s
            )
        return _wait_until(
            self._reader,
            self._woken,
            lambda: int(self._reader.record["state_counter"]) >= answering,
            timeout_s,
        )

    def close(self) -> None:
        for f in (self._wake_peer, self._woken):
            f.close()
        self._block.release()
        self._cmd_block.release()


class ControllerSide(ControllerEndReads):
    """The controller's end: reads the state block, writes the command block.

    ``state`` is the private snapshot of the newest state; fill ``command`` (``q_ref``, ``qd_ref``,
    ``mode``) and ``publish_command()``, which stamps the counter, the state counter answered (the
    last state read) and the heartbeat.
    """

    def __init__(self, bus: ShmBus) -> None:
        self._bus = bus
        self._block = SeqlockBlock(
            bus._mm, bus.layout.command_offset, bus.layout.command_dtype, bus._fence
        )
        self._state_block = SeqlockBlock(
            bus._mm, bus.layout.state_offset, bus.layout.state_dtype, bus._fence
        )
        self.command, self._command_bytes = new_record(bus.layout.command_dtype)
        self._stamp = (
            self.command["counter"],
            self.command["state_counter"],
            self.command["heartbeat"],
        )
        self._reader = BlockReader(self._state_block.read_into, bus.layout.state_dtype)
        self._wake_peer = _Fifo(bus.fifo_to_sim)
        self._woken = _Fifo(bus.fifo_to_ctrl)
        self._counter = self._block.seq // 2

    @property
    def lockstep(self) -> bool:
        return self._bus.lockstep

    def state_age_ns(self) -> int:
        """Time since the simhost published the state in ``state`` (same host: one monotonic clock)."""
        return time.monotonic_ns() - int(self._reader.record["publish_ns"])

    def read_state(self) -> bool:
        """Read the newest state into ``state``; True if it is new (``state_stale`` counts misses)."""
        return self._reader.read()

    def wait_state(self, newer_than: int | None = None, timeout_s: float = 0.1) -> bool:
        """Wait for a state with ``counter > newer_than`` (default: the last delivered one)."""
        last = self._reader.counter if newer_than is None else newer_than
        return _wait_until(
            self._reader, self._woken, lambda: self._reader.counter > last, timeout_s
        )

    def publish_command(self, wake: bool = True) -> int:
        """Stamp and publish ``command``, wake the simhost; return the command counter."""
        self._counter += 1
        counter, answered, heartbeat = self._stamp
        counter[()] = self._counter
        answered[()] = self._reader.counter
        heartbeat[()] = time.monotonic_ns()
        self._block.write(self._command_bytes)
        if wake:
            self._wake_peer.signal()
        return self._counter

    def close(self) -> None:
        for f in (self._wake_peer, self._woken):
            f.close()
        self._block.release()
        self._state_block.release()


# ---------------------------------------------------------------------------------------------
# the segment
# ---------------------------------------------------------------------------------------------

_RUN_ID = re.compile(r"[A-Za-z0-9_.-]{1,48}")


def new_run_id() -> str:
    """A run id unique on this host: pid and 8 random hex digits."""
    return f"{os.getpid()}-{uuid.uuid4().hex[:8]}"


def check_run_id(run_id: str) -> None:
    if not isinstance(run_id, str) or not _RUN_ID.fullmatch(run_id) or run_id.startswith("."):
        raise ValueError(
            f"run id must be 1-48 characters of [A-Za-z0-9_.-] not starting with '.', got {run_id!r}"
        )


def segment_path(run_id: str, shm_dir: Path | str = DEFAULT_SHM_DIR) -> Path:
    check_run_id(run_id)
    return Path(shm_dir) / f"lola-bus-{run_id}"


def _process_start(pid: int) -> int | None:
    """Start time of a live process (clock ticks since boot), None if it is gone or a zombie."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return None
    if fields[0] in (b"Z", b"X"):
        return None
    return int(fields[19])


def _creator_alive(pid: int, start: int) -> bool:
    return pid > 0 and _process_start(pid) == start


_live_creators: weakref.WeakSet[ShmBus] = weakref.WeakSet()
_sigterm_installed = False
_prev_sigterm: object = None


def _cleanup_all() -> None:
    for bus in list(_live_creators):
        bus.close()


def _on_sigterm(signum: int, frame: object) -> None:
    _cleanup_all()
    prev = _prev_sigterm
    if callable(prev):
        prev(signum, frame)
    elif prev == signal.SIG_IGN:
        return
    else:
        raise SystemExit(128 + signum)


def _install_cleanup() -> None:
    """Unlink created segments at exit and on SIGTERM (chaining any previous SIGTERM handler)."""
    global _sigterm_installed, _prev_sigterm
    if _sigterm_installed:
        return
    atexit.register(_cleanup_all)
    if threading.current_thread() is threading.main_thread():
        _prev_sigterm = signal.getsignal(signal.SIGTERM)
        signal.signal(signal.SIGTERM, _on_sigterm)
    _sigterm_installed = True


class ShmBus:
    """The actuator bus segment; ``create`` (simhost) or ``attach`` (controller), then take a side.

    ``bus.sim_side()`` / ``bus.controller_side()`` give the endpoints; ``close()`` closes them,
    and on the creating side unlinks the segment and the FIFOs.
    """

    def __init__(self, path: Path, mm: mmap.mmap, layout: BusLayout, owner: bool) -> None:
        self.path = path
        self._mm = mm
        self.layout = layout
        self.owner = owner
        self._fence = _select_fence()
        self._header = np.ndarray((), dtype=HEADER_DTYPE, buffer=mm, offset=0)
        self._sides: list[SimSide | ControllerSide] = []
        self._closed = False

    # -- names ------------------------------------------------------------------------------
    @property
    def fifo_to_ctrl(self) -> Path:
        return self.path.with_name(self.path.name + ".to-ctrl")

    @property
    def fifo_to_sim(self) -> Path:
        return self.path.with_name(self.path.name + ".to-sim")

    @property
    def run_id(self) -> str:
        return self._header["run_id"].item().decode()

    @property
    def lockstep(self) -> bool:
        return bool(self._header["lockstep"])

    @property
    def period_s(self) -> float:
        return int(self._header["period_ns"]) * 1e-9

    @property
    def peer_closed(self) -> bool:
        """True once the creator has closed the segment (seen by the attached side)."""
        return int(self._header["state"]) == _HDR_CLOSED

    # -- creation ---------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        run_id: str,
        *,
        lockstep: bool = False,
        period_s: float = DEFAULT_PERIOD_S,
        layout: BusLayout = DEFAULT_LAYOUT,
        shm_dir: Path | str = DEFAULT_SHM_DIR,
    ) -> ShmBus:
        """Create the segment and its FIFOs; replace a stale one (warning), refuse a live one."""
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ValueError(
                f"period_s must be a positive finite number of seconds, got {period_s!r}"
            )
        path = segment_path(run_id, shm_dir)
        if path.exists():
            cls._remove_stale(path, layout)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp")
        fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
        try:
            os.ftruncate(fd, layout.total_size)
            mm = mmap.mmap(fd, layout.total_size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        finally:
            os.close(fd)
        hdr = np.ndarray((), dtype=HEADER_DTYPE, buffer=mm, offset=0)
        hdr["version"] = LAYOUT_VERSION
        hdr["header_size"] = HEADER_SIZE
        hdr["layout_hash"] = layout.layout_hash
        hdr["total_size"] = layout.total_size
        hdr["state_offset"], hdr["state_size"] = layout.state_offset, layout.state_size
        hdr["command_offset"], hdr["command_size"] = layout.command_offset, layout.command_size
        hdr["creator_pid"] = os.getpid()
        hdr["creator_start"] = _process_start(os.getpid()) or 0
        hdr["state"] = _HDR_READY
        hdr["lockstep"] = int(bool(lockstep))
        hdr["period_ns"] = int(round(period_s * 1e9))
        hdr["run_id"] = run_id.encode()
        hdr["magic"] = MAGIC
        del hdr
        for fifo in (Path(f"{path}.to-ctrl"), Path(f"{path}.to-sim")):
            if fifo.exists() or fifo.is_symlink():
                fifo.unlink()
            os.mkfifo(fifo, 0o600)
        try:
            os.link(tmp, path)  # atomic and exclusive: the segment appears complete or not at all
        except FileExistsError:
            mm.close()
            tmp.unlink()
            raise BusInUseError(
                f"{path}: another process created this segment at the same moment"
            ) from None
        finally:
            if tmp.exists():
                tmp.unlink()
        bus = cls(path, mm, layout, owner=True)
        _live_creators.add(bus)
        _install_cleanup()
        return bus

    @staticmethod
    def _remove_stale(path: Path, layout: BusLayout) -> None:
        try:
            with open(path, "rb") as f:
                raw = f.read(HEADER_DTYPE.itemsize)
        except FileNotFoundError:
            return
        if len(raw) == HEADER_DTYPE.itemsize and raw[:8] == MAGIC:
            hdr = np.frombuffer(raw, dtype=HEADER_DTYPE)[0]
            pid, start = int(hdr["creator_pid"]), int(hdr["creator_start"])
            if _creator_alive(pid, start) and int(hdr["state"]) != _HDR_CLOSED:
                raise BusInUseError(
                    f"{path} belongs to the live process {pid}: choose another run id"
                )
            why = f"its creator (pid {pid}) is gone"
        else:
            why = "it is not a complete lola bus segment"
        warnings.warn(
            f"replacing stale actuator bus segment {path}: {why}", RuntimeWarning, stacklevel=3
        )
        for p in (path, Path(f"{path}.to-ctrl"), Path(f"{path}.to-sim")):
            try:
                p.unlink()
            except FileNotFoundError:
                pass

    @classmethod
    def attach(
        cls,
        run_id: str,
        *,
        timeout_s: float = 5.0,
        layout: BusLayout = DEFAULT_LAYOUT,
        shm_dir: Path | str = DEFAULT_SHM_DIR,
    ) -> ShmBus:
        """Open an existing segment (waiting up to ``timeout_s`` for it) and check its header."""
        path = segment_path(run_id, shm_dir)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
                break
            except FileNotFoundError:
                if time.monotonic() >= deadline:
                    raise BusError(
                        f"{path}: no actuator bus segment appeared within {timeout_s} s "
                        f"(is the simhost for run {run_id!r} running?)"
                    ) from None
                time.sleep(0.01)
        try:
            size = os.fstat(fd).st_size
            if size < HEADER_DTYPE.itemsize:
                raise BusLayoutError(f"{path}: {size} bytes, too small for a lola bus header")
            mm = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        finally:
            os.close(fd)
        try:
            cls._check_header(path, mm, size, layout)
        except BaseException:
            mm.close()
            raise
        return cls(path, mm, layout, owner=False)

    @staticmethod
    def _check_header(path: Path, mm: mmap.mmap, size: int, layout: BusLayout) -> None:
        hdr = np.frombuffer(mm, dtype=HEADER_DTYPE, count=1)[0].copy()
        if hdr["magic"] != MAGIC:
            raise BusLayoutError(
                f"{path}: not a lola actuator bus segment (magic {bytes(hdr['magic'])!r}, expected {MAGIC!r})"
            )
        if int(hdr["version"]) != LAYOUT_VERSION:
            raise BusLayoutError(
                f"{path}: layout version {int(hdr['version'])}, this build reads version {LAYOUT_VERSION}"
            )
        if int(hdr["layout_hash"]) != layout.layout_hash:
            raise BusLayoutError(
                f"{path}: layout hash {int(hdr['layout_hash']):#018x} differs from this build's "
                f"{layout.layout_hash:#018x}: the two sides were built with different field lists or joint orders"
            )
        expect = {
            "header_size": HEADER_SIZE,
            "total_size": layout.total_size,
            "state_offset": layout.state_offset,
            "state_size": layout.state_size,
            "command_offset": layout.command_offset,
            "command_size": layout.command_size,
        }
        for key, value in expect.items():
            if int(hdr[key]) != value:
                raise BusLayoutError(
                    f"{path}: header {key} = {int(hdr[key])}, this build expects {value}"
                )
        if size < layout.total_size:
            raise BusLayoutError(
                f"{path}: file is {size} bytes, the layout needs {layout.total_size}"
            )
        pid, start = int(hdr["creator_pid"]), int(hdr["creator_start"])
        if int(hdr["state"]) == _HDR_CLOSED:
            raise StaleSegmentError(f"{path}: the creator (pid {pid}) has closed this segment")
        if not _creator_alive(pid, start):
            raise StaleSegmentError(
                f"{path}: stale segment, its creator (pid {pid}) is gone; "
                f"restart the simhost (it replaces the segment)"
            )

    # -- sides --------------------------------------------------------------------------------
    def sim_side(self) -> SimSide:
        self._check_open()
        side = SimSide(self)
        self._sides.append(side)
        return side

    def controller_side(self) -> ControllerSide:
        self._check_open()
        side = ControllerSide(self)
        self._sides.append(side)
        return side

    def _check_open(self) -> None:
        if self._closed:
            raise BusError(f"{self.path}: the bus is closed")

    def close(self) -> None:
        """Close the sides and the mapping; the creator also marks the header closed and unlinks."""
        if self._closed:
            return
        self._closed = True
        for side in self._sides:
            side.close()
        self._sides.clear()
        if self.owner:
            self._header["state"] = _HDR_CLOSED
            for p in (self.path, self.fifo_to_ctrl, self.fifo_to_sim):
                try:
                    p.unlink()
                except FileNotFoundError:
                    pass
            _live_creators.discard(self)
        self._header = None  # type: ignore[assignment]
        try:
            self._mm.close()
        except BufferError:
            # a view is still referenced (close() ran from the SIGTERM handler while a frame held
            # one); the files are already unlinked, the mapping goes when the view does
            pass

    def __enter__(self) -> ShmBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# one-way latency (for lola bench loop / ipc)
# ---------------------------------------------------------------------------------------------


def _latency_writer(
    run_id: str,
    count: int,
    period_s: float,
    cpu: int | None,
    priority: int,
    ready: mp.synchronize.Event,
) -> None:
    """Peer process: publish ``count`` states ``period_s`` apart (each stamped with publish_ns).

    Runs on ``cpu`` (None: every CPU of the machine, not the affinity inherited from a pinned
    parent) under SCHED_FIFO ``priority`` (0: SCHED_OTHER).
    """
    from rt_core.rt_loop import configure_realtime

    cpus = {cpu} if cpu is not None else set(range(os.cpu_count() or 1))
    try:
        os.sched_setaffinity(0, cpus)
    except OSError:
        pass
    settings = configure_realtime(
        None, priority, lock_memory=False, freeze_gc=False, dma_latency=False
    )
    bus = ShmBus.attach(run_id, timeout_s=10.0)
    try:
        sim = bus.sim_side()
        ready.set()
        t = time.monotonic()
        for i in range(count):
            t += period_s
            time.sleep(max(0.0, t - time.monotonic()))
            sim.state["sim_time"] = i * period_s
            sim.publish_state()
    finally:
        bus.close()
        settings.restore()


def measure_one_way_latency(
    count: int = 1000,
    period: float = DEFAULT_PERIOD_S,
    timeout_s: float = 1.0,
    *,
    writer_cpu: int | None = None,
    writer_priority: int = 0,
) -> list[float]:
    """One-way bus latency, s: a writer process publishes ``count`` states, this process is woken by the FIFO.

    Each value is ``t_read - publish_ns``: from just before the writer's seqlock write to the
    moment this process holds a consistent copy after its FIFO wake-up (both CLOCK_MONOTONIC).
    A state overwritten before this side woke up is not seen (free-running semantics: the reader
    gets the newest), so the list can be shorter than ``count``. The reader runs with this
    process's scheduling; the writer on ``writer_cpu`` at ``writer_priority`` (see
    ``_latency_writer``).
    """
    if count < 1 or not period > 0:
        raise ValueError(f"count must be >= 1 and period > 0, got {count!r}, {period!r}")
    run_id = new_run_id()
    bus = ShmBus.create(run_id)
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    proc = ctx.Process(
        target=_latency_writer,
        args=(run_id, count, period, writer_cpu, writer_priority, ready),
        daemon=True,
    )
    lat: list[float] = []
    try:
        ctl = bus.controller_side()
        proc.start()
        while not ready.wait(0.1):
            if not proc.is_alive():
                raise BusError(
                    f"latency writer process exited with status {proc.exitcode} before publishing"
                )
        while ctl._reader.counter < count:
            if not ctl.wait_state(timeout_s=timeout_s):
                break
            lat.append((time.monotonic_ns() - int(ctl.state["publish_ns"])) * 1e-9)
    finally:
        if proc.pid is not None:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        bus.close()
    return lat


__all__: Iterable[str] = (
    "Field",
    "STATE_FIELDS",
    "COMMAND_FIELDS",
    "HEADER_DTYPE",
    "BusLayout",
    "DEFAULT_LAYOUT",
    "block_dtype",
    "SeqlockBlock",
    "BlockReader",
    "new_record",
    "SimSide",
    "ControllerSide",
    "ShmBus",
    "segment_path",
    "new_run_id",
    "BusError",
    "BusLayoutError",
    "BusInUseError",
    "StaleSegmentError",
    "measure_one_way_latency",
    "MODE_OFF",
    "MODE_POSITION",
    "MODE_HOLD",
    "STATUS_RUNNING",
    "STATUS_SERVO_ON",
    "STATUS_FALLEN",
    "STATUS_LOCKSTEP",
    "MAGIC",
    "LAYOUT_VERSION",
)
