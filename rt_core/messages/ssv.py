"""SSVs in messages: the message form of an SSV, the SSVs of an obstacle snapshot, distances."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rt_core.messages.limits import NO_DISTANCE
from rt_core.model.obstacle_motion import MovingSSVs, moving
from rt_core.model.ssv_model import SSV


def ssv_part(ssv: SSV) -> dict:
    """The message form of one SSV."""
    return {
        "type": ssv.kind,
        "points": np.asarray(ssv.points, dtype=float),
        "radius": float(ssv.radius),
    }


#: obstacle id -> (the parts list of the last message, its SSVs): a repeated snapshot decoded from
#: its predecessor (``messages.repeats``) shares its parts lists, and its SSVs are the same
_last_ssvs: dict[str, tuple[list, tuple[SSV, ...]]] = {}


def item_ssvs(item: Mapping) -> tuple[SSV, ...]:
    """The SSVs of one validated obstacle item (``SSV.validated``: the schema checked them); with
    a non-zero ``velocity`` a ``MovingSSVs`` (``moving``)."""
    make = SSV.validated
    ssvs = tuple(make(p["type"], p["points"], p["radius"]) for p in item["parts"])
    return moving(ssvs, item["stamp"], item.get("velocity"))


def obstacle_ssvs(msg: Mapping) -> dict[str, tuple[SSV, ...]]:
    """Obstacle id -> its SSVs, from a validated obstacles message (its parts' types, points and
    radii are checked already: ``SSV.validated``); an obstacle with a non-zero ``velocity`` gets
    a ``MovingSSVs`` (its stamp and velocity with it). An obstacle whose parts are the very list
    the last call had (a repeat) gets the very tuple built then, so that a receiver can tell an
    unchanged obstacle by identity (SSVs and tuples are immutable)."""
    global _last_ssvs
    last, kept, out = _last_ssvs, {}, {}
    for o in msg["obstacles"]:
        oid, parts = o["id"], o["parts"]
        k = last.get(oid)
        if k is None or k[0] is not parts or isinstance(k[1], MovingSSVs):
            k = (parts, item_ssvs(o))
        kept[oid] = k
        out[oid] = k[1]
    _last_ssvs = kept
    return out


def distance_for_message(d: float) -> float:
    """A distance as the messages carry it: infinity (nothing in range) becomes NO_DISTANCE."""
    return NO_DISTANCE if d >= NO_DISTANCE else float(d)
