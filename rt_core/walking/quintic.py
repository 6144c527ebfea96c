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
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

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


def hermite_coefficients(
    h: float, y0: float, v0: float, a0: float, y1: float, v1: float, a1: float
) -> np.ndarray:
    """Coefficients (c0..c5) in s = (t - t0)/h of the quintic with the given end states."""
    return HERMITE_BASIS @ np.array([y0, v0 * h, a0 * h * h, y1, v1 * h, a1 * h * h])


#: jerk and snap at s = 0 and s = 1 of the quintic with scaled end states (y0, V0, A0, y1, V1, A1),
#: times h^3 (jerk) or h^4 (snap): 6 c3, 6 c3 + 24 c4 + 60 c5, 24 c4, 24 c4 + 120 c5
#: (exact constants)
_JERK0 = 6.0 * HERMITE_BASIS[3]
_JERK1 = 6.0 * HERMITE_BASIS[3] + 24.0 * HERMITE_BASIS[4] + 60.0 * HERMITE_BASIS[5]
_SNAP0 = 24.0 * HERMITE_BASIS[4]
_SNAP1 = 24.0 * HERMITE_BASIS[4] + 120.0 * HERMITE_BASIS[5]


def _jerk_snap_rows(h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows mapping each segment's end states (y0, v0, a0, y1, v1, a1) to jerk and snap at s = 0
    and s = 1, for segment lengths h (n,): four (n, 6) arrays.

    jerk = (6 c3 + 24 c4 s + 60 c5 s^2)/h^3,  snap = (24 c4 + 120 c5 s)/h^4, with the coefficients
    c acting on the scaled states (y, h v, h^2 a).
    """
    h = np.asarray(h, dtype=float).reshape(-1, 1)
    one = np.ones_like(h)
    scale = np.hstack([one, h, h * h, one, h, h * h])
    j, sn = scale / h**3, scale / h**4
    return _JERK0 * j, _JERK1 * j, _SNAP0 * sn, _SNAP1 * sn


@lru_cache(maxsize=16)
def _c4_system(t: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The joins' equations of the C4 spline on the knots t (n + 1 of them, n >= 2), built once per
    knot set (a swing's x, y and z share theirs).

    At interior knot k, jerk and snap of segment k-1 at s = 1 equal those of segment k at s = 0
    (``_jerk_snap_rows``): rows 2(k-1) (jerk) and 2(k-1)+1 (snap) over the knot states
    (y_j, v_j, a_j), j = k-1, k, k+1. Returns ``mat`` (2(n-1) x 2(n-1)) acting on the unknowns
    (v_1, a_1, ..., v_{n-1}, a_{n-1}) and ``known`` (2(n-1) x (n+5)) acting on
    (y_0..y_n, v_0, a_0, v_n, a_n): mat @ unknowns = -known @ knowns.
    """
    n = len(t) - 1
    # (n, 6) each
    jerk0, jerk1, snap0, snap1 = _jerk_snap_rows(np.array([b - a for a, b in zip(t, t[1:])]))
    full = np.zeros((2 * (n - 1), n + 1, 3))  # over (y_j, v_j, a_j), j = 0..n
    k = np.arange(1, n)
    for eq, (left, right) in enumerate(((jerk1, jerk0), (snap1, snap0))):
        r = 2 * (k - 1) + eq
        full[r, k - 1] = left[k - 1, 0:3]
        full[r, k] = left[k - 1, 3:6] - right[k, 0:3]
        full[r, k + 1] = -right[k, 3:6]
    full = full.reshape(2 * (n - 1), 3 * (n + 1))
    unknown = [3 * k + d for k in range(1, n) for d in (1, 2)]
    known = [3 * j for j in range(n + 1)] + [1, 2, 3 * n + 1, 3 * n + 2]
    mat, kn = full[:, unknown], full[:, known]
    mat.setflags(write=False)
    kn.setflags(write=False)
    return mat, kn


@dataclass(frozen=True)
class PiecewiseQuintic:
    """A C2 piecewise quintic: knots ``t`` (n+1, strictly increasing), coefficients (n x 6) in s."""

    t: tuple[float, ...]
    coef: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        t = tuple(float(v) for v in self.t)
        coef = tuple(tuple(float(c) for c in row) for row in self.coef)
        if len(t) < 2:
            raise ValueError(f"PiecewiseQuintic needs at least 2 knots, got {len(t)}")
        if len(coef) != len(t) - 1 or any(len(row) != 6 for row in coef):
            raise ValueError(f"PiecewiseQuintic needs {len(t) - 1} rows of 6 coefficients")
        if not all(math.isfinite(v) for v in t) or not all(
            math.isfinite(c) for row in coef for c in row
        ):
            raise ValueError("PiecewiseQuintic knots and coefficients must be finite")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"PiecewiseQuintic knots must be strictly increasing, got {t}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "_h", tuple(b - a for a, b in zip(t, t[1:])))
        # the end states, stored exactly so that evaluation at and after the last knot is exact
        # h * h, not h ** 2: a float power raises OverflowError where a product gives inf
        object.__setattr__(
            self,
            "_start",
            (coef[0][0], coef[0][1] / self._h[0], 2.0 * coef[0][2] / (self._h[0] * self._h[0])),
        )
        object.__setattr__(self, "_end", self._eval_segment(len(coef) - 1, 1.0))
        if not all(math.isfinite(v) for v in (*self._h, *self._start, *self._end)):
            raise ValueError(
                "PiecewiseQuintic: its segment lengths and end "
                "states must be finite (knots too far apart?)"
            )

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def through(
        cls,
        times: Sequence[float],
        values: Sequence[float],
        start_rate: tuple[float, float] = (0.0, 0.0),
        end_rate: tuple[float, float] = (0.0, 0.0),
    ) -> PiecewiseQuintic:
        """The C4 quintic spline through (times[i], values[i]) with (velocity, acceleration) at both
        ends.

        Unknowns: v_i, a_i at the interior knots. Equations: jerk and snap of segment i-1 at its end
        equal those of segment i at its start (a block-tridiagonal system of size 2(n-1)).
        """
        t = [float(v) for v in times]
        y = [float(v) for v in values]
        if len(t) != len(y):
            raise ValueError(f"support points: {len(t)} times but {len(y)} values")
        if len(t) < 2:
            raise ValueError(f"support points: need at least 2, got {len(t)}")
        for name, seq in (
            ("times", t),
            ("values", y),
            ("start_rate", start_rate),
            ("end_rate", end_rate),
        ):
            if not all(math.isfinite(float(v)) for v in seq):
                raise ValueError(f"support points: {name} must be finite, got {list(seq)}")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError(f"support points: times must be strictly increasing, got {t}")
        n = len(t) - 1
        v0, a0, v1, a1 = (float(r) for r in (*start_rate, *end_rate))
        if n == 1:  # the minimum-jerk polynomial: nothing to solve
            coef = hermite_coefficients(t[1] - t[0], y[0], v0, a0, y[1], v1, a1)[None, :]
        else:
            yv = np.array(y)
            v = np.zeros(n + 1)
            a = np.zeros(n + 1)
            v[0], a[0], v[n], a[n] = v0, a0, v1, a1
            mat, known = _c4_system(tuple(t))
            # known acts on (y_0..y_n, v_0, a_0, v_n, a_n): the joins' right-hand side
            sol = np.linalg.solve(mat, -(known @ np.concatenate([yv, [v0, a0, v1, a1]])))
            v[1:n], a[1:n] = sol[0::2], sol[1::2]
            hs = np.diff(np.array(t))
            ends = np.column_stack(
                [yv[:-1], v[:-1] * hs, a[:-1] * hs * hs, yv[1:], v[1:] * hs, a[1:] * hs * hs]
            )
            coef = ends @ HERMITE_BASIS.T
        pq = cls._built(tuple(t), coef)
        # exact end values: the stored support values, not the rounded polynomial sums
        object.__setattr__(pq, "_start", (y[0], float(start_rate[0]), float(start_rate[1])))
        object.__setattr__(pq, "_end", (y[-1], float(end_rate[0]), float(end_rate[1])))
        return pq

    @classmethod
    def _built(cls, t: tuple[float, ...], coef: np.ndarray) -> PiecewiseQuintic:
        """From knots ``through`` has checked (finite, strictly increasing floats) and the (n, 6)
        coefficients it computed: only their finiteness is checked (a singular system gives inf or
        nan), not each entry's type as ``__post_init__`` does for outside input. The end states
        are the caller's to set."""
        if not np.all(np.isfinite(coef)):
            raise ValueError("PiecewiseQuintic knots and coefficients must be finite")
        pq = object.__new__(cls)
        object.__setattr__(pq, "t", t)
        object.__setattr__(pq, "coef", tuple(map(tuple, coef.tolist())))
        object.__setattr__(pq, "_h", tuple(b - a for a, b in zip(t, t[1:])))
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

    @cached_property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Knots (n+1,), coefficients (n, 6), segment lengths (n,) as arrays, built at first use."""
        knots = np.asarray(self.t)
        return knots, np.asarray(self.coef), np.diff(knots)

    def _segments(self, ts: np.ndarray) -> tuple[object, object, object]:
        """Per time: (coefficient columns c0..c5, local s, segment length h); scalars for one."""
        knots, coef, h = self._arrays
        if len(h) == 1:
            return coef[0], (ts - knots[0]) / h[0], h[0]
        i = np.clip(np.searchsorted(knots, ts, side="right") - 1, 0, len(h) - 1)
        return coef[i].T, (ts - knots[i]) / h[i], h[i]

    def eval_many(self, times: np.ndarray) -> np.ndarray:
        """(len(times), 3) array of value, velocity, acceleration
        (vectorized numpy Horner; same holds as eval)."""
        ts = np.asarray(times, dtype=float).ravel()
        (c0, c1, c2, c3, c4, c5), s, h = self._segments(ts)
        p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        dp = c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
        ddp = 2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
        out = np.column_stack([p, dp / h, ddp / h**2])
        knots = self._arrays[0]
        out[ts <= knots[0]] = self._start
        out[ts >= knots[-1]] = self._end
        return out

    def value_acc(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(value, acceleration) at the times, each (len(times),): ``eval_many``'s first and last
        columns, by the same operations (so bit for bit the same), without the velocity."""
        ts = np.asarray(times, dtype=float).ravel()
        (c0, c1, c2, c3, c4, c5), s, h = self._segments(ts)
        p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        a = (2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / h**2
        knots = self._arrays[0]
        before, after = ts <= knots[0], ts >= knots[-1]
        p[before], a[before] = self._start[0], self._start[2]
        p[after], a[after] = self._end[0], self._end[2]
        return p, a

    def support_points(self) -> list[tuple[float, float]]:
        """The (time, value) pairs the curve passes through."""
        return [(self.t[i], self.coef[i][0]) for i in range(len(self.coef))] + [
            (self.t[-1], self._end[0])
        ]

    @property
    def end_state(self) -> tuple[float, float, float]:
        """(value, velocity, acceleration) held at and after the last knot."""
        return self._end

    @classmethod
    def from_parts(
        cls,
        t: Sequence[float],
        coef: Sequence[Sequence[float]],
        end: Sequence[float],
        tol: float = 1e-6,
    ) -> PiecewiseQuintic:
        """Rebuild from knots, coefficients and end state (e.g. a message), checking C2 continuity.

        Raises ValueError when value, velocity or acceleration jump at an interior knot or the last
        segment disagrees with ``end`` by more than tol * (1 + |value|).
        """
        if len(coef) <= 8:  # a few segments: one by one (numpy's overhead is more than the work)
            pq = cls(tuple(t), tuple(tuple(c) for c in coef))
        else:  # many (an adapted swing's 24): checked as arrays, as __post_init__ checks entries
            knots = tuple(float(v) for v in t)
            try:
                c = np.asarray(coef, dtype=float)
            except (TypeError, ValueError):
                c = None
            if c is None or c.shape != (len(knots) - 1, 6):
                raise ValueError(f"PiecewiseQuintic needs {len(knots) - 1} rows of 6 coefficients")
            if not (all(math.isfinite(v) for v in knots) and np.isfinite(c).all()):
                raise ValueError("PiecewiseQuintic knots and coefficients must be finite")
            if any(b <= a for a, b in zip(knots, knots[1:])):
                raise ValueError(f"PiecewiseQuintic knots must be strictly increasing, got {knots}")
            pq = cls._built(knots, c)
            h0 = pq._h[0]
            object.__setattr__(
                pq, "_start", (pq.coef[0][0], pq.coef[0][1] / h0, 2.0 * pq.coef[0][2] / (h0 * h0))
            )
            if not all(math.isfinite(v) for v in (*pq._h, *pq._start)):
                raise ValueError(
                    "PiecewiseQuintic: its segment lengths and end "
                    "states must be finite (knots too far apart?)"
                )
        end = tuple(float(v) for v in end)
        if len(end) != 3 or not all(math.isfinite(v) for v in end):
            raise ValueError(f"end state must be 3 finite numbers, got {end}")
        names = ("value", "velocity", "acceleration")
        if len(pq.t) <= 10:  # a few knots: one by one (numpy's overhead is more than the work)
            for k in range(1, len(pq.t) - 1):
                left, right = pq._eval_segment(k - 1, 1.0), pq._eval_segment(k, 0.0)
                for what, lv, rv in zip(names, left, right):
                    if not abs(lv - rv) <= tol * (1.0 + abs(lv)):
                        raise ValueError(f"{what} discontinuous at knot {k}: {lv} vs {rv}")
        else:  # every interior knot at once: the segment before it at s = 1, the one after at s = 0
            c = np.array(pq.coef)
            h = np.diff(np.array(pq.t))
            left = np.stack(
                [
                    c[:-1].sum(axis=1),
                    (c[:-1, 1:] @ [1.0, 2.0, 3.0, 4.0, 5.0]) / h[:-1],
                    (c[:-1, 2:] @ [2.0, 6.0, 12.0, 20.0]) / (h[:-1] * h[:-1]),
                ]
            )
            right = np.stack([c[1:, 0], c[1:, 1] / h[1:], 2.0 * c[1:, 2] / (h[1:] * h[1:])])
            with np.errstate(over="ignore", invalid="ignore"):
                bad = ~(np.abs(left - right) <= tol * (1.0 + np.abs(left)))
            if bad.any():
                d, k = (int(v) for v in np.argwhere(bad.T)[0][::-1])
                raise ValueError(
                    f"{names[d]} discontinuous at knot {k + 1}: {left[d, k]} vs {right[d, k]}"
                )
        for what, lv, rv in zip(names, pq._eval_segment(len(pq.coef) - 1, 1.0), end):
            if abs(lv - rv) > tol * (1.0 + abs(lv)):
                raise ValueError(f"end {what} {rv} does not match the last segment's {lv}")
        object.__setattr__(pq, "_end", end)
        return pq
