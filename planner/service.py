"""The planner's step service: answers "plan step i from this state" with a StepPlan, timed.

The controller asks for each step at a fixed lead time before the step boundary; the planner
must answer within the budget (10 control cycles = 20 ms, as in the paper). The same service
runs in-process (lockstep runs) and inside the planner process.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from planner.pattern import CoMState, PatternParams, WalkingPattern
from planner.step_plan import StepPlan
from planner.step_sequence import WalkCommand

PLAN_BUDGET_S = 0.020


def walk_command_from_spec(walk) -> WalkCommand:
    """rt_core.scenario.WalkSpec -> planner WalkCommand."""
    return WalkCommand(
        n_steps=walk.steps, step_length=walk.step_length, step_width=walk.step_width,
        step_time=walk.step_time, ds_fraction=walk.double_support,
        turn=math.radians(walk.turn_per_step_deg), sideways=walk.sideways_step, step_height=walk.step_height,
    )


@dataclass
class PlanResult:
    plan: StepPlan
    plan_time: float  # s of computation


class StepPlanner:
    """Plans one step per request from the walk command (and, later, the obstacle set)."""

    def __init__(self, command: WalkCommand, params: PatternParams | None = None, t0: float = 0.0) -> None:
        self.pattern = WalkingPattern(command, params, t0=t0)
        self.plan_times: list[float] = []

    @property
    def n_plans(self) -> int:
        return self.pattern.n_plans

    def step_start(self, index: int) -> float:
        return self.pattern.sequence[index].t_start

    def plan(self, index: int, state: CoMState | None = None) -> PlanResult:
        t0 = time.perf_counter()
        plan = self.pattern.plan_step(index, state)
        dt = time.perf_counter() - t0
        self.plan_times.append(dt)
        return PlanResult(plan, dt)
