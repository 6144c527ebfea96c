"""The run report (contract ``lola.report/1``, architecture.md): computed from a recording alone.

A recording in segments (the launcher restarted a dead recorder: ``run.mcap``, ``run.1.mcap``, ...;
``deploy.record.mcap_read.recording_segments``) is read as one run when the first file is given: the
segments in order; a cut segment up to its cut. Given a later segment, the report is of that segment
alone (each segment holds ``lola/run/info``). Messages lost between two segments are not counted as
skipped controller cycles.

Sources, by channel: ``lola/run/info`` (scenario, mode, steps planned), ``lola/plan/step`` (the
planned footholds and the SSTA decisions), ``lola/plan/stats`` (plan times),
``lola/ctrl/telemetry`` (timing, SSV distances), ``lola/sim/truth`` (clearance, falls),
``lola/sim/events`` (touchdowns, contact onsets, the fall), ``lola/env/obstacles`` and
``lola/sys/status`` (inputs and rejections).

docs/contracts.md defines every figure; here, a step is completed when its foot touches down
before any fall and within ``TOUCHDOWN_WINDOW`` of the planned time, and a deadline miss is a
cycle that started more than ``MISS_LATENCY`` late, or a skipped one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deploy.record.mcap_read import Recording, recording_segments, run_metadata
from deploy.record.recorder import CONFIG_METADATA
from rt_core import messages as msgs
from rt_core.config import default_config
from rt_core.controller.watchdog import PLAN_CONTINUITY
from rt_core.world.obstacle_union import SnapshotUnion

SCHEMA = "lola.report/1"
TOUCHDOWN_WINDOW = (-0.3, 0.5)  # s around the planned touchdown
MISS_LATENCY = 1e-3  # s
NO_VALUE = msgs.NO_DISTANCE


def pct(values: np.ndarray, scale: float = 1.0) -> dict[str, float]:
    """{"p50", "p99", "p999", "max"} of ``values`` times ``scale`` (zeros when empty)."""
    v = np.asarray(values, dtype=float) * scale
    if v.size == 0:
        return {"p50": 0.0, "p99": 0.0, "p999": 0.0, "max": 0.0}
    q = np.percentile(v, [50, 99, 99.9])
    return {"p50": float(q[0]), "p99": float(q[1]), "p999": float(q[2]), "max": float(v.max())}


@dataclass
class RunData:
    """The recording's content, gathered by channel."""

    info: dict
    plans: list[dict]
    plan_stats: list[dict]
    telemetry: dict[str, np.ndarray]
    truth: list[dict]
    events: list[dict]
    obstacle_messages: int
    rejected: int
    complete: bool
    note: str
    segments: list[dict] | None = None  # one {"path", "complete", "messages"} per file read
    gaps: list[
        tuple[float, float]
    ] = ()  # group time between segments (last truth, first truth of the next)
    obstacle_sources: dict[str, int] = field(default_factory=dict)  # source -> snapshots
    obstacle_conflicts: int = 0  # ids claimed by two sources (obstacles_read)
    obstacle_changes: dict[str, int] = field(default_factory=dict)  # source -> change messages


class ObstaclesRead:
    """The report's reading of ``lola/env/obstacles``: the snapshots per source, replayed through
    the receivers' union (``rt_core.world.obstacle_union``) at their own stamps, which counts the
    ids two sources claimed at once (only ids matter here, not the geometry)."""

    def __init__(self) -> None:
        self.messages = 0
        self.sources: dict[str, int] = {}
        self.changes: dict[str, int] = {}  # source -> change messages
        self.union: SnapshotUnion = SnapshotUnion(
            lambda msg, _now: {str(o.get("id")): None for o in msg.get("obstacles") or ()},
            changes_of=lambda msg, _now: (
                {str(o.get("id")): None for o in msg.get("obstacles") or ()},
                [str(r) for r in msg.get("removed") or ()],
            ),
        )

    def add(self, d: Any) -> None:
        self.messages += 1
        if not isinstance(d, dict) or "source" not in d or "t" not in d:
            return
        src = str(d["source"])
        self.sources[src] = self.sources.get(src, 0) + 1
        t = float(d["t"])
        if self.union.offer(d, t) is None:
            self.union.update(t)

    def add_changes(self, d: Any) -> None:
        """A change message (``lola/env/obstacles/changes``): applied to its source's ids, so that
        a conflict that begins or ends with a change is counted too; not a snapshot."""
        if not isinstance(d, dict) or not {"source", "t", "seq", "base"} <= set(d):
            return
        src = str(d["source"])
        self.changes[src] = self.changes.get(src, 0) + 1
        t = float(d["t"])
        if self.union.offer(d, t) is None:
            self.union.update(t)


