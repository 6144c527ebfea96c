"""The run in Foxglove's schemas, derived from the group's own messages (outside the hard loop).

``SceneDeriver.feed(topic, msg, t_rx)`` takes one validated message of the group and returns the
Foxglove messages it gives, each ``(topic, schema name, JSON schema, JSON bytes, wall time)``:
the recorder writes them next to the group's channels and the live server serves them. Every
stamp is ``epoch`` (the group's ``t0_wall``) plus the group time of its content, in both modes,
and is also the message's log time, so the Plot panel plots 2 ms signals against time. The
channels and their sources are listed in docs/foxglove.md.

Numbers are rounded to 1 um / 1 urad (``_r``): the stamps keep full ns.
"""

from __future__ import annotations

import json
import math
import operator
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from deploy.foxglove.schemas import CYCLE_SCHEMA, CYCLE_SCHEMA_NAME, foxglove_schema
from rt_core import messages as msgs
from rt_core.model.ssv_model import MODEL_DIR, SSV, load_ssv_model

# rt_core.model.robot_model's files, named here so that the recorder need not import pinocchio
MJCF_FILE = MODEL_DIR / "lola.xml"
SSV_FILE = MODEL_DIR / "lola_ssv.toml"
N_JOINTS = 24

TF_EVERY = 5  # cycles between two frame transforms of one source (2 ms cycles: 100 Hz)
FOOT_SIZE = (0.22, 0.13)  # m: the sole's rectangle drawn at a foothold (the foot box, lola.xml)
TRAIL_LIFETIME = 20.0  # s an executed swing path stays in the scene
SWING_SAMPLES = 40

TOPIC_TF = "/tf"
TOPIC_JOINTS_TRUE = "/joints/true"
TOPIC_JOINTS_MEASURED = "/joints/measured"
TOPIC_JOINTS_COMMAND = "/joints/command"
TOPIC_CYCLE = "/controller/cycle"
TOPIC_ROBOT_SSV = "/scene/robot/ssv"
TOPIC_ROBOT_SSV_EST = "/scene/robot/ssv_est"
TOPIC_OBSTACLE_SSV = "/scene/obstacles/ssv"
TOPIC_OBSTACLE_TRUE = "/scene/obstacles/true"
TOPIC_BOXES = "/scene/ssta/boxes"
TOPIC_FOOTHOLDS = "/scene/footholds"
TOPIC_SWING_IDEAL = "/scene/swing/ideal"
TOPIC_SWING_RCA = "/scene/swing/rca"
TOPIC_LOG = "/log"

FRAME_WORLD = "world"
TRUTH_PREFIX = "truth/"
EST_PREFIX = "est/"

_TF, _SCENE = "foxglove.FrameTransforms", "foxglove.SceneUpdate"
_LOG, _JOINTS = "foxglove.Log", "foxglove.JointStates"
#: every topic and its schema name
TOPICS: dict[str, str] = {
    TOPIC_TF: _TF,
    TOPIC_JOINTS_TRUE: _JOINTS,
    TOPIC_JOINTS_MEASURED: _JOINTS,
    TOPIC_JOINTS_COMMAND: _JOINTS,
    TOPIC_CYCLE: CYCLE_SCHEMA_NAME,
    TOPIC_ROBOT_SSV: _SCENE,
    TOPIC_ROBOT_SSV_EST: _SCENE,
    TOPIC_OBSTACLE_SSV: _SCENE,
    TOPIC_OBSTACLE_TRUE: _SCENE,
    TOPIC_BOXES: _SCENE,
    TOPIC_FOOTHOLDS: _SCENE,
    TOPIC_SWING_IDEAL: _SCENE,
    TOPIC_SWING_RCA: _SCENE,
    TOPIC_LOG: _LOG,
}

# colours (r, g, b, a)
C_ROBOT = (0.95, 0.6, 0.2, 0.55)
C_ROBOT_EST = (0.2, 0.55, 0.95, 0.3)
C_OBSTACLE_SSV = (1.0, 0.25, 0.25, 0.3)
C_OBSTACLE = (0.45, 0.45, 0.5, 1.0)
C_BOX = (1.0, 0.9, 0.1, 0.15)
C_FOOT = {"r": (0.9, 0.2, 0.2, 0.8), "l": (0.2, 0.75, 0.25, 0.8)}
C_IDEAL = (1.0, 1.0, 1.0, 0.9)
C_W0 = (0.6, 0.6, 0.6, 1.0)
C_W1 = (1.0, 0.1, 0.9, 1.0)

