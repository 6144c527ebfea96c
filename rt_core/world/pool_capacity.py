"""The simulator's obstacle pool, as every process can count it: which objects get a static slot,
and how many mocap slots of each shape there are.

The simulator host compiles a static slot for every scenario object that never moves and a mocap
slot for every other scenario object, plus ``simulator.runtime_slots`` mocap slots per shape for
objects added at run time (``simhost.obstacle_pool``). The perception service counts the same
way and refuses a run-time object that would find no free slot (``mocap_demand``), so that the
simulator never has to. docs/world.md.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from rt_core.world.objects import RealObject

SHAPES = ("box", "cylinder", "sphere", "prism")


def is_static(obj: RealObject) -> bool:
    """The object never moves (zero velocity): it can live in a static slot."""
    return not bool(np.any(obj.velocity != 0.0))


def static_objects(objects: Iterable[RealObject]) -> tuple[RealObject, ...]:
    """The scenario objects that get a static slot."""
    return tuple(o for o in objects if is_static(o))


def mocap_slots(scenario_objects: Iterable[RealObject], headroom: int) -> dict[str, int]:
    """Mocap slots per shape: one per moving scenario object, and ``headroom`` more."""
    counts = {s: int(headroom) for s in SHAPES}
    for o in scenario_objects:
        if not is_static(o):
            counts[o.shape] += 1
    return counts


def mocap_demand(
    objects: Iterable[RealObject], t: float, static_ids: Iterable[str]
) -> dict[str, int]:
    """Mocap slots per shape that ``objects`` may need at once from time t on: every object not
    yet gone (vanish_at > t) but the static scenario objects (``static_ids``, unchanged)."""
    static = set(static_ids)
    out = {s: 0 for s in SHAPES}
    for o in objects:
        if o.vanish_at > t and not (o.id in static and is_static(o)):
            out[o.shape] += 1
    return out
