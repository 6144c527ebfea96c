"""SSTA in the plans: adapted swings (exact end points, C2 continuity, clearance over or beside the
box), the "ssta" message field, re-planning when the obstacle set changes, the switch, Fig. 3.

Swings are checked from the polynomial coefficients and by dense sampling with the sole outline
written out here; the boxes come from the scenarios' SSV numbers by hand.
"""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from params import CONFIG, pattern

from planner.service import StepPlanner
from planner.ssta import SSTALimits
from rt_core import messages as msgs
from rt_core.model.ssv_model import SSV
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_plan import StepPlan
from rt_core.walking.step_sequence import WalkCommand, walk_command_from_spec
from rt_core.world.scenario import load_scenario

# the limits the group's planner plans with (its CoM height and foothold margin, planner/service.py)
LIM = SSTALimits.for_com_height(
    CONFIG.planner.pattern.z_c, foothold_margin=CONFIG.planner.foothold_margin
)
HEEL, TOE, HALF = -0.08, 0.205, 0.065
EXP1 = {"box": [SSV("line", np.array([[1.20, -0.285, 0.07], [1.20, 0.065, 0.07]]), 0.10)]}
EXP2 = {
    "triangle": [
        SSV(
            "triangle",
            np.array([[1.20, -0.065, 0.0], [1.20, 0.065, 0.0], [1.20, 0.0, 0.30]]),
            0.045,
        )
    ]
}
EXP1_BOX = (1.10, 1.30, -0.385, 0.165, 0.17)
EXP2_BOX = (1.155, 1.245, -0.11, 0.11, 0.345)


def moved(obs: dict, dx: float) -> dict:
    return {
        k: [SSV(s.kind, s.points + np.array([dx, 0.0, 0.0]), s.radius) for s in v]
        for k, v in obs.items()
    }


def walk(sp: StepPlanner, upto: int | None = None, start: int = 0, state=None) -> list[StepPlan]:
    plans = []
    i = start
    while i < sp.n_plans and (upto is None or i < upto):
        res = sp.plan(i, state)
        state = CoMState.of_plan_end(res.plan)
        plans.append(res.plan)
        i += 1
    return plans


def exp_plans(obstacles, scenario: str, **kw) -> list[StepPlan]:
    sp = StepPlanner(walk_command_from_spec(load_scenario(scenario).walk), **kw)
    sp.set_obstacles(obstacles)
    return walk(sp)


def horner(c, s):
    """(value, d/ds, d2/ds2) of c0 + c1 s + ... + c5 s^5."""
    v = sum(c[k] * s**k for k in range(6))
    d = sum(k * c[k] * s ** (k - 1) for k in range(1, 6))
    dd = sum(k * (k - 1) * c[k] * s ** (k - 2) for k in range(2, 6))
    return v, d, dd


def crossing_plans(plans):
    return [p for p in plans if any(e["left"] != "none" or e["right"] != "none" for e in p.ssta)]


# -- the swing polynomials -------------------------------------------------------------------------
@pytest.mark.parametrize("scenario,obstacles", [("exp1", EXP1), ("exp2", EXP2)])
def test_adapted_swings_land_exactly_and_are_continuous_in_position_velocity_acceleration(
    scenario, obstacles
):
    plans = exp_plans(obstacles, scenario)
    cross = crossing_plans(plans)
    assert len(cross) == 2
    for p in cross:
        msg = p.to_msg()
        for c, curve in msg["swing_traj"].items():
            t, coef, end = curve["t"], curve["coef"], curve["end"]
            if c in ("x", "y"):
                assert len(t) > 3  # adapted coordinates have interior support points
            for k in range(
                1, len(t) - 1
            ):  # left segment at s = 1 against right segment at s = 0, in time units
                hl, hr = t[k] - t[k - 1], t[k + 1] - t[k]
                vl, dl, ddl = horner(coef[k - 1], 1.0)
                vr, dr, ddr = horner(coef[k], 0.0)
                assert vl == pytest.approx(vr, abs=1e-9), (c, k)
                assert dl / hl == pytest.approx(dr / hr, abs=1e-7), (c, k)
                assert ddl / hl**2 == pytest.approx(ddr / hr**2, abs=1e-5), (c, k)
            v0, d0, dd0 = horner(coef[0], 0.0)
            v1, d1, dd1 = horner(coef[-1], 1.0)
            assert (d0, dd0) == pytest.approx((0.0, 0.0), abs=1e-9) and (d1, dd1) == pytest.approx(
                (0.0, 0.0), abs=1e-7
            )
            assert end == pytest.approx([v1, 0.0, 0.0], abs=1e-9)
        # the foot lifts off from its old foothold and lands exactly on the new one
        pose0, rate0 = p.sample(p.t_liftoff).foot(p.swing)
        pose1, rate1 = p.sample(p.t_touchdown).foot(p.swing)
        assert np.max(np.abs(pose0 - np.array(p.feet_start[p.swing]))) <= 1e-12
        assert np.max(np.abs(pose1 - np.array(p.feet_end[p.swing]))) <= 1e-12
        assert np.max(np.abs(rate1)) <= 1e-12


