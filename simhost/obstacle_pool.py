"""MuJoCo's obstacle pool: the world's real objects as geoms, enabled, resized and moved.

A compiled MjModel cannot gain bodies or geoms, so ``add_obstacle_pool`` adds them to the MjSpec:

- a *static slot* per scenario object that never moves (``static``): a geom of the world body,
  compiled at the object's exact shape, size and pose, disabled until the object appears. The
  world body's BVH holds them, so the robot's contacts with thousands of them cost about what
  one costs, and they add no body to the dynamics (a mocap body costs about 65 ns per body in
  every ``mj_step``: docs/world.md);
- *mocap slots* per shape, one geom each, for moving objects and those added at run time; a
  free one is parked (bits 0, transparent, below the floor).

``ObstaclePool`` puts objects into slots (``place``, ``move``, ``remove``, ``sync``): an object
whose id has a static slot and that is exactly the object it was compiled for takes that slot,
any other one a free mocap slot of its shape. An active geom has contype 2, conaffinity 5 (it
touches every robot geom). A mocap resize writes every value MuJoCo derived from the size
(geom_size, geom_pos, geom_rbound, geom_aabb, the body's bvh_aabb and bits), or contacts are
silently missed; a prism slot is rescaled vertex by vertex with M = R^T S R in the mesh frame
instead of recompiling the world. Why each, and the measurements: docs/model.md, "Obstacles in
the simulator", and docs/world.md."""

from __future__ import annotations

import math
import operator
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from rt_core.model.spec import BIT_FLOORED, BIT_OBSTACLE, BIT_ROBOT
from rt_core.world.objects import RealObject
from rt_core.world.pool_capacity import SHAPES, is_static

PREFIX = "pool"
STATIC_PREFIX = f"{PREFIX}_static_"
#: where a free slot's body waits: below the floor, out of every camera's view
PARK = np.array([0.0, 0.0, -20.0])
OBSTACLE_CONTYPE = BIT_OBSTACLE
OBSTACLE_CONAFFINITY = BIT_ROBOT | BIT_FLOORED
DEFAULT_RGBA = (0.85, 0.35, 0.2, 1.0)
#: m and rad: an object within this of a static slot's object is that object
SAME = 1e-9
_GEOM_TYPE = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "prism": mujoco.mjtGeom.mjGEOM_MESH,
}
_UNIT_SIZE = {
    "box": (0.1, 0.1, 0.1),
    "cylinder": (0.05, 0.1),
    "sphere": (0.05,),
    "prism": (0.1, 0.1, 0.1),
}


class PoolError(ValueError):
    """A pool request that cannot be served: the message names the object or the slot."""


def prism_vertices(size: Sequence[float]) -> np.ndarray:
    """The prism's six vertices in its local frame: for x = -d/2, +d/2 the base corners
    (x, -w/2, 0), (x, w/2, 0) and the apex (x, 0, h)."""
    d, w, h = size
    return np.array(
        [[sx * d / 2, y, z] for sx in (-1, 1) for (y, z) in ((-w / 2, 0.0), (w / 2, 0.0), (0.0, h))]
    )


def slot_name(shape: str, index: int) -> str:
    return f"{PREFIX}_{shape}_{index}"


def static_name(object_id: str) -> str:
    """The static slot's geom name of a scenario object."""
    return f"{STATIC_PREFIX}{object_id}"


def _primitive(geom, shape: str, size: Sequence[float]) -> None:
    """A primitive geom's size and its position on its footprint, in its frame."""
    if shape == "box":
        geom.size, geom.pos = [s / 2 for s in size], [0.0, 0.0, size[2] / 2]
    elif shape == "cylinder":
        geom.size, geom.pos = [size[0], size[1] / 2, 0.0], [0.0, 0.0, size[1] / 2]
    else:
        geom.size, geom.pos = [size[0], 0.0, 0.0], [0.0, 0.0, size[0]]


