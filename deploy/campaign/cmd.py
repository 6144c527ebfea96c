"""``lola campaign [--n N] [--seed S] [--plant P] [--plant-seed-base K] [--no-rca] [--jobs J]
[--json] [--out DIR] [--kinds static,late,turning,moving] [--cluster ADDRESS] [--com-height M]
[--set KEY=VALUE ...] [--mode lockstep|realtime]``; ``lola campaign compare A.json B.json``.

Draws N scenes (scene i from seed S + i, docs/campaign.md), runs each in lockstep in a pool of J
worker processes (or, with ``--cluster``, on a Dask distributed scheduler), classifies it, and
prints the campaign's summary (text, or ``lola.campaign/1`` JSON). ``--mode realtime`` runs the
same scene files one at a time in the realtime process group, as ``lola launch FILE`` does
(``--jobs`` other than 1 and ``--cluster`` are refused: the group needs the machine).
``--com-height`` and ``--set`` change the configuration as on ``lola launch``
(``deploy.config_cmd``): every scene runs with them and every written scene file carries them in
its ``[params]`` table. ``--out`` (default ``runs/campaign-<S>/``) gets ``campaign.json``, every
failed scene's scenario file and recording, and the plots. Exit 0 when every scene ran, 1 when
one ended in an exception or its group failed (class ``error``), 2 for bad arguments.
``compare``: ``deploy.campaign.compare``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from deploy.progress import add_progress_flag, wanted

MAX_SCENES = 100_000


def add_arguments(p: argparse.ArgumentParser) -> None:
    from deploy.campaign import KINDS

    p.add_argument("--n", type=int, default=40, help="number of scenes (default 40)")
    p.add_argument(
        "--seed", type=int, default=0, help="campaign seed S: scene i uses seed S + i (default 0)"
    )
    p.add_argument(
        "--plant",
        default="realistic",
        help="simulated plant profile (default realistic, as lola launch; ideal: nominal)",
    )
    p.add_argument(
        "--plant-seed-base",
        type=int,
        default=0,
        metavar="K",
        help="scene i's plant is drawn from seed K + i (default 0)",
    )
    p.add_argument(
        "--no-rca", action="store_true", help="switch the reactive collision avoidance off"
    )
    p.add_argument(
        "--jobs", type=int, default=None, help="worker processes (default: the machine's cores)"
    )
    p.add_argument("--json", action="store_true", help="print the lola.campaign/1 JSON")
    add_progress_flag(p)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="directory for the JSON, failed scenes and plots (default runs/campaign-<seed>/)",
    )
    p.add_argument(
        "--kinds",
        default=",".join(KINDS),
        help=f"comma-separated scene kinds to draw from (default {','.join(KINDS)})",
    )
    p.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="run the scenes on this Dask distributed scheduler (e.g. tcp://host:8786) instead "
        "of local worker processes (the optional extra 'cluster')",
    )
    p.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="lockstep (default): deterministic, in parallel; realtime: each scene in the process "
        "group on the wall clock, one at a time (as lola launch FILE)",
    )
    from deploy.config_cmd import add_config_flags

    add_config_flags(p)
    sub = p.add_subparsers(dest="campaign_command", metavar="[compare]", required=False)
    from deploy.campaign import compare

    compare.add_arguments(
        sub.add_parser("compare", help="compare two campaign JSONs scene by scene (outcomes)")
    )


def _fail(msg: str) -> int:
    print(f"lola campaign: {msg}", file=sys.stderr)
    return 2


def configuration(args: argparse.Namespace) -> tuple[dict[str, Any], Any, bool]:
    """(the overrides as a partial document: every scene's ``[params]``, the scenes' configuration
    as a run resolves it, whether RCA runs); ValueError naming every problem of the flags.

    ``--no-rca`` stays a flag (of the run and of the replay command), not a parameter, as on
    ``lola launch``; ``--set controller.rca.enabled=false`` is the same as ``--no-rca``. The
    generator's scenes have no ``[params]`` of their own, so one configuration holds for all.
    """
    from deploy.config_cmd import overrides_of
    from rt_core.config import ConfigError, load_config

    errors: list[str] = []
    good: list[str] = []
    for item in args.set_params:  # each --set alone first: every bad one is named
        try:
            overrides_of(argparse.Namespace(set_params=[item]))
        except ValueError as exc:
            errors.append(str(exc))
        else:
            good.append(item)
    flags = argparse.Namespace(set_params=good, com_height=args.com_height)
    try:
        params = overrides_of(flags)
        cfg = load_config(None, params, source="--set/--com-height")
    except ConfigError as exc:
        errors += [f"--set/--com-height: {e}" for e in exc.errors]
    except ValueError as exc:
        errors.append(str(exc))
    if errors:
        raise ValueError("\n".join(errors))
    rca = cfg.controller.rca.enabled and not args.no_rca
    if rca != cfg.controller.rca.enabled:  # as RunOptions.resolved_config applies it
        cfg = cfg.with_changes({"controller": {"rca": {"enabled": rca}}})
    return params, cfg, rca


def run(args: argparse.Namespace) -> int:
    from deploy.campaign import plant as plant_mod
    from deploy.campaign import plots, summary
    from deploy.campaign.progress import Progress
    from deploy.campaign.run import REALTIME, campaign_tasks, default_jobs, run_tasks
    from deploy.campaign.scenes import GENERATOR, SceneError, parse_kinds

    if getattr(args, "campaign_command", None) == "compare":
        from deploy.campaign import compare

        return compare.run(args)
    if not 1 <= args.n <= MAX_SCENES:
        return _fail(f"--n must be in 1..{MAX_SCENES}, got {args.n}")
    if args.seed < 0 or args.plant_seed_base < 0:
        return _fail("--seed and --plant-seed-base must be >= 0")
    realtime = args.mode == REALTIME
    if realtime and args.cluster is not None:
        return _fail(
            "--mode realtime runs its scenes on this machine, one at a time (the process group "
            "needs the whole machine): it takes no --cluster"
        )
    if realtime and args.jobs not in (None, 1):
        return _fail(
            f"--mode realtime runs one scene at a time (the process group needs the whole "
            f"machine): --jobs must be 1, got {args.jobs}"
        )
    jobs = 1 if realtime else default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        return _fail(f"--jobs must be >= 1, got {jobs}")
    jobs = min(jobs, args.n)
    if args.cluster is not None:
        from deploy.campaign import cluster

        if args.jobs is not None:
            return _fail("--jobs is for local worker processes; a --cluster has its own workers")
        if not cluster.available():
            return _fail(cluster.MISSING)
    try:
        kinds = parse_kinds(args.kinds)
    except SceneError as exc:
        return _fail(f"--kinds: {exc}")
    try:
        plant_mod.check(args.plant)
    except plant_mod.PlantError as exc:
        return _fail(str(exc))
    try:
        params, config, rca = configuration(args)
    except ValueError as exc:
        for line in str(exc).splitlines():
            _fail(line)
        return 2
    out = args.out if args.out is not None else Path("runs") / f"campaign-{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    tasks = campaign_tasks(
        args.n, args.seed, kinds, args.plant, args.plant_seed_base, rca, out, params, args.mode
    )
    progress = Progress(args.n, enabled=wanted(args))
    t0 = time.monotonic()
    engine = "pool"
    try:
        if args.cluster is not None:
            records, jobs = cluster.run_tasks_on(
                args.cluster, tasks, on_result=lambda r: progress.update(r["outcome"])
            )
            engine = f"dask {args.cluster}"
        elif realtime:
            from deploy.campaign.run import run_tasks_in_turn

            records = run_tasks_in_turn(tasks, on_result=lambda r: progress.update(r["outcome"]))
            engine = "group"
        else:
            records = run_tasks(tasks, jobs, on_result=lambda r: progress.update(r["outcome"]))
    finally:
        progress.close()
    result = summary.build(
        records,
        seed=args.seed,
        kinds=kinds,
        plant=args.plant,
        plant_seed_base=args.plant_seed_base,
        rca=rca,
        config={"digest": config.digest(), "changes": config.changes()},
        jobs=jobs,
        engine=engine,
        out=str(out),
        wall_time_s=time.monotonic() - t0,
        generator=GENERATOR,
        mode=args.mode,
    )
    (out / "campaign.json").write_text(json.dumps(result, indent=2) + "\n")
    if plots.available():
        plots.write(result, out)
    else:
        print(plots.MISSING, file=sys.stderr)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(summary.format_text(result))
    return 1 if result["outcomes"]["error"] else 0
