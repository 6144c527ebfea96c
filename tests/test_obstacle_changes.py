"""Obstacle change messages (lola.obstacle_changes/1) through the receivers' union
(rt_core/world/obstacle_union.py), against the generated world itself: a random world of
obstacles that appear, move and vanish, sent as numbered changes with a periodic full snapshot,
encoded and decoded as on the wire, with messages dropped, repeated and swapped on the way. The
reference is the world the test made (each tick's set of ids and geometry), never the code's own
output: at every moment the receiver must hold exactly one tick's world (never a mixture), never go
back in time, and hold the newest tick whenever no message was lost since its last snapshot."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

from rt_core import messages as msgs
from rt_core.world.obstacle_union import obstacle_union

DT = 0.05  # s between the source's messages (20 Hz)
FULL_EVERY = 20  # a full snapshot every 20 messages (1 Hz)
KO = msgs.KEY_OBSTACLES


def _mirrored(mirror: dict, upd) -> dict:
    """A receiver's copy of the set after ``upd`` (None: no change): a snapshot's whole set, or
    the changes applied to the copy (the removed ids out, the changed ones in)."""
    if upd is None:
        return mirror
    if upd.changed is None:
        return dict(upd.items)
    for oid in upd.removed:
        del mirror[oid]
    mirror.update(upd.changed)
    return mirror


def make_world(rng: random.Random, ticks: int, n0: int = 40) -> list[dict[str, tuple]]:
    """Each tick's set: id -> ((x, y, z), radius) of a point SSV. Every tick moves, adds or
    removes at least one obstacle, so that no two ticks hold the same set."""
    nxt = 0
    cur: dict[str, tuple] = {}

    def new() -> tuple:
        return ((rng.uniform(0, 10), rng.uniform(-3, 3), 0.1), rng.uniform(0.02, 0.3))

    for _ in range(n0):
        cur[f"o{nxt}"] = new()
        nxt += 1
    out = [dict(cur)]
    for _ in range(1, ticks):
        cur = dict(cur)
        for oid in rng.sample(sorted(cur), min(len(cur), rng.randint(1, 5))):
            (x, y, z), r = cur[oid]
            cur[oid] = ((x + rng.uniform(-0.05, 0.05), y, z), r)  # moved
        for _ in range(rng.randint(0, 2)):
            cur[f"o{nxt}"] = new()
            nxt += 1
        for oid in rng.sample(sorted(cur), min(len(cur), rng.randint(0, 2))):
            del cur[oid]
        out.append(cur)
    return out


def item(oid: str, geo: tuple, stamp: float) -> dict:
    (x, y, z), r = geo
    return {
        "id": oid,
        "parts": [{"type": "point", "points": [[x, y, z]], "radius": r}],
        "stamp": stamp,
    }


def messages_of(world: list[dict], source: str = "perception") -> list[bytes]:
    """The source's payloads: tick k is seq k, a snapshot every FULL_EVERY, changes otherwise."""
    out = []
    for k, cur in enumerate(world):
        t = DT * k
        if k % FULL_EVERY == 0:
            msg = msgs.message(
                "obstacles",
                t,
                source=source,
                seq=k,
                obstacles=[item(i, g, t) for i, g in sorted(cur.items())],
            )
            out.append(msgs.encode(msg, msgs.KEY_OBSTACLES))
            continue
        prev = world[k - 1]
        msg = msgs.message(
            "obstacle_changes",
            t,
            source=source,
            seq=k,
            base=k - 1,
            removed=sorted(set(prev) - set(cur)),
            obstacles=[item(i, g, t) for i, g in sorted(cur.items()) if prev.get(i) != g],
        )
        out.append(msgs.encode(msg, msgs.KEY_OBSTACLE_CHANGES))
    return out


def geometry(items: dict) -> dict[str, tuple]:
    """A receiver's set in the world's terms: id -> ((x, y, z), radius)."""
    out = {}
    for oid, ssvs in items.items():
        (s,) = ssvs
        assert s.kind == "point"
        out[oid] = (tuple(float(v) for v in np.asarray(s.points)[0]), float(s.radius))
    return out


def deliver(payloads: list[bytes], rng: random.Random, p_drop: float, p_dup: float, p_swap: float):
    """(tick, payload) in arrival order, with drops, duplicates and swaps of neighbours; and the
    ticks lost. The last two snapshot periods arrive intact."""
    clean_from = len(payloads) - 2 * FULL_EVERY
    seq = []
    lost = set()
    for k, p in enumerate(payloads):
        if k < clean_from and rng.random() < p_drop:
            lost.add(k)
            continue
        seq.append((k, p))
        if k < clean_from and rng.random() < p_dup:
            seq.append((k, p))
    for i in range(len(seq) - 1):
        if seq[i + 1][0] < clean_from and rng.random() < p_swap:
            seq[i], seq[i + 1] = seq[i + 1], seq[i]
    return seq, lost


