"""The group's processes through a mutual-TLS router with the group's access control, on loopback.

Real processes: a perception process given ``--router tls/... --certs DIR`` on its command line,
a planner given nothing but the environment (``LOLA_ROUTER``, ``LOLA_CERTS``: its command line
has no such options), and ``lola obstacle --router ... --certs ...``; and then a whole
``lola launch --router ... --certs ...``. This test is the launcher,
itself a client of the router; the run directory holds no other peer, so whatever arrives came
through the router. The refusals (a certificate of the CA whose name is no role, no certificate)
show that the TLS path is the one taken, and that the test could fail.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from deploy import certs
from rt_core import messages as msgs
from rt_core import zenoh_config as zc
from rt_core.group import ENV_CERTS, ENV_ROUTER, GroupNode, session_config

ROOT = Path(__file__).resolve().parents[1]
WAIT_S = 60.0  # process start-up on a loaded 2-core machine

SCENARIO = """
name = "tls-test"
[walk]
steps = 2
step_length = 0.3
step_time = 1.0
[[object]]
id = "box"
shape = "box"
size = [0.1, 0.3, 0.2]
position = [1.5, 0.0, 0.0]
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _lola(
    *args: str, env: dict | None = None, cwd: Path | None = None
) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "deploy.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=cwd or ROOT,
        env={**(env or os.environ), "PYTHONPATH": str(ROOT)},
    )


