"""The scenario file loader: built-ins, the contract's format, round trips, and rejected input."""

from __future__ import annotations

import math
from pathlib import Path

import msgpack
import numpy as np
import pytest

from rt_core.world.scenario import ScenarioError, builtin_names, load_scenario, parse_scenario

BASE = """\
name = "t"
description = "test"
duration = 9.5
[walk]
steps = 4
step_length = 0.25
step_time = 0.9
step_width = 0.2
turn_per_step_deg = 5.0
sideways_step = 0.01
step_height = 0.06
double_support = 0.25

[[object]]
id = "box"
shape = "box"
size = [0.08, 0.35, 0.161]
position = [1.2, -0.11, 0.0]
yaw = 0.1
appear_at = 1.0
vanish_at = 6.0
velocity = [0.1, 0.0, 0.0]
[object.ssv]
parts = [{ type = "line", points = [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]], radius = 0.10 }]

[[object]]
id = "ball"
shape = "sphere"
size = [0.1]
position = [2.0, 0.0, 0.0]
"""


def write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_builtins_are_the_papers_experiments_rca_sphere_the_soak_and_turn_box() -> None:
    assert builtin_names() == [
        "exp1",
        "exp1_paper",
        "exp2",
        "exp2_paper",
        "flat",
        "moving_box",
        "rca_sphere",
        "soak",
        "turn_box",
    ]
    flat = load_scenario("flat")
    assert flat.objects == () and flat.walk.steps == 12 and flat.walk.step_time == 1.0
    exp1 = load_scenario("exp1")
    (box,) = exp1.objects
    # paper, Exp. 1: 16.1 cm high, 8 cm deep, 35 cm wide, line-SSV of radius 10 cm at 7 cm height
    assert box.shape == "box" and box.size == (0.08, 0.35, 0.161)
    assert box.ssv[0].kind == "line" and box.ssv[0].radius == 0.10
    assert np.all(box.ssv[0].points[:, 2] == 0.07)
    assert exp1.walk.step_time == 1.0  # T_S = 1 s
    (tri,) = load_scenario("exp2").objects
    # paper, Exp. 2: 30 cm high, 9 cm deep, 13 cm wide, one triangle-SSV
    assert tri.shape == "prism" and tri.size == (0.09, 0.13, 0.30) and tri.ssv[0].kind == "triangle"
    assert Path(exp1.source).name == "exp1.toml"


def test_full_file_is_read_with_every_key(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE))
    assert s.name == "t" and s.description == "test" and s.duration == 9.5
    w = s.walk
    assert (w.steps, w.step_length, w.step_time, w.step_width) == (4, 0.25, 0.9, 0.2)
    assert (w.turn_per_step_deg, w.sideways_step, w.step_height, w.double_support) == (
        5.0,
        0.01,
        0.06,
        0.25,
    )
    assert w.walk_time == pytest.approx(3.6)
    box = s.object("box")
    assert box.yaw == 0.1 and box.appear_at == 1.0 and box.vanish_at == 6.0
    np.testing.assert_array_equal(box.velocity, [0.1, 0.0, 0.0])
    ball = s.object("ball")
    assert (
        ball.yaw == 0.0
        and ball.appear_at == 0.0
        and ball.vanish_at == math.inf
        and ball.ssv is None
    )
    assert not ball.velocity.any()


def test_defaults_of_optional_walk_keys(tmp_path: Path) -> None:
    s = load_scenario(
        write(tmp_path, 'name = "m"\n[walk]\nsteps = 1\nstep_length = 0.3\nstep_time = 1.0\n')
    )
    assert (
        s.walk.step_width == 0.22
        and s.walk.turn_per_step_deg == 0.0
        and s.walk.sideways_step == 0.0
    )
    assert s.duration is None and s.objects == () and s.description == ""


def test_to_dict_round_trips_through_msgpack(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE))
    d = s.to_dict()
    again = parse_scenario(msgpack.unpackb(msgpack.packb(d)), "recorded")
    assert again.to_dict() == d
    assert d["object"][0]["ssv"]["parts"][0]["radius"] == 0.10
    assert "vanish_at" not in d["object"][1]


def test_builtin_to_dict_round_trips() -> None:
    for name in builtin_names():
        d = load_scenario(name).to_dict()
        assert parse_scenario(d).to_dict() == d


