"""Moving obstacles: the velocity on the wire, perception's estimate of it, the volumes the planner
and the RCA hold (rt_core.model.obstacle_motion, planner.moving_obstacles).

References: the swept volume's boxes and lane extents against the boxes of the obstacle sampled
densely along its motion; perception's estimate against the scenario's true velocity; the
planner's meeting window against the time the commanded walk's feet reach a crossing object,
worked out by hand; the planner's re-planning count against two reports of the same motion.
"""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest
from hand_scenes import one_box

from perception_stub.timeline import Timeline
from planner.moving_obstacles import GRID, Schedule, meeting_window
from planner.obstacle_boxes import ObstacleSet, ssv_extent
from planner.service import StepPlanner
from rt_core import messages as msgs
from rt_core.config import default_config
from rt_core.model.obstacle_motion import MovingSSVs, moving, swept
from rt_core.model.ssv_model import SSV
from rt_core.walking.step_sequence import WalkCommand
from rt_core.world.objects import RealObject
from rt_core.world.obstacle_union import obstacle_union

RNG = np.random.default_rng(7)


def _random_ssv(kind: str) -> SSV:
    n = {"point": 1, "line": 2, "triangle": 3}[kind]
    return SSV(kind, RNG.uniform(-0.3, 0.3, (n, 3)) + [1.0, 0.2, 0.2], float(RNG.uniform(0, 0.05)))


@pytest.mark.parametrize("kind", ["point", "line", "triangle"])
def test_swept_boxes_are_the_union_of_the_sampled_motion(kind: str) -> None:
    for _ in range(20):
        ssvs = (_random_ssv(kind), _random_ssv("triangle"))
        d = RNG.uniform(-0.4, 0.4, 3)
        sw = swept(ssvs, d)
        for _ in range(5):
            ox, oy, psi = RNG.uniform(-1, 1), RNG.uniform(-1, 1), RNG.uniform(-math.pi, math.pi)
            got = np.array(ssv_extent(sw, ox, oy, psi))
            samples = np.array(
                [
                    ssv_extent([SSV(s.kind, s.points + f * d, s.radius) for s in ssvs], ox, oy, psi)
                    for f in np.linspace(0.0, 1.0, 41)
                ]
            )
            want = np.r_[samples[:, ::2].min(axis=0), samples[:, 1::2].max(axis=0)]
            want = want[[0, 3, 1, 4, 2, 5]]  # (x0, x1, y0, y1, z0, z1)
            np.testing.assert_allclose(got, want, atol=1e-9)


def test_swept_lane_extents_hold_every_sampled_position() -> None:
    """A box crossing a thin lane: at both ends of its motion it lies outside the lane, so two
    copies would show nothing there; the swept set's strip extent is the union over the motion."""
    box = (SSV("triangle", np.array([[0.9, 0.3, 0.1], [1.1, 0.3, 0.1], [1.0, 0.5, 0.1]]), 0.02),)
    d = np.array([0.0, -0.8, 0.0])  # from y 0.3..0.5 to -0.5..-0.3, across y = 0
    frames = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.2]])
    x0, x1 = ObstacleSet({"b": swept(box, d)}).strip_extents([0], frames, -0.05, 0.05)
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for f in np.linspace(0.0, 1.0, 401):
        moved = [SSV(s.kind, s.points + f * d, s.radius) for s in box]
        a, b = ObstacleSet({"b": moved}).strip_extents([0], frames, -0.05, 0.05)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    assert np.all(np.isfinite(lo))
    np.testing.assert_allclose(x0, lo, atol=2e-3)  # the sampling's resolution
    np.testing.assert_allclose(x1, hi, atol=2e-3)
    assert np.all(x0 <= lo + 1e-9) and np.all(x1 >= hi - 1e-9)  # conservative


