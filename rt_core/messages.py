"""Message schemas of the group's zenoh channels: msgpack encoding and validating, bounded decoders.

Every message is a msgpack map with ``"schema": "lola.<name>/<version>"`` and ``"t"`` (seconds on
the group's clock: simulation time in lockstep mode, ``time.time()`` in real-time mode). The
schemas are declared once, as data (``SCHEMAS``); the validator, the JSON Schema the recorder
writes to MCAP and the field tables of docs/channels.md all follow from that declaration.

Why the decoders are strict: the controller and the planner act on what they receive, so a
message that is malformed, non-finite, out of range, of an unknown version or on the wrong
channel is rejected whole, with a ``MessageError`` naming the field and one reason code
(``REASONS``). A ``Rejections`` counter keeps the per-channel, per-reason counts that a process
reports on ``lola/sys/**`` and the run report sums into ``inputs.rejected``.

Why the unpacker is bounded: msgpack headers can claim 4 G elements in five bytes and a byte of
``0x90`` becomes a 56-byte Python list. Each channel has a byte limit, the unpacker limits
element counts and strings, and a container budget (payload bytes / 16) bounds the number of
lists and maps, so that no payload can make a process allocate more than a small multiple of
its own size.

Plan messages (``lola/plan/step``) are validated by the planner's code: it registers its decoder
with ``register_decoder("lola.plan_step/1", fn)``; when nobody has registered yet, the decoder
imports ``rt_core.walking.step_plan`` once, which is expected to register itself.
"""

from __future__ import annotations

import importlib
import logging
import math
import re
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from rt_core.model.ssv_model import SSV

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# keys
# ---------------------------------------------------------------------------------------------

KEY_WORLD_OBJECTS = "lola/world/objects"
KEY_OBSTACLES = "lola/env/obstacles"
KEY_WALK = "lola/cmd/walk"
KEY_PLAN_REQUEST = "lola/plan/request"
KEY_PLAN_STEP = "lola/plan/step"
KEY_TELEMETRY = "lola/ctrl/telemetry"
KEY_TRUTH = "lola/sim/truth"
KEY_EVENTS = "lola/sim/events"
KEY_PLAN_STATS = "lola/plan/stats"
KEY_RUN_INFO = "lola/run/info"
KEY_START = "lola/sys/start"
KEY_STOP = "lola/sys/stop"
KEY_ALL = "lola/**"
_SYS_KINDS = ("heartbeat", "status", "rejected")


def sys_key(kind: str, process: str) -> str:
    """``lola/sys/<kind>/<process>`` for kind in heartbeat, status, rejected."""
    if kind not in _SYS_KINDS:
        raise ValueError(f"sys key kind must be one of {_SYS_KINDS}, got {kind!r}")
    if not _PROCESS_RE.fullmatch(process or ""):
        raise ValueError(f"process name must match {_PROCESS_RE.pattern}, got {process!r}")
    return f"lola/sys/{kind}/{process}"


# ---------------------------------------------------------------------------------------------
# limits
# ---------------------------------------------------------------------------------------------

MAX_OBSTACLES = 10_000  #: obstacles in one snapshot
MAX_PARTS = 64  #: SSV parts of one obstacle
MAX_OBJECTS = 10_000  #: real objects in one world snapshot
MAX_BATCH = 1_000  #: controller cycles in one telemetry message (2 s at 2 ms)
MAX_STAGES = 16  #: named compute stages in telemetry
MAX_CONTACTS = 1_000  #: body pairs in one truth message
MAX_ID_LEN = 64  #: characters of an id, process or body name
MAX_DETAIL_LEN = 1_000  #: characters of a free-text detail
MAX_COORD = 1.0e4  #: |coordinate| in m: anything farther is a unit or frame error
#: the distance reported when there is nothing to measure against (no obstacle in range), m
NO_DISTANCE = 1.0e3
_MIN_DISTANCE = -10.0  # m: deeper penetration than this is impossible for a 1.8 m robot

#: byte limits of one payload per schema name; at the extreme they bind before the count limits
#: (10,000 obstacles of 64 triangle parts would be 70 MB; 8 MiB holds ~75,000 triangle parts)
MAX_BYTES: dict[str, int] = {
    "world_objects": 8 * 1024 * 1024,
    "obstacles": 8 * 1024 * 1024,
    "walk_cmd": 4 * 1024,
    "plan_request": 4 * 1024,
    "plan_step": 1024 * 1024,
    "telemetry": 4 * 1024 * 1024,
    "sim_truth": 256 * 1024,
    "heartbeat": 4 * 1024,
    "status": 256 * 1024,
    "rejected": 16 * 1024,
    "sim_event": 16 * 1024,
    "start": 4 * 1024,
    "stop": 4 * 1024,
    "plan_stats": 4 * 1024,
    "run_info": 256 * 1024,
}
_MAX_ARRAY = 100_000
SMALL_ARRAY = (
    64  # numbers up to which FloatArray checks a nested list in Python (FloatArray._small_valid)
)
_MAX_MAP = 4_096
_MAX_STR = 64 * 1024
_CONTAINER_BYTES = 16  # at most one list or map per this many payload bytes

_PROCESS_RE = re.compile(r"[a-z0-9_\-]{1,64}")
_SCHEMA_RE = re.compile(r"lola\.([a-z][a-z0-9_]*)/([0-9]{1,6})")

# ---------------------------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------------------------

#: every rejection reason, with what it means
REASONS: dict[str, str] = {
    "too_large": "payload larger than the channel's byte limit, or too many elements",
    "not_msgpack": "the payload is not one complete msgpack value",
    "not_a_map": "the message is not a map",
    "duplicate_key": "a map holds the same key twice",
    "unknown_channel": "the key expression is not a channel of the group",
    "unknown_schema": "the schema field is missing, malformed or names no known schema",
    "unsupported_version": "a known schema, but a version this code does not read",
    "wrong_channel": "the schema does not belong on this channel (or the process in the key differs)",
    "missing_field": "a required field is absent",
    "unknown_field": "a field the schema does not define",
    "wrong_type": "a field has the wrong type",
    "wrong_size": "an array has the wrong length or shape",
    "too_many": "a list exceeds its bound (obstacles, parts, cycles, ...)",
    "not_finite": "NaN or infinity where a number is needed",
    "out_of_range": "a number outside its physical range (e.g. a negative radius)",
    "bad_value": "a value outside its set of choices, or inconsistent with another field",
    "duplicate_id": "two entries carry the same id",
    "no_decoder": "no decoder is registered for this schema",
    "invalid": "the registered decoder rejected the message",
}


