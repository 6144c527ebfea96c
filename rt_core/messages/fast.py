"""The decoders' fast path: msgspec types compiled from the schema declarations.

``compile_spec`` turns a ``rt_core.messages.spec`` field type into a msgspec type with the same
bounds (``Meta`` ge/gt/le, lengths, ``Literal`` choices, unknown fields forbidden, every float
within the finite range so NaN and infinities fail), a converter to the form the declared check
returns (dicts with every field, numpy arrays) and a counter of the lists and maps in it.
``FastDecoder.decode`` accepts a payload only when it is sure the general path would accept it
too, and returns None otherwise; the caller then runs the general path, which says why.

Why it is sure: msgspec checks the bounds the declaration states; the payload must be byte for
byte the msgpack encoding of what msgspec decoded (so no key appeared twice, no trailing byte,
no nil stood for an absent field); its lists and maps must fit the unpacker's container budget
(``codec.unpack``); and the cross-field checks (``Struct.post``) run on the converted result.
A sender that writes floats as float32 or integers where floats are declared only takes the
general path. Measured by ``lola bench messages`` (docs/channels.md, "Decoding").
"""

from __future__ import annotations

import keyword
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Annotated, Any, Literal

import msgspec
import numpy as np

from rt_core.messages.errors import MessageError
from rt_core.messages.limits import _CONTAINER_BYTES
from rt_core.messages.spec import (
    Bool,
    Float,
    FloatArray,
    Int,
    IntArray,
    ListOf,
    MapOf,
    Spec,
    Str,
    Struct,
    _bound_at,
)

_FMAX = sys.float_info.max
Convert = Callable[[Any], Any]
Count = Callable[[Any], int]


@dataclass(frozen=True)
class Compiled:
    """A field type as msgspec sees it: its type, converter (None: as decoded) and container count
    (None: holds no list or map)."""

    type: Any
    convert: Convert | None
    count: Count | None


def _float_type(lo: float | None, hi: float | None, lo_open: bool) -> Any:
    meta: dict[str, float] = {"le": _FMAX if hi is None else float(hi)}
    if lo is None:
        meta["ge"] = -_FMAX
    else:
        meta["gt" if lo_open else "ge"] = float(lo)
    return Annotated[float, msgspec.Meta(**meta)]


def _lengths(min_len: int, max_len: int | None) -> msgspec.Meta:
    return msgspec.Meta(min_length=min_len or None, max_length=max_len)


def _array(spec: FloatArray) -> Compiled:
    dims = spec.shape
    if isinstance(spec.lo, tuple) or isinstance(spec.hi, tuple):  # bounds per column: a tuple
        cols = [
            _float_type(_bound_at(spec.lo, k), _bound_at(spec.hi, k), spec.lo_open)
            for k in range(dims[-1])
        ]
        t = tuple[tuple(cols)]
        dims = dims[:-1]
    else:
        t = _float_type(spec.lo, spec.hi, spec.lo_open)
    for dim in reversed(dims):
        meta = _lengths(spec.min_len, spec.max_len) if dim is None else _lengths(dim, dim)
        t = Annotated[list[t], meta]
    rest = tuple(d for d in spec.shape[1:])
    array = np.array

    # msgspec gives floats only: numpy makes float64 of them without being told (0.2 us less)
    if len(spec.shape) == 1:

        def convert(v: list) -> np.ndarray:
            return array(v) if v else np.zeros(0)

        def count(v: list) -> int:
            return 1
    elif len(spec.shape) == 2:

        def convert(v: list) -> np.ndarray:
            return array(v) if v else np.zeros((0, *rest))

        def count(v: list) -> int:
            return 1 + len(v)
    else:
        raise NotImplementedError("FloatArray of more than two dimensions")
    return Compiled(t, convert, count)


def _one(v: Any) -> int:
    return 1


def _struct(spec: Struct) -> Compiled:
    fields: list[tuple[str, Any, Any]] = []
    rename: dict[str, str] = {}
    plan: list[tuple[str, str, Convert | None, Count | None]] = []
    for name, f in spec.fields.items():
        c = compile_spec(f.spec)
        attr = name if name.isidentifier() and not keyword.iskeyword(name) else f"{name}_"
        if attr != name:
            rename[attr] = name
        if f.required:
            fields.append((attr, c.type, msgspec.NODEFAULT))
        else:
            fields.append((attr, c.type | None, None))
        plan.append((name, attr, c.convert, c.count))
    cls = msgspec.defstruct(
        f"Msg_{spec.name}",
        fields,
        kw_only=True,
        forbid_unknown_fields=True,
        omit_defaults=True,
        rename=rename or None,
        gc=False,  # no cycles: the collector need not track a snapshot's thousands of structs
    )
    return Compiled(cls, *_struct_functions(spec, plan))


