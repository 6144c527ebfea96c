"""The soak's course: obstacles all along its circles, placed and timed from the walk as planned.

``python -m deploy.soak.course [--check]`` writes ``rt_core/scenarios/soak.toml`` (``--check``:
only says whether the file is what the generator gives). The walk is the soak's circles (540
steps of 0.20 m every 1.0 s, turning 10 deg per step: 1.15 m radius about (0, 1.15) m); along
it, every ``SPACING`` commanded steps, one obstacle of the next kind of ``KINDS``:

- ``over``: a low box across both feet's lanes, stepped over (the SSTA's both_feet);
- ``lane``: a low box in the outer (right) foot's lane only, which that foot steps over (beside);
- ``beside``: a tall cylinder beside the path, outside the lanes, passed beside (no decision);
- ``late``: a box as ``over`` that appears ``LATE_LEAD`` s before the robot would reach it;
- ``moving``: a ball that appears at a foot's lane about 8 s ahead of the robot and moves slowly
  away from the path (the SSTA plans against snapshots: the ball is never nearer than planned
  for), passed ``BALL_OFFSET`` beside the path.

Each crossing adds steps, so times come from the walk as the planner plans it
(``planned_walk``: the lockstep run's plan requests and revisions in the same order, without the
controller and the physics), and the course is laid out while it is planned: slot j is decided
once the robot is ``GONE_AFTER`` s past slot j - 1, from the planner's sequence then (where the
robot will be and when, every earlier crossing included); its object appears then (a late one
``LATE_LEAD`` s before the robot would reach it) and vanishes ``GONE_AFTER`` s after the robot
reached it, within one lap, so each is met once. The run lasts the planned walk plus 2 s.
``tests/test_soak_course.py`` checks the file and the decisions; docs/reliability.md, "Soak".
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

STEPS, STEP_LENGTH, STEP_TIME, TURN_DEG, STEP_WIDTH = 540, 0.20, 1.0, 10.0, 0.22
KINDS = ("over", "lane", "beside", "late", "moving")
SPACING = 12  #: commanded steps between obstacles
FIRST = 10  #: progress (commanded steps) of the first obstacle
SEEN_AHEAD = 12.0  #: s at most an obstacle is there before the robot reaches it (< a lap)
GONE_AFTER = 4.0  #: s after the robot reached it an obstacle vanishes
LATE_LEAD = (1.5, 2.5)  #: s, a late obstacle appears this long before the robot reaches it
BALL_SPEED = 0.03  #: m/s, a moving ball's speed, away from the path
STAND_AFTER = 2.0
FILE = Path(__file__).resolve().parents[2] / "rt_core" / "scenarios" / "soak.toml"

# geometry (m): lanes reach 0.11 + 0.065 m from the path; the outer foot is the right one
# (the walk turns left)
OVER_BOX = (0.04, 0.30, 0.03)  #: depth, width, height of a box across the lanes
LANE_BOX = (0.06, 0.10, 0.03)  #: ... of a box in one lane
LANE_OFFSET = -0.12  #: its centre, left of the path (right foot's lane)
CYLINDER = (0.06, 0.50)  #: radius, height of a cylinder beside the path (below the hands)
BESIDE_OFFSET = (-0.40, 0.40)  #: its centre, left of the path (outside, inside the circle)
BALL = 0.10  #: radius
BALL_OFFSET = 0.40  #: centre at reach, left of the path (either side)


@dataclass
class PlannedWalk:
    """The walk as the lockstep run plans it: the final plan of each index, every SSTA entry."""

    plans: dict[int, Any] = field(default_factory=dict)
    ssta: list[dict] = field(default_factory=list)
    revisions: int = 0
    #: the swings planned so far: (index, touchdown, the landing's unwrapped yaw)
    swings: list[tuple[int, float, float]] = field(default_factory=list)

    @property
    def t_end(self) -> float:
        return max(p.t_end for p in self.plans.values())

    def keep(self, plan) -> None:
        self.plans[plan.index] = plan
        self.ssta += [dict(e) for e in plan.ssta]
        while self.swings and self.swings[-1][0] >= plan.index:
            self.swings.pop()
        if plan.swing is not None:
            yaw = float(plan.feet_end[plan.swing][5])
            if self.swings:
                last = self.swings[-1][2]
                yaw = last + math.atan2(math.sin(yaw - last), math.cos(yaw - last))
            self.swings.append((plan.index, float(plan.t_touchdown), yaw))

    def reach(self, progress: float) -> float | None:
        """The touchdown of the first swing planned so far whose sole's toe reaches
        ``progress`` (``reach_time``), or None."""
        from rt_core.walking.step_sequence import SOLE_TOE

        k = math.radians(TURN_DEG)
        for _, t, yaw in self.swings:
            if yaw / k + SOLE_TOE / STEP_LENGTH >= progress:
                return t
        return None


def planned_walk(scenario, config=None, hook=None) -> PlannedWalk:
    """The plans ``deploy.lockstep.LockstepRun`` makes for ``scenario`` (same calls in the same
    order: perception at 20 Hz, each change set and the last plan revised, each plan requested
    ``plan_lead`` before its step), without the controller and the physics. ``hook(t, planner,
    timeline, walk)`` runs at each cycle that perceives or plans, before it (it may add objects
    to the timeline that appear from t on, or end them at t)."""
    from perception_stub.timeline import Timeline
    from planner.service import StepPlanner
    from rt_core.config import load_config
    from rt_core.model.ssv_model import ssvs_key
    from rt_core.walking.pattern import CoMState
    from rt_core.walking.step_sequence import walk_command_from_spec

    cfg = config or load_config(scenario.params)
    dt, lead = cfg.controller.period, cfg.controller.plan_lead
    every = max(1, int(round(1.0 / (20.0 * dt))))
    planner = StepPlanner(walk_command_from_spec(scenario.walk), config=cfg.planner)
    timeline = Timeline.from_scenario(scenario)
    out = PlannedWalk()
    state = {"sensed": None, "next": 0, "last": None, "plan_state": None}

    def keep(res) -> None:
        out.keep(res.plan)
        state["last"] = res.plan

    def perceive(t: float, record: bool = True) -> None:
        snap = timeline.snapshot(t)
        key = tuple((o.id, ssvs_key(o.ssvs)) for o in snap.obstacles)
        if key == state["sensed"]:
            return
        if record:
            state["sensed"] = key
        planner.set_obstacles({o.id: list(o.ssvs) for o in snap.obstacles})
        last = state["last"]
        if record and last is not None and last.index == state["next"] - 1:
            res = planner.revise(last, state["plan_state"], t)
            if res is not None:
                out.revisions += 1
                keep(res)

    def due(i: int) -> int:
        """The first cycle k at which plan i is requested (k dt >= its start - lead)."""
        x = planner.step_start(i) - lead - 1e-9
        k = max(0, math.ceil(x / dt))
        while k > 0 and (k - 1) * dt >= x:
            k -= 1
        while k * dt < x:
            k += 1
        return k

    perceive(0.0, record=False)
    k = 0
    while state["next"] < planner.n_plans:
        t = k * dt
        if hook is not None:
            hook(t, planner, timeline, out)
        if k % every == 0:
            perceive(t)
        while state["next"] < planner.n_plans:
            i = state["next"]
            if i > 0 and t < planner.step_start(i) - lead - 1e-9:
                break
            last = state["last"]
            s = None if i == 0 else CoMState.of_plan_end(last)
            keep(planner.plan(i, s))
            state["next"] += 1
            state["plan_state"] = s
        if state["next"] >= planner.n_plans:
            break
        k = max(k + 1, min((k // every + 1) * every, due(state["next"])))
    return out


def _walk() -> dict[str, Any]:
    return {
        "steps": STEPS,
        "step_length": STEP_LENGTH,
        "step_time": STEP_TIME,
        "step_width": STEP_WIDTH,
        "turn_per_step_deg": TURN_DEG,
    }


def reach_time(steps, progress: float) -> float | None:
    """The touchdown of the first swing of ``steps`` (``Step``s or plans, in order) whose sole's
    toe reaches ``progress`` (commanded steps; a landing's progress is its yaw over the turn per
    step, the yaws unwrapped along the walk); None if none does."""
    from rt_core.walking.step_sequence import SOLE_TOE

    swings = [s for s in steps if s.swing is not None]
    if not swings:
        return None
    yaws = [
        s.feet_end[s.swing].yaw if hasattr(s.feet_end[s.swing], "yaw") else s.feet_end[s.swing][5]
        for s in swings
    ]
    u = np.unwrap(np.asarray(yaws, dtype=float)) / math.radians(TURN_DEG) + SOLE_TOE / STEP_LENGTH
    j = int(np.searchsorted(u, progress))
    return None if j >= len(swings) else float(swings[j].t_touchdown)


def _frame(u: float) -> tuple[float, float, float]:
    from planner.ssta import WalkPath
    from rt_core.walking.step_sequence import default_initial_feet, walk_command_from_spec
    from rt_core.world.scenario import WalkSpec

    cmd = walk_command_from_spec(WalkSpec(**_walk()))
    return WalkPath(cmd, default_initial_feet(STEP_WIDTH)).frame(u)


def _at(u: float, lateral: float) -> tuple[float, float, float]:
    """World (x, y) of the point ``lateral`` left of the path at progress u, and the heading."""
    x, y, psi = _frame(u)
    return x - math.sin(psi) * lateral, y + math.cos(psi) * lateral, psi


def _r(v: float, digits: int = 3) -> float:
    return float(round(v, digits))


def _yaw(psi: float) -> float:
    """The heading wrapped into (-pi, pi], rounded."""
    return _r(math.atan2(math.sin(psi), math.cos(psi)), 4)


def _ceil3(t: float) -> float:
    return math.ceil(t * 1000.0 - 1e-6) / 1000.0


def slot_object(j: int, t_now: float, t_reach: float) -> dict[str, Any]:
    """Slot j's object (the file's layout, without ``vanish_at``), decided at ``t_now`` for a
    robot planned to reach it at ``t_reach``."""
    kind = KINDS[j % len(KINDS)]
    u = FIRST + SPACING * j
    obj: dict[str, Any] = {"id": f"{kind}{j:02d}"}
    appear = t_reach - SEEN_AHEAD
    if kind in ("over", "late"):
        x, y, psi = _at(u, 0.0)
        obj.update(shape="box", size=list(OVER_BOX), yaw=_yaw(psi))
        if kind == "late":
            lead = LATE_LEAD[0] + (LATE_LEAD[1] - LATE_LEAD[0]) * ((j // len(KINDS)) % 4) / 3
            appear = t_reach - lead
    elif kind == "lane":
        x, y, psi = _at(u, LANE_OFFSET)
        obj.update(shape="box", size=list(LANE_BOX), yaw=_yaw(psi))
    elif kind == "beside":
        x, y, _ = _at(u, BESIDE_OFFSET[(j // len(KINDS)) % 2])
        obj.update(shape="cylinder", size=list(CYLINDER))
    appear = _ceil3(max(t_now, appear))
    if kind == "moving":  # a ball beside the path at reach, come from nearer it, moving away
        side = 1.0 if (j // len(KINDS)) % 2 else -1.0
        x, y, psi = _at(u, side * BALL_OFFSET)
        v = (-math.sin(psi) * side * BALL_SPEED, math.cos(psi) * side * BALL_SPEED)
        v = (_r(v[0], 4), _r(v[1], 4))
        x, y = x - v[0] * (t_reach - appear), y - v[1] * (t_reach - appear)
        obj.update(shape="sphere", size=[BALL], velocity=[v[0], v[1], 0.0])
    obj["position"] = [_r(x), _r(y), 0.0]
    obj["appear_at"] = appear
    return obj


class _Course:
    """The hook of ``planned_walk`` that lays the course out while the walk is planned: slot j
    is decided once the robot is ``GONE_AFTER`` past slot j - 1 (then every earlier crossing's
    steps are in the plan), from the planner's sequence; an object ends ``GONE_AFTER`` after
    the robot reached it as planned."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.objects: list[dict[str, Any]] = []
        self.open: list[tuple[dict[str, Any], float]] = []  # (object, progress) not yet ended
        self.next = 0

    def __call__(self, t: float, planner, timeline, walk: PlannedWalk) -> None:
        from rt_core.world.scenario import parse_object

        for obj, u in list(self.open):
            reach = walk.reach(u)
            if reach is not None and t >= reach + GONE_AFTER:
                obj["vanish_at"] = _ceil3(t)
                timeline.end(obj["id"], obj["vanish_at"])
                self.open.remove((obj, u))
        if self.next >= self.n or self.open:  # one slot at a time
            return
        j = self.next
        u = FIRST + SPACING * j
        reach = reach_time(planner.sequence.steps, u - 0.5)
        if reach is None:
            self.next = self.n
            return
        obj = slot_object(j, t, reach)
        timeline.add(parse_object(dict(obj, vanish_at=1e6), "soak.toml", j))
        self.objects.append(obj)
        self.open.append((obj, u - 0.5))
        self.next += 1


