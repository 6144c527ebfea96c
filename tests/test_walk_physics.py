"""Walking in MuJoCo physics through the whole controller, judged by the simulator's truth."""

import dataclasses

import numpy as np
import pytest

from deploy.lockstep import LockstepRun, RunOptions
from deploy.report.build import build_report
from rt_core.model.robot_model import RobotModel
from rt_core.world.scenario import PlantSpec, load_scenario


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


def _scenario(**walk):
    """The flat walk with ``walk``'s changes, on the ideal plant: these tests measure the
    controller's mechanisms to the millimetre, which the realistic plant's noise would hide."""
    s = load_scenario("flat")
    return dataclasses.replace(
        s, walk=dataclasses.replace(s.walk, **walk), plant=PlantSpec("ideal", 0)
    )


def test_short_walk_does_not_fall_and_lands_on_its_footholds(robot, tmp_path):
    rec = tmp_path / "walk.mcap"
    run = LockstepRun(RunOptions(_scenario(steps=4), record=rec, stand_after=1.0), robot)
    summary = run.run()
    assert not summary.fell
    report = build_report(rec)
    w = report["walking"]
    assert w["steps_planned"] == 5  # 4 steps and the closing step
    assert w["steps_completed"] == 5
    assert w["touchdown_error_m"]["max"] < 0.02
    assert report["collisions"]["self_contacts"] == 0
    assert report["success"]
    # the true touchdowns, straight from the simulator, against the planned footholds
    steps = [s for s in run.planner.pattern.sequence.steps if s.swing is not None]
    for s in steps:
        td = summary.touchdown_of(s)
        assert abs(td.t_contact - s.t_touchdown) < 0.1
        assert np.hypot(td.position[0] - s.swing_to.x, td.position[1] - s.swing_to.y) < 0.02
    assert run.host.truth.min_torso_height > 0.8 * run.q0[2]


def test_turning_walk_in_physics(robot):
    run = LockstepRun(
        RunOptions(_scenario(steps=3, turn_per_step_deg=10.0), stand_after=0.5), robot
    )
    summary = run.run()
    assert not summary.fell
    yaws = [td.yaw for td in summary.touchdowns]
    assert max(yaws) == pytest.approx(np.radians(30.0), abs=0.03)


def test_lockstep_is_deterministic(robot):
    def trajectory():
        run = LockstepRun(RunOptions(_scenario(steps=1), duration=1.4), robot)
        run.run()
        return run.host.sim.data.qpos.copy(), run.host.sim.data.qvel.copy()

    (q1, v1), (q2, v2) = trajectory(), trajectory()
    assert np.array_equal(q1, q2) and np.array_equal(v1, v2)


def _four_step_landings(robot, turned: float = 0.0) -> list:
    """(planned step, the simulator's touchdown) of each swing of a 4-step walk with the servo
    feed-forward on, the robot first turned by ``turned`` rad against the IK (``_turned_start``);
    asserts it did not fall and made its 5 swings."""
    run = LockstepRun(RunOptions(_scenario(steps=4), stand_after=0.5), robot)
    ff = run.controller.servo_ff
    ff.params = dataclasses.replace(ff.params, enabled=True)
    if turned:
        _turned_start(run, turned)
    summary = run.run()
    assert not summary.fell
    steps = [s for s in run.planner.pattern.sequence.steps if s.swing is not None]
    assert len(steps) == 5
    return [(s, summary.touchdown_of(s)) for s in steps]


def test_servo_feed_forward_lands_feet_on_their_footholds_within_2_5_mm(robot):
    """The servos' deflection under load is fed forward (``rt_core.controller.servo_ff``): without
    it the stance hip's adduction servo sagged and every foot of this walk landed 2.8-3.5 mm inside
    its foothold (3.0-3.6 mm error); with it the errors are 1.3-1.8 mm. Ground truth: the
    simulator's touchdowns against the planned footholds.
    (On by default; set here so the test says what it needs.)"""
    for s, td in _four_step_landings(robot):
        dx, dy = td.position[0] - s.swing_to.x, td.position[1] - s.swing_to.y
        assert abs(dy) < 0.002, f"step {s.index}: lateral landing error {dy * 1e3:.1f} mm"
        assert np.hypot(dx, dy) < 0.0025, (
            f"step {s.index}: landing error {np.hypot(dx, dy) * 1e3:.1f} mm"
        )


