"""Structured values as TOML text, as a person could have typed them (the scenario channel).

``tomllib`` reads TOML but does not write it; the scenario target encodes its mutated examples
with ``toml_doc``, inline tables for nested maps, nan and inf as TOML spells them.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from typing import Any

_TOML_ESCAPES = {i: f"\\u{i:04x}" for i in range(0x20)} | {
    0x7F: "\\u007f",
    ord('"'): '\\"',
    ord("\\"): "\\\\",
}
_BARE_KEY = re.compile(r"[A-Za-z0-9_\-]+")


def toml_key(k: Any) -> str:
    k = str(k)
    return k if _BARE_KEY.fullmatch(k) else '"' + k.translate(_TOML_ESCAPES) + '"'


def toml_value(v: Any, cache: dict[int, str] | None = None) -> str:
    """``v`` as a TOML value (inline tables for maps): what a person could have typed.

    ``cache`` maps id() of containers that stay alive and unchanged (the examples: mutations copy
    only the path they change) to their text, so that a mutant costs only its changed path.
    """
    if cache is not None and (hit := cache.get(id(v))) is not None:
        return hit
    if v is True:
        return "true"
    if v is False:
        return "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.translate(_TOML_ESCAPES) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x, cache) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return (
            "{"
            + ", ".join(
                f"{toml_key(k)} = {toml_value(x, cache)}" for k, x in v.items() if x is not None
            )
            + "}"
        )
    if isinstance(v, (_dt.datetime, _dt.date, _dt.time)):
        return v.isoformat()
    if isinstance(v, (bytes, bytearray)):
        return '"' + bytes(v).hex() + '"'
    return '"?"'


def toml_doc(d: Any, cache: dict[int, str] | None = None) -> str:
    """A TOML document whose top level is ``d`` (a non-table is put under the key ``value``)."""
    if not isinstance(d, dict):
        return f"value = {toml_value(d, cache)}\n"
    return "".join(
        f"{toml_key(k)} = {toml_value(v, cache)}\n" for k, v in d.items() if v is not None
    )
