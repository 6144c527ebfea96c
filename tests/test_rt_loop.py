"""The periodic loop's deadline arithmetic and overrun policy (on a scripted clock and on the real
monotonic clock) and the real-time setup with its fallback, each checked by what the kernel
reports."""

from __future__ import annotations

import multiprocessing as mp
import os
import time

import numpy as np
import pytest

from rt_core.rt_loop import (
    PeriodicLoop,
    configure_realtime,
    cpu_resume_latency,
    measure_loop,
    percentiles_us,
    set_cpu_resume_latency,
)

SPAWN = mp.get_context("spawn")
P = 2_000_000  # ns
SPIN = 300_000  # ns


class ScriptedTime:
    """A monotonic clock moving 1 ns per reading, by the sleeps and by the cycle's scripted work."""

    def __init__(self, t0: int = 10**12, oversleep: int = 10_000) -> None:
        self.t = t0
        self.oversleep = oversleep
        self.extra_sleep: dict[int, int] = {}  # sleep call number (1-based) -> additional oversleep
        self.sleeps = 0

    def clock(self) -> int:
        self.t += 1
        return self.t

    def sleep_until(self, target: int) -> None:
        self.sleeps += 1
        self.t = max(self.t, target) + self.oversleep + self.extra_sleep.pop(self.sleeps, 0)


def _loop(ft: ScriptedTime, stages=("a", "b")) -> PeriodicLoop:
    return PeriodicLoop(
        P * 1e-9,
        stages=stages,
        spin_s=SPIN * 1e-9,
        capacity=64,
        clock=ft.clock,
        sleep_until=ft.sleep_until,
    )


def test_steady_cycles_wake_on_their_deadlines_and_time_each_stage():
    ft = ScriptedTime()
    loop = _loop(ft)

    def cycle(c):
        ft.t += 100_000
        c.mark("a")
        ft.t += 200_000
        c.mark("b")

    start = ft.t + P
    st = loop.run(cycle, cycles=5, start_ns=start)
    n = 5
    assert list(loop.deadline_ns[:n]) == [start + k * P for k in range(n)]
    lat = loop.wake_ns[:n] - loop.deadline_ns[:n]
    assert np.all(lat >= 0) and np.all(lat < 10)  # woken by the spin, a few clock readings after
    assert np.all(np.abs(loop.stage_ns[:n, 0] - 100_000) < 10)
    assert np.all(np.abs(loop.stage_ns[:n, 1] - 200_000) < 10)
    assert np.all(np.abs((loop.end_ns - loop.wake_ns)[:n] - 300_000) < 10)
    # the sleep ends `oversleep` after D - spin; the rest of the window is spun
    assert np.all(np.abs(loop.spin_ns_ring[:n] - (SPIN - ft.oversleep)) < 10)
    assert st.cycles == 5 and st.deadline_misses == 0 and st.overruns == 0
    assert st.period_us["p50"] == pytest.approx(2000.0, abs=0.01)


def test_a_slow_cycle_counts_the_deadlines_it_covered_and_realigns_without_catching_up():
    ft = ScriptedTime()
    loop = _loop(ft)
    starts: list[int] = []

    def cycle(c):
        starts.append(ft.t)
        ft.t += int(2.5 * P) if c.index == 3 else 300_000

    start = ft.t + P
    st = loop.run(cycle, cycles=8, start_ns=start)
    grid = (loop.deadline_ns[:8] - start) // P
    assert list(grid) == [0, 1, 2, 3, 6, 7, 8, 9]  # D3 + 2.5 P ends past D4 and D5: both skipped
    assert list(loop.missed[:8]) == [0, 0, 0, 2, 0, 0, 0, 0]
    assert st.deadline_misses == 2 and st.overruns == 1
    assert starts[4] >= start + 6 * P  # no back-to-back catch-up cycle after the slow one


