"""The SSTA's margins and the robot's limits (``SSTALimits``), and the rules derived from the model.

The longest step comes from the leg geometry: l = sqrt(thigh^2 + shank^2 + 2 thigh shank cos(knee))
with the knee at its stretched limit plus a reserve, h = z_c - hip_below_com - ankle_height, step
= 2 sqrt(l^2 - h^2) less a tracking reserve. A crossing swing keeps to its limit as built:
peak(v) = (|v| + PLATEAU_ALLOWANCE)(1 + PLATEAU_OVERSHOOT) (``swing_peak``). How the limits were
found on the model: docs/rca.md, "SSTA".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rt_core.walking.step_sequence import STEP_LENGTH_RANGE

#: tolerance (progress units or m) of the SSTA's comparisons
EPS = 1e-9
#: what the plateau of an adapted swing is set above the required height or shift (``adapt_swing``)
PLATEAU_ALLOWANCE = 0.001
#: how far the built swing may overshoot its plateau, as a share of the plateau's rise: the C4
#: spline through the SWING_POINTS samples rings up to 0.54 % above it and 0.24 % below it (every
#: timing ``swing_window`` may choose; ``plateau``). ``decide`` keeps room for this and
#: PLATEAU_ALLOWANCE below highest_step and max_sideways (``swing_peak``)
PLATEAU_OVERSHOOT = 0.01

# -- the robot's leg geometry (rt_core/model/lola.xml; ``lola model --json``) ----------------------
THIGH, SHANK = 0.44, 0.44  # m
ANKLE_HEIGHT = 0.10  # m, ankle above the sole
HIP_BELOW_COM = 0.068  # m, hip joints below the CoM in the standing posture (0.932 m at z_c = 1.0)
KNEE_STRETCH_LIMIT_DEG = -4.5  # the knee's stretched end (right side)
JOINT_RESERVE_DEG = 5.0  # the controller keeps 5 deg off every joint limit


def longest_step_for(z_c: float, reserve: float = 0.015) -> float:
    """The longest step (m) at CoM height z_c: both feet flat, the hips over their midpoint.

    Each leg reaches l (knee at its stretched limit plus the 5 deg reserve: l = 0.880 m), the hips
    stand h = z_c - 0.068 - 0.10 above the ankles, so the step is 2 sqrt(l^2 - h^2) less
    ``reserve``: at z_c = 1.0, 2 sqrt(0.880^2 - 0.832^2) - 0.015 = 0.56 m. Never more than the
    WalkCommand's largest step length.
    """
    knee = math.radians(KNEE_STRETCH_LIMIT_DEG + JOINT_RESERVE_DEG)
    leg = math.sqrt(THIGH**2 + SHANK**2 + 2.0 * THIGH * SHANK * math.cos(knee))
    h = z_c - HIP_BELOW_COM - ANKLE_HEIGHT
    if h >= leg:
        raise ValueError(
            f"z_c = {z_c} m: the legs cannot reach the floor (hips {h:.3f} m above the ankles, "
            f"legs {leg:.3f} m)"
        )
    return min(2.0 * math.sqrt(leg * leg - h * h) - reserve, STEP_LENGTH_RANGE[1])


@dataclass(frozen=True)
class SSTALimits:
    """Margins (m) and the robot's limits (m) the SSTA plans with (docs/rca.md, "SSTA": why).

    - foothold_margin m_f: between a stance sole and a box (covers the foot SSV's 0.03 m radius).
    - swing_margin m_s: between a swinging sole and a box, beside it or under the raised sole.
    - clearance: the sole over the box's top when stepping over.
    - longest_step: ``longest_step_for(z_c)`` (0.56 m at z_c = 1.0 m).
    - highest_step: the highest sole over an obstacle.
    - max_sideways: the largest lateral shift of a swinging foot.
    - min_swing_gap: between the two soles' lanes when a foot passes inward.
    - extra_room: slack put before and behind a box when the longest step allows it.
    - leg_height: boxes whose bottom is higher do not block the feet (hip height).
    - enter_fraction: the shortest share of the swing an adapted swing may take to rise or shift
      before the box, or to come back after it (``swing_window`` searches up to LONGEST_RAMP).
    - max_swing_acceleration: the largest acceleration (m/s^2) of a crossing swing's foot, as
      built; a faster one is not planned (``Fitter._swing_fault``; 1000: no limit).
    """

    foothold_margin: float = 0.03
    swing_margin: float = 0.015
    clearance: float = 0.03
    longest_step: float = 0.56
    highest_step: float = 0.25
    max_sideways: float = 0.14
    min_swing_gap: float = 0.02
    extra_room: float = 0.0
    leg_height: float = 0.93
    enter_fraction: float = 0.16
    max_swing_acceleration: float = 1000.0

    def __post_init__(self) -> None:
        bounds = {
            "foothold_margin": (0.0, 0.3),
            "swing_margin": (0.0, 0.3),
            "clearance": (0.0, 0.3),
            "longest_step": (0.05, STEP_LENGTH_RANGE[1]),
            "highest_step": (0.0, 0.40),
            "max_sideways": (0.0, 0.40),
            "min_swing_gap": (0.0, 0.3),
            "extra_room": (0.0, 0.3),
            "leg_height": (0.0, 3.0),
            "enter_fraction": (0.1, 0.4),
            "max_swing_acceleration": (1.0, 1000.0),
        }
        for name, (lo, hi) in bounds.items():
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or not lo <= v <= hi
            ):
                raise ValueError(
                    f"SSTALimits.{name}: must be a finite number in [{lo}, {hi}], got {v!r}"
                )

    @classmethod
    def for_com_height(cls, z_c: float, **overrides: float) -> SSTALimits:
        """The limits for a pattern that keeps the CoM at z_c (the longest step depends on it)."""
        return cls(**{"longest_step": longest_step_for(z_c), **overrides})


def swing_peak(level: float) -> float:
    """The most a crossing swing of height or shift |level| reaches (m): its plateau is set
    PLATEAU_ALLOWANCE beyond |level| (``adapt_swing``) and the spline overshoots the plateau by up
    to PLATEAU_OVERSHOOT of its rise: (|level| + allowance)(1 + overshoot)."""
    return (abs(level) + PLATEAU_ALLOWANCE) * (1.0 + PLATEAU_OVERSHOOT)
