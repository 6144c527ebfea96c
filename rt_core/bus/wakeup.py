"""Wake-ups between the two sides: a named FIFO per direction next to the segment.

A writer publishes, then writes one byte to its peer's FIFO (non-blocking; a full FIFO is
ignored, the data is in the block); a waiting reader polls the FIFO, drains it and re-reads the
block until the counter it waits for has arrived, so spurious or coalesced wake-ups are harmless.
Both ends open the FIFO ``O_RDWR | O_NONBLOCK`` (Linux never blocks such an open), so start order
does not matter.
"""

from __future__ import annotations

import os
import select
from pathlib import Path


def fifo_paths(segment: Path) -> tuple[Path, Path]:
    """The segment's two FIFOs: (to the controller, to the simhost)."""
    return Path(f"{segment}.to-ctrl"), Path(f"{segment}.to-sim")


def make_fifos(segment: Path) -> None:
    """Create both FIFOs of ``segment``, replacing whatever is at their paths."""
    for fifo in fifo_paths(segment):
        if fifo.exists() or fifo.is_symlink():
            fifo.unlink()
        os.mkfifo(fifo, 0o600)


class WakeFifo:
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
