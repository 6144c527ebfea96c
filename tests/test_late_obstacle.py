"""An obstacle that appears about 1.5 s before the robot reaches it
(the RCA issue's acceptance case).

``tests/scenarios/late_box.toml``: a 0.08 m high box in the right foot's path appears at t = 4.3 s,
after the step that puts the left foot at x = 1.20 m was planned; perception's fit (a rectangle SSV
of radius 0.04 m: x 1.41-1.59, y -0.25..0.03) reaches into the left lane's foothold margin, so the
left foot already stands too close (its toe 5 mm from the box) when the planner first sees it.

Checked here with geometry written out independently of the SSTA: the footholds planned after
the box was seen keep the foothold margin from its SSV box, the crossing swings clear it (sampled
from the plans' polynomials) without rising far above it, an SSTA that cannot build a clearing
swing stops the robot instead of planning one, and, in physics (lockstep), the walk succeeds by the
simulator's ground truth.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from lockstep_walk import walk_clear
from params import CONFIG

import planner.ssta.adapt as adapt_mod
from perception_stub.timeline import Timeline
from planner.service import StepPlanner
from planner.ssta import SSTALimits
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import walk_command_from_spec
from rt_core.world.scenario import load_scenario

SCENARIO = Path(__file__).parent / "scenarios" / "late_box.toml"
LIM = SSTALimits.for_com_height(
    CONFIG.planner.pattern.z_c, foothold_margin=CONFIG.planner.foothold_margin
)
HEEL, TOE, HALF = -0.08, 0.205, 0.065  # the sole about its TCP


def sensed_box(snapshot) -> tuple[float, ...] | None:
    """(x0, x1, y0, y1, z1) of every sensed SSV's core points +- radius (None: nothing seen)."""
    ssvs = [s for o in snapshot.obstacles for s in o.ssvs]
    if not ssvs:
        return None
    pts = np.concatenate([s.points for s in ssvs])
    r = np.concatenate([np.full(len(s.points), s.radius) for s in ssvs])
    return (
        float((pts[:, 0] - r).min()),
        float((pts[:, 0] + r).max()),
        float((pts[:, 1] - r).min()),
        float((pts[:, 1] + r).max()),
        float((pts[:, 2] + r).max()),
    )


def plan_as_the_run_does():
    """Every plan, each asked for when the lockstep run asks, with what perception sees then."""
    sc = load_scenario(SCENARIO)
    timeline = Timeline.from_scenario(sc)
    sp = StepPlanner(walk_command_from_spec(sc.walk))
    plans, seen, state, i = [], [], None, 0
    while i < sp.n_plans:
        t = 0.0 if i == 0 else sp.step_start(i) - CONFIG.controller.plan_lead
        snap = timeline.snapshot(t)
        sp.set_obstacles({o.id: list(o.ssvs) for o in snap.obstacles})
        res = sp.plan(i, state)
        state = CoMState.of_plan_end(res.plan)
        plans.append(res.plan)
        seen.append(sensed_box(snap))
        i += 1
    return plans, seen


def gap_to_box(x: float, y: float, box) -> float:
    """Separation of a yaw-0 sole at TCP (x, y) from the box's footprint (> 0: apart)."""
    x0, x1, y0, y1 = box[:4]
    return max(x0 - (x + TOE), (x + HEEL) - x1, y0 - (y + HALF), (y - HALF) - y1)


@pytest.fixture(scope="module")
def planned():
    return plan_as_the_run_does()


def test_the_box_is_first_seen_with_the_left_foot_already_within_its_margin(planned):
    """The scenario is the case it is meant to be: not a box the SSTA saw coming."""
    plans, seen = planned
    first = next(i for i, b in enumerate(seen) if b is not None)
    box = seen[first]
    assert box == pytest.approx((1.41, 1.59, -0.25, 0.03, 0.08), abs=1e-6)
    left = plans[first - 1].feet_end["l"]
    assert (
        left[0] == pytest.approx(1.20)
        and 0.0 < gap_to_box(left[0], left[1], box) < LIM.foothold_margin
    )


