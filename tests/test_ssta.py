"""SSTA footholds and decisions: boxes from SSVs, beside / both_feet / too_large, margins, limits.

References are independent of the planner's code: boxes are computed by hand from the SSVs'
numbers, foothold clearances by separating-axis tests on the sole rectangles written out here,
the limits by the leg geometry and by the RMRC on the full model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from params import CONFIG

from planner.obstacle_boxes import ObstacleInputError, ObstacleSet, obstacle_box, ssv_extent
from planner.service import StepPlanner
from planner.ssta import SSTA, SSTALimits, longest_step_for
from rt_core.model.ssv_model import SSV
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import (
    WalkCommand,
    default_initial_feet,
    plan_landings,
    walk_command_from_spec,
)
from rt_core.world.scenario import load_scenario

# the limits the group's planner plans with (its CoM height and foothold margin, planner/service.py)
LIM = SSTALimits.for_com_height(
    CONFIG.planner.pattern.z_c, foothold_margin=CONFIG.planner.foothold_margin
)
HEEL, TOE, HALF = -0.08, 0.205, 0.065  # the sole about its TCP (rt_core/model: sole 0.285 x 0.13 m)

# the scenarios' hand-made SSVs (rt_core/scenarios/exp1.toml, exp2.toml)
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
# their boxes by hand: the core's extent +- the radius, clipped at the floor
EXP1_BOX = (1.10, 1.30, -0.385, 0.165, 0.0, 0.17)
EXP2_BOX = (1.155, 1.245, -0.11, 0.11, 0.0, 0.345)


def box_ssv(cx: float, cy: float, depth: float, width: float, height: float) -> list[SSV]:
    """A box-like obstacle as two triangles r 0.005 over its top and two over its bottom."""
    r = 0.005
    x0, x1, y0, y1 = cx - depth / 2 + r, cx + depth / 2 - r, cy - width / 2 + r, cy + width / 2 - r
    out = []
    for z in (r, height - r):
        out.append(SSV("triangle", np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z]]), r))
        out.append(SSV("triangle", np.array([[x0, y0, z], [x1, y1, z], [x0, y1, z]]), r))
    return out


def sole_corners(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(
        [(x + c * px - s * py, y + s * px + c * py) for px in (HEEL, TOE) for py in (-HALF, HALF)]
    )


def separation(a: np.ndarray, box: tuple[float, float, float, float]) -> float:
    """Largest gap of the convex polygon a (corners) and the axis-aligned rectangle box along the
    two rectangles' edge normals (> 0: apart by at least that much along that axis)."""
    x0, x1, y0, y1 = box
    rect = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    hull = a[[0, 2, 3, 1]]  # heel-right, toe-right, toe-left, heel-left: the outline in order
    for k in range(4):
        e = hull[(k + 1) % 4] - hull[k]
        axes.append(np.array([e[1], -e[0]]) / np.hypot(*e))
    best = -math.inf
    for n in axes:
        pa, pb = a @ n, rect @ n
        best = max(best, pb.min() - pa.max(), pa.min() - pb.max())
    return best


def planned(obstacles, cmd: WalkCommand | None = None, **kw) -> StepPlanner:
    sp = StepPlanner(cmd or walk_command_from_spec(load_scenario("exp1").walk), **kw)
    sp.set_obstacles(obstacles)
    return sp


def footholds(sp: StepPlanner):
    return [(s.swing, s.swing_to) for s in sp.sequence.steps if s.swing]


def entries(sp: StepPlanner) -> list[dict]:
    res = sp.ssta_result()
    return [e for i in sorted(res.entries) for e in res.entries[i]]


# -- boxes -----------------------------------------------------------------------------------------
def test_box_extents_by_hand():
    b = obstacle_box("box", EXP1["box"])
    assert (b.x0, b.x1, b.y0, b.y1, b.z0, b.z1) == pytest.approx(EXP1_BOX, abs=1e-12)
    b = obstacle_box("triangle", EXP2["triangle"])
    assert (b.x0, b.x1, b.y0, b.y1, b.z0, b.z1) == pytest.approx(EXP2_BOX, abs=1e-12)
    # a sphere at (1, 1) in a frame at the origin turned by 45 deg: x = sqrt(2) +- r, y = +- r
    ext = ssv_extent([SSV("point", np.array([[1.0, 1.0, 0.3]]), 0.1)], 0.0, 0.0, math.pi / 4)
    assert ext == pytest.approx(
        (math.sqrt(2) - 0.1, math.sqrt(2) + 0.1, -0.1, 0.1, 0.2, 0.4), abs=1e-12
    )
    # a segment along y seen from a frame at (1, 0) heading +y: it lies along the frame's x axis
    ext = ssv_extent(
        [SSV("line", np.array([[1.0, 0.5, 0.0], [1.0, 0.9, 0.0]]), 0.02)], 1.0, 0.0, math.pi / 2
    )
    assert ext == pytest.approx((0.48, 0.92, -0.02, 0.02, -0.02, 0.02), abs=1e-12)


