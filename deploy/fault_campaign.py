"""``lola fault-campaign [SCENARIO] [--gaps 20,40,80,120] [--instants 50] [--fast 5] [--seed S]
[--tail S] [--plant P] [--plant-seed K] [--jobs J] [--json] [--out FILE] [--set KEY=VALUE ...]``.

Controller stalls in lockstep: for each gap length (ms) and each instant, the scenario (default
exp1) in which the controller skips round(gap / period) cycles from that instant while the
simulation steps on (``deploy.lockstep.RunOptions.pauses``: the servos play the last command,
``simhost.servo_command``), up to ``--tail`` s after the gap (a fall or a landing the gap hurt
shows within the next steps). Deterministic: the same arguments give the same table.

Instants: ``--instants`` N drawn with ``random.Random(S)``, one uniformly in each of N equal
slices of the walk (first lift-off to last touchdown, as the walk is planned at t = 0), and
``--fast`` M at the middles of M equal slices of 0.2-0.02 s before the planned touchdown of the
walk's fastest descending swing (exp1: the step over the box, 1.6 m/s), where a gap hurts most.

How: one lockstep run of the walk without a gap (the reference) forks itself at each instant,
one child per gap length (``os.fork``: the child goes on from the very state the run had, so it
is the run that pauses there, bit for bit, without running the walk up to the instant again);
at most ``--jobs`` children at a time, in one spawned worker with single-threaded BLAS.

Per gap length: runs, falls, runs with robot-obstacle contacts, planned touchdowns not made,
and the landing error (the touchdown's distance from the planned foothold) of the step the gap
hit (the first swing planned to touch down at or after the gap's start) and the largest of the
steps touching down from the gap's start to the run's end: median / p95 / max; the same for the
fast-descent instants alone; against the walk without a gap. Exit 0 when no run fell, 1
otherwise, 2 for bad arguments. docs/reliability.md, "Command loss".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA = "lola.fault_campaign/1"
FAST_WINDOW = 0.2  # s before the fastest swing's touchdown over which --fast instants are spread
FAST_END = 0.02  # s before that touchdown: the last one
TOUCHDOWN_WINDOW = (-0.3, 0.5)  # s around a planned touchdown (deploy.report.build's)


@dataclass(frozen=True)
class Spec:
    """What the driver needs (picklable)."""

    scenario: str
    params: dict[str, Any] = field(hash=False)
    plant: str
    plant_seed: int
    instants: tuple[tuple[float, str], ...]
    gaps_ms: tuple[float, ...]
    tail: float
    jobs: int
    progress: bool = False


def _options(spec: Spec, pauses=()):
    from deploy.lockstep import RunOptions
    from rt_core.config import load_config
    from rt_core.world.scenario import load_scenario

    scenario = load_scenario(spec.scenario)
    return RunOptions(
        scenario,
        config=load_config(scenario.params, spec.params, source=scenario.name),
        plant=spec.plant,
        plant_seed=spec.plant_seed,
        pauses=tuple(pauses),
    )


def _collect_plans(run) -> dict[int, Any]:
    """Plan index -> the plan the run's controller got last for it (revisions replace)."""
    plans: dict[int, Any] = {}
    push, replace = run.queue.push, run.queue.replace_last

    def pushed(p) -> None:
        plans[p.index] = p
        push(p)

    def replaced(p) -> None:
        plans[p.index] = p
        replace(p)

    run.queue.push, run.queue.replace_last = pushed, replaced
    return plans


def landing_errors(plans: dict[int, Any], truth, t_from: float = -math.inf) -> dict[int, float]:
    """Plan index -> landing error (m) of each swing planned to touch down at or after
    ``t_from``: the nearest true touchdown of that foot within TOUCHDOWN_WINDOW of the planned
    one, before any fall, to the planned foothold."""
    fall_t = truth.fall_time if truth.fell else math.inf
    out: dict[int, float] = {}
    for i, p in sorted(plans.items()):
        if p.swing is None or p.t_touchdown < t_from - 1e-9:
            continue
        target = np.asarray(p.feet_end[p.swing][:2], dtype=float)
        errs = [
            float(np.linalg.norm(np.asarray(td.position[:2]) - target))
            for td in truth.touchdowns
            if td.side == p.swing
            and td.t_contact < fall_t
            and TOUCHDOWN_WINDOW[0] <= td.t_contact - p.t_touchdown <= TOUCHDOWN_WINDOW[1]
        ]
        if errs:
            out[i] = min(errs)
    return out