def test_footholds_planned_after_the_box_appeared_keep_the_foothold_margin(planned):
    plans, seen = planned
    first = next(i for i, b in enumerate(seen) if b is not None)
    box = seen[first]
    for p in plans[first:]:
        if p.swing is None:
            continue
        f = p.feet_end[p.swing]
        gap = gap_to_box(f[0], f[1], box)
        assert gap >= LIM.foothold_margin - 1e-9, (
            f"step {p.index}: the {p.swing} sole lands {gap:.4f} m from the box"
        )
    # and the walk still gets past it: both feet end behind it
    assert min(plans[-1].feet_end[s][0] for s in ("r", "l")) + HEEL > box[1]


def test_crossing_swings_clear_the_box_without_rising_far_above_it(planned):
    plans, seen = planned
    box = next(b for b in seen if b is not None)
    x0, x1, y0, y1, top = box
    m = LIM.swing_margin
    crossings = [
        p for p in plans if any(e["left"] != "none" or e["right"] != "none" for e in p.ssta)
    ]
    assert crossings
    for p in crossings:
        tr = p.swing_traj
        ts = np.linspace(tr.t_liftoff, tr.t_touchdown, 2001)
        x, y, z = (c.eval_many(ts)[:, 0] for c in tr.curves[:3])
        front, back = x + TOE, x + HEEL
        # the sole over the box's x range (swing margin included), once it has left its foothold
        over = (
            (front > x0 - m)
            & (back < x1 + m)
            & (front > front[0] + 1e-3)
            & (back < back[-1] - 1e-3)
        )
        lane_clear = (y - HALF >= y1 + m - 1e-6) | (y + HALF <= y0 - m + 1e-6)
        high = z >= top + LIM.clearance - 1e-6
        bad = over & ~lane_clear & ~high
        assert not bad.any(), (
            f"step {p.index}: the sole is in the box's way at t = {ts[bad][0]:.3f} s"
        )
        # no swing far higher than the box needs (it once rose 0.55 m, then 0.25 m)
        assert z.max() <= top + LIM.clearance + 0.01, (
            f"step {p.index}: the sole rises to {z.max():.3f} m"
        )


def test_a_crossing_whose_swing_cannot_clear_the_box_is_not_planned(monkeypatch):
    """If no swing of the chosen strategy clears the box (here: every built swing reported 5 cm
    short), the robot stops in front of it (too_large), keeping the margins, rather than planning
    the crossing anyway."""
    monkeypatch.setattr(adapt_mod, "_deficit_of", lambda *a, **k: 0.05)
    plans, seen = plan_as_the_run_does()
    first = next(i for i, b in enumerate(seen) if b is not None)
    box = seen[first]
    entries = [e for p in plans for e in p.ssta]
    assert entries and all(e["decision"] == "too_large" for e in entries), entries
    assert "cannot clear" in entries[0]["reason"]
    for p in plans[first:]:
        if p.swing is not None:
            f = p.feet_end[p.swing]
            assert gap_to_box(f[0], f[1], box) >= LIM.foothold_margin - 1e-9, (p.index, f[:2])
    assert (
        plans[-1].kind == "stand"
        and max(plans[-1].feet_end[s][0] for s in ("r", "l")) + TOE < box[0]
    )


def test_in_physics_the_late_box_is_avoided(tmp_path):
    run, summary, report = walk_clear(SCENARIO, tmp_path / "late_box.mcap")
    assert any(e["right"] == "over" for e in report["ssta"])  # the walk did cross the box
    # the simulator's touchdowns, one per planned step, each near its foothold
    steps = [s for s in run.planner.sequence.steps if s.swing is not None]
    assert len(summary.touchdowns) == len(steps)
    for s in steps:
        td = summary.touchdown_of(s)
        assert abs(td.t_contact - s.t_touchdown) < 0.1
        assert math.hypot(td.position[0] - s.swing_to.x, td.position[1] - s.swing_to.y) < 0.02, (
            s.index
        )
