"""The planner process: ``python -m planner.main --run-dir D --scenario S``.

Answers the controller's ``lola/plan/request`` (step index, CoM state at the boundary) with the
step's plan on ``lola/plan/step`` and its timing on ``lola/plan/stats``; keeps the union over
sources of the ``lola/env/obstacles`` snapshots for SSTA (``rt_core.world.obstacle_union``, the
controller's rule). It polls its ring channels every millisecond: a plan is ready within a few
ms of the request (budget 20 ms).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
import traceback
from pathlib import Path

from planner.service import StepPlanner
from rt_core import messages as msgs
from rt_core.config import add_config_argument, resolve_config
from rt_core.group import GroupNode
from rt_core.process_startup import GcPolicy, collect_when_idle, start_process
from rt_core.walking.pattern import CoMState
from rt_core.walking.step_sequence import walk_command_from_spec
from rt_core.world.obstacle_union import obstacle_union
from rt_core.world.scenario import load_scenario

log = logging.getLogger("lola.planner")
IDLE_COLLECT_S = 2.0  # s without a plan after which the planner collects anyway (steps are shorter)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="planner", description=__doc__.splitlines()[0])
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--scenario", default="flat")
    p.add_argument("--no-ssta", action="store_true")
    add_config_argument(p)
    p.add_argument(
        "--cpu",
        type=int,
        default=None,
        help="run on this CPU (by default the launcher keeps it off the controller loop's CPU)",
    )
    args = p.parse_args(argv)
    # no automatic collection while planning: one collection after each answered request
    startup = start_process(
        "planner",
        gc_policy=GcPolicy.COLLECT_WHEN_IDLE,
        cpus=None if args.cpu is None else {args.cpu},
    )
    node = GroupNode("planner", args.run_dir)
    try:
        scenario = load_scenario(args.scenario)
        cfg = resolve_config(args.config, scenario.params)
        planner = StepPlanner(walk_command_from_spec(scenario.walk), config=cfg.planner)
        requests = node.subscribe(msgs.KEY_PLAN_REQUEST, 16)
        obstacles = node.subscribe(msgs.KEY_OBSTACLES_ALL, 16)  # snapshots and changes, in order
        startup.heap_built()
        node.status("ready")
        if node.wait_start() is None:
            node.close()
            return 0
        node.status("running")
        collected = time.monotonic()
        last: tuple | None = None  # (the last plan sent, the CoM state it started from)
        budget = cfg.planner.plan_budget

        def send(plan, plan_time: float, asked: float, i: int) -> None:
            t = node.now()
            # the planner's own output: encoded without re-validating it (2-3 ms of Python for a
            # 29 KB plan, on the controller's CPU); every receiver validates what it decodes
            node.session.put(
                msgs.KEY_PLAN_STEP, msgs.encode(plan.to_msg(stamp=t), None, check=False)
            )
            latency = max(0.0, t - asked)
            node.publish(
                msgs.KEY_PLAN_STATS,
                msgs.message(
                    "plan_stats",
                    t,
                    step_index=i,
                    plan_time=plan_time,
                    latency=latency,
                    late=latency > budget,
                ),
            )

        union = obstacle_union()  # the controller's rule: no planning around a refused snapshot
        while not node.stop_requested:
            for snap in node.receive(obstacles, msgs.KEY_OBSTACLES):
                refused = union.offer(snap, node.now())
                if refused is not None:
                    node.rejections.add(refused, refused.channel or msgs.KEY_OBSTACLES)
            update = union.update(node.now())
            for err in update.conflicts if update is not None else ():
                node.rejections.add(err, msgs.KEY_OBSTACLES)
            if update is not None and hasattr(planner, "set_obstacles") and not args.no_ssta:
                planner.set_obstacles(update.items)
                # the last plan sent, re-planned for what is new: before its step begins, or from
                # a revision time within it (StepPlanner.revise)
                now = node.now()
                if last is not None and now < last[0].t_touchdown:
                    rev = planner.revise(*last, now)
                    if rev is not None:
                        last = (rev.plan, last[1])
                        send(rev.plan, rev.plan_time, now, rev.plan.index)
            for req in node.receive(requests, msgs.KEY_PLAN_REQUEST):
                i = int(req["step_index"])
                if not 0 <= i < planner.n_plans:
                    node.rejections.add(
                        msgs.MessageError(
                            "out_of_range", f"step_index {i} not in [0, {planner.n_plans})"
                        ),
                        msgs.KEY_PLAN_REQUEST,
                    )
                    continue
                com = req["com"]
                state = (
                    None if i == 0 else CoMState.from_vectors(com["pos"], com["vel"], com["acc"])
                )
                held = {  # where the controller's plans put the feet: a refused revision shows
                    s: req["feet"][name]["pos"][:2] for s, name in (("r", "right"), ("l", "left"))
                }
                res = planner.plan(i, state, None if i == 0 else held)
                last = (res.plan, state)
                send(res.plan, res.plan_time, float(req["t"]), i)
                collect_when_idle()  # the next request is a step away
                collected = time.monotonic()
            if (
                time.monotonic() - collected > IDLE_COLLECT_S
            ):  # no requests (standing): the obstacle
                # the snapshots' garbage must still go
                collect_when_idle()
                collected = time.monotonic()
            node.tick()
            time.sleep(0.001)
    except Exception as exc:
        traceback.print_exc()
        node.close("failed", f"{type(exc).__name__}: {exc}")
        return 1
    node.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
