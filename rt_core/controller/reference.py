"""The ideal task-space reference w0(t) at one instant, as the controller consumes it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rt_core.model.ik import TaskTargets


@dataclass
class ReferenceSample:
    """The ideal reference at one instant: task targets, ZMP reference and the planned support."""

    targets: TaskTargets
    zmp: np.ndarray
    support: str  # 'double', 'r' or 'l'
    step_index: int = -1
    swing: str | None = None
    plan: object | None = None  # the planner's StepPlan this sample came from
    feet6: dict[str, np.ndarray] | None = None  # each sole's (x, y, z, roll, pitch, yaw) as planned
