"""``lola bench ipc``: one-way latency of the group's channels between two real processes.

What it measures, and why so: the sender (this process) stamps every message with
CLOCK_MONOTONIC, which all processes of one host share, and the receiver (a spawned child)
subtracts it from its own reading at delivery, so the figure is one-way, not half a round trip.
The receiver's CPU time per message is its process CPU time (all threads, zenoh's included)
over the measured messages divided by their number: the cost a subscriber pays per message.

Cases: the one-host zenoh configuration (``rt_core.zenoh_config.one_host_config``) with and
without ``lowlatency``, each for a small message (a walk command, ~100 B) and a telemetry batch
(50 controller cycles, ~12 KB); a blocking ``recv()`` on a FIFO handler; the shared-memory
actuator bus (``measure_one_way_latency``). Also the in-process cost of encoding and decoding
(validating) the two messages.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import statistics
import struct
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from rt_core import messages as msgs

_HEADER = struct.Struct("<qq")  # send time (ns, CLOCK_MONOTONIC), sequence number
_WARMUP, _END = -1, -2  # sequence numbers of the messages around the measured ones
_KEY = "lola/bench/ipc"
_ROLES = ("bench_rx", "bench_tx")


def _now_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def machine() -> dict[str, Any]:
    """CPU model, core count, kernel and Python, for the record."""
    model = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0))
        if hasattr(os, "sched_getaffinity")
        else os.cpu_count(),
        "kernel": platform.release(),
        "python": platform.python_version(),
    }


def sample_messages(batch: int = 50) -> dict[str, dict]:
    """The two payload kinds: a walk command and a telemetry batch of ``batch`` cycles."""
    rng = np.random.default_rng(0)
    n = batch
    walk = msgs.message(
        "walk_cmd", 12.5, steps=8, step_length=0.3, step_time=1.0, step_width=0.2, stop=False
    )
    tel = msgs.message(
        "telemetry",
        12.5,
        cycle=np.arange(n) + 1000,
        t_cycle=12.4 + 0.002 * np.arange(n),
        wake_latency=rng.uniform(1e-6, 5e-5, n),
        compute={s: rng.uniform(1e-5, 5e-4, n) for s in ("sense", "rca", "ik", "total")},
        w0_F=rng.normal(size=(n, 6)),
        w1_F=rng.normal(size=(n, 6)),
        e_F=rng.normal(scale=1e-3, size=(n, 6)),
        d_obstacle=rng.uniform(0.0, 0.5, n),
        d_self=rng.uniform(0.0, 0.2, n),
        active_pairs=rng.integers(0, 5, n),
    )
    return {"small": walk, "telemetry": tel}


def _pct(values_s: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values_s) * 1e6
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


# ------------------------------------------------------------------------------------- zenoh


def _zenoh_receiver(where: Any, lowlatency: bool, count: int, conn: Any) -> None:
    """Child: receive ``count`` measured messages, send back latencies and CPU per message (s)."""
    import zenoh

    from rt_core.zenoh_config import one_host_config

    session = zenoh.open(one_host_config(where, "bench_rx", roles=_ROLES, lowlatency=lowlatency))
    sub = session.declare_subscriber(_KEY, zenoh.handlers.FifoChannel(4096))
    lat: list[float] = []
    cpu0 = cpu1 = 0.0
    try:
        conn.send("subscribed")
        warm = True
        while True:
            sample = sub.recv()
            t_rx = _now_ns()
            data = sample.payload.to_bytes()
            t_tx, seq = _HEADER.unpack_from(data)
            if seq == _END:
                break
            if seq == _WARMUP:
                if warm:
                    conn.send("warm")
                    warm = False
                continue
            if not lat:
                cpu0 = time.process_time()
            cpu1 = time.process_time()
            lat.append((t_rx - t_tx) * 1e-9)
    finally:
        sub.undeclare()
        session.close()
    conn.send({"lat": lat, "cpu_per_msg": (cpu1 - cpu0) / max(1, len(lat) - 1)})


def _run_zenoh(
    payload: bytes, lowlatency: bool, count: int, period: float, where: Any
) -> dict[str, Any]:
    import zenoh

    from rt_core.zenoh_config import one_host_config

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_zenoh_receiver, args=(where, lowlatency, count, child), daemon=True)
    proc.start()
    session = zenoh.open(one_host_config(where, "bench_tx", roles=_ROLES, lowlatency=lowlatency))
    try:
        pub = session.declare_publisher(_KEY, congestion_control=zenoh.CongestionControl.BLOCK)
        if not parent.poll(30.0) or parent.recv() != "subscribed":
            raise RuntimeError("the receiver did not start")
        deadline = time.monotonic() + 20.0
        while not parent.poll(0.02):
            if time.monotonic() > deadline:
                raise RuntimeError("no warm-up message reached the receiver in 20 s")
            pub.put(_HEADER.pack(_now_ns(), _WARMUP) + payload)
        parent.recv()
        t_next = time.monotonic()
        for seq in range(count):
            t_next += period
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pub.put(_HEADER.pack(_now_ns(), seq) + payload)
        deadline = time.monotonic() + 20.0
        while not parent.poll(0.05):  # the end marker may be lost like any message: repeat it
            if time.monotonic() > deadline:
                raise RuntimeError("the receiver did not report in 20 s")
            pub.put(_HEADER.pack(_now_ns(), _END))
        res = parent.recv()
        pub.undeclare()
    finally:
        session.close()
        proc.join(10.0)
        if proc.is_alive():
            proc.kill()
    return {
        "received": len(res["lat"]),
        "latency_us": _pct(res["lat"]),
        "rx_cpu_us_per_msg": res["cpu_per_msg"] * 1e6,
    }


# ----------------------------------------------------------------------------------- shm bus


def _latency_writer(
    run_id: str,
    count: int,
    period_s: float,
    cpu: int | None,
    priority: int,
    ready: mp.synchronize.Event,
) -> None:
    """Peer process: publish ``count`` states ``period_s`` apart (each stamped with publish_ns).

    Runs on ``cpu`` (None: every CPU of the machine, not the affinity inherited from a pinned
    parent) under SCHED_FIFO ``priority`` (0: SCHED_OTHER).
    """
    from rt_core.bus.segment import ShmBus
    from rt_core.rt_loop import configure_realtime

    cpus = {cpu} if cpu is not None else set(range(os.cpu_count() or 1))
    try:
        os.sched_setaffinity(0, cpus)
    except OSError:
        pass
    settings = configure_realtime(
        None, priority, lock_memory=False, freeze_gc=False, dma_latency=False
    )
    bus = ShmBus.attach(run_id, timeout_s=10.0)
    try:
        sim = bus.sim_side()
        ready.set()
        t = time.monotonic()
        for i in range(count):
            t += period_s
            time.sleep(max(0.0, t - time.monotonic()))
            sim.state["sim_time"] = i * period_s
            sim.publish_state()
    finally:
        bus.close()
        settings.restore()


def measure_one_way_latency(
    count: int = 1000,
    period: float | None = None,
    timeout_s: float = 1.0,
    *,
    writer_cpu: int | None = None,
    writer_priority: int = 0,
) -> list[float]:
    """One-way actuator bus latency, s: a writer process publishes ``count`` states, this process
    is woken by the FIFO.

    Each value is ``t_read - publish_ns``: from just before the writer's seqlock write to the
    moment this process holds a consistent copy after its FIFO wake-up (both CLOCK_MONOTONIC).
    A state overwritten before this side woke up is not seen (free-running semantics: the reader
    gets the newest), so the list can be shorter than ``count``. The reader runs with this
    process's scheduling; the writer on ``writer_cpu`` at ``writer_priority`` (see
    ``_latency_writer``). ``period`` defaults to the bus's (``DEFAULT_PERIOD_S``).
    """
    from rt_core.bus.errors import BusError
    from rt_core.bus.layout import DEFAULT_PERIOD_S
    from rt_core.bus.segment import ShmBus, new_run_id

    period = DEFAULT_PERIOD_S if period is None else period
    if count < 1 or not period > 0:
        raise ValueError(f"count must be >= 1 and period > 0, got {count!r}, {period!r}")
    run_id = new_run_id()
    bus = ShmBus.create(run_id)
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    proc = ctx.Process(
        target=_latency_writer,
        args=(run_id, count, period, writer_cpu, writer_priority, ready),
        daemon=True,
    )
    lat: list[float] = []
    try:
        ctl = bus.controller_side()
        proc.start()
        while not ready.wait(0.1):
            if not proc.is_alive():
                raise BusError(
                    f"latency writer process exited with status {proc.exitcode} before publishing"
                )
        while int(ctl.state["counter"]) < count:
            if not ctl.wait_state(timeout_s=timeout_s):
                break
            lat.append((time.monotonic_ns() - int(ctl.state["publish_ns"])) * 1e-9)
    finally:
        if proc.pid is not None:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        bus.close()
    return lat


def _run_shm_bus(count: int, period: float) -> dict[str, Any]:
    """The actuator bus's one-way latency (``measure_one_way_latency``)."""
    lat = measure_one_way_latency(count, period)
    return {"received": len(lat), "latency_us": _pct(lat)}


