"""Crowded worlds (issue 15): the simulator's pool, perception's payloads, the planner's corridor,
the ground truth's clearance, each against the straightforward version it replaces.

- the pool is sized from the scenario: 300 spheres beside the path (which ended the group at
  start-up with 8 slots per shape) are all held, and a run-time object beyond the headroom is
  refused by the perception service with a reason, as the simulator would count it;
- perception's payloads (kept encodings of unchanged objects) are byte for byte the encoded
  whole messages, through appearances, removals, moving objects, latency, SSV obstacles;
- the planner with the corridor plans every step of walks among obstacles as it plans with
  every obstacle (to the bit), and leaves out the crowd beside the path;
- the truth's clearance with its bounding-sphere prefilter equals the loop over every pair.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from deploy.crowd import crowd_scenario, crowd_scene
from perception_stub.main import SOURCE, PerceptionWorld
from perception_stub.payloads import SnapshotPayloads
from perception_stub.requests import AddObject, AddSSV, Remove
from perception_stub.timeline import Timeline
from planner.service import StepPlanner
from rt_core import messages as msgs
from rt_core.model.posture import standing_configuration
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import walk_command_from_spec
from rt_core.world.objects import RealObject
from rt_core.world.pool_capacity import mocap_demand, mocap_slots, static_objects
from rt_core.world.scenario import load_scenario
from simhost.host import SimHost
from tests.test_planner_equivalence import _max_diff


@pytest.fixture(scope="module")
def q0() -> np.ndarray:
    return standing_configuration(RobotModel.load(), com_height=0.97, width=0.22)


def test_the_crowd_scene_puts_its_objects_near_the_path_and_beside_it() -> None:
    raw = crowd_scene(1000, seed=3)
    objs = raw["object"]
    assert len(objs) == 1000 and len({o["id"] for o in objs}) == 1000
    lateral = np.array([abs(o["position"][1]) for o in objs])
    near = [o for o in objs if not o["id"].startswith("far")]
    assert len(near) == 20 and sum(o["id"].startswith("cross") for o in near) == 1
    assert np.all(lateral[20:] >= 1.5) and np.all(lateral[2:20] <= 0.8)
    assert {o["shape"] for o in objs} == {"box", "cylinder", "sphere"}
    assert crowd_scenario(100, seed=3).name == "crowd100"


def test_the_pool_holds_hundreds_of_objects_and_headroom_for_run_time_ones(q0) -> None:
    spheres = [
        RealObject(f"s{i}", "sphere", (0.05,), [0.1 * i, 1.0 + (i % 2), 0.0]) for i in range(300)
    ]
    rolling = RealObject("roll", "box", (0.1, 0.1, 0.1), [0, -2, 0], velocity=[0.1, 0, 0])
    host = SimHost(q0, known_objects=(*spheres, rolling), pool_slots=2)
    assert host.pool.capacity == {"box": 3, "cylinder": 2, "sphere": 2, "prism": 2}
    assert host.set_objects([*spheres, rolling]) == []
    assert len(host.pool.placed) == 301
    assert all(host.sim.model.geom_bodyid[host.pool.geom_of(s.id)] == 0 for s in spheres)
    extra = [RealObject(f"x{i}", "sphere", (0.05,), [i, -3, 0]) for i in range(3)]
    refused = host.set_objects([*spheres, rolling, *extra])  # 2 free sphere slots: one is left out
    assert len(refused) == 1 and "all 2 sphere slots" in refused[0]
    assert mocap_slots((*spheres, rolling), 2) == host.pool.capacity


def test_perception_refuses_a_run_time_object_the_pool_could_not_hold() -> None:
    scene = [
        RealObject("wall", "box", (0.1, 1.0, 0.5), [2, 0, 0]),
        RealObject("mover", "sphere", (0.1,), [3, 0, 0], velocity=[0.1, 0, 0]),
    ]
    w = PerceptionWorld(Timeline(scene), max_runtime=10, pool_headroom=1)
    assert w.pool_slots["sphere"] == 2 and w.pool_slots["box"] == 1
    add = AddObject(RealObject("b1", "box", (0.1, 0.1, 0.1), [1, 1, 0]))
    assert w.handle(add, 1.0)[0].ok
    reply, changed = w.handle(AddObject(RealObject("b2", "box", (0.1, 0.1, 0.1), [1, 2, 0])), 1.1)
    assert not reply.ok and not changed and reply.reason == "too_many"
    assert "1 box slot(s)" in reply.detail and "simulator.runtime_slots" in reply.detail
    ball = AddObject(RealObject("s1", "sphere", (0.1,), [1, 3, 0]))
    assert w.handle(ball, 1.2)[0].ok  # the moving scenario sphere has its own slot
    assert not w.handle(AddObject(RealObject("s2", "sphere", (0.1,), [1, 4, 0])), 1.3)[0].ok
    assert w.handle(Remove("b1"), 1.4)[0].ok
    assert w.handle(AddObject(RealObject("b3", "box", (0.1, 0.1, 0.1), [1, 5, 0])), 1.5)[0].ok
    demand = mocap_demand(w.timeline.objects, 1.5, {o.id for o in static_objects(scene)})
    assert demand == {"box": 1, "cylinder": 0, "sphere": 2, "prism": 0}


@pytest.mark.parametrize("latency", [0.0, 0.15])
def test_perception_payloads_are_the_encoded_messages(latency: float) -> None:
    scene = list(crowd_scenario(60, seed=1).objects) + [
        RealObject("late", "prism", (0.1, 0.3, 0.2), [1.0, 0.4, 0.0], appear_at=0.3),
        RealObject("gone", "cylinder", (0.05, 0.3), [2.0, -0.6, 0.0], vanish_at=0.5),
        RealObject("rolls", "sphere", (0.08,), [0.0, 2.0, 0.0], velocity=[0.2, 0.0, 0.0]),
    ]
    w = PerceptionWorld(Timeline(scene, latency=latency), max_runtime=10)
    p = SnapshotPayloads(w, SOURCE)
    ssv = (SSV("line", np.array([[1.0, 0.0, 0.1], [1.0, 0.3, 0.1]]), 0.05),)
    requests = {
        0.40: AddSSV("aaa", ssv),
        0.45: AddObject(RealObject("new", "box", (0.1, 0.2, 0.1), [1.5, 0.0, 0.0])),
        0.55: AddSSV("near05x", ssv),
        0.70: Remove("far0003"),
        0.80: Remove("aaa"),
    }
    for k in range(-3, 20):  # from before group time 0: the world of 0 is published then
        t = round(0.05 * k, 2)
        if t in requests:
            assert w.handle(requests[t], t)[0].ok
        world = msgs.encode(w.world_message(t), msgs.KEY_WORLD_OBJECTS)
        obstacles = msgs.encode(w.obstacles_message(t), msgs.KEY_OBSTACLES)
        assert p.world_payload(t) == world, t
        assert p.obstacles_payload(t) == obstacles, t
    assert p.encoded < 3 * 64 + 2 * 23  # the static objects once each, the moving one each time
    early = msgs.decode(p.obstacles_payload(-1.0), msgs.KEY_OBSTACLES)
    ids = {o["id"] for o in early["obstacles"]}
    assert early["t"] == -1.0  # the world of 0, sensed as at 0 (with a latency: not yet)
    assert {"near00", "far0000"} <= ids if latency == 0.0 else not ids & {"near00", "far0000"}


def _plans(sp: StepPlanner, snapshots) -> list:
    """Every step's plan message, with the obstacle snapshot of its time set before it."""
    out, state = [], None
    for i in range(10_000):
        sp.set_obstacles(snapshots(i))
        if i >= sp.n_plans:
            return out
        plan = sp.plan(i, state).plan
        state = CoMState.of_plan_end(plan)
        msg = plan.to_msg(stamp=0.0)
        out.append({k: v for k, v in msg.items() if k != "t"})
    raise AssertionError("the walk did not end")


