"""The simulator host's core: MuJoCo physics, Lola-like servo emulation and the robot's sensors.

Servos. Lola's joints are position-controlled by decentralized servo loops. Each joint here is a
MuJoCo position actuator (kp, kv, torque limit from the model) whose damping is integrated
implicitly. A joint rate target qd_des enters through the position target:

    u = q_des + (kv / kp) qd_des   =>   tau = kp (q_des - q) + kv (qd_des - qd),  |tau| <= tau_max,

and the commanded position moves at most ``speed_limit * dt`` per control cycle (the servo's
speed limit). Mode 0 (servo off) leaves only damping; mode 2 (hold) freezes the last target.

Sensors (what a real Lola has, nothing else): joint angles and rates, both feet's 6-axis F/T in
the foot frame (force and torque that the foot exerts on the ankle... see ``read_sensors``), the
torso IMU's orientation, angular rate and specific force, each with optional Gaussian noise, a
constant bias (F/T, IMU) and the joint encoders' quantization.

Plant (``simhost.plant``): a drawn ``PlantInstance`` changes the compiled model (link masses,
inertias and CoMs, servo gains, the floor contacts' friction), sets the sensor noise and delays
every command by its latency: a FIFO of ``latency_cycles`` commands, so the command given at
cycle k drives the servos during cycle k + N (before the first N: hold the initial posture).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from rt_core.config import default_config
from rt_core.model.robot_model import N_ACTUATED, SIDES, joint_speed_limits, pin_to_mujoco_q
from rt_core.model.spec import BIT_FLOORED
from simhost.plant import PlantInstance
from simhost.world import SpecHook, WorldIndex, build_world_spec, index_world

MODE_OFF, MODE_POSITION, MODE_HOLD = 0, 1, 2


@dataclass
class SensorNoise:
    """Standard deviations of additive Gaussian sensor noise (SI units), constant biases and the
    encoders' quantization. A reading is (truth + bias + noise), joint angles then rounded to the
    nearest multiple of 2 pi / encoder_cpr."""

    joint_angle: float = 0.0
    joint_rate: float = 0.0
    force: float = 0.0
    torque: float = 0.0
    imu_angle: float = 0.0  # rad, as a small random rotation
    gyro: float = 0.0
    accel: float = 0.0
    seed: int | Sequence[int] = 0
    ft_bias: dict[str, np.ndarray] | None = None  # side -> (fx, fy, fz, tx, ty, tz) added
    imu_angle_bias: np.ndarray | None = None  # rotation vector (rad) of a fixed misalignment
    gyro_bias: np.ndarray | None = None
    accel_bias: np.ndarray | None = None
    encoder_cpr: int = 0  # counts per revolution; 0: no quantization

    @classmethod
    def of_plant(cls, plant: PlantInstance) -> SensorNoise:
        p = plant.profile
        return cls(
            joint_angle=p.joint_angle_noise,
            joint_rate=p.joint_rate_noise,
            force=p.force_noise,
            torque=p.torque_noise,
            imu_angle=p.imu_angle_noise,
            gyro=p.gyro_noise,
            accel=p.accel_noise,
            seed=plant.noise_seed,
            ft_bias=plant.ft_bias if (p.force_bias or p.torque_bias) else None,
            imu_angle_bias=plant.imu_angle_bias if p.imu_angle_bias else None,
            gyro_bias=plant.gyro_bias if p.gyro_bias else None,
            accel_bias=plant.accel_bias if p.accel_bias else None,
            encoder_cpr=p.encoder_cpr,
        )


def _small_rotation(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``quat`` turned by the small rotation vector ``v`` (rad) in its own frame."""
    dq = np.concatenate([[1.0], 0.5 * v])
    out = np.empty(4)
    mujoco.mju_mulQuat(out, quat, dq / np.linalg.norm(dq))
    return out


@dataclass
class SensorState:
    """One reading of every sensor; F/T are in the foot (sensor) frame, the sign of a load the
    floor puts on the foot (standing: force z > 0)."""

    t: float
    q: np.ndarray  # 24 joint angles
    qd: np.ndarray  # 24 joint rates
    ft: dict[str, np.ndarray]  # side -> (fx, fy, fz, tx, ty, tz)
    imu_quat: np.ndarray  # (w, x, y, z), torso frame in world
    gyro: np.ndarray
    accel: np.ndarray