def test_moving_ssvs_positions_covering_and_pickling() -> None:
    s = SSV("point", np.array([[1.0, 0.0, 0.1]]), 0.1)
    m = MovingSSVs((s,), 2.0, [0.1, -0.2, 0.0])
    np.testing.assert_allclose(m.at(3.0)[0].points, [[1.1, -0.2, 0.1]])
    cover = m.covering(2.0, 2.5)[0]
    for t in np.linspace(2.0, 2.5, 11):  # every position's sphere inside the covering sphere
        p = m.at(t)[0].points[0]
        assert np.linalg.norm(p - cover.points[0]) + s.radius <= cover.radius + 1e-12
    back = pickle.loads(pickle.dumps(m))  # the bridge pickles obstacles to the loop
    assert isinstance(back, MovingSSVs) and back.stamp == 2.0 and len(back) == 1
    np.testing.assert_array_equal(back[0].points, s.points)
    np.testing.assert_array_equal(back.velocity, m.velocity)
    assert type(moving((s,), 1.0, None)) is tuple and type(moving((s,), 1.0, [0, 0, 0])) is tuple


def _snapshot(velocity=None, stamp=1.0) -> dict:
    item = {
        "id": "ball",
        "parts": [{"type": "point", "points": [[1.0, 0.0, 0.1]], "radius": 0.1}],
        "stamp": stamp,
    }
    if velocity is not None:
        item["velocity"] = velocity
    return msgs.message("obstacles", stamp, source="perception", obstacles=[item])


def _wire(msg: dict) -> dict:
    return msgs.decode(msgs.encode(msg, check=False), msgs.KEY_OBSTACLES)


def test_the_velocity_on_the_wire() -> None:
    got = msgs.obstacle_ssvs(_wire(_snapshot([0.1, 0.0, 0.0])))["ball"]
    assert isinstance(got, MovingSSVs) and got.stamp == 1.0
    np.testing.assert_array_equal(got.velocity, [0.1, 0.0, 0.0])
    plain = msgs.obstacle_ssvs(_wire(_snapshot()))["ball"]
    assert not isinstance(plain, MovingSSVs)
    with pytest.raises(msgs.MessageError, match=r"obstacles\[0\]\.velocity"):
        _wire(_snapshot([50.0, 0.0, 0.0]))
    with pytest.raises(msgs.MessageError, match=r"velocity"):
        _wire(_snapshot([0.1, 0.0]))


def test_perception_estimates_the_velocity_from_its_sensing() -> None:
    v = np.array([0.05, -0.12, 0.0])
    objs = [
        RealObject("box", "box", (0.2, 0.3, 0.1), np.array([2.0, 0.5, 0.0]), 0.3, velocity=v),
        RealObject("late", "sphere", (0.1,), np.array([1.0, 0.0, 0.0]), velocity=v, appear_at=2.0),
        RealObject("still", "cylinder", (0.1, 0.2), np.array([1.5, -0.5, 0.0])),
    ]
    tl = Timeline(objs, velocity_window=0.5)
    snap = {o.id: o for o in tl.snapshot(3.0).obstacles}
    np.testing.assert_allclose(snap["box"].velocity, v, atol=1e-12)
    np.testing.assert_allclose(snap["late"].velocity, v, atol=1e-12)
    assert snap["still"].velocity is None
    assert "velocity" not in snap["still"].to_message()
    # just appeared: under a tenth of the window of sensing, no estimate yet
    assert {o.id: o for o in tl.snapshot(2.03).obstacles}["late"].velocity is None
    assert Timeline(objs, velocity_window=0.0).snapshot(3.0).obstacles[0].velocity is None
    # with noise the estimate is a finite difference of two noisy sensings: bounded by
    # 2 * clip * std / window per component, and a standing object gets one as well
    noisy = Timeline(objs, velocity_window=0.5, noise_std=0.002, seed=3)
    sn = {o.id: o for o in noisy.snapshot(3.0).obstacles}
    bound = 2 * 3.0 * 0.002 / 0.5
    assert np.max(np.abs(np.subtract(sn["box"].velocity, v))) <= bound
    assert np.max(np.abs(sn["still"].velocity)) <= bound