def load_run(path: str | Path) -> RunData:
    info: dict = {}
    plans, stats, truth, events, tel = [], [], [], [], []
    obstacles = ObstaclesRead()
    rejected_by_process: dict[str, int] = {}
    segments, notes, spans = [], [], []
    for seg, seg_path in enumerate(recording_segments(path)):
        rec = Recording(seg_path)
        n_truth = len(truth)
        for m in rec.messages(group_only=True):
            _gather(m, seg, info, plans, stats, truth, events, tel, rejected_by_process)
            if m.topic == msgs.KEY_OBSTACLES:
                obstacles.add(m.data)
            elif m.topic == msgs.KEY_OBSTACLE_CHANGES:
                obstacles.add_changes(m.data)
        segments.append(
            {"path": str(seg_path), "complete": not rec.truncated, "messages": rec.count}
        )
        notes.append(rec.describe())
        ts = [float(t["t"]) for t in truth[n_truth:] if "t" in t]
        spans.append((min(ts), max(ts)) if ts else None)
    # a segment the recorder started itself (its index budget: ``continues``) follows the one
    # before without a loss: no gap between the two
    cont = [run_metadata(p).get("continues") == "1" for p in recording_segments(path)]
    known = [(s, c) for s, c in zip(spans, cont) if s is not None]
    gaps = [(a[1], b[0]) for (a, _), (b, c) in zip(known, known[1:]) if not c]
    known = [s for s, _ in known]
    late = (
        run_metadata(path).get("segment", "0") != "0"
    )  # a later segment read alone starts mid-walk
    if late and known:
        gaps.insert(0, (0.0, known[0][0]))
    if len(segments) > 1:
        restarted = sum(1 for c in cont[1:] if not c)
        why = "the recorder was restarted" if restarted else "the recorder's index budget"
        notes.insert(0, f"{len(segments)} segments ({why})")
    return RunData(
        info,
        _plan_chain(plans, late),
        stats,
        _join_telemetry(tel),
        truth,
        events,
        obstacles.messages,
        sum(rejected_by_process.values()),
        all(s["complete"] for s in segments),
        "; ".join(notes),
        segments,
        gaps,
        obstacles.sources,
        obstacles.union.conflicts,
        obstacles.changes,
    )


def _plan_chain(plans: list, late_start: bool = False) -> list[dict]:
    """The recorded step plans the controller could have used, by its rules.

    Those of ``rt_core.controller.watchdog``: in order, each the next index and starting where the
    one before ends; a duplicate, a replay, an out-of-order or stale plan on the bus is not part of
    the walk. Across a gap between recording segments indices may be missing, and a recording
    that starts late (``late_start``: a later segment read alone) may start at any index.
    ``plans`` holds (segment, plan) in recording order.
    """
    chain: list[tuple[int, dict]] = []
    for seg, p in plans:
        i = int(p["index"])
        if not chain:
            ok = i == 0 or seg > 0 or late_start
        else:
            last_seg, last = chain[-1]
            if (  # a revision of the last plan, sent before the time from which it differs
                i == int(last["index"])
                and int(p.get("revision", 0) or 0) > int(last.get("revision", 0) or 0)
                and abs(float(p["t_start"]) - float(last["t_start"])) <= PLAN_CONTINUITY
                and float(p["t"]) < float(p.get("t_revision") or p["t_start"])
            ):
                chain[-1] = (seg, p)
                continue
            if i == int(last["index"]) + 1:
                ok = abs(float(p["t_start"]) - float(last["t_end"])) <= PLAN_CONTINUITY
            else:
                ok = seg > last_seg and i > int(last["index"]) + 1
        if ok:
            chain.append((seg, p))
    return [p for _, p in chain]


