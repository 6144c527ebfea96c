"""The hierarchy's broadphase (paper III-C-2): which obstacles come near the whole-robot bounding
line (BBL) inflated by the activation distance d_a.

The obstacles' shapes sit in a coal AABB tree; one ``collide()`` of the inflated BBL capsule
against it finds them, running coal's exact narrow phase on the tree's candidates. For a handful
of shapes (<= DIRECT_CULL_MAX_SHAPES) the tree's fixed cost dominates and the query collides with
each shape instead. The tree query is cached (``ObstacleBroadphase._cull_tree``). coal's binding
keeps every object registered in a tree alive until the tree dies, so the tree is rebuilt with
only the live shapes once the registrations exceed twice those plus TREE_REBUILD_SLACK
(amortized O(1) per update). The measurements behind these choices: docs/rca.md, "Distances".
"""

from __future__ import annotations

import math

import coal
import numpy as np

from tests.old_distance.obstacles import Obstacle

#: the broadphase query is inflated by this much more (m), so that coal's collision tolerance can
#: only add obstacles, never drop one whose distance to the BBL is just below the activation
#: distance
BROADPHASE_MARGIN = 1e-6
#: the AABB tree is queried with the inflated BBL grown by this much more (m); until the BBL has
#: moved or grown by this margin, the obstacles the query found are the candidates, and only they
#: are tested exactly (``ObstacleBroadphase._cull_tree``)
CULL_CACHE_MARGIN = 0.25
#: up to this many obstacle shapes, the BBL query collides with each directly; above it the AABB
#: tree is faster
DIRECT_CULL_MAX_SHAPES = 20
TREE_REBUILD_SLACK = 64  # registrations beyond twice the live shapes before the tree is rebuilt


