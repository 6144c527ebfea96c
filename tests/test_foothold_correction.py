"""Closed-loop foot placement (``rt_core.controller.foothold_correction``), synthetic step."""

from types import SimpleNamespace

import numpy as np
import pytest

from rt_core.controller.foothold_correction import FootholdCorrection
from rt_core.controller.reference import ReferenceSample
from rt_core.model.ik import TaskTargets, rpy_to_matrix


def _rz(a: float) -> np.ndarray:
    return rpy_to_matrix(np.array((0.0, 0.0, a)))


def _plan(stance_pose, swing_from, swing_to):
    """A left-stance step (right foot swinging) of a turning walk: poses (x, y, yaw), world."""
    six = lambda p: (p[0], p[1], 0.0, 0.0, 0.0, p[2])  # noqa: E731
    return SimpleNamespace(
        index=3,
        kind="walk",
        stance="l",
        swing="r",
        t_start=0.0,
        t_liftoff=0.2,
        t_touchdown=1.0,
        t_end=1.2,
        feet_start={"l": six(stance_pose), "r": six(swing_from)},
        feet_end={"l": six(stance_pose), "r": six(swing_to)},
    )


def _sample(plan, t: float) -> ReferenceSample:
    """The plan's ideal reference at t (the swing foot moved linearly: only its end matters)."""
    u = min(max((t - plan.t_liftoff) / (plan.t_touchdown - plan.t_liftoff), 0.0), 1.0)
    a, b = np.asarray(plan.feet_start["r"]), np.asarray(plan.feet_end["r"])
    r = a + u * (b - a)
    pos = {"l": np.array(plan.feet_start["l"][:3]), "r": r[:3].copy()}
    rot = {"l": _rz(plan.feet_start["l"][5]), "r": _rz(r[5])}
    z = np.zeros(3)
    tg = TaskTargets(
        com=np.array((0.0, 0.0, 0.97)),
        com_vel=z,
        torso_rot=np.eye(3),
        torso_omega=z,
        foot_pos=pos,
        foot_rot=rot,
        foot_vel={"r": z, "l": z},
        foot_omega={"r": z, "l": z},
    )
    return ReferenceSample(tg, np.zeros(2), "l", plan.index, "r", plan)


@pytest.mark.parametrize("delta", [0.0, 0.03, -0.05])
def test_swing_foot_lands_on_its_foothold_when_the_real_walk_is_turned_against_the_ik(delta):
    """The real robot is the IK's reference moved by a planar rigid motion (a yaw creep delta of
    the stance foot plus a slip). A translation-only correction missed by delta * |F_w - S_w|
    (0.28 m lever: 14 mm at 50 mrad, the soak's drift with the servo feed-forward on); mapped
    through the same motion, the corrected IK targets must land on the planned foothold, turned
    as planned."""
    stance, swing_from, swing_to = (1.0, 2.0, 0.7), (0.8, 1.9, 0.55), (1.1, 1.75, 0.87)
    plan = _plan(stance, swing_from, swing_to)
    S_ik = np.array(stance[:2])  # the IK's stance foot is where planned (no earlier offsets)
    slip = np.array((0.004, -0.003))

    def real(p):  # IK world -> real world: turned by delta about the stance foot, then slipped
        return S_ik + slip + _rz(delta)[:2, :2] @ (np.asarray(p[:2]) - S_ik)

    est_pos = {"l": np.r_[real(S_ik), 0.0], "r": np.zeros(3)}
    est_rot = {"l": _rz(stance[2] + delta), "r": np.eye(3)}
    fc = FootholdCorrection()
    for t in (0.0, 0.2, 0.6, 1.0):
        out = fc.apply(t, _sample(plan, t), plan, est_pos, est_rot)
    tg = out.targets
    landing = real(tg.foot_pos["r"])
    np.testing.assert_allclose(landing, swing_to[:2], atol=1e-9)
    yaw_ik = np.arctan2(tg.foot_rot["r"][1, 0], tg.foot_rot["r"][0, 0])
    assert yaw_ik + delta == pytest.approx(swing_to[2], abs=1e-9)
    # the stance foot's reference is untouched in this step (its offsets are those it landed with)
    np.testing.assert_allclose(tg.foot_pos["l"][:2], stance[:2], atol=1e-12)


def test_without_the_yaw_the_correction_is_the_translation_one():
    """stance_rot None: only o_new = o_s + (S_w - S_est), as before the yaw was corrected."""
    plan = _plan((1.0, 2.0, 0.7), (0.8, 1.9, 0.55), (1.1, 1.75, 0.87))
    est_pos = {"l": np.array((1.003, 1.998, 0.0)), "r": np.zeros(3)}
    fc = FootholdCorrection()
    for t in (0.0, 0.2, 1.0):
        out = fc.apply(t, _sample(plan, t), plan, est_pos)
    np.testing.assert_allclose(
        out.targets.foot_pos["r"][:2], np.array((1.1, 1.75)) + (-0.003, 0.002), atol=1e-12
    )
    assert fc.motion["r"].yaw == 0.0 and fc.motion["l"].yaw == 0.0


# -- the early-contact hold (fast swings) ----------------------------------------------------------
T_LIFT, T_TD = 0.2, 1.0
STANCE_W = np.array([0.0, 0.11, 0.0])  # the left foot stands, the right swings to F_W
F_W = np.array([0.30, -0.11, 0.0])


def _straight_plan():
    return SimpleNamespace(
        index=1,
        kind="walk",
        swing="r",
        stance="l",
        t_start=0.0,
        t_liftoff=T_LIFT,
        t_touchdown=T_TD,
        t_end=T_TD,
        feet_start={"l": (*STANCE_W, 0.0, 0.0, 0.0), "r": (0.0, -0.11, 0.0, 0.0, 0.0, 0.0)},
        feet_end={"l": (*STANCE_W, 0.0, 0.0, 0.0), "r": (*F_W, 0.0, 0.0, 0.0)},
    )


