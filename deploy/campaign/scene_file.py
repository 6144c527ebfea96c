"""A scenario in the file's layout (``Scenario.to_dict()``) written as TOML (docs/contracts.md).

Floats are written with ``repr``, which TOML reads back to the same double, so the file loads to
exactly the scenario that was run. Leading ``#`` comment lines (what the campaign saw) do not
change what loads. The ``[plant]`` table (``profile``, ``seed``) is written when given, and a
scenario's ``params`` (a partial configuration) as its ``[params]`` table, one dotted key a line.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

TOP_ORDER = ("name", "description", "duration")
WALK_ORDER = (
    "steps",
    "step_length",
    "step_time",
    "step_width",
    "turn_per_step_deg",
    "sideways_step",
    "step_height",
    "double_support",
)
OBJECT_ORDER = ("id", "shape", "size", "position", "yaw", "appear_at", "vanish_at", "velocity")
BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class SceneFileError(ValueError):
    """A value that this writer cannot put into TOML (a non-finite number, an unknown type)."""


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise SceneFileError(f"cannot write the non-finite number {v!r}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=True)  # a JSON string is a TOML basic string
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, Sequence):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if hasattr(v, "item"):  # a numpy scalar
        return _value(v.item())
    raise SceneFileError(f"cannot write {type(v).__name__} {v!r}")


def _key(dotted: tuple[str, ...]) -> str:
    """A TOML dotted key; a part that is not a bare key is quoted (a JSON string)."""
    return ".".join(p if BARE_KEY.fullmatch(p) else json.dumps(p) for p in dotted)


def _leaves(data: Mapping[str, Any], prefix: tuple[str, ...] = ()):
    """(the key path, the value) of every leaf of a nested table, in order."""
    for k, v in data.items():
        if isinstance(v, Mapping):
            yield from _leaves(v, (*prefix, str(k)))
        else:
            yield (*prefix, str(k)), v


def _table(lines: list[str], data: Mapping[str, Any], order: Sequence[str]) -> None:
    keys = [k for k in order if k in data] + [k for k in data if k not in order]
    for k in keys:
        if k != "ssv":
            lines.append(f"{k} = {_value(data[k])}")


def dumps(
    raw: Mapping[str, Any],
    plant: Mapping[str, Any] | None = None,
    comments: Sequence[str] = (),
) -> str:
    """TOML text of a scenario given in the file's layout (its ``params`` as ``[params]``), with an
    optional ``[plant]`` table."""
    lines = [f"# {c}" for c in comments]
    skip = ("walk", "object", "params") + (() if plant is None else ("plant",))
    _table(lines, {k: raw[k] for k in raw if k not in skip}, TOP_ORDER)
    lines += ["", "[walk]"]
    _table(lines, raw["walk"], WALK_ORDER)
    params = list(_leaves(raw.get("params") or {}))
    if params:
        lines += ["", "[params]"]
        lines += [f"{_key(k)} = {_value(v)}" for k, v in params]
    if plant is not None:
        lines += ["", "[plant]"]
        _table(lines, plant, ("profile", "seed"))
    for obj in raw.get("object", []):
        lines += ["", "[[object]]"]
        _table(lines, obj, OBJECT_ORDER)
        if "ssv" in obj:
            lines += ["", "[object.ssv]", f"parts = {_value(obj['ssv']['parts'])}"]
    return "\n".join(lines) + "\n"
