"""The SSTA's look-ahead horizon (``planner.ssta.SSTA.horizon``, issue 7's soak).

A re-planning looks for obstacles only a horizon ahead of the front foot and joins the commanded
landings beyond it, so its work does not grow with the walk's length (the soak's plans took 8-20 ms
at its start and one 83 ms in realtime when every re-planning landed all 600 steps and sampled the
whole path). Checked here with counters, not clocks: the landings the fitter places one by one and
the walking frames it evaluates, per plan, are bounded by the horizon on a 40-step and a 400-step
walk alike; and a long walk with boxes seen inside the horizon plans, every step, what the
uncapped algorithm plans (every obstacle of the walk considered, every landing placed one by
one)."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

import planner.ssta.walk as walk_mod
from planner.service import StepPlanner
from planner.ssta import SSTA, WalkPath
from planner.ssta.fitter import Fitter
from rt_core.model.ssv_model import SSV
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import Landing, WalkCommand, default_initial_feet
from tests.test_planner_equivalence import _max_diff
from tests.test_ssta import box_ssv

# the soak's walk (rt_core/scenarios/soak.toml): circles of 36 steps of 0.2 m
SOAK_STEP, SOAK_TURN = 0.20, math.radians(10.0)
_FRAME = WalkPath.frame  # the scenes below are drawn with it, uncounted


def _bar_across(path: WalkPath, u: float) -> list[SSV]:
    """A bar 0.5 m long across the path at progress u, 8 cm high (both feet step over it)."""
    ox, oy, psi = _FRAME(path, u)
    c, s = math.cos(psi), math.sin(psi)
    return [
        SSV(
            "line",
            np.array([[ox - 0.25 * s, oy + 0.25 * c, 0.04], [ox + 0.25 * s, oy - 0.25 * c, 0.04]]),
            0.04,
        )
    ]


def _progress(sp: StepPlanner, i: int) -> float:
    """Where (progress) the robot stands when step i is planned: the last planned landing's (the
    crossings add steps, so the step index runs ahead of the progress)."""
    return sp.ssta_result().progress[i - 1] if i else 0.0


def _circle_obstacles(u: float, path: WalkPath) -> dict[str, list[SSV]]:
    """What perception reports with the robot at progress u on the circle walk: a pillar 0.9 m
    outside the path at each step a few steps ahead (appearing 6 steps before the robot passes it,
    vanishing 3 after), and a bar across both feet's path every 12 steps, seen from 10 steps ahead
    (stepped over)."""
    obs = {}
    i = math.floor(u)
    for j in range(i - 3, i + 7):
        if j > 0:
            ox, oy, psi = _FRAME(path, float(j))
            obs[f"pillar{j}"] = [
                SSV(
                    "point",
                    np.array([[ox + 0.9 * math.sin(psi), oy - 0.9 * math.cos(psi), 0.3]]),
                    0.1,
                )
            ]
    for j in range(12, i + 11, 12):
        if j >= i - 3:
            obs[f"bar{j}"] = _bar_across(path, j + 0.5)
    return obs


def _walk(sp: StepPlanner, obstacles_at, work: Counter | None = None) -> list:
    """Plan every step in turn (the lockstep order), the obstacles seen from where the robot stands
    (``obstacles_at(progress)``) set before it; per plan the work counted in ``work`` (reset before
    each plan)."""
    plans, state, per_plan = [], None, []
    i = 0
    while i < sp.n_plans:
        sp.set_obstacles(obstacles_at(_progress(sp, i)))
        if work is not None:
            work.clear()
        res = sp.plan(i, state)
        if work is not None:
            per_plan.append(dict(work))
        plans.append(res.plan)
        state = CoMState.of_plan_end(res.plan)
        i += 1
    return plans if work is None else (plans, per_plan)


@pytest.fixture
def counted(monkeypatch):
    """Counts every landing the fitter places (``Fitter._land``) and every walking frame evaluated
    (``WalkPath.frame``, and each of the frames ``WalkPath.frames`` returns)."""
    work: Counter = Counter()
    land, frame = Fitter._land, WalkPath.frame

    def counted_land(self, *a, **kw):
        work["landed"] += 1
        return land(self, *a, **kw)

    def counted_frame(self, u):
        work["frames"] += 1
        return frame(self, u)

    monkeypatch.setattr(Fitter, "_land", counted_land)
    monkeypatch.setattr(WalkPath, "frame", counted_frame)
    frames = getattr(WalkPath, "frames", None)
    if frames is not None:

        def counted_frames(self, us):
            out = frames(self, us)
            work["frames"] += len(out)
            return out

        monkeypatch.setattr(WalkPath, "frames", counted_frames)
    return work


def test_the_work_per_plan_does_not_grow_with_the_walks_length(counted):
    """The soak's circles, 40 and 200 steps, pillars beside the path and a bar to step over every 12
    steps: per plan, at most a horizon's worth of landings (15 steps at 0.2 m, the crossing's and
    the join to the commanded grid: 29 measured, 32 allowed) and of walking frames (the search grid
    over the horizon, 8 per step, and the crossings' sampled zones: 696 measured, 800 allowed),
    and the long walk's most no more than the short one's. The old fitter landed every remaining
    step and sampled the whole path each time: 200 landings and 1700 frames in the long walk's first
    plan."""
    most = {}
    for n in (40, 200):
        cmd = WalkCommand(n, SOAK_STEP, turn=SOAK_TURN)
        sp = StepPlanner(cmd)
        path = WalkPath(cmd, default_initial_feet())
        plans, per_plan = _walk(sp, lambda u: _circle_obstacles(u, path), counted)
        assert sum("both_feet" == e["decision"] for p in plans for e in p.ssta) >= 2 * (
            n // 12 - 1
        )  # the boxes are crossed
        most[n] = {k: max(w.get(k, 0) for w in per_plan) for k in ("landed", "frames")}
        late = per_plan[len(per_plan) // 2 :]
        assert (
            max(w.get("landed", 0) for w in late) <= 32
            and max(w.get("frames", 0) for w in late) <= 800
        ), most
    assert (
        most[200]["landed"] <= most[40]["landed"] and most[200]["frames"] <= most[40]["frames"]
    ), most


class _WholeWalkFitter(Fitter):
    """The uncapped algorithm: every obstacle of the walk considered (no horizon for them), and the
    walk to the goal placed landing by landing (no commanded landings re-used)."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.u_ahead, self.u_limit, self.result.horizon = math.inf, self.goal_u, math.inf

    def _rejoin(self) -> None:
        n0 = len(self.landings)
        super()._rejoin()
        path, h = self.path, self.step_height
        tail = list(zip(self.landings[n0:], self.progress[n0:]))
        del self.landings[n0:], self.progress[n0:]
        for j, (land, u) in enumerate(tail):
            if j == len(tail) - 1:  # the closing step beside the last
                f = path.beside(self.landings[-1].foothold, land.side)
            else:
                f = path.foothold(land.side, u)
            self.landings.append(Landing(land.side, f, h))
            self.progress.append(u)


def _straight_obstacles(u: float) -> dict[str, list[SSV]]:
    """A 120-step walk of 0.3 m with, each seen from 2.4 m ahead of the robot (inside the horizon,
    3 m) until 1 m behind it: Exp. 1's box (both feet over) at 6.0 m, a block in the right foot's
    path (beside) at 15.1 m, a low slab across both lanes at 24.95 m."""
    boxes = {
        "exp1": (6.0, box_ssv(6.0, -0.11, 0.08, 0.35, 0.161)),
        "beside": (15.1, box_ssv(15.1, -0.13, 0.12, 0.12, 0.06)),
        "slab": (24.95, box_ssv(24.95, 0.0, 0.06, 0.6, 0.05)),
    }
    x = 0.3 * u
    return {k: v for k, (bx, v) in boxes.items() if -1.0 < bx - x < 2.4}


def test_a_long_walk_plans_as_the_uncapped_algorithm_where_it_sees_every_box_in_time(monkeypatch):
    """Every plan of the 120-step walk (boxes crossed at steps 20, 50 and 83) equals, to 1e-9, the
    plan of the uncapped algorithm, with the same re-plannings from the same obstacles: the horizon
    changes nothing where no obstacle beyond it would have mattered. The re-planning work differs
    (the uncapped one lands the whole rest of the walk every time)."""
    cmd = WalkCommand(120, 0.30)
    capped = _walk(StepPlanner(cmd), _straight_obstacles)
    monkeypatch.setattr(walk_mod, "Fitter", _WholeWalkFitter)
    whole = _walk(StepPlanner(cmd), _straight_obstacles)
    assert len(capped) == len(whole) > 121  # the crossings added steps
    decisions = Counter(e["decision"] for p in capped for e in p.ssta)
    assert decisions["both_feet"] >= 4 and decisions["beside"] >= 1, decisions
    for a, b in zip(capped, whole):
        assert _max_diff(a.to_msg(0.0), b.to_msg(0.0)) <= 1e-9, a.index


def test_the_default_horizon_covers_the_short_scenarios_whole():
    """3 m, at least 8 steps: Exp. 1, Exp. 2 and late_box (8-10 steps of 0.3 m) are fitted whole
    from their first plan (their plans are the ones before the horizon, bit for bit), the soak's
    0.2 m steps look 15 steps ahead, a walk of 0.6 m steps 8; fewer than 8 steps are refused (a
    plan's preview sees up to 5 steps ahead at the shortest step time)."""
    feet = default_initial_feet()
    assert SSTA(WalkCommand(10, 0.30), feet).horizon == pytest.approx(10.0)
    assert SSTA(WalkCommand(600, SOAK_STEP, turn=SOAK_TURN), feet).horizon == pytest.approx(15.0)
    assert SSTA(WalkCommand(50, 0.60), feet).horizon == 8.0
    assert SSTA(WalkCommand(50, -0.2), feet).horizon == math.inf  # a backward walk is not adapted
    with pytest.raises(ValueError, match="horizon"):
        SSTA(WalkCommand(50, 0.3), feet, horizon=4.0)
