"""Ground truth from the simulator: contacts per body pair, falls, true clearance, the robot's true
pose.

Only the simulator host and the report use this; the controller never sees it.

- Contacts are classified by the geoms' roles: robot, obstacle (the obstacle pool's: the geoms of
  its bodies, named ``pool_*``, and its static slots on the world body, ``pool_static_*``), floor
  (the other world geoms); an obstacle is named by its object id (``obstacle_name(geom)``) when
  the pool knows it. A contact *event* is the onset of contact of a body pair; the report counts
  events, and the monitor also counts the cycles in contact.
- A fall: the torso origin lower than ``fall_height_ratio`` of its standing height, or the torso
  tilted more than ``fall_tilt`` rad.
- True clearance: the smallest signed distance between any robot geom and any obstacle geom
  (mj_geomDistance, exact for MuJoCo's primitives; searched up to ``clearance_max``). Only pairs
  whose bounding spheres come within ``clearance_max`` are asked (``clearance``), so thousands
  of far objects cost a few vectorized operations.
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
#: m the robot's bounding box may move before the static obstacles near it are looked up again
NEAR_SLACK = 0.25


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
        self.geom_role = [self.role[m.geom_bodyid[g]] for g in range(m.ngeom)]
        for g in range(m.ngeom):
            if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith("pool_static_"):
                self.geom_role[g] = OBSTACLE
        self.body_name = [
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(m.nbody)
        ]
        self.robot_geoms = np.array(
            [g for g in range(m.ngeom) if self.geom_role[g] == ROBOT and m.geom_contype[g] != 0],
            dtype=int,
        )
        self.all_obstacle_geoms = np.array(
            [g for g in range(m.ngeom) if self.geom_role[g] == OBSTACLE], dtype=int
        )
        self._robot_rbound = m.geom_rbound[self.robot_geoms]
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
        # per geom, for the vectorized pass over the contacts: its role (0 robot, 1 floor, 2
        # obstacle: a static slot is one though its body is the world) and the foot it belongs to
        # (0 none, 1 right, 2 left)
        code = {ROBOT: 0, FLOOR: 1, OBSTACLE: 2}
        body = m.geom_bodyid
        self._geom_role = np.array([code[self.geom_role[g]] for g in range(m.ngeom)], dtype=int)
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
        """Re-read which obstacle geoms are active (a free pool slot has contype 0)."""
        m = self.model
        g = self.all_obstacle_geoms
        self.obstacle_geoms = g = g[m.geom_contype[g] != 0]
        fixed = m.geom_bodyid[g] == 0  # static slots: world geoms, their positions never change
        self._fixed, self._moving = g[fixed], g[~fixed]
        self._fixed_rbound = m.geom_rbound[self._fixed]
        self._moving_rbound = m.geom_rbound[self._moving]
        self._fixed_pos: np.ndarray | None = None
        self._near_box: tuple[np.ndarray, np.ndarray] | None = None
        self._near_fixed = self._fixed[:0]

    def _candidates(self, data: mujoco.MjData, lo: np.ndarray, hi: np.ndarray, reach: float):
        """The obstacle geoms (and their bounding radii) whose bounding spheres come within
        ``reach`` of the box [lo, hi]. The static slots' test is kept while the box stays within
        NEAR_SLACK of the box it was made for (a point within reach of the box then lies within
        reach + NEAR_SLACK of that one), so that thousands of them cost nothing most cycles."""
        if len(self._fixed):
            ref = self._near_box
            if (
                ref is None
                or max(np.abs(lo - ref[0]).max(), np.abs(hi - ref[1]).max()) > NEAR_SLACK
            ):
                if self._fixed_pos is None:
                    self._fixed_pos = data.geom_xpos[self._fixed].copy()
                gap = np.maximum(lo - self._fixed_pos, 0.0) + np.maximum(self._fixed_pos - hi, 0.0)
                r = reach + NEAR_SLACK + self._fixed_rbound
                self._near_fixed = np.flatnonzero(np.einsum("ij,ij->i", gap, gap) < r * r)
                self._near_box = (lo.copy(), hi.copy())
        idx = self._near_fixed
        geoms = np.concatenate([self._fixed[idx], self._moving])
        rb = np.concatenate([self._fixed_rbound[idx], self._moving_rbound])
        if len(geoms) == 0:
            return geoms, rb
        p = data.geom_xpos[geoms]
        gap = np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)
        near = np.einsum("ij,ij->i", gap, gap) < (reach + rb) ** 2
        return geoms[near], rb[near]

    def _name(self, body: int, geom: int) -> str:
        if self.geom_role[geom] == OBSTACLE:
            if self.obstacle_name is not None:
                name = self.obstacle_name(geom)
                if name is not None:
                    return name
            if body == 0:  # a static slot's geom
                return (
                    mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, geom) or f"geom{geom}"
                )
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
            r1, r2 = self.geom_role[c.geom1], self.geom_role[c.geom2]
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
        """Smallest robot-obstacle geom distance (m), clearance_max if none is nearer, inf if there
        is no obstacle.

        mj_geomDistance of a pair farther than clearance_max returns clearance_max, and a pair's
        bounding spheres (centre geom_xpos, radius geom_rbound) give the lower bound
        |c_r - c_o| - r_r - r_o of its distance; so only pairs whose bound is below clearance_max
        are asked, the obstacles first tested against the robot's bounding box."""
        obs = self.obstacle_geoms
        if len(obs) == 0:
            return float(np.inf)
        dmax = self.params.clearance_max
        reach = dmax + 1e-6  # the bounds' rounding must not drop a pair at dmax
        xpos = data.geom_xpos
        rob = self.robot_geoms
        pr = xpos[rob]
        lo = (pr - self._robot_rbound[:, None]).min(axis=0)
        hi = (pr + self._robot_rbound[:, None]).max(axis=0)
        cand, rc = self._candidates(data, lo, hi, reach)
        if len(cand) == 0:
            return float(dmax)
        diff = pr[:, None, :] - xpos[cand][None, :, :]
        bound = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff)) - self._robot_rbound[:, None] - rc
        best = dmax
        for i, j in zip(*np.nonzero(bound < reach)):
            d = mujoco.mj_geomDistance(
                self.model, data, int(rob[i]), int(cand[j]), dmax, self._fromto
            )
            if d < best:
                best = d
        return float(best)
