"""The obstacle service's requests and replies: what ``lola obstacle`` asks the perception process,
validated.

The perception process answers on a zenoh queryable (``KEY_REQUEST``); a request is the payload of
a ``get``, a reply the payload of the single answer. Both are msgpack maps with a ``schema``:

    request  {"schema": "lola.obstacle_request/1", "op": OP, ...}
      add_object  "object": {id, shape, size, position, yaw?, velocity?}  (the scenario's [[object]]
                  table without appear_at, vanish_at and ssv: the object appears when the request
                  arrives, at ``position``, and perception fits its SSVs)
      add_ssv     "id", "parts": [{type, points, radius}, ...]  (an obstacle of SSVs only)
      remove      "id"
      clear       "all"? (false: the run-time objects and SSV obstacles; true: the scenario's too)
      list
    reply    {"schema": "lola.obstacle_reply/1", "t", "ok", "op", "detail", "reason"?, "ids",
              "items"?}

Why so strict: a request changes what the controller avoids and what the simulator holds, so
every field is typed, finite and bounded (``MIN_SIZE``..``MAX_SIZE``, ``MAX_POSITION``, ...), an
unknown field is an error rather than ignored, and a refusal carries one reason code of
``rt_core.messages.REASONS`` and a detail naming the field and the value. The perception process
is the single authority on these bounds: ``lola obstacle`` sends what the user typed (NaN
included) and reports the refusal, so that every refused request is also counted in the
perception process's rejections and reaches the run report.

The field checks reuse the message schemas' building blocks (``rt_core.messages.Struct`` ...);
the object itself goes through ``rt_core.world.scenario.parse_object`` and SSV parts through
``rt_core.model.ssv_model.parse_ssv``, so a run-time object obeys exactly the scenario file's rules.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import msgpack

from rt_core import messages as msgs
from rt_core.messages import Bool, Field, Float, FloatArray, ListOf, MessageError, Spec, Str, Struct
from rt_core.model.ssv_model import CORE_POINTS, SSV, SSVModelError, parse_ssv
from rt_core.world.objects import SIZE_LEN, SIZE_NAMES, RealObject
from rt_core.world.scenario import ScenarioError, parse_object

#: the queryable of the perception process
KEY_REQUEST = "lola/perception/request"
REQUEST_SCHEMA = "lola.obstacle_request/1"
REPLY_SCHEMA = "lola.obstacle_reply/1"

#: the operations a request may ask for
OPS: tuple[str, ...] = ("add_object", "add_ssv", "remove", "clear", "list")

# ---- bounds (SI units) ---------------------------------------------------------------------------

MAX_REQUEST_BYTES = 64 * 1024  #: one request payload; a full add_ssv request is < 2 KiB
MAX_REPLY_BYTES = 8 * 1024 * 1024  #: one reply payload (a list of every scenario object fits)
#: objects and SSV obstacles added at run time and held at once (``PerceptionWorld``'s default;
#: the process's is the simulator's run-time slots, 4 x simulator.runtime_slots)
MAX_RUNTIME_ITEMS = 16
MAX_REQUEST_PARTS = 16  #: SSV parts of one run-time SSV obstacle
MIN_SIZE = 0.001  #: m, smallest size entry of an object: below a millimetre it is a typo
MAX_SIZE = 5.0  #: m, largest size entry: larger than any lab obstacle, smaller than the world
MAX_POSITION = 100.0  #: m, |coordinate| of a position or SSV point
MAX_SPEED = 5.0  #: m/s, |velocity component|: a running person
MAX_RADIUS = 2.0  #: m, radius of a run-time SSV part
MAX_YAW = 2.0 * math.pi  #: rad, |yaw|
MAX_ITEMS_LISTED = 20_000  #: items of a list reply (scenario objects <= 10,000 plus run-time ones)

#: an id: a letter or digit, then letters, digits, _ . : - (printable in a terminal and a key chunk)
ID_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:\-]{0,63}")


@dataclass(frozen=True)
class Ident(Spec):
    """An obstacle id: ``ID_RE``, at most ``msgs.MAX_ID_LEN`` characters."""

    def check(self, value: Any, where: str) -> str:
        s = Str(msgs.MAX_ID_LEN).check(value, where)
        if not ID_RE.fullmatch(s):
            raise MessageError(
                "bad_value",
                f"{where}: an id is a letter or digit followed by "
                f"letters, digits, '_', '.', ':' or '-', got {s!r}",
            )
        return s

    def json_schema(self) -> dict:
        return {"type": "string", "pattern": ID_RE.pattern, "maxLength": msgs.MAX_ID_LEN}

    def describe(self) -> str:
        return f"id matching {ID_RE.pattern}"


def _check_object_sizes(obj: dict, where: str) -> None:
    n = SIZE_LEN[obj["shape"]]
    got = obj["size"].shape[0]
    if got != n:
        raise MessageError(
            "wrong_size",
            f"{where}.size: a {obj['shape']} needs {n} sizes "
            f"({', '.join(SIZE_NAMES[obj['shape']])}), got {got}",
        )


def _check_part_points(part: dict, where: str) -> None:
    k = CORE_POINTS[part["type"]]
    got = part["points"].shape[0]
    if got != k:
        raise MessageError(
            "wrong_size", f"{where}.points: a {part['type']} SSV needs {k} points, got {got}"
        )


_ID = Ident()
_OBJECT = Struct(
    "runtime_object",
    {
        "id": Field(_ID),
        "shape": Field(Str(choices=tuple(SIZE_LEN))),
        "size": Field(FloatArray((None,), MIN_SIZE, MAX_SIZE, max_len=3, min_len=1), "m"),
        "position": Field(
            FloatArray((3,), -MAX_POSITION, MAX_POSITION), "m", "footprint centre, world frame, now"
        ),
        "yaw": Field(Float(-MAX_YAW, MAX_YAW), "rad", required=False),
        "velocity": Field(FloatArray((3,), -MAX_SPEED, MAX_SPEED), "m/s", required=False),
    },
    post=_check_object_sizes,
)
_PART = Struct(
    "runtime_ssv_part",
    {
        "type": Field(Str(choices=tuple(CORE_POINTS))),
        "points": Field(
            FloatArray((None, 3), -MAX_POSITION, MAX_POSITION, max_len=3, min_len=1), "m"
        ),
        "radius": Field(Float(0.0, MAX_RADIUS, lo_open=True), "m"),
    },
    post=_check_part_points,
)
_HEAD = {"schema": Field(Str(64)), "op": Field(Str(choices=OPS))}
#: op -> the Struct of its request: exactly these fields, nothing else
_OP_STRUCTS: dict[str, Struct] = {
    "add_object": Struct("add_object_request", _HEAD | {"object": Field(_OBJECT)}),
    "add_ssv": Struct(
        "add_ssv_request",
        _HEAD | {"id": Field(_ID), "parts": Field(ListOf(_PART, MAX_REQUEST_PARTS, 1))},
    ),
    # any id of the scenario file may be removed, so remove takes any short string
    "remove": Struct("remove_request", _HEAD | {"id": Field(Str(msgs.MAX_ID_LEN))}),
    "clear": Struct("clear_request", _HEAD | {"all": Field(Bool(), required=False)}),
    "list": Struct("list_request", dict(_HEAD)),
}

# ---- parsed requests -----------------------------------------------------------------------------


@dataclass(frozen=True)
class AddObject:
    """Add a real object; ``obj.appear_at`` is 0 here: the service sets it to the arrival time."""

    obj: RealObject
    op: str = "add_object"


@dataclass(frozen=True)
class AddSSV:
    """Add an obstacle that exists only as SSVs (world frame)."""

    id: str
    parts: tuple[SSV, ...]
    op: str = "add_ssv"


@dataclass(frozen=True)
class Remove:
    id: str
    op: str = "remove"


@dataclass(frozen=True)
class Clear:
    """Remove the run-time objects and SSV obstacles; with ``all`` the scenario's objects too."""

    all: bool = False
    op: str = "clear"