# ---------------------------------------------------------------------------- recorder kill -9


def _recorder_loss(runs: int, rate_hz: float = 500.0, record_s: float = 1.5) -> dict[str, Any]:
    """Kill the recorder process with SIGKILL while messages stream in; how much of the end is lost.

    The loss window of one run is the kill time minus the publish time of the last message
    found in the cut file (the messages carry ``t = time.time()`` at sending). The run lengths
    vary at random so that the kills sample every phase of the recorder's flush cycle.
    """
    import signal
    import subprocess

    import zenoh

    from deploy.record.mcap_read import Recording
    from rt_core.zenoh_config import one_host_config

    windows, lost = [], []
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    rng = np.random.default_rng(1)
    for _ in range(runs):
        # a random run length, or every kill would land at the same phase of the flush cycle
        run_s = record_s + float(rng.uniform(0.0, 0.2))
        with tempfile.TemporaryDirectory(prefix="lola-rl-") as d:
            out = os.path.join(d, "run.mcap")
            session = zenoh.open(one_host_config(d, "launcher"))
            proc = subprocess.Popen(
                [sys.executable, "-m", "deploy.record.recorder", out, "--run-dir", d],
                cwd=root,
                stderr=subprocess.DEVNULL,
            )
            try:
                pub = session.declare_publisher(msgs.KEY_WALK)
                deadline = time.monotonic() + 30.0
                while not pub.matching_status.matching:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError("the recorder process did not subscribe")
                    time.sleep(0.01)
                sent = 0
                t_end = time.monotonic() + run_s
                t_next = time.monotonic()
                while time.monotonic() < t_end:
                    pub.put(
                        msgs.encode(
                            msgs.message(
                                "walk_cmd", time.time(), steps=sent, step_length=0.3, step_time=1.0
                            )
                        )
                    )
                    sent += 1
                    t_next += 1.0 / rate_hz
                    time.sleep(max(0.0, t_next - time.monotonic()))
                t_kill = time.time()
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(10)
                pub.undeclare()
            finally:
                if proc.poll() is None:
                    proc.kill()
                session.close()
            rec = Recording(out)
            got = [x for x in rec.messages(msgs.KEY_WALK)]
            windows.append(t_kill - (got[-1].publish_time if got else t_kill - run_s))
            lost.append(sent - len(got))
    return {
        "runs": runs,
        "rate_hz": rate_hz,
        "loss_window_ms": {"median": 1e3 * statistics.median(windows), "max": 1e3 * max(windows)},
        "lost_messages": {"median": statistics.median(lost), "max": max(lost)},
    }


