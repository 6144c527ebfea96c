"""Command loss: the servos play a silent controller's horizon of set points, then stop
(``simhost.servo_command``); the controller's horizon is the plan's joint reference
(``rt_core.controller.horizon``); a lockstep pause skips the controller's cycles
(``deploy.lockstep``); ``lola fault-campaign`` counts falls and landing errors per gap length
(``deploy.fault_campaign``). docs/reliability.md, "Command loss"."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.fault_campaign import _collect_plans, campaign, instants, landing_errors
from deploy.lockstep import LockstepRun, RunOptions
from rt_core.bus.layout import MODE_HOLD, MODE_POSITION
from rt_core.world.scenario import load_scenario
from simhost.servo_command import ServoCommandPlayer

DT = 0.002


def _player(stop: float = 0.004) -> ServoCommandPlayer:
    return ServoCommandPlayer(DT, stop)


def test_a_fresh_command_and_a_hold_pass_unchanged():
    q, qd = np.arange(24.0), np.ones(24)
    knots = q + 0.1 * np.arange(1, 4)[:, None]
    for stale in (0, 3):
        out = _player().targets(q, qd, MODE_HOLD, stale, knots, 0.01)
        assert out[0] is q and out[2] == MODE_HOLD
    out = _player().targets(q, qd, MODE_POSITION, 0, knots, 0.01)
    assert out[0] is q and out[1] is qd and out[2] == MODE_POSITION


def test_the_horizon_is_played_between_its_knots_then_the_rates_ramp_to_zero():
    q, qd = np.zeros(24), np.full(24, 1.0)
    knots = np.outer([0.01, 0.03, 0.06], np.ones(24))  # at 10, 20, 30 ms
    p = _player(stop=0.004)
    # within the horizon: linear between knots (knot 0 is q_ref), the segment's slope as rate
    q5, v5, m = p.targets(q, qd, MODE_POSITION, 5, knots, 0.01)  # s = 10 ms: knot 1
    assert m == MODE_POSITION and np.allclose(q5, 0.01)
    q8, v8, _ = p.targets(q, qd, MODE_POSITION, 8, knots, 0.01)  # 16 ms: 0.6 of 10-20 ms
    assert np.allclose(q8, 0.01 + 0.6 * 0.02) and np.allclose(v8, 2.0)
    q15, _, _ = p.targets(q, qd, MODE_POSITION, 15, knots, 0.01)  # 30 ms: the last knot
    assert np.allclose(q15, 0.06)
    # past the end: the last segment's rate (3 rad/s) ramped to zero in 4 ms, then held
    q16, v16, _ = p.targets(q, qd, MODE_POSITION, 16, knots, 0.01)  # u = 2 ms
    assert np.allclose(v16, 1.5) and np.allclose(q16, 0.06 + 3.0 * (0.002 - 0.002**2 / 0.008))
    for stale in (17, 18, 100):
        qh, vh, m = p.targets(q, qd, MODE_POSITION, stale, knots, 0.01)
        assert m == MODE_POSITION and np.allclose(qh, 0.06 + 3.0 * 0.002) and not vh.any()


def test_without_a_horizon_the_command_s_own_rates_ramp_to_zero():
    q, qd = np.zeros(24), np.full(24, 1.6)
    p = _player(stop=0.004)
    for stale in range(1, 10):
        qs, vs, _ = p.targets(q, qd, MODE_POSITION, stale, None, 0.0)
        assert np.all(vs >= 0) and np.all(qs <= 1.6 * 0.002 + 1e-12)  # v T / 2 at most
    assert np.allclose(p.targets(q, qd, MODE_POSITION, 9, np.zeros((0, 24)), 0.01)[0], 0.0032)


def _commands(scenario: str, t_end: float) -> tuple[LockstepRun, dict[int, object]]:
    run = LockstepRun(RunOptions(load_scenario(scenario), duration=t_end, plant="ideal"))
    ctrl, orig, out = run.controller, run.controller.cycle, {}

    def cycle(t, *a):
        cmd = orig(t, *a)
        out[round(t / DT)] = cmd
        return cmd

    ctrl.cycle = cycle
    run.run()
    return run, out


def test_the_horizon_is_the_commands_that_follow_within_a_few_mrad():
    """exp1's step over the box, 100 ms before its touchdown (the descent at up to 1.57 m/s):
    each knot against the command the controller then sent; the joints move up to 0.4 rad over
    those 100 ms, the knots stay within 15 mrad (the feed-forwards and the stabilizer change)."""
    run, cmds = _commands("exp1", 5.82)
    k0 = round(5.70 / DT) - 1
    horizon = cmds[k0].horizon
    assert len(horizon) == round(run.config.controller.horizon / 0.01)
    for i, knot in enumerate(horizon[:7], start=1):  # up to the touchdown (5.77 s)
        assert np.abs(knot - cmds[k0 + 5 * i].q).max() < 0.015, i


def test_a_pause_skips_the_controller_s_cycles_and_the_ik_follows_the_horizon():
    sc = load_scenario("exp1")
    run = LockstepRun(RunOptions(sc, duration=6.5, plant="ideal", pauses=((5.70, 0.08),)))
    out = run.run()
    assert out.paused_cycles == 40 and run.controller.horizon_resyncs == 1
    assert not out.fell


def test_the_fault_campaign_over_the_fast_descent_has_no_fall_and_forks_the_very_run():
    """The issue's case: an 80 ms gap in exp1's over-step descent (5.69 s; the servos that went
    on along the last rates fell there). The campaign's run is forked from the walk without a gap
    at that instant; a fresh run with the same pause, ended at the same cycle, is the same run."""
    assert instants((1.0, 2.0), 3, 7, (5.6, 5.78), 2) == instants((1.0, 2.0), 3, 7, (5.6, 5.78), 2)
    a = campaign("exp1", (80,), n=0, fast=1, plant="realistic", jobs=1, tail=1.0)
    (rec,) = a["runs"]
    assert rec["t"] == pytest.approx(5.69) and rec["paused_cycles"] == 40  # mid 5.60-5.78 s
    assert not rec["fell"] and rec["contacts"] == 0 and rec["missed"] == 0
    assert rec["hit_error_m"] < 0.015  # 10.8 mm (the walk without a gap: 10.2 mm)
    fresh = LockstepRun(
        RunOptions(load_scenario("exp1"), plant="realistic", pauses=((5.69, 0.08),))
    )
    plans = _collect_plans(fresh)
    fresh.end_cycle = round(rec["t_end"] / DT)
    fresh.run()
    errors = landing_errors(plans, fresh.host.truth, 5.69)
    assert {str(i): e for i, e in errors.items()} == rec["landing_errors_m"]
