"""The loop <-> bridge pipes: whole frames in order, a never-blocking loop end, dead peers seen."""

from __future__ import annotations

import os
import random
import threading
import time

import numpy as np
import pytest

from rt_core.controller.pipe_link import (
    HEADER,
    MAX_BACKLOG,
    RAW,
    BridgeEnd,
    LinkError,
    LoopEnd,
    decode_payload,
    make_pipes,
)


def _ends() -> tuple[LoopEnd, BridgeEnd]:
    (down_r, down_w), (up_r, up_w) = make_pipes()
    return LoopEnd(down_r, up_w), BridgeEnd(up_r, down_w)


def _drain(loop: LoopEnd, n: int, timeout_s: float = 10.0) -> list:
    out = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        loop.pump()
        while (f := loop.next_frame()) is not None:
            out.append(decode_payload(*f))
        time.sleep(0.0005)
    return out


def test_frames_of_every_size_arrive_whole_and_in_order_both_ways() -> None:
    loop, bridge = _ends()
    rng = random.Random(4)
    sizes = [0, 1, 5, 4095, 4096, 4097, 65535, 65536, 300_000] + [
        rng.randrange(0, 200_000) for _ in range(30)
    ]
    sent = [("blob", i, np.frombuffer(rng.randbytes(n), np.uint8)) for i, n in enumerate(sizes)]
    # bridge -> loop: the bridge writes (blocking) from a thread, the loop pumps without blocking
    t = threading.Thread(target=lambda: [bridge.send(m) for m in sent])
    t.start()
    got = _drain(loop, len(sent))
    t.join(5.0)
    assert [m[1] for m in got] == list(range(len(sent)))
    assert all(np.array_equal(a[2], b[2]) for a, b in zip(got, sent))
    # loop -> bridge: the loop queues everything at once; pump() writes what fits, the rest waits
    for m in sent:
        assert loop.send(m)
    received: list = []
    deadline = time.monotonic() + 10.0
    while len(received) < len(sent) and time.monotonic() < deadline:
        loop.pump()
        received += bridge.receive(0.001)
    assert [m[1] for m in received] == list(range(len(sent)))
    assert all(np.array_equal(a[2], b[2]) for a, b in zip(received, sent))
    loop.close()
    bridge.close()


def test_the_loop_end_never_blocks_and_counts_what_it_drops() -> None:
    """A bridge that reads nothing: sends and pumps stay fast; past the backlog frames drop."""
    loop, bridge = _ends()
    blob = bytes(100_000)
    worst = 0.0
    for _ in range(int(2 * (MAX_BACKLOG + (1 << 20)) / len(blob)) + 10):
        t0 = time.perf_counter()
        loop.send(blob, RAW)
        loop.pump()
        worst = max(worst, time.perf_counter() - t0)
    assert loop.dropped > 0
    assert loop.backlog <= MAX_BACKLOG + len(blob) + HEADER.size
    assert worst < 0.5  # generous: a blocking write would hang here for ever, not be slow
    loop.close()
    bridge.close()


def test_a_dead_peer_is_seen_on_both_ends() -> None:
    loop, bridge = _ends()
    bridge.close()
    loop.send(("x",))
    for _ in range(3):
        loop.pump()
    assert loop.peer_gone
    assert not loop.send(("y",)) and loop.dropped >= 1
    loop.close()

    loop, bridge = _ends()
    loop.close()
    bridge.receive(0.1)
    assert bridge.peer_gone
    assert bridge.send(("z",)) is False
    bridge.close()


def test_a_malformed_frame_is_an_error_not_a_hang() -> None:
    loop, bridge = _ends()
    # length 0 is impossible: every frame has its kind byte
    os.write(bridge.write_fd, HEADER.pack(0, 0))
    loop.pump()
    with pytest.raises(LinkError):
        loop.next_frame()
    loop2, bridge2 = _ends()
    os.write(bridge2.write_fd, HEADER.pack(10, 7) + bytes(9))  # unknown kind
    loop2.pump()
    with pytest.raises(LinkError):
        loop2.next_frame()
    for e in (loop, bridge, loop2, bridge2):
        e.close()


def test_an_overloaded_loop_still_takes_a_frame_every_max_defer_cycles() -> None:
    """The loop's housekeeping decodes frames only while the cycle has time to spare; on a loop
    that never has any, every ``HOUSEKEEPING_MAX_DEFER``-th call still takes one unit, so a plan
    behind two obstacle changes arrives after 3 x (HOUSEKEEPING_MAX_DEFER + 1) calls, in order.
    With time to spare everything is taken at once, and nothing is forced."""
    from rt_core.controller.main import HOUSEKEEPING_MAX_DEFER, BridgeLink

    def link_with(frames: list) -> tuple[BridgeLink, BridgeEnd]:
        loop, bridge = _ends()
        for fr in frames:
            bridge.send(fr)
        return BridgeLink(loop), bridge

    frames = [("obstacles", {"a": [1]}, []), ("obstacles", {"b": [2]}, []), ("plan", 1.0, "p1")]
    applied: list = []
    link, bridge = link_with(frames)
    calls = 0
    while not link.plans:
        link.housekeeping(lambda: 0.0, lambda oid, ssvs: applied.append(oid))
        calls += 1
        assert calls <= 10 * (HOUSEKEEPING_MAX_DEFER + 1)
    # three frames, each after a run of HOUSEKEEPING_MAX_DEFER calls that did nothing; the two
    # obstacle frames' changes are units of their own
    n_units = 3 + 2
    assert calls == n_units * (HOUSEKEEPING_MAX_DEFER + 1)
    assert applied == ["a", "b"] and list(link.plans) == [(1.0, "p1")]
    assert link.forced == n_units
    for _ in range(3 * HOUSEKEEPING_MAX_DEFER):  # nothing waits: nothing is forced
        link.housekeeping(lambda: 0.0, lambda oid, ssvs: None)
    assert link.forced == n_units
    bridge.close()

    applied.clear()
    link, bridge = link_with(frames)
    link.housekeeping(lambda: 1.0, lambda oid, ssvs: applied.append(oid))
    assert applied == ["a", "b"] and list(link.plans) == [(1.0, "p1")] and link.forced == 0
    bridge.close()
