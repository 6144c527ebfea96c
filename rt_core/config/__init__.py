"""The run's one configuration tree (``tree.py``) and its parameter classes, by process."""

from rt_core.config.controller import (
    ControllerParams,
    EstimatorParams,
    FootholdParams,
    IKParams,
    PotentialParams,
    RCAParams,
    ServoFFParams,
    StabilizerParams,
    SwingFFParams,
)
from rt_core.config.perception import PerceptionParams
from rt_core.config.planner import PatternParams, PlannerParams
from rt_core.config.robot import RobotParams
from rt_core.config.simulator import SimulatorParams, TruthParams
from rt_core.config.tree import (
    Config,
    add_config_argument,
    default_config,
    load_config,
    load_config_file,
    resolve_config,
    save_config,
)
from rt_core.config.typed import ConfigError

__all__ = [
    "Config",
    "ConfigError",
    "ControllerParams",
    "EstimatorParams",
    "FootholdParams",
    "IKParams",
    "PatternParams",
    "PerceptionParams",
    "PlannerParams",
    "PotentialParams",
    "RCAParams",
    "RobotParams",
    "ServoFFParams",
    "SimulatorParams",
    "StabilizerParams",
    "SwingFFParams",
    "TruthParams",
    "default_config",
    "load_config",
    "load_config_file",
    "save_config",
    "resolve_config",
    "add_config_argument",
]
