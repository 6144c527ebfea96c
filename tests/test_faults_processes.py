"""Fault injection with the real process group: kill -9 and a 200 ms SIGSTOP of each process.

Every test runs ``lola launch`` (realtime, a 4-step walk, tests/fault_group.py), aims its fault at
a phase of the walk (by the plans the group publishes), and then asserts from the recording what
the robot did: the simulator's truth (falls, touchdowns, the true base pose), the report, the
processes' status messages, and the launcher's exit status and message. What each process's
failure should lead to is docs/reliability.md, "Watchdogs and safe behaviour"; the tests are
listed there. No timing is asserted (the 2-core machine is shared).

Mid-swing of step 2 is t = 3.4 s (step 2: double support 2.8-3.0 s, swing 3.0-3.8 s).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

from fault_group import REALTIME_RERUNS, FaultRun, Outcome, trial
from params import CONFIG

from deploy.launch import loop_cpu
from rt_core.rt_loop import cpu_resume_latency

pytestmark = REALTIME_RERUNS

FULL = ("--duration", "7.5")  # the walk ends standing at 6.8 s
STEPS = 5  # 4 steps and the closing step


def _mid_swing(run: FaultRun, index: int = 2) -> float:
    p = run.plan(index)
    t = (p["t_liftoff"] + p["t_end"]) / 2
    run.until_time(t)
    return t


def _paused_mid_swing(role: str, seconds: float) -> Callable[[FaultRun], float]:
    """The fault: ``role``'s process SIGSTOPped for ``seconds`` mid-swing of step 2
    (returns its time)."""

    def fault(run: FaultRun) -> float:
        t = _mid_swing(run)
        run.pause(role, seconds)
        return t

    return fault


def _walked_it_all(out: Outcome) -> None:
    w = out.walking
    assert not out.fell(), out.report
    assert w["steps_completed"] + w["steps_unverified"] == STEPS, w
    assert out.standing_since() <= 7.0 and out.stands_still(7.0, 7.4), out.base(7.0, 7.4)


# ---- controller ----------------------------------------------------------------------------------


def test_controller_killed_mid_step_ends_the_group_naming_it_and_the_servos_hold(tmp_path):
    cpu = loop_cpu()
    idle_before = cpu_resume_latency(cpu) if cpu is not None else None
    idle_during = []

    def fault(run: FaultRun) -> float:
        t = _mid_swing(run)
        idle_during.append(cpu_resume_latency(cpu) if cpu is not None else None)
        run.kill("controller")
        return t

    out = trial(tmp_path, fault)
    if idle_before is not None and os.access(
        f"/sys/devices/system/cpu/cpu{cpu}/power/pm_qos_resume_latency_us", os.W_OK
    ):
        # the controller kept its CPU out of idle states; killed, it could not undo that: the
        # launcher did
        assert idle_during == ["n/a"] and cpu_resume_latency(cpu) == idle_before
    assert out.returncode != 0
    assert "process controller exited with signal SIGKILL" in out.err
    assert "servos held the last command" in out.err
    # the world ran on after the kill (so the recording shows what the robot did with its servos
    # holding)
    assert out.base(3.4 + 1.0, 99.0), "no truth after the kill"
    assert not out.fell(), "the robot fell with its servos holding"
    assert out.report["recording"]["complete"]


def test_whole_group_stalled_100ms_mid_step_walks_on(tmp_path):
    """Every process frozen at once for 100 ms in single support, as when the VM host takes both
    vCPUs (10-44 ms stalls were seen in realtime runs on this machine): the world's clock jumps
    with the wall clock when the simulator resumes, the loop skips the cycles in between, and the
    estimator differences over the gap, not one period. The robot walks on. (Measured once with
    the same fault: 200 ms walks on too, 300 ms falls.)"""
    stopped = []

    def fault(run: FaultRun) -> float:
        t = _mid_swing(run)
        stopped.append(run.pause_group(0.1))
        return t

    out = trial(tmp_path, fault, *FULL)
    assert stopped[0] >= 6  # launcher's children and the bridge
    _walked_it_all(out)
    assert out.returncode == 0, out.err


def test_controller_paused_200ms_mid_step_walks_on(tmp_path):
    """The controller frozen for 200 ms in single support: the simulator's servos play the last
    command's horizon (the plan's joint reference for the next 0.2 s, simhost.servo_command); the
    loop resumes 200 ms later on its time grid (the cycles in between are skipped, not caught
    up), its IK going on from where the horizon took the servos."""
    out = trial(tmp_path, _paused_mid_swing("controller", 0.2), *FULL)
    assert out.returncode == 0, out.err
    _walked_it_all(out)


def test_controller_paused_200ms_mid_step_falls_when_the_servos_hold_at_once(tmp_path):
    """The control for the test above: a stall with the servos stopped at once (commands without
    a horizon, controller.horizon = 0: the last rates ramp to zero in 4 ms) makes the robot fall.
    It stalls 350 ms: at 200 ms the robot no longer fell in every run (docs/reliability.md)."""
    no_horizon = ("--set", "controller.horizon=0")
    out = trial(tmp_path, _paused_mid_swing("controller", 0.35), *FULL, *no_horizon)
    assert out.returncode == 0, out.err  # no process failed: the launcher cannot see a fall
    assert out.fell()


# ---- planner -------------------------------------------------------------------------------------


def test_planner_killed_the_robot_finishes_its_step_and_stands_then_the_group_ends(tmp_path):
    def fault(run: FaultRun) -> float:
        # plan 3 is asked for at 3.8 s - CONFIG.controller.plan_lead = 3.5 s: nobody answers
        t = _mid_swing(run)
        run.kill("planner")
        return t

    out = trial(tmp_path, fault)
    assert out.returncode != 0
    assert "process planner exited with signal SIGKILL" in out.err
    assert "it stood still" in out.err  # the launcher waited for the stand before stopping
    assert not out.fell()
    assert out.walking["steps_completed"] == 3  # steps 0-2: the ones planned before the kill
    assert not out.touchdowns(after=3.8 + 0.1), (
        "a foot touched down after the step that was under way"
    )
    assert any("plan 3 missed its deadline" in d for d in out.details("controller"))
    t = out.standing_since()
    assert out.stands_still(t - 0.1, t + 0.3), out.base(t - 0.1, t + 0.3)  # the truth agrees


def _paused_across_request_3(seconds: float) -> Callable[[FaultRun], float]:
    """The fault: the planner SIGSTOPped for ``seconds`` from 50 ms before plan 3 is asked for
    (at step 2's end - CONFIG.controller.plan_lead), so that the request waits in the stopped
    planner."""

    def fault(run: FaultRun) -> float:
        t = run.plan(2)["t_end"] - CONFIG.controller.plan_lead - 0.05
        run.until_time(t)
        run.pause("planner", seconds)
        return t

    return fault


def test_planner_paused_200ms_across_a_request_the_plan_is_late_but_in_time_and_the_robot_walks_on(
    tmp_path,
):
    # plan 3 comes about 0.15 s after its request
    out = trial(tmp_path, _paused_across_request_3(0.2), *FULL)
    assert out.returncode == 0, out.err
    assert out.report["planner"]["late_plans"] >= 1  # over its 20 ms budget, counted
    assert not any("missed its deadline" in d for d in out.details("controller"))
    _walked_it_all(out)


def test_planner_paused_500ms_across_a_request_the_plan_misses_the_boundary_and_the_robot_stands(
    tmp_path,
):
    # plan 3 comes about 0.15 s after the boundary
    out = trial(tmp_path, _paused_across_request_3(0.5), *FULL)
    assert out.returncode == 0, out.err  # nothing died: a late plan is not a failure of the group
    assert not out.fell()
    assert out.walking["steps_completed"] == 3
    assert any("plan 3 missed its deadline" in d for d in out.details("controller"))
    assert not out.touchdowns(after=3.8 + 0.1)
    t = out.standing_since()
    # and stays: the late plan and later ones are ignored
    assert t < 6.0 and out.stands_still(t - 0.1, 7.4)


# ---- simulator host ------------------------------------------------------------------------------


def test_simhost_killed_ends_the_group_at_once_naming_it(tmp_path):
    def fault(run: FaultRun) -> float:
        t = _mid_swing(run)
        run.kill("simhost")
        return t

    t0 = time.monotonic()
    out = trial(tmp_path, fault)
    assert out.returncode != 0
    first = out.err.strip().splitlines()[0]
    assert first.startswith("lola launch: process simhost exited with signal SIGKILL"), out.err
    assert out.report["controller"]["cycles"] > 0 and out.report["recording"]["complete"]
    assert time.monotonic() - t0 < 60.0


def test_simhost_paused_200ms_mid_step_the_controller_holds_and_walks_on(tmp_path):
    out = trial(tmp_path, _paused_mid_swing("simhost", 0.2), *FULL)
    assert out.returncode == 0, out.err
    # the controller held: no telemetry (no control) while the state was stale
    cycles = [t for b in out.telemetry for t in b["t_cycle"] if 3.45 <= t <= 3.55]
    assert not cycles, "the controller kept computing on a stale state"
    # (the step under way may land some cm off its foothold: docs/reliability.md)
    _walked_it_all(out)


def test_simhost_stalled_beyond_the_watchdog_the_controller_gives_up_and_the_group_stops(tmp_path):
    # longer than STALE_FAIL (250 cycles, 0.5 s)
    out = trial(tmp_path, _paused_mid_swing("simhost", 1.0))
    assert out.returncode != 0
    assert (
        "process controller failed: no sensor state for "
        "250 cycles: the simulator host stalled or died" in out.err
    )
    failed = [m for m in out.status if m.get("process") == "controller" and m["state"] == "failed"]
    # the watchdog's 0.5 s, on the controller's clock
    assert failed and 3.4 + 0.4 < failed[0]["t"] < 3.4 + 1.0
    # what the robot then does (docs/reliability.md, a known limit): the world resumes with the
    # robot held in mid-step by its servos, and it falls about a second later
    assert out.fell()


# ---- perception ----------------------------------------------------------------------------------


def test_perception_killed_the_robot_stands_once_its_obstacles_are_too_old_then_the_group_ends(
    tmp_path,
):
    def fault(run: FaultRun) -> float:
        t = _mid_swing(run)
        run.kill("perception")
        return t

    out = trial(tmp_path, fault)
    assert out.returncode != 0
    assert (
        "process perception exited with signal SIGKILL" in out.err and "it stood still" in out.err
    )
    assert not out.fell()
    age = [d for d in out.details("controller") if d.startswith("obstacles ") and "old" in d]
    assert age, out.details("controller")
    # silent from 3.4 s, too old at 3.9 s, during step 3 (3.8-4.8 s): step 3 is finished, no step 4
    assert out.walking["steps_completed"] == 4
    assert not out.touchdowns(after=4.8 + 0.1)
    t = out.standing_since()
    assert out.stands_still(t - 0.1, t + 0.3), out.base(t - 0.1, t + 0.3)


def test_perception_silent_for_2s_the_robot_stands_and_stays_standing(tmp_path):
    out = trial(tmp_path, _paused_mid_swing("perception", 2.0), *FULL)
    assert out.returncode == 0, out.err
    assert not out.fell()
    assert out.walking["steps_completed"] == 4
    assert any(d.startswith("obstacles ") for d in out.details("controller"))
    t = out.standing_since()
    # perception is back from 5.4 s: the walk does not resume
    assert t < 6.8 and out.stands_still(t - 0.1, 7.4)


# ---- brief stalls that must not matter, and the recorder -----------------------------------------


def test_perception_and_recorder_paused_200ms_change_nothing(tmp_path):
    def fault(run: FaultRun) -> float:
        t = _mid_swing(run, 1)
        run.pause("perception", 0.2)
        _mid_swing(run, 2)
        run.pause("recorder", 0.2)
        return t

    out = trial(tmp_path, fault, *FULL)
    assert out.returncode == 0, out.err
    _walked_it_all(out)
    assert out.walking["steps_unverified"] == 0
    assert not any(d.startswith("obstacles ") for d in out.details("controller"))


def test_recorder_killed_is_replaced_and_the_robot_walks_on(tmp_path):
    def fault(run: FaultRun) -> float:
        t = _mid_swing(run)
        run.kill("recorder")
        return t

    out = trial(tmp_path, fault, *FULL)
    assert out.returncode != 0  # the recording is damaged: that is a failure, but not of control
    assert "process recorder exited with signal SIGKILL" in out.err
    assert "run.1.mcap" in out.err and "control was not affected" in out.err
    segs = out.report["recording"]["segments"]
    assert [s["path"].rsplit("/", 1)[-1] for s in segs] == ["run.mcap", "run.1.mcap"]
    assert segs[0]["complete"] is False and segs[1]["complete"] is True
    _walked_it_all(out)  # across both segments
    assert out.touchdowns(after=3.6), "no touchdown recorded in the new segment"
    # the launcher printed the report (of both segments) too: the run went on to its end
    assert '"steps_planned": 5' in out.run.out
    # each segment reads on its own
    from deploy.report.build import build_report

    second = build_report(out.run.record.with_name("run.1.mcap"))
    assert second["scenario"] == "short" and second["walking"]["steps_completed"] >= 1