def _record(run, summary, plans, t: float | None, gap_ms: float, kind: str, contacts0: int):
    truth = run.host.truth
    t_end = summary.cycles * run.dt
    t_from = -math.inf if t is None else t
    errors = landing_errors(plans, truth, t_from)
    due = [  # swings planned to touch down within the run, with their window over
        i
        for i, p in plans.items()
        if p.swing is not None and t_from - 1e-9 <= p.t_touchdown <= t_end - TOUCHDOWN_WINDOW[1]
    ]
    hit = min((i for i, p in plans.items() if p.swing is not None and p.t_touchdown >= t_from))
    return {
        "t": t,
        "gap_ms": gap_ms,
        "kind": kind,
        "t_end": t_end,
        "fell": bool(truth.fell),
        "fall_t": float(truth.fall_time) if truth.fell else None,
        "contacts": int(truth.events["robot_obstacle"]) - contacts0,
        "missed": sum(1 for i in due if i not in errors),
        "hit_step": hit,
        "hit_error_m": errors.get(hit),
        "landing_errors_m": {str(i): e for i, e in sorted(errors.items())},
        "max_error_m": max(errors.values()) if errors else None,
        "paused_cycles": summary.paused_cycles,
        "horizon_resyncs": run.controller.horizon_resyncs,
    }


def drive(spec: Spec) -> dict[str, Any]:
    """The reference run, forked into one child per instant and gap length; the records."""
    from deploy.lockstep import LockstepRun

    run = LockstepRun(_options(spec))
    plans = _collect_plans(run)
    dt = run.dt
    at: dict[int, list[tuple[float, str]]] = {}
    for t, kind in spec.instants:
        at.setdefault(int(math.ceil(t / dt - 1e-9)), []).append((t, kind))
    tmp = tempfile.mkdtemp(prefix="lola-faults-")
    children: dict[int, tuple[str, dict]] = {}  # pid -> (result file, task)
    results: list[dict] = []
    me = {"child": None}
    total = len(spec.instants) * len(spec.gaps_ms)

    def reap(block: bool) -> None:
        """Collect finished children: one (waiting for it) or all that finished (not waiting)."""
        while children:
            pid, _status = os.waitpid(-1, 0 if block else os.WNOHANG)
            if pid == 0:
                return
            path, task = children.pop(pid)
            try:
                results.append(json.loads(Path(path).read_text()))
            except (OSError, ValueError) as exc:
                results.append({**task, "error": f"the run ended without a record: {exc}"})
            if spec.progress:
                done = f"{len(results)}/{total}"
                print(f"lola fault-campaign: {done} runs done", file=sys.stderr, flush=True)
            if block:
                return

    def on_cycle(k: int) -> None:
        for t, kind in at.get(k, ()):
            for gap in spec.gaps_ms:
                while len(children) >= max(1, spec.jobs):
                    reap(block=True)
                path = os.path.join(tmp, f"{k}-{gap:g}-{kind}.json")
                task = {"t": t, "gap_ms": gap, "kind": kind}
                pid = os.fork()
                if pid == 0:  # the child: this run, paused from here
                    n = int(round(gap * 1e-3 / dt))
                    run.paused = frozenset(range(k, k + n))
                    run.end_cycle = k + n + int(round(spec.tail / dt))
                    run.on_cycle = None
                    children.clear()
                    me["child"] = (path, task, int(run.host.truth.events["robot_obstacle"]))
                    return
                children[pid] = (path, task)
        reap(block=False)

    run.on_cycle = on_cycle
    try:
        summary = run.run()
        if me["child"] is not None:
            path, task, contacts0 = me["child"]
            rec = _record(run, summary, plans, task["t"], task["gap_ms"], task["kind"], contacts0)
            Path(path).write_text(json.dumps(rec))
    except BaseException as exc:
        if me["child"] is None:
            raise
        path, task, _ = me["child"]
        Path(path).write_text(json.dumps({**task, "error": f"{type(exc).__name__}: {exc}"}))
    if me["child"] is not None:  # a child never returns into the worker that spawned the driver
        os._exit(0)
    reference = _record(run, summary, plans, None, 0.0, "reference", 0)
    reference["steps_planned"] = sum(1 for p in plans.values() if p.swing is not None)
    while children:
        reap(block=True)
    order = {
        (t, g, kind): i
        for i, (g, (t, kind)) in enumerate((g, x) for x in spec.instants for g in spec.gaps_ms)
    }
    results.sort(key=lambda r: order.get((r["t"], r["gap_ms"], r["kind"]), 0))
    return {"reference": reference, "runs": results}


