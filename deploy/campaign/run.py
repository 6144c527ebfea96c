"""Running a campaign's scenes: in lockstep, each in a worker process of a pool, or one at a time
in the realtime process group.

A scene runs exactly as ``lola launch FILE --mode lockstep`` runs its file: the scene, with the
campaign's configuration overrides as its ``[params]`` table, is written as TOML, read back with
the scenario loader, and run with ``LockstepRun(RunOptions(scenario, duration=scenario.duration,
rca=..., config=load_config(scenario.params)))`` into a recording; its report is
``deploy.report``'s, and its class ``classify``'s. A failed scene's file and recording go into the
output directory, the file's header naming its outcome and the command that replays it. Workers
are spawned (not forked) with single-threaded BLAS, as the launcher runs the group's processes, so
a scene's numbers do not depend on which process or how many threads ran it.

In realtime mode (``SceneTask.mode``) the file is written into a temporary directory and run as
``lola launch FILE`` runs it (``deploy.launch_cmd.run_group``: the file's ``[plant]`` table and
``[params]``, its duration), in this process, one scene at a time: the group needs the machine.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from deploy.campaign import plant as plant_mod
from deploy.campaign.classify import FAILED, classify, hit_standing, walk_end
from deploy.campaign.scene_file import dumps
from deploy.campaign.scenes import GENERATOR, Scene, generate
from rt_core.process_startup import SINGLE_THREAD_BLAS

#: s the robot stands after its walk (as ``lola launch``), and step times added for late objects
STAND_AFTER = 2.0
#: s, the sampling of a moving object's way in ``_clear_time``
WAIT_GRID = 0.25
#: s, the longest run a scene gets (an object that moves along the path slowly keeps a robot
#: behind it for minutes)
MAX_RUN = 120.0
EXTRA_STEPS = 4
LOCKSTEP, REALTIME = "lockstep", "realtime"
MODES = (LOCKSTEP, REALTIME)


@contextmanager
def single_thread_blas() -> Iterator[None]:
    """The process's environment with single-threaded BLAS while the block runs, then as it was:
    processes spawned in it inherit it before numpy loads (a scene is one thread; two BLAS pools
    per worker would only contend for the cores the jobs already fill)."""
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_BLAS}
    os.environ.update(SINGLE_THREAD_BLAS)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class GroupFailed(RuntimeError):
    """The realtime group did not start, or one of its processes died: the launcher's message."""


@dataclass(frozen=True)
class SceneTask:
    """What a worker needs to draw, run and judge one scene (picklable)."""

    index: int
    seed: int
    kinds: tuple[str, ...]
    plant: str
    plant_seed: int
    rca: bool
    out: str  # directory for failed scenes
    #: the campaign's configuration overrides (a partial document, ``--set`` / ``--com-height``):
    #: the scene file's ``[params]`` table
    params: dict[str, Any] = field(default_factory=dict, hash=False)
    mode: str = LOCKSTEP  # LOCKSTEP (one process, deterministic) or REALTIME (the process group)


def replay_command(file: str | Path, rca: bool, mode: str = LOCKSTEP) -> str:
    """The ``lola launch`` command that runs a written scene file as the campaign ran it."""
    launch = f"lola launch {file}" + ("" if mode == REALTIME else " --mode lockstep")
    return launch + ("" if rca else " --no-rca")


