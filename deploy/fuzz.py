"""``lola fuzz [--n N] [--seed S] [--channel NAME] [--json]``: structure-aware fuzzing of every decoder.

Why: every process of the group decodes what arrives on zenoh from any peer, and the launcher
reads scenario files typed by people. A decoder must either return a valid value or raise its
module's own error type (``MessageError``, ``BusLayoutError``, ``ScenarioError``,
``SSVModelError``) with a reason; any other exception (TypeError, KeyError, RecursionError,
OverflowError, a numpy warning, ...) would end the zenoh callback or the process that got it.

What one channel (``CHANNELS``) is: a decoder, one or more valid example inputs, and the checks
that a decoded value is really valid (written here independently of the validators: finite
numbers, bounded shapes, the key's schema, unique ids, unit quaternions, ...). For each channel
``run_channel`` generates ``n`` inputs from a seeded ``random.Random`` and decodes them:

- a systematic first part: NaN, +inf and -inf in every number position of every example, every
  field deleted, an unknown field in every map, every value replaced by each wrong type;
- random bytes, and valid payloads with bytes flipped, cut or spliced;
- valid msgpack (or TOML) of the wrong shape: a random value instead of the message;
- structure-aware mutations of an example (1-3 per input): missing and extra fields, wrong
  types, non-finite and absurd numbers, negative sizes and radii, huge arrays and strings,
  headers that claim 4 G elements, deep nesting, duplicated list items (ids), unknown schema
  versions, another channel's schema, the message on a wrong key.

Mutations copy only the containers on the mutated path and huge values are spliced into the
packed payload as pre-built bytes, so that 100,000 inputs of a channel take seconds.
A failing input is reported with the seed, its index, the mutation and the input itself;
``lola fuzz --seed S --channel C --n INDEX+1`` generates it again.

Message channels decode through ``messages.Rejections.decode``, and the run checks that it
counted (and logged) every rejection.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
import math
import random
import re
import signal
import struct
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from rt_core import messages as msgs

#: the seed of ``lola fuzz`` and of the test suite, unless given
DEFAULT_SEED = 20240611
#: inputs per channel of ``lola fuzz`` and of the test suite
DEFAULT_N = 100_000
#: an input that takes longer than this is reported as a hang (s)
HANG_S = 5.0
#: failures kept per channel with their full input
KEEP_FAILURES = 5
#: what a registered decoder (``messages.register_decoder``) may raise for bad input, as its
#: docstring says; anything else, wrapped by ``messages.validate`` as reason ``invalid``, is a
#: crash of that decoder that the messages module's safety net hid ("masked")
HOOK_ERRORS = ("MessageError", "ValueError", "TypeError", "KeyError")

NAN, INF = float("nan"), float("inf")

# ---------------------------------------------------------------------------------------------
# generic pieces: paths into a tree, path-copying edits
# ---------------------------------------------------------------------------------------------

Path = tuple  # keys and indices from the root


def _paths(obj: Any, prefix: Path = ()) -> list[tuple[Path, Any]]:
    """Every (path, value) below ``obj`` (the root excluded)."""
    out: list[tuple[Path, Any]] = []
    if isinstance(obj, dict):
        items: Iterator[tuple[Any, Any]] = iter(obj.items())
    elif isinstance(obj, list):
        items = iter(enumerate(obj))
    else:
        return out
    for k, v in items:
        p = prefix + (k,)
        out.append((p, v))
        out.extend(_paths(v, p))
    return out


def _get(obj: Any, path: Path) -> Any:
    for k in path:
        obj = obj[k]
    return obj


def _set(obj: Any, path: Path, value: Any) -> Any:
    """A copy of ``obj`` with ``value`` at ``path``; only the containers on the path are copied.

    Raises LookupError/TypeError when the path no longer exists (an earlier mutation removed it).
    """
    if not path:
        return value
    k = path[0]
    new = dict(obj) if isinstance(obj, dict) else list(obj)
    new[k] = _set(obj[k], path[1:], value)
    return new


def _delete(obj: Any, path: Path) -> Any:
    """A copy of ``obj`` without the entry at ``path``."""
    parent = _get(obj, path[:-1])
    if isinstance(parent, dict):
        new_parent: Any = {k: v for k, v in parent.items() if k != path[-1]}
    else:
        new_parent = list(parent)
        del new_parent[path[-1]]
    return _set(obj, path[:-1], new_parent)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _short(data: Any, n: int = 2000) -> str:
    """The input as text for a failure report: bytes as hex, anything else as repr, cut to ``n``."""
    if isinstance(data, (bytes, bytearray)):
        text = f"bytes[{len(data)}] hex " + bytes(data).hex()
    else:
        text = f"{type(data).__name__} " + repr(data)
    return text if len(text) <= n else text[: n - 20] + f"... ({len(text)} chars)"


# ---------------------------------------------------------------------------------------------
# value pools
# ---------------------------------------------------------------------------------------------

#: numbers at and beyond every bound of the schemas, and the non-finite ones
NASTY_NUMBERS: tuple[Any, ...] = (
    NAN,
    INF,
    -INF,
    -0.0,
    0.0,
    -1.0,
    -1e-9,
    -1e-300,
    5e-324,
    1e-300,
    1e308,
    -1e308,
    1.7976931348623157e308,
    -1,
    0,
    1,
    2,
    3,
    4,
    7,
    65,
    1001,
    10_001,
    100_001,
    2**31,
    2**31 + 1,
    2**53 + 1,
    2**62 + 1,
    2**63 - 1,
    -(2**63),
    2**64 - 1,
    1e4 + 1e-6,
    -1e4 - 1e-6,
    100.000001,
    -100.000001,
    1.000002,
    -1.000002,
    3.1416,
    60.000001,
    1e6 + 1.0,
    1e10 + 1.0,
    -1e10 - 1.0,
    1e11 + 1.0,
    1000.000001,
    -10.000001,
    0.5,
    1e-6,
)
#: strings: empty, at and beyond the length limits, odd characters, look-alike choices
NASTY_STRINGS: tuple[str, ...] = (
    "",
    " ",
    "x",
    "a" * 64,
    "a" * 65,
    "a" * 256,
    "a" * 257,
    "a" * 1000,
    "a" * 1001,
    "a" * 1025,
    "Planner",
    "box",
    "box ",
    "left",
    "LEFT",
    "right",
    "none",
    "point",
    "line",
    "triangle",
    "sphere",
    "cube",
    "stand",
    "walk",
    "realtime",
    "lockstep",
    "lola.obstacles/1",
    "\x00",
    "\u00fc\u20ac\U0001f600",
    "\ud7ff",
    "nan",
    "inf",
    "1.0",
    "-1",
    "true",
    "lola/sys/heartbeat/planner",
    "not_finite",
    "../../etc",
)
_LEAVES: tuple[Any, ...] = (
    None,
    True,
    False,
    0,
    1,
    -1,
    2**63 - 1,
    -(2**63),
    2**64 - 1,
    0.0,
    -0.0,
    NAN,
    INF,
    -INF,
    1e308,
    0.25,
    "",
    "x",
    "lola",
    "a" * 65,
    b"",
    b"\x00\xff",
    "\u00fc\U0001f600",
    [],
    {},
    [0.0],
    [[0.0, 0.0, 0.0]],
    {"": 0},
)


def _random_value(rng: random.Random, depth: int = 0, toml: bool = False) -> Any:
    """A random msgpack-able (or TOML-able) value: leaves of every type, short lists and maps."""
    r = rng.random()
    if depth >= 3 or r < 0.55:
        v = rng.choice(_LEAVES)
        if toml and (v is None or isinstance(v, bytes)):
            return rng.choice(
                (_dt.datetime(1979, 5, 27, 7, 32), _dt.date(2024, 2, 29), 10**30, -(10**400))
            )
        if r < 0.1:
            return rng.uniform(-1e3, 1e3)
        if r < 0.15:
            return rng.randint(-(2**40), 2**40)
        return v
    if r < 0.8:
        return [_random_value(rng, depth + 1, toml) for _ in range(rng.randint(0, 4))]
    return {
        rng.choice(("a", "id", "type", "points", "radius", "schema", "t", "x", "")): _random_value(
            rng, depth + 1, toml
        )
        for _ in range(rng.randint(0, 3))
    }


def _other_type(rng: random.Random, v: Any, toml: bool = False) -> Any:
    """A value of another type than ``v`` (a number for a string, a map for a list, ...)."""
    for _ in range(8):
        w = _random_value(rng, 1, toml)
        if type(w) is not type(v):
            return w
    return None if not toml else "x"


# ---------------------------------------------------------------------------------------------
# huge values, spliced into the packed payload
# ---------------------------------------------------------------------------------------------


def _pack_str(s: str) -> bytes:
    return msgpack.packb(s, use_bin_type=True)


def _build_huge() -> list[tuple[str, bytes]]:
    """(name, msgpack bytes) of values meant to exhaust a receiver: long, claiming, deep."""
    f = b"\xcb" + struct.pack(">d", 0.5)
    big_map = (
        b"\xde"
        + struct.pack(">H", 5000)
        + b"".join(_pack_str(f"k{i}") + b"\xc0" for i in range(5000))
    )
    return [
        ("array_100001_floats", b"\xdd" + struct.pack(">I", 100_001) + f * 100_001),
        ("array_1001_floats", b"\xdc" + struct.pack(">H", 1001) + f * 1001),
        ("array_10001_nils", b"\xdc" + struct.pack(">H", 10_001) + b"\xc0" * 10_001),
        ("array_65_points", b"\xdc" + struct.pack(">H", 65) + msgpack.packb([0.0, 0.0, 0.0]) * 65),
        ("array_50000_empty_arrays", b"\xdd" + struct.pack(">I", 50_000) + b"\x90" * 50_000),
        ("string_65537", b"\xdb" + struct.pack(">I", 65_537) + b"a" * 65_537),
        ("string_2000", b"\xda" + struct.pack(">H", 2000) + b"a" * 2000),
        ("bin_100000", b"\xc6" + struct.pack(">I", 100_000) + b"\x00" * 100_000),
        ("array_claims_4G", b"\xdd\xff\xff\xff\xff"),
        ("string_claims_4G", b"\xdb\xff\xff\xff\xff"),
        ("map_claims_4G", b"\xdf\xff\xff\xff\xff"),
        ("bin_claims_4G", b"\xc6\xff\xff\xff\xff"),
        ("map_5000_keys", big_map),
        ("nested_lists_100", b"\x91" * 100 + b"\xc0"),
        ("nested_lists_2000", b"\x91" * 2000 + b"\xc0"),
        ("nested_lists_100000", b"\x91" * 100_000 + b"\xc0"),
        ("nested_maps_3000", b"\x81\xa1k" * 3000 + b"\xc0"),
        ("ext_timestamp", b"\xd6\xff\x00\x00\x00\x01"),
        ("ext_8", b"\xc7\x08\x05" + b"\x00" * 8),
    ]


_HUGE: list[tuple[str, bytes]] | None = None
_HUGE_LOCK = threading.Lock()


def _huge() -> list[tuple[str, bytes]]:
    global _HUGE
    with _HUGE_LOCK:
        if _HUGE is None:
            _HUGE = _build_huge()
    return _HUGE


_MARK = "\x00\x7ffuzz-huge\x00"
_MARK_PACKED = _pack_str(_MARK)


def _splice(payload: bytes, blob: bytes) -> bytes:
    """Replace the marker string packed into ``payload`` by the msgpack bytes ``blob``."""
    return payload.replace(_MARK_PACKED, blob, 1)


# ---------------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------------


@dataclass
class Failure:
    """One input that crashed a decoder, hung it, or was accepted although invalid."""

    kind: str  # crash | hang | invalid_accepted | empty_reason | masked_crash
    index: int
    how: str
    key: str
    error: str
    where: str
    input: str

    def text(self, channel: str, seed: int) -> str:
        return (
            f"{channel} seed={seed} index={self.index} [{self.kind}] mutation={self.how} key={self.key}\n"
            f"  error: {self.error}\n  at: {self.where}\n  input: {self.input}\n"
            f"  reproduce: lola fuzz --seed {seed} --channel {channel} --n {self.index + 1}"
        )


@dataclass
class ChannelResult:
    """Counts of one channel's run; ``ok`` when nothing crashed, hung or was wrongly accepted."""

    channel: str
    seed: int
    inputs: int = 0
    accepted: int = 0
    rejected: int = 0
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    mutations: dict[str, int] = field(default_factory=dict)
    crashes: int = 0
    hangs: int = 0
    invalid_accepted: int = 0
    empty_reasons: int = 0
    masked_crashes: int = 0
    hook_errors: dict[str, int] = field(default_factory=dict)
    counting_errors: list[str] = field(default_factory=list)
    failures: list[Failure] = field(default_factory=list)
    seconds: float = 0.0
    slowest_input_s: float = 0.0

    def failed_checks(self) -> list[str]:
        """The names of the checks this run failed (empty: all passed)."""
        return [
            name
            for name, bad in (
                ("crashes", self.crashes),
                ("hangs", self.hangs),
                ("invalid_accepted", self.invalid_accepted),
                ("empty_reasons", self.empty_reasons),
                ("counting", self.counting_errors),
                ("masked_crashes", self.masked_crashes),
            )
            if bad
        ]

    @property
    def ok(self) -> bool:
        return not self.failed_checks()

    def report(self) -> str:
        """Every failure with seed, index and input, for an assertion message."""
        lines = [
            f"{self.channel}: {self.crashes} crashes, {self.hangs} hangs, {self.invalid_accepted} invalid "
            f"accepted, {self.empty_reasons} empty reasons, {self.masked_crashes} masked crashes of a "
            f"registered decoder (seed {self.seed})"
        ]
        lines += [f.text(self.channel, self.seed) for f in self.failures]
        lines += [f"counting: {c}" for c in self.counting_errors]
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        return {
            "channel": self.channel,
            "seed": self.seed,
            "inputs": self.inputs,
            "accepted": self.accepted,
            "rejected": self.rejected,
            "rejected_by_reason": dict(sorted(self.rejected_by_reason.items())),
            "crashes": self.crashes,
            "hangs": self.hangs,
            "invalid_accepted": self.invalid_accepted,
            "empty_reasons": self.empty_reasons,
            "counting_errors": self.counting_errors,
            "masked_crashes": self.masked_crashes,
            "hook_errors": dict(sorted(self.hook_errors.items())),
            "seconds": round(self.seconds, 3),
            "slowest_input_s": round(self.slowest_input_s, 6),
            "mutations": dict(sorted(self.mutations.items())),
            "failures": [f.__dict__ for f in self.failures],
        }