class MessageError(ValueError):
    """A rejected message: ``reason`` is one of ``REASONS``, ``detail`` names the field and the value."""

    def __init__(
        self, reason: str, detail: str, channel: str | None = None, schema: str | None = None
    ):
        assert reason in REASONS, reason
        self.reason = reason
        self.detail = detail
        self.channel = channel
        self.schema = schema
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.channel}: " if self.channel else ""
        return f"{where}{self.reason}: {self.detail}"

    def on(self, channel: str | None, schema: str | None = None) -> MessageError:
        """The same error, tagged with the channel (and schema) it arrived on."""
        self.channel = channel if self.channel is None else self.channel
        self.schema = schema if self.schema is None else self.schema
        self.args = (self._text(),)
        return self


# ---------------------------------------------------------------------------------------------
# the field types
# ---------------------------------------------------------------------------------------------

_INT_TYPES = (int, np.integer)
_REAL_TYPES = (int, float, np.integer, np.floating)


def _is_real(x: object) -> bool:
    return isinstance(x, _REAL_TYPES) and not isinstance(x, (bool, np.bool_))


def _is_int(x: object) -> bool:
    return isinstance(x, _INT_TYPES) and not isinstance(x, (bool, np.bool_))


def _short(x: object, n: int = 60) -> str:
    s = repr(x)
    return s if len(s) <= n else s[: n - 3] + "..."


def _num_text(x: float) -> str:
    if isinstance(x, int) and x >= 2**20 and x & (x - 1) == 0:
        return f"2^{x.bit_length() - 1}"
    return str(x) if isinstance(x, int) else f"{x:g}"


