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
_PROVIDERS = {s.name: s.owner for s in SCHEMAS.values() if s.owner is not None}
_decoders: dict[str, Callable[[dict], Any]] = {}
_provider_tried: set[str] = set()
_reg_lock = threading.Lock()


def register_decoder(schema: str, fn: Callable[[dict], Any]) -> None:
    """Let ``fn`` build the object of each message of ``schema`` (e.g. ``"lola.plan_step/1"``).

    ``fn`` receives the message as ``validate`` returns it for the schema's declared body (a dict
    with every field, absent optional ones None, numbers as float/int, numeric arrays as numpy
    arrays) and returns the decoded value; it raises ``MessageError`` or
    ``ValueError``/``TypeError``/``KeyError`` with a message naming the field for what the
    declaration cannot say (consistency across fields). Only a schema with an ``owner`` takes
    a decoder; registering the same schema again replaces the earlier decoder.
    """
    m = _SCHEMA_RE.fullmatch(schema) if isinstance(schema, str) else None
    if m is None:
        raise ValueError(f"schema must look like 'lola.<name>/<version>', got {schema!r}")
    if m.group(1) not in _NAMES:
        raise ValueError(
            f"{schema}: {m.group(1)!r} is no channel's schema; add it to SCHEMAS first"
        )
    if schema not in SCHEMAS or SCHEMAS[schema].owner is None:
        raise ValueError(
            f"{schema} is a schema without an owner: its validated message is the result"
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
