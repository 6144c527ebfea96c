"""The per-step plan (``StepPlan``): what the controller tracks over one step, its sampling and
message form.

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

``to_msg()`` gives a map of plain Python types with schema version SCHEMA. Its form and bounds
(what a plan of this robot can carry: positions within 1e4 m, times within 1e7 s, CoM knots
within 10 m/s and 100 m/s^2, their spacing 0.1 ms-0.1 s, ...) are declared once, in
``rt_core.messages.plan``; ``from_msg`` validates against that declaration (MessageError naming
the field and the bound) and ``from_checked`` builds the plan, checking what spans fields
(ValueError naming them).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from rt_core.messages import plan as plan_schema
from rt_core.messages.plan import (  # noqa: F401 (the bounds of a plan, re-exported)
    COM_DT_RANGE,
    COM_HEIGHT_RANGE,
    KINDS,
    MAX_ANGLE,
    MAX_COEFFICIENT,
    MAX_COM_ACCELERATION,
    MAX_COM_SAMPLES,
    MAX_COM_VELOCITY,
    MAX_KNOTS,
    MAX_POSITION,
    MAX_SSTA_ENTRIES,
    MAX_SSTA_TEXT,
    MAX_SWING_ACCELERATION,
    MAX_SWING_RATE,
    MAX_TIME,
    MIN_SEGMENT,
    SSTA_DECISIONS,
    SSTA_STRATEGIES,
    STEP_HEIGHT_LIMIT,
)
from rt_core.walking.com_preview import CoMTrajectory
from rt_core.walking.quintic import PiecewiseQuintic
from rt_core.walking.step_sequence import SIDES, smoothstep5
from rt_core.walking.swing import COORDS, SwingTrajectory

SCHEMA = "lola.plan_step/1"  # the name rt_core.messages gives channel lola/plan/step
SUPPORT_NAMES = {"r": "right", "l": "left"}
#: side names on the bus (as in lola.plan_request): "right"/"left"
SIDE_NAMES = SUPPORT_NAMES
SIDE_OF_NAME = {"right": "r", "left": "l"}
SSTA_KEYS = ("step", "obstacle", "decision", "left", "right", "dy_m", "dz_m")
assert COORDS == plan_schema.COORDS, "the message's swing coordinates are the swing's"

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
    """One step's plan; see the module docstring. Built by ``WalkingPattern`` or ``from_msg``."""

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
        checked: bool = False,
        revision: int = 0,
        t_revision: float | None = None,
    ) -> None:
        """``ssta``: the SSTA decisions of this step (see the module docstring), checked like a
        message's unless ``checked`` (they come from a validated message)."""
        self.index, self.kind, self.stance, self.swing = index, kind, stance, swing
        #: 0; higher for a plan that replaces the queued, not yet started plan of the same step
        self.revision = int(revision)
        #: a revision equals the plan it replaces before this time (t_start unless the step had
        #: begun when it was revised: ``WalkingPattern.revise_step``); the controller takes it
        #: only before then
        self.t_revision = float(t_start if t_revision is None else t_revision)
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
        ssta = [] if ssta is None else ssta
        self.ssta = ssta if checked else check_ssta_entries(ssta)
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
        if not self.t_start <= self.t_revision <= max(self.t_start, self.t_touchdown):
            raise ValueError(
                f"t_revision: {self.t_revision} outside the step's "
                f"[t_start, t_touchdown] = [{self.t_start}, {self.t_touchdown}]"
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
        if self.revision:
            msg["revision"] = int(self.revision)
        if self.t_revision > self.t_start:
            msg["t_revision"] = float(self.t_revision)
        if swing is None:  # absent rather than None: rt_core.messages.encode drops None entries
            del msg["swing_traj"]
        return msg

    @classmethod
    def from_msg(cls, d: object) -> StepPlan:
        """Rebuild a plan from ``to_msg``'s map: validated against the declared schema
        (``rt_core.messages.plan``: MessageError naming the field and the bound), then built
        by ``from_checked`` (ValueError for what is inconsistent across fields)."""
        from rt_core import messages

        return messages.validate(d, messages.KEY_PLAN_STEP)

    @classmethod
    def from_checked(cls, m: Mapping[str, Any]) -> StepPlan:
        """The plan of a message validated against ``lola.plan_step/1`` (numbers in range,
        arrays as numpy arrays, absent optional fields None); the decoder registered for it."""
        traj = None
        if m["swing_traj"] is not None:
            curves = []
            for c in COORDS:
                q = m["swing_traj"][c]
                coef = q["coef"]
                # an adapted swing's 24 segments: checked as an array; a nominal one's 1-2: rows
                rows = coef if len(coef) > 8 else coef.tolist()
                try:
                    curves.append(
                        PiecewiseQuintic.from_parts(q["t"].tolist(), rows, q["end"].tolist())
                    )
                except ValueError as exc:
                    raise ValueError(f"swing_traj.{c}: {exc}") from None
            try:
                traj = SwingTrajectory(curves)
            except ValueError as exc:
                raise ValueError(f"swing_traj: {exc}") from None
        com = m["com"]
        zm = m["zmp_ref"]
        return cls(
            m["index"],
            m["kind"],
            SIDE_OF_NAME.get(m["stance"]),
            SIDE_OF_NAME.get(m["swing"]),
            m["t_start"],
            m["t_liftoff"],
            m["t_touchdown"],
            m["t_end"],
            {s: m["feet_start"][SIDE_NAMES[s]].tolist() for s in SIDES},
            {s: m["feet_end"][SIDE_NAMES[s]].tolist() for s in SIDES},
            m["step_height"],
            traj,
            CoMTrajectory(com["t0"], com["dt"], com["x"], com["y"], com["z"]),
            (float(zm["from"][0]), float(zm["from"][1])),
            (float(zm["to"][0]), float(zm["to"][1])),
            zm["t_blend_end"],
            _ssta_items(m["ssta"] or []),
            checked=True,
            revision=m.get("revision") or 0,
            t_revision=m.get("t_revision"),
        )


def check_ssta_entries(v: object) -> list[dict]:
    """Check the "ssta" list (module docstring) against its declaration; MessageError naming
    the item and field."""
    return _ssta_items(plan_schema.SSTA_LIST.check(v, "ssta"))


def _ssta_items(items: list[dict]) -> list[dict]:
    """Validated SSTA entries as the planner writes them: an absent "reason" left out."""
    return [{k: v for k, v in e.items() if v is not None} for e in items]


def _register() -> None:
    """Make rt_core.messages build the plans of validated lola/plan/step messages.

    A failure (the bus schemas renamed) is a warning, not an import error: the planner itself
    still works, and the message round-trip test shows the mismatch.
    """
    import warnings

    from rt_core import messages

    try:
        messages.register_decoder(SCHEMA, StepPlan.from_checked)
    except ValueError as exc:
        warnings.warn(
            f"rt_core.walking.step_plan: cannot register the {SCHEMA} decoder: {exc}",
            RuntimeWarning,
            stacklevel=2,
        )


_register()
