"""Swing-foot trajectories: each of the 6 task coordinates of the swinging foot's TCP is a piecewise
quintic.

Coordinates (COORDS): x, y, z (m, world) and roll, pitch, yaw (rad). Per coordinate the curve runs
through support points

    (t_liftoff, start value), interior points ..., (t_touchdown, end value)

with zero velocity and acceleration at lift-off and touchdown (``PiecewiseQuintic.through``: the
C4 quintic spline, i.e. minimum jerk through the points). The nominal swing has one interior
point, the apex of z at mid-swing, step_height above the higher of the two footholds; the other
coordinates go straight from foothold to foothold (minimum jerk).

The support points are a value object (``SwingSupportPoints``) that a later stage (SSTA) edits
before the trajectory is built: raise z points to an obstacle's height plus clearance, add two
raised points around the obstacle, or shift y points sideways by an overlap dy. The end points
are always the footholds, so the foot lands exactly on its foothold at the touchdown time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

from rt_core.plain import plain_repr
from rt_core.walking.quintic import PiecewiseQuintic

COORDS = ("x", "y", "z", "roll", "pitch", "yaw")
#: interior support points must keep this far from each other and from lift-off/touchdown (s)
MIN_POINT_SPACING = 0.01

Pose6 = tuple[float, float, float, float, float, float]


def _pose6(name: str, values: Sequence[float]) -> Pose6:
    vals = tuple(float(v) for v in values)
    if len(vals) != 6:
        raise ValueError(f"{name}: need 6 coordinates (x, y, z, roll, pitch, yaw), got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{name}: coordinates must be finite, got {vals}")
    return vals  # type: ignore[return-value]


@dataclass(frozen=True)
class SwingSupportPoints:
    """Lift-off and touchdown poses and times, plus interior (time, value) points per coordinate."""

    t_liftoff: float
    t_touchdown: float
    start: Pose6
    end: Pose6
    interior: Mapping[str, tuple[tuple[float, float], ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t0, t1 = float(self.t_liftoff), float(self.t_touchdown)
        if not (math.isfinite(t0) and math.isfinite(t1)):
            raise ValueError(f"swing: lift-off and touchdown times must be finite, got {t0}, {t1}")
        if t1 - t0 < 2 * MIN_POINT_SPACING:
            raise ValueError(
                f"swing: touchdown {t1} must come at least "
                f"{2 * MIN_POINT_SPACING} s after lift-off {t0}"
            )
        object.__setattr__(self, "t_liftoff", t0)
        object.__setattr__(self, "t_touchdown", t1)
        object.__setattr__(self, "start", _pose6("swing.start", self.start))
        object.__setattr__(self, "end", _pose6("swing.end", self.end))
        clean: dict[str, tuple[tuple[float, float], ...]] = {}
        for coord, pts in self.interior.items():
            if coord not in COORDS:
                raise ValueError(
                    f"swing.interior: unknown coordinate {coord!r} (expected one of {COORDS})"
                )
            out = []
            prev = t0
            for k, p in enumerate(pts):
                if len(p) != 2:
                    raise ValueError(
                        f"swing.interior[{coord!r}][{k}]: need (time, value), got {plain_repr(p)}"
                    )
                tk, vk = float(p[0]), float(p[1])
                if not (math.isfinite(tk) and math.isfinite(vk)):
                    raise ValueError(
                        f"swing.interior[{coord!r}][{k}]: must be finite, got {plain_repr(p)}"
                    )
                if tk - prev < MIN_POINT_SPACING or t1 - tk < MIN_POINT_SPACING:
                    raise ValueError(
                        f"swing.interior[{coord!r}][{k}]: time {tk} must increase and lie inside "
                        f"({t0}, {t1}) with {MIN_POINT_SPACING} s spacing"
                    )
                out.append((tk, vk))
                prev = tk
            if out:
                clean[coord] = tuple(out)
        object.__setattr__(self, "interior", clean)

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def nominal(
        cls,
        t_liftoff: float,
        t_touchdown: float,
        start: Sequence[float],
        end: Sequence[float],
        step_height: float,
    ) -> SwingSupportPoints:
        """Foothold to foothold, the z apex step_height above the higher foothold at mid-swing."""
        if not (math.isfinite(step_height) and step_height >= 0.0):
            raise ValueError(f"swing: step_height must be finite and >= 0, got {step_height}")
        start6, end6 = _pose6("swing.start", start), _pose6("swing.end", end)
        interior = {}
        if step_height > 0.0:
            interior["z"] = (
                ((t_liftoff + t_touchdown) / 2.0, max(start6[2], end6[2]) + step_height),
            )
        return cls(t_liftoff, t_touchdown, start6, end6, interior)

    # -- editing (each returns a new object) -----------------------------------------------------
    def points(self, coord: str) -> list[tuple[float, float]]:
        """All support points of one coordinate, lift-off and touchdown included."""
        i = self._index(coord)
        return [
            (self.t_liftoff, self.start[i]),
            *self.interior.get(coord, ()),
            (self.t_touchdown, self.end[i]),
        ]

    def with_interior(
        self, coord: str, points: Sequence[tuple[float, float]]
    ) -> SwingSupportPoints:
        """Replace one coordinate's interior points (an empty list: straight, minimum jerk)."""
        self._index(coord)
        interior = dict(self.interior)
        interior[coord] = tuple((float(t), float(v)) for t, v in points)
        return replace(self, interior=interior)

    def shifted(
        self, coord: str, delta: float, times: Sequence[float] | None = None
    ) -> SwingSupportPoints:
        """Interior points of ``coord`` moved by ``delta`` (e.g. y by an overlap dy).

        With ``times``, the points at those times are used (taken from the current curve's support
        points where they exist, else interpolated linearly between the end points); without, the
        existing interior points, or one at mid-swing if there are none.
        """
        i = self._index(coord)
        current = dict(self.interior.get(coord, ()))
        if times is None:
            times = sorted(current) or [(self.t_liftoff + self.t_touchdown) / 2.0]
        pts = []
        for t in times:
            base = current.get(float(t), self._linear(i, float(t)))
            pts.append((float(t), base + float(delta)))
        return self.with_interior(coord, pts)

    def raised(self, height: float, times: Sequence[float] | None = None) -> SwingSupportPoints:
        """z interior points at ``times`` (default: the existing ones, or mid-swing) lifted to at
        least ``height``."""
        current = dict(self.interior.get("z", ()))
        if times is None:
            times = sorted(current) or [(self.t_liftoff + self.t_touchdown) / 2.0]
        pts = []
        for t in times:
            base = current.get(float(t), self._linear(2, float(t)))
            pts.append((float(t), max(base, float(height))))
        return self.with_interior("z", pts)

    def _linear(self, i: int, t: float) -> float:
        u = (t - self.t_liftoff) / (self.t_touchdown - self.t_liftoff)
        return self.start[i] + u * (self.end[i] - self.start[i])

    @staticmethod
    def _index(coord: str) -> int:
        if coord not in COORDS:
            raise ValueError(f"swing: unknown coordinate {coord!r} (expected one of {COORDS})")
        return COORDS.index(coord)


