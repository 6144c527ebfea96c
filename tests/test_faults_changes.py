"""Obstacle changes in a running group: perception sends its set as changes (a full snapshot a
second), and a second source's numbered changes arrive duplicated, reordered and with a gap.

The scenario holds 32 objects beside the path (1.2 m and more from it): 20 static, 5 that
appear at 1.5 s, 5 that vanish at 2.5 s, 2 that move. What must happen, read from the recording:

- the controller's set (its telemetry's ``obstacles`` per cycle) is the scenario's count of
  objects at that time (written out here from the scenario's numbers), outside 0.15 s after
  each appearance or vanishing, in every cycle the other source holds nothing;
- of the second source ("faulttest", below the walk at 3 s): its snapshot and its first change
  are applied (the set grows by two), the repeated change is ignored, the change that skips a
  seq is refused once (``bad_value`` on ``lola/env/obstacles/changes``, controller and planner),
  and the changes after it, one of them putting an obstacle between the robot's legs, are
  dropped: the controller never computes a distance to it. The source expires 0.5 s after its
  last applied message, its set frozen until then;
- the control, standing after the walk: a fresh snapshot of the same source with an obstacle
  between the feet is used at once, and its change removing it removes it (the distance
  telemetry sees both).
"""

from __future__ import annotations

import time

from fault_group import REALTIME_RERUNS, FaultRun, trial

from rt_core import messages as msgs

pytestmark = REALTIME_RERUNS

FAR = {"type": "point", "points": [[50.0, 50.0, 0.2]], "radius": 0.1}
FAR2 = {"type": "point", "points": [[50.0, 52.0, 0.2]], "radius": 0.1}


def _objects() -> str:
    rows = []
    for i in range(20):
        side = 1 if i % 2 else -1
        rows.append((f"s{i}", "sphere", "[0.08]", f"[{0.2 * i:.2f}, {side * 1.4:.2f}, 0.0]", ""))
    for i in range(5):
        rows.append(
            (f"a{i}", "box", "[0.1, 0.1, 0.2]", f"[{0.5 * i:.2f}, 1.8, 0.0]", "appear_at = 1.5")
        )
    for i in range(5):
        rows.append(
            (f"v{i}", "cylinder", "[0.05, 0.3]", f"[{0.5 * i:.2f}, -1.8, 0.0]", "vanish_at = 2.5")
        )
    rows.append(("m0", "sphere", "[0.1]", "[0.0, 2.5, 0.0]", "velocity = [0.2, 0.0, 0.0]"))
    rows.append(("m1", "sphere", "[0.1]", "[3.0, -2.5, 0.0]", "velocity = [-0.2, 0.0, 0.0]"))
    out = []
    for oid, shape, size, pos, extra in rows:
        head = f'[[object]]\nid = "{oid}"\nshape = "{shape}"\n'
        out.append(f"{head}size = {size}\nposition = {pos}\n{extra}\n")
    return "\n".join(out)


SCENARIO = """
name = "changes"
description = "4 steps beside 32 objects that appear, vanish and move"
[walk]
steps = 4
step_length = 0.30
step_time = 1.0
""" + _objects()
CHANGE_TIMES = (1.5, 2.5)


def expected_count(t: float) -> int:
    return 20 + 2 + (5 if t >= 1.5 else 0) + (5 if t < 2.5 else 0)


def _between_the_feet(feet: dict) -> dict:
    x = (feet["right"][0] + feet["left"][0]) / 2
    y = (feet["right"][1] + feet["left"][1]) / 2
    return {"type": "point", "points": [[x, y, 0.3]], "radius": 0.02}


def _item(oid: str, part: dict, t: float) -> dict:
    return {"id": oid, "parts": [part], "stamp": t}


def _snap(t: float, seq: int, **items: dict) -> bytes:
    msg = msgs.message(
        "obstacles",
        t,
        source="faulttest",
        seq=seq,
        obstacles=[_item(k, p, t) for k, p in items.items()],
    )
    return msgs.encode(msg, msgs.KEY_OBSTACLES)


def _change(t: float, seq: int, base: int, removed=(), **items: dict) -> bytes:
    msg = msgs.message(
        "obstacle_changes",
        t,
        source="faulttest",
        seq=seq,
        base=base,
        removed=list(removed),
        obstacles=[_item(k, p, t) for k, p in items.items()],
    )
    return msgs.encode(msg, msgs.KEY_OBSTACLE_CHANGES)


