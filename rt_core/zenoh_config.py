"""Zenoh configurations for the process group: one host (peers) and several hosts (a router).

One host: every process is a peer listening only on its own unix socket in the run directory (or
``tcp/127.0.0.1:<port>``), multicast scouting off, so nothing listens on a network interface.
Several hosts: clients of one router; ``secure_router_config`` and ``secure_client_config`` add
mutual TLS and the router's access control by certificate CN (``GROUP_PUBLISHES``). lowlatency
and shared memory are off by default (lowlatency silently drops messages over 64 KiB), and
``MAX_MESSAGE_BYTES`` bounds what a peer can make a process allocate. Why each setting, measured:
docs/channels.md, "Zenoh configuration"."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

#: the long-lived processes of the group; each listens on its own endpoint on one host
GROUP_ROLES: tuple[str, ...] = (
    "launcher",
    "controller",
    "planner",
    "simhost",
    "perception",
    "recorder",
)

#: largest message a session accepts from the network (bytes); above every channel's own limit
MAX_MESSAGE_BYTES = 64 * 1024 * 1024

#: default for ``transport/unicast/lowlatency``; False because lowlatency drops messages > 64 KiB
LOWLATENCY_DEFAULT = False

#: sun_path of a unix socket holds 108 bytes including the terminating NUL
_UNIX_PATH_MAX = 107

_VALID_ROLE_CHARS = set("abcdefghijklmnopqrstuvwxyz0123456789_-")


class ZenohConfigError(ValueError):
    """An impossible configuration request (bad role, port, endpoint or socket path)."""


def _check_role(role: str) -> None:
    if not isinstance(role, str) or not role or not set(role) <= _VALID_ROLE_CHARS:
        raise ZenohConfigError(f"role must be a non-empty string of [a-z0-9_-], got {role!r}")


def _check_port(port: int) -> None:
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ZenohConfigError(f"tcp port must be an integer in 1..65535, got {port!r}")


def _check_endpoint(endpoint: str) -> None:
    if not isinstance(endpoint, str) or "/" not in endpoint:
        raise ZenohConfigError(
            f"endpoint must look like 'tcp/HOST:PORT' or 'unixsock-stream/PATH', got {endpoint!r}"
        )
    proto = endpoint.split("/", 1)[0]
    if proto not in {"tcp", "udp", "tls", "quic", "unixsock-stream", "ws"}:
        raise ZenohConfigError(f"endpoint {endpoint!r}: unknown protocol {proto!r}")


def role_endpoint(
    where: str | os.PathLike[str] | int, role: str, roles: Sequence[str] = GROUP_ROLES
) -> str:
    """The endpoint on which ``role`` listens on one host.

    ``where`` is either a run directory (unix socket ``<dir>/<role>.zsock``) or a base tcp port
    (``tcp/127.0.0.1:<base + index of role in roles>``).
    """
    _check_role(role)
    if isinstance(where, int) and not isinstance(where, bool):
        if role not in roles:
            raise ZenohConfigError(f"role {role!r} has no port: it is not one of {list(roles)}")
        port = where + list(roles).index(role)
        _check_port(where)
        _check_port(port)
        return f"tcp/127.0.0.1:{port}"
    if isinstance(where, (str, os.PathLike)):
        path = Path(where).resolve() / f"{role}.zsock"
        if len(os.fsencode(str(path))) > _UNIX_PATH_MAX:
            raise ZenohConfigError(
                f"unix socket path {str(path)!r} is {len(os.fsencode(str(path)))} bytes; at most "
                f"{_UNIX_PATH_MAX} fit in sun_path: use a shorter run directory or a tcp port"
            )
        return f"unixsock-stream/{path}"
    raise ZenohConfigError(f"where must be a run directory or a base tcp port, got {where!r}")


def _base_config(mode: str, lowlatency: bool, shm: bool) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/unicast/lowlatency", json.dumps(bool(lowlatency)))
    # lowlatency refuses to start with QoS on; without lowlatency QoS off still saves a priority
    # lookup per message and keeps both variants' framing identical on every link
    conf.insert_json5("transport/unicast/qos/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(bool(shm)))
    conf.insert_json5("transport/link/rx/max_message_size", str(MAX_MESSAGE_BYTES))
    conf.insert_json5("adminspace/enabled", "false")
    return conf


def one_host_config(
    where: str | os.PathLike[str] | int,
    role: str,
    *,
    roles: Sequence[str] = GROUP_ROLES,
    listen: bool | None = None,
    lowlatency: bool = LOWLATENCY_DEFAULT,
    shm: bool = False,
) -> zenoh.Config:
    """Peer configuration for ``role`` when the whole group runs on one host.

    The peer listens on its own endpoint (see ``role_endpoint``) and connects to the endpoints of
    every other role in ``roles``. A short-lived tool (``lola obstacle ...``, a test) uses a role
    outside ``roles``; it then only connects (``listen`` defaults to ``role in roles``).
    Every peer of one group must use the same ``lowlatency`` value: links between the two kinds
    are refused.
    """
    _check_role(role)
    for r in roles:
        _check_role(r)
    if len(set(roles)) != len(roles):
        raise ZenohConfigError(f"roles must be distinct, got {list(roles)}")
    if listen is None:
        listen = role in roles
    if listen and role not in roles:
        raise ZenohConfigError(f"role {role!r} cannot listen: it is not one of {list(roles)}")
    conf = _base_config("peer", lowlatency, shm)
    own = [role_endpoint(where, role, roles)] if listen else []
    others = [role_endpoint(where, r, roles) for r in roles if r != role]
    conf.insert_json5("listen/endpoints", json.dumps(own))
    conf.insert_json5("connect/endpoints", json.dumps(others))
    return conf


@dataclass(frozen=True)
class TlsFiles:
    """One session's TLS files: the group's CA certificate, and this session's certificate and key.

    The router presents its certificate to the clients and checks theirs against the CA; a client
    presents its own and checks the router's. ``for_role`` names the files ``lola certs`` writes.
    """

    ca: Path
    cert: Path
    key: Path

    @classmethod
    def for_role(cls, cert_dir: str | os.PathLike[str], role: str) -> TlsFiles:
        """``<cert_dir>/ca.pem``, ``<cert_dir>/<role>.pem``, ``<cert_dir>/<role>.key``, absolute."""
        _check_role(role)
        d = Path(cert_dir).resolve()
        return cls(d / "ca.pem", d / f"{role}.pem", d / f"{role}.key")

    def check(self) -> None:
        """ZenohConfigError naming a missing file (zenoh's own error at open does not say which)."""
        for what, path in (
            ("CA certificate", self.ca),
            ("certificate", self.cert),
            ("private key", self.key),
        ):
            if not Path(path).is_file():
                raise ZenohConfigError(
                    f"TLS {what} {str(path)!r} does not exist (make it with 'lola certs DIR')"
                )


def _check_tls_endpoints(endpoints: Sequence[str]) -> None:
    for ep in endpoints:
        if not ep.startswith("tls/"):
            raise ZenohConfigError(
                f"endpoint {ep!r}: with TLS every endpoint must be "
                "'tls/HOST:PORT' (any other protocol would carry "
                "unauthenticated, unencrypted traffic past the certificate checks)"
            )


def _apply_tls(conf: zenoh.Config, tls: TlsFiles, side: str) -> None:
    """Mutual TLS, the session's only protocol; ``side`` "listen" (router) or "connect" (client)."""
    tls.check()
    settings: dict[str, Any] = {
        "root_ca_certificate": str(tls.ca),
        f"{side}_certificate": str(tls.cert),
        f"{side}_private_key": str(tls.key),
        # the router demands a client certificate signed by the CA; its common name is the role
        # that the access control rules name
        "enable_mtls": True,
        # a link is closed when a certificate expires, not kept open on a once-valid certificate
        "close_link_on_expiration": True,
    }
    if side == "connect":
        # the router's certificate must name the host dialled (its subjectAltNames)
        settings["verify_name_on_connect"] = True
    conf.insert_json5("transport/link/tls", json.dumps(settings))
    conf.insert_json5("transport/link/protocols", '["tls"]')
    # gossip would tell a client about other zenoh nodes' locators; it needs only its router
    conf.insert_json5("scouting/gossip/enabled", "false")


# ------------------------------------------------------------------------ access control (router)

#: the obstacle service of the perception process (perception_stub.requests.KEY_REQUEST): a
#: queryable
OBSTACLE_SERVICE_KEY = "lola/perception/request"
#: the only role that may serve the obstacle service (declare its queryable, reply)
OBSTACLE_SERVICE_ROLE = "perception"
#: roles that may send obstacle requests: on a multi-host group, ``lola obstacle`` runs on the
#: perception host with that host's certificate
OBSTACLE_REQUEST_ROLES: tuple[str, ...] = ("perception",)

#: the keys each role of a multi-host group may put, besides its own ``lola/sys/<kind>/<role>``
#: (see docs/channels.md, "From:"). Literal strings, not imports of rt_core.messages and
#: rt_core.bus.zenoh_transport, so that this module stays light (bus_zenoh pulls in pinocchio);
#: tests/test_security.py checks that they equal those modules' keys.
GROUP_PUBLISHES: dict[str, tuple[str, ...]] = {
    "launcher": ("lola/cmd/walk", "lola/run/info", "lola/sys/start", "lola/sys/stop"),
    "controller": (
        "lola/plan/request",
        "lola/ctrl/telemetry",
        "lola/ctrl/pose",
        "lola/bus/*/command",
    ),
    "planner": ("lola/plan/step", "lola/plan/stats"),
    "simhost": ("lola/sim/truth", "lola/sim/events", "lola/bus/*/state"),
    "perception": ("lola/world/objects", "lola/env/obstacles", "lola/env/obstacles/changes"),
    "recorder": (),
}

#: the per-process keys of every role (rt_core.messages.sys_key)
_SYS_KINDS = ("heartbeat", "status", "rejected")


def group_access_control(
    publishes: Mapping[str, Sequence[str]] = GROUP_PUBLISHES,
    *,
    service_role: str = OBSTACLE_SERVICE_ROLE,
    requesters: Sequence[str] = OBSTACLE_REQUEST_ROLES,
) -> dict[str, Any]:
    """The router's ``access_control`` section: who may put, subscribe, serve and ask what.

    Default deny, then allow per role (a subject per role, matched by the certificate's common
    name): put on the keys of ``publishes[role]`` and on its own ``lola/sys/*/<role>`` keys;
    subscribe to and receive every ``lola/**`` key; ``service_role`` alone declares the obstacle
    queryable and replies; ``requesters`` alone query it. Why deny by default: zenoh's explicit
    deny wins over an explicit allow, and a subject cannot say "every certificate but the
    perception's", so "deny obstacles to the others" would let a certificate with an unlisted
    name (or a put on a wildcard key such as ``lola/env/*``) through. With default deny, a
    certificate whose name is no role may do nothing at all, and a wildcard put is allowed only
    when the rule's key expression includes it.
    """
    roles = list(publishes)
    if not roles:
        raise ZenohConfigError("publishes must name at least one role")
    for r in [*roles, service_role, *requesters]:
        _check_role(r)
    for r in [service_role, *requesters]:
        if r not in publishes:
            raise ZenohConfigError(
                f"role {r!r} of the obstacle service is not one of the roles {roles}"
            )
    for r, keys in publishes.items():
        if isinstance(keys, str):
            raise ZenohConfigError(
                f"publishes[{r!r}] must be a list of key expressions, got a string"
            )
        for k in keys:
            try:
                zenoh.KeyExpr(k)
            except Exception as exc:  # zenoh raises ZError for an invalid key expression
                raise ZenohConfigError(
                    f"publishes[{r!r}]: {k!r} is not a key expression ({exc})"
                ) from None

    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for r in roles:
        keys = [*publishes[r], *(f"lola/sys/{kind}/{r}" for kind in _SYS_KINDS)]
        rules.append(
            {
                "id": f"put-{r}",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["put"],
                "key_exprs": keys,
            }
        )
        policies.append({"id": f"publish-{r}", "rules": [f"put-{r}"], "subjects": [r]})
    rules += [
        # a client's subscriptions reach the router, the router's samples and declarations reach the
        # client (publishers learn of matching subscribers: rt_core.bus.zenoh_transport waits for
        # that)
        {
            "id": "subscribe",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber"],
            "key_exprs": ["lola/**"],
        },
        {
            "id": "deliver",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["put", "declare_subscriber", "declare_queryable"],
            "key_exprs": ["lola/**"],
        },
        {
            "id": "serve-obstacles",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_queryable", "reply"],
            "key_exprs": [OBSTACLE_SERVICE_KEY],
        },
        {
            "id": "forward-obstacle-requests",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["query"],
            "key_exprs": [OBSTACLE_SERVICE_KEY],
        },
        {
            "id": "request-obstacles",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["query"],
            "key_exprs": [OBSTACLE_SERVICE_KEY],
        },
        {
            "id": "obstacle-replies",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["reply"],
            "key_exprs": [OBSTACLE_SERVICE_KEY],
        },
    ]
    policies += [
        {"id": "read", "rules": ["subscribe", "deliver"], "subjects": roles},
        {
            "id": "obstacle-service",
            "rules": ["serve-obstacles", "forward-obstacle-requests"],
            "subjects": [service_role],
        },
        {
            "id": "obstacle-requests",
            "rules": ["request-obstacles", "obstacle-replies"],
            "subjects": list(dict.fromkeys(requesters)),
        },
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": r, "cert_common_names": [r]} for r in roles],
        "policies": policies,
    }


# --------------------------------------------------------------------------------- several hosts


def router_config(
    listen: Sequence[str],
    *,
    lowlatency: bool = LOWLATENCY_DEFAULT,
    shm: bool = False,
    tls: TlsFiles | None = None,
    access_control: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """Router configuration for a group spread over several hosts: listens on ``listen`` only.

    Typical: ``router_config(["tcp/0.0.0.0:7447"])`` on the host that all others can reach, or
    ``["tcp/10.0.0.5:7447"]`` to bind one interface. Clients must use the same ``lowlatency``.
    With ``tls`` (then every endpoint is ``tls/``) the router demands a client certificate from
    the group's CA; ``access_control`` (e.g. ``group_access_control()``) needs ``tls``, since its
    subjects are certificate names. ``secure_router_config`` sets both.
    """
    if isinstance(listen, str) or not listen:
        raise ZenohConfigError(f"listen must be a non-empty list of endpoints, got {listen!r}")
    for ep in listen:
        _check_endpoint(ep)
    if access_control is not None and tls is None:
        raise ZenohConfigError(
            "access_control names roles by their TLS certificates: it needs tls=TlsFiles(...)"
        )
    conf = _base_config("router", lowlatency, shm)
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", "[]")
    if tls is not None:
        _check_tls_endpoints(listen)
        _apply_tls(conf, tls, "listen")
    if access_control is not None:
        try:
            conf.insert_json5("access_control", json.dumps(dict(access_control)))
        except zenoh.ZError as exc:  # zenoh checks the schema here (unknown fields, message kinds)
            raise ZenohConfigError(f"access_control refused by zenoh: {exc}") from None
    return conf


def client_config(
    connect: Sequence[str],
    *,
    lowlatency: bool = LOWLATENCY_DEFAULT,
    shm: bool = False,
    tls: TlsFiles | None = None,
) -> zenoh.Config:
    """Client configuration for a process on any host of a multi-host group: connects to the
    router(s).

    A client listens on nothing; opening it raises ``zenoh.ZError`` at once if no router answers
    (also when the router refuses its certificate). With ``tls`` every endpoint is ``tls/`` and
    the router's certificate must name the host in the endpoint.
    """
    if isinstance(connect, str) or not connect:
        raise ZenohConfigError(
            f"connect must be a non-empty list of router endpoints, got {connect!r}"
        )
    for ep in connect:
        _check_endpoint(ep)
    conf = _base_config("client", lowlatency, shm)
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", "[]")
    if tls is not None:
        _check_tls_endpoints(connect)
        _apply_tls(conf, tls, "connect")
    return conf


def secure_router_config(
    listen: Sequence[str],
    cert_dir: str | os.PathLike[str],
    *,
    lowlatency: bool = LOWLATENCY_DEFAULT,
    shm: bool = False,
    access_control: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """The router of a multi-host group on an untrusted network: mutual TLS and the group's access
    control.

    ``cert_dir`` holds ``ca.pem``, ``router.pem`` and ``router.key`` (``lola certs``);
    ``listen`` e.g. ``["tls/10.0.0.5:7447"]``. ``access_control`` defaults to
    ``group_access_control()``.
    """
    acl = group_access_control() if access_control is None else access_control
    return router_config(
        listen,
        lowlatency=lowlatency,
        shm=shm,
        tls=TlsFiles.for_role(cert_dir, "router"),
        access_control=acl,
    )


def secure_client_config(
    connect: Sequence[str],
    cert_dir: str | os.PathLike[str],
    role: str,
    *,
    lowlatency: bool = LOWLATENCY_DEFAULT,
    shm: bool = False,
) -> zenoh.Config:
    """A client of ``secure_router_config``: presents ``<cert_dir>/<role>.pem``; the router grants
    what ``role`` may do."""
    return client_config(
        connect, lowlatency=lowlatency, shm=shm, tls=TlsFiles.for_role(cert_dir, role)
    )
