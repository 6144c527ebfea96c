"""``lola launch``: run a scenario, record it, print its report.

    lola launch [SCENARIO] [--mode realtime|lockstep] [--duration S] [--record RUN.mcap] [--no-rca]
                [--no-ssta] [--plant P] [--plant-seed N] [--com-height M] [--set KEY=VALUE ...]

Exits 0 when the run completed and every part ended cleanly (the report's ``success`` is printed,
not the exit status: a robot that fell still ran correctly). SCENARIO is a scenario file or a
built-in name (``rt_core.world.scenario.builtin_names``: flat, exp1, exp2, exp1_paper,
exp2_paper, moving_box, rca_sphere, soak, turn_box; default flat).

When a process failed the exit status is 1 and the message names it (``deploy.launch``); when
only the recorder failed and was replaced, the run went on to its end: the report (of all the
recording's segments) is printed as well, then the message.

``--router ENDPOINT [--certs DIR]``: every process of the group opens its zenoh session as a client
of that router (with mutual TLS as its role, ``rt_core.group.session_config``) instead of the
one-host peers in the run directory; the router must be running (``secure_router_config``).

``--plant P --plant-seed N``: the simulated plant (``simhost.plant``, docs/plant.md); each flag
overrides the scenario's [plant] table, whose absence means realistic with seed 0.
``--com-height``, ``--set``: the configuration's overrides (``deploy.config_cmd``).

``--viewer [HZ]``: MuJoCo's viewer on the simulator, synced HZ (default 30) times a second by a
thread of the simulator's process (``simhost.viewer``); in the one-process lockstep run, which is
then paced to real time. ``--video OUT.mp4``: the one-process lockstep run rendered offscreen
(``simhost.video``). On a terminal a progress line on stderr shows the simulation time, the steps
walked and (realtime) the deadline misses so far (``deploy.progress``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from deploy import extras
from deploy.config_cmd import add_config_flags, config_of
from deploy.progress import ProgressLine, add_progress_flag, run_text, wanted
from rt_core.world.scenario import PLANT_PROFILES, builtin_names

if TYPE_CHECKING:
    from deploy.launch import GroupProgress


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenario",
        nargs="?",
        default="flat",
        help=f"scenario file or built-in name ({', '.join(builtin_names())})",
    )
    p.add_argument(
        "--mode",
        choices=("realtime", "lockstep"),
        default="realtime",
        help="realtime: the process group on the wall clock; lockstep: deterministic, one process",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="run length in s (default: the scenario's duration, else the walk plus 2 s)",
    )
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        help="MCAP file to write (default: runs/<scenario>-<time>.mcap)",
    )
    p.add_argument(
        "--no-rca", action="store_true", help="switch the reactive collision avoidance off"
    )
    p.add_argument(
        "--no-ssta", action="store_true", help="switch the step sequence trajectory adaption off"
    )
    add_config_flags(p)
    p.add_argument(
        "--plant",
        choices=PLANT_PROFILES,
        default=None,
        help="the simulated plant's profile (default: the scenario's [plant] table, "
        "else realistic)",
    )
    p.add_argument(
        "--plant-seed",
        type=int,
        default=None,
        metavar="N",
        help="seed of the drawn plant, an integer >= 0 (default: the scenario's, else 0)",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument(
        "--viewer",
        type=float,
        nargs="?",
        const=VIEWER_RATE,
        default=None,
        metavar="HZ",
        help=f"open MuJoCo's viewer on the simulator, synced HZ times a second (default "
        f"{VIEWER_RATE:g}; needs a display; lockstep: paced to real time)",
    )
    p.add_argument(
        "--foxglove",
        type=int,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the run live to Foxglove or Lichtblick over the Foxglove WebSocket protocol "
        "(ws://localhost:PORT, default 8765; needs the foxglove extra: docs/foxglove.md)",
    )
    p.add_argument(
        "--video", type=Path, default=None, help="render the run offscreen to this MP4 file"
    )
    p.add_argument(
        "--group",
        action="store_true",
        help="lockstep mode: run the process group (as in realtime mode) instead of one process",
    )
    p.add_argument(
        "--router",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="the group's processes are clients of this zenoh router (e.g. tls/127.0.0.1:7447) "
        "instead of peers in the run directory",
    )
    p.add_argument(
        "--certs",
        type=Path,
        default=None,
        metavar="DIR",
        help=(
            "with --router: certificate directory of 'lola "
            "certs' (mutual TLS, each process as its role)"
        ),
    )
    add_progress_flag(p)


VIEWER_RATE = 30.0  # Hz (simhost.viewer.DEFAULT_RATE; not imported: it would import MuJoCo)


def _viewer_problem(args: argparse.Namespace) -> str | None:
    """Why ``--viewer`` cannot be used here, or None."""
    if args.viewer is None:
        return None
    if not (0.0 < args.viewer <= 240.0):
        return f"--viewer HZ must be a rate in (0, 240] Hz, got {args.viewer:g}"
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return (
            "--viewer needs a display and DISPLAY is not set: run where one is, or under "
            "xvfb-run for a virtual one; --video OUT.mp4 renders offscreen instead"
        )
    return None


def run(args: argparse.Namespace) -> int:
    from rt_core.config import ConfigError
    from rt_core.world.scenario import ScenarioError, load_scenario, resolve_plant

    try:
        scenario = load_scenario(args.scenario)
        config = config_of(args, scenario)
        plant = resolve_plant(scenario, args.plant, args.plant_seed)
    except (ScenarioError, ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"lola launch: {exc}", file=sys.stderr)
        return 2
    if args.duration is not None and not (0.0 < args.duration < 1e6):
        print(
            f"lola launch: --duration must be a positive number of seconds, got {args.duration}",
            file=sys.stderr,
        )
        return 2
    problem = _viewer_problem(args)
    if problem is not None:
        print(f"lola launch: {problem}", file=sys.stderr)
        return 2
    if args.foxglove is not None:
        import importlib.util

        if importlib.util.find_spec("foxglove") is None:
            print(
                "lola launch: --foxglove needs foxglove-sdk: pip install 'lola-rca[foxglove]'",
                file=sys.stderr,
            )
            return 2
        if not 0 < args.foxglove < 65536:
            print(f"lola launch: --foxglove takes a port, got {args.foxglove}", file=sys.stderr)
            return 2
    if args.video is not None and not (args.mode == "lockstep" and not args.group):
        print(
            "lola launch: --video renders inside the one-process lockstep run: add --mode lockstep",
            file=sys.stderr,
        )
        return 2
    if args.video is not None and (problem := extras.missing("av", "--video")):
        print(f"lola launch: {problem}", file=sys.stderr)
        return 2
    record = args.record or Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    record.parent.mkdir(parents=True, exist_ok=True)

    from deploy.report.build import build_report

    line = ProgressLine(wanted(args))
    name = f"{scenario.name} {args.mode}"
    if args.mode == "lockstep" and not args.group:
        if args.viewer is not None:  # a window: GLFW for the offscreen video's context too
            os.environ["MUJOCO_GL"] = "glfw"
        elif args.video is not None:  # MuJoCo picks its GL backend when it is imported
            os.environ.setdefault("MUJOCO_GL", "egl")
        from deploy.lockstep import LockstepRun, RunOptions
        from simhost.viewer import ViewerError

        def on_progress(p) -> None:
            line.show(run_text(name, p.t, p.duration, p.steps_walked, p.steps_planned, p.wall))

        opts = RunOptions(
            scenario,
            duration=args.duration if args.duration is not None else scenario.duration,
            record=record,
            rca=config.controller.rca.enabled,  # --no-rca and --set alike
            ssta=not args.no_ssta,
            video=args.video,
            config=config,
            plant=plant.profile,
            plant_seed=plant.seed,
            viewer=args.viewer,
            on_progress=on_progress if line.enabled else None,
            foxglove=args.foxglove,
        )
        try:
            summary = LockstepRun(opts).run()
        except ViewerError as exc:
            print(f"lola launch: --viewer: {exc}", file=sys.stderr)
            return 1
        finally:
            line.close()
        sim_rate = summary.cycles * config.controller.period / max(summary.wall_time, 1e-9)
        where = (
            f"{summary.cycles} cycles in {summary.wall_time:.1f} s wall time, one process, "
            f"{sim_rate:.1f} simulated s per wall s"
        )
    else:
        if args.certs is not None and not args.router:
            print("lola launch: --certs needs --router ENDPOINT", file=sys.stderr)
            return 2
        if args.viewer is not None:  # the simulator's process opens a window
            os.environ["MUJOCO_GL"] = "glfw"
        try:
            code, where, failure = _run_group(args, scenario, record, config, plant, line)
        finally:
            line.close()
        if code != 0:
            # the run went on to its end (a replaced recorder): the report, then why
            if where is not None:
                _print_report(args, build_report(record), record, where)
            print(f"lola launch: {failure}", file=sys.stderr)
            return code
    report = build_report(record)
    if args.mode == "lockstep" and not args.group:
        report["sim_rate"] = sim_rate  # simulated seconds per wall second
    _print_report(args, report, record, where)
    return 0


def _print_report(args: argparse.Namespace, report: dict, record: Path, where: str) -> None:
    from deploy.report.build import format_text

    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_text(report))
        print(f"  recorded    {record} ({where})")


def _run_group(
    args: argparse.Namespace, scenario, record: Path, config, plant, line: ProgressLine
) -> tuple[int, str | None, str]:
    """The process group: (exit status, a note on the run or None if it did not go on to its end,
    the failure message)."""
    name = f"{scenario.name} {args.mode}"

    realtime = args.mode == "realtime"  # lockstep on the bus: no deadlines, the speed instead

    def on_progress(p, duration: float, steps_planned: int) -> None:
        misses = p.misses if realtime else None
        line.show(run_text(name, p.t, duration, p.steps_walked, steps_planned, p.wall, misses))

    r = run_group(
        args.scenario,
        scenario,
        record,
        config,
        plant,
        mode=args.mode,
        duration=args.duration,
        ssta=not args.no_ssta,
        router=args.router,
        certs=args.certs,
        viewer=args.viewer,
        on_progress=on_progress if line.enabled else None,
        foxglove=args.foxglove,
    )
    return r.code, r.where, r.failure


@dataclass(frozen=True)
class GroupRun:
    """What ``run_group`` gives back: the exit status, a note on the run (None when it did not
    go on to its end), the launcher's failure message ('' when none), whether Ctrl-C or SIGTERM
    stopped it."""

    code: int
    where: str | None
    failure: str
    interrupted: bool


def run_group(
    scenario_arg: str,
    scenario,
    record: Path,
    config,
    plant,
    *,
    mode: str = "realtime",
    duration: float | None = None,
    ssta: bool = True,
    router: list[str] | None = None,
    certs: Path | None = None,
    viewer: float | None = None,
    on_progress: Callable[[GroupProgress, float, int], None] | None = None,
    foxglove: int | None = None,
) -> GroupRun:
    """Run ``scenario`` (loaded from ``scenario_arg``, a file or built-in name the group's
    processes load again) in the process group, as ``lola launch`` does, into ``record``.

    ``duration`` None: the scenario's, else the walk as the SSTA plans it around what perception
    sees at the start, plus 2 s. ``lola campaign --mode realtime`` runs its scenes with it.
    ``viewer``: the simulator's process opens MuJoCo's viewer at this rate (Hz); ``on_progress``
    gets the group's progress, the run's length (s) and the steps planned while it runs.
    """
    from deploy.launch import Launcher, LaunchOptions
    from deploy.machine import machine_name
    from perception_stub.timeline import Timeline
    from planner.service import StepPlanner
    from rt_core.walking.step_sequence import walk_command_from_spec

    planner = StepPlanner(walk_command_from_spec(scenario.walk), ssta=ssta, config=config.planner)
    # size the run for the walk as SSTA will plan it around what perception sees at the start
    planner.set_obstacles(
        {o.id: list(o.ssvs) for o in Timeline.from_scenario(scenario).snapshot(0.0).obstacles}
    )
    seq = planner.sequence
    if duration is None:
        duration = scenario.duration
    if duration is None:
        duration = seq[-1].t_end + 2.0
    steps_planned = sum(1 for s in seq.steps if s.swing is not None)
    launcher = Launcher(
        LaunchOptions(
            scenario=scenario_arg,
            scenario_name=scenario.name,
            mode=mode,
            duration=duration,
            record=record,
            rca=config.controller.rca.enabled,  # --no-rca and --set alike
            ssta=ssta,
            steps_planned=steps_planned,
            machine=machine_name(),
            router=list(router or []),
            certs=certs,
            config=config,
            plant=plant.profile,
            plant_seed=plant.seed,
            objects=len(scenario.objects),
            viewer=viewer,
            on_progress=None
            if on_progress is None
            else lambda p: on_progress(p, duration, steps_planned),
            foxglove=foxglove,
        )
    )
    t0 = time.monotonic()
    code = launcher.run()
    note = "interrupted, " if launcher.interrupted else ""
    where = f"{note}process group, {time.monotonic() - t0:.1f} s wall time"
    if len(launcher.segments) > 1:
        where += f", {len(launcher.segments)} recording segments"
    if code != 0:
        failure = launcher.failure or "failed"
        return GroupRun(code, where if launcher.completed else None, failure, launcher.interrupted)
    return GroupRun(0, where, "", launcher.interrupted)