def _gather(
    m,
    seg: int,
    info: dict,
    plans: list,
    stats: list,
    truth: list,
    events: list,
    tel: list,
    rejected_by_process: dict,
) -> None:
    """Sort one recorded message into the run's lists (``tel`` gets (segment, batch) pairs)."""
    d = m.data
    if isinstance(d, dict):
        if m.topic == msgs.KEY_RUN_INFO:
            info.update(d)
        elif m.topic == msgs.KEY_PLAN_STEP:
            plans.append((seg, d))
        elif m.topic == msgs.KEY_PLAN_STATS:
            stats.append(d)
        elif m.topic == msgs.KEY_TELEMETRY:
            tel.append((seg, d))
        elif m.topic == msgs.KEY_TRUTH:
            truth.append(d)
        elif m.topic == msgs.KEY_EVENTS:
            events.append(d)
        elif m.topic.startswith("lola/sys/status/") and d.get("rejected"):
            rejected_by_process[d.get("process", "?")] = sum(
                sum(r.values()) for r in d["rejected"].values()
            )
        elif m.topic.startswith("lola/sys/rejected/"):
            p = d.get("process", "?")
            rejected_by_process[p] = max(rejected_by_process.get(p, 0), int(d.get("total", 0)))


def _join_telemetry(batches: list) -> dict[str, np.ndarray]:
    """The telemetry batches joined per field; ``segment`` holds each cycle's recording segment."""
    out: dict[str, list] = {}
    for seg, b in batches:
        n = len(b.get("cycle") or [])
        out.setdefault("segment", []).extend([seg] * n)
        for k, v in b.items():
            if k in ("schema", "t"):
                continue
            if k == "compute":
                for stage, arr in v.items():
                    out.setdefault(f"compute.{stage}", []).extend(arr)
            elif isinstance(v, list):
                out.setdefault(k, []).extend(v)
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}


def _side(name: str | None) -> str | None:
    return {"right": "r", "left": "l", "r": "r", "l": "l"}.get(name) if name else None


def touchdown_matches(run: RunData) -> tuple[list[float], list[float], int]:
    """(touchdown errors, step errors, swings planned): every planned swing matched to the nearest
    unused touchdown of that foot within TOUCHDOWN_WINDOW of its planned touchdown, before any
    fall; the errors in plan order (m), one per completed step (a step error only where the
    touchdown carries the stance foot's position)."""
    fall_t = min((e["t"] for e in run.events if e["kind"] == "fall"), default=np.inf)
    touchdowns = [e for e in run.events if e["kind"] == "touchdown" and e["t"] < fall_t]
    used: set[int] = set()
    errors, step_errors = [], []
    planned = 0
    for p in sorted(run.plans, key=lambda p: p["index"]):
        side = _side(p.get("swing"))
        if side is None:
            continue
        planned += 1
        names = {"r": "right", "l": "left"}
        target = np.asarray(p["feet_end"][names[side]][:2], dtype=float)
        stance = np.asarray(p["feet_end"][names["l" if side == "r" else "r"]][:2], dtype=float)
        t_td = float(p["t_touchdown"])
        best, best_i = None, None
        for i, e in enumerate(touchdowns):
            if i in used or _side(e["side"]) != side:
                continue
            if TOUCHDOWN_WINDOW[0] <= e["t"] - t_td <= TOUCHDOWN_WINDOW[1]:
                err = float(np.linalg.norm(np.asarray(e["position"][:2]) - target))
                if best is None or err < best:
                    best, best_i = err, i
        if best is not None:
            used.add(best_i)
            errors.append(best)
            e = touchdowns[best_i]
            if e.get("stance_position") is not None:  # the step as the stance foot saw it
                step = np.asarray(e["position"][:2]) - np.asarray(e["stance_position"][:2])
                step_errors.append(float(np.linalg.norm(step - (target - stance))))
    return errors, step_errors, planned


def walking_section(run: RunData) -> dict[str, Any]:
    fall_t = min((e["t"] for e in run.events if e["kind"] == "fall"), default=np.inf)
    errors, step_errors, planned = touchdown_matches(run)
    # the plans recorded up to the standing phase are the walk as it was finally planned (SSTA
    # may add or drop steps after the start); without the standing phase (a cut run) the
    # launcher's count
    stand = [int(p["index"]) for p in run.plans if p.get("kind") == "stand"]
    finished_planning = bool(stand)
    # plans lost between two recording segments (every index before the standing phase is a swing)
    missing = set(range(min(stand))) - {int(p["index"]) for p in run.plans} if stand else set()
    steps_planned = (
        planned + len(missing) if finished_planning else int(run.info.get("steps_planned", planned))
    )
    # steps whose plan or touchdown fell between two segments of the recording: not known either way
    unverified = len(missing) + _in_gaps(
        run,
        [
            float(p["t_touchdown"])
            for p in sorted(run.plans, key=lambda p: p["index"])
            if _side(p.get("swing")) is not None
        ],
        len(errors),
    )
    if run.gaps and not finished_planning:  # the plans of the rest of the walk may be in a gap too
        unverified += max(0, steps_planned - planned)
    unverified = min(unverified, max(0, steps_planned - len(errors)))
    return {
        "steps_planned": steps_planned,
        "steps_completed": len(errors),
        "steps_unverified": unverified,
        "fell": bool(np.isfinite(fall_t) or any(t.get("fell") for t in run.truth)),
        "touchdown_error_m": {
            "max": float(max(errors)) if errors else 0.0,
            "mean": float(np.mean(errors)) if errors else 0.0,
        },
        "step_error_m": {
            "max": float(max(step_errors)) if step_errors else 0.0,
            "mean": float(np.mean(step_errors)) if step_errors else 0.0,
        },
    }


