"""The recorder: MCAP content, flushing that bounds the loss, reading cut files, the process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import msgpack
import pytest
import zenoh
from mcap.reader import SeekingReader

from deploy.record.mcap_read import Recording
from deploy.record.recorder import REJECTED_TOPIC, RunRecorder
from rt_core import messages as m
from rt_core import zenoh_config as zc

ROOT = Path(__file__).resolve().parents[1]


def walk(i: int) -> dict:
    return {
        "schema": "lola.walk_cmd/1",
        "t": 100.0 + i,
        "steps": i,
        "step_length": 0.3,
        "step_time": 1.0,
    }


def obstacles(t: float) -> dict:
    return {
        "schema": "lola.obstacles/1",
        "t": t,
        "source": "perception",
        "obstacles": [
            {
                "id": "box",
                "stamp": t - 0.05,
                "parts": [
                    {
                        "type": "line",
                        "points": [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]],
                        "radius": 0.1,
                    }
                ],
            }
        ],
    }


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def tmp(tmp_path: Path) -> Path:
    return tmp_path


# ------------------------------------------------------------------------------- in-process


def test_messages_channels_schemas_and_times(tmp: Path) -> None:
    path = tmp / "run.mcap"
    with RunRecorder(path, metadata={"scenario": "exp1"}, background_flush=False) as rec:
        for i in range(5):
            assert rec.write(m.KEY_WALK, walk(i), t=10.0 + i)
        assert rec.write(m.KEY_OBSTACLES, obstacles(2.5), t=20.0)
    # read with mcap's own reader: channel encodings and JSON Schemas as Foxglove needs them
    with open(path, "rb") as f:
        r = SeekingReader(f)
        summary = r.get_summary()
        assert summary is not None
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {m.KEY_WALK, m.KEY_OBSTACLES}
        for topic, c in channels.items():
            assert c.message_encoding == "json"
            schema = summary.schemas[c.schema_id]
            assert schema.encoding == "jsonschema"
            js = json.loads(schema.data)
            assert js["title"] == schema.name and js["type"] == "object"
        assert summary.schemas[channels[m.KEY_OBSTACLES].schema_id].name == "lola.obstacles/1"
        msgs = [
            (c.topic, msg.log_time, msg.publish_time, json.loads(msg.data))
            for _, c, msg in r.iter_messages(log_time_order=False)
        ]
        meta = {x.name: x.metadata for x in r.iter_metadata()}
    assert [x[3]["steps"] for x in msgs if x[0] == m.KEY_WALK] == [0, 1, 2, 3, 4]
    topic, log_ns, pub_ns, data = msgs[5]
    assert topic == m.KEY_OBSTACLES and log_ns == 20_000_000_000 and pub_ns == 2_500_000_000
    assert data["obstacles"][0]["parts"][0]["points"] == [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]]
    assert msgs[0][1] == 10_000_000_000 and msgs[0][2] == 100_000_000_000
    assert meta["lola.run"] == {"scenario": "exp1"}
    assert json.loads(meta["lola.recorder"]["messages"]) == {m.KEY_WALK: 5, m.KEY_OBSTACLES: 1}


def test_invalid_messages_are_counted_not_recorded_on_their_channel(tmp: Path) -> None:
    path = tmp / "run.mcap"
    with RunRecorder(path, background_flush=False) as rec:
        assert rec.write(m.KEY_WALK, walk(1), t=1.0)
        assert not rec.write(m.KEY_WALK, {**walk(2), "step_time": -1.0}, t=2.0)
        assert not rec.write_payload(m.KEY_OBSTACLES, b"\xc1", t=3.0)
        assert not rec.write_payload("lola/elsewhere", msgpack.packb(walk(3)), t=4.0)
        assert rec.write_payload(m.KEY_WALK, msgpack.packb(walk(4)), t=5.0)
        summary = rec.summary()
    assert summary["rejected"] == {
        m.KEY_WALK: {"out_of_range": 1},
        m.KEY_OBSTACLES: {"not_msgpack": 1},
        "lola/elsewhere": {"unknown_channel": 1},
    }
    got = Recording(path).by_topic()
    assert [x.data["steps"] for x in got[m.KEY_WALK]] == [1, 4]
    rejected = [x.data for x in got[REJECTED_TOPIC]]
    assert [(r["channel"], r["reason"]) for r in rejected] == [
        (m.KEY_WALK, "out_of_range"),
        (m.KEY_OBSTACLES, "not_msgpack"),
        ("lola/elsewhere", "unknown_channel"),
    ]
    assert "step_time" in rejected[0]["detail"]


def _on_disk(path: Path) -> Recording:
    """What a reader would find if the writer were killed now: a copy of the bytes on disk."""
    cut = path.with_suffix(".cut.mcap")
    cut.write_bytes(path.read_bytes())
    rec = Recording(cut)
    rec.messages_read = [x.data["steps"] for x in rec.messages(m.KEY_WALK)]
    return rec


def test_a_message_stays_in_memory_at_most_one_flush_interval(tmp: Path) -> None:
    clock = FakeClock()
    path = tmp / "run.mcap"
    # binary-exact times
    rec = RunRecorder(path, flush_interval=0.125, background_flush=False, clock=clock)
    try:
        rec.write(m.KEY_WALK, walk(0))
        clock.now += 0.0625
        rec.write(m.KEY_WALK, walk(1))
        assert _on_disk(path).messages_read == []  # the chunk is still in memory: a kill loses both
        clock.now += 0.0625
        # the oldest message is one interval old: the chunk goes to disk
        rec.write(m.KEY_WALK, walk(2))
        assert _on_disk(path).messages_read == [0, 1, 2]
        clock.now += 0.0625
        rec.write(m.KEY_WALK, walk(3))
        rec.tick()  # nothing old enough
        assert _on_disk(path).messages_read == [0, 1, 2]
        clock.now += 0.125
        rec.tick()  # no new message, but the pending one has waited long enough
        cut = _on_disk(path)
        assert cut.messages_read == [0, 1, 2, 3]
        assert cut.truncated and cut.error
    finally:
        rec.close()
    full = Recording(path)
    assert [x.data["steps"] for x in full.messages()] == [0, 1, 2, 3]
    assert not full.truncated and full.error is None


def test_large_bursts_are_chunked_by_size(tmp: Path) -> None:
    clock = FakeClock()
    path = tmp / "run.mcap"
    with RunRecorder(path, chunk_size=4096, background_flush=False, clock=clock) as rec:
        for i in range(300):
            rec.write(m.KEY_WALK, walk(i))
    with open(path, "rb") as f:
        assert SeekingReader(f).get_summary().statistics.chunk_count > 5


def test_chunk_indexes_are_kept_packed_and_the_summary_indexes_every_chunk(tmp: Path) -> None:
    """The summary's chunk indexes (written from the packed store) locate every chunk: a reader that
    seeks by them finds every message, and each index matches the chunk record at its offset.
    And they cost under 100 bytes per chunk in memory (about 410 as mcap's own records)."""
    import tracemalloc

    from mcap.reader import make_reader

    clock = FakeClock()
    path = tmp / "run.mcap"
    n = 2000
    with RunRecorder(path, flush_interval=0.08, background_flush=False, clock=clock) as rec:
        rec.write(m.KEY_WALK, walk(0))
        tracemalloc.start()
        before = tracemalloc.take_snapshot()
        for i in range(1, n):
            clock.now += 0.1  # every message finds the one before older than the flush interval
            rec.write(m.KEY_WALK, walk(i))
        after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        grown = sum(d.size_diff for d in after.compare_to(before, "filename"))
    with open(path, "rb") as f:
        summary = SeekingReader(f).get_summary()
        indexes = summary.chunk_indexes
        assert summary.statistics.chunk_count == len(indexes) >= n // 2  # two messages per chunk
        for ci in indexes[:: max(1, len(indexes) // 50)]:
            f.seek(ci.chunk_start_offset)
            assert f.read(1) == b"\x06"  # the chunk record's opcode, where the index says
        assert all(
            a.message_start_time <= b.message_start_time for a, b in zip(indexes, indexes[1:])
        )
        f.seek(0)
        steps = [json.loads(msg.data)["steps"] for _, _, msg in make_reader(f).iter_messages()]
    assert steps == list(range(n))
    assert grown / len(indexes) < 100, f"{grown / len(indexes):.0f} B per chunk"


def test_cut_files_read_up_to_the_last_complete_chunk(tmp: Path) -> None:
    clock = FakeClock()
    path = tmp / "run.mcap"
    n = 60
    with RunRecorder(path, flush_interval=0.1, background_flush=False, clock=clock) as rec:
        for i in range(n):
            rec.write(m.KEY_WALK, walk(i), t=float(i))
            clock.now += 0.026  # a chunk of about four messages every 0.1 s
    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = SeekingReader(f).get_summary().chunk_indexes
    # independent expectation from mcap's index: a cut keeps the messages of every chunk that ends
    # before it
    ends = [(c.chunk_start_offset + c.chunk_length, c.message_end_time) for c in chunks]
    assert len(ends) > 10

    def expected(cut: int) -> int:
        done = [end_time for end, end_time in ends if end <= cut]
        return int(max(done) // 1_000_000_000) + 1 if done else 0

    offsets = sorted(
        {0, 1, 8, 30, len(data) // 3, len(data) // 2, len(data) - 1, len(data) - 30}
        | {end for end, _ in ends[:: max(1, len(ends) // 5)]}
        | {end - 1 for end, _ in ends[:: max(1, len(ends) // 5)]}
    )
    previous = 0
    for cut in offsets:
        p = tmp / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        rec = Recording(p)
        steps = [x.data["steps"] for x in rec.messages()]
        assert steps == list(range(len(steps))), f"cut at {cut}: not a prefix in order"
        assert len(steps) == rec.count
        if cut < len(data) - 30:  # before the summary: whole chunks only
            assert len(steps) == expected(cut), f"cut at {cut}"
        assert len(steps) >= previous
        previous = len(steps)
        assert rec.truncated and rec.error, f"cut at {cut} not reported"
        assert "messages read, file cut short" in rec.describe()
    whole = Recording(path)
    assert sum(1 for _ in whole.messages()) == n and not whole.truncated


def test_closed_recorder_refuses_writes(tmp: Path) -> None:
    rec = RunRecorder(tmp / "run.mcap", background_flush=False)
    rec.close()
    with pytest.raises(RuntimeError, match="closed"):
        rec.write(m.KEY_WALK, walk(0))
    with pytest.raises(ValueError, match="flush_interval"):
        RunRecorder(tmp / "x.mcap", flush_interval=0.0)


# ----------------------------------------------------------------------------- the process


@pytest.fixture
def run_dir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="lola-r-", dir="/tmp") as d:
        yield Path(d)


def _wait(cond, what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.02)


def _record_some(run_dir: Path, out: Path, n: int) -> tuple[subprocess.Popen, zenoh.Session]:
    session = zenoh.open(zc.one_host_config(run_dir, "launcher"))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "deploy.record.recorder",
            str(out),
            "--run-dir",
            str(run_dir),
            "--meta",
            "scenario=test",
        ],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
    )
    pub = session.declare_publisher(m.KEY_WALK)
    _wait(
        lambda: pub.matching_status.matching or proc.poll() is not None, "the recorder's subscriber"
    )
    assert proc.poll() is None, proc.stderr.read()
    for i in range(n):
        pub.put(m.encode(walk(i), m.KEY_WALK))
    session.put(m.KEY_OBSTACLES, msgpack.packb({**obstacles(1.0), "t": float("nan")}))
    pub.undeclare()

    def all_on_disk() -> bool:  # the recorder flushes even when idle: everything reaches the disk
        return out.exists() and sum(1 for _ in _copy(out).messages(m.KEY_WALK)) == n

    _wait(all_on_disk, f"{n} messages on disk")
    return proc, session


def _copy(path: Path) -> Recording:
    cut = path.with_suffix(".copy.mcap")
    cut.write_bytes(path.read_bytes())
    return Recording(cut)


def test_recorder_process_finishes_cleanly_on_sigterm(run_dir: Path, tmp: Path) -> None:
    out = tmp / "run.mcap"
    proc, session = _record_some(run_dir, out, 50)
    try:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0, proc.stderr.read()
    finally:
        session.close()
    rec = Recording(out)
    got = rec.by_topic()
    assert not rec.truncated and rec.is_complete()
    assert [x.data["steps"] for x in got[m.KEY_WALK]] == list(range(50))
    assert [x.data["reason"] for x in got[REJECTED_TOPIC]] == ["not_finite"]
    states = [x.data["state"] for x in got["lola/sys/status/recorder"]]
    assert states[0] == "running" and states[-1] == "stopped"
    assert got["lola/sys/status/recorder"][-1].data["rejected"] == {
        m.KEY_OBSTACLES: {"not_finite": 1}
    }
    assert rec.metadata["lola.run"] == {"scenario": "test"}
    assert all(x.log_time > 1e9 for x in got[m.KEY_WALK])  # receive time: wall clock
    assert [x.publish_time for x in got[m.KEY_WALK]] == [
        pytest.approx(100.0 + i) for i in range(50)
    ]


def test_recorder_killed_hard_leaves_a_readable_file(run_dir: Path, tmp: Path) -> None:
    out = tmp / "run.mcap"
    proc, session = _record_some(run_dir, out, 30)
    try:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        session.close()
    rec = Recording(out)
    steps = [x.data["steps"] for x in rec.messages(m.KEY_WALK)]
    assert steps == list(range(30))
    assert rec.truncated and not rec.is_complete()
