"""The run report computed from a hand-made recording whose every figure is known."""

import json
import math

import numpy as np
import pytest
from params import PLAIN_PATTERN

from deploy import cli
from deploy.record.recorder import RunRecorder
from deploy.report.build import ObstaclesRead, build_report, format_text
from rt_core import messages as msgs
from rt_core.walking.pattern import plan_walk
from rt_core.walking.step_sequence import WalkCommand

SCHEMA = {s.key: s.id for s in msgs.SCHEMAS.values()}


def _msg(key, t, **body):
    return {"schema": SCHEMA[key], "t": t, **body}


def _telemetry(cycles, wake):
    n = len(cycles)
    z3, z6 = np.zeros((n, 3)), np.zeros((n, 6))
    return _msg(
        msgs.KEY_TELEMETRY,
        0.0,
        cycle=np.array(cycles),
        t_cycle=0.002 * np.array(cycles),
        wake_latency=np.array(wake),
        compute={"total": np.full(n, 3e-4)},
        w0_F=z6,
        w1_F=z6,
        e_F=z6,
        d_obstacle=np.linspace(0.5, 0.2, n),
        d_self=np.full(n, 0.05),
        active_pairs=np.zeros(n, dtype=int),
        com_ref=z3,
        com_est=z3,
    )


@pytest.fixture()
def recording(tmp_path):
    return write_recording(tmp_path / "run.mcap")


def write_recording(path, contact: bool = True):
    """The hand-made run: 3 steps, 1,000 cycles; with ``contact`` a robot-obstacle contact."""
    plans = plan_walk(WalkCommand(n_steps=2, step_length=0.3), PLAIN_PATTERN)
    swings = [p for p in plans if p.swing]
    # small chunks: a cut at 70 % keeps the first ones (a realtime run closes one every 0.08 s)
    with RunRecorder(path, background_flush=False, chunk_size=64 * 1024) as rec:
        rec.write(
            msgs.KEY_RUN_INFO,
            _msg(
                msgs.KEY_RUN_INFO,
                0.0,
                scenario="handmade",
                mode="realtime",
                rca=True,
                ssta=True,
                steps_planned=len(swings),
                duration=5.0,
            ),
        )
        for p in plans:
            assert rec.write(msgs.KEY_PLAN_STEP, p.to_msg(stamp=p.t_start))
            rec.write(
                msgs.KEY_PLAN_STATS,
                _msg(
                    msgs.KEY_PLAN_STATS,
                    p.t_start,
                    step_index=p.index,
                    plan_time=0.004 if p.index else 0.030,
                    latency=0.005,
                    late=p.index == 0,
                ),
            )
        # touchdowns: 3 mm and 4 mm off in x, one 5 mm off in y, and one far too late to count
        # and the stance foot then 3 mm off in x (the same step seen from it: 0 off), on its
        # foothold (5 mm) and 2 mm off in y (4 mm and 2 mm apart: sqrt(20) mm)
        offsets = [(0.003, 0.0), (0.0, 0.005), (0.004, 0.0)]
        stance_offsets = [(0.003, 0.0), (0.0, 0.0), (0.0, 0.002)]
        for p, (dx, dy), (sx, sy) in zip(swings, offsets, stance_offsets):
            x, y = p.feet_end[p.swing][:2]
            xs, ys = p.feet_end["l" if p.swing == "r" else "r"][:2]
            side = {"r": "right", "l": "left"}[p.swing]
            rec.write(
                msgs.KEY_EVENTS,
                _msg(
                    msgs.KEY_EVENTS,
                    p.t_touchdown + 0.02,
                    kind="touchdown",
                    side=side,
                    position=[x + dx, y + dy, 0.0],
                    yaw=0.0,
                    stance_position=[xs + sx, ys + sy, 0.0],
                ),
            )
        if contact:
            rec.write(
                msgs.KEY_EVENTS,
                _msg(
                    msgs.KEY_EVENTS,
                    1.0,
                    kind="contact",
                    a="r_foot",
                    b="box",
                    contact="robot_obstacle",
                ),
            )
        rec.write(
            msgs.KEY_EVENTS,
            _msg(msgs.KEY_EVENTS, 1.5, kind="contact", a="l_foot", b="r_foot", contact="self"),
        )
        # 1,000 cycles, one skipped (cycle 500 missing), two woken more than 1 ms late
        cycles = [c for c in range(1001) if c != 500]
        wake = np.full(len(cycles), 20e-6)
        wake[10], wake[20] = 1.5e-3, 2.0e-3
        for i in range(0, len(cycles), 100):
            rec.write(msgs.KEY_TELEMETRY, _telemetry(cycles[i : i + 100], wake[i : i + 100]))
        for c in (0.31, 0.12, 0.27):
            rec.write(
                msgs.KEY_TRUTH,
                _msg(
                    msgs.KEY_TRUTH,
                    1.0,
                    base={"pos": [0, 0, 1], "quat": [1, 0, 0, 0]},
                    contacts=[],
                    clearance=c,
                    fell=False,
                ),
            )
        obst = _msg(msgs.KEY_OBSTACLES, 0.5, source="perception", obstacles=[])
        rec.write(msgs.KEY_OBSTACLES, obst)
        # rejected by the recorder, not counted
        rec.write(msgs.KEY_OBSTACLES, {**obst, "obstacles": "bad"})
        key = msgs.sys_key("status", "controller")
        assert rec.write(
            key,
            {
                "schema": "lola.status/1",
                "t": 4.0,
                "process": "controller",
                "state": "stopped",
                "rejected": {"lola/env/obstacles": {"not_finite": 2, "wrong_type": 1}},
            },
        )
    return path, swings


