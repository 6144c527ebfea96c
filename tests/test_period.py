"""The 1 kHz option (``--period 0.001``, issue 16): the configuration it makes, a lockstep walk at
1 ms with its report per period and its simulated seconds per wall second, the controller's
timings counted in seconds, and the per-stage split of ``lola bench loop``."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from deploy import cli
from deploy.config_cmd import add_config_flags, overrides_of
from rt_core.config import ConfigError, load_config
from rt_core.rt_loop import Cycle


def _flags(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_config_flags(p)
    return p.parse_args(list(argv))


def test_period_flag_sets_the_controller_not_the_planner():
    cfg = load_config(None, overrides_of(_flags("--period", "0.001")))
    assert cfg.controller.period == 0.001
    assert cfg.controller.ik.dt == cfg.controller.rca.dt == 0.001
    assert cfg.simulator.control_period == 0.001
    assert cfg.planner.period == cfg.planner.pattern.dt == 0.002
    default = load_config(None, {})
    assert default.controller.period == default.planner.pattern.dt == 0.002
    with pytest.raises(ConfigError, match="controller.period"):
        load_config(None, overrides_of(_flags("--period", "0.004")))


def test_lockstep_walk_at_1_ms(tmp_path, capsys):
    """Two seconds of the flat walk at 1 ms: 2,000 cycles, the report's period 1,000 us, the JSON's
    sim_rate; the controller's watchdog counts seconds, not cycles."""
    rec = tmp_path / "run.mcap"
    code = cli.main(
        [
            "launch",
            "flat",
            "--mode",
            "lockstep",
            "--period",
            "0.001",
            "--duration",
            "2",
            "--record",
            str(rec),
            "--json",
        ]
    )
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    c = report["controller"]
    assert c["cycles"] == 2000
    assert c["period_us"]["p50"] == pytest.approx(1000.0)
    assert report["sim_rate"] > 0.0
    assert not report["walking"]["fell"]


def test_controller_watchdog_in_seconds():
    from rt_core.controller import main as ctl

    for period in (0.002, 0.001):
        hold = max(1, round(ctl.STALE_HOLD_S / period))
        fail = max(1, round(ctl.STALE_FAIL_S / period))
        assert hold * period == pytest.approx(0.010) and fail * period == pytest.approx(0.5)
        assert (
            min(ctl.HOUSEKEEPING_BUDGET, ctl.HOUSEKEEPING_SHARE * period) <= 0.35 * period + 1e-12
        )
    assert min(ctl.HOUSEKEEPING_BUDGET, ctl.HOUSEKEEPING_SHARE * 0.002) == ctl.HOUSEKEEPING_BUDGET


def test_cycle_split_accounts_the_sub_stages():
    """``Cycle.split``: the parts measured inside a stage go to their own stages, the stage keeps
    the rest, and the total is the time since the last mark."""
    now = [0]
    stages = {"a": 0, "b": 1, "c": 2}
    row = np.zeros(3, dtype=np.int64)
    cyc = Cycle(lambda: now[0], stages, row)
    now[0] = 1000
    cyc.mark("a")
    now[0] = 5000
    cyc.split("c", (("b", 1e-6),))
    assert row.tolist() == [1000, 1000, 3000]


def test_bench_loop_controller_stages_are_the_cycle_s():
    from deploy.bench.loop import ControllerCycle
    from rt_core.controller.walking_controller import DETAIL_STAGES, WalkingController

    assert ControllerCycle.STAGES == ("sense", *DETAIL_STAGES, "control", "sim")
    assert len(DETAIL_STAGES) == 8 and WalkingController is not None