def _struct_functions(
    spec: Struct, plan: list[tuple[str, str, Convert | None, Count | None]]
) -> tuple[Convert, Count]:
    """The struct's converter and counter, written out as code per struct (a loop over the
    fields cost 1 of a 1,000-obstacle snapshot's 2 ms)."""
    ns: dict[str, Any] = {"post": spec.post}
    items, counts = [], ["1"]
    for k, (name, attr, cv, ct) in enumerate(plan):
        required = spec.fields[name].required
        if cv is None:
            items.append(f"{name!r}: s.{attr}")
        else:
            ns[f"cv{k}"] = cv
            items.append(
                f"{name!r}: cv{k}(s.{attr})"
                if required
                else f"{name!r}: None if (v{k} := s.{attr}) is None else cv{k}(v{k})"
            )
        if ct is not None:
            ns[f"ct{k}"] = ct
            counts.append(
                f"ct{k}(s.{attr})"
                if required
                else f"(0 if (w{k} := s.{attr}) is None else ct{k}(w{k}))"
            )
    body = "    out = {" + ", ".join(items) + "}\n"
    if spec.post is not None:
        body += '    post(out, "")\n'
    src = (
        f"def convert(s):\n{body}    return out\n\ndef count(s):\n    return {' + '.join(counts)}\n"
    )
    exec(compile(src, f"<rt_core.messages.fast: {spec.name}>", "exec"), ns)  # noqa: S102
    return ns["convert"], ns["count"]


def compile_spec(spec: Spec) -> Compiled:
    """The msgspec form of one declared field type."""
    if isinstance(spec, Float):
        return Compiled(_float_type(spec.lo, spec.hi, spec.lo_open), None, None)
    if isinstance(spec, Int):
        meta = {k: v for k, v in (("ge", spec.lo), ("le", spec.hi)) if v is not None}
        return Compiled(Annotated[int, msgspec.Meta(**meta)] if meta else int, None, None)
    if isinstance(spec, Bool):
        return Compiled(bool, None, None)
    if isinstance(spec, Str):
        if spec.choices is not None:
            return Compiled(Literal[spec.choices], None, None)
        meta = msgspec.Meta(min_length=None if spec.allow_empty else 1, max_length=spec.max_len)
        return Compiled(Annotated[str, meta], None, None)
    if isinstance(spec, FloatArray):
        return _array(spec)
    if isinstance(spec, IntArray):
        item = Annotated[int, msgspec.Meta(ge=spec.lo, le=spec.hi)]
        t = Annotated[list[item], _lengths(0, spec.max_len)]
        return Compiled(t, lambda v: np.array(v, dtype=np.int64), _one)
    if isinstance(spec, ListOf):
        c = compile_spec(spec.item)
        t = Annotated[list[c.type], _lengths(spec.min_len, spec.max_len)]
        cv, ct = c.convert, c.count
        convert = None if cv is None else (lambda v: list(map(cv, v)))
        count = _one if ct is None else (lambda v: 1 + sum(map(ct, v)))
        return Compiled(t, convert, count)
    if isinstance(spec, MapOf):
        c = compile_spec(spec.value)
        key = Annotated[str, msgspec.Meta(min_length=1, max_length=spec.key_max_len)]
        t = Annotated[dict[key, c.type], _lengths(0, spec.max_len)]
        cv, ct = c.convert, c.count
        convert = None if cv is None else (lambda v: {k: cv(x) for k, x in v.items()})
        count = _one if ct is None else (lambda v: 1 + sum(map(ct, v.values())))
        return Compiled(t, convert, count)
    if isinstance(spec, Struct):
        return _struct(spec)
    raise TypeError(f"no msgspec form for {type(spec).__name__}")


class FastDecoder:
    """Decodes payloads of one schema through msgspec; None where the general path must decide."""

    def __init__(self, body: Struct, schema_id: str) -> None:
        fields = dict(body.fields)
        fields["schema"] = replace(fields["schema"], spec=Str(choices=(schema_id,)))
        self.compiled = _struct(Struct(body.name, fields, body.post, body.doc))
        self.decoder = msgspec.msgpack.Decoder(self.compiled.type)
        self.encoder = msgspec.msgpack.Encoder()

    def decode(self, payload: bytes) -> dict | None:
        """The validated message, as ``Struct.check`` gives it, or None (not sure: ask the
        general path)."""
        try:
            s = self.decoder.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return None
        data = self.encoder.encode(s)
        if data[0] == 0xDE and data[1] == 0 and data[2] < 16:
            # msgspec heads a struct of more than 15 declared fields with a map16 even when fewer
            # are present; msgpack's shortest form is a fixmap (nested structs have fewer fields)
            data = bytes((0x80 | data[2],)) + data[3:]
        if data != payload:
            return None
        if self.compiled.count(s) > max(16, len(payload) // _CONTAINER_BYTES):
            return None
        try:
            return self.compiled.convert(s)
        except MessageError:
            return None
