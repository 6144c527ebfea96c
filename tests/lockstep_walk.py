"""A scenario walked in lockstep physics and recorded, and the checks of a walk that stayed clear:
what the physics tests of the SSTA (a turning walk, a late box) share."""

from __future__ import annotations

from pathlib import Path

from deploy.lockstep import LockstepRun, RunOptions, RunSummary
from deploy.report.build import build_report
from rt_core.world.scenario import load_scenario


def walk_clear(scenario: str, rec: Path) -> tuple[LockstepRun, RunSummary, dict]:
    """Walk ``scenario`` in lockstep, recorded to ``rec``; assert that the robot did not fall,
    touched no obstacle (the simulator's truth: no contact, clearance above 0), completed every
    planned step and that the report says success. Returns the run, its summary and the report."""
    run = LockstepRun(RunOptions(load_scenario(scenario), record=rec))
    summary = run.run()
    report = build_report(rec)
    assert not summary.fell and not report["walking"]["fell"]
    assert report["collisions"]["robot_obstacle_contacts"] == 0
    assert report["collisions"]["min_true_clearance_m"] > 0.0
    steps = [s for s in run.planner.sequence.steps if s.swing is not None]
    assert report["walking"]["steps_completed"] == report["walking"]["steps_planned"] == len(steps)
    assert report["success"]
    return run, summary, report
