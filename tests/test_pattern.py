"""The walking-pattern generator and its StepPlans: ZMP inside the support polygon
(computed independently from the sampled CoM), exact touchdown, continuity across steps,
derivatives, SSTA edits, messages."""

from __future__ import annotations

import copy
import math

import msgpack
import numpy as np
import pytest
from params import PLAIN_PATTERN, pattern

from rt_core.config import ConfigError, load_config
from rt_core.walking.com_preview import preview_gains, run_preview
from rt_core.walking.pattern import CoMState, WalkingPattern
from rt_core.walking.step_plan import SCHEMA, StepPlan
from rt_core.walking.step_sequence import WalkCommand

DT = 0.002
Z_C = 1.0
G = 9.81
SUPPORT_X, SUPPORT_Y = (-0.07, 0.19), (-0.06, 0.06)

WALKS = {
    "flat": WalkCommand(12, 0.30),
    "turn": WalkCommand(6, 0.30, turn=math.radians(10.0)),
    "sideways": WalkCommand(6, 0.0, sideways=0.10),
}


@pytest.fixture(scope="module", params=sorted(WALKS))
def walk(request):
    wp = WalkingPattern(WALKS[request.param], PLAIN_PATTERN)
    return wp, wp.plan_all()


@pytest.fixture(scope="module")
def flat():
    wp = WalkingPattern(WALKS["flat"], PLAIN_PATTERN)
    return wp, wp.plan_all()


# -- independent geometry for the ZMP check --------------------------------------------------------


