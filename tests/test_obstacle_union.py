"""The union over sources of obstacle and world snapshots (rt_core/world/obstacle_union.py), on
hand-made snapshots: what the controller's bridge, the planner and the simulator host keep. The
same with a real group and an independent client: tests/test_outside_client.py."""

from __future__ import annotations

from rt_core import messages as msgs
from rt_core.world.obstacle_union import obstacle_union, world_union
from rt_core.world.obstacle_watch import OBSTACLE_MAX_AGE

PART = {"type": "point", "points": [[1.0, 0.0, 0.1]], "radius": 0.05}


def snap(source: str, t: float, *ids: str, x: float = 1.0) -> dict:
    parts = [dict(PART, points=[[x, 0.0, 0.1]])]
    return msgs.message(
        "obstacles",
        t,
        source=source,
        obstacles=[{"id": i, "parts": parts, "stamp": t} for i in ids],
    )


def test_two_sources_at_20_hz_give_their_union_in_every_turn():
    """The issue's case: perception's empty snapshots no longer replace another source's."""
    u = obstacle_union()
    seen = []
    for k in range(100):  # 5 s of 2 ms turns of a receiver, both sources at 20 Hz, out of phase
        now = 0.002 * k * 25
        u.offer(snap("perception", now), now)
        u.offer(snap("eco", now + 0.02, "eco-1"), now + 0.02)
        upd = u.update(now + 0.02)
        assert upd is not None and upd.conflicts == [] and upd.expired == []
        seen.append(set(upd.items))
    assert all(s == {"eco-1"} for s in seen)
    assert set(u.ages(5.0)) == {"perception", "eco"}


def test_nothing_changed_no_update_and_a_repeated_snapshot_is_one():
    u = obstacle_union()
    assert u.update(0.0) is None
    assert u.offer(snap("perception", 0.1, "a"), 0.1) is None
    assert set(u.update(0.1).items) == {"a"}
    assert u.update(0.12) is None
    assert u.offer(snap("perception", 0.1, "a"), 0.13) is None  # a duplicate: accepted, idempotent
    assert set(u.update(0.13).items) == {"a"}


def test_a_silent_source_expires_after_the_age_limit_unless_it_is_the_newest():
    u = obstacle_union()
    u.offer(snap("eco", 1.0, "eco-1"), 1.0)
    u.offer(snap("perception", 1.0, "box"), 1.0)
    assert set(u.update(1.0).items) == {"eco-1", "box"}
    for k in range(1, 30):  # perception goes on at 20 Hz, eco is silent from 1.0 s
        t = 1.0 + 0.05 * k
        u.offer(snap("perception", t, "box"), t)
        upd = u.update(t)
        if t - 1.0 <= OBSTACLE_MAX_AGE:
            assert set(upd.items) == {"eco-1", "box"}, t
        else:
            assert set(upd.items) == {"box"}, t
            if upd.expired:
                assert upd.expired == ["eco"] and t - 1.0 < OBSTACLE_MAX_AGE + 0.06
    assert set(u.sources) == {"perception"}
    # now perception too falls silent: it is the newest source, its obstacles stay (the set is
    # stale as a whole: the controller stands on what it last had)
    assert u.update(10.0) is None
    assert u.stale(10.0) and set(u.union()[0]) == {"box"}
    # eco comes back: its first fresh snapshot joins at once
    u.offer(snap("eco", 10.0, "eco-1"), 10.0)
    upd = u.update(10.0)
    assert set(upd.items) == {"eco-1"} and upd.expired == ["perception"]
    assert not u.stale(10.0)


def test_an_id_claimed_by_two_sources_goes_to_the_first_by_name_and_counts_once():
    u = obstacle_union()
    u.offer(snap("perception", 1.0, "box", x=1.0), 1.0)
    u.offer(snap("eco", 1.01, "box", "eco-1", x=2.0), 1.01)
    upd = u.update(1.01)
    assert set(upd.items) == {"box", "eco-1"}
    assert float(upd.items["box"][0].points[0][0]) == 2.0  # eco's: "eco" < "perception"
    assert len(upd.conflicts) == 1 and u.conflicts == 1
    err = upd.conflicts[0]
    assert err.reason == "duplicate_id" and err.channel == msgs.KEY_OBSTACLES
    assert "'box'" in err.detail and "'perception'" in err.detail and "'eco' keeps it" in err.detail
    for k in range(1, 10):  # the conflict goes on: not counted again
        t = 1.0 + 0.05 * k
        u.offer(snap("perception", t, "box", x=1.0), t)
        u.offer(snap("eco", t + 0.01, "box", "eco-1", x=2.0), t + 0.01)
        assert u.update(t + 0.01).conflicts == []
    assert u.conflicts == 1
    # eco drops the id: perception's box is used; claimed again later: a second conflict
    u.offer(snap("eco", 1.6, "eco-1"), 1.6)
    upd = u.update(1.6)
    assert float(upd.items["box"][0].points[0][0]) == 1.0 and upd.conflicts == []
    u.offer(snap("eco", 1.65, "eco-1", "box", x=2.0), 1.65)
    assert len(u.update(1.65).conflicts) == 1 and u.conflicts == 2


def test_the_receivers_refusals_still_hold_per_source():
    u = obstacle_union()
    assert u.offer(snap("perception", 1.0, "a"), 1.0) is None
    out_of_order = u.offer(snap("perception", 0.9, "ghost"), 1.0)
    stale = u.offer(snap("eco", 0.2, "ghost"), 1.0)
    future = u.offer(snap("eco", 9.0, "ghost"), 1.0)
    for err in (out_of_order, stale, future):
        assert err is not None and err.reason == "bad_value" and err.channel == msgs.KEY_OBSTACLES
    assert set(u.update(1.0).items) == {"a"}


def test_one_source_gives_exactly_its_snapshot_in_its_order():
    """Perception alone (every lockstep and most realtime runs): the set is its snapshot."""
    u = obstacle_union()
    ids = ("c", "a", "b")
    u.offer(snap("perception", 0.5, *ids), 0.5)
    assert tuple(u.update(0.5).items) == ids
    assert u.update(100.0) is None  # never expired: the newest source


def test_world_objects_from_two_sources_are_one_world():
    u = world_union()
    box = {"id": "b", "shape": "box", "size": [0.1, 0.2, 0.1], "position": [1, 0, 0], "yaw": 0.0}
    ball = {"id": "s", "shape": "sphere", "size": [0.1], "position": [2, 0, 0], "yaw": 0.0}
    u.offer(msgs.message("world_objects", 1.0, source="scenario", objects=[box]), 1.0)
    u.offer(msgs.message("world_objects", 1.0, source="cli", objects=[ball]), 1.0)
    upd = u.update(1.0)
    assert sorted(upd.items) == ["b", "s"] and upd.items["b"].shape == "box"
    refused = u.offer(msgs.message("world_objects", 0.5, source="cli", objects=[]), 1.0)
    assert refused is not None and refused.channel == msgs.KEY_WORLD_OBJECTS