def test_a_late_wake_up_runs_the_cycle_at_once_and_counts_what_it_overran():
    ft = ScriptedTime()
    ft.extra_sleep[3] = int(1.35 * P)  # the third sleep (cycle 2's) is preempted for 1.35 periods
    loop = _loop(ft)
    start = ft.t + P
    st = loop.run(lambda c: None, cycles=5, start_ns=start)
    late = loop.wake_ns[2] - loop.deadline_ns[2]
    assert abs(late - (-SPIN + ft.oversleep + int(1.35 * P))) < 10
    assert list((loop.deadline_ns[:5] - start) // P) == [0, 1, 2, 4, 5]
    assert st.deadline_misses == 1


def test_ending_just_before_the_next_deadline_is_no_miss_and_just_after_is_one():
    ft = ScriptedTime()
    loop = _loop(ft)

    def cycle(c):
        ft.t = c.deadline_ns + P + (-50 if c.index == 0 else 50 if c.index == 1 else -P + 1000)

    start = ft.t + P
    loop.run(cycle, cycles=3, start_ns=start)
    assert list(loop.missed[:3]) == [0, 1, 0]
    assert list((loop.deadline_ns[:3] - start) // P) == [0, 1, 3]


def test_duration_and_stop_end_the_loop():
    ft = ScriptedTime()
    loop = _loop(ft)
    assert loop.run(None, duration_s=10 * P * 1e-9, start_ns=ft.t + P).cycles == 10
    loop2 = _loop(ScriptedTime())
    assert loop2.run(lambda c: loop2.stop() if c.index == 4 else None, cycles=100).cycles == 5


def test_ring_keeps_the_newest_cycles_and_totals_keep_counting():
    ft = ScriptedTime()
    loop = PeriodicLoop(
        P * 1e-9,
        stages=(),
        spin_s=SPIN * 1e-9,
        capacity=8,
        clock=ft.clock,
        sleep_until=ft.sleep_until,
    )
    start = ft.t + P
    st = loop.run(None, cycles=20, start_ns=start)
    assert st.cycles == 20 and st.window == 8
    assert sorted((loop.deadline_ns - start) // P) == list(range(12, 20))


def test_real_clock_overrun_policy_against_the_cycles_own_timestamps():
    """On time.monotonic_ns: the grid, no early start, realignment to the first future deadline."""
    loop = PeriodicLoop(P * 1e-9, stages=(), spin_s=SPIN * 1e-9, capacity=64)
    t_start: list[int] = []
    t_end: list[int] = []

    def cycle(c):
        t_start.append(time.monotonic_ns())
        if c.index == 4:
            time.sleep(2.5 * P * 1e-9)
        t_end.append(time.monotonic_ns())

    st = loop.run(cycle, cycles=12)
    n = 12
    D, E, m = loop.deadline_ns[:n], loop.end_ns[:n], loop.missed[:n]
    assert np.all((D - D[0]) % P == 0)  # every deadline on the grid
    assert all(t_start[k] >= D[k] for k in range(n))  # never before the deadline
    for k in range(n - 1):
        assert t_end[k] <= E[k] <= t_start[k + 1]
        assert D[k + 1] > E[k]  # the next deadline is in the future when the cycle ends ...
        assert D[k + 1] - P <= E[k]  # ... and it is the first such grid point
        assert D[k + 1] - D[k] == (m[k] + 1) * P
    assert m[4] >= (t_end[4] - D[4]) // P >= 2  # slept 2.5 periods: at least two deadlines missed
    assert st.deadline_misses == int(m.sum())


def test_bad_loop_parameters_are_named():
    with pytest.raises(ValueError, match="period_s must be a positive"):
        PeriodicLoop(0.0)
    with pytest.raises(ValueError, match="spin_s must be in"):
        PeriodicLoop(0.002, spin_s=0.002)
    with pytest.raises(ValueError, match="distinct"):
        PeriodicLoop(0.002, stages=("ik", "ik"))
    with pytest.raises(ValueError, match="cycles must be"):
        PeriodicLoop(0.002).run(None, cycles=-1)
    ft = ScriptedTime()
    loop = _loop(ft)
    with pytest.raises(KeyError, match="unknown stage 'rca'; the loop declares \\['a', 'b'\\]"):
        loop.run(lambda c: c.mark("rca"), cycles=1)


def test_percentiles_of_known_values():
    v = np.arange(1, 1001, dtype=np.int64) * 1000  # 1 .. 1000 us
    p = percentiles_us(v)
    assert p["p50"] == pytest.approx(500.5) and p["max"] == 1000.0
    assert p["p99"] == pytest.approx(990.01) and p["p999"] == pytest.approx(999.001)


def test_measure_loop_restores_the_process():
    import gc

    rep = measure_loop(None, 0.002, 0.05, priority=0, lock_memory=False, warmup_cycles=2)
    assert rep.stats.cycles + rep.stats.deadline_misses >= 25
    assert rep.realtime["policy"] == "SCHED_OTHER"
    assert gc.isenabled()
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


# ------------------------------------------------------------------------- real-time setup


def _vmlck_kb() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    return -1


def _holds_dma_latency() -> bool:
    for fd in os.listdir("/proc/self/fd"):
        try:
            if os.readlink(f"/proc/self/fd/{fd}") == "/dev/cpu_dma_latency":
                return True
        except OSError:
            pass
    return False


def _observe() -> dict:
    import gc

    return {
        "policy": os.sched_getscheduler(0),
        "priority": os.sched_getparam(0).sched_priority,
        "cpus": sorted(os.sched_getaffinity(0)),
        "gc": gc.isenabled(),
        "vmlck_kb": _vmlck_kb(),
        "dma": _holds_dma_latency(),
        "idle": {c: cpu_resume_latency(c) for c in sorted(os.sched_getaffinity(0))},
    }


def _policy_of_a_forked_child() -> int:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.write(w, str(os.sched_getscheduler(0)).encode())
        os._exit(0)
    os.close(w)
    policy = int(os.read(r, 64))
    os.close(r)
    os.waitpid(pid, 0)
    return policy


def _rt_child(cpu: int, priority: int, drop_privileges: bool, out) -> None:
    import warnings

    try:
        if drop_privileges and os.getuid() == 0:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            s = configure_realtime(cpu, priority)
        during = _observe()
        during["child_policy"] = _policy_of_a_forked_child()
        cycles = PeriodicLoop(0.002, stages=()).run(None, cycles=20).cycles
        applied = s.as_dict()
        s.restore()
        out.put(
            {
                "settings": applied | {"warnings": [str(x.message) for x in w]},
                "during": during,
                "after": _observe(),
                "cycles": cycles,
                "uid": os.getuid(),
            }
        )
    except BaseException as exc:
        out.put({"error": f"{type(exc).__name__}: {exc}"})


def _in_child(*args) -> dict:
    q = SPAWN.Queue()
    p = SPAWN.Process(target=_rt_child, args=(*args, q))
    p.start()
    res = q.get(timeout=60)
    p.join(10)
    assert "error" not in res, res.get("error")
    return res


def test_configure_realtime_applies_fifo_pinning_mlock_gc_and_idle_poll():
    cpu = max(os.sched_getaffinity(0))
    before = cpu_resume_latency(cpu)
    res = _in_child(cpu, 10, False)
    if any("SCHED_FIFO" in w for w in res["settings"]["warnings"]):
        pytest.skip("SCHED_FIFO not permitted here (the fallback is tested separately)")
    d = res["during"]
    assert d["policy"] == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK and d["priority"] == 10
    assert d["child_policy"] == os.SCHED_OTHER  # helpers it starts do not inherit the priority
    assert d["cpus"] == [cpu]
    assert d["gc"] is False
    assert d["vmlck_kb"] > 0
    if before is None:  # no per-CPU idle constraint here: the global request instead
        assert d["dma"] is True
    else:  # only the loop's CPU stops idling (the global request would make every CPU poll)
        assert (
            d["dma"] is False
            and d["idle"][cpu] == "n/a"
            and res["settings"]["idle_poll_cpu"] == cpu
        )
    assert res["cycles"] == 20
    a = res["after"]
    assert (
        a["policy"] == os.SCHED_OTHER
        and a["vmlck_kb"] == 0
        and a["dma"] is False
        and a["gc"] is True
    )
    assert len(a["cpus"]) == len(os.sched_getaffinity(0))
    assert cpu_resume_latency(cpu) == before  # restored


def _dma_child(out) -> None:
    s = configure_realtime(None, 0, lock_memory=False)
    during = _holds_dma_latency()
    s.restore()
    out.put(
        {
            "during": during,
            "after": _holds_dma_latency(),
            "idle_poll_cpu": s.as_dict()["idle_poll_cpu"],
        }
    )


def test_configure_realtime_unpinned_holds_the_global_dma_latency_request():
    if not os.access("/dev/cpu_dma_latency", os.W_OK):
        pytest.skip("/dev/cpu_dma_latency not writable here")
    q = SPAWN.Queue()
    p = SPAWN.Process(target=_dma_child, args=(q,))
    p.start()
    res = q.get(timeout=60)
    p.join(10)
    assert res == {"during": True, "after": False, "idle_poll_cpu": None}


def test_configure_realtime_falls_back_with_warnings_when_not_permitted():
    cpu = max(os.sched_getaffinity(0))
    # a group killed with -9 earlier (a test, a session) can leave the CPU at 'n/a'; the check
    # below needs a baseline the unprivileged child could not have written
    before = baseline = cpu_resume_latency(cpu)
    if before == "n/a":
        if set_cpu_resume_latency(cpu, "0") is not None:
            pytest.skip("the CPU's idle states are off and cannot be turned on here")
        baseline = "0"
    try:
        res = _in_child(cpu, 10, True)
    finally:
        if before is not None:
            set_cpu_resume_latency(cpu, before)
    if res["uid"] == 0:
        pytest.skip("could not drop privileges")
    s, d = res["settings"], res["during"]
    assert s["policy"] == "SCHED_OTHER" and d["policy"] == os.SCHED_OTHER
    assert any("SCHED_FIFO priority 10 not permitted" in w for w in s["warnings"])
    assert (
        any(
            (
                "/dev/cpu_dma_latency not writable" in w
                or "pm_qos_resume_latency_us not writable" in w
            )
            for w in s["warnings"]
        )
        and not d["dma"]
    )
    assert d["idle"][cpu] == baseline != "n/a"  # nothing changed
    assert s["mlockall"] == (d["vmlck_kb"] > 0)
    assert d["cpus"] == [cpu]  # pinning one's own process needs no privilege
    assert res["cycles"] == 20  # the loop still runs


def test_configure_realtime_rejects_bad_arguments():
    with pytest.raises(ValueError, match="priority must be 0 \\(no SCHED_FIFO\\) or 1..99"):
        configure_realtime(None, 100)
    with pytest.raises(TypeError, match="priority must be an int"):
        configure_realtime(None, True)
    with pytest.raises(ValueError, match="cpu 4096 is not one this process may run on"):
        configure_realtime(4096, 0)
