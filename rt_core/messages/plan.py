"""The body of ``lola.plan_step/1`` (a step plan) and the bounds of what a plan may carry.

The plan's owner is ``rt_core.walking.step_plan``: ``StepPlan.to_msg`` writes this form and the
decoder it registers (``register_decoder``) builds a ``StepPlan`` from the message validated
against ``PLAN_STEP``. The bounds are physical, far beyond any plan of this robot but small
enough that sampling a plan stays finite (a CoM knot of 1e308 sampled to an infinite
acceleration, a knot time of 1e308 overflowed).
"""

from __future__ import annotations

import numpy as np

from rt_core.messages.errors import MessageError
from rt_core.messages.spec import Field, Float, FloatArray, Int, ListOf, Str, Struct

#: revisions of one step's plan: far beyond the few a step's half-second window can hold
MAX_REVISION = 1000

KINDS = ("walk", "close", "stand")
SIDE_CHOICES = ("right", "left", "none")
#: the swing polynomials' coordinates (rt_core.walking.swing.COORDS)
COORDS = ("x", "y", "z", "roll", "pitch", "yaw")
MAX_COM_SAMPLES = 100_000  #: 200 s at 2 ms: anything longer is not one step
MAX_KNOTS = 64  #: knots of one swing polynomial
SSTA_DECISIONS = ("beside", "both_feet", "too_large")
SSTA_STRATEGIES = ("none", "sideways", "over")
MAX_SSTA_ENTRIES = 64
MAX_SSTA_TEXT = 1000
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
#: m, the plan's step height (its apex over the higher foothold; the sequence's range is 0-0.4 m)
STEP_HEIGHT_LIMIT = 10.0


def _within(limits: tuple[float, ...]) -> dict:
    """Bounds +-limits[k] on column k (FloatArray's per-column lo and hi)."""
    return {"lo": tuple(-v for v in limits), "hi": tuple(limits)}


_pose = FloatArray((6,), **_within((MAX_POSITION,) * 3 + (MAX_ANGLE,) * 3))
_feet = Struct(
    "feet_poses",
    {
        "right": Field(_pose, "m, rad", "x, y, z, roll, pitch, yaw of the right sole"),
        "left": Field(_pose, "m, rad", "x, y, z, roll, pitch, yaw of the left sole"),
    },
)


def _check_quintic(q: dict, where: str) -> None:
    t = q["t"]
    steps = np.diff(t)
    short = np.flatnonzero(~(steps >= MIN_SEGMENT))
    if short.size:
        i = int(short[0])
        raise MessageError(
            "out_of_range",
            f"{where}.t[{i + 1}]: knots must increase by >= {MIN_SEGMENT:g} s, "
            f"got {float(t[i])!r} then {float(t[i + 1])!r}",
        )
    if q["coef"].shape[0] != t.shape[0] - 1:
        raise MessageError(
            "wrong_size",
            f"{where}.coef: must have {t.shape[0] - 1} rows, one per segment, "
            f"got {q['coef'].shape[0]}",
        )


def _quintic(coord: str) -> Struct:
    value_limit = MAX_POSITION if coord in ("x", "y", "z") else MAX_ANGLE
    return Struct(
        "quintic",
        {
            "t": Field(
                FloatArray((None,), -MAX_TIME, MAX_TIME, max_len=MAX_KNOTS, min_len=2),
                "s",
                "knots, increasing by >= 0.1 ms",
            ),
            "coef": Field(
                FloatArray(
                    (None, 6), -MAX_COEFFICIENT, MAX_COEFFICIENT, max_len=MAX_KNOTS - 1, min_len=1
                ),
                "",
                "per segment c0..c5 of c0 + c1 s + ... + c5 s^5 in the segment's s in [0, 1]",
            ),
            "end": Field(
                FloatArray((3,), **_within((value_limit, MAX_SWING_RATE, MAX_SWING_ACCELERATION))),
                "",
                "value, rate, acceleration at the last knot",
            ),
        },
        post=_check_quintic,
        doc="a piecewise quintic, C2 at its knots",
    )


def _check_com(com: dict, where: str) -> None:
    prefix = f"{where}." if where else ""
    nx, ny = com["x"].shape[0], com["y"].shape[0]
    if nx != ny:
        raise MessageError("wrong_size", f"{prefix}y: has {ny} knot states, {prefix}x has {nx}")


