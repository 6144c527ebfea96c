"""The support points of a crossing swing (``adapt_swing``), built and checked against the box.

On the timing of ``swing_window``: the way along the chord p(u) and a plateau g(u) at the
crossing's level v (over: z = z_floor + (v - z_floor) g; sideways: (x, y) + v g e_y, z lifted to
the nominal apex), sampled at SWING_POINTS equally spaced shares as interior support points. The
C4 spline through them (``spline_sampler``: linear in the values) is sampled and checked against
the box (``_clearance_deficit``); the level is raised by any shortfall, capped at its limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from planner.ssta.limits import PLATEAU_ALLOWANCE, SSTALimits
from planner.ssta.result import Crossing
from planner.ssta.timing import (
    apex_rise,
    plateau,
    progress_values,
    progress_waypoints,
    swing_window,
    timing_table,
)
from rt_core.walking.quintic import PiecewiseQuintic
from rt_core.walking.step_plan import SSTA_STRATEGIES
from rt_core.walking.step_sequence import SOLE_HALF_WIDTH, SOLE_HEEL, SOLE_TOE
from rt_core.walking.swing import MIN_POINT_SPACING, SwingSupportPoints

#: a capped swing's peak stays this far (m) below its limit, for what lies between the samples the
#: peak is measured on (``adapt_swing``)
LIMIT_SAFETY = 1e-5

#: equally spaced samples of the adapted coordinates, the interior support points (spacing T/24:
#: 33 ms in a 0.8 s swing): the spline through them follows the progress spline within 0.01 mm
#: and the plateau within 0.6 % of its rise
SWING_POINTS = 23

#: samples of the built swing checked against the box
CHECK_SAMPLES = 121
#: how far (m) a swinging sole may move forward of where it lifted off (or back from where it
#: lands) before it counts as crossing: the spline creeps by a fraction of a millimetre while the
#: sole rises
ADVANCE_TOLERANCE = 5e-4
#: samples of the unit plateau's spline its peak is taken from (``adapt_swing``: every 0.7 ms of a
#: 0.8 s swing)
PEAK_SAMPLES = 1201


@lru_cache(maxsize=32)
def spline_sampler(k: int, n: int) -> np.ndarray:
    """(n, k + 2) matrix S: the C4 spline (``PiecewiseQuintic.through``, at rest at both ends)
    through the values v at the times t0 + (j / (k + 1)) T, j = 0..k+1, takes the values S v at the
    n times t0 + (i / (n - 1)) T. The spline is linear in v, and in time shares it does not depend
    on T (its conditions, C4 joins and rest at the ends, scale with time), so S is built once from
    unit values."""
    knots = np.arange(k + 2) / (k + 1)
    ts = np.linspace(0.0, 1.0, n)
    cols = []
    for j in range(k + 2):
        v = np.zeros(k + 2)
        v[j] = 1.0
        cols.append(PiecewiseQuintic.through(knots, v).eval_many(ts)[:, 0])
    return np.column_stack(cols)


def sampled(pts: SwingSupportPoints, coord: str, n: int) -> np.ndarray:
    """The coordinate's curve at n equally spaced times over the swing (as SwingTrajectory builds
    it)."""
    p = pts.points(coord)
    T = pts.t_touchdown - pts.t_liftoff
    k = len(p) - 2
    shares = np.array([(t - pts.t_liftoff) / T for t, _ in p])
    if k == 0 or float(np.max(np.abs(shares - np.arange(k + 2) / (k + 1)))) <= 1e-9:
        # equally spaced
        return spline_sampler(k, n) @ np.array([v for _, v in p])
    return PiecewiseQuintic.through(*zip(*p)).eval_many(
        np.linspace(pts.t_liftoff, pts.t_touchdown, n)
    )[:, 0]


def _clearance_deficit(
    pts: SwingSupportPoints, crossing: Crossing, limits: SSTALimits, n: int = CHECK_SAMPLES
) -> float:
    """How far (m) the built swing falls short of its strategy: for 'over', the largest depth of
    the sole below dz while the sole is over the box's x range (swing margin included); for
    'sideways', the largest lateral intrusion of the sole into the box's y range (swing margin
    included).

    Only while the sole is away from its footholds: a sole that has not yet moved forward of where
    it lifted off (its front within ``ADVANCE_TOLERANCE`` of its lift-off front), or already
    reaches no further back than where it lands, is beside the box as the stance foot was or will
    be. A foot that stood within the swing margin when the box appeared (planned before it was
    seen) lifts there, and nothing the swing does can give it the clearance before it moves.
    """
    x, y, z, yaw = (sampled(pts, c, n) for c in ("x", "y", "z", "yaw"))
    return _deficit_of(x, y, z, yaw, crossing, limits)


def _deficit_of(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    yaw: np.ndarray,
    crossing: Crossing,
    limits: SSTALimits,
) -> float:
    """``_clearance_deficit`` of a swing sampled at equally spaced times (lift-off to touchdown)."""
    box = crossing.box
    yaw = yaw - box.psi
    c, s = math.cos(box.psi), math.sin(box.psi)
    fx = c * (x - box.ox) + s * (y - box.oy)
    fy = -s * (x - box.ox) + c * (y - box.oy)
    cy, sy = np.cos(yaw), np.sin(yaw)
    corners = [
        (px, py) for px in (SOLE_HEEL, SOLE_TOE) for py in (-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH)
    ]
    cx_ = np.stack([fx + cy * px - sy * py for px, py in corners])
    cy_ = np.stack([fy + sy * px + cy * py for px, py in corners])
    m = limits.swing_margin
    front, back = cx_.max(axis=0), cx_.min(axis=0)
    away = (front > front[0] + ADVANCE_TOLERANCE) & (back < back[-1] - ADVANCE_TOLERANCE)
    over_x = (front > box.x0 - m) & (back < box.x1 + m) & away
    if not over_x.any():
        return 0.0
    if crossing.strategy == "over":
        return float(max(0.0, (crossing.dz - z[over_x]).max()))
    lo, hi = cy_.min(axis=0)[over_x], cy_.max(axis=0)[over_x]
    if crossing.dy > 0:
        return float(max(0.0, (box.y1 + m - lo).max()))
    return float(max(0.0, (hi - (box.y0 - m)).max()))


@dataclass(frozen=True)
class AdaptedSwing:
    """Support points of a crossing swing, the shift dy (m, frame y) or height dz (m) they carry,
    and how far (m) they still fall short of the crossing's strategy (``_clearance_deficit``)."""

    points: SwingSupportPoints
    dy: float
    dz: float
    short: float = 0.0


