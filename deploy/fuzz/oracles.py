"""What counts as wrongly accepted: checks of a decoded value, written apart from the validators.

A decoder that returns a value has accepted its input; these functions say what is wrong with
that value (text) or None. They check what the group's channels and processes need, finite
numbers, bounded shapes, the key's schema and process, unit quaternions, unique ids, radii, a
plan's samples finite, independently of the validators they check, so that a validator's bug
is not repeated here. ``HOOK_ERRORS`` is what a registered decoder may raise: anything else
is a crash that ``messages.validate``'s safety net hid.
"""

from __future__ import annotations

import math
import re
from typing import Any

import msgpack
import numpy as np

from rt_core import messages as msgs

INF = float("inf")

#: what a registered decoder (``messages.register_decoder``) may raise for bad input, as its
#: docstring says; anything else, wrapped by ``messages.validate`` as reason ``invalid``, is a
#: crash of that decoder that the messages module's safety net hid ("masked")
HOOK_ERRORS = ("MessageError", "ValueError", "TypeError", "KeyError")


#: the channel of each schema name, written out here again (not read from messages.SCHEMAS) so that
#: the acceptance check does not trust the code it checks
KEY_OF = {
    "world_objects": "lola/world/objects",
    "obstacles": "lola/env/obstacles",
    "obstacle_changes": "lola/env/obstacles/changes",
    "walk_cmd": "lola/cmd/walk",
    "plan_request": "lola/plan/request",
    "plan_step": "lola/plan/step",
    "telemetry": "lola/ctrl/telemetry",
    "sim_truth": "lola/sim/truth",
    "sim_event": "lola/sim/events",
    "plan_stats": "lola/plan/stats",
    "run_info": "lola/run/info",
    "start": "lola/sys/start",
    "stop": "lola/sys/stop",
}
_SYS_RE = re.compile(r"lola/sys/(heartbeat|status|rejected)/([a-z0-9_\-]{1,64})")


def _schema_name_for_key(key: str) -> tuple[str | None, str | None]:
    """(schema name, process) the key carries, or (None, None) for no channel of the group."""
    for name, k in KEY_OF.items():
        if key == k:
            return name, None
    m = _SYS_RE.fullmatch(key)
    if m:
        return m.group(1), m.group(2)
    return None, None


def _generic_problems(v: Any, where: str = "", depth: int = 0) -> str | None:
    """Any non-finite float, oversized array/list/string or non-plain type in a decoded value."""
    if depth > 12:
        return f"{where}: nested deeper than any schema"
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, float):
        return None if math.isfinite(v) else f"{where}: {v!r} accepted"
    if isinstance(v, int):
        return None if -(2**63) <= v < 2**64 else f"{where}: integer {v} beyond 64 bits"
    if isinstance(v, str):
        return None if len(v) <= 65_536 else f"{where}: string of {len(v)} characters"
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in "fiu":
            return f"{where}: array of {v.dtype}"
        if any(d > 100_000 for d in v.shape) or v.ndim > 2:
            return f"{where}: array of shape {v.shape}"
        if v.dtype.kind == "f" and not np.isfinite(v).all():
            return f"{where}: non-finite entry accepted"
        return None
    if isinstance(v, (list, tuple)):
        if len(v) > 100_000:
            return f"{where}: list of {len(v)}"
        for i, x in enumerate(v):
            p = _generic_problems(x, f"{where}[{i}]", depth + 1)
            if p:
                return p
        return None
    if isinstance(v, dict):
        for k, x in v.items():
            if not isinstance(k, str):
                return f"{where}: key {k!r} is not a string"
            p = _generic_problems(x, f"{where}.{k}", depth + 1)
            if p:
                return p
        return None
    return f"{where}: a {type(v).__name__} in a decoded message"


