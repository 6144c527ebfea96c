"""``lola report RUN.mcap [--json] [--out DIR]``: the timing/jitter and outcome report of a run.

Exit status (docs/contracts.md): 0 the run succeeded (the report's ``success``), 1 it did not, 2
the file is no usable recording of a lola run (not a file, empty, not MCAP, its header cut, no
run metadata, no controller cycles, unreadable): one line on stderr and no report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from deploy import extras

#: exit status: the run succeeded, failed, or the input is not a usable recording
EXIT_SUCCESS, EXIT_FAILED, EXIT_UNUSABLE = 0, 1, 2


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", type=Path, help="the run's MCAP file")
    p.add_argument(
        "--json", action="store_true", help="print the report as JSON (schema lola.report/1)"
    )
    p.add_argument("--out", type=Path, default=None, help="also write PNG plots to this directory")


def run(args: argparse.Namespace) -> int:
    from deploy.report.build import (
        UnusableRecording,
        check_file,
        check_run,
        format_text,
        load_run,
        report_of,
    )

    path = args.recording
    if args.out is not None and (problem := extras.missing("matplotlib", "--out (the plots)")):
        print(f"lola report: {problem}", file=sys.stderr)
        return EXIT_UNUSABLE
    try:
        check_file(path)
        data = load_run(path)
        check_run(data, path)
        report = report_of(data, path)
    except UnusableRecording as exc:
        print(f"lola report: {path}: {exc}", file=sys.stderr)
        return EXIT_UNUSABLE
    except Exception as exc:  # a damaged file: say what failed, never a traceback
        detail = " ".join(str(exc).split())[:300]
        print(
            f"lola report: {path}: cannot be read: {type(exc).__name__}: {detail}", file=sys.stderr
        )
        return EXIT_UNUSABLE
    print(json.dumps(report, indent=2) if args.json else format_text(report))
    if args.out is not None:
        from deploy.report.plots import write_plots

        files = write_plots(path, args.out)
        if not args.json:
            print("  plots       " + ", ".join(str(f) for f in files))
    return EXIT_SUCCESS if report["success"] else EXIT_FAILED
