"""The two ends of the actuator bus: the simhost's (``SimSide``) and the controller's
(``ControllerSide``), and what every end reads the same way on either transport (shared memory
here, zenoh in ``rt_core.bus.zenoh_transport``).

- *lockstep*: the simhost publishes state k, waits for a command whose ``state_counter`` is k
  (``SimSide.wait_command(answering=k)``), steps, publishes k+1; the controller waits for a state
  newer than the last one it answered (``ControllerSide.wait_state(newer_than=k)``);
- *free-running*: the simhost steps on its own clock and publishes; the controller reads the
  newest state on its own timer (``read_state()``) and watches ``state_stale`` (consecutive reads
  that saw no new state) and ``state_age_ns()``, so its watchdog can act.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from rt_core.bus.layout import STATUS_LOCKSTEP
from rt_core.bus.seqlock import SeqlockBlock
from rt_core.bus.wakeup import WakeFifo

if TYPE_CHECKING:
    from rt_core.bus.segment import ShmBus


def new_record(dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """A private zero record (0-d structured array) and its uint8 byte view."""
    rec = np.zeros((), dtype=dtype)
    return rec, rec.reshape(1).view(np.uint8)


class BlockReader:
    """Reads the newest record of one block into a private snapshot; counts stale and failed
    reads.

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


def _wait_until(
    reader: BlockReader, fifo: WakeFifo, ok: Callable[[], bool], timeout_s: float
) -> bool:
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
    """What every simhost end reads the same way: the newest command from its ``BlockReader``
    (``_reader``) and its own state counter."""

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
        self._wake_peer = WakeFifo(bus.fifo_to_ctrl)
        self._woken = WakeFifo(bus.fifo_to_sim)
        self._counter = self._block.seq // 2  # resume numbering if a simhost re-attaches
        self._lockstep = bus.lockstep and "status" in bus.layout.state_dtype.names

    def publish_state(self, wake: bool = True) -> int:
        """Stamp ``state`` (counter, publish_ns, STATUS_LOCKSTEP), publish it, wake the
        controller.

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
        """Offer the last published state again (same counter); here only the wake-up is
        repeated."""
        self._wake_peer.signal()

    def read_command(self) -> bool:
        """Read the newest command into ``command``; True if it is new (``command_stale`` counts
        misses)."""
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

    ``state`` is the private snapshot of the newest state; fill ``command`` (``q_ref``,
    ``qd_ref``, ``mode``) and ``publish_command()``, which stamps the counter, the state counter
    answered (the last state read) and the heartbeat.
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
        self._wake_peer = WakeFifo(bus.fifo_to_sim)
        self._woken = WakeFifo(bus.fifo_to_ctrl)
        self._counter = self._block.seq // 2

    @property
    def lockstep(self) -> bool:
        return self._bus.lockstep

    def state_age_ns(self) -> int:
        """Time since the simhost published the state in ``state`` (same host: one monotonic
        clock)."""
        return time.monotonic_ns() - int(self._reader.record["publish_ns"])

    def read_state(self) -> bool:
        """Read the newest state into ``state``; True if it is new (``state_stale`` counts
        misses)."""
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
