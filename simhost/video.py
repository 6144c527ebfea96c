"""Offscreen video of a run, drawn like the paper's Fig. 5: the robot's SSV collision model, the
obstacles' true geometry (solid orange) inside the SSVs perception made of them (translucent green),
the planned footholds (sole outlines on the floor, red right and blue left; the ones already
walked fainter), on the checker floor of ``simhost.world`` (``CHECKER`` squares).

The camera looks at the robot from its right and a little ahead (azimuth ``AZIMUTH`` off the
torso's heading) and keeps the next obstacle in view: it aims between the torso and the nearest
obstacle SSV ahead (within ``AHEAD`` m) and backs off as they part, both low-pass filtered
(``CAMERA_TAU``) so that it glides rather than jumps when the next obstacle changes.

Rendering runs on the CPU through MuJoCo's EGL or OSMesa backend: ``MUJOCO_GL`` must be set
before mujoco is first imported (``lola launch --video`` sets egl unless it is set). Frames are
encoded to MP4 (H.264, or MPEG-4 part 2 where the FFmpeg build lacks libx264) with PyAV. The robot's
geoms are its SSVs (the model has no separate visual meshes), so what is seen is exactly the
collision model the controller uses.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from rt_core.model.spec import SUPPORT_X, SUPPORT_Y
from rt_core.model.ssv_model import SSV

SSV_RGBA = np.array([0.2, 0.85, 0.35, 0.2], dtype=np.float32)
OBSTACLE_RGBA = np.array([0.95, 0.35, 0.05, 1.0], dtype=np.float32)
FOOT_RGBA = {"r": (0.85, 0.15, 0.15), "l": (0.15, 0.3, 0.9)}
FOOT_ALPHA = (0.25, 0.7)  # walked, still ahead
ROBOT_GROUP = 3  # the robot's collision geoms (build_mjcf.py)
WIDTH, HEIGHT = 1280, 720  # the world's offscreen buffer (simhost.world)
AZIMUTH = 125.0  # deg from the torso's heading: the camera stands at its right, ahead
ELEVATION = -20.0  # deg
LOOKAT_Z = 0.6  # m
DISTANCE = 3.6  # m from the look-at point, with no obstacle in view
AHEAD = 3.0  # m: an obstacle this far ahead of the torso (or less) is kept in view
CAMERA_TAU = 0.6  # s: time constant of the camera's low-pass filter
POOL_PREFIX = "pool"  # the obstacle pool's geoms (simhost.obstacle_pool)


@dataclass(frozen=True)
class Foothold:
    """A planned landing of the sole: side ('r' or 'l'), the foot frame's x, y (m) and yaw (rad),
    and whether it was walked already."""

    side: str
    x: float
    y: float
    yaw: float
    walked: bool = False


class VideoRecorder:
    def __init__(
        self,
        model: mujoco.MjModel,
        path: str | Path,
        fps: int = 30,
        width: int = WIDTH,
        height: int = HEIGHT,
        track_body: str = "torso",
    ) -> None:
        import av

        self.model = model
        self.path = Path(path)
        self.fps = fps
        self.period = 1.0 / fps
        self.next_t = 0.0
        self.renderer = mujoco.Renderer(model, height, width)
        self.option = mujoco.MjvOption()
        for g in range(6):
            self.option.geomgroup[g] = 1
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance, self.camera.elevation = DISTANCE, ELEVATION
        self.track = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, track_body)
        self.obstacle_geoms = {
            g for g in range(model.ngeom) if (model.geom(g).name or "").startswith(POOL_PREFIX)
        }
        self._aim: np.ndarray | None = None  # filtered (x, y, distance, azimuth)
        self.container = av.open(str(self.path), mode="w")
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        self.stream = self.container.add_stream(codec, rate=fps)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = "yuv420p"
        if codec == "mpeg4":
            self.stream.bit_rate = 6_000_000
        self.frames = 0
        self._av = av

    def due(self, t: float) -> bool:
        """Whether a frame is due at simulation time ``t``."""
        return t + 1e-9 >= self.next_t

    def capture(
        self,
        data: mujoco.MjData,
        obstacle_ssvs: Iterable[SSV] = (),
        footholds: Iterable[Foothold] = (),
    ) -> None:
        """Render a frame if the simulation time reached the next frame time."""
        if not self.due(data.time):
            return
        self.next_t += self.period
        pixels = self.draw(data, obstacle_ssvs, footholds)
        frame = self._av.VideoFrame.from_ndarray(pixels, format="rgb24")
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.frames += 1

    def draw(
        self,
        data: mujoco.MjData,
        obstacle_ssvs: Iterable[SSV] = (),
        footholds: Iterable[Foothold] = (),
    ) -> np.ndarray:
        """The scene now as an H x W x 3 array (the camera moves on by one frame period)."""
        ssvs = list(obstacle_ssvs)
        self._aim_camera(data, ssvs)
        r = self.renderer
        r.update_scene(data, self.camera, self.option)
        scene = r.scene
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid in self.obstacle_geoms:
                g.rgba[:] = OBSTACLE_RGBA
        for f in footholds:
            _add_foothold(scene, f)
        for s in ssvs:
            _add_ssv(scene, s)
        return r.render()

    def _aim_camera(self, data: mujoco.MjData, ssvs: list[SSV]) -> None:
        """Between the torso and the nearest obstacle SSV ahead; filtered (module docstring)."""
        torso = data.xpos[self.track, :2].copy()
        x_axis = data.xmat[self.track].reshape(3, 3)[:2, 0]
        heading = math.atan2(x_axis[1], x_axis[0])
        fwd = np.array([math.cos(heading), math.sin(heading)])
        look, dist = torso + 0.4 * fwd, DISTANCE
        centres = [np.mean(s.points, axis=0)[:2] for s in ssvs]
        ahead = [c for c in centres if -0.3 < float((c - torso) @ fwd) < AHEAD]
        if ahead:
            c = min(ahead, key=lambda c: float(np.linalg.norm(c - torso)))
            look = 0.5 * (torso + c)
            dist = DISTANCE + 0.8 * float(np.linalg.norm(c - torso))
        target = np.array([look[0], look[1], dist, math.degrees(heading) + AZIMUTH])
        if self._aim is None:
            self._aim = target
        else:
            # unwrap the azimuth so that the filter turns the short way
            target[3] = self._aim[3] + (target[3] - self._aim[3] + 180.0) % 360.0 - 180.0
            a = 1.0 - math.exp(-self.period / CAMERA_TAU)
            self._aim = self._aim + a * (target - self._aim)
        cam = self.camera
        cam.lookat[:] = [self._aim[0], self._aim[1], LOOKAT_Z]
        cam.distance, cam.azimuth = self._aim[2], self._aim[3]

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()
        self.renderer.close()


def _add_geom(
    scene: mujoco.MjvScene, gtype: int, size, pos, mat, rgba=SSV_RGBA
) -> mujoco.MjvGeom | None:
    if scene.ngeom >= scene.maxgeom:
        return None
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        g,
        gtype,
        np.asarray(size, dtype=float),
        np.asarray(pos, dtype=float),
        np.asarray(mat, dtype=float).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    scene.ngeom += 1
    return g


def _add_foothold(scene: mujoco.MjvScene, f: Foothold) -> None:
    """The sole's support rectangle (``SUPPORT_X`` x ``SUPPORT_Y`` in the foot frame), 4 mm
    thick, just above the floor."""
    c, s = math.cos(f.yaw), math.sin(f.yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    mid = np.array([sum(SUPPORT_X) / 2, sum(SUPPORT_Y) / 2, 0.0])
    half = [(SUPPORT_X[1] - SUPPORT_X[0]) / 2, (SUPPORT_Y[1] - SUPPORT_Y[0]) / 2, 0.002]
    pos = np.array([f.x, f.y, 0.003]) + R @ mid
    rgba = (*FOOT_RGBA[f.side], FOOT_ALPHA[0] if f.walked else FOOT_ALPHA[1])
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, half, pos, R, rgba)


def _add_capsule(scene: mujoco.MjvScene, a: np.ndarray, b: np.ndarray, r: float) -> None:
    g = _add_geom(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, [r, 0.0, 0.0], np.zeros(3), np.eye(3))
    if g is not None:
        mujoco.mjv_connector(
            g,
            mujoco.mjtGeom.mjGEOM_CAPSULE,
            r,
            np.asarray(a, dtype=float),
            np.asarray(b, dtype=float),
        )
        g.rgba[:] = SSV_RGBA


def _add_ssv(scene: mujoco.MjvScene, s: SSV) -> None:
    """A point-SSV as a sphere, a line-SSV as a capsule, a triangle-SSV as its three edge capsules
    and a thin slab (the swept triangle's faces)."""
    p = s.points
    if s.kind == "point":
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [s.radius, 0, 0], p[0], np.eye(3))
    elif s.kind == "line":
        _add_capsule(scene, p[0], p[1], s.radius)
    else:
        for i in range(3):
            _add_capsule(scene, p[i], p[(i + 1) % 3], s.radius)
        _add_triangle_faces(scene, p, s.radius)


def _add_triangle_faces(scene: mujoco.MjvScene, p: np.ndarray, r: float) -> None:
    """The swept triangle's two flat faces, the triangle moved by +-r along its normal. A
    triangle geom spans the origin and the tips of its frame's first two columns: here the
    edges (not orthonormal, so the frame is a general linear map)."""
    a, b, c = (np.asarray(v, dtype=float) for v in p)
    n = np.cross(b - a, c - a)
    norm = float(np.linalg.norm(n))
    if norm < 1e-12:
        return
    n /= norm
    mat = np.column_stack([b - a, c - a, n])
    for side in (1.0, -1.0):
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_TRIANGLE, [1.0, 1.0, 1.0], a + side * r * n, mat)