class _Hang(BaseException):
    """Raised by the watchdog in the decoding thread when one input takes longer than HANG_S."""


# ---------------------------------------------------------------------------------------------
# targets: one per channel
# ---------------------------------------------------------------------------------------------

Case = tuple[Any, str, str]  # (input, key, how)


class Target:
    """A decoder under test: its examples, how to mutate and encode them, how to decode and check.

    Subclasses set ``examples`` (valid inputs in structured form, each with its key) and
    implement ``encode``, ``decode`` (returns the decoded value or raises one of ``errors``),
    ``reason`` (the rejection's reason class) and ``check`` (text of what is invalid in an
    accepted value, or None).
    """

    name: str = ""
    errors: tuple[type[BaseException], ...] = ()
    toml = False  # values must be representable in TOML (the scenario and SSV-table channels)

    def __init__(self) -> None:
        self.examples: list[tuple[Any, str]] = self.make_examples()
        self._ex_paths = [_paths(ex) for ex, _ in self.examples]
        self._ex_payloads = [self.encode(ex) for ex, _ in self.examples]
        self._systematic: list[Case] | None = None

    # -- to implement -------------------------------------------------------------------------
    def make_examples(self) -> list[tuple[Any, str]]:
        raise NotImplementedError

    def encode(self, obj: Any) -> Any:
        raise NotImplementedError

    def decode(self, data: Any, key: str) -> Any:
        raise NotImplementedError

    def reason(self, err: BaseException) -> str:
        return type(err).__name__

    def check(self, out: Any, data: Any, key: str) -> str | None:
        return None

    def other_keys(self) -> Sequence[str]:
        """Keys to decode a valid input on that are not its own (wrong_key mutations)."""
        return ()

    def other_schemas(self) -> Sequence[Any]:
        """Valid inputs of other channels (wrong_schema mutations)."""
        return ()

    def schema_path(self) -> Path | None:
        """Where an example holds its schema id, if it has one."""
        return ("schema",)

    def raw_input(self, rng: random.Random) -> Any:
        """Random bytes, as the decoder receives them."""
        n = rng.choice((0, 1, 2, 3, 5, 8, 16, 32, 64, 128, 300, 1000, 5000))
        return rng.randbytes(n)

    def flip(self, rng: random.Random, payload: Any) -> Any:
        """The payload with a few bytes changed, cut, inserted or repeated."""
        b = bytearray(payload)
        r = rng.random()
        if r < 0.15 and b:
            return bytes(b[: rng.randrange(len(b))])
        if r < 0.25:
            i = rng.randint(0, len(b))
            return bytes(
                b[:i]
                + rng.choice(
                    (
                        b"\xc1",
                        b"\xdd\xff\xff\xff\xff",
                        b"\x91" * 64,
                        b"\xc0",
                        b"\xd4\x01\x00",
                        rng.randbytes(rng.randint(1, 8)),
                    )
                )
                + b[i:]
            )
        if r < 0.3:
            return bytes(b) + bytes(b)
        for _ in range(rng.randint(1, 6)):
            if b:
                b[rng.randrange(len(b))] = rng.randrange(256)
        return bytes(b)

    # -- generation ---------------------------------------------------------------------------
    def systematic(self) -> list[Case]:
        """The deterministic first inputs: every number position non-finite, every field missing, ..."""
        if self._systematic is not None:
            return self._systematic
        out: list[Case] = []
        wrong_types: tuple[Any, ...] = (
            ("x", 1, 1.5, True, [1.0], {"a": 1}, _dt.datetime(1979, 5, 27))
            if self.toml
            else ("x", 1, 1.5, True, None, b"\x00", [1.0], {"a": 1})
        )
        for j, (ex, key) in enumerate(self.examples):
            for path, v in self._ex_paths[j]:
                tag = "/".join(map(str, path))
                if _is_num(v):
                    for bad in (NAN, INF, -INF, -1.0, -1e-300, 1e308):
                        out.append(
                            (self.encode(_set(ex, path, bad)), key, f"sys:number={bad!r}@{tag}")
                        )
                for bad in wrong_types:
                    if type(bad) is not type(v):
                        out.append(
                            (
                                self.encode(_set(ex, path, bad)),
                                key,
                                f"sys:type={type(bad).__name__}@{tag}",
                            )
                        )
                out.append((self.encode(_delete(ex, path)), key, f"sys:delete@{tag}"))
                if isinstance(v, dict):
                    out.append(
                        (
                            self.encode(_set(ex, path, {**v, "zz_unknown": 1})),
                            key,
                            f"sys:extra@{tag}",
                        )
                    )
                if isinstance(v, list) and v:
                    out.append((self.encode(_set(ex, path, v + v)), key, f"sys:doubled@{tag}"))
                    out.append((self.encode(_set(ex, path, [])), key, f"sys:emptied@{tag}"))
            if isinstance(ex, dict):
                out.append((self.encode({**ex, "zz_unknown": 1}), key, "sys:extra@root"))
            out.append((self._ex_payloads[j], key, "sys:valid"))
        self._systematic = out
        return out

    def case(self, rng: random.Random, index: int) -> Case:
        """The input number ``index`` (after the systematic ones, drawn from ``rng``)."""
        sys_cases = self.systematic()
        if index < len(sys_cases):
            return sys_cases[index]
        j = rng.randrange(len(self.examples))
        ex, key = self.examples[j]
        r = rng.random()
        # the shares: 4% random bytes, 6% changed bytes, 4% a random value, 2% each wrong key, another
        # channel's message, a bad schema id (when the channel has them), 1.5% huge or deep values,
        # 1% the example itself; the rest (at least 77.5%) structure-aware mutations
        if r < 0.04:
            return self.raw_input(rng), key, "raw_bytes"
        if r < 0.10:
            return self.flip(rng, self._ex_payloads[j]), key, "flipped_bytes"
        if r < 0.14:
            return self.encode(_random_value(rng, 0, self.toml)), key, "wrong_type_message"
        if r < 0.16:
            keys = self.other_keys()
            if keys:
                return self._ex_payloads[j], rng.choice(keys), "wrong_key"
        elif r < 0.18:
            others = self.other_schemas()
            if others:
                return self.encode(rng.choice(others)), key, "wrong_schema"
        elif r < 0.20:
            if self.schema_path() is not None:
                return self.encode(self._schema_mutation(rng, ex)), key, "schema_version"
        elif r < 0.215:
            return self._huge_case(rng, j), key, "huge"
        elif r < 0.225:
            return self._ex_payloads[j], key, "valid"
        obj, how = ex, []  # also where a category above does not apply to this channel
        for _ in range(rng.choice((1, 1, 1, 2, 2, 3))):
            obj, h = self._mutate(rng, obj, self._ex_paths[j])
            how.append(h)
        return self.encode(obj), key, "+".join(how)

    def _schema_mutation(self, rng: random.Random, ex: Any) -> Any:
        path = self.schema_path()
        s = str(_get(ex, path))
        name, _, version = s.partition("/")
        bad = rng.choice(
            (
                f"{name}/2",
                f"{name}/0",
                f"{name}/999999",
                f"{name}/1234567",
                f"{name}/01",
                f"{name}/-1",
                f"{name}/1.0",
                f"{name}/",
                name,
                f"{name}/1 ",
                f"{name.upper()}/{version}",
                "lola.nothing/1",
                "lola./1",
                "",
                "lola.",
                f"x{s}",
                s + "/1",
                s.replace("lola.", "lola_"),
                "lola.ssv/1",
                "lola.bus/1",
            )
        )
        return _set(ex, path, bad)

    def _huge_case(self, rng: random.Random, j: int) -> Any:
        """An example with one value replaced by a huge or deep msgpack value (bytes channels)."""
        ex, _ = self.examples[j]
        paths = self._ex_paths[j]
        name, blob = rng.choice(_huge())
        path = rng.choice(paths)[0] if paths and rng.random() < 0.9 else ()
        payload = self.encode(_set(ex, path, _MARK))
        return _splice(payload, blob)

    def _mutate(
        self, rng: random.Random, obj: Any, paths: list[tuple[Path, Any]]
    ) -> tuple[Any, str]:
        """One structure-aware mutation of ``obj`` at a path of its example."""
        if not paths:
            return _other_type(rng, obj, self.toml), "type@root"
        path, v = rng.choice(paths)
        tag = "/".join(map(str, path))
        try:
            cur = _get(obj, path)
        except (LookupError, TypeError):
            return obj, f"skip@{tag}"
        r = rng.random()
        try:
            if _is_num(cur) and r < 0.45:
                x = rng.random()
                if x < 0.5:
                    new = rng.choice(NASTY_NUMBERS)
                elif x < 0.7:
                    new = -cur if cur else -1.0
                else:
                    try:
                        if x < 0.85:
                            new = cur * rng.choice(
                                (1e-9, 0.5, 1.0000001, 2.0, 10.0, 1e3, 1e6, 1e12)
                            )
                        else:
                            new = float(cur) + rng.uniform(-1.0, 1.0)
                    except OverflowError:  # an integer beyond any float (TOML channels)
                        new = -cur
                if isinstance(new, int) and not -(2**63) <= new < 2**64 and not self.toml:
                    new = float(new)  # msgpack holds 64-bit integers only
                return _set(obj, path, new), f"number@{tag}"
            if isinstance(cur, str) and r < 0.4:
                return _set(obj, path, rng.choice(NASTY_STRINGS)), f"string@{tag}"
            if isinstance(cur, list) and r < 0.4:
                x = rng.random()
                if x < 0.3 and cur:
                    new = cur + [rng.choice(cur)] * rng.choice((1, 1, 2, 62, 64, 65))
                elif x < 0.45:
                    new = []
                elif x < 0.6 and cur:
                    new = cur[: rng.randrange(len(cur))]
                elif x < 0.75:
                    new = cur + [_random_value(rng, 1, self.toml)]
                else:
                    new = list(reversed(cur))
                return _set(obj, path, new), f"list@{tag}"
            if isinstance(cur, dict) and r < 0.35:
                extra = rng.choice(
                    (
                        "zz",
                        "",
                        "t",
                        "schema",
                        "id",
                        "stamp",
                        "parts",
                        "radius",
                        "rec",
                        "velocity",
                        "ssv",
                    )
                )
                return _set(
                    obj, path, {**cur, extra: _random_value(rng, 1, self.toml)}
                ), f"extra@{tag}"
            if r < 0.6:
                return _delete(obj, path), f"delete@{tag}"
            if r < 0.7:
                return _set(obj, path, rng.choice((NAN, INF, -INF))), f"nonfinite@{tag}"
            return _set(obj, path, _other_type(rng, cur, self.toml)), f"type@{tag}"
        except (LookupError, TypeError):
            return obj, f"skip@{tag}"


