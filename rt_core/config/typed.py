"""Typed conversion of a nested mapping (a TOML document) into frozen parameter dataclasses.

A parameter class is a frozen dataclass whose fields carry their type and, optionally, a range and
a unit through ``param(lo, hi, unit)``. ``build(cls, data)`` checks every key against the class:
unknown keys, missing keys, wrong types, non-finite numbers and values out of range are each
reported with the dotted key (``controller.rca.k_limit: must be in [0, 1], got 2.0``); every error
of the document is collected, not only the first. Fields marked ``derived`` are not read from the
document: they are filled from another key (``derived_from``), so that each value exists once.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from rt_core.plain import plain_repr

T = TypeVar("T")
#: errors listed at most by a file's error message (configuration, scenario and SSV files)
MAX_ERRORS = 20


def listed(lines: list[str], source: str) -> str:
    """The first ``MAX_ERRORS`` of ``lines``, one per line, then "<source>: ... and N more"."""
    shown = lines[:MAX_ERRORS]
    if len(lines) > len(shown):
        shown = [*shown, f"{source}: ... and {len(lines) - len(shown)} more"]
    return "\n".join(shown)


class ConfigError(ValueError):
    """Every problem of a configuration document, one per line."""

    def __init__(self, errors: list[str], source: str = "configuration") -> None:
        self.errors = list(errors)
        self.source = source
        super().__init__(listed([f"{source}: {e}" for e in self.errors], source))


def param(lo: float | None = None, hi: float | None = None, unit: str = "", doc: str = "") -> Any:
    """A field with its range [lo, hi] (either may be None) and unit; no default: values come
    from the configuration file."""
    return dataclasses.field(metadata={"range": (lo, hi), "unit": unit, "doc": doc})


def param_range(cls: type, name: str) -> tuple[float | None, float | None]:
    """The range [lo, hi] a parameter class declares for its field ``name``."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata["range"]
    raise KeyError(f"{cls.__name__} has no parameter {name!r}")


def derived(source: str, doc: str = "") -> Any:
    """A field filled from the dotted key ``source`` of the same document, never set itself."""
    return dataclasses.field(metadata={"derived": source, "doc": doc})


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_params(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _number(value: Any, key: str, errors: list[str], integer: bool) -> float | int | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        errors.append(
            f"{key}: must be {'an integer' if integer else 'a number'}, got {plain_repr(value)}"
        )
        return None
    if integer and not isinstance(value, int):
        errors.append(f"{key}: must be an integer, got {plain_repr(value)}")
        return None
    if not math.isfinite(value):
        errors.append(f"{key}: must be finite, got {plain_repr(value)}")
        return None
    return int(value) if integer else float(value)


def _convert(tp: Any, value: Any, key: str, errors: list[str]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, key, errors)
    if _is_params(tp):
        if not isinstance(value, Mapping):
            errors.append(f"{key}: must be a table, got {plain_repr(value)}")
            return None
        return _build(tp, value, key, errors)
    if tp is bool:
        if not isinstance(value, bool):
            errors.append(f"{key}: must be true or false, got {plain_repr(value)}")
            return None
        return value
    if tp is float or tp is int:
        return _number(value, key, errors, integer=tp is int)
    if tp is str:
        if not isinstance(value, str):
            errors.append(f"{key}: must be a string, got {plain_repr(value)}")
            return None
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            errors.append(f"{key}: must be an array, got {plain_repr(value)}")
            return None
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_convert(args[0], v, f"{key}[{i}]", errors) for i, v in enumerate(value)]
        else:
            if len(value) != len(args):
                errors.append(f"{key}: must have {len(args)} elements, got {len(value)}")
                return None
            items = [
                _convert(a, v, f"{key}[{i}]", errors) for i, (a, v) in enumerate(zip(args, value))
            ]
        return tuple(items)
    raise TypeError(f"{key}: unsupported parameter type {tp!r}")  # a programming error