def test_vectorized_boxes_equal_the_single_ones():
    rng = np.random.default_rng(3)
    obs = {
        f"o{k}": [
            SSV("line", rng.uniform(-1, 1, (2, 3)), 0.05),
            SSV("point", rng.uniform(-1, 1, (1, 3)), 0.1),
        ]
        for k in range(7)
    }
    s = ObstacleSet(obs)
    ox, oy, psi = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7), rng.uniform(-3, 3, 7)
    b = s.boxes(ox, oy, psi)
    for k, oid in enumerate(s.ids):
        x0, x1, y0, y1, z0, z1 = ssv_extent(obs[oid], ox[k], oy[k], psi[k])
        assert b[k] == pytest.approx([x0, x1, y0, y1, max(z0, 0.0), z1], abs=1e-12)


def test_bad_obstacle_input_names_what_is_wrong():
    sp = StepPlanner(WalkCommand(4, 0.3))
    with pytest.raises(ObstacleInputError, match="obstacle 'b' ssv\\[1\\]: must be an SSV"):
        sp.set_obstacles({"b": [EXP1["box"][0], (1, 2, 3)]})
    with pytest.raises(ObstacleInputError, match="obstacle 'c': has no SSVs"):
        sp.set_obstacles({"c": []})
    with pytest.raises(ObstacleInputError, match="ids must be non-empty strings"):
        sp.set_obstacles({"": EXP1["box"]})
    with pytest.raises(ObstacleInputError, match="must be a mapping"):
        sp.set_obstacles([EXP1["box"]])
    with pytest.raises(ValueError, match="SSTALimits.clearance"):
        SSTALimits(clearance=-0.1)


# -- no obstacle in the path -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "cmd", [WalkCommand(8, 0.3), WalkCommand(6, 0.25, turn=0.2), WalkCommand(5, 0.2, sideways=0.05)]
)
def test_without_obstacles_in_the_path_the_walk_is_the_commanded_one(cmd):
    nominal = plan_landings(cmd, default_initial_feet())
    far = {
        "far": [SSV("point", np.array([[0.0, 5.0, 0.2]]), 0.2)],
        "high": [SSV("point", np.array([[0.6, 0.0, 1.6]]), 0.1)],
    }
    for obstacles in ({}, far):
        got = [land for land in planned(obstacles, cmd).ssta_result().landings]
        assert [(g.side, g.foothold) for g in got] == [(n.side, n.foothold) for n in nominal]
        assert entries(planned(obstacles, cmd)) == []


# -- the paper's experiments -----------------------------------------------------------------------
def check_clear_of(sp: StepPlanner, box: tuple[float, ...], margin: float) -> None:
    x0, x1, y0, y1 = box[:4]
    for side, f in footholds(sp):
        gap = separation(sole_corners(f.x, f.y, f.yaw), (x0, x1, y0, y1))
        assert gap >= margin - 1e-9, (
            f"{side} foothold at ({f.x:.3f}, {f.y:.3f}) is {gap:.4f} m from the box"
        )


def check_step_lengths(sp: StepPlanner, cmd: WalkCommand) -> None:
    """Each landing ahead of the stance foot by at least 0 and at most the longest step (0.6 m), and
    steps that are not crossings no longer than the commanded step."""
    crossing_steps = set(sp.ssta_result().crossings) | {e["step"] for e in entries(sp)}
    for s in sp.sequence.steps:
        if not s.swing:
            continue
        st, new = s.stance_foot, s.swing_to
        ahead = math.cos(st.yaw) * (new.x - st.x) + math.sin(st.yaw) * (new.y - st.y)
        assert -1e-9 <= ahead <= min(LIM.longest_step, 0.6) + 1e-9, (s.index, ahead)
        if s.index not in crossing_steps:
            assert ahead <= cmd.step_length + 1e-9, (s.index, ahead)


