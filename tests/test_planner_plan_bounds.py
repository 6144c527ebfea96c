"""StepPlan.from_msg bounds what a plan may carry
(rt_core/walking/step_plan.py, the MAX_* constants).

Found by ``lola fuzz``: a plan whose CoM knots held 1e308 decoded and then sampled to an infinite
velocity and acceleration, and a swing knot at 1e308 s or com.dt = 1e308 overflowed inside the
decoder. Each is now a MessageError "out_of_range" naming the field, on the bus too.
"""

from __future__ import annotations

import copy
import math

import msgpack
import numpy as np
import pytest

from planner.service import StepPlanner
from rt_core import messages as msgs
from rt_core.walking.step_plan import StepPlan
from rt_core.walking.step_sequence import WalkCommand


@pytest.fixture(scope="module")
def msg() -> dict:
    sp = StepPlanner(WalkCommand(3, 0.3))
    sp.plan(0)
    return sp.plan(1).plan.to_msg()


def rejected(m: dict) -> msgs.MessageError:
    with pytest.raises(msgs.MessageError) as err:
        StepPlan.from_msg(m)
    return err.value


def edited(m: dict, path: tuple, value) -> dict:
    out = copy.deepcopy(m)
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


@pytest.mark.parametrize(
    "path,value,field",
    [
        (("com", "x", 10, 0), 1e308, "com.x[10][0]"),
        (("com", "y", 3, 1), -1e308, "com.y[3][1]"),
        (("com", "x", 5, 1), 50.0, "com.x[5][1]"),  # 50 m/s
        (("com", "y", 5, 2), 1e3, "com.y[5][2]"),  # 1000 m/s^2
        (("com", "dt"), 1e308, "com.dt"),
        (("com", "dt"), 1e-9, "com.dt"),
        (("com", "z"), 0.0, "com.z"),
        (("com", "t0"), 1e308, "com.t0"),
        (("swing_traj", "x", "t", 1), 1e308, "swing_traj.x.t[1]"),
        (("swing_traj", "z", "coef", 0, 3), 1e300, "swing_traj.z.coef[0][3]"),
        (("feet_start", "left", 0), 1e5, "feet_start.left[0]"),
        (("zmp_ref", "to", 1), -2e4, "zmp_ref.to[1]"),
        (("t_end",), 1e12, "t_end"),
        (("step_height",), -0.1, "step_height"),
    ],
)
def test_values_beyond_what_a_plan_carries_are_out_of_range(msg, path, value, field):
    err = rejected(edited(msg, path, value))
    assert err.reason == "out_of_range" and err.detail.startswith(field), err


def test_swing_knots_closer_than_a_tenth_of_a_millisecond_are_refused(msg):
    t = list(msg["swing_traj"]["y"]["t"])
    bad = edited(
        msg,
        ("swing_traj", "y", "t"),
        [t[0], t[0] + 1e-6] + t[2:] if len(t) > 2 else [t[0], t[0] + 1e-6],
    )
    err = rejected(bad)
    assert err.reason == "out_of_range" and "swing_traj.y.t[1]" in err.detail


def test_on_the_bus_the_reason_is_out_of_range_and_good_plans_still_decode(msg):
    payload = msgpack.packb(edited(msg, ("com", "x", 10, 0), 1e308))
    with pytest.raises(msgs.MessageError) as err:
        msgs.decode(payload, msgs.KEY_PLAN_STEP)
    assert err.value.reason == "out_of_range"
    plan = msgs.decode(msgpack.packb(msg), msgs.KEY_PLAN_STEP)
    for t in np.linspace(plan.t_start, plan.t_end, 50):
        ref = plan.sample(float(t))
        assert all(
            math.isfinite(v)
            for v in (*ref.com_pos, *ref.com_vel, *ref.com_acc, *ref.r_foot, *ref.l_foot)
        )
