"""The soak's whole-machine stall probe and the attribution of the loop's misses to stalls.

The probe is checked against a stall of known length: its process is stopped with SIGSTOP for
0.15 s (what a stall of the whole machine does to it) and must report one gap of that length.
The attribution is checked on hand-made telemetry: skipped cycles and late wake-ups inside and
outside given stall intervals.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from deploy.soak.stall_probe import GAP_S, attribute_misses, miss_times

PROBE_SCRIPT = """
import json, sys, time
from deploy.soak.stall_probe import StallProbe
p = StallProbe()
p.start()
print("ready", flush=True)
sys.stdin.readline()
print(json.dumps(p.stop()), flush=True)
"""


def test_the_probe_sees_a_stop_of_its_process_with_its_length():
    proc = subprocess.Popen(
        [sys.executable, "-c", PROBE_SCRIPT],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.3)
        t_stop = time.time()
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(0.15)
        os.kill(proc.pid, signal.SIGCONT)
        t_cont = time.time()
        time.sleep(0.2)
        out, _ = proc.communicate("stop\n", timeout=10)
    finally:
        proc.kill()
    gaps = json.loads(out.strip().splitlines()[-1])
    # the gaps over the stop (a stall of the VM itself may add others elsewhere: this machine has
    # them)
    over = [(a, b) for a, b in gaps if a < t_cont and b > t_stop]
    assert len(over) == 1, gaps
    a, b = over[0]
    assert b - a == pytest.approx(0.15, abs=0.03)
    assert t_stop - 0.01 <= a + 0.005 and b <= t_cont + 0.05  # where it happened, on the wall clock


def test_misses_are_the_skipped_cycles_and_the_late_wakeups():
    cycle = np.array([0, 1, 2, 6, 7, 8])  # cycles 3-5 skipped
    t = 0.002 * cycle
    wake = np.array([0, 0, 0, 0.0015, 0, 0.0005])  # cycle 6 woke 1.5 ms late; 0.5 ms is no miss
    got = miss_times(t, cycle, wake)
    np.testing.assert_allclose(got, [0.006, 0.008, 0.010, 0.012])


def test_misses_within_a_stall_are_told_from_the_others():
    t0_wall = 1000.0
    misses = np.array([1.000, 1.002, 1.004, 2.500, 3.0])  # a 3-cycle gap at 1 s, two lone misses
    # the second: no miss
    gaps = [(t0_wall + 0.999, t0_wall + 1.005), (t0_wall + 5.0, t0_wall + 5.1)]
    a = attribute_misses(misses, gaps, t0_wall, (0.0, 10.0))
    # after the run: not counted
    assert attribute_misses(misses, gaps, t0_wall, (0.0, 4.0)).stalls_seen == 1
    assert (a.total, a.in_stalls, a.outside) == (5, 3, 2)
    assert a.stalls_seen == 2 and a.stalls_with_misses == 1
    assert a.longest_stall_s == pytest.approx(0.1)
    assert GAP_S < 0.005  # a stall of 2.5 cycles and more is seen