def _range_text(lo: float | None, hi: float | None, lo_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {_num_text(lo)}")
    if hi is not None:
        parts.append(f"<= {_num_text(hi)}")
    return " and ".join(parts)


class Spec:
    """A field type: ``check`` returns the normalized value or raises MessageError."""

    def check(self, value: Any, where: str) -> Any:
        raise NotImplementedError

    def json_schema(self) -> dict:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError


@dataclass(frozen=True)
class Float(Spec):
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False

    def check(self, value: Any, where: str) -> float:
        if not _is_real(value):
            raise MessageError("wrong_type", f"{where}: must be a number, got {_short(value)}")
        x = float(value)
        if not math.isfinite(x):
            raise MessageError("not_finite", f"{where}: must be finite, got {x!r}")
        if (self.lo is not None and (x < self.lo or (self.lo_open and x == self.lo))) or (
            self.hi is not None and x > self.hi
        ):
            raise MessageError(
                "out_of_range",
                f"{where}: must be {_range_text(self.lo, self.hi, self.lo_open)}, got {x!r}",
            )
        return x

    def json_schema(self) -> dict:
        s: dict[str, Any] = {"type": "number"}
        if self.lo is not None:
            s["exclusiveMinimum" if self.lo_open else "minimum"] = self.lo
        if self.hi is not None:
            s["maximum"] = self.hi
        return s

    def describe(self) -> str:
        r = _range_text(self.lo, self.hi, self.lo_open)
        return "float" + (f", {r}" if r else "")


@dataclass(frozen=True)
class Int(Spec):
    lo: int | None = None
    hi: int | None = None

    def check(self, value: Any, where: str) -> int:
        if not _is_int(value):
            raise MessageError("wrong_type", f"{where}: must be an integer, got {_short(value)}")
        x = int(value)
        if (self.lo is not None and x < self.lo) or (self.hi is not None and x > self.hi):
            raise MessageError(
                "out_of_range", f"{where}: must be {_range_text(self.lo, self.hi, False)}, got {x}"
            )
        return x

    def json_schema(self) -> dict:
        s: dict[str, Any] = {"type": "integer"}
        if self.lo is not None:
            s["minimum"] = self.lo
        if self.hi is not None:
            s["maximum"] = self.hi
        return s

    def describe(self) -> str:
        r = _range_text(self.lo, self.hi, False)
        return "int" + (f", {r}" if r else "")


@dataclass(frozen=True)
class Bool(Spec):
    def check(self, value: Any, where: str) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            raise MessageError("wrong_type", f"{where}: must be true or false, got {_short(value)}")
        return bool(value)

    def json_schema(self) -> dict:
        return {"type": "boolean"}

    def describe(self) -> str:
        return "bool"


@dataclass(frozen=True)
class Str(Spec):
    max_len: int = MAX_ID_LEN
    choices: tuple[str, ...] | None = None
    allow_empty: bool = False

    def check(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise MessageError("wrong_type", f"{where}: must be a string, got {_short(value)}")
        if self.choices is not None:
            if value not in self.choices:
                raise MessageError(
                    "bad_value",
                    f"{where}: must be one of {list(self.choices)}, got {_short(value)}",
                )
            return value
        if not value and not self.allow_empty:
            raise MessageError("bad_value", f"{where}: must not be empty")
        if len(value) > self.max_len:
            raise MessageError(
                "too_many", f"{where}: at most {self.max_len} characters, got {len(value)}"
            )
        return value

    def json_schema(self) -> dict:
        if self.choices is not None:
            return {"type": "string", "enum": list(self.choices)}
        return {"type": "string", "maxLength": self.max_len}

    def describe(self) -> str:
        if self.choices is not None:
            return " \\| ".join(self.choices)
        return f"string, <= {self.max_len} chars"


def _dims_text(shape: tuple[int | None, ...], max_len: int) -> str:
    return " x ".join(f"n<={max_len}" if d is None else str(d) for d in shape)


@dataclass(frozen=True)
class FloatArray(Spec):
    """A numeric array of a fixed shape; the first dimension may be variable (None). -> float64 ndarray."""

    shape: tuple[int | None, ...]
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    max_len: int = _MAX_ARRAY
    min_len: int = 0

    def check(self, value: Any, where: str) -> np.ndarray:
        if isinstance(value, np.ndarray):
            if value.dtype.kind not in "iuf":
                raise MessageError(
                    "wrong_type", f"{where}: must hold numbers, got an array of {value.dtype}"
                )
            arr = value.astype(float)
            self._check_shape(arr.shape, where)
        else:
            arr = self._small_valid(value)
            if arr is not None:
                return arr
            arr = self._from_nested(value, where)
        bad = ~np.isfinite(arr)
        if bad.any():
            i = tuple(int(k) for k in np.argwhere(bad)[0])
            raise MessageError("not_finite", f"{where}{list(i)}: must be finite, got {arr[i]!r}")
        for limit, is_lo in ((self.lo, True), (self.hi, False)):
            if limit is None:
                continue
            if is_lo:
                bad = arr <= limit if self.lo_open else arr < limit
            else:
                bad = arr > limit
            if bad.any():
                i = tuple(int(k) for k in np.argwhere(bad)[0])
                raise MessageError(
                    "out_of_range",
                    f"{where}{list(i)}: must be {_range_text(self.lo, self.hi, self.lo_open)}, got {float(arr[i])!r}",
                )
        return arr

    def _small_valid(self, value: Any) -> np.ndarray | None:
        """The array of a small valid nested list (at most SMALL_ARRAY numbers, one or two levels),
        checked element by element in Python; None when it is not one (too large, or anything
        wrong: the general path then names what). An SSV's points (3 x 3) take 2 us this way
        against 10 us through numpy's reductions, which made a 1,000-obstacle snapshot cost 15 ms."""
        if type(value) is not list or len(self.shape) > 2:
            return None
        n = len(value)
        if (
            n != self.shape[0]
            if self.shape[0] is not None
            else not self.min_len <= n <= self.max_len
        ):
            return None
        if len(self.shape) == 2:
            m = self.shape[1]
            if m is None or n * m > SMALL_ARRAY:
                return None
            flat = []
            for row in value:
                if type(row) is not list or len(row) != m:
                    return None
                flat += row
        else:
            if n > SMALL_ARRAY:
                return None
            flat = value
        lo, hi, lo_open = self.lo, self.hi, self.lo_open
        try:
            for x in flat:
                tx = type(x)
                if (tx is not float and tx is not int) or not math.isfinite(x):
                    return None
                if lo is not None and (x <= lo if lo_open else x < lo):
                    return None
                if hi is not None and x > hi:
                    return None
            arr = np.array(flat, dtype=float)
        except OverflowError:  # an int beyond float's range
            return None
        return arr.reshape(n, self.shape[1]) if len(self.shape) == 2 else arr

    def _check_shape(self, shape: tuple[int, ...], where: str) -> None:
        if len(shape) != len(self.shape):
            raise MessageError(
                "wrong_size",
                f"{where}: must be {_dims_text(self.shape, self.max_len)}, got shape {shape}",
            )
        for k, (got, want) in enumerate(zip(shape, self.shape)):
            if want is None:
                if got > self.max_len:
                    raise MessageError(
                        "too_many", f"{where}: at most {self.max_len} entries, got {got}"
                    )
                if got < self.min_len:
                    raise MessageError(
                        "wrong_size", f"{where}: at least {self.min_len} entries, got {got}"
                    )
            elif got != want:
                raise MessageError(
                    "wrong_size",
                    f"{where}: must be {_dims_text(self.shape, self.max_len)}, got shape {shape}",
                )

    def _from_nested(self, value: Any, where: str) -> np.ndarray:
        flat: list[float] = []

        def walk(v: Any, depth: int, path: str) -> int:
            if not isinstance(v, (list, tuple)):
                raise MessageError("wrong_type", f"{path}: must be a list, got {_short(v)}")
            want = self.shape[depth]
            n = len(v)
            if want is None:
                if n > self.max_len:
                    raise MessageError(
                        "too_many", f"{path}: at most {self.max_len} entries, got {n}"
                    )
                if n < self.min_len:
                    raise MessageError(
                        "wrong_size", f"{path}: at least {self.min_len} entries, got {n}"
                    )
            elif n != want:
                raise MessageError("wrong_size", f"{path}: must have {want} entries, got {n}")
            if depth == len(self.shape) - 1:
                for i, x in enumerate(v):
                    tx = type(x)
                    if tx is not float and tx is not int and not _is_real(x):
                        raise MessageError(
                            "wrong_type", f"{path}[{i}]: must be a number, got {_short(x)}"
                        )
                flat.extend(v)
            else:
                for i, row in enumerate(v):
                    walk(row, depth + 1, f"{path}[{i}]")
            return n

        n0 = walk(value, 0, where)
        dims = [n0, *self.shape[1:]]
        try:
            arr = np.array(flat, dtype=float)
        except OverflowError:
            raise MessageError("out_of_range", f"{where}: a number is too large") from None
        return arr.reshape(dims)

    def json_schema(self) -> dict:
        s: dict[str, Any] = {"type": "number"}
        for dim in reversed(self.shape):
            s = {"type": "array", "items": s}
            if dim is None:
                s["maxItems"] = self.max_len
                if self.min_len:
                    s["minItems"] = self.min_len
            else:
                s["minItems"] = s["maxItems"] = dim
        return s

    def describe(self) -> str:
        r = _range_text(self.lo, self.hi, self.lo_open)
        return f"float[{_dims_text(self.shape, self.max_len)}]" + (f", {r}" if r else "")


@dataclass(frozen=True)
class IntArray(Spec):
    """A 1-D integer array of variable length. -> int64 ndarray."""

    lo: int = 0
    hi: int = 2**62
    max_len: int = _MAX_ARRAY

    def check(self, value: Any, where: str) -> np.ndarray:
        if isinstance(value, np.ndarray):
            if value.dtype.kind not in "iu" or value.ndim != 1:
                raise MessageError(
                    "wrong_type",
                    f"{where}: must be a 1-D integer array, got {value.dtype} {value.shape}",
                )
            items: Sequence[Any] = value.tolist()
        elif isinstance(value, (list, tuple)):
            items = value
        else:
            raise MessageError(
                "wrong_type", f"{where}: must be a list of integers, got {_short(value)}"
            )
        if len(items) > self.max_len:
            raise MessageError(
                "too_many", f"{where}: at most {self.max_len} entries, got {len(items)}"
            )
        for i, x in enumerate(items):
            if type(x) is not int and not _is_int(x):
                raise MessageError(
                    "wrong_type", f"{where}[{i}]: must be an integer, got {_short(x)}"
                )
            if not self.lo <= x <= self.hi:
                raise MessageError(
                    "out_of_range",
                    f"{where}[{i}]: must be {_range_text(self.lo, self.hi, False)}, got {x}",
                )
        return np.array(items, dtype=np.int64)

    def json_schema(self) -> dict:
        return {
            "type": "array",
            "items": {"type": "integer", "minimum": self.lo, "maximum": self.hi},
            "maxItems": self.max_len,
        }

    def describe(self) -> str:
        return f"int[n<={self.max_len}], {_range_text(self.lo, self.hi, False)}"


@dataclass(frozen=True)
class ListOf(Spec):
    item: Spec
    max_len: int
    min_len: int = 0

    def check(self, value: Any, where: str) -> list:
        if not isinstance(value, (list, tuple)):
            raise MessageError("wrong_type", f"{where}: must be a list, got {_short(value)}")
        if len(value) > self.max_len:
            raise MessageError(
                "too_many", f"{where}: at most {self.max_len} entries, got {len(value)}"
            )
        if len(value) < self.min_len:
            raise MessageError(
                "wrong_size", f"{where}: at least {self.min_len} entries, got {len(value)}"
            )
        return [self.item.check(v, f"{where}[{i}]") for i, v in enumerate(value)]

    def json_schema(self) -> dict:
        s = {"type": "array", "items": self.item.json_schema(), "maxItems": self.max_len}
        if self.min_len:
            s["minItems"] = self.min_len
        return s

    def describe(self) -> str:
        inner = self.item.name if isinstance(self.item, Struct) else self.item.describe()
        return f"list of {inner}, {self.min_len}..{self.max_len}"


@dataclass(frozen=True)
class MapOf(Spec):
    """A map from short names to values of one type (compute stages, rejection counts)."""

    value: Spec
    max_len: int
    key_max_len: int = MAX_ID_LEN

    def check(self, value: Any, where: str) -> dict:
        if not isinstance(value, Mapping):
            raise MessageError("wrong_type", f"{where}: must be a map, got {_short(value)}")
        if len(value) > self.max_len:
            raise MessageError(
                "too_many", f"{where}: at most {self.max_len} entries, got {len(value)}"
            )
        out = {}
        for k, v in value.items():
            if not isinstance(k, str) or not k or len(k) > self.key_max_len:
                raise MessageError(
                    "wrong_type",
                    f"{where}: keys must be strings of 1..{self.key_max_len} chars, got {_short(k)}",
                )
            out[k] = self.value.check(v, f"{where}.{k}")
        return out

    def json_schema(self) -> dict:
        return {
            "type": "object",
            "additionalProperties": self.value.json_schema(),
            "maxProperties": self.max_len,
        }

    def describe(self) -> str:
        return f"map name -> ({self.value.describe()}), <= {self.max_len} entries"


@dataclass(frozen=True)
class Field:
    spec: Spec
    unit: str = ""
    doc: str = ""
    required: bool = True


@dataclass(frozen=True)
class Struct(Spec):
    """A map with named fields; absent optional fields come out as None. ``post`` checks across fields."""

    name: str
    fields: dict[str, Field]
    post: Callable[[dict, str], None] | None = None
    doc: str = ""

    def check(self, value: Any, where: str) -> dict:
        if type(value) is not dict and not isinstance(value, Mapping):  # (the ABC check is slow)
            raise MessageError(
                "wrong_type",
                f"{where or 'message'}: must be a map ({self.name}), got {_short(value)}",
            )
        prefix = f"{where}." if where else ""
        fields = self.fields
        for k in value:
            if type(k) is not str and not isinstance(k, str):
                raise MessageError(
                    "wrong_type",
                    f"{where or 'message'}: field names must be strings, got {_short(k)}",
                )
            if k not in fields:
                raise MessageError("unknown_field", f"{prefix}{k}: not a field of {self.name}")
        out: dict[str, Any] = {}
        for name, f in self.fields.items():
            v = value.get(name)
            if v is None:
                if f.required:
                    raise MessageError("missing_field", f"{prefix}{name}: required by {self.name}")
                out[name] = None
                continue
            out[name] = f.spec.check(v, prefix + name)
        if self.post is not None:
            self.post(out, where)
        return out

    def json_schema(self) -> dict:
        props = {}
        for name, f in self.fields.items():
            s = dict(f.spec.json_schema())
            desc = " ".join(x for x in (f.doc, f"[{f.unit}]" if f.unit else "") if x)
            if desc:
                s["description"] = desc
            props[name] = s
        out: dict[str, Any] = {
            "type": "object",
            "title": self.name,
            "properties": props,
            "required": [n for n, f in self.fields.items() if f.required],
            "additionalProperties": False,
        }
        if self.doc:
            out["description"] = self.doc
        return out

    def describe(self) -> str:
        return self.name

    def nested(self) -> Iterator[Struct]:
        """This struct and every struct reachable from its fields, each once."""
        seen: set[str] = set()

        def visit(s: Spec) -> Iterator[Struct]:
            if isinstance(s, Struct):
                if s.name in seen:
                    return
                seen.add(s.name)
                yield s
                for f in s.fields.values():
                    yield from visit(f.spec)
            elif isinstance(s, ListOf):
                yield from visit(s.item)
            elif isinstance(s, MapOf):
                yield from visit(s.value)

        yield from visit(self)


# ---------------------------------------------------------------------------------------------
# the schemas
# ---------------------------------------------------------------------------------------------

_coord = FloatArray((3,), -MAX_COORD, MAX_COORD)
_time = Float(-1.0e10, 1.0e10)
_ident = Str(MAX_ID_LEN)
_process = Str(MAX_ID_LEN)
_distance = Float(_MIN_DISTANCE, NO_DISTANCE)
_CORE_POINTS = {"point": 1, "line": 2, "triangle": 3}
_SIZE_LEN = {"box": 3, "prism": 3, "cylinder": 2, "sphere": 1}


def _check_part(part: dict, where: str) -> None:
    k = _CORE_POINTS[part["type"]]
    if part["points"].shape[0] != k:
        raise MessageError(
            "wrong_size",
            f"{where}.points: a {part['type']} SSV needs {k} points, got {part['points'].shape[0]}",
        )


_part = Struct(
    "ssv_part",
    {
        "type": Field(Str(choices=tuple(_CORE_POINTS)), doc="the SSV's core"),
        "points": Field(
            FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=3, min_len=1),
            "m",
            "core points, world frame: 1, 2 or 3 by type",
        ),
        "radius": Field(Float(0.0, 100.0), "m", "radius of the swept sphere"),
    },
    post=_check_part,
    doc="one swept-sphere volume: a point, line or triangle swept by a sphere",
)


def _unique_ids(items: list[dict], where: str, list_name: str) -> None:
    seen: set[str] = set()
    for i, it in enumerate(items):
        if it["id"] in seen:
            raise MessageError(
                "duplicate_id", f"{where}{list_name}[{i}].id: {it['id']!r} appears twice"
            )
        seen.add(it["id"])


def _check_object(obj: dict, where: str) -> None:
    n = _SIZE_LEN[obj["shape"]]
    if obj["size"].shape[0] != n:
        raise MessageError(
            "wrong_size",
            f"{where}.size: a {obj['shape']} has {n} sizes, got {obj['size'].shape[0]}",
        )


_object = Struct(
    "world_object",
    {
        "id": Field(_ident, doc="unique name of the object"),
        "shape": Field(Str(choices=tuple(_SIZE_LEN))),
        "size": Field(
            FloatArray((None,), 0.0, 100.0, lo_open=True, max_len=3, min_len=1),
            "m",
            "box: depth x, width y, height z; prism: depth, base width, height; cylinder: radius, height; sphere: radius",
        ),
        "position": Field(_coord, "m", "centre of the footprint on the floor, world frame"),
        "yaw": Field(Float(-100.0, 100.0), "rad", "rotation about world z"),
        "velocity": Field(
            FloatArray((3,), -100.0, 100.0), "m/s", "constant velocity", required=False
        ),
        "ssv": Field(
            ListOf(_part, MAX_PARTS, 1),
            doc="hand-made SSV approximation for perception",
            required=False,
        ),
    },
    post=_check_object,
)

_pose = Struct(
    "pose",
    {
        "pos": Field(_coord, "m", "position, world frame"),
        "quat": Field(
            FloatArray((4,), -1.0 - 1e-6, 1.0 + 1e-6),
            "1",
            "orientation quaternion w, x, y, z (unit norm)",
        ),
    },
    post=lambda p, where: _check_unit(p["quat"], f"{where}.quat"),
)


def _check_unit(q: np.ndarray, where: str) -> None:
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-3:
        raise MessageError(
            "out_of_range", f"{where}: a quaternion must have unit norm, got norm {n:.6g}"
        )


#: telemetry fields that a controller may add for the report's plots (one entry per cycle)
_OPTIONAL_PER_CYCLE = (
    "support",
    "com_ref",
    "com_est",
    "zmp_ref",
    "zmp_meas",
    "r_ref",
    "l_ref",
    "r_est",
    "l_est",
)


def _per_cycle(msg: dict, where: str) -> None:
    n = msg["cycle"].shape[0]
    prefix = f"{where}." if where else ""
    for name in (
        "t_cycle",
        "wake_latency",
        "w0_F",
        "w1_F",
        "e_F",
        "d_obstacle",
        "d_self",
        "active_pairs",
    ) + _OPTIONAL_PER_CYCLE:
        if msg[name] is None:
            continue
        if msg[name].shape[0] != n:
            raise MessageError(
                "wrong_size", f"{prefix}{name}: one entry per cycle ({n}), got {msg[name].shape[0]}"
            )
    for stage, arr in msg["compute"].items():
        if arr.shape[0] != n:
            raise MessageError(
                "wrong_size",
                f"{prefix}compute.{stage}: one entry per cycle ({n}), got {arr.shape[0]}",
            )


def _check_walk(msg: dict, where: str) -> None:
    if not msg["stop"]:
        for name in ("steps", "step_length", "step_time"):
            if msg[name] is None:
                raise MessageError(
                    "missing_field", f"{name}: required by walk_cmd unless stop is true"
                )


def _envelope(
    name: str,
    fields: dict[str, Field],
    post: Callable[[dict, str], None] | None = None,
    doc: str = "",
) -> Struct:
    head = {
        "schema": Field(Str(64), doc=f"'lola.{name}/<version>'"),
        "t": Field(_time, "s", "time of the content on the group clock"),
    }
    return Struct(name, head | fields, post, doc)


@dataclass(frozen=True)
class Schema:
    """One message schema: its name, version, channel, byte limit and body."""

    name: str
    version: int
    key: str  # the channel; a trailing '*' stands for one chunk (the process name)
    body: Struct | None  # None: validated by a registered decoder
    publishers: str
    subscribers: str
    doc: str

    @property
    def id(self) -> str:
        return f"lola.{self.name}/{self.version}"

    @property
    def max_bytes(self) -> int:
        return MAX_BYTES[self.name]


def _ids_post(list_name: str) -> Callable[[dict, str], None]:
    return lambda msg, where: _unique_ids(msg[list_name], f"{where}." if where else "", list_name)


SCHEMAS: dict[str, Schema] = {
    s.id: s
    for s in [
        Schema(
            "world_objects",
            1,
            KEY_WORLD_OBJECTS,
            _envelope(
                "world_objects",
                {
                    "source": Field(_process, doc="who publishes the snapshot: scenario, cli, ..."),
                    "objects": Field(
                        ListOf(_object, MAX_OBJECTS),
                        doc="every real object of this source now in the world",
                    ),
                },
                _ids_post("objects"),
            ),
            "perception (scenario timeline and run-time objects)",
            "simhost",
            "Snapshot of the true geometry of the real objects of one source. Idempotent: the newest "
            "snapshot of a source replaces that source's previous one.",
        ),
        Schema(
            "obstacles",
            1,
            KEY_OBSTACLES,
            _envelope(
                "obstacles",
                {
                    "source": Field(
                        _process, doc="who publishes the snapshot: perception, cli, ..."
                    ),
                    "obstacles": Field(
                        ListOf(
                            Struct(
                                "obstacle",
                                {
                                    "id": Field(_ident, doc="unique name of the obstacle"),
                                    "parts": Field(
                                        ListOf(_part, MAX_PARTS, 1), doc="its SSV approximation"
                                    ),
                                    "stamp": Field(
                                        _time, "s", "when the geometry was sensed; age = t - stamp"
                                    ),
                                },
                            ),
                            MAX_OBSTACLES,
                        ),
                        doc="every obstacle of this source",
                    ),
                },
                _ids_post("obstacles"),
            ),
            "perception (also SSV-only obstacles added with lola obstacle)",
            "controller, planner",
            "Snapshot of all obstacles of one source as SSVs, in the world frame. Idempotent: the "
            "newest snapshot of a source replaces that source's previous one.",
        ),
        Schema(
            "walk_cmd",
            1,
            KEY_WALK,
            _envelope(
                "walk_cmd",
                {
                    "steps": Field(Int(0, 10_000), "1", "number of steps to walk", required=False),
                    "step_length": Field(
                        Float(-2.0, 2.0), "m", "forward length of each step", required=False
                    ),
                    "step_width": Field(
                        Float(0.0, 2.0, lo_open=True),
                        "m",
                        "lateral distance of the feet; absent: the planner's default",
                        required=False,
                    ),
                    "step_time": Field(
                        Float(0.0, 60.0, lo_open=True), "s", "duration of one step", required=False
                    ),
                    "turn": Field(
                        Float(-math.pi, math.pi),
                        "rad",
                        "yaw change per step; absent: 0",
                        required=False,
                    ),
                    "sideways": Field(
                        Float(-2.0, 2.0),
                        "m",
                        "lateral displacement per step; absent: 0",
                        required=False,
                    ),
                    "stop": Field(
                        Bool(),
                        doc="stop at the next possible step: the other fields may be absent",
                        required=False,
                    ),
                },
                _check_walk,
            ),
            "launcher (scenario), user",
            "planner",
            "High-level walking command. steps, step_length and step_time are required unless stop is true.",
        ),
        Schema(
            "plan_request",
            1,
            KEY_PLAN_REQUEST,
            _envelope(
                "plan_request",
                {
                    "step_index": Field(
                        Int(0, 10_000_000),
                        "1",
                        "index of the step to plan (the one starting at the boundary)",
                    ),
                    "t_boundary": Field(_time, "s", "time of the upcoming step boundary"),
                    "swing": Field(
                        Str(choices=("left", "right")),
                        doc="the foot that swings in the requested step",
                    ),
                    "com": Field(
                        Struct(
                            "com_state",
                            {
                                "pos": Field(_coord, "m", "centre of mass, world frame"),
                                "vel": Field(FloatArray((3,), -100.0, 100.0), "m/s"),
                                "acc": Field(FloatArray((3,), -1000.0, 1000.0), "m/s^2"),
                            },
                        ),
                        doc="CoM state expected at the boundary",
                    ),
                    "feet": Field(
                        Struct("feet", {"left": Field(_pose), "right": Field(_pose)}),
                        doc="sole poses at the boundary",
                    ),
                },
            ),
            "controller",
            "planner",
            "The controller's state at the upcoming step boundary, to plan the next step from.",
        ),
        Schema(
            "plan_step",
            1,
            KEY_PLAN_STEP,
            None,
            "planner",
            "controller",
            "The next step: footholds, swing polynomials, CoM reference, SSTA decision. Validated by "
            "rt_core.walking.step_plan.StepPlan.from_msg, registered with register_decoder.",
        ),
        Schema(
            "telemetry",
            1,
            KEY_TELEMETRY,
            _envelope(
                "telemetry",
                {
                    "cycle": Field(IntArray(0, 2**62, MAX_BATCH), "1", "controller cycle index"),
                    "t_cycle": Field(
                        FloatArray((None,), -1.0e10, 1.0e10, max_len=MAX_BATCH),
                        "s",
                        "nominal start of the cycle",
                    ),
                    "wake_latency": Field(
                        FloatArray((None,), -1.0, 60.0, max_len=MAX_BATCH),
                        "s",
                        "actual wake-up minus nominal start",
                    ),
                    "compute": Field(
                        MapOf(FloatArray((None,), 0.0, 60.0, max_len=MAX_BATCH), MAX_STAGES),
                        "s",
                        "compute time of each named stage (e.g. sense, rca, ik, total) per cycle",
                    ),
                    "w0_F": Field(
                        FloatArray((None, 6), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m, rad",
                        "ideal swing-foot reference x, y, z, rx, ry, rz",
                    ),
                    "w1_F": Field(
                        FloatArray((None, 6), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m, rad",
                        "modified swing-foot reference (after RCA)",
                    ),
                    "e_F": Field(
                        FloatArray((None, 6), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m, rad",
                        "w1_F - w0_F",
                    ),
                    "d_obstacle": Field(
                        FloatArray((None,), _MIN_DISTANCE, NO_DISTANCE, max_len=MAX_BATCH),
                        "m",
                        f"smallest robot-obstacle SSV distance; {NO_DISTANCE:g} when there is no obstacle",
                    ),
                    "d_self": Field(
                        FloatArray((None,), _MIN_DISTANCE, NO_DISTANCE, max_len=MAX_BATCH),
                        "m",
                        "smallest self-collision pair distance",
                    ),
                    "active_pairs": Field(
                        IntArray(0, 1_000_000, MAX_BATCH),
                        "1",
                        "pairs closer than their activation distance",
                    ),
                    "support": Field(
                        IntArray(0, 2, MAX_BATCH),
                        "1",
                        "planned support: 0 double, 1 right, 2 left",
                        required=False,
                    ),
                    "com_ref": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "CoM reference (after the stabilizer)",
                        required=False,
                    ),
                    "com_est": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "estimated CoM",
                        required=False,
                    ),
                    "zmp_ref": Field(
                        FloatArray((None, 2), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "ZMP reference of the plan",
                        required=False,
                    ),
                    "zmp_meas": Field(
                        FloatArray((None, 2), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "ZMP measured by the foot F/T sensors",
                        required=False,
                    ),
                    "r_ref": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "ideal right sole position (plan)",
                        required=False,
                    ),
                    "l_ref": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "ideal left sole position (plan)",
                        required=False,
                    ),
                    "r_est": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "measured (estimated) right sole position",
                        required=False,
                    ),
                    "l_est": Field(
                        FloatArray((None, 3), -MAX_COORD, MAX_COORD, max_len=MAX_BATCH),
                        "m",
                        "measured (estimated) left sole position",
                        required=False,
                    ),
                },
                _per_cycle,
            ),
            "controller",
            "recorder",
            "Per-cycle controller records, batched: every array has one entry per cycle.",
        ),
        Schema(
            "sim_truth",
            1,
            KEY_TRUTH,
            _envelope(
                "sim_truth",
                {
                    "base": Field(_pose, doc="true pose of the robot's base (pelvis free joint)"),
                    "contacts": Field(
                        ListOf(
                            Struct(
                                "contact",
                                {
                                    "a": Field(_ident, doc="body name"),
                                    "b": Field(_ident, doc="body name or obstacle id"),
                                    "kind": Field(Str(choices=("self", "obstacle", "floor"))),
                                    "dist": Field(
                                        _distance,
                                        "m",
                                        "smallest signed distance of the pair's contact points (negative: penetration)",
                                        required=False,
                                    ),
                                },
                            ),
                            MAX_CONTACTS,
                        ),
                        doc="body pairs in contact now, one entry per pair",
                    ),
                    "clearance": Field(
                        _distance,
                        "m",
                        f"true smallest robot-obstacle distance; {NO_DISTANCE:g} when none is in range",
                    ),
                    "fell": Field(Bool(), doc="the robot has fallen (latched)"),
                },
            ),
            "simhost",
            "recorder",
            "Ground truth of the simulation.",
        ),
        Schema(
            "sim_event",
            1,
            KEY_EVENTS,
            _envelope(
                "sim_event",
                {
                    "kind": Field(Str(choices=("touchdown", "contact", "fall"))),
                    "side": Field(
                        Str(choices=("left", "right")), doc="touchdown: which foot", required=False
                    ),
                    "position": Field(
                        _coord, "m", "touchdown: the true sole position", required=False
                    ),
                    "yaw": Field(
                        Float(-10.0, 10.0), "rad", "touchdown: the true sole yaw", required=False
                    ),
                    "stance_position": Field(
                        _coord,
                        "m",
                        "touchdown: the other (stance) sole's true position at the same instant",
                        required=False,
                    ),
                    "a": Field(_ident, doc="contact: first body", required=False),
                    "b": Field(_ident, doc="contact: second body or obstacle id", required=False),
                    "contact": Field(
                        Str(choices=("self", "robot_obstacle")),
                        doc="contact: its kind",
                        required=False,
                    ),
                },
            ),
            "simhost",
            "recorder",
            "Ground-truth events: a touchdown (onset of a sole's floor contact after a swing), the "
            "onset of a self or robot-obstacle contact, a fall. t is the time of the event.",
        ),
        Schema(
            "plan_stats",
            1,
            KEY_PLAN_STATS,
            _envelope(
                "plan_stats",
                {
                    "step_index": Field(Int(0, 10_000_000), "1", "the planned step"),
                    "plan_time": Field(Float(0.0, 60.0), "s", "computation time of the plan"),
                    "latency": Field(
                        Float(0.0, 60.0), "s", "from the request (its t) to the plan's publication"
                    ),
                    "late": Field(Bool(), doc="arrived after the budget (10 control cycles)"),
                },
            ),
            "planner",
            "recorder",
            "Timing of one step plan.",
        ),
        Schema(
            "run_info",
            1,
            KEY_RUN_INFO,
            _envelope(
                "run_info",
                {
                    "scenario": Field(Str(256), doc="scenario name"),
                    "mode": Field(Str(choices=("lockstep", "realtime"))),
                    "rca": Field(Bool(), doc="reactive collision avoidance on"),
                    "ssta": Field(Bool(), doc="step-sequence trajectory adaption on"),
                    "steps_planned": Field(
                        Int(0, 10_000_000), "1", "steps of the walk (swings), closing step included"
                    ),
                    "duration": Field(Float(0.0, 1.0e6), "s", "planned run length"),
                    "machine": Field(
                        Str(1024, allow_empty=True), doc="CPU model and cores", required=False
                    ),
                },
            ),
            "launcher",
            "recorder, report",
            "What was run; written once at the start.",
        ),
        Schema(
            "start",
            1,
            KEY_START,
            _envelope(
                "start",
                {
                    "t0_wall": Field(
                        Float(0.0, 1.0e11), "s", "wall-clock time (Unix epoch) of group time 0"
                    ),
                    "mode": Field(Str(choices=("lockstep", "realtime"))),
                    "duration": Field(Float(0.0, 1.0e6, lo_open=True), "s", "planned run length"),
                },
            ),
            "launcher",
            "every process",
            "Start of the run: every process counts group time from t0_wall. Repeated until every "
            "process reports running; idempotent.",
        ),
        Schema(
            "stop",
            1,
            KEY_STOP,
            _envelope(
                "stop",
                {
                    "reason": Field(
                        Str(MAX_DETAIL_LEN, allow_empty=True), doc="why the group stops"
                    ),
                },
            ),
            "launcher",
            "every process",
            "Stop now: finish the current cycle, report stopped, exit.",
        ),
        Schema(
            "heartbeat",
            1,
            "lola/sys/heartbeat/*",
            _envelope(
                "heartbeat",
                {
                    "process": Field(_process, doc="the sender; equals the last key chunk"),
                    "pid": Field(Int(0, 2**31), doc="operating-system process id"),
                    "seq": Field(Int(0, 2**62), "1", "heartbeat counter"),
                },
            ),
            "every process",
            "launcher",
            "Alive signal, about once a second.",
        ),
        Schema(
            "status",
            1,
            "lola/sys/status/*",
            _envelope(
                "status",
                {
                    "process": Field(_process),
                    "state": Field(
                        Str(
                            choices=(
                                "starting",
                                "ready",
                                "running",
                                "stopping",
                                "stopped",
                                "failed",
                            )
                        )
                    ),
                    "detail": Field(
                        Str(MAX_DETAIL_LEN, allow_empty=True),
                        doc="free text, e.g. the error of a failure",
                        required=False,
                    ),
                    "rejected": Field(
                        MapOf(MapOf(Int(0, 2**62), len(REASONS)), 64, 256),
                        "1",
                        "cumulative rejected inputs: channel -> reason -> count",
                        required=False,
                    ),
                },
            ),
            "every process",
            "launcher, recorder",
            "Life-cycle state changes, and the final counts of rejected input.",
        ),
        Schema(
            "rejected",
            1,
            "lola/sys/rejected/*",
            _envelope(
                "rejected",
                {
                    "process": Field(_process, doc="the process that rejected the input"),
                    "channel": Field(Str(256), doc="the key the input arrived on"),
                    "reason": Field(Str(choices=tuple(REASONS))),
                    "detail": Field(
                        Str(MAX_DETAIL_LEN, allow_empty=True), doc="the field and value"
                    ),
                    "total": Field(
                        Int(0, 2**62), "1", "the process's rejections so far, this one included"
                    ),
                },
            ),
            "every process (rate-limited)",
            "recorder",
            "One rejected input message.",
        ),
    ]
}

#: the version each schema name is written with now
CURRENT: dict[str, int] = {}
for _s in SCHEMAS.values():
    CURRENT[_s.name] = max(CURRENT.get(_s.name, 0), _s.version)
_NAMES = {s.name for s in SCHEMAS.values()}
_EXACT_KEYS = {s.key: s.name for s in SCHEMAS.values() if not s.key.endswith("*")}
_PREFIX_KEYS = {s.key[:-1]: s.name for s in SCHEMAS.values() if s.key.endswith("*")}

# ---------------------------------------------------------------------------------------------
# registered decoders
# ---------------------------------------------------------------------------------------------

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


def _registered(schema: str, name: str) -> Callable[[dict], Any] | None:
    fn = _decoders.get(schema)
    if fn is None and name in _PROVIDERS and name not in _provider_tried:
        _provider_tried.add(name)
        try:
            importlib.import_module(_PROVIDERS[name])
        except ImportError as exc:
            log.warning("no decoder for %s: importing %s failed: %s", schema, _PROVIDERS[name], exc)
        fn = _decoders.get(schema)
    return fn


# ---------------------------------------------------------------------------------------------
# decoding
# ---------------------------------------------------------------------------------------------


def schema_for_key(key: str) -> Schema:
    """The current schema of the channel ``key``; MessageError(unknown_channel) if it is none."""
    name = _EXACT_KEYS.get(key)
    if name is None:
        for prefix, n in _PREFIX_KEYS.items():
            if key.startswith(prefix) and _PROCESS_RE.fullmatch(key[len(prefix) :]):
                name = n
                break
    if name is None:
        raise MessageError(
            "unknown_channel",
            f"{_short(key)} is not a channel of the group",
            channel=str(key)[:256],
        )
    return SCHEMAS[f"lola.{name}/{CURRENT[name]}"]


def max_bytes_for_key(key: str) -> int:
    """The byte limit of one payload on channel ``key``."""
    return schema_for_key(key).max_bytes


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

    Returns the normalized message: for the built-in schemas a dict with every field (absent
    optional ones None), numbers as float/int and arrays as numpy arrays; for a schema with a
    registered decoder, whatever that decoder returns. ``key``, when given, must be the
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
                    f"schema {schema_id!r} does not belong on {key} (expects lola.{expected.name}/...)",
                )
        schema = SCHEMAS[schema_id]
        if schema.body is not None:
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
            return out
        fn = _registered(schema_id, name)
        if fn is None:
            raise MessageError(
                "no_decoder", f"{schema_id}: no decoder registered (register_decoder)"
            )
        if msg.get("t") is None:
            raise MessageError("missing_field", "t: required by every message")
        _time.check(msg["t"], "t")
        try:
            return fn(dict(msg))
        except MessageError:
            raise
        except Exception as exc:  # a hook must never crash the receiving process
            raise MessageError("invalid", f"{type(exc).__name__}: {exc}") from None
    except MessageError as err:
        raise err.on(key, schema_id)


