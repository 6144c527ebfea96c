"""Message schemas: round trips, every rejection reason, bounded unpacking, fuzzing the decoders."""

from __future__ import annotations

import copy
import logging
import math
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rt_core import messages as m
from rt_core.messages import codec, docs
from rt_core.model.ssv_model import SSV

DOCS = Path(__file__).resolve().parents[1] / "docs" / "channels.md"


def _quat_yaw(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def valid_examples() -> dict[str, dict]:
    """One valid message per built-in channel, written out by hand (plain Python values)."""
    n = 3
    return {
        m.KEY_WORLD_OBJECTS: {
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
                    "ssv": [
                        {
                            "type": "line",
                            "points": [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]],
                            "radius": 0.10,
                        }
                    ],
                },
                {
                    "id": "ball",
                    "shape": "sphere",
                    "size": [0.1],
                    "position": [2.0, 0.0, 0.0],
                    "yaw": 0.3,
                    "velocity": [-0.1, 0.0, 0.0],
                },
            ],
        },
        m.KEY_OBSTACLES: {
            "schema": "lola.obstacles/1",
            "t": 1.25,
            "source": "perception",
            "obstacles": [
                {
                    "id": "box",
                    "stamp": 1.2,
                    "parts": [
                        {
                            "type": "line",
                            "points": [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]],
                            "radius": 0.10,
                        }
                    ],
                },
                {
                    "id": "tri",
                    "stamp": 1.1,
                    "parts": [
                        {
                            "type": "triangle",
                            "points": [[2.0, -0.065, 0.0], [2.0, 0.065, 0.0], [2.0, 0.0, 0.3]],
                            "radius": 0.02,
                        },
                        {"type": "point", "points": [[2.0, 0.0, 0.1]], "radius": 0.0},
                    ],
                },
            ],
        },
        m.KEY_WALK: {
            "schema": "lola.walk_cmd/1",
            "t": 0.0,
            "steps": 8,
            "step_length": 0.3,
            "step_time": 1.0,
            "step_width": 0.2,
            "turn": 0.0,
            "sideways": 0.0,
            "stop": False,
        },
        m.KEY_PLAN_REQUEST: {
            "schema": "lola.plan_request/1",
            "t": 3.0,
            "step_index": 4,
            "t_boundary": 3.02,
            "swing": "left",
            "com": {"pos": [0.9, 0.01, 0.85], "vel": [0.3, -0.05, 0.0], "acc": [0.0, 0.4, 0.0]},
            "feet": {
                "left": {"pos": [0.9, 0.1, 0.0], "quat": _quat_yaw(0.1)},
                "right": {"pos": [1.2, -0.1, 0.0], "quat": [1.0, 0.0, 0.0, 0.0]},
            },
        },
        m.KEY_TELEMETRY: {
            "schema": "lola.telemetry/1",
            "t": 2.0,
            "cycle": [1000, 1001, 1002],
            "t_cycle": [2.0, 2.002, 2.004],
            "wake_latency": [2e-6, 3e-6, 1.5e-5],
            "compute": {"rca": [3e-4, 3.1e-4, 2.9e-4], "total": [8e-4, 8.2e-4, 7.9e-4]},
            "w0_F": [[0.1 * i, 0, 0.05, 0, 0, 0] for i in range(n)],
            "w1_F": [[0.1 * i, 0, 0.07, 0, 0, 0] for i in range(n)],
            "e_F": [[0, 0, 0.02, 0, 0, 0] for _ in range(n)],
            "d_obstacle": [0.3, 0.2, m.NO_DISTANCE],
            "d_self": [0.05, 0.04, 0.05],
            "active_pairs": [0, 1, 2],
        },
        m.KEY_TRUTH: {
            "schema": "lola.sim_truth/1",
            "t": 2.0,
            "base": {"pos": [0.5, 0.0, 0.9], "quat": [1.0, 0.0, 0.0, 0.0]},
            "contacts": [
                {"a": "l_foot", "b": "floor", "kind": "floor", "dist": -0.0005},
                {"a": "r_shank", "b": "box", "kind": "obstacle"},
            ],
            "clearance": -0.001,
            "fell": False,
        },
        "lola/sys/heartbeat/planner": {
            "schema": "lola.heartbeat/1",
            "t": 5.0,
            "process": "planner",
            "pid": 1234,
            "seq": 5,
        },
        "lola/sys/status/controller": {
            "schema": "lola.status/1",
            "t": 9.0,
            "process": "controller",
            "state": "stopped",
            "detail": "",
            "rejected": {"lola/env/obstacles": {"not_finite": 2}},
        },
        "lola/sys/rejected/controller": {
            "schema": "lola.rejected/1",
            "t": 9.0,
            "process": "controller",
            "channel": "lola/env/obstacles",
            "reason": "not_finite",
            "detail": "obstacles[0].parts[0].radius: must be finite, got nan",
            "total": 2,
        },
    }