# ---- zenoh message channels -----------------------------------------------------------------------


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> dict:
    return {"pos": [x, y, z], "quat": [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]}


_PART_LINE = {"type": "line", "points": [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]], "radius": 0.10}
_PART_TRI = {
    "type": "triangle",
    "points": [[2.0, -0.065, 0.0], [2.0, 0.065, 0.0], [2.0, 0.0, 0.3]],
    "radius": 0.02,
}
_PART_POINT = {"type": "point", "points": [[2.0, 0.0, 0.1]], "radius": 0.0}


def _tiny_plans() -> list[dict]:
    """Two valid plan_step messages (a walking step and a standing phase) of a few 2 ms knots.

    Built with the planner's own classes so that they pass StepPlan.from_msg; short, so that
    100,000 decodes take seconds (a real plan carries ~1,500 CoM knots).
    """
    from rt_core.walking.com_preview import CoMTrajectory
    from rt_core.walking.quintic import PiecewiseQuintic
    from rt_core.walking.step_plan import StepPlan
    from rt_core.walking.swing import SwingTrajectory

    dt = 0.002
    t0, t_lift, t_end = 3.0, 3.002, 3.008
    x = np.array([[0.9 + 0.001 * k, 0.3, 0.0] for k in range(5)])
    y = np.array([[0.01, -0.02, 0.1] for _ in range(5)])
    right0 = [1.0, -0.11, 0.0, 0.0, 0.0, 0.0]
    left0 = [0.7, 0.11, 0.0, 0.0, 0.0, 0.0]
    left1 = [1.3, 0.11, 0.0, 0.0, 0.0, 0.05]
    # z rises to an apex: two segments (the decoder checks continuity at the inner knot); the rest one
    curves = [
        PiecewiseQuintic.through((t_lift, 0.005 + t0, t_end), (a, (a + b) / 2 + 0.05, b))
        if c == 2
        else PiecewiseQuintic.through((t_lift, t_end), (a, b))
        for c, (a, b) in enumerate(zip(left0, left1))
    ]
    ssta = [
        {
            "step": 4,
            "obstacle": "box",
            "decision": "beside",
            "left": "over",
            "right": "none",
            "dy_m": 0.0,
            "dz_m": 0.12,
            "reason": "fits",
        }
    ]
    walk = StepPlan(
        4,
        "walk",
        "r",
        "l",
        t0,
        t_lift,
        t_end,
        t_end,
        {"r": right0, "l": left0},
        {"r": right0, "l": left1},
        0.05,
        SwingTrajectory(curves),
        CoMTrajectory(t0, dt, x, y, 0.97),
        (1.0, -0.11),
        (1.0, -0.11),
        3.002,
        ssta,
    )
    stand = StepPlan(
        9,
        "stand",
        None,
        None,
        t0,
        t0,
        t0,
        t0 + 2 * dt,
        {"r": right0, "l": left0},
        {"r": right0, "l": left0},
        0.0,
        None,
        CoMTrajectory(t0, dt, x[:3], y[:3], 0.97),
        (0.85, 0.0),
        (0.85, 0.0),
        t0 + dt,
    )
    return [walk.to_msg(stamp=3.0), stand.to_msg(stamp=3.0)]


