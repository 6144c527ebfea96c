"""The campaign's result: the ``lola.campaign/1`` JSON (docs/contracts.md) and its text."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from deploy.campaign.classify import FAILED, OUTCOMES, refusal
from deploy.report.build import NO_VALUE, config_line

SCHEMA = "lola.campaign/1"
#: per-scene fields kept for the parent only (the percentiles), not written to the JSON
PRIVATE = ("touchdown_errors_m",)
WORST = 10  # scenes listed in the text


def _rate(num: int, den: int) -> float | None:
    return None if den == 0 else num / den


def build(
    records: list[dict[str, Any]],
    *,
    seed: int,
    kinds: tuple[str, ...],
    plant: str,
    plant_seed_base: int,
    rca: bool,
    config: dict[str, Any] | None = None,
    jobs: int,
    out: str,
    engine: str = "pool",
    wall_time_s: float,
    generator: str,
    mode: str = "lockstep",
) -> dict[str, Any]:
    n = len(records)
    counts = Counter(r["outcome"] for r in records)
    outcomes = {k: counts.get(k, 0) for k in OUTCOMES}
    landings = np.array([e for r in records for e in r.get("touchdown_errors_m", [])], dtype=float)
    if landings.size:
        p50, p95 = np.percentile(landings, [50, 95])
        td = {"p50": float(p50), "p95": float(p95), "max": float(landings.max())}
    else:
        td = {"p50": 0.0, "p95": 0.0, "max": 0.0}
    td["landings"] = int(landings.size)
    clear = np.array(
        [
            r["min_true_clearance_m"]
            for r in records
            if r.get("min_true_clearance_m") is not None and r["min_true_clearance_m"] < NO_VALUE
        ],
        dtype=float,
    )
    clearance = (
        {
            "min": float(clear.min()),
            "p05": float(np.percentile(clear, 5)),
            "p50": float(np.percentile(clear, 50)),
            "scenes": int(clear.size),
        }
        if clear.size
        else {"min": NO_VALUE, "p05": NO_VALUE, "p50": NO_VALUE, "scenes": 0}
    )
    safe = outcomes["passed"] + outcomes["stopped_safely"]
    stops = Counter(
        refusal(r.get("ssta", [])) or "none" for r in records if r["outcome"] == "stopped_safely"
    )
    return {
        "schema": SCHEMA,
        "mode": mode,
        "n": n,
        "seed": seed,
        "plant": plant,
        "plant_seed_base": plant_seed_base,
        "rca": rca,
        "config": config or {"digest": None, "changes": {}},
        "kinds": list(kinds),
        "generator": generator,
        "outcomes": outcomes,
        "safe_rate": _rate(safe, n),
        "pass_rate": _rate(outcomes["passed"], n - outcomes["stopped_safely"]),
        "stop_reasons": dict(sorted(stops.items())),
        "collided_standing": sum(
            1 for r in records if r["outcome"] == "collided" and r.get("hit_standing")
        ),
        "touchdown_error_m": td,
        "true_clearance_m": clearance,
        **({"realtime": realtime_totals(records)} if mode == "realtime" else {}),
        "jobs": jobs,
        "engine": engine,
        "wall_time_s": wall_time_s,
        "out": out,
        "scenes": [{k: v for k, v in r.items() if k not in PRIVATE} for r in records],
    }


def realtime_totals(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Over the scenes that ran in the group: their controller cycles and deadline misses summed,
    and the largest of their compute p99s (us)."""
    ran = [r for r in records if r.get("cycles") is not None]
    return {
        "scenes": len(ran),
        "cycles": sum(int(r["cycles"]) for r in ran),
        "deadline_misses": sum(int(r["deadline_misses"]) for r in ran),
        "compute_us_p99_max": max((float(r["compute_us_p99"]) for r in ran), default=0.0),
    }


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.1f} mm"


def _clear(v: float | None) -> str:
    return "none" if v is None or v >= NO_VALUE else f"{1e3 * v:+.1f} mm"