def test_exp1_both_feet_right_over_left_sideways_and_footholds_outside_the_inflated_box():
    cmd = walk_command_from_spec(load_scenario("exp1").walk)
    sp = planned(EXP1, cmd)
    es = entries(sp)
    assert {e["decision"] for e in es} == {"both_feet"}
    over = [e for e in es if e["right"] == "over"]
    side = [e for e in es if e["left"] == "sideways"]
    assert len(over) == 1 and len(side) == 1
    # over: the sole raised to the box's top plus the clearance (the real box is 0.161 m, its SSV
    # 0.17 m)
    assert over[0]["dz_m"] == pytest.approx(0.17 + LIM.clearance, abs=1e-9)
    assert abs(over[0]["dz_m"] - (0.161 + LIM.clearance)) <= 0.02
    # sideways: the left sole's inner edge (0.11 - 0.065) moved past the box's side (0.165) plus the
    # swing margin
    assert side[0]["dy_m"] == pytest.approx(0.165 + LIM.swing_margin - (0.11 - 0.065), abs=1e-9)
    check_clear_of(sp, EXP1_BOX, LIM.foothold_margin)
    check_step_lengths(sp, cmd)
    # the walk still ends at the commanded distance with the feet side by side
    last = sp.sequence.steps[-1].feet_end
    assert (last["r"].x, last["l"].x) == pytest.approx((2.4, 2.4), abs=1e-9)


def test_exp1_stops_before_the_box_and_lands_behind_it_within_the_margins():
    sp = planned(EXP1)
    xs = sorted({round(f.x, 9) for _, f in footholds(sp)})
    before = [x for x in xs if x + TOE <= EXP1_BOX[0]]
    behind = [x for x in xs if x + HEEL >= EXP1_BOX[1]]
    assert len(before) + len(behind) == len(xs)  # no foothold beside or on the box
    assert max(before) + TOE == pytest.approx(EXP1_BOX[0] - LIM.foothold_margin, abs=0.01)
    assert min(behind) + HEEL == pytest.approx(EXP1_BOX[1] + LIM.foothold_margin, abs=0.01)
    # both feet stand side by side at the last foothold before the box ("the robot stops before it")
    seq = sp.sequence
    cross = min(sp.ssta_result().crossings)
    feet = seq.steps[cross].feet_start
    assert (
        feet["r"].x
        == pytest.approx(feet["l"].x, abs=1e-12)
        == pytest.approx(max(before), abs=1e-12)
    )


def test_exp2_both_feet_sideways_outward_and_footholds_outside():
    cmd = walk_command_from_spec(load_scenario("exp2").walk)
    sp = planned(EXP2, cmd)
    es = entries(sp)
    assert {e["decision"] for e in es} == {"both_feet"}
    left = [e for e in es if e["left"] != "none"]
    right = [e for e in es if e["right"] != "none"]
    assert [e["left"] for e in left] == ["sideways"] and [e["right"] for e in right] == ["sideways"]
    # outward: the left foot to the left, the right foot to the right, past the triangle's +-0.11
    # plus the margin
    assert left[0]["dy_m"] == pytest.approx(0.11 + LIM.swing_margin - 0.045, abs=1e-9)
    assert right[0]["dy_m"] == pytest.approx(-(0.11 + LIM.swing_margin - 0.045), abs=1e-9)
    check_clear_of(sp, EXP2_BOX, LIM.foothold_margin)
    check_step_lengths(sp, cmd)


def test_the_scenario_files_give_the_same_decisions_as_the_hand_made_ssvs():
    from perception_stub.timeline import Timeline, sensed_ssvs

    for name, hand in (("exp1", EXP1), ("exp2", EXP2)):
        sc = load_scenario(name)
        a = entries(
            planned(
                sensed_ssvs(Timeline.from_scenario(sc).snapshot(0.0)),
                walk_command_from_spec(sc.walk),
            )
        )
        b = entries(planned(hand, walk_command_from_spec(sc.walk)))
        assert a == b


