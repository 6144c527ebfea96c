"""Closed-loop foot placement: the swing foot lands on the planned world foothold as estimated.

The IK integrates its own reference configuration; the real robot differs from it by servo
deflection and small slips, and the difference adds up step after step (measured: about 1.5 mm
per step forward on the flat walk, 18 mm after 12 steps). Here each foot's reference is the
plan's plus an offset o_f (horizontal), and the CoM's reference follows the supporting feet's
offsets, so the IK's references stay continuous while the real feet land where planned:

- At lift-off of a step, with S_w the planned stance foothold, S_est the estimated real stance
  sole position and o_s the stance foot's offset, the swing foot's new offset is

      o_new = o_s + (S_w - S_est)

  because the map from IK to real coordinates is D = S_est - (S_w + o_s), and the real landing
  F_ik + D equals the planned F_w for F_ik = F_w + o_new.
- During the swing the swing foot's offset blends from its old value to o_new with the quintic
  blend 10u^3 - 15u^4 + 6u^5 (zero rate at lift-off and touchdown, so the landing is unchanged).
- The CoM's offset is the stance foot's in single support and blends from the old stance foot's to
  the new one's over each double-support phase, as the weight moves.

Only the horizontal position is corrected; heights are the stabilizer's business.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rt_core.reference import ReferenceSample

OTHER = {"r": "l", "l": "r"}


def _blend(u: float) -> tuple[float, float]:
    """Quintic blend b(u) and db/du on u clipped to [0, 1]."""
    u = min(max(u, 0.0), 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u)), 30.0 * u * u * (1.0 - u) ** 2


@dataclass
class FootholdCorrection:
    enabled: bool = True
    max_offset: float = 0.05  # m: a larger correction means the estimate is wrong; keep it bounded
    offset: dict[str, np.ndarray] = field(default_factory=lambda: {"r": np.zeros(2), "l": np.zeros(2)})

    def __post_init__(self) -> None:
        self._swing_from: dict[str, np.ndarray] = {}
        self._swing_to: dict[str, np.ndarray] = {}
        self._planned_step = -1
        self._com_from = np.zeros(2)
        self._com_to = np.zeros(2)

    def apply(self, t: float, sample: ReferenceSample, plan, stance_estimate: dict[str, np.ndarray]) -> ReferenceSample:
        """Modify ``sample`` (of ``plan``, a planner StepPlan or None) in place and return it."""
        if not self.enabled or plan is None:
            return sample
        if plan.index != self._planned_step:
            self._new_step(plan)
        swing = plan.swing
        if swing is not None and t >= plan.t_liftoff and swing not in self._swing_to:
            stance = plan.stance
            planned = np.asarray(plan.feet_start[stance][:2], dtype=float)
            new = self.offset[stance] + (planned - stance_estimate[stance][:2])
            n = np.linalg.norm(new)
            if n > self.max_offset:
                new *= self.max_offset / n
            self._swing_from[swing] = self.offset[swing].copy()
            self._swing_to[swing] = new
        if swing is not None and swing in self._swing_to:
            span = max(plan.t_touchdown - plan.t_liftoff, 1e-9)
            b, db = _blend((t - plan.t_liftoff) / span)
            a, c = self._swing_from[swing], self._swing_to[swing]
            self.offset[swing] = a + b * (c - a)
            rate = db / span * (c - a)
            sample.targets.foot_vel[swing] = sample.targets.foot_vel[swing] + np.array((rate[0], rate[1], 0.0))
        span_ds = max(plan.t_liftoff - plan.t_start, 1e-9) if swing is not None else max(plan.t_end - plan.t_start, 1e-9)
        b, db = _blend((t - plan.t_start) / span_ds)
        com_off = self._com_from + b * (self._com_to - self._com_from)
        tg = sample.targets
        for s in ("r", "l"):
            o = self.offset[s]
            tg.foot_pos[s] = tg.foot_pos[s] + np.array((o[0], o[1], 0.0))
        tg.com = tg.com + np.array((com_off[0], com_off[1], 0.0))
        rate = db / span_ds * (self._com_to - self._com_from)
        tg.com_vel = tg.com_vel + np.array((rate[0], rate[1], 0.0))
        sample.zmp = sample.zmp + com_off
        return sample

    def _new_step(self, plan) -> None:
        """At a plan boundary: the last swing's offset is final; the CoM moves to the new stance's."""
        for s, v in self._swing_to.items():
            self.offset[s] = v.copy()
        self._swing_from.clear()
        self._swing_to.clear()
        self._com_from = self._com_to.copy()
        if plan.stance is not None:
            self._com_to = self.offset[plan.stance].copy()
        else:  # standing: between both feet
            self._com_to = 0.5 * (self.offset["r"] + self.offset["l"])
        self._planned_step = plan.index