def scene_duration(scenario) -> float:
    """The run length (s) a scene file gets: the walk as the SSTA plans it around what perception
    sees at t = 0 (as ``lola launch`` sizes a run; when an object moves, at least the walk without
    obstacles: one in the way at t = 0 may move off it, and at least until the moving objects have
    left the feet's ground, ``_clear_time``, and the whole walk after that), plus STAND_AFTER,
    plus EXTRA_STEPS step times when an object appears later or moves (the SSTA may then add
    steps: a stop, a crossing); at most MAX_RUN."""
    from perception_stub.timeline import Timeline
    from planner.service import StepPlanner
    from rt_core.config import load_config
    from rt_core.walking.step_sequence import (
        default_initial_feet,
        plan_sequence,
        walk_command_from_spec,
    )

    config = load_config(scenario.params)
    planner = StepPlanner(walk_command_from_spec(scenario.walk), config=config.planner)
    snap = Timeline.from_scenario(scenario).snapshot(0.0)
    planner.set_obstacles({o.id: list(o.ssvs) for o in snap.obstacles})
    moving = any(any(o.velocity) for o in scenario.objects)
    extra = moving or any(o.appear_at > 0.0 for o in scenario.objects)
    t = planner.sequence[-1].t_end
    if moving:
        cmd = walk_command_from_spec(scenario.walk)
        nominal = plan_sequence(cmd, default_initial_feet(scenario.walk.step_width))
        t = max(t, _clear_time(planner, snap, scenario) + nominal[-1].t_end)
    t += STAND_AFTER
    return round(min(t + (EXTRA_STEPS * scenario.walk.step_time if extra else 0.0), MAX_RUN), 2)


def _clear_time(planner, snap, scenario) -> float:
    """The last time (on WAIT_GRID, up to MAX_RUN) at which a moving object lies on the ground the
    walk's feet can reach (``planner.corridor``, the planner's own test), 0 when none does. A
    robot that stops for the object, waits behind it or backs away from it can walk on from
    then: the scene runs that long plus the whole walk's nominal time."""
    import numpy as np

    from rt_core.model.obstacle_motion import translated

    if planner.corridor is None:
        return 0.0
    objects = {o.id: o for o in scenario.objects if np.any(o.velocity)}
    moving = {o.id: o.ssvs for o in snap.obstacles if o.id in objects}
    times = np.arange(0.0, MAX_RUN + 0.5 * WAIT_GRID, WAIT_GRID)
    probes = {
        (oid, k): translated(ssvs, objects[oid].velocity * t)
        for oid, ssvs in moving.items()
        for k, t in enumerate(times)
        if t < objects[oid].vanish_at
    }
    kept = planner.corridor.keep(probes)
    return float(max((times[k] for _, k in kept), default=0.0))


def scene_file_text(task: SceneTask, scene: Scene | None = None) -> tuple[Scene, dict, list[str]]:
    """(the Scene, its scenario in the file's layout with its duration, the header comments);
    ``scene``: this one instead of the task's seed's."""
    from rt_core.config.typed import plain_copy
    from rt_core.world.scenario import parse_scenario

    scene = generate(task.seed, task.kinds) if scene is None else scene
    raw = dict(scene.raw)
    if task.params:  # sized with them too: the planner's parameters decide the walk
        raw["params"] = plain_copy(task.params)
    raw["duration"] = scene_duration(parse_scenario(raw, f"{scene.name}.toml"))
    comments = [
        f"lola campaign scene: seed {task.seed} (kinds {','.join(task.kinds)}, {GENERATOR}), "
        f"kind {scene.kind}, plant {task.plant} seed {task.plant_seed}, "
        f"rca {'on' if task.rca else 'off'}" + (", realtime" if task.mode == REALTIME else "")
    ]
    return scene, raw, comments


def run_scene(task: SceneTask, scene: Scene | None = None) -> dict[str, Any]:
    """``compute_scene`` and ``store`` in this process (what the pool's two sides do)."""
    return store(compute_scene(task, scene), task.out)


