"""Obstacles that move: SSVs with the velocity they move at, and the volumes they sweep.

An obstacle reported at time ``stamp`` with velocity v (m/s, world frame, rigid translation) is,
at time t, its SSVs translated by v (t - stamp). Over [t_a, t_b] it sweeps the Minkowski sum of
its SSVs with the segment from v (t_a - stamp) to v (t_b - stamp). For one SSV (core C, radius
r) that is the core swept along d = v (t_b - t_a), with the same radius, which SSVs hold exactly:

- a point p sweeps the segment [p, p + d];
- a segment [a, b] sweeps the parallelogram a, b, b + d, a + d: two triangles;
- a triangle sweeps a prism; its boundary is the two end triangles and the three side
  parallelograms (eight triangles). A box's or a strip's extent of a convex set is attained on
  its boundary, so the boundary's SSVs give the planner's boxes and lane extents exactly.

``MovingSSVs`` is an obstacle's SSVs as a tuple (every receiver that only wants the SSVs uses it
as one) that also carries ``stamp`` and ``velocity``; a standing obstacle is a plain tuple.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rt_core.model.ssv_model import SSV

#: m/s per component: the bound of the messages' obstacle velocity (a person runs at ~5 m/s)
MAX_OBSTACLE_SPEED = 10.0


class MovingSSVs(tuple):
    """An obstacle's SSVs as sensed at ``stamp`` (s, group time), moving at ``velocity``."""

    stamp: float
    velocity: np.ndarray

    def __new__(cls, ssvs: Sequence[SSV], stamp: float, velocity: Sequence[float]) -> MovingSSVs:
        self = super().__new__(cls, ssvs)
        v = np.array(velocity, dtype=float).reshape(3)
        v.setflags(write=False)
        self.stamp = float(stamp)
        self.velocity = v
        return self

    def __reduce__(self):
        return (MovingSSVs, (tuple(self), self.stamp, self.velocity.tolist()))

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.velocity))

    def at(self, t: float) -> tuple[SSV, ...]:
        """The SSVs at time t."""
        return translated(self, self.velocity * (t - self.stamp))

    def sweep(self, t_a: float, t_b: float) -> tuple[SSV, ...]:
        """The SSVs of the volume swept over [t_a, t_b] (t_b >= t_a)."""
        return swept(self.at(t_a), self.velocity * max(t_b - t_a, 0.0))

    def covering(self, t_a: float, t_b: float) -> tuple[SSV, ...]:
        """As many SSVs as the obstacle has, covering what it sweeps over [t_a, t_b]: each at the
        interval's middle with its radius grown by |v| (t_b - t_a) / 2 (every swept point is
        within that of the middle copy). Looser than ``sweep``, but no more SSVs."""
        grow = 0.5 * self.speed * max(t_b - t_a, 0.0)
        return tuple(SSV(s.kind, s.points, s.radius + grow) for s in self.at(0.5 * (t_a + t_b)))


def moving(ssvs: Sequence[SSV], stamp: float, velocity: Sequence[float] | None) -> tuple:
    """``MovingSSVs`` when ``velocity`` is given and not zero, else the plain tuple."""
    if velocity is None or not np.any(np.asarray(velocity, dtype=float) != 0.0):
        return tuple(ssvs)
    return MovingSSVs(ssvs, stamp, velocity)


def motion_of(ssvs: Sequence[SSV]) -> MovingSSVs | None:
    """The obstacle's motion, or None for a standing one."""
    return ssvs if isinstance(ssvs, MovingSSVs) else None


def translated(ssvs: Sequence[SSV], d: np.ndarray) -> tuple[SSV, ...]:
    """The SSVs moved by d."""
    return tuple(SSV(s.kind, s.points + d, s.radius) for s in ssvs)


def swept(ssvs: Sequence[SSV], d: np.ndarray) -> tuple[SSV, ...]:
    """The SSVs of the volume the SSVs sweep moving by d (module docstring)."""
    d = np.asarray(d, dtype=float)
    if not np.any(d != 0.0):
        return tuple(ssvs)
    out: list[SSV] = []
    for s in ssvs:
        p, r = s.points, s.radius
        if s.kind == "point":
            out.append(SSV("line", np.array([p[0], p[0] + d]), r))
        elif s.kind == "line":
            out += _quad(p[0], p[1], d, r)
        else:
            a, b, c = p
            out += [SSV("triangle", p, r), SSV("triangle", p + d, r)]
            out += _quad(a, b, d, r) + _quad(b, c, d, r) + _quad(c, a, d, r)
    return tuple(out)


def _quad(a: np.ndarray, b: np.ndarray, d: np.ndarray, r: float) -> list[SSV]:
    """The parallelogram a, b, b + d, a + d as two triangle SSVs."""
    return [
        SSV("triangle", np.array([a, b, b + d]), r),
        SSV("triangle", np.array([a, b + d, a + d]), r),
    ]
