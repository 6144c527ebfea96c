"""The generators of bad input: edits of a valid example, values that break bounds, raw bytes.

``Target`` is the base of every channel's target (``targets.py``): from the channel's valid
examples it draws the inputs of a run, a systematic first part (every number position
non-finite, every field missing or of each wrong type, ...) and then random ones (raw and
flipped bytes, random values, wrong keys and schemas, huge values, structure-aware mutations).
Mutations copy only the containers on the mutated path, and huge values are spliced into the
packed payload as pre-built bytes, so that 100,000 inputs of a channel take seconds.
"""

from __future__ import annotations

import datetime as _dt
import random
import struct
import threading
from collections.abc import Iterator, Sequence
from typing import Any

import msgpack

NAN, INF = float("nan"), float("inf")

Path = tuple  # keys and indices from the root
Case = tuple[Any, str, str]  # (input, key, how)


# ---- paths into a tree, path-copying edits ---------------------------------------------------


def tree_paths(obj: Any, prefix: Path = ()) -> list[tuple[Path, Any]]:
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
        out.extend(tree_paths(v, p))
    return out


def get_at(obj: Any, path: Path) -> Any:
    for k in path:
        obj = obj[k]
    return obj


def set_at(obj: Any, path: Path, value: Any) -> Any:
    """A copy of ``obj`` with ``value`` at ``path``; only the containers on the path are copied.

    Raises LookupError/TypeError when the path no longer exists (an earlier mutation removed it).
    """
    if not path:
        return value
    k = path[0]
    new = dict(obj) if isinstance(obj, dict) else list(obj)
    new[k] = set_at(obj[k], path[1:], value)
    return new


def delete_at(obj: Any, path: Path) -> Any:
    """A copy of ``obj`` without the entry at ``path``."""
    parent = get_at(obj, path[:-1])
    if isinstance(parent, dict):
        new_parent: Any = {k: v for k, v in parent.items() if k != path[-1]}
    else:
        new_parent = list(parent)
        del new_parent[path[-1]]
    return set_at(obj, path[:-1], new_parent)


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# ---- value pools -----------------------------------------------------------------------------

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


# ---- huge values, spliced into the packed payload ---------------------------------------------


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


#: pieces of TOML syntax inserted into a scenario file's text (``ScenarioTarget.flip``)
TOML_SNIPPETS = (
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


# ---- a target's inputs ------------------------------------------------------------------------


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
        self._ex_paths = [tree_paths(ex) for ex, _ in self.examples]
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
        """The deterministic first inputs: each number non-finite, each field missing, ..."""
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
                if is_number(v):
                    for bad in (NAN, INF, -INF, -1.0, -1e-300, 1e308):
                        out.append(
                            (self.encode(set_at(ex, path, bad)), key, f"sys:number={bad!r}@{tag}")
                        )
                for bad in wrong_types:
                    if type(bad) is not type(v):
                        out.append(
                            (
                                self.encode(set_at(ex, path, bad)),
                                key,
                                f"sys:type={type(bad).__name__}@{tag}",
                            )
                        )
                out.append((self.encode(delete_at(ex, path)), key, f"sys:delete@{tag}"))
                if isinstance(v, dict):
                    out.append(
                        (
                            self.encode(set_at(ex, path, {**v, "zz_unknown": 1})),
                            key,
                            f"sys:extra@{tag}",
                        )
                    )
                if isinstance(v, list) and v:
                    out.append((self.encode(set_at(ex, path, v + v)), key, f"sys:doubled@{tag}"))
                    out.append((self.encode(set_at(ex, path, [])), key, f"sys:emptied@{tag}"))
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
        # the shares: 4% random bytes, 6% changed bytes, 4% a random value, 2% each wrong key,
        # another channel's message, a bad schema id (when the channel has them), 1.5% huge or
        # deep values, 1% the example itself; the rest (at least 77.5%) structure-aware mutations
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
        s = str(get_at(ex, path))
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
        return set_at(ex, path, bad)

    def _huge_case(self, rng: random.Random, j: int) -> Any:
        """An example with one value replaced by a huge or deep msgpack value (bytes channels)."""
        ex, _ = self.examples[j]
        paths = self._ex_paths[j]
        name, blob = rng.choice(_huge())
        path = rng.choice(paths)[0] if paths and rng.random() < 0.9 else ()
        payload = self.encode(set_at(ex, path, _MARK))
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
            cur = get_at(obj, path)
        except (LookupError, TypeError):
            return obj, f"skip@{tag}"
        r = rng.random()
        try:
            if is_number(cur) and r < 0.45:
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
                return set_at(obj, path, new), f"number@{tag}"
            if isinstance(cur, str) and r < 0.4:
                return set_at(obj, path, rng.choice(NASTY_STRINGS)), f"string@{tag}"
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
                return set_at(obj, path, new), f"list@{tag}"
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
                return set_at(
                    obj, path, {**cur, extra: _random_value(rng, 1, self.toml)}
                ), f"extra@{tag}"
            if r < 0.6:
                return delete_at(obj, path), f"delete@{tag}"
            if r < 0.7:
                return set_at(obj, path, rng.choice((NAN, INF, -INF))), f"nonfinite@{tag}"
            return set_at(obj, path, _other_type(rng, cur, self.toml)), f"type@{tag}"
        except (LookupError, TypeError):
            return obj, f"skip@{tag}"
