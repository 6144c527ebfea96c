"""Floating-base state estimation from the sensors a real Lola has: IMU, joint angles, foot F/T.

Orientation: the torso IMU's attitude (the IMU site is aligned with the torso frame).

Position (leg odometry): each foot in contact is an anchor fixed in the world. With the measured
joint angles, forward kinematics gives each sole's position relative to the torso, p_f^b; with
the IMU's rotation R, the torso position implied by foot f is  p_b = a_f - R p_f^b.  The estimate
is the normal-force-weighted mean over the feet in contact. When a foot comes into contact, its
anchor is set to the sole position the current estimate predicts (so the estimate stays
continuous). A foot that has just landed still slides and rolls flat for some tens of
milliseconds: for ``settle_time`` after its contact onset its anchor keeps following the
prediction and it carries no weight in the estimate. Between contacts the estimate drifts only by
foot slip and sensor error.

Contact: Fz above ``contact_on`` N switches a foot into contact, below ``contact_off`` out
(hysteresis).

Velocities are differences over the time since the previous update (``elapsed``; ``dt`` when not
given), low-pass filtered with the first-order filter discretized for that interval. After a
stall of the loop (cycles skipped), a difference over one nominal period would read the motion of
the whole gap as a velocity ten or twenty times too large, and the stabilizer would act on it.

The measured ZMP (centre of pressure of both feet) follows from the F/T readings by the
moment balance given in ``zmp_from_ft``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from rt_core.config import EstimatorParams, default_config
from rt_core.controller.attitude import AttitudeFilter
from rt_core.model.robot_model import RobotModel


@dataclass
class BaseEstimate:
    q: np.ndarray  # full configuration (pinocchio), base from estimation, joints measured
    v: np.ndarray  # full velocity (base twist from differentiated position, IMU gyro; joint rates)
    contact: dict[str, bool]
    com: np.ndarray
    com_vel: np.ndarray
    zmp: np.ndarray | None  # measured ZMP on the floor (x, y), None without contact
    sole_pos: dict[str, np.ndarray]  # estimated sole (TCP) positions, world
    sole_rot: dict[str, np.ndarray]


def _quat_wxyz_to_matrix(qw: np.ndarray) -> np.ndarray:
    return (
        pin.Quaternion(float(qw[0]), float(qw[1]), float(qw[2]), float(qw[3])).normalized().matrix()
    )


def _matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd: from the largest of w, x, y,
    z). Not pin.Quaternion(R): its binding leaks 64 bytes per call."""
    r = R.tolist()  # floats: the same IEEE arithmetic as numpy's scalars, without their cost
    t = r[0][0] + r[1][1] + r[2][2]
    if t > 0.0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = [(r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, 0.25 * s]
    else:
        diag = (r[0][0], r[1][1], r[2][2])
        i = diag.index(max(diag))  # the first largest, as argmax
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i][i] - r[j][j] - r[k][k])
        q = [0.0, 0.0, 0.0, (r[k][j] - r[j][k]) / s]
        q[i] = 0.25 * s
        q[j] = (r[j][i] + r[i][j]) / s
        q[k] = (r[k][i] + r[i][k]) / s
    out = np.array(q)
    return out / np.linalg.norm(out)


def zmp_from_ft(
    placements: dict[str, pin.SE3], wrenches: dict[str, np.ndarray], floor_z: float = 0.0
):
    """Centre of pressure on the plane z = floor_z of the feet's contact wrenches.

    For each foot, the wrench (f, tau) at the sensor origin o (foot frame, rotated to world as F, T)
    acts on the robot. The moment about a floor point p is  T + (o - p) x F;  the ZMP is the p
    where its horizontal part vanishes for the sum over the feet:
        p_x = sum(o_x F_z - (o_z - z) F_x - T_y) / sum F_z
        p_y = sum(o_y F_z - (o_z - z) F_y + T_x) / sum F_z
    """
    return _zmp(
        [(M.rotation, M.translation) for M in placements.values()],
        [wrenches[s] for s in placements],
        floor_z,
    )


def _zmp(frames, wrenches, floor_z: float = 0.0):
    """``zmp_from_ft`` of (rotation, origin) pairs and their wrenches, in floats (the same
    arithmetic as on numpy scalars)."""
    num_x = num_y = fz = 0.0
    for (R, o), w in zip(frames, wrenches):
        F = (R @ w[:3]).tolist()
        T = (R @ w[3:]).tolist()
        ox, oy, oz = o.tolist()
        h = oz - floor_z
        num_x += ox * F[2] - h * F[0] - T[1]
        num_y += oy * F[2] - h * F[1] + T[0]
        fz += F[2]
    if fz < 1.0:
        return None
    return np.array([num_x / fz, num_y / fz])