# ------------------------------------------------------------------------------------- codec


def _codec_cost(samples: dict[str, dict], reps: int) -> dict[str, dict[str, float]]:
    out = {}
    for name, msg in samples.items():
        key = msgs.KEY_WALK if name == "small" else msgs.KEY_TELEMETRY
        data = msgs.encode(msg, key)
        t0 = time.perf_counter()
        for _ in range(reps):
            msgs.encode(msg, key)
        t1 = time.perf_counter()
        for _ in range(reps):
            msgs.decode(data, key)
        t2 = time.perf_counter()
        out[name] = {
            "bytes": len(data),
            "encode_us": (t1 - t0) / reps * 1e6,
            "decode_us": (t2 - t1) / reps * 1e6,
        }
    return out


def run(
    count: int, period: float, transport: str, cases: Sequence[str], loss_runs: int = 0
) -> dict[str, Any]:
    samples = sample_messages()
    result: dict[str, Any] = {
        "schema": "lola.bench_ipc/1",
        "machine": machine(),
        "count": count,
        "period_s": period,
        "transport": transport,
        "codec": _codec_cost(samples, max(20, min(count, 500))),
        "zenoh": {},
    }
    with tempfile.TemporaryDirectory(prefix="lola-ipc-") as run_dir:
        for lowlatency in (False, True):
            for name in cases:
                payload = msgs.encode(samples[name])
                where: Any = run_dir if transport == "unix" else _free_port_base()
                case = f"{name}/{'lowlatency' if lowlatency else 'default'}"
                r = _run_zenoh(payload, lowlatency, count, period, where)
                r["bytes"] = len(payload) + _HEADER.size
                result["zenoh"][case] = r
    result["shm_bus"] = _run_shm_bus(count, period)
    if loss_runs:
        result["recorder_kill"] = _recorder_loss(loss_runs)
    return result