def test_the_meeting_window_of_an_object_crossing_the_path() -> None:
    """Feet standing at x 0 until t 1, then walking +x at 0.3 m per 1 s step (the swing foot's
    way from x - 0.3 to x + 0.3, the stance foot at x). An object crossing the path at x = 1.5
    from y = -2 at 0.5 m/s is on the path (y = 0) at t = 4; with rho + reach = 0.4 it meets the
    feet while its centre is within 0.4 m of the feet's ways."""
    t0 = np.r_[0.0, np.arange(1.0, 11.0)]
    xs = np.r_[0.0, 0.3 * np.arange(1, 11)]
    a = np.column_stack([np.r_[0.0, xs[:-1] - 0.3], np.zeros(11)])
    b = np.column_stack([np.r_[0.0, xs[:-1] + 0.3], np.zeros(11)])
    s = np.column_stack([np.r_[0.0, xs[:-1]], np.zeros(11)])
    sched = Schedule(t0, np.r_[t0[1:], 11.0], a, b, s)
    obj = MovingSSVs((SSV("point", np.array([[1.5, -2.0, 0.1]]), 0.1),), 0.0, [0.0, 0.5, 0.0])
    t_a, t_b = meeting_window(obj, sched, 0.3, 0.0)
    # by hand: over step 4, t in [4, 5), the swing foot's way is x 0.6 .. 1.2 and the stance
    # foot at 0.9: the centre (1.5, 0.5 (t - 4)) is 0.3 m beyond the way's end, within 0.4 while
    # |y| <= sqrt(0.4^2 - 0.3^2) = 0.265, t <= 4.529. In step 3 (x 0.3 .. 0.9) it is 0.6 m away,
    # in step 5 (x 0.9 .. 1.5) |y| >= 0.5: never. On the 0.05 s grid: [4.0, 4.5]
    assert t_a == pytest.approx(4.0) and t_b == pytest.approx(GRID * math.floor(4.529 / GRID))
    far = MovingSSVs((SSV("point", np.array([[1.5, -9.0, 0.1]]), 0.1),), 0.0, [0.0, 0.1, 0.0])
    assert meeting_window(far, sched, 0.3, 0.0) is None


def test_the_planner_does_not_re_plan_for_a_motion_it_predicted() -> None:
    cfg = default_config()
    cmd = WalkCommand(n_steps=10, step_length=0.3)
    planner = StepPlanner(cmd, cfg.planner.pattern, config=cfg.planner)
    v = np.array([0.0, 0.1, 0.0])

    def report(stamp: float) -> dict:
        box = SSV("point", np.array([[1.6, -0.6, 0.05]]) + v * stamp, 0.05)
        return {"ball": MovingSSVs((box,), stamp, v)}

    planner.set_obstacles(report(0.0))
    planner.sequence  # plans
    replans = planner.replans
    for k in range(1, 10):  # the same motion reported at 20 Hz
        planner.set_obstacles(report(0.05 * k))
        planner.sequence
    assert planner.replans == replans
    # a changed motion is planned for
    planner.set_obstacles({"ball": MovingSSVs(report(0.5)["ball"], 0.5, [0.0, 0.3, 0.0])})
    planner.sequence
    assert planner.replans == replans + 1


