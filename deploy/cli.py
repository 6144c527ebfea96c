"""The ``lola`` command line: one entry point for launching, reports, obstacles, the model, benches.

Each subcommand lives in its own module and is imported only when used, so that ``lola model``
does not pay for zenoh or MuJoCo. ``lola bench NAME`` runs ``deploy/bench/NAME.py``'s ``main``.
``lola --version`` prints the installed distribution's version. Errors go to stderr; a missing
optional package (``deploy.extras``) ends a command with the one line that names its extra and
exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import pkgutil
import sys
from collections.abc import Callable, Sequence

import deploy.bench
from deploy import extras

#: subcommand -> (module, help); the module has ``add_arguments(parser)`` and ``run(args) -> int``
COMMANDS: dict[str, tuple[str, str]] = {
    "launch": (
        "deploy.launch_cmd",
        "start the process group on a scenario, record it and print its report",
    ),
    "report": ("deploy.report.cmd", "timing/jitter and outcome report of a recorded run"),
    "obstacle": (
        "deploy.obstacle_cmd",
        "add, remove, clear or list obstacles on a running group's bus",
    ),
    "model": ("deploy.model_cmd", "summary of the robot model and its SSV collision model"),
    "config": (
        "deploy.config_cmd",
        "the effective configuration of a run: defaults, a scenario's [params], the flags",
    ),
    "soak": (
        "deploy.soak.cmd",
        "the long realtime run: walk for minutes while "
        "obstacles come and go; misses, memory growth, outcome",
    ),
    "fuzz": (
        "deploy.fuzz.run",
        "feed every decoder generated bad input; count accepted, rejected and crashes per channel",
    ),
    "campaign": (
        "deploy.campaign.cmd",
        "draw seeded scenes, run them in lockstep in parallel (or in the realtime group) "
        "and count how each ended; compare two campaigns",
    ),
    "fault-campaign": (
        "deploy.fault_campaign",
        "pause the controller for 20-120 ms at seeded instants of a walk, in lockstep; "
        "falls and landing errors per gap length",
    ),
    "crowd": (
        "deploy.crowd",
        "write a crowded test world: a straight walk among hundreds to thousands of objects",
    ),
    "certs": (
        "deploy.certs",
        "make a CA and per-role TLS certificates for a "
        "multi-host group (mutual TLS, access control)",
    ),
}


def bench_names() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(deploy.bench.__path__))


def _available(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lola", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"lola {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        if not _available(module):
            continue
        p = sub.add_parser(name, help=help_text)
        importlib.import_module(module).add_arguments(p)
        p.set_defaults(_run=importlib.import_module(module).run)
    bench = sub.add_parser("bench", help="micro-benchmarks: " + ", ".join(bench_names()))
    bench.add_argument("name", choices=bench_names())
    bench.add_argument(
        "args", nargs=argparse.REMAINDER, help="the benchmark's own options (try --help)"
    )
    bench.set_defaults(_run=_run_bench)
    return parser


def version() -> str:
    """The version of the installed distribution (its metadata), or where it runs from."""
    from importlib import metadata

    try:
        return metadata.version(extras.DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "(not installed: no package metadata)"


def _run_bench(args: argparse.Namespace) -> int:
    main: Callable[[Sequence[str]], int] = importlib.import_module(f"deploy.bench.{args.name}").main
    return main(args.args)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except ModuleNotFoundError as exc:
        module = extras.extra_of(exc)
        if module is None:
            raise
        print(f"lola {args.command}: {extras.text(module, 'this')}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