def _free_port_base() -> int:
    """Two consecutive free tcp ports on 127.0.0.1 (the base is returned)."""
    import socket

    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base >= 65535:
            continue
        with socket.socket() as s2:
            try:
                s2.bind(("127.0.0.1", base + 1))
            except OSError:
                continue
        return base
    raise RuntimeError("no two consecutive free tcp ports found")


def _print_text(r: dict[str, Any]) -> None:
    m = r["machine"]
    print(
        f"machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), Linux "
        f"{m['kernel']}, Python {m['python']}"
    )
    print(
        f"{r['count']} messages per case, one every {r['period_s'] * 1e3:g} ms, zenoh over "
        f"{r['transport']}"
    )
    print()
    print(
        f"{'case':28s} {'bytes':>7s} {'recv':>6s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>8s} "
        f"{'rx CPU us/msg':>14s}"
    )
    for case, z in r["zenoh"].items():
        lat = z["latency_us"]
        print(
            f"zenoh {case:22s} {z['bytes']:7d} {z['received']:6d} {lat['p50']:8.1f} "
            f"{lat['p99']:8.1f} "
            f"{lat['max']:8.1f} {z['rx_cpu_us_per_msg']:14.1f}"
        )
    shm = r["shm_bus"]
    if isinstance(shm, dict):
        lat = shm["latency_us"]
        print(
            f"{'shm bus':28s} {'':>7s} {shm['received']:6d} {lat['p50']:8.1f} {lat['p99']:8.1f} "
            f"{lat['max']:8.1f}"
        )
    else:
        print(f"shm bus: not measured ({shm})")
    if "recorder_kill" in r:
        k = r["recorder_kill"]
        print(
            f"recorder kill -9 ({k['runs']} runs at {k['rate_hz']:g} msg/s): loss window median "
            f"{k['loss_window_ms']['median']:.0f} ms, max {k['loss_window_ms']['max']:.0f} ms; "
            f"lost messages median {k['lost_messages']['median']:g}, max "
            f"{k['lost_messages']['max']}"
        )
    print()
    for name, c in r["codec"].items():
        print(
            f"codec {name:10s} {c['bytes']:7d} B   encode+validate {c['encode_us']:7.1f} us   "
            f"decode+validate {c['decode_us']:7.1f} us"
        )


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="lola bench ipc", description=__doc__.splitlines()[0])
    p.add_argument(
        "--count", type=int, default=1000, help="measured messages per case (default 1000)"
    )
    p.add_argument(
        "--period", type=float, default=0.002, help="seconds between messages (default 0.002)"
    )
    p.add_argument(
        "--transport", choices=("unix", "tcp"), default="unix", help="unix sockets or tcp/127.0.0.1"
    )
    p.add_argument(
        "--case",
        action="append",
        choices=("small", "telemetry"),
        help="payload kind (default both)",
    )
    p.add_argument(
        "--recorder-loss",
        type=int,
        default=0,
        metavar="RUNS",
        help="also kill the recorder process with SIGKILL RUNS times and measure what is lost",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    args = p.parse_args(list(argv) if argv is not None else None)
    if args.count < 2:
        p.error("--count must be at least 2")
    if not 0.0 < args.period <= 1.0:
        p.error("--period must be in (0, 1] s")
    if args.recorder_loss < 0:
        p.error("--recorder-loss must be >= 0")
    r = run(
        args.count,
        args.period,
        args.transport,
        args.case or ["small", "telemetry"],
        args.recorder_loss,
    )
    if args.json:
        json.dump(r, sys.stdout, indent=2)
        print()
    else:
        _print_text(r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