def _straight_sample(t: float, z_swing: float) -> ReferenceSample:
    """The plan's reference at t: the swing foot on a straight line to F_W at height z_swing."""
    u = min(max((t - T_LIFT) / (T_TD - T_LIFT), 0.0), 1.0)
    r = np.array([0.0, -0.11, 0.0]) + u * (F_W - np.array([0.0, -0.11, 0.0]))
    r[2] = z_swing
    tg = TaskTargets(
        com=np.array([0.1, 0.0, 0.9]),
        com_vel=np.zeros(3),
        torso_rot=np.eye(3),
        torso_omega=np.zeros(3),
        foot_pos={"r": r, "l": STANCE_W.copy()},
        foot_rot={"r": np.eye(3), "l": np.eye(3)},
        foot_vel={"r": np.array([0.3, 0.0, -0.2]), "l": np.zeros(3)},
        foot_omega={"r": np.zeros(3), "l": np.zeros(3)},
    )
    return ReferenceSample(tg, np.zeros(2), "l", 1, "r")


def test_an_early_contact_holds_the_swing_foot_where_its_reference_was_and_keeps_it_there():
    fc = FootholdCorrection()
    p = _straight_plan()
    est = ({"l": STANCE_W, "r": np.zeros(3)}, {"l": np.eye(3), "r": np.eye(3)})
    fc.apply(T_LIFT, _straight_sample(T_LIFT, 0.05), p, *est, contact={"r": False, "l": True})
    t_c = 0.9
    at_contact = (
        fc.apply(t_c, _straight_sample(t_c, 0.004), p, *est, contact={"r": True, "l": True})
        .targets.foot_pos["r"]
        .copy()
    )
    assert at_contact[0] < F_W[0] - 0.02  # it touched down before reaching its foothold
    for t in (0.93, 0.97, T_TD - 1e-6):
        later = fc.apply(
            t,
            _straight_sample(t, 0.004 * (T_TD - t) / (T_TD - t_c)),
            p,
            *est,
            contact={"r": True, "l": True},
        )
        assert np.allclose(later.targets.foot_pos["r"], at_contact, atol=1e-9)
        assert np.allclose(later.targets.foot_vel["r"], 0.0)
    # the next step (double support): the held foot stays where it was held, its height offset
    # decays
    nxt = SimpleNamespace(
        index=2,
        kind="walk",
        swing="l",
        stance="r",
        t_start=T_TD,
        t_liftoff=T_TD + 0.2,
        t_touchdown=T_TD + 1.0,
        t_end=T_TD + 1.0,
        feet_start={"l": (*STANCE_W, 0.0, 0.0, 0.0), "r": (*F_W, 0.0, 0.0, 0.0)},
        feet_end={"l": (0.6, 0.11, 0.0, 0.0, 0.0, 0.0), "r": (*F_W, 0.0, 0.0, 0.0)},
    )
    s1 = _straight_sample(T_TD, 0.0)
    s1.targets.foot_pos["r"] = F_W.copy()
    first = (
        fc.apply(T_TD + 0.002, s1, nxt, *est, contact={"r": True, "l": True})
        .targets.foot_pos["r"]
        .copy()
    )
    np.testing.assert_allclose(first[:2], at_contact[:2], atol=1e-9)
    assert 0.0 < first[2] <= at_contact[2] + 1e-9
    for k in range(2, 301):  # 0.6 s of 2 ms cycles: two time constants (t_leak_z 0.3 s)
        s2 = _straight_sample(T_TD, 0.0)
        s2.targets.foot_pos["r"] = F_W.copy()
        late = fc.apply(
            T_TD + 0.002 * k, s2, nxt, *est, contact={"r": True, "l": True}
        ).targets.foot_pos["r"]
    assert late[2] == pytest.approx(
        first[2] * np.exp(-(0.6 - 0.002) / fc.params.t_leak_z), rel=0.01
    )


def test_a_contact_in_the_first_half_of_the_swing_is_not_a_touchdown():
    fc = FootholdCorrection()
    p = _straight_plan()
    est = ({"l": STANCE_W, "r": np.zeros(3)}, {"l": np.eye(3), "r": np.eye(3)})
    a = (
        fc.apply(0.3, _straight_sample(0.3, 0.02), p, *est, contact={"r": True, "l": True})
        .targets.foot_pos["r"]
        .copy()
    )
    b = fc.apply(
        0.5, _straight_sample(0.5, 0.05), p, *est, contact={"r": False, "l": True}
    ).targets.foot_pos["r"]
    assert b[2] - a[2] > 0.02  # the reference kept rising


def test_a_slow_swing_is_not_held():
    fc = FootholdCorrection()
    p = _straight_plan()
    est = ({"l": STANCE_W, "r": np.zeros(3)}, {"l": np.eye(3), "r": np.eye(3)})
    fc.apply(
        T_LIFT,
        _straight_sample(T_LIFT, 0.05),
        p,
        *est,
        contact={"r": False, "l": True},
        descent=0.3,
    )
    a = (
        fc.apply(
            0.9, _straight_sample(0.9, 0.004), p, *est, contact={"r": True, "l": True}, descent=0.3
        )
        .targets.foot_pos["r"]
        .copy()
    )
    b = fc.apply(
        0.95, _straight_sample(0.95, 0.002), p, *est, contact={"r": True, "l": True}, descent=0.3
    ).targets.foot_pos["r"]
    assert b[0] - a[0] > 0.01  # it went on toward its foothold
