"""The actuator bus over zenoh: message checks, and a lockstep round trip between two processes."""

from __future__ import annotations

import multiprocessing as mp
import tempfile

import msgpack
import numpy as np
import pytest

from rt_core.bus.errors import BusLayoutError
from rt_core.bus.layout import DEFAULT_LAYOUT, MODE_POSITION, STATE_FIELDS, BusLayout, Field
from rt_core.bus.segment import new_run_id
from rt_core.bus.sides import new_record
from rt_core.bus.zenoh_transport import (
    SCHEMA,
    ZenohControllerSide,
    ZenohSimSide,
    bus_keys,
    decode_record,
    encode_record,
)
from rt_core.zenoh_config import one_host_config

SPAWN = mp.get_context("spawn")
ROLES = ("controller", "simhost")


# ---------------------------------------------------------------------------------- messages


def test_record_survives_encoding_bit_for_bit():
    rec, raw = new_record(DEFAULT_LAYOUT.state_dtype)
    rec["q"][:] = np.linspace(-3, 3, 24)
    rec["foot_ft"][0] = [1, 2, 3, 4, 5, 6]
    rec["counter"] = 2**63 + 5
    msg = msgpack.unpackb(encode_record("state", DEFAULT_LAYOUT.layout_hash, raw))
    assert (
        msg["schema"] == SCHEMA
        and msg["block"] == "state"
        and msg["layout"] == DEFAULT_LAYOUT.layout_hash
    )
    # the record is the C struct's bytes: q at offset 24, little-endian doubles
    assert (
        np.frombuffer(msg["rec"], "<f8", 24, offset=24).tolist() == np.linspace(-3, 3, 24).tolist()
    )
    out, out_raw = new_record(DEFAULT_LAYOUT.state_dtype)
    decode_record(
        encode_record("state", DEFAULT_LAYOUT.layout_hash, raw),
        "state",
        DEFAULT_LAYOUT.layout_hash,
        out_raw,
    )
    assert out.tobytes() == rec.tobytes()


def _msg(**over) -> bytes:
    m = {
        "schema": SCHEMA,
        "block": "state",
        "layout": DEFAULT_LAYOUT.layout_hash,
        "t": 0.0,
        "rec": bytes(DEFAULT_LAYOUT.state_dtype.itemsize),
    }
    m.update(over)
    return msgpack.packb(m)


@pytest.mark.parametrize(
    "payload,message",
    [
        (b"\xc1", "not valid msgpack"),
        (msgpack.packb([1, 2]), "not valid msgpack"),  # arrays are not allowed at all
        (msgpack.packb(3), "is a int, not a map"),
        (_msg(schema="lola.bus/2"), "schema 'lola.bus/2', this build reads 'lola.bus/1'"),
        (_msg(block="command"), "message for block 'command' arrived on the state key"),
        (_msg(layout=1), "layout hash 0x0000000000000001 differs"),
        (_msg(rec=b"\0" * 10), "record is 10 bytes, the layout's record is 592"),
        (_msg(rec="text"), "record is 4 bytes"),
    ],
)
def test_bad_messages_are_rejected_naming_the_reason(payload, message):
    _, raw = new_record(DEFAULT_LAYOUT.state_dtype)
    with pytest.raises(BusLayoutError, match=message):
        decode_record(payload, "state", DEFAULT_LAYOUT.layout_hash, raw)


def test_keys_carry_the_run_id_and_reject_bad_ones():
    assert bus_keys("r1") == ("lola/bus/r1/state", "lola/bus/r1/command")
    with pytest.raises(ValueError, match="run id must be"):
        bus_keys("a/b")


# ------------------------------------------------------------------------------ round trip