_knots = FloatArray(
    (None, 3),
    **_within((MAX_POSITION, MAX_COM_VELOCITY, MAX_COM_ACCELERATION)),
    max_len=MAX_COM_SAMPLES,
    min_len=2,
)
_com = Struct(
    "com_knots",
    {
        "t0": Field(Float(-MAX_TIME, MAX_TIME), "s", "time of the first knot"),
        "dt": Field(Float(*COM_DT_RANGE), "s", "knot spacing"),
        "z": Field(Float(*COM_HEIGHT_RANGE), "m", "the CoM's constant height"),
        "x": Field(_knots, "m, m/s, m/s^2", "knot states (x, x', x'') every dt"),
        "y": Field(_knots, "m, m/s, m/s^2", "knot states (y, y', y'') every dt"),
    },
    post=_check_com,
    doc="CoM knots, interpolated by quintic Hermite segments",
)

_zmp = Struct(
    "zmp_blend",
    {
        "from": Field(
            FloatArray((2,), -MAX_POSITION, MAX_POSITION), "m", "ZMP reference at t_start"
        ),
        "to": Field(FloatArray((2,), -MAX_POSITION, MAX_POSITION), "m", "ZMP reference after"),
        "t_blend_end": Field(Float(-MAX_TIME, MAX_TIME), "s", "end of the smoothstep blend"),
    },
)

_time = Float(-MAX_TIME, MAX_TIME)
_strategy = Str(choices=SSTA_STRATEGIES)
SSTA_DECISION = Struct(
    "ssta_decision",
    {
        "step": Field(Int(0), "1", "the step the decision is for"),
        "obstacle": Field(Str(MAX_SSTA_TEXT), doc="the obstacle's id"),
        "decision": Field(Str(choices=SSTA_DECISIONS)),
        "left": Field(_strategy, doc="the left foot's strategy"),
        "right": Field(_strategy, doc="the right foot's strategy"),
        "dy_m": Field(Float(-MAX_POSITION, MAX_POSITION), "m", "sideways shift"),
        "dz_m": Field(Float(-MAX_POSITION, MAX_POSITION), "m", "raised height"),
        "reason": Field(Str(MAX_SSTA_TEXT, allow_empty=True), doc="why", required=False),
    },
)
SSTA_LIST = ListOf(SSTA_DECISION, MAX_SSTA_ENTRIES)

#: the plan's fields after the envelope, in the order StepPlan.to_msg writes them
PLAN_STEP_FIELDS: dict[str, Field] = {
    "index": Field(Int(0), "1", "the step's index in the walk"),
    "revision": Field(
        Int(0, MAX_REVISION),
        "1",
        "0, or higher for a plan that replaces the last plan of the same step (the obstacles "
        "changed): before its step starts, or from t_revision on; absent: 0",
        required=False,
    ),
    "t_revision": Field(
        _time,
        "s",
        "a revision equals the plan it replaces before this time: set when the step had begun "
        "(its swing foot turns to the new landing from then on); absent: t_start",
        required=False,
    ),
    "kind": Field(Str(choices=KINDS), doc="a step, the closing step or the standing phase"),
    "stance": Field(Str(choices=SIDE_CHOICES), doc="the supporting foot; none when standing"),
    "swing": Field(Str(choices=SIDE_CHOICES), doc="the swinging foot; none when standing"),
    "t_start": Field(_time, "s", "start of the step (double support begins)"),
    "t_liftoff": Field(_time, "s", "lift-off of the swing foot"),
    "t_touchdown": Field(_time, "s", "touchdown of the swing foot"),
    "t_end": Field(_time, "s", "end of the step"),
    "feet_start": Field(_feet, doc="sole poses at t_start"),
    "feet_end": Field(_feet, doc="sole poses at t_end (the stance foot does not move)"),
    "step_height": Field(Float(0.0, STEP_HEIGHT_LIMIT), "m", "apex over the higher foothold"),
    "swing_traj": Field(
        Struct("swing_traj", {c: Field(_quintic(c)) for c in COORDS}),
        doc="the swing foot's piecewise quintic per coordinate; absent when standing",
        required=False,
    ),
    "com": Field(_com, doc="the CoM reference"),
    "zmp_ref": Field(_zmp, doc="the ZMP reference: a smoothstep from `from` to `to`"),
    "ssta": Field(
        SSTA_LIST, doc="the SSTA decisions that shaped this step (may be absent)", required=False
    ),
}
