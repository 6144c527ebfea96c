"""``lola bench distance [--json] [--evals N]``: cost of one distance evaluation, beside the peer.

A full evaluation = joint Jacobians for q, all self pairs, all (segment, obstacle) pairs that
survive the BBL check, witness points, normals and every pair's gradient
(``DistanceEngine.evaluate``); the RCA's evaluation = the same with the RCA's activation distances
(``controller.rca``), gradients only of the pairs inside them (``evaluate_data(data, detail)``
after ``computeJointJacobians``). The peer is what a user would otherwise write: a pinocchio
GeometryModel of the same coal shapes with the same element pairs (the ones the engine evaluated
at the standing pose), ``pin.computeDistances(model, data, gm, gd, q)`` and
``pin.computeJointJacobians``, built here; it gives distances and nearest points but no
per-pair minimum, witness points on the SSVs' surfaces or gradients. The three are timed in turn
in one loop, so that the machine's load hits them alike; ratio = ours / peer at the median. For 0,
1, 10, 100 and 1000 obstacles, with the robot standing (knees slightly bent, feet flat) and q
jittered by 1e-3 rad between evaluations. Obstacle 1 is the paper's Exp. 1 line-SSV (radius
0.10 m, axis 0.07 m above the floor, across the walking direction) moved to lie 0.05 m in front of
the toes; the others are seeded random capsules and spheres in a 10 m x 10 m area centred on the
robot. The garbage collector is off while timing, as in the controller (``--gc`` keeps it on).

Prints median, p99 and max (us), the active pairs, the per-pair cost (narrow-phase time per coal
call, and the whole evaluation per pair), the peer and the ratios, and a breakdown of the stages
from a separate profiled pass.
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

import numpy as np
import pinocchio as pin

from deploy.machine import cpu_model
from rt_core.config import default_config
from rt_core.controller.distance.engine import DistanceEngine
from rt_core.controller.distance.pairs import OBSTACLE, configure_request
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV

OBSTACLE_COUNTS = (0, 1, 10, 100, 1000)
#: the paper's Exp. 1 obstacle (scenarios/exp1.toml): line-SSV, world frame
EXP1_LINE = np.array([[1.20, -0.285, 0.07], [1.20, 0.065, 0.07]])
EXP1_RADIUS = 0.10
GAP_TO_TOES = 0.05
AREA = 10.0  # m, side of the square of random obstacles
TARGETS_US = {1: {"median_us": 250.0, "p99_us": 500.0}, 1000: {"median_us": 400.0}}
#: ours / peer at the median, 1 obstacle (issue 16): the full evaluation, the RCA's
TARGET_RATIO = {"full": 2.0, "rca": 1.5}
TARGET_1000_OVER_1 = 3.0  # the 1,000-obstacle full evaluation within this factor of 1 obstacle
STAGES = ("robot", "cull", "narrow", "witness", "gradient")


def standing_configuration(robot: RobotModel) -> np.ndarray:
    """hip_flex/knee/ankle_flex = -0.2/0.4/-0.2 rad on the right, mirrored signs on the left (its
    pitch axes are negated), so the feet stay flat; the base height puts the soles on z = 0."""
    q = robot.neutral()
    for side, sign in (("r", 1.0), ("l", -1.0)):
        q[robot.joint_q_index(f"{side}_hip_flex")] = -0.2 * sign
        q[robot.joint_q_index(f"{side}_knee")] = 0.4 * sign
        q[robot.joint_q_index(f"{side}_ankle_flex")] = -0.2 * sign
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    q[2] -= data.oMf[robot.frame_id("r_sole")].translation[2]
    return q


def toe_front_x(robot: RobotModel, q: np.ndarray) -> float:
    """Foremost x of the feet and toes' SSVs (max over core vertices of x, plus radius: exact)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    front = -np.inf
    for seg in ("r_foot", "r_toe", "l_foot", "l_toe"):
        M = data.oMf[robot.frame_id(seg)]
        for s in robot.ssv.segments[seg].ssvs:
            front = max(
                front, float(np.max((s.points @ M.rotation.T + M.translation)[:, 0])) + s.radius
            )
    return front