def instants(
    span: tuple[float, float], n: int, seed: int, fast: tuple[float, float] | None, m: int
) -> list[tuple[float, str]]:
    """N seeded instants, one in each of N equal slices of ``span``, then the middles of M equal
    slices of ``fast``; each rounded to the control grid (2 ms)."""
    rng = random.Random(seed)
    a, b = span
    out = [(a + (b - a) * (i + rng.random()) / n, "drawn") for i in range(n)]
    if fast is not None and m > 0:
        f0, f1 = fast
        out += [(f0 + (f1 - f0) * (i + 0.5) / m, "fast") for i in range(m)]
    return [(round(round(t / 0.002) * 0.002, 3), kind) for t, kind in out]


def walk_span(scenario_name: str, params: dict[str, Any]) -> tuple[tuple[float, float], Any]:
    """(first lift-off, last touchdown) of the walk as planned at t = 0, and the fastest
    descending swing's (touchdown, peak descent m/s), from the planner's plans."""
    from deploy.lockstep import RunOptions
    from perception_stub.timeline import Timeline
    from planner.service import StepPlanner
    from rt_core.config import load_config
    from rt_core.controller.plan_reference import peak_swing_descent
    from rt_core.walking.pattern import CoMState
    from rt_core.walking.step_sequence import walk_command_from_spec
    from rt_core.world.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    cfg = RunOptions(scenario, config=load_config(scenario.params, params)).resolved_config()
    planner = StepPlanner(walk_command_from_spec(scenario.walk), config=cfg.planner)
    snap = Timeline.from_scenario(scenario).snapshot(0.0)
    planner.set_obstacles({o.id: list(o.ssvs) for o in snap.obstacles})
    plans, state = [], None
    for i in range(planner.n_plans):
        plan = planner.plan(i, state).plan
        plans.append(plan)
        state = CoMState.of_plan_end(plan)
    swings = [p for p in plans if p.swing is not None]
    if not swings:
        raise ValueError(f"scenario {scenario_name!r} has no steps")
    fastest = max(swings, key=peak_swing_descent)
    span = (swings[0].t_liftoff, swings[-1].t_touchdown)
    return span, (fastest.t_touchdown, peak_swing_descent(fastest))