class SwingTrajectory:
    """The six piecewise quintics of one swing; the lift-off / touchdown pose held outside it."""

    def __init__(self, curves: Sequence[PiecewiseQuintic]) -> None:
        if len(curves) != 6:
            raise ValueError(
                f"swing trajectory: need 6 curves ({', '.join(COORDS)}), got {len(curves)}"
            )
        t0, t1 = curves[0].t_start, curves[0].t_end
        for name, c in zip(COORDS, curves):
            if abs(c.t_start - t0) > 1e-9 or abs(c.t_end - t1) > 1e-9:
                raise ValueError(
                    f"swing trajectory: curve {name!r} spans "
                    f"[{c.t_start}, {c.t_end}], not [{t0}, {t1}]"
                )
        self.curves = tuple(curves)
        self.t_liftoff, self.t_touchdown = t0, t1

    @classmethod
    def from_points(cls, pts: SwingSupportPoints) -> SwingTrajectory:
        curves = []
        for c in COORDS:
            times, values = zip(*pts.points(c))
            curves.append(PiecewiseQuintic.through(times, values))
        return cls(curves)

    def eval(self, t: float) -> tuple[list[float], list[float]]:
        """(pose6, rate6) at time t: the coordinates and their time derivatives
        (Euler-angle rates)."""
        pose, rate = [], []
        for c in self.curves:
            p, v, _ = c.eval(t)
            pose.append(p)
            rate.append(v)
        return pose, rate

    def eval_full(self, t: float) -> list[tuple[float, float, float]]:
        """Per coordinate (value, velocity, acceleration) at time t."""
        return [c.eval(t) for c in self.curves]

    def start_pose(self) -> list[float]:
        return [c.eval(self.t_liftoff)[0] for c in self.curves]

    def end_pose(self) -> list[float]:
        return [c.end_state[0] for c in self.curves]
