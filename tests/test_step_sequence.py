"""Step sequence: footholds and timing of straight, turning and sideways walks against hand-computed
values, the ZMP reference, and the validation of commands."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt_core.walking.step_sequence import Foothold, WalkCommand, WalkCommandError, plan_sequence


def landed(seq):
    """[(side, x, y, yaw)] of every landing, in order."""
    return [(s.swing, s.swing_to.x, s.swing_to.y, s.swing_to.yaw) for s in seq.steps if s.swing]


def assert_landings(got, expected):
    assert len(got) == len(expected)
    for (gs, gx, gy, gyaw), (es, ex, ey, eyaw) in zip(got, expected):
        assert gs == es
        assert (gx, gy, gyaw) == pytest.approx((ex, ey, eyaw), abs=1e-12)


def test_straight_walk_footholds_and_timing():
    seq = plan_sequence(WalkCommand(4, 0.3))
    assert_landings(
        landed(seq),
        [
            ("r", 0.3, -0.11, 0.0),
            ("l", 0.6, 0.11, 0.0),
            ("r", 0.9, -0.11, 0.0),
            ("l", 1.2, 0.11, 0.0),
            ("r", 1.2, -0.11, 0.0),  # the closing step
        ],
    )
    kinds = [s.kind for s in seq.steps]
    assert kinds == ["walk"] * 4 + ["close", "stand"]
    # step 0: 1.0 s weight shift, then 0.8 s single support; later steps 0.2 s + 0.8 s; stand 1.0 s
    expect = [(0.0, 1.0, 1.8), (1.8, 2.0, 2.8), (2.8, 3.0, 3.8), (3.8, 4.0, 4.8), (4.8, 5.0, 5.8)]
    for s, (t0, tlo, ttd) in zip(seq.steps, expect):
        assert (s.t_start, s.t_liftoff, s.t_touchdown, s.t_end) == pytest.approx(
            (t0, tlo, ttd, ttd), abs=1e-12
        )
    stand = seq.steps[-1]
    assert (stand.t_start, stand.t_end) == pytest.approx((5.8, 6.8))
    assert stand.swing is None and stand.stance is None
    assert [s.stance for s in seq.steps[:5]] == ["l", "r", "l", "r", "l"]


def test_left_foot_first():
    seq = plan_sequence(WalkCommand(2, 0.25, first_swing="left"))
    assert_landings(
        landed(seq), [("l", 0.25, 0.11, 0.0), ("r", 0.5, -0.11, 0.0), ("l", 0.5, 0.11, 0.0)]
    )


def test_turning_10_degrees_per_step():
    th = math.radians(10.0)
    seq = plan_sequence(WalkCommand(3, 0.3, turn=th))
    # frame origins: chords of the arc, o_k = o_{k-1} + 0.3 (cos, sin)(psi_{k-1} + th/2)
    o1 = (0.3 * math.cos(th / 2), 0.3 * math.sin(th / 2))
    o2 = (o1[0] + 0.3 * math.cos(1.5 * th), o1[1] + 0.3 * math.sin(1.5 * th))
    o3 = (o2[0] + 0.3 * math.cos(2.5 * th), o2[1] + 0.3 * math.sin(2.5 * th))
    # footholds: +-0.11 across the walking direction psi_k = k th: offset (-sin, cos) * (+-0.11)
    r1 = (o1[0] + 0.11 * math.sin(th), o1[1] - 0.11 * math.cos(th), th)
    l2 = (o2[0] - 0.11 * math.sin(2 * th), o2[1] + 0.11 * math.cos(2 * th), 2 * th)
    r3 = (o3[0] + 0.11 * math.sin(3 * th), o3[1] - 0.11 * math.cos(3 * th), 3 * th)
    # the closing left foot: 0.22 to the left of r3 in r3's frame
    l4 = (r3[0] - 0.22 * math.sin(3 * th), r3[1] + 0.22 * math.cos(3 * th), 3 * th)
    assert_landings(landed(seq), [("r", *r1), ("l", *l2), ("r", *r3), ("l", *l4)])
    # numerically: step 1's right foot is at (0.31796, -0.08218)
    assert (r1[0], r1[1]) == pytest.approx((0.317959, -0.082182), abs=1e-6)


def test_turning_origins_lie_on_a_circle():
    th = math.radians(10.0)
    seq = plan_sequence(WalkCommand(8, 0.3, turn=th))
    origins = []
    for s in seq.steps[:8]:
        f = s.swing_to
        sign = 1.0 if s.swing == "l" else -1.0
        origins.append((f.x + sign * 0.11 * math.sin(f.yaw), f.y - sign * 0.11 * math.cos(f.yaw)))
    radius = 0.3 / (2 * math.sin(th / 2))
    centre = (0.0, radius)  # the start frame's origin is on the circle, heading tangent to it
    for ox, oy in origins:
        assert math.hypot(ox - centre[0], oy - centre[1]) == pytest.approx(radius, abs=1e-9)


def test_sideways_walk_leading_foot_first_and_minimum_width():
    seq = plan_sequence(WalkCommand(4, 0.0, sideways=0.10))
    # to the left: the left foot leads out to width 0.22 + 0.2, the right closes to 0.22
    assert_landings(
        landed(seq),
        [
            ("l", 0.0, 0.31, 0.0),
            ("r", 0.0, 0.09, 0.0),
            ("l", 0.0, 0.51, 0.0),
            ("r", 0.0, 0.29, 0.0),
            ("l", 0.0, 0.51, 0.0),
        ],
    )
    for s in seq.steps:
        width = s.feet_end["l"].y - s.feet_end["r"].y
        assert width >= 0.22 - 1e-12
    right = plan_sequence(WalkCommand(3, 0.0, sideways=-0.10))
    assert_landings(
        landed(right),
        [
            ("r", 0.0, -0.31, 0.0),
            ("l", 0.0, -0.09, 0.0),
            ("r", 0.0, -0.51, 0.0),
            ("l", 0.0, -0.29, 0.0),
        ],
    )


def test_sideways_walk_must_start_with_the_leading_foot():
    with pytest.raises(
        WalkCommandError,
        match="first_swing: a sideways walk to the right must start with the leading foot 'r'",
    ):
        WalkCommand(3, 0.0, sideways=-0.1, first_swing="l")


def test_zmp_reference_blends_in_double_support_and_sits_at_the_stance_foot_in_single_support():
    th = math.radians(10.0)
    seq = plan_sequence(WalkCommand(3, 0.3, turn=th))
    # starts over the midpoint of the initial feet
    assert seq.zmp_reference(np.array([0.0]))[0] == pytest.approx((0.0, 0.0), abs=1e-15)
    for s in seq.steps[:-1]:
        stance = s.stance_foot
        expect = (stance.x + 0.02 * math.cos(stance.yaw), stance.y + 0.02 * math.sin(stance.yaw))
        ts = np.linspace(s.t_liftoff, s.t_touchdown - 1e-9, 7)
        assert np.allclose(seq.zmp_reference(ts), expect, atol=1e-12)
        # continuous through the double support: half way at its middle (smoothstep(1/2) = 1/2)
        mid = seq.zmp_reference(np.array([(s.t_start + s.t_liftoff) / 2]))[0]
        assert mid == pytest.approx((np.array(s.zmp_from) + np.array(s.zmp_to)) / 2, abs=1e-12)
        # and with zero rate at both ends of the blend
        h = 1e-6
        for t in (s.t_start, s.t_liftoff):
            d = (
                seq.zmp_reference(np.array([t + h]))[0] - seq.zmp_reference(np.array([t - h]))[0]
            ) / (2 * h)
            assert np.max(np.abs(d)) < 1e-4
    # ends over the final feet's midpoint
    last = seq.steps[-1]
    mid = (
        (last.feet_end["r"].x + last.feet_end["l"].x) / 2,
        (last.feet_end["r"].y + last.feet_end["l"].y) / 2,
    )
    assert seq.zmp_reference(np.array([last.t_end + 5.0]))[0] == pytest.approx(mid, abs=1e-12)


def test_support_state():
    s = plan_sequence(WalkCommand(2, 0.3)).steps[1]
    assert s.support_at(s.t_start + 0.01) == "double"
    assert s.support_at(s.t_liftoff + 0.01) == s.stance == "r"


def test_custom_initial_feet_and_start_time():
    feet = {"r": Foothold(1.0, 0.89, 0.0), "l": Foothold(1.0, 1.11, 0.0)}
    seq = plan_sequence(WalkCommand(1, 0.2), initial_feet=feet, t0=10.0)
    assert_landings(landed(seq), [("r", 1.2, 0.89, 0.0), ("l", 1.2, 1.11, 0.0)])
    assert seq.steps[0].t_start == 10.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_steps=0, step_length=0.3), "n_steps: must be in"),
        (dict(n_steps=2.5, step_length=0.3), "n_steps: must be an integer"),
        (dict(n_steps=True, step_length=0.3), "n_steps: must be an integer"),
        (dict(n_steps=4, step_length=float("nan")), "step_length: must be finite"),
        (dict(n_steps=4, step_length=3.0), r"step_length: must be in \[-0.3, 0.6\] m"),
        (dict(n_steps=4, step_length="0.3"), "step_length: must be a number"),
        (dict(n_steps=4, step_length=0.3, step_width=0.05), "step_width"),
        (dict(n_steps=4, step_length=0.3, step_time=0.0), "step_time"),
        (dict(n_steps=4, step_length=0.3, step_time=-1.0), "step_time"),
        (dict(n_steps=4, step_length=0.3, step_time=float("inf")), "step_time: must be finite"),
        (dict(n_steps=4, step_length=0.3, ds_fraction=0.0), "ds_fraction"),
        (dict(n_steps=4, step_length=0.3, turn=1.0), "turn"),
        (dict(n_steps=4, step_length=0.3, sideways=0.5), "sideways"),
        (dict(n_steps=4, step_length=0.3, step_height=-0.01), "step_height"),
        (dict(n_steps=4, step_length=0.3, first_swing="x"), "first_swing"),
        (dict(n_steps=4, step_length=0.3, start_time=0.1), "start_time"),
        (dict(n_steps=4, step_length=0.3, stop_time=0.2), "stop_time"),
        (dict(n_steps=4, step_length=0.3, step_width=0.5, sideways=0.1), "width of 0.700 m"),
    ],
)
def test_bad_commands_are_rejected_naming_the_field(kwargs, match):
    with pytest.raises(WalkCommandError, match=match):
        WalkCommand(**kwargs)


def test_overlapping_soles_are_rejected():
    # turning on the spot with narrow feet: the toes of the turned feet would touch
    with pytest.raises(WalkCommandError, match="soles would be"):
        plan_sequence(WalkCommand(3, 0.0, step_width=0.16, turn=0.4))
    with pytest.raises(WalkCommandError, match="initial stance"):
        plan_sequence(
            WalkCommand(3, 0.3), initial_feet={"r": Foothold(0, 0.05, 0), "l": Foothold(0, 0.0, 0)}
        )
