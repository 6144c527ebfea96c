"""The one configuration of a run: robot, controller, planner, simulator, perception.

``load_config()`` reads ``lola.toml`` (shipped beside this file: every value in use, each with its
comment), lays a scenario's ``[params]`` table and the command line's overrides on top, fills the
derived fields and checks everything, listing every problem at once (``ConfigError``). The launcher
writes the result to the run directory and every process loads that file (``load_config_file``);
recordings carry it, so ``lola report`` can say what ran.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomllib

from rt_core.config.controller import ControllerParams
from rt_core.config.perception import PerceptionParams
from rt_core.config.planner import PlannerParams
from rt_core.config.robot import RobotParams
from rt_core.config.simulator import SimulatorParams
from rt_core.config.typed import ConfigError, build, flatten, merge, param, to_data

DEFAULTS_FILE = Path(__file__).resolve().parent / "lola.toml"


@dataclass(frozen=True)
class Config:
    robot: RobotParams = param()
    controller: ControllerParams = param()
    planner: PlannerParams = param()
    simulator: SimulatorParams = param()
    perception: PerceptionParams = param()

    def to_data(self) -> dict[str, Any]:
        """The configuration as a document (the derived fields left out)."""
        return to_data(self)

    def to_json(self) -> str:
        return json.dumps(self.to_data(), sort_keys=True, separators=(",", ":"))

    def digest(self) -> str:
        """sha256 of the canonical JSON of the document: equal configurations, equal digests."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    def with_changes(self, changes: Mapping[str, Any]) -> Config:
        """This configuration with ``changes`` (a partial document) laid on top, checked."""
        return _build(merge(self.to_data(), changes), "configuration")

    def changes(self) -> dict[str, Any]:
        """Dotted key -> value of every leaf that differs from the shipped defaults."""
        base = flatten(default_config().to_data())
        return {k: v for k, v in flatten(self.to_data()).items() if base.get(k) != v}


@functools.cache
def model_facts() -> dict[str, Any]:
    """Values the robot model fixes (the ``model.*`` keys derived fields refer to)."""
    from rt_core.model.spec import ANKLE_TO_SOLE, total_mass

    return {"model": {"total_mass": total_mass(), "ankle_to_sole": ANKLE_TO_SOLE}}


@functools.cache
def defaults_document() -> dict[str, Any]:
    with open(DEFAULTS_FILE, "rb") as f:
        return tomllib.load(f)


def _build(doc: Mapping[str, Any], source: str) -> Config:
    return build(Config, doc, source=source, facts=model_facts())


@functools.cache
def default_config() -> Config:
    """The shipped configuration, unchanged."""
    return _build(defaults_document(), str(DEFAULTS_FILE.name))


def load_config(
    params: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
    source: str = "configuration",
) -> Config:
    """The shipped defaults, then ``params`` (a scenario's ``[params]`` table), then ``overrides``
    (the command line), each a partial document of the same shape."""
    doc = merge(defaults_document(), params or {})
    doc = merge(doc, overrides or {})
    return _build(doc, source)


def load_config_file(path: str | Path) -> Config:
    """A complete configuration document (TOML or the JSON a launcher wrote)."""
    p = Path(path)
    try:
        text = p.read_bytes()
        doc = json.loads(text) if p.suffix == ".json" else tomllib.loads(text.decode())
    except (OSError, ValueError) as exc:
        raise ConfigError([f"cannot read: {exc}"], str(p)) from None
    return _build(doc, str(p))


def resolve_config(
    path: str | Path | None = None,
    params: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Config:
    """A process's configuration: the launcher's file at ``path`` when given (it already holds the
    scenario's ``[params]``), else the shipped defaults with ``params``; then ``overrides``."""
    if path is None:
        return load_config(params, overrides)
    base = load_config_file(path)
    if not overrides:
        return base
    return _build(merge(base.to_data(), overrides), str(path))


def add_config_argument(parser: Any) -> None:
    """``--config PATH`` on a process's command line (argparse)."""
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="the run's configuration file (the launcher writes it); default: the shipped "
        "configuration with the scenario's [params]",
    )


def save_config(config: Config, path: str | Path) -> Path:
    p = Path(path)
    p.write_text(config.to_json())
    return p


__all__ = [
    "Config",
    "ConfigError",
    "default_config",
    "load_config",
    "load_config_file",
    "resolve_config",
    "add_config_argument",
    "save_config",
]