def test_report_figures(recording):
    path, swings = recording
    r = build_report(path)
    json.dumps(r)  # plain JSON
    assert (
        r["schema"] == "lola.report/1" and r["scenario"] == "handmade" and r["mode"] == "realtime"
    )
    w = r["walking"]
    assert w["steps_planned"] == len(swings) == 3
    assert w["steps_completed"] == 3
    assert w["touchdown_error_m"]["max"] == pytest.approx(0.005)
    assert w["touchdown_error_m"]["mean"] == pytest.approx(0.004)
    assert w["step_error_m"]["max"] == pytest.approx(0.005)
    assert w["step_error_m"]["mean"] == pytest.approx((0.0 + 0.005 + math.sqrt(20) * 1e-3) / 3)
    assert not w["fell"]
    c = r["collisions"]
    assert c["robot_obstacle_contacts"] == 1 and c["self_contacts"] == 1
    assert c["min_true_clearance_m"] == pytest.approx(0.12)
    assert c["min_obstacle_distance_m"] == pytest.approx(0.2)
    assert c["min_self_distance_m"] == pytest.approx(0.05)
    assert not r["success"]  # there was a robot-obstacle contact
    k = r["controller"]
    assert k["cycles"] == 1000
    assert k["deadline_misses"] == 3  # two late wake-ups and one skipped cycle
    assert k["wake_latency_us"]["max"] == pytest.approx(2000.0)
    assert k["compute_us"]["p50"] == pytest.approx(300.0)
    p = r["planner"]
    assert p["plans"] == 4 and p["late_plans"] == 1
    assert p["plan_time_ms"]["max"] == pytest.approx(30.0)
    assert r["inputs"] == {
        "obstacle_messages": 1,
        "rejected": 3,
        "obstacle_sources": {"perception": 1},
        "obstacle_conflicts": 0,
        "obstacle_changes": {},
    }
    assert "FAILURE" in format_text(r)


def test_a_truncated_recording_still_reports(recording, tmp_path):
    path, _ = recording
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    r = build_report(cut)
    assert r["recording"]["complete"] is False
    assert r["scenario"] == "handmade"


# ---- lola report: what it refuses, and its exit status ------------------------------------------


def _report(path, capsys) -> tuple[int, str, str]:
    code = cli.main(["report", str(path)])
    out, err = capsys.readouterr()
    return code, out, err


