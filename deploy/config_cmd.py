"""``lola config [SCENARIO] [--json] [--set KEY=VALUE ...]``: the effective configuration of a run.

The shipped ``rt_core/config/lola.toml``, the scenario's ``[params]`` and the command line's
``--com-height``, ``--period``, ``--no-rca`` and ``--set`` (any key, e.g. ``--set
controller.rca.obstacle.activation=0.04``; the value in TOML syntax), in that order; the same flags
exist on ``lola launch`` and ``lola campaign``, so what this prints is what those run.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import tomllib


def add_config_flags(p: argparse.ArgumentParser) -> None:
    """The command-line overrides of the configuration (lola launch, config and campaign)."""
    p.add_argument(
        "--com-height", type=float, default=None, help="walking CoM height, m (robot.com_height)"
    )
    p.add_argument(
        "--period",
        type=float,
        default=None,
        metavar="S",
        help="the controller's period, s: 0.002 (default) or 0.001 (controller.period; the bus "
        "and the simulator's exchange follow it, the planner keeps planner.period)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="set_params",
        help="change one configuration value (dotted key, TOML value; repeatable)",
    )


def overrides_of(args: argparse.Namespace) -> dict[str, Any]:
    """The partial configuration document the flags stand for; ValueError names a bad ``--set``."""
    from rt_core.config.typed import set_key

    out: dict[str, Any] = {}

    def put(dotted: str, value: Any) -> None:
        try:
            set_key(out, dotted, value)
        except TypeError as exc:
            raise ValueError(f"--set {exc}") from None

    for item in getattr(args, "set_params", []) or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not p for p in key.split(".")):
            raise ValueError(f"--set takes KEY=VALUE with a dotted key, got {item!r}")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise ValueError(f"--set {key}: {text!r} is not a TOML value") from None
        put(key, value)
    if getattr(args, "com_height", None) is not None:
        put("robot.com_height", args.com_height)
    if getattr(args, "period", None) is not None:
        put("controller.period", args.period)
    if getattr(args, "no_rca", False):
        put("controller.rca.enabled", False)
    return out


def config_of(args: argparse.Namespace, scenario: Any):
    """The run's configuration: defaults, the scenario's [params], then the flags."""
    from rt_core.config import load_config

    return load_config(scenario.params, overrides_of(args), source=f"{scenario.name}")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenario",
        nargs="?",
        default=None,
        help="scenario file or built-in name whose [params] apply (default: none)",
    )
    p.add_argument("--json", action="store_true", help="print the configuration as JSON")
    p.add_argument(
        "--no-rca", action="store_true", help="as on lola launch: controller.rca.enabled = false"
    )
    p.add_argument(
        "--changes", action="store_true", help="only the values that differ from the defaults"
    )
    add_config_flags(p)


def run(args: argparse.Namespace) -> int:
    from rt_core.config import ConfigError, load_config
    from rt_core.world.scenario import ScenarioError, load_scenario

    try:
        if args.scenario is not None:
            scenario = load_scenario(args.scenario)
            cfg = config_of(args, scenario)
        else:
            cfg = load_config(None, overrides_of(args), source="command line")
    except (ScenarioError, ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"lola config: {exc}", file=sys.stderr)
        return 2
    data = cfg.changes() if args.changes else cfg.to_data()
    if args.json:
        print(json.dumps({"digest": cfg.digest(), "config": data}, indent=2))
    elif args.changes:
        for k, v in data.items():
            print(f"{k} = {_toml_value(v)}")
    else:
        print(f"# digest {cfg.digest()}")
        print(to_toml(data), end="")
    return 0


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def to_toml(data: dict[str, Any], prefix: str = "") -> str:
    """A nested document as TOML: each table's values, then its sub-tables."""
    lines = []
    values = {k: v for k, v in data.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    if prefix and values:
        lines.append(f"[{prefix}]")
    for k, v in values.items():
        lines.append(f"{k} = {_toml_value(v)}")
    if values:
        lines.append("")
    text = "\n".join(lines) + ("\n" if lines and not lines[-1] == "" else "")
    for k, v in tables.items():
        text += to_toml(v, f"{prefix}.{k}" if prefix else k)
    return text