def test_session_config_picks_the_router_and_refuses_half_settings(
    tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.delenv(ENV_ROUTER, raising=False)
    monkeypatch.delenv(ENV_CERTS, raising=False)
    one_host = session_config("planner", tmp_path)
    assert "unixsock-stream" in one_host.get_json("listen/endpoints")
    monkeypatch.setenv(ENV_ROUTER, "tcp/127.0.0.1:7447")
    client = session_config("planner", tmp_path)
    assert '"client"' in client.get_json("mode") and "tcp/127.0.0.1:7447" in client.get_json(
        "connect/endpoints"
    )
    monkeypatch.setenv(ENV_ROUTER, "tls/127.0.0.1:7447")
    with pytest.raises(zc.ZenohConfigError, match="certificate directory"):
        session_config("planner", tmp_path)  # a tls/ router needs the role's certificate
    monkeypatch.delenv(ENV_ROUTER)
    with pytest.raises(zc.ZenohConfigError, match="needs a router"):
        session_config("planner", tmp_path, certs=tmp_path)


def test_perception_planner_and_lola_obstacle_work_through_a_tls_router(tmp_path: Path) -> None:
    cert_dir = tmp_path / "certs"
    certs.generate(cert_dir, ("router", "launcher", "planner", "perception", "rogue"))
    endpoint = f"tls/127.0.0.1:{_free_port()}"
    router = zenoh.open(zc.secure_router_config([endpoint], cert_dir))
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    scenario = tmp_path / "tls.toml"
    scenario.write_text(SCENARIO)
    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    node = GroupNode("launcher", run_dir, router=[endpoint], certs=cert_dir)
    status = node.subscribe("lola/sys/status/*", 256)
    obstacles = node.subscribe(msgs.KEY_OBSTACLES, 64)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop(ENV_ROUTER, None)
    env.pop(ENV_CERTS, None)
    logs = {r: open(tmp_path / f"{r}.log", "wb") for r in ("perception", "planner")}
    perception = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "perception_stub.main",
            "--run-dir",
            str(run_dir),
            "--scenario",
            str(scenario),
            "--router",
            endpoint,
            "--certs",
            str(cert_dir),
        ],
        cwd=ROOT,
        env=env,
        stdout=logs["perception"],
        stderr=subprocess.STDOUT,
    )
    planner = (
        subprocess.Popen(  # the planner's command line has no --router: the environment carries it
            [
                sys.executable,
                "-m",
                "planner.main",
                "--run-dir",
                str(run_dir),
                "--scenario",
                str(scenario),
            ],
            cwd=ROOT,
            env={**env, ENV_ROUTER: endpoint, ENV_CERTS: str(cert_dir)},
            stdout=logs["planner"],
            stderr=subprocess.STDOUT,
        )
    )
    states: dict[str, list[str]] = {"perception": [], "planner": []}
    seen: set[str] = set()

    def pump() -> None:
        for m in node.receive(status, "lola/sys/status/*"):
            states.setdefault(m["process"], []).append(m["state"])
        for m in node.receive(obstacles, msgs.KEY_OBSTACLES):
            seen.update(o["id"] for o in m["obstacles"])

    def until(cond, what: str, timeout: float = WAIT_S) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            pump()
            for name, p in (("perception", perception), ("planner", planner)):
                if p.poll() is not None:
                    raise AssertionError(
                        f"{name} exited ({p.returncode}) waiting for {what}:\n"
                        + (tmp_path / f"{name}.log").read_text(errors="replace")
                    )
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            time.sleep(0.02)

    try:
        until(
            lambda: "ready" in states["perception"] and "ready" in states["planner"], "both ready"
        )
        start = msgs.message("start", 0.0, t0_wall=time.time(), mode="realtime", duration=30.0)

        def running() -> bool:
            node.publish(msgs.KEY_START, start)
            return "running" in states["perception"] and "running" in states["planner"]

        until(running, "both running")
        until(lambda: "box" in seen, "the scenario's box from perception")

        # lola obstacle as the perception host does it: that certificate may ask the service
        probe = [
            "obstacle",
            "add",
            "ssv",
            "--id",
            "tlsprobe",
            "--point",
            "1.0",
            "0.0",
            "0.2",
            "--radius",
            "0.1",
            "--router",
            endpoint,
            "--certs",
            str(cert_dir),
            "--timeout",
            "20",
        ]
        done = _lola(*probe, env=env, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        assert "tlsprobe" in done.stdout
        until(lambda: "tlsprobe" in seen, "the added obstacle in perception's snapshot")

        # refused: a certificate of the CA whose name is no role (the ACL lets it ask nothing) ...
        rogue = _lola(
            "obstacle",
            "add",
            "ssv",
            "--id",
            "rogueprobe",
            "--point",
            "1.0",
            "0.0",
            "0.2",
            "--radius",
            "0.1",
            "--router",
            endpoint,
            "--certs",
            str(cert_dir),
            "--role",
            "rogue",
            "--timeout",
            "2",
            env=env,
            cwd=tmp_path,
        )
        assert rogue.returncode == 2 and "no perception process answered" in rogue.stderr, (
            rogue.stderr
        )
        # ... and no certificate at all: refused before any session opens
        bare = _lola(
            "obstacle", "list", "--router", endpoint, "--timeout", "2", env=env, cwd=tmp_path
        )
        assert bare.returncode == 2 and "--certs" in bare.stderr, bare.stderr
        time.sleep(0.5)
        pump()
        assert "rogueprobe" not in seen

        node.publish(msgs.KEY_STOP, msgs.message("stop", node.now(), reason="test done"))
        for p in (perception, planner):
            assert p.wait(timeout=30) == 0
        time.sleep(0.2)
        pump()
        assert states["perception"][-1] == "stopped" and states["planner"][-1] == "stopped", states
    finally:
        for p in (perception, planner):
            if p.poll() is None:
                p.kill()
                p.wait()
        for f in logs.values():
            f.close()
        node.close()
        router.close()
        for s, h in old.items():
            signal.signal(s, h)


def test_lola_launch_runs_the_whole_group_through_a_tls_router(tmp_path: Path) -> None:
    """Every process of the group (and the controller's bridge, the spare recorder) a client of one
    mutual-TLS router with the ACL: the walk succeeds, no process opened a one-host socket in the
    run directory, and the telemetry reaches another client of the router."""
    cert_dir = tmp_path / "certs"
    certs.generate(cert_dir)
    endpoint = f"tls/127.0.0.1:{_free_port()}"
    router = zenoh.open(zc.secure_router_config([endpoint], cert_dir))
    observer = zenoh.open(zc.secure_client_config([endpoint], cert_dir, "recorder"))
    telemetry: list[float] = []
    observer.declare_subscriber(msgs.KEY_TELEMETRY, lambda s: telemetry.append(time.monotonic()))
    scenario = tmp_path / "walk.toml"
    scenario.write_text(
        'name = "tls-walk"\n[walk]\nsteps = 2\nstep_length = 0.3\nstep_time = 1.0\n'
    )
    env = {k: v for k, v in os.environ.items() if k not in (ENV_ROUTER, ENV_CERTS)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "deploy.cli",
            "launch",
            str(scenario),
            "--record",
            "run.mcap",
            "--json",
            "--router",
            endpoint,
            "--certs",
            str(cert_dir),
        ],
        cwd=tmp_path,
        env={**env, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sockets: set[str] = set()
    try:
        deadline = time.monotonic() + WAIT_S
        while proc.poll() is None and time.monotonic() < deadline:
            current = tmp_path / "runs" / "current"
            if current.exists():
                try:
                    sockets.update(
                        p.name for p in Path(current.read_text().strip()).glob("*.zsock")
                    )
                except OSError:
                    pass
            time.sleep(0.1)
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        observer.close()
        router.close()
    assert proc.returncode == 0, err
    report = json.loads(out)
    assert report["success"] and report["recording"]["complete"], report
    assert report["controller"]["cycles"] > 1000
    assert sockets == set(), f"processes listened in the run directory: {sockets}"
    # the controller's telemetry, seen through the router by another client
    assert len(telemetry) > 10