def key_of(payload: bytes) -> str:
    return msgs.KEY_OBSTACLES if b"lola.obstacles/1" in payload[:40] else msgs.KEY_OBSTACLE_CHANGES


@pytest.mark.parametrize("seed", range(8))
def test_changes_with_losses_duplicates_and_swaps_hold_one_tick_of_the_world(seed):
    rng = random.Random(seed)
    world = make_world(rng, 200)
    tick_of = {tuple(sorted(w.items())): k for k, w in enumerate(world)}
    assert len(tick_of) == len(world)  # every tick's set is its own
    arrivals, lost = deliver(messages_of(world), rng, 0.06, 0.06, 0.06)
    u = obstacle_union()
    mirror: dict = {}  # what a receiver of the updates' deltas holds (the controller's bridge)
    held_tick = -1
    newest_seen = -1
    for k, payload in arrivals:
        msg = msgs.decode(payload, key_of(payload))
        now = DT * k + 0.01
        held_tick_before = held_tick
        u.offer(msg, max(now, DT * newest_seen + 0.01))
        newest_seen = max(newest_seen, k)
        upd = u.update(max(now, DT * newest_seen + 0.01), items=False)
        mirror = _mirrored(mirror, upd)
        if held_tick < 0 and not mirror:
            continue  # nothing held yet (changes before the first snapshot are dropped)
        got = geometry(mirror)
        j = tick_of.get(tuple(sorted(got.items())))
        assert j is not None, f"after message {k}: the set is no tick of the world"
        assert j >= held_tick, f"after message {k}: back from tick {held_tick} to {j}"
        if k % FULL_EVERY == 0 and k > held_tick_before:
            assert j == k, f"a newer snapshot ({k}) must reset the set, held {j}"
        held_tick = j
        assert got == geometry(u.union()[0])  # the deltas give the union of the sources' sets
    assert held_tick == len(world) - 1
    assert geometry(mirror) == world[-1]
    if lost:
        assert u.gaps >= 1


def test_in_order_without_losses_every_tick_is_held_and_no_snapshot_is_needed():
    rng = random.Random(42)
    world = make_world(rng, 100)
    u = obstacle_union()
    for k, payload in enumerate(messages_of(world)):
        msg = msgs.decode(payload, key_of(payload))
        assert u.offer(msg, DT * k + 0.01) is None
        upd = u.update(DT * k + 0.01)
        assert upd is not None and geometry(upd.items) == world[k], k
        if k % FULL_EVERY:
            assert upd.changed is not None  # made by the changes alone
            assert set(upd.changed) == {i for i, g in world[k].items() if world[k - 1].get(i) != g}
            assert set(upd.removed) == set(world[k - 1]) - set(world[k])
    assert u.gaps == 0 and u.dropped == 0 and u.duplicates == 0
    assert u.applied_changes == 100 - 100 // FULL_EVERY


def test_a_gap_freezes_the_set_until_the_next_snapshot_which_heals_it():
    rng = random.Random(7)
    world = make_world(rng, 45)
    payloads = messages_of(world)
    u = obstacle_union()
    refused = []
    for k, payload in enumerate(payloads):
        if k == 5:
            continue  # lost
        err = u.offer(msgs.decode(payload, key_of(payload)), DT * k + 0.01)
        if err is not None:
            refused.append((k, err.reason))
        upd = u.update(DT * k + 0.01)
        held = geometry(u._items)
        if k < 5:
            assert held == world[k]
        elif k < FULL_EVERY:
            assert held == world[4], k  # the last consistent set, kept (and aging)
            assert upd is None or k == 6
        else:
            assert held == world[k], k  # the snapshot at 20 reset the chain
    assert refused == [(6, "bad_value")]  # the gap, refused once; the rest dropped quietly
    assert u.gaps == 1 and u.dropped == FULL_EVERY - 6


def test_a_source_whose_messages_stop_after_a_gap_still_expires():
    """Waiting for the snapshot is safe: the frozen set ages as any kept snapshot does."""
    world = make_world(random.Random(3), 10)
    payloads = messages_of(world)
    u = obstacle_union()
    cli = msgs.message(
        "obstacles", 0.0, source="cli", obstacles=[item("cli-1", ((1, 0, 0), 0.1), 0)]
    )
    for k in (0, 1, 2, 4):  # 3 is lost
        u.offer(msgs.decode(payloads[k], key_of(payloads[k])), DT * k + 0.01)
    assert u.gaps == 1
    t = DT * 2
    for j in range(1, 30):  # only cli goes on, at 20 Hz
        now = t + 0.05 * j
        u.offer(dict(cli, t=now), now)
        upd = u.update(now)
        if now - t > u.max_age:
            assert set(upd.items if upd else u._items) == {"cli-1"}
    assert "perception" not in u.sources and set(u._items) == {"cli-1"}


