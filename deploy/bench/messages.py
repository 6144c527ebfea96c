"""``lola bench messages [--json] [--n N]``: decode + validate cost of the two large messages.

Times ``messages.decode(payload, key)`` (unpack, validate, and for a plan build the ``StepPlan``)
on the 1,000-obstacle snapshot (one SSV part each, points, lines and triangles in turn, as
perception writes them: about 120 KB) and the 29 KB plan (step 1 of an 8-step walk of 0.3 m
steps, ``StepPlanner``, as the planner writes it), each both ways, interleaved so that the
machine's load falls on both alike; and, for the small ones, a walk command and a 50-cycle
telemetry batch:

- ``general``: ``unpack`` + the declared schema's Python check (``rt_core.messages.spec``);
- ``msgspec``: the fast path (``rt_core.messages.fast``: msgspec's typed decoder compiled from
  the same declaration, the byte-for-byte and container checks, the conversion and the
  cross-field checks).

Prints per message and path the median (p50) and 99th percentile (p99) in ms of the wall-clock
time and of the thread's CPU time (which a loaded machine does not stretch), the ratios
general / msgspec, the payload size, the machine and its load average. Run against a tree without
the fast path (no ``codec.FAST``; from that tree's directory) it times ``decode`` alone, as
``today``.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from deploy.machine import cpu_model, machine_name
from rt_core import messages as msgs

KINDS = ("point", "line", "triangle")


def obstacle_snapshot(n: int = 1000) -> dict:
    """A snapshot of ``n`` obstacles, one SSV part each, in the perception's order of fields."""
    rng = np.random.default_rng(0)
    obstacles = []
    for i in range(n):
        kind = KINDS[i % 3]
        points = rng.uniform(-3.0, 3.0, size=(i % 3 + 1, 3))
        obstacles.append(
            {
                "id": f"o{i:04d}",
                "parts": [{"type": kind, "points": points, "radius": 0.05}],
                "stamp": 1.2,
            }
        )
    return msgs.message("obstacles", 1.25, source="perception", obstacles=obstacles)


def plan_payload() -> bytes:
    """The planner's payload of step 1 of an 8-step walk (29 KB), encoded as planner/main.py
    does."""
    from planner.service import StepPlanner
    from rt_core.walking.step_sequence import WalkCommand

    sp = StepPlanner(WalkCommand(8, 0.3))
    sp.plan(0)
    return msgs.encode(sp.plan(1).plan.to_msg(stamp=1.0), None, check=False)


def small_messages() -> dict[str, tuple[bytes, str]]:
    """A walk command (~110 B) and a telemetry batch of 50 cycles (~12 KB), as encode writes
    them (the payloads of ``lola bench ipc``)."""
    from deploy.bench.ipc import sample_messages

    m = sample_messages(50)
    return {
        "walk_cmd": (msgs.encode(m["small"], msgs.KEY_WALK), msgs.KEY_WALK),
        "telemetry_50": (msgs.encode(m["telemetry"], msgs.KEY_TELEMETRY), msgs.KEY_TELEMETRY),
    }


def _stats(wall: list[float], cpu: list[float]) -> dict[str, float]:
    w, c = np.asarray(wall) * 1e3, np.asarray(cpu) * 1e3
    return {
        "p50_ms": float(np.median(w)),
        "p99_ms": float(np.percentile(w, 99)),
        "cpu_p50_ms": float(np.median(c)),
        "cpu_p99_ms": float(np.percentile(c, 99)),
        "n": len(wall),
    }


def _time(fns: dict[str, Callable[[], Any]], n: int) -> dict[str, dict[str, float]]:
    """Each function ``n`` times, interleaved; gc off while timing."""
    for f in fns.values():  # warm up (the plan decoder imports its owner once)
        for _ in range(5):
            f()
    wall: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    gc.collect()
    gc.disable()
    try:
        for _ in range(n):
            for k, f in fns.items():
                c0, t0 = time.thread_time(), time.perf_counter()
                f()
                wall[k].append(time.perf_counter() - t0)
                cpu[k].append(time.thread_time() - c0)
    finally:
        gc.enable()
    return {k: _stats(wall[k], cpu[k]) for k in fns}


def run(n: int) -> dict[str, Any]:
    try:
        from rt_core.messages import codec
    except ImportError:  # a tree from before rt_core/messages/ (one module)
        codec = None
    has_fast = codec is not None and hasattr(codec, "FAST")
    if codec is not None and hasattr(codec, "REPEATS"):
        codec.REPEATS = False  # the same payload over and over: it would come from the kept one
    cases = {
        "obstacles_1000": (
            msgs.encode(obstacle_snapshot(), msgs.KEY_OBSTACLES),
            msgs.KEY_OBSTACLES,
        ),
        "plan_29kb": (plan_payload(), msgs.KEY_PLAN_STEP),
        **small_messages(),
    }
    out: dict[str, Any] = {
        "schema": "lola.bench.messages/1",
        "machine": machine_name(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "loadavg_before": list(os.getloadavg()),
        "cases": {},
    }
    for name, (payload, key) in cases.items():

        def way(fast: bool, payload: bytes = payload, key: str = key) -> Callable[[], Any]:
            def f() -> Any:
                codec.FAST = fast
                return msgs.decode(payload, key)

            return f

        if has_fast:
            assert codec._fast_decoder(msgs.schema_for_key(key)).decode(payload) is not None
            r = _time({"general": way(False), "msgspec": way(True)}, n)
            codec.FAST = True
            for q in ("p50_ms", "p99_ms", "cpu_p50_ms", "cpu_p99_ms"):
                r[f"ratio_{q[:-3]}"] = r["general"][q] / r["msgspec"][q]
        else:
            r = _time({"today": lambda payload=payload, key=key: msgs.decode(payload, key)}, n)
        r["bytes"] = len(payload)
        out["cases"][name] = r
    out["loadavg_after"] = list(os.getloadavg())
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="lola bench messages", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--n", type=int, default=300, help="decodes per case and path (300)")
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.n < 10:
        parser.error(f"--n must be >= 10, got {args.n}")
    r = run(args.n)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"machine: {r['machine']} ({r['cpu']}, {r['cores']} cores), load {r['loadavg_before']}")
    print(
        f"{'message':16s} {'bytes':>7s} {'path':8s} {'p50 ms':>8s} {'p99 ms':>8s}"
        f" {'CPU p50':>8s} {'CPU p99':>8s}"
    )
    for name, c in r["cases"].items():
        for path in ("today", "general", "msgspec"):
            if path in c:
                s = c[path]
                print(
                    f"{name:16s} {c['bytes']:7d} {path:8s} {s['p50_ms']:8.3f} {s['p99_ms']:8.3f}"
                    f" {s['cpu_p50_ms']:8.3f} {s['cpu_p99_ms']:8.3f}"
                )
        if "ratio_p50" in c:
            print(
                f"{name:16s} {'':7s} {'ratio':8s} {c['ratio_p50']:8.2f} {c['ratio_p99']:8.2f}"
                f" {c['ratio_cpu_p50']:8.2f} {c['ratio_cpu_p99']:8.2f}  (general / msgspec)"
            )
    print(f"load after: {r['loadavg_after']}")
    return 0
