"""The actuator bus's segment: its name, creation, attachment, header checks and clean-up.

The creating side (normally the simhost) builds the segment under a temporary name and hard-links
it into place, so an attaching side never sees a half-written header. A segment left by a killed
run (its creator, identified by pid and process start time, is gone) is detected, reported with
a warning and replaced; a live one is refused. The creator unlinks the segment and the FIFOs on
``close()``, at interpreter exit and on SIGTERM. Names carry a run id (``lola-bus-<run_id>``) so
parallel runs do not collide.
"""

from __future__ import annotations

import atexit
import math
import mmap
import os
import re
import signal
import threading
import time
import uuid
import warnings
import weakref
from pathlib import Path

import numpy as np

from rt_core.bus.errors import BusError, BusInUseError, BusLayoutError, StaleSegmentError
from rt_core.bus.layout import (
    DEFAULT_LAYOUT,
    DEFAULT_PERIOD_S,
    DEFAULT_SHM_DIR,
    HDR_CLOSED,
    HDR_READY,
    HEADER_DTYPE,
    HEADER_SIZE,
    LAYOUT_VERSION,
    MAGIC,
    BusLayout,
)
from rt_core.bus.seqlock import select_fence
from rt_core.bus.sides import ControllerSide, SimSide
from rt_core.bus.wakeup import fifo_paths, make_fifos

_RUN_ID = re.compile(r"[A-Za-z0-9_.-]{1,48}")


def new_run_id() -> str:
    """A run id unique on this host: pid and 8 random hex digits."""
    return f"{os.getpid()}-{uuid.uuid4().hex[:8]}"


def check_run_id(run_id: str) -> None:
    if not isinstance(run_id, str) or not _RUN_ID.fullmatch(run_id) or run_id.startswith("."):
        raise ValueError(
            "run id must be 1-48 characters of [A-Za-z0-9_.-] not starting with '.', "
            f"got {run_id!r}"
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
    """The actuator bus segment; ``create`` (simhost) or ``attach`` (controller), then take a
    side.

    ``bus.sim_side()`` / ``bus.controller_side()`` give the endpoints; ``close()`` closes them,
    and on the creating side unlinks the segment and the FIFOs.
    """

    def __init__(self, path: Path, mm: mmap.mmap, layout: BusLayout, owner: bool) -> None:
        self.path = path
        self._mm = mm
        self.layout = layout
        self.owner = owner
        self._fence = select_fence()
        self._header = np.ndarray((), dtype=HEADER_DTYPE, buffer=mm, offset=0)
        self._sides: list[SimSide | ControllerSide] = []
        self._closed = False

    # -- names ------------------------------------------------------------------------------
    @property
    def fifo_to_ctrl(self) -> Path:
        return fifo_paths(self.path)[0]

    @property
    def fifo_to_sim(self) -> Path:
        return fifo_paths(self.path)[1]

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
        return int(self._header["state"]) == HDR_CLOSED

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
        hdr["state"] = HDR_READY
        hdr["lockstep"] = int(bool(lockstep))
        hdr["period_ns"] = int(round(period_s * 1e9))
        hdr["run_id"] = run_id.encode()
        hdr["magic"] = MAGIC
        del hdr
        make_fifos(path)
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
            if _creator_alive(pid, start) and int(hdr["state"]) != HDR_CLOSED:
                raise BusInUseError(
                    f"{path} belongs to the live process {pid}: choose another run id"
                )
            why = f"its creator (pid {pid}) is gone"
        else:
            why = "it is not a complete lola bus segment"
        warnings.warn(
            f"replacing stale actuator bus segment {path}: {why}", RuntimeWarning, stacklevel=3
        )
        for p in (path, *fifo_paths(path)):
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
                f"{path}: not a lola actuator bus segment "
                f"(magic {bytes(hdr['magic'])!r}, expected {MAGIC!r})"
            )
        if int(hdr["version"]) != LAYOUT_VERSION:
            raise BusLayoutError(
                f"{path}: layout version {int(hdr['version'])}, "
                f"this build reads version {LAYOUT_VERSION}"
            )
        if int(hdr["layout_hash"]) != layout.layout_hash:
            raise BusLayoutError(
                f"{path}: layout hash {int(hdr['layout_hash']):#018x} differs from this build's "
                f"{layout.layout_hash:#018x}: the two sides were built with different field "
                "lists or joint orders"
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
        if int(hdr["state"]) == HDR_CLOSED:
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
        """Close the sides and the mapping; the creator also marks the header closed and
        unlinks."""
        if self._closed:
            return
        self._closed = True
        for side in self._sides:
            side.close()
        self._sides.clear()
        if self.owner:
            self._header["state"] = HDR_CLOSED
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
