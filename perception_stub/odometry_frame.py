"""Obstacles as a sensor on the robot reports them: in the frame the robot believes it stands in.

A sensor fixed to the robot measures a world point p relative to the robot's true pose, and the
robot places it with its estimate of that pose (leg odometry and IMU). The walking controller
works in a gravity-aligned frame whose floor is z = 0 (its IK's), placed on the floor by the
estimate's horizontal position and heading (the foothold correction is a planar motion,
``rt_core.controller.foothold_correction``); the estimate's height and tilt do not move it (its
height drifts by decimetres over ten minutes and nothing in the walk reads it). So the pose that
places what is sensed is the planar one, P(T) = (Rz(heading), (x, y, 0)), and

    p' = D p,   D = P(T_est) P(T_true)^-1:   R_D = Rz(psi_est - psi_true),
                t_D = (x, y, 0)_est - R_D (x, y, 0)_true,

with psi the heading of the base's x axis. The controller and the planner then see an obstacle,
relative to the robot, where the true object is relative to the true robot, and the estimate's
horizontal drift (tens of millimetres after minutes of walking, docs/reliability.md, "Soak") no
longer comes out of the margins. D is rigid: SSV radii are unchanged.

``FrameMap`` is D; ``EstimatePairing`` builds it in the group from the simulator host's true
base poses (``lola/sim/truth``) and the controller's estimate of the same cycle
(``lola/ctrl/telemetry``). Perception re-maps its obstacles only when D has moved a point within
``REACH`` of the robot by more than a tolerance, so that the estimate's millimetre jitter does not
re-send every obstacle at every publication (docs/perception.md, "Frame")."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

#: m: the neighbourhood of the base whose points a map change is measured on: what the RCA acts
#: on (its activation distances are centimetres) and the next two steps' footholds (0.4 m each)
REACH = 1.0


def heading(quat_wxyz) -> float:
    """The heading of a base orientation: the yaw of its x axis projected on the floor."""
    R = quat_to_matrix(quat_wxyz)
    return math.atan2(R[1, 0], R[0, 0])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_to_matrix(quat_wxyz) -> np.ndarray:
    """The rotation matrix of a quaternion (w, x, y, z); normalized first."""
    w, x, y, z = np.asarray(quat_wxyz, dtype=float) / np.linalg.norm(quat_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class FrameMap:
    """The rigid map p -> R p + t from the true world frame to the robot's estimated one."""

    R: np.ndarray
    t: np.ndarray
    #: the true base position D was made at: the centre of the neighbourhood ``shift`` measures
    centre: np.ndarray

    @classmethod
    def identity(cls) -> FrameMap:
        return cls(np.eye(3), np.zeros(3), np.zeros(3))

    @classmethod
    def between(cls, true_pos, true_quat_wxyz, est_pos, est_quat_wxyz) -> FrameMap:
        """D = P(T_est) P(T_true)^-1 for one instant's true and estimated base poses."""
        R = _rz(heading(est_quat_wxyz) - heading(true_quat_wxyz))
        p_true = np.array([true_pos[0], true_pos[1], 0.0], dtype=float)
        p_est = np.array([est_pos[0], est_pos[1], 0.0], dtype=float)
        return cls(R, p_est - R @ p_true, np.asarray(true_pos, dtype=float).copy())

    @classmethod
    def planar(cls, yaw: float, shift_xy, centre) -> FrameMap:
        """The map p -> Rz(yaw) p + (shift_xy, 0) (measured near ``centre``)."""
        t = np.array([shift_xy[0], shift_xy[1], 0.0], dtype=float)
        return cls(_rz(yaw), t, np.asarray(centre, dtype=float).copy())

    @property
    def yaw(self) -> float:
        return math.atan2(self.R[1, 0], self.R[0, 0])

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points (n, 3) mapped."""
        return np.asarray(points, dtype=float) @ self.R.T + self.t

    def shift(self, other: FrameMap, reach: float = REACH) -> float:
        """An upper bound of |D q - D' q| over the points q within ``reach`` of this map's centre
        c: with q = c + u, |(R - R') c + t - t'| + ||R - R'|| reach, where the spectral norm of
        R - R' is 2 sin(theta / 2) for the angle theta of R R'^T."""
        dR = self.R - other.R
        at_centre = np.linalg.norm(dR @ self.centre + self.t - other.t)
        cos = (np.trace(self.R @ other.R.T) - 1.0) / 2.0
        theta = math.acos(min(1.0, max(-1.0, cos)))
        return float(at_centre + 2.0 * math.sin(theta / 2.0) * reach)


class MedianMap:
    """The component-wise median (heading change, x, y shift) of the maps of the last ``window``
    seconds. The estimate's drift grows by millimetres per ten seconds, while its transients
    last tenths of a second and reach 40-57 mm in the realtime group (an over-step's fast
    swing, a touchdown: docs/perception.md, "Frame"); a median over a window longer than twice
    a transient follows the drift, half a window late, and drops the transients. ``window`` 0:
    the newest map."""

    def __init__(self, window: float) -> None:
        if not (isinstance(window, (int, float)) and 0.0 <= window <= 60.0):
            raise ValueError(f"window must be in [0, 60] s, got {window!r}")
        self.window = float(window)
        self._maps: deque[tuple[float, FrameMap]] = deque()
        self.value: FrameMap | None = None

    def add(self, t: float, m: FrameMap) -> FrameMap:
        maps = self._maps
        maps.append((float(t), m))
        while maps[0][0] < t - self.window:
            maps.popleft()
        if len(maps) == 1:
            self.value = m
        else:
            yaw0 = m.yaw  # the medians of yaw differences to the newest: no wrap-around
            yaw = yaw0 + float(np.median([_wrap(x.yaw - yaw0) for _, x in maps]))
            shift = np.median([x.t[:2] for _, x in maps], axis=0)
            self.value = FrameMap.planar(yaw, shift, m.centre)
        return self.value


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class EstimatePairing:
    """Pairs the true base poses of ``lola/sim/truth`` with the controller's estimate of the same
    instant from ``lola/ctrl/telemetry`` (one entry per cycle, batched) into ``FrameMap``s.

    A truth sample at time t is paired once estimates of cycles on both sides of t have arrived:
    the estimated position is interpolated linearly at t, the orientation is the nearer cycle's
    (the base turns by under 1 mrad per 2 ms cycle). ``latest`` is the median of the pairings
    of the last ``window`` seconds (``MedianMap``)."""

    def __init__(self, window: float = 0.0, keep: float = 2.0) -> None:
        self.keep = keep  #: s of estimates kept
        self.median = MedianMap(window)
        self._est: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        #: truth samples waiting for their cycle's estimate (10 Hz: 5 s of them at most)
        self._truth: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=50)
        self.latest: FrameMap | None = None
        self.latest_t = -math.inf  #: the time of the truth sample ``latest`` was made from
        self.paired = 0

    def add_truth(self, t: float, pos, quat_wxyz) -> None:
        if t > self.latest_t:
            self._truth.append((float(t), np.asarray(pos, float), np.asarray(quat_wxyz, float)))
        self._pair()

    def add_estimates(self, t_cycle, pos, quat_wxyz) -> None:
        """A telemetry batch: cycle times (n,), estimated base positions (n, 3) and orientations
        (n, 4)."""
        t_cycle = np.asarray(t_cycle, float)
        pos, quat = np.asarray(pos, float), np.asarray(quat_wxyz, float)
        for k in range(len(t_cycle)):
            if not self._est or t_cycle[k] > self._est[-1][0]:
                self._est.append((float(t_cycle[k]), pos[k], quat[k]))
        self._pair()

    def _pair(self) -> None:
        est = self._est
        while self._truth and est:
            t, p_true, q_true = self._truth[0]
            if t < est[0][0]:  # older than every estimate kept: it cannot be paired any more
                self._truth.popleft()
                continue
            if t > est[-1][0]:  # the estimate of its cycle has not arrived yet
                break
            self._truth.popleft()
            # the cycles around t, searched from the newest: t is a batch or two behind it
            (t1, p1, q1) = (t0, p0, q0) = est[-1]
            for e in reversed(est):
                if e[0] < t:
                    t0, p0, q0 = e
                    break
                t1, p1, q1 = (t0, p0, q0) = e
            a = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
            p_est = (1.0 - a) * p0 + a * p1
            q_est = q1 if a >= 0.5 else q0
            self.latest = self.median.add(t, FrameMap.between(p_true, q_true, p_est, q_est))
            self.latest_t = t
            self.paired += 1
        if est:
            horizon = est[-1][0] - self.keep
            while est and est[0][0] < horizon:
                est.popleft()