EXAMPLES = valid_examples()
KEYS = list(EXAMPLES)


def reject(key: str, msg: object) -> m.MessageError:
    with pytest.raises(m.MessageError) as info:
        m.decode(msgpack.packb(msg, use_bin_type=True), key)
    return info.value


# ----------------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("key", KEYS)
def test_valid_example_decodes_on_its_channel(key: str) -> None:
    out = m.decode(msgpack.packb(EXAMPLES[key]), key)
    assert out["schema"] == EXAMPLES[key]["schema"]
    assert out["t"] == EXAMPLES[key]["t"]


@pytest.mark.parametrize("key", KEYS)
def test_what_encode_writes_takes_the_fast_path_to_the_same_message(key: str) -> None:
    payload = m.encode(EXAMPLES[key], key)
    fast = codec._fast_decoder(m.schema_for_key(key)).decode(payload)
    assert fast is not None, "encode's form is decoded by msgspec"
    assert _same(fast, _general(payload, key))
    # "t" twice (the last wins in msgspec): only the general path can tell, and refuses it
    n = len(payload and m.unpack(payload, 1 << 24))
    if payload[0] == 0x80 | n and n < 15:
        dup = bytes((0x80 | (n + 1),)) + payload[1:] + msgpack.packb("t") + msgpack.packb(0.5)
        assert codec._fast_decoder(m.schema_for_key(key)).decode(dup) is None
        with pytest.raises(m.MessageError, match="duplicate_key"):
            m.decode(dup, key)


def test_obstacles_decode_to_the_numbers_sent_and_to_ssvs() -> None:
    out = m.decode(msgpack.packb(EXAMPLES[m.KEY_OBSTACLES]), m.KEY_OBSTACLES)
    tri = out["obstacles"][1]["parts"][0]
    assert tri["points"].shape == (3, 3)
    assert tri["points"][2].tolist() == [2.0, 0.0, 0.3]
    ssvs = m.obstacle_ssvs(out)
    assert [s.kind for s in ssvs["tri"]] == ["triangle", "point"]
    assert ssvs["box"][0].radius == 0.10
    assert np.array_equal(
        ssvs["box"][0].points, np.array([[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]])
    )


def test_numpy_values_encode_to_the_same_message() -> None:
    msg = m.message(
        "obstacles",
        1.0,
        source="perception",
        obstacles=[
            {
                "id": "p",
                "stamp": np.float32(0.5),
                "parts": [m.ssv_part(SSV("point", np.array([[1.0, 2.0, 3.0]]), 0.25))],
            }
        ],
    )
    out = m.decode(m.encode(msg, m.KEY_OBSTACLES), m.KEY_OBSTACLES)
    part = out["obstacles"][0]["parts"][0]
    assert part["type"] == "point" and part["radius"] == 0.25
    assert part["points"].tolist() == [[1.0, 2.0, 3.0]]
    assert out["obstacles"][0]["stamp"] == 0.5


def test_a_zenoh_payload_decodes_directly() -> None:
    import zenoh

    out = m.decode(zenoh.ZBytes(msgpack.packb(EXAMPLES[m.KEY_WALK])), m.KEY_WALK)
    assert out["steps"] == 8
    with pytest.raises(m.MessageError, match="must be bytes"):
        m.decode("not bytes", m.KEY_WALK)


def test_absent_optional_fields_come_out_as_none_and_stop_needs_nothing_else() -> None:
    out = m.decode(msgpack.packb({"schema": "lola.walk_cmd/1", "t": 1.0, "stop": True}), m.KEY_WALK)
    assert out["stop"] is True and out["steps"] is None and out["turn"] is None