def _add_static(spec: mujoco.MjSpec, obj: RealObject, rgba: Sequence[float]) -> None:
    """A world geom for a static object, at its pose, transparent. It is compiled with the
    obstacle bits and disabled by ``ObstaclePool`` afterwards: one compiled without bits is left
    out of the world body's BVH, and then, with a floor plane in the world body, an enabled one
    made no contact at all (MuJoCo 4.2; without the plane 5,000 of them cost mj_collision
    99 us instead of 3 us)."""
    if not is_static(obj):
        raise PoolError(f"object {obj.id!r} moves: it needs a mocap slot, not a static one")
    name = static_name(obj.id)
    if spec.geom(name) is not None:
        raise PoolError(f"the spec already has a geom {name!r}: add each object once")
    geom = spec.worldbody.add_geom(
        name=name,
        type=_GEOM_TYPE[obj.shape],
        contype=OBSTACLE_CONTYPE,
        conaffinity=OBSTACLE_CONAFFINITY,
    )
    geom.rgba = [rgba[0], rgba[1], rgba[2], 0.0]
    R = obj.rotation
    if obj.shape == "prism":
        spec.add_mesh(
            name=f"{name}_mesh", uservert=(prism_vertices(obj.size) @ R.T).ravel().tolist()
        )
        geom.meshname = f"{name}_mesh"
        geom.pos = obj.position.tolist()
        return
    _primitive(geom, obj.shape, obj.size)
    geom.pos = (obj.position + R @ np.asarray(geom.pos)).tolist()
    geom.quat = yaw_quat(obj.yaw).tolist()


def add_obstacle_pool(
    spec: mujoco.MjSpec,
    *,
    boxes: int = 4,
    cylinders: int = 4,
    spheres: int = 4,
    prisms: int = 2,
    known: Iterable[RealObject] = (),
    static: Iterable[RealObject] = (),
    rgba: Sequence[float] = DEFAULT_RGBA,
) -> dict[str, int]:
    """Add the pool to ``spec`` (before compiling); returns the mocap slot count per shape.

    ``static`` objects (that never move) each get a static slot. ``known`` objects' prisms each
    get a mocap slot compiled at their exact size, in addition to ``prisms`` spare prism slots
    (compiled at 0.1 m and rewritten when used).
    """
    counts = {"box": boxes, "cylinder": cylinders, "sphere": spheres, "prism": prisms}
    for shape, n in counts.items():
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise PoolError(f"the number of {shape} slots must be an integer >= 0, got {n!r}")
    for obj in static:
        _add_static(spec, obj, rgba)
    prism_sizes = [tuple(o.size) for o in known if o.shape == "prism"] + [
        _UNIT_SIZE["prism"]
    ] * prisms
    counts["prism"] = len(prism_sizes)
    for shape in SHAPES:
        for i in range(counts[shape]):
            name = slot_name(shape, i)
            if spec.body(name) is not None:
                raise PoolError(f"the spec already has a body {name!r}: add the pool once")
            body = spec.worldbody.add_body(name=name, mocap=True, pos=PARK.tolist())
            # inertial frame = body frame, so that the body's BVH node is in the body frame
            body.explicitinertial = True
            body.mass = 1.0
            body.ipos = [0.0, 0.0, 0.0]
            body.inertia = [1e-3, 1e-3, 1e-3]
            geom = body.add_geom(
                name=f"{name}_geom", type=_GEOM_TYPE[shape], contype=0, conaffinity=0
            )
            geom.rgba = [rgba[0], rgba[1], rgba[2], 0.0]
            size = prism_sizes[i] if shape == "prism" else _UNIT_SIZE[shape]
            if shape == "prism":
                spec.add_mesh(name=f"{name}_mesh", uservert=prism_vertices(size).ravel().tolist())
                geom.meshname = f"{name}_mesh"
            else:
                _primitive(geom, shape, size)
    return counts


