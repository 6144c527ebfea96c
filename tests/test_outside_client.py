"""An independent client publishes an obstacle next to perception into a running group.

The client is the documentation's example, ``docs/examples/publish_obstacle.py``: plain zenoh and
msgpack, started as its own process with every project package made unimportable, joining the
realtime group (``lola launch``, tests/fault_group.py) after its start and learning t0 from the
repeated ``lola/sys/start``. It publishes one SSV bar across the right foot's path at 20 Hz as
source ``eco`` while perception publishes its own (empty) snapshots at 20 Hz. The issue's case:
with the newest snapshot of any source, perception's kept replacing it (absent in 52.8 % of the
controller's cycles). Checked from the recording alone: the controller held the obstacle in every
cycle of the client's lifetime and dropped it 0.5 s after the client's last snapshot (the source
expired), the SSTA planned the crossing around it, the walk succeeded, nothing was rejected and no
id conflicted.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys

import numpy as np
from fault_group import ROOT, trial

from deploy.record.mcap_read import Recording
from rt_core import messages as msgs
from rt_core.world.obstacle_watch import OBSTACLE_MAX_AGE

EXAMPLE = ROOT / "docs" / "examples" / "publish_obstacle.py"
#: the project's packages: none of them may be imported by the client
PROJECT = ("rt_core", "planner", "simhost", "perception_stub", "deploy", "tests")
#: runs the example with the project's packages blocked: an import of one raises ImportError
BLOCKED_RUN = f"""
import importlib.abc, runpy, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {PROJECT!r}:
            raise ImportError("the outside client imported the project: " + name)
sys.meta_path.insert(0, Block())
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""
WALK = """
name = "outside_client"
description = "an outside client's obstacle across the right foot's path: 6 steps on flat ground"
[walk]
steps = 6
step_length = 0.30
step_time = 1.0
"""
BAR = ["--line", "1.05", "-0.22", "0.04", "1.05", "-0.02", "0.04", "--radius", "0.04"]
T_FROM, T_UNTIL = 2.5, 7.0  # group time of the client's first and last snapshots
LAG = 0.05  # s the controller may take to hold a new snapshot (bridge, pipe, one cycle)


def test_the_example_client_imports_only_zenoh_msgpack_and_the_standard_library():
    tree = ast.parse(EXAMPLE.read_text())
    names = {
        a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    names |= {
        n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
    }
    assert names - {"__future__"} <= set(sys.stdlib_module_names) | {"zenoh", "msgpack"}, names


def test_an_outside_client_obstacle_is_held_in_every_cycle_next_to_perception(tmp_path):
    clients: list[subprocess.CompletedProcess] = []

    def publish(run) -> float:
        run.until_time(0.3)  # a late joiner: the launcher's first start messages are gone
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        argv = [sys.executable, "-c", BLOCKED_RUN, str(EXAMPLE), "--run-dir", str(run.run_dir)]
        argv += ["--source", "eco", "--id", "eco-bar", *BAR, "--rate", "20"]
        argv += ["--from", str(T_FROM), "--until", str(T_UNTIL)]
        clients.append(
            subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
        )
        return T_UNTIL

    out = trial(tmp_path, publish, scenario=WALK)
    client = clients[-1]
    assert client.returncode == 0, client.stderr
    assert "published" in client.stdout and "rejected" not in client.stdout, client.stdout
    assert out.returncode == 0, out.err
    r = out.report

    eco, cycles = [], []
    for m in Recording(out.run.record).messages([msgs.KEY_OBSTACLES, msgs.KEY_TELEMETRY]):
        if m.topic == msgs.KEY_OBSTACLES:
            if m.data["source"] == "eco":
                eco.append(m.data["t"])
        else:
            cycles += zip(m.data["t_cycle"], m.data["obstacles"])
    t, held = np.array(cycles).T
    first, last = min(eco), max(eco)
    assert len(eco) >= 0.9 * 20 * (T_UNTIL - T_FROM), len(eco)
    life = (t >= first + LAG) & (t <= last)
    presence = float(np.mean(held[life] == 1))
    print(f"eco: {len(eco)} snapshots in {first:.3f}..{last:.3f} s; held in {presence:.1%} of the")
    print(f"  {int(life.sum())} cycles of its lifetime; inputs {r['inputs']}; least SSV distance")
    print(f"  {r['collisions']['min_obstacle_distance_m']:.4f} m")
    assert life.sum() > 1500 and presence == 1.0, presence
    # before the client and once its last snapshot is older than the age limit: perception's empty
    # set only (the source expired; perception, the newest source, is fresh)
    assert np.all(held[t < first] == 0)
    gone = t > last + OBSTACLE_MAX_AGE + LAG
    assert gone.sum() > 500 and np.all(held[gone] == 0)
    # the SSTA planned the crossing around it; the walk succeeded; nothing rejected, no conflict
    assert any(d["obstacle"] == "eco-bar" and d["right"] == "over" for d in r["ssta"]), r["ssta"]
    assert r["success"], r["walking"]
    assert r["inputs"]["rejected"] == 0, r["inputs"]
    assert r["inputs"]["obstacle_conflicts"] == 0
    assert r["inputs"]["obstacle_sources"]["eco"] == len(eco)
    for role in ("controller", "planner", "simhost"):
        assert not out.final_status(role).get("rejected"), out.final_status(role)