@dataclass(frozen=True)
class ListItems:
    op: str = "list"


Request = AddObject | AddSSV | Remove | Clear | ListItems


def _lists(v: Any) -> Any:
    """numpy arrays (from the field checks) back to nested lists, for the scenario-file parsers."""
    return v.tolist() if hasattr(v, "tolist") else v


def validate_request(value: Any) -> Request:
    """A request from its unpacked form; MessageError (``KEY_REQUEST``) says what is wrong."""
    try:
        if not isinstance(value, Mapping):
            raise MessageError("not_a_map", f"a request must be a map, got {type(value).__name__}")
        schema = value.get("schema")
        if schema is None:
            raise MessageError("unknown_schema", "schema: missing")
        if schema != REQUEST_SCHEMA:
            if isinstance(schema, str) and schema.startswith("lola.obstacle_request/"):
                raise MessageError(
                    "unsupported_version",
                    f"schema: {schema[:64]!r}; this code reads {REQUEST_SCHEMA!r}",
                )
            raise MessageError(
                "unknown_schema", f"schema: must be {REQUEST_SCHEMA!r}, got {schema!r:.64}"
            )
        op = value.get("op")
        if op is None:
            raise MessageError("missing_field", f"op: required, one of {list(OPS)}")
        if not isinstance(op, str) or op not in _OP_STRUCTS:  # a list or map op is unhashable
            raise MessageError("bad_value", f"op: must be one of {list(OPS)}, got {op!r:.64}")
        body = _OP_STRUCTS[op].check(value, "")
        if op == "add_object":
            raw = {k: _lists(v) for k, v in body["object"].items() if v is not None}
            try:
                return AddObject(parse_object(raw, "request"))
            except ScenarioError as exc:  # every problem, on one line
                raise MessageError("bad_value", "; ".join(str(exc).splitlines())) from None
        if op == "add_ssv":
            try:
                parts = tuple(
                    parse_ssv({k: _lists(v) for k, v in p.items()}, "request", f"parts[{i}]")
                    for i, p in enumerate(body["parts"])
                )
            except SSVModelError as exc:
                raise MessageError("bad_value", "; ".join(str(exc).splitlines())) from None
            return AddSSV(body["id"], parts)
        if op == "remove":
            return Remove(body["id"])
        if op == "clear":
            return Clear(bool(body["all"]))
        return ListItems()
    except MessageError as err:
        raise err.on(KEY_REQUEST, REQUEST_SCHEMA)


