"""One target per decoder of outside input: how to encode its examples, decode, classify, check.

``CHANNELS`` names them: the 16 zenoh message schemas (through ``messages.Rejections.decode``,
as a receiving process decodes), the perception process's obstacle-service request and reply,
the actuator-bus record over zenoh, scenario text and SSV tables. A decoder must return a
valid value or raise one of its target's ``errors`` with a reason; ``reason`` names the
rejection's class for the counts, ``check`` asks ``oracles`` what is wrong with an accepted one.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from typing import Any

import msgpack
import numpy as np

from deploy.fuzz.examples import (
    PART_LINE,
    SCENARIO_SMALL_TEXT,
    SCENARIO_TEXT,
    cached_message_examples,
    reply_examples,
    request_examples,
    ssv_examples,
)
from deploy.fuzz.mutate import TOML_SNIPPETS, Case, Path, Target, is_number, set_at, tree_paths
from deploy.fuzz.oracles import (
    KEY_OF,
    bus_record_problem,
    message_problem,
    reply_problem,
    request_problem,
    scenario_problem,
    ssv_problem,
)
from deploy.fuzz.toml_text import toml_doc, toml_value
from rt_core import messages as msgs

# ---- zenoh message channels -------------------------------------------------------------------

#: keys of no channel of the group, or another process's (wrong_key mutations)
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


class MessageTarget(Target):
    """One zenoh channel, decoded by ``messages.Rejections.decode`` as a receiving process does."""

    errors = (msgs.MessageError,)

    def __init__(self, schema_name: str) -> None:
        self.name = schema_name
        self.schema_name = schema_name
        super().__init__()
        self.rejections: msgs.Rejections | None = None

    def make_examples(self) -> list[tuple[Any, str]]:
        return cached_message_examples()[self.schema_name]

    def encode(self, obj: Any) -> bytes:
        return msgpack.packb(obj, use_bin_type=True)

    def decode(self, data: Any, key: str) -> Any:
        assert self.rejections is not None
        out = self.rejections.decode(data, key)
        if out is None:
            # counted; re-raised for the bookkeeping
            raise self.rejections.last  # type: ignore[misc]
        return out

    def reason(self, err: BaseException) -> str:
        return err.reason  # type: ignore[attr-defined]

    def check(self, out: Any, data: Any, key: str) -> str | None:
        return message_problem(out, key)

    def other_keys(self) -> Sequence[str]:
        own = {k for _, k in self.examples}
        return [
            k
            for k in (
                *KEY_OF.values(),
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
            for name, exs in cached_message_examples().items()
            if name != self.schema_name
            for ex, _ in exs
        ]


# ---- the perception process's obstacle service ---------------------------------------------------


class RequestTarget(Target):
    """``perception_stub.requests.parse_request``: what ``lola obstacle`` sends perception."""

    name = "perception_request"
    errors = (msgs.MessageError,)

    def make_examples(self) -> list[tuple[Any, str]]:
        return request_examples()

    def encode(self, obj: Any) -> bytes:
        return msgpack.packb(obj, use_bin_type=True)

    def decode(self, data: Any, key: str) -> Any:
        from perception_stub.requests import parse_request

        return parse_request(data)

    def reason(self, err: BaseException) -> str:
        return err.reason  # type: ignore[attr-defined]

    def other_schemas(self) -> Sequence[Any]:
        return [ex for exs in cached_message_examples().values() for ex, _ in exs[:1]]

    def check(self, out: Any, data: Any, key: str) -> str | None:
        return request_problem(out)


class ReplyTarget(Target):
    """``perception_stub.requests.decode_reply``: perception's answer, read by ``lola obstacle``."""

    name = "perception_reply"
    errors = (msgs.MessageError,)

    def make_examples(self) -> list[tuple[Any, str]]:
        return reply_examples()

    def encode(self, obj: Any) -> bytes:
        return msgpack.packb(obj, use_bin_type=True)

    def decode(self, data: Any, key: str) -> Any:
        from perception_stub.requests import decode_reply

        return decode_reply(data)

    def reason(self, err: BaseException) -> str:
        return err.reason  # type: ignore[attr-defined]

    def other_schemas(self) -> Sequence[Any]:
        return [ex for exs in cached_message_examples().values() for ex, _ in exs[:1]]

    def check(self, out: Any, data: Any, key: str) -> str | None:
        return reply_problem(out)


# ---- the actuator bus over zenoh --------------------------------------------------------------


