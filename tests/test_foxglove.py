"""Recordings as Foxglove reads them: every kind of recording in @mcap/core's indexed and
streaming readers and in Python's mcap; the scene's channels against @foxglove/schemas' JSON
schemas; one time base; the MJCF attached; the scene served live over the WebSocket protocol."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from deploy.foxglove import scene as sc
from deploy.foxglove.schemas import NAMES, foxglove_schema
from deploy.lockstep import LockstepRun, RunOptions
from deploy.record.mcap_read import Recording, recording_segments
from deploy.record.repair import repair
from deploy.report.build import build_report
from rt_core import messages as m
from rt_core.world.scenario import load_scenario
from tests.fault_group import REALTIME_RERUNS, FaultRun, trial
from tests.node_tools import HERE as NODE_DIR
from tests.node_tools import read_mcap, run_node

ROOT = Path(__file__).resolve().parents[1]


def _lockstep(path: Path, scenario: str = "flat", duration: float = 2.0, **kw) -> LockstepRun:
    run = LockstepRun(
        RunOptions(load_scenario(scenario), duration=duration, record=path, plant="ideal", **kw)
    )
    run.run()
    return run


def _py_topics(path: Path) -> tuple[Counter, Recording]:
    rec = Recording(path)
    return Counter(x.topic for x in rec.messages()), rec


def _all_read(path: Path, indexed: bool = True) -> dict:
    """Both @mcap/core readers (the indexed one if ``indexed``) read ``path`` whole, message for
    message as Python's mcap does."""
    js = read_mcap(path)
    py, rec = _py_topics(path)
    assert js["stream"]["ok"], js["stream"]["error"]
    assert Counter(js["stream"]["topics"]) == py
    if indexed:
        assert js["indexed"]["ok"], js["indexed"]["error"]
        assert Counter(js["indexed"]["topics"]) == py
        assert js["indexed"]["ordered"]  # log-time order, as the player reads
    return js


# ---- every recording kind in Foxglove's readers ------------------------------------------------


def test_lockstep_and_budget_segments_read_in_foxglove_readers(tmp_path):
    one = tmp_path / "one.mcap"
    _lockstep(one)
    js = _all_read(one)
    assert "robot/lola.xml" in js["indexed"]["attachments"]
    assert {"lola.run", "lola.config", "lola.recorder"} <= set(js["indexed"]["metadata"])
    # a small index budget: the recorder goes on in new segments, each complete and on its own
    seg = tmp_path / "seg.mcap"
    _lockstep(seg, index_budget=1024)
    files = recording_segments(seg)
    assert len(files) >= 2, files
    for f in files:
        js = _all_read(f)
        assert "robot/lola.xml" in js["indexed"]["attachments"]  # each segment has the robot
        assert js["indexed"]["topics"].get(m.KEY_RUN_INFO) == 1
        assert js["indexed"]["topics"].get(sc.TOPIC_ROBOT_SSV) == 1  # and the scene's state
    # read as one run, the segments give the one file's report (no gap between them)
    a, b = build_report(one), build_report(seg)
    assert a["walking"] == b["walking"] and a["controller"]["cycles"] == b["controller"]["cycles"]
    assert b["controller"]["deadline_misses"] == a["controller"]["deadline_misses"]
    assert len(b["recording"]["segments"]) == len(files)


