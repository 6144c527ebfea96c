"""The message schemas of the group's channels, declared once as data (``SCHEMAS``).

Every message is a map with ``"schema": "lola.<name>/<version>"`` and ``"t"`` (the envelope);
``Schema.body`` declares the rest with the field types of ``rt_core.messages.spec``. The
validators (``rt_core.messages.codec``, with ``rt_core.messages.fast``), the JSON Schema the
recorder writes to MCAP and the field tables of docs/channels.md (``rt_core.messages.docs``)
all follow from this declaration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rt_core.messages.errors import REASONS, MessageError, _short
from rt_core.messages.keys import (
    _PROCESS_RE,
    KEY_EVENTS,
    KEY_OBSTACLE_CHANGES,
    KEY_OBSTACLES,
    KEY_PLAN_REQUEST,
    KEY_PLAN_STATS,
    KEY_PLAN_STEP,
    KEY_POSE_ESTIMATE,
    KEY_RUN_INFO,
    KEY_START,
    KEY_STOP,
    KEY_TELEMETRY,
    KEY_TRUTH,
    KEY_WALK,
    KEY_WORLD_OBJECTS,
)
from rt_core.messages.limits import (
    MAX_BATCH,
    MAX_BYTES,
    MAX_CONTACTS,
    MAX_COORD,
    MAX_DETAIL_LEN,
    MAX_ID_LEN,
    MAX_OBJECTS,
    MAX_OBSTACLES,
    MAX_PARTS,
    MAX_SEQ,
    MAX_STAGES,
    MIN_DISTANCE,
    NO_DISTANCE,
)
from rt_core.messages.plan import PLAN_STEP_FIELDS
from rt_core.messages.spec import (
    Bool,
    Field,
    Float,
    FloatArray,
    Int,
    IntArray,
    ListOf,
    MapOf,
    Str,
    Struct,
)
from rt_core.model.obstacle_motion import MAX_OBSTACLE_SPEED

_coord = FloatArray((3,), -MAX_COORD, MAX_COORD)
_time = Float(-1.0e10, 1.0e10)
_ident = Str(MAX_ID_LEN)
_process = Str(MAX_ID_LEN)
_distance = Float(MIN_DISTANCE, NO_DISTANCE)
_CORE_POINTS = {"point": 1, "line": 2, "triangle": 3}
_SIZE_LEN = {"box": 3, "prism": 3, "cylinder": 2, "sphere": 1}


def _check_part(part: dict, where: str) -> None:
    k = _CORE_POINTS[part["type"]]
    if part["points"].shape[0] != k:
        raise MessageError(
            "wrong_size",
            f"{where}.points: a {part['type']} SSV needs {k} points, got {part['points'].shape[0]}",
        )


_part = Struct(
    "ssv_part",
    {
        "type": Field(Str(choices=tuple(_CORE_POINTS)), doc="the SSV's core"),
        "points": Field(
            FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=3, min_len=1),
            "m",
            "core points, world frame: 1, 2 or 3 by type",
        ),
        "radius": Field(Float(0.0, 100.0), "m", "radius of the swept sphere"),
    },
    post=_check_part,
    doc="one swept-sphere volume: a point, line or triangle swept by a sphere",
)


def _unique_ids(items: list[dict], where: str, list_name: str) -> None:
    seen: set[str] = set()
    for i, it in enumerate(items):
        if it["id"] in seen:
            raise MessageError(
                "duplicate_id", f"{where}{list_name}[{i}].id: {it['id']!r} appears twice"
            )
        seen.add(it["id"])


def _check_object(obj: dict, where: str) -> None:
    n = _SIZE_LEN[obj["shape"]]
    if obj["size"].shape[0] != n:
        raise MessageError(
            "wrong_size",
            f"{where}.size: a {obj['shape']} has {n} sizes, got {obj['size'].shape[0]}",
        )


_object = Struct(
    "world_object",
    {
        "id": Field(_ident, doc="unique name of the object"),
        "shape": Field(Str(choices=tuple(_SIZE_LEN))),
        "size": Field(
            FloatArray((None,), 0.0, 100.0, lo_open=True, max_len=3, min_len=1),
            "m",
            "box: depth x, width y, height z; prism: depth, base width, height; "
            "cylinder: radius, height; sphere: radius",
        ),
        "position": Field(_coord, "m", "centre of the footprint on the floor, world frame"),
        "yaw": Field(Float(-100.0, 100.0), "rad", "rotation about world z"),
        "velocity": Field(
            FloatArray((3,), -100.0, 100.0), "m/s", "constant velocity", required=False
        ),
        "ssv": Field(
            ListOf(_part, MAX_PARTS, 1),
            doc="hand-made SSV approximation for perception",
            required=False,
        ),
    },
    post=_check_object,
)

_pose = Struct(
    "pose",
    {
        "pos": Field(_coord, "m", "position, world frame"),
        "quat": Field(
            FloatArray((4,), -1.0 - 1e-6, 1.0 + 1e-6),
            "1",
            "orientation quaternion w, x, y, z (unit norm)",
        ),
    },
    post=lambda p, where: _check_unit(p["quat"], f"{where}.quat"),
)


def _check_unit(q: np.ndarray, where: str) -> None:
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-3:
        raise MessageError(
            "out_of_range", f"{where}: a quaternion must have unit norm, got norm {n:.6g}"
        )


#: telemetry fields that a controller may add for the report's plots (one entry per cycle)
_OPTIONAL_PER_CYCLE = (
    "obstacles",
    "support",
    "com_ref",
    "com_est",
    "zmp_ref",
    "zmp_meas",
    "r_ref",
    "l_ref",
    "r_est",
    "l_est",
    "q",
    "qd",
    "q_cmd",
    "qd_cmd",
    "base_pos_est",
    "base_quat_est",
)
#: joints per row of the joint fields (rt_core.model.robot_model.ACTUATED_JOINTS)
N_JOINTS = 24


def _per_cycle_pose(msg: dict, where: str) -> None:
    n = msg["t_cycle"].shape[0]
    prefix = f"{where}." if where else ""
    for name in ("base_pos_est", "base_quat_est"):
        if msg[name].shape[0] != n:
            raise MessageError(
                "wrong_size", f"{prefix}{name}: one entry per cycle ({n}), got {msg[name].shape[0]}"
            )


def _per_cycle(msg: dict, where: str) -> None:
    n = msg["cycle"].shape[0]
    prefix = f"{where}." if where else ""
    for name in (
        "t_cycle",
        "wake_latency",
        "w0_F",
        "w1_F",
        "e_F",
        "d_obstacle",
        "d_self",
        "active_pairs",
    ) + _OPTIONAL_PER_CYCLE:
        if msg[name] is None:
            continue
        if msg[name].shape[0] != n:
            raise MessageError(
                "wrong_size", f"{prefix}{name}: one entry per cycle ({n}), got {msg[name].shape[0]}"
            )
    for stage, arr in msg["compute"].items():
        if arr.shape[0] != n:
            raise MessageError(
                "wrong_size",
                f"{prefix}compute.{stage}: one entry per cycle ({n}), got {arr.shape[0]}",
            )


def _same_rows(names: tuple[str, ...]) -> Callable[[dict, str], None]:
    def check(msg: dict, where: str) -> None:
        n = msg[names[0]].shape[0]
        prefix = f"{where}." if where else ""
        for name in names[1:]:
            if msg[name].shape[0] != n:
                raise MessageError(
                    "wrong_size",
                    f"{prefix}{name}: one row per sample ({n}), got {msg[name].shape[0]}",
                )

    return check


_truth_samples = Struct(
    "truth_samples",
    {
        "t": Field(FloatArray((None,), -1.0e10, 1.0e10, max_len=MAX_BATCH), "s", "simulation time"),
        "base_pos": Field(
            FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
            "m",
            "true base (torso) position, world",
        ),
        "base_quat": Field(
            FloatArray((None, 4), -1.0, 1.0, max_len=MAX_BATCH),
            "1",
            "true base orientation, quaternion w, x, y, z",
        ),
        "q": Field(
            FloatArray((None, N_JOINTS), -100.0, 100.0, max_len=MAX_BATCH),
            "rad",
            "true joint angles, actuated joints in the model's order",
        ),
        "qd": Field(
            FloatArray((None, N_JOINTS), -1000.0, 1000.0, max_len=MAX_BATCH),
            "rad/s",
            "true joint rates",
        ),
        "tau": Field(
            FloatArray((None, N_JOINTS), -1.0e5, 1.0e5, max_len=MAX_BATCH),
            "N m",
            "joint torques of the servos",
        ),
    },
    _same_rows(("t", "base_pos", "base_quat", "q", "qd", "tau")),
    "One row per simulated control cycle.",
)


def _check_walk(msg: dict, where: str) -> None:
    if not msg["stop"]:
        for name in ("steps", "step_length", "step_time"):
            if msg[name] is None:
                raise MessageError(
                    "missing_field", f"{name}: required by walk_cmd unless stop is true"
                )


def _envelope(
    name: str,
    fields: dict[str, Field],
    post: Callable[[dict, str], None] | None = None,
    doc: str = "",
) -> Struct:
    head = {
        "schema": Field(Str(64), doc=f"'lola.{name}/<version>'"),
        "t": Field(_time, "s", "time of the content on the group clock"),
    }
    return Struct(name, head | fields, post, doc)


@dataclass(frozen=True)
class Schema:
    """One message schema: its name, version, channel, byte limit and body."""

    name: str
    version: int
    key: str  # the channel; a trailing '*' stands for one chunk (the process name)
    body: Struct
    publishers: str
    subscribers: str
    doc: str
    #: the module that registers a decoder building the message's object from the validated
    #: message (``register_decoder``); None: the validated message (a dict) is the result
    owner: str | None = None

    @property
    def id(self) -> str:
        return f"lola.{self.name}/{self.version}"

    @property
    def max_bytes(self) -> int:
        return MAX_BYTES[self.name]


def _ids_post(list_name: str) -> Callable[[dict, str], None]:
    return lambda msg, where: _unique_ids(msg[list_name], f"{where}." if where else "", list_name)


_seq = Int(0, MAX_SEQ)
_obstacle = Struct(
    "obstacle",
    {
        "id": Field(_ident, doc="unique name of the obstacle"),
        "parts": Field(ListOf(_part, MAX_PARTS, 1), doc="its SSV approximation"),
        "velocity": Field(
            FloatArray((3,), -MAX_OBSTACLE_SPEED, MAX_OBSTACLE_SPEED),
            "m/s",
            "in the parts' frame: they move rigidly at it, at time t they are the parts moved by "
            "velocity (t - stamp); absent: the obstacle stands still",
            required=False,
        ),
        "stamp": Field(_time, "s", "when the geometry was sensed; age = t - stamp"),
    },
)


def _check_changes(msg: dict, where: str) -> None:
    """seq > base; ids unique in each list, and no id both removed and given."""
    prefix = f"{where}." if where else ""
    if msg["seq"] <= msg["base"]:
        raise MessageError(
            "bad_value", f"{prefix}seq: must be greater than base ({msg['base']}), got {msg['seq']}"
        )
    _unique_ids(msg["obstacles"], prefix, "obstacles")
    gone: set[str] = set()
    for i, oid in enumerate(msg["removed"]):
        if oid in gone:
            raise MessageError("duplicate_id", f"{prefix}removed[{i}]: {oid!r} appears twice")
        gone.add(oid)
    for i, it in enumerate(msg["obstacles"]):
        if it["id"] in gone:
            raise MessageError(
                "duplicate_id",
                f"{prefix}obstacles[{i}].id: {it['id']!r} is removed by the same message",
            )


SCHEMAS: dict[str, Schema] = {
    s.id: s
    for s in [
        Schema(
            "world_objects",
            1,
            KEY_WORLD_OBJECTS,
            _envelope(
                "world_objects",
                {
                    "source": Field(_process, doc="who publishes the snapshot: scenario, cli, ..."),
                    "objects": Field(
                        ListOf(_object, MAX_OBJECTS),
                        doc="every real object of this source now in the world",
                    ),
                },
                _ids_post("objects"),
            ),
            "perception (scenario timeline and run-time objects)",
            "simhost",
            "Snapshot of the true geometry of the real objects of one source. Idempotent: the "
            "newest snapshot of a source replaces that source's previous one.",
        ),
        Schema(
            "obstacles",
            1,
            KEY_OBSTACLES,
            _envelope(
                "obstacles",
                {
                    "source": Field(
                        _process, doc="who publishes the snapshot: perception, cli, ..."
                    ),
                    "seq": Field(
                        _seq,
                        "1",
                        "the source's sequence number of this message, counted over its "
                        "snapshots and its lola/env/obstacles/changes; absent: a source that "
                        "sends no changes",
                        required=False,
                    ),
                    "obstacles": Field(
                        ListOf(_obstacle, MAX_OBSTACLES),
                        doc="every obstacle of this source",
                    ),
                },
                _ids_post("obstacles"),
            ),
            "perception (also SSV-only obstacles added with lola obstacle)",
            "controller, planner",
            "Snapshot of all obstacles of one source as SSVs, in the world frame. Idempotent: the "
            "newest snapshot of a source replaces that source's previous one. The world frame is "
            'the one the controller\'s estimate is in: with perception.frame = "odometry" the '
            "perception process maps its obstacles into the robot's estimate of it (as a sensor "
            "on the robot would see them; docs/perception.md, Frame); another source's points "
            "are taken as they come.",
        ),
        Schema(
            "obstacle_changes",
            1,
            KEY_OBSTACLE_CHANGES,
            _envelope(
                "obstacle_changes",
                {
                    "source": Field(_process, doc="who publishes the changes: perception, ..."),
                    "seq": Field(_seq, "1", "the source's sequence number of this message"),
                    "base": Field(
                        _seq,
                        "1",
                        "the seq of the source's message (snapshot or changes) these changes "
                        "apply to: its previous one; less than seq",
                    ),
                    "removed": Field(
                        ListOf(_ident, MAX_OBSTACLES),
                        doc="ids of the obstacles that left the source's set",
                    ),
                    "obstacles": Field(
                        ListOf(_obstacle, MAX_OBSTACLES),
                        doc="the obstacles added or changed (moved, re-sensed): each replaces "
                        "the source's obstacle of its id, or joins the set",
                    ),
                },
                _check_changes,
            ),
            "perception",
            "controller, planner",
            "Changes of one source's obstacle set since its message base: the set after them is "
            "the set at base without the removed ids, with the given obstacles put in. A receiver "
            "applies them only to the set it holds at base (docs/channels.md, 'Changes of "
            "obstacle sets'); the source's snapshots on lola/env/obstacles carry the same seq.",
        ),
        Schema(
            "walk_cmd",
            1,
            KEY_WALK,
            _envelope(
                "walk_cmd",
                {
                    "steps": Field(Int(0, 10_000), "1", "number of steps to walk", required=False),
                    "step_length": Field(
                        Float(-2.0, 2.0), "m", "forward length of each step", required=False
                    ),
                    "step_width": Field(
                        Float(0.0, 2.0, lo_open=True),
                        "m",
                        "lateral distance of the feet; absent: the planner's default",
                        required=False,
                    ),
                    "step_time": Field(
                        Float(0.0, 60.0, lo_open=True), "s", "duration of one step", required=False
                    ),
                    "turn": Field(
                        Float(-math.pi, math.pi),
                        "rad",
                        "yaw change per step; absent: 0",
                        required=False,
                    ),
                    "sideways": Field(
                        Float(-2.0, 2.0),
                        "m",
                        "lateral displacement per step; absent: 0",
                        required=False,
                    ),
                    "stop": Field(
                        Bool(),
                        doc="stop at the next possible step: the other fields may be absent",
                        required=False,
                    ),
                },
                _check_walk,
            ),
            "launcher (scenario), user",
            "planner",
            "High-level walking command. steps, step_length and step_time are required unless "
            "stop is true.",
        ),
        Schema(
            "plan_request",
            1,
            KEY_PLAN_REQUEST,
            _envelope(
                "plan_request",
                {
                    "step_index": Field(
                        Int(0, 10_000_000),
                        "1",
                        "index of the step to plan (the one starting at the boundary)",
                    ),
                    "t_boundary": Field(_time, "s", "time of the upcoming step boundary"),
                    "swing": Field(
                        Str(choices=("left", "right")),
                        doc="the foot that swings in the requested step",
                    ),
                    "com": Field(
                        Struct(
                            "com_state",
                            {
                                "pos": Field(_coord, "m", "centre of mass, world frame"),
                                "vel": Field(FloatArray((3,), -100.0, 100.0), "m/s"),
                                "acc": Field(FloatArray((3,), -1000.0, 1000.0), "m/s^2"),
                            },
                        ),
                        doc="CoM state expected at the boundary",
                    ),
                    "feet": Field(
                        Struct("feet", {"left": Field(_pose), "right": Field(_pose)}),
                        doc="sole poses at the boundary",
                    ),
                },
            ),
            "controller",
            "planner",
            "The controller's state at the upcoming step boundary, to plan the next step from.",
        ),
        Schema(
            "plan_step",
            1,
            KEY_PLAN_STEP,
            _envelope("plan_step", PLAN_STEP_FIELDS),
            "planner",
            "controller",
            "The next step: footholds, swing polynomials, CoM reference, SSTA decisions. Written "
            "by rt_core.walking.step_plan.StepPlan.to_msg; the decoder StepPlan.from_checked "
            "(registered with register_decoder) builds the plan from the validated message and "
            "checks what spans fields (times in order, the swing's ends at the footholds, the "
            "stance foot still): reason invalid. The byte limit holds about 19,000 CoM knots, a "
            "step of 38 s at 2 ms.",
            owner="rt_core.walking.step_plan",
        ),
        Schema(
            "telemetry",
            1,
            KEY_TELEMETRY,
            _envelope(
                "telemetry",
                {
                    "cycle": Field(IntArray(0, 2**62, MAX_BATCH), "1", "controller cycle index"),
                    "t_cycle": Field(
                        FloatArray((None,), -1.0e10, 1.0e10, max_len=MAX_BATCH),
                        "s",
                        "nominal start of the cycle",
                    ),
                    "wake_latency": Field(
                        FloatArray((None,), -1.0, 60.0, max_len=MAX_BATCH),
                        "s",
                        "actual wake-up minus nominal start",
                    ),
                    "compute": Field(
                        MapOf(FloatArray((None,), 0.0, 60.0, max_len=MAX_BATCH), MAX_STAGES),
                        "s",
                        "compute time of each named stage (e.g. sense, rca, ik, total) per cycle",
                    ),
                    "w0_F": Field(
                        FloatArray((None, 6), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m, rad",
                        "ideal swing-foot reference x, y, z, rx, ry, rz",
                    ),
                    "w1_F": Field(
                        FloatArray((None, 6), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m, rad",
                        "modified swing-foot reference (after RCA)",
                    ),
                    "e_F": Field(
                        FloatArray((None, 6), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m, rad",
                        "w1_F - w0_F",
                    ),
                    "d_obstacle": Field(
                        FloatArray((None,), MIN_DISTANCE, NO_DISTANCE, max_len=MAX_BATCH),
                        "m",
                        f"smallest robot-obstacle SSV distance; {NO_DISTANCE:g} when there is "
                        "no obstacle",
                    ),
                    "d_self": Field(
                        FloatArray((None,), MIN_DISTANCE, NO_DISTANCE, max_len=MAX_BATCH),
                        "m",
                        "smallest self-collision pair distance",
                    ),
                    "active_pairs": Field(
                        IntArray(0, 1_000_000, MAX_BATCH),
                        "1",
                        "pairs closer than their activation distance",
                    ),
                    "obstacles": Field(
                        IntArray(0, 1_000_000, MAX_BATCH),
                        "1",
                        "obstacles in the controller's set: the union over sources",
                        required=False,
                    ),
                    "support": Field(
                        IntArray(0, 2, MAX_BATCH),
                        "1",
                        "planned support: 0 double, 1 right, 2 left",
                        required=False,
                    ),
                    "com_ref": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "CoM reference (after the stabilizer)",
                        required=False,
                    ),
                    "com_est": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "estimated CoM",
                        required=False,
                    ),
                    "zmp_ref": Field(
                        FloatArray((None, 2), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "ZMP reference of the plan",
                        required=False,
                    ),
                    "zmp_meas": Field(
                        FloatArray((None, 2), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "ZMP measured by the foot F/T sensors",
                        required=False,
                    ),
                    "r_ref": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "ideal right sole position (plan)",
                        required=False,
                    ),
                    "l_ref": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "ideal left sole position (plan)",
                        required=False,
                    ),
                    "r_est": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "measured (estimated) right sole position",
                        required=False,
                    ),
                    "l_est": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "measured (estimated) left sole position",
                        required=False,
                    ),
                    "q": Field(
                        FloatArray((None, N_JOINTS), -100.0, 100.0, max_len=MAX_BATCH),
                        "rad",
                        "measured joint angles (the sensors the cycle read), actuated joints in "
                        "the model's order",
                        required=False,
                    ),
                    "qd": Field(
                        FloatArray((None, N_JOINTS), -1000.0, 1000.0, max_len=MAX_BATCH),
                        "rad/s",
                        "measured joint rates",
                        required=False,
                    ),
                    "q_cmd": Field(
                        FloatArray((None, N_JOINTS), -100.0, 100.0, max_len=MAX_BATCH),
                        "rad",
                        "commanded joint angles (what the cycle wrote to the bus)",
                        required=False,
                    ),
                    "qd_cmd": Field(
                        FloatArray((None, N_JOINTS), -1000.0, 1000.0, max_len=MAX_BATCH),
                        "rad/s",
                        "commanded joint rates",
                        required=False,
                    ),
                    "base_pos_est": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "estimated base (torso) position, world",
                        required=False,
                    ),
                    "base_quat_est": Field(
                        FloatArray((None, 4), -1.0, 1.0, max_len=MAX_BATCH),
                        "1",
                        "estimated base orientation, quaternion w, x, y, z",
                        required=False,
                    ),
                },
                _per_cycle,
            ),
            "controller",
            "recorder",
            "Per-cycle controller records, batched: every array has one entry per cycle.",
        ),
        Schema(
            "pose_estimate",
            1,
            KEY_POSE_ESTIMATE,
            _envelope(
                "pose_estimate",
                {
                    "t_cycle": Field(
                        FloatArray((None,), -1.0e10, 1.0e10, max_len=MAX_BATCH),
                        "s",
                        "nominal start of the cycle",
                    ),
                    "base_pos_est": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "estimated base (torso) position, world",
                    ),
                    "base_quat_est": Field(
                        FloatArray((None, 4), -1.0, 1.0, max_len=MAX_BATCH),
                        "1",
                        "estimated base orientation, quaternion w, x, y, z",
                    ),
                },
                _per_cycle_pose,
            ),
            "controller",
            "perception",
            "The base pose the controller estimated in each cycle of a telemetry batch, published "
            "with it: what perception's odometry frame pairs with the true pose "
            "(docs/perception.md, Frame), a few kB instead of the whole telemetry.",
        ),
        Schema(
            "sim_truth",
            1,
            KEY_TRUTH,
            _envelope(
                "sim_truth",
                {
                    "base": Field(_pose, doc="true pose of the robot's base (pelvis free joint)"),
                    "contacts": Field(
                        ListOf(
                            Struct(
                                "contact",
                                {
                                    "a": Field(_ident, doc="body name"),
                                    "b": Field(_ident, doc="body name or obstacle id"),
                                    "kind": Field(Str(choices=("self", "obstacle", "floor"))),
                                    "dist": Field(
                                        _distance,
                                        "m",
                                        "smallest signed distance of the pair's contact "
                                        "points (negative: penetration)",
                                        required=False,
                                    ),
                                },
                            ),
                            MAX_CONTACTS,
                        ),
                        doc="body pairs in contact now, one entry per pair",
                    ),
                    "clearance": Field(
                        _distance,
                        "m",
                        f"true smallest robot-obstacle distance; {NO_DISTANCE:g} when none is "
                        "in range",
                    ),
                    "fell": Field(Bool(), doc="the robot has fallen (latched)"),
                    "samples": Field(
                        _truth_samples,
                        doc="the true state of every cycle since the previous message",
                        required=False,
                    ),
                },
            ),
            "simhost",
            "recorder",
            "Ground truth of the simulation.",
        ),
        Schema(
            "sim_event",
            1,
            KEY_EVENTS,
            _envelope(
                "sim_event",
                {
                    "kind": Field(Str(choices=("touchdown", "contact", "fall"))),
                    "side": Field(
                        Str(choices=("left", "right")), doc="touchdown: which foot", required=False
                    ),
                    "position": Field(
                        _coord, "m", "touchdown: the true sole position", required=False
                    ),
                    "yaw": Field(
                        Float(-10.0, 10.0), "rad", "touchdown: the true sole yaw", required=False
                    ),
                    "stance_position": Field(
                        _coord,
                        "m",
                        "touchdown: the other (stance) sole's true position at the same instant",
                        required=False,
                    ),
                    "a": Field(_ident, doc="contact: first body", required=False),
                    "b": Field(_ident, doc="contact: second body or obstacle id", required=False),
                    "contact": Field(
                        Str(choices=("self", "robot_obstacle")),
                        doc="contact: its kind",
                        required=False,
                    ),
                },
            ),
            "simhost",
            "recorder",
            "Ground-truth events: a touchdown (onset of a sole's floor contact after a swing), the "
            "onset of a self or robot-obstacle contact, a fall. t is the time of the event.",
        ),
        Schema(
            "plan_stats",
            1,
            KEY_PLAN_STATS,
            _envelope(
                "plan_stats",
                {
                    "step_index": Field(Int(0, 10_000_000), "1", "the planned step"),
                    "plan_time": Field(Float(0.0, 60.0), "s", "computation time of the plan"),
                    "latency": Field(
                        Float(0.0, 60.0), "s", "from the request (its t) to the plan's publication"
                    ),
                    "late": Field(Bool(), doc="arrived after the budget (10 control cycles)"),
                },
            ),
            "planner",
            "recorder",
            "Timing of one step plan.",
        ),
        Schema(
            "run_info",
            1,
            KEY_RUN_INFO,
            _envelope(
                "run_info",
                {
                    "scenario": Field(Str(256), doc="scenario name"),
                    "mode": Field(Str(choices=("lockstep", "realtime"))),
                    "rca": Field(Bool(), doc="reactive collision avoidance on"),
                    "ssta": Field(Bool(), doc="step-sequence trajectory adaption on"),
                    "steps_planned": Field(
                        Int(0, 10_000_000), "1", "steps of the walk (swings), closing step included"
                    ),
                    "duration": Field(Float(0.0, 1.0e6), "s", "planned run length"),
                    "machine": Field(
                        Str(1024, allow_empty=True), doc="CPU model and cores", required=False
                    ),
                },
            ),
            "launcher",
            "recorder, report",
            "What was run; written once at the start.",
        ),
        Schema(
            "start",
            1,
            KEY_START,
            _envelope(
                "start",
                {
                    "t0_wall": Field(
                        Float(0.0, 1.0e11), "s", "wall-clock time (Unix epoch) of group time 0"
                    ),
                    "mode": Field(Str(choices=("lockstep", "realtime"))),
                    "duration": Field(Float(0.0, 1.0e6, lo_open=True), "s", "planned run length"),
                },
            ),
            "launcher",
            "every process, outside clients",
            "Start of the run: every process counts group time from t0_wall. Repeated by the "
            "launcher until every process reports running, then once a second while the group "
            "runs (a client that joins late learns t0 from it); idempotent.",
        ),
        Schema(
            "stop",
            1,
            KEY_STOP,
            _envelope(
                "stop",
                {
                    "reason": Field(
                        Str(MAX_DETAIL_LEN, allow_empty=True), doc="why the group stops"
                    ),
                },
            ),
            "launcher",
            "every process",
            "Stop now: finish the current cycle, report stopped, exit.",
        ),
        Schema(
            "heartbeat",
            1,
            "lola/sys/heartbeat/*",
            _envelope(
                "heartbeat",
                {
                    "process": Field(_process, doc="the sender; equals the last key chunk"),
                    "pid": Field(Int(0, 2**31), doc="operating-system process id"),
                    "seq": Field(Int(0, 2**62), "1", "heartbeat counter"),
                },
            ),
            "every process",
            "launcher",
            "Alive signal, about once a second.",
        ),
        Schema(
            "status",
            1,
            "lola/sys/status/*",
            _envelope(
                "status",
                {
                    "process": Field(_process),
                    "state": Field(
                        Str(
                            choices=(
                                "starting",
                                "ready",
                                "running",
                                "stopping",
                                "stopped",
                                "failed",
                            )
                        )
                    ),
                    "detail": Field(
                        Str(MAX_DETAIL_LEN, allow_empty=True),
                        doc="free text, e.g. the error of a failure",
                        required=False,
                    ),
                    "rejected": Field(
                        MapOf(MapOf(Int(0, 2**62), len(REASONS)), 64, 256),
                        "1",
                        "cumulative rejected inputs: channel -> reason -> count",
                        required=False,
                    ),
                },
            ),
            "every process",
            "launcher, recorder",
            "Life-cycle state changes, and the final counts of rejected input.",
        ),
        Schema(
            "rejected",
            1,
            "lola/sys/rejected/*",
            _envelope(
                "rejected",
                {
                    "process": Field(_process, doc="the process that rejected the input"),
                    "channel": Field(Str(256), doc="the key the input arrived on"),
                    "reason": Field(Str(choices=tuple(REASONS))),
                    "detail": Field(
                        Str(MAX_DETAIL_LEN, allow_empty=True), doc="the field and value"
                    ),
                    "total": Field(
                        Int(0, 2**62), "1", "the process's rejections so far, this one included"
                    ),
                },
            ),
            "every process (rate-limited)",
            "recorder",
            "One rejected input message.",
        ),
    ]
}

#: the version each schema name is written with now
CURRENT: dict[str, int] = {}
for _s in SCHEMAS.values():
    CURRENT[_s.name] = max(CURRENT.get(_s.name, 0), _s.version)
_NAMES = {s.name for s in SCHEMAS.values()}
_EXACT_KEYS = {s.key: s.name for s in SCHEMAS.values() if not s.key.endswith("*")}
_PREFIX_KEYS = {s.key[:-1]: s.name for s in SCHEMAS.values() if s.key.endswith("*")}


def schema_for_key(key: str) -> Schema:
    """The current schema of the channel ``key``; MessageError(unknown_channel) if it is none."""
    name = _EXACT_KEYS.get(key)
    if name is None:
        for prefix, n in _PREFIX_KEYS.items():
            if key.startswith(prefix) and _PROCESS_RE.fullmatch(key[len(prefix) :]):
                name = n
                break
    if name is None:
        raise MessageError(
            "unknown_channel",
            f"{_short(key)} is not a channel of the group",
            channel=str(key)[:256],
        )
    return SCHEMAS[f"lola.{name}/{CURRENT[name]}"]


def max_bytes_for_key(key: str) -> int:
    """The byte limit of one payload on channel ``key``."""
    return schema_for_key(key).max_bytes
