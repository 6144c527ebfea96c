"""Plant profiles: how far the simulated robot and its sensors differ from the controller's model.

A ``PlantProfile`` gives spreads (noise standard deviations, relative spreads of masses and gains,
ranges); ``draw_plant(profile, seed)`` turns it into one concrete ``PlantInstance`` (the actual
masses, gains, friction, biases, ...) with a numpy Generator seeded from ``seed``, so the same
profile and seed always give the same plant. The simulator (``simhost.simulator.Simulator``)
applies an instance to its compiled MuJoCo model; the controller keeps its nominal model.

Every deviation is drawn as a standard value scaled by the profile's spread, in a fixed order
whatever the profile: ``harsh`` with seed s is ``realistic`` with seed s at twice the deviations.
Relative spreads and the CoM offsets are uniform in [-spread, +spread]; biases are Gaussian with
the given standard deviation per axis; the floor friction is uniform in its range. The profiles
and their figures: docs/plant.md.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from rt_core.model.robot_model import MJCF_FILE, N_ACTUATED, SIDES
from rt_core.world.scenario import PLANT_PROFILES


@dataclass(frozen=True)
class PlantProfile:
    """The spreads of a plant (SI units; relative spreads as fractions, 0.05 = +-5 %)."""

    name: str
    # white Gaussian sensor noise, standard deviation per sample and axis
    joint_angle_noise: float = 0.0  # rad
    joint_rate_noise: float = 0.0  # rad/s
    force_noise: float = 0.0  # N, each foot's F/T sensor
    torque_noise: float = 0.0  # N m
    imu_angle_noise: float = 0.0  # rad, a small random rotation of the IMU's orientation
    gyro_noise: float = 0.0  # rad/s
    accel_noise: float = 0.0  # m/s^2
    # constant sensor biases drawn once per run, standard deviation per axis
    force_bias: float = 0.0  # N
    torque_bias: float = 0.0  # N m
    imu_angle_bias: float = 0.0  # rad (a mounting misalignment of the IMU)
    gyro_bias: float = 0.0  # rad/s
    accel_bias: float = 0.0  # m/s^2
    # the robot's links and servos, per link or per joint
    mass_spread: float = 0.0  # relative, each link's mass
    inertia_spread: float = 0.0  # relative, each link's inertia (all three principal moments)
    com_spread: float = 0.0  # m, each link's CoM offset per axis (link frame)
    kp_spread: float = 0.0  # relative, each servo's position gain
    kv_spread: float = 0.0  # relative, each servo's damping gain
    # the floor and the bus
    friction: tuple[float, float] = (1.0, 1.0)  # sliding friction of floor contacts, (lo, hi)
    latency_cycles: int = 0  # control cycles a command waits on the bus before the servos get it
    encoder_cpr: int = 0  # joint encoder counts per revolution; 0: no quantization

    def __post_init__(self) -> None:
        lo, hi = self.friction
        if not 0.0 < lo <= hi:
            raise ValueError(f"plant {self.name!r}: friction range must be 0 < lo <= hi")
        if self.latency_cycles < 0 or self.encoder_cpr < 0:
            raise ValueError(f"plant {self.name!r}: latency and encoder counts must be >= 0")
        for spread in (self.mass_spread, self.inertia_spread, self.kp_spread, self.kv_spread):
            if not 0.0 <= spread < 1.0:
                raise ValueError(f"plant {self.name!r}: relative spreads must be in [0, 1)")

    @property
    def quantum(self) -> float:
        """The encoder's step, rad (0: none): 2 pi / counts per revolution."""
        return 2.0 * np.pi / self.encoder_cpr if self.encoder_cpr else 0.0


IDEAL = PlantProfile("ideal")

#: the figures of issue 14: the noise under which exp2 failed, biases of the same size, and
#: the model spreads of a robot whose parameters are known from CAD and a calibration
REALISTIC = PlantProfile(
    "realistic",
    joint_angle_noise=1e-4,
    joint_rate_noise=0.01,
    force_noise=5.0,
    torque_noise=0.5,
    imu_angle_noise=2e-3,
    gyro_noise=5e-3,
    accel_noise=0.05,
    force_bias=5.0,
    torque_bias=0.5,
    imu_angle_bias=2e-3,
    gyro_bias=5e-3,
    accel_bias=0.05,
    mass_spread=0.05,
    inertia_spread=0.05,
    com_spread=0.01,
    kp_spread=0.10,
    kv_spread=0.10,
    friction=(0.6, 1.0),
    latency_cycles=1,
    encoder_cpr=2**19,
)


