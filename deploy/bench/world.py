"""``lola bench world [--objects 0,100,1000,5000] [--physics-only | --group-only] [--json]``:
what a crowded world costs, the simulator's physics and the whole group, per number of objects.

The worlds are ``lola crowd`` scenes (``deploy.crowd``: a straight walk, about 20 objects within
reach of the feet, the rest beside the path) with the given numbers of objects.

- *physics* (in this process): the simulator host built from the scene, every object placed,
  the robot standing; the median and p99 of ``mj_step`` and of ``SimHost.step`` (one control
  cycle: two physics steps, the moving objects' poses and the ground truth with its clearance),
  and, for comparison, ``mj_step`` with every object in a mocap slot of its own (the pool's
  former layout; ``None`` where MuJoCo's arena cannot hold it);
- *planner* (in this process): the plan time of every step of the walk, a changed obstacle
  snapshot set before each plan, with the corridor (``planner.corridor``) and with every
  obstacle;
- *snapshots* (in this process): the CPU time per snapshot at 20 Hz of every process that
  touches one (perception building both payloads, the bridge, the planner and the simulator host
  decoding and taking it, the recorder writing it, the Foxglove scene), the first one and the
  median of ten repeats;
- *group*: ``lola launch SCENE --mode realtime`` per scene, the CPU time of every process of the
  group read from ``/proc/PID/stat`` every ``--sample`` s; a process's share of one core is its
  CPU time over the walk (from 2 s after the controller's loop starts, seen as its CPU rate rising
  above 20 %, to 1 s before it stops) divided by that wall time; with the run's report figures
  (success, the loop's compute p99 and deadline misses, late plans, the planner's p99).

The machine (``deploy.machine``) and its load average are printed with the figures: other work
on the two cores shows in every one of them. docs/world.md has the last figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from deploy.crowd import crowd_scenario, write_crowd
from deploy.machine import machine_name

SCHEMA = "lola.bench.world/1"
DEFAULT_OBJECTS = (0, 100, 1000, 5000)
#: the group's processes by module, in the order printed
ROLES = {
    "rt_core.controller.main": "controller",
    "rt_core.controller.bridge": "bridge",
    "simhost.main": "simhost",
    "planner.main": "planner",
    "perception_stub.main": "perception",
    "deploy.record.recorder": "recorder",
}
LOOP_BUSY = 0.2  #: the controller's CPU rate (share of a core) once its loop runs


def _percentiles(x: list[float]) -> dict[str, float]:
    a = np.asarray(x) * 1e6
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99))}


def physics(n: int, seed: int = 0, cycles: int = 1500) -> dict[str, Any]:
    """mj_step and SimHost.step with ``n`` objects (see the module docstring)."""
    import mujoco

    from rt_core.model.posture import standing_configuration
    from rt_core.model.robot_model import RobotModel
    from simhost.host import SimHost
    from simhost.obstacle_pool import ObstaclePool, add_obstacle_pool
    from simhost.simulator import MODE_HOLD, Simulator

    sc = crowd_scenario(n, seed)
    objs = list(sc.objects)
    q0 = standing_configuration(RobotModel.load(), com_height=0.97, width=sc.walk.step_width)
    t0 = time.perf_counter()
    host = SimHost(q0, known_objects=tuple(objs))
    host.set_objects(objs)
    build_s = time.perf_counter() - t0
    m, d = host.sim.model, host.sim.data
    hold, zero = q0[7:].copy(), np.zeros(24)
    for _ in range(100):
        host.step(hold, zero, MODE_HOLD)
    step, cycle = [], []
    for _ in range(cycles):
        a = time.perf_counter()
        mujoco.mj_step(m, d)
        step.append(time.perf_counter() - a)
    for _ in range(cycles):
        a = time.perf_counter()
        host.step(hold, zero, MODE_HOLD)
        cycle.append(time.perf_counter() - a)
    out = {
        "objects": n,
        "build_s": build_s,
        "nbody": int(m.nbody),
        "ngeom": int(m.ngeom),
        "mj_step_us": _percentiles(step),
        "host_step_us": _percentiles(cycle),
        "mocap_mj_step_us": None,
    }
    counts = {s: sum(o.shape == s for o in objs) for s in ("box", "cylinder", "sphere")}
    if not objs:
        return out
    try:
        sim = Simulator(
            control_dt=host.params.control_period,
            extra=lambda spec: add_obstacle_pool(
                spec,
                boxes=counts["box"],
                cylinders=counts["cylinder"],
                spheres=counts["sphere"],
                prisms=0,
            ),
        )
        sim.reset(q0)
        pool = ObstaclePool(sim.model, sim.data)
        for o in objs:
            pool.place(o)
        for _ in range(50):
            mujoco.mj_step(sim.model, sim.data)
        mocap = []
        for _ in range(cycles // 3):
            a = time.perf_counter()
            mujoco.mj_step(sim.model, sim.data)
            mocap.append(time.perf_counter() - a)
        out["mocap_mj_step_us"] = _percentiles(mocap)
    except mujoco.FatalError as exc:  # the arena: nbody^2 / 2 ints of broadphase pairs
        out["mocap_error"] = str(exc).splitlines()[0]
    return out


def planner(n: int, seed: int = 0) -> dict[str, Any]:
    """Plan time per step of the crowd walk with ``n`` objects, a snapshot set before every plan
    as a changed one (new SSV tuples: a repeated snapshot's very SSVs are not looked at again,
    ``StepPlanner.set_obstacles``): with the corridor, and with every obstacle
    (``StepPlanner.corridor = None``, the former planner)."""
    from perception_stub.timeline import Timeline
    from planner.service import StepPlanner
    from rt_core.walking.pattern import CoMState
    from rt_core.walking.step_sequence import walk_command_from_spec

    sc = crowd_scenario(n, seed)
    snap = {o.id: list(o.ssvs) for o in Timeline.from_scenario(sc).snapshot(0.0).obstacles}
    out: dict[str, Any] = {"objects": n}
    for name, corridor in (("corridor", True), ("every", False)):
        sp = StepPlanner(walk_command_from_spec(sc.walk))
        if not corridor:
            sp.corridor = None
        times, state, i = [], None, 0
        while True:
            sp.set_obstacles({k: tuple(v) for k, v in snap.items()})  # new: not a repeat
            if i >= sp.n_plans:
                break
            res = sp.plan(i, state)
            times.append(res.plan_time)
            state = CoMState.of_plan_end(res.plan)
            i += 1
        ms = np.asarray(times) * 1e3
        out[name] = {
            "plans": len(times),
            "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)),
            "kept": len(sp.obstacles),
        }
    return out


def snapshots(n: int, seed: int = 0, repeats: int = 10) -> dict[str, Any]:
    """CPU (thread time) per snapshot and process at 20 Hz with ``n`` objects: the first and the
    median of ``repeats`` repeats 50 ms apart (perception builds both payloads; the bridge, the
    planner and the simulator host decode, offer to their union and take its update; the recorder
    writes both; the Foxglove scene derives both)."""
    import gc

    from deploy.foxglove.scene import SceneDeriver
    from deploy.record.recorder import RunRecorder
    from perception_stub.main import SOURCE, PerceptionWorld
    from perception_stub.payloads import SnapshotPayloads
    from perception_stub.timeline import Timeline
    from planner.service import StepPlanner
    from rt_core import messages as msgs
    from rt_core.controller.bridge import ObstacleDiff
    from rt_core.model.posture import standing_configuration
    from rt_core.model.robot_model import RobotModel
    from rt_core.walking.step_sequence import walk_command_from_spec
    from rt_core.world.obstacle_union import obstacle_union, world_union
    from simhost.host import SimHost

    sc = crowd_scenario(n, seed)
    world = PerceptionWorld(Timeline.from_scenario(sc))
    pay = SnapshotPayloads(world, SOURCE)
    diff, u_bridge, u_planner, u_world = (
        ObstacleDiff(),
        obstacle_union(),
        obstacle_union(),
        world_union(),
    )
    planner_ = StepPlanner(walk_command_from_spec(sc.walk))
    q0 = standing_configuration(RobotModel.load(), com_height=0.97, width=sc.walk.step_width)
    host = SimHost(q0, known_objects=tuple(sc.objects))
    host.set_objects([o.at(0.0) for o in sc.objects])
    deriver = SceneDeriver()
    KO, KW = msgs.KEY_OBSTACLES, msgs.KEY_WORLD_OBJECTS

    def bridge(wp: bytes, op: bytes, t: float) -> None:
        u_bridge.offer(msgs.decode(op, KO), t)
        if (u := u_bridge.update(t)) is not None:
            diff.update(u.items)

    def planner_step(wp: bytes, op: bytes, t: float) -> None:
        u_planner.offer(msgs.decode(op, KO), t)
        if (u := u_planner.update(t)) is not None:
            planner_.set_obstacles(u.items)

    def simhost(wp: bytes, op: bytes, t: float) -> None:
        u_world.offer(msgs.decode(wp, KW), t)
        if (u := u_world.update(t)) is not None:
            host.set_objects(list(u.items.values()))

    def scene(wp: bytes, op: bytes, t: float) -> None:
        for key, payload in ((KW, wp), (KO, op)):
            deriver.feed(key, msgs.decode(payload, key), t)

    rows: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        rec = RunRecorder(Path(tmp) / "snapshots.mcap", metadata={})

        def recorder(wp: bytes, op: bytes, t: float) -> None:
            rec.write_payload(KW, wp, t)
            rec.write_payload(KO, op, t)

        steps = {"bridge": bridge, "planner": planner_step, "simhost": simhost}
        steps |= {"recorder": recorder, "scene": scene}
        gc.disable()
        try:
            for k in range(repeats + 1):
                t = 1.0 + 0.05 * k
                a = time.thread_time()
                wp, op = pay.world_payload(t), pay.obstacles_payload(t)
                rows.setdefault("perception", []).append(time.thread_time() - a)
                for name, f in steps.items():
                    a = time.thread_time()
                    f(wp, op, t)
                    rows.setdefault(name, []).append(time.thread_time() - a)
        finally:
            gc.enable()
            rec.close()
    return {
        "objects": n,
        **{
            k: {"first_ms": 1e3 * v[0], "repeat_ms": 1e3 * float(np.median(v[1:]))}
            for k, v in rows.items()
        },
    }


def _rates(samples: list[tuple[float, dict[int, tuple[str, float]]]], pid: int) -> list[float]:
    rates = []
    for (ta, a), (tb, b) in zip(samples, samples[1:]):
        if pid in a and pid in b:
            rates.append((b[pid][1] - a[pid][1]) / max(1e-9, tb - ta))
        else:
            rates.append(0.0)
    return rates


def group(n: int, seed: int, workdir: Path, sample_s: float = 0.5) -> dict[str, Any]:
    """One realtime launch of the crowd scene with ``n`` objects; CPU per process and the
    report's figures (see the module docstring)."""
    from deploy.procfs import cpu_seconds, group_processes

    scene = write_crowd(workdir / f"crowd{n}.toml", n, seed)
    cmd = [sys.executable, "-m", "deploy.cli", "launch", str(scene), "--mode", "realtime"]
    cmd += ["--json", "--record", str(workdir / f"crowd{n}.mcap")]
    load_before = os.getloadavg()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    samples: list[tuple[float, dict[int, tuple[str, float]]]] = []
    while proc.poll() is None:
        snap = {}
        for pid, module in group_processes(proc.pid).items():
            c = cpu_seconds(pid)
            if c is not None:
                snap[pid] = (module, c)
        c = cpu_seconds(proc.pid)
        if c is not None:
            snap[proc.pid] = ("deploy.cli", c)
        samples.append((time.monotonic(), snap))
        time.sleep(sample_s)
    out, err = proc.communicate()
    try:
        report = json.loads(out)
    except json.JSONDecodeError:
        return {"objects": n, "error": f"launch exit {proc.returncode}: {err.strip()[-800:]}"}
    ctrl = [p for p, (mod, _) in samples[-1][1].items() if mod == "rt_core.controller.main"]
    ctrl = ctrl or [
        p for _, s in samples for p, (mod, _) in s.items() if mod == "rt_core.controller.main"
    ]
    busy = [i for i, r in enumerate(_rates(samples, ctrl[0])) if r > LOOP_BUSY] if ctrl else []
    cpu: dict[str, float] = {}
    if busy:
        i0 = min(len(samples) - 1, busy[0] + int(round(2.0 / sample_s)))
        i1 = max(i0 + 1, busy[-1] + 1 - int(round(1.0 / sample_s)))
        (ta, a), (tb, b) = samples[i0], samples[min(i1, len(samples) - 1)]
        for pid, (module, c1) in b.items():
            if pid in a:
                name = ROLES.get(module, "launcher" if module == "deploy.cli" else module)
                cpu[name] = cpu.get(name, 0.0) + (c1 - a[pid][1]) / max(1e-9, tb - ta)
        window = tb - ta
    else:
        window = 0.0
    c = report["controller"]
    return {
        "objects": n,
        "load_before": load_before,
        "load_after": os.getloadavg(),
        "window_s": window,
        "cpu_share": cpu,
        "success": bool(report.get("success")),
        "robot_obstacle_contacts": report["collisions"]["robot_obstacle_contacts"],
        "cycles": c["cycles"],
        "deadline_misses": c["deadline_misses"],
        "compute_p99_us": c["compute_us"]["p99"],
        "late_plans": report["planner"]["late_plans"],
        "plan_p99_ms": report["planner"]["plan_time_ms"]["p99"],
        "steps": f"{report['walking']['steps_completed']}/{report['walking']['steps_planned']}",
    }