def test_changes_with_a_gap_a_duplicate_and_a_reordering_in_a_running_group(tmp_path):
    marks: dict[str, float] = {}

    def inject(run: FaultRun) -> float:
        ghost = _between_the_feet(run.plan(1)["feet_end"])
        run.until_time(3.0)
        put, now = run.session.put, run.now
        marks["start"] = t = now()
        put(msgs.KEY_OBSTACLES, _snap(t, 10, far=FAR))
        time.sleep(0.04)
        marks["applied"] = t = now()
        put(msgs.KEY_OBSTACLE_CHANGES, _change(t, 11, 10, far2=FAR2))
        time.sleep(0.04)
        put(msgs.KEY_OBSTACLE_CHANGES, _change(t, 11, 10, far2=FAR2))  # a duplicate
        time.sleep(0.04)
        put(msgs.KEY_OBSTACLE_CHANGES, _change(now(), 13, 12, ghost=ghost))  # 12 not yet: a gap
        time.sleep(0.04)
        put(msgs.KEY_OBSTACLE_CHANGES, _change(now(), 12, 11, ghost=ghost))  # late: dropped
        time.sleep(0.04)
        put(msgs.KEY_OBSTACLE_CHANGES, _change(now(), 14, 13, removed=["far"]))  # dropped
        marks["end"] = now()
        run.until_time(7.0)  # the walk is over, the robot stands
        feet = run.plans[max(run.plans)]["feet_end"]
        marks["control"] = t = now()
        put(msgs.KEY_OBSTACLES, _snap(t, 30, control=_between_the_feet(feet)))
        time.sleep(0.2)
        marks["removal"] = t = now()
        put(msgs.KEY_OBSTACLE_CHANGES, _change(t, 31, 30, removed=["control"]))
        time.sleep(0.3)
        return marks["start"]

    out = trial(tmp_path, inject, "--duration", "7.9", scenario=SCENARIO)
    assert out.returncode == 0, out.err
    w = out.walking
    assert not out.fell()
    assert w["steps_completed"] == w["steps_planned"] == 5, w

    # the controller's set, cycle by cycle, against the scenario (and the second source's two)
    counted = 0
    for b in out.telemetry:
        for t, n in zip(b["t_cycle"], b["obstacles"]):
            if t < 0.2 or any(c <= t < c + 0.15 for c in CHANGE_TIMES):
                continue
            if marks["start"] <= t < marks["start"] + 0.15 or marks["control"] <= t:
                continue  # the second source's messages on their way
            extra = 2 if marks["applied"] + 0.1 <= t < marks["applied"] + 0.5 else 0
            if marks["applied"] + 0.45 <= t < marks["applied"] + 0.6:
                continue  # its expiry on its way
            assert n == expected_count(t) + extra, (t, n, expected_count(t), extra)
            counted += 1
    assert counted > 2000

    # the ghost, put in by the changes after the gap, was never used
    before = out.d_obstacle(0.0, marks["control"])
    assert before and min(before) == 1000.0, min(before)
    # the control: a fresh snapshot is used at once, and its change removes it
    shown = out.d_obstacle(marks["control"] + 0.05, marks["removal"])
    assert shown and max(shown) < 0.15, max(shown)
    gone = out.d_obstacle(marks["removal"] + 0.1, marks["removal"] + 0.3)
    assert gone and min(gone) == 1000.0, min(gone)

    for role in ("controller", "planner"):
        final = out.final_status(role)
        assert final["state"] == "stopped", final
        assert final["rejected"] == {msgs.KEY_OBSTACLE_CHANGES: {"bad_value": 1}}, (role, final)
    assert not any(e["obstacle"] == "ghost" for e in out.report["ssta"]), out.report["ssta"]
    # the report counts every change message the recording holds: the test's 6, and
    # perception's 19 ticks of 20 a second, the 20th a full snapshot (counted apart)
    changes = out.report["inputs"]["obstacle_changes"]
    snapshots = out.report["inputs"]["obstacle_sources"]["perception"]
    assert changes.get("faulttest") == 6, changes
    assert 10 * snapshots <= changes.get("perception", 0) <= 20 * snapshots, (changes, snapshots)