def sole_track(p: StepPlan, n: int = 2001):
    """Sampled sole outline of the swing foot: x range, y range, z."""
    ts = np.linspace(p.t_liftoff, p.t_touchdown, n)
    poses = np.array([p.sample(float(t)).foot(p.swing)[0] for t in ts])
    x, y, z, yaw = poses[:, 0], poses[:, 1], poses[:, 2], poses[:, 5]
    cx = np.stack(
        [x + np.cos(yaw) * a - np.sin(yaw) * b for a in (HEEL, TOE) for b in (-HALF, HALF)]
    )
    cy = np.stack(
        [y + np.sin(yaw) * a + np.cos(yaw) * b for a in (HEEL, TOE) for b in (-HALF, HALF)]
    )
    return cx.min(0), cx.max(0), cy.min(0), cy.max(0), z


def test_exp1_right_foot_stays_above_the_box_while_over_it_and_left_foot_beside_it():
    plans = exp_plans(EXP1, "exp1")
    x0, x1, y0, y1, top = EXP1_BOX
    m = LIM.swing_margin
    for p in crossing_plans(plans):
        e = p.ssta[0]
        xmin, xmax, ymin, ymax, z = sole_track(p)
        over_x = (xmax > x0 - m) & (xmin < x1 + m)
        assert over_x.any()
        if p.swing == "r":
            assert e["right"] == "over"
            assert z[over_x].min() >= top + LIM.clearance - 1e-6
            assert z.max() <= top + LIM.clearance + 0.01  # a plateau, not a bulge
            assert e["dz_m"] == pytest.approx(z[over_x].min(), abs=0.005)
        else:
            assert e["left"] == "sideways"
            assert ymin[over_x].min() >= y1 + m - 1e-6
            assert ymin.max() <= 0.11 - HALF + e["dy_m"] + 0.01  # no overshoot beyond the shift
            assert z.min() >= -1e-9
        assert z.min() >= -1e-9  # never into the floor


def test_exp2_both_feet_pass_the_triangle_on_their_own_side():
    plans = exp_plans(EXP2, "exp2")
    x0, x1, y0, y1, _ = EXP2_BOX
    m = LIM.swing_margin
    for p in crossing_plans(plans):
        xmin, xmax, ymin, ymax, z = sole_track(p)
        over_x = (xmax > x0 - m) & (xmin < x1 + m)
        assert over_x.any()
        if p.swing == "l":
            assert ymin[over_x].min() >= y1 + m - 1e-6
        else:
            assert ymax[over_x].max() <= y0 - m + 1e-6
        assert z.min() >= -1e-9


def test_unmodified_steps_keep_their_nominal_swings():
    sp = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk))
    sp.set_obstacles(EXP1)
    crossing = set(sp.ssta_result().crossings)
    for i in range(sp.n_plans):
        if i not in crossing:
            assert sp.swing_points(i) == sp.pattern.default_swing(i)