def _turned_start(run: LockstepRun, angle: float) -> None:
    """Turn the simulated robot by ``angle`` (rad) about its base's vertical axis before the walk,
    the controller's reference configuration not: the real walk's yaw against the IK's, as the
    stance feet's yaw creep builds it up step after step on a turning walk."""
    import mujoco

    d = run.host.sim.data
    out = np.empty(4)
    mujoco.mju_mulQuat(
        out, np.array((np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2))), d.qpos[3:7].copy()
    )
    d.qpos[3:7] = out
    mujoco.mj_forward(run.host.sim.model, d)


def test_feet_land_on_their_footholds_when_the_walk_is_turned_against_the_ik(robot):
    """The foothold correction closes the loop on the yaw too (docs/control.md, "Foot placement"):
    the robot starts turned by 30 mrad against the IK, and every step lands within 2.5 mm of its
    foothold and 4 mrad of its yaw (measured 0.7-1.9 mm and 2.7 mrad, the stance foot's creep
    during the step; with a translation-only correction 4.8-11.8 mm and 25-31 mrad)."""
    for s, td in _four_step_landings(robot, turned=0.03):
        err = np.hypot(td.position[0] - s.swing_to.x, td.position[1] - s.swing_to.y)
        assert err < 0.0025, f"step {s.index}: landing error {err * 1e3:.1f} mm"
        assert abs(td.yaw - s.swing_to.yaw) < 0.004, (
            f"step {s.index}: yaw error {(td.yaw - s.swing_to.yaw) * 1e3:.1f} mrad"
        )


def test_servo_feed_forward_torques_match_the_servos_on_turned_stance_feet(robot):
    """The feed-forward's torques (``ServoDeflectionFF.torques``: the sensor frame's LOCAL Jacobian
    and wrench, joint-space) against MuJoCo's actuator forces in single support on a turning walk,
    the stance foot turned 10-30 deg: a frame mixed up for turned feet would show here and not on a
    straight walk. Measured: rms errors 0.6-1.3 N m (hip adduction carrying about 50 N m); with
    the Jacobian taken world-aligned instead (the wrench staying in the sensor frame) 3.1-3.5 N m
    for the hip adductions."""
    from rt_core.model.robot_model import ACTUATED_JOINTS

    run = LockstepRun(
        RunOptions(_scenario(steps=3, turn_per_step_deg=10.0), stand_after=0.5), robot
    )
    ctrl, d = run.controller, run.host.sim.data
    act = run.host.sim.idx.actuators
    joints = [ACTUATED_JOINTS.index(f"{s}_{j}") for s in ("r", "l") for j in ("hip_add", "hip_rot")]
    pred, meas = [], []
    cycle = ctrl.cycle

    def recording(t, q, qd, ft, quat, gyro):
        cmd = cycle(t, q, qd, ft, quat, gyro)
        est = ctrl.last_estimate
        stance = [
            s for s in ("r", "l") if ft[s][2] > 300.0 and ft["l" if s == "r" else "r"][2] < 20.0
        ]
        if stance:
            R = est.sole_rot[stance[0]]
            if abs(np.arctan2(R[1, 0], R[0, 0])) > np.radians(8.0):
                pred.append(ctrl.servo_ff.torques(est.q, ft)[joints])
                meas.append(d.actuator_force[act][joints])
        return cmd

    ctrl.cycle = recording
    assert not run.run().fell
    pred, meas = np.array(pred), np.array(meas)
    assert len(pred) > 200
    rms = np.sqrt(np.mean((pred - meas) ** 2, axis=0))
    assert np.all(rms < 2.0), f"rms torque error (r/l hip_add, hip_rot) {rms.round(2)} N m"
    # the stance hip adduction carried load
    assert np.max(np.abs(meas[:, [0, 2]]).mean(axis=0)) > 15.0