def message_examples() -> dict[str, list[tuple[dict, str]]]:
    """Valid examples of every zenoh message schema: schema name -> [(message, key)]."""
    n = 3
    return {
        # two small examples rather than one long one: every field is in one of them, and a decode
        # costs ~40 us per object, which is what bounds the run time
        "world_objects": [
            (
                {
                    "schema": "lola.world_objects/1",
                    "t": 0.5,
                    "source": "scenario",
                    "objects": [
                        {
                            "id": "box",
                            "shape": "box",
                            "size": [0.08, 0.35, 0.161],
                            "position": [1.2, -0.11, 0.0],
                            "yaw": 0.0,
                            "velocity": [-0.1, 0.0, 0.0],
                            "ssv": [_PART_LINE],
                        }
                    ],
                },
                msgs.KEY_WORLD_OBJECTS,
            ),
            (
                {
                    "schema": "lola.world_objects/1",
                    "t": 0.5,
                    "source": "cli",
                    "objects": [
                        {
                            "id": "ball",
                            "shape": "sphere",
                            "size": [0.1],
                            "position": [2.0, 0.0, 0.0],
                            "yaw": 0.3,
                        },
                        {
                            "id": "pole",
                            "shape": "cylinder",
                            "size": [0.05, 1.2],
                            "position": [3.0, 0.5, 0.0],
                            "yaw": 0.0,
                        },
                    ],
                },
                msgs.KEY_WORLD_OBJECTS,
            ),
        ],
        "obstacles": [
            (
                {
                    "schema": "lola.obstacles/1",
                    "t": 1.25,
                    "source": "perception",
                    "obstacles": [{"id": "box", "stamp": 1.2, "parts": [_PART_LINE]}],
                },
                msgs.KEY_OBSTACLES,
            ),
            (
                {
                    "schema": "lola.obstacles/1",
                    "t": 1.25,
                    "source": "cli",
                    "obstacles": [{"id": "tri", "stamp": 1.1, "parts": [_PART_TRI, _PART_POINT]}],
                },
                msgs.KEY_OBSTACLES,
            ),
        ],
        "walk_cmd": [
            (
                {
                    "schema": "lola.walk_cmd/1",
                    "t": 0.0,
                    "steps": 8,
                    "step_length": 0.3,
                    "step_time": 1.0,
                    "step_width": 0.2,
                    "turn": 0.1,
                    "sideways": 0.01,
                    "stop": False,
                },
                msgs.KEY_WALK,
            ),
            ({"schema": "lola.walk_cmd/1", "t": 4.0, "stop": True}, msgs.KEY_WALK),
        ],
        "plan_request": [
            (
                {
                    "schema": "lola.plan_request/1",
                    "t": 3.0,
                    "step_index": 4,
                    "t_boundary": 3.02,
                    "swing": "left",
                    "com": {
                        "pos": [0.9, 0.01, 0.85],
                        "vel": [0.3, -0.05, 0.0],
                        "acc": [0.0, 0.4, 0.0],
                    },
                    "feet": {"left": _pose(0.9, 0.1, 0.0, 0.1), "right": _pose(1.2, -0.1, 0.0)},
                },
                msgs.KEY_PLAN_REQUEST,
            )
        ],
        "plan_step": [(p, msgs.KEY_PLAN_STEP) for p in _tiny_plans()],
        "telemetry": [
            (
                {
                    "schema": "lola.telemetry/1",
                    "t": 2.0,
                    "cycle": [1000, 1001, 1002],
                    "t_cycle": [2.0, 2.002, 2.004],
                    "wake_latency": [2e-6, 3e-6, 1.5e-5],
                    "compute": {"rca": [3e-4, 3.1e-4, 2.9e-4], "total": [8e-4, 8.2e-4, 7.9e-4]},
                    "w0_F": [[0.1 * i, 0, 0.05, 0, 0, 0] for i in range(n)],
                    "w1_F": [[0.1 * i, 0, 0.07, 0, 0, 0] for i in range(n)],
                    "e_F": [[0, 0, 0.02, 0, 0, 0] for _ in range(n)],
                    "d_obstacle": [0.3, 0.2, msgs.NO_DISTANCE],
                    "d_self": [0.05, 0.04, 0.05],
                    "active_pairs": [0, 1, 2],
                },
                msgs.KEY_TELEMETRY,
            ),
            (
                {
                    "schema": "lola.telemetry/1",
                    "t": 2.1,
                    "cycle": [7, 8],
                    "t_cycle": [0.014, 0.016],
                    "wake_latency": [0.0, -1e-6],
                    "compute": {"total": [8e-4, 8.2e-4]},
                    "w0_F": [[0.0] * 6] * 2,
                    "w1_F": [[0.0] * 6] * 2,
                    "e_F": [[0.0] * 6] * 2,
                    "d_obstacle": [0.3, 0.2],
                    "d_self": [0.05, 0.04],
                    "active_pairs": [0, 1],
                    "support": [0, 1],
                    "com_ref": [[0.9, 0.0, 0.97]] * 2,
                    "com_est": [[0.9, 0.0, 0.97]] * 2,
                    "zmp_ref": [[0.9, -0.05]] * 2,
                    "zmp_meas": [[0.9, -0.05]] * 2,
                    "r_ref": [[1.0, -0.1, 0.0]] * 2,
                    "l_ref": [[0.7, 0.1, 0.0]] * 2,
                    "r_est": [[1.0, -0.1, 0.0]] * 2,
                    "l_est": [[0.7, 0.1, 0.0]] * 2,
                },
                msgs.KEY_TELEMETRY,
            ),
        ],
        "sim_truth": [
            (
                {
                    "schema": "lola.sim_truth/1",
                    "t": 2.0,
                    "base": _pose(0.5, 0.0, 0.9),
                    "contacts": [
                        {"a": "l_foot", "b": "floor", "kind": "floor", "dist": -0.0005},
                        {"a": "r_shank", "b": "box", "kind": "obstacle"},
                    ],
                    "clearance": -0.001,
                    "fell": False,
                },
                msgs.KEY_TRUTH,
            )
        ],
        "sim_event": [
            (
                {
                    "schema": "lola.sim_event/1",
                    "t": 2.5,
                    "kind": "touchdown",
                    "side": "left",
                    "position": [1.3, 0.11, 0.0],
                    "yaw": 0.05,
                },
                msgs.KEY_EVENTS,
            ),
            (
                {
                    "schema": "lola.sim_event/1",
                    "t": 2.6,
                    "kind": "contact",
                    "a": "r_shank",
                    "b": "box",
                    "contact": "robot_obstacle",
                },
                msgs.KEY_EVENTS,
            ),
        ],
        "plan_stats": [
            (
                {
                    "schema": "lola.plan_stats/1",
                    "t": 3.01,
                    "step_index": 4,
                    "plan_time": 0.004,
                    "latency": 0.006,
                    "late": False,
                },
                msgs.KEY_PLAN_STATS,
            )
        ],
        "run_info": [
            (
                {
                    "schema": "lola.run_info/1",
                    "t": 0.0,
                    "scenario": "exp1",
                    "mode": "realtime",
                    "rca": True,
                    "ssta": True,
                    "steps_planned": 9,
                    "duration": 12.0,
                    "machine": "Intel Xeon, 2 cores",
                },
                msgs.KEY_RUN_INFO,
            )
        ],
        "start": [
            (
                {
                    "schema": "lola.start/1",
                    "t": 0.0,
                    "t0_wall": 1.7e9,
                    "mode": "realtime",
                    "duration": 12.0,
                },
                msgs.KEY_START,
            )
        ],
        "stop": [
            ({"schema": "lola.stop/1", "t": 12.0, "reason": "duration reached"}, msgs.KEY_STOP)
        ],
        "heartbeat": [
            (
                {
                    "schema": "lola.heartbeat/1",
                    "t": 5.0,
                    "process": "planner",
                    "pid": 1234,
                    "seq": 5,
                },
                "lola/sys/heartbeat/planner",
            )
        ],
        "status": [
            (
                {
                    "schema": "lola.status/1",
                    "t": 9.0,
                    "process": "controller",
                    "state": "stopped",
                    "detail": "",
                    "rejected": {"lola/env/obstacles": {"not_finite": 2, "too_large": 1}},
                },
                "lola/sys/status/controller",
            )
        ],
        "rejected": [
            (
                {
                    "schema": "lola.rejected/1",
                    "t": 9.0,
                    "process": "controller",
                    "channel": "lola/env/obstacles",
                    "reason": "not_finite",
                    "detail": "obstacles[0].parts[0].radius: must be finite, got nan",
                    "total": 2,
                },
                "lola/sys/rejected/controller",
            )
        ],
    }


_EXAMPLES_CACHE: dict[str, list[tuple[dict, str]]] | None = None


def _message_examples() -> dict[str, list[tuple[dict, str]]]:
    global _EXAMPLES_CACHE
    if _EXAMPLES_CACHE is None:
        _EXAMPLES_CACHE = message_examples()
    return _EXAMPLES_CACHE


#: the channel of each schema name, written out here again (not read from messages.SCHEMAS) so that
#: the acceptance check does not trust the code it checks
_KEY_OF = {
    "world_objects": "lola/world/objects",
    "obstacles": "lola/env/obstacles",
    "walk_cmd": "lola/cmd/walk",
    "plan_request": "lola/plan/request",
    "plan_step": "lola/plan/step",
    "telemetry": "lola/ctrl/telemetry",
    "sim_truth": "lola/sim/truth",
    "sim_event": "lola/sim/events",
    "plan_stats": "lola/plan/stats",
    "run_info": "lola/run/info",
    "start": "lola/sys/start",
    "stop": "lola/sys/stop",
}
_SYS_RE = re.compile(r"lola/sys/(heartbeat|status|rejected)/([a-z0-9_\-]{1,64})")
_WRONG_KEYS = (
    "lola/sys/heartbeat/Planner",
    "lola/sys/heartbeat/",
    "lola/sys/heartbeat/a/b",
    "lola/sys/status/" + "a" * 65,
    "lola/sys/status/planner",
    "lola/sys/rejected/x",
    "lola/env/obstacles/x",
    "lola/**",
    "lola/bus/r1/state",
    "",
    "lola/perception/request",
    "lola/env/obstacle",
    "LOLA/env/obstacles",
    "lola/sys/status/\u00fc",
)


def _schema_name_for_key(key: str) -> tuple[str | None, str | None]:
    """(schema name, process) the key carries, or (None, None) for no channel of the group."""
    for name, k in _KEY_OF.items():
        if key == k:
            return name, None
    m = _SYS_RE.fullmatch(key)
    if m:
        return m.group(1), m.group(2)
    return None, None


def _generic_problems(v: Any, where: str = "", depth: int = 0) -> str | None:
    """Any non-finite float, oversized array/list/string or non-plain type in a decoded value."""
    if depth > 12:
        return f"{where}: nested deeper than any schema"
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, float):
        return None if math.isfinite(v) else f"{where}: {v!r} accepted"
    if isinstance(v, int):
        return None if -(2**63) <= v < 2**64 else f"{where}: integer {v} beyond 64 bits"
    if isinstance(v, str):
        return None if len(v) <= 65_536 else f"{where}: string of {len(v)} characters"
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in "fiu":
            return f"{where}: array of {v.dtype}"
        if any(d > 100_000 for d in v.shape) or v.ndim > 2:
            return f"{where}: array of shape {v.shape}"
        if v.dtype.kind == "f" and not np.isfinite(v).all():
            return f"{where}: non-finite entry accepted"
        return None
    if isinstance(v, (list, tuple)):
        if len(v) > 100_000:
            return f"{where}: list of {len(v)}"
        for i, x in enumerate(v):
            p = _generic_problems(x, f"{where}[{i}]", depth + 1)
            if p:
                return p
        return None
    if isinstance(v, dict):
        for k, x in v.items():
            if not isinstance(k, str):
                return f"{where}: key {k!r} is not a string"
            p = _generic_problems(x, f"{where}.{k}", depth + 1)
            if p:
                return p
        return None
    return f"{where}: a {type(v).__name__} in a decoded message"


def _part_problem(
    p: dict, where: str, radius_lo_open: bool = False, coord: float = 1e4, r_max: float = 100.0
) -> str | None:
    k = {"point": 1, "line": 2, "triangle": 3}.get(p.get("type"))
    pts = np.asarray(p.get("points"))
    if k is None or pts.shape != (k, 3):
        return f"{where}: a {p.get('type')!r} part with points of shape {pts.shape}"
    if not np.isfinite(pts).all() or np.abs(pts).max() > coord:
        return f"{where}: points {pts.tolist()} beyond +-{coord:g} m"
    r = p.get("radius")
    if not (
        isinstance(r, float)
        and math.isfinite(r)
        and (r > 0 if radius_lo_open else r >= 0)
        and r <= r_max
    ):
        return f"{where}: radius {r!r}"
    return None