class ObstacleBroadphase:
    """The obstacles' AABB tree and the BBL capsule query against it.

    ``query_geometry`` is the BBL core as a coal capsule (a sphere if the BBL is a point), centred
    on the BBL axis; its radius is set per query.
    """

    def __init__(self, query_geometry: coal.CollisionGeometry, query_tf: coal.Transform3s) -> None:
        self._tree = coal.DynamicAABBTreeCollisionManager()
        self._tree_dirty = False
        self._registered = 0  # registerObject calls on this tree (the binding keeps each object)
        self._owner: dict[int, Obstacle] = {}  # coal geometry id -> obstacle
        self._query_geom = query_geometry
        self._query = coal.CollisionObject(query_geometry, query_tf)
        self._query_id = query_geometry.id()
        self._callback = coal.CollisionCallBackDefault()
        # one contact per colliding shape pair
        self._callback.data.request.num_max_contacts = 1 << 30
        self._creq, self._cres = coal.CollisionRequest(), coal.CollisionResult()
        #: set when the obstacle set changes (``rebalance``): test shapes one by one
        self._direct: bool | None = None
        #: the tree query's candidates: (generation, BBL axis ends (2, 3), inflated radius,
        #: obstacles)
        self.cache: tuple | None = None
        self.queries = 0  # tree queries made (the others used the cached candidates)

    # -- the obstacle set ---------------------------------------------------------------------
    def add(self, ob: Obstacle) -> None:
        for s, obj in zip(ob.shapes, ob.objects):
            self._owner[s.geometry.id()] = ob
            self._tree.registerObject(obj)
        self._registered += len(ob.objects)
        self._tree_dirty = True

    def remove(self, ob: Obstacle) -> None:
        for s, obj in zip(ob.shapes, ob.objects):
            self._tree.unregisterObject(obj)
            del self._owner[s.geometry.id()]
        self._tree_dirty = True

    def clear(self) -> None:
        self._owner.clear()
        self._tree = coal.DynamicAABBTreeCollisionManager()  # clear() would keep the old objects
        self._registered = 0

    def rebalance(self, obstacles: list[Obstacle]) -> None:
        """After the obstacle set changed: rebuild the tree if it holds too many dead objects,
        choose direct tests or the tree, and set the tree up if it is used."""
        n_shapes = sum(len(o.objects) for o in obstacles)
        if self._registered > 2 * n_shapes + TREE_REBUILD_SLACK:
            self._rebuild_tree(obstacles)
        self._direct = True if n_shapes <= DIRECT_CULL_MAX_SHAPES else None
        if self._tree_dirty and not self._direct:
            self._tree.setup()
            self._tree_dirty = False

    def _rebuild_tree(self, obstacles: list[Obstacle]) -> None:
        """A new AABB tree holding only the live shapes: destroying the old one frees the objects
        of removed and moved obstacles, which its binding had kept alive."""
        tree = coal.DynamicAABBTreeCollisionManager()
        n = 0
        for o in obstacles:
            for obj in o.objects:
                tree.registerObject(obj)
                n += 1
        self._tree, self._registered, self._tree_dirty = tree, n, True

    # -- the query ----------------------------------------------------------------------------
    def active(
        self,
        obstacles: list[Obstacle],
        inflated: float,
        bbl_tf: coal.Transform3s,
        ends: np.ndarray,
        generation: int,
    ) -> list[Obstacle]:
        """The obstacles (in order) with a shape that intersects the BBL capsule at ``bbl_tf`` of
        radius ``inflated`` = R_BBL + d_a (plus BROADPHASE_MARGIN); ``ends`` are the BBL axis's
        end points, ``generation`` numbers the obstacle set (the cache's key)."""
        active: list[Obstacle] = []
        if obstacles:
            self._query_geom.radius = inflated + BROADPHASE_MARGIN
            self._query_geom.computeLocalAABB()
            self._query.setTransform(bbl_tf)
            self._query.computeAABB()
            if self._direct is not None:  # few shapes: one exact collide() each beats the tree
                creq, cres, query, collide = self._creq, self._cres, self._query, coal.collide
                for ob in obstacles:
                    for obj in ob.objects:
                        cres.clear()
                        if collide(query, obj, creq, cres):
                            active.append(ob)
                            break
            else:
                active = self._cull_tree(inflated, ends, generation)
        return active

    def _cull_tree(self, inflated: float, ends: np.ndarray, generation: int) -> list[Obstacle]:
        """``active`` through the tree (``self._query`` is the exact capsule).

        The tree is queried with the radius grown by CULL_CACHE_MARGIN, and its hits kept as
        candidates while the cached capsule contains the current one: with the axis ends moved by
        at most s, every point of the new axis is within s of the old axis (segments interpolate
        their ends), so capsule(new axis, r) lies inside capsule(old axis, r + s), and a shape
        outside the cached capsule cannot meet the current one while inflated + s <= the cached
        radius. The candidates are then tested exactly (one collide() per shape, as for a few
        shapes), so the result is the exact query's."""
        c = self.cache
        if c is not None and c[0] == generation:
            a, b = c[1]
            shift = max(math.dist(ends[0].tolist(), a), math.dist(ends[1].tolist(), b))
            if inflated + shift > c[2]:
                c = None
        else:
            c = None
        query, geom = self._query, self._query_geom
        if c is None:
            radius = inflated + CULL_CACHE_MARGIN
            geom.radius = radius + BROADPHASE_MARGIN
            geom.computeLocalAABB()
            query.computeAABB()
            cb = self._callback
            cb.init()
            self._tree.collide(query, cb)
            self.queries += 1
            hit: set = set()
            if cb.data.result.numContacts():
                owner, qid = self._owner, self._query_id
                hit = {
                    owner[(k.o2 if k.o1.id() == qid else k.o1).id()]
                    for k in cb.data.result.getContacts()
                }
            c = self.cache = (
                generation,
                ends.tolist(),
                radius,
                sorted(hit, key=lambda o: o.index),
            )
            geom.radius = inflated + BROADPHASE_MARGIN  # back to the exact query
            geom.computeLocalAABB()
            query.computeAABB()
        active = []
        creq, cres, collide = self._creq, self._cres, coal.collide
        for ob in c[3]:
            for obj in ob.objects:
                cres.clear()
                if collide(query, obj, creq, cres):
                    active.append(ob)
                    break
        return active
