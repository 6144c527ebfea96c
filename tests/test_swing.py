"""Swing-foot trajectories: exact lift-off and touchdown, apex, rest at contact, editable points."""

from __future__ import annotations

import numpy as np
import pytest

from rt_core.walking.swing import COORDS, SwingSupportPoints, SwingTrajectory

T0, T1 = 1.2, 2.0
START = (0.0, -0.11, 0.0, 0.0, 0.0, 0.0)
END = (0.6, -0.13, 0.0, 0.0, 0.0, 0.1745)


def nominal(height: float = 0.06) -> SwingSupportPoints:
    return SwingSupportPoints.nominal(T0, T1, START, END, height)


def test_lands_exactly_on_the_foothold_and_lifts_off_from_the_old_one():
    tr = SwingTrajectory.from_points(nominal())
    pose, rate = tr.eval(T1)
    assert max(abs(a - b) for a, b in zip(pose, END)) <= 1e-12
    assert rate == [0.0] * 6
    pose, rate = tr.eval(T0)
    assert max(abs(a - b) for a, b in zip(pose, START)) <= 1e-12
    # an edited swing lands exactly too
    tr = SwingTrajectory.from_points(nominal().raised(0.2, [1.45, 1.75]).shifted("y", 0.04))
    assert max(abs(a - b) for a, b in zip(tr.eval(T1)[0], END)) <= 1e-12


def test_rest_at_liftoff_and_touchdown():
    tr = SwingTrajectory.from_points(nominal())
    for t in (T0, T1):
        for p, v, a in tr.eval_full(t):
            assert abs(v) < 1e-12 and abs(a) < 1e-12
    # approaching contact the speed goes to zero like (distance in time)^2 (zero acceleration too)
    eps = 1e-3
    for c, (p, v, a) in zip(COORDS, tr.eval_full(T1 - eps)):
        assert abs(v) < 50 * eps**2 + 1e-12, c


def test_apex_at_mid_swing_is_the_step_height_and_the_foot_stays_above_the_floor():
    tr = SwingTrajectory.from_points(nominal(0.06))
    ts = np.linspace(T0, T1, 801)
    z = np.array([tr.eval(float(t))[0][2] for t in ts])
    assert tr.eval((T0 + T1) / 2)[0][2] == pytest.approx(0.06, abs=1e-12)
    assert z.max() == pytest.approx(0.06, abs=1e-9)
    assert z.min() >= -1e-12
    x = np.array([tr.eval(float(t))[0][0] for t in ts])
    assert np.all(np.diff(x) >= -1e-12)  # forward motion without going back


def test_raised_points_pass_at_the_obstacle_height():
    pts = nominal().raised(0.19, times=[1.45, 1.75])
    assert pts.points("z") == [(T0, 0.0), (1.45, 0.19), (1.75, 0.19), (T1, 0.0)]
    tr = SwingTrajectory.from_points(pts)
    assert tr.eval(1.45)[0][2] == pytest.approx(0.19, abs=1e-12)
    assert tr.eval(1.75)[0][2] == pytest.approx(0.19, abs=1e-12)
    # raising never lowers a point
    assert nominal(0.1).raised(0.05).points("z")[1][1] == pytest.approx(0.1)


def test_shifted_y_passes_sideways_by_dy():
    dy = 0.038
    pts = nominal().shifted("y", dy)
    tm = (T0 + T1) / 2
    tr = SwingTrajectory.from_points(pts)
    assert tr.eval(tm)[0][1] == pytest.approx((START[1] + END[1]) / 2 + dy, abs=1e-12)
    pts2 = pts.shifted("y", 0.01)  # shifting again moves the same points further
    assert pts2.points("y")[1][1] == pytest.approx((START[1] + END[1]) / 2 + dy + 0.01, abs=1e-12)


def test_c2_continuity_at_interior_support_points():
    pts = nominal().raised(0.2, [1.4, 1.8]).shifted("y", 0.05, [1.5, 1.7])
    tr = SwingTrajectory.from_points(pts)
    eps = 1e-8
    for t in (1.4, 1.5, 1.6, 1.7, 1.8):
        left, right = np.array(tr.eval_full(t - eps)), np.array(tr.eval_full(t + eps))
        assert np.max(np.abs(left - right)) < 1e-5


def test_rates_match_finite_differences():
    tr = SwingTrajectory.from_points(nominal().raised(0.15))
    h = 1e-6
    for t in np.linspace(T0 + 0.01, T1 - 0.01, 23):
        pose_p, _ = tr.eval(float(t) + h)
        pose_m, _ = tr.eval(float(t) - h)
        _, rate = tr.eval(float(t))
        fd = (np.array(pose_p) - np.array(pose_m)) / (2 * h)
        assert fd == pytest.approx(rate, abs=1e-6)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda p: p.with_interior("z", [(T0, 0.1)]), "inside"),
        (lambda p: p.with_interior("z", [(1.6, 0.1), (1.5, 0.1)]), "must increase"),
        (lambda p: p.with_interior("z", [(2.5, 0.1)]), "inside"),
        (lambda p: p.with_interior("z", [(1.6, float("nan"))]), "finite"),
        (lambda p: p.with_interior("w", [(1.6, 0.1)]), "unknown coordinate 'w'"),
        (lambda p: p.shifted("q", 0.1), "unknown coordinate 'q'"),
    ],
)
def test_bad_support_points_are_rejected(edit, match):
    with pytest.raises(ValueError, match=match):
        edit(nominal())


def test_bad_swing_spans_and_poses_are_rejected():
    with pytest.raises(ValueError, match="touchdown"):
        SwingSupportPoints.nominal(1.0, 1.0, START, END, 0.06)
    with pytest.raises(ValueError, match="6 coordinates"):
        SwingSupportPoints.nominal(1.0, 2.0, START[:5], END, 0.06)
    with pytest.raises(ValueError, match="step_height"):
        SwingSupportPoints.nominal(1.0, 2.0, START, END, -0.1)