def test_a_killed_recorders_file_reads_streaming_and_indexed_after_repair(tmp_path):
    src = tmp_path / "src.mcap"
    _lockstep(src, duration=1.0)
    data = src.read_bytes()
    with open(src, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    # what a kill -9 leaves: the file up to the middle of a chunk, no summary
    mid = chunks[len(chunks) // 2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: mid.chunk_start_offset + mid.chunk_length // 2])
    js = read_mcap(cut)
    py, rec = _py_topics(cut)
    assert rec.truncated and sum(py.values()) > 0
    assert not js["indexed"]["ok"]  # no summary: the indexed reader cannot open it
    assert Counter(js["stream"]["topics"]) == py  # the streaming reader reads up to the cut
    note = repair(cut)
    assert note is not None and int(note["messages"]) == sum(py.values())
    _all_read(cut)
    after, rec = _py_topics(cut)
    assert after == py  # the same messages
    assert rec.truncated and "repaired" in rec.error  # still reported as cut
    assert repair(cut) is None  # complete now: left as it is


@REALTIME_RERUNS
def test_realtime_run_with_the_recorder_killed_reads_in_foxglove_readers(tmp_path):
    """A realtime group run whose recorder is killed mid-walk: the first segment (cut, repaired
    by the launcher) and the replacement's segment open in every reader."""

    def kill_mid_swing(run) -> float:
        p = run.plan(2)
        t = (p["t_liftoff"] + p["t_end"]) / 2
        run.until_time(t)
        run.kill("recorder")
        return t

    run = trial(tmp_path, kill_mid_swing, "--duration", "5.0").run
    assert "recorder" in run.err and "rewritten with its index" in run.err, run.err[-3000:]
    files = recording_segments(run.record)
    assert [f.name for f in files] == ["run.mcap", "run.1.mcap"]
    for f in files:
        js = _all_read(f)
        topics = js["indexed"]["topics"]
        assert topics.get(m.KEY_TELEMETRY, 0) > 0 and topics.get(sc.TOPIC_TF, 0) > 0
        assert "robot/lola.xml" in js["indexed"]["attachments"]
    first, second = Recording(files[0]), Recording(files[1])
    list(first.messages())
    list(second.messages())
    assert first.truncated and "repaired" in first.error  # the report still says it was cut
    assert not second.truncated


# ---- the scene's channels ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def exp1(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("exp1") / "exp1.mcap"
    run = _lockstep(path, scenario="exp1", duration=6.0)
    path.with_suffix(".epoch").write_text(repr(run.epoch))
    return path


def test_the_scene_names_the_models_joints_and_files():
    """The scene reads joint names and files without pinocchio: they are robot_model's."""
    from rt_core.model.robot_model import ACTUATED_JOINTS, MJCF_FILE, SSV_FILE

    kin = sc.Kinematics()
    assert kin.joints == list(ACTUATED_JOINTS)
    assert (sc.MJCF_FILE, sc.SSV_FILE) == (MJCF_FILE, SSV_FILE)


def test_vendored_schemas_are_foxglove_s():
    theirs = run_node(NODE_DIR / "dump_schemas.cjs", *NAMES)
    for name in NAMES:
        assert foxglove_schema(name) == theirs[name], name


def test_exp1_scene_channels_validate_against_foxglove_schemas(exp1):
    jsonschema = pytest.importorskip("jsonschema", reason="the test extra's jsonschema")
    theirs = run_node(NODE_DIR / "dump_schemas.cjs", *NAMES)
    validators = {n: jsonschema.Draft7Validator(s) for n, s in theirs.items()}
    seen: Counter = Counter()
    checked: Counter = Counter()
    with open(exp1, "rb") as f:
        reader = make_reader(f)
        for schema, channel, msg in reader.iter_messages():
            if not channel.topic.startswith("/"):
                continue
            seen[channel.topic] += 1
            assert schema.name == sc.TOPICS[channel.topic]
            if schema.name not in validators:
                continue
            assert json.loads(schema.data) == theirs[schema.name]  # the schema as Foxglove's
            if seen[channel.topic] % 25 != 1 and seen[channel.topic] > 200:
                continue  # the every-cycle channels: a sample
            body = json.loads(msg.data)
            errors = list(validators[schema.name].iter_errors(body))
            assert not errors, (channel.topic, errors[0].message, list(errors[0].path))
            checked[channel.topic] += 1
    missing = set(sc.TOPICS) - set(seen)
    assert not missing, f"no messages on {sorted(missing)}"
    # the rates: every cycle, the frames at 100 Hz from both sources
    n_cycles = seen[sc.TOPIC_CYCLE]
    assert n_cycles == 3000 and seen[sc.TOPIC_JOINTS_TRUE] == 3000
    assert seen[sc.TOPIC_JOINTS_MEASURED] == seen[sc.TOPIC_JOINTS_COMMAND] == 3000
    assert seen[sc.TOPIC_TF] == 2 * 600


def test_one_time_base_and_stamps(exp1):
    epoch = float(exp1.with_suffix(".epoch").read_text())
    with open(exp1, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, msg in reader.iter_messages():
            t = msg.log_time * 1e-9
            assert epoch - 1e-6 <= t <= epoch + 6.5, (channel.topic, t - epoch)
            assert abs(msg.publish_time * 1e-9 - t) < 1e-3 or not channel.topic.startswith("/")
            if channel.topic in (sc.TOPIC_CYCLE, sc.TOPIC_JOINTS_TRUE, sc.TOPIC_LOG):
                ts = json.loads(msg.data)["timestamp"]
                assert abs(ts["sec"] + ts["nsec"] * 1e-9 - t) < 1e-6
            if not channel.topic.startswith("/") and channel.topic.startswith("lola/"):
                own = json.loads(msg.data)["t"]
                assert abs(msg.publish_time * 1e-9 - (epoch + own)) < 1e-6


def test_robot_frames_follow_the_truth_and_the_mjcf_is_attached(exp1):
    """The true torso frame at a cycle is the simulator's base pose there; the estimate's is
    within a few cm of it; the recording carries lola.xml as an attachment."""
    from rt_core.model.robot_model import MJCF_FILE

    tf: dict[str, list] = {"truth/torso": [], "est/torso": []}
    with open(exp1, "rb") as f:
        reader = make_reader(f)
        for _s, channel, msg in reader.iter_messages(topics=[sc.TOPIC_TF]):
            for tr in json.loads(msg.data)["transforms"]:
                if tr["child_frame_id"] in tf:
                    p = tr["translation"]
                    tf[tr["child_frame_id"]].append((msg.log_time, p["x"], p["y"], p["z"]))
        f.seek(0)
        att = {a.name: a.data for a in make_reader(f).iter_attachments()}
    assert att["robot/lola.xml"] == MJCF_FILE.read_bytes()
    truth, est = tf["truth/torso"], tf["est/torso"]
    assert len(truth) == len(est) == 600
    assert truth[-1][1] > 1.0  # it walked on
    for (_, *a), (_, *b) in zip(truth[::60], est[::60]):
        assert sum((x - y) ** 2 for x, y in zip(a, b)) ** 0.5 < 0.05


# ---- live ---------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _live_clients(port: int, wants: list[set[str]], timeout: float) -> dict[str, int]:
    """Plain websocket clients of the Foxglove WebSocket protocol (deploy.foxglove.client), one
    per topic set, at once: messages per topic until each has 3 or ``timeout`` passed."""
    import asyncio

    pytest.importorskip("websockets", reason="the test extra's websockets")
    from deploy.foxglove.client import count_messages

    async def all_of() -> list[dict[str, int]]:
        runs = (count_messages(port, w, seconds=timeout, enough=3) for w in wants)
        return await asyncio.gather(*runs)

    got: dict[str, int] = {}
    for counts in asyncio.run(all_of()):
        got.update(counts)
    return got


def test_foxglove_live_serves_a_running_group(tmp_path):
    """Every wanted topic reaches a live client. The seldom topics (footholds once per plan, log
    lines) have a client of their own: the server keeps 1,024 messages per client and drops the
    oldest, so a client slower than the 2 ms channels (a Python client on a loaded machine) loses
    old messages of every topic, a seldom one's all of them (in one CI run the footholds)."""
    pytest.importorskip("foxglove", reason="the foxglove extra (foxglove-sdk)")
    port = _free_port()
    run = FaultRun(tmp_path, "--foxglove", str(port), duration=6.0)
    frequent = {sc.TOPIC_TF, sc.TOPIC_JOINTS_TRUE, sc.TOPIC_JOINTS_MEASURED, sc.TOPIC_CYCLE}
    seldom = {sc.TOPIC_FOOTHOLDS, sc.TOPIC_LOG}
    try:
        run.join()
        got = _live_clients(port, [frequent, seldom], timeout=8.0)
        run.finish()
    finally:
        run.close()
    assert run.returncode == 0, run.err[-2000:]
    missing = sorted(t for t in frequent | seldom if got.get(t, 0) < 1)
    assert not missing, f"no message on {missing}; got {sorted(got.items())}"


def test_live_channels_are_latched_a_late_subscriber_gets_the_latest_message():
    """A channel's first message advertises it, so it has no subscriber yet; a seldom channel
    (footholds: once per plan) would reach a client only at its next message. The server sends
    each new subscriber the channel's latest message: a client that connects after the last
    message of a topic still gets that one (and not the older one)."""
    pytest.importorskip("foxglove", reason="the foxglove extra (foxglove-sdk)")
    pytest.importorskip("websockets", reason="the test extra's websockets")
    import asyncio

    import websockets

    from deploy.foxglove.live import LiveServer

    live = LiveServer(_free_port())
    try:
        schema = {"type": "object"}
        live.log("/seldom", "S", schema, json.dumps({"n": 1}).encode(), 10.0)
        live.log("/seldom", "S", schema, json.dumps({"n": 2}).encode(), 11.0)

        async def first_message() -> tuple[int, dict]:
            url = f"ws://127.0.0.1:{live.port}"
            async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
                while True:
                    frame = await asyncio.wait_for(ws.recv(), timeout=10.0)
                    if isinstance(frame, str):
                        op = json.loads(frame)
                        if op.get("op") == "advertise":
                            ch = op["channels"][0]["id"]
                            sub = {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": ch}]}
                            await ws.send(json.dumps(sub))
                    elif frame[0] == 1:
                        assert int.from_bytes(frame[1:5], "little") == 7
                        return int.from_bytes(frame[5:13], "little"), json.loads(frame[13:])

        stamp, body = asyncio.run(first_message())
    finally:
        live.close()
    assert body == {"n": 2} and stamp == 11_000_000_000
    assert live.latched == 1


def test_lockstep_live_server_is_closed_after_the_run(tmp_path):
    pytest.importorskip("foxglove", reason="the foxglove extra (foxglove-sdk)")
    port = _free_port()
    run = _lockstep(tmp_path / "x.mcap", duration=0.5, foxglove=port)
    assert run.live is not None and run.live.port == port
    deadline = time.monotonic() + 5.0  # the port is free again (the server stops its threads)
    while True:
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
        time.sleep(0.1)


def test_recorder_process_without_scene_records_the_group_only(tmp_path):
    """``--no-scene``: no derived channel, the group's messages as before."""
    run_dir = tmp_path / "rd"
    run_dir.mkdir()
    out = tmp_path / "r.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "deploy.record.recorder",
            str(out),
            "--run-dir",
            str(run_dir),
            "--no-scene",
        ],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        deadline = time.monotonic() + 30
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    topics, _ = _py_topics(out)
    assert all(not t.startswith("/") for t in topics)
    _all_read(out)
