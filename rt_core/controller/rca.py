"""Reactive 3D collision avoidance (RCA): the potential-field modification of the swing foot.

Every cycle, on the IK's reference configuration q (paper III-C, eq. 12-14):

    grad_q H = sum_l H_coll'(d_l) dd_l/dq + grad_q H_limit,
    v_avoid  = -S (J_w#)^T grad_q H,   (J_w#)^T = (J W^-1 J^T)^-1 J W^-1,   low-passed,
    e_F_dot  = v_avoid - K_att e_F,   w1_F = w0_F + e_F,

with the distances and gradients from ``rt_core.controller.distance``. Once the foot has passed
the obstacles, at the latest ``replan_time`` before touchdown, e_F follows a quintic to exactly
zero (``decay_quintic``). The height of e_F stays >= 0 (the foot is never lowered below its
plan); in double support e_F is zero. H_coll, H_limit and the parameters: docs/rca.md."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

# imported here: numpy loads it lazily, and that cost the loop 3-4 ms at the first re-planning
import numpy.polynomial.polynomial as npoly
import pinocchio as pin

from rt_core.config import PotentialParams, RCAParams, default_config
from rt_core.controller.distance.engine import DistanceEngine
from rt_core.controller.distance.pairs import SELF, PairDistances
from rt_core.model.ik import RMRC, SLICE_FOOT, TaskTargets
from rt_core.model.obstacle_motion import motion_of
from rt_core.model.robot_model import LEG_JOINTS, RobotModel
from rt_core.model.ssv_model import SSV


@dataclass(frozen=True)
class Potential:
    """H_coll of one pair class: activation distance d_a (m), slope s0 at contact (dH/dd = -s0),
    t_c in (0, 1), the fraction of d_a where the cubic joins the quadratic, and a margin m >= 0
    (m): H is taken at d - m, so it acts from d_a + m on and reaches its contact slope m before
    the SSVs touch (the real robot may be that far from the IK's reference)."""

    activation: float
    slope: float
    join: float = 0.5
    margin: float = 0.0

    def __post_init__(self) -> None:
        if not (self.activation > 0 and self.slope >= 0 and 0 < self.join < 1 and self.margin >= 0):
            raise ValueError(f"potential: need d_a > 0, s0 >= 0, 0 < t_c < 1, m >= 0, got {self}")

    @classmethod
    def of(cls, params: PotentialParams) -> Potential:
        return cls(params.activation, params.slope, params.join, params.margin)

    @property
    def reach(self) -> float:
        """The distance below which H acts: d_a + m."""
        return self.activation + self.margin

    def slope_at(self, d: float) -> float:
        """dH/dd at one distance (the scalar form of ``value_and_slope``)."""
        da, s0, tc = self.activation, self.slope, self.join
        d = d - self.margin
        if d >= da:
            return 0.0
        if d >= tc * da:
            return -s0 * (da - d) ** 2 / ((1 - tc**2) * da**2)
        return 2 * s0 * d / ((1 + tc) * da) - s0

    def value_and_slope(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H(d) and dH/dd, elementwise (method.md eq. 13 reconstructed; d less the margin):
        d >= d_a           : H = 0
        t_c d_a <= d < d_a : H = s0 (d_a - d)^3 / (3 (1 - t_c^2) d_a^2)
        d < t_c d_a        : H = s0 d^2 / ((1 + t_c) d_a) - s0 d
                                 + s0 d_a (1 + t_c + t_c^2) / (3 (1 + t_c))
        """
        da, s0, tc = self.activation, self.slope, self.join
        d = np.asarray(d, dtype=float) - self.margin
        H = np.zeros_like(d)
        dH = np.zeros_like(d)
        cubic = (d >= tc * da) & (d < da)
        u = da - d[cubic]
        H[cubic] = s0 * u**3 / (3 * (1 - tc**2) * da**2)
        dH[cubic] = -s0 * u**2 / ((1 - tc**2) * da**2)
        quad = d < tc * da
        x = d[quad]
        H[quad] = s0 * x**2 / ((1 + tc) * da) - s0 * x + s0 * da * (1 + tc + tc**2) / (3 * (1 + tc))
        dH[quad] = 2 * s0 * x / ((1 + tc) * da) - s0
        return H, dH


def decay_quintic(e0: float, v0: float, a0: float, T: float) -> np.ndarray:
    """Coefficients c (e(s) = sum c_k s^k, s in [0, T]) of the quintic with e(0) = e0, e'(0) = v0,
    e''(0) = a0 and e(T) = e'(T) = e''(T) = 0."""
    c0, c1, c2 = e0, v0, a0 / 2
    # remaining c3..c5 from the three end conditions (a linear system in T)
    M = np.array(
        [[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]]
    )
    rhs = -np.array([c0 + c1 * T + c2 * T**2, c1 + 2 * c2 * T, 2 * c2])
    c3, c4, c5 = np.linalg.solve(M, rhs)
    return np.array([c0, c1, c2, c3, c4, c5])


def _overshoots(c: np.ndarray, T: float, e0: float) -> bool:
    """True if e(s) changes sign against e0, or grows beyond |e0| notably, inside (0, T)."""
    s = np.linspace(0.0, T, 101)[1:-1]
    e = npoly.polyval(s, c)
    if e0 == 0.0:
        return bool(np.any(np.abs(e) > 1e-12))
    return bool(np.any(e * math.copysign(1.0, e0) < -1e-12))


def plan_decay(e0: np.ndarray, v0: np.ndarray, a0: np.ndarray, T: float) -> np.ndarray:
    """Per coordinate (rows) the quintic that brings e to exactly zero at T without overshoot:
    matching the rate and acceleration where that does not overshoot, else the rate alone, else
    starting at rest (the plain blend e0 (1 - 10 s^3 + 15 s^4 - 6 s^5), which never overshoots)."""
    out = np.zeros((len(e0), 6))
    for i in range(len(e0)):
        for v, a in ((v0[i], a0[i]), (v0[i], 0.0), (0.0, 0.0)):
            c = decay_quintic(float(e0[i]), float(v), float(a), T)
            if not _overshoots(c, T, float(e0[i])):
                break
        out[i] = c
    return out


@dataclass
class RCAState:
    e: np.ndarray = field(default_factory=lambda: np.zeros(6))
    e_rate: np.ndarray = field(default_factory=lambda: np.zeros(6))
    v_filtered: np.ndarray = field(default_factory=lambda: np.zeros(6))
    step_index: int = -1
    replan: np.ndarray | None = None  # (6, 6) quintic coefficients
    replan_t0: float = 0.0
    replan_T: float = 0.0
    clear_time: float = 0.0  # s the swing foot has been out of every obstacle's activation distance


_K6 = np.arange(6.0)  # exponents of the quintic


class ReactiveCollisionAvoidance:
    def __init__(
        self,
        robot: RobotModel,
        params: RCAParams | None = None,
        engine: DistanceEngine | None = None,
    ) -> None:
        self.robot = robot
        self.params = params or default_config().controller.rca
        #: H_coll of the robot's own pairs and of robot-obstacle pairs
        self.self_potential = Potential.of(self.params.self_pairs)
        self.obstacle_potential = Potential.of(self.params.obstacle)
        self.engine = engine or DistanceEngine(
            robot, obstacle_activation=self.obstacle_potential.reach
        )
        self.state = RCAState()
        p = self.params
        a = 2 * math.pi * p.filter_hz * p.dt
        self.alpha = a / (1 + a)
        self.k_att = np.asarray(p.k_att, dtype=float)
        m = robot.model
        self.lower, self.upper = m.lowerPositionLimit, m.upperPositionLimit
        leg = {
            s: [robot.joint_v_index(f"{s}_{j}") for j in LEG_JOINTS if j != "toe_flex"]
            for s in ("r", "l")
        }
        pelvis = [robot.joint_v_index(n) for n in ("pelvis_rot", "pelvis_add")]
        self.chain_v = np.array(sorted(leg["r"] + leg["l"] + pelvis))
        self.chain_q = self.chain_v + 1  # q has one more entry (quaternion) before the joints
        self.last: PairDistances | None = None
        self._kind_seen: np.ndarray | None = None
        #: the engine evaluates witness points and gradients only of pairs inside their activation
        #: distance: the others have H_coll' = 0 and do not enter grad_q H
        self.detail = (self.self_potential.reach, self.obstacle_potential.reach)
        # per leg: is the segment of that leg (name "r_..." / "l_...")?
        names = self.engine.segment_names
        self._leg_segment = {
            s: np.array([n.startswith(s + "_") for n in names]) for s in ("r", "l")
        }
        # the last cost gradient was exactly zero (no active pair, no limit term)
        self._g_zero = True
        self._prepare_limits()
        self.min_obstacle = math.inf
        self.min_self = math.inf
        self.active_pairs = 0
        self.v_avoid = np.zeros(6)
        self._data_w = robot.model.createData()  # the IK's configuration in the world

    # -- obstacles --------------------------------------------------------------------------------
    def set_obstacles(self, obstacles: dict[str, list[SSV]]) -> None:
        """Make the engine's obstacle set exactly ``obstacles`` (world frame SSVs by id)."""
        for oid in set(self.engine.obstacle_ids) - set(obstacles):
            self.engine.remove_obstacle(oid)
        for oid, ssvs in obstacles.items():
            self.engine.set_obstacle(oid, self.held(ssvs))

    def update_obstacle(self, obstacle_id: str, ssvs: list[SSV] | None) -> None:
        """Add or move one obstacle, or remove it (``ssvs`` None; an unknown id is ignored)."""
        if ssvs is None:
            if obstacle_id in self.engine.obstacle_ids:
                self.engine.remove_obstacle(obstacle_id)
        else:
            self.engine.set_obstacle(obstacle_id, self.held(ssvs))

    def held(self, ssvs: Sequence[SSV]) -> Sequence[SSV]:
        """What the potential keeps the robot from: a standing obstacle's SSVs; a moving one's
        (``MovingSSVs``) covering the volume it sweeps from its stamp until the next report
        (perception's latency + 1 / rate later), as many SSVs as it has
        (``MovingSSVs.covering``: the middle copy, radius grown by half the way)."""
        m = motion_of(ssvs)
        if m is None:
            return ssvs
        p = self.params
        return m.covering(m.stamp, m.stamp + p.perception_latency + 1.0 / p.perception_rate)

    # -- the cost ----------------------------------------------------------------------------------
    def limit_gradient(self, q: np.ndarray) -> np.ndarray:
        """grad_q H_limit (nv), zero outside the chain and away from the limits."""
        g = np.zeros(self.robot.model.nv)
        qc = q[self.chain_q]
        g[self.chain_v] = self._k_band * (
            np.maximum(0.0, qc - self._hi) - np.maximum(0.0, self._lo - qc)
        )
        return g

    def _limits_quiet(self, q: np.ndarray) -> bool:
        """True if every chain joint is inside [lo, hi] (the band edges), so grad_q H_limit = 0."""
        qc = q.take(self.chain_q)
        return bool((qc <= self._hi).all() and (qc >= self._lo).all())

    def _prepare_limits(self) -> None:
        p = self.params
        top = self.upper[self.chain_q] - p.limit_margin
        bottom = self.lower[self.chain_q] + p.limit_margin
        band = p.limit_band * (top - bottom)
        self._hi, self._lo, self._k_band = top - band, bottom + band, p.k_limit / band**2

    def active_indices(self, res: PairDistances) -> np.ndarray:
        """Indices of the pairs closer than their activation distance (the only ones with
        H_coll'(d) != 0); sets ``active_pairs``."""
        if not len(res):
            self.active_pairs = 0
            return np.zeros(0, dtype=int)
        idx = np.flatnonzero(res.d < self._activation_of(res))
        self.active_pairs = int(idx.size)
        return idx

    def cost_gradient(
        self, res: PairDistances, q: np.ndarray, idx: np.ndarray | None = None
    ) -> np.ndarray:
        """grad_q (H_coll + H_limit) at the reference configuration (nv). Only the pairs closer
        than their activation distance contribute (``idx``, default ``active_indices(res)``; a
        result evaluated with ``detail`` has gradient rows for exactly these); their slopes are
        evaluated one by one (a few pairs: cheaper than masked array arithmetic over all of them).
        Sets ``_g_zero`` if the gradient is exactly zero."""
        if idx is None:
            idx = self.active_indices(res)
        quiet = self._limits_quiet(q)
        g = np.zeros(self.robot.model.nv) if quiet else self.limit_gradient(q)
        if idx.size:
            slopes = np.empty(idx.size)
            for j, i in enumerate(idx):
                pot = self.self_potential if res.kind[i] == SELF else self.obstacle_potential
                slopes[j] = pot.slope_at(float(res.d[i]))
            g += slopes @ res.grad[idx]
        self._g_zero = quiet and not idx.size
        return g

    # -- one cycle ---------------------------------------------------------------------------------
    def _world_data(self, q: np.ndarray, world_map) -> pin.Data:
        """Kinematics of the IK's configuration q moved into the world by the inverse of
        ``world_map`` (the foothold correction's p -> R p + t, world into the IK's frame): the base
        placement becomes M^-1 oMb = (R^T, -R^T t) oMb. The distances to the world's obstacles are
        then those of the real robot standing where it is estimated, and their gradients in q are
        unchanged, since n^T J is invariant under one rotation of both."""
        R = world_map.R
        inv = pin.SE3(R.T, -R.T @ world_map.shift)
        qw = q.copy()
        qw[:7] = pin.SE3ToXYZQUAT(inv * pin.XYZQUATToSE3(q[:7]))
        pin.computeJointJacobians(self.robot.model, self._data_w, qw)
        return self._data_w

    def apply(
        self,
        t: float,
        plan,
        swing: str | None,
        targets: TaskTargets,
        ik: RMRC,
        world_map=None,
    ) -> TaskTargets:
        """Distances on ik's reference configuration and, with a swing foot, the modified reference
        w1.

        ``plan`` is the current step plan (for its lift-off and touchdown times); ``targets`` the
        reference after the stabilizer (w0 plus balance corrections); ``world_map`` the map from
        the world into the IK's frame (``FootholdCorrection.world_to_reference``; None: the same
        frame), by which the obstacles are compared with the robot where it really stands.
        Returns w1.
        """
        p, st = self.params, self.state
        ik.prepare()
        if world_map is None or (world_map.yaw == 0.0 and not world_map.shift.any()):
            data = ik.data
        else:
            data = self._world_data(ik.q, world_map)
        res = self.engine.evaluate_data(data, self.detail)
        self.last = res
        d, ns = res.d, res.n_self  # the self pairs come first
        self.min_self = float(d[:ns].min()) if ns else math.inf
        self.min_obstacle = float(d[ns:].min()) if len(d) > ns else math.inf
        if plan is None or plan.index != st.step_index:
            st.e[:] = 0.0
            st.e_rate[:] = 0.0
            st.v_filtered[:] = 0.0
            st.replan = None
            st.step_index = plan.index if plan is not None else -1
        idx = res.detailed  # evaluated with detail = the activation distances: the active pairs
        self.active_pairs = int(idx.size)
        if (
            not p.enabled
            or swing is None
            or plan is None
            or not (plan.t_liftoff <= t < plan.t_touchdown)
        ):
            self.v_avoid[:] = 0.0
            st.e[:] = 0.0
            st.e_rate[:] = 0.0
            return targets
        g = self.cost_gradient(res, ik.q, idx)
        sl = SLICE_FOOT[swing]
        # (J_w#)^T 0 = 0: no projection needed when nothing pushes
        v = np.zeros(6) if self._g_zero else -ik.pinv_transpose_times(g)[sl]
        self.v_avoid = v
        st.v_filtered += self.alpha * (v - st.v_filtered)
        clear = self._swing_clear(res, swing, idx)
        st.clear_time = st.clear_time + p.dt if clear else 0.0
        late = t >= plan.t_touchdown - p.replan_time
        passed = t >= 0.5 * (plan.t_liftoff + plan.t_touchdown) and st.clear_time >= p.clear_hold
        if st.replan is None and (late or passed):
            T = max(plan.t_touchdown - t, p.dt)
            st.replan = plan_decay(st.e, st.e_rate, np.zeros(6), T)
            st.replan_t0, st.replan_T = t, T
        if st.replan is not None:
            s = min(t - st.replan_t0, st.replan_T)
            powers = s**_K6  # s^k
            dpowers = np.zeros(6)
            dpowers[1:] = _K6[1:] * powers[:-1]  # k s^(k-1)
            st.e = st.replan @ powers
            st.e_rate = st.replan @ dpowers
        else:
            st.e_rate = st.v_filtered - self.k_att * st.e
            st.e = st.e + p.dt * st.e_rate
            if st.e[2] < 0.0:  # never below the planned swing height: the floor is an obstacle too
                st.e[2] = 0.0
                st.e_rate[2] = max(st.e_rate[2], 0.0)
            e0, e1, e2 = st.e[:3].tolist()
            n = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if n > p.max_offset:
                st.e[:3] *= p.max_offset / n
        return self._modified(targets, swing, st.e, st.e_rate)

    def _swing_clear(self, res: PairDistances, swing: str, idx: np.ndarray | None = None) -> bool:
        """No obstacle pair of the swing leg's segments within the activation distance. ``idx``:
        the active pairs (``active_indices``), if known: the obstacle pairs among them are exactly
        the obstacle pairs within the activation distance."""
        ns = res.n_self
        if idx is None:
            idx = np.flatnonzero(res.d < self._activation_of(res))
        leg, first = self._leg_segment[swing], res.first
        return not any(i >= ns and leg[first[i]] for i in idx.tolist())

    def _activation_of(self, res: PairDistances) -> np.ndarray:
        """Per pair of ``res``: its activation distance (cached while the pair set is the same)."""
        if res.kind is not self._kind_seen:
            self._kind_seen = res.kind
            self._da = np.where(
                res.kind == SELF, self.self_potential.reach, self.obstacle_potential.reach
            )
        return self._da

    @staticmethod
    def _modified(
        targets: TaskTargets, swing: str, e: np.ndarray, e_rate: np.ndarray
    ) -> TaskTargets:
        """w1 = w0 + e_F (orientation: exp(e_F,rot) R0), w1_dot = w0_dot + e_F_dot. With e_F and
        its rate exactly zero that is w0 itself (exp(0) = E exactly), so w0 is returned."""
        if not (np.count_nonzero(e) or np.count_nonzero(e_rate)):
            return targets
        out = TaskTargets(
            targets.com,
            targets.com_vel,
            targets.torso_rot,
            targets.torso_omega,
            dict(targets.foot_pos),
            dict(targets.foot_rot),
            dict(targets.foot_vel),
            dict(targets.foot_omega),
        )
        out.foot_pos[swing] = targets.foot_pos[swing] + e[:3]
        out.foot_rot[swing] = pin.exp3(e[3:]) @ targets.foot_rot[swing]
        out.foot_vel[swing] = targets.foot_vel[swing] + e_rate[:3]
        out.foot_omega[swing] = targets.foot_omega[swing] + e_rate[3:]
        return out