def rectangle(pose6) -> np.ndarray:
    x, y, yaw = pose6[0], pose6[1], pose6[5]
    c, s = math.cos(yaw), math.sin(yaw)
    corners = [(px, py) for px in SUPPORT_X for py in SUPPORT_Y]
    return np.array([(x + c * px - s * py, y + s * px + c * py) for px, py in corners])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain, counter-clockwise."""
    pts = sorted(map(tuple, points))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def inside_margin(hull: np.ndarray, p: np.ndarray) -> float:
    """Signed distance of p to the nearest edge line of a ccw convex polygon (> 0 inside)."""
    m = math.inf
    for k in range(len(hull)):
        a, b = hull[k], hull[(k + 1) % len(hull)]
        e = b - a
        n = np.array([-e[1], e[0]]) / math.hypot(e[0], e[1])
        m = min(m, float((p - a) @ n))
    return m


def sample_walk(plans, t: float):
    """The reference at time t from whichever plan covers it."""
    for pl in plans:
        if pl.t_start <= t <= pl.t_end:
            return pl.sample(t)
    return plans[-1].sample(t) if t > plans[-1].t_end else plans[0].sample(t)


# -- tests -----------------------------------------------------------------------------------------


def test_cart_table_zmp_stays_inside_the_support_polygon(walk):
    """At every 2 ms sample: ZMP = x - z_c/g x'', x'' by central differences of the sampled CoM."""
    _, plans = walk
    t_end = plans[-1].t_end
    worst = math.inf
    for pl in plans:
        n = int(round(pl.duration / DT))
        for k in range(n):
            t = pl.t_start + k * DT
            if t - DT < 0.0 or t + DT > t_end:
                continue
            c0, cm, cp = (sample_walk(plans, tt).com_pos[:2] for tt in (t, t - DT, t + DT))
            acc = (cp - 2 * c0 + cm) / DT**2
            zmp = c0 - Z_C / G * acc
            support = pl.support_at(t)
            if support == "double":
                feet = pl.feet_start if t < pl.t_liftoff or pl.swing is None else pl.feet_end
                poly = convex_hull(np.vstack([rectangle(feet["r"]), rectangle(feet["l"])]))
            else:
                stance = pl.feet_start["r" if support == "right" else "l"]
                poly = convex_hull(rectangle(stance))
            margin = inside_margin(poly, zmp)
            assert margin > 0.0, (
                f"ZMP {zmp} outside the support polygon at t = {t:.3f} s ({support})"
            )
            worst = min(worst, margin)
    assert worst > 0.01  # at least 1 cm from the edge everywhere


def test_swing_foot_lands_exactly_on_the_foothold(walk):
    wp, plans = walk
    for pl, step in zip(plans, wp.sequence.steps):
        if pl.swing is None:
            continue
        ref = pl.sample(pl.t_touchdown)
        pose, rate = ref.foot(pl.swing)
        target = (step.swing_to.x, step.swing_to.y, 0.0, 0.0, 0.0, step.swing_to.yaw)
        assert np.max(np.abs(pose - np.array(target))) <= 1e-12
        assert np.max(np.abs(rate)) <= 1e-12
        # and the stance foot never moves
        stance_pose, stance_rate = ref.foot(pl.stance)
        assert np.array_equal(stance_pose, np.array(pl.feet_start[pl.stance]))
        assert not stance_rate.any()


def test_plans_join_continuously_at_step_boundaries(walk):
    _, plans = walk
    for a, b in zip(plans, plans[1:]):
        assert a.t_end == pytest.approx(b.t_start, abs=1e-12)
        ra, rb = a.sample(a.t_end), b.sample(b.t_start)
        for f in (
            "com_pos",
            "com_vel",
            "com_acc",
            "r_foot",
            "l_foot",
            "r_foot_rate",
            "l_foot_rate",
        ):
            assert np.max(np.abs(getattr(ra, f) - getattr(rb, f))) <= 1e-12, f
        assert np.max(np.abs(ra.zmp_ref - rb.zmp_ref)) <= 1e-12


def test_walk_starts_and_ends_at_rest_over_the_feet_midpoint(walk):
    wp, plans = walk
    start = plans[0].sample(plans[0].t_start)
    assert start.com_pos == pytest.approx([0.0, 0.0, Z_C], abs=1e-15)
    assert not start.com_vel.any()
    end = plans[-1].sample(plans[-1].t_end)
    feet = plans[-1].feet_end
    mid = [(feet["r"][0] + feet["l"][0]) / 2, (feet["r"][1] + feet["l"][1]) / 2, Z_C]
    assert end.com_pos == pytest.approx(mid, abs=1e-12)
    assert np.max(np.abs(end.com_vel)) <= 1e-12 and np.max(np.abs(end.com_acc)) <= 1e-12
    assert plans[-1].kind == "stand" and end.support == "double"


def test_sampled_rates_match_finite_differences(flat):
    _, plans = flat
    h = 1e-5
    for pl in plans[2:4] + plans[-2:]:
        for t in np.linspace(pl.t_start + 0.003, pl.t_end - 0.003, 37):
            r, rp, rm = pl.sample(t), pl.sample(t + h), pl.sample(t - h)
            assert (rp.com_pos - rm.com_pos) / (2 * h) == pytest.approx(r.com_vel, abs=1e-6)
            assert (rp.com_vel - rm.com_vel) / (2 * h) == pytest.approx(r.com_acc, abs=1e-4)
            for side in ("r", "l"):
                (pp, _), (pm, _), (_, rate) = rp.foot(side), rm.foot(side), r.foot(side)
                assert (pp - pm) / (2 * h) == pytest.approx(rate, abs=1e-6)


def test_support_state_and_zmp_reference(flat):
    _, plans = flat
    pl = plans[3]  # stance on the left... or right: derive it from the plan
    assert pl.sample(pl.t_start + 0.01).support == "double"
    assert pl.sample(pl.t_liftoff + 0.01).support == {"r": "right", "l": "left"}[pl.stance]
    stance = pl.feet_start[pl.stance]
    assert pl.sample(pl.t_liftoff + 0.3).zmp_ref == pytest.approx(
        [stance[0] + 0.02, stance[1]], abs=1e-12
    )


def test_chained_plans_equal_one_uninterrupted_preview_run(flat):
    wp, plans = flat
    g = preview_gains(Z_C, DT)
    t_end = plans[-2].t_end  # before the final settling correction
    n = int(round(t_end / DT))
    ref = wp.sequence.zmp_reference(DT * np.arange(n + g.horizon_samples))
    X, _ = run_preview(g, (0.0, 0.0, 0.0), ref[:, 0], n)
    Y, _ = run_preview(g, (0.0, 0.0, 0.0), ref[:, 1], n)
    for k in range(0, n, 37):
        r = sample_walk(plans[:-1], k * DT)
        assert r.com_pos[:2] == pytest.approx([X[k, 0], Y[k, 0]], abs=1e-9)


def test_plan_step_uses_the_boundary_state_and_remembers_the_last_plan():
    wp = WalkingPattern(WalkCommand(3, 0.3), PLAIN_PATTERN)
    p0 = wp.plan_step(0)
    p1 = wp.plan_step(1)  # state: the end of p0
    assert p1.sample(p1.t_start).com_pos == pytest.approx(p0.sample(p0.t_end).com_pos, abs=1e-15)
    # a different boundary state (e.g. measured) starts the plan there
    state = CoMState((0.35, 0.2, 0.0), (-0.01, 0.0, 0.0))
    p1b = wp.plan_step(1, state)
    assert p1b.sample(p1b.t_start).com_pos[:2] == pytest.approx([0.35, -0.01], abs=1e-15)
    assert p1b.sample(p1b.t_start).com_vel[:2] == pytest.approx([0.2, 0.0], abs=1e-15)
    with pytest.raises(ValueError, match="no state given for step 3"):
        wp.plan_step(3)
    with pytest.raises(ValueError, match="index must be an integer"):
        wp.plan_step(99)


def test_ssta_edited_swing_passes_the_raised_points_and_still_lands_exactly():
    wp = WalkingPattern(WalkCommand(4, 0.3), PLAIN_PATTERN)
    plans = [wp.plan_step(0), wp.plan_step(1)]
    pts = wp.default_swing(2)
    t_a, t_b = pts.t_liftoff + 0.25, pts.t_touchdown - 0.25
    edited = pts.raised(0.161 + 0.04, [t_a, t_b]).shifted("y", -0.038)
    pl = wp.plan_step(2, swing=edited)
    assert pl.sample(t_a).foot(pl.swing)[0][2] == pytest.approx(0.201, abs=1e-12)
    assert pl.sample(t_b).foot(pl.swing)[0][2] == pytest.approx(0.201, abs=1e-12)
    step = wp.sequence.steps[2]
    pose = pl.sample(pl.t_touchdown).foot(pl.swing)[0]
    assert np.max(np.abs(pose - np.array(step.swing_to.pose6()))) <= 1e-12
    assert plans[1].sample(plans[1].t_end).com_pos == pytest.approx(
        pl.sample(pl.t_start).com_pos, abs=1e-15
    )
    with pytest.raises(ValueError, match="swing support points span"):
        wp.plan_step(3, swing=edited)


def test_step_times_off_the_controller_grid_are_rejected():
    with pytest.raises(ValueError, match="not a whole multiple of the controller period"):
        WalkingPattern(WalkCommand(3, 0.3, step_time=0.9, ds_fraction=0.25), PLAIN_PATTERN)


def test_bad_pattern_parameters_are_rejected():
    with pytest.raises(ConfigError, match="robot.com_height: must be finite"):
        load_config({"robot": {"com_height": float("nan")}})
    with pytest.raises(ConfigError, match="planner.pattern.preview_horizon: must be in"):
        load_config({"planner": {"pattern": {"preview_horizon": 0.0}}})
    with pytest.raises(ConfigError, match="two feet of 20.0 kg"):
        load_config({"planner": {"pattern": {"foot_mass": 20.0}}})
    with pytest.raises(ValueError, match="CoMState.x"):
        CoMState((0.0, float("inf"), 0.0), (0.0, 0.0, 0.0))


def three_mass_zmp(plans, t: float, m_total: float, m_foot: float, ankle: float) -> np.ndarray:
    """Independent three-mass ZMP: body placed so that the total CoM is the sampled one, feet masses
    at the ankles, accelerations by central differences,
    p = [sum m x (z'' + g) - sum m z x''] / sum m (z'' + g)."""

    def points(tt):
        r = sample_walk(plans, tt)
        feet = [r.foot(s)[0][:3] + np.array([0.0, 0.0, ankle]) for s in ("r", "l")]
        body = (m_total * r.com_pos - m_foot * (feet[0] + feet[1])) / (m_total - 2 * m_foot)
        return np.array([body, *feet])

    m = np.array([m_total - 2 * m_foot, m_foot, m_foot])
    P0, Pp, Pm = points(t), points(t + DT), points(t - DT)
    A = (Pp - 2 * P0 + Pm) / DT**2
    den = float((m * (A[:, 2] + G)).sum())
    return np.array(
        [(m * (P0[:, j] * (A[:, 2] + G) - P0[:, 2] * A[:, j])).sum() / den for j in (0, 1)]
    )


@pytest.mark.parametrize("foot_mass, bound", [(4.0, 0.01), (0.0, None)])
def test_three_mass_correction_makes_the_three_mass_zmp_follow_the_reference(foot_mass, bound):
    """With the correction the three-mass ZMP stays within 1 cm of the reference in single support
    (and inside the support polygon); without it, it is more than 2 cm off."""
    params = pattern(z_c=1.0, foot_mass=foot_mass)
    plans = WalkingPattern(WalkCommand(4, 0.30), params).plan_all()
    worst_err, worst_margin = 0.0, math.inf
    for pl in plans[1:-2]:
        for k in range(0, int(round(pl.duration / DT)), 3):
            t = pl.t_start + k * DT
            zmp = three_mass_zmp(plans, t, params.total_mass, 4.0, params.ankle_height)
            support = pl.support_at(t)
            if support == "double":
                continue
            poly = convex_hull(rectangle(pl.feet_start["r" if support == "right" else "l"]))
            worst_margin = min(worst_margin, inside_margin(poly, zmp))
            worst_err = max(worst_err, float(np.max(np.abs(zmp - pl.zmp_ref_at(t)))))
    if bound is None:
        assert worst_err > 0.02
    else:
        assert worst_err < bound
        assert worst_margin > 0.01


def test_default_total_mass_is_the_robot_models():
    from rt_core.model.robot_model import RobotModel

    assert pattern().total_mass == pytest.approx(RobotModel.load().mass, abs=1e-9)


# -- messages --------------------------------------------------------------------------------------


def test_message_round_trip_through_msgpack(flat):
    _, plans = flat
    for pl in (plans[0], plans[5], plans[-1]):
        msg = pl.to_msg(stamp=123.0)
        assert msg["schema"] == SCHEMA and msg["t"] == 123.0
        back = StepPlan.from_msg(msgpack.unpackb(msgpack.packb(msg), raw=False))
        for t in np.linspace(pl.t_start, pl.t_end, 41):
            a, b = pl.sample(t), back.sample(t)
            for f in (
                "com_pos",
                "com_vel",
                "com_acc",
                "r_foot",
                "l_foot",
                "r_foot_rate",
                "l_foot_rate",
                "zmp_ref",
            ):
                assert np.array_equal(getattr(a, f), getattr(b, f)), f
            assert a.support == b.support


def test_message_round_trip_through_the_bus_codec(flat):
    from rt_core import messages

    _, plans = flat
    payload = messages.encode(plans[4].to_msg(), messages.KEY_PLAN_STEP)
    back = messages.decode(payload, messages.KEY_PLAN_STEP)
    assert isinstance(back, StepPlan)
    assert back.sample(back.t_liftoff + 0.4).r_foot == pytest.approx(
        plans[4].sample(plans[4].t_liftoff + 0.4).r_foot
    )
    stand = messages.decode(
        messages.encode(plans[-1].to_msg(), messages.KEY_PLAN_STEP), messages.KEY_PLAN_STEP
    )
    assert stand.kind == "stand" and stand.swing_traj is None


def _set(d: dict, path: tuple, value):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value


def _delete(d: dict, path: tuple):
    for k in path[:-1]:
        d = d[k]
    del d[path[-1]]


BAD = [
    (("schema",), "lola.plan_step/2", "schema: expected"),
    (("t",), float("nan"), "t: must be finite"),
    (("index",), "3", "index: must be an integer"),
    (("index",), True, "index: must be an integer"),
    (("kind",), "jump", "kind: must be one of"),
    (("swing",), "r", "swing: must be one of"),
    (("t_start",), "0.0", "t_start: must be a number"),
    (("t_end",), float("inf"), "t_end: must be finite"),
    (("feet_end", "left"), [0.0] * 5, "feet_end.left: must have 6 entries"),
    (("feet_start", "right", 2), float("nan"), r"feet_start.right\[2\]: must be finite"),
    (("com", "x", 7), [0.0, 0.0], r"com.x\[7\]: must have 3 entries"),
    (("com", "y", 3, 1), float("nan"), r"com.y\[3\]\[1\]: must be finite"),
    (("com", "dt"), -0.002, "com.dt: must be > 0"),
    (("com", "x"), "oops", "com.x: must be a list"),
    (("swing_traj", "z", "coef", 0), [0.0] * 5, r"swing_traj.z.coef\[0\]: must have 6 entries"),
    (("swing_traj", "y", "t"), [0.0], "swing_traj.y.t: must have at least 2 entries"),
    (("zmp_ref", "to"), [0.0, 0.0, 0.0], "zmp_ref.to: must have 2 entries"),
    (("com", "extra"), 1.0, "com: unknown field"),
]


@pytest.mark.parametrize(
    "path, value, match", BAD, ids=[".".join(map(str, b[0])) + f"={b[1]!r}" for b in BAD]
)
def test_bad_messages_are_rejected_naming_the_field(flat, path, value, match):
    _, plans = flat
    msg = copy.deepcopy(plans[3].to_msg())
    _set(msg, path, value)
    with pytest.raises(ValueError, match=match):
        StepPlan.from_msg(msg)


def test_inconsistent_messages_are_rejected(flat):
    _, plans = flat
    base = plans[3].to_msg()
    msg = copy.deepcopy(base)
    _delete(msg, ("com",))
    with pytest.raises(ValueError, match="plan: missing field"):
        StepPlan.from_msg(msg)
    msg = copy.deepcopy(base)
    msg["com"]["y"] = msg["com"]["y"][:-1]
    with pytest.raises(ValueError, match="com.y: has"):
        StepPlan.from_msg(msg)
    msg = copy.deepcopy(base)
    msg["swing_traj"]["z"]["coef"][1][0] += 0.01  # a jump in the swing foot's height at the apex
    with pytest.raises(ValueError, match="swing_traj.z: value discontinuous"):
        StepPlan.from_msg(msg)
    msg = copy.deepcopy(base)
    swing = msg["swing"]
    msg["feet_end"][swing][0] += 0.05  # the polynomial does not land where the plan says
    with pytest.raises(ValueError, match="swing_traj: its end pose differs"):
        StepPlan.from_msg(msg)
    msg = copy.deepcopy(base)
    stance = msg["stance"]
    msg["feet_end"][stance][1] += 0.01
    with pytest.raises(ValueError, match="must not move"):
        StepPlan.from_msg(msg)
    with pytest.raises(ValueError, match="plan: must be a map"):
        StepPlan.from_msg([1, 2, 3])


def test_a_long_walk_does_not_grow_the_patterns_memory():
    """Each plan builds the nominal swings of the steps it previews; those of steps already
    planned are dropped (they were kept: 6.7 kB per step, 4 MB over the 10-minute soak)."""
    import gc
    import tracemalloc

    pattern = WalkingPattern(WalkCommand(n_steps=160, step_length=0.3), PLAIN_PATTERN)
    state = pattern.initial_state()
    grown = {}
    for i in range(pattern.n_plans):
        if i in (40, 150):
            gc.collect()
            if i == 40:
                tracemalloc.start()
                before = tracemalloc.take_snapshot()
            else:
                after = tracemalloc.take_snapshot()
                tracemalloc.stop()
                grown = sum(d.size_diff for d in after.compare_to(before, "filename"))
        state = CoMState.of_plan_end(pattern.plan_step(i, state))
    assert grown < 110 * 1000, f"{grown / 110:.0f} B per step"  # 110 steps
