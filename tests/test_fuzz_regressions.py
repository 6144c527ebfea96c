"""The inputs ``lola fuzz`` found crashing a decoder or passing it although invalid, one test each.

They stay here as plain examples so that a change of the generator cannot lose them.
"""

from __future__ import annotations

import math
import warnings

import msgpack
import numpy as np
import pytest

from perception_stub import requests as rq
from rt_core import messages as msgs
from rt_core.model.ssv_model import MAX_COORD, MAX_RADIUS, SSVModelError, parse_ssv
from rt_core.world import scenario as sc
from rt_core.world.scenario import ScenarioError, loads_scenario

LINE = {"type": "line", "points": [[0.0, -0.05, 0.02], [0.0, 0.05, 0.02]], "radius": 0.03}

WALK = """\
name = "t"
[walk]
steps = 4
step_length = 0.25
step_time = 0.9
"""
BOX = """
[[object]]
id = "box"
shape = "box"
size = [0.08, 0.35, 0.161]
position = [1.2, -0.11, 0.0]
"""
BIG = "9" * 400  # a TOML integer beyond any float


def _ssv_error(raw: object) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy overflow warning would be a failure too
        with pytest.raises(SSVModelError) as info:
            parse_ssv(raw, "m.toml", "ssv[0]")
    return str(info.value)


def _scenario_error(text: str) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ScenarioError) as info:
            loads_scenario(text, "s.toml")
    assert str(info.value).startswith("s.toml: ")
    return str(info.value)


# ------------------------------------------------------------------------------ parse_ssv


@pytest.mark.parametrize("kind", [[1.0], {"a": 1}])
def test_ssv_type_of_another_type_is_rejected_not_a_type_error(kind: object) -> None:
    assert "ssv[0].type: must be one of" in _ssv_error({**LINE, "type": kind})


@pytest.mark.parametrize(
    "field, value",
    [("radius", 10**400), ("radius", -(10**400)), ("points", [[10**400, 0, 0], [0, 0, 0]])],
    ids=["radius", "-radius", "point"],
)
def test_ssv_integers_beyond_floats_are_not_finite_not_an_overflow(
    field: str, value: object
) -> None:
    assert "finite" in _ssv_error({**LINE, field: value})


@pytest.mark.parametrize(
    "points, radius, text",
    [
        ([[1e308, 0, 0], [-1e308, 0, 0]], 0.1, "within +-10000 m"),
        ([[MAX_COORD + 1, 0, 0], [0, 0, 0]], 0.1, "within +-10000 m"),
        ([[0, 0, 0], [1, 0, 0]], MAX_RADIUS * 1.001, "must be <= 100 m"),
    ],
)
def test_ssv_absurd_points_and_radii_are_rejected(points: list, radius: float, text: str) -> None:
    assert text in _ssv_error({"type": "line", "points": points, "radius": radius})


def test_ssv_bounds_are_the_message_schemas() -> None:
    assert MAX_COORD == msgs.MAX_COORD
    part = {
        "type": "line",
        "points": np.array([[MAX_COORD, 0, 0], [0, 0, 0]]),
        "radius": MAX_RADIUS,
    }
    msgs.validate(
        {
            "schema": "lola.obstacles/1",
            "t": 0.0,
            "source": "s",
            "obstacles": [{"id": "a", "stamp": 0.0, "parts": [part]}],
        },
        msgs.KEY_OBSTACLES,
    )
    parse_ssv({**part, "points": part["points"].tolist()}, "m.toml", "ssv[0]")


def test_ssv_error_for_a_huge_list_is_short() -> None:
    text = _ssv_error({**LINE, "points": [[0.0, 0.0, 0.0]] * 100_000})
    assert len(text) < 300 and "..." in text


# ------------------------------------------------------------------------------ scenarios


@pytest.mark.parametrize("shape", ["[1.0]", "{a = 1}"])
def test_scenario_shape_of_another_type_is_rejected_not_a_type_error(shape: str) -> None:
    text = _scenario_error(WALK + BOX.replace('shape = "box"', f"shape = {shape}"))
    assert "object 'box' shape: must be one of" in text


@pytest.mark.parametrize(
    "old, new, where",
    [
        ("step_length = 0.25", f"step_length = {BIG}", "walk.step_length"),
        ('name = "t"', f'name = "t"\nduration = {BIG}', "duration"),
        ("size = [0.08, 0.35, 0.161]", f"size = [{BIG}, 0.35, 0.161]", "size[0]"),
        ("position = [1.2, -0.11, 0.0]", f"position = [1.2, -{BIG}, 0.0]", "position[1]"),
        ("position = [1.2, -0.11, 0.0]", f"position = [1.2, -0.11, 0.0]\nyaw = {BIG}", "yaw"),
        (
            "position = [1.2, -0.11, 0.0]",
            f"position = [1.2, -0.11, 0.0]\nvanish_at = {BIG}",
            "vanish_at",
        ),
    ],
    ids=["step_length", "duration", "size", "position", "yaw", "vanish_at"],
)
def test_scenario_integers_beyond_floats_are_not_finite_not_an_overflow(
    old: str, new: str, where: str
) -> None:
    text = _scenario_error((WALK + BOX).replace(old, new))
    assert where in text and "finite" in text


@pytest.mark.parametrize(
    "text", ["steps = " + "[" * 5000 + "]" * 5000, "x = " + "{a = " * 3000 + "1" + "}" * 3000]
)
def test_scenario_deep_nesting_is_a_toml_error_not_a_recursion_error(text: str) -> None:
    assert "nested too deeply" in _scenario_error(text)


