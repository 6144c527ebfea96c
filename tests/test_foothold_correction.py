"""Foot placement (rt_core.foothold_correction) on a stand-in plan: the yaw-corrected landing and the
early-contact hold, each checked against the map from IK to real coordinates written out here."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from rt_core.foothold_correction import FootholdCorrection
from rt_core.ik import TaskTargets
from rt_core.reference import ReferenceSample

T_LIFT, T_TD = 0.2, 1.0
STANCE_W = np.array([0.0, 0.11, 0.0])  # the left foot stands, the right swings to F_W
F_W = np.array([0.30, -0.11, 0.0])


def plan():
    return SimpleNamespace(index=1, swing="r", stance="l", t_start=0.0, t_liftoff=T_LIFT, t_touchdown=T_TD, t_end=T_TD,
                           feet_start={"l": (*STANCE_W, 0.0, 0.0, 0.0), "r": (0.0, -0.11, 0.0, 0.0, 0.0, 0.0)},
                           feet_end={"l": (*STANCE_W, 0.0, 0.0, 0.0), "r": (*F_W, 0.0, 0.0, 0.0)})


def sample(t: float, z_swing: float = 0.0) -> ReferenceSample:
    """The plan's reference at t: the swing foot on a straight line to F_W at height z_swing."""
    u = min(max((t - T_LIFT) / (T_TD - T_LIFT), 0.0), 1.0)
    r = np.array([0.0, -0.11, 0.0]) + u * (F_W - np.array([0.0, -0.11, 0.0]))
    r[2] = z_swing
    tg = TaskTargets(com=np.array([0.1, 0.0, 0.9]), com_vel=np.zeros(3), torso_rot=np.eye(3), torso_omega=np.zeros(3),
                     foot_pos={"r": r, "l": STANCE_W.copy()}, foot_rot={"r": np.eye(3), "l": np.eye(3)},
                     foot_vel={"r": np.array([0.3, 0.0, -0.2]), "l": np.zeros(3)},
                     foot_omega={"r": np.zeros(3), "l": np.zeros(3)})
    return ReferenceSample(tg, np.zeros(2), "l", 1, "r")


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))


def test_a_turned_stance_foot_turns_the_swing_foots_landing_so_the_real_foot_lands_on_the_foothold():
    """The real robot is the IK's turned by d about the stance sole and shifted (S_est); the IK
    landing, mapped so, is the planned foothold, in position and yaw."""
    d = 0.02
    s_est = STANCE_W + np.array([-0.004, 0.002, 0.0])  # where the stance sole really stands
    fc = FootholdCorrection(early_contact=False, yaw=True)  # the yaw part is off by default (its docstring)
    p = plan()
    est_pos = {"l": s_est, "r": np.zeros(3)}
    est_rot = {"l": rz(d), "r": np.eye(3)}
    out = fc.apply(T_TD - 1e-9, sample(T_TD - 1e-9), p, est_pos, est_rot)
    f_ik = out.targets.foot_pos["r"]
    s_ik = out.targets.foot_pos["l"]  # the IK's stance foot (offset 0 here)
    real = s_est + rz(d) @ (f_ik - s_ik)
    assert np.allclose(real[:2], F_W[:2], atol=1e-6)
    yaw_ik = math.atan2(out.targets.foot_rot["r"][1, 0], out.targets.foot_rot["r"][0, 0])
    assert math.isclose(yaw_ik + d, 0.0, abs_tol=1e-9)


def test_without_yaw_error_the_offset_is_the_stance_feet_difference():
    fc = FootholdCorrection(early_contact=False)
    s_est = STANCE_W + np.array([0.003, -0.001, 0.0])
    out = fc.apply(T_TD - 1e-9, sample(T_TD - 1e-9), plan(), {"l": s_est, "r": np.zeros(3)},
                   {"l": np.eye(3), "r": np.eye(3)})
    assert np.allclose(out.targets.foot_pos["r"][:2] - F_W[:2], (STANCE_W - s_est)[:2], atol=1e-6)


def test_an_early_contact_holds_the_swing_foot_where_its_reference_was():
    fc = FootholdCorrection()
    p = plan()
    est = ({"l": STANCE_W, "r": np.zeros(3)}, {"l": np.eye(3), "r": np.eye(3)})
    fc.apply(T_LIFT, sample(T_LIFT, 0.05), p, *est, contact={"r": False, "l": True})
    t_c = 0.9
    at_contact = fc.apply(t_c, sample(t_c, 0.004), p, *est, contact={"r": True, "l": True}).targets.foot_pos["r"].copy()
    for t in (0.93, 0.97, T_TD - 1e-6):
        later = fc.apply(t, sample(t, 0.004 * (T_TD - t) / (T_TD - t_c)), p, *est, contact={"r": True, "l": True})
        assert np.allclose(later.targets.foot_pos["r"], at_contact, atol=1e-9)
        assert np.allclose(later.targets.foot_vel["r"], 0.0)


def test_a_contact_in_the_first_half_of_the_swing_is_not_a_touchdown():
    fc = FootholdCorrection()
    p = plan()
    est = ({"l": STANCE_W, "r": np.zeros(3)}, {"l": np.eye(3), "r": np.eye(3)})
    a = fc.apply(0.3, sample(0.3, 0.02), p, *est, contact={"r": True, "l": True}).targets.foot_pos["r"].copy()
    b = fc.apply(0.5, sample(0.5, 0.05), p, *est, contact={"r": False, "l": True}).targets.foot_pos["r"]
    assert b[2] - a[2] > 0.02  # the reference kept rising