Derived = tuple[str, str, Mapping[str, Any], bytes, float]

#: fields of the group's messages that the recorder leaves out of their own channel when it
#: records the scene: they are in /joints/* and /tf (rounded), and recorded twice at full
#: precision they were two thirds of an exp1 recording
RECORDED_IN_SCENE: dict[str, tuple[str, ...]] = {
    msgs.KEY_TELEMETRY: ("q", "qd", "q_cmd", "qd_cmd", "base_pos_est", "base_quat_est"),
    msgs.KEY_TRUTH: ("samples",),
}

LEVELS = {"DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "CRITICAL": 5, "FATAL": 5}


def _r(x: float, nd: int = 6) -> float:
    return round(float(x), nd)


def stamp(t: float) -> dict[str, int]:
    """Foxglove time {sec, nsec} of ``t`` (s since the Unix epoch; negative: 0)."""
    ns = max(0, int(round(t * 1e9)))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _vec(p: Iterable[float]) -> dict[str, float]:
    x, y, z = p
    return {"x": _r(x), "y": _r(y), "z": _r(z)}


def _quat_wxyz(q: Iterable[float]) -> dict[str, float]:
    w, x, y, z = q
    return {"x": _r(x, 7), "y": _r(y, 7), "z": _r(z, 7), "w": _r(w, 7)}


def _color(c: tuple[float, float, float, float]) -> dict[str, float]:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def _pose(p=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0)) -> dict[str, Any]:
    return {"position": _vec(p), "orientation": _quat_wxyz(q)}


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def _z_to(d: np.ndarray) -> tuple[float, float, float, float]:
    """The rotation (w, x, y, z) taking the z axis to the unit vector ``d``."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c < -1.0 + 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    axis = np.cross(z, d)
    w = 1.0 + c
    n = math.sqrt(w * w + float(axis @ axis))
    return (w / n, axis[0] / n, axis[1] / n, axis[2] / n)


def entity(
    t: float,
    frame: str,
    eid: str,
    *,
    lifetime: float = 0.0,
    frame_locked: bool = False,
    **prims: list,
) -> dict[str, Any]:
    """A foxglove.SceneEntity with every primitive list present (the schema requires them)."""
    lt = max(0.0, lifetime)
    e = {
        "timestamp": stamp(t),
        "frame_id": frame,
        "id": eid,
        "lifetime": {"sec": int(lt), "nsec": int(round((lt - int(lt)) * 1e9)) % 1_000_000_000},
        "frame_locked": frame_locked,
        "metadata": [],
    }
    for k in (
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ):
        e[k] = prims.get(k, [])
    return e


def _sphere(c, radius: float, color) -> dict[str, Any]:
    d = 2.0 * radius
    return {"pose": _pose(c), "size": {"x": _r(d), "y": _r(d), "z": _r(d)}, "color": _color(color)}


def _cylinder(a, b, radius: float, color) -> dict[str, Any] | None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    v = b - a
    length = float(np.linalg.norm(v))
    if length < 1e-9:
        return None
    d = 2.0 * radius
    return {
        "pose": _pose((a + b) / 2, _z_to(v / length)),
        "size": {"x": _r(d), "y": _r(d), "z": _r(length)},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": _color(color),
    }


def ssv_primitives(ssvs: Iterable[SSV], color) -> dict[str, list]:
    """Spheres, cylinders and triangles that draw swept-sphere volumes: a point SSV is a sphere,
    a line SSV a capsule (cylinder and two spheres), a triangle SSV its core triangle shifted by
    +-r along its normal, with a capsule along each edge."""
    spheres, cylinders, triangles = [], [], []
    for s in ssvs:
        pts = np.asarray(s.points, dtype=float)
        r = float(s.radius)
        for p in pts:
            if r > 0.0:
                spheres.append(_sphere(p, r, color))
        edges = [] if len(pts) < 2 else ([(0, 1)] if len(pts) == 2 else [(0, 1), (1, 2), (2, 0)])
        for i, j in edges:
            c = _cylinder(pts[i], pts[j], r, color) if r > 0.0 else None
            if c is not None:
                cylinders.append(c)
        if len(pts) == 3:
            n = np.cross(pts[1] - pts[0], pts[2] - pts[0])
            nn = float(np.linalg.norm(n))
            shifts = [np.zeros(3)] if nn < 1e-12 or r == 0.0 else [n / nn * r, -n / nn * r]
            points = [_vec(p + s_) for s_ in shifts for p in pts]
            triangles.append(
                {
                    "pose": _pose(),
                    "points": points,
                    "color": _color(color),
                    "colors": [],
                    "indices": [],
                }
            )
    return {"spheres": spheres, "cylinders": cylinders, "triangles": triangles}


def object_primitives(obj: Mapping[str, Any], color=C_OBSTACLE) -> dict[str, list]:
    """The true geometry of one ``world_object`` (box, prism, cylinder, sphere) in the world."""
    shape, size = obj["shape"], [float(v) for v in obj["size"]]
    pos = np.asarray(obj["position"], dtype=float)
    yaw = float(obj["yaw"])
    q = _yaw_quat(yaw)
    if shape == "box":
        c = pos + (0.0, 0.0, size[2] / 2)
        return {
            "cubes": [
                {
                    "pose": _pose(c, q),
                    "size": {"x": _r(size[0]), "y": _r(size[1]), "z": _r(size[2])},
                    "color": _color(color),
                }
            ]
        }
    if shape == "cylinder":
        radius, h = size[0], size[1]
        return {
            "cylinders": [
                {
                    "pose": _pose(pos + (0.0, 0.0, h / 2), q),
                    "size": {"x": _r(2 * radius), "y": _r(2 * radius), "z": _r(h)},
                    "bottom_scale": 1.0,
                    "top_scale": 1.0,
                    "color": _color(color),
                }
            ]
        }
    if shape == "sphere":
        return {"spheres": [_sphere(pos + (0.0, 0.0, size[0]), size[0], color)]}
    # prism: the triangle (base corners, apex) in the local (y, z) plane, extruded along local x
    depth, w, h = size
    tri = [(-w / 2, 0.0), (w / 2, 0.0), (0.0, h)]
    c, s = math.cos(yaw), math.sin(yaw)

    def world(x: float, y: float, z: float) -> dict[str, float]:
        return _vec((pos[0] + c * x - s * y, pos[1] + s * x + c * y, pos[2] + z))

    front = [world(depth / 2, y, z) for y, z in tri]
    back = [world(-depth / 2, y, z) for y, z in tri]
    faces = [front, back[::-1]]
    for i in range(3):
        j = (i + 1) % 3
        faces += [[front[i], back[i], back[j]], [front[i], back[j], front[j]]]
    return {
        "triangles": [
            {
                "pose": _pose(),
                "points": [p for f in faces for p in f],
                "color": _color(color),
                "colors": [],
                "indices": [],
            }
        ]
    }


class Kinematics:
    """The robot's body frames from a configuration (MuJoCo's forward kinematics on lola.xml)."""

    def __init__(self, bodies: Iterable[str] | None = None) -> None:
        import mujoco

        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_path(str(MJCF_FILE))
        self.data = mujoco.MjData(self.model)
        every = [self.model.body(i).name for i in range(1, self.model.nbody)]
        self.bodies = list(every if bodies is None else bodies)
        self._ids = np.array([every.index(b) + 1 for b in self.bodies], dtype=int)
        if self.model.nq != 7 + N_JOINTS:
            raise ValueError(f"{MJCF_FILE}: {self.model.nq} coordinates, expected 31")
        # the actuated joints after the free joint, in qpos order: ACTUATED_JOINTS
        self.joints = [self.model.joint(i).name for i in range(1, self.model.njnt)]

    def frames(
        self, base_pos: np.ndarray, base_quat_wxyz: np.ndarray, q: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """World positions (n x 3) and orientations (n x 4, w x y z) of ``bodies``."""
        d = self.data
        d.qpos[:3] = base_pos
        d.qpos[3:7] = base_quat_wxyz
        d.qpos[7:] = q
        self._mj.mj_kinematics(self.model, d)
        return d.xpos[self._ids], d.xquat[self._ids]


def _tf_template(prefix: str, bodies: Iterable[str]) -> str:
    """A foxglove.FrameTransforms message with %-fields: per body sec, nsec, x y z, qx qy qz qw.

    Translations to 10 um, quaternion components to 1e-6 (the view needs no more)."""
    one = (
        '{"timestamp":{"sec":%%d,"nsec":%%d},"parent_frame_id":"%s","child_frame_id":"%s",'
        '"translation":{"x":%%.5f,"y":%%.5f,"z":%%.5f},'
        '"rotation":{"x":%%.6f,"y":%%.6f,"z":%%.6f,"w":%%.6f}}'
    )
    return '{"transforms":[' + ",".join(one % (FRAME_WORLD, prefix + b) for b in bodies) + "]}"


def _joints_template(names: Iterable[str], effort: bool) -> str:
    """A foxglove.JointStates message with %-fields: sec, nsec, then per joint angle (1 urad),
    rate (10 urad/s) and, with ``effort``, torque (1 mN m)."""
    one = '{"name":"%s","position":%%.6f,"velocity":%%.5f' + (',"effort":%%.3f}' if effort else "}")
    return '{"timestamp":{"sec":%d,"nsec":%d},"joints":[' + ",".join(one % n for n in names) + "]}"


def _dump(body: Mapping[str, Any]) -> bytes:
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()


class SceneDeriver:
    """Foxglove messages from the group's messages (module docstring). Not thread-safe."""

    def __init__(self, epoch: float | None = None) -> None:
        self.epoch = epoch
        self.robot_ssv = load_ssv_model(SSV_FILE)
        # the frames something is drawn on: the SSV model's links
        self.kin = Kinematics(self.robot_ssv.segments)
        self._tf_template = {
            prefix: _tf_template(prefix, self.kin.bodies) for prefix in (TRUTH_PREFIX, EST_PREFIX)
        }
        self._joints_effort = _joints_template(self.kin.joints, True)
        self._joints_plain = _joints_template(self.kin.joints, False)
        self._cycle_template: tuple[tuple[str, ...], str] | None = None
        self._schemas: dict[str, Mapping[str, Any]] = {
            name: (CYCLE_SCHEMA if name == CYCLE_SCHEMA_NAME else foxglove_schema(name))
            for name in set(TOPICS.values())
        }
        self._robot_sent = False
        self._latched: dict[str, Derived] = {}  # topic -> its newest whole-state SceneUpdate
        self._plans: dict[int, Any] = {}  # step index -> the newest StepPlan
        self._obstacles: dict[str, dict[str, list[SSV]]] = {}  # source -> id -> SSVs
        self._obstacle_seq: dict[str, int | None] = {}  # source -> seq of what is shown
        self._objects: dict[str, list[Mapping[str, Any]]] = {}  # source -> world objects
        self._last_items: dict[tuple[str, str], list] = {}  # (channel, source) -> last items
        self._boxes_heading: float | None = None  # the heading the boxes were last drawn in
        self._heading = 0.0  # the walk's heading (rad): the SSTA's boxes are drawn in it
        self._trail: dict[str, list] = {"w0": [], "w1": []}
        self._trail_index = 0
        self._trail_support = 0
        self._trail_t = 0.0
        self._tf_count = {TRUTH_PREFIX: 0, EST_PREFIX: 0}

    # -- plumbing ----------------------------------------------------------------------------------
    def wall(self, t_group: float, t_rx: float | None = None) -> float:
        """Wall-clock time of group time ``t_group`` (before the epoch is known: as it is)."""
        return self.epoch + t_group if self.epoch is not None else t_group

    def _msg(self, topic: str, body: Mapping[str, Any], t: float) -> Derived:
        name = TOPICS[topic]
        return (topic, name, self._schemas[name], _dump(body), t)

    def _scene(self, topic: str, entities: list, t: float, replace_all: bool = True) -> Derived:
        deletions = [{"timestamp": stamp(t), "type": 1, "id": ""}] if replace_all else []
        d = self._msg(topic, {"deletions": deletions, "entities": entities}, t)
        if replace_all:
            self._latched[topic] = d
        return d

    def attachments(self) -> list[tuple[str, str, bytes]]:
        """The robot's description, for the recording: its MJCF (lola.xml) and SSV model."""
        return [
            ("robot/lola.xml", "application/xml", MJCF_FILE.read_bytes()),
            ("robot/lola_ssv.toml", "application/toml", SSV_FILE.read_bytes()),
        ]

    def latched(self) -> list[Derived]:
        """The scene's state now (whole-state scene updates), for the start of a new segment."""
        return list(self._latched.values())

    # -- feeding -----------------------------------------------------------------------------------
    def feed(self, topic: str, msg: Mapping[str, Any], t_rx: float) -> list[Derived]:
        """The Foxglove messages that ``msg`` (validated, received on ``topic``) gives."""
        out: list[Derived] = []
        t_msg = self.wall(float(msg["t"]))
        if not self._robot_sent and topic in (msgs.KEY_TELEMETRY, msgs.KEY_TRUTH):
            self._robot_sent = True
            out += self._robot(t_msg)
        if topic == msgs.KEY_TELEMETRY:
            out += self._telemetry(msg)
        elif topic == msgs.KEY_TRUTH:
            if msg.get("samples") is not None:
                out += self._truth(msg["samples"])
        elif topic in (msgs.KEY_OBSTACLES, msgs.KEY_OBSTACLE_CHANGES):
            out += self._obstacle_ssvs(msg, t_msg)
        elif topic == msgs.KEY_WORLD_OBJECTS:
            out += self._world_objects(msg, t_msg)
        elif topic == msgs.KEY_PLAN_STEP:
            out += self._plan(msg, t_msg)
        elif topic.startswith("lola/sys/status/"):
            level = LEVELS["ERROR"] if msg["state"] == "failed" else LEVELS["INFO"]
            text = f"{msg['state']}" + (f": {msg['detail']}" if msg.get("detail") else "")
            out.append(
                self._log(t_msg if t_msg > 1e9 else t_rx, level, msg["process"], text, topic)
            )
        elif topic.startswith("lola/sys/rejected/"):
            text = f"rejected on {msg['channel']}: {msg['reason']}: {msg['detail']}"
            out.append(self._log(t_rx, LEVELS["WARNING"], msg["process"], text, topic))
        return out

    def log_lines(self, lines: Iterable[tuple[float, int, str, str, str]]) -> list[Derived]:
        """foxglove.Log messages of (wall time, level, process, text, file) tuples."""
        return [self._log(t, level, name, text, file) for t, level, name, text, file in lines]

    def _log(self, t: float, level: int, name: str, text: str, file: str) -> Derived:
        body = {
            "timestamp": stamp(t),
            "level": int(level),
            "message": text,
            "name": name,
            "file": file,
            "line": 0,
        }
        return self._msg(TOPIC_LOG, body, t)

    # -- the robot ---------------------------------------------------------------------------------
    def _robot(self, t: float) -> list[Derived]:
        out = []
        for topic, prefix, color in (
            (TOPIC_ROBOT_SSV, TRUTH_PREFIX, C_ROBOT),
            (TOPIC_ROBOT_SSV_EST, EST_PREFIX, C_ROBOT_EST),
        ):
            ents = [
                entity(t, prefix + name, name, frame_locked=True, **ssv_primitives(seg.ssvs, color))
                for name, seg in self.robot_ssv.segments.items()
            ]
            out.append(self._scene(topic, ents, t))
        return out

    def _tf_due(self, prefix: str) -> bool:
        n = self._tf_count[prefix]
        self._tf_count[prefix] = n + 1
        return n % TF_EVERY == 0

    def _transforms(self, t: float, prefix: str, pos: np.ndarray, quat: np.ndarray) -> bytes:
        ts = stamp(t)
        vals: list[float] = []
        for p, q in zip(pos.tolist(), quat.tolist()):
            vals += (ts["sec"], ts["nsec"], *p, q[1], q[2], q[3], q[0])
        return (self._tf_template[prefix] % tuple(vals)).encode()

    def _joints(self, t: float, q, qd, tau=None) -> bytes:
        ts = stamp(t)
        if tau is None:
            vals = [v for pair in zip(q, qd) for v in pair]
            return (self._joints_plain % (ts["sec"], ts["nsec"], *vals)).encode()
        vals = [v for row in zip(q, qd, tau) for v in row]
        return (self._joints_effort % (ts["sec"], ts["nsec"], *vals)).encode()

    def _raw(self, topic: str, data: bytes, t: float) -> Derived:
        name = TOPICS[topic]
        return (topic, name, self._schemas[name], data, t)

    def _truth(self, s: Mapping[str, Any]) -> list[Derived]:
        out = []
        ts = np.asarray(s["t"], dtype=float).tolist()
        q, qd, tau = (np.asarray(s[k], dtype=float) for k in ("q", "qd", "tau"))
        ql, qdl, taul = q.tolist(), qd.tolist(), tau.tolist()
        for i, tg in enumerate(ts):
            t = self.wall(tg)
            out.append(self._raw(TOPIC_JOINTS_TRUE, self._joints(t, ql[i], qdl[i], taul[i]), t))
            if self._tf_due(TRUTH_PREFIX):
                pos, quat = self.kin.frames(s["base_pos"][i], s["base_quat"][i], q[i])
                out.append(self._raw(TOPIC_TF, self._transforms(t, TRUTH_PREFIX, pos, quat), t))
        return out

    def _cycle_rows(self, m: Mapping[str, Any]) -> tuple[str, list[list[float]]]:
        """The template of a /controller/cycle message for this batch's fields, and its rows."""
        stages = tuple(m["compute"])
        optional = tuple(k for k in ("support", "com_ref", "com_est") if m.get(k) is not None)
        key = (stages, optional)
        if self._cycle_template is None or self._cycle_template[0] != key:
            compute = ",".join(f'"{s}":%.2f' for s in stages)
            parts = [
                '{"timestamp":{"sec":%d,"nsec":%d},"cycle":%d,"wake_latency_us":%.2f',
                '"compute_us":{' + compute + "}",
                '"e_F":{"x":%.6f,"y":%.6f,"z":%.6f,"roll":%.6f,"pitch":%.6f,"yaw":%.6f,'
                '"norm_xyz":%.6f}',
                '"d_obstacle":%.6f,"d_self":%.6f,"active_pairs":%d',
            ]
            for k in optional:
                parts.append(
                    '"support":%d' if k == "support" else f'"{k}":{{"x":%.5f,"y":%.5f,"z":%.5f}}'
                )
            self._cycle_template = (key, ",".join(parts) + "}")
        n = len(m["cycle"])
        e_f = np.asarray(m["e_F"], dtype=float).reshape(n, 6)
        cols = [
            np.asarray(m["wake_latency"], dtype=float).reshape(n, 1) * 1e6,
            *(np.asarray(m["compute"][s], dtype=float).reshape(n, 1) * 1e6 for s in stages),
            e_f,
            np.sqrt((e_f[:, :3] ** 2).sum(axis=1)).reshape(n, 1),
            np.asarray(m["d_obstacle"], dtype=float).reshape(n, 1),
            np.asarray(m["d_self"], dtype=float).reshape(n, 1),
            np.asarray(m["active_pairs"], dtype=float).reshape(n, 1),
            *(np.asarray(m[k], dtype=float).reshape(n, -1) for k in optional),
        ]
        return self._cycle_template[1], np.column_stack(cols).tolist()

    def _telemetry(self, m: Mapping[str, Any]) -> list[Derived]:
        out = []
        cycles = np.asarray(m["cycle"]).tolist()
        tc = np.asarray(m["t_cycle"], dtype=float).tolist()
        has_joints = m.get("q") is not None and m.get("q_cmd") is not None
        has_base = m.get("base_pos_est") is not None and m.get("base_quat_est") is not None
        template, rows = self._cycle_rows(m)
        if has_joints:
            jq, jqd = np.asarray(m["q"], float).tolist(), np.asarray(m["qd"], float).tolist()
            cq = np.asarray(m["q_cmd"], float).tolist()
            cqd = np.asarray(m["qd_cmd"], float).tolist()
        for i, k in enumerate(cycles):
            t = self.wall(tc[i])
            ts = stamp(t)
            body = (template % (ts["sec"], ts["nsec"], k, *rows[i])).encode()
            out.append(self._raw(TOPIC_CYCLE, body, t))
            if has_joints:
                out.append(self._raw(TOPIC_JOINTS_MEASURED, self._joints(t, jq[i], jqd[i]), t))
                out.append(self._raw(TOPIC_JOINTS_COMMAND, self._joints(t, cq[i], cqd[i]), t))
                if has_base and self._tf_due(EST_PREFIX):
                    pos, quat = self.kin.frames(
                        m["base_pos_est"][i], m["base_quat_est"][i], m["q"][i]
                    )
                    out.append(self._raw(TOPIC_TF, self._transforms(t, EST_PREFIX, pos, quat), t))
        out += self._swing_trail(m, m.get("support"))
        return out

    def _swing_trail(self, m: Mapping[str, Any], support) -> list[Derived]:
        """The swing foot's ideal and modified references of the swing in progress as lines."""
        if support is None:
            return []
        w0, w1 = np.asarray(m["w0_F"], dtype=float), np.asarray(m["w1_F"], dtype=float)
        tc = np.asarray(m["t_cycle"], dtype=float)
        touched = False
        for i, sup in enumerate(np.asarray(support)):
            sup = int(sup)
            if sup != self._trail_support:
                if self._trail_support != 0 and self._trail["w1"]:
                    self._trail_index += 1  # a swing ended: its trail stays as it was
                self._trail = {"w0": [], "w1": []}
                self._trail_support = sup
            if sup != 0:
                self._trail["w0"].append(w0[i, :3])
                self._trail["w1"].append(w1[i, :3])
                self._trail_t = self.wall(float(tc[i]))
                touched = True
        if not touched or len(self._trail["w1"]) < 2:
            return []
        t = self._trail_t
        lines = [
            {
                "type": 0,
                "pose": _pose(),
                "thickness": th,
                "scale_invariant": True,
                "points": [_vec(p) for p in self._trail[key][::2] + self._trail[key][-1:]],
                "color": _color(color),
                "colors": [],
                "indices": [],
            }
            for key, color, th in (("w0", C_W0, 2.0), ("w1", C_W1, 4.0))
        ]
        ent = entity(
            t, FRAME_WORLD, f"swing{self._trail_index}", lifetime=TRAIL_LIFETIME, lines=lines
        )
        return [self._scene(TOPIC_SWING_RCA, [ent], t, replace_all=False)]

    # -- the world ---------------------------------------------------------------------------------
    def _repeats(self, key: tuple[str, str], items: list) -> bool:
        """``items`` (a snapshot's ``parts`` lists, or its world objects) are the very objects of
        the last snapshot of the source on the channel (``key``): a repeat
        (``messages.repeats``), whose scene is the one already sent (its entities live until
        replaced). Thousands of objects are then not drawn again 20 times a second."""
        last = self._last_items.get(key)
        self._last_items[key] = items
        return last is not None and len(last) == len(items) and all(map(operator.is_, items, last))

    def _obstacle_ssvs(self, m: Mapping[str, Any], t: float) -> list[Derived]:
        """A source's snapshot replaces its obstacles; its changes (``lola/env/obstacles/changes``)
        are applied to them when they build on what is shown (a change after a gap waits, as in
        the receivers, for the next snapshot)."""
        src = str(m["source"])
        given = {
            str(o["id"]): [
                SSV(str(p["type"]), np.asarray(p["points"], dtype=float), float(p["radius"]))
                for p in o["parts"]
            ]
            for o in m["obstacles"]
        }
        if "removed" in m:  # changes
            shown = self._obstacles.get(src)
            if shown is None or self._obstacle_seq.get(src) != m["base"]:
                self._obstacle_seq.pop(src, None)
                return []
            self._obstacle_seq[src] = m["seq"]
            if not m["removed"] and not given:
                return []
            for oid in m["removed"]:
                shown.pop(str(oid), None)
            shown.update(given)
        else:
            self._obstacle_seq[src] = m.get("seq")
            if self._repeats(("obstacles", src), [o["parts"] for o in m["obstacles"]]):
                return []
            self._obstacles[src] = given
        ents = [
            entity(t, FRAME_WORLD, f"{src}/{oid}", **ssv_primitives(ssvs, C_OBSTACLE_SSV))
            for src, obs in self._obstacles.items()
            for oid, ssvs in obs.items()
        ]
        return [self._scene(TOPIC_OBSTACLE_SSV, ents, t), self._boxes(t)]

    def _boxes(self, t: float) -> Derived:
        from planner.obstacle_boxes import obstacle_box

        ents = []
        psi = self._boxes_heading = self._heading
        for src, obs in self._obstacles.items():
            for oid, ssvs in obs.items():
                if not ssvs:
                    continue
                b = obstacle_box(oid, ssvs, 0.0, 0.0, psi)
                if b.z1 <= 0.0:
                    continue
                cx, cy = b.to_world((b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2)
                cube = {
                    "pose": _pose((cx, cy, (b.z0 + b.z1) / 2), _yaw_quat(psi)),
                    "size": {"x": _r(b.depth), "y": _r(b.width), "z": _r(b.z1 - b.z0)},
                    "color": _color(C_BOX),
                }
                ents.append(entity(t, FRAME_WORLD, f"{src}/{oid}", cubes=[cube]))
        return self._scene(TOPIC_BOXES, ents, t)

    def _world_objects(self, m: Mapping[str, Any], t: float) -> list[Derived]:
        if self._repeats(("objects", str(m["source"])), list(m["objects"])):
            return []
        self._objects[str(m["source"])] = list(m["objects"])
        ents = [
            entity(t, FRAME_WORLD, f"{src}/{o['id']}", **object_primitives(o))
            for src, objs in self._objects.items()
            for o in objs
        ]
        return [self._scene(TOPIC_OBSTACLE_TRUE, ents, t)]

    # -- plans -------------------------------------------------------------------------------------
    def _plan(self, m: Mapping[str, Any], t: float) -> list[Derived]:
        from rt_core.walking.step_plan import StepPlan

        try:
            plan = StepPlan.from_msg(m)
        except Exception:  # noqa: BLE001 - the recorder validated it; draw nothing if not
            return []
        self._plans[plan.index] = plan
        for old in sorted(self._plans)[:-30]:  # the newest plans (a long walk: not all of them)
            del self._plans[old]
        yaw_r, yaw_l = plan.feet_end["r"][5], plan.feet_end["l"][5]
        self._heading = math.atan2(
            math.sin(yaw_r) + math.sin(yaw_l), math.cos(yaw_r) + math.cos(yaw_l)
        )
        feet, paths = [], []
        for idx in sorted(self._plans):
            p = self._plans[idx]
            if p.swing is None:
                continue
            x, y, z, _, _, yaw = p.feet_end[p.swing]
            cube = {
                "pose": _pose((x, y, z + 0.002), _yaw_quat(yaw)),
                "size": {"x": FOOT_SIZE[0], "y": FOOT_SIZE[1], "z": 0.004},
                "color": _color(C_FOOT[p.swing]),
            }
            text = {
                "pose": _pose((x, y, z + 0.03)),
                "billboard": True,
                "font_size": 14.0,
                "scale_invariant": True,
                "color": _color((1.0, 1.0, 1.0, 1.0)),
                "text": str(p.index),
            }
            feet.append(entity(t, FRAME_WORLD, f"step{p.index}", cubes=[cube], texts=[text]))
            ts = np.linspace(p.t_liftoff, p.t_touchdown, SWING_SAMPLES)
            pts = [_vec(p.swing_traj.eval(float(tt))[0][:3]) for tt in ts]
            line = {
                "type": 0,
                "pose": _pose(),
                "thickness": 2.0,
                "scale_invariant": True,
                "points": pts,
                "color": _color(C_IDEAL),
                "colors": [],
                "indices": [],
            }
            paths.append(entity(t, FRAME_WORLD, f"step{p.index}", lines=[line]))
        out = [self._scene(TOPIC_FOOTHOLDS, feet, t), self._scene(TOPIC_SWING_IDEAL, paths, t)]
        if self._obstacles and self._heading != self._boxes_heading:  # else they stand as drawn
            out.append(self._boxes(t))
        return out