def test_telemetry_arrays_have_one_entry_per_cycle() -> None:
    out = m.decode(msgpack.packb(EXAMPLES[m.KEY_TELEMETRY]), m.KEY_TELEMETRY)
    assert out["w1_F"].shape == (3, 6) and out["w1_F"][2, 0] == pytest.approx(0.2)
    assert out["active_pairs"].dtype == np.int64 and out["active_pairs"].tolist() == [0, 1, 2]
    assert set(out["compute"]) == {"rca", "total"}


def test_to_jsonable_gives_plain_lists_and_drops_none() -> None:
    out = m.validate(EXAMPLES[m.KEY_WORLD_OBJECTS], m.KEY_WORLD_OBJECTS)
    j = m.to_jsonable(out)
    assert j["objects"][0]["size"] == [0.08, 0.35, 0.161]
    assert "velocity" not in j["objects"][0] and j["objects"][1]["velocity"] == [-0.1, 0.0, 0.0]


def test_json_schema_names_every_field_and_its_requirements() -> None:
    js = m.json_schema("lola.obstacles/1")
    part = js["properties"]["obstacles"]["items"]["properties"]["parts"]["items"]
    assert set(part["properties"]) == {"type", "points", "radius"}
    assert part["properties"]["type"]["enum"] == ["point", "line", "triangle"]
    assert part["properties"]["radius"]["minimum"] == 0.0
    assert js["additionalProperties"] is False and "t" in js["required"]


# ------------------------------------------------------------------------- each rejection reason


def _mutated(key: str, path: tuple, value: object = "__delete__") -> dict:
    msg = copy.deepcopy(EXAMPLES[key])
    obj = msg
    for p in path[:-1]:
        obj = obj[p]
    if value == "__delete__":
        del obj[path[-1]]
    else:
        obj[path[-1]] = value
    return msg