def _unit(q: Any) -> bool:
    q = np.asarray(q, dtype=float)
    return q.shape == (4,) and abs(float(np.sqrt((q * q).sum())) - 1.0) <= 1e-3


def _plan_problem(plan: Any) -> str | None:
    """Independent checks of a decoded StepPlan: finite, ordered times; bounded arrays; sides."""
    times = (plan.t_start, plan.t_liftoff, plan.t_touchdown, plan.t_end)
    if not all(isinstance(t, float) and math.isfinite(t) for t in times):
        return f"plan times {times}"
    if not times[0] <= times[1] <= times[2] <= times[3]:
        return f"plan times out of order {times}"
    if not (isinstance(plan.index, int) and plan.index >= 0):
        return f"plan index {plan.index!r}"
    if plan.kind not in ("walk", "close", "stand"):
        return f"plan kind {plan.kind!r}"
    com = plan.com
    for ax in (com.x, com.y):
        if (
            ax.ndim != 2
            or ax.shape[1] != 3
            or not 2 <= ax.shape[0] <= 100_000
            or not np.isfinite(ax).all()
        ):
            return f"com knots of shape {ax.shape}"
    if not (math.isfinite(com.dt) and com.dt > 0 and math.isfinite(com.z)):
        return f"com dt {com.dt}, z {com.z}"
    for feet in (plan.feet_start, plan.feet_end):
        for side in ("r", "l"):
            if len(feet[side]) != 6 or not all(math.isfinite(v) for v in feet[side]):
                return f"feet {feet}"
    if plan.kind != "stand" and plan.swing_traj is None:
        return "a stepping plan without a swing trajectory"
    if len(plan.ssta) > 64:
        return f"{len(plan.ssta)} ssta entries"
    # what the controller does with a plan: sample it; every reference must be finite
    for t in (times[0], times[1], 0.5 * (times[1] + times[2]), times[3]):
        ref = plan.sample(t)
        for name in (
            "com_pos",
            "com_vel",
            "com_acc",
            "r_foot",
            "l_foot",
            "r_foot_rate",
            "l_foot_rate",
            "zmp_ref",
        ):
            if not np.isfinite(getattr(ref, name)).all():
                return f"sample({t}).{name} = {getattr(ref, name).tolist()}"
    return _generic_problems(plan.ssta, "ssta")


def _message_problem(out: Any, key: str) -> str | None:
    """What is wrong with a message that ``messages.decode`` accepted on ``key`` (None: nothing)."""
    name, process = _schema_name_for_key(key)
    if name is None:
        return f"accepted on {key!r}, which is no channel of the group"
    if name == "plan_step":
        if type(out).__name__ != "StepPlan":
            return f"plan decoded to a {type(out).__name__}"
        return _plan_problem(out)
    if not isinstance(out, dict):
        return f"decoded to a {type(out).__name__}"
    if out.get("schema") != f"lola.{name}/1":
        return f"schema {out.get('schema')!r} accepted on {key}"
    if process is not None and out.get("process") != process:
        return f"process {out.get('process')!r} accepted on {key}"
    if not (isinstance(out.get("t"), float) and abs(out["t"]) <= 1e10):
        return f"t {out.get('t')!r}"
    p = _generic_problems(out)
    if p:
        return p
    if name == "obstacles":
        obs = out["obstacles"]
        if len(obs) > 10_000 or len({o["id"] for o in obs}) != len(obs):
            return f"{len(obs)} obstacles, ids not unique or too many"
        for i, o in enumerate(obs):
            if not 1 <= len(o["parts"]) <= 64:
                return f"obstacles[{i}]: {len(o['parts'])} parts"
            for j, part in enumerate(o["parts"]):
                q = _part_problem(part, f"obstacles[{i}].parts[{j}]")
                if q:
                    return q
    elif name == "world_objects":
        objs = out["objects"]
        if len(objs) > 10_000 or len({o["id"] for o in objs}) != len(objs):
            return "object ids not unique or too many"
        for i, o in enumerate(objs):
            size = o["size"]
            if size.shape != (
                {"box": 3, "prism": 3, "cylinder": 2, "sphere": 1}.get(o["shape"], -1),
            ):
                return f"objects[{i}]: a {o['shape']!r} with size {size.tolist()}"
            if not ((size > 0).all() and (size <= 100).all()):
                return f"objects[{i}].size {size.tolist()}"
            if o["position"].shape != (3,) or np.abs(o["position"]).max() > 1e4:
                return f"objects[{i}].position {o['position'].tolist()}"
            for j, part in enumerate(o["ssv"] or []):
                q = _part_problem(part, f"objects[{i}].ssv[{j}]")
                if q:
                    return q
    elif name == "telemetry":
        n = len(out["cycle"])
        if n > 1000:
            return f"{n} cycles"
        for k, v in out.items():
            if isinstance(v, np.ndarray) and k != "cycle" and len(v) != n:
                return f"{k}: {len(v)} entries for {n} cycles"
        if len(out["compute"]) > 16 or any(len(v) != n for v in out["compute"].values()):
            return "compute stages"
    elif name == "plan_request":
        if not (_unit(out["feet"]["left"]["quat"]) and _unit(out["feet"]["right"]["quat"])):
            return "a quaternion without unit norm"
        if out["swing"] not in ("left", "right") or out["step_index"] < 0:
            return f"swing {out['swing']!r}, step_index {out['step_index']}"
    elif name == "sim_truth":
        if not _unit(out["base"]["quat"]):
            return "base quaternion without unit norm"
        if len(out["contacts"]) > 1000 or not -10.0 <= out["clearance"] <= 1000.0:
            return f"{len(out['contacts'])} contacts, clearance {out['clearance']}"
    elif name == "walk_cmd":
        if not out["stop"] and (
            out["steps"] is None or out["step_length"] is None or out["step_time"] is None
        ):
            return "a walk without steps, step_length or step_time"
        if out["step_time"] is not None and not 0 < out["step_time"] <= 60:
            return f"step_time {out['step_time']}"
    elif name == "start":
        if not 0 < out["duration"] <= 1e6 or out["mode"] not in ("lockstep", "realtime"):
            return f"duration {out['duration']}, mode {out['mode']!r}"
    elif name == "status":
        for ch, per in (out["rejected"] or {}).items():
            if len(per) > len(msgs.REASONS) or any(
                not isinstance(c, int) or c < 0 for c in per.values()
            ):
                return f"rejected[{ch!r}] = {per}"
    elif name in ("heartbeat",):
        if not 0 <= out["pid"] <= 2**31 or out["seq"] < 0:
            return f"pid {out['pid']}, seq {out['seq']}"
    elif name == "rejected":
        if out["reason"] not in msgs.REASONS:
            return f"reason {out['reason']!r}"
    elif name == "plan_stats":
        if not (0 <= out["plan_time"] <= 60 and 0 <= out["latency"] <= 60):
            return f"plan_time {out['plan_time']}, latency {out['latency']}"
    return None


class MessageTarget(Target):
    """One zenoh channel, decoded with ``messages.Rejections.decode`` as a receiving process does."""

    errors = (msgs.MessageError,)

    def __init__(self, schema_name: str) -> None:
        self.name = schema_name
        self.schema_name = schema_name
        super().__init__()
        self.rejections: msgs.Rejections | None = None

    def make_examples(self) -> list[tuple[Any, str]]:
        return _message_examples()[self.schema_name]

    def encode(self, obj: Any) -> bytes:
        return msgpack.packb(obj, use_bin_type=True)

    def decode(self, data: Any, key: str) -> Any:
        assert self.rejections is not None
        out = self.rejections.decode(data, key)
        if out is None:
            raise self.rejections.last  # type: ignore[misc]  # counted; re-raised for the bookkeeping
        return out

    def reason(self, err: BaseException) -> str:
        return err.reason  # type: ignore[attr-defined]

    def check(self, out: Any, data: Any, key: str) -> str | None:
        return _message_problem(out, key)

    def other_keys(self) -> Sequence[str]:
        own = {k for _, k in self.examples}
        return [
            k
            for k in (
                *_KEY_OF.values(),
                "lola/sys/heartbeat/planner",
                "lola/sys/status/controller",
                "lola/sys/rejected/controller",
                "lola/sys/heartbeat/controller",
                "lola/sys/status/planner",
                *_WRONG_KEYS,
            )
            if k not in own
        ]

    def other_schemas(self) -> Sequence[Any]:
        return [
            ex
            for name, exs in _message_examples().items()
            if name != self.schema_name
            for ex, _ in exs
        ]


# ---- the perception process's obstacle service ---------------------------------------------------