def _twice(p: PlantProfile, name: str) -> PlantProfile:
    """``p`` with every noise, bias and spread doubled (the encoder's step too)."""
    doubled = {
        f: 2.0 * getattr(p, f)
        for f in p.__dataclass_fields__
        if f.endswith(("_noise", "_bias", "_spread"))
    }
    return replace(p, name=name, encoder_cpr=p.encoder_cpr // 2, **doubled)


HARSH = replace(_twice(REALISTIC, "harsh"), friction=(0.5, 0.5), latency_cycles=2)

PROFILES: dict[str, PlantProfile] = {p.name: p for p in (IDEAL, REALISTIC, HARSH)}
assert tuple(PROFILES) == PLANT_PROFILES  # the names the scenario loader and CLI accept


def profile(name: str) -> PlantProfile:
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown plant profile {name!r} (known: {', '.join(PROFILES)})") from None


@functools.cache
def robot_bodies() -> tuple[str, ...]:
    """Names of the robot's bodies (the torso and its subtree), in the MJCF's order."""
    m = mujoco.MjModel.from_xml_path(str(MJCF_FILE))
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    return tuple(m.body(b).name for b in range(m.nbody) if m.body_rootid[b] == torso)


@dataclass(frozen=True, eq=False)
class PlantInstance:
    """One concrete plant: per link (``bodies`` order) and per joint (ACTUATED_JOINTS order)."""

    profile: PlantProfile
    seed: int
    bodies: tuple[str, ...]
    mass_scale: np.ndarray  # (n_bodies,) factor on each link's mass
    inertia_scale: np.ndarray  # (n_bodies,) factor on each link's principal moments
    com_offset: np.ndarray  # (n_bodies, 3) m added to each link's CoM, link frame
    kp_scale: np.ndarray  # (24,)
    kv_scale: np.ndarray  # (24,)
    friction: float  # sliding friction of floor contacts
    ft_bias: dict[str, np.ndarray] = field(default_factory=dict)  # side -> (fx..tz) added
    imu_angle_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rotation vector
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def name(self) -> str:
        return self.profile.name

    @property
    def noise_seed(self) -> list[int]:
        """Seed of the sensor noise's own stream (apart from the draw's, so that a noise sample
        never repeats a drawn deviation)."""
        return [self.seed, 1]

    @property
    def changes_model(self) -> bool:
        """Whether the MuJoCo model's links, servos or floor differ from the nominal ones."""
        p = self.profile
        return bool(
            p.mass_spread
            or p.inertia_spread
            or p.com_spread
            or p.kp_spread
            or p.kv_spread
            or p.friction != IDEAL.friction
        )

    def summary(self) -> dict:
        """The drawn values as plain data (for logs and docs)."""
        return {
            "profile": self.name,
            "seed": self.seed,
            "mass_scale": dict(zip(self.bodies, self.mass_scale.round(4).tolist())),
            "kp_scale": self.kp_scale.round(4).tolist(),
            "friction": round(self.friction, 4),
            "ft_bias": {s: b.round(3).tolist() for s, b in self.ft_bias.items()},
            "gyro_bias": self.gyro_bias.round(5).tolist(),
            "latency_cycles": self.profile.latency_cycles,
        }


def draw_plant(
    prof: PlantProfile | str, seed: int, bodies: tuple[str, ...] | None = None
) -> PlantInstance:
    """One plant of ``prof`` (a profile or its name), deterministic in ``seed`` (an integer >= 0).

    Draw order (fixed, whatever the spreads): masses, inertias, CoM offsets, kp, kv, friction,
    F/T biases (right force, right torque, left force, left torque), IMU angle, gyro, accel bias.
    """
    p = profile(prof) if isinstance(prof, str) else prof
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"plant seed must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    names = robot_bodies() if bodies is None else tuple(bodies)
    n = len(names)
    rng = np.random.default_rng(seed)

    def rel(spread: float, size: int) -> np.ndarray:
        return 1.0 + spread * rng.uniform(-1.0, 1.0, size)

    mass = rel(p.mass_spread, n)
    inertia = rel(p.inertia_spread, n)
    com = p.com_spread * rng.uniform(-1.0, 1.0, (n, 3))
    kp = rel(p.kp_spread, N_ACTUATED)
    kv = rel(p.kv_spread, N_ACTUATED)
    lo, hi = p.friction
    friction = lo + (hi - lo) * rng.uniform(0.0, 1.0)
    ft = {}
    for side in SIDES:
        f = p.force_bias * rng.standard_normal(3)
        t = p.torque_bias * rng.standard_normal(3)
        ft[side] = np.concatenate([f, t])
    imu = p.imu_angle_bias * rng.standard_normal(3)
    gyro = p.gyro_bias * rng.standard_normal(3)
    acc = p.accel_bias * rng.standard_normal(3)
    return PlantInstance(
        p, seed, names, mass, inertia, com, kp, kv, float(friction), ft, imu, gyro, acc
    )