@pytest.mark.parametrize(
    "key, path, value, reason, detail",
    [
        (
            m.KEY_OBSTACLES,
            ("obstacles", 0, "parts", 0, "radius"),
            -0.1,
            "out_of_range",
            "obstacles[0].parts[0].radius",
        ),
        (
            m.KEY_OBSTACLES,
            ("obstacles", 0, "parts", 0, "radius"),
            float("nan"),
            "not_finite",
            "radius",
        ),
        (
            m.KEY_OBSTACLES,
            ("obstacles", 1, "parts", 0, "points", 1, 2),
            float("inf"),
            "not_finite",
            "obstacles[1].parts[0].points[1][2]",
        ),
        (
            m.KEY_OBSTACLES,
            ("obstacles", 0, "parts", 0, "points"),
            [[1.0, 2.0, 3.0]],
            "wrong_size",
            "a line SSV needs 2 points",
        ),
        (
            m.KEY_OBSTACLES,
            ("obstacles", 0, "parts", 0, "points", 0),
            [1.0, 2.0],
            "wrong_size",
            "points[0]",
        ),
        (
            m.KEY_OBSTACLES,
            ("obstacles", 0, "parts", 0, "points", 0, 1),
            True,
            "wrong_type",
            "points[0][1]",
        ),
        (
            m.KEY_OBSTACLES,
            ("obstacles", 0, "parts", 0, "points", 0, 1),
            "0.5",
            "wrong_type",
            "points[0][1]",
        ),
        (m.KEY_OBSTACLES, ("obstacles", 0, "parts", 0, "type"), "capsule", "bad_value", "type"),
        (m.KEY_OBSTACLES, ("obstacles", 0, "parts"), [], "wrong_size", "parts"),
        (m.KEY_OBSTACLES, ("obstacles", 1, "id"), "box", "duplicate_id", "obstacles[1].id"),
        (
            m.KEY_OBSTACLES,
            ("obstacles", 0, "stamp"),
            "__delete__",
            "missing_field",
            "obstacles[0].stamp",
        ),
        (
            m.KEY_OBSTACLES,
            ("obstacles", 0, "colour"),
            "red",
            "unknown_field",
            "obstacles[0].colour",
        ),
        (m.KEY_OBSTACLES, ("t",), "__delete__", "missing_field", "t"),
        (m.KEY_OBSTACLES, ("t",), "1.0", "wrong_type", "t"),
        (
            m.KEY_WORLD_OBJECTS,
            ("objects", 0, "size"),
            [0.1, 0.2],
            "wrong_size",
            "a box has 3 sizes",
        ),
        (m.KEY_WORLD_OBJECTS, ("objects", 1, "size", 0), 0.0, "out_of_range", "objects[1].size[0]"),
        (m.KEY_WORLD_OBJECTS, ("objects", 0, "shape"), "cone", "bad_value", "objects[0].shape"),
        (m.KEY_WORLD_OBJECTS, ("objects", 0, "position", 0), 1e9, "out_of_range", "position"),
        (m.KEY_WALK, ("step_time",), 0.0, "out_of_range", "step_time"),
        (m.KEY_WALK, ("steps",), 2.5, "wrong_type", "steps"),
        (m.KEY_WALK, ("steps",), "__delete__", "missing_field", "unless stop is true"),
        (m.KEY_WALK, ("stop",), 1, "wrong_type", "stop"),
        (
            m.KEY_PLAN_REQUEST,
            ("feet", "left", "quat"),
            [1.0, 0.1, 0.0, 0.0],
            "out_of_range",
            "unit norm",
        ),
        (m.KEY_PLAN_REQUEST, ("swing",), "both", "bad_value", "swing"),
        (m.KEY_PLAN_REQUEST, ("com", "vel"), [0.0, 0.0], "wrong_size", "com.vel"),
        (
            m.KEY_TELEMETRY,
            ("d_self",),
            [0.05, 0.04],
            "wrong_size",
            "d_self: one entry per cycle (3)",
        ),
        (m.KEY_TELEMETRY, ("compute", "ik"), [1e-4, 1e-4], "wrong_size", "compute.ik"),
        (m.KEY_TELEMETRY, ("compute", "rca", 1), -1e-4, "out_of_range", "compute.rca[1]"),
        (m.KEY_TELEMETRY, ("active_pairs", 0), -1, "out_of_range", "active_pairs[0]"),
        (m.KEY_TELEMETRY, ("d_obstacle", 2), float("inf"), "not_finite", "d_obstacle[2]"),
        (m.KEY_TELEMETRY, ("cycle",), list(range(m.MAX_BATCH + 1)), "too_many", "cycle"),
        (m.KEY_TRUTH, ("contacts", 0, "kind"), "ground", "bad_value", "contacts[0].kind"),
        (m.KEY_TRUTH, ("fell",), "no", "wrong_type", "fell"),
        (
            "lola/sys/heartbeat/planner",
            ("process",),
            "simhost",
            "wrong_channel",
            "differs from the key",
        ),
        ("lola/sys/status/controller", ("state",), "dead", "bad_value", "state"),
    ],
)
def test_each_defect_is_rejected_with_its_reason_and_field(
    key, path, value, reason, detail
) -> None:
    err = reject(key, _mutated(key, path, value))
    assert err.reason == reason, err
    assert detail in err.detail, err
    assert err.channel == key


def test_too_many_obstacles_and_parts() -> None:
    part = {"type": "point", "points": [[0.0, 0.0, 0.0]], "radius": 0.1}
    many_parts = _mutated(m.KEY_OBSTACLES, ("obstacles", 0, "parts"), [part] * (m.MAX_PARTS + 1))
    assert reject(m.KEY_OBSTACLES, many_parts).reason == "too_many"
    obstacles = [{"id": f"o{i}", "stamp": 0.0, "parts": [part]} for i in range(m.MAX_OBSTACLES + 1)]
    err = reject(
        m.KEY_OBSTACLES,
        {"schema": "lola.obstacles/1", "t": 0.0, "source": "x", "obstacles": obstacles},
    )
    assert err.reason == "too_many" and "obstacles" in err.detail


def test_schema_errors() -> None:
    base = EXAMPLES[m.KEY_OBSTACLES]
    assert (
        reject(m.KEY_OBSTACLES, {**base, "schema": "lola.obstacles/7"}).reason
        == "unsupported_version"
    )
    assert reject(m.KEY_OBSTACLES, {**base, "schema": "lola.teleport/1"}).reason == "unknown_schema"
    assert reject(m.KEY_OBSTACLES, {**base, "schema": "obstacles"}).reason == "unknown_schema"
    assert (
        reject(m.KEY_OBSTACLES, {k: v for k, v in base.items() if k != "schema"}).reason
        == "unknown_schema"
    )
    assert reject(m.KEY_WALK, base).reason == "wrong_channel"
    assert reject("lola/teleport", base).reason == "unknown_channel"
    assert reject(m.KEY_OBSTACLES, [1, 2, 3]).reason == "not_a_map"