def _stats(values: list[float]) -> dict[str, float] | None:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if not v.size:
        return None
    return {"p50": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def summarize(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per gap length, and one for its fast-descent instants alone."""
    rows = []
    for gap in sorted({r["gap_ms"] for r in records}):
        for kind in ("all", "fast"):
            rs = [r for r in records if r["gap_ms"] == gap and (kind == "all" or r["kind"] == kind)]
            if not rs:
                continue
            rows.append(
                {
                    "gap_ms": gap,
                    "instants": kind,
                    "runs": len(rs),
                    "errors": sum(1 for r in rs if "error" in r),
                    "falls": sum(1 for r in rs if r.get("fell")),
                    "fall_instants": [r["t"] for r in rs if r.get("fell")],
                    "with_contacts": sum(1 for r in rs if r.get("contacts", 0) > 0),
                    "missed_touchdowns": sum(r.get("missed", 0) for r in rs),
                    "hit_step_error_m": _stats([r.get("hit_error_m") for r in rs]),
                    "max_error_m": _stats([r.get("max_error_m") for r in rs]),
                }
            )
    return rows


def _mm(s: dict[str, float] | None) -> str:
    if s is None:
        return f"{'-':>17}"
    return f"{1e3 * s['p50']:5.1f} {1e3 * s['p95']:5.1f} {1e3 * s['max']:5.1f}"


def table(result: dict[str, Any]) -> str:
    ref = result["reference"]
    fs = result["fastest_swing"]
    lines = [
        f"fault campaign {result['scenario']}, plant {result['plant']} seed "
        f"{result['plant_seed']}: {result['instants']} instants drawn (seed {result['seed']}) "
        f"and {result['fast']} in the fastest descent (touchdown {fs['t']:.3f} s, "
        f"{fs['descent_m_s']:.2f} m/s); each run to {result['tail']:g} s after its gap",
        f"without a gap: fell {'yes' if ref['fell'] else 'no'}, landing error max "
        f"{1e3 * (ref['max_error_m'] or 0.0):.1f} mm over {len(ref['landing_errors_m'])} steps",
        "",
        "  gap  instants  runs  falls  contacts  missed   hit step mm (p50 p95 max)"
        "   from the gap on mm (p50 p95 max)",
    ]
    for r in result["rows"]:
        lines.append(
            f"{r['gap_ms']:5.0f}  {r['instants']:>8}  {r['runs']:4d}  {r['falls']:5d}  "
            f"{r['with_contacts']:8d}  {r['missed_touchdowns']:6d}   {_mm(r['hit_step_error_m'])}"
            f"           {_mm(r['max_error_m'])}"
        )
    falls = [
        (r["gap_ms"], t)
        for r in result["rows"]
        if r["instants"] == "all"
        for t in r["fall_instants"]
    ]
    if falls:
        lines += [
            "",
            "falls (gap ms @ start s): " + ", ".join(f"{g:.0f}@{t:.3f}" for g, t in falls),
        ]
    return "\n".join(lines)


def campaign(
    scenario: str = "exp1",
    gaps_ms: tuple[float, ...] = (20, 40, 80, 120),
    n: int = 50,
    fast: int = 5,
    seed: int = 0,
    plant: str = "realistic",
    plant_seed: int = 0,
    params: dict[str, Any] | None = None,
    jobs: int = 1,
    tail: float = 2.0,
    progress: bool = False,
) -> dict[str, Any]:
    """The campaign's result (``lola.fault_campaign/1``)."""
    from deploy.campaign.run import single_thread_blas

    params = params or {}
    t0 = time.perf_counter()
    span, (t_fast, v_fast) = walk_span(scenario, params)
    pts = instants(span, n, seed, (t_fast - FAST_WINDOW, t_fast - FAST_END), fast)
    spec = Spec(
        scenario, params, plant, plant_seed, tuple(pts), tuple(gaps_ms), tail, jobs, progress
    )
    with single_thread_blas():  # the spawned driver and its children
        with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
            out = pool.submit(drive, spec).result()
    return {
        "schema": SCHEMA,
        "scenario": scenario,
        "plant": plant,
        "plant_seed": plant_seed,
        "seed": seed,
        "instants": n,
        "fast": fast,
        "tail": tail,
        "gaps_ms": list(gaps_ms),
        "params": params,
        "walk_span_s": list(span),
        "fastest_swing": {"t": t_fast, "descent_m_s": v_fast},
        "reference": out["reference"],
        "rows": summarize(out["runs"]),
        "runs": out["runs"],
        "wall_s": time.perf_counter() - t0,
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    from deploy.config_cmd import add_config_flags

    p.add_argument("scenario", nargs="?", default="exp1", help="scenario (default exp1)")
    p.add_argument("--gaps", default="20,40,80,120", help="gap lengths, ms (default 20,40,80,120)")
    p.add_argument("--instants", type=int, default=50, help="drawn instants (default 50)")
    p.add_argument(
        "--fast", type=int, default=5, help="instants in the fastest descent (default 5)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the drawn instants (default 0)")
    p.add_argument(
        "--tail", type=float, default=2.0, help="s each run goes on after its gap (default 2)"
    )
    p.add_argument("--plant", default="realistic", help="plant profile (default realistic)")
    p.add_argument("--plant-seed", type=int, default=0, help="plant seed (default 0)")
    p.add_argument(
        "--jobs", type=int, default=None, help="runs at a time (default: the machine's cores)"
    )
    p.add_argument("--json", action="store_true", help="print the lola.fault_campaign/1 JSON")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON to this file")
    add_config_flags(p)


def run(args: argparse.Namespace) -> int:
    from deploy.campaign.run import default_jobs
    from deploy.config_cmd import overrides_of

    try:
        gaps = tuple(float(g) for g in args.gaps.split(",") if g.strip())
        params = overrides_of(args)
    except ValueError as exc:
        print(f"lola fault-campaign: {exc}", file=sys.stderr)
        return 2
    if not gaps or any(g <= 0 for g in gaps) or min(args.instants, args.fast) < 0 or args.tail < 0:
        print(
            "lola fault-campaign: gaps must be > 0 ms, --instants, --fast and --tail >= 0",
            file=sys.stderr,
        )
        return 2
    jobs = default_jobs() if args.jobs is None else max(1, args.jobs)
    result = campaign(
        args.scenario,
        gaps,
        args.instants,
        args.fast,
        args.seed,
        args.plant,
        args.plant_seed,
        params,
        jobs,
        args.tail,
        progress=True,
    )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1) if args.json else table(result))
    return 0 if not any(r.get("fell") for r in result["runs"]) else 1
