"""``lola bench loop``: the hard 2 ms loop's timing here, bare and with work, and the bus latency.

In one invocation, each in a fresh process (so that real-time settings never leak between runs):

- the *bare* loop: the real scheduling (sleep until the spin window, spin to the deadline) with
  no work; its wake latency is the machine's floor;
- the *work* loop: the same with a representative cycle, by default a synthetic controller cycle
  whose stages do numpy work of the controller's kind (matrix products, segment distances, a
  damped least-squares solve), a real shm-bus read and write and a msgpack telemetry pack,
  scaled to about ``--work-us`` microseconds;
- the *controller* loop: the real controller cycle walking the flat scenario in MuJoCo, the
  simulation stepped in the same cycle as its own stage (``ControllerCycle``);
- optionally (``--compare-sched``) all of them again without SCHED_FIFO;
- the actuator bus's one-way latency: a writer process (the simhost's role, on another CPU,
  SCHED_OTHER unless ``--writer-rt``) publishes a state every period, the reader (the controller's
  role, pinned, SCHED_FIFO) sleeps on the FIFO and takes a consistent copy
  (``deploy.bench.ipc.measure_one_way_latency``).

To time the real controller cycle, call ``rt_core.rt_loop.measure_loop(cycle_fn, period_s,
duration_s, stages=..., cpu=..., priority=...)`` with a function that calls ``cycle.mark(stage)``
after each stage.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from rt_core.controller.walking_controller import DETAIL_STAGES
from rt_core.rt_loop import DEFAULT_STAGES, Cycle, configure_realtime, measure_loop, percentiles_us

SCHEMA = "lola.bench.loop/1"

# ---------------------------------------------------------------------------------------------
# the synthetic controller cycle
# ---------------------------------------------------------------------------------------------


class SyntheticCycle:
    """A stand-in for the controller cycle: the right kind of work per stage, scaled by ``reps``.

    - bus_read: a seqlock read of the state block (in-process bus, same code as the real one);
    - estimation: 24x24 products and a 6x6 solve (floating base from leg kinematics);
    - rca: point-segment distances between 20 robot and 10 obstacle segments (SSV pairs);
    - ik: a damped least-squares step on a 30x30 task Jacobian;
    - bus_write: a seqlock write of the command block;
    - publish: msgpack packing of a telemetry record.
    """

    stages = DEFAULT_STAGES

    def __init__(self, reps: int = 1, seed: int = 0) -> None:
        import msgpack

        from rt_core.bus.segment import ShmBus, new_run_id

        self.reps = max(1, int(reps))
        rng = np.random.default_rng(seed)
        self._bus = ShmBus.create(new_run_id())
        self._sim = self._bus.sim_side()
        self._ctl = self._bus.controller_side()
        self._sim.publish_state(wake=False)
        self._pack = msgpack.Packer()
        self.A = rng.standard_normal((24, 24))
        self.B = rng.standard_normal((24, 24))
        self.M6 = rng.standard_normal((6, 6)) + 6 * np.eye(6)
        self.p0 = rng.standard_normal((20, 1, 3))
        self.d = rng.standard_normal((20, 1, 3))
        self.obst = rng.standard_normal((1, 10, 3))
        self.J = rng.standard_normal((30, 30))
        self.e = rng.standard_normal(30)

    def __call__(self, cycle: Cycle) -> None:
        ctl = self._ctl
        ctl.read_state()
        cycle.mark("bus_read")
        for _ in range(self.reps):
            x = self.A @ self.B @ ctl.state["q"]
            np.linalg.solve(self.M6, x[:6])
        cycle.mark("estimation")
        for _ in range(self.reps):
            w = self.obst - self.p0
            t = np.clip((w * self.d).sum(-1) / (self.d * self.d).sum(-1), 0.0, 1.0)
            dist = np.linalg.norm(w - t[..., None] * self.d, axis=-1)
            float(dist.min())
        cycle.mark("rca")
        for _ in range(self.reps):
            J = self.J
            qd = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(30), self.e)
        cycle.mark("ik")
        ctl.command["q_ref"][:] = qd[:24]
        ctl.publish_command(wake=False)
        cycle.mark("bus_write")
        self._pack.pack(
            {"t": float(ctl.state["sim_time"]), "i": cycle.index, "d": float(dist.min())}
        )
        cycle.mark("publish")

    def close(self) -> None:
        self._bus.close()


def calibrate_reps(target_s: float, trials: int = 200) -> int:
    """Repetitions that make the synthetic cycle take about ``target_s`` (median of ``trials``)."""
    probe = SyntheticCycle(reps=1)
    try:
        times = []
        for _ in range(trials):
            t0 = time.perf_counter_ns()
            probe(_NullCycle())  # type: ignore[arg-type]
            times.append(time.perf_counter_ns() - t0)
    finally:
        probe.close()
    unit = float(np.median(times))
    return max(1, int(round(target_s * 1e9 / unit)))


class _NullCycle:
    index = 0

    def mark(self, stage: str) -> None:
        pass


# ---------------------------------------------------------------------------------------------
# child processes
# ---------------------------------------------------------------------------------------------


class ControllerCycle:
    """The real controller cycle (estimation, reference, foothold correction, stabilizer, RCA
    distances, IK and the feed-forwards, each its own stage: ``DETAIL_STAGES``; ``control`` is the
    rest of the controller's call) on the flat walk, with the MuJoCo simulation stepped in the same
    cycle as its own stage ``sim`` (the process group steps it in the simhost process instead), so
    the robot really walks while it is timed."""

    STAGES = ("sense",) + DETAIL_STAGES + ("control", "sim")

    def __init__(self) -> None:
        from deploy.lockstep import LockstepRun, RunOptions
        from rt_core.world.scenario import load_scenario

        self.run = LockstepRun(RunOptions(load_scenario("flat"), stand_after=1e4))
        self.k = 0

    def __call__(self, cycle: Cycle) -> None:
        r, t = self.run, self.k * self.run.dt
        r._request_plans(t)
        s = r.host.sensors()
        cycle.mark("sense")
        ctrl = r.controller
        cmd = ctrl.cycle(t, s.q, s.qd, s.ft, s.imu_quat, s.gyro)
        cycle.split("control", tuple(zip(DETAIL_STAGES, ctrl.stage_detail_s.tolist())))
        r.host.step(cmd.q, cmd.qd, cmd.mode)
        cycle.mark("sim")
        self.k += 1

    def close(self) -> None:
        pass


def _run_loop_child(kind: str, opts: dict[str, Any], out: mp.queues.Queue[Any]) -> None:
    try:
        fn = None
        extra: dict[str, Any] = {}
        stages = DEFAULT_STAGES
        if kind == "work":
            reps = calibrate_reps(opts["work_us"] * 1e-6)
            fn = SyntheticCycle(reps=reps)
            extra = {"work_reps": reps}
        elif kind == "controller":
            fn = ControllerCycle()
            stages = ControllerCycle.STAGES
        try:
            rep = measure_loop(
                fn,
                opts["period_s"],
                opts["duration_s"],
                stages=stages,
                spin_s=opts["spin_s"],
                cpu=opts["cpu"],
                priority=opts["priority"],
            )
        finally:
            if fn is not None:
                fn.close()
        out.put({"ok": True, **extra, **rep.as_dict()})
    except BaseException as exc:  # report to the parent instead of dying silently
        out.put({"ok": False, "error": f"{type(exc).__name__}: {exc}"})


def _run_bus_child(opts: dict[str, Any], out: mp.queues.Queue[Any]) -> None:
    try:
        from deploy.bench.ipc import measure_one_way_latency

        settings = configure_realtime(opts["cpu"], opts["priority"], lock_memory=False)
        applied = settings_dict(settings, opts)
        try:
            count = max(10, int(opts["duration_s"] / opts["period_s"]))
            lat = np.asarray(
                measure_one_way_latency(
                    count,
                    opts["period_s"],
                    writer_cpu=opts["writer_cpu"],
                    writer_priority=opts["writer_priority"],
                )
            )
        finally:
            settings.restore()
        out.put(
            {
                "ok": True,
                "sent": count,
                "received": int(lat.size),
                "realtime": applied,
                "latency_us": percentiles_us(lat * 1e9),
            }
        )
    except BaseException as exc:
        out.put({"ok": False, "error": f"{type(exc).__name__}: {exc}"})


def settings_dict(settings: Any, opts: dict[str, Any]) -> dict[str, Any]:
    d = settings.as_dict()
    d["requested"] = {"cpu": opts["cpu"], "priority": opts["priority"]}
    return d


def _in_child(target: Any, *args: Any, timeout_s: float) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=target, args=(*args, q))
    p.start()
    try:
        res = q.get(timeout=timeout_s)
    except Exception:
        res = {"ok": False, "error": f"child did not answer within {timeout_s:.0f} s"}
    p.join(timeout=10)
    if p.is_alive():
        p.kill()
        p.join()
    return res


# ---------------------------------------------------------------------------------------------
# machine
# ---------------------------------------------------------------------------------------------


def machine_info() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith(("model name", "hardware", "cpu model")):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    u = os.uname()
    info = {
        "cpu_model": model,
        "cpus": os.cpu_count(),
        "cpus_allowed": sorted(os.sched_getaffinity(0)),
        "kernel": f"{u.sysname} {u.release}",
        "kernel_version": u.version,
        "machine": u.machine,
        "python": platform.python_version(),
    }
    for key, path in (
        ("rt_runtime_us", "/proc/sys/kernel/sched_rt_runtime_us"),
        ("rt_period_us", "/proc/sys/kernel/sched_rt_period_us"),
    ):
        try:
            info[key] = int(open(path).read())
        except (OSError, ValueError):
            pass
    return info


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lola bench loop", description=__doc__.splitlines()[0])
    p.add_argument(
        "--duration", type=float, default=3.0, metavar="S", help="seconds per loop run (default 3)"
    )
    p.add_argument("--period-ms", type=float, default=2.0, help="loop period, ms (default 2)")
    p.add_argument(
        "--spin-us",
        type=float,
        default=300.0,
        help="spin window before each deadline, us (default 300)",
    )
    p.add_argument(
        "--work-us",
        type=float,
        default=300.0,
        help="synthetic cycle's compute time, us (default 300)",
    )
    p.add_argument(
        "--cpu",
        type=int,
        default=None,
        help="CPU to pin the loop to (default: the highest allowed)",
    )
    p.add_argument(
        "--priority", type=int, default=50, help="SCHED_FIFO priority, 0 for none (default 50)"
    )
    p.add_argument(
        "--compare-sched", action="store_true", help="also run both loops without SCHED_FIFO"
    )
    p.add_argument("--no-bus", action="store_true", help="skip the shm bus latency measurement")
    p.add_argument(
        "--no-controller",
        action="store_true",
        help="skip the real controller cycle (walking in MuJoCo)",
    )
    p.add_argument(
        "--writer-rt",
        action="store_true",
        help="run the bus latency writer (the simhost's role) under SCHED_FIFO too, on another CPU",
    )
    p.add_argument("--json", action="store_true", help="print JSON (schema lola.bench.loop/1)")
    return p


def _check_args(p: argparse.ArgumentParser, a: argparse.Namespace) -> None:
    if not 0 < a.duration <= 600:
        p.error(f"--duration must be in (0, 600] s, got {a.duration}")
    if not 0 < a.period_ms <= 1000:
        p.error(f"--period-ms must be in (0, 1000], got {a.period_ms}")
    if not 0 <= a.spin_us < a.period_ms * 1000:
        p.error(f"--spin-us must be in [0, period), got {a.spin_us}")
    if not 0 < a.work_us < a.period_ms * 1000:
        p.error(f"--work-us must be in (0, period), got {a.work_us}")
    allowed = sorted(os.sched_getaffinity(0))
    if a.cpu is not None and a.cpu not in allowed:
        p.error(f"--cpu {a.cpu} is not one this process may use: {allowed}")
    hi = os.sched_get_priority_max(os.SCHED_FIFO)
    if not 0 <= a.priority <= hi:
        p.error(f"--priority must be 0..{hi}, got {a.priority}")


def run(a: argparse.Namespace) -> dict[str, Any]:
    cpu = a.cpu if a.cpu is not None else max(os.sched_getaffinity(0))
    base = {
        "period_s": a.period_ms * 1e-3,
        "duration_s": a.duration,
        "spin_s": a.spin_us * 1e-6,
        "work_us": a.work_us,
        "cpu": cpu,
    }
    scheds = [a.priority] + ([0] if a.compare_sched and a.priority else [])
    runs = []
    for prio in scheds:
        for kind in ("bare", "work") + (() if a.no_controller else ("controller",)):
            opts = {**base, "priority": prio}
            res = _in_child(_run_loop_child, kind, opts, timeout_s=a.duration * 3 + 60)
            runs.append({"name": kind, "requested_priority": prio, **res})
    out: dict[str, Any] = {
        "schema": SCHEMA,
        "machine": machine_info(),
        "params": base,
        "runs": runs,
    }
    if not a.no_bus:
        others = sorted(set(os.sched_getaffinity(0)) - {cpu})
        opts = {
            **base,
            "priority": a.priority,
            "writer_cpu": others[0] if others else None,
            "writer_priority": a.priority if a.writer_rt else 0,
        }
        out["bus_one_way"] = _in_child(_run_bus_child, opts, timeout_s=a.duration * 3 + 60)
        out["bus_one_way"]["writer"] = {
            "cpu": opts["writer_cpu"],
            "priority": opts["writer_priority"],
        }
    return out


def _pct(d: dict[str, float]) -> str:
    return " / ".join(
        f"{d[k]:8.1f}" if d[k] >= 10 else f"{d[k]:8.2f}" for k in ("p50", "p99", "p999", "max")
    )


def format_text(res: dict[str, Any]) -> str:
    m, pr = res["machine"], res["params"]
    lines = [
        f"machine: {m['cpu_model']}, {m['cpus']} CPUs (allowed {m['cpus_allowed']}), {m['kernel']} "
        f"({m['kernel_version']}), Python {m['python']}; RT throttling "
        f"{m.get('rt_runtime_us')}/{m.get('rt_period_us')} us",
        f"loop: period {pr['period_s'] * 1e6:.0f} us, spin window {pr['spin_s'] * 1e6:.0f} us, "
        f"{pr['duration_s']:g} s per run, pinned to CPU {pr['cpu']}; times in us as p50 / p99 / "
        "p999 / max",
    ]
    for r in res["runs"]:
        head = f"{r['name']:>4} (priority {r['requested_priority']})"
        if not r.get("ok"):
            lines.append(f"{head}: FAILED {r.get('error')}")
            continue
        rt = r["realtime"]
        lines.append(
            f"{head}: {rt['policy']} prio {rt['priority']} cpus {rt['cpus']} mlockall "
            f"{rt['mlockall']} "
            f"gc_frozen {rt['gc_frozen']} dma_latency {rt['dma_latency_us']} idle_poll_cpu "
            f"{rt.get('idle_poll_cpu')} slack {rt['timer_slack_ns']} ns"
            + (f"; warnings: {'; '.join(rt['warnings'])}" if rt["warnings"] else "")
        )
        lines.append(
            f"     cycles {r['cycles']}, deadline misses {r['deadline_misses']} ({r['overruns']} "
            "overruns), "
            f"spin {r['spin_fraction'] * 100:.1f} % of the time, {r['preemptions']} preemptions, "
            f"steal {r['steal_ms']:.0f} ms"
            + (f", work reps {r['work_reps']}" if "work_reps" in r else "")
        )
        lines.append(f"     wake latency  {_pct(r['wake_latency_us'])}")
        lines.append(f"     period        {_pct(r['period_us'])}")
        if r["name"] in ("work", "controller"):
            lines.append(f"     compute       {_pct(r['compute_us'])}")
            for s, d in r["stage_us"].items():
                lines.append(f"       {s:<11} {_pct(d)}")
    bus = res.get("bus_one_way")
    if bus is not None:
        if bus.get("ok"):
            rt = bus["realtime"]
            w = bus["writer"]
            lines.append(
                f"shm bus one-way (writer process on cpu {w['cpu']} prio {w['priority']} -> FIFO "
                "wake -> "
                f"consistent copy; reader {rt['policy']} prio {rt['priority']} cpus {rt['cpus']}): "
                f"{bus['received']}/{bus['sent']} received"
            )
            lines.append(f"     latency       {_pct(bus['latency_us'])}")
        else:
            lines.append(f"shm bus one-way: FAILED {bus.get('error')}")
    return "\n".join(lines)


def main(argv: Sequence[str]) -> int:
    parser = build_parser()
    a = parser.parse_args(list(argv))
    _check_args(parser, a)
    res = run(a)
    print(json.dumps(res, indent=2) if a.json else format_text(res))
    failed = [r for r in res["runs"] if not r.get("ok")] + (
        [res["bus_one_way"]] if "bus_one_way" in res and not res["bus_one_way"].get("ok") else []
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
