"""The timing of a crossing swing (``swing_window``): when it rises or shifts, crosses, comes back.

The sole crosses the box's x range only on a plateau reached at u_rise and left at u_fall
(smoothstep ramps); the way along the chord is the minimum-jerk spline through waypoints. Of the
candidates (each ramp from enter_fraction to LONGEST_RAMP of the swing) the one of least peak cost

    max over t of max(|a_xy|, |(r x a_xy)_z| / YAW_LEVER, w(t) |a_z|)

wins: a the sole's acceleration, r its position from the stance foot, w VERTICAL_WEIGHT in the
rise and DESCENT_WEIGHT in the descent (docs/rca.md, "SSTA").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from planner.obstacle_boxes import Box
from planner.ssta.limits import SSTALimits
from planner.ssta.result import Crossing
from rt_core.walking.quintic import PiecewiseQuintic
from rt_core.walking.step_sequence import SOLE_HEEL, SOLE_TOE, smoothstep5
from rt_core.walking.swing import SwingSupportPoints


def plateau(u_a: float, u_b: float, u: np.ndarray) -> np.ndarray:
    """0 at the ends, 1 over [u_a, u_b], quintic smoothstep ramps over [0, u_a] and [u_b, 1]
    (C2)."""
    return np.where(
        u <= u_a,
        smoothstep5(u / u_a),
        np.where(u >= u_b, smoothstep5((1.0 - u) / (1.0 - u_b)), 1.0),
    )


def _plateau_acc(u_a: float, u_b: float, u: np.ndarray) -> np.ndarray:
    """The second derivative (per share of the swing squared) of ``plateau``."""

    def acc(s: np.ndarray) -> np.ndarray:
        s = np.clip(s, 0.0, 1.0)
        return s * (60.0 + s * (-180.0 + 120.0 * s))

    return np.where(
        u <= u_a,
        acc(u / u_a) / u_a**2,
        np.where(u >= u_b, acc((1.0 - u) / (1.0 - u_b)) / (1.0 - u_b) ** 2, 0.0),
    )


@dataclass(frozen=True)
class SwingWindow:
    """When (shares of the swing time) and where (shares of the straight way) the sole meets the
    box.

    u_rise: the raised or shifted part is reached; u_in/u_out: the sole's toe reaches the box
    (swing margin included) / its heel leaves it; u_fall: the descent or the way back begins;
    l_in/l_out: the shares of the way at which the toe reaches the box and the heel leaves it."""

    u_rise: float
    u_in: float
    u_out: float
    u_fall: float
    l_in: float
    l_out: float


#: share of the swing between reaching the raised/shifted part and the sole reaching the box (the
#: progress spline passes its waypoints exactly; the plateau's samples follow the ramp within 1 %)
ENTRY_LEAD = 0.02
#: the longest rise/shift-out (u_rise) and descent/way back (1 - u_fall) searched, as shares of the
#: swing (from ``SSTALimits.enter_fraction`` up, in steps of RAMP_STEP)
LONGEST_RAMP, RAMP_STEP = 0.40, 0.02
#: the progress halfway to u_in is this share of l_in: without this waypoint the minimum-jerk
#: spline through (u_in, l_in) would first step back (a quarter rather than an eighth: a cubic
#: start, which leaves room for a longer shift-out within PROGRESS_SLACK)
HOLD_SHARE = 0.25
#: halfway from u_out to the end the progress is 1 less this share of 1 - l_out: the foot is close
#: to its foothold before it comes back in beside the box (docs/rca.md, "SSTA")
HOLD_OUT = 0.03
#: samples of each timing candidate its cost is taken from
TIMING_SAMPLES = 41
#: the yaw moment about the stance foot per kilogram of swing foot, (r x a)_z, counts as an
#: acceleration at this lever (m): the swing's pull on the stance foot, what made it slip
YAW_LEVER = 0.30
#: the vertical acceleration of the rise counts this much against the horizontal one: it does not
#: turn the stance foot, it changes its load (a quick rise made the stance foot slip)
VERTICAL_WEIGHT = 0.75
#: and the descent's this much: the leg reaches far ahead, its knee runs at its speed limit (a
#: quick descent landed the foot short)
DESCENT_WEIGHT = 1.5
#: the progress may run this far (m) behind its lift-off or beyond its foothold (the spline's
#: overshoot)
PROGRESS_SLACK = 0.001


@dataclass(frozen=True)
class TimingTable:
    """Every timing candidate (u_rise, u_fall) of an adapted swing, sampled at TIMING_SAMPLES
    shares: the progress p = base + l_in * with_in + l_out * with_out (positions and second
    derivatives, per share of the swing), the plateau g and its second derivative."""

    n_ramps: int  # candidate i: rise ramp i // n_ramps, fall ramp i % n_ramps
    u_rise: np.ndarray  # (C,)
    u_fall: np.ndarray  # (C,)
    waypoints: np.ndarray  # (C, 4): the progress spline's interior waypoint shares
    p: np.ndarray  # (3, C, N): base, with_in, with_out
    p_acc: np.ndarray  # (3, C, N)
    g: np.ndarray  # (C, N)
    g_acc: np.ndarray  # (C, N)


def progress_waypoints(u_rise: float, u_fall: float) -> tuple[float, float, float, float]:
    """The progress spline's interior waypoint shares: halfway to u_in, u_in, u_out, halfway from
    u_out."""
    u_in, u_out = u_rise + ENTRY_LEAD, u_fall - ENTRY_LEAD
    return (0.5 * u_in, u_in, u_out, 0.5 * (1.0 + u_out))


def progress_values(l_in: float, l_out: float) -> np.ndarray:
    """The progress at 0, the four waypoints (``progress_waypoints``) and 1."""
    return np.array([0.0, HOLD_SHARE * l_in, l_in, l_out, 1.0 - HOLD_OUT * (1.0 - l_out), 1.0])


@lru_cache(maxsize=4)
def timing_table(shortest: float) -> TimingTable:
    """Built once per process: the spline of every candidate for the unit waypoint values."""
    ramps = np.arange(shortest, LONGEST_RAMP + 1e-9, RAMP_STEP)
    u = np.linspace(0.0, 1.0, TIMING_SAMPLES)
    unit = (
        progress_values(0.0, 0.0),
        progress_values(1.0, 0.0) - progress_values(0.0, 0.0),
        progress_values(0.0, 1.0) - progress_values(0.0, 0.0),
    )
    rise, fall, wps, ps, pas, gs, gas = [], [], [], [], [], [], []
    for a in ramps:
        for b in ramps:
            ur, uf = float(a), float(1.0 - b)
            knots = (0.0, *progress_waypoints(ur, uf), 1.0)
            ev = [PiecewiseQuintic.through(knots, v).eval_many(u) for v in unit]
            rise.append(ur)
            fall.append(uf)
            wps.append(knots[1:-1])
            ps.append([e[:, 0] for e in ev])
            pas.append([e[:, 2] for e in ev])
            gs.append(plateau(ur, uf, u))
            gas.append(_plateau_acc(ur, uf, u))
    table = TimingTable(
        len(ramps),
        np.array(rise),
        np.array(fall),
        np.array(wps),
        np.array(ps).transpose(1, 0, 2),
        np.array(pas).transpose(1, 0, 2),
        np.array(gs),
        np.array(gas),
    )
    for a in vars(table).values():
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    return table


def toe_and_heel_shares(
    pts: SwingSupportPoints, box: Box, limits: SSTALimits
) -> tuple[float, float]:
    """(l_in, l_out): the shares of the straight way at which the sole's toe reaches the box's x
    range (swing margin included) and its heel leaves it (0 and 1 when the sole is in it at
    lift-off or touchdown)."""
    (xs, _), (xe, _) = (
        box.to_frame(pts.start[0], pts.start[1]),
        box.to_frame(pts.end[0], pts.end[1]),
    )
    x_in = box.x0 - limits.swing_margin - SOLE_TOE
    x_out = box.x1 + limits.swing_margin - SOLE_HEEL
    span = xe - xs
    if span <= 1e-6:
        return 0.0, 1.0
    l_in = min(max((x_in - xs) / span, 0.0), 1.0)
    return l_in, min(max((x_out - xs) / span, l_in), 1.0)


def apex_rise(pts: SwingSupportPoints) -> float:
    """The nominal swing's apex over the higher foothold (its step height)."""
    return max(v for _, v in pts.points("z")) - max(pts.start[2], pts.end[2])