def test_changes_and_a_plain_source_keep_the_conflict_rule():
    """An outside client's plain snapshots (no seq) beside perception's changes: the union by id,
    the source whose name sorts first keeping an id both claim."""
    world = make_world(random.Random(11), 60, n0=10)
    u = obstacle_union()
    mine = {"o1": ((5.0, 5.0, 0.5), 0.2), "cli-1": ((1.0, 2.0, 0.1), 0.1)}
    begun = 0
    for k, payload in enumerate(messages_of(world)):
        now = DT * k + 0.01
        u.offer(msgs.decode(payload, key_of(payload)), now)
        cli = msgs.message(
            "obstacles", now, source="cli", obstacles=[item(i, g, now) for i, g in mine.items()]
        )
        u.offer(msgs.decode(msgs.encode(cli, msgs.KEY_OBSTACLES), msgs.KEY_OBSTACLES), now)
        upd = u.update(now)
        begun += len(upd.conflicts)
        expect = dict(world[k]) | mine  # "cli" < "perception": cli's item of o1 wins
        assert geometry(upd.items) == expect, k
    # o1 is claimed by both for as long as perception holds it: one conflict per stretch
    stretches = sum(
        1 for k in range(60) if "o1" in world[k] and (k == 0 or "o1" not in world[k - 1])
    )
    assert begun == stretches


def test_change_messages_are_checked():
    ok = dict(source="perception", seq=3, base=2, removed=["a"], obstacles=[])
    msgs.validate(msgs.message("obstacle_changes", 1.0, **ok), msgs.KEY_OBSTACLE_CHANGES)
    for bad, reason in [
        (dict(ok, seq=2), "bad_value"),  # seq must exceed base
        (dict(ok, removed=["a", "a"]), "duplicate_id"),
        (dict(ok, obstacles=[item("a", ((0, 0, 0), 0.1), 1.0)]), "duplicate_id"),  # removed too
        (dict(ok, base=-1), "out_of_range"),
    ]:
        with pytest.raises(msgs.MessageError) as e:
            msgs.validate(msgs.message("obstacle_changes", 1.0, **bad), msgs.KEY_OBSTACLE_CHANGES)
        assert e.value.reason == reason
    with pytest.raises(msgs.MessageError) as e:  # its own channel only
        msgs.validate(msgs.message("obstacle_changes", 1.0, **ok), msgs.KEY_OBSTACLES)
    assert e.value.reason == "wrong_channel"


def test_a_repeated_snapshot_of_the_same_stamp_does_not_undo_later_changes():
    """Changes stamped as their snapshot (an event right after it): the snapshot's repeat, an
    equal stamp the watch lets through, is behind the held set and ignored."""
    u = obstacle_union()
    snap = msgs.message(
        "obstacles", 1.0, source="p", seq=20, obstacles=[item("a", ((1, 0, 0), 0.1), 1)]
    )
    change = msgs.message(
        "obstacle_changes", 1.0, source="p", seq=21, base=20, removed=["a"], obstacles=[]
    )
    for m in (snap, change, snap):
        assert u.offer(m, 1.0) is None
        u.update(1.0)
    assert u._items == {} and u.duplicates == 1


@pytest.mark.parametrize("seed", range(4))
def test_any_valid_sequence_from_several_sources_keeps_the_union_of_their_sets(seed):
    """Valid messages in any order, with any seq and base, unknown ids removed, from three
    sources: never an exception, and after every update the delta-maintained union is the union
    of the sets each source holds (the conflict rule: the source whose name sorts first)."""
    rng = random.Random(seed)
    u = obstacle_union()
    mirror: dict = {}
    ids = [f"o{i}" for i in range(12)]
    last = {"a": 0, "b": 0, "perception": 0}  # the seq each source sent last
    pairs_before: set = set()
    for k in range(600):
        src = rng.choice(["a", "b", "perception"])
        t = 0.01 * k
        if rng.random() < 0.15:
            chosen = rng.sample(ids, rng.randint(0, 6))
            last[src] += 1
            msg = msgs.message(
                "obstacles",
                t,
                source=src,
                seq=last[src] if rng.random() < 0.8 else rng.randint(0, 40),
                obstacles=[item(i, ((rng.random(), 0.0, 0.1), 0.1), t) for i in chosen],
            )
        else:
            base = last[src] if rng.random() < 0.8 else rng.randint(0, 40)
            last[src] = base + 1
            put = rng.sample(ids, rng.randint(0, 3))
            held = u.sources.get(src)  # mostly ids the source's set holds: a consistent source
            pool = list(held.items) if held is not None and rng.random() < 0.8 else ids
            pool = [i for i in pool if i not in put]
            gone = rng.sample(pool, min(len(pool), rng.randint(0, 2)))
            msg = msgs.message(
                "obstacle_changes",
                t,
                source=src,
                seq=base + rng.choice([1, 1, 1, 2]),
                base=base,
                removed=gone,
                obstacles=[item(i, ((rng.random(), 1.0, 0.1), 0.1), t) for i in put],
            )
        err = u.offer(msg, t)
        assert err is None or err.reason == "bad_value"
        upd = u.update(t, items=rng.random() < 0.5)
        # the conflicts: (id, a source that holds it but not first in name order)
        holders: dict[str, list[str]] = {}
        for s in sorted(u.sources):
            for oid in u.sources[s].items:
                holders.setdefault(oid, []).append(s)
        pairs = {(oid, s) for oid, hs in holders.items() for s in hs[1:]}
        begun = sorted(pairs - pairs_before)
        pairs_before = pairs
        got = [] if upd is None else upd.conflicts
        assert len(got) == len(begun), (k, got, begun)
        for e, (oid, s) in zip(got, begun):
            assert (
                f"id {oid!r} of source {s!r} is claimed by source {holders[oid][0]!r}" in e.detail
            )
        mirror = _mirrored(mirror, upd)
        expect: dict = {}
        for s in sorted(u.sources):
            for oid, v in u.sources[s].items.items():
                expect.setdefault(oid, v)
        assert mirror == expect, k
    assert u.applied_changes > 50 and u.gaps > 10 and u.duplicates > 10 and u.conflicts > 10