def _part_problem(
    p: dict, where: str, radius_lo_open: bool = False, coord: float = 1e4, r_max: float = 100.0
) -> str | None:
    k = {"point": 1, "line": 2, "triangle": 3}.get(p.get("type"))
    pts = np.asarray(p.get("points"))
    if k is None or pts.shape != (k, 3):
        return f"{where}: a {p.get('type')!r} part with points of shape {pts.shape}"
    if not np.isfinite(pts).all() or np.abs(pts).max() > coord:
        return f"{where}: points {pts.tolist()} beyond +-{coord:g} m"
    r = p.get("radius")
    if not (
        isinstance(r, float)
        and math.isfinite(r)
        and (r > 0 if radius_lo_open else r >= 0)
        and r <= r_max
    ):
        return f"{where}: radius {r!r}"
    return None


def _unit(q: Any) -> bool:
    q = np.asarray(q, dtype=float)
    return q.shape == (4,) and abs(float(np.sqrt((q * q).sum())) - 1.0) <= 1e-3


def _plan_problem(plan: Any) -> str | None:
    """Independent checks of a decoded StepPlan: finite, ordered times; bounded arrays; sides."""
    times = (plan.t_start, plan.t_liftoff, plan.t_touchdown, plan.t_end)
    if not all(isinstance(t, float) and math.isfinite(t) for t in times):
        return f"plan times {times}"
    if not times[0] <= times[1] <= times[2] <= times[3]:
        return f"plan times out of order {times}"
    if not (isinstance(plan.index, int) and plan.index >= 0):
        return f"plan index {plan.index!r}"
    if plan.kind not in ("walk", "close", "stand"):
        return f"plan kind {plan.kind!r}"
    com = plan.com
    for ax in (com.x, com.y):
        if (
            ax.ndim != 2
            or ax.shape[1] != 3
            or not 2 <= ax.shape[0] <= 100_000
            or not np.isfinite(ax).all()
        ):
            return f"com knots of shape {ax.shape}"
    if not (math.isfinite(com.dt) and com.dt > 0 and math.isfinite(com.z)):
        return f"com dt {com.dt}, z {com.z}"
    for feet in (plan.feet_start, plan.feet_end):
        for side in ("r", "l"):
            if len(feet[side]) != 6 or not all(math.isfinite(v) for v in feet[side]):
                return f"feet {feet}"
    if plan.kind != "stand" and plan.swing_traj is None:
        return "a stepping plan without a swing trajectory"
    if len(plan.ssta) > 64:
        return f"{len(plan.ssta)} ssta entries"
    # what the controller does with a plan: sample it; every reference must be finite
    for t in (times[0], times[1], 0.5 * (times[1] + times[2]), times[3]):
        ref = plan.sample(t)
        for name in (
            "com_pos",
            "com_vel",
            "com_acc",
            "r_foot",
            "l_foot",
            "r_foot_rate",
            "l_foot_rate",
            "zmp_ref",
        ):
            if not np.isfinite(getattr(ref, name)).all():
                return f"sample({t}).{name} = {getattr(ref, name).tolist()}"
    return _generic_problems(plan.ssta, "ssta")


