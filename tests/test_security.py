"""Security of the deployment: what the one-host group exposes, and the multi-host router's TLS and
access control.

One host: the configurations' endpoints are checked as data, and then the sockets of a process
that has opened every role's session are read from /proc, so that the test does not only
re-read our own configuration. The same inspection of zenoh's default configuration is the
reference that shows the inspection can fail.

Several hosts: real sessions on loopback. A router with mutual TLS and the group's access
control, clients with certificates of the group's CA (``lola certs``). Every "does not arrive"
is paired with the same exchange through a router without access control, where it does arrive.
"""

from __future__ import annotations

import ipaddress
import json
import os
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from deploy import certs
from rt_core import zenoh_config as zc

REPO = Path(__file__).resolve().parents[1]
RUN_ID = "r1"
WAIT_S = 10.0  #: generous bound for anything that should happen (discovery, delivery)
QUIET_S = 0.5  #: how long to keep listening for something that should not arrive

# ===================================================================================== one host


def _endpoint_is_local(endpoint: str, run_dir: Path | None) -> bool:
    """True for a unix socket (inside ``run_dir`` when given) or a tcp/udp/tls endpoint on a
    loopback address."""
    proto, _, addr = endpoint.partition("/")
    addr = addr.split("#", 1)[0].split("?", 1)[0]
    if proto == "unixsock-stream":
        return run_dir is None or Path(addr).resolve().parent == run_dir.resolve()
    host = addr.rsplit(":", 1)[0].strip("[]")
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name, or a wildcard like 0.0.0.0 is not an address we accept


def _config_violations(conf: zenoh.Config, run_dir: Path | None) -> list[str]:
    """What makes a configuration reachable from, or chatty on, the network; [] if all is local."""
    out = []
    listen = json.loads(conf.get_json("listen/endpoints"))
    if not isinstance(listen, list):
        out.append(
            f"listen/endpoints is {listen!r}: zenoh's "
            "default for the mode applies (wildcard address)"
        )
        listen = []
    out += [f"listens on {ep}" for ep in listen if not _endpoint_is_local(ep, run_dir)]
    connect = json.loads(conf.get_json("connect/endpoints")) or []
    out += [f"connects to {ep}" for ep in connect if not _endpoint_is_local(ep, run_dir)]
    if json.loads(conf.get_json("scouting/multicast/enabled")) is not False:
        out.append(
            "multicast scouting is not off (default on: a UDP socket on the network interface)"
        )
    gossip = json.loads(conf.get_json("scouting/gossip/enabled"))
    if gossip is not False and json.loads(conf.get_json("scouting/gossip/multihop")) is True:
        # gossip only passes on the locators that peers listen on, all local (checked above);
        # multihop would also relay what third parties announce
        out.append("multihop gossip is on")
    return out


def test_one_host_configs_listen_only_on_local_endpoints(tmp_path: Path) -> None:
    run_dir = tmp_path
    for where in (run_dir, 7450):
        for role in (*zc.GROUP_ROLES, "cli"):
            conf = zc.one_host_config(where, role)
            assert _config_violations(conf, run_dir if where == run_dir else None) == [], (
                where,
                role,
            )
    # the check does find what it looks for (else the assertions above could not fail)
    assert _config_violations(zenoh.Config(), run_dir)
    assert any(
        "listens on tcp/0.0.0.0" in v
        for v in _config_violations(zc.router_config(["tcp/0.0.0.0:7447"]), None)
    )
    assert any(
        "connects to tcp/10.0.0.5" in v
        for v in _config_violations(zc.client_config(["tcp/10.0.0.5:7447"]), None)
    )
    with_multicast = zc.one_host_config(run_dir, "planner")
    with_multicast.insert_json5("scouting/multicast/enabled", "true")
    assert _config_violations(with_multicast, run_dir) == [
        "multicast scouting is not off (default on: a UDP socket on the network interface)"
    ]
    other_dir = zc.one_host_config(run_dir / "elsewhere", "planner")
    assert any("listens on unixsock-stream" in v for v in _config_violations(other_dir, run_dir))