def _in_gaps(run: RunData, touchdowns: list[float], completed: int) -> int:
    """Planned touchdowns whose window overlaps a gap between two recording segments (from the
    last truth of one to the first of the next), at most the steps not found completed."""
    n = sum(
        1
        for td in touchdowns
        if any(a < td + TOUCHDOWN_WINDOW[1] and td + TOUCHDOWN_WINDOW[0] < b for a, b in run.gaps)
    )
    return min(n, max(0, len(touchdowns) - completed))


def collisions_section(run: RunData) -> dict[str, Any]:
    contacts = [e for e in run.events if e["kind"] == "contact"]
    tel = run.telemetry
    d_obs = tel.get("d_obstacle", np.array([NO_VALUE]))
    d_self = tel.get("d_self", np.array([NO_VALUE]))
    clearance = [t["clearance"] for t in run.truth if "clearance" in t]
    hits = [e for e in contacts if e.get("contact") == "robot_obstacle"]
    return {
        "robot_obstacle_contacts": len(hits),
        "first_contact_s": min((float(e["t"]) for e in hits if "t" in e), default=None),
        "self_contacts": sum(1 for e in contacts if e.get("contact") == "self"),
        "min_obstacle_distance_m": float(np.min(d_obs)) if d_obs.size else NO_VALUE,
        "min_true_clearance_m": float(min(clearance)) if clearance else NO_VALUE,
        "min_self_distance_m": float(np.min(d_self)) if d_self.size else NO_VALUE,
    }


def controller_section(run: RunData, period: float) -> dict[str, Any]:
    tel = run.telemetry
    t = tel.get("t_cycle", np.zeros(0))
    wake = tel.get("wake_latency", np.zeros(0))
    starts = t + wake
    periods = np.diff(starts) if starts.size > 1 else np.zeros(0)
    cycles = tel.get("cycle", np.zeros(0))
    gaps = np.maximum(np.diff(cycles) - 1, 0) if cycles.size > 1 else np.zeros(0)
    seg = tel.get("segment")
    if seg is not None and seg.size == cycles.size == starts.size and gaps.size:
        same = np.diff(seg) == 0  # a gap between two segments is the recorder's, not the loop's
        gaps, periods = gaps[same], periods[same]
    skipped = int(np.sum(gaps))
    late = int(np.sum(wake > MISS_LATENCY))
    return {
        "cycles": int(cycles.size),
        "period_us": pct(periods, 1e6),
        "wake_latency_us": pct(wake, 1e6),
        "compute_us": pct(tel.get("compute.total", np.zeros(0)), 1e6),
        "deadline_misses": late + skipped,
    }


def planner_section(run: RunData) -> dict[str, Any]:
    times = np.array([s["plan_time"] for s in run.plan_stats])
    return {
        "plans": len(run.plans),
        "plan_time_ms": pct(times, 1e3),
        "late_plans": sum(1 for s in run.plan_stats if s.get("late")),
    }


def ssta_section(run: RunData) -> list[dict]:
    out = []
    for p in run.plans:
        for d in p.get("ssta", []) or []:
            out.append(d)
    return out


def plant_section(path: str | Path) -> dict[str, Any]:
    """The simulated plant of the run, from the recording's ``lola.run`` metadata (the launcher's
    and the lockstep run's); a recording from before plant profiles had the ideal plant."""
    meta = run_metadata(path)
    try:
        seed = int(meta.get("plant_seed", "0"))
    except ValueError:
        seed = 0
    return {"profile": str(meta.get("plant", "ideal")), "seed": seed}


