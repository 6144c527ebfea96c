"""The MuJoCo obstacle pool, with the simulator's own contact detection as the reference.

A tiny model of our own: a floor plane as the simulated world's, the pool, and small free probe
bodies (a sphere with the robot's contact bit, and a sphere with the floor's bits). A probe is put
just inside or just outside a surface point computed here from the shape's definition, and
``mj_forward`` + ``data.contact`` must agree.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from rt_core.world.objects import RealObject
from rt_core.world.scenario import load_scenario
from simhost.obstacle_pool import PARK, ObstaclePool, PoolError, add_obstacle_pool

R_PROBE = 0.005
DELTA = 0.002  # how far the probe penetrates (inside) or stays clear (outside)


def build(known=(), static=(), **counts):
    spec = mujoco.MjSpec()
    floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    floor.contype, floor.conaffinity = (
        8,
        4,
    )  # the simulated world's floor: static slots share its body
    add_obstacle_pool(
        spec,
        known=known,
        static=static,
        **({"boxes": 2, "cylinders": 1, "spheres": 1, "prisms": 1} | counts),
    )
    for name, contype, conaff in (("probe", 1, 0), ("floor_probe", 8, 4), ("foot_probe", 4, 0)):
        b = spec.worldbody.add_body(name=name, pos=[50, 50, 50])
        b.add_freejoint()
        b.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[R_PROBE, 0, 0],
            contype=contype,
            conaffinity=conaff,
        )
    m = spec.compile()
    d = mujoco.MjData(m)
    return m, d, ObstaclePool(m, d, static=static)


class Probe:
    def __init__(self, m, d, name="probe"):
        self.m, self.d = m, d
        self.geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        self.adr = m.jnt_qposadr[m.body_jntadr[m.geom_bodyid[self.geom]]]

    def touches(self, p) -> list[int]:
        """Geoms in contact with the probe at p."""
        d = self.d
        d.qpos[self.adr : self.adr + 3] = p
        d.qpos[self.adr + 3 : self.adr + 7] = [1, 0, 0, 0]
        mujoco.mj_forward(self.m, d)
        out = []
        for c in d.contact[: d.ncon]:
            if self.geom in (c.geom1, c.geom2):
                out.append(c.geom2 if c.geom1 == self.geom else c.geom1)
        return out

    def park(self):
        self.touches([50, 50, 50])


def rot(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def surface_points(shape, size):
    """(point, outward normal) pairs on the true surface, local frame, from the definitions."""
    if shape == "box":
        d, w, h = size
        c = np.array([0, 0, h / 2])
        out = [(c + [s * d / 2, 0, 0], [s, 0, 0]) for s in (-1, 1)]
        out += [(c + [0, s * w / 2, 0], [0, s, 0]) for s in (-1, 1)]
        out += [(np.array([0, 0, h]), [0, 0, 1]), (np.array([0, 0, 0]), [0, 0, -1])]
        out += [
            (np.array([d / 2, w / 2, h]), unit([1, 1, 1])),
            (np.array([-d / 2, w / 2, 0]), unit([-1, 1, -1])),
        ]
        return out
    if shape == "cylinder":
        R, h = size
        out = [
            (np.array([R * math.cos(a), R * math.sin(a), h / 2]), [math.cos(a), math.sin(a), 0])
            for a in (0, 1, 2.5, 4)
        ]
        out += [(np.array([0, 0, h]), [0, 0, 1]), (np.array([0, 0, 0]), [0, 0, -1])]
        out += [(np.array([R, 0, h]), unit([1, 0, 1])), (np.array([0, -R, 0]), unit([0, -1, -1]))]
        return out
    if shape == "sphere":
        (R,) = size
        dirs = [[1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], unit([1, 1, 1]), unit([-1, 2, -0.5])]
        return [(np.array([0, 0, R]) + R * np.asarray(u), u) for u in dirs]
    d, w, h = size
    n_slant = unit([0, h, w / 2])  # the +y slanted face: h y + (w/2) z = (w/2) h
    out = [
        (np.array([0, w / 4, h / 2]), n_slant),
        (np.array([0.3 * d, -w / 4, h / 2]), n_slant * [1, -1, 1]),
    ]
    out += [(np.array([s * d / 2, 0, h / 3]), [s, 0, 0]) for s in (-1, 1)]
    out += [(np.array([0, 0, 0]), [0, 0, -1]), (np.array([0, 0, h]), [0, 0, 1])]  # the apex ridge
    out += [(np.array([d / 2, w / 2, 0]), unit([1, 1, -1]))]
    return out


def check_surface(probe: Probe, obj: RealObject, geom: int) -> None:
    R = rot(obj.yaw)
    for s, n in surface_points(obj.shape, obj.size):
        s_w, n_w = obj.position + R @ s, R @ np.asarray(n)
        inside = probe.touches(s_w + n_w * (R_PROBE - DELTA))
        outside = probe.touches(s_w + n_w * (R_PROBE + DELTA))
        assert geom in inside, f"{obj.shape} {obj.size}: no contact just inside at {s} (normal {n})"
        assert geom not in outside, (
            f"{obj.shape} {obj.size}: contact just outside at {s} (normal {n})"
        )


SIZES = {
    "box": [(0.6, 0.4, 0.3), (0.03, 0.05, 0.02), (0.08, 0.35, 0.161)],
    "cylinder": [(0.3, 0.5), (0.02, 0.04), (0.05, 1.0)],
    "sphere": [(0.25,), (0.01,), (0.1,)],
    "prism": [(0.3, 0.6, 0.45), (0.02, 0.04, 0.03), (0.09, 0.13, 0.30)],
}


@pytest.mark.parametrize("shape", list(SIZES))
def test_resized_geoms_touch_just_inside_and_not_just_outside(shape: str) -> None:
    """Grow, shrink and grow again one slot, each time at a new pose: a size that was not really
    applied (geom_size, rbound, aabb, mesh vertices) shows as a missed or a phantom contact."""
    m, d, pool = build()
    probe = Probe(m, d)
    for i, size in enumerate(SIZES[shape]):
        obj = RealObject("o", shape, size, [0.5 + 0.1 * i, -0.2 * i, 0.05 * i], yaw=0.4 + 0.7 * i)
        geom = pool.place(obj)
        check_surface(probe, obj, geom)


@pytest.mark.parametrize("shape", list(SIZES))
def test_contacts_agree_with_the_true_geometry_at_random_points(shape: str) -> None:
    m, d, pool = build()
    probe = Probe(m, d)
    rng = np.random.default_rng(11)
    obj = RealObject("o", shape, SIZES[shape][0], [0.2, 0.1, 0.0], yaw=-0.6)
    pool.place(obj)
    # resized in place
    pool.place(RealObject("o", shape, SIZES[shape][2], [0.2, 0.1, 0.0], yaw=-0.6))
    obj = pool.placed["o"]
    half = obj.local_half_extents  # sample around the object: its local box grown by 30 % + 2 cm
    centre = np.array([0.0, 0.0, half[2]])
    q = centre + rng.uniform(-1, 1, (600, 3)) * (1.3 * half + 0.02)
    checked = inside = 0
    for x in obj.to_world(q):
        sd = obj.signed_distance(x) - R_PROBE
        if abs(sd) < DELTA:
            continue
        checked += 1
        inside += sd < 0
        assert (len(probe.touches(x)) > 0) == (sd < 0), f"{shape} at {x}: sdf - r = {sd}"
    assert inside > 50 and checked - inside > 50


def test_removed_object_makes_no_contact_and_its_slot_is_reused() -> None:
    m, d, pool = build()
    probe = Probe(m, d)
    box = RealObject("b", "box", (0.4, 0.4, 0.4), [1, 0, 0])
    g = pool.place(box)
    assert probe.touches([1, 0, 0.2]) == [g]
    pool.remove("b")
    assert probe.touches([1, 0, 0.2]) == []
    assert probe.touches(PARK + [0, 0, 0.05]) == []  # parked slots are disabled, not only far away
    assert m.geom_rgba[g, 3] == 0.0
    assert pool.object_of_geom(g) is None
    with pytest.raises(PoolError, match="no object 'b'"):
        pool.remove("b")
    g2 = pool.place(RealObject("c", "box", (0.1, 0.1, 0.1), [0, 0, 0]))
    g3 = pool.place(RealObject("e", "box", (0.1, 0.1, 0.1), [0, 1, 0]))
    assert {g2, g3} == set(pool.geom_of(k) for k in ("c", "e")) and g in {g2, g3}
    assert pool.object_of_geom(g2) == "c"


def test_moved_object_collides_at_its_new_place_only() -> None:
    m, d, pool = build()
    probe = Probe(m, d)
    cyl = RealObject("c", "cylinder", (0.1, 0.3), [1, 0, 0])
    g = pool.place(cyl)
    assert probe.touches([1.0, 0.0, 0.15]) == [g]
    pool.move("c", [2.0, 0.5, 0.1])
    assert probe.touches([1.0, 0.0, 0.15]) == []
    assert probe.touches([2.0, 0.5, 0.25]) == [g]
    # its top moved up by 0.1 too
    assert probe.touches([2.0, 0.5, 0.1 + 0.3 + R_PROBE + DELTA]) == []
    with pytest.raises(PoolError, match="position must be 3 finite"):
        pool.move("c", [1, 2])


def test_yaw_turns_the_object() -> None:
    m, d, pool = build()
    probe = Probe(m, d)
    g = pool.place(RealObject("b", "box", (0.1, 0.6, 0.2), [0, 0, 0]))  # long along y
    assert probe.touches([0.0, 0.25, 0.1]) == [g] and probe.touches([0.25, 0.0, 0.1]) == []
    pool.move("b", [0, 0, 0], yaw=math.pi / 2)  # now long along x
    assert probe.touches([0.25, 0.0, 0.1]) == [g] and probe.touches([0.0, 0.25, 0.1]) == []


def test_moving_objects_advance_with_their_velocity() -> None:
    m, d, pool = build()
    probe = Probe(m, d)
    g = pool.place(
        RealObject("s", "sphere", (0.05,), [0, 0, 0], appear_at=1.0, velocity=[0.5, 0, 0]), t=1.0
    )
    assert probe.touches([0, 0, 0.05]) == [g]
    pool.advance(3.0)  # 2 s at 0.5 m/s
    assert probe.touches([0, 0, 0.05]) == [] and probe.touches([1.0, 0, 0.05]) == [g]
    with pytest.raises(PoolError, match="moves with velocity"):
        pool.move("s", [0, 1, 0])
    pool.move("s", [0, 1, 0], t=3.0)  # continues from here
    assert probe.touches([0, 1, 0.05]) == [g]
    pool.advance(4.0)
    assert probe.touches([0, 1, 0.05]) == [] and probe.touches([0.5, 1, 0.05]) == [g]


def test_contact_bits_touch_robot_geoms_but_not_the_floor() -> None:
    m, d, pool = build()
    g = pool.place(RealObject("b", "box", (0.4, 0.4, 0.4), [0, 0, 0]))
    assert Probe(m, d, "foot_probe").touches([0, 0, 0.2]) == [g]  # FLOORED robot geoms (contype 4)
    Probe(m, d, "foot_probe").park()
    assert Probe(m, d, "floor_probe").touches([0, 0, 0.2]) == []  # the floor's bits


def test_known_prisms_get_exact_slots_and_runtime_prisms_the_spare() -> None:
    exp2 = load_scenario("exp2").objects[0]
    m, d, pool = build(known=[exp2], prisms=1)
    assert pool.capacity["prism"] == 2
    probe = Probe(m, d)
    g = pool.place(exp2)
    check_surface(probe, exp2, g)
    late = RealObject("late", "prism", (0.2, 0.5, 0.1), [2.0, 0.0, 0.0], yaw=0.3)
    g2 = pool.place(late)
    assert g2 != g
    check_surface(probe, late, g2)
    check_surface(probe, exp2, g)  # the first prism is unchanged
    with pytest.raises(
        PoolError, match=r"object 'third': all 2 prism slots of the pool are in use"
    ):
        pool.place(RealObject("third", "prism", (0.1, 0.1, 0.1), [3, 0, 0]))


def test_sync_makes_the_pool_hold_exactly_the_snapshot() -> None:
    m, d, pool = build()
    probe = Probe(m, d)
    a = RealObject("a", "box", (0.2, 0.2, 0.2), [0, 0, 0])
    b = RealObject("b", "sphere", (0.1,), [1, 0, 0])
    pool.sync([a, b])
    assert set(pool.placed) == {"a", "b"}
    pool.sync([RealObject("b", "cylinder", (0.1, 0.2), [1, 0, 0])])  # b changed shape, a is gone
    assert set(pool.placed) == {"b"} and pool.placed["b"].shape == "cylinder"
    assert probe.touches([0, 0, 0.1]) == []
    assert probe.touches([1, 0, 0.15]) == [pool.geom_of("b")]


def test_pool_is_added_once_and_counts_are_checked() -> None:
    spec = mujoco.MjSpec()
    add_obstacle_pool(spec, boxes=1, cylinders=0, spheres=0, prisms=0)
    with pytest.raises(PoolError, match="already has a body 'pool_box_0'"):
        add_obstacle_pool(spec, boxes=1)
    with pytest.raises(PoolError, match="number of cylinder slots"):
        add_obstacle_pool(mujoco.MjSpec(), cylinders=-1)
    empty = mujoco.MjSpec().compile()
    with pytest.raises(PoolError, match="no obstacle pool"):
        ObstaclePool(empty, mujoco.MjData(empty))


@pytest.mark.parametrize("shape", list(SIZES))
def test_static_slots_hold_their_object_exactly(shape: str) -> None:
    """A static slot (a world geom compiled at the object's pose) makes contact where the object
    is, only once placed, and not after it is removed; it takes no mocap slot."""
    objs = [
        RealObject(f"s{i}", shape, size, [0.5 + 0.7 * i, -0.3 * i, 0.0], yaw=0.4 - 0.9 * i)
        for i, size in enumerate(SIZES[shape])
    ]
    m, d, pool = build(static=objs)
    probe = Probe(m, d)
    s, n = surface_points(shape, objs[0].size)[0]
    R = rot(objs[0].yaw)
    just_inside = objs[0].position + R @ (s + np.asarray(n) * (R_PROBE - DELTA))
    assert probe.touches(just_inside) == []  # not there before it appears
    for o in objs:
        g = pool.place(o)
        assert m.geom_bodyid[g] == 0 and pool.object_of_geom(g) == o.id
        check_surface(probe, o, g)
    assert pool.capacity == {"box": 2, "cylinder": 1, "sphere": 1, "prism": 1}
    assert all(slot.object_id is None for v in pool._slots.values() for slot in v)
    pool.remove(objs[0].id)
    assert probe.touches(just_inside) == []


def test_an_object_that_is_not_its_static_slot_object_takes_a_mocap_slot() -> None:
    box = RealObject("b", "box", (0.2, 0.2, 0.2), [1.0, 0.0, 0.0])
    m, d, pool = build(static=[box])
    probe = Probe(m, d)
    g_static = pool.place(box)
    moved = RealObject("b", "box", (0.2, 0.2, 0.2), [2.0, 0.0, 0.0])
    g = pool.place(moved)  # the same id elsewhere: a mocap slot, the static one off
    assert g != g_static and m.geom_bodyid[g] != 0
    assert probe.touches([1.0, 0.0, 0.1]) == [] and probe.touches([2.0, 0.0, 0.1]) == [g]
    assert pool.place(box) == g_static  # back where it was compiled: the static slot again
    assert probe.touches([2.0, 0.0, 0.1]) == [] and probe.touches([1.0, 0.0, 0.1]) == [g_static]
    pool.move("b", [3.0, 0.0, 0.0])
    assert probe.touches([3.0, 0.0, 0.1]) == [pool.geom_of("b")] != [g_static]
    rolling = RealObject("b", "box", (0.2, 0.2, 0.2), [1.0, 0.0, 0.0], velocity=[0.1, 0, 0])
    assert pool.place(rolling, t=0.0) != g_static  # a moving object never takes a static slot


def test_sync_leaves_out_what_finds_no_slot_and_says_why() -> None:
    m, d, pool = build(boxes=1, cylinders=0, spheres=0, prisms=0)
    a = RealObject("a", "box", (0.2, 0.2, 0.2), [0, 0, 0])
    b = RealObject("b", "box", (0.1, 0.1, 0.1), [1, 0, 0])
    refused = pool.sync([a, b])
    assert set(pool.placed) == {"a"}
    assert len(refused) == 1 and "object 'b': all 1 box slots" in refused[0]
    assert pool.sync([a, b]) == refused  # a is unchanged, b still has no slot
    assert pool.sync([b]) == [] and set(pool.placed) == {"b"}  # a's slot freed first
