"""The paper's two experiments in MuJoCo physics, with and without RCA, judged by the simulator.

Lockstep runs of the built-in scenarios (deterministic, one process, about 7 s each):

- exp1 (a 0.2 m box across the right foot's path, stepped over): with RCA the walk succeeds with
  no robot-obstacle contact and a positive true clearance; the SSTA-only baseline (``rca=False``)
  hits the box and falls, so RCA is better than the baseline by the simulator's ground truth.
- exp2 (an upright 0.3 m triangle in the path of both feet, passed beside): with RCA the walk
  succeeds, the controller's SSV distances stay positive and further apart than without RCA, and
  the true clearance is not worse than the baseline's by more than 1 mm. (Both are set by the
  landing behind the prism: the SSTA's foothold margin, the same with and without RCA;
  docs/rca.md.)

The re-planning (eq. 14), from the recorded telemetry of every cycle: over the last
``replan_time`` before each planned touchdown no coordinate of e_F = w1_F - w0_F changes sign
(no overshoot of zero), and at the touchdown e_F is zero, i.e. the modified reference lands on
the ideal foothold; and the real feet, by the simulator's touchdowns, land within 5 mm of the
ideal footholds (the issue's bound; docs/control.md for what it takes).
"""

from __future__ import annotations

import numpy as np
import pytest
from params import CONFIG

from deploy.lockstep import LockstepRun, RunOptions
from deploy.report.build import build_report, load_run
from rt_core.model.robot_model import RobotModel
from rt_core.world.scenario import load_scenario

REPLAN_TIME = CONFIG.controller.rca.replan_time


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


@pytest.fixture(scope="module")
def runs(robot, tmp_path_factory):
    """{(scenario, rca): (report, run data)} for exp1 and exp2, with and without RCA."""
    out = {}
    for name in ("exp1", "exp2"):
        for rca in (True, False):
            rec = tmp_path_factory.mktemp(f"{name}-{rca}") / "run.mcap"
            # the ideal plant: these are the deterministic figures of the paper's experiments
            opts = RunOptions(load_scenario(name), record=rec, rca=rca, plant="ideal")
            LockstepRun(opts, robot).run()
            out[name, rca] = build_report(rec), load_run(rec)
    return out


def test_exp1_with_rca_steps_over_the_box_without_touching_it(runs):
    r, _ = runs["exp1", True]
    c, w = r["collisions"], r["walking"]
    assert r["success"], r
    assert c["robot_obstacle_contacts"] == 0 and c["self_contacts"] == 0
    assert c["min_true_clearance_m"] > 0.01
    assert w["steps_completed"] == w["steps_planned"] == 11
    assert any(e["right"] == "over" for e in r["ssta"])  # the right foot did cross the box


def test_exp1_without_rca_hits_the_box_and_falls(runs):
    base, _ = runs["exp1", False]
    rca, _ = runs["exp1", True]
    assert not base["success"]
    assert base["collisions"]["robot_obstacle_contacts"] > 0 or base["walking"]["fell"]
    assert rca["collisions"]["min_true_clearance_m"] > base["collisions"]["min_true_clearance_m"]


def test_exp2_with_rca_keeps_the_ssvs_apart_and_is_not_closer_than_the_baseline(runs):
    r, _ = runs["exp2", True]
    base, _ = runs["exp2", False]
    assert r["success"], r
    assert r["collisions"]["robot_obstacle_contacts"] == 0
    assert r["collisions"]["min_true_clearance_m"] > 0.0
    # the potential field holds the SSVs apart (lockstep: 5.7 mm against the baseline's 1.2 mm)
    assert (
        r["collisions"]["min_obstacle_distance_m"]
        > base["collisions"]["min_obstacle_distance_m"] + 0.002
    )
    assert r["collisions"]["min_obstacle_distance_m"] > 0.0
    assert (
        r["collisions"]["min_true_clearance_m"] >= base["collisions"]["min_true_clearance_m"] - 1e-3
    )


@pytest.mark.parametrize("name", ["exp1", "exp2"])
def test_replanning_never_overshoots_and_lands_on_the_ideal_foothold(runs, name):
    report, run = runs[name, True]
    tel = run.telemetry
    t, e = tel["t_cycle"], tel["e_F"]
    assert abs(e).max() > 0.02, (
        "RCA did not modify the swing at all: the check below would be empty"
    )
    swings = [p for p in run.plans if p.get("swing")]
    for p in swings:
        t_td = float(p["t_touchdown"])
        window = (t >= t_td - REPLAN_TIME + 0.002) & (t < t_td)
        ew = e[window]
        assert len(ew) >= 45, p["index"]
        start = ew[0]
        for k in range(6):
            if abs(start[k]) < 1e-9:
                assert np.all(abs(ew[:, k]) < 1e-9), (p["index"], k)  # stays at zero
            else:  # approaches zero from one side only
                assert np.all(ew[:, k] * np.sign(start[k]) >= -1e-9), (p["index"], k, ew[:, k])
        assert np.abs(ew[-1]).max() < 1e-5, (p["index"], ew[-1])  # one cycle before touchdown
        at_td = (t >= t_td) & (t < t_td + 0.01)
        assert np.all(e[at_td] == 0.0)  # from the touchdown on the reference is the ideal one
    # and where the real feet land against the ideal footholds (the simulator's touchdowns)
    assert report["walking"]["touchdown_error_m"]["max"] < 0.005
