"""Framed messages over a pair of pipes between the controller's hard loop and its bridge process.

Why: the hard loop's process must not share its interpreter with zenoh's threads or with a
decoding thread. Any other thread that holds the interpreter lock when the loop wakes (a C call
such as msgpack's unpack of a 29 KB plan takes 0.7 ms and cannot be interrupted) delays the
loop. So the controller is two processes (``rt_core/controller/bridge.py``): the loop, one thread,
no zenoh; and the bridge, which owns the zenoh session, decodes and validates what arrives, encodes
and sends what the loop produces. They talk through two anonymous pipes.

Frames: ``<u32 length><u8 kind><payload>``, little-endian, length = 1 + len(payload), at most
``MAX_FRAME`` bytes. The payload is a pickle (protocol 5) or raw bytes, as the kind says; both
ends are the same program, started together, so pickle is safe here (the bridge never forwards
bytes it did not build itself).

The loop's end (``LoopEnd``) never blocks: ``pump()`` reads what the pipe holds and writes what
fits (the pipes are non-blocking and enlarged to ``PIPE_BYTES``); a frame that does not fit
waits in the out buffer for the next ``pump()``; when the buffer holds more than ``MAX_BACKLOG``
bytes (the bridge stalled or died) new frames are dropped and counted. End of file on the read
pipe or a broken write pipe sets ``peer_gone``.

The bridge's end (``BridgeEnd``) blocks on writes (it is not real-time) and waits on reads with
a timeout.
"""

from __future__ import annotations

import errno
import fcntl
import os
import pickle
import select
import struct
import time
from typing import Any

HEADER = struct.Struct("<IB")
# bytes: far above any message of the group (a plan pickles to ~150 KB)
MAX_FRAME = 16 * 1024 * 1024
PIPE_BYTES = 1024 * 1024  # requested pipe capacity (F_SETPIPE_SZ); the kernel may grant less
MAX_BACKLOG = 4 * 1024 * 1024  # bytes waiting in the loop's out buffer before frames are dropped
_F_SETPIPE_SZ = 1031  # linux/fcntl.h

PICKLE = 0
RAW = 1


class LinkError(RuntimeError):
    """A malformed frame: the peer is not this program, or memory was corrupted."""


def _enlarge(fd: int) -> None:
    try:
        fcntl.fcntl(fd, _F_SETPIPE_SZ, PIPE_BYTES)
    except OSError:  # above /proc/sys/fs/pipe-max-size: keep the default (64 KiB)
        pass


def make_pipes() -> tuple[tuple[int, int], tuple[int, int]]:
    """Two pipes: (loop reads, bridge writes) and (bridge reads, loop writes), each
    (read fd, write fd)."""
    down, up = os.pipe(), os.pipe()
    for fd in (*down, *up):
        _enlarge(fd)
    return down, up


def _close(*fds: int) -> None:
    for fd in fds:
        try:
            os.close(fd)
        except OSError:  # already closed
            pass


def encode_frame(obj: Any, kind: int = PICKLE) -> bytes:
    payload = obj if kind == RAW else pickle.dumps(obj, protocol=5)
    if 1 + len(payload) > MAX_FRAME:
        raise LinkError(f"frame of {len(payload)} bytes exceeds {MAX_FRAME}")
    return HEADER.pack(1 + len(payload), kind) + payload


