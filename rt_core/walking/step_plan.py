"""The per-step plan (``StepPlan``): everything the controller tracks over one step, its sampling
and message form.

Content of one step over [t_start, t_end]:
- timing: double support [t_start, t_liftoff], single support [t_liftoff, t_touchdown]
  (t_touchdown = t_end), or the final standing phase (kind 'stand', no swing, double support);
- the feet: both feet's poses at the start and at the end (the stance foot does not move; the
  swing foot goes from its old to its new foothold), the swing foot's 6 piecewise quintics
  (message field "swing_traj", absent for the standing phase);
- the CoM: knot states (x, x', x'') and (y, y', y'') every dt (2 ms) from the preview controller,
  interpolated exactly (quintic Hermite between knots, see ``CoMTrajectory``), z constant;
- the ZMP reference: a smoothstep blend from ``zmp_from`` at t_start to ``zmp_to`` at
  t_zmp_blend_end, then constant;
- the SSTA decisions that shaped this step (message field "ssta", a list, empty when none; an
  optional field of version 1, so plans without it still decode): per item
  {"step": int, "obstacle": str, "decision": "beside|both_feet|too_large",
   "left": "none|sideways|over", "right": "none|sideways|over", "dy_m": float, "dz_m": float}
  and optionally "reason": str (``planner.ssta``).

``sample(t)`` gives the controller's ``TaskReference`` at time t; times outside the step are
clamped to it (the end states are held). Feet rates are the time derivatives of the 6 task
coordinates (x, y, z, roll, pitch, yaw): Euler-angle rates, not angular velocities.

``to_msg()`` gives a map of plain Python types with schema version SCHEMA; ``from_msg`` checks
types, shapes, sizes, finiteness, ranges (what a plan of this robot can carry: positions within
1e4 m, times within 1e7 s, CoM knots within 10 m/s and 100 m/s^2, its spacing 0.1 ms-0.1 s, ...:
the MAX_* constants) and consistency and raises ValueError naming the field (MessageError
"out_of_range" for a range).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from rt_core.messages import MessageError
from rt_core.walking.com_preview import CoMTrajectory
from rt_core.walking.quintic import PiecewiseQuintic
from rt_core.walking.step_sequence import SIDES, smoothstep5
from rt_core.walking.swing import COORDS, SwingTrajectory

SCHEMA = "lola.plan_step/1"  # the name rt_core.messages gives channel lola/plan/step
KINDS = ("walk", "close", "stand")
SUPPORT_NAMES = {"r": "right", "l": "left"}
#: side names on the bus (as in lola.plan_request): "right"/"left"
SIDE_NAMES = SUPPORT_NAMES
SIDE_OF_NAME = {"right": "r", "left": "l"}
MAX_COM_SAMPLES = 100_000  # 200 s at 2 ms: anything longer is not one step
MAX_KNOTS = 64
SSTA_DECISIONS = ("beside", "both_feet", "too_large")
SSTA_STRATEGIES = ("none", "sideways", "over")
SSTA_KEYS = ("step", "obstacle", "decision", "left", "right", "dy_m", "dz_m")
MAX_SSTA_ENTRIES = 64
MAX_SSTA_TEXT = 1000
# -- what a decoded plan may carry (``from_msg``; beyond it: MessageError "out_of_range").
# Physically meaningful bounds, far beyond any plan of this robot but small enough that sampling a
# plan stays finite (a CoM knot of 1e308 sampled to an infinite acceleration, a knot time of 1e308
# overflowed):
#: m, |coordinate| of a foot, the CoM, the ZMP (the scenario's positions are within 1e4 m too)
MAX_POSITION = 1.0e4
#: rad, |roll|, |pitch|, |yaw| of a foot (the yaw adds up over a turning walk)
MAX_ANGLE = 1.0e4
#: s, |time| of any instant of a plan: ten times the longest run a scenario may ask for (1e6 s)
MAX_TIME = 1.0e7
#: m/s and m/s^2, |velocity| and |acceleration| of a CoM knot (a walking CoM: below 1 m/s, 10 m/s^2)
MAX_COM_VELOCITY, MAX_COM_ACCELERATION = 10.0, 100.0
#: m, the CoM's height
COM_HEIGHT_RANGE = (0.05, 10.0)
#: s, the CoM knots' spacing (the planner's: 2 ms)
COM_DT_RANGE = (1.0e-4, 0.1)
#: s, the shortest segment of a swing polynomial (the planner's support points are >= 10 ms apart)
MIN_SEGMENT = 1.0e-4
#: m/s and m/s^2, |velocity| and |acceleration| of a swing's end state (the planner's: 0)
MAX_SWING_RATE, MAX_SWING_ACCELERATION = 100.0, 1.0e4
#: |coefficient| of a swing segment in its local s in [0, 1] (c0 a position, c1..c5 what the
#: segment moves by): with segments >= MIN_SEGMENT long its velocity and acceleration stay finite
MAX_COEFFICIENT = 1.0e4
#: m, the plan's step height (its apex over the higher foothold: step_sequence.STEP_HEIGHT_RANGE is
#: 0-0.4)
STEP_HEIGHT_LIMIT = 10.0

Vec6 = list[float]


@dataclass
class TaskReference:
    """The reference at one instant (SI units, world frame).

    com_pos, com_vel, com_acc (3,); r_foot, l_foot (6,) = (x, y, z, roll, pitch, yaw) of each TCP
    and r_foot_rate, l_foot_rate (6,) their time derivatives; support 'double' | 'right' | 'left';
    zmp_ref (2,) the ZMP reference (x, y) on the floor.
    """

    t: float
    com_pos: np.ndarray
    com_vel: np.ndarray
    com_acc: np.ndarray
    r_foot: np.ndarray
    r_foot_rate: np.ndarray
    l_foot: np.ndarray
    l_foot_rate: np.ndarray
    support: str
    zmp_ref: np.ndarray

    def foot(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(pose6, rate6) of foot 'r' or 'l'."""
        if side == "r":
            return self.r_foot, self.r_foot_rate
        if side == "l":
            return self.l_foot, self.l_foot_rate
        raise ValueError(f"foot: side must be 'r' or 'l', got {side!r}")


