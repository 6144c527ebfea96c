"""The planner's parameters: its budget, the SSTA's margins and tolerances, the walking pattern.

Values live in ``lola.toml``; these classes give each its type, range and unit.
"""

from __future__ import annotations

from dataclasses import dataclass

from rt_core.config.typed import derived, param


@dataclass(frozen=True)
class PatternParams:
    """Walking pattern (control.md): CoM height z_c (m), period dt (s), preview horizon (s), the
    preview controller's weights on ZMP error (1/m^2) and jerk (s^6/m^2), gravity (m/s^2).

    ``foot_mass`` > 0 turns on the three-mass correction: each leg's effective mass (kg) lumped at
    its ankle, ``ankle_height`` above the sole, the rest of the model's ``total_mass`` in the body;
    the CoM is planned so that the three-mass ZMP follows the reference.
    """

    z_c: float = derived("robot.com_height")
    dt: float = derived("planner.period")
    total_mass: float = derived("model.total_mass")
    ankle_height: float = derived("model.ankle_to_sole")
    preview_horizon: float = param(0.2, 5.0, "s")
    zmp_weight: float = param(1e-9, 1e9, "1/m^2")
    jerk_weight: float = param(1e-15, 1e3, "s^6/m^2")
    g: float = param(1.0, 20.0, "m/s^2")
    foot_mass: float = param(0.0, 20.0, "kg")

    def __post_init__(self) -> None:
        if 2.0 * self.foot_mass >= 0.5 * self.total_mass:
            raise ValueError(
                f"foot_mass: two feet of {self.foot_mass} kg leave too little of "
                f"{self.total_mass} kg to the body"
            )


@dataclass(frozen=True)
class PlannerParams:
    """The planner process: its budget per plan (the paper's 10 cycles), the stance soles' margin
    to an obstacle's box, when a changed obstacle set leads to re-planning (rca.md), and whether
    the queued plan of a step not yet begun is revised for obstacles seen after it was sent."""

    plan_budget: float = param(1e-3, 1.0, "s")
    #: the walking pattern's period: the preview control's step and the CoM knots' spacing, not
    #: the controller's (its cycles interpolate the knots exactly, at 2 ms or 1 ms)
    period: float = param(1e-3, 0.01, "s")
    foothold_margin: float = param(0, 0.5, "m")
    swing_margin: float = param(0, 0.3, "m")
    replan_tolerance: float = param(0, 0.1, "m")
    keep_footholds: float = param(0, 0.1, "m")
    revise_plans: bool = param()
    revise_max_swing_acceleration: float = param(0, 1000, "m/s^2")
    max_swing_acceleration: float = param(1, 1000, "m/s^2", "of a crossing swing as planned")
    pattern: PatternParams = param()
