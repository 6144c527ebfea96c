"""The valid inputs every channel's mutations start from: messages, requests, files.

Small on purpose: a decode's cost grows with the objects and knots it holds (a real plan carries
~1,500 CoM knots), so short examples that together hold every field keep 100,000 inputs per
channel to seconds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rt_core import messages as msgs


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> dict:
    return {"pos": [x, y, z], "quat": [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]}


PART_LINE = {"type": "line", "points": [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]], "radius": 0.10}
PART_TRI = {
    "type": "triangle",
    "points": [[2.0, -0.065, 0.0], [2.0, 0.065, 0.0], [2.0, 0.0, 0.3]],
    "radius": 0.02,
}
PART_POINT = {"type": "point", "points": [[2.0, 0.0, 0.1]], "radius": 0.0}


def _tiny_plans() -> list[dict]:
    """Two valid plan_step messages (a walking step and a standing phase) of a few 2 ms knots.

    Built with the planner's own classes so that they pass StepPlan.from_msg; short, so that
    100,000 decodes take seconds (a real plan carries ~1,500 CoM knots).
    """
    from rt_core.walking.com_preview import CoMTrajectory
    from rt_core.walking.quintic import PiecewiseQuintic
    from rt_core.walking.step_plan import StepPlan
    from rt_core.walking.swing import SwingTrajectory

    dt = 0.002
    t0, t_lift, t_end = 3.0, 3.002, 3.008
    x = np.array([[0.9 + 0.001 * k, 0.3, 0.0] for k in range(5)])
    y = np.array([[0.01, -0.02, 0.1] for _ in range(5)])
    right0 = [1.0, -0.11, 0.0, 0.0, 0.0, 0.0]
    left0 = [0.7, 0.11, 0.0, 0.0, 0.0, 0.0]
    left1 = [1.3, 0.11, 0.0, 0.0, 0.0, 0.05]
    # z rises to an apex: two segments (the decoder checks continuity at the inner knot); the rest
    # one
    curves = [
        PiecewiseQuintic.through((t_lift, 0.005 + t0, t_end), (a, (a + b) / 2 + 0.05, b))
        if c == 2
        else PiecewiseQuintic.through((t_lift, t_end), (a, b))
        for c, (a, b) in enumerate(zip(left0, left1))
    ]
    ssta = [
        {
            "step": 4,
            "obstacle": "box",
            "decision": "beside",
            "left": "over",
            "right": "none",
            "dy_m": 0.0,
            "dz_m": 0.12,
            "reason": "fits",
        }
    ]
    walk = StepPlan(
        4,
        "walk",
        "r",
        "l",
        t0,
        t_lift,
        t_end,
        t_end,
        {"r": right0, "l": left0},
        {"r": right0, "l": left1},
        0.05,
        SwingTrajectory(curves),
        CoMTrajectory(t0, dt, x, y, 0.97),
        (1.0, -0.11),
        (1.0, -0.11),
        3.002,
        ssta,
    )
    stand = StepPlan(
        9,
        "stand",
        None,
        None,
        t0,
        t0,
        t0,
        t0 + 2 * dt,
        {"r": right0, "l": left0},
        {"r": right0, "l": left0},
        0.0,
        None,
        CoMTrajectory(t0, dt, x[:3], y[:3], 0.97),
        (0.85, 0.0),
        (0.85, 0.0),
        t0 + dt,
    )
    return [walk.to_msg(stamp=3.0), stand.to_msg(stamp=3.0)]


def message_examples() -> dict[str, list[tuple[dict, str]]]:
    """Valid examples of every zenoh message schema: schema name -> [(message, key)]."""
    n = 3
    return {
        # two small examples rather than one long one: every field is in one of them, and a decode
        # costs ~40 us per object, which is what bounds the run time
        "world_objects": [
            (
                {
                    "schema": "lola.world_objects/1",
                    "t": 0.5,
                    "source": "scenario",
                    "objects": [
                        {
                            "id": "box",
                            "shape": "box",
                            "size": [0.08, 0.35, 0.161],
                            "position": [1.2, -0.11, 0.0],
                            "yaw": 0.0,
                            "velocity": [-0.1, 0.0, 0.0],
                            "ssv": [PART_LINE],
                        }
                    ],
                },
                msgs.KEY_WORLD_OBJECTS,
            ),
            (
                {
                    "schema": "lola.world_objects/1",
                    "t": 0.5,
                    "source": "cli",
                    "objects": [
                        {
                            "id": "ball",
                            "shape": "sphere",
                            "size": [0.1],
                            "position": [2.0, 0.0, 0.0],
                            "yaw": 0.3,
                        },
                        {
                            "id": "pole",
                            "shape": "cylinder",
                            "size": [0.05, 1.2],
                            "position": [3.0, 0.5, 0.0],
                            "yaw": 0.0,
                        },
                    ],
                },
                msgs.KEY_WORLD_OBJECTS,
            ),
        ],
        "obstacles": [
            (
                {
                    "schema": "lola.obstacles/1",
                    "t": 1.25,
                    "source": "perception",
                    "obstacles": [{"id": "box", "stamp": 1.2, "parts": [PART_LINE]}],
                },
                msgs.KEY_OBSTACLES,
            ),
            (
                {
                    "schema": "lola.obstacles/1",
                    "t": 1.25,
                    "source": "cli",
                    "seq": 40,
                    "obstacles": [{"id": "tri", "stamp": 1.1, "parts": [PART_TRI, PART_POINT]}],
                },
                msgs.KEY_OBSTACLES,
            ),
        ],
        "obstacle_changes": [
            (
                {
                    "schema": "lola.obstacle_changes/1",
                    "t": 1.3,
                    "source": "perception",
                    "seq": 41,
                    "base": 40,
                    "removed": ["tri", "box-2"],
                    "obstacles": [{"id": "box", "stamp": 1.3, "parts": [PART_LINE]}],
                },
                msgs.KEY_OBSTACLE_CHANGES,
            ),
            (
                {
                    "schema": "lola.obstacle_changes/1",
                    "t": 1.35,
                    "source": "perception",
                    "seq": 42,
                    "base": 41,
                    "removed": [],
                    "obstacles": [],
                },
                msgs.KEY_OBSTACLE_CHANGES,
            ),
        ],
        "walk_cmd": [
            (
                {
                    "schema": "lola.walk_cmd/1",
                    "t": 0.0,
                    "steps": 8,
                    "step_length": 0.3,
                    "step_time": 1.0,
                    "step_width": 0.2,
                    "turn": 0.1,
                    "sideways": 0.01,
                    "stop": False,
                },
                msgs.KEY_WALK,
            ),
            ({"schema": "lola.walk_cmd/1", "t": 4.0, "stop": True}, msgs.KEY_WALK),
        ],
        "plan_request": [
            (
                {
                    "schema": "lola.plan_request/1",
                    "t": 3.0,
                    "step_index": 4,
                    "t_boundary": 3.02,
                    "swing": "left",
                    "com": {
                        "pos": [0.9, 0.01, 0.85],
                        "vel": [0.3, -0.05, 0.0],
                        "acc": [0.0, 0.4, 0.0],
                    },
                    "feet": {"left": _pose(0.9, 0.1, 0.0, 0.1), "right": _pose(1.2, -0.1, 0.0)},
                },
                msgs.KEY_PLAN_REQUEST,
            )
        ],
        "plan_step": [(p, msgs.KEY_PLAN_STEP) for p in _tiny_plans()],
        "telemetry": [
            (
                {
                    "schema": "lola.telemetry/1",
                    "t": 2.0,
                    "cycle": [1000, 1001, 1002],
                    "t_cycle": [2.0, 2.002, 2.004],
                    "wake_latency": [2e-6, 3e-6, 1.5e-5],
                    "compute": {"rca": [3e-4, 3.1e-4, 2.9e-4], "total": [8e-4, 8.2e-4, 7.9e-4]},
                    "w0_F": [[0.1 * i, 0, 0.05, 0, 0, 0] for i in range(n)],
                    "w1_F": [[0.1 * i, 0, 0.07, 0, 0, 0] for i in range(n)],
                    "e_F": [[0, 0, 0.02, 0, 0, 0] for _ in range(n)],
                    "d_obstacle": [0.3, 0.2, msgs.NO_DISTANCE],
                    "d_self": [0.05, 0.04, 0.05],
                    "active_pairs": [0, 1, 2],
                },
                msgs.KEY_TELEMETRY,
            ),
            (
                {
                    "schema": "lola.telemetry/1",
                    "t": 2.1,
                    "cycle": [7, 8],
                    "t_cycle": [0.014, 0.016],
                    "wake_latency": [0.0, -1e-6],
                    "compute": {"total": [8e-4, 8.2e-4]},
                    "w0_F": [[0.0] * 6] * 2,
                    "w1_F": [[0.0] * 6] * 2,
                    "e_F": [[0.0] * 6] * 2,
                    "d_obstacle": [0.3, 0.2],
                    "d_self": [0.05, 0.04],
                    "active_pairs": [0, 1],
                    "support": [0, 1],
                    "com_ref": [[0.9, 0.0, 0.97]] * 2,
                    "com_est": [[0.9, 0.0, 0.97]] * 2,
                    "zmp_ref": [[0.9, -0.05]] * 2,
                    "zmp_meas": [[0.9, -0.05]] * 2,
                    "r_ref": [[1.0, -0.1, 0.0]] * 2,
                    "l_ref": [[0.7, 0.1, 0.0]] * 2,
                    "r_est": [[1.0, -0.1, 0.0]] * 2,
                    "l_est": [[0.7, 0.1, 0.0]] * 2,
                },
                msgs.KEY_TELEMETRY,
            ),
        ],
        "sim_truth": [
            (
                {
                    "schema": "lola.sim_truth/1",
                    "t": 2.0,
                    "base": _pose(0.5, 0.0, 0.9),
                    "contacts": [
                        {"a": "l_foot", "b": "floor", "kind": "floor", "dist": -0.0005},
                        {"a": "r_shank", "b": "box", "kind": "obstacle"},
                    ],
                    "clearance": -0.001,
                    "fell": False,
                },
                msgs.KEY_TRUTH,
            )
        ],
        "sim_event": [
            (
                {
                    "schema": "lola.sim_event/1",
                    "t": 2.5,
                    "kind": "touchdown",
                    "side": "left",
                    "position": [1.3, 0.11, 0.0],
                    "yaw": 0.05,
                },
                msgs.KEY_EVENTS,
            ),
            (
                {
                    "schema": "lola.sim_event/1",
                    "t": 2.6,
                    "kind": "contact",
                    "a": "r_shank",
                    "b": "box",
                    "contact": "robot_obstacle",
                },
                msgs.KEY_EVENTS,
            ),
        ],
        "plan_stats": [
            (
                {
                    "schema": "lola.plan_stats/1",
                    "t": 3.01,
                    "step_index": 4,
                    "plan_time": 0.004,
                    "latency": 0.006,
                    "late": False,
                },
                msgs.KEY_PLAN_STATS,
            )
        ],
        "run_info": [
            (
                {
                    "schema": "lola.run_info/1",
                    "t": 0.0,
                    "scenario": "exp1",
                    "mode": "realtime",
                    "rca": True,
                    "ssta": True,
                    "steps_planned": 9,
                    "duration": 12.0,
                    "machine": "Intel Xeon, 2 cores",
                },
                msgs.KEY_RUN_INFO,
            )
        ],
        "start": [
            (
                {
                    "schema": "lola.start/1",
                    "t": 0.0,
                    "t0_wall": 1.7e9,
                    "mode": "realtime",
                    "duration": 12.0,
                },
                msgs.KEY_START,
            )
        ],
        "stop": [
            ({"schema": "lola.stop/1", "t": 12.0, "reason": "duration reached"}, msgs.KEY_STOP)
        ],
        "heartbeat": [
            (
                {
                    "schema": "lola.heartbeat/1",
                    "t": 5.0,
                    "process": "planner",
                    "pid": 1234,
                    "seq": 5,
                },
                "lola/sys/heartbeat/planner",
            )
        ],
        "status": [
            (
                {
                    "schema": "lola.status/1",
                    "t": 9.0,
                    "process": "controller",
                    "state": "stopped",
                    "detail": "",
                    "rejected": {"lola/env/obstacles": {"not_finite": 2, "too_large": 1}},
                },
                "lola/sys/status/controller",
            )
        ],
        "rejected": [
            (
                {
                    "schema": "lola.rejected/1",
                    "t": 9.0,
                    "process": "controller",
                    "channel": "lola/env/obstacles",
                    "reason": "not_finite",
                    "detail": "obstacles[0].parts[0].radius: must be finite, got nan",
                    "total": 2,
                },
                "lola/sys/rejected/controller",
            )
        ],
    }


_MESSAGE_EXAMPLES: dict[str, list[tuple[dict, str]]] | None = None


def cached_message_examples() -> dict[str, list[tuple[dict, str]]]:
    """``message_examples()``, built once (the targets share its dicts)."""
    global _MESSAGE_EXAMPLES
    if _MESSAGE_EXAMPLES is None:
        _MESSAGE_EXAMPLES = message_examples()
    return _MESSAGE_EXAMPLES


#: a valid scenario in the file's own layout (tables, comments), for character-level mutations
SCENARIO_TEXT = """\
name = "fuzz"   # a comment
duration = 9.5
[walk]
steps = 4
step_length = 0.25
step_time = 0.9
turn_per_step_deg = 5.0
[[object]]
id = "box"
shape = "box"
size = [0.08, 0.35, 0.161]
position = [1.2, -0.11, 0.0]
vanish_at = 6.0
velocity = [0.1, 0.0, 0.0]
[object.ssv]
parts = [{ type = "line", points = [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]], radius = 0.10 }]
"""
#: a second, smaller one with the other optional keys (two short examples parse faster than one
#: long one)
SCENARIO_SMALL_TEXT = """\
name = "small"
description = "one ball"
[walk]
steps = 2
step_length = -0.1
step_time = 1.2
step_width = 0.2
sideways_step = 0.05
step_height = 0.06
double_support = 0.25
[[object]]
id = "ball"
shape = "sphere"
size = [0.1]
position = [2.0, 0.0, 0.0]
yaw = 0.2
appear_at = 1.0
[plant]
profile = "harsh"
seed = 7
"""


def request_examples() -> list[tuple[Any, str]]:
    """Valid requests of ``lola obstacle`` to the perception process, each with its key."""
    from perception_stub import requests as rq

    s = rq.REQUEST_SCHEMA
    return [
        (
            {
                "schema": s,
                "op": "add_object",
                "object": {
                    "id": "b1",
                    "shape": "box",
                    "size": [0.1, 0.3, 0.2],
                    "position": [1.5, 0.0, 0.0],
                    "yaw": 0.1,
                    "velocity": [0.0, 0.1, 0.0],
                },
            },
            rq.KEY_REQUEST,
        ),
        (
            {
                "schema": s,
                "op": "add_ssv",
                "id": "s1",
                "parts": [
                    {
                        "type": "line",
                        "points": [[1.0, 0.0, 0.1], [1.0, 0.3, 0.1]],
                        "radius": 0.05,
                    },
                    {
                        "type": "triangle",
                        "points": [[2.0, 0.0, 0.0], [2.0, 0.2, 0.0], [2.0, 0.0, 0.2]],
                        "radius": 0.01,
                    },
                    {"type": "point", "points": [[1.0, 2.0, 3.0]], "radius": 0.2},
                ],
            },
            rq.KEY_REQUEST,
        ),
        ({"schema": s, "op": "remove", "id": "box 1"}, rq.KEY_REQUEST),
        ({"schema": s, "op": "clear", "all": True}, rq.KEY_REQUEST),
        ({"schema": s, "op": "list"}, rq.KEY_REQUEST),
    ]


def reply_examples() -> list[tuple[Any, str]]:
    """Valid replies of the perception process's obstacle service, each with its key."""
    from perception_stub import requests as rq

    s = rq.REPLY_SCHEMA
    items = [
        {
            "id": "box",
            "kind": "object",
            "origin": "scenario",
            "state": "present",
            "shape": "box",
            "size": [0.08, 0.35, 0.161],
            "position": [1.2, -0.11, 0.0],
            "yaw": 0.0,
            "velocity": [0.0, 0.0, 0.0],
            "appear_at": 0.0,
            "vanish_at": 6.0,
            "parts": [PART_LINE],
        },
        {
            "id": "s1",
            "kind": "ssv",
            "origin": "runtime",
            "state": "present",
            "parts": [PART_TRI, PART_POINT],
        },
    ]
    return [
        (
            {
                "schema": s,
                "t": 4.5,
                "ok": True,
                "op": "list",
                "detail": "1 item",
                "ids": ["box"],
                "items": items[:1],
            },
            rq.KEY_REQUEST,
        ),
        (
            {
                "schema": s,
                "t": 4.5,
                "ok": True,
                "op": "list",
                "detail": "1 item",
                "ids": ["s1"],
                "items": items[1:],
            },
            rq.KEY_REQUEST,
        ),
        (
            {
                "schema": s,
                "t": 4.5,
                "ok": False,
                "op": "add_object",
                "detail": "size[0]: must be >= 0.001",
                "reason": "out_of_range",
                "ids": [],
            },
            rq.KEY_REQUEST,
        ),
    ]


def ssv_examples() -> list[tuple[Any, str]]:
    """Valid SSV tables of a model file, each with where it stands in the file."""
    return [
        (
            {"type": "line", "points": [[0.0, -0.05, 0.02], [0.0, 0.05, 0.02]], "radius": 0.03},
            "ssv[0]",
        ),
        (
            {
                "type": "triangle",
                "points": [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]],
                "radius": 0.01,
            },
            "ssv[1]",
        ),
        ({"type": "point", "points": [[0.0, 0.0, 0.3]], "radius": 0.12}, "ssv[2]"),
    ]
