"""The simulator host's core: MuJoCo physics, Lola-like servo emulation and the robot's sensors.

Servos. Lola's joints are position-controlled by decentralized servo loops. Each joint here is a
MuJoCo position actuator (kp, kv, torque limit from the model) whose damping is integrated
implicitly. A joint rate target qd_des enters through the position target:

    u = q_des + (kv / kp) qd_des   =>   tau = kp (q_des - q) + kv (qd_des - qd),  |tau| <= tau_max,

and the commanded position moves at most ``speed_limit * dt`` per control cycle (the servo's
speed limit). Mode 0 (servo off) leaves only damping; mode 2 (hold) freezes the last target.

Sensors (what a real Lola has, nothing else): joint angles and rates, both feet's 6-axis F/T in
the foot frame (force and torque that the foot exerts on the ankle... see ``read_sensors``), the
torso IMU's orientation, angular rate and specific force, each with optional Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from rt_core.model.robot_model import N_ACTUATED, joint_speed_limits, pin_to_mujoco_q
from simhost.world import SpecHook, WorldIndex, build_world_spec, index_world

MODE_OFF, MODE_POSITION, MODE_HOLD = 0, 1, 2


@dataclass
class SensorNoise:
    """Standard deviations of additive Gaussian sensor noise (SI units)."""

    joint_angle: float = 0.0
    joint_rate: float = 0.0
    force: float = 0.0
    torque: float = 0.0
    imu_angle: float = 0.0  # rad, as a small random rotation
    gyro: float = 0.0
    accel: float = 0.0
    seed: int = 0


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
    every ``control_dt``."""

    control_dt: float = 0.002
    physics_dt: float = 0.001
    noise: SensorNoise = field(default_factory=SensorNoise)
    extra: SpecHook | None = None

    def __post_init__(self) -> None:
        spec = build_world_spec(self.extra, timestep=self.physics_dt)
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.idx: WorldIndex = index_world(self.model)
        self.substeps = int(round(self.control_dt / self.physics_dt))
        if abs(self.substeps * self.physics_dt - self.control_dt) > 1e-12:
            raise ValueError("control_dt must be a whole multiple of physics_dt")
        a = self.idx.actuators
        self.kp = self.model.actuator_gainprm[a, 0].copy()
        self.kv = -self.model.actuator_biasprm[a, 2].copy()
        self.speed_limit = joint_speed_limits()
        self.ctrl_lo = self.model.actuator_ctrlrange[a, 0].copy()
        self.ctrl_hi = self.model.actuator_ctrlrange[a, 1].copy()
        self.target = np.zeros(N_ACTUATED)
        self.rng = np.random.default_rng(self.noise.seed)
        self._servo_on = True

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, q_pin: np.ndarray) -> None:
        """Place the robot at configuration q (pinocchio convention), at rest, servos holding it."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = pin_to_mujoco_q(q_pin)
        self.target = q_pin[7:].copy()
        self.data.ctrl[self.idx.actuators] = self.target
        mujoco.mj_forward(self.model, self.data)

    def apply_command(
        self, q_des: np.ndarray, qd_des: np.ndarray, mode: int = MODE_POSITION
    ) -> None:
        """Set the servo targets for the next control cycle (see the module docstring)."""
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
        if n.joint_angle:
            q += rng.normal(0, n.joint_angle, q.shape)
        if n.joint_rate:
            qd += rng.normal(0, n.joint_rate, qd.shape)
        for side in ft:
            if n.force:
                ft[side][:3] += rng.normal(0, n.force, 3)
            if n.torque:
                ft[side][3:] += rng.normal(0, n.torque, 3)
        if n.imu_angle:
            dq = np.concatenate([[1.0], 0.5 * rng.normal(0, n.imu_angle, 3)])
            out = np.empty(4)
            mujoco.mju_mulQuat(out, quat, dq / np.linalg.norm(dq))
            quat = out
        if n.gyro:
            gyro += rng.normal(0, n.gyro, 3)
        if n.accel:
            acc += rng.normal(0, n.accel, 3)
        return SensorState(self.time, q, qd, ft, quat, gyro, acc)
