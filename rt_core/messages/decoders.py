"""Decoders registered for schemas that are validated by their owner's code (``lola.plan_step``)."""

from __future__ import annotations

import importlib
import logging
import threading
from collections.abc import Callable
from typing import Any

from rt_core.messages.keys import _SCHEMA_RE
from rt_core.messages.schemas import _NAMES, SCHEMAS

log = logging.getLogger("rt_core.messages")

#: schema name -> module expected to register that schema's decoder on import
_PROVIDERS = {"plan_step": "rt_core.walking.step_plan"}
_decoders: dict[str, Callable[[dict], Any]] = {}
_provider_tried: set[str] = set()
_reg_lock = threading.Lock()


def register_decoder(schema: str, fn: Callable[[dict], Any]) -> None:
    """Let ``fn`` validate messages of ``schema`` (e.g. ``"lola.plan_step/1"``).

    ``fn`` receives the whole unpacked message (a dict with "schema" and "t", numbers as Python
    int/float, arrays as lists) and returns the decoded value; it raises ``MessageError`` or
    ``ValueError``/``TypeError``/``KeyError`` with a message naming the field. Registering the
    same schema again replaces the earlier decoder.
    """
    m = _SCHEMA_RE.fullmatch(schema) if isinstance(schema, str) else None
    if m is None:
        raise ValueError(f"schema must look like 'lola.<name>/<version>', got {schema!r}")
    if schema in SCHEMAS and SCHEMAS[schema].body is not None:
        raise ValueError(f"{schema} is a built-in schema with its own validator")
    if m.group(1) not in _NAMES:
        raise ValueError(
            f"{schema}: {m.group(1)!r} is no channel's schema; add it to SCHEMAS first"
        )
    if not callable(fn):
        raise TypeError("the decoder must be callable")
    with _reg_lock:
        _decoders[schema] = fn


def registered(schema: str, name: str) -> Callable[[dict], Any] | None:
    fn = _decoders.get(schema)
    if fn is None and name in _PROVIDERS and name not in _provider_tried:
        _provider_tried.add(name)
        try:
            importlib.import_module(_PROVIDERS[name])
        except ImportError as exc:
            log.warning("no decoder for %s: importing %s failed: %s", schema, _PROVIDERS[name], exc)
        fn = _decoders.get(schema)
    return fn
