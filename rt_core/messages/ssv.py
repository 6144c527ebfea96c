"""SSVs in messages: the message form of an SSV, the SSVs of an obstacle snapshot, distances."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rt_core.messages.limits import NO_DISTANCE
from rt_core.model.ssv_model import SSV


def ssv_part(ssv: SSV) -> dict:
    """The message form of one SSV."""
    return {
        "type": ssv.kind,
        "points": np.asarray(ssv.points, dtype=float),
        "radius": float(ssv.radius),
    }


def obstacle_ssvs(msg: Mapping) -> dict[str, list[SSV]]:
    """Obstacle id -> its SSVs, from a validated obstacles message (its parts' types, points and
    radii are checked already: ``SSV.validated``)."""
    make = SSV.validated
    return {
        o["id"]: [make(p["type"], p["points"], p["radius"]) for p in o["parts"]]
        for o in msg["obstacles"]
    }


def distance_for_message(d: float) -> float:
    """A distance as the messages carry it: infinity (nothing in range) becomes NO_DISTANCE."""
    return NO_DISTANCE if d >= NO_DISTANCE else float(d)
