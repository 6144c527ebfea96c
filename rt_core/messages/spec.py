"""The field types of the schema declarations (a small validation DSL).

Each ``Spec`` checks a value (``check``: the normalized value or a ``MessageError`` naming the
field and the bound), gives its JSON Schema (``json_schema``) and its row text in the tables of
docs/channels.md (``describe``). ``Struct`` is a map of named ``Field``s with an optional
cross-field ``post`` check. ``rt_core.messages.fast`` compiles the same declaration into msgspec
types for the decoders' fast path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from rt_core.messages.errors import MessageError, _short
from rt_core.messages.limits import _MAX_ARRAY, MAX_ID_LEN, SMALL_ARRAY

_PLAIN_NUMBERS = {int, float}
_INT_TYPES = (int, np.integer)
_REAL_TYPES = (int, float, np.integer, np.floating)


def _is_real(x: object) -> bool:
    return isinstance(x, _REAL_TYPES) and not isinstance(x, (bool, np.bool_))


def _is_int(x: object) -> bool:
    return isinstance(x, _INT_TYPES) and not isinstance(x, (bool, np.bool_))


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
        try:
            x = float(value)
        except OverflowError:  # an in-process int beyond float's range (msgpack holds none)
            raise MessageError("out_of_range", f"{where}: a number is too large") from None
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


Bound = float | tuple[float, ...] | None


def _bound_at(b: Bound, col: int) -> float | None:
    return b[col] if isinstance(b, tuple) else b


def _index_text(i: tuple[int, ...]) -> str:
    return "".join(f"[{k}]" for k in i)


@dataclass(frozen=True)
class FloatArray(Spec):
    """A numeric array of a fixed shape, the first dimension possibly variable (None): a float64
    ndarray.

    ``lo`` and ``hi`` bound every entry, or, as tuples, each column of the last dimension (a CoM
    knot's position, velocity and acceleration)."""

    shape: tuple[int | None, ...]
    lo: Bound = None
    hi: Bound = None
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
            arr = self._large_list(value)
            if arr is None:
                arr = self._from_nested(value, where)
        bad = ~np.isfinite(arr)
        if bad.any():
            i = tuple(int(k) for k in np.argwhere(bad)[0])
            raise MessageError(
                "not_finite", f"{where}{_index_text(i)}: must be finite, got {float(arr[i])!r}"
            )
        for limit, is_lo in ((self.lo, True), (self.hi, False)):
            if limit is None:
                continue
            lim = np.asarray(limit, dtype=float)
            if is_lo:
                bad = arr <= lim if self.lo_open else arr < lim
            else:
                bad = arr > lim
            if bad.any():
                i = tuple(int(k) for k in np.argwhere(bad)[0])
                lo, hi = _bound_at(self.lo, i[-1]), _bound_at(self.hi, i[-1])
                raise MessageError(
                    "out_of_range",
                    f"{where}{_index_text(i)}: must be {_range_text(lo, hi, self.lo_open)}, "
                    f"got {float(arr[i])!r}",
                )
        return arr

    def _small_valid(self, value: Any) -> np.ndarray | None:
        """The array of a small valid nested list (at most SMALL_ARRAY numbers, one or two levels),
        checked element by element in Python; None when it is not one (too large, or anything
        wrong: the general path then names what). An SSV's points (3 x 3) take 2 us this way
        against 10 us through numpy's reductions (15 ms for a 1,000-obstacle snapshot)."""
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
        columns = isinstance(lo, tuple) or isinstance(hi, tuple)
        try:
            for x in flat:
                tx = type(x)
                if (tx is not float and tx is not int) or not math.isfinite(x):
                    return None
                if columns:
                    continue
                if lo is not None and (x <= lo if lo_open else x < lo):
                    return None
                if hi is not None and x > hi:
                    return None
            arr = np.array(flat, dtype=float)
        except OverflowError:  # an int beyond float's range
            return None
        arr = arr.reshape(n, self.shape[1]) if len(self.shape) == 2 else arr
        if columns and not self._within(arr):
            return None
        return arr

    def _within(self, arr: np.ndarray) -> bool:
        ok = True
        if self.lo is not None:
            lo = np.asarray(self.lo, dtype=float)
            ok = bool(np.all(arr > lo if self.lo_open else arr >= lo))
        if ok and self.hi is not None:
            ok = bool(np.all(arr <= np.asarray(self.hi, dtype=float)))
        return ok

    def _large_list(self, value: Any) -> np.ndarray | None:
        """A list of rows of plain numbers of the declared shape as an array, checked with numpy
        in one go (a plan's 1,500 CoM knot numbers: 0.1 ms against 1 ms one by one); None for
        anything else, which the element-wise path then names. Finiteness and bounds are
        checked by the caller."""
        if type(value) is not list or len(self.shape) != 2 or self.shape[1] is None:
            return None
        n, m = len(value), self.shape[1]
        if not self.min_len <= n <= self.max_len if self.shape[0] is None else n != self.shape[0]:
            return None
        for row in value:
            if type(row) is not list or len(row) != m:
                return None
        if not set(map(type, chain.from_iterable(value))) <= _PLAIN_NUMBERS:
            return None
        try:
            return np.array(value, dtype=float).reshape(n, m)
        except OverflowError:  # an int beyond float's range
            return None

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
        last = self.shape[-1]
        if isinstance(self.lo, tuple) or isinstance(self.hi, tuple):
            cols = [
                Float(_bound_at(self.lo, k), _bound_at(self.hi, k), self.lo_open).json_schema()
                for k in range(last)
            ]
            s = {"type": "array", "prefixItems": cols, "items": False}
            s["minItems"] = s["maxItems"] = last
            dims = self.shape[:-1]
        else:
            s = Float(self.lo, self.hi, self.lo_open).json_schema()
            dims = self.shape
        for dim in reversed(dims):
            s = {"type": "array", "items": s}
            if dim is None:
                s["maxItems"] = self.max_len
                if self.min_len:
                    s["minItems"] = self.min_len
            else:
                s["minItems"] = s["maxItems"] = dim
        return s

    def describe(self) -> str:
        head = f"float[{_dims_text(self.shape, self.max_len)}]"
        if isinstance(self.lo, tuple) or isinstance(self.hi, tuple):
            cols = [
                _range_text(_bound_at(self.lo, k), _bound_at(self.hi, k), self.lo_open)
                for k in range(self.shape[-1])
            ]
            if len(set(cols)) > 1:
                return f"{head}, by column: {'; '.join(cols)}"
            return f"{head}, {cols[0]}"
        r = _range_text(self.lo, self.hi, self.lo_open)
        return head + (f", {r}" if r else "")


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
                    f"{where}: keys must be strings of 1..{self.key_max_len} chars, "
                    f"got {_short(k)}",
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
    """A map with named fields; absent optional fields come out as None. ``post`` checks across
    fields."""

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
