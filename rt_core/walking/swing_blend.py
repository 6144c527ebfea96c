"""A swing in the air turned towards another: the revised swing of a step that has begun.

When an obstacle appears while a foot swings towards it, the planner re-plans that step's
landing (``planner.service.StepPlanner.revise``). The foot cannot jump to the new swing: from the
revision time t_r on it follows

    f(t) = a(t) + w(t) (b(t) - a(t)),   w(t) = smoothstep5((t - t_r) / (t_td - t_r)),

a the swing it had, b the new one (the new landing, with its own crossing profile if any). w, w'
and w'' vanish at t_r and w = 1, w' = w'' = 0 at touchdown, so f equals a to second order at t_r
(the foot's reference is C2 across the switch) and lands exactly as b (pose, zero rate). Before
t_r f is a, segment for segment. After it f (a degree-10 polynomial per piece) is written as
quintic Hermite segments through its exact value, velocity and acceleration at knots at most
``SEGMENT`` apart: C2, and within micrometres of f (the interpolation error scales with h^6).
"""

from __future__ import annotations

import math

import numpy as np

from rt_core.walking.quintic import PiecewiseQuintic, hermite_coefficients
from rt_core.walking.step_sequence import smoothstep5
from rt_core.walking.swing import SwingTrajectory

#: s, the longest Hermite segment after the revision time
SEGMENT = 0.02
#: knots of one curve at most (the plan message's bound, rt_core.messages.plan.MAX_KNOTS)
MAX_KNOTS = 64


def _blend_weight(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """smoothstep5 and its first two derivatives in s."""
    s = np.clip(s, 0.0, 1.0)
    w = smoothstep5(s)
    dw = 30.0 * s * s * (1.0 - s) ** 2
    ddw = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    return w, dw, ddw


def _curve(a: PiecewiseQuintic, b: PiecewiseQuintic, t_r: float) -> PiecewiseQuintic:
    """One coordinate of the blended swing (module docstring)."""
    t1 = a.t_end
    head_t = [t for t in a.t if t < t_r - 1e-12]
    head_coef: list[np.ndarray] = []
    for i, t in enumerate(head_t):
        nxt = a.t[i + 1] if a.t[i + 1] < t_r - 1e-12 else t_r
        if nxt == a.t[i + 1]:
            head_coef.append(np.asarray(a.coef[i]))
        else:  # the segment holding t_r, cut there: a quintic is its own Hermite interpolant
            head_coef.append(hermite_coefficients(nxt - t, *a.eval(t), *a.eval(nxt)))
    room = MAX_KNOTS - 1 - len(head_coef)
    n = max(1, min(room, math.ceil((t1 - t_r) / SEGMENT - 1e-9)))
    knots = np.linspace(t_r, t1, n + 1)
    fa, fb = a.eval_many(knots), b.eval_many(knots)
    w, dw, ddw = _blend_weight((knots - t_r) / (t1 - t_r))
    T = t1 - t_r
    d = fb - fa  # (value, velocity, acceleration) of b - a
    f = np.column_stack(
        [
            fa[:, 0] + w * d[:, 0],
            fa[:, 1] + dw / T * d[:, 0] + w * d[:, 1],
            fa[:, 2] + ddw / (T * T) * d[:, 0] + 2.0 * dw / T * d[:, 1] + w * d[:, 2],
        ]
    )
    f[-1] = b.end_state  # lands exactly as b
    tail = [hermite_coefficients(knots[k + 1] - knots[k], *f[k], *f[k + 1]) for k in range(n)]
    t_all = [*head_t, *knots.tolist()]
    return PiecewiseQuintic.from_parts(t_all, [*head_coef, *tail], f[-1].tolist())


def blend_swing(a: SwingTrajectory, b: SwingTrajectory, t_r: float) -> SwingTrajectory:
    """The swing that is ``a`` before ``t_r`` and turns into ``b`` by touchdown (module
    docstring). Both must span the same [t_liftoff, t_touchdown]; t_r at or before lift-off gives
    ``b`` itself (the foot has not left the floor; both start from the same pose)."""
    if abs(a.t_liftoff - b.t_liftoff) > 1e-9 or abs(a.t_touchdown - b.t_touchdown) > 1e-9:
        raise ValueError(
            f"swing blend: the swings span [{a.t_liftoff}, {a.t_touchdown}] and "
            f"[{b.t_liftoff}, {b.t_touchdown}]"
        )
    if t_r <= a.t_liftoff:
        return b
    if t_r >= a.t_touchdown:
        raise ValueError(
            f"swing blend: revision time {t_r} is not before the touchdown {a.t_touchdown}"
        )
    return SwingTrajectory([_curve(ca, cb, t_r) for ca, cb in zip(a.curves, b.curves)])


def peak_acceleration(traj: SwingTrajectory, t_from: float, samples: int = 101) -> float:
    """The largest |linear acceleration| (m/s^2) of the swing foot's position over [t_from,
    touchdown], sampled."""
    ts = np.linspace(max(t_from, traj.t_liftoff), traj.t_touchdown, samples)
    acc = np.column_stack([c.eval_many(ts)[:, 2] for c in traj.curves[:3]])
    return float(np.sqrt((acc * acc).sum(axis=1)).max())
