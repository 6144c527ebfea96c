"""The revised swing of a step in the air (rt_core.walking.swing_blend) and the revised plan of a
begun step (WalkingPattern.revise_step), against their definitions: f = a + w (b - a) with the
quintic smoothstep w, derivatives by finite differences, the CoM by an uninterrupted preview run."""

from __future__ import annotations

import numpy as np
import pytest
from params import pattern

from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import WalkCommand
from rt_core.walking.swing import SwingSupportPoints, SwingTrajectory
from rt_core.walking.swing_blend import MAX_KNOTS, blend_swing, peak_acceleration

T0, T1 = 1.2, 2.0


def _swing(end_x: float, end_y: float, height: float) -> SwingTrajectory:
    pts = SwingSupportPoints.nominal(
        T0, T1, (0.0, -0.11, 0.0, 0.0, 0.0, 0.0), (end_x, end_y, 0.0, 0.0, 0.0, 0.05), height
    )
    return SwingTrajectory.from_points(pts)


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


@pytest.mark.parametrize("t_r", [1.25, 1.5, 1.77, 1.9])
def test_the_blend_is_its_definition_and_c2_at_the_switch(t_r):
    a, b = _swing(0.3, -0.11, 0.05), _swing(0.12, -0.15, 0.12)
    f = blend_swing(a, b, t_r)
    ts = np.linspace(T0, T1, 801)
    for ca, cb, cf in zip(a.curves, b.curves, f.curves):
        assert len(cf.t) <= MAX_KNOTS
        va, vb, vf = (c.eval_many(ts)[:, 0] for c in (ca, cb, cf))
        w = _smoothstep((ts - t_r) / (T1 - t_r))
        np.testing.assert_allclose(vf, va + w * (vb - va), atol=2e-7)
        before = ts < t_r
        np.testing.assert_allclose(cf.eval_many(ts[before]), ca.eval_many(ts[before]), atol=1e-12)
        np.testing.assert_allclose(cf.eval(t_r), ca.eval(t_r), atol=1e-9)  # value, rate, acc
        assert cf.end_state == cb.end_state  # lands as b: pose and zero rate
        # the velocity is the derivative of the value (central differences)
        h = 1e-6
        mid = ts[(ts > T0 + 1e-3) & (ts < T1 - 1e-3)]
        fd = (cf.eval_many(mid + h)[:, 0] - cf.eval_many(mid - h)[:, 0]) / (2 * h)
        np.testing.assert_allclose(cf.eval_many(mid)[:, 1], fd, atol=1e-5)


def test_before_liftoff_the_blend_is_the_new_swing_and_after_touchdown_refused():
    a, b = _swing(0.3, -0.11, 0.05), _swing(0.12, -0.15, 0.12)
    assert blend_swing(a, b, T0) is b
    with pytest.raises(ValueError, match="touchdown"):
        blend_swing(a, b, T1)


def test_a_later_turn_needs_more_acceleration():
    a, b = _swing(0.3, -0.11, 0.05), _swing(0.05, -0.11, 0.05)
    acc = [peak_acceleration(blend_swing(a, b, t), t) for t in (1.3, 1.5, 1.7, 1.85)]
    assert acc == sorted(acc) and acc[-1] > 4 * acc[0]


def _begun_plans():
    from rt_core.walking.pattern import WalkingPattern

    wp = WalkingPattern(WalkCommand(8, 0.3), pattern())
    plans, state = [], None
    for i in range(4):
        p = wp.plan_step(i, state)
        plans.append(p)
        state = CoMState.of_plan_end(p)
    return wp, plans


def test_a_revision_with_the_same_landing_is_the_plan_it_replaces():
    wp, plans = _begun_plans()
    old = plans[-1]
    t_r = old.t_liftoff + 0.2
    new = wp.revise_step(old, t_r)
    assert new.revision == 1 and new.t_revision == t_r
    np.testing.assert_array_equal(
        new.com.x[: int(round((t_r - old.t_start) / 0.002))],
        old.com.x[: int(round((t_r - old.t_start) / 0.002))],
    )
    # the preview run continued from the knot at t_r is the uninterrupted run
    np.testing.assert_allclose(new.com.x, old.com.x, atol=1e-9)
    np.testing.assert_allclose(new.com.y, old.com.y, atol=1e-9)
    ts = np.linspace(old.t_liftoff, old.t_touchdown, 201)
    for ca, cb in zip(old.swing_traj.curves, new.swing_traj.curves):
        np.testing.assert_allclose(cb.eval_many(ts), ca.eval_many(ts), atol=1e-9)


def test_a_revision_off_the_grid_or_after_touchdown_is_refused():
    wp, plans = _begun_plans()
    old = plans[-1]
    with pytest.raises(ValueError, match="grid"):
        wp.revise_step(old, old.t_liftoff + 0.0011)
    with pytest.raises(ValueError, match="grid"):
        wp.revise_step(old, old.t_touchdown)