# -- beside, too_large, clusters, turning ----------------------------------------------------------
def test_an_obstacle_in_one_lane_only_is_passed_with_the_other_foot_beside_it():
    cmd = WalkCommand(8, 0.3)
    box = (
        1.00,
        1.12,
        -0.20,
        -0.08,
        0.0,
        0.10,
    )  # under the right foot only (right lane -0.175..-0.045)
    obs = {"brick": box_ssv(1.06, -0.14, 0.12, 0.12, 0.10)}
    sp = planned(obs, cmd)
    es = entries(sp)
    assert {e["decision"] for e in es} == {"beside"}
    assert any(e["right"] in ("over", "sideways") for e in es)
    assert all(e["left"] == "none" for e in es)
    check_clear_of(sp, box, LIM.foothold_margin)
    # some left foothold stands beside the box: its sole overlaps the box's x range
    lefts = [f for s, f in footholds(sp) if s == "l"]
    assert any(f.x + HEEL < box[1] and f.x + TOE > box[0] for f in lefts)
    check_step_lengths(sp, cmd)


def test_a_wall_too_high_and_too_wide_makes_the_robot_stop_in_front_of_it():
    cmd = WalkCommand(8, 0.3)
    wall = (1.00, 1.10, -0.60, 0.60, 0.0, 0.60)
    sp = planned({"wall": box_ssv(1.05, 0.0, 0.10, 1.20, 0.60)}, cmd)
    es = entries(sp)
    assert [e["decision"] for e in es] == ["too_large"]
    assert "highest step" in es[0]["reason"] and "sideways" in es[0]["reason"]
    for _, f in footholds(sp):
        assert f.x + TOE <= wall[0] - LIM.foothold_margin + 1e-9
    seq = sp.sequence
    assert seq.steps[-1].kind == "stand"
    end = seq.steps[-1].feet_end
    assert end["r"].x == pytest.approx(end["l"].x, abs=1e-12)  # standing side by side
    assert end["r"].x + TOE == pytest.approx(
        wall[0] - LIM.foothold_margin, abs=1e-9
    )  # right at the margin


def test_a_low_but_deep_obstacle_is_too_large_when_no_step_spans_it():
    sp = planned({"slab": box_ssv(1.3, 0.0, 0.45, 1.2, 0.05)}, WalkCommand(8, 0.3))
    es = entries(sp)
    assert [e["decision"] for e in es] == ["too_large"]
    assert "too deep" in es[0]["reason"]
    # crossing it would need a step of depth + sole + 2 margins
    need = 0.45 + (TOE - HEEL) + 2 * LIM.foothold_margin
    assert f"{need:.3f}" in es[0]["reason"]


def test_obstacles_too_close_for_a_foothold_between_them_are_crossed_as_one():
    # 6 cm between them: no sole (0.285 m plus two margins) fits there
    a, b = box_ssv(1.10, 0.0, 0.06, 0.5, 0.08), box_ssv(1.22, 0.0, 0.06, 0.5, 0.08)
    sp = planned({"a": a, "b": b}, WalkCommand(8, 0.3))
    es = entries(sp)
    assert {e["obstacle"] for e in es} == {"a+b"} and {e["decision"] for e in es} == {"both_feet"}
    for box in ((1.07, 1.13, -0.25, 0.25), (1.19, 1.25, -0.25, 0.25)):
        check_clear_of(sp, box, LIM.foothold_margin)


def test_obstacles_in_sequence_are_each_crossed():
    obs = {"a": box_ssv(0.9, 0.0, 0.06, 0.5, 0.08), "b": box_ssv(2.0, 0.0, 0.06, 0.5, 0.08)}
    sp = planned(obs, WalkCommand(10, 0.3))
    es = entries(sp)
    assert [e["obstacle"] for e in es] == ["a", "a", "b", "b"]
    for box in ((0.87, 0.93, -0.25, 0.25), (1.97, 2.03, -0.25, 0.25)):
        check_clear_of(sp, box, LIM.foothold_margin)


def test_a_deep_box_just_beyond_a_foothold_is_crossed_within_the_longest_step():
    """Two slabs across the path, the gap between them one sole and two foothold margins plus 4 mm:
    the feet stop behind the first one 4 mm short of the second one's front limit (less than
    SNAP_DISTANCE), and the second one needs a crossing step 1 mm short of the longest step.
    Crossing from where the feet stand would take a step of 0.603 m > 0.6 m; the feet must move up
    first."""
    m = LIM.foothold_margin
    depth = LIM.longest_step - 0.001 - (TOE - HEEL + 2 * m)
    x0 = 0.93 + (TOE - HEEL + 2 * m) + 0.004
    obs = {
        "a": box_ssv(0.90, 0.0, 0.06, 0.6, 0.06),
        "b": box_ssv(x0 + depth / 2, 0.0, depth, 0.6, 0.06),
    }
    cmd = WalkCommand(10, 0.3)
    sp = planned(obs, cmd)
    es = entries(sp)
    assert [e["obstacle"] for e in es] == ["a", "a", "b", "b"] and {e["decision"] for e in es} == {
        "both_feet"
    }
    check_step_lengths(sp, cmd)
    for box in ((0.87, 0.93, -0.3, 0.3), (x0, x0 + depth, -0.3, 0.3)):
        check_clear_of(sp, box, m)