def _check_range(f: dataclasses.Field, value: Any, key: str, errors: list[str]) -> None:
    lo, hi = f.metadata.get("range", (None, None))
    vals = value if isinstance(value, tuple) else (value,)
    for v in vals:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            unit = f" {f.metadata['unit']}" if f.metadata.get("unit") else ""
            lo_s = "-inf" if lo is None else f"{lo:g}"
            hi_s = "inf" if hi is None else f"{hi:g}"
            errors.append(f"{key}: must be in [{lo_s}, {hi_s}]{unit}, got {v:g}")
            return


def _build(cls: type[T], data: Mapping[str, Any], prefix: str, errors: list[str]) -> T | None:
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    settable = sorted(n for n, f in fields.items() if "derived" not in f.metadata)
    for k in data:
        if k not in fields:
            errors.append(f"{prefix}.{k}: unknown key (known: {', '.join(settable)})".lstrip("."))
    values: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}".lstrip(".")
        if name not in data:
            if _optional(hints[name]):  # TOML has no null: an absent optional key is None
                values[name] = None
            else:
                errors.append(f"{key}: missing")
            continue
        v = _convert(hints[name], data[name], key, errors)
        if v is not None or hints[name] is type(None):
            _check_range(f, v, key, errors)
        values[name] = v
    if len(values) != len(fields) or any(
        v is None and not _optional(hints[n]) for n, v in values.items()
    ):
        return None
    try:
        return cls(**values)
    except ValueError as exc:  # a class's own cross-field check (__post_init__)
        errors.append(f"{prefix}: {exc}".lstrip(": "))
        return None


def _optional(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType) and type(
        None
    ) in typing.get_args(tp)


def derived_keys(cls: type, prefix: str = "") -> dict[str, str]:
    """Dotted key -> the dotted key it is derived from, over the whole tree of ``cls``."""
    out: dict[str, str] = {}
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}".lstrip(".")
        if "derived" in f.metadata:
            out[key] = f.metadata["derived"]
        elif _is_params(hints[f.name]):
            out.update(derived_keys(hints[f.name], key))
    return out


def get_key(data: Mapping[str, Any], dotted: str) -> Any:
    node: Any = data
    for part in dotted.split("."):
        node = node[part]
    return node


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    """``data[a][b]... = value`` for ``dotted`` = "a.b...", making the tables on the way;
    TypeError when one of them is a value."""
    parts = dotted.split(".")
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise TypeError(f"{dotted}: {part} is a value, not a table")
    node[parts[-1]] = value


def build(
    cls: type[T],
    data: Mapping[str, Any],
    source: str = "configuration",
    facts: Mapping[str, Any] | None = None,
) -> T:
    """``cls`` from ``data`` (derived fields filled in from ``data`` or ``facts``, values that are
    not configured, e.g. the robot model's mass); ConfigError listing every problem."""
    errors: list[str] = []
    doc = plain_copy(data)
    lookup = merge(doc, facts or {})
    for key, src in derived_keys(cls).items():
        try:
            get_key(doc, key)
        except (KeyError, TypeError):
            pass
        else:
            errors.append(f"{key}: is derived from {src}; set {src} instead")
        try:
            value = get_key(lookup, src)
        except (KeyError, TypeError):
            errors.append(f"{src}: missing (it gives {key})")
            continue
        try:
            set_key(doc, key, value)
        except TypeError:
            pass  # the table that holds it is not a table: _build says so
    out = _build(cls, doc, "", errors) if not errors else None
    if errors or out is None:
        raise ConfigError(errors or ["invalid"], source)
    return out


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid on top, table by table (a table replaces no sibling key)."""
    out = plain_copy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = plain_copy(v)
    return out


def plain_copy(v: Any) -> Any:
    """A document as plain dicts (str keys) and lists, sharing nothing with ``v``."""
    if isinstance(v, Mapping):
        return {str(k): plain_copy(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain_copy(x) for x in v]
    return v


def to_data(obj: Any, skip_derived: bool = True) -> Any:
    """The document of a parameter tree (the inverse of ``build``): tables, numbers, arrays."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if (skip_derived and "derived" in f.metadata) or value is None:
                continue
            out[f.name] = to_data(value, skip_derived)
        return out
    if isinstance(obj, tuple):
        return [to_data(v, skip_derived) for v in obj]
    return obj


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted key -> value of every leaf."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}.{k}".lstrip(".")
        if isinstance(v, Mapping):
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out
