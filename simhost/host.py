"""The simulator host: the MuJoCo world with the robot and the scenario's objects, per cycle.

What the controller may see leaves through ``sensors()`` (joint angles and rates, foot F/T, IMU);
what only the report may see (contacts, clearance, falls, touchdowns, the true pose) through the
ground-truth monitor. Real objects come from a scenario timeline or from ``lola/world/objects``
snapshots and live in the obstacle pool's mocap bodies.

``lock``: what changes the world (a step, new objects) holds it; a viewer thread copies the state
under it (``simhost.viewer``). It is a no-op until ``use_lock`` makes it a real lock.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from rt_core.config import SimulatorParams, default_config
from rt_core.world.objects import RealObject
from rt_core.world.pool_capacity import is_static, mocap_slots, static_objects
from simhost.obstacle_pool import ObstaclePool, add_obstacle_pool
from simhost.plant import PlantInstance
from simhost.simulator import SensorNoise, SensorState, Simulator
from simhost.truth import TruthMonitor


@dataclass
class SimHost:
    q0: np.ndarray  # initial configuration (pinocchio convention)
    known_objects: tuple[RealObject, ...] = ()
    noise: SensorNoise = field(default_factory=SensorNoise)
    params: SimulatorParams = field(default_factory=lambda: default_config().simulator)
    physics_dt: float = 0.001
    #: mocap slots per shape for run-time objects; None: ``params.runtime_slots``
    pool_slots: int | None = None
    plant: PlantInstance | None = None  # None: the nominal plant with ``noise``

    def __post_init__(self) -> None:
        """The pool from the scenario (``known_objects``): a static slot for each object that
        never moves, a mocap slot for each other one, and ``pool_slots`` more per shape
        (``rt_core.world.pool_capacity``)."""
        n = self.params.runtime_slots if self.pool_slots is None else self.pool_slots
        known = tuple(self.known_objects)
        static = static_objects(known)
        moving = tuple(o for o in known if not is_static(o))
        counts = mocap_slots(known, n)
        self.sim = Simulator(
            control_dt=self.params.control_period,
            physics_dt=self.physics_dt,
            noise=self.noise,
            plant=self.plant,
            extra=lambda spec: add_obstacle_pool(
                spec,
                boxes=counts["box"],
                cylinders=counts["cylinder"],
                spheres=counts["sphere"],
                prisms=n,
                known=moving,
                static=static,
            ),
        )
        self.pool = ObstaclePool(self.sim.model, self.sim.data, static=static)
        self.sim.reset(self.q0)
        self.truth = TruthMonitor(
            self.sim.model,
            standing_torso_height=float(self.q0[2]),
            params=self.params.truth,
            obstacle_name=self.pool.object_of_geom,
        )
        self._objects: dict[str, RealObject] = {}
        self.lock: contextlib.AbstractContextManager = contextlib.nullcontext()

    def use_lock(self) -> threading.Lock:
        """Make ``lock`` a real lock (for a reader in another thread) and return it."""
        if isinstance(self.lock, contextlib.nullcontext):
            self.lock = threading.Lock()
        return self.lock

    @property
    def time(self) -> float:
        return self.sim.time

    def set_objects(self, objects: Iterable[RealObject]) -> list[str]:
        """Make the world's real objects ``objects`` (at their poses of now); returns why an
        object was left out (no free slot), one line each."""
        objs = list(objects)
        version = self.pool.version
        with self.lock:
            refused = self.pool.sync(objs, self.time)
        self._objects = {o.id: o for o in objs}
        if self.pool.version != version:  # a repeated snapshot changes nothing
            self.truth.refresh_obstacles()
        return refused

    def sensors(self) -> SensorState:
        return self.sim.read_sensors()

    def step(self, q_des: np.ndarray, qd_des: np.ndarray, mode: int) -> dict:
        """Apply a command for one control cycle, advance the physics, return the truth record."""
        with self.lock:
            self.sim.apply_command(q_des, qd_des, mode)
            if self._objects:
                self.pool.advance(self.time)
            self.sim.step()
        return self.truth.update(self.sim.data, with_clearance=bool(self._objects))
