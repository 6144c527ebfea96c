"""The four scenes the code grew up on, on the realistic plant (the default: sensor noise and
biases, a drawn model error, one cycle of command latency; docs/plant.md), in lockstep: each walk
completes collision-free, judged by the simulator's truth. The ideal plant's millimetre figures
are the other tests'; here the landing bound is the realistic plant's (20 mm: seed 0 lands within
10.7-14.4 mm, docs/campaign.md has the campaign's percentiles)."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.lockstep import LockstepRun, RunOptions
from deploy.report.build import build_report
from rt_core.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "scene", ["flat", "exp1", "exp2", str(ROOT / "tests" / "scenarios" / "late_box.toml")]
)
def test_the_scene_walks_collision_free_on_the_realistic_plant(scene, tmp_path):
    rec = tmp_path / "run.mcap"
    LockstepRun(RunOptions(load_scenario(scene), record=rec, plant="realistic")).run()
    r = build_report(rec)
    assert r["plant"]["profile"] == "realistic"
    w, c = r["walking"], r["collisions"]
    assert r["success"], r
    assert not w["fell"] and w["steps_completed"] == w["steps_planned"] > 0
    assert c["robot_obstacle_contacts"] == 0 and c["self_contacts"] == 0
    assert c["min_true_clearance_m"] > 0.0
    assert w["touchdown_error_m"]["max"] < 0.020, w


def test_rca_sphere_collides_with_the_ssta_alone_and_not_with_the_rca(tmp_path):
    """The built-in scene where RCA's 3D model matters (docs/rca.md, "RCA's value")."""
    out = {}
    for rca in (True, False):
        rec = tmp_path / f"rca-{rca}.mcap"
        LockstepRun(RunOptions(load_scenario("rca_sphere"), record=rec, rca=rca)).run()
        out[rca] = build_report(rec)
    assert out[False]["collisions"]["robot_obstacle_contacts"] > 0  # the case is real
    on = out[True]
    assert on["success"] and on["collisions"]["robot_obstacle_contacts"] == 0
    assert on["collisions"]["min_true_clearance_m"] > 0.0
