"""Step sequence: from a walk command to every step's foothold and timing.

The walking frame (o_k, psi_k) starts at the midpoint of the standing feet and advances along
chords of a circular arc, turning theta per step; the foot that swings in step k lands at

    psi_k = psi_{k-1} + theta,   o_k = o_{k-1} + R(psi_{k-1} + theta/2) (L, s),
    foothold o_k + R(psi_k) (0, sigma w/2 + delta_k), yaw psi_k,

sigma = +1 left, -1 right, delta_k = s when the swinging foot leads the sideways step s, else 0
(the feet are never nearer than the step width w). A closing step and a standing phase end the
walk. A step is double support (the first: ``start_time``) then single support. The sequence is
rebuilt from ``Landing``s (``StepSequence.from_landings``) when the SSTA moves footholds.
docs/control.md, "The walking pattern", has the details."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from rt_core.model.spec import SUPPORT_X, SUPPORT_Y
from rt_core.plain import plain_repr

SIDES = ("r", "l")
SIDE_SIGN = {"r": -1.0, "l": 1.0}
OTHER = {"r": "l", "l": "r"}

#: the sole outline in the TCP frame (toe at zero), m: x in [HEEL, TOE], y in
#: [-HALF_WIDTH, HALF_WIDTH]
SOLE_HEEL, SOLE_TOE, SOLE_HALF_WIDTH = -0.08, 0.205, 0.065
#: the ZMP reference in single support: the stance TCP moved forward by this much (foot frame), m
ZMP_FORWARD_OFFSET = 0.02

# limits of a sensible command (beyond them the robot cannot do it, or the number is a typo)
MAX_STEPS = 10_000
STEP_LENGTH_RANGE = (-0.30, 0.60)
STEP_WIDTH_RANGE = (0.16, 0.50)
MAX_WIDTH_SIDEWAYS = 0.60  # w + 2|s|
STEP_TIME_RANGE = (0.4, 10.0)
DS_FRACTION_RANGE = (0.05, 0.8)
MAX_TURN = 0.40  # rad per step
MAX_SIDEWAYS = 0.15
STEP_HEIGHT_RANGE = (0.0, 0.40)
# the initial weight shift and the final settling: shorter ones drive the cart-table ZMP out of
# the support polygon (measured: start 0.4 s leaves 2.5 cm margin at lift-off, stop 0.4 s leaves it)
START_TIME_RANGE = (0.5, 30.0)
STOP_TIME_RANGE = (0.6, 30.0)
MIN_FOOT_GAP = 0.01  # m between the two soles' outlines, at every double support


class WalkCommandError(ValueError):
    """A walk command or a landing list is malformed; the message names the field."""


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WalkCommandError(f"{name}: must be a number, got {plain_repr(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise WalkCommandError(f"{name}: must be finite, got {v}")
    return v


def _in_range(name: str, value: object, lo: float, hi: float, unit: str) -> float:
    v = _finite(name, value)
    if not lo <= v <= hi:
        raise WalkCommandError(f"{name}: must be in [{lo}, {hi}] {unit}, got {v}")
    return v


def side_name(value: object, field_name: str = "side") -> str:
    """'r'/'right' -> 'r', 'l'/'left' -> 'l'; anything else raises WalkCommandError."""
    if isinstance(value, str):
        v = value.strip().lower()
        if v in ("r", "right"):
            return "r"
        if v in ("l", "left"):
            return "l"
    raise WalkCommandError(
        f"{field_name}: must be 'r'/'right' or 'l'/'left', got {plain_repr(value)}"
    )


@dataclass(frozen=True)
class Foothold:
    """A foot's TCP on the floor: position x, y (m, world) and yaw (rad); z = roll = pitch = 0."""

    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw"):
            object.__setattr__(self, name, _finite(f"foothold.{name}", getattr(self, name)))

    def pose6(self) -> tuple[float, float, float, float, float, float]:
        """(x, y, z, roll, pitch, yaw) of the foot standing flat here."""
        return (self.x, self.y, 0.0, 0.0, 0.0, self.yaw)

    def to_world(self, dx: float, dy: float) -> tuple[float, float]:
        """World (x, y) of the point (dx, dy) given in this foot's frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (self.x + c * dx - s * dy, self.y + s * dx + c * dy)

    def zmp_centre(self) -> tuple[float, float]:
        """The single-support ZMP reference: the TCP moved ZMP_FORWARD_OFFSET forward."""
        return self.to_world(ZMP_FORWARD_OFFSET, 0.0)

    def corners(
        self, xr: tuple[float, float] = SUPPORT_X, yr: tuple[float, float] = SUPPORT_Y
    ) -> np.ndarray:
        """(4, 2) world corners of the rectangle xr x yr of the foot frame, counter-clockwise."""
        pts = [(xr[0], yr[0]), (xr[1], yr[0]), (xr[1], yr[1]), (xr[0], yr[1])]
        return np.array([self.to_world(px, py) for px, py in pts])


@dataclass(frozen=True)
class WalkCommand:
    """A high-level walk command (SI units, angles in rad); validated on construction.

    ``first_swing`` None means the right foot, or for a sideways walk the leading foot.
    """

    n_steps: int
    step_length: float
    step_width: float = 0.22
    step_time: float = 1.0
    ds_fraction: float = 0.2
    turn: float = 0.0
    sideways: float = 0.0
    step_height: float = 0.06
    first_swing: str | None = None
    start_time: float = 1.0
    stop_time: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.n_steps, bool) or not isinstance(self.n_steps, (int, np.integer)):
            raise WalkCommandError(f"n_steps: must be an integer, got {plain_repr(self.n_steps)}")
        if not 1 <= int(self.n_steps) <= MAX_STEPS:
            raise WalkCommandError(f"n_steps: must be in [1, {MAX_STEPS}], got {self.n_steps}")
        object.__setattr__(self, "n_steps", int(self.n_steps))
        checks = {
            "step_length": (STEP_LENGTH_RANGE, "m"),
            "step_width": (STEP_WIDTH_RANGE, "m"),
            "step_time": (STEP_TIME_RANGE, "s"),
            "ds_fraction": (DS_FRACTION_RANGE, "(share of the step time)"),
            "turn": ((-MAX_TURN, MAX_TURN), "rad per step"),
            "sideways": ((-MAX_SIDEWAYS, MAX_SIDEWAYS), "m per step"),
            "step_height": (STEP_HEIGHT_RANGE, "m"),
            "start_time": (START_TIME_RANGE, "s"),
            "stop_time": (STOP_TIME_RANGE, "s"),
        }
        for name, ((lo, hi), unit) in checks.items():
            object.__setattr__(self, name, _in_range(name, getattr(self, name), lo, hi, unit))
        if self.step_width + 2.0 * abs(self.sideways) > MAX_WIDTH_SIDEWAYS:
            raise WalkCommandError(
                f"sideways: the leading foot would step out to a width of "
                f"{self.step_width + 2 * abs(self.sideways):.3f} m > {MAX_WIDTH_SIDEWAYS} m"
            )
        lead = None if self.sideways == 0.0 else ("l" if self.sideways > 0 else "r")
        if self.first_swing is None:
            object.__setattr__(self, "first_swing", lead or "r")
        else:
            first = side_name(self.first_swing, "first_swing")
            if lead is not None and first != lead:
                raise WalkCommandError(
                    f"first_swing: a sideways walk to the {'left' if lead == 'l' else 'right'} "
                    f"must start with the leading foot {lead!r}, got {first!r}"
                )
            object.__setattr__(self, "first_swing", first)
        ds = self.step_time * self.ds_fraction
        for name in ("start_time", "stop_time"):
            if getattr(self, name) < ds:
                raise WalkCommandError(
                    f"{name}: must be at least the double-support time {ds:.3f} s"
                )

    @property
    def ds_time(self) -> float:
        return self.step_time * self.ds_fraction

    @property
    def ss_time(self) -> float:
        return self.step_time - self.ds_time


@dataclass(frozen=True)
class Landing:
    """One foot placement: which foot, where, and its swing's nominal apex above the floor."""

    side: str
    foothold: Foothold
    step_height: float


