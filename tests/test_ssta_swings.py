"""Crossing swings that do not make the stance foot slip (the RCA issue: feet landing 15-30 mm off).

A crossing swing that crams its way past the box into a third of the swing accelerates the foot at
30-40 m/s^2; the swing leg's pull turned the stance foot (F/T mz 43 N m) and the feet landed
20-30 mm off their footholds. Checked here from the plans' polynomials (sampled densely): the peak
horizontal acceleration, the yaw moment per kilogram of swing foot about the stance foot, and that
the sole leaves the floor steeply (a loaded foot stuck on the floor while its reference moved
away); and in physics (lockstep, the simulator's touchdowns) that the
feet land on their footholds.

The clearance of the same swings is checked in ``test_ssta_plan.py`` (over the box, beside it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from deploy.lockstep import LockstepRun, RunOptions
from deploy.report.build import build_report
from perception_stub.timeline import Timeline
from planner.service import StepPlanner
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import walk_command_from_spec
from rt_core.world.scenario import load_scenario

SAMPLES = 4001


def crossing_swings(scenario: str):
    """(plan, stance foot (x, y)) of every crossing step of the scenario's walk, with the SSVs
    perception reports at the start (as the lockstep run plans it)."""
    sc = load_scenario(scenario)
    sp = StepPlanner(walk_command_from_spec(sc.walk))
    sp.set_obstacles(
        {o.id: list(o.ssvs) for o in Timeline.from_scenario(sc).snapshot(0.0).obstacles}
    )
    out, state = [], None
    for i in range(sp.n_plans):
        p = sp.plan(i, state).plan
        state = CoMState.of_plan_end(p)
        if any(e["left"] != "none" or e["right"] != "none" for e in p.ssta):
            st = p.feet_start[p.stance]
            out.append((p, (st[0], st[1])))
    assert len(out) == 2
    return out


def sampled(p):
    tr = p.swing_traj
    ts = np.linspace(tr.t_liftoff, tr.t_touchdown, SAMPLES)
    return [c.eval_many(ts) for c in tr.curves[:3]]  # x, y, z: (value, rate, acceleration)


@pytest.mark.parametrize("scenario", ["exp1", "exp2"])
def test_crossing_swings_accelerate_the_foot_half_as_much_and_pull_less_on_the_stance_foot(
    scenario,
):
    for p, (sx, sy) in crossing_swings(scenario):
        x, y, z = sampled(p)
        a_h = np.hypot(x[:, 2], y[:, 2])
        # before: 41.8 (exp1, both feet) and 32.1 m/s^2 (exp2)
        assert a_h.max() <= 21.0, f"{scenario} step {p.index}: {a_h.max():.1f} m/s^2"
        # (r x a)_z per kilogram about the stance foot; before: 9.2 and 15.0 (exp1), 9.7 (exp2)
        # m^2/s^2
        yaw = np.abs((x[:, 0] - sx) * y[:, 2] - (y[:, 0] - sy) * x[:, 2])
        assert yaw.max() <= 7.0, f"{scenario} step {p.index}: {yaw.max():.2f} m^2/s^2"
        assert z[:, 0].min() >= -1e-9


@pytest.mark.parametrize("scenario", ["exp1", "exp2"])
def test_the_sole_leaves_and_reaches_the_floor_steeply(scenario):
    """Below 1 cm over the floor the sole stays within 3 cm of its lift-off or landing spot. Before:
    the sideways swings kept the nominal z (1 cm up only a fifth into the swing) while shifting out
    within 0.3 of it, 6-10 cm away at 1 cm over the floor: the loaded foot stuck to the floor while
    its reference moved out, and slid when it came free."""
    for p, _ in crossing_swings(scenario):
        x, y, z = sampled(p)
        low = z[:, 0] < 0.01
        half = np.arange(SAMPLES) < SAMPLES // 2
        x0, y0, x1, y1 = x[0, 0], y[0, 0], x[-1, 0], y[-1, 0]
        away_start = np.hypot(x[:, 0] - x0, y[:, 0] - y0)[low & half]
        away_end = np.hypot(x[:, 0] - x1, y[:, 0] - y1)[low & ~half]
        assert away_start.max() <= 0.03 and away_end.max() <= 0.03, (
            f"{scenario} step {p.index}: {1e3 * away_start.max():.1f} / "
            f"{1e3 * away_end.max():.1f} mm"
        )


@pytest.mark.parametrize("scenario,limit", [("exp2", 0.008), ("exp1", 0.018)])
def test_in_physics_the_feet_land_on_their_footholds(scenario, limit, tmp_path):
    """The simulator's touchdowns against the planned footholds, every step (RCA on, the default).
    Before: exp2 28 mm (the left foot's sideways swing), exp1 24 mm. exp1's over-step (a 0.565 m
    step from 0.2 m high, the knee at its speed limit in the descent) still lands 15 mm short."""
    rec = tmp_path / f"{scenario}.mcap"
    run = LockstepRun(RunOptions(load_scenario(scenario), record=rec, plant="ideal"))  # figures
    summary = run.run()
    report = build_report(rec)
    assert not summary.fell and report["success"]
    assert (
        report["collisions"]["robot_obstacle_contacts"] == 0
        and report["collisions"]["min_true_clearance_m"] > 0.0
    )
    steps = [s for s in run.planner.sequence.steps if s.swing is not None]
    assert len(summary.touchdowns) == len(steps)
    for s in steps:
        td = summary.touchdown_of(s)
        assert abs(td.t_contact - s.t_touchdown) < 0.1
        err = math.hypot(td.position[0] - s.swing_to.x, td.position[1] - s.swing_to.y)
        assert err <= limit, f"{scenario} step {s.index}: lands {1e3 * err:.1f} mm off"