def test_on_a_turning_walk_the_footholds_keep_clear_of_the_box():
    cmd = WalkCommand(10, 0.25, turn=0.12)
    ssta = SSTA(cmd, default_initial_feet())
    f = ssta.path.frame(4.0)  # put a box across the path where the walk will be after 4 steps
    c, s = math.cos(f[2]), math.sin(f[2])
    centre = (f[0] + 0.05 * c, f[1] + 0.05 * s)
    ssv = [
        SSV(
            "line",
            np.array(
                [
                    [centre[0] - 0.25 * s, centre[1] + 0.25 * c, 0.04],
                    [centre[0] + 0.25 * s, centre[1] - 0.25 * c, 0.04],
                ]
            ),
            0.04,
        )
    ]
    sp = planned({"bar": ssv}, cmd)
    es = entries(sp)
    assert {e["decision"] for e in es} == {"both_feet"}
    # check in the bar's own frame (its axis along the frame's y): the bar's footprint is a
    # rectangle there
    for side, fh in footholds(sp):
        dx, dy = fh.x - centre[0], fh.y - centre[1]
        local = sole_corners(c * dx + s * dy, -s * dx + c * dy, fh.yaw - f[2])
        gap = separation(local, (-0.04, 0.04, -0.29, 0.29))
        assert gap >= LIM.foothold_margin - 1e-6, (side, gap)


# -- the limits ------------------------------------------------------------------------------------
def test_longest_step_from_the_leg_geometry():
    # legs 0.44 + 0.44 with the knee 0.5 deg off straight; hips 1.0 - 0.068 - 0.10 above the ankles
    leg = math.sqrt(2 * 0.44**2 * (1 + math.cos(math.radians(0.5))))
    assert longest_step_for(1.0) == pytest.approx(
        2 * math.sqrt(leg**2 - 0.832**2) - 0.015, abs=1e-12
    )
    assert longest_step_for(0.95) > longest_step_for(1.0)  # a lower CoM reaches further
    assert longest_step_for(0.5) == 0.6  # never beyond the WalkCommand's longest step
    with pytest.raises(ValueError, match="cannot reach the floor"):
        longest_step_for(1.2)