def compute_scene(task: SceneTask, scene: Scene | None = None) -> dict[str, Any]:
    """Draw, run and classify one scene (``scene``: run this one instead of drawing the task's);
    an exception anywhere makes it ``error`` with its message. Nothing is written: a failed
    scene's file text and recording travel in the record (``store`` writes them), so a worker on
    another machine needs no shared file system.

    The record: index, seed, kind, outcome, the report's figures, the SSTA decisions, the
    digest of the configuration and the mode the recording says ran, the objects as drawn,
    ``touchdown_errors_m`` (every completed step's, for the campaign's percentiles), wall time;
    in realtime mode the report's timing figures (``realtime_figures``); for a failed scene
    ``_file_text`` and ``_record_bytes``. A realtime group that fails is ``error`` with the
    launcher's message.
    """
    from deploy.lockstep import LockstepRun, RunOptions
    from deploy.report.build import load_run, report_of, touchdown_matches
    from rt_core.config import load_config
    from rt_core.world.scenario import loads_scenario

    t0 = time.perf_counter()
    rec: dict[str, Any] = {
        "index": task.index,
        "seed": task.seed,
        "plant_seed": task.plant_seed,
        "kind": None,
        "outcome": "error",
        "file": None,
        "record": None,
    }
    raw = name = None
    comments: list[str] = []
    tmp = tempfile.mkdtemp(prefix=f"lola-campaign-{task.seed}-")
    mcap = Path(tmp) / "run.mcap"
    try:
        table = plant_mod.table(task.plant, task.plant_seed)
        scene, raw, comments = scene_file_text(task, scene)
        name = scene.name
        rec["kind"] = scene.kind
        rec["objects"] = list(scene.objects)
        text = dumps(raw, table, comments)
        scenario = loads_scenario(text, f"{name}.toml")
        if task.mode == REALTIME:
            file = Path(tmp) / f"{name}.toml"
            file.write_text(text)
            run_realtime(file, scenario, mcap, task.rca)
            cycles = None
        else:
            opts = RunOptions(
                scenario,
                duration=scenario.duration,
                record=mcap,
                rca=task.rca,
                config=load_config(scenario.params, source=scenario.name),  # as lola launch FILE
                **plant_mod.run_options(task.plant, task.plant_seed),
            )
            cycles = LockstepRun(opts).run().cycles
        run = load_run(mcap)
        report = report_of(run, mcap)
        end = walk_end(run.plans, scenario.walk)
        outcome = classify(report, end)
        w, c = report["walking"], report["collisions"]
        rec.update(
            outcome=outcome,
            duration_s=scenario.duration,
            steps_planned=w["steps_planned"],
            steps_completed=w["steps_completed"],
            fell=w["fell"],
            contacts=c["robot_obstacle_contacts"],
            self_contacts=c["self_contacts"],
            min_true_clearance_m=c["min_true_clearance_m"],
            min_obstacle_distance_m=c["min_obstacle_distance_m"],
            touchdown_error_max_m=w["touchdown_error_m"]["max"],
            touchdown_error_mean_m=w["touchdown_error_m"]["mean"],
            walk_finished=end["finished"],
            goal_shortfall_m=end["goal_shortfall_m"],
            hit_standing=hit_standing(c.get("first_contact_s"), end["standing_from_s"]),
            ssta=report["ssta"],
            config_digest=report["config"]["digest"],
            recorded_mode=report["mode"],
            sim_time_s=report["duration_s"] if cycles is None else cycles * 0.002,
            touchdown_errors_m=touchdown_matches(run)[0],
        )
        if task.mode == REALTIME:
            rec.update(realtime_figures(report))
    except GroupFailed as exc:
        rec["error"] = f"the process group failed: {exc}"
    except Exception as exc:  # the class 'error' keeps the message and where it came from
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" ({tb[-1].filename}:{tb[-1].lineno})" if tb else ""
        rec["error"] = f"{type(exc).__name__}: {exc}{where}"
    except BaseException:  # Ctrl-C: nothing of the scene is kept
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        if rec["outcome"] in FAILED and raw is not None:
            path = Path(task.out) / f"{name}.toml"
            rec["replay"] = replay_command(path, task.rca, task.mode)
            notes = [f"outcome in the campaign: {rec['outcome']}", "replay: " + rec["replay"]]
            table = plant_mod.table(task.plant, task.plant_seed)
            rec["_name"] = name
            rec["_file_text"] = dumps(raw, table, comments + notes)
            if mcap.is_file():
                rec["_record_bytes"] = mcap.read_bytes()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rec["wall_time_s"] = time.perf_counter() - t0
    return rec


def realtime_figures(report: dict[str, Any]) -> dict[str, Any]:
    """The report's timing figures of a realtime run, as a scene's record takes them."""
    k = report["controller"]
    return {
        "cycles": k["cycles"],
        "deadline_misses": k["deadline_misses"],
        "compute_us_p99": k["compute_us"]["p99"],
        "compute_us_max": k["compute_us"]["max"],
        "wake_latency_us_p99": k["wake_latency_us"]["p99"],
        "late_plans": report["planner"]["late_plans"],
    }