# A process that opens the sessions named on its command line (all at once, in threads: each
# peer waits about 0.5 s for missing partners) and holds them until its stdin closes.
OPENER = textwrap.dedent(
    """
    import json, sys, threading, zenoh
    from rt_core import zenoh_config as zc
    kind, where = sys.argv[1], json.loads(sys.argv[2])
    if kind == "group":
        confs = [zc.one_host_config(where, r) for r in (*zc.GROUP_ROLES, "cli")]
    else:
        confs = [zenoh.Config()]  # zenoh's defaults: the reference
    sessions = [None] * len(confs)
    def open_one(i):
        sessions[i] = zenoh.open(confs[i])
    threads = [threading.Thread(target=open_one, args=(i,)) for i in range(len(confs))]
    for t in threads: t.start()
    for t in threads: t.join()
    print("ready" if all(sessions) else "failed", flush=True)
    sys.stdin.read()
    for s in sessions: s.close()
    """
)

_INET_TABLES = ("tcp", "tcp6", "udp", "udp6", "udplite", "udplite6", "raw", "raw6")
_TCP_LISTEN = "0A"
_SO_ACCEPTCON = 0x10000


def _proc_sockets(pid: int) -> dict[str, object]:
    """The sockets process ``pid`` holds, by family, from /proc/<pid>/fd and /proc/<pid>/net/*.

    ``inet``: (table, local ip, local port, tcp state); ``unix_listen``: paths of listening unix
    sockets; ``unknown``: inodes found in no table (a socket family the check does not know).
    """
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    seen: set[str] = set()
    inet = []
    for table in _INET_TABLES:
        try:
            lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for line in lines:
            parts = line.split()
            if parts[9] in inodes:
                seen.add(parts[9])
                hex_ip, hex_port = parts[1].split(":")
                raw = bytes.fromhex(hex_ip)
                # /proc prints the address as 32-bit words in host (little-endian) order
                ip = ipaddress.ip_address(
                    b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
                )
                inet.append((table, ip, int(hex_port, 16), parts[3]))
    unix_listen = []
    for line in Path(f"/proc/{pid}/net/unix").read_text().splitlines()[1:]:
        parts = line.split()
        if parts[6] in inodes:
            seen.add(parts[6])
            if int(parts[3], 16) & _SO_ACCEPTCON:
                unix_listen.append(parts[7] if len(parts) > 7 else "<unnamed>")
    for table, col in (("netlink", 9), ("packet", 8)):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            parts = line.split()
            if len(parts) > col and parts[col] in inodes:
                seen.add(parts[col])
                if table == "packet":
                    # a raw link-layer socket: never acceptable
                    inet.append(("packet", None, 0, ""))
    return {"inet": inet, "unix_listen": sorted(unix_listen), "unknown": sorted(inodes - seen)}