# -- messages --------------------------------------------------------------------------------------
def test_plans_carry_their_decisions_through_the_message_and_the_bus_decoder():
    plans = exp_plans(EXP1, "exp1")
    carried = [e for p in plans for e in p.ssta]
    assert [(e["step"], e["decision"], e["left"], e["right"]) for e in carried] == [
        (4, "both_feet", "none", "over"),
        (5, "both_feet", "sideways", "none"),
    ]
    for p in plans:
        msg = p.to_msg(stamp=3.0)
        assert msg["ssta"] == p.ssta and all(e["step"] == p.index for e in msg["ssta"])
        back = StepPlan.from_msg(msgpack.unpackb(msgpack.packb(msg), raw=False))
        assert back.ssta == p.ssta
        decoded = msgs.decode(msgs.encode(msg, msgs.KEY_PLAN_STEP), msgs.KEY_PLAN_STEP)
        assert decoded.ssta == p.ssta


def test_plans_without_the_ssta_field_still_decode_and_bad_entries_are_rejected():
    p = exp_plans({}, "exp1")[2]
    msg = p.to_msg()
    del msg["ssta"]
    assert StepPlan.from_msg(msg).ssta == []
    good = {
        "step": 2,
        "obstacle": "box",
        "decision": "beside",
        "left": "none",
        "right": "over",
        "dy_m": 0.0,
        "dz_m": 0.2,
    }
    for field, value, match in (
        ("decision", "jump", r"ssta\[0\]\.decision"),
        ("left", "up", r"ssta\[0\]\.left"),
        ("dz_m", float("nan"), r"ssta\[0\]\.dz_m"),
        ("obstacle", "", r"ssta\[0\]\.obstacle"),
        ("step", -1, r"ssta\[0\]\.step"),
    ):
        bad = dict(msg, ssta=[dict(good, **{field: value})])
        with pytest.raises(ValueError, match=match):
            StepPlan.from_msg(bad)
    with pytest.raises(ValueError, match=r"ssta\[0\]: unknown field"):
        StepPlan.from_msg(dict(msg, ssta=[dict(good, colour="red")]))
    assert StepPlan.from_msg(dict(msg, ssta=[good])).ssta == [good]


# -- re-planning -----------------------------------------------------------------------------------
def feet_of(plans):
    return [(p.index, p.feet_end) for p in plans]


def assert_clear(plans, box, margin):
    x0, x1, y0, y1 = box[:4]
    for p in plans:
        if p.swing is None:
            continue
        f = p.feet_end[p.swing]
        xmin, xmax = f[0] + HEEL, f[0] + TOE  # yaw 0 on these straight walks
        ymin, ymax = f[1] - HALF, f[1] + HALF
        apart = (
            xmax <= x0 - margin + 1e-9
            or xmin >= x1 + margin - 1e-9
            or ymax <= y0 - margin + 1e-9
            or ymin >= y1 + margin - 1e-9
        )
        assert apart, (p.index, f[:2])


def test_an_obstacle_appearing_while_walking_changes_only_the_steps_not_yet_planned():
    sp = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk))
    early = walk(sp, upto=2)
    nominal_third = sp.sequence.steps[2].swing_to
    sp.set_obstacles(EXP1)
    rest = walk(sp, start=2, state=CoMState.of_plan_end(early[-1]))
    seq = sp.sequence
    for p in early:  # planned steps are kept exactly
        assert {s: f.pose6() for s, f in seq.steps[p.index].feet_end.items()} == p.feet_end
    assert rest[0].feet_end["r"][0] != pytest.approx(
        nominal_third.x
    )  # the very next step already changed
    assert_clear(early + rest, EXP1_BOX, LIM.foothold_margin)
    assert {e["decision"] for p in rest for e in p.ssta} == {"both_feet"}
    assert rest[-1].kind == "stand" and rest[-1].feet_end["r"][0] == pytest.approx(2.4)


def test_a_moving_obstacle_is_avoided_where_it_is_now_and_a_vanished_one_no_more():
    sp = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk))
    sp.set_obstacles(EXP1)
    first = walk(sp, upto=2)
    sp.set_obstacles(moved(EXP1, 0.35))  # it moved 0.35 m further away
    second = walk(sp, upto=4, start=2, state=CoMState.of_plan_end(first[-1]))
    assert_clear(first + second, (1.45, 1.65, -0.385, 0.165), LIM.foothold_margin)
    sp.set_obstacles({})  # and vanished before the robot got there
    third = walk(sp, start=4, state=CoMState.of_plan_end(second[-1]))
    assert all(p.ssta == [] for p in third)
    assert third[-1].feet_end["r"][0] == pytest.approx(2.4)
    # without the obstacle the remaining steps are no longer than the commanded ones
    xs = [p.feet_end[p.swing][0] for p in second[-1:] + third if p.swing]
    assert max(np.diff(xs)) <= 0.3 + 1e-9