def exp1_obstacle(robot: RobotModel, q: np.ndarray) -> list[SSV]:
    """The Exp. 1 line-SSV shifted in x so that its surface is GAP_TO_TOES in front of the toes."""
    x = toe_front_x(robot, q) + GAP_TO_TOES + EXP1_RADIUS
    pts = EXP1_LINE.copy()
    pts[:, 0] = x
    return [SSV("line", pts, EXP1_RADIUS)]


def random_obstacles(n: int, center: np.ndarray, seed: int = 0) -> list[list[SSV]]:
    """n capsules and spheres, centres uniform in the AREA x AREA square around ``center`` and
    0-1.5 m high, radius 0.03-0.25 m, capsules 0.1-1.0 m long in a random direction."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c = np.array(
            [
                center[0] + rng.uniform(-AREA / 2, AREA / 2),
                center[1] + rng.uniform(-AREA / 2, AREA / 2),
                rng.uniform(0.0, 1.5),
            ]
        )
        out.append([random_ssv(rng, c)])
    return out


def random_ssv(rng: np.random.Generator, c: np.ndarray) -> SSV:
    """A sphere or (even odds) a capsule 0.1-1.0 m long in a random direction, centred on c, radius
    0.03-0.25 m."""
    r = float(rng.uniform(0.03, 0.25))
    if rng.random() < 0.5:
        return SSV("point", c[None], r)
    u = rng.normal(size=3)
    u *= rng.uniform(0.05, 0.5) / np.linalg.norm(u)
    return SSV("line", np.array([c - u, c + u]), r)


def _stats(t_s: list[float]) -> dict[str, float]:
    a = np.asarray(t_s) * 1e6
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(a.max()),
    }


def peer_geometry(eng: DistanceEngine) -> tuple[pin.GeometryModel, pin.GeometryData]:
    """The peer: one GeometryModel of the robot elements and the active obstacles' shapes with the
    element pairs ``eng`` evaluated last (self pairs, then per active obstacle), coal's signed
    distances as the engine asks for them."""
    lay = eng._last_layout
    gm = pin.GeometryModel()
    slot: dict = {}
    for e, el in enumerate(eng._elements):
        H = eng._elem_local[e]
        go = pin.GeometryObject(
            f"e{e}",
            int(eng._elem_joint[e]),
            pin.SE3(H[:3, :3].copy(), H[:3, 3].copy()),
            el.geometry,
        )
        slot[("e", e)] = gm.addGeometryObject(go)
    for b_i, block in enumerate(lay.blocks):
        if block.e2 is not None:  # the self pairs
            for a, c in zip(block.e1.tolist(), block.e2.tolist()):
                gm.addCollisionPair(pin.CollisionPair(slot[("e", a)], slot[("e", c)]))
            continue
        ob = next(o for o in eng._obs_order if o.block is block)
        ids = []
        for k, sh in enumerate(ob.shapes):
            H = sh.placement
            go = pin.GeometryObject(
                f"{ob.oid}.{k}", 0, pin.SE3(H[:3, :3].copy(), H[:3, 3].copy()), sh.geometry
            )
            ids.append(gm.addGeometryObject(go))
        n_sh = len(ob.shapes)
        for t, a in enumerate(block.e1.tolist()):
            gm.addCollisionPair(pin.CollisionPair(slot[("e", a)], ids[t % n_sh]))
    gd = pin.GeometryData(gm)
    for req in gd.distanceRequests:
        configure_request(req)
    return gm, gd


def bench_one(robot: RobotModel, obstacles: list[list[SSV]], evals: int, keep_gc: bool) -> dict:
    rca = default_config().controller.rca
    detail = (rca.self_pairs.activation, rca.obstacle.activation)
    eng = DistanceEngine(robot)
    eng_rca = DistanceEngine(robot, obstacle_activation=rca.obstacle.activation)
    t0 = time.perf_counter()
    for i, ssvs in enumerate(obstacles):
        eng.set_obstacle(f"o{i}", ssvs)
    set_ms = (time.perf_counter() - t0) * 1e3
    for i, ssvs in enumerate(obstacles):
        eng_rca.set_obstacle(f"o{i}", ssvs)
    q0 = standing_configuration(robot)
    rng = np.random.default_rng(1)
    qs = [
        pin.integrate(
            robot.model, q0, np.r_[np.zeros(6), rng.uniform(-1e-3, 1e-3, robot.model.nv - 6)]
        )
        for _ in range(16)
    ]
    res = eng.evaluate(qs[0])  # first call: obstacle arrays and the broadphase tree are built here
    model, data_rca = robot.model, eng_rca.data
    for q in qs:
        eng.evaluate(q)
        pin.computeJointJacobians(model, data_rca, q)
        eng_rca.evaluate_data(data_rca, detail)
    eng.evaluate(q0)
    gm, gd = peer_geometry(eng)
    data_peer = model.createData()
    times: list[float] = []
    times_rca: list[float] = []
    times_peer: list[float] = []
    gc.collect()
    if not keep_gc:
        gc.disable()
    try:
        pc = time.perf_counter
        jac, dist, evaluate, evaluate_data = (
            pin.computeJointJacobians,
            pin.computeDistances,
            eng.evaluate,
            eng_rca.evaluate_data,
        )
        for k in range(evals):
            q = qs[k & 15]
            t = pc()
            evaluate(q)
            t1 = pc()
            jac(model, data_rca, q)
            evaluate_data(data_rca, detail)
            t2 = pc()
            dist(model, data_peer, gm, gd, q)
            jac(model, data_peer, q)
            t3 = pc()
            times.append(t1 - t)
            times_rca.append(t2 - t1)
            times_peer.append(t3 - t2)
    finally:
        gc.enable()
    # a separate profiled pass for the stage breakdown
    eng.profile = True
    stage = {s: [] for s in STAGES}
    for k in range(min(evals, 1000)):
        eng.evaluate(qs[k & 15])
        p = eng.last_profile
        for s in STAGES:
            stage[s].append(getattr(p, s))
    calls = eng.last_profile.narrow_calls
    out = {
        "obstacles": len(obstacles),
        **_stats(times),
        "rca": _stats(times_rca),
        "peer": _stats(times_peer),
        "peer_pairs": len(gm.collisionPairs),
        "active_pairs": len(res),
        "active_obstacles": res.obstacles_active,
        "narrow_calls": calls,
        "set_obstacles_ms": set_ms,
        "stages_median_us": {s: float(np.median(stage[s]) * 1e6) for s in STAGES},
        "compiled": eng.use_fast,
    }
    out["ratio_full"] = out["median_us"] / out["peer"]["median_us"]
    out["ratio_rca"] = out["rca"]["median_us"] / out["peer"]["median_us"]
    out["per_call_us"] = out["stages_median_us"]["narrow"] / calls if calls else 0.0
    out["per_pair_us"] = out["median_us"] / len(res)
    obs = res.d[res.kind == OBSTACLE]
    out["min_obstacle_distance_m"] = float(obs.min()) if len(obs) else None
    return out


def run(evals: int, keep_gc: bool, counts: Sequence[int] = OBSTACLE_COUNTS) -> dict:
    robot = RobotModel.load()
    q0 = standing_configuration(robot)
    first = exp1_obstacle(robot, q0)
    others = random_obstacles(max(counts) - 1 if max(counts) > 1 else 0, q0[:3])
    results = []
    for n in counts:
        obstacles = ([first] + others[: n - 1]) if n else []
        results.append(bench_one(robot, obstacles, evals, keep_gc))
    by = {r["obstacles"]: r for r in results}
    return {
        "results": results,
        "ratio_1000_over_1": (
            by[1000]["median_us"] / by[1]["median_us"] if 1 in by and 1000 in by else None
        ),
        "target_ratio": TARGET_RATIO,
        "evals": evals,
        "gc_during_timing": keep_gc,
        "targets_us": {str(k): v for k, v in TARGETS_US.items()},
        "machine": {
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "loadavg": list(os.getloadavg()),
        },
    }


def _meets(r: dict) -> str:
    t = TARGETS_US.get(r["obstacles"])
    if not t:
        return ""
    ok = all(r[k] <= v for k, v in t.items())
    return (
        ("meets" if ok else "MISSES")
        + " target "
        + ", ".join(f"{k.split('_')[0]} <= {v:.0f}" for k, v in t.items())
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="lola bench distance", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument(
        "--evals",
        type=int,
        default=2000,
        help="timed evaluations per obstacle count (default 2000)",
    )
    parser.add_argument(
        "--gc", action="store_true", help="keep the garbage collector on while timing"
    )
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.evals < 1:
        parser.error(f"--evals must be >= 1, got {args.evals}")
    r = run(args.evals, args.gc)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    m = r["machine"]
    print(
        f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, load {m['loadavg'][0]:.2f}"
    )
    print(
        f"one full evaluation (kinematics, all pairs, witness points, gradients), {r['evals']} "
        "evaluations each"
        f"{'' if r['gc_during_timing'] else ', gc off'}"
    )
    print(
        f"{'obstacles':>9} {'active':>6} {'pairs':>5} {'calls':>5} {'median us':>9} "
        f"{'p99 us':>8} {'max us':>8}"
        f" {'us/call':>7} {'us/pair':>7}"
    )
    for x in r["results"]:
        print(
            f"{x['obstacles']:>9} {x['active_obstacles']:>6} {x['active_pairs']:>5} "
            f"{x['narrow_calls']:>5}"
            f" {x['median_us']:>9.1f} {x['p99_us']:>8.1f} {x['max_us']:>8.1f} "
            f"{x['per_call_us']:>7.2f}"
            f" {x['per_pair_us']:>7.2f}  {_meets(x)}"
        )
    print(
        f"{'obstacles':>9} {'peer pairs':>10} {'peer med':>8} {'peer p99':>8} {'RCA med':>8} "
        f"{'RCA p99':>8} {'full/peer':>9} {'RCA/peer':>8}"
    )
    for x in r["results"]:
        print(
            f"{x['obstacles']:>9} {x['peer_pairs']:>10} {x['peer']['median_us']:>8.1f} "
            f"{x['peer']['p99_us']:>8.1f} {x['rca']['median_us']:>8.1f} {x['rca']['p99_us']:>8.1f}"
            f" {x['ratio_full']:>9.2f} {x['ratio_rca']:>8.2f}"
        )
    one = next((x for x in r["results"] if x["obstacles"] == 1), None)
    if one:
        t = r["target_ratio"]
        ok = one["ratio_full"] <= t["full"] and one["ratio_rca"] <= t["rca"]
        print(
            f"1 obstacle: full/peer {one['ratio_full']:.2f} (target <= {t['full']}), RCA/peer "
            f"{one['ratio_rca']:.2f} (<= {t['rca']}): {'meets' if ok else 'MISSES'}"
        )
    if r["ratio_1000_over_1"] is not None:
        x = r["ratio_1000_over_1"]
        print(
            f"1000 obstacles / 1 obstacle (full, median): {x:.2f} (target <= "
            f"{TARGET_1000_OVER_1}): {'meets' if x <= TARGET_1000_OVER_1 else 'MISSES'}"
        )
    print(
        "peer = pin.computeDistances(model, data, gm, gd, q) + pin.computeJointJacobians on the "
        "same element pairs;"
    )
    print(
        "RCA = computeJointJacobians + evaluate_data(data, (d_self, d_obstacle)) with the RCA's "
        f"activation distances; compiled loops: {'yes' if one and one['compiled'] else 'no'}"
    )
    print("stage medians (us):  " + "  ".join(f"{s:>8}" for s in STAGES))
    for x in r["results"]:
        st = x["stages_median_us"]
        print(f"  {x['obstacles']:>5} obstacles:    " + "  ".join(f"{st[s]:8.1f}" for s in STAGES))
    print(
        "active = obstacles past the BBL check, pairs = evaluated pairs (14 self + 8 per active "
        "obstacle),"
    )
    print(
        "calls = coal narrow-phase calls (element pairs), us/call = narrow stage / calls, "
        "us/pair = median / pairs"
    )
    if one and one["min_obstacle_distance_m"] is not None:
        print(f"Exp. 1 obstacle: closest segment {one['min_obstacle_distance_m']:.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