def swing_window(
    pts: SwingSupportPoints,
    crossing: Crossing,
    limits: SSTALimits,
    stance: tuple[float, float] | None = None,
) -> SwingWindow:
    """The timing of a crossing swing (``adapt_swing``): the candidate (u_rise, u_fall), each ramp
    between ``enter_fraction`` and LONGEST_RAMP of the swing, whose designed profiles (the progress
    spline and the plateau at the crossing's level) have the least peak cost over the swing:

        max over t of  max(|a_xy|, |(r x a_xy)_z| / YAW_LEVER, VERTICAL_WEIGHT |a_z| ("over")),

    a the sole's acceleration and r its position from the stance foot's (``stance``; the yaw term
    left out without it), among the candidates whose progress stays within PROGRESS_SLACK of
    [0, 1] of the way (else the one that leaves it least).

    What it trades: a quick rise or shift-out leaves more of the swing for the way past the box
    (the sole crosses the box's x range only on the plateau), but accelerates the rising or
    shifting coordinate; a lateral ramp far ahead of or behind the stance foot turns it."""
    box = crossing.box
    l_in, l_out = toe_and_heel_shares(pts, box, limits)
    tab = timing_table(limits.enter_fraction)
    T = pts.t_touchdown - pts.t_liftoff
    (x0, y0), (x1, y1) = pts.start[:2], pts.end[:2]
    dx, dy = x1 - x0, y1 - y0
    span = max(math.hypot(dx, dy), 1e-9)
    over = crossing.strategy == "over"
    ex, ey = -math.sin(box.psi), math.cos(box.psi)
    vertical = np.where(
        np.linspace(0.0, 1.0, TIMING_SAMPLES) < 0.5, VERTICAL_WEIGHT, DESCENT_WEIGHT
    ) / (T * T)
    rise = abs(crossing.dz - max(pts.start[2], pts.end[2])) if over else apex_rise(pts)

    def scores(idx: np.ndarray) -> np.ndarray:
        """Each candidate's peak cost (inf where its progress leaves [0, 1] by more than the
        slack)."""
        p = tab.p[0, idx] + l_in * tab.p[1, idx] + l_out * tab.p[2, idx]
        p_acc = (tab.p_acc[0, idx] + l_in * tab.p_acc[1, idx] + l_out * tab.p_acc[2, idx]) / (T * T)
        ax, ay = p_acc * dx, p_acc * dy
        if not over:
            g_acc = crossing.dy * tab.g_acc[idx] / (T * T)
            ax, ay = ax + g_acc * ex, ay + g_acc * ey
        cost = np.maximum(np.hypot(ax, ay), rise * np.abs(tab.g_acc[idx]) * vertical)
        if stance is not None:
            rx, ry = x0 - stance[0] + p * dx, y0 - stance[1] + p * dy
            if not over:
                rx, ry = rx + crossing.dy * tab.g[idx] * ex, ry + crossing.dy * tab.g[idx] * ey
            cost = np.maximum(cost, np.abs(rx * ay - ry * ax) / YAW_LEVER)
        slip = np.maximum(-p.min(axis=1), p.max(axis=1) - 1.0) * span
        return np.where(slip <= PROGRESS_SLACK, cost.max(axis=1), np.inf)

    # every second ramp share first, then the neighbours of the best of those
    n = tab.n_ramps
    coarse = np.array([a * n + b for a in range(0, n, 2) for b in range(0, n, 2)])
    sc = scores(coarse)
    if np.isfinite(sc).any():
        a0, b0 = divmod(int(coarse[int(np.argmin(sc))]), n)
        fine = np.array(
            [
                a * n + b
                for a in range(max(a0 - 1, 0), min(a0 + 2, n))
                for b in range(max(b0 - 1, 0), min(b0 + 2, n))
            ]
        )
        i = int(fine[int(np.argmin(scores(fine)))])
    else:  # no candidate keeps the progress within the slack: the one that leaves it least
        p = tab.p[0] + l_in * tab.p[1] + l_out * tab.p[2]
        i = int(np.argmin(np.maximum(-p.min(axis=1), p.max(axis=1) - 1.0)))
    u_rise, u_fall = float(tab.u_rise[i]), float(tab.u_fall[i])
    return SwingWindow(u_rise, u_rise + ENTRY_LEAD, u_fall - ENTRY_LEAD, u_fall, l_in, l_out)