def build_report(path: str | Path) -> dict[str, Any]:
    return report_of(load_run(path), path)


def report_of(run: RunData, path: str | Path) -> dict[str, Any]:
    """The report of the recording at ``path``, already read (``load_run``)."""
    walking = walking_section(run)
    collisions = collisions_section(run)
    config_meta = run_metadata(path, CONFIG_METADATA)  # read once: period and config section
    period = recorded_period(config_meta)
    t = run.telemetry.get("t_cycle", np.zeros(1))
    controller = controller_section(run, period)
    success = (
        collisions["robot_obstacle_contacts"] == 0
        and not walking["fell"]
        and walking["steps_completed"] == walking["steps_planned"]
        and shows_a_walk(run, walking, controller)
    )
    return {
        "schema": SCHEMA,
        "scenario": str(run.info.get("scenario", "?")),
        "mode": str(run.info.get("mode", "?")),
        "plant": plant_section(path),
        "duration_s": float(t[-1] - t[0] + period) if t.size else 0.0,
        "success": bool(success),
        "walking": walking,
        "collisions": collisions,
        "ssta": ssta_section(run),
        "controller": controller,
        "planner": planner_section(run),
        "inputs": {
            "obstacle_messages": run.obstacle_messages,
            "rejected": run.rejected,
            "obstacle_sources": dict(run.obstacle_sources),
            "obstacle_conflicts": run.obstacle_conflicts,
            "obstacle_changes": dict(run.obstacle_changes),
        },
        "recording": {"complete": run.complete, "note": run.note, "segments": run.segments or []},
        "config": config_section(config_meta),
    }


def shows_a_walk(run: RunData, walking: dict[str, Any], controller: dict[str, Any]) -> bool:
    """The recording can show a completed walk at all: the run's information, controller cycles,
    the simulator's truth and at least one planned step (without them ``success`` is false)."""
    return (
        bool(run.info)
        and controller["cycles"] > 0
        and bool(run.truth)
        and walking["steps_planned"] > 0
    )


class UnusableRecording(ValueError):
    """The file is not a recording of this project that a report can be made of (one line)."""


#: the first bytes of every MCAP file (the MCAP specification's magic)
MCAP_MAGIC = b"\x89MCAP0\r\n"


def check_file(path: str | Path) -> None:
    """UnusableRecording unless ``path`` is a file that starts with a whole MCAP header: the magic,
    then the Header record (opcode 0x01, a little-endian uint64 length, that many bytes)."""
    p = Path(path)
    if not p.is_file():
        raise UnusableRecording("no such recording")
    size = p.stat().st_size
    if size == 0:
        raise UnusableRecording("empty file: not an MCAP recording")
    n = len(MCAP_MAGIC)
    with open(p, "rb") as f:
        head = f.read(n + 9)
    cut = UnusableRecording(f"truncated MCAP header: the file ends after {size} bytes")
    if head[:n] != MCAP_MAGIC:
        if len(head) < n and MCAP_MAGIC.startswith(head):
            raise cut
        raise UnusableRecording(
            f"not an MCAP recording: it starts with {head[:n]!r}, not the MCAP magic"
        )
    if len(head) < n + 9:
        raise cut
    if head[n] != 0x01:
        raise UnusableRecording("not an MCAP recording: no header record after the MCAP magic")
    if size < n + 9 + int.from_bytes(head[n + 1 :], "little"):
        raise cut


def check_run(run: RunData, path: str | Path) -> None:
    """UnusableRecording unless the recording read as ``run`` is one of this project's runs: its
    run metadata (the ``lola.run`` record or a ``lola/run/info`` message) and controller cycles."""
    read = f"{sum(s['messages'] for s in run.segments or ())} messages read"
    if not run.info and not run_metadata(path):
        raise UnusableRecording(
            "no run metadata (no lola.run record, no lola/run/info message): "
            f"not a recording of a lola run ({read})"
        )
    if run.telemetry.get("cycle", np.zeros(0)).size == 0:
        raise UnusableRecording(
            f"no controller cycles (no lola/ctrl/telemetry message): nothing to report ({read})"
        )


def recorded_period(meta: dict[str, str]) -> float:
    """The controller period the run was recorded with (its ``lola.config`` metadata ``meta``),
    else today's."""
    try:
        return float(json.loads(meta["json"])["controller"]["period"])
    except (KeyError, ValueError, TypeError):
        return default_config().controller.period


