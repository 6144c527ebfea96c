"""``lola bench rca [--json] [--duration S] [--obstacles N]``: the RCA's cost in the cycle.

The controller cycle (estimation, stabilizer, RCA, IK; ``WalkingController.cycle``) is timed while
it walks the paper's scenes in MuJoCo physics (a lockstep run: the simulator and the planner are
not timed), in three variants per scene:

- ``no RCA``: the RCA stage is skipped entirely (no distances; the IK prepares its own kinematics),
  the cycle of a controller without collision avoidance;
- ``RCA``: the full stage (distances of every self pair and every obstacle pair past the BBL
  check, cost gradient, projection, filter, re-planning);
- ``RCA + N far obstacles`` (exp1 only): the same with N (default 1000) more obstacles in the
  controller's environment, seeded random capsules and spheres 1.5-10 m beside the walking
  corridor (|y| >= 1.5 m), so the walk is unchanged and the BBL hierarchy must keep them out.

"RCA adds" is p99(RCA) - p99(no RCA) of the whole cycle's compute time. The garbage collector
is off while timing, as in the controller process. Figures depend on load: run it on a quiet
machine and several times.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
from collections.abc import Sequence

import numpy as np

from deploy.bench.distance import random_ssv
from deploy.machine import machine_name
from rt_core.controller.walking_controller import STAGES
from rt_core.model.ssv_model import SSV

SCENES = ("flat", "exp1", "exp2")
TARGET_ADDS_US = 300.0
TARGET_P99_US = 1000.0


def far_obstacles(n: int, seed: int = 0) -> dict[str, list[SSV]]:
    """n capsules and spheres, 0.03-0.25 m radius, centres at x in [-2, 12] m, 1.5 m <= |y| <= 10 m
    and 0-1.5 m high: never near the walking corridor of the scenes (|y| < 0.5 m)."""
    rng = np.random.default_rng(seed)
    out: dict[str, list[SSV]] = {}
    for i in range(n):
        y = float(rng.uniform(1.5, 10.0)) * (1.0 if rng.random() < 0.5 else -1.0)
        out[f"far{i}"] = [
            random_ssv(rng, np.array((rng.uniform(-2.0, 12.0), y, rng.uniform(0.0, 1.5))))
        ]
    return out


def _stats_us(a: np.ndarray) -> dict[str, float]:
    a = np.asarray(a) * 1e6
    return {
        "p50_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(a.max()),
    }


def time_scene(scene: str, variant: str, duration: float | None, n_far: int = 0) -> dict:
    """One lockstep walk of ``scene``; per-cycle compute and RCA-stage times."""
    from deploy.lockstep import LockstepRun, RunOptions
    from rt_core.world.scenario import load_scenario

    run = LockstepRun(RunOptions(load_scenario(scene), duration=duration))
    ctrl = run.controller
    if variant == "no RCA":
        # the stage skipped
        ctrl.rca.apply = lambda t, plan, swing, targets, ik: targets  # noqa: E731
    if n_far:
        extra = far_obstacles(n_far)
        set_obstacles = ctrl.set_obstacles
        ctrl.set_obstacles = lambda obstacles: set_obstacles({**obstacles, **extra})  # noqa: E731
        ctrl.set_obstacles({})  # the far obstacles are there from the start
    compute: list[float] = []
    rca: list[float] = []
    cycle = ctrl.cycle
    stage = STAGES.index("rca")

    def timed(*args):
        t0 = time.perf_counter()
        out = cycle(*args)
        compute.append(time.perf_counter() - t0)
        rca.append(float(ctrl.stage_s[stage]))
        return out

    ctrl.cycle = timed
    gc.collect()
    gc.disable()
    try:
        summary = run.run()
    finally:
        gc.enable()
    skip = min(50, len(compute) // 10)  # the first cycles warm caches
    c, r = np.array(compute[skip:]), np.array(rca[skip:])
    return {
        "scene": scene,
        "variant": variant,
        "far_obstacles": n_far,
        "cycles": len(c),
        "fell": summary.fell,
        "compute": _stats_us(c),
        "rca_stage": _stats_us(r),
    }


def run(duration: float | None, n_far: int) -> dict:
    rows = []
    for scene in SCENES:
        for variant in ("no RCA", "RCA"):
            rows.append(time_scene(scene, variant, duration))
    rows.append(time_scene("exp1", f"RCA + {n_far} far obstacles", duration, n_far))
    adds = {}
    for scene in SCENES:
        base = next(r for r in rows if r["scene"] == scene and r["variant"] == "no RCA")
        full = next(r for r in rows if r["scene"] == scene and r["variant"] == "RCA")
        adds[scene] = full["compute"]["p99_us"] - base["compute"]["p99_us"]
    return {
        "schema": "lola.bench.rca/1",
        "machine": machine_name(),
        "loadavg": list(os.getloadavg()),
        "duration_s": duration,
        "results": rows,
        "rca_adds_p99_us": adds,
        "targets": {
            "rca_adds_p99_us": TARGET_ADDS_US,
            "compute_p99_us_with_far_obstacles": TARGET_P99_US,
        },
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lola bench rca", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--json", action="store_true", help="print the results as JSON (schema lola.bench.rca/1)"
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds per walk (default: each scene's whole walk)",
    )
    parser.add_argument(
        "--obstacles",
        type=int,
        default=1000,
        metavar="N",
        help="far obstacles in the last run (default 1000)",
    )
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.duration is not None and not args.duration > 0:
        parser.error(f"--duration must be > 0 s, got {args.duration}")
    if args.obstacles < 0:
        parser.error(f"--obstacles must be >= 0, got {args.obstacles}")
    r = run(args.duration, args.obstacles)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"machine: {r['machine']}, load {r['loadavg'][0]:.2f}")
    print(
        "controller cycle compute (estimation, stabilizer, RCA, IK) walking in MuJoCo, lockstep, "
        "gc off"
    )
    print(
        f"{'scene':>5} {'variant':<26} {'cycles':>6} {'p50 us':>7} {'p99 us':>7} {'max us':>7}   "
        f"{'rca p50':>7} {'rca p99':>7}  fell"
    )
    for x in r["results"]:
        c, s = x["compute"], x["rca_stage"]
        print(
            f"{x['scene']:>5} {x['variant']:<26} {x['cycles']:>6} {c['p50_us']:>7.0f} "
            f"{c['p99_us']:>7.0f} "
            f"{c['max_us']:>7.0f}   {s['p50_us']:>7.0f} {s['p99_us']:>7.0f}  "
            f"{'yes' if x['fell'] else 'no'}"
        )
    for scene, v in r["rca_adds_p99_us"].items():
        ok = "meets" if v <= TARGET_ADDS_US else "MISSES"
        print(
            f"RCA adds {v:5.0f} us to the compute p99 on {scene} ({ok} the {TARGET_ADDS_US:.0f} "
            "us target)"
        )
    far = r["results"][-1]
    ok = "meets" if far["compute"]["p99_us"] <= TARGET_P99_US else "MISSES"
    print(
        f"with {far['far_obstacles']} far obstacles the compute p99 is "
        f"{far['compute']['p99_us']:.0f} us "
        f"({ok} the {TARGET_P99_US:.0f} us target)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
