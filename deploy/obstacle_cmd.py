"""``lola obstacle add|remove|clear|list``: put real objects or SSV obstacles on a running group's
bus.

    lola obstacle add box|prism|cylinder|sphere --id ID --size S.. --position X Y Z [--yaw RAD]
                                                [--velocity VX VY VZ]
    lola obstacle add ssv --id ID (--point X Y Z | --line X1 Y1 Z1 X2 Y2 Z2 |
                                   --triangle X1 .. Z3)... --radius R
    lola obstacle remove ID
    lola obstacle clear [--all]
    lola obstacle list

Every action also takes ``--run-dir DIR``, ``--timeout S`` and ``--json``, and for a multi-host
group ``--router ENDPOINT --certs DIR`` (or ``LOLA_ROUTER``, ``LOLA_CERTS``): the command is then a
client of that router, with mutual TLS as ``--role`` (default perception: the router's access
control lets only the perception's certificate ask the obstacle service, so the command runs on the
perception host with that host's certificate).

The command asks the group's perception process (its obstacle service, a zenoh queryable on
``lola/perception/request``), which applies the request and publishes the changed snapshots at
once; the request and reply format is ``perception_stub.requests``. Which group: ``--run-dir``,
or else the run directory named in the file ``runs/current`` of the working directory, which
the launcher writes while a group runs (one line: the run directory's path, relative paths
counting from the working directory).

This command checks only the form of the arguments (how many numbers); the values (sizes,
bounds, NaN, ids) are checked by the perception process, the single authority, so that a
refusal is also counted in the run's rejected inputs. Exit status: 0 done, 1 refused by
perception (the reason is printed), 2 bad arguments, no run directory, or no group answering.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

#: the file, relative to the working directory, that names the running group's run directory
CURRENT_RUN_FILE = Path("runs") / "current"
#: the certificate ``lola obstacle`` presents to a TLS router: the only role its ACL lets ask the
#: service
OBSTACLE_CERT_ROLE = "perception"
DEFAULT_TIMEOUT = 3.0  #: s to wait for the perception process's answer
MAX_TIMEOUT = 60.0
_RETRY_PAUSE = 0.1  #: s between attempts while no queryable answers (the group may be starting)

SHAPE_SIZES = {
    "box": "depth width height",
    "prism": "depth base-width height",
    "cylinder": "radius height",
    "sphere": "radius",
}


class ObstacleCmdError(Exception):
    """A problem before or around the request: exit status 2, with this message."""


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--run-dir",
        type=Path,
        default=None,
        help=f"the running group's run directory (default: the path in {CURRENT_RUN_FILE})",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT,
        help=f"s to wait for the perception process's answer (default {DEFAULT_TIMEOUT:g})",
    )
    p.add_argument("--json", action="store_true", help="print the reply as JSON")
    p.add_argument(
        "--router",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=(
            "a multi-host group: the router's endpoint, "
            "e.g. tls/10.0.0.5:7447 (default $LOLA_ROUTER)"
        ),
    )
    p.add_argument(
        "--certs",
        type=Path,
        default=None,
        metavar="DIR",
        help=(
            "certificate directory of 'lola certs' for "
            "mutual TLS with the router (default $LOLA_CERTS)"
        ),
    )
    p.add_argument(
        "--role",
        default=OBSTACLE_CERT_ROLE,
        help=f"with --certs: whose certificate to present (default {OBSTACLE_CERT_ROLE})",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Put real objects or SSV obstacles on a running "
        "group's bus (through its perception process)."
    )
    parser.epilog = (
        "The group: --run-dir DIR, or the run directory named in "
        f"{CURRENT_RUN_FILE} of the working directory. Exit status: 0 done, "
        "1 refused by perception, 2 bad arguments or no group answering."
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    add = actions.add_parser("add", help="add a real object or an SSV obstacle")
    kinds = add.add_subparsers(dest="kind", metavar="KIND", required=True)
    for shape, sizes in SHAPE_SIZES.items():
        p = kinds.add_parser(
            shape, help=f"a real {shape} (size: {sizes}, m); perception fits its SSVs"
        )
        p.add_argument("--id", required=True, help="its id, unique on the bus")
        p.add_argument(
            "--size", type=float, nargs="+", required=True, metavar="S", help=f"{sizes} (m)"
        )
        p.add_argument(
            "--position",
            type=float,
            nargs=3,
            required=True,
            metavar=("X", "Y", "Z"),
            help="centre of its footprint now, world frame (m)",
        )
        p.add_argument("--yaw", type=float, default=0.0, help="rotation about z (rad, default 0)")
        p.add_argument(
            "--velocity",
            type=float,
            nargs=3,
            default=None,
            metavar=("VX", "VY", "VZ"),
            help="constant velocity from now on (m/s)",
        )
        _common(p)
    p = kinds.add_parser(
        "ssv", help="an obstacle that exists only as SSVs (not in the simulated world)"
    )
    p.add_argument("--id", required=True, help="its id, unique on the bus")
    p.add_argument(
        "--point",
        type=float,
        nargs=3,
        action="append",
        default=[],
        metavar="C",
        help="a point SSV: x y z",
    )
    p.add_argument(
        "--line",
        type=float,
        nargs=6,
        action="append",
        default=[],
        metavar="C",
        help="a line SSV: x1 y1 z1 x2 y2 z2",
    )
    p.add_argument(
        "--triangle",
        type=float,
        nargs=9,
        action="append",
        default=[],
        metavar="C",
        help="a triangle SSV: x1 y1 z1 x2 y2 z2 x3 y3 z3",
    )
    p.add_argument("--radius", type=float, required=True, help="radius of every part (m)")
    _common(p)
    p = actions.add_parser(
        "remove", help="remove an object or SSV obstacle by id (scenario objects too)"
    )
    p.add_argument("id")
    _common(p)
    p = actions.add_parser("clear", help="remove the run-time objects and SSV obstacles")
    p.add_argument(
        "--all", action="store_true", help="also remove the scenario's objects (present and future)"
    )
    _common(p)
    p = actions.add_parser("list", help="list the objects and SSV obstacles perception holds")
    _common(p)


# ---- the run directory --------------------------------------------------------------------------


def find_run_dir(option: Path | None, cwd: Path | None = None) -> Path:
    """``--run-dir`` if given, else the directory in ``runs/current``; else ObstacleCmdError."""
    cwd = Path.cwd() if cwd is None else cwd
    if option is not None:
        run_dir = option
        where = "--run-dir"
    else:
        current = cwd / CURRENT_RUN_FILE
        if current.is_dir():  # a symlink to the run directory serves as well
            return current
        try:
            text = current.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ObstacleCmdError(
                "no running group found: give --run-dir DIR, or run from the directory "
                f"where the launcher writes {CURRENT_RUN_FILE} (not found in {cwd})"
            ) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ObstacleCmdError(f"cannot read {current}: {exc}") from None
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        if not lines:
            raise ObstacleCmdError(f"{current} is empty: it should hold the run directory's path")
        run_dir = Path(lines[0])
        if not run_dir.is_absolute():
            run_dir = cwd / run_dir
        where = str(current)
    if not run_dir.is_dir():
        raise ObstacleCmdError(
            f"run directory {run_dir} (from {where}) does not exist: is the group running?"
        )
    return run_dir


# ---- the request ---------------------------------------------------------------------------------


def build_request(args: argparse.Namespace) -> dict:
    """The request for the parsed arguments; ObstacleCmdError when their form is wrong."""
    from perception_stub import requests as rq

    if args.action == "add" and args.kind == "ssv":
        parts: list[dict[str, Any]] = []
        for kind, flat, n in (
            ("point", args.point, 1),
            ("line", args.line, 2),
            ("triangle", args.triangle, 3),
        ):
            for c in flat:
                parts.append(
                    {
                        "type": kind,
                        "points": [c[3 * i : 3 * i + 3] for i in range(n)],
                        "radius": args.radius,
                    }
                )
        if not parts:
            raise ObstacleCmdError("add ssv needs at least one --point, --line or --triangle")
        return rq.add_ssv_request(args.id, parts)
    if args.action == "add":
        n = len(SHAPE_SIZES[args.kind].split())
        if len(args.size) != n:
            raise ObstacleCmdError(
                f"--size: a {args.kind} needs {n} number(s) "
                f"({SHAPE_SIZES[args.kind]}), got {len(args.size)}"
            )
        return rq.add_object_request(
            args.id, args.kind, args.size, args.position, args.yaw, args.velocity
        )
    if args.action == "remove":
        return rq.remove_request(args.id)
    if args.action == "clear":
        return rq.clear_request(args.all)
    return rq.list_request()


def ask(
    run_dir: Path | None,
    request: dict,
    timeout: float = DEFAULT_TIMEOUT,
    *,
    router: list[str] | None = None,
    certs: Path | None = None,
    role: str = OBSTACLE_CERT_ROLE,
):
    """Send ``request`` to the group's perception process and return its Reply.

    Opens a connect-only zenoh session (role "cli") to the perception process's endpoint alone,
    so the tool never listens and opens in milliseconds; or, with ``router`` endpoints, a client
    session of that router (with ``certs``: mutual TLS presenting ``role``'s certificate). While a
    query ends without any reply (no queryable matched: the group is starting, or perception is
    gone) it retries until ``timeout``; the service answers every query it takes, so a request it
    has applied is not sent again. ObstacleCmdError when no valid answer arrives.
    """
    import zenoh

    from perception_stub import requests as rq
    from rt_core.messages import MessageError
    from rt_core.zenoh_config import (
        ZenohConfigError,
        client_config,
        one_host_config,
        secure_client_config,
    )

    if not (0.0 < timeout <= MAX_TIMEOUT):
        raise ObstacleCmdError(f"--timeout must be in (0, {MAX_TIMEOUT:g}] s, got {timeout}")
    try:
        payload = rq.encode_request(request)
    except MessageError as exc:
        raise ObstacleCmdError(str(exc)) from None
    try:
        if router and certs is not None:
            conf = secure_client_config(router, certs, role)
        elif router:
            if any(ep.startswith("tls/") for ep in router):
                raise ZenohConfigError("a tls/ router needs --certs DIR (mutual TLS)")
            conf = client_config(router)
        elif certs is not None:
            raise ZenohConfigError(
                "--certs needs --router ENDPOINT (the certificates are for a router)"
            )
        else:
            # only perception's endpoint: opening towards all six roles waits 0.5 s for the absent
            # ones
            conf = one_host_config(run_dir, "cli", roles=("perception",))
    except ZenohConfigError as exc:
        raise ObstacleCmdError(str(exc)) from None
    where = f"router {', '.join(router)}" if router else f"run directory {run_dir}"
    deadline = time.monotonic() + timeout
    try:
        session = zenoh.open(conf)
    except Exception as exc:  # zenoh.ZError
        raise ObstacleCmdError(f"cannot open a zenoh session for {where}: {exc}") from None
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            replies = list(session.get(rq.KEY_REQUEST, payload=payload, timeout=left))
            for r in replies:
                if r.ok is None:
                    raise ObstacleCmdError(
                        "the perception process answered with an "
                        f"error: {r.err.payload.to_bytes()[:200]!r}"
                    )
                try:
                    return rq.decode_reply(r.ok.payload)
                except MessageError as exc:
                    raise ObstacleCmdError(
                        f"malformed reply from the perception process: {exc}"
                    ) from None
            if time.monotonic() + _RETRY_PAUSE >= deadline:
                break
            time.sleep(_RETRY_PAUSE)
    finally:
        session.close()
    raise ObstacleCmdError(
        f"no perception process answered on {rq.KEY_REQUEST} within {timeout:g} s ({where}): "
        "is the group running?"
        + (" (and may this certificate ask it?)" if certs is not None else "")
    )


# ---- output --------------------------------------------------------------------------------------


def _fmt_vec(v: Any) -> str:
    return "(" + ", ".join(f"{float(x):.3f}" for x in v) + ")"


def format_list(items: tuple[dict, ...] | None) -> str:
    """The items of a list reply as a table for people."""
    if not items:
        return "no obstacles"
    rows = [("ID", "KIND", "ORIGIN", "STATE", "WHAT", "WHERE")]
    for it in items:
        if it["kind"] == "object":
            what = f"{it['shape']} {'x'.join(f'{s:g}' for s in it['size'])}"
            where = _fmt_vec(it["position"]) + (
                f" v={_fmt_vec(it['velocity'])}" if it.get("velocity") is not None else ""
            )
        else:
            parts = it.get("parts") or []
            what = ", ".join(f"{p['type']} r={p['radius']:g}" for p in parts[:3]) + (
                ", ..." if len(parts) > 3 else ""
            )
            where = _fmt_vec(parts[0]["points"][0]) if parts else ""
        rows.append((it["id"], it["kind"], it["origin"], it["state"], what, where))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5] for r in rows
    )


def run(args: argparse.Namespace) -> int:
    from rt_core.messages import to_jsonable

    try:
        from rt_core.group import ENV_CERTS, router_endpoints

        request = build_request(args)
        router = router_endpoints(args.router)
        certs = (
            args.certs
            if args.certs is not None
            else (Path(os.environ[ENV_CERTS]) if os.environ.get(ENV_CERTS) else None)
        )
        run_dir = None if router else find_run_dir(args.run_dir)
        reply = ask(run_dir, request, args.timeout, router=router, certs=certs, role=args.role)
    except ObstacleCmdError as exc:
        print(f"lola obstacle: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(to_jsonable(reply.to_message()), indent=2))
    elif not reply.ok:
        pass
    elif reply.op == "list":
        print(format_list(reply.items))
    else:
        print(reply.detail)
    if not reply.ok:
        print(
            f"lola obstacle: refused by perception: {reply.reason}: {reply.detail}", file=sys.stderr
        )
        return 1
    return 0
