"""The simulator host's parameters: ground truth and what the servos do when commands stop."""

from __future__ import annotations

from dataclasses import dataclass

from rt_core.config.typed import derived, param


@dataclass(frozen=True)
class TruthParams:
    """Ground truth: a fall is the torso below ``fall_height_ratio`` of its standing height or
    tilted beyond ``fall_tilt``; clearance is computed within ``clearance_max``; a touchdown is a
    sole contact after ``min_swing`` in the air, held for ``settle``."""

    fall_height_ratio: float = param(0, 1)
    fall_tilt: float = param(0, 3.2, "rad")
    clearance_max: float = param(0, None, "m")
    min_swing: float = param(0, None, "s")
    settle: float = param(0, None, "s")


@dataclass(frozen=True)
class SimulatorParams:
    control_period: float = derived("controller.period")
    #: between ground-truth messages (and the simulator host's zenoh housekeeping), whatever the
    #: controller's period
    truth_interval: float = param(1e-3, 10.0, "s")
    #: s in which the servos ramp the rates of a command that is not followed by another to zero
    #: at the end of its horizon of set points (``simhost.servo_command``)
    stop_time: float = param(0, 0.1, "s", "servos ramp the last rates to zero when commands stop")
    runtime_slots: int = param(0, 4096, "", "obstacle-pool slots per shape for run-time objects")
    truth: TruthParams = param()
