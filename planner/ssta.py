"""SSTA: step sequence and heuristic trajectory adaption (paper section III-B, method.md section 2).

Once per step, before the walking pattern, the SSTA turns the obstacles' SSVs into bounding boxes
in the walking frame and changes the footholds of the steps not yet planned and the support points
of their swing trajectories, so that the feet approximately avoid the boxes. The RCA in the
controller does the rest (the SSTA alone guarantees no collision-free motion).

Walking frame and progress
    The commanded walk defines walking frames F(u) along a path: u is the progress in commanded
    steps (``WalkPath``; F(k) for integer k are exactly the frames of ``plan_landings``, between
    them the frame moves along the chord and turns linearly). A foot of side sigma placed at
    progress u stands at o(u) + R(psi(u)) (0, sigma w/2 + delta), yaw psi(u). One unit of
    progress is one commanded step length L. Each obstacle gets the frame F(u*) at the progress
    u* where the path passes it; its box (``obstacle_boxes``) is taken in that frame.

In whose path (lanes)
    Foot sigma's lane at u* is its sole's lateral extent y_sigma +- 0.065 m. An obstacle is in
    the path of foot sigma when the lane overlaps [y0 - m_f, y1 + m_f] (m_f the foothold margin)
    and the box's bottom is below the legs (z0 <= ``leg_height``).

Forbidden progress (footholds)
    Foot sigma may not stand at a progress in (u_f, u_b): u_f is the largest u whose sole
    (x in [-0.08, 0.205] about the TCP) ends at least m_f before the box, u_b the smallest u
    whose sole starts at least m_f behind it. On a straight path, with the TCP at x = (u - u*) L:

        u_f = u* + (x0 - m_f - 0.205) / L,    u_b = u* + (x1 + m_f + 0.08) / L;

    on a turning path both come from bisection on the exact sole corners.

Decision per obstacle (or cluster of obstacles too close to place a foot between them)
    - beside: only one foot's lane is blocked; the other foot lands beside the box; the blocked
      foot steps from before the box to behind it (each of the two steps at most the longest
      step).
    - both_feet: both lanes are blocked; the robot stops before the box (both feet side by
      side, within the margin), the first foot crosses it with one step, the second lands beside
      the first; then the walk resumes. The crossing step u_b - u_f (as a length) must not
      exceed the longest step. Feet that already stand within SNAP_DISTANCE (or, for a box that
      moved away, CREEP_DISTANCE) of the stop cross from where they are only when the longest
      step reaches behind the box from there; otherwise they move up first, however short that
      step (every step stays within the longest step).
    - too_large: a blocked foot can go neither over nor sideways, or the box is too deep: the
      robot stops in front of it (within the margin) and stands; the decision's reason says why.

Swing strategy per crossing foot (by aspect ratio: the lateral detour dy vs the vertical one dz)
    dz = z1 + clearance (the sole's height over the box top) and dy the shortest lateral shift
    that takes the sole's lane at least the swing margin m_s clear of the box: outward
    (left foot: y1 + m_s - (y_l - 0.065) > 0), or inward (toward the other foot) when that is
    shorter and keeps the feet ``min_swing_gap`` apart. The limits hold for the swing as built,
    not for the bare dz and dy: its plateau is set PLATEAU_ALLOWANCE beyond them and the spline
    overshoots it by up to PLATEAU_OVERSHOOT, so with peak(v) = (|v| + 0.001)(1 + 0.01)
    (``swing_peak``), and room = min(max_sideways, inward room - min_swing_gap) for inward,
        sideways  if peak(dy) <= max_sideways (room) and (|dy| <= dz or peak(dz) > highest_step),
        over      else if peak(dz) <= highest_step,
        (neither: too_large),
        none      if the lane clears the box by the swing margin already (dy = 0).

Swing support points (``adapt_swing``): x_in / x_out are where the sole's toe reaches the box and
its heel leaves it (swing margin included), at the shares l_in / l_out of the straight way. The
sole crosses that x range only on a plateau: "over" raises z to dz, "sideways" shifts x, y by dy
along the frame's y axis (and lifts z to the nominal apex with the same ramps, so the sole leaves
the floor steeply); the plateau is reached at u_rise and left at u_fall (smoothstep ramps). The
way along the straight line is the minimum-jerk spline through waypoints: l_in at u_in = u_rise
+ ENTRY_LEAD, l_out at u_out = u_fall - ENTRY_LEAD, and a quarter of l_in halfway to u_in (3 %
short of the end halfway from u_out), so that it neither steps back at lift-off nor overshoots
the foothold. The timing (``swing_window``) is the candidate (each ramp 0.16-0.40 of the swing,
steps of 0.02) of least peak cost over the swing: the horizontal acceleration, the yaw moment
about the stance foot per kilogram of swing foot (over YAW_LEVER: what turned the stance foot)
and the vertical acceleration (the descent weighted twice the rise: the leg reaches far ahead
there). A quick ramp beside the stance foot and a long way past the box is what it finds: exp2's
sideways swings peak at 12 m/s^2 where the old fixed timing (ramps of 0.3, the way crammed into
0.34-0.66 of the swing) gave 32, exp1's at 12 (over) and 20 (sideways) for 42. SWING_POINTS (23)
equally spaced samples become the interior support points; the C4 quintic spline (``quintic``)
through them follows the way within 0.01 mm and the plateau within 0.6 % and is checked by
sampling against the box (the plateau raised by any shortfall, but never so far that the
swing's peak passes its limit). The end points remain the footholds, so the swing is continuous
in position, velocity and acceleration and lands exactly on the foothold.

Turning paths
    A step's length is not its progress times L there: the frame turns under the feet's lateral
    offsets and the outer foot steps further. The longest step in progress units is
    ``SSTA.step_reach``, the progress over which neither foot's step exceeds longest_step. Boxes
    and lanes are still taken in the frame F(u*) where the path passes the obstacle, so a foot
    standing beside an obstacle at another progress can come into the foothold margin (over
    1500 random placements on turns of 0.05-0.15 rad per step: 13 of 19666 foothold-obstacle
    pairs, at worst 25 mm into the 40 mm margin), and a long crossing swing's chord across the
    turn closer to the other foot than min_swing_gap; the RCA has to cover the difference.

Horizon (``SSTA.horizon``, HORIZON_DISTANCE = 3 m of path, at least HORIZON_STEPS = 8 steps)
    A re-planning looks for obstacles only up to the horizon ahead of the front foot as planned so
    far (those whose forbidden progress u_f starts before it; on a turning path the search grid
    for u* ends 4 steps beyond it), and when the goal lies more than a horizon beyond the last
    landing it walks with equal steps (at most one commanded step, at least half of one) to the
    first commanded landing its alternating feet reach, and from there re-uses the commanded
    landings (``_Fitter._rejoin``) instead of spreading its offset over every remaining step. Its
    work is then bounded by the horizon, not by the walk's length (issue 7's soak: every
    re-planning landed all 600 steps and sampled the whole path, 8-20 ms per plan at the start).
    Why it is safe: a plan's walking pattern sees the footholds of its preview only (1.6 s, at most
    5 steps at the shortest step time), and what decides a crossing lies within two longest steps
    (1.12 m) behind the box's front (longer clusters are too_large either way); 3 m leaves room for
    both, and the planner re-plans at every step while a horizon is in use, so a standing obstacle
    is still seen a horizon ahead. A walk whose goal lies within the horizon (exp1, exp2, late_box:
    8-10 steps of 0.3 m) is fitted whole, as before. What differs: an obstacle is taken into
    account when it comes within the horizon, not as soon as it is reported (the approach's steps
    are evened out over the horizon's steps, not the whole way), and on a path that turns full
    circles an obstacle's progress u* is sought on the current lap only (the whole path's nearest
    pass could be a later lap, where the obstacle was then planned for).

Walks without forward progress (stepping in place, sideways, turning on the spot, backward)
    are not adapted (the progress unit is the step length L): their landings are the commanded
    ones, up to the first one not yet planned whose sole, or its sweep from where the foot lifts
    off, comes within the foothold margin of an obstacle's box; there the walk ends, that foot
    closes beside the other one and the robot stands (too_large, ``SSTA.unadapted``).

Re-planning (``planner.service.StepPlanner``): only steps not yet planned change; the fitter
starts from the feet where the last planned step leaves them, whatever their state (before a
box, between the two feet's crossings, or standing in a moved box's margin).

A box seen late (it appeared, or moved, after a foot was planned next to it)
    A foot planned before this re-planning may stand inside the foothold margin; the new footholds
    still keep it. Where the robot would stop with the next foot beside such a foot, the next foot
    stops at the margin's front edge instead, behind the other one (a short step, or a step back
    if it stands further ahead; none if it stands there already), and the foot in the margin
    crosses first. That foot lifts off within the box's x range (swing margin included): the
    swing's checks count the sole only once it has moved forward of where it lifted off
    (``_clearance_deficit``), so it rises, or shifts, before it moves forward. Such a swing (one
    that lifts off or lands within that range, or any crossing swing on a turning path) is built
    and checked while planning (``adapt_swing``, on the step's swing time; the others clear the
    box by construction, which ``tests/test_ssta_limits.py`` checks); one that still falls more
    than SWING_SHORT_TOLERANCE short of its strategy within its limit (highest_step,
    max_sideways) is not planned: the robot stops in front of the box (too_large, the reason
    naming the foot) and keeps the margins, a foot in the margin stepping back.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache

import numpy as np

from planner.obstacle_boxes import Box, ObstacleSet
from rt_core.walking.quintic import PiecewiseQuintic
from rt_core.walking.step_sequence import (
    OTHER,
    SIDE_SIGN,
    SIDES,
    SOLE_HALF_WIDTH,
    SOLE_HEEL,
    SOLE_TOE,
    STEP_LENGTH_RANGE,
    Foothold,
    Landing,
    WalkCommand,
    plan_landings,
    smoothstep5,
)
from rt_core.walking.swing import MIN_POINT_SPACING, SwingSupportPoints

DECISIONS = ("beside", "both_feet", "too_large")
#: a step shorter than this (m) toward a target is not taken, and feet this close in progress
#: count as side by side: an obstacle that perception reports a few millimetres off from one
#: snapshot to the next must not make the robot add steps in place
SNAP_DISTANCE = 0.005
#: feet this close (m) before the stop in front of a box cross it from where they are when the
#: longest step still reaches behind it: a box that moves away must not make the robot creep after it
CREEP_DISTANCE = 0.05
STRATEGIES = ("none", "sideways", "over")
EPS = 1e-9
#: what the plateau of an adapted swing is set above the required height or shift (``adapt_swing``)
PLATEAU_ALLOWANCE = 0.001
#: how far the built swing may overshoot its plateau, as a share of the plateau's rise: the C4
#: spline through the SWING_POINTS samples rings up to 0.54 % above it and 0.24 % below it (every
#: timing ``swing_window`` may choose; ``_plateau``). ``SSTA.decide`` keeps
#: room for this and PLATEAU_ALLOWANCE below highest_step and max_sideways (``swing_peak``)
PLATEAU_OVERSHOOT = 0.01
#: a crossing whose adapted swing still falls more than this (m) short of its strategy (``adapt_swing``:
#: clearance over the box, or the shift beside it), within its limit, is not planned: the robot stops
#: in front of the box instead (too_large)
SWING_SHORT_TOLERANCE = 0.001
#: a capped swing's peak stays this far (m) below its limit, for what lies between the samples the
#: peak is measured on (``adapt_swing``)
LIMIT_SAFETY = 1e-5

# -- the robot's leg geometry (rt_core/model/lola.xml; ``lola model --json``) ----------------------
THIGH, SHANK = 0.44, 0.44  # m
ANKLE_HEIGHT = 0.10  # m, ankle above the sole
HIP_BELOW_COM = 0.068  # m, hip joints below the CoM in the standing posture (0.932 m at z_c = 1.0)
KNEE_STRETCH_LIMIT_DEG = (
    -4.5
)  # the knee's stretched end (right side); the controller keeps 5 deg off
JOINT_RESERVE_DEG = 5.0


def longest_step_for(z_c: float, reserve: float = 0.015) -> float:
    """The longest step (m) at CoM height z_c: both feet flat, the hips over their midpoint.

    Each leg reaches l = sqrt(thigh^2 + shank^2 + 2 thigh shank cos(knee)) with the knee at its
    stretched limit plus the 5 deg reserve (0.5 deg: l = 0.880 m); the hips are
    h = z_c - 0.068 - 0.10 above the ankles, so the step is 2 sqrt(l^2 - h^2), less a tracking
    reserve. At z_c = 1.0: 2 sqrt(0.880^2 - 0.832^2) = 0.575 m - 0.015 = 0.56 m; the RMRC on the
    full model agrees (leg joints >= 5 deg from their limits up to 0.57 m, 1.9 deg at 0.58 m).
    Never more than the WalkCommand's largest step length.
    """
    knee = math.radians(KNEE_STRETCH_LIMIT_DEG + JOINT_RESERVE_DEG)
    leg = math.sqrt(THIGH**2 + SHANK**2 + 2.0 * THIGH * SHANK * math.cos(knee))
    h = z_c - HIP_BELOW_COM - ANKLE_HEIGHT
    if h >= leg:
        raise ValueError(
            f"z_c = {z_c} m: the legs cannot reach the floor (hips {h:.3f} m above the ankles, legs {leg:.3f} m)"
        )
    return min(2.0 * math.sqrt(leg * leg - h * h) - reserve, STEP_LENGTH_RANGE[1])


@dataclass(frozen=True)
class SSTALimits:
    """Margins (m) and the robot's limits (m) the SSTA plans with.

    - foothold_margin m_f: between a stance sole and a box; covers the foot SSV's 0.03 m radius
      beyond the sole outline, so that a stance foot's SSVs stay outside the box.
    - swing_margin m_s: between a swinging sole and a box, laterally (sideways) and where the
      raised sole must be above the box (over). Smaller than m_f: the RCA acts on the swing foot.
    - clearance: the sole over the box's top when stepping over.
    - longest_step: ``longest_step_for(z_c)`` (0.56 m at z_c = 1.0 m).
    - highest_step: the highest sole over an obstacle, 0.25 m. RMRC on the model at z_c = 1.0,
      CoM 0.1 m ahead of the stance foot: the sole 0.25 m high from 0.3 to 0.55 m ahead of the
      stance foot keeps every leg joint >= 10 deg from its limits; 0.30 m still reaches
      (>= 8 deg). Right beside the stance foot a flat sole is lower: 0.15 m leaves the swing
      ankle's flexion 8.6 deg, 0.20 m 3.4 deg, 0.25 m is out of reach; that is where a foot
      that stops right in front of a box has to rise.
    - max_sideways: the largest lateral shift of a swinging foot, 0.14 m. RMRC at mid-swing
      (foot flat, 0.05 m high, CoM 0.04 m toward the stance foot): the swing ankle's adduction
      keeps 4.6-5.2 deg from its limit at 0.14 m, 3.2-3.8 deg at 0.16 m; a flat foot under a
      slanted leg is what limits it.
    - min_swing_gap: between the two soles' lanes when a foot passes inward.
    - extra_room: slack (m) put before and behind a box when the longest step allows it; 0 by
      default: every centimetre of crossing step moves the CoM further ahead of the second foot
      at its lift-off, which is what limits the crossing on this model (see the report).
    - leg_height: boxes whose bottom is higher do not block the feet (hip height, 0.93 m).
    - enter_fraction: the shortest share of the swing an adapted swing may take to rise or shift
      before the box, or to descend or shift back after it (``swing_window`` searches from it up
      to LONGEST_RAMP, 0.4).
    """

    foothold_margin: float = 0.03
    swing_margin: float = 0.015
    clearance: float = 0.03
    longest_step: float = 0.56
    highest_step: float = 0.25
    max_sideways: float = 0.14
    min_swing_gap: float = 0.02
    extra_room: float = 0.0
    leg_height: float = 0.93
    enter_fraction: float = 0.16

    def __post_init__(self) -> None:
        bounds = {
            "foothold_margin": (0.0, 0.3),
            "swing_margin": (0.0, 0.3),
            "clearance": (0.0, 0.3),
            "longest_step": (0.05, STEP_LENGTH_RANGE[1]),
            "highest_step": (0.0, 0.40),
            "max_sideways": (0.0, 0.40),
            "min_swing_gap": (0.0, 0.3),
            "extra_room": (0.0, 0.3),
            "leg_height": (0.0, 3.0),
            "enter_fraction": (0.1, 0.4),
        }
        for name, (lo, hi) in bounds.items():
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or not lo <= v <= hi
            ):
                raise ValueError(
                    f"SSTALimits.{name}: must be a finite number in [{lo}, {hi}], got {v!r}"
                )

    @classmethod
    def for_com_height(cls, z_c: float, **overrides: float) -> SSTALimits:
        """The limits for a pattern that keeps the CoM at z_c (the longest step depends on it)."""
        return cls(**{"longest_step": longest_step_for(z_c), **overrides})


#: adapted swings an SSTA keeps (``SSTA.adapted_swing``)
ADAPTED_KEPT = 16
#: the look-ahead horizon (``SSTA.horizon``): path length (m) ahead of the front foot within which a
#: re-planning looks for obstacles, and beyond which the walk to the goal follows the commanded
#: footholds; at least HORIZON_STEPS commanded steps (module docstring, "Horizon")
HORIZON_DISTANCE = 3.0
HORIZON_STEPS = 8.0


def _moved(pts: SwingSupportPoints, t_liftoff: float, t_touchdown: float) -> SwingSupportPoints:
    """The support points moved in time to lift off at t_liftoff (and touch down at t_touchdown, which
    differs from the moved touchdown by rounding at most)."""
    shift = t_liftoff - pts.t_liftoff
    return SwingSupportPoints(
        t_liftoff,
        t_touchdown,
        pts.start,
        pts.end,
        {c: tuple((t + shift, v) for t, v in ps) for c, ps in pts.interior.items()},
    )


# -- the path ------------------------------------------------------------------------------------
def _rot(psi: float, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(psi), math.sin(psi)
    return (c * x - s * y, s * x + c * y)


class WalkPath:
    """The walking frames F(u) of a command (module docstring), from the initial feet's midpoint."""

    def __init__(self, command: WalkCommand, initial_feet: dict[str, Foothold]) -> None:
        r, l = initial_feet["r"], initial_feet["l"]
        self.command = command
        self.L, self.s, self.theta, self.w = (
            command.step_length,
            command.sideways,
            command.turn,
            command.step_width,
        )
        psi0 = math.atan2(math.sin(r.yaw) + math.sin(l.yaw), math.cos(r.yaw) + math.cos(l.yaw))
        self._o = [((r.x + l.x) / 2.0, (r.y + l.y) / 2.0)]
        self._psi = [psi0]
        self._table: tuple[np.ndarray, ...] | None = (
            None  # (ox, oy, psi, dx, dy) per commanded step, ``frames``
        )

    @property
    def straight(self) -> bool:
        return self.theta == 0.0

    def _frame_k(self, k: int) -> tuple[float, float, float]:
        while len(self._o) <= k + 1:  # the recursion of plan_landings, bit for bit
            (ox, oy), psi = self._o[-1], self._psi[-1]
            dx, dy = _rot(psi + self.theta / 2.0, self.L, self.s)
            self._o.append((ox + dx, oy + dy))
            self._psi.append(psi + self.theta)
        return (*self._o[k], self._psi[k])

    def frame(self, u: float) -> tuple[float, float, float]:
        """(ox, oy, psi) of F(u); before u = 0 the first chord is extended backwards."""
        k = max(int(math.floor(u)), 0)
        f = u - k
        ox, oy, psi = self._frame_k(k)
        if f == 0.0:
            return ox, oy, psi
        dx, dy = _rot(psi + self.theta / 2.0, self.L, self.s)
        return ox + f * dx, oy + f * dy, psi + f * self.theta

    def frames(self, us: np.ndarray) -> np.ndarray:
        """(len(us), 3) array of ``frame(u)`` for every u, bit for bit: the frames F(k) and chords of
        the commanded steps are tabulated once (growing as the path is asked further), and the
        fractional part is the same multiply-add numpy does in IEEE double as Python does."""
        us = np.asarray(us, dtype=float)
        if us.size == 0:
            return np.zeros((0, 3))
        ks = np.maximum(np.floor(us), 0.0).astype(np.int64)
        need = int(ks.max()) + 1
        if self._table is None or len(self._table[0]) < need:
            n = max(need, 2 * (0 if self._table is None else len(self._table[0])), 64)
            self._frame_k(n)
            chords = [_rot(p + self.theta / 2.0, self.L, self.s) for p in self._psi[:n]]
            self._table = (
                np.array([o[0] for o in self._o[:n]]),
                np.array([o[1] for o in self._o[:n]]),
                np.array(self._psi[:n]),
                np.array([c[0] for c in chords]),
                np.array([c[1] for c in chords]),
            )
        ox, oy, psi, dx, dy = self._table
        f = us - ks
        # f == 0: ox + 0 * dx is ox exactly, as ``frame`` returns it
        return np.column_stack([ox[ks] + f * dx[ks], oy[ks] + f * dy[ks], psi[ks] + f * self.theta])

    def lane(self, side: str) -> float:
        """Lateral TCP position of foot ``side`` in its own walking frame: sigma w/2 + delta."""
        sigma = SIDE_SIGN[side]
        return sigma * self.w / 2.0 + (self.s if sigma * self.s > 0.0 else 0.0)

    def foothold(self, side: str, u: float) -> Foothold:
        ox, oy, psi = self.frame(u)
        px, py = _rot(psi, 0.0, self.lane(side))
        return Foothold(ox + px, oy + py, psi)

    def beside(self, other: Foothold, side: str) -> Foothold:
        """Foot ``side`` placed beside ``other`` at the step width, as the closing step of plan_landings."""
        cx, cy = other.to_world(0.0, SIDE_SIGN[side] * self.w)
        return Foothold(cx, cy, other.yaw)