def designed_peak_acceleration(
    pts: SwingSupportPoints, crossing: Crossing, limits: SSTALimits, window: SwingWindow
) -> float:
    """The largest |acceleration| (m/s^2) of the sole in the designed profiles of ``window``
    (``swing_window``'s candidate, at its TIMING_SAMPLES shares): the progress along the chord and
    the plateau at the crossing's level (over: the rise to dz; sideways: the shift dy along the
    box frame's y and the nominal apex on the same ramps). The built swing, the C4 spline through
    samples of these profiles, rings a few per cent above them (74 designed, 78 m/s^2 built in
    tests/scenarios/fast_crossing.toml)."""
    tab = timing_table(limits.enter_fraction)
    i = int(
        np.flatnonzero(
            np.isclose(tab.u_rise, window.u_rise) & np.isclose(tab.u_fall, window.u_fall)
        )[0]
    )
    T = pts.t_touchdown - pts.t_liftoff
    (x0, y0), (x1, y1) = pts.start[:2], pts.end[:2]
    p_acc = (tab.p_acc[0, i] + window.l_in * tab.p_acc[1, i] + window.l_out * tab.p_acc[2, i]) / (
        T * T
    )
    g_acc = tab.g_acc[i] / (T * T)
    ax, ay = p_acc * (x1 - x0), p_acc * (y1 - y0)
    if crossing.strategy == "over":
        az = abs(crossing.dz - max(pts.start[2], pts.end[2])) * g_acc
    else:
        psi = crossing.box.psi
        ax, ay = ax - crossing.dy * g_acc * math.sin(psi), ay + crossing.dy * g_acc * math.cos(psi)
        az = apex_rise(pts) * g_acc
    return float(np.sqrt(ax * ax + ay * ay + az * az).max())