def message_problem(out: Any, key: str) -> str | None:
    """What is wrong with a message that ``messages.decode`` accepted on ``key`` (None: nothing)."""
    name, process = _schema_name_for_key(key)
    if name is None:
        return f"accepted on {key!r}, which is no channel of the group"
    if name == "plan_step":
        if type(out).__name__ != "StepPlan":
            return f"plan decoded to a {type(out).__name__}"
        return _plan_problem(out)
    if not isinstance(out, dict):
        return f"decoded to a {type(out).__name__}"
    if out.get("schema") != f"lola.{name}/1":
        return f"schema {out.get('schema')!r} accepted on {key}"
    if process is not None and out.get("process") != process:
        return f"process {out.get('process')!r} accepted on {key}"
    if not (isinstance(out.get("t"), float) and abs(out["t"]) <= 1e10):
        return f"t {out.get('t')!r}"
    p = _generic_problems(out)
    if p:
        return p
    if name in ("obstacles", "obstacle_changes"):
        obs = out["obstacles"]
        if len(obs) > 10_000 or len({o["id"] for o in obs}) != len(obs):
            return f"{len(obs)} obstacles, ids not unique or too many"
        seq = out.get("seq")
        if seq is not None and not (isinstance(seq, int) and 0 <= seq <= 2**62):
            return f"seq {seq!r}"
        if name == "obstacle_changes":
            gone = out["removed"]
            if not (isinstance(out["base"], int) and 0 <= out["base"] < seq):
                return (
                    f"base {out['base']!r} with seq {seq!r}: a change must build on an earlier one"
                )
            if len(gone) > 10_000 or len(set(gone)) != len(gone):
                return f"{len(gone)} removed ids, not unique or too many"
            if not all(isinstance(r, str) and 1 <= len(r) <= 64 for r in gone):
                return "a removed id that is no id"
            if set(gone) & {o["id"] for o in obs}:
                return "an id both removed and given"
        for i, o in enumerate(obs):
            if not 1 <= len(o["parts"]) <= 64:
                return f"obstacles[{i}]: {len(o['parts'])} parts"
            for j, part in enumerate(o["parts"]):
                q = _part_problem(part, f"obstacles[{i}].parts[{j}]")
                if q:
                    return q
    elif name == "world_objects":
        objs = out["objects"]
        if len(objs) > 10_000 or len({o["id"] for o in objs}) != len(objs):
            return "object ids not unique or too many"
        for i, o in enumerate(objs):
            size = o["size"]
            if size.shape != (
                {"box": 3, "prism": 3, "cylinder": 2, "sphere": 1}.get(o["shape"], -1),
            ):
                return f"objects[{i}]: a {o['shape']!r} with size {size.tolist()}"
            if not ((size > 0).all() and (size <= 100).all()):
                return f"objects[{i}].size {size.tolist()}"
            if o["position"].shape != (3,) or np.abs(o["position"]).max() > 1e4:
                return f"objects[{i}].position {o['position'].tolist()}"
            for j, part in enumerate(o["ssv"] or []):
                q = _part_problem(part, f"objects[{i}].ssv[{j}]")
                if q:
                    return q
    elif name == "telemetry":
        n = len(out["cycle"])
        if n > 1000:
            return f"{n} cycles"
        for k, v in out.items():
            if isinstance(v, np.ndarray) and k != "cycle" and len(v) != n:
                return f"{k}: {len(v)} entries for {n} cycles"
        if len(out["compute"]) > 16 or any(len(v) != n for v in out["compute"].values()):
            return "compute stages"
    elif name == "plan_request":
        if not (_unit(out["feet"]["left"]["quat"]) and _unit(out["feet"]["right"]["quat"])):
            return "a quaternion without unit norm"
        if out["swing"] not in ("left", "right") or out["step_index"] < 0:
            return f"swing {out['swing']!r}, step_index {out['step_index']}"
    elif name == "sim_truth":
        if not _unit(out["base"]["quat"]):
            return "base quaternion without unit norm"
        if len(out["contacts"]) > 1000 or not -10.0 <= out["clearance"] <= 1000.0:
            return f"{len(out['contacts'])} contacts, clearance {out['clearance']}"
    elif name == "walk_cmd":
        if not out["stop"] and (
            out["steps"] is None or out["step_length"] is None or out["step_time"] is None
        ):
            return "a walk without steps, step_length or step_time"
        if out["step_time"] is not None and not 0 < out["step_time"] <= 60:
            return f"step_time {out['step_time']}"
    elif name == "start":
        if not 0 < out["duration"] <= 1e6 or out["mode"] not in ("lockstep", "realtime"):
            return f"duration {out['duration']}, mode {out['mode']!r}"
    elif name == "status":
        for ch, per in (out["rejected"] or {}).items():
            if len(per) > len(msgs.REASONS) or any(
                not isinstance(c, int) or c < 0 for c in per.values()
            ):
                return f"rejected[{ch!r}] = {per}"
    elif name in ("heartbeat",):
        if not 0 <= out["pid"] <= 2**31 or out["seq"] < 0:
            return f"pid {out['pid']}, seq {out['seq']}"
    elif name == "rejected":
        if out["reason"] not in msgs.REASONS:
            return f"reason {out['reason']!r}"
    elif name == "plan_stats":
        if not (0 <= out["plan_time"] <= 60 and 0 <= out["latency"] <= 60):
            return f"plan_time {out['plan_time']}, latency {out['latency']}"
    return None


