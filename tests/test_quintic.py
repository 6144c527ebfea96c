"""Piecewise quintic splines: interpolation, end conditions, continuity, and two independent
references (the analytic minimum-jerk polynomial, and a separate global linear solve of the C4
quintic spline)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rt_core.walking.quintic import PiecewiseQuintic


def reference_spline(t: list[float], y: list[float], start=(0.0, 0.0), end=(0.0, 0.0)):
    """Independent C4 quintic spline: all 6n monomial coefficients (in global time about each
    segment's start) from one dense linear system; returns t -> (value, velocity, acceleration)."""
    n = len(t) - 1
    rows, rhs = [], []

    def deriv_row(seg: int, tau: float, order: int) -> np.ndarray:
        r = np.zeros(6 * n)
        for k in range(order, 6):
            r[6 * seg + k] = math.factorial(k) / math.factorial(k - order) * tau ** (k - order)
        return r

    for i in range(n):
        h = t[i + 1] - t[i]
        rows += [deriv_row(i, 0.0, 0), deriv_row(i, h, 0)]
        rhs += [y[i], y[i + 1]]
    rows += [deriv_row(0, 0.0, 1), deriv_row(0, 0.0, 2)]
    rhs += list(start)
    hn = t[-1] - t[-2]
    rows += [deriv_row(n - 1, hn, 1), deriv_row(n - 1, hn, 2)]
    rhs += list(end)
    for i in range(1, n):
        h = t[i] - t[i - 1]
        for order in (1, 2, 3, 4):
            rows.append(deriv_row(i - 1, h, order) - deriv_row(i, 0.0, order))
            rhs.append(0.0)
    c = np.linalg.solve(np.array(rows), np.array(rhs))

    def f(tq: float) -> tuple[float, float, float]:
        i = min(max(int(np.searchsorted(t, tq, side="right")) - 1, 0), n - 1)
        tau = tq - t[i]
        return tuple(float(deriv_row(i, tau, o) @ c) for o in (0, 1, 2))

    return f


def test_two_points_is_the_minimum_jerk_polynomial():
    q = PiecewiseQuintic.through([0.5, 1.3], [0.2, -0.4])
    for tq in np.linspace(0.5, 1.3, 17):
        s = (tq - 0.5) / 0.8
        d = -0.6
        expect = 0.2 + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
        vel = d * (30 * s**2 - 60 * s**3 + 30 * s**4) / 0.8
        acc = d * (60 * s - 180 * s**2 + 120 * s**3) / 0.8**2
        assert q.eval(float(tq)) == pytest.approx((expect, vel, acc), abs=1e-12)


def test_matches_an_independent_global_solve():
    t = [0.0, 0.2, 0.45, 0.5, 0.9, 1.4]
    y = [0.0, 0.05, -0.02, 0.01, 0.3, 0.1]
    start, end = (0.4, -2.0), (-0.3, 1.5)
    q = PiecewiseQuintic.through(t, y, start, end)
    ref = reference_spline(t, y, start, end)
    for tq in np.linspace(0.0, 1.4, 141):
        assert q.eval(float(tq)) == pytest.approx(ref(float(tq)), abs=1e-9)


def test_a_global_quintic_is_reproduced_exactly():
    # a single quintic polynomial is C-infinity, so it is the unique C4 spline through its own
    # samples
    c = [0.3, -1.0, 0.5, 2.0, -1.2, 0.4]
    p = np.polynomial.Polynomial(c)
    t = [0.0, 0.3, 0.7, 1.1, 1.6]
    q = PiecewiseQuintic.through(
        t, p(np.array(t)), (p.deriv(1)(0.0), p.deriv(2)(0.0)), (p.deriv(1)(1.6), p.deriv(2)(1.6))
    )
    for tq in np.linspace(0.0, 1.6, 33):
        assert q.eval(float(tq)) == pytest.approx(
            (p(tq), p.deriv(1)(tq), p.deriv(2)(tq)), abs=1e-10
        )


def test_passes_through_support_points_and_meets_end_conditions():
    t = [1.0, 1.2, 1.5, 2.0]
    y = [0.0, 0.1, 0.12, 0.0]
    q = PiecewiseQuintic.through(t, y, (0.5, 1.0), (-0.2, 0.3))
    for tk, yk in zip(t, y):
        assert q.value(tk) == pytest.approx(yk, abs=1e-14)
    assert q.eval(1.0)[1:] == pytest.approx((0.5, 1.0), abs=1e-12)
    assert q.eval(2.0) == (0.0, -0.2, 0.3)  # the end state is stored exactly
    assert np.allclose(q.support_points(), list(zip(t, y)), rtol=0, atol=1e-14)


def test_continuity_at_interior_knots_from_left_and_right_limits():
    t = [0.0, 0.25, 0.4, 0.8, 1.0]
    q = PiecewiseQuintic.through(t, [0.0, 0.08, 0.1, 0.03, 0.0])
    eps = 1e-7
    h = 1e-4
    for tk in t[1:-1]:
        left, right = np.array(q.eval(tk - eps)), np.array(q.eval(tk + eps))
        # first-order change over eps, generously bounded
        scale = np.array([1.0, 1.0, 1.0]) * eps * 200
        assert np.all(np.abs(left - right) < scale + 1e-12)
        # jerk continuity (the C4 rule): one-sided differences of the acceleration agree
        jl = (q.eval(tk)[2] - q.eval(tk - h)[2]) / h
        jr = (q.eval(tk + h)[2] - q.eval(tk)[2]) / h
        assert jl == pytest.approx(jr, rel=1e-2, abs=1e-2)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0.05, 1.0), min_size=1, max_size=5),
    st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    st.floats(0.05, 0.95),
)
def test_returned_derivatives_match_finite_differences(gaps, values, frac):
    t = list(np.cumsum([0.0] + gaps))
    y = values[: len(t)]
    q = PiecewiseQuintic.through(t, y)
    tq = t[0] + frac * (t[-1] - t[0])
    h = 1e-6
    p0, v0, a0 = q.eval(tq)
    vp, vm = q.eval(tq + h), q.eval(tq - h)
    scale = 1.0 + max(abs(v) for v in y) / min(gaps) ** 2
    assert (vp[0] - vm[0]) / (2 * h) == pytest.approx(v0, abs=1e-5 * scale)
    assert (vp[1] - vm[1]) / (2 * h) == pytest.approx(a0, abs=1e-4 * scale)


