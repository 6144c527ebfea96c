"""Piecewise 5th-order polynomials through support points (quintic splines), with cheap evaluation.

A trajectory y(t) passes through support points (t_i, y_i), i = 0..n, with given velocity and
acceleration at both ends. On each segment [t_i, t_{i+1}] (length h_i, local s = (t - t_i)/h_i) it
is a quintic Hermite polynomial fixed by y, y', y'' at both ends:

    y(s) = c0 + c1 s + c2 s^2 + c3 s^3 + c4 s^4 + c5 s^5,
    c0 = y0, c1 = V0, c2 = A0/2,
    c3 = 10 D - 6 V0 - 4 V1 - (3 A0 - A1)/2,
    c4 = -15 D + 8 V0 + 7 V1 + (3 A0 - 2 A1)/2,
    c5 = 6 D - 3 (V0 + V1) - (A0 - A1)/2,

with D = y1 - y0, V = h v, A = h^2 a (the derivatives scaled to s). Sharing y, v and a at the
interior support points makes the curve C2 by construction. The interior velocities and
accelerations (the 2(n-1) unknowns) are chosen so that jerk and snap are continuous too: the
result is the C4 quintic spline, which minimizes the integral of the squared jerk among all C2
curves through the support points with the given end conditions. For n = 1 (two support points)
this is the minimum-jerk polynomial.

Outside [t_0, t_n] the trajectory holds the end point's value, velocity and acceleration as they
were given (for contact transitions these are zero, so the held state is exact).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import Sequence

import numpy as np

# Hermite basis: coefficients (c0..c5) = HERMITE_BASIS @ (y0, V0, A0, y1, V1, A1).
HERMITE_BASIS = np.array(
    [
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],
        [-10.0, -6.0, -1.5, 10.0, -4.0, 0.5],
        [15.0, 8.0, 1.5, -15.0, 7.0, -1.0],
        [-6.0, -3.0, -0.5, 6.0, -3.0, 0.5],
    ]
)


def hermite_coefficients(h: float, y0: float, v0: float, a0: float, y1: float, v1: float, a1: float) -> np.ndarray:
    """Coefficients (c0..c5) in s = (t - t0)/h of the quintic with the given end states."""
    return HERMITE_BASIS @ np.array([y0, v0 * h, a0 * h * h, y1, v1 * h, a1 * h * h])


def _jerk_snap_rows(h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows mapping a segment's end states (y0, v0, a0, y1, v1, a1) to jerk and snap at s = 0 and s = 1.

    jerk = (6 c3 + 24 c4 s + 60 c5 s^2)/h^3,  snap = (24 c4 + 120 c5 s)/h^4.
    """
    scale = np.array([1.0, h, h * h, 1.0, h, h * h])
    m = HERMITE_BASIS * scale  # columns act on unscaled (y, v, a)
    c3, c4, c5 = m[3], m[4], m[5]
    jerk0 = 6.0 * c3 / h**3
    jerk1 = (6.0 * c3 + 24.0 * c4 + 60.0 * c5) / h**3
    snap0 = 24.0 * c4 / h**4
    snap1 = (24.0 * c4 + 120.0 * c5) / h**4
    return jerk0, jerk1, snap0, snap1