@dataclass(frozen=True)
class Step:
    """One planned step (or the final standing phase, kind 'stand', which has no swing).

    Double support over [t_start, t_liftoff] (weight shift onto ``stance``), then single support on
    ``stance`` while ``swing`` moves from ``swing_from`` to ``swing_to``, touching down at
    t_touchdown = t_end. ``feet_start``/``feet_end`` give both feet at the step's boundaries.
    ``zmp_from``/``zmp_to``: the ZMP reference at t_start and from the end of its blend on.
    """

    index: int
    kind: str  # "walk" | "close" | "stand"
    stance: str | None  # None during the standing phase
    swing: str | None
    t_start: float
    t_liftoff: float
    t_touchdown: float
    t_end: float
    feet_start: dict[str, Foothold]
    feet_end: dict[str, Foothold]
    step_height: float
    zmp_from: tuple[float, float]
    zmp_to: tuple[float, float]
    t_zmp_blend_end: float

    @property
    def swing_from(self) -> Foothold | None:
        return self.feet_start[self.swing] if self.swing else None

    @property
    def swing_to(self) -> Foothold | None:
        return self.feet_end[self.swing] if self.swing else None

    @property
    def stance_foot(self) -> Foothold | None:
        return self.feet_start[self.stance] if self.stance else None

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    def support_at(self, t: float) -> str:
        """'double', 'r' or 'l' at time t (single support over [t_liftoff, t_touchdown))."""
        if self.swing is None or t < self.t_liftoff or t >= self.t_touchdown:
            return "double"
        return self.stance