def config_section(meta: dict[str, str]) -> dict[str, Any]:
    """What ran, from the ``lola.config`` metadata ``meta``: the digest of the run's configuration
    and the values that differed from the shipped defaults when it was recorded (digest None: a
    recording without its configuration)."""
    if not meta:
        return {"digest": None, "changes": {}}
    try:
        changes = json.loads(meta.get("changes", "{}"))
    except ValueError:
        changes = {}
    return {"digest": meta.get("digest"), "changes": changes}


def config_line(cfg: dict[str, Any]) -> str:
    """The text line of a ``config`` section ({digest, changes}: a report's or a campaign's)."""
    changed = ", ".join(f"{k} = {v}" for k, v in cfg.get("changes", {}).items()) or "none"
    return f"  config      {cfg['digest'][:12]}, changed from the defaults: {changed}"


def format_text(r: dict[str, Any]) -> str:
    """The report for people."""
    w, c, k, p = r["walking"], r["collisions"], r["controller"], r["planner"]
    lines = [
        f"run {r['scenario']} ({r['mode']}), {r['duration_s']:.2f} s: "
        f"{'SUCCESS' if r['success'] else 'FAILURE'}",
        f"  walking     {w['steps_completed']}/{w['steps_planned']} steps"
        + (
            f" ({w['steps_unverified']} not verifiable: outside the recorded segments)"
            if w.get("steps_unverified")
            else ""
        )
        + f", fell: {'yes' if w['fell'] else 'no'}, "
        f"touchdown error max {1e3 * w['touchdown_error_m']['max']:.1f} mm, mean "
        f"{1e3 * w['touchdown_error_m']['mean']:.1f} mm",
        "              step error (from the stance foot) max "
        f"{1e3 * w.get('step_error_m', {}).get('max', 0.0):.1f} mm, "
        f"mean {1e3 * w.get('step_error_m', {}).get('mean', 0.0):.1f} mm",
        f"  collisions  robot-obstacle contacts {c['robot_obstacle_contacts']}, self contacts "
        f"{c['self_contacts']}",
        f"              min SSV obstacle distance {_m(c['min_obstacle_distance_m'])}, "
        f"min true clearance {_m(c['min_true_clearance_m'])}, min self distance "
        f"{_m(c['min_self_distance_m'])}",
        f"  controller  {k['cycles']} cycles, deadline misses {k['deadline_misses']}",
        f"              period us     {_pct(k['period_us'])}",
        f"              wake lat. us  {_pct(k['wake_latency_us'])}",
        f"              compute us    {_pct(k['compute_us'])}",
        f"  planner     {p['plans']} plans, {p['late_plans']} late, plan time ms "
        f"{_pct(p['plan_time_ms'])}",
        f"  inputs      {r['inputs']['obstacle_messages']} obstacle messages"
        + _sources(r["inputs"])
        + f", {r['inputs']['rejected']} rejected",
    ]
    if "plant" in r:
        lines.insert(1, f"  plant       {r['plant']['profile']}, seed {r['plant']['seed']}")
    for d in r["ssta"]:
        lines.append(
            f"  ssta        step {d['step']} {d['obstacle']}: {d['decision']}, left {d['left']}, "
            f"right {d['right']}, "
            f"dy {d['dy_m']:.3f} m, dz {d['dz_m']:.3f} m"
        )
    cfg = r.get("config") or {}
    if cfg.get("digest"):
        lines.append(config_line(cfg))
    if not r["recording"]["complete"]:
        lines.append(f"  recording   {r['recording']['note']}")
    return "\n".join(lines)


def _sources(inputs: dict[str, Any]) -> str:
    """ " (perception 120, eco 80; 1 id conflict)" when more than one source published."""
    src = inputs.get("obstacle_sources") or {}
    if len(src) < 2 and not inputs.get("obstacle_conflicts"):
        return ""
    shown = ", ".join(f"{k} {v}" for k, v in sorted(src.items()))
    n = inputs.get("obstacle_conflicts", 0)
    return f" ({shown}; {n} id conflict{'' if n == 1 else 's'})"


def _m(v: float) -> str:
    return "none" if v >= NO_VALUE else f"{v:.3f} m"


def _pct(d: dict[str, float]) -> str:
    return f"p50 {d['p50']:.1f}  p99 {d['p99']:.1f}  p999 {d['p999']:.1f}  max {d['max']:.1f}"