@dataclass
class Simulator:
    """MuJoCo world stepped at ``physics_dt``; the controller exchanges commands and sensor states
    every ``control_dt``. With a ``plant``, its sensor noise replaces ``noise``."""

    control_dt: float = field(default_factory=lambda: default_config().controller.period)
    physics_dt: float = 0.001
    noise: SensorNoise = field(default_factory=SensorNoise)
    extra: SpecHook | None = None
    plant: PlantInstance | None = None

    def __post_init__(self) -> None:
        spec = build_world_spec(self.extra, timestep=self.physics_dt)
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.idx: WorldIndex = index_world(self.model)
        self.substeps = int(round(self.control_dt / self.physics_dt))
        if abs(self.substeps * self.physics_dt - self.control_dt) > 1e-12:
            raise ValueError("control_dt must be a whole multiple of physics_dt")
        if self.plant is not None:
            self.noise = SensorNoise.of_plant(self.plant)
            if self.plant.changes_model:
                self._apply_plant(self.plant)
        a = self.idx.actuators
        self.kp = self.model.actuator_gainprm[a, 0].copy()
        self.kv = -self.model.actuator_biasprm[a, 2].copy()
        self.speed_limit = joint_speed_limits()
        self.ctrl_lo = self.model.actuator_ctrlrange[a, 0].copy()
        self.ctrl_hi = self.model.actuator_ctrlrange[a, 1].copy()
        self.target = np.zeros(N_ACTUATED)
        self.rng = np.random.default_rng(self.noise.seed)
        self._servo_on = True
        self.latency = self.plant.profile.latency_cycles if self.plant is not None else 0
        self._pending: deque = deque()
        self._fill_pending()

    def _apply_plant(self, plant: PlantInstance) -> None:
        """Write the drawn links, servos and floor friction into the compiled model.

        Gains: kp in gainprm[0] and -kp in biasprm[1], -kv in biasprm[2] (a position actuator).
        Friction: a contact takes the larger sliding friction of its two geoms, so both the floor
        and every robot geom that touches it get the drawn value; robot-obstacle contacts keep
        the obstacles' 1.0 and self contacts their pairs' own. Then ``mj_setConst`` recomputes
        what MuJoCo derives from the masses (subtree masses, the constraint solver's weights).
        """
        m = self.model
        for name, ms, js, dc in zip(
            plant.bodies, plant.mass_scale, plant.inertia_scale, plant.com_offset
        ):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if b < 0:
                raise ValueError(f"the plant's body {name!r} is not in the simulated model")
            m.body_mass[b] *= ms
            m.body_inertia[b] *= js
            m.body_ipos[b] += dc
        a = self.idx.actuators
        kp = m.actuator_gainprm[a, 0] * plant.kp_scale
        kv = -m.actuator_biasprm[a, 2] * plant.kv_scale
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -kv
        for g in self.floor_contact_geoms():
            m.geom_friction[g, 0] = plant.friction
        mujoco.mj_setConst(m, self.data)

    def floor_contact_geoms(self) -> list[int]:
        """The floor geom and every robot geom that can touch it (contact bits, world.py)."""
        m = self.model
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        robot = set(self.idx.robot_bodies.tolist())
        floored = [
            g
            for g in range(m.ngeom)
            if int(m.geom_bodyid[g]) in robot and m.geom_contype[g] & BIT_FLOORED
        ]
        return [floor, *floored]

    def _fill_pending(self) -> None:
        """The latency FIFO before the first commands arrive: hold the current targets."""
        self._pending.clear()
        for _ in range(self.latency):
            self._pending.append((self.target.copy(), np.zeros(N_ACTUATED), MODE_HOLD))

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, q_pin: np.ndarray) -> None:
        """Place the robot at configuration q (pinocchio convention), at rest, servos holding it."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = pin_to_mujoco_q(q_pin)
        self.target = q_pin[7:].copy()
        self.data.ctrl[self.idx.actuators] = self.target
        self._fill_pending()
        mujoco.mj_forward(self.model, self.data)

    def apply_command(
        self, q_des: np.ndarray, qd_des: np.ndarray, mode: int = MODE_POSITION
    ) -> None:
        """Set the servo targets for the next control cycle (see the module docstring); with a
        latency of N cycles, those of the command given N calls before."""
        if self.latency:
            self._pending.append(
                (np.array(q_des, dtype=float), np.array(qd_des, dtype=float), mode)
            )
            q_des, qd_des, mode = self._pending.popleft()
        a = self.idx.actuators
        if mode == MODE_OFF:
            if self._servo_on:
                self.model.actuator_gainprm[a, 0] = 0.0
                self.model.actuator_biasprm[a, 1] = 0.0
                self._servo_on = False
            self.data.ctrl[a] = 0.0
            return
        if not self._servo_on:  # the gains change only when the servos are switched back on
            self.model.actuator_gainprm[a, 0] = self.kp
            self.model.actuator_biasprm[a, 1] = -self.kp
            self._servo_on = True
        if mode == MODE_POSITION:
            step = self.speed_limit * self.control_dt
            self.target = self.target + np.clip(q_des - self.target, -step, step)
            u = self.target + (self.kv / self.kp) * qd_des
        else:  # hold
            u = self.target
        self.data.ctrl[a] = np.clip(u, self.ctrl_lo, self.ctrl_hi)

    def step(self) -> None:
        """Advance the physics by one control cycle."""
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)

    def read_sensors(self) -> SensorState:
        d, s, n, rng = self.data, self.idx.sensor_slices, self.noise, self.rng
        q = d.qpos[self.idx.qpos_joints].copy()
        qd = d.qvel[self.idx.qvel_joints].copy()
        ft = {}
        for side in ("r", "l"):
            # MuJoCo's force/torque sensor gives what the child (foot) subtree exerts on its parent,
            # in the site frame; the floor's load on the foot is its negative.
            f = -d.sensordata[s[f"{side}_ft_force"]]
            t = -d.sensordata[s[f"{side}_ft_torque"]]
            ft[side] = np.concatenate([f, t])
        quat = d.sensordata[s["imu_quat"]].copy()
        gyro = d.sensordata[s["imu_gyro"]].copy()
        acc = d.sensordata[s["imu_acc"]].copy()
        # every draw of this cycle at once, in the order they were drawn one by one (the same
        # stream, the same numbers: rng.normal(0, s, k) is s * k standard normals + 0)
        draws = (
            (q.shape[0] if n.joint_angle else 0)
            + (qd.shape[0] if n.joint_rate else 0)
            + len(SIDES) * (3 * bool(n.force) + 3 * bool(n.torque))
            + 3 * (bool(n.imu_angle) + bool(n.gyro) + bool(n.accel))
        )
        z = rng.standard_normal(draws) if draws else None
        k = 0

        def draw(sigma: float, size: int) -> np.ndarray:
            nonlocal k
            out = sigma * z[k : k + size] + 0.0
            k += size
            return out

        if n.joint_angle:
            q += draw(n.joint_angle, q.shape[0])
        if n.encoder_cpr:
            step = 2.0 * np.pi / n.encoder_cpr
            q = np.round(q / step) * step
        if n.joint_rate:
            qd += draw(n.joint_rate, qd.shape[0])
        for side in SIDES:
            if n.ft_bias is not None:
                ft[side] += n.ft_bias[side]
            if n.force:
                ft[side][:3] += draw(n.force, 3)
            if n.torque:
                ft[side][3:] += draw(n.torque, 3)
        if n.imu_angle_bias is not None:
            quat = _small_rotation(quat, n.imu_angle_bias)
        if n.imu_angle:
            quat = _small_rotation(quat, draw(n.imu_angle, 3))
        if n.gyro_bias is not None:
            gyro += n.gyro_bias
        if n.gyro:
            gyro += draw(n.gyro, 3)
        if n.accel_bias is not None:
            acc += n.accel_bias
        if n.accel:
            acc += draw(n.accel, 3)
        return SensorState(self.time, q, qd, ft, quat, gyro, acc)
