"""100,000 generated inputs per channel into every decoder (``deploy/fuzz/``, also ``lola fuzz``).

Each channel's decoder must return a valid value or raise its own error type with a reason;
what it accepts must pass independent checks; ``Rejections`` must count and log every
rejection. The harness itself is tested too: a broken decoder, a lenient one, a counter that
loses counts and a decoder that hangs must each be caught.

The seed is fixed so CI reproduces; ``LOLA_FUZZ_SEED=<n>`` runs another one.
"""

from __future__ import annotations

import json
import logging
import os
import time
from typing import Any

import msgpack
import pytest

from deploy import cli
from deploy.fuzz.examples import message_examples
from deploy.fuzz.run import DEFAULT_SEED, ChannelResult, run_channel
from deploy.fuzz.targets import CHANNELS, MessageTarget
from rt_core import messages as msgs

SEED = int(os.environ.get("LOLA_FUZZ_SEED", DEFAULT_SEED))
N = 100_000
MESSAGE_CHANNELS = [c for c in CHANNELS if c in message_examples()]
#: defects of the planner's decoder (rt_core/walking/step_plan.py StepPlan.from_msg) found by this fuzzer,
#: owned by the planner; plan_step's test expects them until they are fixed (xfail, strict)
PLANNER_DEFECTS = ("invalid_accepted", "masked_crashes")

_results: dict[str, ChannelResult] = {}


def _result(channel: str) -> ChannelResult:
    """One 100k run per channel per session, shared by the tests that look at it."""
    if channel not in _results:
        _results[channel] = run_channel(channel, N, SEED)
    return _results[channel]


@pytest.mark.parametrize("channel", list(CHANNELS))
def test_100k_inputs_neither_crash_nor_pass_invalid(channel: str) -> None:
    res = _result(channel)
    print(
        f"{channel}: {res.inputs} inputs, {res.accepted} accepted, {res.rejected} rejected, "
        f"{res.seconds:.1f} s, seed {SEED}"
    )
    assert res.inputs == N
    failed = res.failed_checks()
    if channel == "plan_step":
        failed = [c for c in failed if c not in PLANNER_DEFECTS]
    assert not failed, res.report()
    # not vacuous: both outcomes occur, and every kind of input was generated
    assert res.accepted > 0.02 * N and res.rejected > 0.5 * N, res.as_dict()
    for kind in (
        "sys:number",
        "sys:type",
        "sys:delete",
        "raw_bytes",
        "flipped_bytes",
        "wrong_type_message",
        "huge",
        "valid",
        "number",
        "type",
        "delete",
    ):
        assert res.mutations.get(kind, 0) > 0, f"{channel}: no {kind!r} inputs"


@pytest.mark.parametrize("channel", MESSAGE_CHANNELS)
def test_message_channels_see_every_kind_of_rejection(channel: str) -> None:
    """The generator reaches the checks it is meant to: NaN and infinity, missing and unknown
    fields, wrong types, unknown versions, wrong keys, oversized and deep payloads."""
    reasons = _result(channel).rejected_by_reason
    expected = {
        "not_msgpack",
        "not_a_map",
        "too_large",
        "unknown_schema",
        "unsupported_version",
        "wrong_channel",
        "unknown_channel",
        "missing_field",
        "unknown_field",
        "wrong_type",
        "not_finite",
    }
    if channel == "plan_step":  # its hook reports everything past the envelope as "invalid"
        expected = (expected - {"unknown_field", "wrong_type"}) | {"invalid"}
    assert expected <= set(reasons), sorted(expected - set(reasons))


def test_plan_step_decoder_accepts_only_plans_it_can_sample() -> None:
    """StepPlan.from_msg once accepted CoM knots of 1e308 (the plan sampled to +-inf) and overflowed
    inside on a swing knot at 1e308 s or com.dt = 1e308 (OverflowError, numpy overflow); it now
    bounds what a plan may carry and rejects the rest as out_of_range."""
    res = _result("plan_step")
    assert res.invalid_accepted == 0 and res.masked_crashes == 0, res.report()
    assert res.rejected_by_reason.get("out_of_range", 0) > 100


def test_file_loaders_refuse_absurd_values() -> None:
    """The bounds the fixes added are reached by the generated inputs (out_of_range / too_large)."""
    assert _result("scenario").rejected_by_reason.get("out_of_range", 0) > 100
    assert _result("scenario").rejected_by_reason.get("too_deep", 0) > 0
    assert _result("ssv_table").rejected_by_reason.get("bad_points", 0) > 100