_ZERO6 = (0.0,) * 6


class StepPlan:
    """One step's plan (module docstring); built by ``WalkingPattern`` or ``from_msg``."""

    def __init__(
        self,
        index: int,
        kind: str,
        stance: str | None,
        swing: str | None,
        t_start: float,
        t_liftoff: float,
        t_touchdown: float,
        t_end: float,
        feet_start: Mapping[str, Vec6],
        feet_end: Mapping[str, Vec6],
        step_height: float,
        swing_traj: SwingTrajectory | None,
        com: CoMTrajectory,
        zmp_from: tuple[float, float],
        zmp_to: tuple[float, float],
        t_zmp_blend_end: float,
        ssta: list[dict] | None = None,
    ) -> None:
        """``ssta``: this step's SSTA decisions (module docstring), checked like a message's."""
        self.index, self.kind, self.stance, self.swing = index, kind, stance, swing
        self.t_start, self.t_liftoff, self.t_touchdown, self.t_end = (
            t_start,
            t_liftoff,
            t_touchdown,
            t_end,
        )
        self.feet_start = {s: tuple(float(v) for v in feet_start[s]) for s in SIDES}
        self.feet_end = {s: tuple(float(v) for v in feet_end[s]) for s in SIDES}
        self.step_height = step_height
        self.swing_traj = swing_traj
        self.com = com
        self.zmp_from = (float(zmp_from[0]), float(zmp_from[1]))
        self.zmp_to = (float(zmp_to[0]), float(zmp_to[1]))
        self.t_zmp_blend_end = t_zmp_blend_end
        self.ssta = check_ssta_entries([] if ssta is None else ssta)
        self._check()

    # -- consistency ----------------------------------------------------------------------------
    def _check(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind: must be one of {KINDS}, got {self.kind!r}")
        if not (self.t_start <= self.t_liftoff <= self.t_touchdown <= self.t_end):
            raise ValueError(
                f"t_start..t_end: need t_start <= t_liftoff <= t_touchdown <= t_end, got "
                f"{self.t_start}, {self.t_liftoff}, {self.t_touchdown}, {self.t_end}"
            )
        if not self.t_start <= self.t_zmp_blend_end <= self.t_end:
            raise ValueError(
                f"zmp_ref.t_blend_end: {self.t_zmp_blend_end} "
                f"outside the step [{self.t_start}, {self.t_end}]"
            )
        if self.kind == "stand":
            if self.stance is not None or self.swing is not None or self.swing_traj is not None:
                raise ValueError(
                    "stance/swing: a 'stand' plan has no stance, swing or swing trajectory"
                )
        else:
            if self.stance not in SIDES or self.swing not in SIDES or self.stance == self.swing:
                raise ValueError(
                    f"stance/swing: need one 'r' and one 'l', got {self.stance!r}, {self.swing!r}"
                )
            if self.swing_traj is None:
                raise ValueError("swing_traj: a stepping plan needs a swing trajectory")
            tr = self.swing_traj
            if (
                abs(tr.t_liftoff - self.t_liftoff) > 1e-9
                or abs(tr.t_touchdown - self.t_touchdown) > 1e-9
            ):
                raise ValueError("swing_traj: its span differs from [t_liftoff, t_touchdown]")
            for which, pose, ref in (
                ("start", tr.start_pose(), self.feet_start[self.swing]),
                ("end", tr.end_pose(), self.feet_end[self.swing]),
            ):
                if max(abs(a - b) for a, b in zip(pose, ref)) > 1e-9:
                    raise ValueError(
                        f"swing_traj: its {which} pose differs from feet_{which}[{self.swing!r}]"
                    )
        fixed = SIDES if self.kind == "stand" else (self.stance,)
        for s in fixed:
            if max(abs(a - b) for a, b in zip(self.feet_start[s], self.feet_end[s])) > 1e-12:
                raise ValueError(
                    f"feet_end[{s!r}]: a supporting foot must not move during the step"
                )
        if abs(self.com.t0 - self.t_start) > 1e-9 or abs(self.com.t_end - self.t_end) > 1e-6:
            raise ValueError(
                f"com: spans [{self.com.t0}, {self.com.t_end}], "
                f"not the step [{self.t_start}, {self.t_end}]"
            )

    # -- queries --------------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    def support_at(self, t: float) -> str:
        """'double', 'right' or 'left' at time t (single support on [t_liftoff, t_touchdown))."""
        if self.swing is None or t < self.t_liftoff or t >= self.t_touchdown:
            return "double"
        return SUPPORT_NAMES[self.stance]

    def zmp_ref_at(self, t: float) -> tuple[float, float]:
        """``smoothstep5`` blend from zmp_from to zmp_to over [t_start, t_zmp_blend_end]."""
        span = self.t_zmp_blend_end - self.t_start
        b = 1.0 if span <= 0.0 else smoothstep5((t - self.t_start) / span)
        (x0, y0), (x1, y1) = self.zmp_from, self.zmp_to
        return x0 + b * (x1 - x0), y0 + b * (y1 - y0)

    def com_end_state(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """((x, x', x''), (y, y', y'')) at t_end: the next plan's initial state."""
        return self.com.end_state()

    def feet_at(self, t: float) -> dict[str, tuple[list[float], list[float]]]:
        """Per side (pose6, rate6) at time t."""
        out: dict[str, tuple[list[float], list[float]]] = {}
        for s in SIDES:
            if s == self.swing:
                out[s] = self.swing_traj.eval(min(max(t, self.t_start), self.t_end))  # type: ignore[union-attr]
            else:
                out[s] = (list(self.feet_start[s]), list(_ZERO6))
        return out

    def sample(self, t: float) -> TaskReference:
        """The task reference at time t (clamped to [t_start, t_end])."""
        t = min(max(t, self.t_start), self.t_end)
        (x, xd, xdd), (y, yd, ydd) = self.com.eval(t)
        z = self.com.z
        feet = self.feet_at(t)
        (rp, rv), (lp, lv) = feet["r"], feet["l"]
        return TaskReference(
            t,
            np.array((x, y, z)),
            np.array((xd, yd, 0.0)),
            np.array((xdd, ydd, 0.0)),
            np.array(rp),
            np.array(rv),
            np.array(lp),
            np.array(lv),
            self.support_at(t),
            np.array(self.zmp_ref_at(t)),
        )

    # -- message form ---------------------------------------------------------------------------
    def to_msg(self, stamp: float | None = None) -> dict[str, Any]:
        """Plain-type map (str, int, float, lists, None) with the schema version.

        ``stamp`` is the envelope's "t" (the group's clock at sending); default t_start.
        Sides are spelled "right"/"left" (and "none"), as elsewhere on the bus.
        """
        swing = None
        if self.swing_traj is not None:
            swing = {
                c: {"t": list(q.t), "coef": [list(r) for r in q.coef], "end": list(q.end_state)}
                for c, q in zip(COORDS, self.swing_traj.curves)
            }
        msg = {
            "schema": SCHEMA,
            "t": float(self.t_start if stamp is None else stamp),
            "index": int(self.index),
            "kind": self.kind,
            "stance": SIDE_NAMES.get(self.stance, "none"),
            "swing": SIDE_NAMES.get(self.swing, "none"),
            "t_start": float(self.t_start),
            "t_liftoff": float(self.t_liftoff),
            "t_touchdown": float(self.t_touchdown),
            "t_end": float(self.t_end),
            "feet_start": {SIDE_NAMES[s]: list(self.feet_start[s]) for s in SIDES},
            "feet_end": {SIDE_NAMES[s]: list(self.feet_end[s]) for s in SIDES},
            "step_height": float(self.step_height),
            "swing_traj": swing,
            "com": {
                "t0": float(self.com.t0),
                "dt": float(self.com.dt),
                "z": float(self.com.z),
                "x": self.com.x.tolist(),
                "y": self.com.y.tolist(),
            },
            "zmp_ref": {
                "from": list(self.zmp_from),
                "to": list(self.zmp_to),
                "t_blend_end": float(self.t_zmp_blend_end),
            },
            "ssta": [dict(e) for e in self.ssta],
        }
        if swing is None:  # absent rather than None: rt_core.messages.encode drops None entries
            del msg["swing_traj"]
        return msg

    @classmethod
    def from_msg(cls, d: object) -> StepPlan:
        """Rebuild a plan from ``to_msg``'s map; ValueError naming the offending field, and for a
        number beyond what a plan of this robot carries (MAX_POSITION, MAX_TIME, ... above)
        MessageError "out_of_range" (a ValueError too)."""
        m = _map(d, "plan", _TOP_KEYS, optional=("swing_traj", "ssta"))
        if m["schema"] != SCHEMA:
            raise ValueError(f"schema: expected {SCHEMA!r}, got {m['schema']!r}")
        _float(m["t"], "t")
        index = _int(m["index"], "index")
        kind = _choice(m["kind"], "kind", KINDS)
        stance = SIDE_OF_NAME.get(_choice(m["stance"], "stance", ("right", "left", "none")))
        swing = SIDE_OF_NAME.get(_choice(m["swing"], "swing", ("right", "left", "none")))
        times = {
            k: _bounded(_float(m[k], k), k, -MAX_TIME, MAX_TIME)
            for k in ("t_start", "t_liftoff", "t_touchdown", "t_end")
        }
        feet = {}
        for key in ("feet_start", "feet_end"):
            fm = _map(m[key], key, ("right", "left"))
            feet[key] = {
                s: _pose_bounded(
                    _floats(fm[SIDE_NAMES[s]], f"{key}.{SIDE_NAMES[s]}", 6),
                    f"{key}.{SIDE_NAMES[s]}",
                )
                for s in SIDES
            }
        step_height = _bounded(
            _float(m["step_height"], "step_height"), "step_height", 0.0, STEP_HEIGHT_LIMIT
        )
        traj = None
        if m.get("swing_traj") is not None:
            sm = _map(m["swing_traj"], "swing_traj", COORDS)
            curves = []
            for c in COORDS:
                name = f"swing_traj.{c}"
                cm = _map(sm[c], name, ("t", "coef", "end"))
                t = _floats(cm["t"], f"{name}.t", None, min_len=2, max_len=MAX_KNOTS)
                for i, tk in enumerate(t):
                    _bounded(tk, f"{name}.t[{i}]", -MAX_TIME, MAX_TIME)
                for i, (a, b) in enumerate(zip(t, t[1:])):
                    if not b - a >= MIN_SEGMENT:
                        raise MessageError(
                            "out_of_range",
                            f"{name}.t[{i + 1}]: knots must increase by >= {MIN_SEGMENT:g} s, "
                            f"got {a!r} then {b!r}",
                        )
                coef_raw = cm["coef"]
                if not isinstance(coef_raw, list) or len(coef_raw) != len(t) - 1:
                    raise ValueError(
                        f"{name}.coef: must be a list of {len(t) - 1} rows, one per segment"
                    )
                # an adapted swing's 24 segments: numpy; a nominal one's 1-2: plain Python
                if len(coef_raw) > 8:
                    coef = _float_rows(coef_raw, f"{name}.coef", 6)
                    _rows_bounded(coef, f"{name}.coef", MAX_COEFFICIENT)
                else:
                    coef = [_floats(r, f"{name}.coef[{i}]", 6) for i, r in enumerate(coef_raw)]
                    for i, row in enumerate(coef):
                        for j, v in enumerate(row):
                            _bounded(v, f"{name}.coef[{i}][{j}]", -MAX_COEFFICIENT, MAX_COEFFICIENT)
                end = _floats(cm["end"], f"{name}.end", 3)
                bound = MAX_POSITION if c in ("x", "y", "z") else MAX_ANGLE
                for j, (what, lim) in enumerate(
                    (
                        ("value", bound),
                        ("rate", MAX_SWING_RATE),
                        ("acceleration", MAX_SWING_ACCELERATION),
                    )
                ):
                    _bounded(end[j], f"{name}.end[{j}] ({what})", -lim, lim)
                try:
                    curves.append(PiecewiseQuintic.from_parts(t, coef, end))
                except ValueError as exc:
                    raise ValueError(f"{name}: {exc}") from None
            try:
                traj = SwingTrajectory(curves)
            except ValueError as exc:
                raise ValueError(f"swing_traj: {exc}") from None
        cm = _map(m["com"], "com", ("t0", "dt", "z", "x", "y"))
        t0, dt, z = _float(cm["t0"], "com.t0"), _float(cm["dt"], "com.dt"), _float(cm["z"], "com.z")
        _bounded(t0, "com.t0", -MAX_TIME, MAX_TIME)
        if dt <= 0.0:
            raise ValueError(f"com.dt: must be > 0, got {dt}")
        _bounded(dt, "com.dt", *COM_DT_RANGE)
        _bounded(z, "com.z", *COM_HEIGHT_RANGE)
        axes = {}
        for ax in ("x", "y"):
            rows = cm[ax]
            if not isinstance(rows, list) or not 2 <= len(rows) <= MAX_COM_SAMPLES:
                raise ValueError(f"com.{ax}: must be a list of 2..{MAX_COM_SAMPLES} knot states")
            axes[ax] = _float_rows(rows, f"com.{ax}", 3)
            _knots_bounded(axes[ax], f"com.{ax}")
        if len(axes["x"]) != len(axes["y"]):
            raise ValueError(f"com.y: has {len(axes['y'])} knot states, com.x has {len(axes['x'])}")
        zm = _map(m["zmp_ref"], "zmp_ref", ("from", "to", "t_blend_end"))
        zmp_from = [
            _bounded(v, f"zmp_ref.from[{i}]", -MAX_POSITION, MAX_POSITION)
            for i, v in enumerate(_floats(zm["from"], "zmp_ref.from", 2))
        ]
        zmp_to = [
            _bounded(v, f"zmp_ref.to[{i}]", -MAX_POSITION, MAX_POSITION)
            for i, v in enumerate(_floats(zm["to"], "zmp_ref.to", 2))
        ]
        t_blend = _bounded(
            _float(zm["t_blend_end"], "zmp_ref.t_blend_end"),
            "zmp_ref.t_blend_end",
            -MAX_TIME,
            MAX_TIME,
        )
        com = CoMTrajectory(t0, dt, axes["x"], axes["y"], z)
        ssta = check_ssta_entries(m.get("ssta") if m.get("ssta") is not None else [])
        return cls(
            index,
            kind,
            stance,
            swing,
            times["t_start"],
            times["t_liftoff"],
            times["t_touchdown"],
            times["t_end"],
            feet["feet_start"],
            feet["feet_end"],
            step_height,
            traj,
            com,
            (zmp_from[0], zmp_from[1]),
            (zmp_to[0], zmp_to[1]),
            t_blend,
            ssta,
        )


_TOP_KEYS = (
    "schema",
    "t",
    "index",
    "kind",
    "stance",
    "swing",
    "t_start",
    "t_liftoff",
    "t_touchdown",
    "t_end",
    "feet_start",
    "feet_end",
    "step_height",
    "swing_traj",
    "com",
    "zmp_ref",
    "ssta",
)


def check_ssta_entries(v: object) -> list[dict]:
    """Check the "ssta" list (module docstring); ValueError naming the item and field."""
    if not isinstance(v, list):
        raise ValueError(f"ssta: must be a list of decisions, got {type(v).__name__}")
    if len(v) > MAX_SSTA_ENTRIES:
        raise ValueError(f"ssta: at most {MAX_SSTA_ENTRIES} decisions per step, got {len(v)}")
    out = []
    for i, e in enumerate(v):
        name = f"ssta[{i}]"
        m = _map(e, name, SSTA_KEYS + ("reason",), optional=("reason",))
        item = {
            "step": _int(m["step"], f"{name}.step"),
            "obstacle": _text(m["obstacle"], f"{name}.obstacle"),
            "decision": _choice(m["decision"], f"{name}.decision", SSTA_DECISIONS),
            "left": _choice(m["left"], f"{name}.left", SSTA_STRATEGIES),
            "right": _choice(m["right"], f"{name}.right", SSTA_STRATEGIES),
            "dy_m": _bounded(
                _float(m["dy_m"], f"{name}.dy_m"), f"{name}.dy_m", -MAX_POSITION, MAX_POSITION
            ),
            "dz_m": _bounded(
                _float(m["dz_m"], f"{name}.dz_m"), f"{name}.dz_m", -MAX_POSITION, MAX_POSITION
            ),
        }
        if "reason" in m:
            item["reason"] = _text(m["reason"], f"{name}.reason", allow_empty=True)
        out.append(item)
    return out


def _text(v: object, name: str, allow_empty: bool = False) -> str:
    if not isinstance(v, str) or (not v and not allow_empty):
        raise ValueError(
            f"{name}: must be a{'' if allow_empty else ' non-empty'} string, got {v!r}"
        )
    if len(v) > MAX_SSTA_TEXT:
        raise ValueError(f"{name}: at most {MAX_SSTA_TEXT} characters, got {len(v)}")
    return v


def _map(
    d: object, name: str, keys: tuple[str, ...], optional: tuple[str, ...] = ()
) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise ValueError(f"{name}: must be a map, got {type(d).__name__}")
    missing = [k for k in keys if k not in d and k not in optional]
    if missing:
        raise ValueError(f"{name}: missing field(s) {', '.join(missing)}")
    extra = [str(k) for k in d if k not in keys]
    if extra:
        raise ValueError(f"{name}: unknown field(s) {', '.join(extra)}")
    return d


def _float(v: object, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{name}: must be a number, got {type(v).__name__}")
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name}: must be finite, got {f}")
    return f


def _bounded(v: float, name: str, lo: float, hi: float) -> float:
    """v if lo <= v <= hi, else MessageError "out_of_range" naming the field."""
    if not lo <= v <= hi:
        raise MessageError("out_of_range", f"{name}: must be in [{lo:g}, {hi:g}], got {v!r}")
    return v


def _pose_bounded(pose: list[float], name: str) -> list[float]:
    """A foot pose (x, y, z, roll, pitch, yaw) within MAX_POSITION and MAX_ANGLE."""
    for i, v in enumerate(pose):
        lim = MAX_POSITION if i < 3 else MAX_ANGLE
        _bounded(v, f"{name}[{i}]", -lim, lim)
    return pose


_KNOT_LIMITS = np.array([MAX_POSITION, MAX_COM_VELOCITY, MAX_COM_ACCELERATION])


def _knots_bounded(states: np.ndarray, name: str) -> None:
    """CoM knot states (n, 3) of position, velocity, acceleration within their bounds."""
    out = np.abs(states) > _KNOT_LIMITS
    if out.any():
        i, col = (int(v) for v in np.argwhere(out)[0])
        what, lim = ("position", "velocity", "acceleration")[col], float(_KNOT_LIMITS[col])
        raise MessageError(
            "out_of_range",
            f"{name}[{i}][{col}] ({what}): must be in [{-lim:g}, {lim:g}], "
            f"got {float(states[i, col])!r}",
        )


def _int(v: object, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"{name}: must be an integer, got {type(v).__name__}")
    if v < 0:
        raise ValueError(f"{name}: must be >= 0, got {v}")
    return v


def _choice(v: object, name: str, allowed: tuple[str, ...]) -> str:
    if not isinstance(v, str) or v not in allowed:
        raise ValueError(f"{name}: must be one of {allowed}, got {v!r}")
    return v


def _floats(
    v: object, name: str, length: int | None, min_len: int = 0, max_len: int | None = None
) -> list[float]:
    if not isinstance(v, list):
        raise ValueError(f"{name}: must be a list of numbers, got {type(v).__name__}")
    if length is not None and len(v) != length:
        raise ValueError(f"{name}: must have {length} entries, got {len(v)}")
    if len(v) < min_len:
        raise ValueError(f"{name}: must have at least {min_len} entries, got {len(v)}")
    if max_len is not None and len(v) > max_len:
        raise ValueError(f"{name}: must have at most {max_len} entries, got {len(v)}")
    return [_float(x, f"{name}[{i}]") for i, x in enumerate(v)]


def _float_rows(rows: list, name: str, width: int) -> np.ndarray:
    """A list of ``width``-number lists as an (n, width) array, validated like ``_floats`` per row.

    The common case (every entry an int or float, all finite) is checked with numpy in one go:
    the CoM knots of a plan are 1,500 numbers and the plan is decoded next to a 2 ms loop (the
    entries' types are collected by ``map(type, ...)``, not tested one by one in Python: bools and
    strings, which numpy would take as numbers, go to the per-row check). Any other input falls
    back to the per-row check, which names the offending entry.
    """
    try:
        if set(map(type, chain.from_iterable(rows))) <= _NUMBER_TYPES:
            arr = np.array(rows, dtype=float)
            if arr.shape == (len(rows), width) and bool(np.isfinite(arr).all()):
                return arr
    except (TypeError, ValueError, OverflowError):
        pass
    return np.array([_floats(r, f"{name}[{i}]", width) for i, r in enumerate(rows)])


def _rows_bounded(arr: np.ndarray, name: str, lim: float) -> None:
    """Every entry of the (n, w) array within +-lim, or MessageError "out_of_range" on the first."""
    bad = np.argwhere(np.abs(arr) > lim)
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise MessageError(
            "out_of_range",
            f"{name}[{i}][{j}]: must be in [{-lim:g}, {lim:g}], got {float(arr[i, j])!r}",
        )


_NUMBER_TYPES = {int, float}


def _register() -> None:
    """Make rt_core.messages validate lola/plan/step payloads with StepPlan.from_msg.

    A failure (the bus schemas renamed) is a warning, not an import error: the planner itself
    still works, and the message round-trip test shows the mismatch.
    """
    import warnings

    from rt_core import messages

    try:
        messages.register_decoder(SCHEMA, StepPlan.from_msg)
    except ValueError as exc:
        warnings.warn(
            f"rt_core.walking.step_plan: cannot register the {SCHEMA} decoder: {exc}",
            RuntimeWarning,
            stacklevel=2,
        )


_register()