@dataclass
class BaseEstimator:
    robot: RobotModel
    dt: float = field(default_factory=lambda: default_config().controller.period)
    params: EstimatorParams = field(default_factory=lambda: default_config().controller.estimator)

    def __post_init__(self) -> None:
        self.data = self.robot.model.createData()
        self.sole = {s: self.robot.frame_id(f"{s}_sole") for s in ("r", "l")}
        self.ft = {s: self.robot.frame_id(f"{s}_ft") for s in ("r", "l")}
        #: the frames the estimate reads (the model has many more)
        self._frames = tuple(self.sole.values()) + tuple(self.ft.values())
        self.contact = {"r": False, "l": False}
        self.contact_age = {"r": 0.0, "l": 0.0}
        self.anchor: dict[str, np.ndarray] = {}
        self.position: np.ndarray | None = None
        self.velocity = np.zeros(3)
        self.com_prev: np.ndarray | None = None
        self.com_vel = np.zeros(3)
        self.alpha = self._filter_gain(self.dt)
        p = self.params
        self.attitude = (
            AttitudeFilter(p.imu_orientation_noise, p.gyro_noise) if p.attitude_filter else None
        )

    def _filter_gain(self, elapsed: float) -> float:
        """Gain of the first-order low-pass (backward Euler) over ``elapsed`` s: a / (1 + a),
        a = 2 pi f elapsed."""
        a = 2 * np.pi * self.params.velocity_filter_hz * elapsed
        return a / (1 + a)

    def initialize(self, q: np.ndarray) -> None:
        """Start from a known configuration (the standing pose the robot was placed in)."""
        self.position = q[:3].copy()
        self.anchor = {}
        self.contact = {"r": False, "l": False}
        self.contact_age = {"r": 0.0, "l": 0.0}
        if self.attitude is not None:
            self.attitude.reset()

    def update(
        self,
        joints: np.ndarray,
        joint_rates: np.ndarray,
        ft: dict[str, np.ndarray],
        imu_quat: np.ndarray,
        gyro: np.ndarray,
        elapsed: float | None = None,
    ) -> BaseEstimate:
        """One estimate from the sensors; ``elapsed`` is the time since the previous update (s),
        ``dt`` if None (bounded to [dt / 10, 0.2 s])."""
        m, d = self.robot.model, self.data
        if elapsed is None or not np.isfinite(elapsed):
            h, alpha = self.dt, self.alpha
        else:
            h = min(max(float(elapsed), 0.1 * self.dt), 0.2)
            if abs(h - self.dt) < 1e-9:  # a regular cycle (times differ in the last bits)
                h, alpha = self.dt, self.alpha
            else:
                alpha = self._filter_gain(h)
        R = _quat_wxyz_to_matrix(imu_quat)
        q = np.empty(m.nq)
        q[:3] = 0.0
        if self.attitude is not None:
            R, gyro = self.attitude.update(R, gyro, h)
            q[3:7] = _matrix_to_quat_xyzw(R)
        else:  # pinocchio's (x, y, z, w) straight from the IMU's (w, x, y, z)
            w = np.asarray(imu_quat, dtype=float)
            q[3:7] = w[[1, 2, 3, 0]] / np.linalg.norm(w)
        q[7:] = joints
        pin.forwardKinematics(m, d, q)  # base at the origin: relative sole positions
        for f in self._frames:  # only these frames: as framesForwardKinematics places them
            pin.updateFramePlacement(m, d, f)
        rel = {s: d.oMf[f].translation.copy() for s, f in self.sole.items()}
        fz = {s: float(ft[s][2]) for s in ("r", "l")}
        p = self.params
        for s in ("r", "l"):
            was = self.contact[s]
            self.contact[s] = fz[s] > p.contact_on or (was and fz[s] > p.contact_off)
            self.contact_age[s] = self.contact_age[s] + h if (self.contact[s] and was) else 0.0
        settled = {
            s for s in ("r", "l") if self.contact[s] and self.contact_age[s] >= p.settle_time
        }
        if not settled:  # nothing settled yet (e.g. the first cycles): use what is in contact
            settled = {s for s in ("r", "l") if self.contact[s]}
        # the base from the settled anchors first, then (re-)anchor the feet still settling on it
        weights = {s: max(fz[s], 0.0) for s in settled if s in self.anchor}
        if weights and sum(weights.values()) > 0.0:
            total = sum(weights.values())
            new = sum(w * (self.anchor[s] - rel[s]) for s, w in weights.items()) / total
        else:  # the very first cycle, or flight (should not happen while walking): coast
            new = self.position + self.velocity * h
        raw_vel = (new - self.position) / h
        self.velocity += alpha * (raw_vel - self.velocity)
        self.position = new
        for s in ("r", "l"):
            if self.contact[s] and (s not in settled or s not in self.anchor):
                self.anchor[s] = self.position + rel[s]
        q[:3] = self.position
        # every world position is the base-at-origin one shifted by the base position: no second FK
        com = pin.centerOfMass(m, d, pin.KinematicLevel.POSITION, False) + self.position
        if self.com_prev is not None:
            self.com_vel += alpha * ((com - self.com_prev) / h - self.com_vel)
        self.com_prev = com
        # the F/T frames moved by the base position (the identity rotation leaves theirs exact)
        feet = [s for s in ("r", "l") if self.contact[s]]
        frames = []
        for s in feet:
            M = d.oMf[self.ft[s]]
            frames.append((M.rotation, M.translation + self.position))
        zmp = _zmp(frames, [ft[s] for s in feet]) if feet else None
        v = np.zeros(m.nv)
        v[:3] = R.T @ self.velocity  # pinocchio's free-flyer velocity is in the base frame
        v[3:6] = gyro
        v[6:] = joint_rates
        return BaseEstimate(
            q=q,
            v=v,
            contact=dict(self.contact),
            com=com,
            com_vel=self.com_vel.copy(),
            zmp=zmp,
            sole_pos={s: rel[s] + self.position for s in ("r", "l")},
            sole_rot={s: d.oMf[f].rotation.copy() for s, f in self.sole.items()},
        )
