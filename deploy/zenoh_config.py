"""Zenoh configurations for the process group: one host (peers on private endpoints) and several hosts (a router).

Why these settings (measured on the project's 2-core VM with zenoh 1.10, see docs/channels.md):

- Multicast scouting is off everywhere. It would open a UDP socket on the network interface and
  let any zenoh process on the LAN join the bus; the group knows its endpoints in advance.
- One host: every long-lived process is a *peer* that listens on its own endpoint only, a unix
  socket in the run directory (or ``tcp/127.0.0.1:<port>``), and connects to the endpoints of the
  other roles. Nothing listens on a network interface. Start order does not matter: a peer whose
  partners are not up yet opens anyway (it waits about 0.5 s once) and the later one connects.
- ``transport/unicast/lowlatency`` requires QoS off. It removes batching and priority queues, but
  it also removes fragmentation: a message larger than one batch (64 KiB) is dropped *silently*.
  Obstacle snapshots with many obstacles exceed that, so lowlatency is an option, not the
  default; ``lola bench ipc`` measures what it is worth (see docs/channels.md).
- Shared memory transport is off by default: its ``/dev/shm/*.zenoh`` files outlive killed
  processes, and the group's messages are small. The hard 2 ms path does not use zenoh at all
  (the actuator bus is ``rt_core/shm_bus.py``).
- The largest accepted network message is bounded (``MAX_MESSAGE_BYTES``) so that a peer cannot
  make a process allocate a gigabyte; the message decoders bound each channel further.
- Several hosts: one zenoh *router* (a Python session opened in router mode is enough) listens on
  the hosts' network; every process is a *client* connecting to it. A client fails at once with
  a clear error when no router answers.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Sequence

import zenoh

#: the long-lived processes of the group; each listens on its own endpoint on one host
GROUP_ROLES: tuple[str, ...] = ("launcher", "controller", "planner", "simhost", "perception", "recorder")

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
        raise ZenohConfigError(f"endpoint must look like 'tcp/HOST:PORT' or 'unixsock-stream/PATH', got {endpoint!r}")
    proto = endpoint.split("/", 1)[0]
    if proto not in {"tcp", "udp", "tls", "quic", "unixsock-stream", "ws"}:
        raise ZenohConfigError(f"endpoint {endpoint!r}: unknown protocol {proto!r}")


def role_endpoint(where: str | os.PathLike[str] | int, role: str, roles: Sequence[str] = GROUP_ROLES) -> str:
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


def router_config(
    listen: Sequence[str], *, lowlatency: bool = LOWLATENCY_DEFAULT, shm: bool = False
) -> zenoh.Config:
    """Router configuration for a group spread over several hosts: listens on ``listen`` only.

    Typical: ``router_config(["tcp/0.0.0.0:7447"])`` on the host that all others can reach, or
    ``["tcp/10.0.0.5:7447"]`` to bind one interface. Clients must use the same ``lowlatency``.
    """
    if isinstance(listen, str) or not listen:
        raise ZenohConfigError(f"listen must be a non-empty list of endpoints, got {listen!r}")
    for ep in listen:
        _check_endpoint(ep)
    conf = _base_config("router", lowlatency, shm)
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", "[]")
    return conf


def client_config(
    connect: Sequence[str], *, lowlatency: bool = LOWLATENCY_DEFAULT, shm: bool = False
) -> zenoh.Config:
    """Client configuration for a process on any host of a multi-host group: connects to the router(s).

    A client listens on nothing; opening it raises ``zenoh.ZError`` at once if no router answers.
    """
    if isinstance(connect, str) or not connect:
        raise ZenohConfigError(f"connect must be a non-empty list of router endpoints, got {connect!r}")
    for ep in connect:
        _check_endpoint(ep)
    conf = _base_config("client", lowlatency, shm)
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", "[]")
    return conf