# ------------------------------------------------------------------------------ the harness


class _Broken(MessageTarget):
    """walk_cmd with a decoder that crashes on a stop command, like a forgotten isinstance."""

    def decode(self, data: Any, key: str) -> Any:
        out = super().decode(data, key)
        if out.get("stop"):
            raise TypeError("unhashable type: 'list'")
        return out


class _Lenient(MessageTarget):
    """obstacles with a decoder that only unpacks: everything it accepts is unchecked."""

    def decode(self, data: Any, key: str) -> Any:
        try:
            return msgpack.unpackb(data, raw=False, strict_map_key=False)
        except Exception:
            raise msgs.MessageError("not_msgpack", "cannot unpack", key) from None


class _LossyRejections(msgs.Rejections):
    """Forgets every tenth rejection."""

    def add(self, error: msgs.MessageError, channel: str | None = None) -> int:
        self._seen = getattr(self, "_seen", 0) + 1
        return self.total if self._seen % 10 == 0 else super().add(error, channel)


class _Hanging(MessageTarget):
    """stop with a decoder that never returns on its 41st input (index 40)."""

    def decode(self, data: Any, key: str) -> Any:
        self._n += 1
        if self._n == 41:
            time.sleep(30)
        return super().decode(data, key)


def test_a_crashing_decoder_is_reported_with_seed_index_and_input() -> None:
    res = run_channel("walk_cmd", 2000, 5, target=_Broken("walk_cmd"))
    assert res.crashes > 0 and not res.ok
    text = res.report()
    assert (
        "seed=5" in text
        and "index=" in text
        and "TypeError: unhashable" in text
        and "input: bytes[" in text
    )
    assert "--seed 5 --channel walk_cmd --n" in text
    # the reported index reproduces: the same seed gives the same input at that index
    f = res.failures[0]
    again = run_channel("walk_cmd", f.index + 1, 5, target=_Broken("walk_cmd"))
    assert again.failures[-1].index == f.index and again.failures[-1].input == f.input


def test_an_unchecked_acceptance_is_reported() -> None:
    res = run_channel("obstacles", 2000, 5, target=_Lenient("obstacles"))
    assert res.invalid_accepted > 100 and res.failures[0].kind == "invalid_accepted"


def test_lost_rejection_counts_are_reported() -> None:
    t = MessageTarget("stop")
    t.rejections = _LossyRejections(process="fuzz", logger=logging.getLogger("test"))
    res = run_channel("stop", 500, 5, target=t)
    assert res.counting_errors and "Rejections.total" in res.counting_errors[0]


def test_a_hanging_decoder_is_reported() -> None:
    t = _Hanging("stop")
    t._n = 0
    t0 = time.monotonic()
    res = run_channel("stop", 100, 5, target=t, hang_s=0.6)
    assert res.hangs == 1 and res.failures[0].kind == "hang" and res.failures[0].index == 40
    assert time.monotonic() - t0 < 5


def test_same_seed_same_inputs_other_seed_other_inputs() -> None:
    a, b, c = (run_channel("sim_truth", 3000, s) for s in (1, 1, 2))
    strip = ("seconds", "slowest_input_s")
    da, db, dc = ({k: v for k, v in r.as_dict().items() if k not in strip} for r in (a, b, c))
    assert da == db
    assert (
        da["mutations"] != dc["mutations"] or da["rejected_by_reason"] != dc["rejected_by_reason"]
    )


def test_the_command_line_prints_counts_per_channel(capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(
        [
            "fuzz",
            "--n",
            "400",
            "--seed",
            "3",
            "--channel",
            "walk_cmd",
            "--channel",
            "bus_record",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["ok"] and out["seed"] == 3
    assert [c["channel"] for c in out["channels"]] == ["walk_cmd", "bus_record"]
    for c in out["channels"]:
        assert c["inputs"] == 400 and c["crashes"] == 0 and c["accepted"] + c["rejected"] == 400
        assert sum(c["rejected_by_reason"].values()) == c["rejected"]
    rc = cli.main(["fuzz", "--n", "50", "--channel", "scenario"])
    text = capsys.readouterr().out
    assert rc == 0 and "scenario" in text and "no crash" in text