def test_payload_level_errors() -> None:
    ok = msgpack.packb(EXAMPLES[m.KEY_WALK])
    cases = {
        b"": "not_msgpack",
        ok[:-1]: "not_msgpack",  # cut inside the message
        ok + b"\x00": "not_msgpack",  # trailing bytes
        b"\xc1": "not_msgpack",  # reserved type byte
        b"\x91" * 3000 + b"\xc0": "not_msgpack",  # nesting deeper than the unpacker's stack
        b"\x81\xa1a\xd6\xff\x00\x00\x00\x01": "not_msgpack",  # an extension type (timestamp)
        b"\x82\xa1t\x01\xa1t\x02": "duplicate_key",
        b"\x81\x01\x02": "not_msgpack",  # an integer map key
        b"\x81\xa2\xff\xfe\x01": "not_msgpack",  # a key that is not UTF-8
    }
    for payload, reason in cases.items():
        with pytest.raises(m.MessageError) as info:
            m.decode(payload, m.KEY_WALK)
        assert info.value.reason == reason, (payload[:12], info.value)


def test_payloads_that_would_exhaust_memory_are_refused() -> None:
    # an array header claiming 4 G elements in five bytes
    with pytest.raises(m.MessageError) as info:
        m.decode(b"\xdd\xff\xff\xff\xff", m.KEY_OBSTACLES)
    assert info.value.reason in ("too_large", "not_msgpack")
    # 64 K empty lists: a 56-fold blow-up if unpacked
    with pytest.raises(m.MessageError) as info:
        m.decode(b"\xdc\xff\xff" + b"\x90" * 0xFFFF, m.KEY_OBSTACLES)
    assert info.value.reason == "too_large"
    # larger than the channel's byte limit, whatever it holds
    big = b"\xc4" + b"\x00" * (m.MAX_BYTES["walk_cmd"] + 1)
    with pytest.raises(m.MessageError) as info:
        m.decode(big, m.KEY_WALK)
    assert info.value.reason == "too_large" and "limit" in info.value.detail


def test_in_process_numpy_input_is_checked_too() -> None:
    msg = copy.deepcopy(EXAMPLES[m.KEY_TELEMETRY])
    msg["w0_F"] = np.zeros((3, 6))
    msg["w0_F"][1, 4] = np.nan
    with pytest.raises(m.MessageError) as info:
        m.encode(msg, m.KEY_TELEMETRY)
    assert info.value.reason == "not_finite" and "w0_F[1][4]" in info.value.detail
    msg["w0_F"] = np.zeros((3, 5))
    with pytest.raises(m.MessageError) as info:
        m.encode(msg, m.KEY_TELEMETRY)
    assert info.value.reason == "wrong_size"
    msg["w0_F"] = np.zeros((3, 6), dtype=bool)
    with pytest.raises(m.MessageError) as info:
        m.encode(msg, m.KEY_TELEMETRY)
    assert info.value.reason == "wrong_type"


def test_an_int_beyond_floats_is_out_of_range_not_a_crash() -> None:
    msg = m.message("walk_cmd", 0.0, stop=True, step_length=10**400)
    with pytest.raises(m.MessageError) as info:
        m.validate(msg, m.KEY_WALK)
    assert info.value.reason == "out_of_range" and "step_length" in info.value.detail


