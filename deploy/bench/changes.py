"""``lola bench changes [--objects 1000] [--moving 10] [--n 300] [--json]``: obstacle traffic per
perception tick, full snapshots against changes, at the sender and at the controller's bridge.

The world is a ``lola crowd`` scene (``deploy.crowd``) of ``--objects`` static objects, of which
``--moving`` far ones are given a velocity of 0.2 m/s (so that they change in every tick). Both
ways are built by perception's own code (``perception_stub.payloads``) from the same world, tick
by tick at 20 Hz, interleaved so that the machine's load falls on both alike:

- ``snapshots``: a full ``lola/env/obstacles`` snapshot every tick (``--full-period 0``, the
  traffic before changes); the receiver decodes it (repeats included: ``messages.repeats``, which
  the moving objects defeat), offers it to the union and diffs the union against what it sent
  the loop (``ObstacleDiff.update``);
- ``changes``: one full snapshot first, then a change message every tick; the receiver decodes
  it, offers it to the union, and passes the update's ``changed``/``removed`` on
  (``ObstacleDiff.apply``), as ``rt_core/controller/bridge.py`` does.

Prints per way the payload's bytes and the thread CPU time (median and p99, ms) of the sender's
payload, the receiver's decode, its apply (union and diff) and their sum, and of the planner's
receiver (decode, the union's items, ``StepPlanner.set_obstacles``: its corridor), with the
machine and its load average. Each receiver keeps its own memory of the last snapshot (the
process-wide ``messages.repeats`` and ``obstacle_ssvs`` state is swapped per receiver), as in
its own process. The receivers' results are checked: both ways must end with the same set.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from deploy.machine import machine_name

SCHEMA = "lola.bench.changes/1"


def _pct(v: list[float]) -> dict[str, float]:
    a = 1e3 * np.asarray(v)
    return {"p50": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def world(objects: int, moving: int, seed: int = 0):
    """The crowd scene with ``moving`` of its far objects walking at 0.2 m/s along x."""
    from deploy.crowd import crowd_scene
    from perception_stub.main import PerceptionWorld
    from perception_stub.timeline import Timeline
    from rt_core.world.scenario import parse_scenario

    raw = crowd_scene(objects, seed)
    far = [o for o in raw["object"] if o["id"].startswith("far")]
    if moving > len(far):
        raise ValueError(f"--moving {moving}: the scene has only {len(far)} far objects")
    for o in far[:moving]:
        o["velocity"] = [0.2, 0.0, 0.0]
    sc = parse_scenario(raw, f"{raw['name']}.toml")
    return lambda: PerceptionWorld(Timeline.from_scenario(sc))


class _Process:
    """The per-process decoding memory of one receiver: ``repeats.REPEATS`` and the SSVs of the
    last snapshot (``messages.ssv._last_ssvs``), swapped in for its calls."""

    def __init__(self) -> None:
        from rt_core.messages import repeats

        self.repeats = repeats.Repeats()
        self.ssvs: dict = {}

    def __enter__(self) -> None:
        from rt_core.messages import repeats, ssv

        self._saved = (repeats.REPEATS, ssv._last_ssvs)
        repeats.REPEATS, ssv._last_ssvs = self.repeats, self.ssvs

    def __exit__(self, *exc: object) -> None:
        from rt_core.messages import repeats, ssv

        self.ssvs = ssv._last_ssvs
        repeats.REPEATS, ssv._last_ssvs = self._saved


def _planner():
    from planner.service import StepPlanner
    from rt_core.walking.step_sequence import WalkCommand

    return StepPlanner(WalkCommand(8, 0.3))


def run(objects: int = 1000, moving: int = 10, n: int = 300) -> dict[str, Any]:
    from perception_stub.main import SOURCE
    from perception_stub.payloads import SnapshotPayloads
    from rt_core import messages as msgs
    from rt_core.controller.bridge import ObstacleDiff
    from rt_core.world.obstacle_union import obstacle_union

    make = world(objects, moving)
    KO, KC = msgs.KEY_OBSTACLES, msgs.KEY_OBSTACLE_CHANGES
    full_pay, ch_pay = SnapshotPayloads(make(), SOURCE), SnapshotPayloads(make(), SOURCE)
    full_rx = (obstacle_union(), ObstacleDiff(), _Process())
    ch_rx = (obstacle_union(), ObstacleDiff(), _Process())
    planners = {w: (obstacle_union(), _planner(), _Process()) for w in ("snapshots", "changes")}
    rows: dict[str, dict[str, list[float]]] = {
        w: {"bytes": [], "send": [], "decode": [], "apply": [], "total": [], "planner": []}
        for w in ("snapshots", "changes")
    }

    def plan_rx(way: str, payload: bytes, key: str, t: float) -> float:
        """The planner's receiver: decode, the union with its items, ``set_obstacles``."""
        union, planner, proc = planners[way]
        with proc:
            a = time.thread_time()
            union.offer(msgs.decode(payload, key), t)
            upd = union.update(t)
            if upd is not None:
                planner.set_obstacles(upd.items)
            return time.thread_time() - a

    def receive(rx, payload: bytes, key: str, t: float, delta: bool) -> tuple[float, float]:
        union, diff, proc = rx
        with proc:
            a = time.thread_time()
            msg = msgs.decode(payload, key)
            b = time.thread_time()
            union.offer(msg, t)
            upd = union.update(t, items=not delta)
            if upd is not None:
                if upd.changed is not None:
                    diff.apply(upd.changed, upd.removed)
                else:
                    diff.update(upd.items)
            return b - a, time.thread_time() - b

    t0 = 1.0
    first = ch_pay.obstacles_payload(t0, 0)  # the changes' first snapshot
    receive(ch_rx, first, KO, t0, True)
    plan_rx("changes", first, KO, t0)
    first = full_pay.obstacles_payload(t0)
    receive(full_rx, first, KO, t0, False)
    plan_rx("snapshots", first, KO, t0)
    gc.disable()
    try:
        for k in range(1, n + 1):
            t = t0 + 0.05 * k
            for way in ("snapshots", "changes"):
                a = time.thread_time()
                if way == "snapshots":
                    payload, key = full_pay.obstacles_payload(t), KO
                else:
                    payload, key = ch_pay.changes_payload(t, k, k - 1), KC
                send = time.thread_time() - a
                dec, app = receive(full_rx if way == "snapshots" else ch_rx, payload, key, t, True)
                r = rows[way]
                r["bytes"].append(len(payload))
                r["send"].append(send)
                r["decode"].append(dec)
                r["apply"].append(app)
                r["total"].append(dec + app)
                r["planner"].append(plan_rx(way, payload, key, t))
    finally:
        gc.enable()
    if full_rx[1].sent != ch_rx[1].sent:
        raise AssertionError("the two ways ended with different sets at the receiver")
    return {
        "schema": SCHEMA,
        "machine": machine_name(),
        "load": list(os.getloadavg()),
        "objects": objects,
        "moving": moving,
        "ticks": n,
        "held": len(ch_rx[1].sent),
        **{
            way: {
                "bytes": int(np.median(r["bytes"])),
                **{k: _pct(v) for k, v in r.items() if k != "bytes"},
            }
            for way, r in rows.items()
        },
    }