def scenario_problem(sc: Any) -> str | None:
    """What is wrong with a loaded scenario, judged by what the group's channels can carry."""
    w = sc.walk
    if not (isinstance(sc.name, str) and sc.name.strip() and len(sc.name) <= 256):
        return f"name of {len(sc.name)} characters"
    if not (isinstance(w.steps, int) and 0 <= w.steps <= 10_000):
        return f"walk.steps {w.steps} (the walk command carries 0..10000)"
    nums = (
        w.step_length,
        w.step_time,
        w.step_width,
        w.turn_per_step_deg,
        w.sideways_step,
        w.step_height,
        w.double_support,
    )
    if not all(isinstance(x, float) and math.isfinite(x) for x in nums):
        return f"walk numbers {nums}"
    if not (
        w.step_time > 0
        and w.step_width > 0
        and 0 <= w.double_support < 1
        and abs(w.step_length) <= 1.0
    ):
        return f"walk {w}"
    if sc.duration is not None and not (math.isfinite(sc.duration) and 0 < sc.duration <= 1e6):
        return f"duration {sc.duration} (lola.start carries (0, 1e6] s)"
    if sc.plant is not None:
        p = sc.plant
        if p.profile not in ("ideal", "realistic", "harsh"):
            return f"plant profile {p.profile!r}"
        if isinstance(p.seed, bool) or not isinstance(p.seed, int) or not 0 <= p.seed < 2**63:
            return f"plant seed {p.seed!r} (a signed 64-bit integer >= 0)"
    if len(sc.objects) > 10_000 or len({o.id for o in sc.objects}) != len(sc.objects):
        return f"{len(sc.objects)} objects, ids not unique or too many"
    for o in sc.objects:
        if not (0 < len(o.id) <= 64):
            return f"object id of {len(o.id)} characters"
        if not all(math.isfinite(s) and 0 < s <= 100 for s in o.size):
            return f"object {o.id!r} size {o.size} (lola.world_objects carries (0, 100] m)"
        if not (np.isfinite(o.position).all() and np.abs(o.position).max() <= 1e4):
            return f"object {o.id!r} position {o.position}"
        if not (np.isfinite(o.velocity).all() and np.abs(o.velocity).max() <= 100):
            return f"object {o.id!r} velocity {o.velocity}"
        if not (math.isfinite(o.yaw) and abs(o.yaw) <= 100):
            return f"object {o.id!r} yaw {o.yaw}"
        if not (
            0 <= o.appear_at <= 1e10
            and o.appear_at < o.vanish_at
            and (o.vanish_at <= 1e10 or o.vanish_at == INF)
        ):
            return f"object {o.id!r} appear_at {o.appear_at}, vanish_at {o.vanish_at}"
        if o.ssv is not None:
            if not 1 <= len(o.ssv) <= 64:
                return f"object {o.id!r}: {len(o.ssv)} SSV parts"
            for i, p in enumerate(o.ssv):
                q = ssv_problem(p, f"object {o.id!r} ssv[{i}]")
                if q:
                    return q
    return None