class FrameReader:
    """Splits a byte stream into frames (kind, payload bytes)."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> None:
        self._buf += data

    def next(self) -> tuple[int, bytes] | None:
        """The next complete frame, or None if it has not fully arrived."""
        buf = self._buf
        if len(buf) < HEADER.size:
            return None
        length, kind = HEADER.unpack_from(buf)
        if length < 1 or length > MAX_FRAME or kind not in (PICKLE, RAW):
            raise LinkError(f"bad frame header: length {length}, kind {kind}")
        end = 4 + length
        if len(buf) < end:
            return None
        payload = bytes(buf[HEADER.size : end])
        del buf[:end]
        return kind, payload

    @property
    def pending(self) -> int:
        return len(self._buf)


def decode_payload(kind: int, payload: bytes) -> Any:
    return pickle.loads(payload) if kind == PICKLE else payload


class LoopEnd:
    """The hard loop's end: non-blocking, never waits on the bridge."""

    def __init__(self, read_fd: int, write_fd: int) -> None:
        self.read_fd, self.write_fd = read_fd, write_fd
        os.set_blocking(read_fd, False)
        os.set_blocking(write_fd, False)
        self._reader = FrameReader()
        self._out = bytearray()
        self.peer_gone = False
        self.dropped = 0  # frames not sent because the backlog was full
        self.frames_in = 0
        self.frames_out = 0

    def send(self, obj: Any, kind: int = PICKLE, always: bool = False) -> bool:
        """Queue a frame (written by this or a later ``pump``). False if dropped
        (backlog full, peer gone); ``always``: queued over a full backlog too (the final status)."""
        if self.peer_gone or (len(self._out) > MAX_BACKLOG and not always):
            self.dropped += 1
            return False
        self._out += encode_frame(obj, kind)
        self.frames_out += 1
        return True

    def pump(self, max_read: int = 1 << 20) -> None:
        """Write what fits of the out buffer, read what the pipe holds (both non-blocking)."""
        self._write_some()
        try:
            data = os.read(self.read_fd, max_read)
            if data:
                self._reader.feed(data)
            else:
                self.peer_gone = True
        except BlockingIOError:
            pass

    def next_frame(self) -> tuple[int, bytes] | None:
        """The next complete frame (kind, payload), undecoded: the caller decides when to decode."""
        f = self._reader.next()
        if f is not None:
            self.frames_in += 1
        return f

    @property
    def backlog(self) -> int:
        return len(self._out)

    @property
    def pending(self) -> int:
        """Bytes read from the pipe and not yet taken as frames (a frame may be partial)."""
        return self._reader.pending

    def flush(self, timeout_s: float = 1.0) -> bool:
        """Outside the hard loop (at exit): write the whole out buffer, within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while self._out and not self.peer_gone and time.monotonic() < deadline:
            if not self._write_some():
                select.select([], [self.write_fd], [], 0.01)
        return not self._out

    def _write_some(self) -> bool:
        """Write what the pipe takes of the out buffer now; False if it took nothing (full)."""
        if not self._out or self.peer_gone:
            return True
        try:
            n = os.write(self.write_fd, self._out)
        except BlockingIOError:
            return False
        except BrokenPipeError:
            self.peer_gone = True
            return True
        del self._out[:n]
        return True

    def close(self) -> None:
        _close(self.read_fd, self.write_fd)


class BridgeEnd:
    """The bridge's end: blocking writes, reads with a timeout."""

    def __init__(self, read_fd: int, write_fd: int) -> None:
        self.read_fd, self.write_fd = read_fd, write_fd
        os.set_blocking(read_fd, False)
        os.set_blocking(write_fd, True)
        self._reader = FrameReader()
        self.peer_gone = False

    def send(self, obj: Any, kind: int = PICKLE) -> bool:
        if self.peer_gone:
            return False
        try:
            self._write_all(encode_frame(obj, kind))
            return True
        except (BrokenPipeError, OSError) as exc:
            if isinstance(exc, BrokenPipeError) or exc.errno in (errno.EPIPE, errno.EBADF):
                self.peer_gone = True
                return False
            raise

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.write_fd, view)
            view = view[n:]

    def receive(self, timeout_s: float) -> list[Any]:
        """Every frame that arrives within ``timeout_s`` (returns early once one has), decoded."""
        out: list[Any] = []
        if self.peer_gone:
            return out
        ready, _, _ = select.select([self.read_fd], [], [], max(0.0, timeout_s))
        if ready:
            while True:
                try:
                    data = os.read(self.read_fd, 1 << 20)
                except BlockingIOError:
                    break
                if not data:
                    self.peer_gone = True
                    break
                self._reader.feed(data)
        while (f := self._reader.next()) is not None:
            out.append(decode_payload(*f))
        return out

    def close(self) -> None:
        _close(self.read_fd, self.write_fd)
