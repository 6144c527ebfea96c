"""Closed-loop foot placement: the swing foot lands on the planned world foothold as estimated.

The IK integrates its own reference configuration; the real robot differs from it by servo
deflection and small slips, and the difference adds up step after step (measured: about 1.5 mm
per step forward on the flat walk, 18 mm after 12 steps). Here each foot's reference is the
plan's plus an offset: horizontal o_f and yaw psi_f; the CoM's reference follows the supporting
feet's offsets, so the IK's references stay continuous while the real feet land where planned:

- At lift-off of a step, with S_w, psi_w the planned stance foothold and yaw, S_est, psi_est the
  estimated real stance sole's (forward kinematics of the measured joints, IMU attitude) and
  o_s, psi_s the stance foot's offsets, the map from IK to real coordinates is the rotation by
  d = psi_est - (psi_w + psi_s) about the stance sole, S_ik = S_w + o_s -> S_est. The real landing
  equals the planned F_w, psi_fw for the IK targets  F_ik = S_ik + R(-d) (F_w - S_est),
  psi_ik = psi_fw - d, i.e. the swing foot's new offsets are

      o_new = S_w + o_s - F_w + R(-d) (F_w - S_est),      psi_new = psi_s + (psi_w - psi_est)

  (for d = 0: o_new = o_s + (S_w - S_est)). The yaw part (``yaw``) is off: after exp1's
  over-step the feet stood 10-20 mrad off their planned yaw and, with the feet 0.22 m apart, the
  following landings missed by 2-5 mm forward or back, alternately; correcting it halved that on
  exp1, but on the soak's circles the yaw offsets grew step after step (lockstep: 60 mrad after
  150 s, the position offsets at their bound, touchdown error 78 mm; with a 5 mrad dead band it
  fell at 88 s; bounded to 20 mrad, 9.0 / 3.9 mm max / mean against 4.1 / 3.2). Not understood.
- During the swing the swing foot's offsets blend from their old values to the new ones with the
  quintic blend 10u^3 - 15u^4 + 6u^5 (zero rate at lift-off and touchdown).
- The CoM's offset is the stance foot's in single support and blends from the old stance foot's to
  the new one's over each double-support phase, as the weight moves; the torso's yaw offset is the
  mean of the feet's (the plan's torso faces the feet's mean yaw).
- Early contact, on fast swings (planned peak descent ``early_contact_descent`` or faster; the
  controller passes ``plan_reference.peak_swing_descent``). When the estimator sees the swing
  foot in contact (its F/T sensor's normal force) in the second half of its swing, before the
  planned touchdown, the foot is held where its reference is at that instant: the rest of the
  planned descent is cancelled (the height offset decays, ``t_leak_z``, once the plan has the foot
  on the floor) and, with ``hold_xy``, its horizontal motion stops (the offset becomes the held
  point minus the planned foothold and stays the foot's offset). Measured on exp1's over-step
  (descending at up to 1.6 m/s; contact 28 ms early), with the inertia feed-forward: the impact
  force peak came down from 930 N to 500 N and the stance foot moved 1.5 mm instead of 10. On
  every swing (not gated: the ordinary swings touch 70-90 ms early at 0.05-0.08 m/s, still moving
  0.1-0.6 m/s horizontally) holding them left feet short, and on the soak's circles the foot
  offsets grew until the walk fell (lockstep, 51 s).

Heights are otherwise the stabilizer's business.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rt_core.reference import ReferenceSample

OTHER = {"r": "l", "l": "r"}


def _blend(u: float) -> tuple[float, float]:
    """Quintic blend b(u) and db/du on u clipped to [0, 1]."""
    u = min(max(u, 0.0), 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u)), 30.0 * u * u * (1.0 - u) ** 2


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class FootholdCorrection:
    enabled: bool = True
    max_offset: float = 0.05  # m: a larger correction means the estimate is wrong; keep it bounded
    yaw: bool = False  # correct the yaw too (module docstring: off, it diverges on the soak's circles)
    max_yaw: float = 0.1  # rad, bound of the yaw offset
    early_contact: bool = True  # cancel the rest of the descent of a swing foot that touched down early
    early_contact_descent: float = 1.0  # m/s: ... on swings whose planned descent is this fast
    hold_xy: bool = True  # ... and stop its horizontal motion
    capture_after: float = 0.5  # share of the swing after which a contact counts as a touchdown
    t_leak_z: float = 0.3  # s, decay of a held foot's height offset after the planned touchdown
    offset: dict[str, np.ndarray] = field(default_factory=lambda: {"r": np.zeros(2), "l": np.zeros(2)})

    def __post_init__(self) -> None:
        self.yaw_offset = {"r": 0.0, "l": 0.0}
        self.dz = {"r": 0.0, "l": 0.0}  # height offset of a foot that touched down early (m)
        self._swing_from: dict[str, tuple[np.ndarray, float]] = {}
        self._swing_to: dict[str, tuple[np.ndarray, float]] = {}
        self._held: dict[str, tuple[np.ndarray, float]] = {}  # a foot held since an early contact
        self._planned_step = -1
        self._com_from = np.zeros(2)
        self._com_to = np.zeros(2)
        self._t_prev: float | None = None

    def apply(self, t: float, sample: ReferenceSample, plan, sole_pos: dict[str, np.ndarray],
              sole_rot: dict[str, np.ndarray] | None = None, contact: dict[str, bool] | None = None,
              descent: float = np.inf) -> ReferenceSample:
        """Modify ``sample`` (of ``plan``, a planner StepPlan or None) in place and return it.
        ``sole_pos``, ``sole_rot`` the estimated soles (world), ``contact`` the estimator's contacts,
        ``descent`` the plan's peak swing descent speed (``plan_reference.peak_swing_descent``; default:
        every swing counts as fast)."""
        if not self.enabled or plan is None:
            return sample
        h = 0.0 if self._t_prev is None else min(max(t - self._t_prev, 0.0), 0.2)
        self._t_prev = t
        if plan.index != self._planned_step:
            self._new_step(plan)
        tg = sample.targets
        swing = plan.swing
        if swing is not None and t >= plan.t_liftoff and swing not in self._swing_to:
            self._swing_from[swing] = (self.offset[swing].copy(), self.yaw_offset[swing])
            self._swing_to[swing] = self._landing_offsets(plan, sole_pos, sole_rot)
        if swing is not None and swing in self._swing_to:
            span = max(plan.t_touchdown - plan.t_liftoff, 1e-9)
            b, db = _blend((t - plan.t_liftoff) / span)
            (a, ya), (c, yc) = self._swing_from[swing], self._swing_to[swing]
            self.offset[swing] = a + b * (c - a)
            self.yaw_offset[swing] = ya + b * (yc - ya)
            rate = db / span * (c - a)
            tg.foot_vel[swing] = tg.foot_vel[swing] + np.array((rate[0], rate[1], 0.0))
            tg.foot_omega[swing] = tg.foot_omega[swing] + np.array((0.0, 0.0, db / span * (yc - ya)))
            if (self.early_contact and contact is not None and descent >= self.early_contact_descent
                    and t < plan.t_touchdown
                    and t >= plan.t_liftoff + self.capture_after * span and (contact[swing] or swing in self._held)):
                self._hold(sample, plan)
        for s in ("r", "l"):
            if s not in self._held:
                self.dz[s] -= h * self.dz[s] / self.t_leak_z
        span_ds = max(plan.t_liftoff - plan.t_start, 1e-9) if swing is not None else max(plan.t_end - plan.t_start, 1e-9)
        b, db = _blend((t - plan.t_start) / span_ds)
        com_off = self._com_from + b * (self._com_to - self._com_from)
        for s in ("r", "l"):
            o = self.offset[s]
            tg.foot_pos[s] = tg.foot_pos[s] + np.array((o[0], o[1], self.dz[s]))
            if self.yaw_offset[s] != 0.0:
                tg.foot_rot[s] = _rz(self.yaw_offset[s]) @ tg.foot_rot[s]
        yaw_torso = 0.5 * (self.yaw_offset["r"] + self.yaw_offset["l"])
        if yaw_torso != 0.0:
            tg.torso_rot = _rz(yaw_torso) @ tg.torso_rot
        tg.com = tg.com + np.array((com_off[0], com_off[1], 0.0))
        rate = db / span_ds * (self._com_to - self._com_from)
        tg.com_vel = tg.com_vel + np.array((rate[0], rate[1], 0.0))
        sample.zmp = sample.zmp + com_off
        return sample

    def _landing_offsets(self, plan, sole_pos: dict[str, np.ndarray],
                         sole_rot: dict[str, np.ndarray] | None) -> tuple[np.ndarray, float]:
        """The swing foot's offsets (o_new, psi_new) at lift-off (module docstring)."""
        stance, swing = plan.stance, plan.swing
        s_w = np.asarray(plan.feet_start[stance][:2], dtype=float)
        f_w = np.asarray(plan.feet_end[swing][:2], dtype=float)
        s_est = np.asarray(sole_pos[stance][:2], dtype=float)
        d = 0.0
        if self.yaw and sole_rot is not None:
            R = sole_rot[stance]
            psi_est = math.atan2(R[1, 0], R[0, 0])
            d = _wrap(psi_est - (plan.feet_start[stance][5] + self.yaw_offset[stance]))
            if abs(d) > self.max_yaw:  # |psi_new| = |d|: bounded like the position offset
                d = math.copysign(self.max_yaw, d)
        c, s = math.cos(-d), math.sin(-d)
        v = f_w - s_est
        new = s_w + self.offset[stance] - f_w + np.array((c * v[0] - s * v[1], s * v[0] + c * v[1]))
        n = np.linalg.norm(new)
        if n > self.max_offset:
            new *= self.max_offset / n
        return new, -d  # psi_new = psi_s + psi_w - psi_est = -d

    def _hold(self, sample: ReferenceSample, plan) -> None:
        """Early contact (module docstring): cancel the rest of the swing foot's descent (and motion)."""
        swing = plan.swing
        tg = sample.targets
        if swing not in self._held:
            xy = tg.foot_pos[swing][:2] + self.offset[swing]
            self._held[swing] = (xy, float(tg.foot_pos[swing][2] + self.dz[swing]))
            if self.hold_xy:
                y = self._swing_to[swing][1]
                self._swing_to[swing] = (xy - np.asarray(plan.feet_end[swing][:2], dtype=float), y)
        xy, z = self._held[swing]
        self.dz[swing] = z - float(tg.foot_pos[swing][2])
        if self.hold_xy:
            self.offset[swing] = xy - tg.foot_pos[swing][:2]
            tg.foot_vel[swing] = np.zeros(3)
        else:
            tg.foot_vel[swing] = np.array((tg.foot_vel[swing][0], tg.foot_vel[swing][1], 0.0))

    def _new_step(self, plan) -> None:
        """At a plan boundary: the last swing's offsets are final; the CoM moves to the new stance's."""
        for s, (v, y) in self._swing_to.items():
            self.offset[s] = v.copy()
            self.yaw_offset[s] = y
        self._swing_from.clear()
        self._swing_to.clear()
        self._held.clear()
        self._com_from = self._com_to.copy()
        if plan.stance is not None:
            self._com_to = self.offset[plan.stance].copy()
        else:  # standing: between both feet
            self._com_to = 0.5 * (self.offset["r"] + self.offset["l"])
        self._planned_step = plan.index