@contextmanager
def _opened(kind: str, where: object) -> Iterator[dict[str, object]]:
    p = subprocess.Popen(
        [sys.executable, "-c", OPENER, kind, json.dumps(where)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    try:
        line = p.stdout.readline()
        assert line.strip() == "ready", f"the {kind} sessions did not open: {line!r}"
        yield _proc_sockets(p.pid)
    finally:
        p.stdin.close()
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_a_one_host_group_process_holds_only_its_run_dir_sockets() -> None:
    """Every role's session open in one process: no inet socket at all, listeners = the roles'
    run-dir sockets."""
    with tempfile.TemporaryDirectory(prefix="lola-sec-", dir="/tmp") as d:
        run_dir = Path(d).resolve()
        with _opened("group", str(run_dir)) as socks:
            # no tcp, no udp (multicast scouting), no raw socket
            assert socks["inet"] == [], socks["inet"]
            assert socks["unknown"] == []
            assert socks["unix_listen"] == sorted(
                str(run_dir / f"{r}.zsock") for r in zc.GROUP_ROLES
            )


def test_a_one_host_group_over_tcp_binds_loopback_only() -> None:
    base = _free_port(len(zc.GROUP_ROLES))
    with _opened("group", base) as socks:
        assert socks["unknown"] == [] and socks["unix_listen"] == []
        assert socks["inet"], "expected the roles' tcp sockets"
        assert all(t in ("tcp", "tcp6") and ip.is_loopback for t, ip, _, _ in socks["inet"]), socks[
            "inet"
        ]
        listening = sorted(port for _, _, port, st in socks["inet"] if st == _TCP_LISTEN)
        assert listening == [base + i for i in range(len(zc.GROUP_ROLES))]


def test_the_socket_inspection_sees_zenohs_default_exposure() -> None:
    """The reference: zenoh's default peer listens on the wildcard address and opens multicast."""
    with _opened("default", None) as socks:
        exposed = [s for s in socks["inet"] if s[1] is None or not s[1].is_loopback]
        assert exposed, socks
        assert any(t.startswith("udp") for t, *_ in socks["inet"]), (
            "multicast scouting's UDP socket expected"
        )


# ================================================================================ several hosts


def _free_port(n: int = 1) -> int:
    """A base port with ``n`` consecutive free ports on 127.0.0.1."""
    for _ in range(100):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        held = []
        try:
            for k in range(1, n):
                t = socket.socket()
                held.append(t)
                t.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for t in held:
                t.close()
    raise RuntimeError("no free ports")


@pytest.fixture(scope="module")
def cert_dir() -> Iterator[Path]:
    """The group's CA and certificates (with a ``rogue`` one: valid, of the CA, but no role)."""
    with tempfile.TemporaryDirectory(prefix="lola-certs-") as d:
        certs.generate(d, (*certs.DEFAULT_ROLES, "rogue"))
        yield Path(d)


@pytest.fixture(scope="module")
def forged_dir() -> Iterator[Path]:
    """Another CA with a certificate that claims the perception's name."""
    with tempfile.TemporaryDirectory(prefix="lola-forged-") as d:
        certs.generate(d, ("perception",))
        yield Path(d)


def _wait(cond, timeout: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


class _Net:
    """A router on a fresh loopback TLS port and its clients; closes everything on exit."""

    def __init__(self, router_conf_for) -> None:
        self.endpoint = f"tls/127.0.0.1:{_free_port()}"
        self.sessions: list[zenoh.Session] = []
        self.router = self._track(zenoh.open(router_conf_for([self.endpoint])))

    def _track(self, s: zenoh.Session) -> zenoh.Session:
        self.sessions.append(s)
        return s

    def client(self, cert_dir: Path, role: str) -> zenoh.Session:
        return self._track(zenoh.open(zc.secure_client_config([self.endpoint], cert_dir, role)))

    def close(self) -> None:
        for s in reversed(self.sessions):
            s.close()


def _exchange(
    cert_dir: Path, router_conf_for, *, wait_for_forbidden: bool = False
) -> dict[str, object]:
    """Allowed and forbidden puts and queries through one router; returns what arrived where.

    Collecting ends ``QUIET_S`` after every allowed message (and with ``wait_for_forbidden``, the
    control run without access control, every forbidden one too) has reached the recorder.

    Publishers: perception (obstacles, world), controller (command), simhost (state), planner
    (its plan step, and forbidden obstacles, command, state: a group certificate used for what
    its role may not do) and rogue (a valid certificate whose name is no role: obstacles, world,
    command, and puts on wildcard keys). The recorder subscribes to everything; the rogue also
    subscribes, and serves a fake obstacle service beside the perception's.
    """
    net = _Net(router_conf_for)
    try:
        rec = net.client(cert_dir, "recorder")
        per = net.client(cert_dir, "perception")
        ctl = net.client(cert_dir, "controller")
        sim = net.client(cert_dir, "simhost")
        pla = net.client(cert_dir, "planner")
        rog = net.client(cert_dir, "rogue")
        seen = rec.declare_subscriber("lola/**", zenoh.handlers.FifoChannel(1024))
        rogue_seen = rog.declare_subscriber("lola/**", zenoh.handlers.FifoChannel(1024))

        def serve(session: zenoh.Session, answer: bytes):
            return session.declare_queryable(
                zc.OBSTACLE_SERVICE_KEY, lambda q: q.reply(zc.OBSTACLE_SERVICE_KEY, answer)
            )

        services = [serve(per, b"perception"), serve(rog, b"rogue-service")]
        cmd, state = f"lola/bus/{RUN_ID}/command", f"lola/bus/{RUN_ID}/state"
        allowed = [
            (per, "lola/env/obstacles", b"perception-obstacles"),
            (per, "lola/world/objects", b"perception-world"),
            (ctl, cmd, b"controller-command"),
            (sim, state, b"simhost-state"),
            (pla, "lola/plan/step", b"planner-step"),
        ]
        forbidden = [
            (pla, "lola/env/obstacles", b"planner-obstacles"),
            (pla, cmd, b"planner-command"),
            (pla, state, b"planner-state"),
            (rog, "lola/env/obstacles", b"rogue-obstacles"),
            (rog, "lola/world/objects", b"rogue-world"),
            (rog, cmd, b"rogue-command"),
        ]
        pubs = {payload: (s.declare_publisher(key), key) for s, key, payload in allowed + forbidden}
        # ready when every group publisher knows of the recorder's subscriber (the rogue may never)
        group_pubs = [pubs[p][0] for s, _, p in allowed + forbidden if s is not rog]
        assert _wait(lambda: all(p.matching_status.matching for p in group_pubs)), (
            "routes never formed"
        )
        # the forbidden first: they have at least as long as the allowed ones, plus QUIET_S, to
        # arrive
        for _, _, payload in forbidden:
            pubs[payload][0].put(payload)
        rog.put("lola/env/*", b"rogue-wildcard-obstacles")
        rog.put("lola/**", b"rogue-wildcard-all")
        for _, _, payload in allowed:
            pubs[payload][0].put(payload)

        got: list[tuple[str, bytes]] = []
        want = {(key, payload) for (_, key, payload) in allowed}
        if wait_for_forbidden:
            want |= {(key, payload) for (_, key, payload) in forbidden}
            want |= {
                ("lola/env/*", b"rogue-wildcard-obstacles"),
                ("lola/**", b"rogue-wildcard-all"),
            }

        def drain() -> bool:
            while (s := seen.try_recv()) is not None:
                got.append((str(s.key_expr), s.payload.to_bytes()))
            return want <= set(got)

        assert _wait(drain), f"messages missing: {want - set(got)}"
        time.sleep(QUIET_S)
        drain()
        rogue_got = []  # what reached the rogue from others (a session's own puts reach it locally)
        while (s := rogue_seen.try_recv()) is not None:
            if not s.payload.to_bytes().startswith(b"rogue"):
                rogue_got.append(s.payload.to_bytes())

        def ask(session: zenoh.Session) -> list[bytes]:
            # a refused query ends at once (the router answers it with no reply), so a long
            # timeout costs nothing and keeps a slow machine from losing a reply
            replies = session.get(
                zc.OBSTACLE_SERVICE_KEY,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=WAIT_S,
            )
            return sorted(r.ok.payload.to_bytes() for r in replies if r.ok is not None)

        # the perception host's own tool (lola obstacle) asks with the perception certificate
        asker = net.client(cert_dir, "perception")
        assert _wait(lambda: b"perception" in ask(asker)), "the obstacle service never answered"
        result = {
            "recorder": got,
            "rogue_subscriber": rogue_got,
            "perception_asks": ask(asker),
            "planner_asks": ask(pla),
            "rogue_asks": [a for a in ask(rog) if a != b"rogue-service"],  # not its own service
        }
        for q in services:
            q.undeclare()
        return result
    finally:
        net.close()


def test_access_control_lets_each_role_publish_only_its_own_keys(cert_dir: Path) -> None:
    t0 = time.monotonic()
    r = _exchange(cert_dir, lambda listen: zc.secure_router_config(listen, cert_dir))
    payloads = sorted(p for _, p in r["recorder"])
    # exactly the allowed: perception's obstacles and world, the controller's command, the
    # simhost's state, the planner's step; nothing of the planner's or the rogue's forbidden puts
    assert payloads == sorted(
        [
            b"perception-obstacles",
            b"perception-world",
            b"controller-command",
            b"simhost-state",
            b"planner-step",
        ]
    )
    assert r["rogue_subscriber"] == []  # a certificate that is no role reads nothing either
    # only the perception serves obstacle requests, and only the perception host may send them
    assert r["perception_asks"] == [b"perception"]
    assert r["planner_asks"] == []
    assert r["rogue_asks"] == []
    assert time.monotonic() - t0 < 20


def test_without_access_control_the_same_exchange_lets_everything_through(cert_dir: Path) -> None:
    """The control experiment: the forbidden messages are really sent and would arrive."""
    tls = zc.TlsFiles.for_role(cert_dir, "router")
    r = _exchange(
        cert_dir, lambda listen: zc.router_config(listen, tls=tls), wait_for_forbidden=True
    )
    payloads = {p for _, p in r["recorder"]}
    assert {
        b"planner-obstacles",
        b"planner-command",
        b"planner-state",
        b"rogue-obstacles",
        b"rogue-world",
        b"rogue-command",
        b"rogue-wildcard-obstacles",
        b"rogue-wildcard-all",
    } <= payloads
    assert b"perception-obstacles" in r["rogue_subscriber"]
    assert r["perception_asks"] == [b"perception", b"rogue-service"]
    assert r["planner_asks"] and r["rogue_asks"]


def _client_tls(endpoint: str, ca: Path, cert: Path | None, key: Path | None) -> zenoh.Config:
    """A TLS client configuration built by hand, for certificates our functions refuse to build."""
    conf = zc.client_config([endpoint])
    tls = {"root_ca_certificate": str(ca), "enable_mtls": True, "verify_name_on_connect": True}
    if cert is not None:
        tls |= {"connect_certificate": str(cert), "connect_private_key": str(key)}
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    return conf


def test_a_client_without_a_valid_certificate_cannot_connect(
    cert_dir: Path, forged_dir: Path
) -> None:
    net = _Net(lambda listen: zc.secure_router_config(listen, cert_dir))
    try:
        ep = net.endpoint
        ca = cert_dir / "ca.pem"
        attempts = {
            "no certificate": _client_tls(ep, ca, None, None),
            "a 'perception' certificate of another CA": _client_tls(
                ep, ca, forged_dir / "perception.pem", forged_dir / "perception.key"
            ),
            "a certificate with another role's key": _client_tls(
                ep, ca, cert_dir / "perception.pem", cert_dir / "rogue.key"
            ),
            "plain tcp to the TLS port": zc.client_config([ep.replace("tls/", "tcp/")]),
            "TLS without trusting the group's CA": _client_tls(
                ep, forged_dir / "ca.pem", cert_dir / "perception.pem", cert_dir / "perception.key"
            ),
        }
        for what, conf in attempts.items():
            t0 = time.monotonic()
            with pytest.raises(zenoh.ZError):
                s = zenoh.open(conf)
                s.close()
                pytest.fail(f"{what}: the session opened")
            assert time.monotonic() - t0 < WAIT_S, what
        # the router is still up and serves a client with a valid certificate
        # (the refusals were specific)
        net.client(cert_dir, "perception")
    finally:
        net.close()


def test_a_router_name_not_in_its_certificate_is_refused(tmp_path: Path) -> None:
    """Clients verify the router: a router certificate made for another host does not pass."""
    certs.generate(tmp_path, ("router", "perception"), router_names=("router.example",))
    router = zenoh.open(
        zc.secure_router_config([f"tls/127.0.0.1:{(port := _free_port())}"], tmp_path)
    )
    try:
        with pytest.raises(zenoh.ZError):
            zenoh.open(
                zc.secure_client_config([f"tls/127.0.0.1:{port}"], tmp_path, "perception")
            ).close()
    finally:
        router.close()


# ------------------------------------------------------------------ the access-control table


def test_the_publish_table_uses_the_groups_real_keys() -> None:
    """GROUP_PUBLISHES holds literal keys (zenoh_config stays light): they must be the modules'."""
    from perception_stub.requests import KEY_REQUEST
    from rt_core import messages as msgs
    from rt_core.bus.zenoh_transport import bus_keys

    state, command = bus_keys(RUN_ID)
    assert zc.OBSTACLE_SERVICE_KEY == KEY_REQUEST
    p = zc.GROUP_PUBLISHES
    assert set(p) == set(zc.GROUP_ROLES)
    assert set(p["perception"]) == {
        msgs.KEY_OBSTACLES,
        msgs.KEY_OBSTACLE_CHANGES,
        msgs.KEY_WORLD_OBJECTS,
    }
    assert zenoh.KeyExpr(command).intersects(zenoh.KeyExpr("lola/bus/*/command"))
    assert zenoh.KeyExpr(state).intersects(zenoh.KeyExpr("lola/bus/*/state"))
    assert set(p["controller"]) == {
        msgs.KEY_PLAN_REQUEST,
        msgs.KEY_TELEMETRY,
        msgs.KEY_POSE_ESTIMATE,
        "lola/bus/*/command",
    }
    assert set(p["simhost"]) == {msgs.KEY_TRUTH, msgs.KEY_EVENTS, "lola/bus/*/state"}
    assert set(p["planner"]) == {msgs.KEY_PLAN_STEP, msgs.KEY_PLAN_STATS}
    assert set(p["launcher"]) == {msgs.KEY_WALK, msgs.KEY_RUN_INFO, msgs.KEY_START, msgs.KEY_STOP}
    # each protected key has exactly one owner
    owners = {k: [r for r, keys in p.items() if k in keys] for keys in p.values() for k in keys}
    assert all(len(o) == 1 for o in owners.values()), owners
    acl = zc.group_access_control()
    assert acl["default_permission"] == "deny"
    put_rules = {
        r["id"]: r for r in acl["rules"] if "put" in r["messages"] and r["flows"] == ["ingress"]
    }
    assert put_rules["put-recorder"]["key_exprs"] == [
        msgs.sys_key(k, "recorder") for k in ("heartbeat", "status", "rejected")
    ]
    assert all(
        msgs.KEY_OBSTACLES not in r["key_exprs"]
        for i, r in put_rules.items()
        if i != "put-perception"
    )


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: zc.group_access_control({}), "at least one role"),
        (
            lambda: zc.group_access_control({"perception": "lola/env/obstacles"}),
            "list of key expressions",
        ),
        (lambda: zc.group_access_control({"perception": ["lola//x"]}), "not a key expression"),
        (lambda: zc.group_access_control({"planner": []}), "obstacle service"),
        (
            lambda: zc.router_config(
                ["tls/127.0.0.1:7447"], access_control=zc.group_access_control()
            ),
            "needs tls",
        ),
    ],
)
def test_impossible_access_control_is_refused_by_name(call, words: str) -> None:
    with pytest.raises(zc.ZenohConfigError, match=words):
        call()