def test_scenario_integer_of_5000_digits_is_a_toml_error() -> None:
    assert "not valid TOML" in _scenario_error(WALK.replace("steps = 4", "steps = " + "9" * 5000))


def test_scenario_text_must_be_text() -> None:
    with pytest.raises(ScenarioError, match="TOML text"):
        loads_scenario(b"name = 't'", "s.toml")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "old, new, text",
    [
        ("steps = 4", "steps = 10001", "walk.steps: must be <= 10000"),
        ('name = "t"', f'name = "{"n" * 257}"', "name: at most 256 characters"),
        (
            'name = "t"',
            'name = "t"\nduration = 1000000.5',
            "duration: must be a finite number > 0 and <= 1e+06",
        ),
        ('id = "box"', f'id = "{"b" * 65}"', "id: at most 64 characters"),
        (
            "size = [0.08, 0.35, 0.161]",
            "size = [0.08, 100.5, 0.161]",
            "size[1]: must be within +-100",
        ),
        (
            "size = [0.08, 0.35, 0.161]",
            "size = [1e308, 0.35, 0.161]",
            "size[0]: must be within +-100",
        ),
        (
            "position = [1.2, -0.11, 0.0]",
            "position = [10000.5, -0.11, 0.0]",
            "position[0]: must be within +-10000",
        ),
        (
            "position = [1.2, -0.11, 0.0]",
            "position = [1.2, -0.11, 0.0]\nvelocity = [0, 101, 0]",
            "velocity[1]",
        ),
        (
            "position = [1.2, -0.11, 0.0]",
            "position = [1.2, -0.11, 0.0]\nyaw = 100.5",
            "yaw: must be within +-100",
        ),
        (
            "position = [1.2, -0.11, 0.0]",
            "position = [1.2, -0.11, 0.0]\nappear_at = 2e10",
            "appear_at: must be within",
        ),
        (
            "position = [1.2, -0.11, 0.0]",
            "position = [1.2, -0.11, 0.0]\n[object.ssv]\nparts = ["
            + ", ".join(['{type = "point", points = [[1, 0, 0]], radius = 0.1}'] * 65)
            + "]",
            "at most 64 parts",
        ),
    ],
)
def test_scenario_values_beyond_what_the_channels_carry_are_rejected(
    old: str, new: str, text: str
) -> None:
    assert text in _scenario_error((WALK + BOX).replace(old, new))


def test_scenario_with_10001_objects_is_rejected_before_parsing_them() -> None:
    objs = "".join(
        f'[[object]]\nid = "b{i}"\nshape = "sphere"\nsize = [0.1]\nposition = [2, 0, 0]\n'
        for i in range(10_001)
    )
    assert "at most 10000 objects" in _scenario_error(WALK + objs)


def test_a_scenario_at_every_bound_loads_and_can_be_sent() -> None:
    """At the bounds the loader accepts, the launcher's and perception's messages still validate."""
    text = (
        (WALK + BOX)
        .replace("steps = 4", f"steps = {sc.MAX_STEPS}")
        .replace('name = "t"', f'name = "{"n" * sc.MAX_NAME_LEN}"\nduration = {sc.MAX_DURATION}')
        .replace('id = "box"', f'id = "{"b" * sc.MAX_ID_LEN}"')
        .replace("size = [0.08, 0.35, 0.161]", f"size = [{sc.MAX_SIZE}, 0.35, 0.161]")
        .replace(
            "position = [1.2, -0.11, 0.0]",
            f"position = [{sc.MAX_POSITION}, -0.11, 0.0]\nyaw = {sc.MAX_YAW}\n"
            f"velocity = [{sc.MAX_SPEED}, 0, 0]",
        )
    )
    s = loads_scenario(text, "s.toml")
    (o,) = s.objects
    msgs.validate(
        msgs.message(
            "world_objects",
            0.0,
            source="scenario",
            objects=[
                {
                    "id": o.id,
                    "shape": o.shape,
                    "size": list(o.size),
                    "position": o.position,
                    "yaw": o.yaw,
                    "velocity": o.velocity,
                }
            ],
        ),
        msgs.KEY_WORLD_OBJECTS,
    )
    msgs.validate(
        msgs.message(
            "walk_cmd",
            0.0,
            steps=s.walk.steps,
            step_length=s.walk.step_length,
            step_time=s.walk.step_time,
        ),
        msgs.KEY_WALK,
    )
    msgs.validate(
        msgs.message("start", 0.0, t0_wall=1.7e9, mode="realtime", duration=s.duration),
        msgs.KEY_START,
    )
    msgs.validate(
        msgs.message(
            "run_info",
            0.0,
            scenario=s.name,
            mode="realtime",
            rca=True,
            ssta=True,
            steps_planned=s.walk.steps + 1,
            duration=s.duration,
        ),
        msgs.KEY_RUN_INFO,
    )
    assert math.isfinite(o.vanish_at) is False  # no vanish_at: the object stays


# ------------------------------------------------------------------------------ obstacle service


@pytest.mark.parametrize("op", [[1], {"a": 1}])
def test_obstacle_request_with_a_list_or_map_op_is_rejected_not_a_type_error(op: object) -> None:
    with pytest.raises(msgs.MessageError) as info:
        rq.parse_request(msgpack.packb({"schema": rq.REQUEST_SCHEMA, "op": op}))
    assert info.value.reason == "bad_value" and info.value.detail.startswith("op: must be one of")