def _print(results: dict[str, Any]) -> None:
    print(f"lola bench world on {results['machine']}")
    phys = results.get("physics") or []
    if phys:
        print("\nphysics, in one process (us, p50 / p99):")
        print(f"{'objects':>8} {'mj_step':>14} {'SimHost.step':>16} {'mocap mj_step':>16}  build")
        for r in phys:
            mm = r["mocap_mj_step_us"]
            mocap = "-" if mm is None else f"{mm['p50']:.0f} / {mm['p99']:.0f}"
            if "mocap_error" in r:
                mocap = "arena full"
            print(
                f"{r['objects']:>8} {r['mj_step_us']['p50']:>7.0f} / {r['mj_step_us']['p99']:<5.0f}"
                f" {r['host_step_us']['p50']:>8.0f} / {r['host_step_us']['p99']:<5.0f}"
                f" {mocap:>16}  {r['build_s']:.2f} s"
            )
    snaps = results.get("snapshots") or []
    if snaps:
        print("\nper snapshot, CPU ms (the first / a repeat):")
        names = ["perception", "bridge", "planner", "simhost", "recorder", "scene"]
        print(f"{'objects':>8}" + "".join(f"{n:>16}" for n in names))
        for r in snaps:
            cells = [f"{r[n]['first_ms']:.1f} / {r[n]['repeat_ms']:.2f}" for n in names]
            print(f"{r['objects']:>8}" + "".join(f"{c:>16}" for c in cells))
    plans = results.get("planner") or []
    if plans:
        print("\nplanner, in one process (ms per plan, p50 / p99; obstacles planned with):")
        print(f"{'objects':>8} {'corridor':>22} {'every obstacle':>22}")
        for r in plans:
            cells = [
                f"{r[k]['p50_ms']:.1f} / {r[k]['p99_ms']:.1f} ({r[k]['kept']})"
                for k in ("corridor", "every")
            ]
            print(f"{r['objects']:>8} {cells[0]:>22} {cells[1]:>22}")
    runs = results.get("group") or []
    if runs:
        print("\ngroup, realtime (CPU as % of one core over the walk):")
        names = ["controller", "bridge", "simhost", "planner", "perception", "recorder"]
        names += sorted({k for r in runs for k in r.get("cpu_share", {})} - set(names))
        print(f"{'':>12}" + "".join(f"{r['objects']:>10}" for r in runs))
        for name in names:
            cells = [r.get("cpu_share", {}).get(name) for r in runs]
            print(
                f"{name:>12}"
                + "".join(f"{'-' if v is None else f'{100 * v:.1f}':>10}" for v in cells)
            )
        for key, fmt in (
            ("success", "{}"),
            ("steps", "{}"),
            ("deadline_misses", "{}"),
            ("compute_p99_us", "{:.0f}"),
            ("late_plans", "{}"),
            ("plan_p99_ms", "{:.1f}"),
        ):
            cells = [fmt.format(r[key]) if key in r else r.get("error", "?")[:9] for r in runs]
            print(f"{key:>12}" + "".join(f"{c:>10}" for c in cells))
        print(
            "load avg before each run: "
            + ", ".join(f"{r['load_before'][0]:.2f}" for r in runs if "load_before" in r)
        )


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="lola bench world", description=__doc__.splitlines()[0])
    p.add_argument(
        "--objects",
        default=",".join(str(n) for n in DEFAULT_OBJECTS),
        help="comma-separated numbers of objects (default 0,100,1000,5000)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the crowd scenes (default 0)")
    only = p.add_mutually_exclusive_group()
    only.add_argument("--physics-only", action="store_true", help="no group runs")
    only.add_argument("--group-only", action="store_true", help="no physics or planner timing")
    p.add_argument("--sample", type=float, default=0.5, help="s between CPU samples (0.5)")
    p.add_argument("--out", type=Path, default=None, help="directory for scenes and recordings")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    args = p.parse_args(argv)
    try:
        counts = [int(x) for x in args.objects.split(",") if x.strip()]
    except ValueError:
        p.error(f"--objects must be integers, got {args.objects!r}")
    results: dict[str, Any] = {
        "schema": SCHEMA,
        "machine": machine_name(),
        "load_avg": os.getloadavg(),
    }
    if not args.group_only:
        results["physics"] = [physics(n, args.seed) for n in counts]
        results["planner"] = [planner(n, args.seed) for n in counts]
        results["snapshots"] = [snapshots(n, args.seed) for n in counts]
    if not args.physics_only:
        work = args.out or Path(tempfile.mkdtemp(prefix="lola-bench-world-"))
        work.mkdir(parents=True, exist_ok=True)
        results["group"] = [group(n, args.seed, work, args.sample) for n in counts]
        results["workdir"] = str(work)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        _print(results)
    return 0