def decode(payload: bytes | bytearray | memoryview, key: str) -> Any:
    """Unpack and validate one payload received on channel ``key``; raises MessageError."""
    try:
        limit = max_bytes_for_key(key)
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
    if check:
        validate(msg, key)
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


def to_jsonable(obj: Any) -> Any:
    """The message as JSON-ready values: numpy -> lists, tuples -> lists; None-valued map entries dropped."""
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


def json_schema(schema_id: str) -> dict:
    """The JSON Schema (draft 2020-12) of a message schema, for MCAP and Foxglove."""
    s = SCHEMAS.get(schema_id)
    if s is None or s.body is None:
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "type": "object",
            "title": schema_id,
            "description": (s.doc if s else "schema without a built-in description"),
            "properties": {"schema": {"type": "string"}, "t": {"type": "number"}},
        }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        **s.body.json_schema(),
        "title": schema_id,
        "description": s.doc,
    }


# ---------------------------------------------------------------------------------------------
# SSV helpers
# ---------------------------------------------------------------------------------------------


def ssv_part(ssv: SSV) -> dict:
    """The message form of one SSV."""
    return {
        "type": ssv.kind,
        "points": np.asarray(ssv.points, dtype=float),
        "radius": float(ssv.radius),
    }


def obstacle_ssvs(msg: Mapping) -> dict[str, list[SSV]]:
    """Obstacle id -> its SSVs, from a validated obstacles message."""
    return {
        o["id"]: [SSV(p["type"], p["points"], p["radius"]) for p in o["parts"]]
        for o in msg["obstacles"]
    }