@pytest.mark.parametrize("scene", ["crowd", "exp1", "late_box"])
def test_the_corridor_plans_as_every_obstacle_does(scene: str) -> None:
    if scene == "crowd":
        sc = crowd_scenario(300, seed=4, steps=10)
    elif scene == "late_box":
        sc = load_scenario("tests/scenarios/late_box.toml")
    else:
        sc = load_scenario(scene)
    tl = Timeline.from_scenario(sc)
    cmd = walk_command_from_spec(sc.walk)

    def snapshots(i: int) -> dict:
        t = i * cmd.step_time
        return {o.id: list(o.ssvs) for o in tl.snapshot(t).obstacles}

    with_corridor = StepPlanner(cmd)
    every = StepPlanner(cmd)
    every.corridor = None
    a, b = _plans(with_corridor, snapshots), _plans(every, snapshots)
    assert _max_diff(a, b) == 0.0
    if scene == "crowd":
        assert with_corridor.obstacles_given == 300 and len(with_corridor.obstacles) == 20
        assert any(p["ssta"] for p in a)  # the crossings were planned over


def test_the_corridor_of_a_turning_walk_keeps_what_its_feet_can_meet() -> None:
    spec = load_scenario("soak").walk
    sp = StepPlanner(walk_command_from_spec(spec))
    path, c = sp.ssta.path, sp.corridor
    rng = np.random.default_rng(2)
    us = rng.uniform(-1.0, sp.ssta.goal + 1.0, 400)
    frames = path.frames(us)
    side = rng.uniform(-1.5, 1.5, 400)
    pts = frames[:, :2] + side[:, None] * np.column_stack(
        [-np.sin(frames[:, 2]), np.cos(frames[:, 2])]
    )
    keep = c.near(pts, np.full(400, 0.02))
    must = np.abs(side) + 0.02 <= c.reach - 0.01  # within reach of the line near its own frame
    assert np.all(keep[must])
    assert not np.any(keep[np.abs(side) > 2.0 * c.reach + 0.5])


