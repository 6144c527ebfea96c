"""``lola bench planner [--json] [--repeat N]``: cost of the walking-pattern generator and the SSTA.

Measures, on the 12-step flat walk (0.30 m steps, 1 s step time) planned ``--repeat`` times:
- the time of each ``WalkingPattern.plan_step`` (median, p99, max in ms; budget 20 ms per step;
  the process's first plan is also shown alone: it pays for cold caches),
- the one-off preview-gain computation (DARE + gains) in ms,
- one ``StepPlan.sample(t)`` at random times (median, p99 in us),
- ``to_msg`` + msgpack pack and unpack + ``StepPlan.from_msg`` of one plan (ms), and its size,
and, through ``StepPlanner`` with SSTA on the Exp. 1 walk (8 steps of 0.30 m, the paper's box in
the path, planned ``--ssta-repeat`` times), the time of each ``StepPlanner.plan`` including the
SSTA re-planning done for it (targets: p99 <= 5 ms with one obstacle, <= 20 ms with 100):
- one obstacle: the Exp. 1 box;
- 10 or 100 obstacles in view, on a 12-step walk: the box, a pebble in the right foot's path at
  x = 2.1 m (passed beside), one in both feet's path at x = 2.9 m, and 7 or 97 spheres and capsules
  (seeded) scattered beside the walk (|y| 0.65-2.5 m, up to 0.4 m high);
each set either drifting 2 mm further before every step (every step re-planned: above
``REPLAN_TOLERANCE``; the footholds mostly kept: below ``KEEP_FOOTHOLDS``) or jumping +-15 mm
before every step (new footholds, the step sequence rebuilt, every step: the worst case);
and, on the soak's walk (``rt_core/scenarios/soak.toml``: 600 steps of 0.2 m in circles, 31
obstacles appearing and vanishing beside the path; obstacles as perception reports them at each
step's start, every step re-planned), the time of each ``StepPlanner.plan`` at steps 0-49 and
500-549 and over the whole walk, which the SSTA's horizon keeps alike (``--soak 0`` skips it);
and prints the machine (``deploy.machine``: CPU model, cores, kernel) and its load average before
and after (the figures are wall-clock times: other work on the machine shows in the tails).
Every timing is given as its median (p50), 99th percentile (p99) and maximum, with the count n.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
import time
from collections.abc import Sequence

import msgpack
import numpy as np

from deploy.machine import cpu_model, machine_name
from planner.service import StepPlanner
from rt_core.model.ssv_model import SSV
from rt_core.process_startup import collect_when_idle, freeze_startup_heap
from rt_core.walking.com_preview import preview_gains
from rt_core.walking.pattern import CoMState, PatternParams, WalkingPattern
from rt_core.walking.step_plan import StepPlan
from rt_core.walking.step_sequence import WalkCommand

BUDGET_MS = 20.0
SSTA_TARGET_MS = {
    1: 5.0,
    10: 20.0,
    100: 20.0,
}  # p99 per step (the issue's: <= 5 ms with one, <= 20 ms with up to 100)
SSTA_OBSTACLES = (1, 10, 100)
EXP1_BOX = SSV("line", np.array([[1.20, -0.285, 0.07], [1.20, 0.065, 0.07]]), 0.10)


def _pct(values_s: Sequence[float], scale: float) -> dict[str, float]:
    a = np.asarray(values_s) * scale
    return {
        "p50": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "n": int(a.size),
    }


def obstacles_in_view(n: int, seed: int = 0) -> dict[str, list[SSV]]:
    """The Exp. 1 box and n - 1 more (see the module docstring)."""
    rng = np.random.default_rng(seed)
    obs = {"box": [EXP1_BOX]}
    pebbles = [(2.1, -0.11), (2.9, 0.0)]
    for k in range(n - 1):
        if k < len(pebbles):
            x, y = pebbles[k]
            obs[f"pebble{k}"] = [SSV("point", np.array([[x, y, 0.02]]), 0.02)]
            continue
        x, y = rng.uniform(-0.5, 4.0), rng.choice([-1.0, 1.0]) * rng.uniform(0.65, 2.5)
        r = rng.uniform(0.03, 0.15)
        c = np.array([x, y, rng.uniform(r, 0.4)])
        if k % 2:
            obs[f"o{k}"] = [SSV("point", c[None, :], r)]
        else:
            a = rng.uniform(0, np.pi)
            d = 0.2 * np.array([np.cos(a), np.sin(a), 0.0])
            obs[f"o{k}"] = [SSV("line", np.stack([c - d, c + d]), r)]
    return obs


def run_ssta(n_obstacles: int, repeat: int, mode: str = "drift") -> dict:
    """StepPlanner.plan times on the walk with n obstacles that drift or jump before every step."""
    if mode not in ("drift", "jump"):
        raise ValueError(f"mode: must be 'drift' or 'jump', got {mode!r}")
    base = obstacles_in_view(n_obstacles)
    cmd = WalkCommand(
        8 if n_obstacles == 1 else 12, 0.30, step_time=1.0, ds_fraction=0.2, step_height=0.05
    )
    times: list[float] = []
    replans = plans = 0
    decisions: set[str] = set()
    for _ in range(repeat):
        sp = StepPlanner(cmd)
        state = None
        i = 0
        while i < sp.n_plans:
            d = np.array([0.002 * i if mode == "drift" else 0.015 * (-1) ** i, 0.0, 0.0])
            sp.set_obstacles(
                {k: [SSV(s.kind, s.points + d, s.radius) for s in v] for k, v in base.items()}
            )
            res = sp.plan(i, state)
            state = CoMState.of_plan_end(res.plan)
            times.append(res.plan_time)
            decisions.update(e["decision"] for e in res.plan.ssta)
            i += 1
        replans += sp.replans
        plans += i
    return {
        "obstacles": n_obstacles,
        "mode": mode,
        "plan_ms": _pct(times, 1e3),
        "target_p99_ms": SSTA_TARGET_MS[n_obstacles] if mode == "drift" else BUDGET_MS,
        "replans": replans,
        "plans": plans,
        "decisions": sorted(decisions),
    }


LONG_WALK_RANGES = ((0, 50), (500, 550))


def run_long_walk(scenario: str = "soak") -> dict:
    """StepPlanner.plan times over a long walk in lockstep order (``deploy.lockstep``'s: the
    obstacles perception reports at each step's start set before its plan), by step range, with
    the planner process's collector policy (``rt_core.process_startup``: start-up heap frozen,
    automatic collection off, one collection after each plan)."""
    from perception_stub.timeline import Timeline
    from rt_core.walking.step_sequence import walk_command_from_spec
    from rt_core.world.scenario import load_scenario

    sc = load_scenario(scenario)
    sp = StepPlanner(walk_command_from_spec(sc.walk))
    timeline = Timeline.from_scenario(sc)
    times: list[float] = []
    state = None
    i = 0
    was_enabled = gc.isenabled()
    freeze_startup_heap()
    gc.disable()
    try:
        while i < sp.n_plans:
            t = sp.step_start(i) if i else 0.0
            sp.set_obstacles({o.id: list(o.ssvs) for o in timeline.snapshot(t).obstacles})
            res = sp.plan(i, state)
            times.append(res.plan_time)
            state = CoMState.of_plan_end(res.plan)
            i += 1
            collect_when_idle()
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()
    ranges = [
        {"steps": [a, min(b, len(times))], "plan_ms": _pct(times[a:b], 1e3)}
        for a, b in LONG_WALK_RANGES
        if a < len(times)
    ]
    return {
        "scenario": sc.name,
        "plans": len(times),
        "replans": sp.replans,
        "plan_ms": _pct(times, 1e3),
        "ranges": ranges,
        "budget_ms": BUDGET_MS,
    }


def run(
    repeat: int, samples: int, foot_mass: float = 0.0, ssta_repeat: int = 20, soak: int = 1
) -> dict:
    load_before = list(os.getloadavg())
    params = PatternParams(foot_mass=foot_mass)
    t0 = time.perf_counter()
    preview_gains.cache_clear()
    preview_gains(
        params.preview_height,
        params.dt,
        params.preview_horizon,
        params.zmp_weight,
        params.jerk_weight,
        params.g,
    )
    gains_ms = (time.perf_counter() - t0) * 1e3

    cmd = WalkCommand(12, 0.30, step_time=1.0)
    plan_times: list[float] = []
    plans: list[StepPlan] = []
    for _ in range(repeat):
        wp = WalkingPattern(cmd, params)
        state = wp.initial_state()
        plans = []
        for i in range(wp.n_plans):
            t = time.perf_counter()
            plan = wp.plan_step(i, state)
            plan_times.append(time.perf_counter() - t)
            state = CoMState.of_plan_end(plan)
            plans.append(plan)

    rng = np.random.default_rng(0)
    plan = plans[3]
    ts = rng.uniform(plan.t_start, plan.t_end, samples).tolist()
    sample_times = []
    for t in ts:
        t1 = time.perf_counter()
        plan.sample(t)
        sample_times.append(time.perf_counter() - t1)

    msg_times = []
    size = 0
    for _ in range(max(3, repeat)):
        t1 = time.perf_counter()
        payload = msgpack.packb(plan.to_msg())
        StepPlan.from_msg(msgpack.unpackb(payload, raw=False))
        msg_times.append(time.perf_counter() - t1)
        size = len(payload)

    ssta = (
        [run_ssta(n, ssta_repeat, m) for n in SSTA_OBSTACLES for m in ("drift", "jump")]
        if ssta_repeat > 0
        else []
    )
    long_walk = run_long_walk() if soak > 0 else None
    return {
        "machine": {
            "name": machine_name(),
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "kernel": platform.release(),
            "python": platform.python_version(),
        },
        "loadavg_1min": {"before": load_before[0], "after": os.getloadavg()[0]},
        "foot_mass_kg": foot_mass,
        "walk": {
            "steps": cmd.n_steps,
            "step_length_m": cmd.step_length,
            "step_time_s": cmd.step_time,
            "plans_per_walk": len(plans),
            "repeat": repeat,
        },
        "gains_ms": gains_ms,
        "plan_step_ms": _pct(plan_times, 1e3),
        "first_plan_ms": plan_times[0]
        * 1e3,  # the process's first plan: cold caches, numpy's first calls
        "budget_ms": BUDGET_MS,
        "late_plans": int(sum(t * 1e3 > BUDGET_MS for t in plan_times)),
        "sample_us": _pct(sample_times, 1e6),
        "msg_roundtrip_ms": _pct(msg_times, 1e3),
        "msg_bytes": size,
        "ssta": ssta,
        "long_walk": long_walk,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lola bench planner", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument(
        "--repeat", type=int, default=5, help="how many times to plan the whole walk (default 5)"
    )
    parser.add_argument(
        "--samples", type=int, default=20000, help="sample(t) calls to time (default 20000)"
    )
    parser.add_argument(
        "--ssta-repeat",
        type=int,
        default=20,
        help=(
            "how many times to plan the Exp. 1 walk with SSTA for each obstacle count (default "
            "20; 0: skip)"
        ),
    )
    parser.add_argument(
        "--foot-mass",
        type=float,
        default=0.0,
        help=(
            "plan with the three-mass correction, this effective mass per leg in kg (default 0: "
            "cart-table)"
        ),
    )
    parser.add_argument(
        "--soak",
        type=int,
        default=1,
        choices=(0, 1),
        help="plan the soak's 600-step walk once and time it by step range (default 1; 0: skip)",
    )
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.repeat < 1 or args.samples < 1:
        parser.error("--repeat and --samples must be >= 1")
    if args.ssta_repeat < 0:
        parser.error("--ssta-repeat must be >= 0")
    try:
        r = run(args.repeat, args.samples, args.foot_mass, args.ssta_repeat, args.soak)
    except ValueError as exc:
        parser.error(str(exc))
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    m, p, s, g = r["machine"], r["plan_step_ms"], r["sample_us"], r["msg_roundtrip_ms"]
    load = r["loadavg_1min"]
    print(
        f"machine: {m['name']}, Python {m['python']} (load average {load['before']:.2f} before, "
        f"{load['after']:.2f} after)"
    )
    model = f"three-mass, {r['foot_mass_kg']} kg per leg" if r["foot_mass_kg"] > 0 else "cart-table"
    print(
        f"walk: {r['walk']['steps']} steps of {r['walk']['step_length_m']} m, "
        f"{r['walk']['plans_per_walk']} plans, "
        f"planned {r['walk']['repeat']} times ({model})"
    )
    print(f"preview gains (once): {r['gains_ms']:.2f} ms")
    print(
        f"plan_step: median {p['p50']:.2f} ms, p99 {p['p99']:.2f} ms, max {p['max']:.2f} ms over "
        f"{p['n']} plans "
        f"(budget {BUDGET_MS:.0f} ms, {r['late_plans']} late; the first, cold one "
        f"{r['first_plan_ms']:.2f} ms)"
    )
    print(
        f"sample(t): median {s['p50']:.1f} us, p99 {s['p99']:.1f} us, max {s['max']:.1f} us over "
        f"{s['n']} calls"
    )
    print(
        f"message: {r['msg_bytes']} bytes; to_msg + pack + unpack + from_msg median "
        f"{g['p50']:.2f} ms"
    )
    for q in r["ssta"]:
        t = q["plan_ms"]
        verdict = "ok" if t["p99"] <= q["target_p99_ms"] else "OVER TARGET"
        how = "drifting 2 mm" if q["mode"] == "drift" else "jumping 15 mm"
        what = "target" if q["mode"] == "drift" else "budget"
        print(
            f"ssta, {q['obstacles']} obstacle{'s' if q['obstacles'] > 1 else ''} in view, {how} "
            "before every step "
            f"({q['replans']} re-plans in {q['plans']} plans): plan per step median "
            f"{t['p50']:.2f} ms, p99 {t['p99']:.2f} ms, "
            f"max {t['max']:.2f} ms ({what} p99 <= {q['target_p99_ms']:.0f} ms: {verdict}; "
            f"decisions {', '.join(q['decisions'])})"
        )
    if r["long_walk"] is not None:
        w = r["long_walk"]
        parts = [
            f"steps {q['steps'][0]}-{q['steps'][1] - 1}: median {q['plan_ms']['p50']:.2f} ms, "
            f"p99 {q['plan_ms']['p99']:.2f} ms, "
            f"max {q['plan_ms']['max']:.2f} ms"
            for q in w["ranges"]
        ]
        t = w["plan_ms"]
        print(
            f"long walk ({w['scenario']}, {w['plans']} plans, {w['replans']} re-plans): "
            f"{'; '.join(parts)}; all: median "
            f"{t['p50']:.2f} ms, p99 {t['p99']:.2f} ms, max {t['max']:.2f} ms (budget "
            f"{w['budget_ms']:.0f} ms)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
