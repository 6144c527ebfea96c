"""The perception timeline: lifetimes, motion, latency, noise and change events, against
hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception_stub.ssv_fit import ssv_set_distance
from perception_stub.timeline import Timeline, TimelineError
from rt_core import messages
from rt_core.model.ssv_model import SSV
from rt_core.world.objects import RealObject
from rt_core.world.scenario import load_scenario

HAND = (SSV("line", np.array([[1.0, -0.1, 0.05], [1.0, 0.1, 0.05]]), 0.08),)


def objects() -> list[RealObject]:
    return [
        RealObject("still", "box", (0.1, 0.3, 0.1), [1.0, 0.0, 0.0], ssv=HAND),
        RealObject("late", "cylinder", (0.05, 0.2), [2.0, 0.5, 0.0], appear_at=1.0, vanish_at=3.0),
        RealObject(
            "mover",
            "sphere",
            (0.1,),
            [0.0, 1.0, 0.0],
            yaw=0.3,
            appear_at=0.5,
            velocity=[0.2, -0.1, 0.0],
        ),
        RealObject(
            "yawed", "prism", (0.09, 0.13, 0.3), [1.5, -0.4, 0.0], yaw=1.1, velocity=[0.0, 0.1, 0.0]
        ),
    ]


def test_existence_follows_appear_and_vanish() -> None:
    tl = Timeline(objects())
    ids = lambda t: [o.id for o in tl.world_objects(t)]  # noqa: E731
    assert ids(0.0) == ["still", "yawed"]
    assert ids(0.5) == ["mover", "still", "yawed"]
    assert ids(1.0) == ["late", "mover", "still", "yawed"]
    assert ids(2.999) == ["late", "mover", "still", "yawed"]
    assert ids(3.0) == ["mover", "still", "yawed"]


def test_pose_is_position_plus_velocity_times_age() -> None:
    tl = Timeline(objects())
    mover = {o.id: o for o in tl.world_objects(2.5)}["mover"]
    np.testing.assert_allclose(mover.position, [0.4, 0.8, 0.0])  # 2 s at (0.2, -0.1, 0)
    assert mover.yaw == 0.3
    # the sphere's top is at 2 R above the footprint centre
    assert mover.signed_distance(np.array([0.4, 0.8, 0.2])) == pytest.approx(0.0, abs=1e-12)


def test_hand_made_ssvs_are_used_and_moved_with_the_object() -> None:
    moving = RealObject(
        "m",
        "box",
        (0.1, 0.3, 0.1),
        [1.0, 0.0, 0.0],
        appear_at=1.0,
        velocity=[0.5, 0.0, 0.1],
        ssv=HAND,
    )
    tl = Timeline([moving])
    (obs,) = tl.snapshot(3.0).obstacles
    assert obs.source == "hand" and obs.stamp == 3.0
    np.testing.assert_allclose(obs.ssvs[0].points, HAND[0].points + [1.0, 0.0, 0.2])
    assert obs.ssvs[0].radius == HAND[0].radius


def test_fitted_ssvs_cover_the_moved_and_yawed_object() -> None:
    tl = Timeline(objects(), max_ssvs=2)
    snap = {o.id: o for o in tl.snapshot(4.0).obstacles}
    assert snap["yawed"].source == "fit" and snap["mover"].source == "fit"
    # the prism at t = 4: footprint centre (1.5, -0.4 + 0.4, 0), local axes turned by 1.1 rad
    c, s = math.cos(1.1), math.sin(1.1)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    d, w, h = 0.09, 0.13, 0.3
    local = np.array(
        [[sx * d / 2, y, z] for sx in (-1, 1) for (y, z) in ((-w / 2, 0), (w / 2, 0), (0, h))]
    )
    corners = local @ R.T + [1.5, 0.0, 0.0]
    assert np.all(ssv_set_distance(corners, snap["yawed"].ssvs) <= 1e-12)
    # ... and not somewhere else: a point 0.1 m above the apex is outside
    assert ssv_set_distance(np.array([[1.5, 0.0, 0.4]]), snap["yawed"].ssvs)[0] > 0
    # the sphere at t = 4: centre (0.7, 0.65, 0.1)
    top = np.array([[0.7, 0.65, 0.2], [0.8, 0.65, 0.1], [0.7, 0.55, 0.1]])
    assert np.all(ssv_set_distance(top, snap["mover"].ssvs) <= 1e-12)


def test_hand_made_ssvs_can_be_replaced_by_fits() -> None:
    tl = Timeline(objects(), use_hand_made=False)
    still = {o.id: o for o in tl.snapshot(0.0).obstacles}["still"]
    assert still.source == "fit" and still.ssvs[0].kind == "triangle"


def test_latency_delays_appearance_and_reports_the_old_pose() -> None:
    tl = Timeline(objects(), latency=0.2)
    assert "late" not in tl.snapshot(1.1).ids and "late" in tl.snapshot(1.2).ids
    assert "late" in tl.snapshot(3.1).ids and "late" not in tl.snapshot(3.2).ids
    mover = {o.id: o for o in tl.snapshot(2.7).obstacles}["mover"]
    assert mover.stamp == pytest.approx(2.5)
    centre = mover.ssvs[0].points[0]
    np.testing.assert_allclose(centre, [0.4, 0.8, 0.1], atol=1e-12)  # where it was at 2.5 s


def test_noise_keeps_the_ssvs_conservative() -> None:
    sigma, k = 0.01, 3.0
    clean = Timeline(objects())
    noisy = Timeline(objects(), noise_std=sigma, noise_clip=k, seed=7)
    rng = np.random.default_rng(0)
    for t in np.linspace(0.0, 5.0, 11):
        for a, b in zip(clean.snapshot(t).obstacles, noisy.snapshot(t).obstacles):
            assert a.id == b.id
            for sa, sb in zip(a.ssvs, b.ssvs):
                assert sb.radius == pytest.approx(sa.radius + k * sigma)
                assert np.all(np.linalg.norm(sb.points - sa.points, axis=1) <= k * sigma + 1e-15)
                # points of the clean SSV (core points swept by r) lie in the noisy one
                lam = rng.dirichlet(np.ones(len(sa.points)), 200)
                u = rng.normal(size=(200, 3))
                u *= sa.radius / np.linalg.norm(u, axis=1, keepdims=True)
                pts = lam @ sa.points + u
                assert np.all(ssv_set_distance(pts, (sb,)) <= 1e-12)


def test_noise_is_gaussian_with_the_given_std_and_reproducible() -> None:
    sigma = 0.02
    obj = [RealObject("ball", "sphere", (0.1,), [0.0, 0.0, 0.0])]
    tl = Timeline(obj, noise_std=sigma, noise_clip=50.0, seed=3)
    e = np.array(
        [
            tl.snapshot(t).obstacles[0].ssvs[0].points[0] - [0, 0, 0.1]
            for t in np.arange(2000) * 0.01
        ]
    )
    assert e.mean(axis=0) == pytest.approx([0, 0, 0], abs=4 * sigma / math.sqrt(2000))
    assert e.std(axis=0) == pytest.approx([sigma] * 3, rel=0.06)
    again = Timeline(obj, noise_std=sigma, noise_clip=50.0, seed=3)
    other = Timeline(obj, noise_std=sigma, noise_clip=50.0, seed=4)
    p = lambda tl_, t: tl_.snapshot(t).obstacles[0].ssvs[0].points  # noqa: E731
    np.testing.assert_array_equal(p(tl, 1.23), p(again, 1.23))
    assert not np.array_equal(p(tl, 1.23), p(other, 1.23))


def test_events_and_next_change() -> None:
    tl = Timeline(objects(), latency=0.1)
    ev = tl.events(0.0, 1.2)
    assert [(e.kind, e.id) for e in ev] == [
        ("appear", "still"),
        ("appear", "yawed"),
        ("appear", "mover"),
        ("appear", "late"),
        ("move", "mover"),
        ("move", "yawed"),
    ]
    assert [e.t for e in ev] == pytest.approx([0.1, 0.1, 0.6, 1.1, 1.2, 1.2])
    assert [(e.kind, e.id) for e in tl.events(1.2, 1.3)] == [("move", "mover"), ("move", "yawed")]
    ev = tl.events(3.0, 3.2)
    assert ("vanish", "late") in [(e.kind, e.id) for e in ev]
    assert [e for e in ev if e.kind == "vanish"][0].t == pytest.approx(3.1)
    assert tl.next_change(0.0) == pytest.approx(0.1)
    assert tl.next_change(0.1) == pytest.approx(0.6)
    assert tl.next_change(0.6) == pytest.approx(1.1)
    assert tl.next_change(3.1) == math.inf
    assert tl.change_times() == pytest.approx([0.1, 0.6, 1.1, 3.1])
    still = Timeline([objects()[0]])
    assert still.events(0.5, 1.0) == []  # nothing changes for a static, long-present object


def test_run_time_objects_can_be_added_and_ended() -> None:
    tl = Timeline()
    tl.add(RealObject("cli", "box", (0.2, 0.2, 0.2), [1, 0, 0], appear_at=2.0))
    assert tl.snapshot(2.5).ids == ("cli",)
    tl.end("cli", 4.0)
    assert tl.snapshot(4.0).ids == ()
    assert [e.kind for e in tl.events(3.5, 4.5)] == ["vanish"]
    with pytest.raises(TimelineError, match="already on the timeline"):
        tl.add(RealObject("cli", "sphere", (0.1,), [0, 0, 0]))
    with pytest.raises(TimelineError, match="no object 'x'"):
        tl.end("x", 1.0)


def test_messages_validate_against_the_channel_schemas() -> None:
    tl = Timeline.from_scenario(load_scenario("exp1"))
    tl.add(RealObject("mover", "cylinder", (0.05, 0.2), [0, 1, 0], velocity=[0.1, 0, 0]))
    world = messages.message(
        "world_objects", 1.0, source="scenario", **tl.world_message_fields(1.0)
    )
    got = messages.validate(world, messages.KEY_WORLD_OBJECTS)
    back = {o["id"]: RealObject.from_message(o, 1.0) for o in got["objects"]}
    np.testing.assert_allclose(back["mover"].position, [0.1, 1.0, 0.0])
    np.testing.assert_allclose(back["mover"].position_at(2.0), tl.world_objects(2.0)[1].position)
    obst = messages.message(
        "obstacles", 1.0, source="perception", **tl.snapshot(1.0).message_fields()
    )
    got = messages.validate(obst, messages.KEY_OBSTACLES)
    ssvs = messages.obstacle_ssvs(got)
    np.testing.assert_allclose(
        ssvs["box"][0].points, load_scenario("exp1").objects[0].ssv[0].points
    )


def test_bad_parameters_are_named() -> None:
    with pytest.raises(TimelineError, match="latency must be a finite number >= 0"):
        Timeline(latency=-0.1)
    with pytest.raises(TimelineError, match="noise_std"):
        Timeline(noise_std=float("nan"))
    with pytest.raises(TimelineError, match="noise_clip must be > 0"):
        Timeline(noise_std=0.01, noise_clip=0.0)
    with pytest.raises(TimelineError, match="seed"):
        Timeline(seed=-1)
    with pytest.raises(TimelineError, match="t0 <= t1"):
        Timeline().events(2.0, 1.0)
