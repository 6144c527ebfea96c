"""The perception process as a real subprocess: the test plays the launcher (start, stop) and checks
what it publishes against the scenario file, with geometry checked independently of the fitter.

Independent references: object existence and poses are recomputed here from the scenario's own
numbers (position + velocity (t - appear_at)); object points are generated here from shape and
size (vertices, rims and random interior points); SSV containment uses tests/ssv_reference.py.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ssv_reference import closest_point_segment, closest_point_triangle

from rt_core import messages as msgs
from rt_core.group import GroupNode

ROOT = Path(__file__).resolve().parents[1]
STATUS_KEY = msgs.sys_key("status", "perception")
RATE = 20.0
PERIOD = 1.0 / RATE

SCENARIO = """
name = "perception-test"
[walk]
steps = 0
step_length = 0.0
step_time = 1.0

[[object]]
id = "static"
shape = "box"
size = [0.1, 0.3, 0.2]
position = [1.5, 0.0, 0.0]
yaw = 0.3

[[object]]
id = "hand"
shape = "box"
size = [0.08, 0.35, 0.161]
position = [1.2, -0.11, 0.0]
[object.ssv]
parts = [{ type = "line", points = [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]], radius = 0.10 }]

[[object]]
id = "late"
shape = "cylinder"
size = [0.05, 0.2]
position = [2.0, 0.5, 0.0]
appear_at = 0.8
vanish_at = 1.6

[[object]]
id = "mover"
shape = "sphere"
size = [0.1]
position = [0.0, 1.0, 0.0]
appear_at = 0.3
velocity = [0.2, -0.1, 0.0]

