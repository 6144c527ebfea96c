"""The paper-placed scenes exp1_paper and exp2_paper: the SSTA's sideways shifts and the paper's.

The paper gives the shifts of the swing feet's support points, not where the obstacles stood:
Exp. 1 left foot +0.038 m (the right foot steps over), Exp. 2 left +0.041 m and right -0.10 m.
The scenes keep exp1's and exp2's obstacles and walks and move the obstacle sideways only, to the
lateral position found by a 1-D search (docs/rca.md, "The paper's placements"; ``shifts`` below is
what the search evaluates). exp1_paper reaches the paper's figure; exp2_paper cannot: its two
shifts differ by 0.162 m wherever the prism stands (the SSV's box 0.22 m wide, two swing margins
0.03, a sole 0.13, less the feet's 0.22 m lane spacing, plus two 1 mm plateau allowances) against
the paper's 0.141 m, so the best placement leaves each 10.5 mm beyond the paper's.

Planner alone for the shifts (no physics, well under a second per walk), and one lockstep physics
run of each scene with a realistic plant (no contact, no fall, every step completed).
"""

from __future__ import annotations

import numpy as np
import pytest

from deploy.lockstep import LockstepRun, RunOptions
from deploy.report.build import build_report
from planner.service import StepPlanner
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import walk_command_from_spec
from rt_core.world.scenario import load_scenario

#: the paper's shifts of the swing feet's lateral support points, m (section IV)
PAPER = {"exp1_paper": {"left": 0.038}, "exp2_paper": {"left": 0.041, "right": -0.100}}
#: how far each shift may lie from the paper's: exp1 reaches it (within a millimetre of the
#: search's 0.5 mm grid); exp2's best is 10.5 mm off each (the geometry above), 1.5 mm of slack
TOLERANCE = {"exp1_paper": 0.001, "exp2_paper": 0.012}
ORIGINAL = {"exp1_paper": "exp1", "exp2_paper": "exp2"}
#: the paper's strategies: Exp. 1 steps over with the right foot, Exp. 2 passes both feet beside
STRATEGIES = {
    "exp1_paper": {"left": "sideways", "right": "over"},
    "exp2_paper": {"left": "sideways", "right": "sideways"},
}


def shifts(name: str, dy: float = 0.0) -> dict[str, tuple[str, float, float]]:
    """Per crossing foot ("left", "right"): (strategy, dy_m, dz_m) of the plans' "ssta" entries,
    the scene's obstacles moved ``dy`` sideways; the whole walk planned by the planner alone."""
    sc = load_scenario(name)
    sp = StepPlanner(walk_command_from_spec(sc.walk))
    sp.set_obstacles(
        {
            o.id: [SSV(s.kind, s.points + np.array([0.0, dy, 0.0]), s.radius) for s in o.ssv]
            for o in sc.objects
        }
    )
    out, state = {}, None
    for i in range(sp.n_plans):
        plan = sp.plan(i, state).plan
        state = CoMState.of_plan_end(plan)
        for e in plan.ssta:
            for side in ("left", "right"):
                if e[side] != "none":
                    out[side] = (e[side], e["dy_m"], e["dz_m"])
    return out


def error(name: str, got: dict) -> float:
    """The largest distance of a sideways shift from the paper's (inf: a foot not sideways)."""
    return max(
        abs(got[s][1] - target) if s in got and got[s][0] == "sideways" else np.inf
        for s, target in PAPER[name].items()
    )


@pytest.mark.parametrize("name", sorted(PAPER))
def test_the_paper_scenes_keep_the_obstacles_and_walk_and_move_them_sideways_only(name):
    paper, orig = load_scenario(name), load_scenario(ORIGINAL[name])
    assert paper.walk == orig.walk
    (a,), (b,) = paper.objects, orig.objects
    assert (a.shape, a.size, a.yaw) == (b.shape, b.size, b.yaw)
    dy = a.position[1] - b.position[1]
    assert a.position[0] == b.position[0] and a.position[2] == b.position[2] and dy != 0.0
    (sa,), (sb,) = a.ssv, b.ssv
    assert sa.kind == sb.kind and sa.radius == sb.radius
    assert np.allclose(sa.points, sb.points + np.array([0.0, dy, 0.0]), atol=1e-12)


def test_exp1_paper_left_foot_goes_the_papers_0_038_m_sideways_and_the_right_foot_over():
    got = shifts("exp1_paper")
    assert got["right"][0] == "over" and got["right"][2] == pytest.approx(0.201, abs=1e-3)
    assert got["left"][0] == "sideways"
    assert abs(got["left"][1] - PAPER["exp1_paper"]["left"]) <= TOLERANCE["exp1_paper"]


def test_exp2_paper_both_feet_go_sideways_as_close_to_the_paper_as_the_lanes_allow():
    got = shifts("exp2_paper")
    assert error("exp2_paper", got) <= TOLERANCE["exp2_paper"]
    assert got["left"][1] > 0.0 > got["right"][1]  # left outward to the left, right to the right
    # the two shifts' difference does not depend on where the prism stands
    for dy in (-0.02, 0.0, 0.02):
        moved = shifts("exp2_paper", dy)
        assert moved["left"][1] - moved["right"][1] == pytest.approx(0.162, abs=1e-6)


@pytest.mark.parametrize("name", sorted(PAPER))
def test_the_placement_is_the_searchs_best(name):
    """Moving the obstacle 5 mm either way takes the shifts further from the paper's."""
    here = error(name, shifts(name))
    for dy in (-0.005, 0.005):
        assert error(name, shifts(name, dy)) > here


@pytest.mark.parametrize("name", sorted(PAPER))
def test_the_paper_scene_is_walked_in_physics_without_contact(name, tmp_path):
    rec = tmp_path / "run.mcap"
    opts = RunOptions(load_scenario(name), record=rec, plant="realistic", plant_seed=1)
    LockstepRun(opts, RobotModel.load()).run()
    r = build_report(rec)
    w, c = r["walking"], r["collisions"]
    assert r["success"], r
    assert c["robot_obstacle_contacts"] == 0 and not w["fell"]
    assert w["steps_completed"] == w["steps_planned"]
    assert c["min_true_clearance_m"] > 0.0
    crossing = {s: e[s] for e in r["ssta"] for s in ("left", "right") if e[s] != "none"}
    assert crossing == STRATEGIES[name]