class RequestTarget(Target):
    """``perception_stub.requests.parse_request``: what ``lola obstacle`` sends the perception process."""

    name = "perception_request"
    errors = (msgs.MessageError,)

    def make_examples(self) -> list[tuple[Any, str]]:
        from perception_stub import requests as rq

        s = rq.REQUEST_SCHEMA
        return [
            (
                {
                    "schema": s,
                    "op": "add_object",
                    "object": {
                        "id": "b1",
                        "shape": "box",
                        "size": [0.1, 0.3, 0.2],
                        "position": [1.5, 0.0, 0.0],
                        "yaw": 0.1,
                        "velocity": [0.0, 0.1, 0.0],
                    },
                },
                rq.KEY_REQUEST,
            ),
            (
                {
                    "schema": s,
                    "op": "add_ssv",
                    "id": "s1",
                    "parts": [
                        {
                            "type": "line",
                            "points": [[1.0, 0.0, 0.1], [1.0, 0.3, 0.1]],
                            "radius": 0.05,
                        },
                        {
                            "type": "triangle",
                            "points": [[2.0, 0.0, 0.0], [2.0, 0.2, 0.0], [2.0, 0.0, 0.2]],
                            "radius": 0.01,
                        },
                        {"type": "point", "points": [[1.0, 2.0, 3.0]], "radius": 0.2},
                    ],
                },
                rq.KEY_REQUEST,
            ),
            ({"schema": s, "op": "remove", "id": "box 1"}, rq.KEY_REQUEST),
            ({"schema": s, "op": "clear", "all": True}, rq.KEY_REQUEST),
            ({"schema": s, "op": "list"}, rq.KEY_REQUEST),
        ]

    def encode(self, obj: Any) -> bytes:
        return msgpack.packb(obj, use_bin_type=True)

    def decode(self, data: Any, key: str) -> Any:
        from perception_stub.requests import parse_request

        return parse_request(data)

    def reason(self, err: BaseException) -> str:
        return err.reason  # type: ignore[attr-defined]

    def other_schemas(self) -> Sequence[Any]:
        return [ex for exs in _message_examples().values() for ex, _ in exs[:1]]

    def check(self, out: Any, data: Any, key: str) -> str | None:
        from perception_stub import requests as rq

        op = getattr(out, "op", None)
        if op == "add_object":
            o = out.obj
            if not all(math.isfinite(s) and rq.MIN_SIZE <= s <= rq.MAX_SIZE for s in o.size):
                return f"size {o.size}"
            if not (np.isfinite(o.position).all() and np.abs(o.position).max() <= rq.MAX_POSITION):
                return f"position {o.position}"
            if not (np.isfinite(o.velocity).all() and np.abs(o.velocity).max() <= rq.MAX_SPEED):
                return f"velocity {o.velocity}"
            if not (math.isfinite(o.yaw) and abs(o.yaw) <= rq.MAX_YAW) or not rq.ID_RE.fullmatch(
                o.id
            ):
                return f"yaw {o.yaw}, id {o.id!r}"
        elif op == "add_ssv":
            if not rq.ID_RE.fullmatch(out.id) or not 1 <= len(out.parts) <= rq.MAX_REQUEST_PARTS:
                return f"id {out.id!r}, {len(out.parts)} parts"
            for i, p in enumerate(out.parts):
                q = _part_problem(
                    {"type": p.kind, "points": p.points, "radius": p.radius},
                    f"parts[{i}]",
                    radius_lo_open=True,
                    coord=rq.MAX_POSITION,
                    r_max=rq.MAX_RADIUS,
                )
                if q:
                    return q
        elif op == "remove":
            if not (isinstance(out.id, str) and 0 < len(out.id) <= 64):
                return f"id {out.id!r}"
        elif op == "clear":
            if not isinstance(out.all, bool):
                return f"all {out.all!r}"
        elif op != "list":
            return f"decoded to {out!r}"
        return None


class ReplyTarget(Target):
    """``perception_stub.requests.decode_reply``: the perception process's answer, read by ``lola obstacle``."""

    name = "perception_reply"
    errors = (msgs.MessageError,)

    def make_examples(self) -> list[tuple[Any, str]]:
        from perception_stub import requests as rq

        s = rq.REPLY_SCHEMA
        items = [
            {
                "id": "box",
                "kind": "object",
                "origin": "scenario",
                "state": "present",
                "shape": "box",
                "size": [0.08, 0.35, 0.161],
                "position": [1.2, -0.11, 0.0],
                "yaw": 0.0,
                "velocity": [0.0, 0.0, 0.0],
                "appear_at": 0.0,
                "vanish_at": 6.0,
                "parts": [_PART_LINE],
            },
            {
                "id": "s1",
                "kind": "ssv",
                "origin": "runtime",
                "state": "present",
                "parts": [_PART_TRI, _PART_POINT],
            },
        ]
        return [
            (
                {
                    "schema": s,
                    "t": 4.5,
                    "ok": True,
                    "op": "list",
                    "detail": "1 item",
                    "ids": ["box"],
                    "items": items[:1],
                },
                rq.KEY_REQUEST,
            ),
            (
                {
                    "schema": s,
                    "t": 4.5,
                    "ok": True,
                    "op": "list",
                    "detail": "1 item",
                    "ids": ["s1"],
                    "items": items[1:],
                },
                rq.KEY_REQUEST,
            ),
            (
                {
                    "schema": s,
                    "t": 4.5,
                    "ok": False,
                    "op": "add_object",
                    "detail": "size[0]: must be >= 0.001",
                    "reason": "out_of_range",
                    "ids": [],
                },
                rq.KEY_REQUEST,
            ),
        ]

    def encode(self, obj: Any) -> bytes:
        return msgpack.packb(obj, use_bin_type=True)

    def decode(self, data: Any, key: str) -> Any:
        from perception_stub.requests import decode_reply

        return decode_reply(data)

    def reason(self, err: BaseException) -> str:
        return err.reason  # type: ignore[attr-defined]

    def other_schemas(self) -> Sequence[Any]:
        return [ex for exs in _message_examples().values() for ex, _ in exs[:1]]

    def check(self, out: Any, data: Any, key: str) -> str | None:
        if not isinstance(out.ok, bool) or not isinstance(out.op, str) or len(out.op) > 32:
            return f"ok {out.ok!r}, op {out.op!r}"
        if not (isinstance(out.t, float) and math.isfinite(out.t)) or len(out.detail) > 1000:
            return f"t {out.t!r}, detail of {len(out.detail)}"
        if out.reason is not None and out.reason not in msgs.REASONS:
            return f"reason {out.reason!r}"
        if len(out.ids) > 20_000 or any(not isinstance(i, str) or len(i) > 64 for i in out.ids):
            return "ids"
        for i, it in enumerate(out.items or ()):
            for j, part in enumerate(it.get("parts") or []):
                q = _part_problem(part, f"items[{i}].parts[{j}]")
                if q:
                    return q
        return _generic_problems(list(out.items or ()), "items")


# ---- the actuator bus over zenoh ------------------------------------------------------------------


class BusTarget(Target):
    """``rt_core.bus.zenoh_transport.decode_record``: one actuator-bus record (state or command) over zenoh."""

    name = "bus_record"

    def __init__(self) -> None:
        from rt_core.bus.shm_bus import DEFAULT_LAYOUT, BusLayoutError
        from rt_core.bus.zenoh_transport import SCHEMA, decode_record

        self.errors = (BusLayoutError,)
        self._schema = SCHEMA
        self._decode = decode_record
        self._hash = DEFAULT_LAYOUT.layout_hash
        self._size = {
            "state": DEFAULT_LAYOUT.state_dtype.itemsize,
            "command": DEFAULT_LAYOUT.command_dtype.itemsize,
        }
        self._out = {b: np.zeros(n, np.uint8) for b, n in self._size.items()}
        super().__init__()

    def make_examples(self) -> list[tuple[Any, str]]:
        rng = random.Random(7)
        return [
            (
                {
                    "schema": self._schema,
                    "block": b,
                    "layout": self._hash,
                    "t": 1.7e9 + 0.25,
                    "rec": rng.randbytes(n),
                },
                b,
            )
            for b, n in self._size.items()
        ]

    def encode(self, obj: Any) -> bytes:
        return msgpack.packb(obj, use_bin_type=True)

    def decode(self, data: Any, key: str) -> Any:
        out = self._out[key]
        out[:] = 0
        self._decode(data, key, self._hash, out)
        return out

    def other_keys(self) -> Sequence[str]:
        return ("state", "command")

    def reason(self, err: BaseException) -> str:
        text = str(err)
        for pattern, name in (
            ("not valid msgpack", "not_msgpack"),
            ("not a map", "not_a_map"),
            ("schema", "schema"),
            ("arrived on", "block"),
            ("layout hash", "layout"),
            ("record is", "record_size"),
        ):
            if pattern in text:
                return name
        return "other"

    def check(self, out: Any, data: Any, key: str) -> str | None:
        try:
            msg = msgpack.unpackb(data, raw=False, strict_map_key=False)
        except Exception as exc:  # accepted although plain msgpack cannot read it
            return f"accepted a payload msgpack rejects: {type(exc).__name__}"
        if (
            not isinstance(msg, dict)
            or msg.get("schema") != self._schema
            or msg.get("block") != key
        ):
            return (
                f"accepted schema/block {msg.get('schema')!r}/{msg.get('block')!r} on {key}"
                if isinstance(msg, dict)
                else f"accepted a {type(msg).__name__}"
            )
        lay = msg.get("layout")
        if not isinstance(lay, int) or isinstance(lay, bool) or lay != self._hash:
            return f"accepted layout {lay!r}"
        rec = msg.get("rec")
        if not isinstance(rec, bytes) or len(rec) != self._size[key] or out.tobytes() != rec:
            return "the record copied differs from the message's"
        return None


# ---- files: scenario (TOML text) and SSV tables ---------------------------------------------------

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


#: a valid scenario in the file's own layout (tables, comments), for character-level mutations
SCENARIO_TEXT = """\
name = "fuzz"   # a comment
duration = 9.5
[walk]
steps = 4
step_length = 0.25
step_time = 0.9
turn_per_step_deg = 5.0
[[object]]
id = "box"
shape = "box"
size = [0.08, 0.35, 0.161]
position = [1.2, -0.11, 0.0]
vanish_at = 6.0
velocity = [0.1, 0.0, 0.0]
[object.ssv]
parts = [{ type = "line", points = [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]], radius = 0.10 }]
"""
#: a second, smaller one with the other optional keys (two short examples parse faster than one long)
SCENARIO_SMALL_TEXT = """\
name = "small"
description = "one ball"
[walk]
steps = 2
step_length = -0.1
step_time = 1.2
step_width = 0.2
sideways_step = 0.05
step_height = 0.06
double_support = 0.25
[[object]]
id = "ball"
shape = "sphere"
size = [0.1]
position = [2.0, 0.0, 0.0]
yaw = 0.2
appear_at = 1.0
"""

_TOML_SNIPPETS = (
    "[",
    "]",
    "{",
    "}",
    "=",
    '"',
    "'",
    "\n",
    "#",
    ",",
    ".",
    "[[object]]\n",
    "[walk]\n",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "9" * 30,
    "9" * 5000,
    "0x7fffffffffffffff",
    "1979-05-27T07:32:00Z",
    "\x00",
    "\\u0000",
    "\ud7ff",
    "true",
    "steps = 3\n",
    'name = "b"\n',
    '"""',
    "'''",
    "+",
    "_",
    "0b1",
    "[[walk]]\n",
)