def _mcap_without_our_metadata(path) -> None:
    """A valid MCAP file of someone else's: one JSON channel, no lola.run, no lola topics."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="someone else")
        schema = w.register_schema("point", "jsonschema", b"{}")
        ch = w.register_channel("/points", "json", schema)
        for i in range(10):
            w.add_message(ch, log_time=i, data=json.dumps({"x": i}).encode(), publish_time=i)
        w.add_metadata("other", {"k": "v"})
        w.finish()


def _only_run_info(path) -> None:
    """Our recording of a group that never ran: the run information, no controller cycles."""
    with RunRecorder(path, metadata={"scenario": "flat"}, background_flush=False) as rec:
        rec.write(
            msgs.KEY_RUN_INFO,
            _msg(
                msgs.KEY_RUN_INFO,
                0.0,
                scenario="flat",
                mode="realtime",
                rca=True,
                ssta=True,
                steps_planned=3,
                duration=5.0,
            ),
        )


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda p, real: p.write_bytes(b""), "empty file"),
        (lambda p, real: p.write_text("hello\n"), "not an MCAP recording"),
        (lambda p, real: p.write_text(""), "empty file"),
        (lambda p, real: p.write_bytes(real[:4]), "truncated MCAP header"),
        (lambda p, real: p.write_bytes(real[:8]), "truncated MCAP header"),
        (lambda p, real: p.write_bytes(real[:13]), "truncated MCAP header"),
        (lambda p, real: p.write_bytes(real[:24]), "truncated MCAP header"),
        (lambda p, real: p.write_bytes(real[:400]), "no run metadata"),
        (lambda p, real: p.write_bytes(b"\x89MCAP0\r\n\x02" + bytes(40)), "no header record"),
        (lambda p, real: _mcap_without_our_metadata(p), "no run metadata"),
        (lambda p, real: _only_run_info(p), "no controller cycles"),
    ],
    ids=[
        "empty",
        "text",
        "empty-text",
        "cut-4",
        "cut-8",
        "cut-13",
        "cut-24",
        "cut-400",
        "bad-record",
        "foreign-mcap",
        "no-cycles",
    ],
)
def test_report_refuses_what_is_no_recording_of_a_run(tmp_path, capsys, make, words) -> None:
    real = write_recording(tmp_path / "real.mcap", contact=False)[0].read_bytes()
    bad = tmp_path / "bad.mcap"
    make(bad, real)
    code, out, err = _report(bad, capsys)
    assert code == 2, (code, out, err)
    assert out == "" and "SUCCESS" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"lola report: {bad}: "), err
    assert words in err, err


def test_report_exit_status_says_success_or_failure(tmp_path, capsys) -> None:
    ok, _ = write_recording(tmp_path / "ok.mcap", contact=False)
    code, out, _ = _report(ok, capsys)
    assert code == 0 and "SUCCESS" in out
    failed, _ = write_recording(tmp_path / "contact.mcap", contact=True)
    code, out, _ = _report(failed, capsys)
    assert code == 1 and "FAILURE" in out
    code, _, err = _report(tmp_path / "nowhere.mcap", capsys)
    assert code == 2 and "no such recording" in err


def test_success_needs_a_walk_the_recording_shows(tmp_path) -> None:
    """Cycles but no truth, or no step planned: not a success, even with nothing going wrong."""
    path = tmp_path / "bare.mcap"
    with RunRecorder(path, background_flush=False) as rec:
        rec.write(
            msgs.KEY_RUN_INFO,
            _msg(
                msgs.KEY_RUN_INFO,
                0.0,
                scenario="bare",
                mode="realtime",
                rca=True,
                ssta=True,
                steps_planned=0,
                duration=5.0,
            ),
        )
        rec.write(msgs.KEY_TELEMETRY, _telemetry(list(range(100)), np.zeros(100)))
    r = build_report(path)
    assert r["walking"]["steps_planned"] == 0 and r["controller"]["cycles"] == 100
    assert r["success"] is False


def test_the_report_reads_obstacles_as_the_union_over_sources() -> None:
    """Per-source counts, and a conflict when two sources claim one id at once (counted once)."""
    read = ObstaclesRead()

    def snap(source, t, *ids):
        return {"source": source, "t": t, "obstacles": [{"id": i} for i in ids]}

    for k in range(10):
        t = 0.05 * k
        read.add(snap("perception", t, "box"))
        read.add(snap("eco", t + 0.01, "eco-1", "box" if k >= 5 else "eco-2"))
    assert read.messages == 20 and read.sources == {"perception": 10, "eco": 10}
    assert read.union.conflicts == 1
    items, owner = read.union.union()
    assert owner == {"box": "eco", "eco-1": "eco"}  # "eco" sorts before "perception"
