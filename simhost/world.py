"""The simulated world: the robot's MJCF, a floor, light and obstacle bodies, composed with MjSpec.

The robot file stays free of world things so that pinocchio loads exactly the robot. The floor
uses the contact bits documented in ``rt_core/model/build_mjcf.py`` (contype 8, conaffinity 4):
it touches every robot geom that carries the FLOORED bit and nothing else. What is only seen (the
floor's checker of ``CHECKER`` squares, a grey sky) changes nothing in the physics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from rt_core.model.robot_model import ACTUATED_JOINTS, MJCF_FILE
from rt_core.model.spec import BIT_FLOOR, BIT_FLOORED

SpecHook = Callable[[mujoco.MjSpec], None]
CHECKER = 0.25  # m: the side of one square of the floor's checker (a scale in the video and viewer)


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
    _add_looks(spec, floor, light)
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    if extra is not None:
        extra(spec)
    return spec


def _add_looks(spec: mujoco.MjSpec, floor: mujoco.MjsGeom, light: mujoco.MjsLight) -> None:
    """A checker on the floor and a sky, neutral greys so that colours stay the robot's (a
    slightly blue grey) and the obstacles'; the light from above and behind, the same everywhere
    (directional: a spot at the origin left the walk's end in the dark)."""
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    light.dir = [0.3, 0.4, -1.0]
    light.diffuse = [0.45, 0.45, 0.45]
    light.castshadow = False
    # the shadows: a spot 4 m above the robot that follows its centre of mass (a directional
    # light's shadow map stays where the model's centre is)
    spot = spec.body("torso").add_light(name="robot_spot")
    spot.mode = mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    spot.pos = [-0.8, -0.8, 3.5]
    spot.dir = [0.2, 0.2, -1.0]
    spot.cutoff = 60.0
    spot.diffuse = [0.35, 0.35, 0.35]
    spot.castshadow = True
    # the scale MuJoCo sizes the default view, the clip planes and the shadows by: the walking
    # area, not the obstacle pool's parked bodies 20 m below it (which made it 22 m: a viewer
    # that opened looking into the floor, and blurred, striped shadows)
    spec.stat.extent = 4.0
    spec.stat.center = [0.0, 0.0, 0.8]
    spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    tex = spec.add_texture(name="floor_checker", type=mujoco.mjtTexture.mjTEXTURE_2D)
    tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_CHECKER
    tex.rgb1, tex.rgb2 = [0.86, 0.86, 0.86], [0.66, 0.66, 0.66]
    tex.width = tex.height = 256
    mat = spec.add_material(name="floor_checker")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_checker"
    mat.texuniform = True
    mat.texrepeat = [0.5 / CHECKER, 0.5 / CHECKER]  # the texture holds 2 x 2 squares
    floor.material = "floor_checker"
    floor.rgba = [1.0, 1.0, 1.0, 1.0]
    sky = spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX)
    sky.builtin = mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
    sky.rgb1, sky.rgb2 = [0.92, 0.92, 0.92], [0.55, 0.55, 0.55]
    sky.width, sky.height = 64, 6 * 64  # a smooth gradient needs few texels (6 faces)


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