class ScenarioTarget(Target):
    """``rt_core.world.scenario.loads_scenario``: a scenario file's text, as a person may have typed it."""

    name = "scenario"
    toml = True

    def __init__(self) -> None:
        from rt_core.world.scenario import ScenarioError

        self.errors = (ScenarioError,)
        self._cache: dict[int, str] = {}
        super().__init__()
        for ex, _ in self.examples:  # the examples' containers live as long as the target
            for _, v in [((), ex)] + _paths(ex):
                if isinstance(v, (list, dict)):
                    self._cache[id(v)] = toml_value(v)
        # character-level mutations start from the file's own layout
        self._ex_payloads = [SCENARIO_TEXT, SCENARIO_SMALL_TEXT]

    def make_examples(self) -> list[tuple[Any, str]]:
        import tomllib

        return [
            (tomllib.loads(SCENARIO_TEXT), "fuzz.toml"),
            (tomllib.loads(SCENARIO_SMALL_TEXT), "small.toml"),
        ]

    def encode(self, obj: Any) -> str:
        return toml_doc(obj, self._cache)

    def decode(self, data: Any, key: str) -> Any:
        from rt_core.world.scenario import loads_scenario

        return loads_scenario(data, key)

    def schema_path(self) -> Path | None:
        return None

    def raw_input(self, rng: random.Random) -> Any:
        n = rng.choice((0, 1, 2, 5, 16, 64, 300, 1000))
        b = rng.randbytes(n)
        return b.decode("latin-1") if rng.random() < 0.5 else b.decode("utf-8", "replace")

    def flip(self, rng: random.Random, payload: Any) -> Any:
        s = payload
        for _ in range(rng.randint(1, 4)):
            i = rng.randint(0, len(s))
            r = rng.random()
            if r < 0.3:
                s = s[:i] + rng.choice(_TOML_SNIPPETS) + s[i:]
            elif r < 0.6:
                s = s[:i] + s[i + rng.randint(1, 12) :]
            elif r < 0.8 and s:
                s = s[:i] + chr(rng.randrange(0x20, 0x7F)) + s[i + 1 :]
            else:
                s = s[:i]
        return s

    def _huge_case(self, rng: random.Random, j: int) -> Any:
        ex, _ = self.examples[0]  # the one with an SSV table
        kind = rng.choice(
            (
                "deep_array",
                "deep_table",
                "long_string",
                "long_array",
                "many_objects",
                "big_int",
                "many_parts",
            )
        )
        if kind == "deep_array":
            d = rng.choice((50, 400, 2000, 20_000))
            return toml_doc(ex).replace("steps = 4", "steps = " + "[" * d + "]" * d)
        if kind == "deep_table":
            d = rng.choice((50, 400, 2000))
            return toml_doc(ex) + "x = " + "{a = " * d + "1" + "}" * d + "\n"
        if kind == "long_string":
            return toml_doc(_set(ex, ("name",), "n" * rng.choice((257, 5000, 70_000))))
        if kind == "long_array":
            return toml_doc(_set(ex, ("object", 0, "size"), [0.1] * rng.choice((4, 100, 1000))))
        if kind == "many_parts":
            return toml_doc(
                _set(ex, ("object", 0, "ssv", "parts"), [_PART_LINE] * rng.choice((64, 65, 200)))
            )
        if kind == "big_int":
            return toml_doc(ex).replace(
                "steps = 4", "steps = " + "9" * rng.choice((20, 400, 4301, 10_000))
            )
        ball = self.examples[1][0]["object"][
            0
        ]  # the 10,001-object case is in the systematic part (0.3 s)
        return toml_doc(
            _set(
                ex, ("object",), [{**ball, "id": f"b{i}"} for i in range(rng.choice((3, 30, 100)))]
            )
        )

    def systematic(self) -> list[Case]:
        if self._systematic is None:
            cases = super().systematic()
            ex = self.examples[0][0]
            cases.append((SCENARIO_TEXT, "fuzz.toml", "sys:valid_text"))
            cases.append((SCENARIO_SMALL_TEXT, "small.toml", "sys:valid_text"))
            for big in (
                "9" * 25,
                "9" * 400,
                "-" + "9" * 400,
            ):  # beyond any float: math.isfinite overflows
                for (exj, key), paths in zip(self.examples, self._ex_paths):
                    for path, v in paths:
                        if _is_num(v):
                            text = toml_doc(_set(exj, path, 8765432.125)).replace(
                                "8765432.125", big
                            )
                            cases.append((text, key, f"sys:bigint@{'/'.join(map(str, path))}"))
            balls = [{**self.examples[1][0]["object"][0], "id": f"b{i}"} for i in range(10_001)]
            cases.append((toml_doc(_set(ex, ("object",), balls)), "fuzz.toml", "sys:10001_objects"))
            cases.append(
                (
                    toml_doc(ex).replace("steps = 4", "steps = " + "[" * 100_000 + "]" * 100_000),
                    "fuzz.toml",
                    "sys:deep_100000",
                )
            )
            cases.append((b"name = 'x'", "fuzz.toml", "sys:bytes"))
            self._systematic = cases
        return self._systematic

    def reason(self, err: BaseException) -> str:
        text = str(err)
        for pattern, name in (
            ("nested too deeply", "too_deep"),
            ("not valid TOML", "not_toml"),
            ("unknown key", "unknown_key"),
            (": missing", "missing"),
            ("finite", "not_finite"),
            ("duplicate", "duplicate_id"),
            ("at most", "too_large"),
            ("must be in", "out_of_range"),
            ("must be >", "out_of_range"),
            ("must be <", "out_of_range"),
            ("must be", "bad_value"),
            ("needs", "bad_value"),
            ("must have", "wrong_size"),
        ):
            if pattern in text:
                return name
        return "other"

    def check(self, out: Any, data: Any, key: str) -> str | None:
        return scenario_problem(out)


def scenario_problem(sc: Any) -> str | None:
    """What is wrong with a loaded scenario, judged by what the group's channels can carry."""
    w = sc.walk
    if not (isinstance(sc.name, str) and sc.name.strip() and len(sc.name) <= 256):
        return f"name of {len(sc.name)} characters"
    if not (isinstance(w.steps, int) and 0 <= w.steps <= 10_000):
        return f"walk.steps {w.steps} (the walk command carries 0..10000)"
    nums = (
        w.step_length,
        w.step_time,
        w.step_width,
        w.turn_per_step_deg,
        w.sideways_step,
        w.step_height,
        w.double_support,
    )
    if not all(isinstance(x, float) and math.isfinite(x) for x in nums):
        return f"walk numbers {nums}"
    if not (
        w.step_time > 0
        and w.step_width > 0
        and 0 <= w.double_support < 1
        and abs(w.step_length) <= 1.0
    ):
        return f"walk {w}"
    if sc.duration is not None and not (math.isfinite(sc.duration) and 0 < sc.duration <= 1e6):
        return f"duration {sc.duration} (lola.start carries (0, 1e6] s)"
    if len(sc.objects) > 10_000 or len({o.id for o in sc.objects}) != len(sc.objects):
        return f"{len(sc.objects)} objects, ids not unique or too many"
    for o in sc.objects:
        if not (0 < len(o.id) <= 64):
            return f"object id of {len(o.id)} characters"
        if not all(math.isfinite(s) and 0 < s <= 100 for s in o.size):
            return f"object {o.id!r} size {o.size} (lola.world_objects carries (0, 100] m)"
        if not (np.isfinite(o.position).all() and np.abs(o.position).max() <= 1e4):
            return f"object {o.id!r} position {o.position}"
        if not (np.isfinite(o.velocity).all() and np.abs(o.velocity).max() <= 100):
            return f"object {o.id!r} velocity {o.velocity}"
        if not (math.isfinite(o.yaw) and abs(o.yaw) <= 100):
            return f"object {o.id!r} yaw {o.yaw}"
        if not (
            0 <= o.appear_at <= 1e10
            and o.appear_at < o.vanish_at
            and (o.vanish_at <= 1e10 or o.vanish_at == INF)
        ):
            return f"object {o.id!r} appear_at {o.appear_at}, vanish_at {o.vanish_at}"
        if o.ssv is not None:
            if not 1 <= len(o.ssv) <= 64:
                return f"object {o.id!r}: {len(o.ssv)} SSV parts"
            for i, p in enumerate(o.ssv):
                q = _ssv_problem(p, f"object {o.id!r} ssv[{i}]")
                if q:
                    return q
    return None


def _ssv_problem(s: Any, where: str) -> str | None:
    return _part_problem(
        {"type": s.kind, "points": s.points, "radius": s.radius}, where, radius_lo_open=True
    )


class SSVTarget(Target):
    """``rt_core.model.ssv_model.parse_ssv``: one SSV table {type, points, radius} of a TOML file."""

    name = "ssv_table"
    toml = True

    def __init__(self) -> None:
        from rt_core.model.ssv_model import SSVModelError

        self.errors = (SSVModelError,)
        super().__init__()

    def make_examples(self) -> list[tuple[Any, str]]:
        return [
            (
                {"type": "line", "points": [[0.0, -0.05, 0.02], [0.0, 0.05, 0.02]], "radius": 0.03},
                "ssv[0]",
            ),
            (
                {
                    "type": "triangle",
                    "points": [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]],
                    "radius": 0.01,
                },
                "ssv[1]",
            ),
            ({"type": "point", "points": [[0.0, 0.0, 0.3]], "radius": 0.12}, "ssv[2]"),
        ]

    def encode(self, obj: Any) -> Any:
        return obj  # parse_ssv takes the parsed table

    def decode(self, data: Any, key: str) -> Any:
        from rt_core.model.ssv_model import parse_ssv

        return parse_ssv(data, "fuzz.toml", key)

    def schema_path(self) -> Path | None:
        return None

    def raw_input(self, rng: random.Random) -> Any:
        """Random bytes unpacked as msgpack when they are msgpack (any value), else the bytes themselves."""
        b = rng.randbytes(rng.choice((1, 2, 4, 16, 64, 300)))
        try:
            return msgpack.unpackb(b, raw=False, strict_map_key=False)
        except Exception:  # noqa: BLE001 (any unpacking failure: pass the bytes on)
            return b

    def flip(self, rng: random.Random, payload: Any) -> Any:
        """The table as TOML text with a few characters changed, parsed again (when it still parses)."""
        import tomllib

        text = "p = " + toml_value(payload)
        b = bytearray(text.encode())
        for _ in range(rng.randint(1, 3)):
            b[rng.randrange(len(b))] = rng.randrange(0x20, 0x7F)
        try:
            return tomllib.loads(b.decode("utf-8", "replace")).get("p", b.decode("latin-1"))
        except (tomllib.TOMLDecodeError, RecursionError):
            return b.decode("latin-1")

    def _huge_case(self, rng: random.Random, j: int) -> Any:
        ex, _ = self.examples[j]
        kind = rng.random()
        if kind < 0.3:
            deep: Any = 0.0
            for _ in range(rng.choice((50, 500))):
                deep = [deep]
            return _set(ex, ("points",), deep)
        if kind < 0.6:
            return _set(ex, ("points",), [[0.0, 0.0, 0.0]] * rng.choice((4, 1000, 100_000)))
        if kind < 0.8:
            return _set(ex, ("type",), "t" * 100_000)
        return _set(ex, ("radius",), rng.choice((10**400, -(10**400), 10**30)))

    def reason(self, err: BaseException) -> str:
        text = str(err)
        for pattern, name in (
            ("unknown key", "unknown_key"),
            (".type", "bad_type"),
            (": missing", "missing"),
            (".radius", "bad_radius"),
            ("distinct", "degenerate"),
            ("collinear", "degenerate"),
            (".points", "bad_points"),
            ("must be a table", "not_a_table"),
        ):
            if pattern in text:
                return name
        return "other"

    def check(self, out: Any, data: Any, key: str) -> str | None:
        return _ssv_problem(out, key)


