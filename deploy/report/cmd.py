"""``lola report RUN.mcap [--json] [--out DIR]``: the timing/jitter and outcome report of a run."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from deploy import extras


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", type=Path, help="the run's MCAP file")
    p.add_argument(
        "--json", action="store_true", help="print the report as JSON (schema lola.report/1)"
    )
    p.add_argument("--out", type=Path, default=None, help="also write PNG plots to this directory")


def run(args: argparse.Namespace) -> int:
    from deploy.report.build import build_report, format_text

    if not args.recording.is_file():
        print(f"lola report: {args.recording}: no such recording", file=sys.stderr)
        return 2
    if args.out is not None and (problem := extras.missing("matplotlib", "--out (the plots)")):
        print(f"lola report: {problem}", file=sys.stderr)
        return 2
    try:
        report = build_report(args.recording)
    except Exception as exc:  # a damaged file: say what failed, never a traceback
        print(
            f"lola report: {args.recording}: cannot be read: {type(exc).__name__}: {exc}",
            file=sys.stderr,
        )
        return 1
    print(json.dumps(report, indent=2) if args.json else format_text(report))
    if args.out is not None:
        from deploy.report.plots import write_plots

        files = write_plots(args.recording, args.out)
        if not args.json:
            print("  plots       " + ", ".join(str(f) for f in files))
    return 0