@pytest.fixture(scope="module")
def ik():
    from dataclasses import replace

    from rt_core.model.ik import RMRC, TaskTargets
    from rt_core.model.posture import nominal_joints, standing_configuration
    from rt_core.model.robot_model import ACTUATED_JOINTS, RobotModel

    robot = RobotModel.load()
    q0 = standing_configuration(robot, 1.0, 0.22)
    legs = np.array(
        [
            n.startswith(("r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "pelvis"))
            for n in ACTUATED_JOINTS
        ]
    )

    def solve(com, r, l):
        """Converged RMRC: (largest task error, smallest leg-joint distance to a limit in deg)."""
        solver = RMRC(
            robot, replace(CONFIG.controller.ik, gain=250.0, damping=1e-4, max_joint_rate=1e3)
        )
        solver.set_nominal_posture(nominal_joints())
        solver.q = q0.copy()
        eye, zero = np.eye(3), np.zeros(3)
        ref = TaskTargets(
            np.array(com),
            zero,
            eye,
            zero,
            {"r": np.array(r), "l": np.array(l)},
            {"r": eye, "l": eye},
            {"r": zero, "l": zero},
            {"r": zero, "l": zero},
        )
        for _ in range(1000):
            solver.step(ref)
        qj = solver.q[7:][legs]
        margin = np.minimum(qj - robot.joint_lower[legs], robot.joint_upper[legs] - qj)
        return float(np.max(np.abs(solver.last_error))), float(np.degrees(margin.min()))

    return solve


def test_the_limits_are_reachable_with_the_joint_reserve_and_beyond_them_not(ik):
    # the default limits, which are for a CoM 1.0 m high (the CoM height of the IK targets below)
    lim = SSTALimits()
    # the longest step in double support, CoM over the feet's midpoint
    L = lim.longest_step
    err, margin = ik([L / 2, 0.0, 1.0], [0.0, -0.11, 0.0], [L, 0.11, 0.0])
    assert err < 1e-6 and margin >= 5.0
    err, margin = ik([0.3, 0.0, 1.0], [0.0, -0.11, 0.0], [0.6, 0.11, 0.0])
    assert margin < 5.0  # 0.6 m: the knee comes within the controller's reserve of stretched
    # the sole at the highest step, 0.3 and 0.55 m ahead of the stance foot
    for x in (0.3, 0.55):
        err, margin = ik([0.1, -0.07, 1.0], [0.0, -0.11, 0.0], [x, 0.11, lim.highest_step])
        assert err < 1e-6 and margin >= 5.0
    # the largest sideways shift at mid-swing (the ankle's adduction is what limits it)
    err, margin = ik([0.05, -0.07, 1.0], [0.0, -0.11, 0.0], [0.3, 0.11 + lim.max_sideways, 0.05])
    assert err < 1e-6 and margin >= 5.0
    err, margin = ik(
        [0.05, -0.07, 1.0], [0.0, -0.11, 0.0], [0.0, 0.11 + lim.max_sideways + 0.06, 0.05]
    )
    assert margin < 5.0


# -- walks the SSTA does not adapt (no forward progress) -------------------------------------------
NOT_FORWARD = [
    WalkCommand(6, 0.0, sideways=0.1),
    WalkCommand(6, 0.0, turn=0.2),
    WalkCommand(6, -0.1),
    WalkCommand(4, 0.0),
]


def _walk_with_obstacles_from(cmd: WalkCommand, obstacles, at: int) -> StepPlanner:
    """Every plan of the walk as the group asks for them, the obstacles set before plan ``at``."""
    sp = StepPlanner(cmd)
    i, state = 0, None
    while i < sp.n_plans:  # n_plans shrinks when the walk is stopped
        if i == at:
            sp.set_obstacles(obstacles)
        state = CoMState.of_plan_end(sp.plan(i, state).plan)
        i += 1
    return sp


@pytest.mark.parametrize("cmd", NOT_FORWARD)
def test_a_walk_without_forward_progress_is_planned_with_obstacles_far_away(cmd):
    """It used to divide by its step length of 0 (sideways, turning on the spot) when built."""
    nominal = plan_landings(cmd, default_initial_feet())
    far = {"far": [SSV("point", np.array([[3.0, 5.0, 0.2]]), 0.2)]}
    for at in (0, 2):
        sp = _walk_with_obstacles_from(cmd, far, at)
        assert [(s.swing, s.swing_to) for s in sp.sequence.steps if s.swing] == [
            (n.side, n.foothold) for n in nominal
        ]
        assert entries(sp) == []


@pytest.mark.parametrize("at", [0, 2])
def test_a_sideways_walk_toward_a_box_stops_before_the_step_into_its_margin(at):
    cmd = WalkCommand(6, 0.0, sideways=0.1)  # to the left, 0.1 m per step
    box = (
        -0.1,
        0.1,
        0.52,
        0.62,
    )  # a 0.2 x 0.1 m box 0.15 m high, beyond the left foot's third step
    obstacles = {"crate": box_ssv(0.0, 0.57, 0.2, 0.1, 0.15)}
    sp = _walk_with_obstacles_from(cmd, obstacles, at)
    steps = [(side, f) for side, f in footholds(sp)]
    nominal = plan_landings(cmd, default_initial_feet())
    # the nominal walk would put the left foot into the box's margin at its third step (index 4)
    assert (
        separation(sole_corners(nominal[4].foothold.x, nominal[4].foothold.y, 0.0), box)
        < LIM.foothold_margin
    )
    assert len(steps) < len(nominal)
    for side, f in steps:  # no planned sole comes within the margin (independent geometry)
        assert separation(sole_corners(f.x, f.y, f.yaw), box) >= LIM.foothold_margin - 1e-9, (
            side,
            f,
        )
    e = entries(sp)
    assert len(e) == 1 and e[0]["decision"] == "too_large" and e[0]["obstacle"] == "crate"
    assert "forward walks only" in e[0]["reason"]
    # it walked up to there: the steps before the stop are the commanded ones
    assert [f for _, f in steps[:-1]] == [n.foothold for n in nominal[: len(steps) - 1]]