def test_the_truth_clearance_equals_the_loop_over_every_pair(q0) -> None:
    rng = np.random.default_rng(3)
    shapes = {"box": (0.2, 0.3, 0.25), "cylinder": (0.08, 0.4), "sphere": (0.1,)}
    shapes["prism"] = (0.1, 0.2, 0.3)
    names = list(shapes)
    objs = [
        RealObject(
            f"o{i}",
            names[i % 4],
            shapes[names[i % 4]],
            [rng.uniform(-1, 1.5), rng.uniform(-1, 1), 0.0],
            yaw=rng.uniform(-3, 3),
        )
        for i in range(40)
    ]
    objs.append(RealObject("m", "sphere", (0.1,), [0.0, 0.5, 0.0], velocity=[0.3, 0, 0]))
    host = SimHost(q0, known_objects=tuple(objs))
    host.set_objects(objs)
    m, d, tr = host.sim.model, host.sim.data, host.truth
    fromto = np.zeros(6)
    for k in range(60):
        d.qpos[0], d.qpos[1] = rng.uniform(-1.2, 1.6), rng.uniform(-1.2, 1.2)
        d.qpos[3:7] = [math.cos(k), 0.0, 0.0, math.sin(k)]
        d.qpos[7:] = q0[7:] + rng.normal(0.0, 0.3, 24)
        host.pool.advance(0.05 * k)
        mujoco.mj_forward(m, d)
        every = min(
            mujoco.mj_geomDistance(m, d, int(r), int(o), tr.params.clearance_max, fromto)
            for o in tr.obstacle_geoms
            for r in tr.robot_geoms
        )
        assert tr.clearance(d) == every, k


