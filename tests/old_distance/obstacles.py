"""One obstacle as the distance engine holds it, and the check of what comes in."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import coal
import numpy as np

from rt_core.model.coal_shapes import CoalSSV
from rt_core.model.ssv_model import SSV
from tests.old_distance.pairs import PairBlock


@dataclass(eq=False)
class Obstacle:
    """One obstacle: its SSVs, coal shapes (fixed world transforms) and broadphase objects."""

    oid: str
    ssvs: tuple[SSV, ...]
    shapes: list[CoalSSV]
    transforms: list[coal.Transform3s]
    objects: list[coal.CollisionObject]  # registered in the broadphase tree
    block: PairBlock  # obstacle segments x robot elements x obstacle SSVs
    index: int = -1  # position in the current obstacle order
    #: block.pad at the global width
    pad: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))


def collision_objects(
    shapes: list[CoalSSV], tfs: list[coal.Transform3s]
) -> list[coal.CollisionObject]:
    """The shapes as broadphase objects at their world transforms (AABBs computed)."""
    objects = []
    for s, tf in zip(shapes, tfs):
        obj = coal.CollisionObject(s.geometry, tf)
        obj.computeAABB()
        objects.append(obj)
    return objects


def validate_obstacle(obstacle_id: object, ssvs: object) -> tuple[str, tuple[SSV, ...]]:
    """Check an obstacle's id and SSVs; raises ValueError naming what is wrong."""
    if not isinstance(obstacle_id, str) or not obstacle_id:
        raise ValueError(f"obstacle id must be a non-empty string, got {obstacle_id!r}")
    if isinstance(ssvs, SSV) or not isinstance(ssvs, Sequence) or len(ssvs) == 0:
        raise ValueError(
            f"obstacle {obstacle_id!r}: ssvs must be a non-empty list of SSV, got {ssvs!r}"
        )
    out = []
    for i, s in enumerate(ssvs):
        where = f"obstacle {obstacle_id!r} ssv[{i}]"
        if not isinstance(s, SSV):
            raise ValueError(f"{where}: must be an SSV, got {type(s).__name__}")
        pts = np.asarray(s.points)
        k = {"point": 1, "line": 2, "triangle": 3}.get(s.kind)
        if k is None:
            raise ValueError(f"{where}.kind: must be point, line or triangle, got {s.kind!r}")
        if pts.shape != (k, 3):
            raise ValueError(f"{where}.points: a {s.kind} needs shape ({k}, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError(f"{where}.points: must be finite, got {pts.tolist()}")
        r = s.radius
        if (
            isinstance(r, bool)
            or not isinstance(r, (int, float))
            or not math.isfinite(r)
            or r < 0.0
        ):
            raise ValueError(f"{where}.radius: must be a finite number >= 0, got {r!r}")
        out.append(s)
    return obstacle_id, tuple(out)
