"""Duplicated, reordered, stale and forged messages published into a running group.

This test is one more peer of the group's bus (tests/fault_group.py). While the robot walks it
publishes, on the controller's input channels:

- step plans: plan 1 again (a duplicate), plan 0 again (a replay), plan 1 relabelled as step 4
  (out of order: step 2 is next) and plan 1 relabelled as step 2 (the index the controller waits
  for, but starting where plan 1 starts, not where it ends: a stale plan; queued, it would make
  the plan queue raise and end the controller's loop);
- obstacle snapshots holding an obstacle between the robot's legs: stamped 2 s ago (stale), stamped
  0.1 s before a snapshot of the same source already sent (out of order), and 5 s ahead (from the
  future, which would keep obstacles "fresh" for ever), plus a harmless fresh snapshot twice (a
  duplicate, which is accepted: snapshots are idempotent).

What must happen: the robot walks every step with small touchdown errors and does not fall (the
simulator's truth), the controller never computes a distance to the obstacle in its path (its
telemetry), and it counts the seven refusals in its final status. The control at the end: the
same obstacle in a fresh snapshot is used at once (the distance telemetry sees it), so the test
can tell a refused snapshot from one that had no effect.
"""

from __future__ import annotations

import time

from fault_group import REALTIME_RERUNS, FaultRun, trial

from rt_core import messages as msgs

pytestmark = REALTIME_RERUNS

FAR = {"type": "point", "points": [[50.0, 50.0, 0.2]], "radius": 0.1}


def _between_the_feet(feet: dict) -> dict:
    """A small SSV between the legs at knee height: within the controller's pairing distance
    (0.15 m) of both shanks, so that a controller using it computes a distance to it."""
    x = (feet["right"][0] + feet["left"][0]) / 2
    y = (feet["right"][1] + feet["left"][1]) / 2
    return {"type": "point", "points": [[x, y, 0.3]], "radius": 0.02}


def _snapshot(source: str, t: float, oid: str, part: dict) -> bytes:
    msg = msgs.message(
        "obstacles", t, source=source, obstacles=[{"id": oid, "parts": [part], "stamp": t}]
    )
    return msgs.encode(msg, msgs.KEY_OBSTACLES)


def test_duplicate_reordered_stale_and_future_messages_are_refused_and_counted(tmp_path):
    marks: dict[str, float] = {}

    def inject(run: FaultRun) -> float:
        p0, p1 = run.plan(0), run.plan(1)
        # where the legs are at t = 3 s (plan 2 starts there)
        ghost = _between_the_feet(p1["feet_end"])
        t = run.now()
        dup = dict(p1)
        replay = dict(p0)
        ahead = dict(p1, index=4)
        stale = dict(p1, index=2)  # starts at plan 1's start, 1 s before plan 1's end
        for m in (dup, replay, ahead, stale):
            run.put(msgs.KEY_PLAN_STEP, m)
        run.until_time(3.0)
        put = run.session.put
        # perception is held for these 0.25 s (its obstacles stay younger than the 0.5 s limit), so
        # that the sequence of snapshots each receiver sees is exactly this one
        with run.paused("perception"):
            time.sleep(0.06)
            marks["obstacles"] = now = run.now()
            put(msgs.KEY_OBSTACLES, _snapshot("perception", now - 2.0, "ghost", ghost))  # stale
            time.sleep(0.04)
            put(msgs.KEY_OBSTACLES, _snapshot("faulttest", now, "far", FAR))  # accepted
            time.sleep(0.04)
            # a duplicate: accepted, no change
            put(msgs.KEY_OBSTACLES, _snapshot("faulttest", now, "far", FAR))
            time.sleep(0.04)
            # out of order
            put(msgs.KEY_OBSTACLES, _snapshot("faulttest", now - 0.1, "ghost", ghost))
            time.sleep(0.04)
            # from the future
            put(msgs.KEY_OBSTACLES, _snapshot("perception", now + 5.0, "ghost", ghost))
            time.sleep(0.03)
        run.until_time(7.0)  # the walk is over, the robot stands
        last = run.plans[max(run.plans)]
        # the control obstacle stays until its source expires (0.5 s: the union over sources)
        with run.paused("perception"):
            marks["control"] = run.now()
            put(
                msgs.KEY_OBSTACLES,
                _snapshot("faulttest", run.now(), "control", _between_the_feet(last["feet_end"])),
            )
            time.sleep(0.2)
        return t

    out = trial(tmp_path, inject, "--duration", "7.8")
    assert out.returncode == 0, out.err
    w = out.walking
    assert not out.fell()
    assert w["steps_completed"] == w["steps_planned"] == 5, w
    assert w["touchdown_error_m"]["max"] < 0.01, w  # every foot landed where the real plans put it
    # no refused obstacle was ever used: no distance to any obstacle before the control (1000: none)
    before = out.d_obstacle(0.0, marks["control"])
    assert before and min(before) == 1000.0, min(before)
    # the control: the same kind of snapshot, fresh, is used at once
    after = out.d_obstacle(marks["control"], marks["control"] + 0.5)
    assert after and min(after) < 0.15, min(after)
    final = out.final_status("controller")
    assert final["state"] == "stopped"
    assert final["rejected"] == {
        msgs.KEY_PLAN_STEP: {"bad_value": 4},
        msgs.KEY_OBSTACLES: {"bad_value": 3},
    }, final
    assert out.report["inputs"]["rejected"] >= 7
    # the planner refuses the same snapshots: no plan was shaped by the refused ghost
    planner = out.final_status("planner")
    assert planner["rejected"].get(msgs.KEY_OBSTACLES) == {"bad_value": 3}, planner
    assert not any(e["obstacle"] == "ghost" for e in out.report["ssta"]), out.report["ssta"]
