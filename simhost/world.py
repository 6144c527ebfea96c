"""The simulated world: the robot's MJCF, a floor, light and obstacle bodies, composed with MjSpec.

The robot file stays free of world things so that pinocchio loads exactly the robot. The floor
uses the contact bits documented in ``rt_core/model/build_mjcf.py`` (contype 8, conaffinity 4):
it touches every robot geom that carries the FLOORED bit and nothing else.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from rt_core.model.robot_model import ACTUATED_JOINTS, MJCF_FILE
from rt_core.model.spec import BIT_FLOOR, BIT_FLOORED

SpecHook = Callable[[mujoco.MjSpec], None]


@dataclass
class WorldIndex:
    """Addresses into MjModel/MjData arrays that the simulator host uses every step."""

    qpos_joints: np.ndarray  # qpos indices of the 24 actuated joints, ACTUATED_JOINTS order
    qvel_joints: np.ndarray
    actuators: np.ndarray  # actuator ids in ACTUATED_JOINTS order
    torso_body: int
    robot_bodies: np.ndarray  # ids of every body of the robot's tree
    sensor_slices: dict[str, slice]  # sensor name -> slice of sensordata


def build_world_spec(extra: SpecHook | None = None, timestep: float = 0.001) -> mujoco.MjSpec:
    """Robot + floor + light; ``extra`` may add obstacle bodies before compilation."""
    spec = mujoco.MjSpec.from_file(str(MJCF_FILE))
    spec.option.timestep = timestep
    world = spec.worldbody
    floor = world.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [0, 0, 0.05]
    floor.contype = BIT_FLOOR
    floor.conaffinity = BIT_FLOORED
    floor.friction = [1.0, 0.02, 0.002]
    floor.rgba = [0.8, 0.8, 0.8, 1]
    light = world.add_light()
    light.pos = [0, 0, 4]
    light.dir = [0, 0, -1]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    if extra is not None:
        extra(spec)
    return spec


def index_world(model: mujoco.MjModel) -> WorldIndex:
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ACTUATED_JOINTS]
    aids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ACTUATED_JOINTS]
    if min(jids) < 0 or min(aids) < 0:
        raise ValueError("the world model lacks some of the robot's joints or actuators")
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    robot_bodies = [b for b in range(model.nbody) if model.body_rootid[b] == torso]
    slices = {}
    for i in range(model.nsensor):
        adr, dim = model.sensor_adr[i], model.sensor_dim[i]
        slices[model.sensor(i).name] = slice(int(adr), int(adr + dim))
    return WorldIndex(
        qpos_joints=np.array([model.jnt_qposadr[j] for j in jids]),
        qvel_joints=np.array([model.jnt_dofadr[j] for j in jids]),
        actuators=np.array(aids),
        torso_body=torso,
        robot_bodies=np.array(robot_bodies),
        sensor_slices=slices,
    )