def ssv_problem(s: Any, where: str) -> str | None:
    return _part_problem(
        {"type": s.kind, "points": s.points, "radius": s.radius}, where, radius_lo_open=True
    )


def request_problem(out: Any) -> str | None:
    """What is wrong with an obstacle-service request ``parse_request`` accepted."""
    from perception_stub import requests as rq

    op = getattr(out, "op", None)
    if op == "add_object":
        o = out.obj
        if not all(math.isfinite(s) and rq.MIN_SIZE <= s <= rq.MAX_SIZE for s in o.size):
            return f"size {o.size}"
        if not (np.isfinite(o.position).all() and np.abs(o.position).max() <= rq.MAX_POSITION):
            return f"position {o.position}"
        if not (np.isfinite(o.velocity).all() and np.abs(o.velocity).max() <= rq.MAX_SPEED):
            return f"velocity {o.velocity}"
        if not (math.isfinite(o.yaw) and abs(o.yaw) <= rq.MAX_YAW) or not rq.ID_RE.fullmatch(o.id):
            return f"yaw {o.yaw}, id {o.id!r}"
    elif op == "add_ssv":
        if not rq.ID_RE.fullmatch(out.id) or not 1 <= len(out.parts) <= rq.MAX_REQUEST_PARTS:
            return f"id {out.id!r}, {len(out.parts)} parts"
        for i, p in enumerate(out.parts):
            q = _part_problem(
                {"type": p.kind, "points": p.points, "radius": p.radius},
                f"parts[{i}]",
                radius_lo_open=True,
                coord=rq.MAX_POSITION,
                r_max=rq.MAX_RADIUS,
            )
            if q:
                return q
    elif op == "remove":
        if not (isinstance(out.id, str) and 0 < len(out.id) <= 64):
            return f"id {out.id!r}"
    elif op == "clear":
        if not isinstance(out.all, bool):
            return f"all {out.all!r}"
    elif op != "list":
        return f"decoded to {out!r}"
    return None


def reply_problem(out: Any) -> str | None:
    """What is wrong with an obstacle-service reply ``decode_reply`` accepted."""
    if not isinstance(out.ok, bool) or not isinstance(out.op, str) or len(out.op) > 32:
        return f"ok {out.ok!r}, op {out.op!r}"
    if not (isinstance(out.t, float) and math.isfinite(out.t)) or len(out.detail) > 1000:
        return f"t {out.t!r}, detail of {len(out.detail)}"
    if out.reason is not None and out.reason not in msgs.REASONS:
        return f"reason {out.reason!r}"
    if len(out.ids) > 20_000 or any(not isinstance(i, str) or len(i) > 64 for i in out.ids):
        return "ids"
    for i, it in enumerate(out.items or ()):
        for j, part in enumerate(it.get("parts") or []):
            q = _part_problem(part, f"items[{i}].parts[{j}]")
            if q:
                return q
    return _generic_problems(list(out.items or ()), "items")


def bus_record_problem(
    out: Any, data: Any, key: str, schema: str, layout_hash: int, size: dict[str, int]
) -> str | None:
    """What is wrong with a bus record ``decode_record`` accepted into ``out`` from ``data``."""
    try:
        msg = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as exc:  # accepted although plain msgpack cannot read it
        return f"accepted a payload msgpack rejects: {type(exc).__name__}"
    if not isinstance(msg, dict) or msg.get("schema") != schema or msg.get("block") != key:
        return (
            f"accepted schema/block {msg.get('schema')!r}/{msg.get('block')!r} on {key}"
            if isinstance(msg, dict)
            else f"accepted a {type(msg).__name__}"
        )
    lay = msg.get("layout")
    if not isinstance(lay, int) or isinstance(lay, bool) or lay != layout_hash:
        return f"accepted layout {lay!r}"
    rec = msg.get("rec")
    if not isinstance(rec, bytes) or len(rec) != size[key] or out.tobytes() != rec:
        return "the record copied differs from the message's"
    return None
