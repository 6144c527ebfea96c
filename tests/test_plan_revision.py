"""Plan revisions: an obstacle seen after the plan of the step into it was sent, while that step
has not begun, re-plans the step; the controller, the report and the lockstep run take the revised
plan by the same rule."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from params import CONFIG

from deploy.report.build import _plan_chain
from planner.service import StepPlanner
from rt_core.controller.watchdog import is_revision, plan_refusal
from rt_core.model.ssv_model import SSV
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import WalkCommand

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "tests" / "scenarios" / "late_after_request.toml"


def _box_ssv(x: float, y: float, half_w: float = 0.3, h: float = 0.05) -> list[SSV]:
    """A low line-SSV across the path at x (a box seen by perception)."""
    pts = np.array([[x, y - half_w, h / 2], [x, y + half_w, h / 2]])
    return [SSV("line", pts, h / 2)]


def _planned(sp: StepPlanner, n: int):
    plans, state = [], None
    for i in range(n):
        res = sp.plan(i, state)
        plans.append((res.plan, state))
        state = CoMState.of_plan_end(res.plan)
    return plans


def test_a_new_obstacle_before_the_queued_step_begins_replans_it():
    sp = StepPlanner(WalkCommand(10, 0.3))
    plans = _planned(sp, 4)
    last, state = plans[-1]
    swing = last.swing
    # an obstacle right where that step's swing foot lands
    x, y = last.feet_end[swing][0], last.feet_end[swing][1]
    sp.set_obstacles({"late": _box_ssv(x, y)})
    rev = sp.revise(last, state)
    assert rev is not None and rev.plan.index == last.index and rev.plan.revision == 1
    assert rev.plan.t_start == last.t_start and rev.plan.feet_start == last.feet_start
    moved = np.hypot(*np.subtract(rev.plan.feet_end[swing][:2], last.feet_end[swing][:2]))
    assert moved > 0.05  # the landing left the obstacle
    assert sp.revise(rev.plan, state) is None  # nothing new since: no second revision


def test_no_revision_without_a_change_of_the_step_or_when_switched_off():
    sp = StepPlanner(WalkCommand(10, 0.3))
    last, state = _planned(sp, 4)[-1]
    far = {"far": _box_ssv(last.feet_end["r"][0] + 3.0, 0.0)}
    sp.set_obstacles(far)
    assert sp.revise(last, state) is None  # far ahead: this step is unchanged
    off = StepPlanner(WalkCommand(10, 0.3), config=replace(CONFIG.planner, revise_plans=False))
    last, state = _planned(off, 4)[-1]
    off.set_obstacles(
        {"late": _box_ssv(last.feet_end[last.swing][0], last.feet_end[last.swing][1])}
    )
    assert off.revise(last, state) is None


def test_only_the_last_plan_sent_can_be_revised():
    sp = StepPlanner(WalkCommand(10, 0.3))
    plans = _planned(sp, 4)
    earlier, state = plans[-2]
    sp.set_obstacles({"late": _box_ssv(earlier.feet_end[earlier.swing][0], 0.0)})
    assert sp.revise(earlier, state) is None


def _p(index, t_start, t_end, revision=0, t=0.0):
    return SimpleNamespace(index=index, t_start=t_start, t_end=t_end, revision=revision, t=t)


def test_the_controllers_rule_for_a_revision():
    last = _p(3, 3.0, 4.0)
    assert is_revision(_p(3, 3.0, 4.2, revision=1), last)
    assert not is_revision(_p(3, 3.0, 4.0, revision=0), last)  # a duplicate
    assert not is_revision(_p(3, 3.1, 4.0, revision=1), last)  # not the same step's start
    assert plan_refusal(_p(3, 3.0, 4.0, revision=0), last) is not None  # duplicates still refused


def test_the_report_takes_a_revision_sent_before_its_step_began():
    msg = lambda i, ts, te, rev, t: {  # noqa: E731
        "index": i,
        "t_start": ts,
        "t_end": te,
        "revision": rev,
        "t": t,
    }
    base = [(0, msg(0, 0.0, 1.0, 0, 0.0)), (0, msg(1, 1.0, 2.0, 0, 0.7))]
    in_time = _plan_chain(base + [(0, msg(1, 1.0, 2.5, 1, 0.9)), (0, msg(2, 2.5, 3.0, 0, 2.2))])
    assert [(p["index"], p["revision"]) for p in in_time] == [(0, 0), (1, 1), (2, 0)]
    late = _plan_chain(base + [(0, msg(1, 1.0, 2.5, 1, 1.1)), (0, msg(2, 2.0, 3.0, 0, 1.7))])
    assert [(p["index"], p["revision"]) for p in late] == [(0, 0), (1, 0), (2, 0)]


def _launch(scene: Path, record: Path, setting: str) -> dict:
    """The report JSON of ``lola launch scene --mode lockstep --set setting``."""
    run = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "launch", str(scene), "--mode", "lockstep"]
        + ["--json", "--record", str(record), "--set", setting],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    return json.loads(run.stdout)


def _avoided(report: dict) -> None:
    """The walk was completed without touching an obstacle (the simulator's truth)."""
    assert report["collisions"]["robot_obstacle_contacts"] == 0
    assert report["collisions"]["min_true_clearance_m"] > 0.0
    assert not report["walking"]["fell"]
    assert report["walking"]["steps_completed"] == report["walking"]["steps_planned"]


def test_lockstep_a_box_seen_after_the_plan_was_sent_is_avoided_only_with_revisions(tmp_path):
    out = {
        flag: _launch(SCENARIO, tmp_path / f"{flag}.mcap", f"planner.revise_plans={flag}")
        for flag in ("true", "false")
    }
    assert out["false"]["collisions"]["robot_obstacle_contacts"] > 0  # the case is real
    _avoided(out["true"])


def test_a_new_obstacle_on_the_landing_of_a_step_in_the_air_turns_its_swing():
    sp = StepPlanner(WalkCommand(10, 0.3))
    plans = _planned(sp, 4)
    last, state = plans[-1]
    swing = last.swing
    x, y = last.feet_end[swing][0], last.feet_end[swing][1]
    sp.set_obstacles({"late": _box_ssv(x + 0.05, y, h=0.25)})  # too high to step over
    now = last.t_liftoff + 0.1
    rev = sp.revise(last, state, now)
    assert rev is not None and rev.plan.revision == 1
    t_r = rev.plan.t_revision
    budget = CONFIG.planner.plan_budget
    assert now + budget <= t_r < now + budget + 0.002 + 1e-9  # the next cycle after the budget
    assert rev.plan.feet_end[swing][0] < x - 0.05  # a shorter step, short of the box
    ts = np.linspace(last.t_liftoff, t_r, 50)
    for a, b in zip(last.swing_traj.curves, rev.plan.swing_traj.curves):
        np.testing.assert_allclose(b.eval_many(ts), a.eval_many(ts), atol=1e-9)
    # the next step starts where the revised one lands, even when the box has gone again: the
    # revised step is fixed as the controller holds it
    assert sp.revise(rev.plan, state, t_r + 0.1) is None  # nothing new
    sp.set_obstacles({})
    assert sp.revise(rev.plan, state, t_r + 0.1) is None  # gone: nothing blocks the landing
    nxt = sp.plan(last.index + 1, CoMState.of_plan_end(rev.plan)).plan
    assert nxt.feet_start[swing] == rev.plan.feet_end[swing]


def test_a_step_in_the_air_too_late_to_turn_stays_and_the_next_step_follows_it():
    def revised(limit: float):
        config = replace(CONFIG.planner, revise_max_swing_acceleration=limit)
        sp = StepPlanner(WalkCommand(10, 0.3), config=config)
        last, state = _planned(sp, 4)[-1]
        x, y = last.feet_end[last.swing][0], last.feet_end[last.swing][1]
        sp.set_obstacles({"late": _box_ssv(x + 0.05, y, h=0.25)})
        # 120 ms before touchdown: a 0.1 s turn of the foot's 0.3 m stride
        return sp, last, sp.revise(last, state, last.t_touchdown - 0.12)

    sp, last, rev = revised(CONFIG.planner.revise_max_swing_acceleration)
    assert rev is None  # the turn would need more acceleration than the bound
    nxt = sp.plan(last.index + 1, CoMState.of_plan_end(last)).plan
    assert nxt.feet_start[last.swing] == last.feet_end[last.swing]
    assert revised(1.0e3)[2] is not None  # with a bound far above it, the same turn is made


def test_a_revision_the_controller_did_not_take_is_taken_back_at_the_next_request():
    """The controller keeps its plan when a revision comes too late; its next plan request says
    where that plan put the feet, and the planner plans on from there."""
    for taken in (True, False):
        sp = StepPlanner(WalkCommand(10, 0.3))
        last, state = _planned(sp, 4)[-1]
        swing = last.swing
        x, y = last.feet_end[swing][0], last.feet_end[swing][1]
        sp.set_obstacles({"late": _box_ssv(x + 0.05, y, h=0.25)})
        rev = sp.revise(last, state, last.t_liftoff + 0.1).plan
        held_plan = rev if taken else last
        held = {s: held_plan.feet_end[s][:2] for s in ("r", "l")}
        nxt = sp.plan(last.index + 1, CoMState.of_plan_end(held_plan), held).plan
        assert nxt.feet_start[swing] == held_plan.feet_end[swing]
        assert sp.refused_revisions == (0 if taken else 1)


def test_lockstep_a_box_that_appears_under_a_foot_in_the_air_is_avoided_only_by_turning_it(
    tmp_path,
):
    scene = ROOT / "tests" / "scenarios" / "late_in_swing.toml"
    out = {  # the shipped bound; 0: no step in the air is ever turned
        bound: _launch(
            scene, tmp_path / f"{bound}.mcap", f"planner.revise_max_swing_acceleration={bound}"
        )
        for bound in ("38.0", "0.0")
    }
    assert out["0.0"]["collisions"]["robot_obstacle_contacts"] > 0  # the case is real
    _avoided(out["38.0"])
