"""Publish one obstacle into a running lola group from outside: plain zenoh and msgpack only.

    taskset -c 0 python publish_obstacle.py --run-dir /tmp/lola-XXXX --source eco --id eco-bar \
        --line 1.05 -0.22 0.04 1.05 -0.02 0.04 --radius 0.04 --rate 20 --until 8.0

    python publish_obstacle.py --router tcp/10.0.0.5:7447 ...      # a group on a router

Everything this needs is in docs/channels.md ("Clients from outside the group"): where the group
listens (one host: ``unixsock-stream/<run dir>/<role>.zsock``, the run directory is named in
``runs/current`` of the launcher's working directory; several hosts: the router's endpoint), how
to learn the group clock (``t0_wall`` of ``lola/sys/start``, which the launcher repeats every
second), and what a ``lola.obstacles/1`` snapshot must hold and meet (stamped on the group clock
within 0.5 s old / 0.25 s ahead, ids of at most 64 characters, at most 64 parts of one obstacle,
8 MiB a message). Receivers keep this source's newest snapshot next to perception's and use
their union; a snapshot older than 0.5 s expires once this client stops. The receivers'
refusals of this client's snapshots are printed as they are published on
``lola/sys/rejected/<process>``. Exit status 0 when it published until the end, 1 when the group
never started (no ``lola/sys/start`` within ``--wait`` s), 2 for bad arguments.

On the robot's host, run it off the controller loop's CPU (the last one; ``taskset -c 0`` on two
CPUs). No import of the project: this is what a client written from the documentation looks like.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

import msgpack
import zenoh

KEY_OBSTACLES = "lola/env/obstacles"
KEY_START = "lola/sys/start"
KEY_STOP = "lola/sys/stop"
KEY_REJECTED = "lola/sys/rejected/*"


def session_config(run_dir: Path | None, router: str | None) -> zenoh.Config:
    """A peer that dials every role's unix socket in the run directory (one host), or a client of
    the router; it listens on nothing, with multicast scouting off and the group's transport
    settings (lowlatency off, QoS off), as every member of the group has them."""
    conf = zenoh.Config()
    if router:
        conf.insert_json5("mode", json.dumps("client"))
        endpoints = [router]
    else:
        assert run_dir is not None
        conf.insert_json5("mode", json.dumps("peer"))
        endpoints = [f"unixsock-stream/{p}" for p in sorted(run_dir.resolve().glob("*.zsock"))]
        if not endpoints:
            raise SystemExit(f"publish_obstacle: no <role>.zsock socket in {run_dir}")
    conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/unicast/lowlatency", "false")
    conf.insert_json5("transport/unicast/qos/enabled", "false")
    return conf


def snapshot(t: float, source: str, oid: str, part: dict) -> bytes:
    """One ``lola.obstacles/1`` message: the envelope (schema, t), then the body, every number a
    float (the fields in the declared order decode on the receivers' fast path)."""
    msg = {
        "schema": "lola.obstacles/1",
        "t": t,
        "source": source,
        "obstacles": [{"id": oid, "parts": [part], "stamp": t}],
    }
    return msgpack.packb(msg, use_bin_type=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--run-dir", type=Path, help="the group's run directory (one host)")
    where.add_argument("--router", help="the router's endpoint, e.g. tcp/10.0.0.5:7447")
    p.add_argument("--source", default="eco", help="this client's source name (<= 64 chars)")
    p.add_argument("--id", default="eco-1", help="the obstacle's id (<= 64 chars)")
    shape = p.add_mutually_exclusive_group(required=True)
    shape.add_argument("--point", type=float, nargs=3, metavar=("X", "Y", "Z"))
    shape.add_argument("--line", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"))
    p.add_argument("--radius", type=float, required=True, help="m, the swept sphere's radius")
    p.add_argument("--rate", type=float, default=20.0, help="Hz, 4-1000 (at least one per 0.5 s)")
    p.add_argument("--from", dest="t_from", type=float, default=0.0, help="group time to begin")
    p.add_argument("--until", type=float, default=float("inf"), help="group time to stop")
    p.add_argument("--wait", type=float, default=30.0, help="s to wait for the group's start")
    args = p.parse_args(argv)
    if not 4.0 <= args.rate <= 1000.0:  # receivers expire a source silent for 0.5 s
        p.error("--rate must be in [4, 1000] Hz")
    if args.point is not None:
        part = {"type": "point", "points": [[float(c) for c in args.point]]}
    else:
        a = [float(c) for c in args.line]
        part = {"type": "line", "points": [a[:3], a[3:]]}
    part["radius"] = float(args.radius)

    session = zenoh.open(session_config(args.run_dir, args.router))
    started, stopped = threading.Event(), threading.Event()
    t0: list[float] = []

    def on_start(sample: zenoh.Sample) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        if not t0:
            t0.append(float(m["t0_wall"]))
            started.set()

    def on_rejected(sample: zenoh.Sample) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        if m.get("channel") == KEY_OBSTACLES:
            print(f"rejected by {m.get('process')}: {m.get('reason')}: {m.get('detail')}")

    subs = [
        session.declare_subscriber(KEY_START, on_start),
        session.declare_subscriber(KEY_STOP, lambda _s: stopped.set()),
        session.declare_subscriber(KEY_REJECTED, on_rejected),
    ]
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopped.set())
    sent = 0
    try:
        if not started.wait(args.wait):  # the launcher repeats lola/sys/start every second
            print(f"publish_obstacle: no {KEY_START} within {args.wait:g} s", file=sys.stderr)
            return 1
        print(f"t0_wall {t0[0]:.6f}: group time now {time.time() - t0[0]:.3f} s", flush=True)
        pub = session.declare_publisher(KEY_OBSTACLES)
        period, due = 1.0 / args.rate, time.time() - t0[0]
        while not stopped.is_set():
            t = time.time() - t0[0]  # the group clock: s since t0
            if t >= args.until:
                break
            if t >= args.t_from:
                pub.put(snapshot(t, args.source, args.id, part))
                sent += 1
            due = max(due + period, t)  # late (a stall): go on from now, never catch up
            stopped.wait(max(0.0, due - (time.time() - t0[0])))
        print(f"published {sent} snapshots as source {args.source!r}", flush=True)
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
