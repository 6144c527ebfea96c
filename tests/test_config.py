"""The one configuration: the shipped file is the whole tree, derived values follow their source,
bad documents name every problem, and a run's configuration reaches its recording and report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pinocchio as pin
import pytest
import tomllib
from mcap.reader import make_reader

from rt_core.config import ConfigError, default_config, load_config, load_config_file
from rt_core.config.tree import DEFAULTS_FILE
from rt_core.config.typed import flatten
from rt_core.world.scenario import ScenarioError, loads_scenario

ROOT = Path(__file__).resolve().parents[1]
LOLA = [sys.executable, "-m", "deploy.cli"]


def test_the_shipped_file_holds_every_value_of_the_tree_and_nothing_else():
    """lola.toml read by tomllib alone equals the tree's document leaf by leaf: no value of the
    tree comes from anywhere but the file (derived values excepted)."""
    with open(DEFAULTS_FILE, "rb") as f:
        shipped = flatten(tomllib.load(f))
    assert shipped == flatten(default_config().to_data())


def test_derived_values_follow_their_source():
    cfg = load_config({"robot": {"com_height": 0.93}})
    assert cfg.planner.pattern.z_c == cfg.controller.stabilizer.com_height == 0.93
    assert cfg.controller.ik.dt == cfg.controller.rca.dt == cfg.planner.pattern.dt
    assert cfg.planner.pattern.dt == cfg.controller.period == cfg.simulator.control_period
    fast = load_config({"controller": {"fast_swing_descent": 0.7}}).controller
    assert fast.swing_ff.min_descent == fast.footholds.early_contact_descent == 0.7


def test_the_patterns_total_mass_is_the_models():
    from rt_core.model.robot_model import RobotModel

    robot = RobotModel.load()
    assert default_config().planner.pattern.total_mass == pytest.approx(
        pin.computeTotalMass(robot.model), abs=1e-9
    )


def test_a_document_with_three_errors_names_all_three():
    bad = {
        "robot": {"com_height": 3.0},
        "controller": {"rca": {"colour": "red", "obstacle": {"activation": "far"}}},
    }
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    errors = info.value.errors
    assert len(errors) == 3, errors
    assert any(e.startswith("robot.com_height: must be in [0.5, 1.2] m, got 3") for e in errors)
    assert any(e.startswith("controller.rca.colour: unknown key") for e in errors)
    assert any(e.startswith("controller.rca.obstacle.activation: must be a number") for e in errors)


@pytest.mark.parametrize(
    "doc, message",
    [
        (
            {"controller": {"ik": {"dt": 0.001}}},
            "controller.ik.dt: is derived from controller.period",
        ),
        ({"controller": {"rca": {"enabled": 1}}}, "controller.rca.enabled: must be true or false"),
        ({"controller": {"rca": {"k_att": [1.0, 2.0]}}}, "controller.rca.k_att: must have 6"),
        ({"simulator": {"truth_interval": "0.1"}}, "simulator.truth_interval: must be a number"),
        ({"planner": {"foothold_margin": float("inf")}}, "planner.foothold_margin: must be finite"),
        ({"controller": {"stabilizer": 3}}, "controller.stabilizer: must be a table"),
    ],
)
def test_bad_values_are_refused_with_their_key(doc, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
        load_config(doc)


def test_an_unset_optional_value_is_none_and_can_be_set():
    assert default_config().controller.ik.max_joint_rate is None
    assert (
        load_config({"controller": {"ik": {"max_joint_rate": 6.0}}}).controller.ik.max_joint_rate
        == 6.0
    )


def test_a_scenarios_params_reach_the_configuration_and_bad_ones_stop_it():
    text = (ROOT / "rt_core" / "scenarios" / "flat.toml").read_text()
    good = loads_scenario(
        text + "\n[params.controller.rca.obstacle]\nactivation = 0.05\n", "good.toml"
    )
    assert load_config(good.params).controller.rca.obstacle.activation == 0.05
    with pytest.raises(ScenarioError) as info:
        loads_scenario(text + "\n[params.planner]\nfoothold_margin = -1\nwidth = 2\n", "bad.toml")
    msg = str(info.value)
    assert "bad.toml: params.planner.foothold_margin: must be in" in msg
    assert "bad.toml: params.planner.width: unknown key" in msg


def test_lola_config_prints_the_whole_effective_configuration():
    out = subprocess.run(
        [*LOLA, "config", "exp1", "--json", "--set", "planner.foothold_margin=0.05"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    doc = json.loads(out.stdout)
    cfg = load_config({"planner": {"foothold_margin": 0.05}})
    assert doc["config"] == json.loads(cfg.to_json())
    assert doc["digest"] == cfg.digest() != default_config().digest()
    bad = subprocess.run(
        [*LOLA, "config", "--set", "robot.com_height=abc"], capture_output=True, text=True, cwd=ROOT
    )
    assert bad.returncode == 2 and "is not a TOML value" in bad.stderr and not bad.stdout


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def test_a_recording_carries_its_configuration_and_the_report_names_it(tmp_path):
    rec = tmp_path / "run.mcap"
    out = subprocess.run(
        [*LOLA, "launch", "flat", "--mode", "lockstep", "--duration", "1", "--json"]
        + ["--record", str(rec), "--set", "controller.rca.obstacle.activation=0.05"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    report = json.loads(out.stdout)
    meta = _metadata(rec)["lola.config"]  # read with mcap's own reader, not the project's
    recorded = json.loads(meta["json"])
    assert recorded["controller"]["rca"]["obstacle"]["activation"] == 0.05
    expected = load_config({"controller": {"rca": {"obstacle": {"activation": 0.05}}}})
    assert meta["digest"] == expected.digest() == report["config"]["digest"]
    assert report["config"]["changes"] == {"controller.rca.obstacle.activation": 0.05}


def test_the_process_group_hands_every_process_the_same_configuration(tmp_path):
    """The launcher writes one file and every process is started with it; the recorder (a
    separate process) records what it was given."""
    rec = tmp_path / "group.mcap"
    for _ in range(2):
        # one retry: in the full suite the group's stop sometimes ends the controller's bridge
        # before the loop's final status (exit 1, "without a final status"); alone it never did.
        # That race is the launcher's, not the configuration's (session note, issue 13)
        out = subprocess.run(
            [*LOLA, "launch", "flat", "--mode", "lockstep", "--group", "--duration", "1.5"]
            + ["--json", "--record", str(rec), "--com-height", "0.96"],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=240,
        )
        if out.returncode == 0:
            break
    assert out.returncode == 0, out.stderr[-2000:]
    meta = _metadata(rec)["lola.config"]
    assert json.loads(meta["json"])["robot"]["com_height"] == 0.96
    assert json.loads(out.stdout)["config"]["changes"] == {"robot.com_height": 0.96}
    first: dict[str, dict] = {}
    with open(rec, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages():
            first.setdefault(ch.topic, json.loads(msg.data))
    assert first["lola/plan/step"]["com"]["z"] == pytest.approx(0.96)  # the planner's
    from rt_core.model.posture import standing_configuration
    from rt_core.model.robot_model import RobotModel

    robot = RobotModel.load()
    z96, z97 = (standing_configuration(robot, com_height=h)[2] for h in (0.96, 0.97))
    torso_z = first["lola/sim/truth"]["base"]["pos"][2]  # the simulator host started at 0.96
    assert abs(torso_z - z96) < abs(torso_z - z97)


def test_a_configuration_file_with_three_errors_names_the_file_and_each_key(tmp_path):
    doc = json.loads(default_config().to_json())
    doc["robot"]["com_height"] = 3.0
    doc["controller"]["rca"]["colour"] = "red"
    doc["controller"]["rca"]["obstacle"]["activation"] = "far"
    path = tmp_path / "run.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError) as info:
        load_config_file(path)
    lines = str(info.value).splitlines()
    assert len(lines) == 3 and all(line.startswith(f"{path}: ") for line in lines), lines
    for key in ("robot.com_height", "controller.rca.colour", "controller.rca.obstacle.activation"):
        assert any(line.startswith(f"{path}: {key}: ") for line in lines), (key, lines)