def _rate_text(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def _clock(s: float) -> str:
    s = int(round(s))
    return f"{s // 60}:{s % 60:02d}"


def _scene_line(r: dict[str, Any]) -> str:
    what = f"{r['outcome']:<14} seed {r['seed']} {r.get('kind') or '?':<8}"
    if r["outcome"] == "error":  # a group's failure message goes on with the log's end
        error = (r.get("error") or "").split("\n")[0]
        return f"{what} {error}  {r.get('file') or ''}".rstrip()
    decisions = ",".join(sorted({d["decision"] for d in r.get("ssta", [])})) or "no ssta"
    return (
        f"{what} contacts {r.get('contacts', 0)}, "
        f"clearance {_clear(r.get('min_true_clearance_m'))}, "
        f"steps {r.get('steps_completed', 0)}/{r.get('steps_planned', 0)}, {decisions}"
        + (f"  {r['file']}" if r.get("file") else "")
    )


def format_text(s: dict[str, Any]) -> str:
    o = s["outcomes"]
    cross = s["n"] - o["stopped_safely"]
    td, cl = s["touchdown_error_m"], s["true_clearance_m"]
    lines = [
        f"campaign seed {s['seed']}, {s['n']} scenes ({','.join(s['kinds'])}), plant {s['plant']}, "
        f"rca {'on' if s['rca'] else 'off'}: {_clock(s['wall_time_s'])} wall time, "
        f"{s['jobs']} jobs"
        + ("" if s.get("engine", "pool") == "pool" else f" ({s['engine']})")
        + (", realtime" if s.get("mode") == "realtime" else ""),
        "  outcomes    " + "  ".join(f"{k} {o[k]}" for k in OUTCOMES),
        f"  safe rate   {_rate_text(s['safe_rate'])} (passed + stopped_safely of {s['n']})",
        f"  pass rate   {_rate_text(s['pass_rate'])} (passed of the {cross} the SSTA would cross)",
        "  stops       "
        + (", ".join(f"{k} {v}" for k, v in s.get("stop_reasons", {}).items()) or "none"),
        f"  collided    {o['collided']}, of them {s.get('collided_standing', 0)} hit while "
        "standing (an obstacle that moved into the robot at rest)",
        f"  touchdown   error p50 {_mm(td['p50'])}, p95 {_mm(td['p95'])}, max {_mm(td['max'])} "
        f"over {td['landings']} landings",
        f"  clearance   min true clearance per scene: min {_clear(cl['min'])}, "
        f"p05 {_clear(cl['p05'])}, "
        f"p50 {_clear(cl['p50'])} ({cl['scenes']} scenes with an obstacle in range)",
    ]
    rt = s.get("realtime")
    if rt is not None:
        share = rt["deadline_misses"] / rt["cycles"] if rt["cycles"] else 0.0
        lines.append(
            f"  realtime    deadline misses {rt['deadline_misses']} of {rt['cycles']} cycles "
            f"({100 * share:.2f} %) in {rt['scenes']} scenes, "
            f"compute p99 at most {rt['compute_us_p99_max']:.0f} us"
        )
    cfg = s.get("config") or {}
    if cfg.get("digest"):
        lines.append(config_line(cfg))
        other = [
            r
            for r in s["scenes"]
            if r.get("config_digest") is not None and r["config_digest"] != cfg["digest"]
        ]
        if other:  # e.g. a cluster worker with another version of lola.toml
            lines.append(
                f"              {len(other)} scenes recorded another configuration "
                f"(seeds {', '.join(str(r['seed']) for r in other[:5])}"
                + (", ...)" if len(other) > 5 else ")")
            )
    failed = [r for r in s["scenes"] if r["outcome"] in FAILED]
    for r in failed[:WORST]:
        lines.append("  failed      " + _scene_line(r))
    if len(failed) > WORST:
        lines.append(f"              ... and {len(failed) - WORST} more (the JSON lists them all)")
    safe = [r for r in s["scenes"] if r["outcome"] not in FAILED]
    closest = sorted(safe, key=lambda r: r.get("min_true_clearance_m", NO_VALUE))[:3]
    for r in closest:
        if r.get("min_true_clearance_m", NO_VALUE) < NO_VALUE:
            lines.append("  closest     " + _scene_line(r))
    lines.append(f"  written     {s['out']}")
    return "\n".join(lines)
