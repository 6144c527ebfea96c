"""Offscreen video of a run, drawn like the paper's Fig. 5: the robot's SSV collision model and the
obstacles (true geometry, solid) with the SSVs perception made of them (translucent green).

Rendering runs on the CPU through MuJoCo's EGL or OSMesa backend: ``MUJOCO_GL`` must be set
before mujoco is first imported (``lola launch --video`` sets egl unless it is set). Frames are
encoded to MP4 (H.264, or MPEG-4 part 2 where the FFmpeg build lacks libx264) with PyAV. The robot's
geoms are its SSVs (the model has no separate visual meshes), so what is seen is exactly the
collision model the controller uses.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import mujoco
import numpy as np

from rt_core.model.ssv_model import SSV

SSV_RGBA = np.array([0.2, 0.8, 0.3, 0.35], dtype=np.float32)
ROBOT_GROUP = 3  # the robot's collision geoms (build_mjcf.py)


class VideoRecorder:
    def __init__(
        self,
        model: mujoco.MjModel,
        path: str | Path,
        fps: int = 30,
        width: int = 640,
        height: int = 360,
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
        self.camera.distance, self.camera.azimuth, self.camera.elevation = 3.2, 125.0, -18.0
        self.track = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, track_body)
        self.container = av.open(str(self.path), mode="w")
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        self.stream = self.container.add_stream(codec, rate=fps)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = "yuv420p"
        if codec == "mpeg4":
            self.stream.bit_rate = 2_000_000
        self.frames = 0
        self._av = av

    def capture(self, data: mujoco.MjData, obstacle_ssvs: Iterable[SSV] = ()) -> None:
        """Render a frame if the simulation time reached the next frame time."""
        if data.time + 1e-9 < self.next_t:
            return
        self.next_t += self.period
        self.camera.lookat[:] = data.xpos[self.track] * np.array([1.0, 1.0, 0.0]) + np.array(
            [0.0, 0.0, 0.8]
        )
        r = self.renderer
        r.update_scene(data, self.camera, self.option)
        for s in obstacle_ssvs:
            _add_ssv(r.scene, s)
        frame = self._av.VideoFrame.from_ndarray(r.render(), format="rgb24")
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()
        self.renderer.close()


def _add_geom(scene: mujoco.MjvScene, gtype: int, size, pos, mat) -> mujoco.MjvGeom | None:
    if scene.ngeom >= scene.maxgeom:
        return None
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        g,
        gtype,
        np.asarray(size, dtype=float),
        np.asarray(pos, dtype=float),
        np.asarray(mat, dtype=float).ravel(),
        SSV_RGBA,
    )
    scene.ngeom += 1
    return g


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
        # fill: a few capsules from the first vertex across the opposite edge
        for u in np.linspace(0.2, 0.8, 4):
            _add_capsule(scene, p[0], p[1] + u * (p[2] - p[1]), s.radius)