def test_registered_decoder_builds_plan_steps_from_the_validated_message(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from deploy.fuzz.examples import _tiny_plans

    good = _tiny_plans()[0]  # (imports the plan's owner, which registers its own decoder)
    seen = []

    def strict(msg: dict) -> str:
        seen.append(msg)
        if msg["index"] != 4:
            raise ValueError(f"index: must be 4, got {msg['index']!r}")
        return "plan-4"

    monkeypatch.setattr(m.decoders, "_decoders", {})
    m.register_decoder("lola.plan_step/1", strict)
    for payload in (m.encode(good, None, check=False), msgpack.packb(good)):  # fast, general
        assert m.decode(payload, m.KEY_PLAN_STEP) == "plan-4"
    # the decoder receives the validated message: every field, arrays as numpy arrays
    assert seen[0]["t"] == good["t"] and isinstance(seen[0]["com"]["x"], np.ndarray)
    assert _same(seen[0], seen[1])
    err = reject(m.KEY_PLAN_STEP, {**good, "index": 8})
    assert err.reason == "invalid" and "index: must be 4" in err.detail
    assert reject(m.KEY_PLAN_STEP, {**good, "t": float("nan")}).reason == "not_finite"
    assert (
        reject(m.KEY_PLAN_STEP, {k: v for k, v in good.items() if k != "t"}).reason
        == "missing_field"
    )
    assert len(seen) == 3  # the declared schema refused the NaN and the missing t itself
    with pytest.raises(ValueError):
        m.register_decoder("lola.obstacles/1", strict)  # no owner: the dict is the result


def test_without_a_decoder_plan_steps_are_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(m.decoders, "_decoders", {})
    monkeypatch.setattr(m.decoders, "_PROVIDERS", {"plan_step": "no_such_module_for_tests"})
    monkeypatch.setattr(m.decoders, "_provider_tried", set())
    err = reject(m.KEY_PLAN_STEP, {"schema": "lola.plan_step/1", "t": 1.0})
    assert err.reason == "no_decoder"


def test_every_reason_is_tested_here() -> None:
    text = Path(__file__).read_text()
    untested = [
        r
        for r in m.REASONS
        if f'"{r}"' not in text.split("def test_every_reason_is_tested_here")[0]
    ]
    assert not untested


# ---------------------------------------------------------------------------------- rejections


def test_rejections_count_per_channel_and_reason_and_log_rate_limited(
    caplog: pytest.LogCaptureFixture,
) -> None:
    r = m.Rejections(process="controller", log_interval=3600.0)
    bad_radius = msgpack.packb(
        _mutated(m.KEY_OBSTACLES, ("obstacles", 0, "parts", 0, "radius"), -1.0)
    )
    with caplog.at_level(logging.WARNING, logger="rt_core.messages"):
        for _ in range(3):
            assert r.decode(bad_radius, m.KEY_OBSTACLES) is None
        assert r.decode(b"\xc1", m.KEY_WALK) is None
        assert r.decode(msgpack.packb(EXAMPLES[m.KEY_WALK]), m.KEY_WALK) is not None
    assert r.total == 4
    assert r.count(m.KEY_OBSTACLES) == 3 and r.count(reason="not_msgpack") == 1
    assert r.as_dict() == {m.KEY_OBSTACLES: {"out_of_range": 3}, m.KEY_WALK: {"not_msgpack": 1}}
    logged = [rec.getMessage() for rec in caplog.records]
    assert len(logged) == 2  # one line per (channel, reason) within the interval
    assert "obstacles[0].parts[0].radius" in logged[0] and "controller" in logged[0]
    rec = r.rejected_message(10.0, r.last)
    assert m.validate(rec, m.sys_key("rejected", "controller"))["total"] == 4
    status = m.message("status", 11.0, process="controller", state="stopped", rejected=r.as_dict())
    assert (
        m.validate(status, m.sys_key("status", "controller"))["rejected"][m.KEY_OBSTACLES][
            "out_of_range"
        ]
        == 3
    )


# ------------------------------------------------------------------------------------- fuzzing

_leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.binary(max_size=8),
)
_value = st.recursive(
    _leaf,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(obj: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, prefix + (i,))
    return out


def _general(payload: bytes, key: str) -> object:
    """What the general path alone (msgspec's fast path off) makes of the payload."""
    codec.FAST = False
    try:
        return m.decode(payload, key)
    except m.MessageError as err:
        return err
    finally:
        codec.FAST = True


def _same(a: object, b: object) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and (a.dtype, a.shape) == (b.dtype, b.shape)
            and np.array_equal(a, b)
        )
    return type(a) is type(b) and a == b


def _check_decodes_or_rejects(payload: bytes, key: str) -> None:
    general = _general(payload, key)
    try:
        out = m.decode(payload, key)
    except m.MessageError as err:
        assert err.reason in m.REASONS
        assert isinstance(general, m.MessageError) and str(general) == str(err)
        return
    # the fast path accepts only what the general one accepts, and to the same values
    if key != m.KEY_PLAN_STEP:
        assert _same(out, general), (out, general)
    # what decodes is valid: it encodes and decodes again to the same JSON form
    again = m.decode(m.encode(out, key), key)
    assert m.to_jsonable(again) == m.to_jsonable(out)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=200), key=st.sampled_from(KEYS + [m.KEY_PLAN_STEP]))
