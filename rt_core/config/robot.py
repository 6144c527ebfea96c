"""The robot's walking posture: the one CoM height the planner, the stabilizer, the standing
configuration and the simulator's start all use."""

from __future__ import annotations

from dataclasses import dataclass

from rt_core.config.typed import param


@dataclass(frozen=True)
class RobotParams:
    com_height: float = param(0.5, 1.2, "m", "walking CoM height above the floor")
