"""The SSTA on a turning walk, each foothold in its own frame (docs/rca.md, "Turning paths").

A bar slanted across the path of a walk turning 5 deg per step: its box in the frame where the
path passes it is deeper than the longest step allows for a side-by-side stop, but each foot
meets only the part within its sole's width. The references are computed here from the geometry
alone: the bar's core segment and radius, and each sole's rectangle where the plan puts it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from lockstep_walk import walk_clear
from params import CONFIG

from planner.obstacle_boxes import ObstacleSet
from planner.service import StepPlanner
from rt_core.model.ssv_model import SSV
from rt_core.walking.step_sequence import (
    SOLE_HALF_WIDTH,
    SOLE_HEEL,
    SOLE_TOE,
    WalkCommand,
)

TURN = math.radians(5.0)
COMMAND = WalkCommand(12, 0.30, turn=TURN)
#: a lying bar of radius R (top at 2 R): its core from A to B, square to the world's axes
R = 0.04
A, B = np.array([1.719, 0.311]), np.array([1.719, 0.611])


def sole_gap(foot, a: np.ndarray, b: np.ndarray, r: float) -> float:
    """Plan-view distance (m) from the sole rectangle of ``foot`` (a Foothold) to the SSV of core
    a-b and radius r: the core sampled every 0.1 mm, each sample's distance to the rectangle in
    the sole's own frame."""
    n = int(np.linalg.norm(b - a) / 1e-4) + 2
    p = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None, :]
    c, s = math.cos(foot.yaw), math.sin(foot.yaw)
    dx, dy = p[:, 0] - foot.x, p[:, 1] - foot.y
    x, y = c * dx + s * dy, -s * dx + c * dy
    ox = np.maximum(np.maximum(SOLE_HEEL - x, x - SOLE_TOE), 0.0)
    oy = np.maximum(np.abs(y) - SOLE_HALF_WIDTH, 0.0)
    return float(np.min(np.hypot(ox, oy))) - r


def side_of_bar(foot) -> float:
    """Which side of the bar's line the TCP stands: < 0 before it (the start's side)."""
    d = B - A
    return float(np.sign(d[0] * (foot.y - A[1]) - d[1] * (foot.x - A[0])) * -1.0)


@pytest.fixture(scope="module")
def planned():
    sp = StepPlanner(COMMAND, config=CONFIG.planner)
    bar = SSV("line", np.array([[*A, R], [*B, R]]), R)
    return sp, sp.ssta.plan(ObstacleSet({"bar": [bar]}))


def test_the_bar_is_crossed_over_by_both_feet_not_refused(planned):
    _, res = planned
    entries = [e for es in res.entries.values() for e in es]
    assert entries and all(e["decision"] == "both_feet" for e in entries)
    crossings = sorted(res.crossings.values(), key=lambda c: c.step)
    assert [c.strategy for c in crossings] == ["over", "over"]
    assert {c.side for c in crossings} == {"r", "l"}
    for c in crossings:  # the bar's top (2 R) plus the clearance
        assert c.dz == pytest.approx(2.0 * R + planned[0].ssta.limits.clearance, abs=1e-9)


def test_every_foothold_keeps_the_foothold_margin_in_its_own_frame(planned):
    sp, res = planned
    m = sp.ssta.limits.foothold_margin
    gaps = [sole_gap(land.foothold, A, B, R) for land in res.landings]
    assert min(gaps) >= m - 1e-4, min(gaps)


