"""What the servos do with the newest command while no newer one arrives (command loss).

Each command carries, besides the joint targets q_ref and rates qd_ref of its own cycle, a
horizon of set points: the joint targets ``q_horizon[i]`` at (i + 1) ``horizon_dt`` after it, the
plan's joint reference as the controller already knows it (``rt_core.controller.horizon``). A
command that is ``stale`` cycles old (0: it arrived for this cycle) gives the servos:

- the horizon, linearly interpolated at s = stale dt (knot 0 is q_ref), with the segment's slope
  as the rate target, while s lies within it;
- past its end (or without a horizon), the end point's rate ramped linearly to zero in
  ``stop_time`` T: q = q_e + v_e (u - u^2 / (2 T)), u the time past the end, then held at
  q_e + v_e T / 2.

Why a horizon and a short stop, not the last rates continued: continued for 0.1 s, exp1's step
over the box, descending at 1.6 m/s 97 mm above the floor (its plan brakes it to 0 over those
97 mm, about 19 m/s^2), was driven 160 mm down, into the floor (an 80 ms gap fell, 40 ms landed
26 mm off). Along the horizon the foot brakes as planned; a ramp to zero in T moves it v T / 2
further (3.2 mm at 1.6 m/s for T = 4 ms) before the servos' own torque limits stop the leg.
Only a position command is played: a command that holds (or switches the servos off) keeps doing
so. docs/reliability.md, "Command loss", has the measurements.
"""

from __future__ import annotations

import numpy as np

from rt_core.bus.layout import MODE_POSITION


class ServoCommandPlayer:
    """The servo targets of one cycle from the newest command and its age in cycles."""

    def __init__(self, dt: float, stop_time: float) -> None:
        if dt <= 0 or stop_time < 0:
            raise ValueError("the period must be > 0 and the stop time >= 0")
        self.dt = dt
        self.stop_time = stop_time

    def targets(
        self,
        q_ref: np.ndarray,
        qd_ref: np.ndarray,
        mode: int,
        stale: int,
        horizon: np.ndarray | None = None,
        horizon_dt: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """(q, qd, mode) for the servos this cycle; ``horizon`` the command's knots in use
        (n x 24, after q_ref's cycle at ``horizon_dt`` spacing), ``stale`` the cycles since the
        command arrived."""
        if stale <= 0 or mode != MODE_POSITION:
            return q_ref, qd_ref, mode
        s = stale * self.dt
        n = 0 if horizon is None or horizon_dt <= 0 else len(horizon)
        if n and s <= n * horizon_dt + 1e-12:
            j = min(int(s / horizon_dt + 1e-9), n - 1)  # segment j: knot j (0: q_ref) to j + 1
            a = q_ref if j == 0 else horizon[j - 1]
            b = horizon[j]
            f = min(1.0, max(0.0, s / horizon_dt - j))
            rate = (b - a) / horizon_dt
            return a + f * (b - a), rate, MODE_POSITION
        if n:
            q_end = horizon[-1]
            v_end = (horizon[-1] - (horizon[-2] if n > 1 else q_ref)) / horizon_dt
            u = s - n * horizon_dt
        else:
            q_end, v_end, u = q_ref, qd_ref, s
        T = self.stop_time
        if u < T:
            return q_end + v_end * (u - u * u / (2.0 * T)), v_end * (1.0 - u / T), MODE_POSITION
        return q_end + v_end * (0.5 * T), np.zeros_like(q_ref), MODE_POSITION