def smoothstep5(u: np.ndarray | float) -> np.ndarray | float:
    """Quintic blend 10u^3 - 15u^4 + 6u^5 on u clipped to [0, 1]: zero rate and curvature at both
    ends. A scalar is clipped with min and max (the controller's cycle calls it: no numpy call)."""
    u = np.clip(u, 0.0, 1.0) if isinstance(u, np.ndarray) else min(max(u, 0.0), 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


@dataclass
class StepSequence:
    """Every step of a walk, in order, plus the standing phase at the end.

    The ZMP reference over the whole walk (used by the preview controller, which looks ahead over
    the next steps): in each step it blends with ``smoothstep5`` from ``zmp_from`` to ``zmp_to``
    over the double-support phase and then stays at ``zmp_to``; before t = 0 and after the end it
    holds the first and last values.
    """

    steps: list[Step]
    initial_feet: dict[str, Foothold]
    _t_starts: np.ndarray = field(init=False, repr=False)
    _zmp_table: tuple[np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.steps:
            raise WalkCommandError("a step sequence needs at least one step")
        self._t_starts = np.array([s.t_start for s in self.steps])
        # per step: the blend's span, its start value and its change (zmp_reference)
        spans = np.array([s.t_zmp_blend_end - s.t_start for s in self.steps])
        p0 = np.array([s.zmp_from for s in self.steps], dtype=float)
        p1 = np.array([s.zmp_to for s in self.steps], dtype=float)
        self._zmp_table = (spans, p0, p1 - p0)

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_landings(
        cls,
        initial_feet: dict[str, Foothold],
        landings: Sequence[Landing],
        step_time: float,
        ds_fraction: float,
        start_time: float,
        stop_time: float,
        n_closing: int = 1,
        t0: float = 0.0,
    ) -> StepSequence:
        """Steps from a list of foot placements, the first starting at t0; the last ``n_closing``
        are 'close'.

        Checks that successive landings alternate feet and that the two soles keep MIN_FOOT_GAP in
        every double-support configuration.
        """
        feet = {side_name(k, "initial_feet"): v for k, v in initial_feet.items()}
        if set(feet) != set(SIDES):
            raise WalkCommandError(
                f"initial_feet: need both 'r' and 'l', got {sorted(initial_feet)}"
            )
        _check_gap(feet, "the initial stance")
        ds = step_time * ds_fraction
        steps: list[Step] = []
        t = _finite("t0", t0)
        zmp = _midpoint(feet)
        prev_side: str | None = None
        for i, land in enumerate(landings):
            side = side_name(land.side, f"landings[{i}].side")
            if side == prev_side:
                raise WalkCommandError(f"landings[{i}]: the {side!r} foot swings twice in a row")
            stance = OTHER[side]
            t_lo = t + (start_time if i == 0 else ds)
            t_end = t_lo + (step_time - ds)
            new_feet = dict(feet)
            new_feet[side] = land.foothold
            _check_gap(new_feet, f"landings[{i}]")
            zmp_to = feet[stance].zmp_centre()
            kind = "close" if i >= len(landings) - n_closing else "walk"
            steps.append(
                Step(
                    i,
                    kind,
                    stance,
                    side,
                    t,
                    t_lo,
                    t_end,
                    t_end,
                    dict(feet),
                    new_feet,
                    _in_range(
                        f"landings[{i}].step_height", land.step_height, *STEP_HEIGHT_RANGE, "m"
                    ),
                    zmp,
                    zmp_to,
                    t_lo,
                )
            )
            feet, zmp, t, prev_side = new_feet, zmp_to, t_end, side
        mid = _midpoint(feet)
        steps.append(
            Step(
                len(steps),
                "stand",
                None,
                None,
                t,
                t + stop_time,
                t + stop_time,
                t + stop_time,
                dict(feet),
                dict(feet),
                0.0,
                zmp,
                mid,
                t + min(ds, stop_time),
            )
        )
        return cls(steps, dict(initial_feet))

    # -- queries --------------------------------------------------------------------------------
    @property
    def t_end(self) -> float:
        return self.steps[-1].t_end

    def __len__(self) -> int:
        return len(self.steps)

    def __getitem__(self, i: int) -> Step:
        return self.steps[i]

    def landings(self) -> list[Landing]:
        return [Landing(s.swing, s.swing_to, s.step_height) for s in self.steps if s.swing]

    def step_at(self, t: float) -> Step:
        i = int(np.searchsorted(self._t_starts, t, side="right")) - 1
        return self.steps[min(max(i, 0), len(self.steps) - 1)]

    def zmp_reference(self, times: np.ndarray) -> np.ndarray:
        """(len(times), 2) ZMP reference (x, y) at the given times (vectorized)."""
        ts = np.asarray(times, dtype=float).ravel()
        idx = np.clip(np.searchsorted(self._t_starts, ts, side="right") - 1, 0, len(self.steps) - 1)
        spans, p0, dp = self._zmp_table
        u = smoothstep5((ts - self._t_starts[idx]) / spans[idx])
        out = p0[idx] + u[:, None] * dp[idx]  # per sample: its step's p0 + u (p1 - p0)
        out[ts < self.steps[0].t_start] = self.steps[0].zmp_from
        return out


def _midpoint(feet: dict[str, Foothold]) -> tuple[float, float]:
    return ((feet["r"].x + feet["l"].x) / 2.0, (feet["r"].y + feet["l"].y) / 2.0)


def _rect_gap(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> float:
    """Largest separation of two rectangles (corners in order) along their edge normals (> 0: apart;
    <= 0: overlap). A rectangle's opposite edges lie on the same axis, so its first two edges give
    all of its axes.

    In plain floats: it runs for every landing of every re-planned sequence, and on 4-corner
    polygons numpy's per-call overhead was 90 % of its cost."""
    pa_all = [(float(p[0]), float(p[1])) for p in a]
    pb_all = [(float(p[0]), float(p[1])) for p in b]
    best = -math.inf
    for poly in (pa_all, pb_all):
        for k in (0, 1):
            (x0, y0), (x1, y1) = poly[k], poly[k + 1]
            ex, ey = x1 - x0, y1 - y0
            norm = math.hypot(ex, ey)
            nx, ny = ey / norm, -ex / norm
            pa = [x * nx + y * ny for x, y in pa_all]
            pb = [x * nx + y * ny for x, y in pb_all]
            best = max(best, min(pb) - max(pa), min(pa) - max(pb))
    return best


def _outline(f: Foothold) -> list[tuple[float, float]]:
    """The sole's world corners (``Foothold.corners`` of the outline, anticlockwise), floats."""
    pts = (
        (SOLE_HEEL, -SOLE_HALF_WIDTH),
        (SOLE_TOE, -SOLE_HALF_WIDTH),
        (SOLE_TOE, SOLE_HALF_WIDTH),
        (SOLE_HEEL, SOLE_HALF_WIDTH),
    )
    return [f.to_world(px, py) for px, py in pts]


@lru_cache(maxsize=256)
def _feet_gap(r: Foothold, l: Foothold) -> float:
    """``_rect_gap`` of the two soles; kept for the pairs seen last: a re-planned sequence repeats
    most of the previous one's double-support stances."""
    return _rect_gap(_outline(r), _outline(l))


def _check_gap(feet: dict[str, Foothold], where: str) -> None:
    gap = _feet_gap(feet["r"], feet["l"])
    if gap < MIN_FOOT_GAP:
        raise WalkCommandError(
            f"{where}: the soles would be {gap:.3f} m apart (< {MIN_FOOT_GAP} m)"
        )
    # the right foot must stay on the right of the left foot, in the left foot's frame
    lf = feet["l"]
    c, s = math.cos(lf.yaw), math.sin(lf.yaw)
    dy = -s * (feet["r"].x - lf.x) + c * (feet["r"].y - lf.y)
    if dy >= 0.0:
        raise WalkCommandError(
            f"{where}: the feet would cross (right foot {dy:.3f} m left of the left foot)"
        )


def _rot(psi: float, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(psi), math.sin(psi)
    return (c * x - s * y, s * x + c * y)


def plan_landings(cmd: WalkCommand, initial_feet: dict[str, Foothold]) -> list[Landing]:
    """The n ordinary footholds of the walking-frame rule (module docstring) and the closing one."""
    r, l = initial_feet["r"], initial_feet["l"]
    ox, oy = (r.x + l.x) / 2.0, (r.y + l.y) / 2.0
    psi = math.atan2(math.sin(r.yaw) + math.sin(l.yaw), math.cos(r.yaw) + math.cos(l.yaw))
    w, s, theta = cmd.step_width, cmd.sideways, cmd.turn
    side = cmd.first_swing
    out: list[Landing] = []
    last: Foothold | None = None
    for _ in range(cmd.n_steps):
        dx, dy = _rot(psi + theta / 2.0, cmd.step_length, s)
        ox, oy, psi = ox + dx, oy + dy, psi + theta
        sigma = SIDE_SIGN[side]
        delta = s if sigma * s > 0.0 else 0.0
        px, py = _rot(psi, 0.0, sigma * w / 2.0 + delta)
        last = Foothold(ox + px, oy + py, psi)
        out.append(Landing(side, last, cmd.step_height))
        side = OTHER[side]
    assert last is not None
    cx, cy = last.to_world(0.0, SIDE_SIGN[side] * w)
    out.append(Landing(side, Foothold(cx, cy, last.yaw), cmd.step_height))
    return out


def default_initial_feet(width: float = 0.22) -> dict[str, Foothold]:
    """Both feet flat at (0, +-width/2), yaw 0: the robot's start."""
    return {"r": Foothold(0.0, -width / 2.0, 0.0), "l": Foothold(0.0, width / 2.0, 0.0)}


def plan_sequence(
    cmd: WalkCommand, initial_feet: dict[str, Foothold] | None = None, t0: float = 0.0
) -> StepSequence:
    """A walk command's whole step sequence from ``initial_feet`` (default: standing) at time t0."""
    feet = default_initial_feet() if initial_feet is None else initial_feet
    feet = {side_name(k, "initial_feet"): v for k, v in feet.items()}
    if set(feet) != set(SIDES):
        raise WalkCommandError(f"initial_feet: need both 'r' and 'l', got {sorted(feet)}")
    return StepSequence.from_landings(
        feet,
        plan_landings(cmd, feet),
        cmd.step_time,
        cmd.ds_fraction,
        cmd.start_time,
        cmd.stop_time,
        t0=t0,
    )


def walk_command_from_spec(walk) -> WalkCommand:
    """rt_core.world.scenario.WalkSpec -> planner WalkCommand."""
    return WalkCommand(
        n_steps=walk.steps,
        step_length=walk.step_length,
        step_width=walk.step_width,
        step_time=walk.step_time,
        ds_fraction=walk.double_support,
        turn=math.radians(walk.turn_per_step_deg),
        sideways=walk.sideways_step,
        step_height=walk.step_height,
    )
