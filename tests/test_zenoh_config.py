"""Zenoh configurations: their settings, what they listen on, real messages between processes."""

from __future__ import annotations

import hashlib
import os
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from rt_core import zenoh_config as zc

# A peer for the tests: opens the configuration named on its command line, answers every
# ping/<n> with pong carrying the sha256 of the ping, and ends when its stdin closes.
ECHO = textwrap.dedent(
    """
    import hashlib, json, sys, threading, zenoh
    from rt_core import zenoh_config as zc
    kind, arg, role = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
    conf = {"peer": lambda: zc.one_host_config(arg, role),
            "client": lambda: zc.client_config(arg),
            "router": lambda: zc.router_config(arg)}[kind]()
    s = zenoh.open(conf)
    sub = None
    if kind != "router":
        def on_ping(sample):
            s.put("lola/test/pong", hashlib.sha256(sample.payload.to_bytes()).digest())
        sub = s.declare_subscriber("lola/test/ping/*", on_ping)
    print("ready", flush=True)
    sys.stdin.read()
    if sub is not None:
        sub.undeclare()
    s.close()
    """
)


def _start(kind: str, arg: object, role: str = "planner") -> subprocess.Popen:
    import json

    p = subprocess.Popen(
        [sys.executable, "-c", ECHO, kind, json.dumps(arg), role],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    line = p.stdout.readline()
    assert line.strip() == "ready", f"the {kind} process did not start: {line!r}"
    return p


def _stop(p: subprocess.Popen) -> None:
    p.stdin.close()
    try:
        p.wait(20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        pytest.fail("the peer process did not end when asked")
    assert p.returncode == 0


def _ping_pong(session: zenoh.Session, payloads: list[bytes], timeout: float = 30.0) -> list[bytes]:
    """Send each payload until its sha256 comes back; returns the digests received."""
    sub = session.declare_subscriber("lola/test/pong", zenoh.handlers.FifoChannel(1024))
    got: list[bytes] = []
    try:
        for i, payload in enumerate(payloads):
            want = hashlib.sha256(payload).digest()
            deadline = time.monotonic() + timeout
            last_put = 0.0
            while True:
                assert time.monotonic() < deadline, (
                    f"payload {i} ({len(payload)} bytes) never came back"
                )
                # repeat until the peers have discovered each other
                if time.monotonic() - last_put > 0.2:
                    session.put(f"lola/test/ping/{i}", payload)
                    last_put = time.monotonic()
                sample = sub.try_recv()
                if sample is None:
                    time.sleep(0.002)
                    continue
                digest = sample.payload.to_bytes()
                if digest == want:
                    got.append(digest)
                    break
    finally:
        sub.undeclare()
    return got


def _free_port(n: int = 1) -> int:
    """A base port with ``n`` consecutive free ports on 127.0.0.1."""
    for _ in range(100):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        socks = []
        try:
            for k in range(1, n):
                t = socket.socket()
                socks.append(t)
                t.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free ports")


def _inet_sockets() -> list[tuple[str, str, str]]:
    """(protocol, local address, state) of this process's IPv4/IPv6 sockets, from /proc."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            link = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/net/{proto}") as f:
            next(f)
            for line in f:
                parts = line.split()
                if parts[9] in inodes:
                    out.append((proto, parts[1], parts[3]))
    return out


# 127.0.0.1 and ::1 as /proc prints them
_LOOPBACK = {"0100007F", "00000000000000000000000001000000"}


@pytest.fixture
def run_dir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="lola-z-", dir="/tmp") as d:
        yield Path(d)


# ------------------------------------------------------------------------------------ settings


def test_one_host_settings(run_dir: Path) -> None:
    conf = zc.one_host_config(run_dir, "planner")
    assert conf.get_json("mode") == '"peer"'
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("transport/unicast/qos/enabled") == "false"
    assert conf.get_json("transport/unicast/lowlatency") == "false"
    assert conf.get_json("transport/shared_memory/enabled") == "false"
    assert (
        conf.get_json("listen/endpoints")
        == f'["unixsock-stream/{run_dir.resolve()}/planner.zsock"]'
    )
    connect = conf.get_json("connect/endpoints")
    for other in set(zc.GROUP_ROLES) - {"planner"}:
        assert f"{other}.zsock" in connect
    assert "planner.zsock" not in connect
    low = zc.one_host_config(run_dir, "planner", lowlatency=True)
    assert low.get_json("transport/unicast/lowlatency") == "true"
    assert low.get_json("transport/unicast/qos/enabled") == "false"


def test_tcp_ports_follow_the_role_order() -> None:
    conf = zc.one_host_config(7500, "controller")
    assert conf.get_json("listen/endpoints") == '["tcp/127.0.0.1:7501"]'
    assert '"tcp/127.0.0.1:7500"' in conf.get_json("connect/endpoints")


def test_a_tool_outside_the_group_only_connects(run_dir: Path) -> None:
    conf = zc.one_host_config(run_dir, "cli")
    assert conf.get_json("listen/endpoints") == "[]"
    assert len(zc.GROUP_ROLES) == conf.get_json("connect/endpoints").count("unixsock-stream")


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: zc.one_host_config("/tmp", "Planner!"), "role"),
        (lambda: zc.one_host_config(0, "planner"), "port"),
        (lambda: zc.one_host_config(65535, "recorder"), "port"),
        (lambda: zc.one_host_config("/tmp/" + "d" * 120, "planner"), "sun_path"),
        (lambda: zc.one_host_config("/tmp", "cli", listen=True), "cannot listen"),
        (lambda: zc.one_host_config("/tmp", "a", roles=("a", "a")), "distinct"),
        (lambda: zc.router_config([]), "non-empty"),
        (lambda: zc.router_config("tcp/127.0.0.1:7447"), "list"),
        (lambda: zc.client_config(["127.0.0.1:7447"]), "endpoint"),
        (lambda: zc.client_config(["http/127.0.0.1:7447"]), "protocol"),
    ],
)
def test_impossible_requests_are_refused_by_name(call, words: str) -> None:
    with pytest.raises(zc.ZenohConfigError, match=words):
        call()


# ---------------------------------------------------------------------- what a session listens on


def test_default_zenoh_listens_on_every_interface_and_ours_on_none(run_dir: Path) -> None:
    """The reference: zenoh's default peer listens on the wildcard address; one-host does not."""
    s = zenoh.open(zenoh.Config())
    try:
        wildcard = [x for x in _inet_sockets() if x[1].split(":")[0] not in _LOOPBACK]
    finally:
        s.close()
    assert wildcard, (
        "the default configuration was expected to listen on the network (test reference)"
    )

    s = zenoh.open(zc.one_host_config(run_dir, "planner"))
    try:
        assert _inet_sockets() == []
        assert (run_dir / "planner.zsock").exists()
    finally:
        s.close()

    port = _free_port(len(zc.GROUP_ROLES))
    s = zenoh.open(zc.one_host_config(port, "planner"))
    try:
        socks = _inet_sockets()
        assert socks and all(addr.split(":")[0] in _LOOPBACK for _, addr, _ in socks), socks
    finally:
        s.close()


# ---------------------------------------------------------------------------- between processes


def test_one_host_peers_exchange_small_and_large_messages(run_dir: Path) -> None:
    # the echo peer starts first: our endpoint does not exist yet, it connects when we appear
    echo = _start("peer", str(run_dir), "planner")
    try:
        s = zenoh.open(zc.one_host_config(run_dir, "controller"))
        try:
            small, large = b"step", os.urandom(200_000)  # large: above lowlatency's 64 KiB batch
            assert len(_ping_pong(s, [small, large])) == 2
        finally:
            s.close()
    finally:
        _stop(echo)


def test_one_host_over_tcp_loopback() -> None:
    port = _free_port(len(zc.GROUP_ROLES))
    echo = _start("peer", port, "simhost")
    try:
        s = zenoh.open(zc.one_host_config(port, "controller"))
        try:
            assert len(_ping_pong(s, [b"state"])) == 1
        finally:
            s.close()
    finally:
        _stop(echo)


def test_clients_talk_through_a_router_process() -> None:
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = _start("router", [endpoint])
    try:
        echo = _start("client", [endpoint])
        try:
            s = zenoh.open(zc.client_config([endpoint]))
            try:
                assert len(_ping_pong(s, [b"obstacles", os.urandom(100_000)])) == 2
            finally:
                s.close()
        finally:
            _stop(echo)
    finally:
        _stop(router)


def test_a_client_without_router_fails_at_once() -> None:
    port = _free_port()
    with pytest.raises(zenoh.ZError):
        zenoh.open(zc.client_config([f"tcp/127.0.0.1:{port}"]))


# ------------------------------------------------------------------- several hosts, secured


@pytest.fixture(scope="module")
def cert_dir() -> Iterator[Path]:
    from deploy import certs

    with tempfile.TemporaryDirectory(prefix="lola-zc-certs-") as d:
        certs.generate(d, ("router", "controller"))
        yield Path(d)


def test_secure_router_and_client_settings(cert_dir: Path) -> None:
    import json

    router = zc.secure_router_config(["tls/127.0.0.1:7447"], cert_dir)
    assert router.get_json("mode") == '"router"'
    assert json.loads(router.get_json("transport/link/protocols")) == ["tls"]
    assert router.get_json("scouting/multicast/enabled") == "false"
    assert router.get_json("scouting/gossip/enabled") == "false"
    tls = json.loads(router.get_json("transport/link/tls"))
    assert tls["root_ca_certificate"] == str(cert_dir.resolve() / "ca.pem")
    assert tls["listen_certificate"] == str(cert_dir.resolve() / "router.pem")
    assert tls["listen_private_key"] == str(cert_dir.resolve() / "router.key")
    assert tls["enable_mtls"] is True and tls["close_link_on_expiration"] is True
    acl = json.loads(router.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]} == {
        r: [r] for r in zc.GROUP_ROLES
    }

    client = zc.secure_client_config(["tls/10.0.0.5:7447"], cert_dir, "controller")
    assert client.get_json("mode") == '"client"' and client.get_json("listen/endpoints") == "[]"
    tls = json.loads(client.get_json("transport/link/tls"))
    assert tls["connect_certificate"] == str(cert_dir.resolve() / "controller.pem")
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert json.loads(client.get_json("transport/link/protocols")) == ["tls"]


def test_plain_router_and_client_keep_their_settings() -> None:
    """Without tls the multi-host functions are what they were
    (the recorder's --router uses them)."""
    import json

    for conf in (
        zc.router_config(["tcp/127.0.0.1:7447"]),
        zc.client_config(["tcp/127.0.0.1:7447"]),
    ):
        assert json.loads(conf.get_json("transport/link/tls"))["root_ca_certificate"] is None
        assert conf.get_json("transport/link/protocols") == "null"
        assert json.loads(conf.get_json("access_control"))["enabled"] is False


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda d: zc.secure_router_config(["tcp/0.0.0.0:7447"], d), "must be 'tls/"),
        (
            lambda d: zc.secure_client_config(
                ["tls/127.0.0.1:7447", "tcp/127.0.0.1:7448"], d, "controller"
            ),
            "must be 'tls/",
        ),
        (lambda d: zc.secure_client_config(["tls/127.0.0.1:7447"], d, "planner"), "planner.pem"),
        (lambda d: zc.secure_router_config(["tls/127.0.0.1:7447"], d / "missing"), "ca.pem"),
        (lambda d: zc.secure_client_config(["tls/127.0.0.1:7447"], d, "Planner!"), "role"),
        (
            lambda d: zc.secure_router_config(
                ["tls/127.0.0.1:7447"], d, access_control={"enabled": True, "bogus": 1}
            ),
            "refused by zenoh",
        ),
    ],
)
def test_impossible_secure_requests_are_refused_by_name(cert_dir: Path, call, words: str) -> None:
    with pytest.raises(zc.ZenohConfigError, match=words):
        call(cert_dir)