# ---------------------------------------------------------------------------------------------
# the channels
# ---------------------------------------------------------------------------------------------

#: channel name -> how to build its target; the message channels carry their schema's name
CHANNELS: dict[str, Callable[[], Target]] = {
    **{
        name: (lambda name=name: MessageTarget(name))
        for name in (
            "world_objects",
            "obstacles",
            "walk_cmd",
            "plan_request",
            "plan_step",
            "telemetry",
            "sim_truth",
            "sim_event",
            "plan_stats",
            "run_info",
            "start",
            "stop",
            "heartbeat",
            "status",
            "rejected",
        )
    },
    "perception_request": RequestTarget,
    "perception_reply": ReplyTarget,
    "bus_record": BusTarget,
    "scenario": ScenarioTarget,
    "ssv_table": SSVTarget,
}


class _CountingHandler(logging.Handler):
    """Keeps the rejection log lines of a run (the logger does not propagate them to the terminal)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


class _Watchdog:
    """Turns an input that takes longer than ``limit`` s into a ``_Hang`` raised in the decoding thread.

    A timer signal every 0.5 s compares the input counter with its last value: cheap for the
    loop (one attribute write per input), and only possible in the main thread (elsewhere the
    run goes without it).
    """

    def __init__(self, limit: float) -> None:
        self.limit = limit
        self.index = -1
        self._seen, self._since = -2, time.monotonic()
        self._active = False
        self._old: Any = None

    def __enter__(self) -> _Watchdog:
        if hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGALRM, self._tick)
            signal.setitimer(signal.ITIMER_REAL, 0.5, 0.5)
            self._active = True
        return self

    def _tick(self, signum: int, frame: Any) -> None:
        now = time.monotonic()
        if self.index != self._seen:
            self._seen, self._since = self.index, now
        elif self.index >= 0 and now - self._since > self.limit:
            self._since = now
            raise _Hang(f"one input took more than {self.limit} s")

    def __exit__(self, *exc: object) -> None:
        if self._active:
            signal.setitimer(signal.ITIMER_REAL, 0, 0)
            signal.signal(signal.SIGALRM, self._old)


def _where(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    return f"{tb[-1].filename}:{tb[-1].lineno} in {tb[-1].name}" if tb else "?"


def run_channel(
    channel: str,
    n: int = DEFAULT_N,
    seed: int = DEFAULT_SEED,
    target: Target | None = None,
    hang_s: float = HANG_S,
) -> ChannelResult:
    """Generate ``n`` inputs for ``channel`` from ``seed`` and decode them; the counts and every failure.

    ``target`` replaces the channel's own (the tests pass a deliberately broken decoder to see
    that the run notices). Numpy floating-point warnings count as crashes: a decoder that
    computes with overflowing numbers has accepted something absurd.
    """
    tgt = target if target is not None else CHANNELS[channel]()
    res = ChannelResult(channel, seed)
    rng = random.Random(f"lola-fuzz:{seed}:{channel}")
    handler = _CountingHandler()
    rej_log = logging.Logger(f"lola.fuzz.{channel}")
    rej_log.addHandler(handler)
    if isinstance(tgt, MessageTarget):
        if tgt.rejections is None:
            tgt.rejections = msgs.Rejections(process="fuzz", log_interval=1.0, logger=rej_log)
        else:  # a test's own counter: its lines are checked the same way
            tgt.rejections.logger = rej_log
    errors = tgt.errors
    reasons = res.rejected_by_reason
    mutations = res.mutations
    slowest = 0.0
    clock = time.perf_counter
    t_start = clock()
    with _Watchdog(hang_s) as dog, warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for i in range(n):
            data, key, how = tgt.case(rng, i)
            cat = how.split("@", 1)[0].split("=", 1)[0]
            mutations[cat] = mutations.get(cat, 0) + 1
            dog.index = i
            t0 = clock()
            failure: tuple[str, BaseException | None, str] | None = None
            try:
                out = tgt.decode(data, key)
            except errors as err:
                res.rejected += 1
                r = tgt.reason(err)
                reasons[r] = reasons.get(r, 0) + 1
                detail = (
                    getattr(err, "detail", None) if isinstance(err, msgs.MessageError) else str(err)
                )
                if not detail or not str(err).strip():
                    res.empty_reasons += 1
                    failure = ("empty_reason", err, f"{type(err).__name__} without a reason")
                elif r == "invalid" and isinstance(err, msgs.MessageError):
                    wrapped = err.detail.split(":", 1)[0]
                    res.hook_errors[wrapped] = res.hook_errors.get(wrapped, 0) + 1
                    if wrapped not in HOOK_ERRORS:
                        res.masked_crashes += 1
                        # the hook's own exception survives as the context of the wrapping MessageError
                        failure = ("masked_crash", err.__context__ or err, err.detail[:500])
            except _Hang as exc:
                res.hangs += 1
                failure = ("hang", exc, str(exc))
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # noqa: BLE001 (the point: anything else is a crash)
                res.crashes += 1
                failure = ("crash", exc, f"{type(exc).__name__}: {exc}"[:500])
            else:
                res.accepted += 1
                try:
                    problem = tgt.check(out, data, key)
                except Exception as exc:  # noqa: BLE001 (e.g. sampling an accepted plan overflows)
                    problem = f"using the accepted value raised {type(exc).__name__}: {exc}"
                if problem:
                    res.invalid_accepted += 1
                    failure = ("invalid_accepted", None, problem)
            dt = clock() - t0
            if dt > slowest:
                slowest = dt
            if failure is not None and len(res.failures) < KEEP_FAILURES:
                kind, exc, text = failure
                res.failures.append(
                    Failure(kind, i, how, key, text, _where(exc) if exc else "-", _short(data))
                )
        dog.index = -1
    res.inputs = n
    res.seconds = clock() - t_start
    res.slowest_input_s = slowest
    if isinstance(tgt, MessageTarget):
        _check_counting(tgt.rejections, res, handler.lines)  # type: ignore[arg-type]
    return res


def _check_counting(rej: msgs.Rejections, res: ChannelResult, lines: list[str]) -> None:
    """``Rejections`` counted every rejection, per reason, and logged each reason at least once."""
    if rej.total != res.rejected:
        res.counting_errors.append(
            f"Rejections.total {rej.total} != {res.rejected} rejected inputs"
        )
    per_reason: dict[str, int] = {}
    for per in rej.as_dict().values():
        for r, c in per.items():
            per_reason[r] = per_reason.get(r, 0) + c
    if per_reason != res.rejected_by_reason:
        res.counting_errors.append(
            f"Rejections per reason {per_reason} != {res.rejected_by_reason}"
        )
    for r in per_reason:
        if not any(f": {r}: " in line for line in lines):
            res.counting_errors.append(f"no log line for reason {r}")


def run_all(
    channels: Sequence[str] | None = None, n: int = DEFAULT_N, seed: int = DEFAULT_SEED
) -> list[ChannelResult]:
    """``run_channel`` for each of ``channels`` (default: all)."""
    return [run_channel(c, n, seed) for c in (channels or list(CHANNELS))]


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--n", type=int, default=DEFAULT_N, help=f"inputs per channel (default {DEFAULT_N:,})"
    )
    parser.add_argument(
        "--seed", type=int, default=DEFAULT_SEED, help=f"random seed (default {DEFAULT_SEED})"
    )
    parser.add_argument(
        "--channel",
        action="append",
        choices=list(CHANNELS),
        metavar="NAME",
        help="only this channel (repeatable); one of: " + ", ".join(CHANNELS),
    )
    parser.add_argument("--json", action="store_true", help="print JSON for tools")


def run(args: argparse.Namespace) -> int:
    """Fuzz the chosen channels; exit 1 when any input crashed or hung, was accepted although invalid,
    or made a registered decoder fail with an undocumented exception (column "masked")."""
    if args.n < 1:
        print(f"lola fuzz: --n must be >= 1, got {args.n}")
        return 2
    results = []
    if not args.json:
        print(
            f"{'channel':20s} {'inputs':>8s} {'accepted':>8s} {'rejected':>8s} {'crashes':>7s} {'invalid':>7s} "
            f"{'masked':>6s} {'time s':>7s}  rejected by reason"
        )
    for ch in args.channel or list(CHANNELS):
        res = run_channel(ch, args.n, args.seed)
        results.append(res)
        if not args.json:
            why = ", ".join(
                f"{k} {v}" for k, v in sorted(res.rejected_by_reason.items(), key=lambda kv: -kv[1])
            )
            print(
                f"{ch:20s} {res.inputs:8d} {res.accepted:8d} {res.rejected:8d} {res.crashes + res.hangs:7d} "
                f"{res.invalid_accepted:7d} {res.masked_crashes:6d} {res.seconds:7.1f}  {why}",
                flush=True,
            )
            if not res.ok:
                print(res.report(), flush=True)
    ok = all(r.ok for r in results)
    if args.json:
        print(
            json.dumps(
                {
                    "schema": "lola.fuzz/1",
                    "seed": args.seed,
                    "n": args.n,
                    "ok": ok,
                    "seconds": round(sum(r.seconds for r in results), 3),
                    "channels": [r.as_dict() for r in results],
                },
                indent=2,
            )
        )
    else:
        print(
            f"total {sum(r.inputs for r in results)} inputs in {sum(r.seconds for r in results):.1f} s, seed "
            f"{args.seed}: {'no crash' if ok else 'FAILURES above'}"
        )
    return 0 if ok else 1