def test_random_bytes_never_crash_a_decoder(data: bytes, key: str) -> None:
    _check_decodes_or_rejects(data, key)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(KEYS), data=st.data())
def test_mutated_messages_never_crash_a_decoder(key: str, data: st.DataObject) -> None:
    msg = copy.deepcopy(EXAMPLES[key])
    for _ in range(data.draw(st.integers(1, 3))):
        paths = _paths(msg)
        path = data.draw(st.sampled_from(paths)) if paths else ()
        action = data.draw(st.sampled_from(["replace", "delete", "add"]))
        parent = msg
        for p in path[:-1]:
            parent = parent[p]
        if action == "replace" and path:
            parent[path[-1]] = data.draw(_value)
        elif action == "delete" and path:
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[data.draw(st.text(max_size=6))] = data.draw(_value)
    try:
        payload = msgpack.packb(msg, use_bin_type=True)
    except (TypeError, ValueError, OverflowError):
        return  # hypothesis built something msgpack cannot hold
    _check_decodes_or_rejects(payload, key)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(KEYS), data=st.data())
def test_flipped_bytes_never_crash_a_decoder(key: str, data: st.DataObject) -> None:
    # the encoder's own form, which the fast path decodes: a flip there reaches it
    payload = bytearray(m.encode(EXAMPLES[key], key))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(payload) - 1))
        payload[i] = data.draw(st.integers(0, 255))
    _check_decodes_or_rejects(bytes(payload), key)


# ---------------------------------------------------------------------------------------- docs


def test_docs_hold_the_schema_sections_the_declarations_write() -> None:
    text = DOCS.read_text()
    for reason in m.REASONS:
        assert f"| `{reason}` |" in text, f"reason {reason} is not documented"
    assert docs.schemas_text() in text, (
        "docs/channels.md differs from the schemas: python -m rt_core.messages.docs --write "
        "docs/channels.md"
    )
    for schema in m.SCHEMAS.values():  # every field has a row in its schema's section
        sec = docs.section(schema)
        for struct in schema.body.nested():
            for name in struct.fields:
                if not (struct is schema.body and name in ("schema", "t")):
                    assert f"| `{name}` |" in sec, f"{schema.id}: field {name}"


# ------------------------------------------------------------------------ small-array fast path

_ELEMENT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**400), 10**400),
    st.booleans(),
    st.none(),
    st.text(max_size=2),
    st.just([1.0]),
)


def _general_check(spec: m.FloatArray, value, where: str = "x"):
    """The element-wise path alone (the small-list and large-list paths switched off): an array,
    or the MessageError's reason."""
    small, large = m.FloatArray._small_valid, m.FloatArray._large_list
    try:
        m.FloatArray._small_valid = m.FloatArray._large_list = lambda self, v: None
        return spec.check(value, where)
    except m.MessageError as err:
        return err.reason
    finally:
        m.FloatArray._small_valid, m.FloatArray._large_list = small, large


@settings(max_examples=400, deadline=None)
@given(
    rows=st.lists(st.lists(_ELEMENT, min_size=2, max_size=4), min_size=0, max_size=4),
    spec=st.sampled_from(
        [
            m.FloatArray((None, 3)),
            m.FloatArray((3, 3), lo=-10.0, hi=10.0),
            m.FloatArray((2, 3)),
            m.FloatArray((None, 3), min_len=1),
            m.FloatArray((None,), lo=0.0, lo_open=True),
            m.FloatArray((None, 3), lo=(-1.0, -2.0, -3.0), hi=(1.0, 2.0, 3.0), min_len=1),
        ]
    ),
    reps=st.sampled_from([1, 30]),  # 30: past SMALL_ARRAY numbers, the large-list path
)
def test_the_small_and_large_list_paths_accept_and_refuse_what_the_general_one_does(
    rows, spec, reps
):
    value = [r[0] for r in rows] * reps if len(spec.shape) == 1 else rows * reps
    want = _general_check(spec, value)
    try:
        got = spec.check(value, "x")
    except m.MessageError as err:
        got = err.reason
    if isinstance(want, str):
        assert got == want
    else:
        assert isinstance(got, np.ndarray) and got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want)
