"""The controller's parameters: the cycle, estimation, stabilizer, RCA, IK and feed-forwards.

Values live in ``lola.toml`` beside this file (one place); these classes give each its type,
range and unit. Fields marked ``derived`` are filled from another key (the period, the CoM height).
"""

from __future__ import annotations

from dataclasses import dataclass

from rt_core.config.typed import derived, param


@dataclass(frozen=True)
class IKParams:
    """Resolved-motion rate control (RMRC): closed-loop gain K on the task error (1/s), damping
    lambda, k_post on the redundant joints (1/s); joint rates clamped to ``speed_fraction`` of each
    servo's speed limit (or to ``max_joint_rate`` for all, when set); diagonal weights W on the
    generalized velocities of base, legs, pelvis and arms."""

    dt: float = derived("controller.period")
    gain: float = param(0, None, "1/s")
    damping: float = param(0, None)
    posture_gain: float = param(0, None, "1/s")
    speed_fraction: float = param(0, 1)
    weight_base: float = param(0, None)
    weight_leg: float = param(0, None)
    weight_pelvis: float = param(0, None)
    weight_arm: float = param(0, None)
    max_joint_rate: float | None = param(0, None, "rad/s")


@dataclass(frozen=True)
class EstimatorParams:
    """The torso attitude filter (``rt_core.controller.attitude``) and the IMU's noise it is
    derived from (its specification, per reading), contact hysteresis on the F/T normal force
    (N), base-velocity low-pass (Hz), the time a new contact needs before it counts as stance
    (s)."""

    attitude_filter: bool = param()
    imu_orientation_noise: float = param(1e-6, 1.0, "rad")
    gyro_noise: float = param(1e-6, 10.0, "rad/s")
    contact_on: float = param(0, None, "N")
    contact_off: float = param(0, None, "N")
    velocity_filter_hz: float = param(0, None, "Hz")
    settle_time: float = param(0, None, "s")


@dataclass(frozen=True)
class StabilizerParams:
    """DCM feedback and force control of the feet (control.md)."""

    enabled: bool = param()
    com_height: float = derived("robot.com_height")
    k_dcm: float = param(0, None, "1/s")
    zmp_margin: float = param(0, None, "m", "kept inside the support polygon")
    k_tau: float = param(0, None, "rad/(N m s)")
    k_z: float = param(0, None, "m/(N s)")
    t_leak: float = param(1e-3, None, "s")
    max_tilt: float = param(0, None, "rad", "limit of the foot orientation offsets")
    max_dz: float = param(0, None, "m")
    ankle_to_sole: float = param(0, None, "m", "F/T sensor origin above the sole point")
    search_speed: float = param(0, None, "m/s")
    max_search: float = param(0, None, "m")


@dataclass(frozen=True)
class PotentialParams:
    """H_coll of one pair class: activation distance d_a (m), slope s0 at contact (dH/dd = -s0),
    t_c in (0, 1), the fraction of d_a where the cubic joins the quadratic, and the margin m by
    which the distances are taken less (rca.md)."""

    activation: float = param(1e-6, None, "m")
    slope: float = param(0, None)
    join: float = param(1e-6, 1 - 1e-6)
    margin: float = param(0, None, "m", "distances are taken less this (tracking error)")


@dataclass(frozen=True)
class RCAParams:
    """Reactive collision avoidance (rca.md): the two potentials, the joint-limit term, the
    attraction back to the plan, the velocity filter and the re-planning before touchdown."""

    enabled: bool = param()
    dt: float = derived("controller.period")
    obstacle: PotentialParams = param()
    self_pairs: PotentialParams = param()
    k_limit: float = param(0, None)
    limit_margin: float = param(0, None, "rad")
    limit_band: float = param(0, 1, "", "share of the usable range")
    k_att: tuple[float, float, float, float, float, float] = param(0, None, "1/s")
    filter_hz: float = param(0, None, "Hz")
    replan_time: float = param(0, None, "s", "before touchdown: re-planning starts at the latest")
    clear_hold: float = param(0, None, "s", "swing foot clear of every obstacle before re-planning")
    max_offset: float = param(0, None, "m", "|e_F| beyond this means something is wrong")
    #: a moving obstacle is held as the volume it sweeps from its stamp until perception's next
    #: report (latency + 1 / rate after it: ``RCA.held``)
    perception_rate: float = derived("perception.rate")
    perception_latency: float = derived("perception.latency")


@dataclass(frozen=True)
class ServoFFParams:
    """Servo deflection feed-forward (control.md): the share of the predicted deflection fed
    forward, its torque low-pass, the bound per joint, the IK's inertial torques on or off, and the
    name parts of the compensated joints."""

    enabled: bool = param()
    gain: float = param(0, 2)
    filter_hz: float = param(0, None, "Hz")
    max_offset: float = param(0, None, "rad")
    dynamic: bool = param()
    joints: tuple[str, ...] = param()


@dataclass(frozen=True)
class SwingFFParams:
    """Inertia feed-forward on fast swings (control.md): gain, torque low-pass, bound per joint,
    decay once the foot is down, the swing and stance joints compensated, the pelvis joints too."""

    enabled: bool = param()
    gain: float = param(0, 2)
    filter_hz: float = param(0, None, "Hz")
    max_offset: float = param(0, None, "rad")
    t_leak: float = param(1e-3, None, "s")
    min_descent: float = derived("controller.fast_swing_descent")
    swing_joints: tuple[str, ...] = param()
    stance_joints: tuple[str, ...] = param()
    pelvis: bool = param()


@dataclass(frozen=True)
class FootholdParams:
    """Foot placement (control.md): bounds of the stance foot's estimated deviation per step,
    yaw correction, the early-contact hold of fast swings, when a contact counts as touchdown,
    and the decay of a held foot's height offset."""

    enabled: bool = param()
    max_offset: float = param(0, None, "m")
    max_yaw_offset: float = param(0, None, "rad")
    correct_yaw: bool = param()
    early_contact: bool = param()
    early_contact_descent: float = derived("controller.fast_swing_descent")
    hold_xy: bool = param()
    capture_after: float = param(0, 1)
    t_leak_z: float = param(1e-3, None, "s")


@dataclass(frozen=True)
class ControllerParams:
    """The controller process: its period, when it asks for plans, the fast-swing threshold the
    early-contact hold and the inertia feed-forward share, and its stages' parameters."""

    #: the hard loop's period, that of the bus and of the simulator's exchange: 2 ms or 1 ms (a
    #: whole number of the simulator's 1 ms physics steps; ``lola launch --period``)
    period: float = param(0.001, 0.002, "s")
    plan_lead: float = param(0, None, "s", "before a step boundary the next plan is requested")
    fast_swing_descent: float = param(0, None, "m/s")
    #: the command's horizon of set points (``rt_core.controller.horizon``): how far ahead
    #: (0: none) and the spacing of its knots, a whole multiple of the period
    horizon: float = param(0, 0.3, "s", "of the plan's joint reference sent with each command")
    horizon_step: float = param(0.002, 0.05, "s", "between the horizon's knots")
    ik: IKParams = param()
    estimator: EstimatorParams = param()
    stabilizer: StabilizerParams = param()
    rca: RCAParams = param()
    servo_ff: ServoFFParams = param()
    swing_ff: SwingFFParams = param()
    footholds: FootholdParams = param()