def test_perception_payloads_carry_the_velocity_and_standing_snapshots_still_repeat() -> None:
    """The process's own encoding (items spliced with their stamps): a moving object decodes as
    ``MovingSSVs`` with its true velocity, in snapshots and in changes; a world of standing
    objects still takes the repeats' fast path."""
    from perception_stub.main import PerceptionWorld
    from perception_stub.payloads import SnapshotPayloads
    from rt_core.messages import repeats

    v = np.array([0.1, -0.05, 0.0])
    objs = [
        RealObject("ball", "sphere", (0.1,), np.array([1.0, 0.5, 0.0]), velocity=v),
        RealObject("box", "box", (0.2, 0.3, 0.1), np.array([2.0, -0.5, 0.0])),
    ]
    p = SnapshotPayloads(PerceptionWorld(Timeline(objs, velocity_window=0.5)), "perception")
    snap = msgs.obstacle_ssvs(msgs.decode(p.obstacles_payload(2.0, seq=1), msgs.KEY_OBSTACLES))
    assert isinstance(snap["ball"], MovingSSVs) and not isinstance(snap["box"], MovingSSVs)
    np.testing.assert_allclose(snap["ball"].velocity, v, atol=1e-12)
    change = msgs.decode(p.changes_payload(2.05, 2, 1), msgs.KEY_OBSTACLE_CHANGES)
    moved = msgs.obstacle_ssvs(change)["ball"]
    np.testing.assert_allclose(moved.velocity, v, atol=1e-12)
    assert moved.stamp == pytest.approx(2.05)
    # through the receivers' union (bridge, planner): the snapshot, then the change
    union = obstacle_union()
    assert (
        union.offer(msgs.decode(p.obstacles_payload(2.1, seq=3), msgs.KEY_OBSTACLES), 2.1) is None
    )
    union.update(2.1)
    assert (
        union.offer(msgs.decode(p.changes_payload(2.15, 4, 3), msgs.KEY_OBSTACLE_CHANGES), 2.15)
        is None
    )
    up = union.update(2.15)
    held = (up.items or up.changed)["ball"]
    assert isinstance(held, MovingSSVs) and held.stamp == pytest.approx(2.15)
    np.testing.assert_allclose(held.velocity, v, atol=1e-12)

    still = SnapshotPayloads(PerceptionWorld(Timeline(objs[1:], velocity_window=0.5)), "p")
    repeats.REPEATS.clear()
    hits = repeats.REPEATS.hits
    for k in range(3):
        msgs.decode(still.obstacles_payload(2.0 + 0.05 * k), msgs.KEY_OBSTACLES)
    assert repeats.REPEATS.hits == hits + 2


def test_in_physics_moving_box_is_crossed_with_its_velocity_and_hit_without(tmp_path) -> None:
    """The built-in scene in lockstep on the realistic plant, against the simulator's truth:
    with the velocity every step completes without contact; planned from each snapshot's
    position alone (no velocity reported) the feet meet the box."""
    from lockstep_walk import walk_clear

    from deploy.lockstep import LockstepRun, RunOptions
    from deploy.report.build import build_report
    from rt_core.config import load_config
    from rt_core.world.scenario import load_scenario

    _, _, report = walk_clear("moving_box", tmp_path / "moving_box.mcap")
    assert {e["decision"] for e in report["ssta"]} <= {"both_feet", "beside"}
    sc = load_scenario("moving_box")
    cfg = load_config(sc.params).with_changes({"perception": {"velocity_window": 0.0}})
    rec = tmp_path / "no_velocity.mcap"
    LockstepRun(RunOptions(sc, record=rec, config=cfg)).run()
    collisions = build_report(rec)["collisions"]
    assert collisions["robot_obstacle_contacts"] > 0
    # the first contact's time, against the simulator's own contact lists (its 10 Hz truth,
    # which misses contacts shorter than its period): none listed before it
    from mcap.reader import make_reader

    with open(rec, "rb") as f:
        truth = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(["lola/sim/truth"])]
    touching = [
        t["t"] for t in truth if any(c["kind"] == "obstacle" for c in t.get("contacts", []))
    ]
    assert touching and 0.0 < collisions["first_contact_s"] <= touching[0]