def parse_request(payload: Any) -> Request:
    """Unpack (bounded) and validate a request payload (bytes or zenoh ZBytes), or MessageError."""
    if payload is None:
        raise MessageError("not_msgpack", "the query carries no payload", KEY_REQUEST)
    try:
        value = msgs.unpack(payload, MAX_REQUEST_BYTES)
    except MessageError as err:
        raise err.on(KEY_REQUEST)
    return validate_request(value)


# ---- building requests (the client side) ---------------------------------------------------------


def _plain(obj: Any) -> Any:
    """msgpack's fallback: numpy arrays and scalars, tuples -> lists and numbers."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, default=_plain, use_bin_type=True)


def add_object_request(
    id: str,
    shape: str,
    size: Sequence[float],
    position: Sequence[float],
    yaw: float = 0.0,
    velocity: Sequence[float] | None = None,
) -> dict:
    """The request to add a real object (its values are checked by the perception process)."""
    obj: dict[str, Any] = {
        "id": id,
        "shape": shape,
        "size": list(size),
        "position": list(position),
        "yaw": yaw,
    }
    if velocity is not None:
        obj["velocity"] = list(velocity)
    return {"schema": REQUEST_SCHEMA, "op": "add_object", "object": obj}


def add_ssv_request(id: str, parts: Sequence[Mapping[str, Any]]) -> dict:
    """The request to add an SSV obstacle; parts are {type, points, radius} tables, world frame."""
    return {"schema": REQUEST_SCHEMA, "op": "add_ssv", "id": id, "parts": [dict(p) for p in parts]}


def remove_request(id: str) -> dict:
    return {"schema": REQUEST_SCHEMA, "op": "remove", "id": id}


def clear_request(all: bool = False) -> dict:  # noqa: A002 (the field's name)
    return {"schema": REQUEST_SCHEMA, "op": "clear", "all": bool(all)}


def list_request() -> dict:
    return {"schema": REQUEST_SCHEMA, "op": "list"}


def encode_request(request: Mapping[str, Any]) -> bytes:
    """The payload of a request; raises MessageError(too_large) above ``MAX_REQUEST_BYTES``."""
    data = _pack(dict(request))
    if len(data) > MAX_REQUEST_BYTES:
        raise MessageError(
            "too_large",
            f"request of {len(data)} bytes exceeds the limit of {MAX_REQUEST_BYTES}",
            KEY_REQUEST,
        )
    return data


# ---- replies -------------------------------------------------------------------------------------

#: what a listed item is
ITEM_KINDS = ("object", "ssv")
ITEM_ORIGINS = ("scenario", "runtime")
#: pending: appears later; present: in the world; vanished: gone from the world, still sensed
#: (latency)
ITEM_STATES = ("pending", "present", "vanished")

_ITEM_PART = Struct(
    "listed_ssv_part",
    {
        "type": Field(Str(choices=tuple(CORE_POINTS))),
        "points": Field(
            FloatArray((None, 3), -msgs.MAX_COORD, msgs.MAX_COORD, max_len=3, min_len=1), "m"
        ),
        "radius": Field(Float(0.0, 100.0), "m"),
    },
    post=_check_part_points,
)
_ITEM = Struct(
    "listed_item",
    {
        "id": Field(Str(msgs.MAX_ID_LEN)),
        "kind": Field(Str(choices=ITEM_KINDS)),
        "origin": Field(Str(choices=ITEM_ORIGINS)),
        "state": Field(Str(choices=ITEM_STATES)),
        "shape": Field(Str(choices=tuple(SIZE_LEN)), required=False),
        "size": Field(
            FloatArray((None,), 0.0, 100.0, lo_open=True, max_len=3, min_len=1), "m", required=False
        ),
        "position": Field(
            FloatArray((3,), -msgs.MAX_COORD, msgs.MAX_COORD),
            "m",
            "now (pending: where it appears)",
            required=False,
        ),
        "yaw": Field(Float(-100.0, 100.0), "rad", required=False),
        "velocity": Field(FloatArray((3,), -100.0, 100.0), "m/s", required=False),
        "appear_at": Field(Float(-1.0e10, 1.0e10), "s", required=False),
        "vanish_at": Field(Float(-1.0e10, 1.0e10), "s", required=False),
        "parts": Field(
            ListOf(_ITEM_PART, msgs.MAX_PARTS, 1), "", "its SSVs as sensed now", required=False
        ),
    },
)
_REPLY = Struct(
    "obstacle_reply",
    {
        "schema": Field(Str(64)),
        "t": Field(Float(-1.0e10, 1.0e10), "s", "group time when the request was handled"),
        "ok": Field(Bool()),
        "op": Field(Str(32)),
        "detail": Field(Str(msgs.MAX_DETAIL_LEN, allow_empty=True)),
        "reason": Field(Str(choices=tuple(msgs.REASONS)), required=False),
        "ids": Field(ListOf(Str(msgs.MAX_ID_LEN), MAX_ITEMS_LISTED)),
        "items": Field(ListOf(_ITEM, MAX_ITEMS_LISTED), required=False),
    },
)


@dataclass(frozen=True)
class Reply:
    """What happened to a request: ``ok``, a human-readable ``detail``, the ``reason`` code of a
    refusal, the ids it touched and, for ``list``, the items."""

    ok: bool
    op: str
    detail: str
    t: float = 0.0
    reason: str | None = None
    ids: tuple[str, ...] = ()
    items: tuple[dict, ...] | None = None

    @classmethod
    def refused(cls, op: str, error: MessageError, t: float = 0.0) -> Reply:
        return cls(False, op, error.detail[: msgs.MAX_DETAIL_LEN], t, error.reason)

    def to_message(self) -> dict:
        out: dict[str, Any] = {
            "schema": REPLY_SCHEMA,
            "t": float(self.t),
            "ok": self.ok,
            "op": self.op,
            "detail": self.detail[: msgs.MAX_DETAIL_LEN],
            "ids": list(self.ids),
        }
        if self.reason is not None:
            out["reason"] = self.reason
        if self.items is not None:
            out["items"] = list(self.items)
        return out


def encode_reply(reply: Reply) -> bytes:
    """The payload of a reply, validated first so that the service finds its own mistakes."""
    msg = reply.to_message()
    _REPLY.check(msg, "")
    data = _pack({k: v for k, v in msg.items() if v is not None})
    if len(data) > MAX_REPLY_BYTES:
        raise MessageError(
            "too_large",
            f"reply of {len(data)} bytes exceeds the limit of {MAX_REPLY_BYTES}",
            KEY_REQUEST,
        )
    return data


def decode_reply(payload: Any) -> Reply:
    """A reply from its payload (bounded unpack, every field checked); raises MessageError."""
    try:
        value = msgs.unpack(payload, MAX_REPLY_BYTES)
        if not isinstance(value, Mapping):
            raise MessageError("not_a_map", f"a reply must be a map, got {type(value).__name__}")
        if value.get("schema") != REPLY_SCHEMA:
            raise MessageError(
                "unknown_schema",
                f"schema: must be {REPLY_SCHEMA!r}, got {value.get('schema')!r:.64}",
            )
        body = _REPLY.check(value, "")
    except MessageError as err:
        raise err.on(KEY_REQUEST, REPLY_SCHEMA)
    items = None
    if body["items"] is not None:
        items = tuple({k: v for k, v in it.items() if v is not None} for it in body["items"])
    return Reply(
        body["ok"], body["op"], body["detail"], body["t"], body["reason"], tuple(body["ids"]), items
    )