# -- obstacles along the path ----------------------------------------------------------------------
@dataclass
class Crossing:
    """One step's SSTA modification: foot ``side`` swings past ``box`` (raw, in its walking frame)."""

    step: int
    side: str
    decision: str
    strategy: str
    dy: float
    dz: float
    box: Box
    reason: str = ""
    #: the most the swing may rise (over: the sole's height) or shift (sideways: |dy|), m: highest_step,
    #: max_sideways, or for an inward pass the room to the other foot's lane less min_swing_gap
    limit: float = math.inf

    def entry(self) -> dict:
        """The plan message's "ssta" item (architecture.md, report contract)."""
        return {
            "step": int(self.step),
            "obstacle": self.box.label,
            "decision": self.decision,
            "left": self.strategy if self.side == "l" else "none",
            "right": self.strategy if self.side == "r" else "none",
            "dy_m": float(self.dy),
            "dz_m": float(self.dz),
            "reason": self.reason,
        }


@dataclass
class _Cluster:
    """One obstacle or several merged ones, with its box in the frame F(u*) and its limits."""

    members: list[int]
    u_star: float
    box: Box
    blocked: dict[str, bool]
    u_f: dict[str, float]
    u_b: dict[str, float]

    @property
    def zone(self) -> tuple[float, float]:
        sides = [s for s in SIDES if self.blocked[s]]
        return (min(self.u_f[s] for s in sides), max(self.u_b[s] for s in sides))