def test_holds_end_states_outside_the_span():
    q = PiecewiseQuintic.through([0.0, 1.0], [0.1, 0.5])
    assert q.eval(-3.0) == (0.1, 0.0, 0.0)
    assert q.eval(7.0) == (0.5, 0.0, 0.0)


@pytest.mark.parametrize(
    "times, values, match",
    [
        ([0.0, 0.0, 1.0], [0, 1, 2], "strictly increasing"),
        ([0.0, 0.5, 0.4], [0, 1, 2], "strictly increasing"),
        ([0.0, 1.0], [0.0, float("nan")], "finite"),
        ([0.0, float("inf")], [0.0, 1.0], "finite"),
        ([0.0, 1.0, 2.0], [0.0, 1.0], "3 times but 2 values"),
        ([0.0], [0.0], "at least 2"),
    ],
)
def test_bad_support_points_are_rejected(times, values, match):
    with pytest.raises(ValueError, match=match):
        PiecewiseQuintic.through(times, values)


def test_from_parts_rejects_a_discontinuous_curve():
    q = PiecewiseQuintic.through([0.0, 0.5, 1.0], [0.0, 0.2, 0.0])
    coef = [list(r) for r in q.coef]
    PiecewiseQuintic.from_parts(q.t, coef, q.end_state)  # intact: accepted
    coef[1][0] += 1e-3
    with pytest.raises(ValueError, match="value discontinuous at knot 1"):
        PiecewiseQuintic.from_parts(q.t, coef, q.end_state)
    with pytest.raises(ValueError, match="end value"):
        PiecewiseQuintic.from_parts(q.t, [list(r) for r in q.coef], (0.3, 0.0, 0.0))