BAD = [
    # (replace this, with that, expected message)
    (
        "size = [0.08, 0.35, 0.161]",
        "size = [0.08, 0.35, -0.161]",
        r"case\.toml: object 'box' size\[2\]: must be > 0",
    ),
    (
        "size = [0.08, 0.35, 0.161]",
        "size = [0.08, 0.35]",
        r"object 'box' size: a box needs 3 entries",
    ),
    (
        "size = [0.08, 0.35, 0.161]",
        "size = [0.08, 0.35, nan]",
        r"object 'box' size\[2\]: must be a finite number",
    ),
    (
        "size = [0.08, 0.35, 0.161]",
        'size = [0.08, "a", 0.1]',
        r"object 'box' size\[1\]: must be a finite number",
    ),
    ("size = [0.08, 0.35, 0.161]", "size = 0.08", r"object 'box' size: must be a list"),
    ("size = [0.1]", "size = [0.1, 0.2]", r"object 'ball' size: a sphere needs 1 entries"),
    (
        "vanish_at = 6.0",
        "vanish_at = 0.5",
        r"object 'box' vanish_at: must be later than appear_at = 1.0",
    ),
    ("vanish_at = 6.0", "vanish_at = inf", r"object 'box' vanish_at: must be a finite number"),
    ("appear_at = 1.0", "appear_at = -1.0", r"object 'box' appear_at: must be >= 0"),
    ("yaw = 0.1", 'yaw = "north"', r"object 'box' yaw: must be a finite number"),
    (
        "velocity = [0.1, 0.0, 0.0]",
        "velocity = [0.1, 0.0]",
        r"object 'box' velocity: must have 3 entries",
    ),
    (
        "position = [2.0, 0.0, 0.0]",
        "position = [2.0, 0.0, nan]",
        r"object 'ball' position\[2\]: must be a finite",
    ),
    ("position = [2.0, 0.0, 0.0]", "", r"object 'ball' position: missing"),
    (
        'shape = "sphere"',
        'shape = "cone"',
        r"object 'ball' shape: must be one of box, prism, cylinder, sphere",
    ),
    ('id = "ball"', 'id = "box"', r"object 'box' id: duplicate id"),
    ('id = "ball"', 'id = ""', r"object\[1\]\.id: must be a non-empty string"),
    ("yaw = 0.1", 'yaw = 0.1\ncolour = "red"', r"object 'box' colour: unknown key"),
    (
        "radius = 0.10",
        "radius = -0.10",
        r"object 'box' ssv\.parts\[0\]\.radius: must be a finite number > 0",
    ),
    (
        'type = "line"',
        'type = "triangle"',
        r"object 'box' ssv\.parts\[0\]\.points: must be a list of 3 points",
    ),
    ("parts = [", "part = [", r"object 'box' ssv\.part: unknown key"),
    ("steps = 4", "steps = 4.5", r"walk\.steps: must be an integer"),
    ("steps = 4", "steps = -1", r"walk\.steps: must be >= 0"),
    ("steps = 4", "", r"walk\.steps: missing"),
    ("step_time = 0.9", "step_time = 0.0", r"walk\.step_time: must be in \(0\.0, 10\.0\]"),
    (
        "double_support = 0.25",
        "double_support = 1.0",
        r"walk\.double_support: must be in \[0\.0, 1\.0\)",
    ),
    ("step_width = 0.2", "step_width = -0.2", r"walk\.step_width: must be in"),
    ("step_width = 0.2", "step_width = true", r"walk\.step_width: must be a finite number"),
    ("step_height = 0.06", "stepheight = 0.06", r"walk\.stepheight: unknown key"),
    ("duration = 9.5", "duration = -3", r"case\.toml: duration: must be a finite number > 0"),
    ('name = "t"', "name = 3", r"case\.toml: name: must be a non-empty string"),
    ('name = "t"', 'name = "t"\nspeed = 1', r"case\.toml: speed: unknown key"),
    ("[walk]", "[walking]", r"case\.toml: walking: unknown key"),
    ('name = "t"', 'name = "t', r"case\.toml: not valid TOML"),
]


@pytest.mark.parametrize("old,new,message", BAD, ids=[b[2][:40] for b in BAD])
def test_bad_input_names_file_and_key(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in BASE
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write(tmp_path, BASE.replace(old, new, 1)))


def test_missing_walk_table(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"case\.toml: walk: a \[walk\] table"):
        load_scenario(write(tmp_path, 'name = "x"\n'))


def test_missing_file_and_unknown_builtin(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"nope\.toml: no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(
        ScenarioError,
        match=(
            r"exp3: no such scenario file, and not a built-in "
            r"scenario \(built-ins: exp1, exp1_paper, exp2, exp2_paper, flat, moving_box, "
            r"rca_sphere, soak, turn_box\)"
        ),
    ):
        load_scenario("exp3")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path)


def test_parse_scenario_rejects_non_tables() -> None:
    with pytest.raises(ScenarioError, match="must be a table"):
        parse_scenario([1, 2], "msg")  # type: ignore[arg-type]
    with pytest.raises(ScenarioError, match=r"msg: object\[0\]: must be a table"):
        parse_scenario(
            {
                "name": "x",
                "walk": {"steps": 1, "step_length": 0.3, "step_time": 1.0},
                "object": [3],
            },
            "msg",
        )


def test_a_file_with_three_different_errors_names_all_three(tmp_path: Path) -> None:
    """An unknown key, a negative size and a value of the wrong type: one error each, all named
    with the file and the key (issue 18: the loader used to stop at the first)."""
    text = (
        BASE.replace("yaw = 0.1", 'yaw = 0.1\ncolour = "red"', 1)
        .replace("size = [0.1]", "size = [-0.1]", 1)
        .replace("steps = 4", 'steps = "four"', 1)
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    lines = str(info.value).splitlines()
    assert lines == info.value.errors and len(lines) == 3, lines
    assert any(e.startswith("case.toml: object 'box' colour: unknown key") for e in lines)
    assert any(e.startswith("case.toml: object 'ball' size[0]: must be > 0") for e in lines)
    assert any(e.startswith("case.toml: walk.steps: must be an integer") for e in lines)


def test_every_problem_is_collected_and_the_message_lists_twenty(tmp_path: Path) -> None:
    objects = "".join(
        f'[[object]]\nid = "o{i}"\nshape = "box"\nsize = [0.1, -0.2, 0.1]\nposition = [1, 0, 0]\n'
        for i in range(25)
    )
    text = BASE.split("[[object]]")[0] + objects + '[plant]\nprofile = "soft"\n'
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    errs = info.value.errors
    assert len(errs) == 26 and errs[-1].startswith("case.toml: plant.profile: must be one of")
    lines = str(info.value).splitlines()
    assert len(lines) == 21 and lines[-1] == "case.toml: ... and 6 more", lines[-3:]
    assert all(f"object 'o{i}' size[1]: must be > 0" in lines[i] for i in range(20))