@dataclass
class Decision:
    kind: str
    strategy: dict[str, str]
    dy: dict[str, float]
    dz: float
    reason: str
    limit: dict[str, float] = field(default_factory=dict)  # per crossing foot: Crossing.limit


@dataclass
class SSTAResult:
    """The adapted walk: every landing (committed ones first), its progress, and the modified steps."""

    landings: list[Landing]
    progress: list[float]
    crossings: dict[int, Crossing] = field(default_factory=dict)
    entries: dict[int, list[dict]] = field(default_factory=dict)
    clusters: list[Box] = field(default_factory=list)
    #: the progress up to which this re-planning looked for obstacles (inf: the whole walk); the
    #: landings beyond it are the walk's commanded ones, to be re-planned as the robot gets there
    horizon: float = math.inf
    #: what the re-planning cost, counted: "landed" (landings placed one by one, the commanded tail
    #: re-used as it is not counted) and "path_samples" (walking frames evaluated)
    work: dict[str, int] = field(default_factory=lambda: {"landed": 0, "path_samples": 0})

    def add_entry(self, step: int, entry: dict) -> None:
        self.entries.setdefault(step, []).append(entry)


class SSTA:
    """Plans the footholds of a walk around an obstacle set (module docstring)."""

    def __init__(
        self,
        command: WalkCommand,
        initial_feet: dict[str, Foothold],
        limits: SSTALimits | None = None,
        horizon: float | None = None,
    ) -> None:
        """``horizon``: the look-ahead in progress units (commanded steps; module docstring, "Horizon");
        None: HORIZON_DISTANCE of path, at least HORIZON_STEPS steps; math.inf: the whole walk."""
        self.command = command
        self.initial_feet = {s: initial_feet[s] for s in SIDES}
        self.limits = limits or SSTALimits()
        self.path = WalkPath(command, self.initial_feet)
        self.goal = float(command.n_steps)
        if horizon is None:
            horizon = (
                max(HORIZON_DISTANCE / command.step_length, HORIZON_STEPS)
                if command.step_length > 0.0
                else math.inf
            )
        if (
            isinstance(horizon, bool)
            or not isinstance(horizon, (int, float))
            or math.isnan(horizon)
            or horizon < HORIZON_STEPS
        ):
            raise ValueError(
                f"SSTA horizon: must be at least {HORIZON_STEPS} commanded steps (or inf), got {horizon!r}"
            )
        self.horizon = float(horizon)
        for k in (0, 1, SWING_POINTS):  # the swing checks' sample matrices, built once per process
            _spline_sampler(k, CHECK_SAMPLES)
        _spline_sampler(SWING_POINTS, PEAK_SAMPLES)
        _timing_table(self.limits.enter_fraction)
        if self.applicable:
            self.step_reach  # on a turning path a few ms of bisection: here, not in the first plan
        self._adapted: dict[tuple, AdaptedSwing] = {}

    @cached_property
    def step_reach(self) -> float:
        """The longest step in progress units: longest_step / L on a straight path (forward walks
        only: ``applicable``).

        On a turning path a foot's step is not the progress it makes times L: the frame turns under
        the feet's lateral offsets, and the outer foot steps further (0.62 m for 2 units of 0.3 m at
        0.15 rad per step). There it is the largest progress difference over which a step of either
        foot, measured forward in the frame of the other foot standing anywhere on the path, stays
        within longest_step (less 0.1 mm for the phases between the 32 sampled ones: the path repeats
        itself, moved rigidly, every commanded step, so a step's length depends only on its start's
        phase within a commanded step and on the progress difference); bisection per phase and foot.
        """
        lim = self.limits.longest_step
        if self.path.straight:
            return lim / self.path.L
        top = lim / self.path.L
        reach = top
        for u0 in 1.0 + np.arange(32) / 32.0:
            for side in SIDES:
                st = self.path.foothold(OTHER[side], float(u0))
                c, sn = math.cos(st.yaw), math.sin(st.yaw)

                def ahead(d: float) -> float:
                    f = self.path.foothold(side, float(u0) + d)
                    return c * (f.x - st.x) + sn * (f.y - st.y)

                if ahead(top) <= lim - 1e-4:
                    continue
                a, b = 0.0, top
                for _ in range(40):
                    m = 0.5 * (a + b)
                    a, b = (m, b) if ahead(m) <= lim - 1e-4 else (a, m)
                reach = min(reach, a)
        return reach

    def adapted_swing(
        self, pts: SwingSupportPoints, crossing: Crossing, stance: tuple[float, float]
    ) -> AdaptedSwing:
        """``adapt_swing`` of the nominal swing ``pts``, kept for the same swing, box and strategy.

        The fitter builds and checks every crossing swing it plans (on the step's swing time from
        t = 0), and the planner builds the one of the step it plans: the adapted profiles depend on
        the shares of the swing time only, so the second is the first moved to its lift-off time.
        The newest ADAPTED_KEPT results are kept."""
        T = pts.t_touchdown - pts.t_liftoff
        key = (
            round(T, 9),
            pts.start,
            pts.end,
            tuple(v for _, v in pts.interior.get("z", ())),
            crossing.side,
            crossing.strategy,
            crossing.dy,
            crossing.dz,
            crossing.limit,
            crossing.box,
            stance,
        )
        unit = self._adapted.get(key)
        if unit is None:
            unit = adapt_swing(_moved(pts, 0.0, T), crossing, self.limits, stance)
            if len(self._adapted) >= ADAPTED_KEPT:
                self._adapted.pop(next(iter(self._adapted)))
            self._adapted[key] = unit
        if pts.t_liftoff == 0.0 and unit.points.t_touchdown == pts.t_touchdown:
            return unit
        return replace(unit, points=_moved(unit.points, pts.t_liftoff, pts.t_touchdown))

    def fits_one_step(self, span: float) -> bool:
        """A progress difference ``span`` can be made in one step (``step_reach``)."""
        if self.path.straight:
            return span * self.path.L <= self.limits.longest_step + EPS
        return span <= self.step_reach + EPS

    @property
    def applicable(self) -> bool:
        """Only forward walks are adapted (a backward walk or stepping in place passes no box)."""
        return self.command.step_length > 0.0

    def nominal(self) -> SSTAResult:
        """The commanded walk unchanged: plan_landings, landing k at progress k + 1, the closing one at n."""
        landings, progress = self.nominal_walk
        return SSTAResult(list(landings), list(progress))

    @cached_property
    def nominal_walk(self) -> tuple[tuple[Landing, ...], tuple[float, ...]]:
        """The commanded landings and their progress, built once: the fitter's walk beyond the horizon
        re-uses them (the same objects), so a long walk's tail costs no path evaluations."""
        landings = plan_landings(self.command, self.initial_feet)
        progress = [float(k + 1) for k in range(self.command.n_steps)] + [self.goal]
        return tuple(landings), tuple(progress)

    # -- the public entry --------------------------------------------------------------------------
    def plan(
        self,
        obstacles: ObstacleSet,
        committed: Sequence[Landing] = (),
        committed_progress: Sequence[float] = (),
    ) -> SSTAResult:
        """Every landing of the walk: ``committed`` (already planned, kept as they are) and the rest.

        ``committed_progress`` gives each committed landing's progress u (from an earlier result).
        """
        if len(committed) != len(committed_progress):
            raise ValueError(
                f"committed: {len(committed)} landings but {len(committed_progress)} progress values"
            )
        if not self.applicable:
            return self.unadapted(obstacles, len(committed))
        if not committed and len(obstacles) == 0:
            return self.nominal()
        fit = _Fitter(self, obstacles, list(committed), [float(u) for u in committed_progress])
        return fit.run()

    def unadapted(self, obstacles: ObstacleSet, n_committed: int = 0) -> SSTAResult:
        """A walk the SSTA does not adapt (no forward progress: in place, sideways, turning on the
        spot, backward): the commanded landings, up to the first one not yet committed whose sole,
        or the way its foot sweeps from where it stood, comes within the foothold margin of an
        obstacle's box (below ``leg_height``). There the walk ends instead: that foot closes beside
        the other one (or steps in place) and the robot stands, decision too_large.

        The check, per landing, in the landing's own frame (TCP at the origin, x along the sole):
        the box of every obstacle (``ObstacleSet.boxes``, tight around its SSVs) against the
        rectangle that holds the sole where it lifts off and where it lands, grown by the margin.
        """
        res = self.nominal()
        if len(obstacles) == 0:
            return res
        landings, progress = res.landings, res.progress
        feet = dict(self.initial_feet)
        for k, landing in enumerate(landings):
            start = feet[landing.side]
            feet[landing.side] = landing.foothold
            if k < n_committed:
                continue
            hit = self._blocking(obstacles, start, landing.foothold)
            if hit is None:
                continue
            other = OTHER[landing.side]
            close = Landing(
                landing.side, self.path.beside(feet[other], landing.side), landing.step_height
            )
            if (
                self._blocking(obstacles, start, close.foothold) is not None
                or k == len(landings) - 1
            ):
                close = Landing(
                    landing.side, start, landing.step_height
                )  # the closing step: in place
            out = SSTAResult(landings[:k] + [close], progress[:k] + [progress[k - 1] if k else 0.0])
            out.add_entry(
                k,
                {
                    "step": int(k),
                    "obstacle": hit,
                    "decision": "too_large",
                    "left": "none",
                    "right": "none",
                    "dy_m": 0.0,
                    "dz_m": 0.0,
                    "reason": f"stops: the SSTA adapts forward walks only, and step {k} would put the "
                    f"{'right' if landing.side == 'r' else 'left'} foot within the foothold "
                    f"margin of {hit}",
                },
            )
            return out
        return res

    def _blocking(self, obstacles: ObstacleSet, start: Foothold, end: Foothold) -> str | None:
        """The id of the first obstacle whose box meets the sole's sweep from ``start`` to ``end``
        (``unadapted``), or None."""
        c, s = math.cos(end.yaw), math.sin(end.yaw)
        xs, ys = [SOLE_HEEL, SOLE_TOE], [-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH]
        dyaw = start.yaw - end.yaw
        c0, s0 = math.cos(dyaw), math.sin(dyaw)
        sx, sy = (
            c * (start.x - end.x) + s * (start.y - end.y),
            -s * (start.x - end.x) + c * (start.y - end.y),
        )
        for px in (SOLE_HEEL, SOLE_TOE):  # the start sole's corners in the end sole's frame
            for py in (-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH):
                xs.append(sx + c0 * px - s0 * py)
                ys.append(sy + s0 * px + c0 * py)
        m = self.limits.foothold_margin
        b = obstacles.boxes(end.x, end.y, end.yaw)
        hit = (
            (b[:, 0] < max(xs) + m)
            & (b[:, 1] > min(xs) - m)
            & (b[:, 2] < max(ys) + m)
            & (b[:, 3] > min(ys) - m)
            & (b[:, 4] <= self.limits.leg_height)
            & (b[:, 5] > 0.0)
        )
        idx = np.flatnonzero(hit)
        return obstacles.ids[int(idx[0])] if idx.size else None

    # -- geometry helpers used by the fitter -------------------------------------------------------------
    def sole_x_range(self, side: str, u: float, box: Box) -> tuple[float, float]:
        """(min, max) x of foot ``side``'s sole at progress u, in the box's frame."""
        f = self.path.foothold(side, u)
        c, s = math.cos(f.yaw - box.psi), math.sin(f.yaw - box.psi)
        tx, _ = box.to_frame(f.x, f.y)
        xs = [
            tx + c * px - s * py
            for px in (SOLE_HEEL, SOLE_TOE)
            for py in (-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH)
        ]
        return min(xs), max(xs)

    def limits_for(self, side: str, box: Box, u_star: float) -> tuple[float, float]:
        """(u_f, u_b) of foot ``side`` for the box (foothold margin included)."""
        m = self.limits.foothold_margin
        if self.path.straight:
            L = self.path.L
            return (u_star + (box.x0 - m - SOLE_TOE) / L, u_star + (box.x1 + m - SOLE_HEEL) / L)
        front = _bisect_edge(
            lambda u: self.sole_x_range(side, u, box)[1] - (box.x0 - m), u_star, -1.0
        )
        back = _bisect_edge(
            lambda u: (box.x1 + m) - self.sole_x_range(side, u, box)[0], u_star, +1.0
        )
        return front, back

    def decide(self, cl: _Cluster) -> Decision:
        lim, box = self.limits, cl.box
        blocked = [s for s in SIDES if cl.blocked[s]]
        dz = box.z1 + lim.clearance
        strategy = {s: "none" for s in SIDES}
        dy = {s: 0.0 for s in SIDES}
        limit: dict[str, float] = {}
        why = []
        infeasible = []
        for s in blocked:
            sigma = SIDE_SIGN[s]
            y = self.path.lane(s)
            lo, hi = y - SOLE_HALF_WIDTH, y + SOLE_HALF_WIDTH
            out = (
                (box.y1 + lim.swing_margin - lo) if sigma > 0 else (box.y0 - lim.swing_margin - hi)
            )
            inward = (
                (box.y0 - lim.swing_margin - hi) if sigma > 0 else (box.y1 + lim.swing_margin - lo)
            )
            if (
                sigma * out <= 0.0 or sigma * inward >= 0.0
            ):  # the lane already clears the box by the swing margin
                why.append(f"{_NAME[s]}: passes beside within the foothold margin")
                continue
            other = self.path.lane(OTHER[s])
            room_in = (
                (lo - (other + SOLE_HALF_WIDTH)) if sigma > 0 else ((other - SOLE_HALF_WIDTH) - hi)
            )
            # feasible when the built swing (its plateau's allowance and overshoot included) keeps to the limit
            options = []
            if swing_peak(out) <= lim.max_sideways + EPS:
                options.append((out, lim.max_sideways))
            room = min(lim.max_sideways, room_in - lim.min_swing_gap)
            if swing_peak(inward) <= room + EPS:
                options.append((inward, room))
            side = min(options, key=lambda o: abs(o[0])) if options else None
            over_ok = swing_peak(dz) <= lim.highest_step + EPS
            shortest = min(abs(out), abs(inward))
            if side is not None and (abs(side[0]) <= dz or not over_ok):
                strategy[s], dy[s], limit[s] = "sideways", side[0], side[1]
                why.append(f"{_NAME[s]}: sideways {side[0]:+.3f} m (height {dz:.3f} m)")
            elif over_ok:
                strategy[s], limit[s] = "over", lim.highest_step
                why.append(f"{_NAME[s]}: over at {dz:.3f} m (sideways {shortest:.3f} m)")
            else:
                infeasible.append(
                    f"{_NAME[s]} foot: over needs {dz:.3f} m > highest step {lim.highest_step:.3f} m "
                    f"and sideways {shortest:.3f} m > {lim.max_sideways:.3f} m "
                    f"(the swing's allowance and overshoot included: {swing_peak(dz):.3f} and {swing_peak(shortest):.3f} m)"
                )
        # a step's length from its progress (on a turning path as the outer foot's, ``step_reach``)
        metres = lim.longest_step / self.step_reach
        if infeasible:
            return Decision("too_large", strategy, dy, dz, "; ".join(infeasible), limit)
        if len(blocked) == 2:
            span = max(cl.u_b.values()) - min(cl.u_f.values())
            if not self.fits_one_step(span):
                return Decision(
                    "too_large",
                    strategy,
                    dy,
                    dz,
                    f"too deep: crossing it needs a step of {span * metres:.3f} m > longest step {lim.longest_step:.3f} m",
                    limit,
                )
            return Decision("both_feet", strategy, dy, dz, "; ".join(why), limit)
        s = blocked[0]
        need = (cl.u_b[s] - cl.u_f[s]) * metres
        if need > 2.0 * lim.longest_step + EPS:
            return Decision(
                "too_large",
                strategy,
                dy,
                dz,
                f"too deep: the {_NAME[s]} foot's crossing needs {need:.3f} m > two longest steps",
                limit,
            )
        return Decision("beside", strategy, dy, dz, "; ".join(why), limit)