def test_a_moving_obstacle_revises_a_step_once_not_at_every_report() -> None:
    """``moving_box`` planned as the lockstep run plans it: each step's plan 0.3 s before it
    begins, and at every 20 Hz report of the box the last plan offered for revision
    (``StepPlanner.revise`` with the time). Reports of one motion must not revise a step again
    and again; a changed plan may come once per step, when the schedule moves. (The process
    group revised each crossing step 15 times before the schedule stopped losing the step a
    revision re-plans; this in-process flow did not show that.)"""
    from rt_core.walking.pattern import CoMState
    from rt_core.walking.step_sequence import walk_command_from_spec
    from rt_core.world.scenario import load_scenario

    sc = load_scenario("moving_box")
    cfg = default_config()
    planner = StepPlanner(walk_command_from_spec(sc.walk), config=cfg.planner)
    tl = Timeline(sc.objects, velocity_window=cfg.perception.velocity_window)
    revisions: dict[int, int] = {}
    t, index, last, state = 0.0, 0, None, None
    while index < planner.n_plans and t < 20.0:
        if index == 0 or planner.step_start(index) - 0.3 <= t:
            state = None if index == 0 else CoMState.of_plan_end(last)
            last = planner.plan(index, state).plan
            index += 1
        planner.set_obstacles({o.id: o.moving_ssvs for o in tl.snapshot(t).obstacles})
        res = planner.revise(last, state, t)
        if res is not None:
            last = res.plan
            revisions[last.index] = revisions.get(last.index, 0) + 1
        t = round(t + 0.05, 9)
    assert index == planner.n_plans  # the whole walk planned
    assert revisions and max(revisions.values()) <= 1, revisions


def _stop_reasons(velocity: list[float]) -> tuple[list[str], StepPlanner, Timeline]:
    """The SSTA's stop entries for a wall (0.2 x 1.0 x 0.3 m: too high and too wide) 2 m ahead
    moving with ``velocity``, planned from perception's report at t = 0."""
    from rt_core.walking.step_sequence import walk_command_from_spec
    from rt_core.world.scenario import parse_scenario

    sc = parse_scenario(one_box([0.2, 1.0, 0.3], [2.0, 0.0, 0.0], velocity, oid="wall"))
    planner = StepPlanner(walk_command_from_spec(sc.walk))
    tl = Timeline(sc.objects, velocity_window=0.5)
    planner.set_obstacles({o.id: o.moving_ssvs for o in tl.snapshot(1.0).obstacles})
    entries = [e for es in planner.ssta_result().entries.values() for e in es]
    return [e["reason"] for e in entries if e["decision"] == "too_large"], planner, tl


def test_a_stop_says_when_an_obstacle_moves_into_the_standing_robot() -> None:
    """A wall coming at the robot at 0.1 m/s: the SSTA stops in front of it, and the stop's
    reason says the wall reaches the standing robot, at the time its straight-line motion gives:
    its near face (x - half depth - SSV radius) within the foothold margin of the nearer sole's
    toe, on the 0.05 s grid. A wall that stands or moves away gets no such note."""
    from rt_core.walking.step_sequence import SOLE_TOE

    reasons, planner, tl = _stop_reasons([-0.1, 0.0, 0.0])
    assert len(reasons) == 1 and "wall moves into the standing robot at t = " in reasons[0]
    t_note = float(reasons[0].split("at t = ")[1].split(" s")[0])
    stand = planner.sequence[-1]
    m = tl.snapshot(1.0).obstacles[0].moving_ssvs
    near_face = min(float(np.min(s.points[:, 0]) - s.radius) for s in m)
    toe = max(stand.feet_end[s].x for s in ("r", "l")) + SOLE_TOE
    t_meet = m.stamp + (near_face - toe - planner.ssta.limits.foothold_margin) / 0.1
    assert t_meet > stand.t_start
    assert t_meet <= t_note + 1e-9 and t_note - t_meet <= GRID + 0.05 + 1e-9
    assert "moves into" not in " ".join(_stop_reasons([0.0, 0.0, 0.0])[0])
    assert "moves into" not in " ".join(_stop_reasons([0.1, 0.0, 0.0])[0])
