"""Unpacking with every size bounded, validating, decoding and encoding messages."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import msgpack
import numpy as np

from rt_core.messages import decoders, repeats
from rt_core.messages.errors import MessageError, _short
from rt_core.messages.fast import FastDecoder
from rt_core.messages.keys import _SCHEMA_RE
from rt_core.messages.limits import _CONTAINER_BYTES, _MAX_ARRAY, _MAX_MAP, _MAX_STR
from rt_core.messages.schemas import (
    _NAMES,
    CURRENT,
    SCHEMAS,
    Schema,
    max_bytes_for_key,
    schema_for_key,
)


class _Budget:
    """Counts lists and maps while unpacking; raises when the payload holds more than its share."""

    __slots__ = ("left",)

    def __init__(self, n: int):
        self.left = n

    def take(self) -> None:
        self.left -= 1
        if self.left < 0:
            raise MessageError("too_large", "too many lists and maps for the payload's size")

    def list_hook(self, v: list) -> list:
        self.take()
        return v

    def pairs_hook(self, pairs: list[tuple[Any, Any]]) -> dict:
        self.take()
        d = dict(pairs)
        if len(d) != len(pairs):
            seen: set = set()
            for k, _ in pairs:
                if k in seen:
                    raise MessageError("duplicate_key", f"key {_short(k)} appears twice in one map")
                seen.add(k)
        return d


def unpack(payload: bytes | bytearray | memoryview, max_bytes: int) -> Any:
    """One msgpack value from ``payload`` with every size bounded; MessageError on anything else.

    ``payload`` may also be a ``zenoh.ZBytes`` (anything with ``to_bytes()``): ``sample.payload``.
    """
    if not isinstance(payload, (bytes, bytearray, memoryview)) and callable(
        getattr(payload, "to_bytes", None)
    ):
        payload = payload.to_bytes()
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise MessageError("not_msgpack", f"payload must be bytes, got {type(payload).__name__}")
    n = len(payload)
    if n > max_bytes:
        raise MessageError("too_large", f"payload of {n} bytes exceeds the limit of {max_bytes}")
    if n == 0:
        raise MessageError("not_msgpack", "empty payload")
    budget = _Budget(max(16, n // _CONTAINER_BYTES))
    unpacker = msgpack.Unpacker(
        raw=False,
        strict_map_key=True,
        max_buffer_size=n,
        max_str_len=min(n, _MAX_STR),
        max_bin_len=min(n, _MAX_STR),
        max_array_len=min(n, _MAX_ARRAY),
        max_map_len=min(n, _MAX_MAP),
        max_ext_len=0,
        list_hook=budget.list_hook,
        object_pairs_hook=budget.pairs_hook,
    )
    try:
        unpacker.feed(payload)
        value = unpacker.unpack()
    except MessageError:
        raise
    except msgpack.OutOfData:
        raise MessageError(
            "not_msgpack", f"payload of {n} bytes ends inside a msgpack value"
        ) from None
    except msgpack.StackError:
        raise MessageError("not_msgpack", "msgpack nesting too deep") from None
    except msgpack.FormatError:
        raise MessageError("not_msgpack", "invalid msgpack (a reserved type byte)") from None
    except UnicodeDecodeError:
        raise MessageError("not_msgpack", "a string is not valid UTF-8") from None
    except ValueError as exc:
        text = str(exc)
        if "max_ext_len" in text:
            raise MessageError(
                "not_msgpack", "msgpack extension types (timestamps, ...) are not allowed"
            ) from None
        reason = "too_large" if "exceeds max" in text else "not_msgpack"
        raise MessageError(reason, f"msgpack: {text or type(exc).__name__}") from None
    except (
        Exception
    ) as exc:  # the C unpacker raises a few other types (TypeError on unhashable keys)
        raise MessageError("not_msgpack", f"msgpack: {type(exc).__name__}: {exc}") from None
    if unpacker.tell() != n:
        raise MessageError("not_msgpack", f"{n - unpacker.tell()} bytes after the message")
    return value


def _schema_of(msg: Mapping) -> tuple[str, str, int]:
    s = msg.get("schema")
    if s is None:
        raise MessageError("unknown_schema", "schema: missing")
    if not isinstance(s, str):
        raise MessageError("unknown_schema", f"schema: must be a string, got {_short(s)}")
    m = _SCHEMA_RE.fullmatch(s)
    if m is None:
        raise MessageError(
            "unknown_schema", f"schema: must look like 'lola.<name>/<version>', got {_short(s)}"
        )
    name, version = m.group(1), int(m.group(2))
    if name not in _NAMES:
        raise MessageError("unknown_schema", f"schema: no schema named {name!r}")
    if s not in SCHEMAS:
        known = sorted(v.version for v in SCHEMAS.values() if v.name == name)
        raise MessageError(
            "unsupported_version", f"schema: {s!r}; this code reads versions {known} of {name!r}"
        )
    return s, name, version


def validate(msg: Any, key: str | None = None) -> Any:
    """Validate one message (an unpacked payload or an in-process dict, numpy arrays allowed).

    Returns the normalized message: a dict with every field (absent optional ones None),
    numbers as float/int and arrays as numpy arrays; for a schema with an owner, what the
    registered decoder builds from that dict. ``key``, when given, must be the
    channel of the message's schema. Raises MessageError.
    """
    schema_id: str | None = None
    try:
        expected = schema_for_key(key) if key is not None else None
        if not isinstance(msg, Mapping):
            raise MessageError("not_a_map", f"a message must be a map, got {type(msg).__name__}")
        schema_id, name, _ = _schema_of(msg)
        if expected is not None:
            if expected.name != name:
                raise MessageError(
                    "wrong_channel",
                    f"schema {schema_id!r} does not belong on {key} "
                    f"(expects lola.{expected.name}/...)",
                )
        schema = SCHEMAS[schema_id]
        fn = _builder(schema)
        out = schema.body.check(msg, "")
        if (
            key is not None
            and "process" in out
            and key.startswith("lola/sys/")
            and key.rsplit("/", 1)[1] != out["process"]
        ):
            raise MessageError(
                "wrong_channel",
                f"process: {out['process']!r} differs from the key's {key.rsplit('/', 1)[1]!r}",
            )
        return out if fn is None else _build(fn, out)
    except MessageError as err:
        raise err.on(key, schema_id)


def _builder(schema: Schema) -> Callable[[dict], Any] | None:
    """The registered decoder of a schema with an owner (MessageError no_decoder if there is
    none), None for a schema without one."""
    if schema.owner is None:
        return None
    fn = decoders.registered(schema.id, schema.name)
    if fn is None:
        raise MessageError("no_decoder", f"{schema.id}: no decoder registered (register_decoder)")
    return fn


def _build(fn: Callable[[dict], Any], out: dict) -> Any:
    try:
        return fn(out)
    except MessageError:
        raise
    except Exception as exc:  # a hook must never crash the receiving process
        raise MessageError("invalid", f"{type(exc).__name__}: {exc}") from None


#: decode through the msgspec types compiled from the schemas (``fast``) where they are sure;
#: ``lola bench messages`` switches it off to time the general path alone
FAST = True
#: snapshots that repeat their source's last one are decoded from it (``messages.repeats``)
REPEATS = True
_fast: dict[str, FastDecoder] = {}


def _fast_decoder(schema: Schema) -> FastDecoder:
    dec = _fast.get(schema.id)
    if dec is None:
        dec = _fast[schema.id] = FastDecoder(schema.body, schema.id)
    return dec


def decode(payload: bytes | bytearray | memoryview, key: str) -> Any:
    """Unpack and validate one payload received on channel ``key``; raises MessageError.

    A payload that the schema's msgspec decoder accepts for sure is decoded by it; every other
    one (all rejected ones among them) goes through ``unpack`` and ``validate``, which name the
    field and the bound. Both give the same result for what both accept.
    """
    try:
        schema = schema_for_key(key)
        limit = schema.max_bytes
    except MessageError as err:
        raise err.on(key)
    if FAST:
        data = payload
        if not isinstance(data, (bytes, bytearray, memoryview)) and callable(
            getattr(data, "to_bytes", None)
        ):
            data = payload = data.to_bytes()
        if isinstance(data, (bytes, bytearray, memoryview)) and 0 < len(data) <= limit:
            if REPEATS and key in repeats.CHANNELS:  # a snapshot that repeats its last one
                out = repeats.REPEATS.lookup(key, bytes(data))
                if out is not None:
                    return out
            out = _fast_decoder(schema).decode(data)
            if REPEATS and out is not None and key in repeats.CHANNELS:
                repeats.REPEATS.keep(key, bytes(data), out)
            if out is not None and (
                "process" not in out
                or not key.startswith("lola/sys/")
                or key.rsplit("/", 1)[1] == out["process"]
            ):
                if schema.owner is None:
                    return out
                try:
                    return _build(_builder(schema), out)
                except MessageError as err:
                    raise err.on(key, schema.id)
    try:
        value = unpack(payload, limit)
    except MessageError as err:
        raise err.on(key)
    return validate(value, key)


# ---------------------------------------------------------------------------------------------
# encoding
# ---------------------------------------------------------------------------------------------


def _pack_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _plain(v: Any) -> Any:
    """A validated message as plain values: None-valued map entries dropped, arrays as lists."""
    t = type(v)
    if t is dict:
        return {k: _plain(x) for k, x in v.items() if x is not None}
    if t is list:
        return [_plain(x) for x in v]
    if t is np.ndarray:
        return v.tolist()
    return v


def message(name: str, t: float, **fields: Any) -> dict:
    """A message dict of schema ``name`` at its current version: ``{"schema", "t", **fields}``."""
    if name not in CURRENT:
        raise ValueError(f"no schema named {name!r}; known: {sorted(CURRENT)}")
    return {"schema": f"lola.{name}/{CURRENT[name]}", "t": float(t), **fields}


def encode(msg: Mapping, key: str | None = None, *, check: bool = True) -> bytes:
    """The msgpack payload of ``msg`` (numpy arrays and scalars allowed).

    With ``check`` the message is validated first (MessageError names what is wrong), so that a
    sender finds its own mistakes instead of every receiver rejecting them; and, when ``key``
    is given, the payload must fit the channel's byte limit.
    """
    out = validate(msg, key) if check else None
    if type(out) is dict:
        # the validated form: fields in declared order, absent ones left out, numbers as float or
        # int where declared so; the receivers' fast path (``fast``) takes exactly this form
        data = msgpack.packb(_plain(out), use_bin_type=True)
    else:
        data = msgpack.packb(
            {k: v for k, v in msg.items() if v is not None},
            default=_pack_default,
            use_bin_type=True,
            strict_types=False,
        )
    if check and key is not None and len(data) > max_bytes_for_key(key):
        raise MessageError(
            "too_large",
            f"payload of {len(data)} bytes exceeds the limit of {max_bytes_for_key(key)}",
            key,
        )
    return data


def encode_item(msg: Mapping, key: str, field: str) -> bytes:
    """The bytes ``encode(msg, key)`` writes for the one item of the list ``msg[field]``
    (``msg`` is validated): a sender that repeats an unchanged item keeps them (``encode_items``).
    """
    out = validate(msg, key)
    items = out.get(field) if type(out) is dict else None
    if not isinstance(items, list) or len(items) != 1:
        raise ValueError(f"encode_item: {field!r} must be a list of one item")
    return msgpack.packb(_plain(items[0]), use_bin_type=True)


def encode_items(
    head: Mapping, key: str, field: str, items: list[bytes], count: int | None = None
) -> bytes:
    """``encode`` of ``head`` with its list ``field`` (given empty, the last field of the schema's
    order) holding the items whose encodings are ``items`` (``encode_item``), byte for byte as
    ``encode`` would write the whole message. The head and the payload's size are checked; the
    items are not validated again, so the caller answers for every check across items (ids
    unique, ...). ``count``: the number of items when ``items`` joins several into one (their
    bytes are concatenated anyway).

    msgpack writes a list as its length and then each item's encoding in turn, so the payload is
    the head's with its empty list's header replaced by the full list's header and the items."""
    if head.get(field) != []:
        raise ValueError(f"encode_items: {field!r} must be given as an empty list")
    out = validate(head, key)
    if type(out) is not dict or next(reversed(out)) != field:
        raise ValueError(f"encode_items: {field!r} must be the last field of {key}'s schema")
    data = msgpack.packb(_plain(out), use_bin_type=True)
    n = len(items) if count is None else count
    if n < 16:
        size = bytes((0x90 | n,))
    elif n < 1 << 16:
        size = b"\xdc" + n.to_bytes(2, "big")
    else:
        size = b"\xdd" + n.to_bytes(4, "big")
    data = data[:-1] + size + b"".join(items)
    if len(data) > max_bytes_for_key(key):
        raise MessageError(
            "too_large",
            f"payload of {len(data)} bytes exceeds the limit of {max_bytes_for_key(key)}",
            key,
        )
    return data


def to_jsonable(obj: Any) -> Any:
    """The message as JSON-ready values: numpy arrays and tuples as lists, None-valued map entries
    dropped."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None  # JSON has no NaN; validated messages never contain one
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj).hex()
    return obj
