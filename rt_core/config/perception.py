"""The perception stub's parameters: how often and how well it senses the scenario's objects."""

from __future__ import annotations

from dataclasses import dataclass

from rt_core.config.typed import param


@dataclass(frozen=True)
class PerceptionParams:
    """What the stub publishes and how: at ``rate`` (and once more on every change), a full
    snapshot every ``full_period`` with the changes in between, each obstacle as the world was
    ``latency`` ago, its SSV core points with Gaussian noise of std ``noise`` (radii grown by 3
    std to stay conservative) drawn from ``seed``, in the ``frame`` given: "world" (the
    simulation's) or "odometry" (as a sensor on the robot reports them, relative to its true
    pose and placed with its estimate: the median map of ``frame_window``, re-mapped when that
    moves a point near the robot by more than ``frame_tolerance``;
    perception_stub.odometry_frame), each moving obstacle with its velocity estimated over
    ``velocity_window`` (0: none reported). Lockstep runs sense the same way, at the same rate."""

    FRAMES = ("world", "odometry")

    rate: float = param(10.0, 30.0, "Hz", "obstacle publications per second, and one per change")
    full_period: float = param(
        0.0, 10.0, "s", "between full obstacle snapshots, changes in between; 0: snapshots only"
    )
    latency: float = param(0.0, 5.0, "s", "obstacles reported as the world was this long ago")
    noise: float = param(0.0, 0.1, "m", "std of the noise on SSV core points")
    seed: int = param(0, 2**63 - 1, "", "seed of the noise")
    frame: str = param(doc='of the obstacles: "world" or "odometry" (the robot\'s estimated frame)')
    frame_tolerance: float = param(
        0.0, 0.05, "m", "odometry frame: re-mapped when a point near the robot would move more"
    )
    frame_window: float = param(
        0.0, 60.0, "s", "odometry frame: the median of the pairings of this window is the map"
    )
    velocity_window: float = param(
        0.0, 5.0, "s", "a moving obstacle's velocity: its sensed displacement over this; 0: none"
    )

    def __post_init__(self) -> None:
        if self.frame not in self.FRAMES:
            raise ValueError(f"frame: must be one of {', '.join(self.FRAMES)}, got {self.frame!r}")