def yaw_quat(yaw: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw`` about z."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


@dataclass(eq=False)
class _Slot:
    shape: str
    body: int  # 0 for a static slot
    geom: int
    mocap: int  # -1 for a static slot
    size: tuple[float, ...]  # the size its geometry currently has
    rgba: np.ndarray
    mesh: int = -1
    mesh_R: np.ndarray | None = None  # mesh frame -> local prism frame (geom_quat), prisms only
    object_id: str | None = None
    static: RealObject | None = None  # the object a static slot was compiled for


def _same_yaw(a: float, b: float) -> bool:
    return abs(math.remainder(a - b, 2.0 * math.pi)) <= SAME


def _fits_static(obj: RealObject, slot: _Slot, t: float | None) -> bool:
    """``obj`` at time t is exactly the object the static slot was compiled for."""
    st = slot.static
    if st is None or obj.shape != st.shape or not is_static(obj):
        return False
    p = obj.position if t is None else obj.position_at(t)
    return (
        all(abs(a - b) <= SAME for a, b in zip(obj.size, st.size))
        and bool(np.all(np.abs(p - st.position) <= SAME))
        and _same_yaw(obj.yaw, st.yaw)
    )


def _same_motion(a: RealObject, b: RealObject, t: float | None) -> bool:
    """``a`` and ``b`` are the same object at time t: shape, size, yaw, velocity, pose."""
    if a.shape != b.shape or a.size != b.size or a.yaw != b.yaw:
        return False
    v = a.velocity.tolist()  # lists: a snapshot of thousands compares in a few ms
    if v != b.velocity.tolist():
        return False
    if t is None or v == [0.0, 0.0, 0.0]:
        return a.position.tolist() == b.position.tolist()
    return bool(np.all(np.abs(a.position_at(t) - b.position_at(t)) <= SAME))


class ObstaclePool:
    """Run-time access to the pool of a compiled model: place, move and remove objects.

    ``static``: the objects ``add_obstacle_pool`` compiled static slots for (their ids name the
    geoms)."""

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, static: Iterable[RealObject] = ()
    ) -> None:
        self.model, self.data = model, data
        self._slots: dict[str, list[_Slot]] = {s: [] for s in SHAPES}
        self._free: dict[str, list[_Slot]] = {s: [] for s in SHAPES}
        self._static: dict[str, _Slot] = {}
        self._placed: dict[str, tuple[_Slot, RealObject]] = {}
        self._moving: dict[str, tuple[_Slot, RealObject]] = {}
        self._by_geom: dict[int, str] = {}
        self.version = 0  #: counts the changes of what the pool holds
        self._last_sync: tuple[list, int, list[str]] | None = None
        for shape in SHAPES:
            i = 0
            while (
                b := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, slot_name(shape, i))
            ) >= 0:
                g = int(model.body_geomadr[b])
                slot = _Slot(shape, b, g, int(model.body_mocapid[b]), (), model.geom_rgba[g].copy())
                slot.rgba[3] = 1.0
                model.geom_sameframe[g] = 0  # geom_pos changes at run time
                if shape == "prism":
                    slot.mesh = int(model.geom_dataid[g])
                    slot.mesh_R = self._mesh_rotation(slot)
                    slot.size = self._compiled_prism_size(slot)
                else:
                    gs = model.geom_size[g]
                    slot.size = {
                        "box": tuple(2 * gs),
                        "cylinder": (gs[0], 2 * gs[1]),
                        "sphere": (gs[0],),
                    }[shape]
                self._slots[shape].append(slot)
                self._park(slot)
                i += 1
        for obj in static:
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, static_name(obj.id))
            if g < 0 or int(model.geom_bodyid[g]) != 0:
                raise PoolError(f"object {obj.id!r}: the model has no static slot for it")
            slot = _Slot(obj.shape, 0, g, -1, obj.size, model.geom_rgba[g].copy(), static=obj)
            slot.rgba[3] = 1.0
            self._static[obj.id] = slot
            self._disable(slot)
        if self._static:  # the broadphase filters the world body by its bits too
            model.body_contype[0] |= OBSTACLE_CONTYPE
            model.body_conaffinity[0] |= OBSTACLE_CONAFFINITY
        if not any(self._slots.values()) and not self._static:
            raise PoolError(
                "the model has no obstacle pool (add it with add_obstacle_pool before compiling)"
            )

    # ---- queries --------------------------------------------------------------------------------

    @property
    def capacity(self) -> dict[str, int]:
        """Mocap slots per shape (static slots are the scenario's: ``static_ids``)."""
        return {s: len(v) for s, v in self._slots.items()}

    @property
    def static_ids(self) -> frozenset[str]:
        return frozenset(self._static)

    @property
    def placed(self) -> dict[str, RealObject]:
        """Object id -> the object as last placed or moved."""
        return {k: o for k, (_, o) in self._placed.items()}

    @property
    def ids(self):
        """The ids placed (a live view)."""
        return self._placed.keys()

    def geom_of(self, object_id: str) -> int:
        """The geom id that carries object ``object_id``."""
        return self._slot_of(object_id).geom

    def object_of_geom(self, geom_id: int) -> str | None:
        """The object id a geom carries, or None (not a pool geom, or a free slot)."""
        return self._by_geom.get(int(geom_id))

    def obstacle_geoms(self) -> list[int]:
        """Every geom of the pool, static and mocap slots, in use or not."""
        return [s.geom for s in self._static.values()] + [
            s.geom for v in self._slots.values() for s in v
        ]

    # ---- operations -----------------------------------------------------------------------------

    def place(self, obj: RealObject, t: float | None = None) -> int:
        """Put ``obj`` in the world at its pose at time t (default: its ``position``); returns the
        geom id.

        An id already placed is replaced (resized and moved; re-slotted if its shape changed, or
        when it moves into or out of its static slot).
        """
        if not isinstance(obj, RealObject):
            raise PoolError(f"place needs a RealObject, got {type(obj).__name__}")
        st = self._static.get(obj.id)
        if st is not None and _fits_static(obj, st, t):
            if obj.id in self._placed and self._placed[obj.id][0] is not st:
                self.remove(obj.id)
            self._enable(st, obj.id)
            self._placed[obj.id] = (st, obj)
            return st.geom
        current = self._placed.get(obj.id, (None,))[0]
        if current is not None and (current.static is not None or current.shape != obj.shape):
            self.remove(obj.id)
            current = None
        slot = current if current is not None else self._free_slot(obj)
        if not np.allclose(slot.size, obj.size, rtol=0.0, atol=1e-7):
            self._resize(slot, obj.size)
        self._enable(slot, obj.id)
        position = obj.position if t is None else obj.position_at(t)
        self._placed[obj.id] = (slot, obj)
        if is_static(obj):
            self._moving.pop(obj.id, None)
        else:
            self._moving[obj.id] = (slot, obj)
        self._pose(slot, position, obj.yaw)
        return slot.geom

    def move(
        self,
        object_id: str,
        position: Sequence[float],
        yaw: float | None = None,
        t: float | None = None,
    ) -> None:
        """Move a placed object's footprint centre to ``position`` (world) and turn it to ``yaw``.

        A moving object continues with its velocity from this pose, which it has at time ``t``
        (required for moving objects, so that ``advance`` does not jump).
        """
        slot, obj = self._placed.get(object_id, (None, None))
        if slot is None or obj is None:
            raise PoolError(f"no object {object_id!r} in the pool (placed: {self._shown_ids()})")
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise PoolError(
                f"move {object_id!r}: position must be 3 finite numbers, got {position!r}"
            )
        y = obj.yaw if yaw is None else float(yaw)
        if not math.isfinite(y):
            raise PoolError(f"move {object_id!r}: yaw must be finite, got {yaw!r}")
        moving = not is_static(obj)
        if moving and t is None:
            raise PoolError(
                f"move {object_id!r}: the object moves with "
                f"velocity {obj.velocity.tolist()}: give t"
            )
        since = obj.appear_at if t is None else max(0.0, float(t))
        moved = replace(
            obj,
            position=p,
            yaw=y,
            appear_at=since,
            vanish_at=max(obj.vanish_at, math.nextafter(since, math.inf)),
            ssv=None,
        )
        if slot.static is not None or object_id in self._static:
            self.place(moved)  # into or out of its static slot
            return
        self._placed[object_id] = (slot, moved)
        if moving:
            self._moving[object_id] = (slot, moved)
        self._pose(slot, p, y)

    def advance(self, t: float) -> None:
        """Move every placed object with a velocity to its pose at time t
        (call once per physics step)."""
        for slot, obj in self._moving.values():
            self._pose(slot, obj.position_at(t), obj.yaw)

    def remove(self, object_id: str) -> None:
        """Take an object out of the world: its slot is disabled (a mocap slot parked) and freed."""
        entry = self._placed.pop(object_id, None)
        if entry is None:
            raise PoolError(f"no object {object_id!r} in the pool (placed: {self._shown_ids()})")
        self._moving.pop(object_id, None)
        slot = entry[0]
        if slot.static is not None:
            self._disable(slot)
        else:
            self._park(slot)

    def clear(self) -> None:
        for oid in list(self._placed):
            self.remove(oid)

    def sync(self, objects: Iterable[RealObject], t: float | None = None) -> list[str]:
        """Make the pool hold ``objects`` (an idempotent world snapshot) at time t: objects gone
        are removed, new and changed ones placed, the others left as they are. An object that
        finds no free slot is left out; returns why, one line each (empty: all placed)."""
        objs = list(objects)
        last = self._last_sync
        if (
            last is not None
            and last[1] == self.version
            and len(objs) == len(last[0])
            and all(map(operator.is_, objs, last[0]))
        ):
            return list(last[2])  # the very objects of the last sync, and the pool as it left it
        wanted = {o.id for o in objs}
        for oid in [k for k in self._placed if k not in wanted]:
            self.remove(oid)
        refused = []
        for o in objs:
            held = self._placed.get(o.id)
            if held is not None and (held[1] is o or _same_motion(o, held[1], t)):
                continue
            try:
                self.place(o, t)
            except PoolError as exc:
                refused.append(str(exc))
        self._last_sync = (objs, self.version, refused)
        return list(refused)

    # ---- internals ------------------------------------------------------------------------------

    def _shown_ids(self) -> str:
        ids = sorted(self._placed)
        if not ids:
            return "none"
        return ", ".join(ids[:10]) + (f", ... ({len(ids)} in all)" if len(ids) > 10 else "")

    def _slot_of(self, object_id: str) -> _Slot:
        if object_id not in self._placed:
            raise PoolError(f"no object {object_id!r} in the pool (placed: {self._shown_ids()})")
        return self._placed[object_id][0]

    def _free_slot(self, obj: RealObject) -> _Slot:
        free = self._free[obj.shape]
        if not free:
            n = len(self._slots[obj.shape])
            raise PoolError(
                f"object {obj.id!r}: all {n} {obj.shape} slots of the pool are in use "
                "(the scenario's moving objects and simulator.runtime_slots per shape)"
            )
        for k, s in enumerate(free):
            if np.allclose(s.size, obj.size, rtol=0.0, atol=1e-7):
                return free.pop(k)
        return free.pop(0)

    def _enable(self, slot: _Slot, object_id: str) -> None:
        self.version += 1
        if slot.object_id is not None and slot.object_id != object_id:
            self._by_geom.pop(slot.geom, None)
        slot.object_id = object_id
        self._by_geom[slot.geom] = object_id
        m = self.model
        m.geom_contype[slot.geom] = OBSTACLE_CONTYPE
        m.geom_conaffinity[slot.geom] = OBSTACLE_CONAFFINITY
        if slot.static is None:
            m.body_contype[slot.body] = OBSTACLE_CONTYPE
            m.body_conaffinity[slot.body] = OBSTACLE_CONAFFINITY
        m.geom_rgba[slot.geom] = slot.rgba

    def _disable(self, slot: _Slot) -> None:
        self.version += 1
        m = self.model
        m.geom_contype[slot.geom] = 0
        m.geom_conaffinity[slot.geom] = 0
        m.geom_rgba[slot.geom, 3] = 0.0
        self._by_geom.pop(slot.geom, None)
        slot.object_id = None

    def _pose(self, slot: _Slot, position: np.ndarray, yaw: float) -> None:
        self.data.mocap_pos[slot.mocap] = position
        self.data.mocap_quat[slot.mocap] = yaw_quat(yaw)

    def _park(self, slot: _Slot) -> None:
        m = self.model
        self._disable(slot)
        m.body_contype[slot.body] = 0
        m.body_conaffinity[slot.body] = 0
        self._pose(slot, PARK, 0.0)
        free = self._free[slot.shape]
        if slot not in free:
            free.append(slot)
            free.sort(key=lambda s: s.geom)  # the lowest free slot first, as before

    def _set_body_bvh(self, slot: _Slot) -> None:
        """The body's BVH node: the geom's AABB in the body frame (= its inertial frame here)."""
        m = self.model
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[slot.geom])
        R = R.reshape(3, 3)
        c, h = m.geom_aabb[slot.geom, :3], m.geom_aabb[slot.geom, 3:]
        for k in range(int(m.body_bvhnum[slot.body])):
            n = int(m.body_bvhadr[slot.body]) + k
            m.bvh_aabb[n, :3] = m.geom_pos[slot.geom] + R @ c
            m.bvh_aabb[n, 3:] = np.abs(R) @ h

    def _resize(self, slot: _Slot, size: Sequence[float]) -> None:
        m, g = self.model, slot.geom
        if slot.shape == "prism":
            self._resize_prism(slot, tuple(size))
        else:
            if slot.shape == "box":
                half = np.array(size) / 2.0
                m.geom_size[g] = half
                m.geom_pos[g] = [0.0, 0.0, half[2]]
                m.geom_rbound[g] = float(np.linalg.norm(half))
                m.geom_aabb[g] = [0.0, 0.0, 0.0, *half]
            elif slot.shape == "cylinder":
                r, h = size
                m.geom_size[g] = [r, h / 2, 0.0]
                m.geom_pos[g] = [0.0, 0.0, h / 2]
                m.geom_rbound[g] = math.hypot(r, h / 2)
                m.geom_aabb[g] = [0.0, 0.0, 0.0, r, r, h / 2]
            else:
                (r,) = size
                m.geom_size[g] = [r, 0.0, 0.0]
                m.geom_pos[g] = [0.0, 0.0, r]
                m.geom_rbound[g] = r
                m.geom_aabb[g] = [0.0, 0.0, 0.0, r, r, r]
            slot.size = tuple(float(s) for s in size)
        self._set_body_bvh(slot)

    # ---- prisms ---------------------------------------------------------------------------------

    def _mesh_rotation(self, slot: _Slot) -> np.ndarray:
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.model.geom_quat[slot.geom])
        R = R.reshape(3, 3)
        P = np.round(R)
        if not (np.allclose(R, P, atol=1e-9) and np.allclose(np.abs(P).sum(axis=0), 1.0)):
            raise PoolError(
                f"{slot_name('prism', 0)}-type mesh frame is not axis-aligned: cannot rescale it"
            )
        return P

    def _mesh_vertices(self, slot: _Slot) -> np.ndarray:
        m = self.model
        a, n = int(m.mesh_vertadr[slot.mesh]), int(m.mesh_vertnum[slot.mesh])
        return m.mesh_vert[a : a + n]

    def _compiled_prism_size(self, slot: _Slot) -> tuple[float, float, float]:
        """Read the prism's size back from the compiled mesh, and check the vertex layout."""
        v = self._mesh_vertices(slot).astype(float)
        local = v @ slot.mesh_R.T + self.model.geom_pos[slot.geom]
        lo, hi = local.min(axis=0), local.max(axis=0)
        size = (float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(hi[2] - lo[2]))
        if len(v) != 6 or not np.allclose(local, prism_vertices(size), atol=1e-6):
            raise PoolError(
                f"body {self.model.body(slot.body).name!r}: its mesh is not the pool's prism"
            )
        return size

    def _resize_prism(self, slot: _Slot, size: tuple[float, ...]) -> None:
        m, g, k = self.model, slot.geom, slot.mesh
        S = np.array(size) / np.array(slot.size)  # scaling in the local frame
        # the same scaling in the mesh frame (R a signed permutation)
        Mdiag = np.abs(slot.mesh_R.T) @ S
        verts = self._mesh_vertices(slot)
        verts[:] = (verts.astype(float) * Mdiag).astype(np.float32)
        # polygon normals transform with M^-1
        a, n = int(m.mesh_polyadr[k]), int(m.mesh_polynum[k])
        nrm = m.mesh_polynormal[a : a + n] / Mdiag
        m.mesh_polynormal[a : a + n] = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
        # the mesh's own BVH boxes
        a, n = int(m.mesh_bvhadr[k]), int(m.mesh_bvhnum[k])
        m.bvh_aabb[a : a + n, :3] *= Mdiag
        m.bvh_aabb[a : a + n, 3:] *= Mdiag
        # geom: centroid at h/3 above the footprint, AABB, bounding sphere, size
        m.geom_pos[g] = [0.0, 0.0, size[2] / 3.0]
        m.geom_aabb[g, :3] *= Mdiag
        m.geom_aabb[g, 3:] *= Mdiag
        m.geom_size[g] = m.geom_size[g] * Mdiag
        m.geom_rbound[g] = float(np.linalg.norm(verts.astype(float), axis=1).max())
        slot.size = tuple(float(s) for s in size)


def recompile_cost(
    spec: mujoco.MjSpec, model: mujoco.MjModel, data: mujoco.MjData, repeats: int = 3
) -> float:
    """Median wall time (s) of ``spec.recompile`` after adding one prism-mesh mocap body: the cost
    of handling a run-time prism without the pool. ``spec`` is changed (the added bodies stay)."""
    times = []
    for i in range(repeats):
        name = f"recompile_probe_{i}"
        spec.add_mesh(
            name=f"{name}_mesh", uservert=prism_vertices((0.1, 0.2, 0.3)).ravel().tolist()
        )
        body = spec.worldbody.add_body(name=name, mocap=True, pos=PARK.tolist())
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{name}_mesh", contype=0, conaffinity=0
        )
        t0 = time.perf_counter()
        model, data = spec.recompile(model, data)
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]
