"""``lola campaign`` (deploy/campaign, docs/campaign.md): the scene generator keeps to its
documented ranges and is deterministic per seed; scene files load back to the scene that was run;
each outcome class comes out of the classification (from report JSONs, and from short real
lockstep runs where they are cheap); a failed scene's written file replays through ``lola
launch`` to the same outcome; ``lola campaign --n 4 --jobs 2 --json`` runs end to end as
``lola.campaign/1``; ``--set``/``--com-height`` overrides are checked before anything runs, reach
every scene's recording and its written file, whose replay gives the same report;
``--cluster`` runs scenes on a Dask LocalCluster (when installed); ``--mode realtime`` refuses
``--jobs`` and ``--cluster``, makes a failed group the class ``error`` and runs a short scene in
the process group end to end; ``lola campaign compare`` matches two campaigns by seed.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hand_scenes import one_box

from deploy.campaign import plant as plant_mod
from deploy.campaign import scenes as sc
from deploy.campaign.classify import OUTCOMES, STOP_SHORTFALL, classify, walk_end
from deploy.campaign.run import SceneTask, campaign_tasks, run_scene, scene_file_text
from deploy.campaign.scene_file import dumps
from deploy.campaign.scenes import Scene, generate, parse_kinds
from planner.ssta import WalkPath
from rt_core.walking.step_sequence import default_initial_feet, walk_command_from_spec
from rt_core.world.scenario import loads_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
SEEDS = range(7000, 7400)


def within(v: float, rng: tuple[float, float], tol: float = 1e-9) -> bool:
    return rng[0] - tol <= v <= rng[1] + tol


# -- the generator ---------------------------------------------------------------------------------


def test_draws_stay_within_the_documented_ranges():
    kinds_seen = set()
    for seed in SEEDS:
        s = generate(seed)
        kinds_seen.add(s.kind)
        w = s.raw["walk"]
        assert sc.STEPS[0] <= w["steps"] <= sc.STEPS[1]
        assert within(w["step_length"], sc.STEP_LENGTH) and within(w["step_time"], sc.STEP_TIME)
        turn = w["turn_per_step_deg"]
        assert (within(abs(turn), sc.TURN_DEG)) if s.kind == "turning" else turn == 0.0
        objs = s.raw["object"]
        assert sc.OBJECTS[0] <= len(objs) <= sc.OBJECTS[1] and len(objs) == len(s.objects)
        scenario = parse_scenario(s.raw, "x.toml")  # the loader accepts every scene
        path = WalkPath(walk_command_from_spec(scenario.walk), default_initial_feet(0.22))
        for o, m in zip(objs, s.objects):
            size = o["size"]
            if o["shape"] in ("box", "prism"):
                assert within(size[0], sc.DEPTH) and within(size[1], sc.WIDTH)
                assert within(size[2], sc.HEIGHT)
            elif o["shape"] == "cylinder":
                assert within(size[0], sc.CYLINDER_RADIUS) and within(size[1], sc.HEIGHT)
            else:
                assert o["shape"] == "sphere" and within(size[0], sc.SPHERE_RADIUS)
            assert within(m["height_m"], (0.02, 0.30))
            top = min(sc.AHEAD[1], w["steps"] * w["step_length"])
            assert within(m["ahead_m"], (sc.AHEAD[0], top))
            assert within(m["lateral_m"], sc.LATERAL) and within(m["yaw_deg"], sc.YAW_DEG, 0.01)
            # the object stands where its draws say, in the walking frame at its progress (at
            # t_reach, for a moving one)
            ox, oy, psi = path.frame(m["ahead_m"] / w["step_length"])
            v = o.get("velocity", [0.0, 0.0, 0.0])
            t = m["t_reach_s"] - o.get("appear_at", 0.0)
            px, py = o["position"][0] + v[0] * t, o["position"][1] + v[1] * t
            assert (
                math.hypot(
                    px - (ox - math.sin(psi) * m["lateral_m"]),
                    py - (oy + math.cos(psi) * m["lateral_m"]),
                )
                < 0.003
            )
            rel = math.remainder(o["yaw"] - psi, 2 * math.pi)
            assert abs(math.degrees(rel) - m["yaw_deg"]) < 0.02
            if s.kind == "late" and "appear_at" in o:
                lead = m["t_reach_s"] - o["appear_at"]
                assert within(lead, sc.LATE_LEAD, 1e-3) or (o["appear_at"] == 0.0 and lead < 2.5)
            else:
                assert "appear_at" not in o
            if "velocity" in o:
                assert s.kind == "moving" and within(math.hypot(*v[:2]), sc.SPEED, 1e-3)
                assert v[2] == 0.0
                assert math.hypot(*o["position"][:2]) >= sc.START_GAP  # not on the robot
        if s.kind == "late":
            assert "appear_at" in objs[0]  # the first object of a late scene is late
    assert kinds_seen == set(sc.KINDS)


def test_each_seed_gives_one_scene_whatever_else_is_drawn():
    for seed in range(7000, 7040):
        a, b = generate(seed, "static,late"), generate(seed, ("late", "static"))
        assert a == b and a.raw == generate(seed, "late,static").raw
        # the kind decides which draws are used, never the geometry
        s, t = generate(seed, "static"), generate(seed, "turning")
        assert [o["size"] for o in s.raw["object"]] == [o["size"] for o in t.raw["object"]]
    tasks = campaign_tasks(5, 7000, ("static", "moving"), "ideal", 40, True, "/tmp")
    assert [t.seed for t in tasks] == list(range(7000, 7005))
    assert [t.plant_seed for t in tasks] == list(range(40, 45))
    with pytest.raises(sc.SceneError, match="unknown kind"):
        parse_kinds("static,flying")
    with pytest.raises(sc.SceneError):
        generate(-1)


def test_a_scene_file_loads_to_the_scene_that_was_drawn():
    for seed in range(7000, 7060):
        s = generate(seed)
        text = dumps(s.raw, comments=["a comment", "another"])
        assert loads_scenario(text, "f.toml").to_dict() == s.scenario().to_dict()
    plant = {"profile": "realistic", "seed": 7}
    assert '[plant]\nprofile = "realistic"\nseed = 7\n' in dumps(generate(7000).raw, plant)
    # the campaign's overrides: a [params] table of dotted keys, loaded back to the same document
    params = {
        "controller": {"rca": {"obstacle": {"activation": 0.04}}},
        "robot": {"com_height": 0.9},
    }
    raw = {**generate(7000).raw, "params": params}
    text = dumps(raw, plant)
    assert "[params]\ncontroller.rca.obstacle.activation = 0.04\nrobot.com_height = 0.9\n" in text
    assert loads_scenario(text, "f.toml").params == params


def test_a_lying_cylinder_is_not_drawn():
    """The scenario format has only vertical cylinders (docs/campaign.md says so)."""
    shapes = {o["shape"] for seed in SEEDS for o in generate(seed).raw["object"]}
    assert shapes == {"box", "prism", "cylinder", "sphere"}


# -- the classification ----------------------------------------------------------------------------


def report(contacts=0, fell=False, planned=8, completed=8, decisions=()):
    return {
        "walking": {"fell": fell, "steps_planned": planned, "steps_completed": completed},
        "collisions": {"robot_obstacle_contacts": contacts},
        "ssta": [{"decision": d} for d in decisions],
    }


END = {"finished": True, "goal_shortfall_m": 0.0}
SHORT = {"finished": True, "goal_shortfall_m": 1.2}


def test_each_class_from_its_report():
    assert classify(report(), END) == "passed"
    assert classify(report(decisions=("beside", "both_feet")), END) == "passed"
    assert classify(report(planned=5, completed=5, decisions=("too_large",)), SHORT) == (
        "stopped_safely"
    )
    # a refusal the walk did not keep to (the goal was reached): passed
    assert classify(report(decisions=("too_large",)), END) == "passed"
    assert classify(report(contacts=2, decisions=("too_large",)), SHORT) == "collided"
    assert classify(report(contacts=1, fell=True, completed=3), END) == "collided"
    assert classify(report(fell=True, completed=3), END) == "fell"
    assert classify(report(completed=7), END) == "incomplete"
    assert classify(report(), {"finished": False, "goal_shortfall_m": None}) == "incomplete"
    assert classify(report(planned=5, completed=4, decisions=("too_large",)), SHORT) == (
        "incomplete"
    )
    assert set(OUTCOMES) >= {"passed", "stopped_safely", "collided", "fell", "error"}
    from deploy.campaign.classify import refusal

    deep = {"decision": "too_large", "reason": "stops in front: too deep: crossing it needs ..."}
    assert refusal([{"decision": "beside"}, deep]) == "too_deep" and refusal([]) is None


def test_walk_end_measures_the_shortfall_from_the_commanded_goal():
    scenario = generate(7000).scenario()
    walk = scenario.walk
    plans = [{"kind": "walk"}]
    assert walk_end(plans, walk) == {
        "finished": False,
        "goal_shortfall_m": None,
        "standing_from_s": None,
    }
    from deploy.campaign.classify import commanded_goal

    gx, gy = commanded_goal(walk)
    stand = {
        "kind": "stand",
        "t_start": 7.25,
        "feet_end": {"right": [gx - 0.5, gy - 0.11], "left": [gx - 0.5, gy + 0.11]},
    }
    end = walk_end(plans + [stand], walk)
    assert end["finished"] and abs(end["goal_shortfall_m"] - 0.5) < 1e-9 > 0
    assert end["goal_shortfall_m"] > STOP_SHORTFALL
    assert end["standing_from_s"] == 7.25
    from deploy.campaign.classify import hit_standing

    # an obstacle that reached the robot after it stood, one a step touched, none, no stand
    assert hit_standing(7.3, 7.25) and not hit_standing(7.2, 7.25)
    assert not hit_standing(None, 7.25) and not hit_standing(7.3, None)


def hand_scene(name: str, walk: dict, objects: list[dict], kind: str = "static") -> Scene:
    meta = tuple(
        {
            "id": o["id"],
            "shape": o["shape"],
            "size": o["size"],
            "height_m": o["size"][-1],
            "width_m": o["size"][1],
            "lateral_m": o["position"][1],
        }
        for o in objects
    )
    return Scene(0, kind, {"name": name, "walk": walk, "object": objects}, meta)


def task(tmp_path: Path, rca: bool = True, plant: str = "ideal", seed: int = 0) -> SceneTask:
    return SceneTask(0, 0, ("static",), plant, seed, rca, str(tmp_path))


WALK4 = {"steps": 4, "step_length": 0.3, "step_time": 1.0, "step_width": 0.22}


def test_real_runs_passed_and_stopped_safely(tmp_path):
    clear = hand_scene(
        "aside",
        {**WALK4, "steps": 3},
        [{"id": "box1", "shape": "box", "size": [0.2, 0.2, 0.1], "position": [0.6, 0.8, 0.0]}],
    )
    rec = run_scene(task(tmp_path), clear)
    assert rec["outcome"] == "passed", rec
    assert rec["file"] is None and rec["touchdown_errors_m"] and rec["contacts"] == 0
    wall = hand_scene(
        "wall",
        WALK4,
        [{"id": "wall1", "shape": "box", "size": [0.1, 1.0, 0.3], "position": [0.75, 0.0, 0.0]}],
    )
    rec = run_scene(task(tmp_path), wall)
    assert rec["outcome"] == "stopped_safely", rec
    assert any(d["decision"] == "too_large" for d in rec["ssta"])
    assert rec["goal_shortfall_m"] > STOP_SHORTFALL and rec["contacts"] == 0


def under_foot() -> Scene:
    """A box that appears under the right foot 0.1 s before it lands: nothing can avoid it."""
    box = {
        "id": "box1",
        "shape": "box",
        "size": [0.3, 0.16, 0.05],
        "position": [0.9, -0.11, 0.0],
        "appear_at": 3.7,
    }
    return hand_scene("under_foot", WALK4, [box], kind="late")


def test_a_failed_scene_replays_to_the_same_outcome(tmp_path):
    """The campaign writes a failed scene and its recording; ``lola launch FILE --mode lockstep``
    runs the file to the same outcome (on the realistic plant where the tree has plant profiles:
    the file's [plant] table carries it)."""
    profiled = plant_mod.run_options_support() and plant_mod.file_support()
    plant = "realistic" if profiled else "ideal"
    rec = run_scene(task(tmp_path, plant=plant, seed=3), under_foot())
    assert rec["outcome"] in ("collided", "fell"), rec
    assert rec["file"] and Path(rec["file"]).is_file() and Path(rec["record"]).is_file()
    text = Path(rec["file"]).read_text()
    assert f"outcome in the campaign: {rec['outcome']}" in text and rec["replay"] in text
    if profiled:
        assert '[plant]\nprofile = "realistic"\nseed = 3\n' in text
    from deploy.report.build import load_run, report_of

    replay = tmp_path / "replay.mcap"
    from deploy.cli import main

    assert (
        main(["launch", rec["file"], "--mode", "lockstep", "--record", str(replay), "--json"]) == 0
    )
    run = load_run(replay)
    scenario = loads_scenario(text, "f.toml")
    again = report_of(run, replay)
    assert classify(again, walk_end(run.plans, scenario.walk)) == rec["outcome"]
    first = report_of(load_run(rec["record"]), rec["record"])
    for key in ("walking", "collisions", "ssta"):  # bit for bit
        assert again[key] == first[key], key
    if profiled:
        assert again["plant"] == {"profile": "realistic", "seed": 3}


OVERRIDES = ["controller.rca.obstacle.activation=0.04", "planner.foothold_margin=0.05"]
PARAMS = {
    "controller": {"rca": {"obstacle": {"activation": 0.04}}},
    "planner": {"foothold_margin": 0.05},
}
CHANGES = {"controller.rca.obstacle.activation": 0.04, "planner.foothold_margin": 0.05}
#: the report's fields that measure the machine, not the run (and the recording's own path)
TIMING = {"controller": ("compute_us",), "planner": ("plan_time_ms", "late_plans")}


def without_timing(r: dict) -> dict:
    r = {k: dict(v) if k in TIMING else v for k, v in r.items() if k != "recording"}
    for section, keys in TIMING.items():
        for k in keys:
            r[section].pop(k)
    return r


def test_a_failed_scene_with_overrides_replays_bit_for_bit(tmp_path):
    """The overrides are the scene file's [params] table and the recording's configuration;
    ``lola launch FILE --mode lockstep`` replays the file to the same report (timing aside)."""
    from deploy.cli import main
    from deploy.report.build import build_report
    from rt_core.config import load_config

    t = SceneTask(0, 0, ("static",), "ideal", 0, True, str(tmp_path), PARAMS)
    rec = run_scene(t, under_foot())
    assert rec["outcome"] in ("collided", "fell"), rec
    text = Path(rec["file"]).read_text()
    table = "controller.rca.obstacle.activation = 0.04\nplanner.foothold_margin = 0.05\n"
    assert f"[params]\n{table}" in text
    assert rec["replay"] == f"lola launch {rec['file']} --mode lockstep"  # the file holds them
    first = build_report(rec["record"])
    assert first["config"] == {"digest": load_config(None, PARAMS).digest(), "changes": CHANGES}
    assert rec["config_digest"] == first["config"]["digest"]
    replay = tmp_path / "replay.mcap"
    assert main(["launch", rec["file"], "--mode", "lockstep", "--record", str(replay)]) == 0
    assert without_timing(build_report(replay)) == without_timing(first)


def test_bad_overrides_are_refused_before_any_scene_runs(tmp_path, monkeypatch, capsys):
    import argparse

    import deploy.campaign.run as run_mod
    from deploy.campaign.cmd import configuration
    from deploy.cli import main

    def never(*a, **k):
        raise AssertionError("a scene ran")

    monkeypatch.setattr(run_mod, "run_tasks", never)
    out = tmp_path / "c"
    bad = ["controller.rca.nope=1", "planner.foothold_margin=-5", "bad", "planner.x=[1,"]
    args = ["campaign", "--n", "1", "--out", str(out), "--com-height", "9"]
    assert main(args + [a for b in bad for a in ("--set", b)]) == 2
    err = capsys.readouterr().err
    for what in (
        "controller.rca.nope: unknown key",
        "planner.foothold_margin: must be in [0, 0.5] m, got -5",
        "--set takes KEY=VALUE with a dotted key, got 'bad'",
        "--set planner.x: '[1,' is not a TOML value",
        "robot.com_height: must be in [0.5, 1.2] m, got 9",
    ):
        assert what in err, what
    assert all(line.startswith("lola campaign: ") for line in err.splitlines())
    assert not out.exists()

    def conf(*sets, no_rca=False, com_height=None):
        ns = argparse.Namespace(set_params=list(sets), com_height=com_height, no_rca=no_rca)
        params, cfg, rca = configuration(ns)
        return params, cfg.changes(), rca

    assert conf() == ({}, {}, True)
    assert conf(no_rca=True) == ({}, {"controller.rca.enabled": False}, False)  # a flag, no param
    off = {"controller": {"rca": {"enabled": False}}}
    assert conf("controller.rca.enabled=false") == (off, {"controller.rca.enabled": False}, False)
    assert conf(*OVERRIDES, com_height=0.9) == (
        {**PARAMS, "robot": {"com_height": 0.9}},
        {**CHANGES, "robot.com_height": 0.9},
        True,
    )


def test_every_scene_of_a_campaign_runs_with_the_overrides(tmp_path):
    """Through the pool's (spawned) worker: the recording's configuration is the campaign's."""
    from deploy.cli import main
    from rt_core.config import load_config

    sets = [a for o in OVERRIDES for a in ("--set", o)] + ["--com-height", "0.96"]
    args = ["campaign", "--n", "1", "--seed", "7001", "--kinds", "static", "--jobs", "1"]
    assert main(args + ["--json", "--out", str(tmp_path)] + sets) == 0
    s = json.loads((tmp_path / "campaign.json").read_text())
    cfg = load_config(None, {**PARAMS, "robot": {"com_height": 0.96}})
    assert s["config"] == {"digest": cfg.digest(), "changes": cfg.changes()}
    assert s["config"]["changes"] == {**CHANGES, "robot.com_height": 0.96}
    assert [r["config_digest"] for r in s["scenes"]] == [cfg.digest()]
    assert s["scenes"][0]["outcome"] != "error", s["scenes"][0]


def test_an_exception_is_the_class_error(tmp_path, monkeypatch):
    import deploy.lockstep

    def boom(self):
        raise RuntimeError("the simulator broke")

    monkeypatch.setattr(deploy.lockstep.LockstepRun, "run", boom)
    rec = run_scene(task(tmp_path), generate(7001, "static"))
    assert rec["outcome"] == "error" and "RuntimeError: the simulator broke" in rec["error"]
    assert Path(rec["file"]).is_file()  # the scene is written, for its replay


# -- the command -----------------------------------------------------------------------------------


def test_the_plant_goes_into_the_run_and_the_file(capsys):
    from deploy.cli import main

    if not (plant_mod.run_options_support() and plant_mod.file_support()):
        with pytest.raises(plant_mod.PlantError, match="only 'ideal'"):
            plant_mod.check("realistic")
        assert plant_mod.run_options("ideal", 3) == {} and plant_mod.table("ideal", 3) is None
        assert main(["campaign", "--n", "1", "--plant", "realistic"]) == 2
        assert "only 'ideal'" in capsys.readouterr().err
        return
    assert plant_mod.run_options("harsh", 7) == {"plant": "harsh", "plant_seed": 7}
    assert plant_mod.table("ideal", 3) == {"profile": "ideal", "seed": 3}
    with pytest.raises(plant_mod.PlantError, match="unknown plant"):
        plant_mod.check("wobbly")
    assert main(["campaign", "--n", "1", "--plant", "wobbly"]) == 2
    assert "unknown plant 'wobbly'" in capsys.readouterr().err


def test_the_summary_and_the_missing_plots_extra(tmp_path, monkeypatch, capsys):
    """The command's summary from stand-in scene records (no runs), and one line instead of the
    plots when matplotlib is missing."""
    import deploy.campaign.plots as plots
    import deploy.campaign.run as run_mod

    outcomes = ["passed", "stopped_safely", "collided", "passed"]

    def fake(tasks, jobs, on_result=None):
        recs = []
        for t, oc in zip(tasks, outcomes):
            scene, _, _ = scene_file_text(t)
            r = {
                "index": t.index,
                "seed": t.seed,
                "kind": scene.kind,
                "outcome": oc,
                "file": None,
                "objects": list(scene.objects),
                "ssta": [],
                "min_true_clearance_m": 0.01 * t.index,
                "touchdown_errors_m": [0.001 * t.index],
            }
            recs.append(r)
            on_result(r)
        return recs

    monkeypatch.setattr(run_mod, "run_tasks", fake)
    monkeypatch.setattr(plots, "available", lambda: False)
    from deploy.cli import main

    assert main(["campaign", "--n", "4", "--seed", "7000", "--json", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    s = json.loads(out.out)
    assert s["outcomes"]["passed"] == 2 and s["safe_rate"] == 0.75
    assert s["pass_rate"] == pytest.approx(2 / 3)
    assert s["touchdown_error_m"]["max"] == pytest.approx(0.003)
    assert out.err.strip().count("\n") == 0 and "[plots]" in out.err
    assert json.loads((tmp_path / "campaign.json").read_text())["n"] == 4


def test_lola_campaign_end_to_end(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [
        sys.executable,
        "-m",
        "deploy.cli",
        "campaign",
        "--n",
        "4",
        "--jobs",
        "2",
        "--json",
        "--seed",
        "7000",
        "--kinds",
        "static",
        "--out",
        str(tmp_path / "c"),
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["schema"] == "lola.campaign/1" and s["n"] == 4 and s["kinds"] == ["static"]
    assert sum(s["outcomes"].values()) == 4 and s["outcomes"]["error"] == 0
    assert [r["seed"] for r in s["scenes"]] == [7000, 7001, 7002, 7003]
    for key in ("safe_rate", "pass_rate", "touchdown_error_m", "plant", "rca", "seed"):
        assert key in s
    from rt_core.config import default_config

    assert s["config"] == {"digest": default_config().digest(), "changes": {}}
    assert {r["config_digest"] for r in s["scenes"]} == {s["config"]["digest"]}
    for r in s["scenes"]:
        assert r["outcome"] in OUTCOMES and "min_true_clearance_m" in r and "ssta" in r
        assert r["kind"] == "static" and "touchdown_errors_m" not in r
    assert (tmp_path / "c" / "campaign.json").is_file()


def test_the_progress_line():
    import io

    from deploy.campaign.progress import Progress

    buf = io.StringIO()
    p = Progress(3, enabled=True, stream=buf)
    p.update("passed")
    p.update("collided")
    p.close()
    lines = buf.getvalue().split("\r")
    assert lines[-1].startswith("campaign 2/3  pass 1 coll 1") and lines[-1].endswith("\n")
    quiet = io.StringIO()
    q = Progress(3, enabled=False, stream=quiet)
    q.update("passed")
    q.close()
    assert quiet.getvalue() == ""


@pytest.fixture
def environment_put_back():
    """This process's environment as it was, after the test: dask's LocalCluster writes its
    workers' settings into its parent's (MALLOC_TRIM_THRESHOLD_=65536, OMP_NUM_THREADS=1, ...),
    and every later test's process group inherited them (with the trim threshold the 2 ms loop
    missed up to 38 % of its cycles in the fault tests that ran after this one)."""
    saved = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(saved)


def test_the_same_scenes_on_a_dask_local_cluster(tmp_path, environment_put_back):
    """``--cluster``: the scenes run on a distributed.LocalCluster's workers; the failed ones'
    files come back and are written here (the hand-made failure of the replay test, through
    ``compute_scene`` on the cluster)."""
    distributed = pytest.importorskip("distributed")
    from deploy.campaign import cluster as cluster_mod
    from deploy.cli import main

    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as lc:
        tasks = [SceneTask(0, 0, ("static",), "ideal", 0, True, str(tmp_path / "f"))]
        with distributed.Client(lc.scheduler_address) as client:
            # on one worker while the command's scene runs on the other
            fut = client.submit(cluster_mod.compute_scene, tasks[0], under_foot(), pure=False)
            out = tmp_path / "c"
            args = ["campaign", "--n", "1", "--seed", "7001", "--kinds", "static", "--json"]
            args += ["--set", OVERRIDES[0], "--out", str(out)]
            assert main(args + ["--cluster", lc.scheduler_address]) == 0
            rec = fut.result()
    assert rec["outcome"] in ("collided", "fell") and "_file_text" in rec
    stored = cluster_mod.store(rec, tasks[0].out)
    assert Path(stored["file"]).is_file() and Path(stored["record"]).is_file()
    s = json.loads((out / "campaign.json").read_text())
    assert s["engine"].startswith("dask ") and s["jobs"] == 2
    assert [r["seed"] for r in s["scenes"]] == [7001]
    assert all(r["outcome"] in OUTCOMES and r["outcome"] != "error" for r in s["scenes"])
    # the override reached the cluster's worker: its recording ran the campaign's configuration
    assert s["config"]["changes"] == {"controller.rca.obstacle.activation": 0.04}
    assert [r["config_digest"] for r in s["scenes"]] == [s["config"]["digest"]]


def test_a_scene_runs_long_enough_for_its_walk():
    """A scene's duration covers the walk planned at t = 0, 2 s of standing, and for late and
    moving objects 4 step times more; with a moving object at least the unobstructed walk (an
    object in the way at t = 0 may move off it, and the walk then goes on)."""
    from deploy.campaign.run import scene_duration
    from rt_core.walking.step_sequence import plan_sequence

    for seed in range(7000, 7012):
        s = generate(seed, "moving").scenario()
        w = s.walk
        nominal = plan_sequence(walk_command_from_spec(w), default_initial_feet(w.step_width))
        assert any(any(o.velocity) for o in s.objects)
        assert scene_duration(s) >= nominal[-1].t_end + 2.0 + 4 * w.step_time - 0.01


def _crossing_scene(velocity: list[float], position: list[float]) -> dict:
    return one_box([0.2, 0.3, 0.1], position, velocity)


def test_a_scene_runs_until_a_moving_object_has_left_the_path():
    """A box crossing the path at 0.1 m/s keeps the robot waiting until it has left the feet's
    lanes (its back edge past the left lane's sole: y - 0.15 > 0.11 + 0.10 at t > 13.6 s); the
    run then holds the whole walk again, and stands. It ends within the corridor's conservative
    reach of the path (planner.corridor: R (1 + 1/(2 sqrt 2)) + the box's half-diagonal); an
    object that follows the path slowly is capped at MAX_RUN, and one that moves away from the
    path at once adds nothing."""
    from deploy.campaign.run import MAX_RUN, scene_duration
    from planner.corridor import Corridor
    from planner.ssta import SSTA
    from rt_core.walking.step_sequence import plan_sequence

    raw = _crossing_scene([0.0, 0.1, 0.0], [1.0, -1.0, 0.0])
    s = parse_scenario(raw)
    cmd = walk_command_from_spec(s.walk)
    feet = default_initial_feet(s.walk.step_width)
    walk = plan_sequence(cmd, feet)[-1].t_end
    ssta = SSTA(cmd, feet)
    R = Corridor(ssta.path, ssta.goal, ssta.limits.foothold_margin).reach
    half = math.hypot(0.1, 0.15)
    t_lanes = (0.11 + 0.10 + 0.15 + 1.0) / 0.1
    t_reach = (1.0 + R * (1.0 + 1.0 / (2.0 * math.sqrt(2.0))) + half) / 0.1
    d = scene_duration(s)
    assert t_lanes + walk + 2.0 <= d <= t_reach + walk + 2.0 + 4 * 1.0 + 0.25 + 0.01

    along = parse_scenario(_crossing_scene([0.02, 0.0, 0.0], [1.0, 0.0, 0.0]))
    assert scene_duration(along) == MAX_RUN

    away = parse_scenario(_crossing_scene([0.0, -0.1, 0.0], [1.0, -1.0, 0.0]))
    assert scene_duration(away) == pytest.approx(walk + 2.0 + 4 * 1.0, abs=0.01)


# -- realtime mode ---------------------------------------------------------------------------------

#: a generated static scene with a short run (5.8 s: the SSTA stops in front after two steps)
SHORT_SEED = 7081


def test_realtime_mode_refuses_jobs_and_cluster(tmp_path, monkeypatch, capsys):
    """One scene at a time on this machine: --jobs other than 1 and --cluster are refused before
    anything runs; --jobs 1 runs the scenes in turn (not in the pool), and the JSON says so."""
    import deploy.campaign.plots as plots
    import deploy.campaign.run as run_mod
    from deploy.cli import main

    def never(*a, **k):
        raise AssertionError("the pool ran")

    monkeypatch.setattr(plots, "available", lambda: False)

    monkeypatch.setattr(run_mod, "run_tasks", never)
    out = tmp_path / "c"
    base = ["campaign", "--n", "2", "--mode", "realtime", "--out", str(out)]
    assert main(base + ["--jobs", "2"]) == 2
    assert "--jobs must be 1, got 2" in capsys.readouterr().err
    assert main(base + ["--cluster", "tcp://127.0.0.1:1"]) == 2
    assert "takes no --cluster" in capsys.readouterr().err
    assert not out.exists()
    seen = []

    def in_turn(tasks, on_result=None):
        recs = []
        for t in tasks:
            seen.append(t)
            recs.append({"index": t.index, "seed": t.seed, "kind": "static", "outcome": "passed"})
        return recs

    monkeypatch.setattr(run_mod, "run_tasks_in_turn", in_turn)
    assert main(base + ["--jobs", "1", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["mode"] == "realtime" and s["engine"] == "group" and s["jobs"] == 1
    assert [t.mode for t in seen] == ["realtime", "realtime"]
    assert s["realtime"] == {
        "scenes": 0,
        "cycles": 0,
        "deadline_misses": 0,
        "compute_us_p99_max": 0.0,
    }
    # and lockstep, the default, says so too
    monkeypatch.setattr(run_mod, "run_tasks", lambda tasks, jobs, on_result=None: in_turn(tasks))
    assert main(["campaign", "--n", "1", "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["mode"] == "lockstep" and s["engine"] == "pool" and "realtime" not in s


def test_a_failed_realtime_group_is_the_class_error_and_the_campaign_goes_on(
    tmp_path, monkeypatch, capsys
):
    """The launcher's failure message becomes the scene's error; the scene's file is written
    with the realtime replay command (``lola launch FILE``); the next scene still runs."""
    import shutil

    import deploy.launch
    from deploy.cli import main

    calls = []

    def dies(self):
        calls.append(self.opts)
        shutil.rmtree(self.run_dir, ignore_errors=True)
        self.failure = "process controller exited with status 1 (no detail); the end of its log:"
        self.failure += "\n    boom"
        return 1

    monkeypatch.setattr(deploy.launch.Launcher, "run", dies)
    out = tmp_path / "c"
    args = ["campaign", "--n", "2", "--seed", str(SHORT_SEED), "--kinds", "static"]
    assert main(args + ["--mode", "realtime", "--out", str(out), "--no-rca"]) == 1
    text = capsys.readouterr().out
    s = json.loads((out / "campaign.json").read_text())
    assert s["outcomes"]["error"] == 2 and len(calls) == 2
    for r, opts in zip(s["scenes"], calls):
        assert r["error"].startswith("the process group failed: process controller exited")
        assert r["error"].endswith("boom")
        assert r["replay"] == f"lola launch {r['file']} --no-rca"
        header = Path(r["file"]).read_text()
        assert "replay: " + r["replay"] in header and ", realtime" in header
        # launched as lola launch FILE --no-rca: the file, its duration, plant and configuration
        scenario = loads_scenario(header, "f.toml")
        assert opts.mode == "realtime" and opts.duration == scenario.duration
        assert Path(opts.scenario).name == Path(r["file"]).name
        assert (opts.plant, opts.plant_seed) == ("realistic", r["plant_seed"])
        assert opts.rca is False and opts.config.controller.rca.enabled is False
    assert "the process group failed: process controller exited" in text and "boom" not in text


def test_a_realtime_scene_end_to_end(tmp_path):
    """``lola campaign --mode realtime``: the scene runs in the process group (its recording says
    realtime and has the loop's timing), is classified from that recording, and compares with the
    same scene in lockstep (the same settings and configuration). Checks the mechanism, not the
    timing; a failure under machine load: re-run it alone."""
    from deploy.cli import main
    from rt_core.config import default_config

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    base = [sys.executable, "-m", "deploy.cli", "campaign", "--n", "1", "--seed", str(SHORT_SEED)]
    base += ["--kinds", "static", "--json"]
    rt, ls = tmp_path / "rt", tmp_path / "ls"
    cmd = base + ["--mode", "realtime", "--out", str(rt)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["mode"] == "realtime" and s["engine"] == "group" and s["jobs"] == 1
    r = s["scenes"][0]
    assert r["outcome"] in OUTCOMES and r["outcome"] != "error", r
    assert r["recorded_mode"] == "realtime"  # the report of the recording that was classified
    assert r["cycles"] > 0 and isinstance(r["deadline_misses"], int) and r["deadline_misses"] >= 0
    assert r["compute_us_p99"] > 0 and r["compute_us_max"] >= r["compute_us_p99"]
    assert s["realtime"]["cycles"] == r["cycles"]
    assert s["realtime"]["deadline_misses"] == r["deadline_misses"]
    assert r["config_digest"] == s["config"]["digest"] == default_config().digest()
    t = SceneTask(0, SHORT_SEED, ("static",), "realistic", 0, True, str(tmp_path))
    assert r["duration_s"] == scene_file_text(t)[1]["duration"]  # the lockstep scene's
    assert not (tmp_path / "runs" / "current").exists()
    # the same scene in lockstep; the two campaigns compare scene by scene
    p = subprocess.run(
        base + ["--jobs", "1", "--out", str(ls)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    lock = json.loads(p.stdout)
    assert lock["mode"] == "lockstep" and lock["scenes"][0]["recorded_mode"] == "lockstep"
    assert "cycles" not in lock["scenes"][0]
    assert (
        main(
            ["campaign", "compare", str(ls / "campaign.json"), str(rt / "campaign.json"), "--json"]
        )
        == 0
    )


def campaign_doc(outcomes: dict[int, str], **settings) -> dict:
    doc = {"schema": "lola.campaign/1", "mode": "lockstep", "n": len(outcomes), "kinds": ["static"]}
    doc.update(generator="lola.campaign.scenes/1", plant="realistic", plant_seed_base=0, rca=True)
    doc["config"] = {"digest": "d0", "changes": {}}
    doc.update(settings)
    doc["scenes"] = [{"seed": k, "kind": "static", "outcome": v} for k, v in outcomes.items()]
    return doc


def test_campaign_compare(tmp_path, capsys):
    from deploy.cli import main

    a = tmp_path / "a.json"
    b = tmp_path / "b.json"
    a.write_text(json.dumps(campaign_doc({1: "passed", 2: "collided", 3: "stopped_safely"})))
    other = campaign_doc({2: "passed", 3: "stopped_safely", 4: "fell"}, mode="realtime")
    b.write_text(json.dumps(other))
    assert main(["campaign", "compare", str(a), str(b), "--json"]) == 0
    c = json.loads(capsys.readouterr().out)
    assert c["schema"] == "lola.campaign-compare/1" and c["scenes"] == 2 and c["agree"] == 1
    assert (c["a"]["mode"], c["b"]["mode"]) == ("lockstep", "realtime")
    assert c["only_a"] == [1] and c["only_b"] == [4] and c["settings_differ"] == []
    assert c["rows"][0] == {
        "seed": 2,
        "kind": "static",
        "a": "collided",
        "b": "passed",
        "agree": False,
    }
    assert main(["campaign", "compare", str(a), str(b)]) == 0
    text = capsys.readouterr().out
    assert "agree       1 of 2 scenes" in text and "seed 2 static: A collided, B passed" in text
    b.write_text(json.dumps(campaign_doc({1: "passed"}, plant="ideal", config={"digest": "d1"})))
    assert main(["campaign", "compare", str(a), str(b)]) == 0
    assert "differ in plant, config: not the same scenes" in capsys.readouterr().out
    b.write_text("{}")
    assert main(["campaign", "compare", str(a), str(b)]) == 2
    assert "not a lola.campaign/1 JSON" in capsys.readouterr().err
    assert main(["campaign", "compare", str(a), str(tmp_path / "none.json")]) == 2


def test_compare_prints_the_seeds_only_one_campaign_has_as_ranges():
    from deploy.campaign.compare import _seed_ranges

    assert _seed_ranges([1499, *range(1020, 1499)]) == "1020-1499"
    assert _seed_ranges([11, 7, 9, 10]) == "7, 9-11"
    assert _seed_ranges([3]) == "3"