@dataclass(frozen=True)
class PiecewiseQuintic:
    """A C2 piecewise quintic: knots ``t`` (n+1, strictly increasing) and per-segment coefficients (n x 6) in s."""

    t: tuple[float, ...]
    coef: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        t = tuple(float(v) for v in self.t)
        coef = tuple(tuple(float(c) for c in row) for row in self.coef)
        if len(t) < 2:
            raise ValueError(f"PiecewiseQuintic needs at least 2 knots, got {len(t)}")
        if len(coef) != len(t) - 1 or any(len(row) != 6 for row in coef):
            raise ValueError(f"PiecewiseQuintic needs {len(t) - 1} rows of 6 coefficients")
        if not all(math.isfinite(v) for v in t) or not all(math.isfinite(c) for row in coef for c in row):
            raise ValueError("PiecewiseQuintic knots and coefficients must be finite")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"PiecewiseQuintic knots must be strictly increasing, got {t}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "_h", tuple(b - a for a, b in zip(t, t[1:])))
        # the end states, stored exactly so that evaluation at and after the last knot is exact
        object.__setattr__(self, "_start", (coef[0][0], coef[0][1] / self._h[0], 2.0 * coef[0][2] / self._h[0] ** 2))
        object.__setattr__(self, "_end", self._eval_segment(len(coef) - 1, 1.0))

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def through(
        cls,
        times: Sequence[float],
        values: Sequence[float],
        start_rate: tuple[float, float] = (0.0, 0.0),
        end_rate: tuple[float, float] = (0.0, 0.0),
    ) -> "PiecewiseQuintic":
        """The C4 quintic spline through (times[i], values[i]) with (velocity, acceleration) at both ends.

        Unknowns: v_i, a_i at the interior knots. Equations: jerk and snap of segment i-1 at its end
        equal those of segment i at its start (a block-tridiagonal system of size 2(n-1)).
        """
        t = [float(v) for v in times]
        y = [float(v) for v in values]
        if len(t) != len(y):
            raise ValueError(f"support points: {len(t)} times but {len(y)} values")
        if len(t) < 2:
            raise ValueError(f"support points: need at least 2, got {len(t)}")
        for name, seq in (("times", t), ("values", y), ("start_rate", start_rate), ("end_rate", end_rate)):
            if not all(math.isfinite(float(v)) for v in seq):
                raise ValueError(f"support points: {name} must be finite, got {list(seq)}")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"support points: times must be strictly increasing, got {t}")
        n = len(t) - 1
        h = [b - a for a, b in zip(t, t[1:])]
        v = [float(start_rate[0])] + [0.0] * (n - 1) + [float(end_rate[0])]
        a = [float(start_rate[1])] + [0.0] * (n - 1) + [float(end_rate[1])]
        if n > 1:
            m = 2 * (n - 1)
            mat = np.zeros((m, m))
            rhs = np.zeros(m)
            rows = [_jerk_snap_rows(hi) for hi in h]
            for k in range(1, n):  # interior knot k joins segment k-1 (left) and k (right)
                left_j, right_j = rows[k - 1][1], rows[k][0]
                left_s, right_s = rows[k - 1][3], rows[k][2]
                for eq, (lrow, rrow) in enumerate(((left_j, right_j), (left_s, right_s))):
                    r = 2 * (k - 1) + eq
                    # left segment: (y_{k-1}, v_{k-1}, a_{k-1}, y_k, v_k, a_k); right: (y_k, v_k, a_k, y_{k+1}, ...)
                    coeffs = {  # knot index -> (row entries for y, v, a)
                        k - 1: lrow[0:3],
                        k: lrow[3:6] - rrow[0:3],
                        k + 1: -rrow[3:6],
                    }
                    for knot, (cy, cv, ca) in coeffs.items():
                        rhs[r] -= cy * y[knot]
                        if 0 < knot < n:
                            mat[r, 2 * (knot - 1)] += cv
                            mat[r, 2 * (knot - 1) + 1] += ca
                        else:
                            rhs[r] -= cv * v[knot] + ca * a[knot]
            sol = np.linalg.solve(mat, rhs)
            for k in range(1, n):
                v[k], a[k] = float(sol[2 * (k - 1)]), float(sol[2 * (k - 1) + 1])
        coef = [
            hermite_coefficients(h[i], y[i], v[i], a[i], y[i + 1], v[i + 1], a[i + 1]).tolist() for i in range(n)
        ]
        pq = cls(tuple(t), tuple(tuple(c) for c in coef))
        # exact end values: the stored support values, not the rounded polynomial sums
        object.__setattr__(pq, "_start", (y[0], float(start_rate[0]), float(start_rate[1])))
        object.__setattr__(pq, "_end", (y[-1], float(end_rate[0]), float(end_rate[1])))
        return pq

    # -- evaluation -----------------------------------------------------------------------------
    @property
    def t_start(self) -> float:
        return self.t[0]

    @property
    def t_end(self) -> float:
        return self.t[-1]

    def _eval_segment(self, i: int, s: float) -> tuple[float, float, float]:
        c0, c1, c2, c3, c4, c5 = self.coef[i]
        h = self._h[i]
        p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        dp = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))
        ddp = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))
        return p, dp / h, ddp / (h * h)

    def eval(self, t: float) -> tuple[float, float, float]:
        """(value, velocity, acceleration) at time t (Horner; held end states outside the knots)."""
        knots = self.t
        if t >= knots[-1]:
            return self._end
        if t <= knots[0]:
            return self._start
        i = bisect_right(knots, t) - 1
        return self._eval_segment(i, (t - knots[i]) / self._h[i])

    def value(self, t: float) -> float:
        return self.eval(t)[0]

    def eval_many(self, times: np.ndarray) -> np.ndarray:
        """(len(times), 3) array of value, velocity, acceleration (vectorized numpy Horner; same holds as eval)."""
        ts = np.asarray(times, dtype=float).ravel()
        knots = np.asarray(self.t)
        coef = np.asarray(self.coef)
        h = np.diff(knots)
        i = np.clip(np.searchsorted(knots, ts, side="right") - 1, 0, len(h) - 1)
        s = (ts - knots[i]) / h[i]
        c = coef[i]  # (K, 6)
        p = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * (c[:, 3] + s * (c[:, 4] + s * c[:, 5]))))
        dp = c[:, 1] + s * (2 * c[:, 2] + s * (3 * c[:, 3] + s * (4 * c[:, 4] + s * 5 * c[:, 5])))
        ddp = 2 * c[:, 2] + s * (6 * c[:, 3] + s * (12 * c[:, 4] + s * 20 * c[:, 5]))
        out = np.column_stack([p, dp / h[i], ddp / h[i] ** 2])
        out[ts <= knots[0]] = self._start
        out[ts >= knots[-1]] = self._end
        return out

    def support_points(self) -> list[tuple[float, float]]:
        """The (time, value) pairs the curve passes through."""
        return [(self.t[i], self.coef[i][0]) for i in range(len(self.coef))] + [(self.t[-1], self._end[0])]

    @property
    def end_state(self) -> tuple[float, float, float]:
        """(value, velocity, acceleration) held at and after the last knot."""
        return self._end

    @classmethod
    def from_parts(
        cls, t: Sequence[float], coef: Sequence[Sequence[float]], end: Sequence[float], tol: float = 1e-6
    ) -> "PiecewiseQuintic":
        """Rebuild from knots, coefficients and end state (e.g. a message), checking C2 continuity.

        Raises ValueError when value, velocity or acceleration jump at an interior knot or the last
        segment disagrees with ``end`` by more than tol * (1 + |value|).
        """
        pq = cls(tuple(t), tuple(tuple(c) for c in coef))
        end = tuple(float(v) for v in end)
        if len(end) != 3 or not all(math.isfinite(v) for v in end):
            raise ValueError(f"end state must be 3 finite numbers, got {end}")
        names = ("value", "velocity", "acceleration")
        for k in range(1, len(pq.t) - 1):
            left, right = pq._eval_segment(k - 1, 1.0), pq._eval_segment(k, 0.0)
            for what, lv, rv in zip(names, left, right):
                if abs(lv - rv) > tol * (1.0 + abs(lv)):
                    raise ValueError(f"{what} discontinuous at knot {k}: {lv} vs {rv}")
        for what, lv, rv in zip(names, pq._eval_segment(len(pq.coef) - 1, 1.0), end):
            if abs(lv - rv) > tol * (1.0 + abs(lv)):
                raise ValueError(f"end {what} {rv} does not match the last segment's {lv}")
        object.__setattr__(pq, "_end", end)
        return pq
