"""Foxglove's JSON schemas, as the channels of the scene carry them.

``jsonschema/foxglove.*.json`` are copied unchanged from the ``@foxglove/schemas`` npm package,
version ``SCHEMAS_VERSION`` (MIT licence; ``dist/jsonschema``), so that a recording names its
channels' schemas as Foxglove and Lichtblick know them; ``tests/test_foxglove.py`` checks that
the copies equal the package's and validates recorded messages against them. ``CYCLE_SCHEMA``
is this project's own: one controller cycle, for the Plot panel.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

SCHEMAS_VERSION = "2.1.0"
HERE = Path(__file__).resolve().parent / "jsonschema"
NAMES = ("foxglove.FrameTransforms", "foxglove.SceneUpdate", "foxglove.Log", "foxglove.JointStates")


@cache
def foxglove_schema(name: str) -> dict[str, Any]:
    """The JSON schema of ``name`` (e.g. ``foxglove.SceneUpdate``)."""
    if name not in NAMES:
        raise KeyError(f"no vendored Foxglove schema {name!r}; known: {', '.join(NAMES)}")
    return json.loads((HERE / f"{name}.json").read_text())


_XYZ = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z")},
    "required": ["x", "y", "z"],
}
_TIME = {
    "type": "object",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}

CYCLE_SCHEMA_NAME = "lola.scene.cycle"
CYCLE_SCHEMA: dict[str, Any] = {
    "title": CYCLE_SCHEMA_NAME,
    "description": "One 2 ms cycle of the controller (from lola/ctrl/telemetry): times in us, "
    "distances in m, the RCA's foot offset e_F in m and rad",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "cycle": {"type": "integer"},
        "wake_latency_us": {"type": "number"},
        "compute_us": {"type": "object", "additionalProperties": {"type": "number"}},
        "e_F": {
            "type": "object",
            "properties": {
                k: {"type": "number"} for k in ("x", "y", "z", "roll", "pitch", "yaw", "norm_xyz")
            },
        },
        "d_obstacle": {"type": "number"},
        "d_self": {"type": "number"},
        "active_pairs": {"type": "integer"},
        "support": {"type": "integer"},
        "com_ref": _XYZ,
        "com_est": _XYZ,
    },
    "required": ["timestamp", "cycle", "compute_us", "e_F", "d_obstacle", "d_self"],
}
