"""The configuration the tests start from, and the variants some tests were written for."""

from __future__ import annotations

from dataclasses import replace

from rt_core.config import default_config

CONFIG = default_config()
#: the plain cart-table walking pattern at z_c = 1.0 m (no three-mass correction): what the
#: pattern's own tests check the preview control on
PLAIN_PATTERN = replace(CONFIG.planner.pattern, z_c=1.0, foot_mass=0.0)


def pattern(**changes):
    """The configured walking pattern with ``changes``."""
    return replace(CONFIG.planner.pattern, **changes)
