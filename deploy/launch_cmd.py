"""``lola launch [SCENARIO] [--mode realtime|lockstep] [--duration S] [--record RUN.mcap] [--no-rca] [--no-ssta]``.

Runs a scenario, records it, prints its report and exits 0 when the run completed and every part
ended cleanly (the report's ``success`` is printed, not the exit status: a robot that fell still
ran correctly). SCENARIO is a scenario file or a built-in name (flat, exp1, exp2, soak; default flat).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default="flat", help="scenario file or built-in name (flat, exp1, exp2, soak)")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime",
                   help="realtime: the process group on the wall clock; lockstep: deterministic, one process")
    p.add_argument("--duration", type=float, default=None, help="run length in s (default: the walk plus 2 s)")
    p.add_argument("--record", type=Path, default=None, help="MCAP file to write (default: runs/<scenario>-<time>.mcap)")
    p.add_argument("--no-rca", action="store_true", help="switch the reactive collision avoidance off")
    p.add_argument("--no-ssta", action="store_true", help="switch the step sequence trajectory adaption off")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--viewer", action="store_true", help="open MuJoCo's viewer (needs a display)")
    p.add_argument("--video", type=Path, default=None, help="render the run offscreen to this MP4 file")
    p.add_argument("--group", action="store_true",
                   help="lockstep mode: run the process group (as in realtime mode) instead of one process")


def run(args: argparse.Namespace) -> int:
    from rt_core.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except (ScenarioError, FileNotFoundError) as exc:
        print(f"lola launch: {exc}", file=sys.stderr)
        return 2
    if args.duration is not None and not (0.0 < args.duration < 1e6):
        print(f"lola launch: --duration must be a positive number of seconds, got {args.duration}", file=sys.stderr)
        return 2
    if args.viewer:
        print("lola launch: --viewer needs a display, and this version has no interactive viewer; "
              "use --video OUT.mp4 (offscreen)", file=sys.stderr)
        return 2
    if args.video is not None and not (args.mode == "lockstep" and not args.group):
        print("lola launch: --video renders inside the one-process lockstep run: add --mode lockstep", file=sys.stderr)
        return 2
    record = args.record or Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    record.parent.mkdir(parents=True, exist_ok=True)

    from deploy.report import build_report, format_text

    if args.mode == "lockstep" and not args.group:
        if args.video is not None:  # MuJoCo picks its GL backend when it is imported
            os.environ.setdefault("MUJOCO_GL", "egl")
        from deploy.lockstep import LockstepRun, RunOptions

        opts = RunOptions(scenario, duration=args.duration, record=record, rca=not args.no_rca, ssta=not args.no_ssta,
                          video=args.video)
        summary = LockstepRun(opts).run()
        where = f"{summary.cycles} cycles in {summary.wall_time:.1f} s wall time, one process"
    else:
        code, where = _run_group(args, scenario, record)
        if code != 0:
            return code
    report = build_report(record)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_text(report))
        print(f"  recorded    {record} ({where})")
    return 0


def _run_group(args: argparse.Namespace, scenario, record: Path) -> tuple[int, str]:
    """The process group; returns (exit status, a note) and prints what failed."""
    from deploy.launch import LaunchOptions, Launcher
    from deploy.machine import machine_name
    from planner.service import StepPlanner, walk_command_from_spec

    from perception_stub.timeline import Timeline

    planner = StepPlanner(walk_command_from_spec(scenario.walk), ssta=not args.no_ssta)
    # size the run for the walk as SSTA will plan it around what perception sees at the start
    planner.set_obstacles({o.id: list(o.ssvs) for o in Timeline.from_scenario(scenario).snapshot(0.0).obstacles})
    seq = planner.sequence
    duration = args.duration if args.duration is not None else seq[-1].t_end + 2.0
    launcher = Launcher(LaunchOptions(
        scenario=args.scenario, scenario_name=scenario.name, mode=args.mode, duration=duration, record=record,
        rca=not args.no_rca, ssta=not args.no_ssta,
        steps_planned=sum(1 for s in seq.steps if s.swing is not None), machine=machine_name()))
    t0 = time.monotonic()
    code = launcher.run()
    if code != 0:
        print(f"lola launch: {launcher.failure}", file=sys.stderr)
        return code, ""
    note = "interrupted, " if launcher.interrupted else ""
    return 0, f"{note}process group, {time.monotonic() - t0:.1f} s wall time"