def _print(res: dict[str, Any]) -> None:
    print(
        f"{res['objects']} objects ({res['held']} held), {res['moving']} moving, "
        f"{res['ticks']} ticks at 20 Hz; {res['machine']}, load "
        + " ".join(f"{x:.2f}" for x in res["load"])
    )
    print("thread CPU time per tick, ms, p50 / p99 (bridge: decode, apply, both; the planner's)")
    head = ("way", "bytes", "sender", "decode", "apply", "decode + apply", "planner")
    print(f"{head[0]:<10} {head[1]:>8}" + "".join(f" {h:>15}" for h in head[2:]))
    for way in ("snapshots", "changes"):
        r = res[way]
        keys = ("send", "decode", "apply", "total", "planner")
        cells = "".join(f" {r[k]['p50']:.3f} / {r[k]['p99']:.3f}".rjust(16) for k in keys)
        print(f"{way:<10} {r['bytes']:>8}{cells}")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="lola bench changes", description=__doc__.splitlines()[0])
    p.add_argument("--objects", type=int, default=1000, help="objects in the world (1000)")
    p.add_argument("--moving", type=int, default=10, help="of them moving (10)")
    p.add_argument("--n", type=int, default=300, help="ticks (300: 15 s at 20 Hz)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = p.parse_args(argv)
    res = run(args.objects, args.moving, args.n)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        _print(res)
    return 0