def run_realtime(file: Path, scenario, record: Path, rca: bool) -> None:
    """Run the scene file ``file`` (loaded: ``scenario``) in the realtime process group into
    ``record``, as ``lola launch FILE`` (``--no-rca`` when not ``rca``) does: its configuration
    (``[params]``), its plant (``[plant]``), its duration. GroupFailed with the launcher's
    message when the group did not run cleanly to its end; KeyboardInterrupt when Ctrl-C or
    SIGTERM stopped it. The launcher keeps this process off the controller loop's CPU."""
    import argparse

    from deploy.config_cmd import config_of
    from deploy.launch_cmd import run_group
    from rt_core.world.scenario import resolve_plant

    flags = argparse.Namespace(set_params=[], com_height=None, no_rca=not rca)
    config = config_of(flags, scenario)
    result = run_group(str(file), scenario, record, config, resolve_plant(scenario))
    if result.interrupted:
        raise KeyboardInterrupt
    if result.code != 0:
        raise GroupFailed(result.failure)


def run_tasks_in_turn(
    tasks: Iterable[SceneTask], on_result: Callable[[dict[str, Any]], None] | None = None
) -> list[dict[str, Any]]:
    """Run the tasks one after the other in this process (realtime mode); the records in order."""
    records = []
    for task in tasks:
        rec = store(compute_scene(task), task.out)
        records.append(rec)
        if on_result is not None:
            on_result(rec)
    return records


def store(rec: dict[str, Any], out: str | Path) -> dict[str, Any]:
    """Write a failed scene's file and recording into ``out`` (``campaign-<seed>.toml`` and
    ``.mcap``) and set the record's ``file`` and ``record``; the record without its payload."""
    text, data, name = (
        rec.pop("_file_text", None),
        rec.pop("_record_bytes", None),
        rec.pop("_name", None),
    )
    if text is None:
        return rec
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.toml"
    path.write_text(text)
    rec["file"] = str(path)
    if data is not None:
        kept = out / f"{name}.mcap"
        kept.write_bytes(data)
        rec["record"] = str(kept)
    return rec


def error_record(task: SceneTask, message: str) -> dict[str, Any]:
    """The record of a scene whose worker failed (it died, or the engine lost it)."""
    return {
        "index": task.index,
        "seed": task.seed,
        "plant_seed": task.plant_seed,
        "kind": None,
        "outcome": "error",
        "file": None,
        "record": None,
        "error": message,
    }


def default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def run_tasks(
    tasks: Iterable[SceneTask],
    jobs: int,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every task in a pool of ``jobs`` spawned workers; the records in task order.

    A worker that dies (a crash of the interpreter, not an exception) makes its scene ``error``.
    """
    tasks = list(tasks)
    results: dict[int, dict[str, Any]] = {}
    with single_thread_blas():
        with ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=get_context("spawn")) as pool:
            pending: dict[Future, SceneTask] = {pool.submit(compute_scene, t): t for t in tasks}
            try:
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        task = pending.pop(fut)
                        try:
                            rec = store(fut.result(), task.out)
                        except Exception as exc:
                            rec = error_record(task, f"worker failed: {type(exc).__name__}: {exc}")
                        results[task.index] = rec
                        if on_result is not None:
                            on_result(rec)
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise
    return [results[t.index] for t in tasks]


def campaign_tasks(
    n: int,
    seed: int,
    kinds: tuple[str, ...],
    plant: str,
    plant_seed_base: int,
    rca: bool,
    out: str | Path,
    params: dict[str, Any] | None = None,
    mode: str = LOCKSTEP,
) -> list[SceneTask]:
    """Scene i: seed + i, plant seed plant_seed_base + i; every scene with ``params``."""
    from rt_core.config.typed import plain_copy

    doc = plain_copy(params or {})
    return [
        SceneTask(
            i, seed + i, tuple(kinds), plant, plant_seed_base + i, bool(rca), str(out), doc, mode
        )
        for i in range(n)
    ]