[[object]]
id = "wedge"
shape = "prism"
size = [0.09, 0.13, 0.3]
position = [1.5, -0.4, 0.0]
yaw = 1.1
velocity = [0.0, 0.1, 0.0]
"""

#: the scenario's numbers, written out again: the reference for existence and poses
DEFS: dict[str, dict[str, Any]] = {
    "static": dict(shape="box", size=(0.1, 0.3, 0.2), position=(1.5, 0.0, 0.0), yaw=0.3),
    "hand": dict(shape="box", size=(0.08, 0.35, 0.161), position=(1.2, -0.11, 0.0)),
    "late": dict(
        shape="cylinder", size=(0.05, 0.2), position=(2.0, 0.5, 0.0), appear_at=0.8, vanish_at=1.6
    ),
    "mover": dict(
        shape="sphere",
        size=(0.1,),
        position=(0.0, 1.0, 0.0),
        appear_at=0.3,
        velocity=(0.2, -0.1, 0.0),
    ),
    "wedge": dict(
        shape="prism",
        size=(0.09, 0.13, 0.3),
        position=(1.5, -0.4, 0.0),
        yaw=1.1,
        velocity=(0.0, 0.1, 0.0),
    ),
}


def exists(d: dict, t: float) -> bool:
    return d.get("appear_at", 0.0) <= t < d.get("vanish_at", math.inf)


def pose_at(d: dict, t: float) -> np.ndarray:
    return np.array(d["position"]) + np.array(d.get("velocity", (0.0, 0.0, 0.0))) * (
        t - d.get("appear_at", 0.0)
    )


# ---- independent geometry ------------------------------------------------------------------------


def object_points(
    shape: str,
    size: tuple[float, ...],
    position: np.ndarray,
    yaw: float,
    n: int = 200,
    seed: int = 0,
) -> np.ndarray:
    """Points of the solid object (its vertices or rim and random interior points), world frame."""
    rng = np.random.default_rng(seed)
    if shape == "box":
        d, w, h = size
        corners = np.array(
            [[sx * d / 2, sy * w / 2, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, h)]
        )
        inner = rng.uniform([-d / 2, -w / 2, 0.0], [d / 2, w / 2, h], (n, 3))
        local = np.vstack([corners, inner])
    elif shape == "prism":
        d, w, h = size
        tri = np.array([[-w / 2, 0.0], [w / 2, 0.0], [0.0, h]])
        verts = np.array([[x, *yz] for x in (-d / 2, d / 2) for yz in tri])
        u = rng.dirichlet([1.0, 1.0, 1.0], n) @ tri
        inner = np.column_stack([rng.uniform(-d / 2, d / 2, n), u])
        local = np.vstack([verts, inner])
    elif shape == "cylinder":
        r, h = size
        a = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
        rim = np.array([[r * math.cos(x), r * math.sin(x), z] for x in a for z in (0.0, h)])
        rho, phi = r * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
        inner = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(0, h, n)])
        local = np.vstack([rim, inner])
    elif shape == "sphere":
        (r,) = size
        k = np.arange(60) + 0.5
        polar, az = np.arccos(1 - 2 * k / 60), np.pi * (1 + 5**0.5) * k
        surf = r * np.column_stack(
            [np.cos(az) * np.sin(polar), np.sin(az) * np.sin(polar), np.cos(polar)]
        )
        local = np.vstack([surf, [[0.0, 0.0, 0.0]]]) + [0.0, 0.0, r]
    else:
        raise AssertionError(shape)
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return local @ R.T + position


def part_distance(p: np.ndarray, part: dict) -> float:
    """Signed distance from p to one SSV part (core distance - radius)."""
    pts = np.asarray(part["points"], dtype=float)
    if part["type"] == "point":
        d = float(np.linalg.norm(p - pts[0]))
    elif part["type"] == "line":
        d = closest_point_segment(p, pts[0], pts[1])[0]
    else:
        d = closest_point_triangle(p, pts)[0]
    return d - float(part["radius"])


def uncovered(points: np.ndarray, parts: list[dict], tol: float = 1e-9) -> float:
    """The largest distance of a point outside every part (0 when all are covered)."""
    worst = 0.0
    for p in points:
        worst = max(worst, min(part_distance(p, q) for q in parts))
    return worst if worst > tol else 0.0


# ---- the group: this test as the launcher, perception as a subprocess ----------------------------


class Group:
    """A launcher GroupNode in this process and a perception subprocess in a fresh run directory;
    collects every world, obstacle and status message with its arrival time."""

    def __init__(
        self, tmp_path: Path, scenario: str = SCENARIO, extra: tuple[str, ...] = ()
    ) -> None:
        self.run_dir = tmp_path / "run"
        self.run_dir.mkdir()
        self.scenario = tmp_path / "scenario.toml"
        self.scenario.write_text(scenario)
        self._signals = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
        self.node = GroupNode("launcher", self.run_dir)
        self.subs = {
            k: self.node.subscribe(k, 512)
            for k in (msgs.KEY_WORLD_OBJECTS, msgs.KEY_OBSTACLES_ALL, STATUS_KEY)
        }
        self.world: list[dict] = []
        self.obstacles: list[dict] = []  # each message's whole set (changes replayed: _replay)
        self.changes = 0  # change messages among them
        self._held: dict[str, dict] = {}
        self.status: list[dict] = []
        self.stderr_path = tmp_path / "perception.stderr"
        self._stderr = open(self.stderr_path, "wb")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "perception_stub.main",
                "--run-dir",
                str(self.run_dir),
                "--scenario",
                str(self.scenario),
                *extra,
            ],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=self._stderr,
        )
        self.t0_wall: float | None = None

    def stderr(self) -> str:
        self._stderr.flush()
        return self.stderr_path.read_text(errors="replace")

    def pump(self) -> None:
        self.world += self.node.receive(self.subs[msgs.KEY_WORLD_OBJECTS], msgs.KEY_WORLD_OBJECTS)
        for m in self.node.receive(self.subs[msgs.KEY_OBSTACLES_ALL], msgs.KEY_OBSTACLES):
            self.obstacles.append(self._replay(m))
        self.status += self.node.receive(self.subs[STATUS_KEY], STATUS_KEY)

    def _replay(self, m: dict) -> dict:
        """The source's set after ``m``: a snapshot is it; changes remove their ids from the set
        of the message they build on and put their items in (none may be lost on loopback).
        ``sent``: the ids the message itself carried."""
        if m["schema"] == "lola.obstacle_changes/1":
            prev = self._held[m["source"]]
            assert m["base"] == prev["seq"] and m["seq"] == m["base"] + 1, (m["base"], prev["seq"])
            items = {o["id"]: o for o in prev["obstacles"]}
            for oid in m["removed"]:
                del items[oid]
            items.update({o["id"]: o for o in m["obstacles"]})
            self.changes += 1
            sent = {o["id"] for o in m["obstacles"]}
            m = dict(m, obstacles=sorted(items.values(), key=lambda o: o["id"]), sent=sent)
        else:
            m = dict(m, sent={o["id"] for o in m["obstacles"]})
        self._held[m["source"]] = m
        return m

    def states(self) -> list[str]:
        return [m["state"] for m in self.status]

    def until(self, cond: Callable[[], bool], timeout: float = 20.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"timed out waiting for {what}; perception stderr:\n{self.stderr()}"
                )
            if self.proc.poll() is not None and not cond():
                self.pump()
                if cond():
                    return
                raise AssertionError(
                    f"perception exited ({self.proc.returncode}) "
                    f"while waiting for {what}:\n{self.stderr()}"
                )
            time.sleep(0.02)
            self.pump()

    def start(self) -> None:
        """Once perception is ready, as the launcher does, publish the start message
        (the same t0_wall each time) until it reports running: group time 0 is then close to its
        start."""
        self.until(lambda: "ready" in self.states(), what="status ready")
        self.t0_wall = time.time()
        start = msgs.message("start", 0.0, t0_wall=self.t0_wall, mode="realtime", duration=5.0)

        def running() -> bool:
            self.node.publish(msgs.KEY_START, start)
            return "running" in self.states()

        self.until(running, what="status running")

    def run_for(self, seconds: float) -> None:
        """Collect until group time ``seconds``."""
        assert self.t0_wall is not None
        self.until(
            lambda: time.time() - self.t0_wall >= seconds,
            timeout=seconds + 20.0,
            what=f"t = {seconds}",
        )

    def stop(self, how: str = "message", timeout: float = 20.0) -> int:
        """Stop perception by a stop message or SIGTERM; returns its exit status."""
        if how == "message":
            self.node.publish(msgs.KEY_STOP, msgs.message("stop", 0.0, reason="test done"))
        else:
            self.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        while self.proc.poll() is None and time.monotonic() < deadline:
            if how == "message":
                self.node.publish(msgs.KEY_STOP, msgs.message("stop", 0.0, reason="test done"))
            time.sleep(0.05)
            self.pump()
        rc = self.proc.wait(timeout=5)
        self.until(
            lambda: "stopped" in self.states() or "failed" in self.states(),
            timeout=5.0,
            what="final status",
        )
        return rc

    def final_status(self) -> dict:
        return [m for m in self.status if m["state"] in ("stopped", "failed")][-1]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.node.close()
        self._stderr.close()
        for s, h in self._signals.items():
            signal.signal(s, h)


@pytest.fixture
def group(tmp_path: Path):
    """A factory of Groups, all closed at the end."""
    made: list[Group] = []

    def make(scenario: str = SCENARIO, *extra: str) -> Group:
        g = Group(tmp_path, scenario, extra)
        made.append(g)
        return g

    yield make
    for g in made:
        g.close()


def ids_of(msg: dict, list_name: str) -> set[str]:
    return {o["id"] for o in msg[list_name]}


def rate_of(msgs_: list[dict], t0: float, t1: float) -> float:
    ts = sorted(m["t"] for m in msgs_ if t0 <= m["t"] <= t1)
    assert len(ts) > 5
    return (len(ts) - 1) / (ts[-1] - ts[0])


# ---- tests ---------------------------------------------------------------------------------------


def test_scenario_objects_appear_move_vanish_and_are_covered(group) -> None:
    g = group()
    g.start()
    g.run_for(2.2)
    rc = g.stop("message")
    assert rc == 0, g.stderr()
    assert g.states()[-2:] == ["stopping", "stopped"]
    assert g.final_status()["rejected"] == {}

    world = [m for m in g.world if m["source"] == "perception"]
    obst = [m for m in g.obstacles if m["source"] == "perception"]
    assert len(world) > 30 and len(obst) > 30
    # a full snapshot a second (numbered as the changes), the changes in between
    full = [m["t"] for m in obst if "removed" not in m]
    assert 2 <= len(full) <= 4 and g.changes == len(obst) - len(full), (full, g.changes)
    assert [m["seq"] for m in obst] == list(range(len(obst)))
    # moving objects are in every change message, the static ones only when they appear
    for m in obst:
        if "removed" in m:
            assert {"mover", "wedge"} & ids_of(m, "obstacles") <= m["sent"], m["t"]
            assert "static" not in m["sent"] and "hand" not in m["sent"], m["t"]
    # content follows the scenario exactly at each message's own time
    for m in world:
        assert ids_of(m, "objects") == {k for k, d in DEFS.items() if exists(d, m["t"])}, m["t"]
        for o in m["objects"]:
            d = DEFS[o["id"]]
            assert o["shape"] == d["shape"]
            np.testing.assert_allclose(o["size"], d["size"])
            np.testing.assert_allclose(o["position"], pose_at(d, m["t"]), atol=1e-9)
            assert o["yaw"] == pytest.approx(d.get("yaw", 0.0))
    for m in obst:
        assert ids_of(m, "obstacles") == {k for k, d in DEFS.items() if exists(d, m["t"])}, m["t"]
        # no latency: what a message carries is stamped with its time (an unchanged item of a
        # change message keeps the stamp of the message that last carried it)
        assert all(o["stamp"] == m["t"] for o in m["obstacles"] if o["id"] in m["sent"])
        assert all(o["stamp"] <= m["t"] for o in m["obstacles"])

    # appearance and vanishing are published within a few publication periods of their time
    first_late = min(m["t"] for m in world if "late" in ids_of(m, "objects"))
    gone_late = min(m["t"] for m in world if m["t"] >= 1.6)
    assert 0.8 <= first_late <= 0.8 + 4 * PERIOD
    assert 1.6 <= gone_late <= 1.6 + 4 * PERIOD
    assert min(m["t"] for m in obst if "late" in ids_of(m, "obstacles")) <= 0.8 + 4 * PERIOD

    # the moving sphere really moved along its velocity
    mover = [
        (m["t"], next(o for o in m["objects"] if o["id"] == "mover"))
        for m in world
        if "mover" in ids_of(m, "objects")
    ]
    (ta, a), (tb, b) = mover[0], mover[-1]
    assert tb - ta > 1.5
    np.testing.assert_allclose(
        np.subtract(b["position"], a["position"]), np.multiply([0.2, -0.1, 0.0], tb - ta), atol=1e-9
    )
    assert a["velocity"] == pytest.approx([0.2, -0.1, 0.0])

    # the SSVs cover the true object (world message of the same time) everywhere
    by_t = {m["t"]: m for m in world}
    checked = 0
    for m in obst[::4]:
        w = by_t[m["t"]]
        truth = {o["id"]: o for o in w["objects"]}
        for o in m["obstacles"]:
            tw = truth[o["id"]]
            pts = object_points(
                tw["shape"], tuple(tw["size"]), np.array(tw["position"]), tw["yaw"], seed=checked
            )
            assert uncovered(pts, o["parts"]) == 0.0, (o["id"], m["t"])
            checked += 1
    assert checked > 20
    # the hand-made SSV is used as given
    hand = next(o for o in obst[-1]["obstacles"] if o["id"] == "hand")
    assert (
        len(hand["parts"]) == 1
        and hand["parts"][0]["type"] == "line"
        and hand["parts"][0]["radius"] == 0.10
    )
    np.testing.assert_allclose(
        hand["parts"][0]["points"], [[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]]
    )

    # rate: 20 Hz, plus a few on-change publications
    r = rate_of(world, 0.1, 2.1)
    assert 10.0 <= r <= 30.0, r
    assert rate_of(obst, 0.1, 2.1) == pytest.approx(r, rel=0.05)


LATENCY_SCENARIO = """
name = "latency-test"
[walk]
steps = 0
step_length = 0.0
step_time = 1.0
[[object]]
id = "late"
shape = "box"
size = [0.2, 0.2, 0.2]
position = [1.0, 0.0, 0.0]
appear_at = 0.4
vanish_at = 1.0
[[object]]
id = "ball"
shape = "sphere"
size = [0.1]
position = [0.0, 0.5, 0.0]
velocity = [0.5, 0.0, 0.0]
"""


def test_latency_and_noise_delay_and_inflate_the_sensed_obstacles(group) -> None:
    L, sigma = 0.3, 0.01
    g = group(
        LATENCY_SCENARIO, "--latency", str(L), "--noise", str(sigma), "--seed", "3", "--rate", "25"
    )
    defs = {
        "late": dict(
            shape="box",
            size=(0.2, 0.2, 0.2),
            position=(1.0, 0.0, 0.0),
            appear_at=0.4,
            vanish_at=1.0,
        ),
        "ball": dict(
            shape="sphere", size=(0.1,), position=(0.0, 0.5, 0.0), velocity=(0.5, 0.0, 0.0)
        ),
    }
    g.start()
    g.run_for(1.6)
    assert g.stop("sigterm") == 0, g.stderr()
    assert g.final_status()["state"] == "stopped"

    for m in g.world:  # the truth is not delayed
        assert ids_of(m, "objects") == {k for k, d in defs.items() if exists(d, m["t"])}
    assert len(g.obstacles) > 20
    displaced = []
    for m in g.obstacles:
        stamp = m["t"] - L
        assert ids_of(m, "obstacles") == {k for k, d in defs.items() if exists(d, stamp)}, m["t"]
        for o in m["obstacles"]:
            assert o["stamp"] == pytest.approx(stamp, abs=1e-9)
            d = defs[o["id"]]
            pts = object_points(d["shape"], d["size"], pose_at(d, stamp), 0.0, n=60)
            # noisy, delayed, still conservative
            assert uncovered(pts, o["parts"]) == 0.0, (o["id"], m["t"])
            # noiseless: the centre point with radius R; noisy: R + 3 sigma, moved <= 3 sigma
            if o["id"] == "ball":
                (part,) = o["parts"]
                assert part["radius"] == pytest.approx(0.1 + 3 * sigma)
                e = np.linalg.norm(np.subtract(part["points"][0], pose_at(d, stamp) + [0, 0, 0.1]))
                assert e <= 3 * sigma + 1e-12
                displaced.append(e)
    assert max(displaced) > 0.0
    first = min(m["t"] for m in g.obstacles if "late" in ids_of(m, "obstacles"))
    assert 0.4 + L <= first <= 0.4 + L + 4 / 25
    assert 10.0 <= rate_of(g.obstacles, 0.1, 1.5) <= 30.0


def test_the_configurations_perception_values_are_used_and_the_flags_override_them(
    group, tmp_path: Path
) -> None:
    """The run's configuration file (as the launcher writes it) sets the latency and the rate;
    the command line's ``--rate`` wins over the file's. The stamps lag by the file's latency,
    the publications come at the flag's rate (not the file's 10 Hz nor the default 20)."""
    from rt_core.config import default_config, save_config

    L = 0.2
    cfg = default_config().with_changes({"perception": {"latency": L, "rate": 10.0}})
    path = save_config(cfg, tmp_path / "config.json")
    g = group(LATENCY_SCENARIO, "--config", str(path), "--rate", "30")
    g.start()
    g.run_for(1.6)
    assert g.stop("sigterm") == 0, g.stderr()
    # the moving ball is sensed anew at every publication: its stamp is the publication's time
    # less the latency (a late wake-up on a busy machine publishes the same stamp later)
    lag = [m["t"] - o["stamp"] for m in g.obstacles for o in m["obstacles"] if o["id"] == "ball"]
    assert len(lag) > 20 and min(lag) >= L - 1e-9, lag
    assert float(np.median(lag)) == pytest.approx(L, abs=0.01), lag
    assert 27.0 <= rate_of(g.world, 0.1, 1.5) <= 33.0


def test_stop_before_start_and_bad_arguments(group, tmp_path: Path) -> None:
    g = group()
    g.until(lambda: "ready" in g.states(), what="status ready")
    g.proc.send_signal(signal.SIGTERM)
    assert g.proc.wait(timeout=20) == 0
    g.until(lambda: "stopped" in g.states(), timeout=5.0, what="stopped")
    assert "running" not in g.states()

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "perception_stub.main", *args],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )

    d = tmp_path / "r2"
    d.mkdir()
    p = run("--run-dir", str(d), "--scenario", "flat", "--rate", "50")
    assert p.returncode == 2 and "--rate must be in [10, 30], got 50" in p.stderr
    p = run("--run-dir", str(d), "--scenario", "flat", "--noise", "nan")
    assert p.returncode == 2 and "--noise" in p.stderr
    p = run("--run-dir", str(d), "--scenario", str(tmp_path / "missing.toml"))
    assert p.returncode == 2 and "missing.toml: no such scenario file" in p.stderr
    fast = SCENARIO.replace("velocity = [0.2, -0.1, 0.0]", "velocity = [500.0, 0.0, 0.0]")
    (tmp_path / "fast.toml").write_text(fast)
    p = run("--run-dir", str(d), "--scenario", str(tmp_path / "fast.toml"))
    assert p.returncode == 2 and "velocity" in p.stderr and "100" in p.stderr, p.stderr


# ---- the loop on a simulated clock: exact schedule, no wall time ---------------------------------


class SimClock:
    """Monotonic time that only sleep() advances; records every sleep."""

    def __init__(self) -> None:
        self.t = 0.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        assert dt >= 0.0
        self.sleeps.append(dt)
        self.t += dt


class FakeQuery:
    def __init__(self, payload: bytes) -> None:
        self.payload = payload
        self.replies: list[tuple[str, bytes]] = []
        self.dropped = False

    def __enter__(self) -> FakeQuery:
        return self

    def __exit__(self, *exc: object) -> None:
        self.dropped = True

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append((key, payload))


class FakeNode:
    """What PerceptionProcess uses of a GroupNode; group time is the simulated clock."""

    role = "perception"

    def __init__(
        self, clock: SimClock, stop_at: float, queries: list[tuple[float, FakeQuery]]
    ) -> None:
        self.clock, self.stop_at = clock, stop_at
        self.stop_requested = False
        self.rejections = msgs.Rejections(process="perception")
        self.published: list[tuple[float, str, dict]] = []
        node = self

        class Queryable:
            def try_recv(self):
                if queries and queries[0][0] <= node.clock.t:
                    return queries.pop(0)[1]
                return None

            def undeclare(self) -> None:
                pass

        class Session:
            def declare_queryable(self, key, handler, complete=False):
                assert key == "lola/perception/request"
                return Queryable()

        self.session = Session()

    def now(self) -> float:
        return self.clock.t

    def tick(self) -> None:
        self.stop_requested = self.clock.t >= self.stop_at

    def publish(self, key: str, msg: dict) -> None:
        msgs.encode(msg, key)  # every publication is valid on its channel
        self.published.append((self.clock.t, key, msg))

    def publish_payload(self, key: str, payload: bytes) -> None:
        self.published.append((self.clock.t, key, msgs.decode(payload, key)))  # valid, decoded


def test_loop_publishes_on_the_rate_grid_at_each_change_and_sleeps_between() -> None:
    import tomllib

    from perception_stub import requests as rq
    from perception_stub.main import POLL_PERIOD, PerceptionProcess, PerceptionWorld
    from perception_stub.timeline import Timeline
    from rt_core.world.scenario import parse_scenario

    clock = SimClock()
    add = FakeQuery(
        rq.encode_request(rq.add_object_request("b1", "box", [0.1, 0.1, 0.1], [1.0, 1.0, 0.0]))
    )
    bad = FakeQuery(b"\xc1")
    node = FakeNode(clock, 2.2, [(1.234, add), (1.5, bad)])
    world = PerceptionWorld(Timeline.from_scenario(parse_scenario(tomllib.loads(SCENARIO))))
    PerceptionProcess(node, world, RATE, clock=clock, sleep=clock.sleep).run()

    pubs = [(t, m) for t, k, m in node.published if k == msgs.KEY_WORLD_OBJECTS]
    times = np.array([t for t, _ in pubs])
    obstacle_keys = (msgs.KEY_OBSTACLES, msgs.KEY_OBSTACLE_CHANGES)
    assert len(pubs) == len([1 for _, k, _ in node.published if k in obstacle_keys])
    # each appearance and vanishing is published within a millisecond, a request within a poll
    # period
    for c, within, oid, present in (
        (0.3, 1e-3, "mover", True),
        (0.8, 1e-3, "late", True),
        (1.6, 1e-3, "late", False),
        (1.234, POLL_PERIOD + 1e-9, "b1", True),
    ):
        near = [(t, m) for t, m in pubs if c <= t <= c + within]
        assert near and (oid in ids_of(near[0][1], "objects")) == present, (c, oid)
        assert near[0][0] == next(t for t, k, m in node.published if t >= c and k in obstacle_keys)
    # otherwise on the rate grid: no gap longer than one period, most gaps exactly one
    gaps = np.diff(times)
    assert gaps.max() <= PERIOD + 1e-9
    assert np.sum(np.abs(gaps - PERIOD) < 1e-9) >= len(gaps) - 8
    # requests answered; the bad one refused and counted
    assert rq.decode_reply(add.replies[0][1]).ok and add.dropped
    no = rq.decode_reply(bad.replies[0][1])
    assert not no.ok and no.reason == "not_msgpack" and bad.dropped
    assert node.rejections.as_dict() == {rq.KEY_REQUEST: {"not_msgpack": 1}}
    assert [
        m["process"] for t, k, m in node.published if k == msgs.sys_key("rejected", "perception")
    ] == ["perception"]
    # it sleeps between wake-ups: about one wake-up per poll period, no busy loop
    sleeps = np.array(clock.sleeps)
    assert len(sleeps) <= 2.2 / POLL_PERIOD * 1.1 + 10
    assert np.sum(sleeps < 1e-4) <= 10


@pytest.mark.parametrize("full_period", [0.0, 0.5])
def test_full_period_numbers_snapshots_and_changes_or_sends_plain_snapshots(full_period) -> None:
    """``--full-period``: 0 gives a plain snapshot (no seq) at every publication, as before
    changes; otherwise a numbered snapshot every period and numbered changes in between, each
    building on the one before, whose replay is the snapshot perception would send then."""
    import tomllib

    from perception_stub.main import PerceptionProcess, PerceptionWorld
    from perception_stub.timeline import Timeline
    from rt_core.world.scenario import parse_scenario

    clock = SimClock()
    node = FakeNode(clock, 2.2, [])
    world = PerceptionWorld(Timeline.from_scenario(parse_scenario(tomllib.loads(SCENARIO))))
    PerceptionProcess(
        node, world, RATE, clock=clock, sleep=clock.sleep, full_period=full_period
    ).run()
    obst = [(t, k, m) for t, k, m in node.published if k.startswith("lola/env/obstacles")]
    fresh = PerceptionWorld(Timeline.from_scenario(parse_scenario(tomllib.loads(SCENARIO))))
    if full_period == 0.0:
        assert {k for _, k, _ in obst} == {msgs.KEY_OBSTACLES}
        assert all(m["seq"] is None for _, _, m in obst)
        return
    assert [m["seq"] for _, _, m in obst] == list(range(len(obst)))
    full = [t for t, k, _ in obst if k == msgs.KEY_OBSTACLES]
    assert len(full) == 5 and np.all(np.diff(full) >= full_period - 1e-9), full  # 0, 0.5, ... 2.0
    held: dict = {}
    for t, k, m in obst:
        if k == msgs.KEY_OBSTACLES:
            held = {o["id"]: o for o in m["obstacles"]}
        else:
            assert m["base"] == m["seq"] - 1
            for oid in m["removed"]:
                del held[oid]
            held.update({o["id"]: o for o in m["obstacles"]})
        # the ids from the scenario's numbers; the geometry from a fresh perception's snapshot
        # (this one's timeline forgets objects once they are gone)
        assert set(held) == {oid for oid, d in DEFS.items() if exists(d, m["t"])}, m["t"]
        expect = fresh.obstacles_message(m["t"])["obstacles"]
        assert sorted(held) == [o["id"] for o in expect], m["t"]
        for o in expect:
            for a, b in zip(held[o["id"]]["parts"], o["parts"]):
                np.testing.assert_allclose(a["points"], b["points"], atol=1e-12)
                assert a["radius"] == b["radius"]


# ---- the odometry frame ------------------------------------------------------------------------


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _pose_estimate(t: float, pos: np.ndarray, yaw: float, n: int = 10) -> dict:
    """A controller pose estimate batch of n cycles ending at t, every cycle estimating pos, yaw."""
    return msgs.message(
        "pose_estimate",
        t,
        t_cycle=t - 0.002 * np.arange(n)[::-1],
        base_pos_est=np.tile(pos, (n, 1)),
        base_quat_est=np.tile([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)], (n, 1)),
    )


def test_odometry_frame_places_the_obstacles_where_the_robot_believes_it_stands(
    group, tmp_path: Path
) -> None:
    """``perception.frame = "odometry"``: this test, as the simulator host and the controller,
    publishes a true base pose and an estimate off by 36 mm horizontally, 4 mm in height and
    0.02 rad in heading; every obstacle then comes mapped so that, relative to the estimated
    base on the floor, it is where the true object is relative to the true base, at its own
    height (the scenario's numbers, not perception's fits, are the reference). Before any
    estimate arrives the world frame holds; an estimate moved by 0.4 mm (under the 1 mm
    tolerance) re-sends nothing, one moved by 5 mm re-maps."""
    from rt_core.config import default_config, save_config

    # the newest pairing is the map (no median window: what the tolerance does, alone)
    cfg = default_config().with_changes({"perception": {"frame": "odometry", "frame_window": 0.0}})
    g = group(SCENARIO, "--config", str(save_config(cfg, tmp_path / "config.json")))
    g.start()
    p_true, yaw_true = np.array([0.5, 0.2, 0.9]), 0.1

    def publish(p_est: np.ndarray, yaw_est: float) -> None:
        t = time.time() - g.t0_wall
        g.node.publish(msgs.KEY_POSE_ESTIMATE, _pose_estimate(t, p_est, yaw_est))
        quat = [math.cos(yaw_true / 2), 0.0, 0.0, math.sin(yaw_true / 2)]
        g.node.publish(
            msgs.KEY_TRUTH,
            msgs.message(
                "sim_truth",
                t - 0.001,
                base={"pos": p_true, "quat": quat},
                contacts=[],
                clearance=1.0,
                fell=False,
            ),
        )

    def relative_hand(m: dict, p_base: np.ndarray, yaw_base: float) -> np.ndarray:
        """The hand-made line relative to the point below the base, in its heading's axes."""
        (o,) = [o for o in m["obstacles"] if o["id"] == "hand"]
        below = np.array([p_base[0], p_base[1], 0.0])
        return (np.asarray(o["parts"][0]["points"]) - below) @ _yaw_matrix(yaw_base)

    hand_world = np.array([[1.2, -0.285, 0.07], [1.2, 0.065, 0.07]])
    hand_rel_true = (hand_world - [p_true[0], p_true[1], 0.0]) @ _yaw_matrix(yaw_true)

    def mapped_for(p_est: np.ndarray, yaw_est: float) -> Callable[[dict], bool]:
        def ok(m: dict) -> bool:
            return np.allclose(relative_hand(m, p_est, yaw_est), hand_rel_true, atol=1e-9)

        return ok

    # before any estimate: the world frame
    g.run_for(0.5)
    before = len(g.obstacles)
    assert before > 3
    for m in g.obstacles:
        np.testing.assert_allclose(
            [o for o in m["obstacles"] if o["id"] == "hand"][0]["parts"][0]["points"],
            hand_world,
            atol=1e-12,
        )

    def until_mapped(p_est: np.ndarray, yaw_est: float, what: str) -> int:
        ok = mapped_for(p_est, yaw_est)

        def seen() -> bool:
            publish(p_est, yaw_est)
            return bool(g.obstacles) and ok(g.obstacles[-1])

        g.until(seen, what=what)
        return len(g.obstacles)

    p1, yaw1 = p_true + [0.03, -0.02, 0.004], yaw_true + 0.02
    k1 = until_mapped(p1, yaw1, "the obstacles mapped into the estimated frame")
    # every object is covered where it stands relative to the estimated base
    D_R = _yaw_matrix(yaw1) @ _yaw_matrix(yaw_true).T
    D_t = np.r_[p1[:2], 0.0] - D_R @ np.r_[p_true[:2], 0.0]
    m = g.obstacles[-1]
    t_content = m["obstacles"][0]["stamp"]
    for o in m["obstacles"]:
        d = DEFS[o["id"]]
        pts = object_points(d["shape"], d["size"], pose_at(d, t_content), d.get("yaw", 0.0), n=60)
        assert uncovered(pts @ D_R.T + D_t, o["parts"]) == 0.0, o["id"]
    # an estimate 0.4 mm off the mapped one: below the tolerance, nothing moves
    p_small = p1 + [0.0004, 0.0, 0.0]
    g.until(lambda: (publish(p_small, yaw1), len(g.obstacles) >= k1 + 8)[1], what="8 publications")
    for m in g.obstacles[k1:]:
        assert mapped_for(p1, yaw1)(m), m["t"]
    # 5 mm: re-mapped
    p2 = p1 + [0.0, 0.005, 0.0]
    until_mapped(p2, yaw1, "the obstacles re-mapped after a 5 mm change of the estimate")
    assert g.stop("sigterm") == 0, g.stderr()
    assert "odometry frame re-mapped 2 times" in g.stderr(), g.stderr()
