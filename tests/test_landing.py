"""exp1's over-step lands without unloading and sliding the stance foot
(lockstep, MuJoCo ground truth).

The 0.565 m step over the 0.2 m box (plan index 4, right foot) descends fast at the end; without
the single-support inertia feed-forward (``rt_core.controller.swing_ff``) and the early-contact hold
(``rt_core.controller.foothold_correction``), both only on such fast swings, it touched 13 mm short
of the foothold, the servos spread the legs, the unloaded left foot slid 10 mm back, and every later
step inherited that (docs/control.md, "Touchdown errors"): touchdown error 15.7 mm max, 8.5 mm
mean. With them (and the servo feed-forward and the yaw-correcting foot placement) every landing
is within the issue's 5 mm (lockstep: 3.5 / 2.0 mm), the over-step 3.4 mm off, the left foot
moving about 1.5 mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from deploy.lockstep import LockstepRun, RunOptions
from deploy.report.build import build_report
from rt_core.world.scenario import load_scenario

OVER_STEP = 4


@pytest.fixture(scope="module")
def exp1(tmp_path_factory):
    rec = tmp_path_factory.mktemp("landing") / "exp1.mcap"
    run = LockstepRun(RunOptions(load_scenario("exp1"), record=rec, plant="ideal"))  # its figures
    summary = run.run()
    return run, summary, build_report(rec)


def touchdown_of(run, summary, index: int):
    """Step ``index`` of the walk and the simulator's touchdown of its swing foot nearest it."""
    plan_step = next(s for s in run.planner.pattern.sequence.steps if s.index == index)
    return plan_step, summary.touchdown_of(plan_step)


def test_the_over_step_lands_near_its_foothold_and_the_stance_foot_does_not_slide(exp1):
    run, summary, _ = exp1
    step, td = touchdown_of(run, summary, OVER_STEP)
    assert step.swing == "r" and step.swing_to.x - step.swing_from.x > 0.5  # the crossing step
    error = np.hypot(td.position[0] - step.swing_to.x, td.position[1] - step.swing_to.y)
    assert error < 0.005  # was 15.7 mm
    # the left foot's true position when it landed (step 3) and when the right foot has landed over
    # the box
    _, left_td = touchdown_of(run, summary, OVER_STEP - 1)
    slide = np.linalg.norm(td.stance_position[:2] - left_td.position[:2])
    assert slide < 0.003  # was 10 mm


def test_exp1_lands_every_step_within_5_mm_and_stays_collision_free(exp1):
    _, summary, report = exp1
    assert not summary.fell and report["success"]
    w = report["walking"]
    assert w["steps_completed"] == w["steps_planned"]
    assert w["touchdown_error_m"]["max"] < 0.005  # was 15.7 mm
    assert w["touchdown_error_m"]["mean"] < 0.003  # was 8.5 mm
    c = report["collisions"]
    assert c["robot_obstacle_contacts"] == 0 and c["self_contacts"] == 0
    assert c["min_true_clearance_m"] > 0.0
