"""Which simulated plants this tree can run, and how a scene asks for one.

The plant profiles (issue 14, item 1) add ``RunOptions.plant`` / ``RunOptions.plant_seed``
(``deploy.lockstep``) and a ``[plant]`` table (``profile``, ``seed``) to scenario files. Until a
tree has them, only ``ideal`` (today's plant) runs, and a scene file carries no ``[plant]`` table
(the loader would refuse it); asking for another plant is refused with a message saying why.
"""

from __future__ import annotations

import dataclasses
from typing import Any

IDEAL = "ideal"
#: the profiles issue 14 names; the tree's own list (the scenario loader's) wins when it has one
KNOWN_PROFILES = ("ideal", "realistic", "harsh")


def profiles() -> tuple[str, ...]:
    from rt_core.world import scenario

    return tuple(getattr(scenario, "PLANT_PROFILES", KNOWN_PROFILES))


class PlantError(ValueError):
    """A plant this tree cannot run."""


def run_options_support() -> bool:
    """True when ``deploy.lockstep.RunOptions`` has the ``plant`` and ``plant_seed`` fields."""
    from deploy.lockstep import RunOptions

    names = {f.name for f in dataclasses.fields(RunOptions)}
    return {"plant", "plant_seed"} <= names


def file_support() -> bool:
    """True when the scenario loader accepts a ``[plant]`` table."""
    from rt_core.world import scenario

    return "plant" in getattr(scenario, "TOP_KEYS", ())


def check(profile: str) -> None:
    """Raise PlantError unless this tree can run ``profile``."""
    if profile == IDEAL:
        return
    missing = [
        what
        for what, ok in (
            ("RunOptions.plant / plant_seed", run_options_support()),
            ("the scenario file's [plant] table", file_support()),
        )
        if not ok
    ]
    if missing:
        raise PlantError(
            f"plant {profile!r}: this tree has no plant profiles ({' and '.join(missing)} "
            "missing, so neither the run nor a replay of its files could select it); "
            "only 'ideal' runs here"
        )
    if profile not in profiles():
        raise PlantError(f"unknown plant {profile!r} (known: {', '.join(profiles())})")


def run_options(profile: str, seed: int) -> dict[str, Any]:
    """The RunOptions keywords that select ``profile`` with ``seed`` ({} for ideal on a tree
    without profiles)."""
    check(profile)
    if not run_options_support():
        return {}
    return {"plant": profile, "plant_seed": int(seed)}


def table(profile: str, seed: int) -> dict[str, Any] | None:
    """The scene file's ``[plant]`` table, or None where the loader does not know one (ideal)."""
    check(profile)
    if not file_support():
        return None
    return {"profile": profile, "seed": int(seed)}
