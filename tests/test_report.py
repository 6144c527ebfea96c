"""The run report computed from a hand-made recording whose every figure is known."""

import json
import math

import numpy as np
import pytest
from params import PLAIN_PATTERN

from deploy.record.recorder import RunRecorder
from deploy.report.build import build_report, format_text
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
    plans = plan_walk(WalkCommand(n_steps=2, step_length=0.3), PLAIN_PATTERN)
    swings = [p for p in plans if p.swing]
    path = tmp_path / "run.mcap"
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
        rec.write(
            msgs.KEY_EVENTS,
            _msg(
                msgs.KEY_EVENTS, 1.0, kind="contact", a="r_foot", b="box", contact="robot_obstacle"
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
    assert r["inputs"] == {"obstacle_messages": 1, "rejected": 3}
    assert "FAILURE" in format_text(r)


def test_a_truncated_recording_still_reports(recording, tmp_path):
    path, _ = recording
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    r = build_report(cut)
    assert r["recording"]["complete"] is False
    assert r["scenario"] == "handmade"