_NAME = {"r": "right", "l": "left"}


def swing_peak(level: float) -> float:
    """The most a crossing swing of height or shift |level| reaches (m): its plateau is set
    PLATEAU_ALLOWANCE beyond |level| (``adapt_swing``) and the spline overshoots the plateau by up to
    PLATEAU_OVERSHOOT of its rise: (|level| + allowance)(1 + overshoot)."""
    return (abs(level) + PLATEAU_ALLOWANCE) * (1.0 + PLATEAU_OVERSHOOT)


def _bisect_edge(f, u0: float, direction: float, span: float = 1.0, iters: int = 48) -> float:
    """The root of a function f(u) that is <= 0 on the feasible side, searched from u0 toward ``direction``.

    direction -1: the largest u <= (about) u0 with f(u) <= 0 (f increasing); +1: the smallest u with
    f(u) <= 0 beyond u0 (f decreasing). The bracket is widened by ``span`` until it holds.
    """
    a = u0
    for _ in range(64):
        b = a + direction * span
        if f(b) <= 0.0:
            break
        a = b
    else:
        raise ValueError("SSTA: no foothold clears the box along the path")
    if f(a) <= 0.0:  # already feasible at u0: widen the other way until infeasible
        lo = a
        for _ in range(64):
            hi = lo - direction * span
            if f(hi) > 0.0:
                a, b = hi, lo
                break
            lo = hi
        else:
            return a
    # now f(a) > 0 >= f(b)
    for _ in range(iters):
        m = 0.5 * (a + b)
        if f(m) <= 0.0:
            b = m
        else:
            a = m
    return b


