"""``lola bench planner --json``: every timing as median, tail and maximum, the machine named, the
SSTA with 1, 10 and 100 obstacles (a short run: the figures themselves are not checked, their form
is)."""

from __future__ import annotations

import json

from deploy.bench import planner as bench_planner
from deploy.machine import machine_name


def test_the_json_names_the_machine_and_gives_medians_and_tails(capsys):
    assert (
        bench_planner.main(["--json", "--repeat", "1", "--samples", "50", "--ssta-repeat", "1"])
        == 0
    )
    r = json.loads(capsys.readouterr().out)
    assert r["machine"]["name"] == machine_name() and r["machine"]["cores"] >= 1
    assert set(r["loadavg_1min"]) == {"before", "after"}
    timings = [r["plan_step_ms"], r["sample_us"], r["msg_roundtrip_ms"]] + [
        q["plan_ms"] for q in r["ssta"]
    ]
    for t in timings:
        assert set(t) == {"p50", "p99", "max", "n"} and t["n"] >= 1
        assert 0.0 < t["p50"] <= t["p99"] <= t["max"]
    assert [(q["obstacles"], q["mode"]) for q in r["ssta"]] == [
        (n, m) for n in (1, 10, 100) for m in ("drift", "jump")
    ]
    assert {q["obstacles"]: q["target_p99_ms"] for q in r["ssta"] if q["mode"] == "drift"} == {
        1: 5.0,
        10: 20.0,
        100: 20.0,
    }
    # every step re-planned, as the bench intends
    assert all(q["replans"] == q["plans"] for q in r["ssta"])
    w = r["long_walk"]  # the soak's walk, timed by step range
    assert (
        w["scenario"] == "soak"
        and w["plans"] > 550
        and [q["steps"] for q in w["ranges"]] == [[0, 50], [500, 550]]
    )
    for t in [w["plan_ms"]] + [q["plan_ms"] for q in w["ranges"]]:
        assert set(t) == {"p50", "p99", "max", "n"} and 0.0 < t["p50"] <= t["p99"] <= t["max"]


def test_the_text_report_names_the_machine(capsys):
    assert (
        bench_planner.main(
            ["--repeat", "1", "--samples", "20", "--ssta-repeat", "0", "--soak", "0"]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert (
        out.startswith(f"machine: {machine_name()}")
        and "median" in out
        and "p99" in out
        and "max" in out
    )