def distance_for_message(d: float) -> float:
    """A distance as the messages carry it: infinity (nothing in range) becomes NO_DISTANCE."""
    return NO_DISTANCE if d >= NO_DISTANCE else float(d)


# ---------------------------------------------------------------------------------------------
# rejection counting
# ---------------------------------------------------------------------------------------------


@dataclass
class Rejections:
    """Counts rejected input per channel and reason, and logs it without flooding the log.

    The first rejection of each (channel, reason) is logged at once; later ones at most once
    per ``log_interval`` seconds, with the number suppressed in between. Thread-safe: zenoh
    callbacks run on zenoh's threads.
    """

    process: str = ""
    log_interval: float = 1.0
    logger: logging.Logger = field(default=log)
    _counts: dict[str, dict[str, int]] = field(default_factory=dict, init=False)
    _last_log: dict[tuple[str, str], float] = field(default_factory=dict, init=False)
    _suppressed: dict[tuple[str, str], int] = field(default_factory=dict, init=False)
    _last: MessageError | None = field(default=None, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)

    def add(self, error: MessageError, channel: str | None = None) -> int:
        """Count one rejection; returns the total so far."""
        ch = channel or error.channel or "?"
        with self._lock:
            per = self._counts.setdefault(ch, {})
            per[error.reason] = per.get(error.reason, 0) + 1
            self._last = error
            k = (ch, error.reason)
            now = time.monotonic()
            last = self._last_log.get(k)
            if last is not None and now - last < self.log_interval:
                self._suppressed[k] = self._suppressed.get(k, 0) + 1
                return self._total_locked()
            self._last_log[k] = now
            more = self._suppressed.pop(k, 0)
            total = self._total_locked()
        extra = f" ({more} more since the last report)" if more else ""
        self.logger.warning(
            "%srejected input on %s: %s: %s%s",
            f"{self.process}: " if self.process else "",
            ch,
            error.reason,
            error.detail,
            extra,
        )
        return total

    def decode(self, payload: bytes | bytearray | memoryview, key: str) -> Any | None:
        """``decode(payload, key)``, counting and logging a rejection and returning None instead of raising."""
        try:
            return decode(payload, key)
        except MessageError as err:
            self.add(err, key)
            return None

    def count(self, channel: str | None = None, reason: str | None = None) -> int:
        with self._lock:
            return sum(
                n
                for ch, per in self._counts.items()
                if channel in (None, ch)
                for r, n in per.items()
                if reason in (None, r)
            )

    def _total_locked(self) -> int:
        return sum(n for per in self._counts.values() for n in per.values())

    @property
    def total(self) -> int:
        with self._lock:
            return self._total_locked()

    @property
    def last(self) -> MessageError | None:
        return self._last

    def as_dict(self) -> dict[str, dict[str, int]]:
        """channel -> reason -> count, the form of the status message's ``rejected`` field."""
        with self._lock:
            return {ch: dict(per) for ch, per in self._counts.items()}

    def rejected_message(self, t: float, error: MessageError) -> dict:
        """The ``lola/sys/rejected/<process>`` message for ``error``."""
        return message(
            "rejected",
            t,
            process=self.process,
            channel=(error.channel or "?")[:256],
            reason=error.reason,
            detail=error.detail[:MAX_DETAIL_LEN],
            total=self.total,
        )
