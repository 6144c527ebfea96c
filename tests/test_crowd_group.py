"""200 objects added one by one with ``lola obstacle add`` into a running realtime group, then
removed one by one (issue 15's acceptance): every reply says what was done, none is lost on the
way to the simulator, the add beyond the pool's headroom is refused with its reason, and the loop
misses at most 0.1 % of its deadlines.

The group runs ``lola launch`` in a subprocess (``tests/fault_group.FaultRun``) with
``simulator.runtime_slots = 50``: 50 slots of each of the four shapes, and perception's run-time
limit 4 x 50 = 200. The objects stand 2-6 m beside a short walk. What reached whom is read back
from the recording (every published obstacle snapshot and change) and the simulator host's log
(an object without a slot is logged there).
"""

from __future__ import annotations

import json
import signal
import time

import pytest
from fault_group import FaultRun, Outcome

from deploy import cli

SHAPES = {
    "box": ["--size", "0.1", "0.2", "0.3"],
    "cylinder": ["--size", "0.05", "0.3"],
    "sphere": ["--size", "0.08"],
    "prism": ["--size", "0.1", "0.2", "0.15"],
}
N = 200
WALK = """
name = "crowd_adds"
description = "two steps, then standing while 200 objects are added beside the robot and removed"
[walk]
steps = 2
step_length = 0.20
step_time = 1.0
"""


def _ask(capsys, run_dir, *args: str) -> tuple[int, dict, str]:
    rc = cli.main(["obstacle", *args, "--run-dir", str(run_dir), "--json"])
    out = capsys.readouterr()
    assert out.out, f"lola obstacle {' '.join(args)}: exit {rc}, {out.err}"
    return rc, json.loads(out.out), out.err


# three minutes of a realtime group beside 400 in-process CLI calls; on a quiet 2-core VM the loop
# missed 1.2 % of its deadlines here (docs/world.md), so it is an acceptance run, not a CI test
@pytest.mark.acceptance
def test_200_objects_added_one_by_one_and_removed_none_lost(tmp_path, capsys) -> None:
    run = FaultRun(tmp_path, "--set", "simulator.runtime_slots=50", scenario=WALK, duration=600.0)
    try:
        run.join()
        shapes = list(SHAPES)
        ids = [f"rt{i:03d}" for i in range(N)]
        t_add = time.monotonic()
        for i, oid in enumerate(ids):
            shape = shapes[i % 4]
            x, y = 2.0 + 0.4 * (i // 20), -4.0 + 0.4 * (i % 20)
            pos = ["--position", f"{x:.2f}", f"{y:.2f}", "0"]
            rc, reply, err = _ask(
                capsys, run.run_dir, "add", shape, "--id", oid, *SHAPES[shape], *pos
            )
            assert rc == 0 and reply["ok"], (oid, reply, err)
            assert reply["op"] == "add_object" and reply["ids"] == [oid]
            assert reply["detail"].startswith(f"added {shape} {oid!r} at t = ")
        t_add = time.monotonic() - t_add
        rc, reply, err = _ask(
            capsys,
            run.run_dir,
            "add",
            "box",
            "--id",
            "extra",
            *SHAPES["box"],
            "--position",
            "8",
            "0",
            "0",
        )
        assert rc == 1 and not reply["ok"] and reply["reason"] == "too_many", reply
        assert "refused by perception" in err
        rc, listed, _ = _ask(capsys, run.run_dir, "list")
        runtime = {it["id"] for it in listed["items"] if it["origin"] == "runtime"}
        assert rc == 0 and runtime == set(ids)
        assert all(it["state"] == "present" for it in listed["items"] if it["id"] in runtime)
        time.sleep(0.5)  # a snapshot with all of them reaches the simulator host
        for oid in ids:
            rc, reply, err = _ask(capsys, run.run_dir, "remove", oid)
            assert rc == 0 and reply["ok"] and reply["ids"] == [oid], (oid, reply, err)
            assert reply["detail"].startswith("removed run-time ") and repr(oid) in reply["detail"]
        rc, listed, _ = _ask(capsys, run.run_dir, "list")
        assert rc == 0 and not [it for it in listed["items"] if it["origin"] == "runtime"]
        time.sleep(0.5)
        # the simhost's log while the group runs (the launcher removes the run directory after a
        # clean end): an object without a slot would be logged there
        simhost_log = (run.run_dir / "simhost.log").read_text()
        run.proc.send_signal(signal.SIGINT)  # the end of the run, as Ctrl-C
        assert run.finish(timeout=120.0) == 0, run.err[-2000:]
    finally:
        run.close()
    out = Outcome(run)
    rep = out.report
    assert rep["success"], rep["walking"]
    ctrl = rep["controller"]
    assert ctrl["deadline_misses"] <= 0.001 * ctrl["cycles"], ctrl
    from deploy.record.mcap_read import Recording, recording_segments

    seen: set[str] = set()
    most = 0
    held: set[str] | None = None  # perception's set: its snapshots, its changes replayed here
    for seg in recording_segments(run.record):
        for m in Recording(seg).messages():
            if m.data.get("source") != "perception":
                continue
            if m.topic == "lola/env/obstacles":
                held = {o["id"] for o in m.data["obstacles"]}
            elif m.topic == "lola/env/obstacles/changes" and held is not None:
                held = (held - set(m.data["removed"])) | {o["id"] for o in m.data["obstacles"]}
            else:
                continue
            now = held & set(ids)
            seen |= now
            most = max(most, len(now))
    assert seen == set(ids) and most == N
    assert "plant " in simhost_log and "world snapshot:" not in simhost_log
    print(f"200 adds in {t_add:.1f} s; {ctrl['deadline_misses']} misses in {ctrl['cycles']} cycles")