class BusTarget(Target):
    """``rt_core.bus.zenoh_transport.decode_record``: one actuator-bus record over zenoh.

    A record is the state or the command block, as the bus's remote transport carries it.
    """

    name = "bus_record"

    def __init__(self) -> None:
        from rt_core.bus.errors import BusLayoutError
        from rt_core.bus.layout import DEFAULT_LAYOUT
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
        return bus_record_problem(out, data, key, self._schema, self._hash, self._size)


# ---- files: scenario (TOML text) and SSV tables --------------------------------------------------


class ScenarioTarget(Target):
    """``rt_core.world.scenario.loads_scenario``: a scenario file's text, as a person typed it."""

    name = "scenario"
    toml = True

    def __init__(self) -> None:
        from rt_core.world.scenario import ScenarioError

        self.errors = (ScenarioError,)
        self._cache: dict[int, str] = {}
        super().__init__()
        for ex, _ in self.examples:  # the examples' containers live as long as the target
            for _, v in [((), ex)] + tree_paths(ex):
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
                s = s[:i] + rng.choice(TOML_SNIPPETS) + s[i:]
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
            return toml_doc(set_at(ex, ("name",), "n" * rng.choice((257, 5000, 70_000))))
        if kind == "long_array":
            return toml_doc(set_at(ex, ("object", 0, "size"), [0.1] * rng.choice((4, 100, 1000))))
        if kind == "many_parts":
            return toml_doc(
                set_at(ex, ("object", 0, "ssv", "parts"), [PART_LINE] * rng.choice((64, 65, 200)))
            )
        if kind == "big_int":
            return toml_doc(ex).replace(
                "steps = 4", "steps = " + "9" * rng.choice((20, 400, 4301, 10_000))
            )
        # a few balls; the 10,001-object case is in the systematic part (0.3 s)
        ball = self.examples[1][0]["object"][0]
        return toml_doc(
            set_at(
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
                        if is_number(v):
                            text = toml_doc(set_at(exj, path, 8765432.125)).replace(
                                "8765432.125", big
                            )
                            cases.append((text, key, f"sys:bigint@{'/'.join(map(str, path))}"))
            balls = [{**self.examples[1][0]["object"][0], "id": f"b{i}"} for i in range(10_001)]
            cases.append(
                (toml_doc(set_at(ex, ("object",), balls)), "fuzz.toml", "sys:10001_objects")
            )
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


class SSVTarget(Target):
    """``rt_core.model.ssv_model.parse_ssv``: one SSV table {type, points, radius} of a file."""

    name = "ssv_table"
    toml = True

    def __init__(self) -> None:
        from rt_core.model.ssv_model import SSVModelError

        self.errors = (SSVModelError,)
        super().__init__()

    def make_examples(self) -> list[tuple[Any, str]]:
        return ssv_examples()

    def encode(self, obj: Any) -> Any:
        return obj  # parse_ssv takes the parsed table

    def decode(self, data: Any, key: str) -> Any:
        from rt_core.model.ssv_model import parse_ssv

        return parse_ssv(data, "fuzz.toml", key)

    def schema_path(self) -> Path | None:
        return None

    def raw_input(self, rng: random.Random) -> Any:
        """Random bytes unpacked as msgpack when they are msgpack (any value), else the bytes."""
        b = rng.randbytes(rng.choice((1, 2, 4, 16, 64, 300)))
        try:
            return msgpack.unpackb(b, raw=False, strict_map_key=False)
        except Exception:  # noqa: BLE001 (any unpacking failure: pass the bytes on)
            return b

    def flip(self, rng: random.Random, payload: Any) -> Any:
        """The table as TOML text with a few characters changed, parsed again if it still parses."""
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
            return set_at(ex, ("points",), deep)
        if kind < 0.6:
            return set_at(ex, ("points",), [[0.0, 0.0, 0.0]] * rng.choice((4, 1000, 100_000)))
        if kind < 0.8:
            return set_at(ex, ("type",), "t" * 100_000)
        return set_at(ex, ("radius",), rng.choice((10**400, -(10**400), 10**30)))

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
        return ssv_problem(out, key)


# ---- the channels ------------------------------------------------------------------------------

#: channel name -> how to build its target; the message channels carry their schema's name
CHANNELS: dict[str, Callable[[], Target]] = {
    **{
        name: (lambda name=name: MessageTarget(name))
        for name in (
            "world_objects",
            "obstacles",
            "obstacle_changes",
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