def _raw(objects: list[dict[str, Any]], duration: float | None) -> dict[str, Any]:
    raw: dict[str, Any] = {
        "name": "soak",
        "description": (
            "Ten minutes of walking in circles (radius about 1.15 m, centre (0, 1.15) m) that meet "
            f"{len(objects)} obstacles all along: stepped over, in one foot's lane, beside the "
            "path, appearing late, moving away: the reliability soak (docs/reliability.md; "
            "written by python -m deploy.soak.course)."
        ),
        "walk": _walk(),
        "object": objects,
    }
    if duration is not None:
        raw["duration"] = _ceil3(duration)
    return raw


def build() -> tuple[dict[str, Any], PlannedWalk]:
    """The course's scenario (raw, the file's layout) and its planned walk."""
    from rt_core.world.scenario import parse_scenario

    n = (STEPS - FIRST - 6) // SPACING + 1
    course = _Course(n)
    walk = planned_walk(parse_scenario(_raw([], None), "soak.toml"), hook=course)
    for obj in course.objects:
        obj.setdefault("vanish_at", _ceil3(walk.t_end + STAND_AFTER))
    return _raw(course.objects, walk.t_end + STAND_AFTER), walk


def text() -> str:
    from deploy.campaign.scene_file import dumps

    raw, _ = build()
    return dumps(raw, None, ["generated by python -m deploy.soak.course: do not edit"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.soak.course", description=__doc__)
    p.add_argument("--check", action="store_true", help="only compare the file with the course")
    args = p.parse_args(argv)
    new = text()
    if args.check:
        same = FILE.read_text() == new
        print(f"{FILE}: {'up to date' if same else 'differs from the course'}")
        return 0 if same else 1
    FILE.write_text(new)
    print(f"wrote {FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
