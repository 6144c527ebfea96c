"""SSTA: step sequence and heuristic trajectory adaption (paper section III-B, method.md section 2).

Once per step, before the walking pattern, the footholds of the steps not yet planned and the
support points of their swings change so that the feet approximately avoid the obstacles' boxes;
the controller's RCA does the rest. The method, its limits and why: docs/rca.md, "SSTA".

limits (SSTALimits, the longest step), path (walking frames, forbidden progress), decide (per
obstacle cluster), fitter (one re-planning), timing (a crossing swing's window), adapt (its
support points), result (what a re-planning returns), walk (SSTA, the entry).
"""

from planner.ssta.adapt import AdaptedSwing, adapt_swing
from planner.ssta.limits import EPS, SSTALimits, longest_step_for, swing_peak
from planner.ssta.path import WalkPath
from planner.ssta.result import Crossing, SSTAResult
from planner.ssta.timing import SwingWindow, swing_window
from planner.ssta.walk import SSTA

__all__ = [
    "EPS",
    "SSTA",
    "AdaptedSwing",
    "Crossing",
    "SSTALimits",
    "SSTAResult",
    "SwingWindow",
    "WalkPath",
    "adapt_swing",
    "longest_step_for",
    "swing_peak",
    "swing_window",
]
