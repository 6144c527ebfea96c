"""Actuator bus: layout, sequence lock under a concurrent writer process, header checks, stale
segments, cleanup on SIGTERM, and a lockstep exchange between two real processes."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from rt_core.bus.errors import BusError, BusInUseError, BusLayoutError, StaleSegmentError
from rt_core.bus.layout import (
    COMMAND_FIELDS,
    DEFAULT_LAYOUT,
    HEADER_DTYPE,
    HORIZON_KNOTS,
    MODE_POSITION,
    STATE_FIELDS,
    STATUS_LOCKSTEP,
    BusLayout,
    Field,
)
from rt_core.bus.segment import ShmBus, new_run_id, segment_path
from rt_core.bus.seqlock import SeqlockBlock, select_fence
from rt_core.bus.sides import BlockReader, new_record
from rt_core.model.robot_model import ACTUATED_JOINTS

SPAWN = mp.get_context("spawn")


@pytest.fixture
def run_id() -> str:
    rid = new_run_id()
    yield rid
    for p in (
        segment_path(rid),
        Path(f"{segment_path(rid)}.to-ctrl"),
        Path(f"{segment_path(rid)}.to-sim"),
    ):
        if p.exists():
            p.unlink()


# ----------------------------------------------------------------------------------- layout


def test_state_payload_is_the_c_struct_of_the_field_list():
    """Offsets as a C compiler lays out the struct (8-byte fields, then the trailing u32, padded to
    8)."""
    dt = DEFAULT_LAYOUT.state_dtype
    expect = {
        "counter": 0,
        "publish_ns": 8,
        "sim_time": 16,
        "q": 24,
        "qd": 24 + 192,
        "foot_ft": 408,
        "imu_quat": 504,
        "gyro": 536,
        "accel": 560,
        "status": 584,
    }
    assert {n: dt.fields[n][1] for n in dt.names} == expect
    assert dt.itemsize == 592
    assert dt["q"].shape == (24,) and dt["foot_ft"].shape == (2, 6) and dt["imu_quat"].shape == (4,)
    cd = DEFAULT_LAYOUT.command_dtype
    assert {n: cd.fields[n][1] for n in cd.names} == {
        "counter": 0,
        "state_counter": 8,
        "heartbeat": 16,
        "q_ref": 24,
        "qd_ref": 216,
        "mode": 408,
        "horizon_n": 412,
        "horizon_dt": 416,
        "q_horizon": 424,
    }
    assert cd["q_horizon"].shape == (HORIZON_KNOTS, 24)
    assert cd.itemsize == 424 + 8 * 24 * HORIZON_KNOTS


def test_segment_offsets_put_each_block_on_its_own_cache_lines():
    L = DEFAULT_LAYOUT
    assert L.state_offset == 256 and L.state_size == 64 + 640
    payload = -(-L.command_dtype.itemsize // 64) * 64  # the command payload in whole lines
    assert L.command_offset == 256 + 704 and L.command_size == 64 + payload
    assert L.total_size == 256 + 704 + 64 + payload
    assert HEADER_DTYPE.itemsize <= 256


@pytest.mark.parametrize("change", ["rename", "reshape", "retype", "joints"])
def test_layout_hash_changes_with_any_field_or_joint_change(change):
    fields = list(STATE_FIELDS)
    joints = ACTUATED_JOINTS
    if change == "rename":
        fields[2] = Field("sim_t", "<f8")
    elif change == "reshape":
        fields[5] = Field("foot_ft", "<f8", (12,))
    elif change == "retype":
        fields[9] = Field("status", "<u8")
    else:
        joints = joints[1:] + joints[:1]
    other = BusLayout(tuple(fields), COMMAND_FIELDS, joints)
    assert other.layout_hash != DEFAULT_LAYOUT.layout_hash
    assert (
        BusLayout(STATE_FIELDS, COMMAND_FIELDS, ACTUATED_JOINTS).layout_hash
        == DEFAULT_LAYOUT.layout_hash
    )


def test_layout_rejects_bad_field_lists():
    with pytest.raises(ValueError, match="unique"):
        BusLayout(STATE_FIELDS + (Field("q", "<f8"),))
    with pytest.raises(ValueError, match="little-endian"):
        BusLayout(STATE_FIELDS[:-1] + (Field("status", ">u4"),))
    with pytest.raises(ValueError, match="'publish_ns'"):
        BusLayout(tuple(f for f in STATE_FIELDS if f.name != "publish_ns"))


# ------------------------------------------------------------------------- seqlock (one process)


def _block(nbytes: int = 64) -> tuple[SeqlockBlock, np.ndarray, bytearray]:
    buf = bytearray(64 + nbytes)
    dt = np.dtype([("counter", "<u8"), ("x", "<f8", (nbytes // 8 - 1,))])
    return SeqlockBlock(memoryview(buf), 0, dt), np.frombuffer(buf, "<u8", 1), buf


def test_seqlock_counts_writes_and_reports_nothing_before_the_first():
    blk, seq, _ = _block()
    dst = np.zeros(blk.nbytes, np.uint8)
    assert blk.read_into(dst) == 0
    src = np.arange(blk.nbytes, dtype=np.uint8)
    for n in range(1, 4):
        blk.write(src)
        assert int(seq[0]) == 2 * n
        assert blk.read_into(dst) == 2 * n
        assert np.array_equal(dst, src)


def test_seqlock_reader_refuses_a_block_held_odd_by_a_dead_writer():
    blk, seq, _ = _block()
    rec, raw = new_record(blk.dtype)
    rec["counter"] = 7
    blk.write(raw)
    seq[0] = int(seq[0]) + 1  # writer died between its two increments
    dst = np.zeros(blk.nbytes, np.uint8)
    assert blk.read_into(dst, max_retries=50) == -1
    reader = BlockReader(lambda d: blk.read_into(d, max_retries=50), blk.dtype)
    assert reader.read() is False
    assert reader.failed_reads == 1 and reader.stale == 1 and int(reader.record["counter"]) == 0


class _WriteDuringCopy:
    """A destination whose first fill is interrupted by a complete write of a new record."""

    def __init__(self, blk: SeqlockBlock, new: np.ndarray) -> None:
        self.blk, self.new, self.calls = blk, new, 0
        self.data = np.zeros(blk.nbytes, np.uint8)

    def __setitem__(self, key, value) -> None:
        self.data[key] = value
        self.calls += 1
        if self.calls == 1:
            self.blk.write(self.new)


def test_seqlock_reader_retries_when_the_block_changed_during_its_copy():
    blk, seq, _ = _block()
    old, new = np.full(blk.nbytes, 1, np.uint8), np.full(blk.nbytes, 2, np.uint8)
    blk.write(old)
    dst = _WriteDuringCopy(blk, new)
    assert blk.read_into(dst) == 4  # the second attempt, after the interfering write
    assert dst.calls == 2 and np.array_equal(dst.data, new)


# ------------------------------------------------------------------- seqlock (two processes)

BIG_LAYOUT = BusLayout(
    state_fields=(Field("counter", "<u8"), Field("publish_ns", "<i8"), Field("big", "<f8", (8192,)))
)


def _pattern_writer(run_id: str, big: bool, stop, out) -> None:
    """Publish states whose every numeric element equals the state counter, until told to stop."""
    bus = ShmBus.attach(run_id, layout=BIG_LAYOUT if big else DEFAULT_LAYOUT)
    k = 0
    try:
        sim = bus.sim_side()
        st = sim.state
        names = [f for f in st.dtype.names if f not in ("counter", "publish_ns")]
        while k < 2_000_000 and not (k % 16 == 0 and stop.is_set()):
            k += 1
            for f in names:
                st[f] = k
            sim.publish_state(wake=False)
    finally:
        out.put(k)
        bus.close()


@pytest.mark.parametrize(
    "big,fence",
    [(False, "auto"), (False, "always"), (True, "auto")],
    ids=["state-block", "state-block-libatomic-fence", "64KiB-block"],
)
def test_reader_never_sees_a_torn_record_under_a_concurrent_writer_process(
    run_id, monkeypatch, big, fence
):
    """Every element of every record equals its counter; the reader stops the writer after 500
    records."""
    monkeypatch.setenv("LOLA_BUS_FENCE", fence)
    bus = ShmBus.create(run_id, layout=BIG_LAYOUT if big else DEFAULT_LAYOUT)
    try:
        ctl = bus.controller_side()
        stop, out = SPAWN.Event(), SPAWN.Queue()
        proc = SPAWN.Process(target=_pattern_writer, args=(run_id, big, stop, out))
        proc.start()
        names = [f for f in ctl.state.dtype.names if f not in ("counter", "publish_ns")]
        seen, last, torn = 0, 0, []

        def check() -> None:
            nonlocal seen, last
            k = int(ctl.state["counter"])
            assert k > last, "counter went backwards"
            seen, last = seen + 1, k
            torn.extend((k, f) for f in names if not np.all(ctl.state[f] == k))

        while proc.is_alive():
            if ctl.read_state():
                check()
                if seen == 500:
                    stop.set()
        if ctl.read_state():  # the writer has exited: its last record
            check()
        written = out.get(timeout=10)
        proc.join()
        assert proc.exitcode == 0
        assert torn == []
        assert (
            seen >= 500 and last == written
        )  # the reader overlapped the writer; the final record is intact
    finally:
        bus.close()


# ------------------------------------------------------------------------ header checks


def _patch_header(path: Path, field: str, value) -> None:
    off = HEADER_DTYPE.fields[field][1]
    dt = HEADER_DTYPE.fields[field][0]
    with open(path, "r+b") as f:
        f.seek(off)
        f.write(np.array(value, dtype=dt).tobytes())


def test_attach_reads_what_the_creator_wrote(run_id):
    with ShmBus.create(run_id, lockstep=True, period_s=0.001) as bus:
        sim = bus.sim_side()
        with ShmBus.attach(run_id) as other:
            ctl = other.controller_side()
            assert (
                other.lockstep and other.period_s == pytest.approx(0.001) and other.run_id == run_id
            )
            sim.state["q"][:] = np.linspace(-1, 1, 24)
            sim.state["foot_ft"][1, 2] = 412.5
            sim.state["imu_quat"][:] = (1, 0, 0, 0)
            assert ctl.read_state() is False and ctl.state_stale == 1  # nothing published yet
            assert sim.publish_state() == 1
            assert ctl.read_state() is True and ctl.state_stale == 0
            assert np.array_equal(ctl.state["q"], np.linspace(-1, 1, 24))
            assert (
                ctl.state["foot_ft"][1, 2] == 412.5 and int(ctl.state["status"]) & STATUS_LOCKSTEP
            )
            assert [ctl.read_state() for _ in range(3)] == [False] * 3 and ctl.state_stale == 3
            ctl.command["q_ref"][:] = 0.25
            ctl.command["mode"] = MODE_POSITION
            assert ctl.publish_command() == 1
            assert sim.read_command() is True
            assert (
                int(sim.command["state_counter"]) == 1 and int(sim.command["mode"]) == MODE_POSITION
            )
            assert np.all(sim.command["q_ref"] == 0.25)


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("magic", b"NOTABUS!", "not a lola actuator bus segment"),
        ("version", 99, "layout version 99, this build reads version 1"),
        ("layout_hash", 12345, "layout hash 0x0000000000003039 differs"),
        (
            "command_size",
            64,
            f"header command_size = 64, this build expects {DEFAULT_LAYOUT.command_size}",
        ),
    ],
)
def test_attach_rejects_a_header_that_differs(run_id, field, value, message):
    with ShmBus.create(run_id) as bus:
        _patch_header(bus.path, field, value)
        with pytest.raises(BusLayoutError, match=message):
            ShmBus.attach(run_id, timeout_s=0)


def test_attach_rejects_a_segment_built_from_another_field_list(run_id):
    other = BusLayout(STATE_FIELDS + (Field("extra", "<f8", (3,)),))
    with ShmBus.create(run_id, layout=other):
        with pytest.raises(BusLayoutError, match="different field lists or joint orders"):
            ShmBus.attach(run_id, timeout_s=0)


def test_attach_rejects_a_truncated_segment(run_id):
    with ShmBus.create(run_id) as bus:
        os.truncate(bus.path, 100)
        with pytest.raises(BusLayoutError, match="100 bytes, too small"):
            ShmBus.attach(run_id, timeout_s=0)


def test_bad_arguments_are_named(run_id):
    with pytest.raises(ValueError, match="run id must be"):
        ShmBus.create("../etc")
    with pytest.raises(ValueError, match="period_s must be"):
        ShmBus.create(run_id, period_s=0)
    with pytest.raises(BusError, match="no actuator bus segment appeared within 0 s"):
        ShmBus.attach(run_id, timeout_s=0)
    with pytest.raises(BusError, match="LOLA_BUS_FENCE"):
        select_fence("sometimes")


# ----------------------------------------------------------------- lifetime and stale segments


def _create_and_wait(run_id: str, ready) -> None:
    ShmBus.create(run_id).sim_side().publish_state()
    ready.set()
    time.sleep(60)


def _start_creator(run_id: str):
    ready = SPAWN.Event()
    proc = SPAWN.Process(target=_create_and_wait, args=(run_id, ready))
    proc.start()
    assert ready.wait(30)
    return proc


def test_segment_of_a_killed_run_is_detected_and_replaced(run_id):
    proc = _start_creator(run_id)
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()
    path = segment_path(run_id)
    assert path.exists()  # SIGKILL leaves it behind
    with pytest.raises(StaleSegmentError, match=f"its creator \\(pid {proc.pid}\\) is gone"):
        ShmBus.attach(run_id, timeout_s=0)
    with pytest.warns(
        RuntimeWarning, match=f"replacing stale actuator bus segment .*pid {proc.pid}"
    ):
        bus = ShmBus.create(run_id)
    with bus:
        hdr = np.fromfile(path, dtype=HEADER_DTYPE, count=1)[0]
        assert int(hdr["creator_pid"]) == os.getpid()
        with ShmBus.attach(run_id, timeout_s=0) as other:
            assert other.controller_side().read_state() is False  # the old state is not reused


def test_a_live_segment_is_not_taken_over(run_id):
    proc = _start_creator(run_id)
    try:
        with pytest.raises(BusInUseError, match=f"live process {proc.pid}"):
            ShmBus.create(run_id)
    finally:
        proc.terminate()
        proc.join()


def test_sigterm_unlinks_segment_and_fifos(run_id):
    proc = _start_creator(run_id)
    path = segment_path(run_id)
    assert path.exists() and Path(f"{path}.to-ctrl").exists() and Path(f"{path}.to-sim").exists()
    os.kill(proc.pid, signal.SIGTERM)
    proc.join(10)
    assert proc.exitcode == 128 + signal.SIGTERM
    assert (
        not path.exists()
        and not Path(f"{path}.to-ctrl").exists()
        and not Path(f"{path}.to-sim").exists()
    )


def test_close_unlinks_and_the_attached_side_sees_it(run_id):
    bus = ShmBus.create(run_id)
    other = ShmBus.attach(run_id)
    assert not other.peer_closed
    bus.close()
    assert other.peer_closed
    assert not segment_path(run_id).exists()
    other.close()
    with pytest.raises(BusError, match="closed"):
        other.controller_side()


def test_a_garbage_file_under_the_name_is_replaced(run_id):
    segment_path(run_id).write_bytes(b"x" * 10)
    with pytest.warns(RuntimeWarning, match="not a complete lola bus segment"):
        ShmBus.create(run_id).close()


# ----------------------------------------------------------------------------- lockstep


def _lockstep_sim(run_id: str, n: int, q) -> None:
    """Simhost: publish state k, wait for the command answering k, check it, 'step', publish k+1."""
    problems: list[str] = []
    answered: list[int] = []
    bus = ShmBus.create(run_id, lockstep=True)
    try:
        sim = bus.sim_side()
        sim.state["q"][:] = 1.0
        k = sim.publish_state()
        while k <= n:
            if not sim.wait_command(answering=k, timeout_s=10.0):
                problems.append(f"no command answering state {k}")
                break
            c = sim.command
            answered.append(int(c["state_counter"]))
            if int(c["counter"]) != k:
                problems.append(f"command counter {int(c['counter'])} for state {k}")
            if not np.all(c["q_ref"] == 10.0 * k):
                problems.append(f"command for state {k} carries q_ref {c['q_ref'][0]}")
            if k == n:
                break
            sim.state["q"][:] = k + 1
            sim.state["sim_time"] = k * 0.002
            k = sim.publish_state()
        # keep the segment until the controller has read the last answer's result
        time.sleep(0.2)
    finally:
        q.put((answered, problems))
        bus.close()


def test_lockstep_exchange_between_two_processes_loses_and_repeats_no_cycle(run_id):
    n = 400
    q = SPAWN.Queue()
    proc = SPAWN.Process(target=_lockstep_sim, args=(run_id, n, q))
    proc.start()
    seen: list[int] = []
    try:
        bus = ShmBus.attach(run_id, timeout_s=30)
        with bus:
            ctl = bus.controller_side()
            assert ctl.lockstep
            last = 0
            for _ in range(n):
                assert ctl.wait_state(newer_than=last, timeout_s=10.0), f"no state after {last}"
                k = int(ctl.state["counter"])
                assert np.all(ctl.state["q"] == k)
                seen.append(k)
                last = k
                ctl.command["q_ref"][:] = 10.0 * k
                ctl.command["mode"] = MODE_POSITION
                ctl.publish_command()
        answered, problems = q.get(timeout=30)
    finally:
        proc.join(30)
    assert proc.exitcode == 0
    assert problems == []
    assert seen == list(range(1, n + 1))
    assert answered == list(range(1, n + 1))


def test_wait_times_out_and_counts_as_stale(run_id):
    with ShmBus.create(run_id) as bus:
        ctl = bus.controller_side()
        assert ctl.wait_state(timeout_s=0.01) is False
        assert ctl.state_stale == 1
