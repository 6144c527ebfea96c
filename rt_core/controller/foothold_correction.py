"""Closed-loop foot placement: the swing foot lands on its planned foothold and yaw (as estimated).

Each foot f's reference is the plan's moved by a planar rigid motion T_f(p) = Rz(phi_f) p + t_f.
At lift-off the swing foot's new motion maps the estimated stance foot (S_est, psi_est) onto its
place in the IK (S_ik, psi_w + phi_s):

    T_new(p) = S_ik + Rz(-delta) (p - S_est),   delta = psi_est - psi_w - phi_s,

blended in from T_old over the swing with b = 10u^3 - 15u^4 + 6u^5 (zero rate at both ends). The
CoM, ZMP and torso yaw follow the supporting feet's motions; ``to_reference_frame`` moves the
estimate into the references' frame. A fast swing that touches the floor early is held where its
reference is. Why, the derivation and the measurements: docs/control.md, "Foot placement"."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from rt_core.config import FootholdParams, default_config
from rt_core.controller.estimator import BaseEstimate
from rt_core.controller.reference import ReferenceSample
from rt_core.walking.step_sequence import smoothstep5

OTHER = {"r": "l", "l": "r"}
E_Z = np.array((0.0, 0.0, 1.0))


def _blend(u: float) -> tuple[float, float]:
    """``smoothstep5`` b(u) and db/du = 30 u^2 (1 - u)^2 on u clipped to [0, 1]."""
    u = min(max(u, 0.0), 1.0)
    return smoothstep5(u), 30.0 * u * u * (1.0 - u) ** 2


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def _wrap(a: float) -> float:
    return float(np.arctan2(np.sin(a), np.cos(a)))


@dataclass
class Motion:
    """A planar rigid motion p -> Rz(yaw) p + shift (shift horizontal, world frame)."""

    yaw: float = 0.0
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.R = _rz(self.yaw)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        return self.R @ p + self.shift


IDENTITY = Motion()


def _mix(motions0: tuple[Motion, ...], motions1: tuple[Motion, ...], b: float) -> Motion:
    """The motion between the means of two sets of motions, at the blend b (its yaw and shift
    blended: within O(yaw difference^2) of blending the images)."""
    if len(motions0) == len(motions1) == 1 and (b <= 0.0 or b >= 1.0 or motions0[0] is motions1[0]):
        return motions0[0] if b <= 0.0 else motions1[0]
    y0 = sum(m.yaw for m in motions0) / len(motions0)
    y1 = sum(m.yaw for m in motions1) / len(motions1)
    s0 = sum(m.shift for m in motions0) / len(motions0)
    s1 = sum(m.shift for m in motions1) / len(motions1)
    return Motion(y0 + b * (y1 - y0), s0 + b * (s1 - s0))


def _image(motions: tuple[Motion, ...], p: np.ndarray, v: np.ndarray, zmp: np.ndarray):
    """Mean over ``motions`` of the images of the point p, the velocity v and the floor point zmp
    (x, y), and of their yaws."""
    n = len(motions)
    z = np.array((zmp[0], zmp[1], 0.0))
    return (
        sum(m(p) for m in motions) / n,
        sum(m.R @ v for m in motions) / n,
        sum(m(z)[:2] for m in motions) / n,
        sum(m.yaw for m in motions) / n,
    )


@dataclass
class FootholdCorrection:
    params: FootholdParams = field(default_factory=lambda: default_config().controller.footholds)
    motion: dict[str, Motion] = field(default_factory=lambda: {"r": IDENTITY, "l": IDENTITY})

    def __post_init__(self) -> None:
        self.dz = {"r": 0.0, "l": 0.0}  # height offset of a foot held since an early contact (m)
        self._held: dict[str, np.ndarray] = {}  # the held point of a foot that touched down early
        self._t_prev: float | None = None
        self._swing_from: dict[str, Motion] = {}
        self._swing_to: dict[str, Motion] = {}
        self._planned_step = -1
        self._com_from: tuple[Motion, ...] = (IDENTITY,)
        self._com_to: tuple[Motion, ...] = (IDENTITY,)
        #: this cycle's motion of each foot's and of the CoM's reference (``to_reference_frame``)
        self.current: dict[str, Motion] = {"r": IDENTITY, "l": IDENTITY, "com": IDENTITY}
        #: the map from the (estimated) world into the IK's frame (``world_to_reference``)
        self.world_map: Motion = IDENTITY

    def apply(
        self,
        t: float,
        sample: ReferenceSample,
        plan,
        stance_estimate: dict[str, np.ndarray],
        stance_rot: dict[str, np.ndarray] | None = None,
        contact: dict[str, bool] | None = None,
        descent: float = np.inf,
    ) -> ReferenceSample:
        """Modify ``sample`` (of ``plan``, a planner StepPlan or None) in place and return it;
        ``stance_estimate`` the estimated sole positions (world), ``stance_rot`` their rotations
        (None: no yaw correction), ``contact`` the estimator's foot contacts (None: no early-contact
        hold), ``descent`` the plan's peak swing descent speed
        (``plan_reference.peak_swing_descent``; default: every swing counts as fast)."""
        if not self.params.enabled or plan is None:
            return sample
        h = 0.0 if self._t_prev is None else min(max(t - self._t_prev, 0.0), 0.2)
        self._t_prev = t
        if plan.index != self._planned_step:
            self._new_step(plan)
        swing = plan.swing
        if swing is not None and t >= plan.t_liftoff and swing not in self._swing_to:
            self._swing_from[swing] = self.motion[swing]
            self._swing_to[swing] = self._landing_motion(plan, stance_estimate, stance_rot)
            self.world_map = self._swing_to[swing]
        tg = sample.targets
        for s in ("r", "l"):
            if s == swing and s in self._swing_to:
                span = max(plan.t_touchdown - plan.t_liftoff, 1e-9)
                b, db = _blend((t - plan.t_liftoff) / span)
                m0, m1 = self._swing_from[s], self._swing_to[s]
                p, v = tg.foot_pos[s], tg.foot_vel[s]
                tg.foot_pos[s] = (1.0 - b) * m0(p) + b * m1(p)
                tg.foot_vel[s] = (
                    (1.0 - b) * (m0.R @ v) + b * (m1.R @ v) + db / span * (m1(p) - m0(p))
                )
                m, yaw_rate = _mix((m0,), (m1,), b), db / span * (m1.yaw - m0.yaw)
            else:
                m, yaw_rate = self.motion[s], 0.0
                tg.foot_pos[s], tg.foot_vel[s] = m(tg.foot_pos[s]), m.R @ tg.foot_vel[s]
            self.current[s] = m
            if m.yaw != 0.0 or yaw_rate != 0.0:  # R' = Rz(phi) R, omega' = Rz(phi) omega + phi' e_z
                tg.foot_rot[s] = m.R @ tg.foot_rot[s]
                tg.foot_omega[s] = m.R @ tg.foot_omega[s] + yaw_rate * E_Z
            if (
                s == swing
                and s in self._swing_to
                and self._touched_early(t, plan, contact, descent)
            ):
                self._hold(tg, plan)
            elif s not in self._held:
                self.dz[s] -= h * self.dz[s] / self.params.t_leak_z
                if self.dz[s] != 0.0:
                    tg.foot_pos[s] = tg.foot_pos[s] + self.dz[s] * E_Z
        # the CoM, ZMP and torso: the supporting feet's motions, blended over the double support
        span_ds = (
            max(plan.t_liftoff - plan.t_start, 1e-9)
            if swing is not None
            else max(plan.t_end - plan.t_start, 1e-9)
        )
        b, db = _blend((t - plan.t_start) / span_ds)
        m = self.current["com"] = _mix(self._com_from, self._com_to, b)
        if b >= 1.0 and len(self._com_to) == 1:  # single support: the stance foot's motion alone
            tg.com, tg.com_vel = m(tg.com), m.R @ tg.com_vel
            sample.zmp = m(np.array((sample.zmp[0], sample.zmp[1], 0.0)))[:2]
            yaw_rate = 0.0
        else:
            (c0, v0, z0, y0), (c1, v1, z1, y1) = (
                _image(ms, tg.com, tg.com_vel, sample.zmp) for ms in (self._com_from, self._com_to)
            )
            tg.com = (1.0 - b) * c0 + b * c1
            tg.com_vel = (1.0 - b) * v0 + b * v1 + db / span_ds * (c1 - c0)
            sample.zmp = (1.0 - b) * z0 + b * z1
            yaw_rate = db / span_ds * (y1 - y0)
        if m.yaw != 0.0 or yaw_rate != 0.0:
            tg.torso_rot = m.R @ tg.torso_rot
            tg.torso_omega = m.R @ tg.torso_omega + yaw_rate * E_Z
        return sample

    def _touched_early(
        self, t: float, plan, contact: dict[str, bool] | None, descent: float
    ) -> bool:
        """The swing foot is (or was already) held after an early contact (module docstring)."""
        swing = plan.swing
        if (
            not self.params.early_contact
            or contact is None
            or descent < self.params.early_contact_descent
            or t >= plan.t_touchdown
        ):
            return False
        span = plan.t_touchdown - plan.t_liftoff
        return t >= plan.t_liftoff + self.params.capture_after * span and (
            contact[swing] or swing in self._held
        )

    def _hold(self, tg, plan) -> None:
        """Keep the swing foot at the point its reference had when it touched down early: the
        rest of its descent cancelled, and with ``hold_xy`` its horizontal motion stopped (the
        swing's new motion maps the planned foothold onto the held point)."""
        swing = plan.swing
        if swing not in self._held:
            self._held[swing] = tg.foot_pos[swing] + self.dz[swing] * E_Z
            if self.params.hold_xy:
                m1 = self._swing_to[swing]
                f_w = np.array((plan.feet_end[swing][0], plan.feet_end[swing][1], 0.0))
                shift = self._held[swing] - m1.R @ f_w
                shift[2] = 0.0
                self._swing_to[swing] = Motion(m1.yaw, shift)
        held = self._held[swing]
        self.dz[swing] = float(held[2] - tg.foot_pos[swing][2])
        if self.params.hold_xy:
            tg.foot_pos[swing] = held.copy()
            tg.foot_vel[swing] = np.zeros(3)
        else:
            tg.foot_pos[swing] = np.array((tg.foot_pos[swing][0], tg.foot_pos[swing][1], held[2]))
            tg.foot_vel[swing] = np.array((tg.foot_vel[swing][0], tg.foot_vel[swing][1], 0.0))

    def world_to_reference(self) -> Motion:
        """The map from the estimated world into the IK's frame: T_new of the last lift-off,
        S_est -> S_ik (module docstring). The real robot stands on its stance foot as the IK's on
        its own, so it is the IK's robot moved by the inverse of this map: whatever compares the
        IK's configuration with objects of the world (the RCA's distances) moves one of the two.
        It holds from a lift-off until the next (the stance foot stands still), identity before
        the first."""
        return self.world_map

    def to_reference_frame(self, est: BaseEstimate) -> BaseEstimate:
        """The estimate moved into the frame of this cycle's references (after ``apply``).

        The references are the plan moved by the motions T; the real robot stands where planned
        up to the last step's slip, so T maps its estimate into the IK's frame: the stabilizer
        compares the estimated CoM, DCM and soles with the references, and without this it
        compared points of two frames, wrong by the whole offset (tens of mm once the IK's frame
        has turned against the world's, module docstring). Positions by T, rotations and
        velocities by its rotation."""
        if not self.params.enabled:
            return est
        c, feet = self.current["com"], self.current
        zmp = None if est.zmp is None else c(np.array((est.zmp[0], est.zmp[1], 0.0)))[:2]
        return replace(
            est,
            com=c(est.com),
            com_vel=c.R @ est.com_vel,
            zmp=zmp,
            sole_pos={s: feet[s](p) for s, p in est.sole_pos.items()},
            sole_rot={s: feet[s].R @ R for s, R in est.sole_rot.items()},
        )

    def _landing_motion(
        self, plan, stance_estimate: dict[str, np.ndarray], stance_rot: dict[str, np.ndarray] | None
    ) -> Motion:
        """T_new of the swing foot for landing on its planned foothold (module docstring)."""
        stance = plan.stance
        m_s = self.motion[stance]
        S_w = np.array((plan.feet_start[stance][0], plan.feet_start[stance][1], 0.0))
        e = np.array((stance_estimate[stance][0], stance_estimate[stance][1], 0.0)) - S_w
        n = np.linalg.norm(e)
        if n > self.params.max_offset:
            e *= self.params.max_offset / n
        e_yaw = 0.0
        if stance_rot is not None and self.params.correct_yaw:
            R = stance_rot[stance]
            e_yaw = _wrap(float(np.arctan2(R[1, 0], R[0, 0])) - plan.feet_start[stance][5])
            e_yaw = float(np.clip(e_yaw, -self.params.max_yaw_offset, self.params.max_yaw_offset))
        # delta = psi_est - psi_w - phi_s; T_new(p) = S_ik + Rz(-delta) (p - S_est)
        yaw = m_s.yaw - e_yaw
        R = _rz(yaw)
        shift = m_s(S_w) - R @ (S_w + e)
        shift[2] = 0.0
        return Motion(yaw, shift)

    def _new_step(self, plan) -> None:
        """At a plan boundary: the last swing's motion is final; CoM and torso follow the stance."""
        for s, m in self._swing_to.items():
            self.motion[s] = m
        self._swing_from.clear()
        self._swing_to.clear()
        self._held.clear()
        self._com_from = self._com_to
        if plan.stance is not None:
            self._com_to = (self.motion[plan.stance],)
        else:  # standing: between both feet
            self._com_to = (self.motion["r"], self.motion["l"])
        self._planned_step = plan.index