def test_the_bridge_passes_the_loop_the_same_set_from_the_deltas():
    """The controller's bridge: an update made by changes goes to the loop through
    ``ObstacleDiff.apply`` (O(changed)); the loop's set, rebuilt from the frames, is the world's."""
    from rt_core.controller.bridge import ObstacleDiff

    rng = random.Random(5)
    world = make_world(rng, 120)
    u, diff = obstacle_union(), ObstacleDiff()
    loop: dict = {}  # what the loop holds: the frames' changed items set, removed ids dropped
    applied = 0
    for k, payload in enumerate(messages_of(world)):
        u.offer(msgs.decode(payload, key_of(payload)), DT * k + 0.01)
        upd = u.update(DT * k + 0.01, items=False)
        if upd.changed is not None:
            changed, removed = diff.apply(upd.changed, upd.removed)
            applied += 1
        else:
            changed, removed = diff.update(upd.items)
        for oid in removed:
            del loop[oid]
        loop.update(changed)
        assert geometry(loop) == world[k], k
    assert applied == 120 - 120 // FULL_EVERY


def test_the_report_counts_the_conflicts_that_changes_begin():
    """``lola report`` replays recorded snapshots and changes (JSON, as the recorder writes them):
    an id that perception's changes put in while "cli" holds it is a conflict, once per stretch."""
    from deploy.report.build import ObstaclesRead

    def recorded(msg: dict, key: str) -> dict:
        return msgs.to_jsonable(msgs.validate(msg, key))

    x = ((1.0, 0.0, 0.1), 0.1)
    r = ObstaclesRead()
    seq = 0
    r.add(recorded(msgs.message("obstacles", 0.0, source="perception", seq=0, obstacles=[]), KO))
    for k in range(1, 40):
        t = DT * k
        cli = msgs.message("obstacles", t, source="cli", obstacles=[item("x", x, t)])
        r.add(recorded(cli, KO))
        put, gone = [], []
        if k in (5, 25):
            put = [item("x", x, t)]
        if k in (15, 35):
            gone = ["x"]
        seq += 1
        change = msgs.message(
            "obstacle_changes",
            t,
            source="perception",
            seq=seq,
            base=seq - 1,
            removed=gone,
            obstacles=put,
        )
        r.add_changes(recorded(change, msgs.KEY_OBSTACLE_CHANGES))
    assert r.union.conflicts == 2 and r.union.applied_changes == 39
    assert r.sources == {"perception": 1, "cli": 39}


def test_the_foxglove_scene_shows_a_set_made_of_changes_and_waits_after_a_gap():
    from deploy.foxglove.scene import TOPIC_OBSTACLE_SSV, SceneDeriver

    world = make_world(random.Random(9), 30)
    payloads = messages_of(world)
    d = SceneDeriver(epoch=1.0e9)
    shown = None
    for k, payload in enumerate(payloads):
        if k == 7:
            continue  # lost: the scene keeps tick 6 until the snapshot at 20
        key = key_of(payload)
        for topic, _, _, body, _ in d.feed(key, msgs.decode(payload, key), 1.0e9 + DT * k):
            if topic == TOPIC_OBSTACLE_SSV:
                shown = {e["id"].split("/", 1)[1] for e in json.loads(body)["entities"]}
        expect = world[k] if (k < 7 or k >= FULL_EVERY) else world[6]
        assert shown == set(expect), k