def test_a_change_in_mid_crossing_still_gets_the_second_foot_over():
    sp = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk))
    sp.set_obstacles(EXP1)
    plans = walk(sp, upto=5)  # up to and including the right foot's step over the box
    assert plans[-1].ssta and plans[-1].ssta[0]["right"] == "over"
    sp.set_obstacles(moved(EXP1, -0.01))  # perception sees it 1 cm nearer
    rest = walk(sp, start=5, state=CoMState.of_plan_end(plans[-1]))
    e = rest[0].ssta
    assert e and e[0]["left"] == "sideways"
    assert_clear(rest, (1.09, 1.29, -0.385, 0.165), LIM.foothold_margin)


def test_identical_snapshots_do_not_replan_and_the_switch_turns_ssta_off():
    sp = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk))
    sp.set_obstacles(EXP1)
    n = sp.n_plans
    sp.set_obstacles({"box": [SSV("line", EXP1["box"][0].points.copy(), 0.10)]})
    assert sp.n_plans == n and sp.replans == 1
    off = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk), ssta=False)
    off.set_obstacles(EXP1)
    plain = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk))
    a, b = walk(off), walk(plain)
    assert [p.feet_end for p in a] == [p.feet_end for p in b]
    assert all(p.ssta == [] for p in a)


def test_a_hundred_obstacles_in_view_are_planned_around():
    rng = np.random.default_rng(7)
    obs = dict(EXP1)
    for k in range(99):  # scattered around the path, a few of them in it
        c = np.array([rng.uniform(2.0, 6.0), rng.uniform(-1.5, 1.5), rng.uniform(0.02, 0.06)])
        obs[f"pebble{k:02d}"] = [SSV("point", c[None, :], 0.02)]
    sp = StepPlanner(WalkCommand(20, 0.3))
    sp.set_obstacles(obs)
    plans = walk(sp)
    assert plans[-1].kind == "stand"
    for oid, ssvs in obs.items():
        s = ssvs[0]
        lo = s.points.min(axis=0) - s.radius
        hi = s.points.max(axis=0) + s.radius
        assert_clear(plans, (lo[0], hi[0], lo[1], hi[1]), LIM.foothold_margin)


# -- kinematic plausibility ------------------------------------------------------------------------
def test_exp2_plans_are_trackable_by_the_rmrc_at_a_slightly_lower_com():
    """Kinematic replay (no dynamics): RMRC on the model follows every exp2 plan at z_c = 0.97 m.

    (At the default z_c = 1.0 m the second crossing foot's lift-off is out of reach: the CoM is
    0.33 m ahead of it, the legs reach 0.29 m; see the report.)"""
    from rt_core.model.ik import RMRC, TaskTargets, rpy_rate_to_omega, rpy_to_matrix
    from rt_core.model.posture import nominal_joints, standing_configuration
    from rt_core.model.robot_model import ACTUATED_JOINTS, RobotModel

    z_c = 0.97
    plans = exp_plans(EXP2, "exp2", params=pattern(z_c=z_c, foot_mass=0.0))
    robot = RobotModel.load()
    ik = RMRC(robot, CONFIG.controller.ik)
    ik.set_nominal_posture(nominal_joints())
    ik.q = standing_configuration(robot, z_c, 0.22)
    legs = np.array(
        [
            n.startswith(("r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle"))
            for n in ACTUATED_JOINTS
        ]
    )
    lo, hi = robot.joint_lower[legs], robot.joint_upper[legs]
    eye, zero = np.eye(3), np.zeros(3)
    worst_err, worst_margin = 0.0, math.inf
    t = 0.0
    for p in plans:
        while t < p.t_end - 1e-9:
            ref = p.sample(t)
            pos, rot, vel, om = {}, {}, {}, {}
            for s in ("r", "l"):
                pose, rate = ref.foot(s)
                pos[s], rot[s], vel[s], om[s] = (
                    pose[:3],
                    rpy_to_matrix(pose[3:]),
                    rate[:3],
                    rpy_rate_to_omega(pose[3:], rate[3:]),
                )
            ik.step(TaskTargets(ref.com_pos, ref.com_vel, eye, zero, pos, rot, vel, om))
            worst_err = max(worst_err, float(np.max(np.abs(ik.last_error[6:]))))
            qj = ik.q[7:][legs]
            worst_margin = min(worst_margin, float(np.degrees(np.minimum(qj - lo, hi - qj).min())))
            t += 0.002
    assert worst_err < 0.005
    assert worst_margin > 5.0


