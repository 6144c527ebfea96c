"""What an SSTA re-planning hands the planner: the landings, the crossing steps, the entries.

Each entry is one item of the plan message's "ssta" list (``step_plan.check_ssta_entries``, the
report in docs/contracts.md): the step, the obstacle, the decision (beside, both_feet, too_large),
each foot's strategy (none, sideways, over), the shift dy_m or height dz_m, and the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from planner.obstacle_boxes import Box
from rt_core.walking.step_sequence import Landing


def ssta_entry(
    step: int,
    obstacle: str,
    decision: str,
    reason: str,
    left: str = "none",
    right: str = "none",
    dy: float = 0.0,
    dz: float = 0.0,
) -> dict:
    """One item of the plan message's "ssta" list."""
    return {
        "step": int(step),
        "obstacle": obstacle,
        "decision": decision,
        "left": left,
        "right": right,
        "dy_m": float(dy),
        "dz_m": float(dz),
        "reason": reason,
    }


@dataclass
class Crossing:
    """One step's SSTA change: foot ``side`` swings past ``box`` (raw, in its walking frame)."""

    step: int
    side: str
    decision: str
    strategy: str
    dy: float
    dz: float
    box: Box
    reason: str = ""
    #: the most the swing may rise (over: the sole's height) or shift (sideways: |dy|), m:
    #: highest_step, max_sideways, or for an inward pass the room to the other foot's lane less
    #: min_swing_gap
    limit: float = math.inf

    def entry(self) -> dict:
        """The plan message's "ssta" item for this step."""
        return ssta_entry(
            self.step,
            self.box.label,
            self.decision,
            self.reason,
            left=self.strategy if self.side == "l" else "none",
            right=self.strategy if self.side == "r" else "none",
            dy=self.dy,
            dz=self.dz,
        )


@dataclass
class SSTAResult:
    """The adapted walk: every landing (committed ones first), its progress, the modified steps."""

    landings: list[Landing]
    progress: list[float]
    crossings: dict[int, Crossing] = field(default_factory=dict)
    entries: dict[int, list[dict]] = field(default_factory=dict)
    clusters: list[Box] = field(default_factory=list)
    #: the progress up to which this re-planning looked for obstacles (inf: the whole walk); the
    #: landings beyond it are the walk's commanded ones, to be re-planned as the robot gets there
    horizon: float = math.inf
    #: what the re-planning cost, counted: "landed" (landings placed one by one, the commanded tail
    #: re-used as it is not counted) and "path_samples" (walking frames evaluated)
    work: dict[str, int] = field(default_factory=lambda: {"landed": 0, "path_samples": 0})

    def add_entry(self, step: int, entry: dict) -> None:
        self.entries.setdefault(step, []).append(entry)

    def add_note(self, step: int, obstacle: str, decision: str, reason: str) -> None:
        """An entry at ``step`` that changes no swing (a stop, or a foot landing beside a box)."""
        self.add_entry(step, ssta_entry(step, obstacle, decision, reason))