class _Fitter:
    """One re-planning: walks from the committed state to the goal, obstacle cluster by cluster."""

    def __init__(
        self, ssta: SSTA, obstacles: ObstacleSet, committed: list[Landing], progress: list[float]
    ) -> None:
        self.ssta, self.lim, self.path = ssta, ssta.limits, ssta.path
        self.obstacles = obstacles
        self.landings = list(committed)
        self.progress = list(progress)
        self.result = SSTAResult(self.landings, self.progress)
        feet = dict(ssta.initial_feet)
        u = {"r": 0.0, "l": 0.0}
        for land, p in zip(committed, progress):
            feet[land.side] = land.foothold
            u[land.side] = p
        self.feet, self.u = feet, u
        self.n_committed = len(committed)
        self.last = committed[-1].side if committed else OTHER[ssta.command.first_swing]
        # obstacles are looked for up to the horizon ahead of the front foot as planned so far (fixed
        # for this re-planning); with the goal within it, the fitting is the whole walk's
        self.u_ahead = max(u.values()) + ssta.horizon
        self.u_limit = min(self.goal_u, self.u_ahead)
        self.result.horizon = self.u_ahead if self.u_ahead < self.goal_u else math.inf
        self.work = self.result.work
        self.lam = ssta.step_reach  # the longest step in progress units
        self.step_height = ssta.command.step_height
        cmd = ssta.command
        self.swing_time = cmd.step_time * (
            1.0 - cmd.ds_fraction
        )  # every step's (StepSequence.from_landings)
        self._u_star_raw: np.ndarray | None = None
        self._table: tuple[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        self._cluster_cache: dict[tuple[tuple[int, ...], float], _Cluster] = {}

    # -- landings ----------------------------------------------------------------------------------
    @property
    def next_side(self) -> str:
        return OTHER[self.last]

    def _land(
        self, side: str, u: float, foothold: Foothold | None = None, height: float | None = None
    ) -> int:
        if side == self.last:
            raise AssertionError("SSTA: the same foot would swing twice")
        f = foothold if foothold is not None else self.path.foothold(side, u)
        self.work["landed"] += 1
        self.landings.append(Landing(side, f, self.step_height if height is None else height))
        self.progress.append(u)
        self.feet[side], self.u[side], self.last = f, u, side
        return len(self.landings) - 1

    def _landing_of(self, side: str) -> int:
        """The index of the landing foot ``side`` stands on (-1: it has not moved yet)."""
        return max((i for i, land in enumerate(self.landings) if land.side == side), default=-1)

    def _land_beside(self, height: float | None = None) -> int:
        """The next foot lands beside the last one (same progress)."""
        s = self.next_side
        return self._land(s, self.u[self.last], self.path.beside(self.feet[self.last], s), height)

    @property
    def snap(self) -> float:
        """SNAP_DISTANCE in progress units."""
        return SNAP_DISTANCE / self.path.L

    def _side_by_side(self) -> bool:
        return abs(self.u["r"] - self.u["l"]) <= self.snap

    def _walk_to(self, target: float, snap: bool = True) -> None:
        """Equal steps of at most one commanded step until the last landing is at ``target``
        (none when it is less than SNAP_DISTANCE ahead, unless ``snap`` is False)."""
        u0 = self.u[self.last]
        gap = target - u0
        if gap <= (self.snap if snap else EPS):
            return
        k = max(1, math.ceil(gap - 1e-9))
        d = gap / k
        for j in range(1, k + 1):
            self._land(self.next_side, target if j == k else u0 + j * d)

    def _stop(self, cl: _Cluster | None = None, height: float | None = None) -> int | None:
        """The next foot joins the last one: beside it, or, when the last foot was planned before
        this re-planning (the box appeared or moved next to it since) and beside it would be inside
        the foothold margin of ``cl``, at the margin's front edge u_f instead: behind the last foot
        (stepping back if it stands further ahead, staying if it stands there already)."""
        if self._side_by_side():
            return None
        s = self.next_side
        committed = self._landing_of(self.last) < self.n_committed
        if (
            committed
            and cl is not None
            and cl.blocked[s]
            and cl.u_f[s] + EPS < self.u[self.last] < cl.u_b[s] - EPS
        ):
            if abs(self.u[s] - cl.u_f[s]) <= self.snap:
                return None
            return self._land(s, cl.u_f[s], height=height)
        return self._land_beside(height)

    # -- obstacles ---------------------------------------------------------------------------------
    def _clusters(self) -> Iterator[_Cluster]:
        """The obstacles in the path ahead, merged where no foothold fits between them, nearest first
        (each cluster's box and limits built only when the caller gets to it)."""
        obs, path = self.obstacles, self.path
        n = len(obs)
        if n == 0:
            return
        u_rear = min(self.u.values())
        u_hi = min(max(self.goal_u, u_rear), self.u_ahead) + 4.0  # the horizon's end, or the goal's
        if path.straight:
            if self._u_star_raw is None:  # the obstacles' progress: fixed for the whole fitting
                c = obs.centres()
                ox0, oy0, psi0 = path.frame(0.0)
                ex, ey = _rot(psi0, path.L, path.s)
                self._u_star_raw = ((c[:, 0] - ox0) * ex + (c[:, 1] - oy0) * ey) / (
                    ex * ex + ey * ey
                )
            u_star = self._u_star_raw
        else:
            c = obs.centres()
            grid = np.arange(max(u_rear - 2.0, 0.0), u_hi + 0.125, 0.125)
            fr = path.frames(grid)[:, :2]
            self.work["path_samples"] += len(grid)
            d2 = (c[:, None, 0] - fr[None, :, 0]) ** 2 + (c[:, None, 1] - fr[None, :, 1]) ** 2
            u_star = grid[np.argmin(d2, axis=1)]
        u_star = np.clip(u_star, u_rear - 2.0, u_hi)
        any_blocked, u_f, u_b = self._obstacle_table(u_star)
        ahead = any_blocked & (u_f < self.u_limit + EPS) & (u_b > u_rear + EPS)
        idx = np.flatnonzero(ahead)
        if idx.size == 0:
            return
        order = idx[np.argsort(u_f[idx], kind="stable")]
        groups: list[list[int]] = []
        end = -math.inf
        for k in order:
            if groups and u_f[k] < end + EPS:
                groups[-1].append(int(k))
                end = max(end, u_b[k])
            else:
                groups.append([int(k)])
                end = u_b[k]
        for g in groups:
            yield self._make_cluster(g, float(np.mean(u_star[g])))

    def _obstacle_table(self, u_star: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per obstacle, each boxed in the frame at its progress u_star: in some foot's path, and the
        straight-path limits u_f, u_b (an estimate on a turning path, refined per cluster).

        A function of u_star alone, which changes only when the walk's rear passes an obstacle by
        two steps (the clip in ``_clusters``): the last table is kept for the same u_star."""
        key = u_star.tobytes()
        if self._table is not None and self._table[0] == key:
            return self._table[1]
        obs, path, lim = self.obstacles, self.path, self.lim
        n = len(obs)
        if path.straight:  # F(u) = F(0) moved u chords: no loop over the obstacles
            ox0, oy0, psi0 = path.frame(0.0)
            ex, ey = _rot(psi0, path.L, path.s)
            b = obs.boxes(ox0 + u_star * ex, oy0 + u_star * ey, np.full(n, psi0))
        else:
            frames = path.frames(u_star)
            self.work["path_samples"] += len(u_star)
            b = obs.boxes(frames[:, 0], frames[:, 1], frames[:, 2])
        m = lim.foothold_margin
        keep = (b[:, 5] > 1e-3) & (b[:, 4] <= lim.leg_height)
        blocked = {}
        for s in SIDES:
            y = path.lane(s)
            blocked[s] = (
                keep & (y + SOLE_HALF_WIDTH > b[:, 2] - m) & (y - SOLE_HALF_WIDTH < b[:, 3] + m)
            )
        L = path.L
        table = (
            blocked["r"] | blocked["l"],
            u_star + (b[:, 0] - m - SOLE_TOE) / L,
            u_star + (b[:, 1] + m - SOLE_HEEL) / L,
        )
        self._table = (key, table)
        return table

    def _make_cluster(self, members: list[int], u_star: float) -> _Cluster:
        """The cluster of these obstacles at progress u_star (kept: the fitter asks for the same
        cluster again after each one it handles)."""
        key = (tuple(members), u_star)
        cl = self._cluster_cache.get(key)
        if cl is None:
            cl = self._cluster_cache[key] = self._build_cluster(members, u_star)
        return cl

    def _build_cluster(self, members: list[int], u_star: float) -> _Cluster:
        ox, oy, psi = self.path.frame(u_star)
        box = self.obstacles.box(members, ox, oy, psi)
        m = self.lim.foothold_margin
        blocked, u_f, u_b = {}, {}, {}
        for s in SIDES:
            y = self.path.lane(s)
            blocked[s] = (y + SOLE_HALF_WIDTH > box.y0 - m) and (y - SOLE_HALF_WIDTH < box.y1 + m)
            if blocked[s]:
                u_f[s], u_b[s] = self.ssta.limits_for(s, box, u_star)
        return _Cluster(members, u_star, box, blocked, u_f, u_b)

    @property
    def goal_u(self) -> float:
        return self.ssta.goal

    # -- the walk ----------------------------------------------------------------------------------
    def run(self) -> SSTAResult:
        stopped = False
        if self.ssta.applicable:
            for _ in range(1000):
                cl = next((c for c in self._clusters() if self._pending(c)), None)
                if cl is None:
                    break
                self.result.clusters.append(cl.box)
                if not self._handle(cl):
                    stopped = True
                    break
            else:
                raise RuntimeError("SSTA: the obstacle handling did not terminate")
        if not stopped:
            if self.goal_u - self.u[self.last] > self.ssta.horizon + EPS:
                self._rejoin()
            else:
                self._walk_to(self.goal_u)
                self._stop()
        if not self.landings:  # nothing to do at all: keep the sequence valid with a step in place
            self._land(self.next_side, self.u[self.next_side], self.feet[self.next_side])
        return self.result

    def _status(self, cl: _Cluster, side: str) -> str:
        """'free' (lane not blocked), 'before' (still to cross it) or 'passed'.

        A foot standing inside the forbidden zone (the obstacle moved or appeared next to it)
        counts as before the box while its progress is less than the zone's middle: it still has
        to get past the box, with its swing adapted, from where it stands.
        """
        if not cl.blocked[side]:
            return "free"
        u, lo, hi = self.u[side], cl.u_f[side], cl.u_b[side]
        if u <= lo + EPS:
            return "before"
        if u >= hi - EPS:
            return "passed"
        return "before" if u < 0.5 * (lo + hi) else "passed"

    def _pending(self, cl: _Cluster) -> bool:
        return any(
            self._status(cl, s) == "before" and cl.u_f[s] < self.u_limit + EPS for s in SIDES
        )

    def _rejoin(self) -> None:
        """The walk to a goal beyond the horizon: equal steps (at most one commanded step, at least
        half of one) from the last landing to the first commanded landing p (at progress p, an
        integer) that the alternating feet reach with its own foot, then the commanded landings
        p .. n and the closing one, re-used as they are (``SSTA.nominal_walk``).

        The walk to the goal within the horizon spreads the last landing's offset from the commanded
        grid over all the remaining steps (``_walk_to``); over a long walk that makes every foothold
        depend on the goal hundreds of steps away and costs a landing per remaining step in every
        re-planning. Joining the grid within a few steps keeps both local: every re-planning from
        these landings (one step on) joins at the same p, and a walk that is on the grid already
        (no box crossed, or the feet at a commanded landing) continues with the commanded landings.
        """
        landings, progress = self.ssta.nominal_walk
        u0, a, b = self.u[self.last], self.next_side, self.last
        n = len(landings) - 1  # the closing landing is landings[n]
        for p in range(max(math.floor(u0 + EPS) + 1, 1), math.floor(u0) + 5):
            if p > n - 1:
                break
            gap = p - u0
            for k in range(max(1, math.ceil(gap - 1e-9)), math.floor(2.0 * gap + 1e-9) + 1):
                if (a if k % 2 else b) != landings[p - 1].side:
                    continue
                for j in range(1, k):
                    self._land(self.next_side, u0 + j * gap / k)
                self.landings.extend(landings[p - 1 :])
                self.progress.extend(progress[p - 1 :])
                end = landings[-1]
                self.feet[end.side], self.u[end.side], self.last = (
                    end.foothold,
                    progress[-1],
                    end.side,
                )
                self.feet[landings[-2].side], self.u[landings[-2].side] = (
                    landings[-2].foothold,
                    progress[-2],
                )
                return
        # the grid is not reachable (the goal too close to join it): the walk as within the horizon
        self._walk_to(self.goal_u)
        self._stop()

    def _handle(self, cl: _Cluster) -> bool:
        """Plan the steps past one cluster; False when the walk stops in front of it."""
        dec = self.ssta.decide(cl)
        status = {s: self._status(cl, s) for s in SIDES}
        before = [s for s in SIDES if status[s] == "before"]
        if dec.kind == "too_large":
            return self._stop_before(cl, dec)
        if len(before) == 2:
            return self._cross_both(cl, dec)
        f = before[0]
        return self._cross_one(cl, dec, f, passed_other=status[OTHER[f]] == "passed")

    def _crossing(
        self, step: int, side: str, cl: _Cluster, dec: Decision, reason: str | None = None
    ) -> None:
        cr = self._crossing_of(step, side, cl, dec, reason)
        if cr.strategy != "none":
            self.result.crossings[step] = cr
        self.result.add_entry(step, cr.entry())

    @staticmethod
    def _crossing_of(
        step: int, side: str, cl: _Cluster, dec: Decision, reason: str | None = None
    ) -> Crossing:
        strat = dec.strategy[side]
        return Crossing(
            step,
            side,
            dec.kind,
            strat,
            dec.dy[side] if strat == "sideways" else 0.0,
            dec.dz if strat == "over" else 0.0,
            cl.box,
            dec.reason if reason is None else reason,
            dec.limit.get(side, math.inf),
        )

    def _swing_short(
        self,
        side: str,
        start: Foothold,
        target: Foothold,
        stance: Foothold,
        cl: _Cluster,
        dec: Decision,
    ) -> float:
        """How far (m) the adapted swing of foot ``side`` from ``start`` to ``target`` past the box,
        beside ``stance``, falls short of its strategy (``adapt_swing``; 0 for a foot passing beside).
        The swing is built as the pattern will build it, on the step's swing time from t = 0 (the
        adapted profiles depend on the shares of the swing time only), unless it lifts off and lands
        outside the box's x range (swing margin included) on a straight path."""
        cr = self._crossing_of(-1, side, cl, dec)
        if cr.strategy == "none":
            return 0.0
        pts = SwingSupportPoints.nominal(
            0.0, self.swing_time, start.pose6(), target.pose6(), self._height(dec, side)
        )
        l_in, l_out = _toe_and_heel_shares(pts, cl.box, self.lim)
        if self.path.straight and 0.0 < l_in and l_out < 1.0:
            # clear by construction: the sole is over the box's x range only while on the plateau,
            # which keeps its level there within 0.24 % (less than PLATEAU_ALLOWANCE), within the
            # limit (``SSTA.decide``); the planner builds and checks the swing when it plans the step
            return 0.0
        return self.ssta.adapted_swing(pts, cr, (stance.x, stance.y)).short

    def _unswingable(
        self,
        swings: Sequence[tuple[str, Foothold, Foothold, Foothold]],
        cl: _Cluster,
        dec: Decision,
    ) -> str | None:
        """Why one of the crossing swings (side, start, target, stance) cannot clear the box, or None."""
        for side, start, target, stance in swings:
            short = self._swing_short(side, start, target, stance, cl, dec)
            if short > SWING_SHORT_TOLERANCE:
                return (
                    f"the {_NAME[side]} foot's {dec.strategy[side]} swing cannot clear the box from where it stands "
                    f"({1e3 * short:.1f} mm short within its limit)"
                )
        return None

    def _height(self, dec: Decision, side: str) -> float:
        """The landing's nominal apex: the over height for a foot stepping over, else the command's."""
        return dec.dz if dec.strategy[side] == "over" else self.step_height

    def _stop_before(self, cl: _Cluster, dec: Decision) -> bool:
        sides = [s for s in SIDES if self._status(cl, s) == "before"]
        target = min(cl.u_f[s] for s in sides)
        if all(self._status(cl, s) in ("before", "free") for s in SIDES):
            self._walk_to(max(target, self.u[self.last]))
        step = self._stop(cl)
        where = step if step is not None else len(self.landings)
        self.result.add_entry(
            where,
            {
                "step": int(where),
                "obstacle": cl.box.label,
                "decision": "too_large",
                "left": "none",
                "right": "none",
                "dy_m": 0.0,
                "dz_m": 0.0,
                "reason": f"stops in front: {dec.reason}",
            },
        )
        return False

    def _cross_both(self, cl: _Cluster, dec: Decision) -> bool:
        lam, room = self.lam, self.lim.extra_room / self.path.L
        front, back = min(cl.u_f.values()), max(cl.u_b.values())
        slack = lam - (back - front)
        u_now = self.u[self.last]
        u_stop = max(front - min(room, slack / 2.0), u_now)
        # close enough (within SNAP_DISTANCE, or CREEP_DISTANCE of a box that moved away) and the
        # longest step reaches behind the box from here: cross from where the feet stand. Beyond
        # the longest step's reach the feet move up however little it is (a step under
        # SNAP_DISTANCE rather than a crossing step longer than the longest step).
        reach = back - u_now <= lam + EPS
        if reach and u_stop - u_now <= max(self.snap, CREEP_DISTANCE / self.path.L):
            u_stop = u_now
        self._walk_to(u_stop, snap=reach)
        self._stop(cl)
        u_stop = self.u[self.last]
        a, b = self.next_side, self.last
        u_cross = back + max(0.0, min(room, lam - (back - u_stop)))
        fa = self.path.foothold(a, u_cross)
        why = self._unswingable(
            [(a, self.feet[a], fa, self.feet[b]), (b, self.feet[b], self.path.beside(fa, b), fa)],
            cl,
            dec,
        )
        if why is not None:
            return self._stuck(cl, dec, why)
        step_a = self._land(a, u_cross, fa, height=self._height(dec, a))
        self._crossing(step_a, a, cl, dec)
        step_b = self._land_beside(height=self._height(dec, b))
        self._crossing(step_b, b, cl, dec)
        return True

    def _cross_one(self, cl: _Cluster, dec: Decision, f: str, passed_other: bool) -> bool:
        """Foot f still has to cross; the other foot g is free (beside) or already behind (mid-crossing)."""
        g = OTHER[f]
        lam, room = self.lam, self.lim.extra_room / self.path.L
        for _ in range(64):
            if self._status(cl, f) != "before":
                return True
            u_f, u_b = cl.u_f[f], cl.u_b[f]
            if self.next_side == f:
                u_g = self.u[g]
                if passed_other:  # land beside the other foot, or just behind the box
                    target = max(u_b, u_g)
                    if target - u_g > lam + EPS:
                        return self._stuck(
                            cl,
                            dec,
                            f"the {_NAME[f]} foot cannot reach behind the box ({(target - u_g) * self.path.L:.3f} m)",
                        )
                    to = (
                        self.path.beside(self.feet[g], f)
                        if target == u_g
                        else self.path.foothold(f, target)
                    )
                    why = self._unswingable([(f, self.feet[f], to, self.feet[g])], cl, dec)
                    if why is not None:
                        return self._stuck(cl, dec, why)
                    step = self._land(f, target, to, height=self._height(dec, f))
                    self._crossing(step, f, cl, dec)
                    return True
                reach = u_b - u_g
                if reach <= 1.0 + EPS or (reach <= lam + EPS and u_f - room < u_g):
                    target = max(
                        u_b + max(0.0, min(room, (1.0 if reach <= 1.0 else lam) - reach)), u_g
                    )
                    to = self.path.foothold(f, target)
                    why = self._unswingable([(f, self.feet[f], to, self.feet[g])], cl, dec)
                    if why is not None:
                        return self._stuck(cl, dec, why)
                    step = self._land(f, target, to, height=self._height(dec, f))
                    self._crossing(step, f, cl, dec)
                    return True
                pre = min(u_g + 1.0, u_f - min(room, max(0.0, (2.0 * lam - (u_b - u_f)) / 2.0)))
                if pre < u_g - EPS:
                    return self._stuck(
                        cl, dec, f"the {_NAME[f]} foot cannot stand in front of the box"
                    )
                self._land(f, pre)
            else:
                u_ff = self.u[f]
                if passed_other:  # the other foot steps in place behind the box
                    self._land(g, self.u[g], self.feet[g])
                    continue
                span = u_b + room - u_ff
                if span <= 2.0 * lam + EPS and (span <= 2.0 + EPS or u_ff >= u_f - room - EPS):
                    mid = u_ff + span / 2.0
                    step = self._land(g, mid)
                    self.result.add_entry(
                        step,
                        {
                            "step": int(step),
                            "obstacle": cl.box.label,
                            "decision": dec.kind,
                            "left": "none",
                            "right": "none",
                            "dy_m": 0.0,
                            "dz_m": 0.0,
                            "reason": f"{_NAME[g]} foot lands beside the box",
                        },
                    )
                else:
                    pre = u_f - min(room, max(0.0, (2.0 * lam - (u_b - u_f)) / 2.0))
                    self._land(g, min(u_ff + 1.0, max(pre, u_ff)))
        raise RuntimeError("SSTA: single-foot crossing did not converge")

    def _stuck(self, cl: _Cluster, dec: Decision, why: str) -> bool:
        step = self._stop(cl)
        where = step if step is not None else len(self.landings)
        self.result.add_entry(
            where,
            {
                "step": int(where),
                "obstacle": cl.box.label,
                "decision": "too_large",
                "left": "none",
                "right": "none",
                "dy_m": 0.0,
                "dz_m": 0.0,
                "reason": f"stops: {why}",
            },
        )
        return False


# -- swing support points ----------------------------------------------------------------------------
def _plateau(u_a: float, u_b: float, u: np.ndarray) -> np.ndarray:
    """0 at the ends, 1 over [u_a, u_b], quintic smoothstep ramps over [0, u_a] and [u_b, 1] (C2)."""
    return np.where(
        u <= u_a,
        smoothstep5(u / u_a),
        np.where(u >= u_b, smoothstep5((1.0 - u) / (1.0 - u_b)), 1.0),
    )


def _plateau_acc(u_a: float, u_b: float, u: np.ndarray) -> np.ndarray:
    """The second derivative (per share of the swing squared) of ``_plateau``."""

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
    """When (shares of the swing time) and where (shares of the straight way) the sole meets the box.

    u_rise: the raised or shifted part is reached; u_in/u_out: the sole's toe reaches the box (swing
    margin included) / its heel leaves it; u_fall: the descent or the way back begins; l_in/l_out:
    the shares of the way at which the toe reaches the box and the heel leaves it."""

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
#: the progress halfway to u_in is this share of l_in: without this waypoint the minimum-jerk spline
#: through (u_in, l_in) would first step back (a quarter rather than an eighth, a cubic start: exp1's
#: sideways swing can then take a longer shift-out within PROGRESS_SLACK)
HOLD_SHARE = 0.25
#: halfway from u_out to the end the progress is 1 less this share of 1 - l_out: close to the
#: foothold before the foot comes back in beside the box (with 1/8 as at the start, exp2's left heel
#: came back in 3 mm from the prism, true distance; with this, 5 mm; the landed foot is 10 mm from it)
HOLD_OUT = 0.03
#: equally spaced samples of the adapted coordinates, the interior support points (spacing T/24:
#: 33 ms in a 0.8 s swing): the spline through them follows the progress spline within 0.01 mm
#: and the plateau within 0.6 % of its rise
SWING_POINTS = 23
#: samples of each timing candidate its cost is taken from
TIMING_SAMPLES = 41
#: the yaw moment about the stance foot per kilogram of swing foot, (r x a)_z, counts as an
#: acceleration at this lever (m): the swing's pull on the stance foot, what made it slip
YAW_LEVER = 0.30
#: the vertical acceleration of the rise counts this much against the horizontal one: it does not
#: turn the stance foot, it changes its load (and a quicker rise, 0.16-0.18 of exp1's "over" swing,
#: made it slip in physics)
VERTICAL_WEIGHT = 0.75
#: and the descent's this much: the leg reaches far ahead, its knee runs at its speed limit, and a
#: quick descent made exp1's "over" foot land 16 mm short (0.3 of the swing: 14 mm)
DESCENT_WEIGHT = 1.5
#: the progress may run this far (m) behind its lift-off or beyond its foothold (the spline's overshoot)
PROGRESS_SLACK = 0.001
#: samples of the built swing checked against the box
CHECK_SAMPLES = 121
#: how far (m) a swinging sole may move forward of where it lifted off (or back from where it lands)
#: before it counts as crossing: the spline creeps by a fraction of a millimetre while the sole rises
ADVANCE_TOLERANCE = 5e-4
#: samples of the unit plateau's spline its peak is taken from (``adapt_swing``: every 0.7 ms of a 0.8 s swing)
PEAK_SAMPLES = 1201


@dataclass(frozen=True)
class _TimingTable:
    """Every timing candidate (u_rise, u_fall) of an adapted swing, sampled at TIMING_SAMPLES shares:
    the progress p = base + l_in * with_in + l_out * with_out (positions and second derivatives,
    per share of the swing), the plateau g and its second derivative."""

    n_ramps: int  # candidate i: rise ramp i // n_ramps, fall ramp i % n_ramps
    u_rise: np.ndarray  # (C,)
    u_fall: np.ndarray  # (C,)
    waypoints: np.ndarray  # (C, 4): the progress spline's interior waypoint shares
    p: np.ndarray  # (3, C, N): base, with_in, with_out
    p_acc: np.ndarray  # (3, C, N)
    g: np.ndarray  # (C, N)
    g_acc: np.ndarray  # (C, N)


def _progress_waypoints(u_rise: float, u_fall: float) -> tuple[float, float, float, float]:
    """The progress spline's interior waypoint shares: halfway to u_in, u_in, u_out, halfway from u_out."""
    u_in, u_out = u_rise + ENTRY_LEAD, u_fall - ENTRY_LEAD
    return (0.5 * u_in, u_in, u_out, 0.5 * (1.0 + u_out))


def _progress_values(l_in: float, l_out: float) -> np.ndarray:
    """The progress at 0, the four waypoints (``_progress_waypoints``) and 1."""
    return np.array([0.0, HOLD_SHARE * l_in, l_in, l_out, 1.0 - HOLD_OUT * (1.0 - l_out), 1.0])


@lru_cache(maxsize=4)
def _timing_table(shortest: float) -> _TimingTable:
    """Built once per process (~50 ms): the spline of every candidate for the unit waypoint values."""
    ramps = np.arange(shortest, LONGEST_RAMP + 1e-9, RAMP_STEP)
    u = np.linspace(0.0, 1.0, TIMING_SAMPLES)
    unit = (
        _progress_values(0.0, 0.0),
        _progress_values(1.0, 0.0) - _progress_values(0.0, 0.0),
        _progress_values(0.0, 1.0) - _progress_values(0.0, 0.0),
    )
    rise, fall, wps, ps, pas, gs, gas = [], [], [], [], [], [], []
    for a in ramps:
        for b in ramps:
            ur, uf = float(a), float(1.0 - b)
            knots = (0.0, *_progress_waypoints(ur, uf), 1.0)
            ev = [PiecewiseQuintic.through(knots, v).eval_many(u) for v in unit]
            rise.append(ur)
            fall.append(uf)
            wps.append(knots[1:-1])
            ps.append([e[:, 0] for e in ev])
            pas.append([e[:, 2] for e in ev])
            gs.append(_plateau(ur, uf, u))
            gas.append(_plateau_acc(ur, uf, u))
    table = _TimingTable(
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


def _toe_and_heel_shares(
    pts: SwingSupportPoints, box: Box, limits: SSTALimits
) -> tuple[float, float]:
    """(l_in, l_out): the shares of the straight way at which the sole's toe reaches the box's x range
    (swing margin included) and its heel leaves it (0 and 1 when the sole is in it at lift-off or
    touchdown)."""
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


def _apex_rise(pts: SwingSupportPoints) -> float:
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
    l_in, l_out = _toe_and_heel_shares(pts, box, limits)
    tab = _timing_table(limits.enter_fraction)
    T = pts.t_touchdown - pts.t_liftoff
    (x0, y0), (x1, y1) = pts.start[:2], pts.end[:2]
    dx, dy = x1 - x0, y1 - y0
    span = max(math.hypot(dx, dy), 1e-9)
    over = crossing.strategy == "over"
    ex, ey = -math.sin(box.psi), math.cos(box.psi)
    vertical = np.where(
        np.linspace(0.0, 1.0, TIMING_SAMPLES) < 0.5, VERTICAL_WEIGHT, DESCENT_WEIGHT
    ) / (T * T)
    rise = abs(crossing.dz - max(pts.start[2], pts.end[2])) if over else _apex_rise(pts)

    def scores(idx: np.ndarray) -> np.ndarray:
        """Each candidate's peak cost (inf where its progress leaves [0, 1] by more than the slack)."""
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


@lru_cache(maxsize=32)
def _spline_sampler(k: int, n: int) -> np.ndarray:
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


def _sampled(pts: SwingSupportPoints, coord: str, n: int) -> np.ndarray:
    """The coordinate's curve at n equally spaced times over the swing (as SwingTrajectory builds it)."""
    p = pts.points(coord)
    T = pts.t_touchdown - pts.t_liftoff
    k = len(p) - 2
    shares = np.array([(t - pts.t_liftoff) / T for t, _ in p])
    if (
        k == 0 or float(np.max(np.abs(shares - np.arange(k + 2) / (k + 1)))) <= 1e-9
    ):  # equally spaced
        return _spline_sampler(k, n) @ np.array([v for _, v in p])
    return PiecewiseQuintic.through(*zip(*p)).eval_many(
        np.linspace(pts.t_liftoff, pts.t_touchdown, n)
    )[:, 0]


def _clearance_deficit(
    pts: SwingSupportPoints, crossing: Crossing, limits: SSTALimits, n: int = CHECK_SAMPLES
) -> float:
    """How far (m) the built swing falls short of its strategy: for 'over', the largest depth of the
    sole below dz while the sole is over the box's x range (swing margin included); for 'sideways',
    the largest lateral intrusion of the sole into the box's y range (swing margin included).

    Only while the sole is away from its footholds: a sole that has not yet moved forward of where it
    lifted off (its front within ``ADVANCE_TOLERANCE`` of its lift-off front), or already reaches no
    further back than where it lands, is beside the box as the stance foot was or will be. A foot
    that stood within the swing margin when the box appeared (planned before it was seen) lifts
    there, and nothing the swing does can give it the clearance before it moves.
    """
    x, y, z, yaw = (_sampled(pts, c, n) for c in ("x", "y", "z", "yaw"))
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
    """Support points of a crossing swing, the shift dy (m, frame y) or height dz (m) they carry, and
    how far (m) they still fall short of the crossing's strategy (``_clearance_deficit``)."""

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
    """The swing support points of a crossing step (module docstring); ``pts`` the nominal ones,
    ``stance`` the stance foot's (x, y) (for the timing, ``swing_window``).

    The progress along the straight way is the minimum-jerk spline (the C4 spline, as the swing is
    built) through waypoints (``_progress_values``): at rest at lift-off, HOLD_SHARE of l_in halfway
    to u_in, l_in at u_in (the toe reaches the box's x range, swing margin included), l_out at u_out
    (the heel leaves it), 1 - HOLD_OUT (1 - l_out) halfway to the end, at rest at the foothold.
    "Over" adds a z plateau at dz, "sideways" a lateral plateau of dy along the frame's y axis and
    z at the nominal apex height with the same ramps (``_plateau``: smoothstep ramps, reached at
    u_rise = u_in - ENTRY_LEAD and left at u_fall = u_out + ENTRY_LEAD; the timing from
    ``swing_window``). The interior support points are SWING_POINTS equally spaced samples of
    these profiles: the spline through them follows the progress spline within 0.01 mm and the
    plateau within 0.6 %. The plateau is set ``PLATEAU_ALLOWANCE`` above what the crossing
    requires, the result checked by sampling (``_clearance_deficit``) and the plateau raised by any
    shortfall (at most three times). ``crossing`` is not changed.

    The swing never goes beyond its limit (``Crossing.limit``, at most highest_step for "over" and
    max_sideways for "sideways"): the built curve is linear in the plateau's level, so its peak is
    rho times the level's rise, rho the peak of the spline through the unit plateau's samples
    (``PEAK_SAMPLES`` points; at most 1.0054), and the level is capped at (limit - LIMIT_SAFETY) / rho
    (from the floor for "over"; both footholds on it). ``SSTA.decide`` leaves room for this, so the
    cap only bites where the clearance cannot be had anyway: the swing then keeps to its limit and
    reports the shortfall (``AdaptedSwing.short``); the SSTA plans no crossing whose swing falls
    short by more than SWING_SHORT_TOLERANCE.
    """
    if crossing.strategy not in STRATEGIES:
        raise ValueError(
            f"crossing.strategy: must be one of {STRATEGIES}, got {crossing.strategy!r}"
        )
    if crossing.strategy == "none":
        return AdaptedSwing(pts, 0.0, 0.0)
    box = crossing.box
    win = swing_window(pts, crossing, limits, stance)
    T = pts.t_touchdown - pts.t_liftoff
    progress = PiecewiseQuintic.through(
        (0.0, *_progress_waypoints(win.u_rise, win.u_fall), 1.0),
        _progress_values(win.l_in, win.l_out),
    )
    k = max(1, min(SWING_POINTS, int(T / (1.5 * MIN_POINT_SPACING)) - 1))
    u = np.arange(1, k + 1) / (k + 1)
    times = (pts.t_liftoff + u * T).tolist()
    p = progress.eval_many(u)[:, 0]
    plateau = _plateau(win.u_rise, win.u_fall, u)
    (x0, y0), (x1, y1) = pts.start[:2], pts.end[:2]
    z0, z1 = pts.start[2], pts.end[2]
    z_floor = max(z0, z1)
    ex, ey = -math.sin(box.psi), math.cos(box.psi)
    over = crossing.strategy == "over"
    # every curve is the spline through (start, interior values, end): sampled by one matrix each
    # (``_spline_sampler``), linear in the plateau's level
    ends = np.zeros(k + 2)

    def through(values: np.ndarray, start: float, end: float, n: int = CHECK_SAMPLES) -> np.ndarray:
        ends[0], ends[1:-1], ends[-1] = start, values, end
        return _spline_sampler(k, n) @ ends

    rho = float(np.max(through(plateau, 0.0, 0.0, PEAK_SAMPLES)))
    ramp = through(plateau, 0.0, 0.0)
    bx, by = x0 + p * (x1 - x0), y0 + p * (y1 - y0)
    x_s, y_s = through(bx, x0, x1), through(by, y0, y1)
    yaw = _sampled(pts, "yaw", CHECK_SAMPLES)
    if over:
        level = crossing.dz + PLATEAU_ALLOWANCE
        top = z_floor + (min(crossing.limit, limits.highest_step) - LIMIT_SAFETY - z_floor) / rho
        z_s = through(np.full(k, z_floor), z0, z1)

        def capped(v: float) -> float:
            return min(v, top)

        def curves(v: float) -> tuple[np.ndarray, ...]:
            return x_s, y_s, z_s + (v - z_floor) * ramp

        def interior(v: float) -> dict[str, np.ndarray]:
            return {"x": bx, "y": by, "z": z_floor + (v - z_floor) * plateau}
    else:
        level = crossing.dy + math.copysign(PLATEAU_ALLOWANCE, crossing.dy)
        widest = (min(crossing.limit, limits.max_sideways) - LIMIT_SAFETY) / rho
        lift = z_floor + _apex_rise(pts) * plateau
        z_s = through(lift, z0, z1)

        def capped(v: float) -> float:
            return math.copysign(min(abs(v), widest), v)

        def curves(v: float) -> tuple[np.ndarray, ...]:
            return x_s + v * ramp * ex, y_s + v * ramp * ey, z_s

        def interior(v: float) -> dict[str, np.ndarray]:
            return {"x": bx + v * plateau * ex, "y": by + v * plateau * ey, "z": lift}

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
    return AdaptedSwing(
        out, 0.0 if over else built, built if over else 0.0, short
    )  # the level ``out`` was built with
