"""A crossing swing the robot cannot fly is not planned (``planner.max_swing_acceleration``).

The reference for the swing's acceleration is the planned trajectory's positions differentiated
twice by central differences, not the SSTA's own sampling of its spline."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from params import CONFIG
from test_ssta_limits import check_footholds

from perception_stub.timeline import Timeline
from planner.service import StepPlanner
from rt_core.walking.step_sequence import WalkCommand
from rt_core.walking.swing import SwingTrajectory
from rt_core.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "tests" / "scenarios" / "fast_crossing.toml"


def _planner(limit: float) -> tuple[StepPlanner, dict]:
    scn = load_scenario(SCENE)
    w = scn.walk
    cmd = WalkCommand(w.steps, w.step_length, w.step_width, w.step_time)
    sp = StepPlanner(cmd, config=replace(CONFIG.planner, max_swing_acceleration=limit))
    obstacles = {o.id: list(o.ssvs) for o in Timeline.from_scenario(scn).snapshot(0.0).obstacles}
    sp.set_obstacles(obstacles)
    return sp, obstacles


def _peak_acceleration(sp: StepPlanner, i: int) -> float:
    """|d^2 p / dt^2| of the planned swing's positions, central differences over 1 ms."""
    tr = SwingTrajectory.from_points(sp.swing_points(i))
    h = 1e-3
    ts = np.arange(tr.t_liftoff + h, tr.t_touchdown - h, h)
    pos = lambda t: np.array([c.eval_many(t)[:, 0] for c in tr.curves[:3]])  # noqa: E731
    acc = (pos(ts + h) - 2.0 * pos(ts) + pos(ts - h)) / (h * h)
    return float(np.linalg.norm(acc, axis=0).max())


def test_without_the_limit_the_crossing_would_need_a_swing_no_leg_flies():
    sp, _ = _planner(1000.0)
    crossings = sp.ssta_result().crossings
    assert crossings, "the SSTA plans the crossing without the limit"
    assert max(_peak_acceleration(sp, i) for i in crossings) > 60.0


def test_with_the_limit_the_robot_stops_in_front_with_its_feet_off_the_box():
    sp, obstacles = _planner(CONFIG.planner.max_swing_acceleration)
    res = sp.ssta_result()
    assert not res.crossings
    stops = [e for es in res.entries.values() for e in es if e["decision"] == "too_large"]
    assert stops and "m/s^2" in stops[0]["reason"]
    check_footholds(res.landings, obstacles)
    for i in range(len(sp.sequence)):
        if sp.sequence[i].swing is not None:
            assert _peak_acceleration(sp, i) <= CONFIG.planner.max_swing_acceleration


def test_lockstep_the_robot_stops_in_front_without_touching_the_box(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "launch", str(SCENE), "--mode", "lockstep"]
        + ["--json", "--record", str(tmp_path / "run.mcap")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    report = json.loads(run.stdout)
    assert report["collisions"]["robot_obstacle_contacts"] == 0
    assert report["collisions"]["self_contacts"] == 0
    assert not report["walking"]["fell"]
    assert [e["decision"] for e in report["ssta"]][-1] == "too_large"
