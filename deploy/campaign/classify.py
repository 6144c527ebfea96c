"""The outcome class of a finished scene, from its report (``lola.report/1``) and its walk's end.

In this order, the first that holds:

- ``collided``: a robot-obstacle contact (simulator truth), whether or not the robot fell after it;
- ``fell``: the robot fell without touching an obstacle;
- ``incomplete``: no contact, no fall, but a planned step was not completed or the run ended before
  the walk's standing phase was planned (a stumble, a late or missed touchdown, a cut run);
- ``stopped_safely``: an SSTA decision ``too_large`` and the walk ended standing, every planned step
  completed, at least ``STOP_SHORTFALL`` short of the commanded goal (in front of what it refused);
- ``passed``: every planned step completed, no contact, no fall (the goal reached).

``error`` (an exception) is not decided here: the runner sets it. ``walk_end`` measures the
shortfall: the distance between the feet's midpoint in the last plan (the standing phase) and the
commanded walk's final midpoint (``plan_landings``: the last step and the closing one).
"""

from __future__ import annotations

import math
from typing import Any

from rt_core.walking.step_sequence import (
    default_initial_feet,
    plan_landings,
    walk_command_from_spec,
)
from rt_core.world.scenario import WalkSpec

OUTCOMES = ("passed", "stopped_safely", "collided", "fell", "incomplete", "error")
#: the classes whose scenes are written out for replay
FAILED = ("collided", "fell", "incomplete", "error")
SAFE = ("passed", "stopped_safely")
#: m; a walk that ends at least this far from its commanded goal was stopped
STOP_SHORTFALL = 0.10


def commanded_goal(walk: WalkSpec) -> tuple[float, float]:
    """The feet's midpoint after the commanded walk's closing step."""
    cmd = walk_command_from_spec(walk)
    landings = plan_landings(cmd, default_initial_feet(walk.step_width))
    a, b = landings[-2].foothold, landings[-1].foothold
    return (a.x + b.x) / 2.0, (a.y + b.y) / 2.0


def walk_end(plans: list[dict], walk: WalkSpec) -> dict[str, Any]:
    """{"finished": the standing phase was planned, "goal_shortfall_m": the last plan's feet
    midpoint from the commanded goal, "standing_from_s": the standing phase's start (both None
    when not finished)}; ``plans`` is the report's plan chain (``deploy.report.RunData.plans``)."""
    stand = [p for p in plans if p.get("kind") == "stand"]
    if not stand:
        return {"finished": False, "goal_shortfall_m": None, "standing_from_s": None}
    feet = stand[-1]["feet_end"]
    mx = (float(feet["right"][0]) + float(feet["left"][0])) / 2.0
    my = (float(feet["right"][1]) + float(feet["left"][1])) / 2.0
    gx, gy = commanded_goal(walk)
    return {
        "finished": True,
        "goal_shortfall_m": math.hypot(gx - mx, gy - my),
        "standing_from_s": float(stand[-1]["t_start"]),
    }


def hit_standing(first_contact_s: float | None, standing_from_s: float | None) -> bool:
    """The first robot-obstacle contact came while the robot stood in its standing phase: an
    obstacle that moved into a robot at rest (no step of the walk touched it)."""
    return (
        first_contact_s is not None
        and standing_from_s is not None
        and first_contact_s >= standing_from_s
    )


def refused(report: dict[str, Any]) -> bool:
    """An SSTA decision too_large in any executed plan."""
    return any(d.get("decision") == "too_large" for d in report.get("ssta", []))


#: (substring of an SSTA too_large reason, its category), first match wins (planner/ssta.py)
REFUSALS = (
    ("too deep", "too_deep"),
    ("highest step", "too_high_and_wide"),
    ("adapts forward walks only", "not_adapted"),
)


def refusal(ssta: list[dict[str, Any]]) -> str | None:
    """The category of the first too_large decision: too_deep (the crossing step would pass the
    longest step), too_high_and_wide (neither over nor sideways within the limits), not_adapted
    (a walk without forward progress), other (e.g. a crossing swing that cannot be built); None
    without one."""
    for d in ssta:
        if d.get("decision") == "too_large":
            reason = str(d.get("reason", ""))
            return next((cat for key, cat in REFUSALS if key in reason), "other")
    return None


def classify(report: dict[str, Any], end: dict[str, Any]) -> str:
    """The outcome class (module docstring) of a scene's report and its ``walk_end``."""
    w, c = report["walking"], report["collisions"]
    if c["robot_obstacle_contacts"] > 0:
        return "collided"
    if w["fell"]:
        return "fell"
    if not end["finished"] or w["steps_completed"] < w["steps_planned"]:
        return "incomplete"
    if refused(report) and end["goal_shortfall_m"] >= STOP_SHORTFALL:
        return "stopped_safely"
    return "passed"
