"""``lola model [--json]``: a summary of the robot model and its SSV collision model."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pinocchio as pin


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON for tools")


def summary() -> dict:
    """Figures of the model as loaded by pinocchio (kinematics) and the SSV loader."""
    from rt_core.model.robot_model import ACTUATED_JOINTS, RobotModel

    robot = RobotModel.load()
    model, data = robot.model, robot.model.createData()
    q = robot.neutral()
    pin.centerOfMass(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    sole = data.oMf[robot.frame_id("r_sole")].translation
    kinds: dict[str, int] = {}
    for seg in robot.ssv.segments.values():
        for s in seg.ssvs:
            kinds[s.kind] = kinds.get(s.kind, 0) + 1
    lower, upper = np.degrees(robot.joint_lower), np.degrees(robot.joint_upper)
    return {
        "model_file": str(robot.mjcf_path),
        "ssv_file": robot.ssv.source,
        "actuated_dof": len(ACTUATED_JOINTS),
        "nq": model.nq,
        "nv": model.nv,
        "mass_kg": round(robot.mass, 6),
        "height_m": round(robot.standing_height(), 6),
        "com_height_zero_pose_m": round(float(data.com[0][2] - sole[2]), 6),
        "joints": [
            {"name": n, "min_deg": round(float(lo), 2), "max_deg": round(float(hi), 2)}
            for n, lo, hi in zip(ACTUATED_JOINTS, lower, upper)
        ],
        "segments": len(robot.ssv.segments),
        "ssv_elements": robot.ssv.element_count,
        "ssv_kinds": kinds,
        "self_pairs": len(robot.ssv.self_pairs),
        "obstacle_segments": list(robot.ssv.obstacle_segments),
    }


def run(args: argparse.Namespace) -> int:
    s = summary()
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"Lola-like robot model  {s['model_file']}")
    print(
        f"  actuated DoF     {s['actuated_dof']}  (nq "
        f"{s['nq']}, nv {s['nv']} with the floating base)"
    )
    print(f"  mass             {s['mass_kg']:.2f} kg")
    print(f"  height           {s['height_m']:.3f} m (zero pose, top of the collision model)")
    print(f"  CoM height       {s['com_height_zero_pose_m']:.3f} m (zero pose)")
    print(
        f"  SSV model        {s['segments']} segments, "
        f"{s['ssv_elements']} elements {s['ssv_kinds']}"
    )
    print(f"  self pairs       {s['self_pairs']} segment pairs")
    print(f"  obstacle pairs   segments {', '.join(s['obstacle_segments'])}")
    print("  joints (deg):")
    for j in s["joints"]:
        print(f"    {j['name']:<16} {j['min_deg']:8.1f} .. {j['max_deg']:7.1f}")
    return 0
