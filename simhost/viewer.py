"""MuJoCo's interactive viewer on the simulator (``lola launch --viewer``), off the stepping path.

The viewer (``mujoco.viewer.launch_passive``) draws a copy of the world: its own ``MjModel`` and
``MjData``. A thread of its own (``SimViewer``), ``rate`` times a second, copies the simulator's
state into it under the host's lock (``SimHost.lock``: joint and mocap state, time, and the model
fields the obstacle pool changes at run time: about 10 us warm, the only time the stepping code
can wait for the viewer), computes the copy's kinematics and contacts (``mj_forward``) and
calls ``sync``. The stepping code never calls the viewer, and nothing done in the viewer reaches
the physics (a mouse perturbation or an option changed in its panels acts on the copy): lockstep
runs stay deterministic.

Between two syncs the thread holds the viewer's own lock, so that its render loop draws one frame
per sync instead of as many as it can (unthrottled it kept every core busy): without a GPU (Xvfb,
a VM) a frame costs about 50 ms of CPU, so ``rate`` frames a second cost ``rate`` x 5 % of a core,
taken from the group's other processes in realtime mode (``--viewer 5`` on such a machine). Its
panels start hidden (Tab and Shift-Tab show them); the camera follows the torso.
"""

from __future__ import annotations

import contextlib
import copy
import re
import threading
import time
import warnings

import mujoco
import numpy as np

#: syncs per second (``lola launch --viewer [HZ]``)
DEFAULT_RATE = 30.0
#: model fields the obstacle pool changes at run time (simhost/obstacle_pool.py)
POOL_MODEL_FIELDS = (
    "geom_size",
    "geom_pos",
    "geom_quat",
    "geom_rgba",
    "geom_rbound",
    "geom_aabb",
    "geom_contype",
    "geom_conaffinity",
    "body_contype",
    "body_conaffinity",
    "bvh_aabb",
)
STATE_FIELDS = ("qpos", "qvel", "mocap_pos", "mocap_quat")
CLOSE_TIMEOUT = 5.0  # s to wait for the viewer's window thread to end


class ViewerError(RuntimeError):
    """The viewer could not open (no display, no OpenGL)."""


class SimViewer:
    """``mujoco.viewer`` on ``model``/``data``, synced from a thread at ``rate`` Hz under ``lock``
    (the lock the stepping code holds while it changes the world)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        lock: contextlib.AbstractContextManager,
        rate: float = DEFAULT_RATE,
        track_body: str = "torso",
    ) -> None:
        if not rate > 0.0:
            raise ValueError(f"the viewer's rate must be > 0 Hz, got {rate}")
        try:
            import glfw
            import mujoco.viewer
        except Exception as exc:  # glfw missing or without its library
            raise ViewerError(f"cannot load MuJoCo's viewer: {exc}") from exc
        # the viewer's thread would end the process (MuJoCo's fatal error) without a display
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            started = glfw.init()
        if not started:
            why = "; ".join(str(w.message) for w in caught) or "glfw.init() failed"
            why = re.sub(r"b'(.*?)'", r"\1", why)  # GLFW's bytes, as text
            raise ViewerError(f"cannot open MuJoCo's viewer: GLFW could not start: {why}")
        self.src_model, self.src_data, self.lock = model, data, lock
        self.period = 1.0 / rate
        self.model = copy.copy(model)
        self.data = mujoco.MjData(self.model)
        self.syncs = 0
        self._mesh_vert = model.mesh_vert.copy()
        self._stop = threading.Event()
        self._pull()
        mujoco.mj_forward(self.model, self.data)
        before = set(threading.enumerate())
        try:
            self.handle = mujoco.viewer.launch_passive(
                self.model, self.data, show_left_ui=False, show_right_ui=False
            )
        except Exception as exc:
            raise ViewerError(f"cannot open MuJoCo's viewer: {type(exc).__name__}: {exc}") from exc
        # the window's thread (launch_passive keeps no handle on it): joined on close
        self._window_threads = [t for t in threading.enumerate() if t not in before]
        with self.handle.lock():
            for g in range(mujoco.mjNGROUP):  # the robot's geoms are in group 3
                self.handle.opt.geomgroup[g] = 1
            cam = self.handle.cam
            cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, track_body)
            cam.distance, cam.azimuth, cam.elevation = 3.2, 125.0, -18.0
        self._thread = threading.Thread(target=self._run, name="lola-viewer", daemon=True)
        self._thread.start()

    def _pull(self) -> None:
        """Copy the simulator's state into the viewer's model and data (under the host's lock)."""
        src_m, src_d, m, d = self.src_model, self.src_data, self.model, self.data
        with self.lock:
            for f in STATE_FIELDS:
                getattr(d, f)[:] = getattr(src_d, f)
            d.time = src_d.time
            for f in POOL_MODEL_FIELDS:
                getattr(m, f)[:] = getattr(src_m, f)
            meshes_changed = not np.array_equal(src_m.mesh_vert, self._mesh_vert)
            if meshes_changed:
                self._mesh_vert[:] = src_m.mesh_vert
        if meshes_changed:  # a resized prism: its vertices, and the viewer's copy on the GPU
            changed = []
            for k in range(m.nmesh):
                a, n = int(m.mesh_vertadr[k]), int(m.mesh_vertnum[k])
                if not np.array_equal(m.mesh_vert[a : a + n], self._mesh_vert[a : a + n]):
                    changed.append(k)
            m.mesh_vert[:] = self._mesh_vert
            self._changed_meshes = changed
        else:
            self._changed_meshes = []

    def _run(self) -> None:
        handle = self.handle
        hold = handle.lock()  # held between syncs: one frame per sync (module docstring)
        hold.__enter__()
        next_t = time.monotonic()
        try:
            while not self._stop.is_set() and handle.is_running():
                self._pull()
                mujoco.mj_forward(self.model, self.data)
                hold.__exit__(None, None, None)
                hold = None
                for k in self._changed_meshes:
                    handle.update_mesh(k)
                handle.sync()
                self.syncs += 1
                time.sleep(0.002)  # the render loop takes its frame
                hold = handle.lock()
                hold.__enter__()
                next_t = max(next_t + self.period, time.monotonic())
                self._stop.wait(max(0.0, next_t - time.monotonic()))
        finally:
            if hold is not None:
                hold.__exit__(None, None, None)

    @property
    def is_open(self) -> bool:
        """False once the window was closed (the run goes on without it)."""
        return self.handle.is_running()

    def close(self) -> None:
        """Stop syncing, close the window and wait for its thread to end."""
        self._stop.set()
        self._thread.join(CLOSE_TIMEOUT)
        self.handle.close()
        for t in self._window_threads:
            t.join(CLOSE_TIMEOUT)
