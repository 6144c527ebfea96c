"""``lola bench recording [--json] [--scenario exp1]``: what the Foxglove recording costs.

1. The scenario in lockstep (one process, the ideal plant), recorded with and without the
   Foxglove scene (``RunOptions.scene``): the file's size, messages, chunks and the run's CPU
   time (``time.process_time``: the machine's load does not stretch it).
2. The chunk indexes the writer must hold until its summary, for the scene recording's message
   stream written as the realtime recorder writes it (a chunk every ``flush_interval`` of log
   time): with and without message indexes, mcap's own records against the packed store
   (``deploy.record.chunk_index_store``), in bytes per chunk (tracemalloc) and per minute of
   realtime recording, and the minutes a segment holds within ``recorder.INDEX_BUDGET``.
3. The hard loop's share: ``TelemetryBuffer.add`` per cycle with the joint and base fields that
   the scene needs, against the same call without them (thread CPU time, median of 2,000).

docs/foxglove.md has the figures and the command.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
import tracemalloc
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from deploy.machine import machine_name


def lockstep_sizes(scenario: str) -> dict[str, Any]:
    from mcap.reader import make_reader

    from deploy.lockstep import LockstepRun, RunOptions
    from rt_core.world.scenario import load_scenario

    out: dict[str, Any] = {}
    tmp = Path(tempfile.mkdtemp(prefix="lola-bench-rec-"))
    for scene in (False, True):
        path = tmp / f"{scenario}-{'scene' if scene else 'group'}.mcap"
        run = LockstepRun(
            RunOptions(load_scenario(scenario), record=path, plant="ideal", scene=scene)
        )
        t0 = time.process_time()
        run.run()
        cpu = time.process_time() - t0
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        out["scene" if scene else "group_only"] = {
            "bytes": path.stat().st_size,
            "messages": summary.statistics.message_count,
            "chunks": summary.statistics.chunk_count,
            "cpu_s": round(cpu, 2),
            "path": str(path),
        }
    return out


def index_memory(path: str, flush_interval: float = 0.08) -> dict[str, Any]:
    """Chunk index memory for the messages of ``path`` rewritten with realtime chunking."""
    from mcap.reader import make_reader
    from mcap.writer import IndexType, Writer

    from deploy.record import chunk_index_store
    from deploy.record.recorder import CHUNK_SIZE, INDEX_BUDGET

    with open(path, "rb") as f:
        reader = make_reader(f)
        items = [
            (schema, channel, msg.log_time, msg.publish_time, bytes(msg.data))
            for schema, channel, msg in reader.iter_messages(log_time_order=False)
        ]
    t_first = min(x[2] for x in items) * 1e-9
    t_last = max(x[2] for x in items) * 1e-9
    minutes = (t_last - t_first) / 60.0
    out: dict[str, Any] = {"recording_minutes": round(minutes, 3)}
    for label, index_types, packed in (
        ("no_message_index_mcap_records", IndexType.ALL & ~IndexType.MESSAGE, False),
        ("message_index_mcap_records", IndexType.ALL, False),
        ("message_index_packed", IndexType.ALL, True),
    ):
        out_path = Path(tempfile.mkdtemp(prefix="lola-bench-idx-")) / f"{label}.mcap"
        buf = open(out_path, "wb")  # on disk: a memory buffer would count as index memory
        w = Writer(buf, chunk_size=CHUNK_SIZE, index_types=index_types)
        store = chunk_index_store.install(w) if packed else None
        w.start()
        ids: dict[int, int] = {}
        sids: dict[int, int] = {}
        tracemalloc.start()
        before = tracemalloc.take_snapshot()
        last_flush = None
        for schema, channel, log_ns, pub_ns, data in items:
            if channel.id not in ids:
                if schema.id not in sids:
                    sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, sids[schema.id]
                )
            w.add_message(ids[channel.id], log_ns, data, pub_ns)
            t = log_ns * 1e-9
            if last_flush is None:
                last_flush = t
            elif t - last_flush >= flush_interval:
                w.flush()
                last_flush = t
        w.flush()
        after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        chunks = len(getattr(w, chunk_index_store._MANGLED))
        grown = sum(
            d.size_diff
            for d in after.compare_to(before, "filename")
            if "mcap" in str(d.traceback) or "chunk_index_store" in str(d.traceback)
        )
        w.finish()
        buf.close()
        per_chunk = grown / max(1, chunks)
        out[label] = {
            "chunks": chunks,
            "file_bytes": out_path.stat().st_size,
            "index_bytes_per_chunk": round(per_chunk, 1),
            "index_bytes_per_minute": round(grown / minutes) if minutes else None,
            "packed_nbytes": store.nbytes if store is not None else None,
        }
    per_min = out["message_index_packed"]["index_bytes_per_minute"]
    out["index_budget_bytes"] = INDEX_BUDGET
    out["segment_minutes_at_budget"] = round(INDEX_BUDGET / per_min, 1) if per_min else None
    return out


JOINT_FIELDS = ("q", "qd", "q_cmd", "qd_cmd", "base_pos_est", "base_quat_est")


def telemetry_cost(n: int = 2000) -> dict[str, Any]:
    """us per TelemetryBuffer.add, with the scene's fields and without (the rows assigned)."""
    import numpy as np

    from rt_core.controller.plan_reference import PlanQueue
    from rt_core.controller.telemetry import TelemetryBuffer
    from rt_core.controller.walking_controller import WalkingController
    from rt_core.model.posture import standing_configuration, standing_targets
    from rt_core.model.robot_model import RobotModel

    robot = RobotModel.load()
    q0 = standing_configuration(robot, com_height=0.97, width=0.22)
    ctrl = WalkingController(robot, PlanQueue(standing_targets(0.97, 0.22), np.zeros(2)))
    ctrl.start(q0)
    ft = {"r": np.array([0, 0, 300.0, 0, 0, 0]), "l": np.array([0, 0, 300.0, 0, 0, 0])}
    ctrl.cycle(0.0, q0[7:], np.zeros(24), ft, np.array([1.0, 0, 0, 0]), np.zeros(3))
    full = TelemetryBuffer(100)
    times: dict[str, list[float]] = {"with_joint_fields": [], "without": []}
    clock = time.thread_time_ns
    for k in range(n):
        t0 = clock()
        full.add(k, k * 0.002, ctrl, 0.0005)
        t1 = clock()
        times["with_joint_fields"].append((t1 - t0) * 1e-3)
        if full.full():
            full.flush()
    # the same call without the new rows: the old field set's cost, measured by skipping them
    saved = (full.q, full.qd, full.q_cmd, full.qd_cmd, full.base_pos, full.base_quat)

    class _Sink:
        def __setitem__(self, i, v):
            pass

    sink = _Sink()
    full.q = full.qd = full.q_cmd = full.qd_cmd = full.base_pos = full.base_quat = sink
    for k in range(n):
        t0 = clock()
        full.add(k, k * 0.002, ctrl, 0.0005)
        t1 = clock()
        times["without"].append((t1 - t0) * 1e-3)
        if full.full():
            full.n = 0
    full.q, full.qd, full.q_cmd, full.qd_cmd, full.base_pos, full.base_quat = saved
    # and the frame the loop sends every 100 cycles (pickled into the pipe to its bridge)
    import pickle

    from rt_core import messages as msgs

    for k in range(100):
        full.add(k, k * 0.002, ctrl, 0.0005)
    body = full.flush()
    lean = {k: v for k, v in body.items() if k not in JOINT_FIELDS}
    for label, b in (("pickle_with_joint_fields", body), ("pickle_without", lean)):
        ts = []
        for _ in range(200):
            t0 = clock()
            pickle.dumps(("telemetry", msgs.message("telemetry", 0.2, **b)), protocol=5)
            ts.append((clock() - t0) * 1e-3)
        times[label] = ts
    return {
        k: {
            "median_us": round(statistics.median(v), 2),
            "p99_us": round(sorted(v)[int(0.99 * len(v))], 2),
        }
        for k, v in times.items()
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="lola bench recording", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="exp1")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    sizes = lockstep_sizes(args.scenario)
    report = {
        "machine": machine_name(),
        "scenario": args.scenario,
        "lockstep": sizes,
        "index_memory": index_memory(sizes["scene"]["path"]),
        "telemetry_add": telemetry_cost(),
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{args.scenario} lockstep ({report['machine']}):")
    for k, v in sizes.items():
        print(
            f"  {k:12s} {v['bytes'] / 1e6:6.2f} MB, {v['messages']} messages, "
            f"{v['chunks']} chunks, CPU {v['cpu_s']:.1f} s"
        )
    im = report["index_memory"]
    print(f"chunk indexes, realtime chunking ({im['recording_minutes']:.2f} min of recording):")
    for k in (
        "no_message_index_mcap_records",
        "message_index_mcap_records",
        "message_index_packed",
    ):
        v = im[k]
        print(
            f"  {k:32s} {v['chunks']} chunks, {v['index_bytes_per_chunk']:.0f} B/chunk, "
            f"{v['index_bytes_per_minute'] / 1e3:.0f} kB/min, file {v['file_bytes'] / 1e6:.2f} MB"
        )
    print(
        f"  a segment holds {im['segment_minutes_at_budget']} min within the index budget "
        f"({im['index_budget_bytes'] / 2**20:.0f} MiB)"
    )
    ta = report["telemetry_add"]
    print(
        f"TelemetryBuffer.add: {ta['with_joint_fields']['median_us']:.1f} us median "
        f"(p99 {ta['with_joint_fields']['p99_us']:.1f}) with the joint fields, "
        f"{ta['without']['median_us']:.1f} us (p99 {ta['without']['p99_us']:.1f}) without"
    )
    print(
        "its message pickled for the bridge (every 100 cycles): "
        f"{ta['pickle_with_joint_fields']['median_us']:.0f} us with the joint fields, "
        f"{ta['pickle_without']['median_us']:.0f} us without"
    )
    return 0