# -- Fig. 3 ----------------------------------------------------------------------------------------
def test_top_view_is_drawn_and_samples_the_swings_like_the_plans(tmp_path):
    from deploy.report.ssta_plot import sample_curve, swing_path, write_top_view

    plans = exp_plans(EXP1, "exp1")
    msgs_ = [p.to_msg() for p in plans]
    p = crossing_plans(plans)[0]
    m = p.to_msg()
    ts = np.linspace(p.t_liftoff, p.t_touchdown, 57)
    mine = np.column_stack([sample_curve(m["swing_traj"][c], ts) for c in ("x", "y", "z")])
    ref = np.array([p.sample(float(t)).foot(p.swing)[0][:3] for t in ts])
    assert np.max(np.abs(mine - ref)) < 1e-9
    assert swing_path(plans[-1].to_msg()) is None  # the standing phase has no swing
    items = [
        {
            "id": "box",
            "parts": [{"type": "line", "points": EXP1["box"][0].points.tolist(), "radius": 0.1}],
        }
    ]
    out = write_top_view(msgs_, items, tmp_path / "fig3.png")
    assert (
        out.exists()
        and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        and out.stat().st_size > 10_000
    )
    with pytest.raises(ValueError, match="obstacles\\[0\\]"):
        write_top_view(msgs_, [{"id": "x"}], tmp_path / "bad.png")


def test_an_obstacle_reported_a_little_off_every_step_does_not_add_steps():
    """Perception noise below CONFIG.planner.replan_tolerance is ignored; beyond it the walk is
    re-planned but a box creeping 2 mm per step toward the robot must not make it step in place
    before the box."""

    cmd = walk_command_from_spec(load_scenario("exp1").walk)
    sp = StepPlanner(cmd)
    sp.set_obstacles(EXP1)
    n0 = sp.n_plans
    for i, d in enumerate((0.3, -0.4, 0.2)):
        sp.set_obstacles(moved(EXP1, d * CONFIG.planner.replan_tolerance))
        assert sp.n_plans == n0 and sp.replans == 1
    sp = StepPlanner(cmd)
    state, i, plans = None, 0, []
    while i < sp.n_plans:
        sp.set_obstacles(moved(EXP1, -0.002 * i))
        res = sp.plan(i, state)
        state, i = CoMState.of_plan_end(res.plan), i + 1
        plans.append(res.plan)
    assert sp.replans == len(plans)
    assert len(plans) == n0  # the same number of steps as for the box standing still
    assert {e["decision"] for p in plans for e in p.ssta} == {"both_feet"}


def test_footholds_stay_when_the_box_moves_less_than_the_keep_distance_but_the_swings_follow_it():

    sp = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk))
    sp.set_obstacles(EXP1)
    before = [(land.side, land.foothold) for land in sp.ssta_result().landings]
    cross = min(sp.ssta_result().crossings)
    swing_before = sp.swing_points(cross)
    d = 0.5 * (CONFIG.planner.replan_tolerance + CONFIG.planner.keep_footholds)
    sp.set_obstacles(moved(EXP1, d))
    assert sp.n_plans and sp.replans == 2
    assert [(land.side, land.foothold) for land in sp.ssta_result().landings] == before
    assert sp.swing_points(cross) != swing_before  # adapted to the box where it is now
    sp.set_obstacles(moved(EXP1, 3 * CONFIG.planner.keep_footholds))
    assert [(land.side, land.foothold) for land in sp.ssta_result().landings] != before
