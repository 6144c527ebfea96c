"""``lola obstacle`` and the obstacle service: the request format's refusals, the run-directory
contract, and the command against a real perception process (what it publishes changes, bad
requests are refused with the right reason and counted in its final status)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_perception_process import SCENARIO, group, ids_of, object_points, uncovered  # noqa: F401 (group: fixture)

from deploy import cli
from deploy.obstacle_cmd import ObstacleCmdError, find_run_dir
from perception_stub import requests as rq
from rt_core.messages import MessageError

BOX = rq.add_object_request("b1", "box", [0.1, 0.3, 0.2], [1.5, 0.0, 0.0], 0.2, [0.0, 0.1, 0.0])
LINE = {"type": "line", "points": [[1.0, 0.0, 0.1], [1.0, 0.5, 0.1]], "radius": 0.1}


def refusal(request) -> MessageError:
    payload = request if isinstance(request, bytes) else msgpack.packb(request)
    with pytest.raises(MessageError) as e:
        rq.parse_request(payload)
    assert e.value.channel == rq.KEY_REQUEST
    return e.value


def with_object(**changes) -> dict:
    obj = dict(BOX["object"], **changes)
    return dict(BOX, object={k: v for k, v in obj.items() if v is not None})


# ---- the request format --------------------------------------------------------------------------


def test_valid_requests_parse_to_what_was_asked() -> None:
    req = rq.parse_request(rq.encode_request(BOX))
    assert isinstance(req, rq.AddObject)
    o = req.obj
    assert (o.id, o.shape, o.size, o.yaw, o.appear_at) == ("b1", "box", (0.1, 0.3, 0.2), 0.2, 0.0)
    np.testing.assert_array_equal(o.position, [1.5, 0.0, 0.0])
    np.testing.assert_array_equal(o.velocity, [0.0, 0.1, 0.0])
    tri = {"type": "triangle", "points": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "radius": 0.05}
    req = rq.parse_request(
        rq.encode_request(
            rq.add_ssv_request(
                "s1", [LINE, tri, {"type": "point", "points": [[1, 2, 3]], "radius": 0.2}]
            )
        )
    )
    assert isinstance(req, rq.AddSSV) and req.id == "s1"
    assert [p.kind for p in req.parts] == ["line", "triangle", "point"]
    assert [p.radius for p in req.parts] == [0.1, 0.05, 0.2]
    np.testing.assert_array_equal(req.parts[0].points, LINE["points"])
    # scenario ids are free-form
    assert rq.parse_request(rq.encode_request(rq.remove_request("box 1"))) == rq.Remove("box 1")
    assert rq.parse_request(rq.encode_request(rq.clear_request(True))) == rq.Clear(True)
    assert rq.parse_request(
        rq.encode_request({"schema": rq.REQUEST_SCHEMA, "op": "clear"})
    ) == rq.Clear(False)
    assert rq.parse_request(rq.encode_request(rq.list_request())) == rq.ListItems()


@pytest.mark.parametrize(
    "request_, reason, words",
    [
        (with_object(size=[0.1, math.nan, 0.2]), "not_finite", "object.size[1]"),
        (with_object(position=[1.0, math.inf, 0.0]), "not_finite", "object.position[1]"),
        (
            with_object(size=[6.0, 0.3, 0.2]),
            "out_of_range",
            "object.size[0]: must be >= 0.001 and <= 5",
        ),
        (with_object(size=[0.0, 0.3, 0.2]), "out_of_range", "object.size[0]"),
        (with_object(size=[0.1, 0.3]), "wrong_size", "a box needs 3 sizes"),
        (with_object(shape="cylinder"), "wrong_size", "a cylinder needs 2 sizes (radius, height)"),
        (with_object(shape="cone"), "bad_value", "object.shape"),
        (with_object(position=[200.0, 0.0, 0.0]), "out_of_range", "object.position[0]"),
        (with_object(velocity=[0.0, 9.0, 0.0]), "out_of_range", "object.velocity[1]"),
        (with_object(yaw=7.0), "out_of_range", "object.yaw"),
        (with_object(yaw="left"), "wrong_type", "object.yaw"),
        (with_object(id="b 1"), "bad_value", "object.id"),
        (with_object(id=""), "bad_value", "object.id"),
        (with_object(id="x" * 65), "too_many", "object.id"),
        (with_object(appear_at=3.0), "unknown_field", "object.appear_at"),
        (with_object(ssv={"parts": [LINE]}), "unknown_field", "object.ssv"),
        (with_object(position=None), "missing_field", "object.position"),
        (rq.add_ssv_request("s1", [dict(LINE, radius=-0.1)]), "out_of_range", "parts[0].radius"),
        (rq.add_ssv_request("s1", [dict(LINE, radius=3.0)]), "out_of_range", "parts[0].radius"),
        (
            rq.add_ssv_request("s1", [dict(LINE, points=[[1, 0, 0]])]),
            "wrong_size",
            "a line SSV needs 2 points",
        ),
        (
            rq.add_ssv_request("s1", [dict(LINE, points=[[1, 0, 0], [1, 0, 0]])]),
            "bad_value",
            "two distinct points",
        ),
        (
            rq.add_ssv_request(
                "s1",
                [{"type": "triangle", "points": [[0, 0, 0], [1, 0, 0], [2, 0, 0]], "radius": 0.1}],
            ),
            "bad_value",
            "collinear",
        ),
        (rq.add_ssv_request("s1", [LINE] * 17), "too_many", "parts: at most 16"),
        (rq.add_ssv_request("s1", []), "wrong_size", "parts: at least 1"),
        (rq.add_ssv_request("s1", [dict(LINE, type="cube")]), "bad_value", "parts[0].type"),
        (
            {"schema": rq.REQUEST_SCHEMA, "op": "list", "id": "x"},
            "unknown_field",
            "id: not a field of list_request",
        ),
        ({"schema": rq.REQUEST_SCHEMA, "op": "remove"}, "missing_field", "id"),
        ({"schema": rq.REQUEST_SCHEMA, "op": "fly"}, "bad_value", "op: must be one of"),
        ({"schema": rq.REQUEST_SCHEMA}, "missing_field", "op"),
        (
            {"schema": "lola.obstacle_request/2", "op": "list"},
            "unsupported_version",
            "lola.obstacle_request/2",
        ),
        ({"schema": "lola.walk_cmd/1", "op": "list"}, "unknown_schema", "schema"),
        ({"op": "list"}, "unknown_schema", "schema: missing"),
        ([1, 2], "not_a_map", "map"),
        (b"\xc1", "not_msgpack", "invalid msgpack"),
        (b"", "not_msgpack", "empty"),
        (b"\x92\x01", "not_msgpack", "ends inside"),
        (
            msgpack.packb({"schema": rq.REQUEST_SCHEMA, "op": "list", "pad": "x" * 70_000}),
            "too_large",
            "exceeds the limit",
        ),
    ],
)
def test_bad_requests_are_refused_naming_field_and_reason(request_, reason, words) -> None:
    err = refusal(request_)
    assert err.reason == reason, err
    assert words in err.detail, err


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_any_bytes_give_a_request_or_a_message_error(data: bytes) -> None:
    try:
        rq.parse_request(data)
    except MessageError as err:
        assert err.reason and err.channel == rq.KEY_REQUEST


_leaf = st.one_of(
    st.none(), st.booleans(), st.integers(-10, 10), st.floats(allow_nan=True), st.text(max_size=5)
)
_value = st.recursive(
    _leaf,
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(
    st.fixed_dictionaries(
        {"schema": st.just(rq.REQUEST_SCHEMA), "op": st.sampled_from(rq.OPS)},
        optional={
            "object": st.dictionaries(
                st.sampled_from(["id", "shape", "size", "position", "yaw", "velocity"]), _value
            ),
            "id": _value,
            "parts": _value,
            "all": _value,
        },
    )
)
def test_malformed_structures_give_a_message_error_never_a_crash(req: dict) -> None:
    try:
        rq.validate_request(req)
    except MessageError as err:
        assert err.reason


def test_reply_round_trip_and_malformed_replies() -> None:
    items = ({"id": "s1", "kind": "ssv", "origin": "runtime", "state": "present", "parts": [LINE]},)
    r = rq.Reply(True, "list", "1 obstacle(s)", 2.5, ids=("s1",), items=items)
    back = rq.decode_reply(rq.encode_reply(r))
    assert (back.ok, back.op, back.t, back.ids, back.reason) == (True, "list", 2.5, ("s1",), None)
    np.testing.assert_array_equal(back.items[0]["parts"][0]["points"], LINE["points"])
    no = rq.decode_reply(
        rq.encode_reply(
            rq.Reply.refused("remove", MessageError("bad_value", "id: no obstacle 'x'"), 1.0)
        )
    )
    assert (no.ok, no.reason, no.detail) == (False, "bad_value", "id: no obstacle 'x'")
    with pytest.raises(MessageError):
        rq.decode_reply(
            msgpack.packb(
                {
                    "schema": rq.REPLY_SCHEMA,
                    "t": 0.0,
                    "ok": "yes",
                    "op": "list",
                    "detail": "",
                    "ids": [],
                }
            )
        )
    with pytest.raises(MessageError):
        rq.decode_reply(msgpack.packb({"schema": "lola.other/1"}))


# ---- the run directory ---------------------------------------------------------------------------


def test_run_dir_from_option_or_runs_current(tmp_path: Path) -> None:
    run = tmp_path / "group-run"
    run.mkdir()
    assert find_run_dir(run, cwd=tmp_path) == run
    with pytest.raises(ObstacleCmdError, match="runs/current"):
        find_run_dir(None, cwd=tmp_path)
    (tmp_path / "runs").mkdir()
    current = tmp_path / "runs" / "current"
    current.write_text(f"{run}\n")
    assert find_run_dir(None, cwd=tmp_path) == run
    current.write_text("group-run\n")  # relative to the working directory
    assert find_run_dir(None, cwd=tmp_path) == tmp_path / "group-run"
    current.write_text("\n\n")
    with pytest.raises(ObstacleCmdError, match="empty"):
        find_run_dir(None, cwd=tmp_path)
    current.write_text(str(tmp_path / "gone"))
    with pytest.raises(ObstacleCmdError, match="does not exist"):
        find_run_dir(None, cwd=tmp_path)
    current.unlink()
    current.symlink_to(run)  # a symlink to the run directory works too
    assert find_run_dir(None, cwd=tmp_path).resolve() == run.resolve()
    with pytest.raises(ObstacleCmdError, match="does not exist"):
        find_run_dir(tmp_path / "nope", cwd=tmp_path)


def test_bad_arguments_and_no_group_exit_2(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli.main(["obstacle", "list"]) == 2
    assert "runs/current" in capsys.readouterr().err
    assert (
        cli.main(
            [
                "obstacle",
                "add",
                "cylinder",
                "--id",
                "c",
                "--size",
                "1",
                "2",
                "3",
                "--position",
                "0",
                "0",
                "0",
                "--run-dir",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "a cylinder needs 2 number(s)" in capsys.readouterr().err
    assert (
        cli.main(
            ["obstacle", "add", "ssv", "--id", "s", "--radius", "0.1", "--run-dir", str(tmp_path)]
        )
        == 2
    )
    assert "at least one --point, --line or --triangle" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        cli.main(["obstacle", "add", "box", "--size", "1", "1", "1", "--position", "0", "0", "0"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        cli.main(
            ["obstacle", "add", "box", "--id", "b", "--size", "1", "1", "1", "--position", "0", "0"]
        )
    assert e.value.code == 2
    capsys.readouterr()
    assert cli.main(["obstacle", "list", "--run-dir", str(tmp_path), "--timeout", "0"]) == 2
    assert "--timeout must be in (0, 60]" in capsys.readouterr().err
    # a run directory where no group runs: nobody answers
    assert cli.main(["obstacle", "list", "--run-dir", str(tmp_path), "--timeout", "0.4"]) == 2
    assert "no perception process answered" in capsys.readouterr().err


# ---- against a real perception process -----------------------------------------------------------


def lola(capsys, *args: str) -> tuple[int, str, str]:
    rc = cli.main(["obstacle", *args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def lola_json(capsys, *args: str) -> tuple[int, dict]:
    rc, out, err = lola(capsys, *args, "--json")
    return rc, json.loads(out)


def test_obstacle_commands_change_what_perception_publishes(
    group, tmp_path: Path, monkeypatch, capsys
) -> None:
    g = group(SCENARIO, "--max-runtime", "3")
    g.start()
    # the runs/current contract: the command finds the group from the working directory
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "current").write_text(str(g.run_dir) + "\n")
    monkeypatch.chdir(tmp_path)

    rc, out, _ = lola(capsys, "list")
    assert rc == 0 and "static" in out and "mover" in out and "scenario" in out

    rc, r = lola_json(
        capsys,
        "add",
        "box",
        "--id",
        "b1",
        "--size",
        "0.1",
        "0.3",
        "0.2",
        "--position",
        "1.0",
        "0.5",
        "0",
        "--yaw",
        "0.4",
        "--velocity",
        "0",
        "-0.2",
        "0",
    )
    assert rc == 0 and r["ok"] and r["ids"] == ["b1"], r
    t_add = r["t"]
    rc, r = lola_json(
        capsys,
        "add",
        "ssv",
        "--id",
        "s1",
        "--line",
        "2",
        "0",
        "0.1",
        "2",
        "0.6",
        "0.1",
        "--point",
        "2.5",
        "0",
        "0.2",
        "--radius",
        "0.08",
    )
    assert rc == 0 and r["ok"], r
    t_ssv = r["t"]
    g.until(
        lambda: any(m["t"] >= t_ssv for m in g.obstacles) and any(m["t"] >= t_ssv for m in g.world),
        what="publications",
    )

    # published at once, at the request's time: the box in the world and as covering SSVs
    w = next(m for m in g.world if m["t"] == t_add)
    o = next(m for m in g.obstacles if m["t"] == t_add)
    assert "b1" in ids_of(w, "objects") and "b1" in ids_of(o, "obstacles")
    for m in [x for x in g.world if x["t"] >= t_add][::3]:
        box = next(x for x in m["objects"] if x["id"] == "b1")
        np.testing.assert_allclose(
            box["position"],
            np.array([1.0, 0.5, 0.0]) + np.array([0.0, -0.2, 0.0]) * (m["t"] - t_add),
            atol=1e-9,
        )
        sensed = next(
            x
            for x in next(y for y in g.obstacles if y["t"] == m["t"])["obstacles"]
            if x["id"] == "b1"
        )
        pts = object_points("box", (0.1, 0.3, 0.2), np.array(box["position"]), 0.4)
        assert uncovered(pts, sensed["parts"]) == 0.0
    s = next(
        x for x in next(m for m in g.obstacles if m["t"] == t_ssv)["obstacles"] if x["id"] == "s1"
    )
    assert [(p["type"], p["radius"]) for p in s["parts"]] == [("point", 0.08), ("line", 0.08)]
    np.testing.assert_allclose(s["parts"][1]["points"], [[2, 0, 0.1], [2, 0.6, 0.1]])
    # an SSV obstacle has no true geometry
    assert "s1" not in ids_of(next(m for m in g.world if m["t"] == t_ssv), "objects")

    # "late" vanishes at 1.6 s group time: list only after that (the commands above may be quicker)
    g.until(lambda: any(m["t"] > 1.65 for m in g.world), what="group time past late's vanishing")
    rc, r = lola_json(capsys, "list")
    items = {i["id"]: i for i in r["items"]}
    assert (items["b1"]["origin"], items["b1"]["state"], items["s1"]["kind"]) == (
        "runtime",
        "present",
        "ssv",
    )
    assert items["static"]["origin"] == "scenario" and items["mover"]["state"] == "present"
    assert "late" not in items  # vanished at 1.6 s and, without latency, no longer held
    rc, out, _ = lola(capsys, "list")
    assert rc == 0 and "b1" in out and "s1" in out

    # refusals: exit 1, the reason on stderr, nothing changes
    refused = {}
    rc, _, err = lola(
        capsys,
        "add",
        "box",
        "--id",
        "b1",
        "--size",
        "0.1",
        "0.1",
        "0.1",
        "--position",
        "0",
        "0",
        "0",
    )
    assert rc == 1 and "duplicate_id" in err and "'b1' is already used by a run-time box" in err
    refused["duplicate_id"] = 1
    rc, _, err = lola(
        capsys,
        "add",
        "box",
        "--id",
        "b2",
        "--size",
        "nan",
        "0.1",
        "0.1",
        "--position",
        "0",
        "0",
        "0",
    )
    assert rc == 1 and "not_finite: object.size[0]" in err
    refused["not_finite"] = 1
    rc, _, err = lola(
        capsys, "add", "sphere", "--id", "b3", "--size", "9", "--position", "0", "0", "0"
    )
    assert rc == 1 and "out_of_range: object.size[0]" in err
    refused["out_of_range"] = 1
    rc, _, err = lola(capsys, "remove", "nope")
    assert rc == 1 and "bad_value: id: no obstacle 'nope'" in err
    refused["bad_value"] = 1
    rc, r = lola_json(
        capsys, "add", "sphere", "--id", "b4", "--size", "0.1", "--position", "3", "0", "0"
    )
    assert rc == 0 and r["ok"]
    rc, _, err = lola(
        capsys, "add", "sphere", "--id", "b5", "--size", "0.1", "--position", "3", "1", "0"
    )
    assert rc == 1 and "too_many: at most 3 run-time objects" in err
    refused["too_many"] = 1
    # a malformed payload straight on the queryable
    (raw,) = list(g.node.session.get(rq.KEY_REQUEST, payload=b"\xc1", timeout=5.0))
    bad = rq.decode_reply(raw.ok.payload)
    assert not bad.ok and bad.reason == "not_msgpack"
    refused["not_msgpack"] = 1

    # remove: gone from both channels at the reply's time; the id is free again
    rc, r = lola_json(capsys, "remove", "b1")
    assert rc == 0 and r["ok"]
    t_rm = r["t"]
    g.until(lambda: any(m["t"] >= t_rm for m in g.obstacles), what="publication after remove")
    assert "b1" not in ids_of(next(m for m in g.world if m["t"] == t_rm), "objects")
    assert "b1" not in ids_of(next(m for m in g.obstacles if m["t"] == t_rm), "obstacles")
    rc, r = lola_json(
        capsys,
        "add",
        "cylinder",
        "--id",
        "b1",
        "--size",
        "0.05",
        "0.3",
        "--position",
        "0.5",
        "0.5",
        "0",
    )
    assert rc == 0 and r["ok"], r

    # remove a scenario object; clear the run-time ones; clear --all
    rc, r = lola_json(capsys, "remove", "static")
    assert rc == 0 and r["ok"]
    rc, r = lola_json(capsys, "clear")
    assert rc == 0 and sorted(r["ids"]) == ["b1", "b4", "s1"]
    t_clear = r["t"]
    rc, r = lola_json(capsys, "clear", "--all")
    assert rc == 0 and "hand" in r["ids"] and "static" not in r["ids"]
    t_all = r["t"]
    g.until(lambda: any(m["t"] >= t_all for m in g.obstacles), what="publication after clear")
    assert ids_of(next(m for m in g.obstacles if m["t"] == t_clear), "obstacles") <= {
        "hand",
        "late",
        "mover",
        "wedge",
    }
    assert ids_of(next(m for m in g.obstacles if m["t"] == t_all), "obstacles") == set()
    assert ids_of(next(m for m in g.world if m["t"] == t_all), "objects") == set()
    rc, r = lola_json(capsys, "list")
    assert rc == 0 and r["items"] == [] and r["ids"] == []

    assert g.stop("message") == 0, g.stderr()
    final = g.final_status()
    assert final["state"] == "stopped"
    assert final["rejected"] == {rq.KEY_REQUEST: refused}


# ---- the service's rules, in-process -------------------------------------------------------------


def test_service_latency_states_id_reuse_bounds_and_leaving_the_world() -> None:
    from perception_stub.main import PerceptionWorld
    from perception_stub.timeline import Timeline
    from rt_core.world.objects import RealObject

    def do(world, request: dict, t: float) -> rq.Reply:
        return world.handle(rq.validate_request(request), t)[0]

    tl = Timeline(
        [
            RealObject("soon", "box", (0.1, 0.1, 0.1), [1.0, 0.0, 0.0], appear_at=5.0),
            RealObject("far", "sphere", (0.1,), [990.0, 0.0, 0.0], velocity=[5.0, 0.0, 0.0]),
        ],
        latency=0.5,
    )
    w = PerceptionWorld(tl, max_runtime=2)
    assert do(w, BOX, 1.0).ok
    states = {i["id"]: (i["origin"], i["state"]) for i in w.list_items(1.2)}
    assert states == {
        "b1": ("runtime", "present"),
        "soon": ("scenario", "pending"),
        "far": ("scenario", "present"),
    }
    # the truth at once, the sensed obstacle one latency later, as the world was then
    assert "b1" in ids_of(w.world_message(1.2), "objects")
    assert "b1" not in ids_of(w.obstacles_message(1.2), "obstacles")
    sensed = next(o for o in w.obstacles_message(1.6)["obstacles"] if o["id"] == "b1")
    assert sensed["stamp"] == pytest.approx(1.1)
    pts = object_points(
        "box", (0.1, 0.3, 0.2), np.array([1.5, 0.0, 0.0]) + np.array([0.0, 0.1, 0.0]) * 0.1, 0.2
    )
    assert uncovered(pts, sensed["parts"]) == 0.0

    # removed: gone from the world now, still sensed for the latency; the id is free after that
    assert do(w, rq.remove_request("b1"), 2.0).ok
    assert "b1" not in ids_of(w.world_message(2.1), "objects") and "b1" in ids_of(
        w.obstacles_message(2.1), "obstacles"
    )
    assert {i["id"]: i["state"] for i in w.list_items(2.1)}["b1"] == "vanished"
    no = do(w, BOX, 2.1)
    assert (no.ok, no.reason) == (False, "duplicate_id") and "until t = 2.500 s" in no.detail
    assert do(w, BOX, 2.6).ok
    # the bound on run-time items counts objects and SSV obstacles
    assert do(w, rq.add_ssv_request("s1", [LINE]), 2.6).ok
    no = do(w, rq.add_ssv_request("s2", [LINE]), 2.6)
    assert (no.ok, no.reason) == (False, "too_many")
    no = do(w, rq.add_ssv_request("s1", [LINE]), 2.6)
    # a duplicate is named as such even when full
    assert (no.ok, no.reason) == (False, "duplicate_id")
    # removing a scenario object before it appears: it never does
    assert do(w, rq.remove_request("soon"), 3.0).ok
    assert "soon" not in ids_of(w.world_message(6.0), "objects")
    no = do(w, rq.remove_request("soon"), 3.1)
    assert (no.ok, no.reason) == (False, "bad_value") and "no obstacle 'soon'" in no.detail
    # a moving object that passes 1000 m leaves the world instead of breaking the channels' bounds
    assert "far" in ids_of(w.world_message(1.9), "objects")
    assert w.housekeeping(3.0) is True
    assert "far" not in ids_of(w.world_message(3.0), "objects")
    assert w.housekeeping(3.1) is False
    # clear: run-time items only, then everything
    r = do(w, rq.clear_request(), 4.0)
    assert r.ok and sorted(r.ids) == ["b1", "s1"]
    assert do(w, rq.clear_request(True), 4.0).ids == ()