def test_each_foot_crosses_the_bar_once_within_the_longest_step(planned):
    sp, res = planned
    feet = dict(sp.ssta.initial_feet)
    crossed = {"r": 0, "l": 0}
    longest = sp.ssta.limits.longest_step
    for k, land in enumerate(res.landings):
        start = feet[land.side]
        stance = feet["l" if land.side == "r" else "r"]
        if side_of_bar(start) < 0 < side_of_bar(land.foothold):
            crossed[land.side] += 1
            assert k in res.crossings  # a crossing swing is adapted
            # the step's length forward in the stance foot's frame (as ``WalkPath.step_reach``)
            c, s = math.cos(stance.yaw), math.sin(stance.yaw)
            ahead = c * (land.foothold.x - stance.x) + s * (land.foothold.y - stance.y)
            assert ahead <= longest + 1e-6
        feet[land.side] = land.foothold
    assert crossed == {"r": 1, "l": 1}
    # the walk reaches the commanded goal's heading
    assert res.landings[-1].foothold.yaw == pytest.approx(12 * TURN, abs=1e-9)


def test_a_side_by_side_stop_could_not_cross_the_bar(planned):
    """Why the feet stop staggered: sampled along the path (each foothold in its own frame, the
    gap from ``sole_gap``), the union of both feet's zones is longer than the longest step can
    span from a stop with the feet side by side, but each foot's own zone is not."""
    sp, _ = planned
    path, m = sp.ssta.path, sp.ssta.limits.foothold_margin
    us = np.arange(4.0, 8.0, 0.002)
    zone = {}
    for side in ("r", "l"):
        bad = [u for u in us if sole_gap(path.foothold(side, float(u)), A, B, R) < m]
        zone[side] = (bad[0], bad[-1])
    reach = sp.ssta.step_reach
    union = max(z[1] for z in zone.values()) - min(z[0] for z in zone.values())
    staggered = max(z[1] for z in zone.values()) - max(z[0] for z in zone.values())
    assert union > reach > staggered


def test_strip_extents_of_a_slanted_segment():
    """The x range of a segment's SSV within a strip across it, against the line's equation."""
    a, b, r = np.array([0.0, -0.5, 0.0]), np.array([0.5, 0.5, 0.0]), 0.01  # x = (y + 0.5) / 2
    obs = ObstacleSet({"s": [SSV("line", np.array([a, b]), r)]})
    x0, x1 = obs.strip_extents([0], np.array([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi]]), -0.1, 0.1)
    # frame 0: the core within y in [-0.11, 0.11] spans x in [0.195, 0.305], plus r
    assert x0[0] == pytest.approx(0.185) and x1[0] == pytest.approx(0.315)
    # frame 1 (at x = 1, turned half a turn): the same part at x' = 1 - x
    assert x0[1] == pytest.approx(1.0 - 0.315) and x1[1] == pytest.approx(1.0 - 0.185)
    x0, x1 = obs.strip_extents([0], np.array([[0.0, 0.0, 0.0]]), 0.7, 0.9)
    assert x0[0] == math.inf and x1[0] == -math.inf


def test_straight_walks_take_the_box_in_the_frame_where_the_path_passes_it():
    """On a straight walk the zones are the closed form of docs/rca.md, not the sampled ones."""
    sp = StepPlanner(WalkCommand(8, 0.30), config=CONFIG.planner)
    bar = SSV("line", np.array([[1.2, -0.3, R], [1.2, 0.3, R]]), R)
    res = sp.ssta.plan(ObstacleSet({"bar": [bar]}))
    m = sp.ssta.limits.foothold_margin
    for land in res.landings:
        x = land.foothold.x
        assert x + SOLE_TOE <= 1.2 - R - m + 1e-9 or x + SOLE_HEEL >= 1.2 + R + m - 1e-9


def test_in_physics_turn_box_is_crossed_without_contact(tmp_path):
    run, _, report = walk_clear("turn_box", tmp_path / "turn_box.mcap")
    decisions = {e["decision"] for e in report["ssta"]}
    assert decisions == {"both_feet"}
    # the walk ended at the commanded goal: 12 steps of 5 deg
    last = run.planner.sequence.steps[-1]
    assert all(f.yaw == pytest.approx(12 * TURN, abs=1e-9) for f in last.feet_end.values())