def adapt_swing(
    pts: SwingSupportPoints,
    crossing: Crossing,
    limits: SSTALimits,
    stance: tuple[float, float] | None = None,
) -> AdaptedSwing:
    """The swing support points of a crossing step; ``pts`` the nominal ones, ``stance`` the
    stance foot's (x, y) (for the timing, ``swing_window``); ``crossing`` is not changed.

    The progress along the straight way is the C4 spline through ``progress_values`` at
    ``progress_waypoints``; "over" adds a z plateau at dz, "sideways" a lateral plateau of dy along
    the frame's y axis and z at the nominal apex height with the same ramps (``plateau``). The
    interior support points are SWING_POINTS equally spaced samples of these profiles. The plateau
    is set PLATEAU_ALLOWANCE beyond what the crossing requires, the result checked by sampling
    (``_clearance_deficit``) and the plateau raised by any shortfall (at most three times).

    The swing never goes beyond its limit (``Crossing.limit``, at most highest_step for "over" and
    max_sideways for "sideways"): the built curve is linear in the plateau's level, so its peak is
    rho times the level's rise, rho the peak of the spline through the unit plateau's samples
    (PEAK_SAMPLES points; at most 1.0054), and the level is capped at (limit - LIMIT_SAFETY) / rho
    (from the floor for "over"). ``decide`` leaves room for this, so the cap only bites where the
    clearance cannot be had anyway: the swing then keeps to its limit and reports the shortfall
    (``AdaptedSwing.short``).
    """
    if crossing.strategy not in SSTA_STRATEGIES:
        raise ValueError(
            f"crossing.strategy: must be one of {SSTA_STRATEGIES}, got {crossing.strategy!r}"
        )
    if crossing.strategy == "none":
        return AdaptedSwing(pts, 0.0, 0.0)
    box = crossing.box
    win = swing_window(pts, crossing, limits, stance)
    T = pts.t_touchdown - pts.t_liftoff
    progress = PiecewiseQuintic.through(
        (0.0, *progress_waypoints(win.u_rise, win.u_fall), 1.0),
        progress_values(win.l_in, win.l_out),
    )
    k = max(1, min(SWING_POINTS, int(T / (1.5 * MIN_POINT_SPACING)) - 1))
    u = np.arange(1, k + 1) / (k + 1)
    times = (pts.t_liftoff + u * T).tolist()
    p = progress.eval_many(u)[:, 0]
    g = plateau(win.u_rise, win.u_fall, u)
    (x0, y0), (x1, y1) = pts.start[:2], pts.end[:2]
    z0, z1 = pts.start[2], pts.end[2]
    z_floor = max(z0, z1)
    ex, ey = -math.sin(box.psi), math.cos(box.psi)
    over = crossing.strategy == "over"
    # every curve is the spline through (start, interior values, end): sampled by one matrix each
    # (``spline_sampler``), linear in the plateau's level
    ends = np.zeros(k + 2)

    def through(values: np.ndarray, start: float, end: float, n: int = CHECK_SAMPLES) -> np.ndarray:
        ends[0], ends[1:-1], ends[-1] = start, values, end
        return spline_sampler(k, n) @ ends

    rho = float(np.max(through(g, 0.0, 0.0, PEAK_SAMPLES)))
    ramp = through(g, 0.0, 0.0)
    bx, by = x0 + p * (x1 - x0), y0 + p * (y1 - y0)
    x_s, y_s = through(bx, x0, x1), through(by, y0, y1)
    yaw = sampled(pts, "yaw", CHECK_SAMPLES)
    if over:
        level = crossing.dz + PLATEAU_ALLOWANCE
        top = z_floor + (min(crossing.limit, limits.highest_step) - LIMIT_SAFETY - z_floor) / rho
        z_s = through(np.full(k, z_floor), z0, z1)

        def capped(v: float) -> float:
            return min(v, top)

        def curves(v: float) -> tuple[np.ndarray, ...]:
            return x_s, y_s, z_s + (v - z_floor) * ramp

        def interior(v: float) -> dict[str, np.ndarray]:
            return {"x": bx, "y": by, "z": z_floor + (v - z_floor) * g}
    else:
        level = crossing.dy + math.copysign(PLATEAU_ALLOWANCE, crossing.dy)
        widest = (min(crossing.limit, limits.max_sideways) - LIMIT_SAFETY) / rho
        lift = z_floor + apex_rise(pts) * g
        z_s = through(lift, z0, z1)

        def capped(v: float) -> float:
            return math.copysign(min(abs(v), widest), v)

        def curves(v: float) -> tuple[np.ndarray, ...]:
            return x_s + v * ramp * ex, y_s + v * ramp * ey, z_s

        def interior(v: float) -> dict[str, np.ndarray]:
            return {"x": bx + v * g * ex, "y": by + v * g * ey, "z": lift}

    level = capped(level)
    for _ in range(4):
        built = level
        short = _deficit_of(*curves(level), yaw, crossing, limits)
        raised = capped(level + (short + 5e-4 if over else math.copysign(short + 5e-4, level)))
        if short <= 1e-6 or raised == level:  # clear, or at the limit already
            break
        level = raised
    adapted = dict(pts.interior)
    adapted.update({c: tuple(zip(times, v.tolist())) for c, v in interior(built).items()})
    out = SwingSupportPoints(pts.t_liftoff, pts.t_touchdown, pts.start, pts.end, adapted)
    # the level ``out`` was built with
    return AdaptedSwing(out, 0.0 if over else built, built if over else 0.0, short)


def warm_up(enter_fraction: float) -> None:
    """Build the sample matrices and the timing table the swings of one SSTA use, once per process
    (a few tens of milliseconds: at start-up, not in the first plan)."""
    for k in (0, 1, SWING_POINTS):
        spline_sampler(k, CHECK_SAMPLES)
    spline_sampler(SWING_POINTS, PEAK_SAMPLES)
    timing_table(enter_fraction)
