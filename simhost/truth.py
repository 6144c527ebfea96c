"""Ground truth from the simulator: contacts per body pair, falls, true clearance, the robot's true
pose.

Only the simulator host and the report use this; the controller never sees it.

- Contacts are classified by the bodies' roles: robot, floor (world body geoms), obstacle (the
  obstacle pool's bodies, named ``pool_*``); an obstacle is named by its object id
  (``obstacle_name(geom)``) when the pool knows it. A contact *event* is the onset of contact of a
  body pair; the report counts events, and the monitor also counts the cycles in contact.
- A fall: the torso origin lower than ``fall_height_ratio`` of its standing height, or the torso
  tilted more than ``fall_tilt`` rad.
- True clearance: the smallest signed distance between any robot geom and any obstacle geom
  (mj_geomDistance, exact for MuJoCo's primitives; searched up to ``clearance_max``).
- Touchdowns: the onset of a sole's floor contact after a swing (the foot off the floor for at
  least ``min_swing`` s); recorded with the true sole pose ``settle`` s after the onset.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from rt_core.config import TruthParams, default_config

ROBOT, FLOOR, OBSTACLE = "robot", "floor", "obstacle"


@dataclass
class Touchdown:
    side: str
    t_contact: float
    position: np.ndarray  # true sole position, world
    yaw: float
    stance_position: np.ndarray | None = None  # the other sole's true position at the same instant


@dataclass
class TruthMonitor:
    model: mujoco.MjModel
    standing_torso_height: float
    params: TruthParams = field(default_factory=lambda: default_config().simulator.truth)
    obstacle_name: Callable[[int], str | None] | None = None

    def __post_init__(self) -> None:
        m = self.model
        torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
        self.torso = torso
        self.role = []
        for b in range(m.nbody):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or ""
            if m.body_rootid[b] == torso:
                self.role.append(ROBOT)
            elif name.startswith(("pool", "obstacle")):
                self.role.append(OBSTACLE)
            else:
                self.role.append(FLOOR)
        self.body_name = [
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(m.nbody)
        ]
        self.robot_geoms = np.array(
            [
                g
                for g in range(m.ngeom)
                if self.role[m.geom_bodyid[g]] == ROBOT and m.geom_contype[g] != 0
            ]
        )
        self.all_obstacle_geoms = [
            g for g in range(m.ngeom) if self.role[m.geom_bodyid[g]] == OBSTACLE
        ]
        self.refresh_obstacles()
        self.sole_site = {
            s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{s}_sole") for s in ("r", "l")
        }
        foot_bodies = {
            s: {
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{s}_foot"),
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{s}_toe"),
            }
            for s in ("r", "l")
        }
        self.foot_bodies = foot_bodies
        # per geom, for the vectorized pass over the contacts: its body's role (0 robot, 1 floor,
        # 2 obstacle) and the foot it belongs to (0 none, 1 right, 2 left)
        code = {ROBOT: 0, FLOOR: 1, OBSTACLE: 2}
        body = m.geom_bodyid
        self._geom_role = np.array([code[self.role[body[g]]] for g in range(m.ngeom)], dtype=int)
        self._geom_foot = np.array(
            [
                1 if body[g] in foot_bodies["r"] else 2 if body[g] in foot_bodies["l"] else 0
                for g in range(m.ngeom)
            ],
            dtype=int,
        )
        self.active_pairs: set[tuple[str, str]] = set()
        self.events = {"robot_obstacle": 0, "self": 0}
        self.contact_cycles = {"robot_obstacle": 0, "self": 0}
        self.fell = False
        self.fall_time: float | None = None
        self.min_clearance = np.inf
        self.interval_min_clearance = np.inf  # reset by whoever publishes it
        self.events_log: list[dict] = []  # sim_event message bodies (t, kind, ...)
        self.min_torso_height = np.inf
        self.touchdowns: list[Touchdown] = []
        self._on_floor = {s: True for s in ("r", "l")}
        self._off_since = {s: 0.0 for s in ("r", "l")}
        self._pending: dict[str, float] = {}
        self._fromto = np.zeros(6)

    def refresh_obstacles(self) -> None:
        """Re-read which obstacle geoms are active (a parked pool slot has contype 0)."""
        self.obstacle_geoms = [
            g for g in self.all_obstacle_geoms if self.model.geom_contype[g] != 0
        ]

    def _name(self, body: int, geom: int) -> str:
        if self.role[body] == OBSTACLE and self.obstacle_name is not None:
            name = self.obstacle_name(geom)
            if name is not None:
                return name
        return self.body_name[body]

    def update(self, data: mujoco.MjData, with_clearance: bool = True) -> dict:
        """Inspect the current state; returns this cycle's truth record."""
        m, p = self.model, self.params
        pairs: set[tuple[str, str]] = set()
        floor_feet = {"r": False, "l": False}
        kinds_now = set()
        rest: list[int] = []
        if data.ncon:
            # robot-floor contacts (most of them) at once: which feet are on the floor
            geoms = data.contact.geom
            role = self._geom_role[geoms]
            robot = role == 0
            floor = robot[:, ::-1] & (role == 1)  # the robot geom's partner is the floor
            feet = self._geom_foot[geoms[floor[:, ::-1]]]
            floor_feet["r"], floor_feet["l"] = bool((feet == 1).any()), bool((feet == 2).any())
            # the others with the robot in them, one by one
            rest = np.flatnonzero(robot.any(axis=1) & ~floor.any(axis=1)).tolist()
        for i in rest:
            c = data.contact[i]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            r1, r2 = self.role[b1], self.role[b2]
            kind = (
                "self"
                if r1 == r2 == ROBOT
                else ("robot_obstacle" if OBSTACLE in (r1, r2) else None)
            )
            if kind is None:
                continue
            key = tuple(sorted((self._name(b1, c.geom1), self._name(b2, c.geom2))))
            kinds_now.add(kind)
            if key not in self.active_pairs and key not in pairs:  # an onset, counted once per pair
                self.events[kind] += 1
                self.events_log.append(
                    {
                        "t": float(data.time),
                        "kind": "contact",
                        "a": key[0],
                        "b": key[1],
                        "contact": kind,
                    }
                )
            pairs.add(key)
        for kind in kinds_now:
            self.contact_cycles[kind] += 1
        self.active_pairs = pairs
        t = float(data.time)
        for s in ("r", "l"):
            if floor_feet[s] and not self._on_floor[s] and t - self._off_since[s] >= p.min_swing:
                self._pending[s] = t
            if not floor_feet[s] and self._on_floor[s]:
                self._off_since[s] = t
            self._on_floor[s] = floor_feet[s]
            if s in self._pending and t - self._pending[s] >= p.settle:
                site = self.sole_site[s]
                R = data.site_xmat[site].reshape(3, 3)
                other = self.sole_site["l" if s == "r" else "r"]
                td = Touchdown(
                    s,
                    self._pending.pop(s),
                    data.site_xpos[site].copy(),
                    float(np.arctan2(R[1, 0], R[0, 0])),
                    data.site_xpos[other].copy(),
                )
                self.touchdowns.append(td)
                self.events_log.append(
                    {
                        "t": td.t_contact,
                        "kind": "touchdown",
                        "side": {"r": "right", "l": "left"}[s],
                        "position": td.position,
                        "yaw": td.yaw,
                        "stance_position": td.stance_position,
                    }
                )
        torso_z = float(data.xpos[self.torso][2])
        Rz = data.xmat[self.torso].reshape(3, 3)[2, 2]
        tilt = float(np.arccos(np.clip(Rz, -1.0, 1.0)))
        self.min_torso_height = min(self.min_torso_height, torso_z)
        if not self.fell and (
            torso_z < p.fall_height_ratio * self.standing_torso_height or tilt > p.fall_tilt
        ):
            self.fell, self.fall_time = True, t
            self.events_log.append({"t": t, "kind": "fall"})
        clearance = self.clearance(data) if with_clearance else np.inf
        self.min_clearance = min(self.min_clearance, clearance)
        self.interval_min_clearance = min(self.interval_min_clearance, clearance)
        return {
            "t": t,
            "torso_z": torso_z,
            "tilt": tilt,
            "clearance": clearance,
            "base_pos": data.qpos[:3].copy(),
            "base_quat": data.qpos[3:7].copy(),
            "contacts": sorted(pairs),
            "fell": self.fell,
            "feet_on_floor": floor_feet,
        }

    def clearance(self, data: mujoco.MjData) -> float:
        """Smallest robot-obstacle geom distance (m), inf if none within ``clearance_max``."""
        best = np.inf
        dmax = self.params.clearance_max
        for go in self.obstacle_geoms:
            for gr in self.robot_geoms:
                d = mujoco.mj_geomDistance(self.model, data, int(gr), int(go), dmax, self._fromto)
                if d < best:
                    best = d
        return float(best)