def _zenoh_sim(run_id: str, where: str, n: int, out) -> None:
    """Lockstep simhost over zenoh: state k, wait for the command answering k, check, state k+1."""
    problems: list[str] = []
    answered: list[int] = []
    resent = 0
    try:
        with ZenohSimSide(
            run_id, one_host_config(where, "simhost", roles=ROLES), lockstep=True
        ) as sim:
            if not sim.wait_peer(30):
                problems.append("controller never subscribed")
                return
            sim.state["q"][:] = 1.0
            k = sim.publish_state()
            while k <= n:
                if not sim.wait_command(answering=k, timeout_s=0.5):
                    resent += 1
                    if resent > 20:
                        problems.append(f"no command answering state {k}")
                        break
                    sim.republish_state()
                    continue
                c = sim.command
                answered.append(int(c["state_counter"]))
                if not np.all(c["q_ref"] == 10.0 * k):
                    problems.append(f"command for state {k} carries q_ref {c['q_ref'][0]}")
                if k == n:
                    break
                sim.state["q"][:] = k + 1
                k = sim.publish_state()
            # let the last message leave before closing
            sim.wait_command(answering=n + 1, timeout_s=0.3)
    except BaseException as exc:
        problems.append(f"{type(exc).__name__}: {exc}")
    finally:
        out.put((answered, problems))


def _foreign_sim(run_id: str, where: str, done) -> None:
    """A simhost built with one more state field: publishes until the controller is done."""
    layout = BusLayout(STATE_FIELDS + (Field("extra", "<f8", (2,)),))
    with ZenohSimSide(run_id, one_host_config(where, "simhost", roles=ROLES), layout=layout) as sim:
        sim.wait_peer(30)
        sim.publish_state()
        while not done.wait(0.05):
            sim.republish_state()


def test_lockstep_round_trip_between_two_processes():
    n = 150
    run_id = new_run_id()
    with tempfile.TemporaryDirectory(prefix="zb") as where:
        q = SPAWN.Queue()
        proc = SPAWN.Process(target=_zenoh_sim, args=(run_id, where, n, q))
        proc.start()
        seen: list[int] = []
        try:
            ctl = ZenohControllerSide(run_id, one_host_config(where, "controller", roles=ROLES))
            with ctl:
                assert ctl.wait_peer(30)
                last = 0
                while last < n:
                    assert ctl.wait_state(newer_than=last, timeout_s=15), f"no state after {last}"
                    k = int(ctl.state["counter"])
                    assert np.all(ctl.state["q"] == k)
                    seen.append(k)
                    last = k
                    ctl.command["q_ref"][:] = 10.0 * k
                    ctl.command["mode"] = MODE_POSITION
                    ctl.publish_command()
                assert ctl.lockstep
            assert ctl.session.is_closed()
            answered, problems = q.get(timeout=30)
        finally:
            proc.join(30)
    assert proc.exitcode == 0
    assert problems == []
    assert seen == list(range(1, n + 1))
    assert answered == list(range(1, n + 1))


def test_a_peer_with_another_layout_is_refused_with_the_reason():
    run_id = new_run_id()
    with tempfile.TemporaryDirectory(prefix="zb") as where:
        done = SPAWN.Event()
        proc = SPAWN.Process(target=_foreign_sim, args=(run_id, where, done))
        proc.start()
        try:
            with ZenohControllerSide(
                run_id, one_host_config(where, "controller", roles=ROLES)
            ) as ctl:
                assert ctl.wait_peer(30)
                with pytest.raises(BusLayoutError, match="layout hash .* differs"):
                    ctl.wait_state(timeout_s=15)
        finally:
            done.set()
            proc.join(30)
        assert proc.exitcode == 0


def test_bad_endpoint_parameters_are_named():
    with tempfile.TemporaryDirectory(prefix="zb") as where:
        conf = one_host_config(where, "controller", roles=ROLES, listen=False)
        with pytest.raises(ValueError, match="ring must be a positive int"):
            ZenohControllerSide("r", conf, ring=0)
        with pytest.raises(ValueError, match="poll_s must be in"):
            ZenohControllerSide("r", conf, poll_s=1.0)