def test_the_robot_touches_a_static_slot_in_the_simulated_world(q0) -> None:
    """The simulated world's floor plane shares the world body with the static slots: a slot
    compiled without contact bits and enabled later made no contact there (MuJoCo 4.2)."""
    box = RealObject("box", "box", (0.4, 0.6, 0.3), [0.05, 0.0, 0.0], appear_at=1.0)
    host = SimHost(q0, known_objects=(box,))
    assert host.sim.model.geom_bodyid[host.pool._static["box"].geom] == 0
    m, d = host.sim.model, host.sim.data
    mujoco.mj_forward(m, d)
    assert host.truth.update(d)["contacts"] == []  # not there before it appears
    host.set_objects([box.at(1.0)])
    mujoco.mj_forward(m, d)
    contacts = host.truth.update(d)["contacts"]
    assert contacts and all("box" in pair for pair in contacts)


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    return type(a) is type(b) and a == b


def test_a_repeated_snapshot_decodes_as_in_full() -> None:
    from rt_core.messages import codec, repeats

    w = PerceptionWorld(Timeline(list(crowd_scenario(80, seed=2).objects), latency=0.1))
    w.ssv_obstacles["zz"] = (SSV("point", np.array([[1.0, 2.0, 0.3]]), 0.1),)
    p = SnapshotPayloads(w, SOURCE)
    r = repeats.REPEATS
    r.clear()
    for key, make in (
        (msgs.KEY_OBSTACLES, p.obstacles_payload),
        (msgs.KEY_WORLD_OBJECTS, p.world_payload),
    ):
        hits = r.hits
        for k in range(4):
            payload = make(1.0 + 0.05 * k)
            got = msgs.decode(payload, key)
            codec.REPEATS = False
            try:
                full = msgs.decode(payload, key)
            finally:
                codec.REPEATS = True
            assert _same(got, full), (key, k)
        assert r.hits == hits + 3  # every one after the first came from the kept one
        # a snapshot that differs elsewhere than in its times is decoded in full
        w.ssv_obstacles["zz"] = (SSV("point", np.array([[1.0, 2.5, 0.3]]), 0.1),)
        w.timeline.end("far0002", 1.2)
        changed = make(1.25)
        assert _same(msgs.decode(changed, key), msgs.decode(changed, key))
    # a bad time in a repeat is refused as the full decoding refuses it
    payload = p.obstacles_payload(2.0)
    msgs.decode(payload, msgs.KEY_OBSTACLES)
    again = bytearray(p.obstacles_payload(2.05))
    k = bytes(again).find(b"\xa5stamp\xcb") + 7
    again[k : k + 8] = b"\x7f\xf8\x00\x00\x00\x00\x00\x00"  # NaN
    with pytest.raises(msgs.MessageError):
        msgs.decode(bytes(again), msgs.KEY_OBSTACLES)


def test_the_recorder_writes_repeated_snapshots_as_json_dumps_does() -> None:
    import json

    from deploy.record.snapshot_json import SnapshotJSON

    w = PerceptionWorld(Timeline(list(crowd_scenario(50, seed=5).objects), latency=0.05))
    w.ssv_obstacles["b"] = (SSV("line", np.array([[1.0, 0.0, 0.1], [1.0, 0.2, 0.1]]), 0.05),)
    p, sj = SnapshotPayloads(w, SOURCE), SnapshotJSON()
    for k in range(5):
        if k == 3:
            w.timeline.end("near03", 1.1)
        t = 1.0 + 0.05 * k
        for key, payload in (
            (msgs.KEY_OBSTACLES, p.obstacles_payload(t)),
            (msgs.KEY_WORLD_OBJECTS, p.world_payload(t)),
        ):
            msg = msgs.decode(payload, key)
            want = json.dumps(msgs.to_jsonable(msg), separators=(",", ":"), allow_nan=False)
            assert sj.dumps(key, msg) == want, (key, k)
    assert sj.dumps(msgs.KEY_TRUTH, {"schema": "x"}) is None
