"""``lola soak [--scenario soak] [--duration S] [--warmup S] [--json]``: the long realtime run.

Runs ``lola launch SCENARIO --mode realtime --json`` (default: the built-in ``soak`` scenario,
ten minutes of walking in circles that meet 44 obstacles along the path: stepped over, in one
foot's lane, beside it, appearing late, moving away; ``deploy.soak.course``) and, while it
runs, samples every group process's resident memory (VmRSS of the launcher's children and their
children, such as the controller's bridge) every ``--sample`` seconds. At the end it prints the
run's report figures and, per process, the RSS after ``--warmup`` and at the end, and the
growth; and checks the soak's criteria:

- no fall, no robot-obstacle contact, every step completed;
- deadline misses <= 0.1 % of the cycles;
- memory growth <= 5 MB per process after the warm-up;
- a complete recording.

The summary counts the SSTA's decisions (``ssta_decisions``: entries and obstacles per decision,
swings per strategy), so that a soak whose walk met nothing is seen as such.

It also runs a ``deploy.soak.stall_probe.StallProbe`` off the loop's CPU and reports how many of the
deadline misses fell within stalls of the whole machine (the probe stopped too) and how many
outside them; the criterion is on all misses.

Exit status 0 when every criterion holds, 1 otherwise. Not part of the test suite (it takes the
scenario's length); docs/reliability.md gives its last figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from deploy.launch import loop_cpu
from deploy.machine import machine_name
from deploy.procfs import sample_group
from deploy.progress import add_progress_flag, wanted
from deploy.record.mcap_read import iter_messages
from deploy.soak.stall_probe import MissAttribution, StallProbe, attribute_misses, miss_times
from rt_core import messages as msgs

MAX_GROWTH_MB = 5.0
MAX_MISS_RATE = 0.001


def _attribute(report: dict, stalls: list[tuple[float, float]]) -> MissAttribution | None:
    """The loop's misses against the probe's stalls, from the recording (None if unreadable)."""
    segments = report.get("recording", {}).get("segments") or []
    if not segments:
        return None
    t_cycle, cycle, wake, t0_wall = [], [], [], None
    try:
        for seg in segments:
            for m in iter_messages(seg["path"], [msgs.KEY_TELEMETRY, msgs.KEY_START]):
                d = m.data
                if not isinstance(d, dict):
                    continue
                if m.topic == msgs.KEY_START:
                    t0_wall = t0_wall if t0_wall is not None else d.get("t0_wall")
                else:
                    t_cycle += d["t_cycle"]
                    cycle += d["cycle"]
                    wake += d["wake_latency"]
    except (OSError, KeyError, TypeError, ValueError) as err:
        print(f"lola soak: cannot attribute the misses to stalls ({err})", file=sys.stderr)
        return None
    if t0_wall is None or not t_cycle:
        return None
    return attribute_misses(
        miss_times(t_cycle, cycle, wake), stalls, float(t0_wall), (min(t_cycle), max(t_cycle))
    )


def ssta_counts(entries: list[dict]) -> dict:
    """The report's SSTA entries counted: per decision the entries and the obstacles (each once),
    and the crossing swings per strategy (``over``, ``sideways``)."""
    by: dict[str, int] = {}
    obstacles: dict[str, set] = {}
    swings: dict[str, int] = {}
    for e in entries:
        d = str(e.get("decision"))
        by[d] = by.get(d, 0) + 1
        obstacles.setdefault(d, set()).add(e.get("obstacle"))
        for side in ("left", "right"):
            s = e.get(side)
            if s not in (None, "none"):
                swings[s] = swings.get(s, 0) + 1
    return {
        "entries": len(entries),
        "by_decision": dict(sorted(by.items())),
        "obstacles_by_decision": {d: len(o) for d, o in sorted(obstacles.items())},
        "obstacles": len({e.get("obstacle") for e in entries}),
        "swings_by_strategy": dict(sorted(swings.items())),
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario", default="soak", help="scenario file or built-in name (default soak)"
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="run length in s (default: the scenario's walk plus 2 s)",
    )
    p.add_argument(
        "--warmup", type=float, default=60.0, help="s after which memory growth counts (default 60)"
    )
    p.add_argument("--sample", type=float, default=5.0, help="s between memory samples (default 5)")
    p.add_argument(
        "--record", default=None, help="MCAP file (default: runs/<scenario>-<time>.mcap)"
    )
    p.add_argument(
        "--json", action="store_true", help="print the summary as JSON (schema lola.soak/1)"
    )
    add_progress_flag(p)


def run(args: argparse.Namespace) -> int:
    if not (args.warmup >= 0 and args.sample > 0):
        print(
            f"lola soak: --warmup must be >= 0 and --sample > 0, got {args.warmup:g} and "
            f"{args.sample:g}",
            file=sys.stderr,
        )
        return 2
    cmd = [
        sys.executable,
        "-m",
        "deploy.cli",
        "launch",
        args.scenario,
        "--mode",
        "realtime",
        "--json",
    ]
    if args.duration is not None:
        cmd += ["--duration", str(args.duration)]
    if args.record:
        cmd += ["--record", args.record]
    # the launch's own progress line (steps, misses), straight to this terminal
    progress = wanted(args)
    if progress:
        cmd.append("--progress")
    probe = StallProbe(cpus=set(os.sched_getaffinity(0)) - {loop_cpu()} or None)
    probe.start()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=None if progress else subprocess.PIPE, text=True
    )
    t0 = time.monotonic()
    samples: list[tuple[float, dict[str, float]]] = []
    while proc.poll() is None:
        time.sleep(args.sample)
        samples.append((time.monotonic() - t0, sample_group(proc.pid)))
    out, err = proc.communicate()
    stalls = probe.stop()
    try:
        report = json.loads(out)
    except json.JSONDecodeError:
        sys.stderr.write(err or "")
        print(f"lola soak: the launch printed no report (exit {proc.returncode})", file=sys.stderr)
        return 1
    attribution = _attribute(report, stalls)
    memory = {}
    warm = [s for t, s in samples if t >= args.warmup]
    if warm:
        names = sorted(set().union(*warm))
        for n in names:
            vals = [s[n] for s in warm if n in s]
            memory[n] = {
                "after_warmup_mb": vals[0],
                "end_mb": vals[-1],
                "max_mb": max(vals),
                "growth_mb": vals[-1] - vals[0],
            }
    ctrl = report["controller"]
    cycles = max(1, int(ctrl["cycles"]))
    miss_rate = ctrl["deadline_misses"] / cycles
    w, c = report["walking"], report["collisions"]
    checks = {
        "no fall": not w["fell"],
        "no robot-obstacle contact": c["robot_obstacle_contacts"] == 0,
        "every step completed": w["steps_completed"] >= w["steps_planned"],
        f"deadline misses <= {MAX_MISS_RATE:.1%}": miss_rate <= MAX_MISS_RATE,
        f"memory growth <= {MAX_GROWTH_MB:.0f} MB after warm-up": bool(memory)
        and all(m["growth_mb"] <= MAX_GROWTH_MB for m in memory.values()),
        "complete recording": bool(report.get("recording", {}).get("complete")),
    }
    summary = {
        "schema": "lola.soak/1",
        "machine": machine_name(),
        "launch_exit": proc.returncode,
        "wall_s": time.monotonic() - t0,
        "miss_rate": miss_rate,
        "memory": memory,
        "checks": checks,
        "ssta_decisions": ssta_counts(report.get("ssta") or []),
        "stalls": None
        if attribution is None
        else {
            "seen": attribution.stalls_seen,
            "with_misses": attribution.stalls_with_misses,
            "longest_s": attribution.longest_stall_s,
            "misses_in_stalls": attribution.in_stalls,
            "misses_outside": attribution.outside,
            "miss_rate_outside": attribution.outside / cycles,
        },
        "report": report,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"soak {report.get('scenario')} on {summary['machine']}: {summary['wall_s']:.0f} s "
            "wall, "
            f"launch exit {proc.returncode}"
        )
        print(
            f"  walking     {w['steps_completed']}/{w['steps_planned']} steps, fell: "
            f"{'yes' if w['fell'] else 'no'}, "
            f"touchdown error max {1e3 * w['touchdown_error_m']['max']:.1f} mm"
        )
        print(
            f"  collisions  robot-obstacle {c['robot_obstacle_contacts']}, self "
            f"{c['self_contacts']}, min true clearance "
            f"{1e3 * c['min_true_clearance_m']:.1f} mm"
        )
        sd = summary["ssta_decisions"]
        print(
            f"  SSTA        {sd['obstacles']} obstacles decided on: "
            + ", ".join(f"{d} {n}" for d, n in sd["obstacles_by_decision"].items())
            + "; swings "
            + ", ".join(f"{k} {n}" for k, n in sd["swings_by_strategy"].items())
        )
        print(
            f"  controller  {ctrl['cycles']} cycles, {ctrl['deadline_misses']} deadline misses "
            f"({100 * miss_rate:.3f} %), "
            f"compute p99 {ctrl['compute_us']['p99']:.0f} us, wake p99 "
            f"{ctrl['wake_latency_us']['p99']:.0f} us"
        )
        if attribution is not None:
            a = attribution
            print(
                f"              of them {a.in_stalls} in {a.stalls_with_misses} stalls of the "
                "whole machine "
                f"({a.stalls_seen} seen by the probe, longest {1e3 * a.longest_stall_s:.0f} ms), "
                f"{a.outside} ({100 * a.outside / cycles:.3f} %) outside them"
            )
        print(f"  memory (MB, after {args.warmup:.0f} s warm-up -> end, growth):")
        for n, m in memory.items():
            print(
                f"    {n:<24} {m['after_warmup_mb']:7.1f} -> {m['end_mb']:7.1f}  "
                f"{m['growth_mb']:+6.1f}"
            )
        for name, ok in checks.items():
            print(f"  {'ok  ' if ok else 'FAIL'} {name}")
    return 0 if all(checks.values()) else 1
