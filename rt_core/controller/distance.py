"""SSV distance engine: signed distances, witness points, normals and distance gradients of the robot's
collision pairs (method.md section 1, paper III-C), for the 2 ms controller.

Pairs: every self pair of the SSV model (segment-segment) and every (obstacle segment, obstacle) pair
whose obstacle survives the hierarchical check against the whole-robot bounding line (BBL). A segment
pair's distance is the minimum over its element pairs.

Per pair l, with SSVs of core C_i and radius r_i:

    d_l   = dist(C_1, C_2) - r_1 - r_2            (negative when penetrating, never NaN)
    n_l   = (c_2 - c_1) / |c_2 - c_1|             c_i the closest core points (core-to-core)
    p_1   = c_1 + r_1 n,   p_2 = c_2 - r_2 n      witness points on the surfaces, so p_2 - p_1 = d n
    dd/dq = n^T (J_p2 - J_p1)                     (1 x nv, tangent space)

J_p is the translational Jacobian of the witness point held fixed in its link. With pinocchio's
joint Jacobians ``data.J`` (spatial, WORLD convention: linear part is the velocity of the body point at
the world origin) the point velocity is v_p = v_O + w x p, so J_p = J_v - [p]x J_w (the same as the
LOCAL_WORLD_ALIGNED frame Jacobian shifted from the frame origin o to p) and

    n^T J_p = n^T J_v + (p x n)^T J_w = [n, vec(p n^T)] [J_v; E J_w]     (E: 9 x 3 Levi-Civita)

restricted to the link's supporting joints. Since p_2 - p_1 = d n, p_2 x n = p_1 x n: both sides of
a pair share one coefficient row, and dd/dq = row [J_v; E J_w] * (support_2 - support_1), a single
matrix product for all pairs. An obstacle's J_p is zero (support_2 = 0).

If the cores intersect (|c_2 - c_1| = 0) the core direction does not exist: d = -(r_1 + r_2) and
n falls back to the direction between the two elements' centroids (z if they coincide). There d is
locally constant (no gradient); the fallback only gives a deterministic push-apart direction.

Hierarchy (III-C-2): the BBL is a line fixed in one segment's frame. Per evaluation its radius is the
smallest that encloses every robot SSV: max over all core vertices v of dist(v, axis) + r(v)
(exact, since the distance to a segment is convex and a core is the hull of its vertices).
An obstacle is paired with the segments only if its distance to the BBL is < the activation distance
d_a, i.e. if it intersects the BBL inflated to radius R_BBL + d_a. The obstacles' shapes sit in a coal
AABB tree (built when obstacles change); one ``collide()`` of the inflated BBL capsule against the
tree finds them, running coal's exact narrow phase on the tree's candidates. Measured against a
vectorized numpy bounding-sphere test plus an exact coal distance per candidate (same answers):
1 / 10 / 100 / 1000 / 3000 obstacles cost 7.5 / 7.2 / 9.6 / 23 / 46 us with the tree and
9.7 / 11.4 / 14.5 / 56 / 105 us with numpy, so the tree is kept. For a handful of shapes
(<= DIRECT_CULL_MAX_SHAPES) the tree's fixed cost dominates and the query collides with each shape.
coal's Python binding keeps every object ever registered alive until the tree itself is destroyed
(``unregisterObject`` does not drop the reference ``registerObject`` took): a moving obstacle,
re-registered at every perception update, leaked 0.8 kB per update (30 MB in a 10-minute soak).
So the tree is rebuilt, a new manager with only the live shapes, once the registrations since the
last rebuild exceed twice the live shapes plus TREE_REBUILD_SLACK (amortized O(1) per update; a
rebuild costs about 1 us per shape).

The tree query is cached: it is made with the inflated BBL grown by CULL_CACHE_MARGIN, and while
the current inflated BBL lies inside that capsule (axis ends moved by s, radius grown, with
R_BBL + d_a + s <= the cached radius) its hits are the candidates, each tested exactly by one
collide() per evaluation (``_cull_tree``): the same obstacles as a query every cycle. With 1000 far
obstacles the query is then made about once per 0.25 m of BBL motion instead of every cycle.

The controller's RCA needs less than a full evaluation: ``evaluate_data(data, detail=(d_self,
d_obstacle))`` evaluates every pair's distance (the per-pair minimum over element pairs is one
``np.minimum.reduceat``), but witness points, normals, radii and gradient rows only of the pairs
closer than their activation distance (NaN rows for the others), since H_coll and its slope are zero
beyond it; most cycles have no such pair. The cost is Python and binding overhead: about 80 calls
into pinocchio and coal (15 placements, 16 transforms, 32 self element pairs, 12 per active
obstacle) and 30 small array operations per cycle.

coal pitfalls handled here (measured): a GJK-based ``DistanceResult`` that returned d <= 0 keeps that
minimum in later calls unless cleared; the broadphase ``distance()`` default callback is not used
(it returns the last pair evaluated); EPA on flat cores returns -DBL_MAX and NaN (see above).

The engine reads only ``data.oMi`` and ``data.J``: ``computeJointJacobians(model, data, q)`` is all
``evaluate_data`` needs. Placements fixed in a body frame are stored in its parent joint's frame.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin

from rt_core.model.coal_shapes import CoalSSV, coal_ssv, transform_of
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV

SELF, OBSTACLE = 0, 1
#: a core distance at or below this (m) counts as intersecting cores (EPA on flat cores returns
#: -DBL_MAX and NaN normals, which this also catches)
CORE_CONTACT_EPS = 1e-9
_Z = np.array([0.0, 0.0, 1.0])
_DISTANCE_CALL = coal.ComputeDistance.__call__  # (functor, tf1, tf2, request, result) -> distance
_SET_TRANSFORM = coal.Transform3s.setTransform
_NAN_ENDS = np.full((2, 3), np.nan)
_NAN_ENDS.setflags(write=False)
#: the broadphase query is inflated by this much more (m), so that coal's collision tolerance can only
#: add obstacles, never drop one whose distance to the BBL is just below the activation distance
BROADPHASE_MARGIN = 1e-6
#: the AABB tree is queried with the inflated BBL grown by this much more (m); until the BBL has moved
#: or grown by this margin, the obstacles the query found are the candidates, and only they are tested
#: exactly (``DistanceEngine._cull_tree``)
CULL_CACHE_MARGIN = 0.25
#: up to this many obstacle shapes, the BBL query collides with each directly (1 shape: 1.1 us,
#: 16: 7.2 us, 32: 12.8 us); above it the AABB tree is faster (9.5-10 us at 1-64 shapes, measured)
DIRECT_CULL_MAX_SHAPES = 20
TREE_REBUILD_SLACK = 64  # registrations beyond twice the live shapes before the tree is rebuilt
#: coal's default (1e-6) leaves errors up to ~1e-7 m on nearly degenerate cores; 1e-9 is exact there
GJK_TOLERANCE = 1e-9


@dataclass(frozen=True)
class PairDistances:
    """All evaluated pairs of one evaluation, as arrays (P pairs, nv tangent dimensions).

    Pairs are ordered: the model's self pairs first (in file order), then per active obstacle (in
    the order obstacles were last set) one pair per obstacle segment (in ``obstacle_segments`` order).
    ``first`` indexes ``segment_names``; ``second`` indexes ``segment_names`` for self pairs and
    ``obstacle_ids`` for obstacle pairs.
    """

    kind: np.ndarray  # (P,) int8: SELF (0) or OBSTACLE (1); kind/first/second are read-only and
    first: np.ndarray  # (P,) int                                shared between evaluations while
    second: np.ndarray  # (P,) int                               the active set does not change
    d: np.ndarray  # (P,) signed distance (m)
    p1: np.ndarray  # (P, 3) witness point on the first body (world, m)
    p2: np.ndarray  # (P, 3) witness point on the second body or obstacle (world, m)
    n: np.ndarray  # (P, 3) unit normal, core 1 -> core 2
    grad: np.ndarray  # (P, nv) dd/dq (m per unit tangent displacement)
    r1: np.ndarray  # (P,) radius of the element of body 1 that realizes d
    r2: np.ndarray  # (P,) radius of the element of body 2 that realizes d
    segment_names: tuple[str, ...]
    obstacle_ids: tuple[str, ...]
    bbl_radius: float  # radius of the bounding line in this configuration (m)
    bbl_points: np.ndarray  # (2, 3) BBL axis end points (world, m)
    obstacles_total: int
    obstacles_active: int  # obstacles that passed the BBL check
    element_pairs: int  # narrow-phase calls made (element pairs of all evaluated segment pairs)
    n_self: int = 0  # self pairs: they are the first n_self pairs
    #: indices of the pairs whose p1, p2, n, grad, r1 and r2 were evaluated; None: every pair. The
    #: other pairs' entries of these are NaN (``evaluate_data(..., detail=...)``)
    detailed: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.d.shape[0])

    @property
    def c1(self) -> np.ndarray:
        """Closest core points of body 1 (world)."""
        return self.p1 - self.r1[:, None] * self.n

    @property
    def c2(self) -> np.ndarray:
        return self.p2 + self.r2[:, None] * self.n

    def names(self, i: int) -> tuple[str, str]:
        """(first segment, second segment or obstacle id) of pair i."""
        a = self.segment_names[int(self.first[i])]
        j = int(self.second[i])
        return a, (self.segment_names[j] if self.kind[i] == SELF else self.obstacle_ids[j])

    def labels(self) -> list[str]:
        return ["%s|%s" % self.names(i) for i in range(len(self))]


class _Block:
    """Element-pair narrow-phase work for a run of pairs (the self pairs, or one obstacle's pairs).

    ``tasks[k] = (ComputeDistance, transform 1, transform 2, result)``; pair i's element pairs are the
    tasks listed in row i of ``pad`` (padded with the sentinel index ``len(tasks)``, whose distance
    is +inf). Per task (and the sentinel): ``radii`` = r_1 + r_2, ``r1``, ``r2``, ``e1`` (robot
    element of side 1), and side 2 as a robot element ``e2`` (self) or a fixed centroid (obstacle).
    """

    def __init__(
        self,
        tasks: list,
        groups: list[list[int]],
        r1: list[float],
        r2: list[float],
        e1: list[int],
        e2: list[int] | None,
        c2: np.ndarray | None,
    ) -> None:
        self.tasks = tasks
        self.results = [t[3] for t in tasks] + [None]  # aligned with the sentinel slot
        self.groups = groups
        self.sentinel = len(tasks)
        self.r1 = np.array(r1 + [np.inf])
        self.r2 = np.array(r2 + [np.inf])
        self.radii = self.r1 + self.r2
        self.e1 = np.array(e1 + [0], dtype=int)
        self.e2 = None if e2 is None else np.array(e2 + [0], dtype=int)
        self.c2 = c2
        self.width = max([1] + [len(g) for g in groups])
        self.pad = self.padded(self.width)
        #: the tasks as columns (functor, transform 1, transform 2, request, result), for
        #: ``map(_DISTANCE_CALL, *columns)``: a quarter cheaper than unpacking each task tuple
        self.columns: tuple = ()

    def set_request(self, req: coal.DistanceRequest) -> None:
        t = self.tasks
        self.columns = (
            [x[0] for x in t],
            [x[1] for x in t],
            [x[2] for x in t],
            [req] * len(t),
            [x[3] for x in t],
        )

    def padded(self, width: int) -> np.ndarray:
        pad = np.full((len(self.groups), width), self.sentinel, dtype=int)
        for i, g in enumerate(self.groups):
            pad[i, : len(g)] = g
        return pad


@dataclass(eq=False)
class _Obstacle:
    """One obstacle: its SSVs, coal shapes (fixed world transforms) and broadphase objects."""

    oid: str
    ssvs: tuple[SSV, ...]
    shapes: list[CoalSSV]
    transforms: list[coal.Transform3s]
    objects: list[coal.CollisionObject]  # registered in the broadphase tree
    block: _Block  # obstacle segments x robot elements x obstacle SSVs
    index: int = -1  # position in the current obstacle order
    pad: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 0), dtype=int)
    )  # block.pad at the global width


def validate_obstacle(obstacle_id: object, ssvs: object) -> tuple[str, tuple[SSV, ...]]:
    """Check an obstacle's id and SSVs; raises ValueError naming what is wrong."""
    if not isinstance(obstacle_id, str) or not obstacle_id:
        raise ValueError(f"obstacle id must be a non-empty string, got {obstacle_id!r}")
    if isinstance(ssvs, SSV) or not isinstance(ssvs, Sequence) or len(ssvs) == 0:
        raise ValueError(
            f"obstacle {obstacle_id!r}: ssvs must be a non-empty list of SSV, got {ssvs!r}"
        )
    out = []
    for i, s in enumerate(ssvs):
        where = f"obstacle {obstacle_id!r} ssv[{i}]"
        if not isinstance(s, SSV):
            raise ValueError(f"{where}: must be an SSV, got {type(s).__name__}")
        pts = np.asarray(s.points)
        k = {"point": 1, "line": 2, "triangle": 3}.get(s.kind)
        if k is None:
            raise ValueError(f"{where}.kind: must be point, line or triangle, got {s.kind!r}")
        if pts.shape != (k, 3):
            raise ValueError(f"{where}.points: a {s.kind} needs shape ({k}, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError(f"{where}.points: must be finite, got {pts.tolist()}")
        r = s.radius
        if (
            isinstance(r, bool)
            or not isinstance(r, (int, float))
            or not math.isfinite(r)
            or r < 0.0
        ):
            raise ValueError(f"{where}.radius: must be a finite number >= 0, got {r!r}")
        out.append(s)
    return obstacle_id, tuple(out)


@dataclass
class _Layout:
    """Index and metadata arrays of one active set (the self pairs plus the active obstacles)."""

    key: tuple
    blocks: list[_Block]
    offsets: np.ndarray  # start of each block in the concatenated task list
    idx: np.ndarray  # (P, W) padded task indices per pair
    rows: np.ndarray  # arange(P)
    results: list  # coal results, aligned with the task indices
    radii: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    kind: np.ndarray
    first: np.ndarray
    second: np.ndarray
    mdiff: np.ndarray  # (P, nv) support mask of body 2 minus body 1 (obstacles: 0)
    n_self: int = 0
    starts: np.ndarray | None = (
        None  # first task index of each pair (a pair's tasks are contiguous)
    )
    tasks_of: list | None = None  # per pair: its task indices (lists)
    r12: np.ndarray | None = None  # (T, 2): r1, r2 per task
    thresholds: dict = field(
        default_factory=dict
    )  # detail (d_self, d_obstacle) -> (P,) per-pair bound
    _last_detail: tuple | None = None
    _last_threshold: np.ndarray | None = None

    def threshold(self, detail: tuple[float, float]) -> np.ndarray:
        """Per pair: d_self for self pairs, d_obstacle for obstacle pairs (cached per ``detail``)."""
        if detail is self._last_detail:
            return self._last_threshold
        t = self.thresholds.get(detail)
        if t is None:
            t = self.thresholds[detail] = np.where(
                self.kind == SELF, float(detail[0]), float(detail[1])
            )
        self._last_detail, self._last_threshold = detail, t
        return t


def _levi_civita_9() -> np.ndarray:
    """E (9 x 3) with E[3 j + k, i] = eps_ijk, so that vec(p n^T) @ E = p x n."""
    E = np.zeros((9, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        E[3 * j + k, i] = 1.0
        E[3 * k + j, i] = -1.0
    return E


_LEVI_CIVITA_9 = _levi_civita_9()


@dataclass
class _Profile:
    """Stage times of the last evaluation (s), filled when ``DistanceEngine.profile`` is set."""

    robot: float = 0.0  # segment and element placements, BBL radius
    cull: float = 0.0  # the broadphase query of the inflated BBL
    narrow: float = 0.0  # coal calls of all element pairs
    witness: float = 0.0  # per-pair minima, witness points, normals
    gradient: float = 0.0  # Jacobian products and result assembly
    narrow_calls: int = 0


class DistanceEngine:
    """Evaluates all collision pairs of the robot and the current obstacle set.

    ``obstacle_activation`` (m) is the distance below which an obstacle is paired with the segments.
    Obstacles are set between evaluations (``set_obstacle``, ``remove_obstacle``,
    ``clear_obstacles``); the robot side is built once.
    """

    def __init__(self, robot: RobotModel, obstacle_activation: float = 0.15) -> None:
        if (
            isinstance(obstacle_activation, bool)
            or not isinstance(obstacle_activation, (int, float))
            or not math.isfinite(obstacle_activation)
            or obstacle_activation <= 0.0
        ):
            raise ValueError(
                f"obstacle_activation must be a finite number > 0 (m), got {obstacle_activation!r}"
            )
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.nv = robot.model.nv
        self.activation = float(obstacle_activation)
        self.profile = False
        self.last_profile = _Profile()

        ssv = robot.ssv
        self.segment_names: tuple[str, ...] = tuple(ssv.segments)
        seg_index = {s: i for i, s in enumerate(self.segment_names)}
        # each segment is a BODY frame; everything fixed in it is stored in its parent joint's frame
        # (jMf folded in), because data.oMi is cheaper to read than data.oMf and is filled by
        # computeJointJacobians alone
        frames = [self.model.frames[robot.frame_id(s)] for s in self.segment_names]
        self._seg_joint = [f.parentJoint for f in frames]
        jMf = np.stack([f.placement.homogeneous for f in frames])
        S = len(self.segment_names)
        self._seg_mask = np.zeros((S, self.nv))
        for i, joint in enumerate(self._seg_joint):
            for j in self.model.supports[joint]:
                if j == 0:
                    continue
                jm = self.model.joints[j]
                self._seg_mask[i, jm.idx_v : jm.idx_v + jm.nv] = 1.0

        # robot elements: shapes, their placement in the link, persistent world transforms
        self._elements: list[CoalSSV] = []
        elem_seg: list[int] = []
        self._seg_elems: list[list[int]] = [[] for _ in range(S)]
        for i, name in enumerate(self.segment_names):
            for s in ssv.segments[name].ssvs:
                self._seg_elems[i].append(len(self._elements))
                self._elements.append(coal_ssv(s))
                elem_seg.append(i)
        self._elem_seg = np.array(elem_seg, dtype=int)
        self._elem_radius = np.array([e.radius for e in self._elements])
        self._elem_local = jMf[self._elem_seg] @ np.stack([e.placement for e in self._elements])
        E = len(self._elements)
        self._H_seg = np.zeros((S, 4, 4))
        self._H_elem = np.zeros((E, 4, 4))
        self._elem_tf = [coal.Transform3s() for _ in range(E)]
        self._tf_views = [
            (tf, self._H_elem[e, :3, :3], self._H_elem[e, :3, 3])
            for e, tf in enumerate(self._elem_tf)
        ]
        # core vertices (link frame) for the BBL radius
        verts, vseg, vrad = [], [], []
        for e, el in enumerate(self._elements):
            for p in el.core_points:
                verts.append(p)
                vseg.append(elem_seg[e])
                vrad.append(el.radius)
        # BBL: a line fixed in its segment's frame; its core as a radius-0 capsule is the broadphase query
        # (coal's capsule frame: centred on the line, z along it, half length h)
        self._bbl_seg = seg_index[ssv.bbl.segment]
        bbl_points = np.asarray(ssv.bbl.points, dtype=float)
        self._bbl_shape = coal_ssv(SSV("line", bbl_points, 0.0))
        self._bbl_local = jMf[self._bbl_seg] @ self._bbl_shape.placement
        g = self._bbl_shape.geometry
        self._bbl_h = float(g.halfLength) if isinstance(g, coal.Capsule) else 0.0
        self._bbl_ends = np.array([[0.0, 0.0], [0.0, 0.0], [-self._bbl_h, self._bbl_h], [1.0, 1.0]])
        # core vertices per segment, homogeneous in the parent joint frame, padded to the same count
        # with copies of the segment's first vertex (so that the maximum is unchanged): (S, 4, K)
        vseg_a = np.array(vseg, dtype=int)
        vh = np.column_stack([np.array(verts), np.ones(len(verts))])
        vert_h = np.einsum("vij,vj->vi", jMf[vseg_a], vh)
        K = max(int(np.count_nonzero(vseg_a == i)) for i in range(S))
        self._vert_pad = np.zeros((S, 4, K))
        self._vert_pad_rad = np.zeros((S, K))
        for i in range(S):
            mine = np.flatnonzero(vseg_a == i)
            mine = np.concatenate([mine, np.full(K - len(mine), mine[0])])
            self._vert_pad[i] = vert_h[mine].T
            self._vert_pad_rad[i] = np.asarray(vrad)[mine]
        self._bbl_tf = coal.Transform3s()
        self._bbl_H = np.zeros((4, 4))
        self._bbl_R, self._bbl_t = self._bbl_H[:3, :3], self._bbl_H[:3, 3]

        # the request: signed distances; coal's GJK is exact for these polytope/analytic cores
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        self._req.gjk_tolerance = GJK_TOLERANCE

        # self pairs: all element pairs of each segment pair
        self._self_first = np.array([seg_index[a] for a, _ in ssv.self_pairs], dtype=int)
        self._self_second = np.array([seg_index[b] for _, b in ssv.self_pairs], dtype=int)
        tasks: list = []
        groups: list[list[int]] = []
        r1: list[float] = []
        r2: list[float] = []
        e1: list[int] = []
        e2: list[int] = []
        for a, b in ssv.self_pairs:
            g = []
            for ea in self._seg_elems[seg_index[a]]:
                for eb in self._seg_elems[seg_index[b]]:
                    A, B = self._elements[ea], self._elements[eb]
                    g.append(len(tasks))
                    tasks.append(
                        (
                            coal.ComputeDistance(A.geometry, B.geometry),
                            self._elem_tf[ea],
                            self._elem_tf[eb],
                            coal.DistanceResult(),
                        )
                    )
                    r1.append(A.radius)
                    r2.append(B.radius)
                    e1.append(ea)
                    e2.append(eb)
            groups.append(g)
        self._self = _Block(tasks, groups, r1, r2, e1, e2, None)
        self._self.set_request(self._req)
        self._n_self = len(groups)
        # dd/dq = (n^T [I, -[p]x] J_world) * (mask_2 - mask_1): p_2 x n = p_1 x n since p_2 - p_1 = d n
        self._self_mdiff = self._seg_mask[self._self_second] - self._seg_mask[self._self_first]

        self._obstacle_segments = np.array([seg_index[s] for s in ssv.obstacle_segments], dtype=int)
        self._obs_mdiff = -self._seg_mask[self._obstacle_segments]
        # coal transforms only of the elements in some pair (the others enter only the BBL radius)
        used = set(self._self.e1[:-1].tolist()) | set(self._self.e2[:-1].tolist())
        for seg in self._obstacle_segments:
            used |= set(self._seg_elems[seg])
        self._tf_views = [v for e, v in enumerate(self._tf_views) if e in used]
        self._tf_columns = tuple(
            list(c) for c in zip(*self._tf_views)
        )  # transforms, R views, t views
        self._obstacles: dict[str, _Obstacle] = {}
        self._obs_order: list[_Obstacle] = []
        self._obs_ids: tuple[str, ...] = ()
        # broadphase: an AABB tree of the obstacles' shapes, queried with the BBL inflated by the
        # activation distance; collide() runs the exact narrow phase on the tree's candidates
        self._tree = coal.DynamicAABBTreeCollisionManager()
        self._tree_dirty = False
        self._registered = 0  # registerObject calls on this tree (the binding keeps each object)
        self._owner: dict[int, _Obstacle] = {}  # coal geometry id -> obstacle
        self._query_geom = (
            self._bbl_shape.geometry
        )  # capsule (sphere if the BBL is a point) on the BBL axis
        self._query = coal.CollisionObject(self._query_geom, self._bbl_tf)
        self._query_id = self._query_geom.id()
        self._callback = coal.CollisionCallBackDefault()
        self._callback.data.request.num_max_contacts = (
            1 << 30
        )  # one contact per colliding shape pair
        self._creq, self._cres = coal.CollisionRequest(), coal.CollisionResult()
        self._direct: bool | None = (
            None  # set when the obstacle set changes: test shapes one by one
        )
        #: the tree query's candidates: (generation, BBL axis ends (2, 3), inflated radius, obstacles)
        self._cull_cache: tuple | None = None
        self.cull_queries = 0  # tree queries made (the others used the cached candidates)
        self._width = self._self.width
        self._self_pad = self._self.pad
        self._obs_dirty = False
        self._generation = 0
        self._last_layout: _Layout | None = None
        self._JJ = np.zeros((12, self.nv))
        self._t_witness = 0.0

    # -- obstacles ------------------------------------------------------------------------------
    @property
    def obstacle_ids(self) -> tuple[str, ...]:
        return tuple(self._obstacles)

    def set_obstacle(self, obstacle_id: str, ssvs: Sequence[SSV]) -> None:
        """Add the obstacle or replace (move) the one with this id; SSV points in the world frame."""
        oid, ssvs = validate_obstacle(obstacle_id, ssvs)
        shapes = [coal_ssv(s) for s in ssvs]
        tfs = [transform_of(s.placement) for s in shapes]
        tasks: list = []
        groups: list[list[int]] = []
        r1: list[float] = []
        r2: list[float] = []
        e1: list[int] = []
        c2: list[np.ndarray] = []
        for seg in self._obstacle_segments:
            g = []
            for ea in self._seg_elems[seg]:
                A = self._elements[ea]
                for s, tf in zip(shapes, tfs):
                    g.append(len(tasks))
                    tasks.append(
                        (
                            coal.ComputeDistance(A.geometry, s.geometry),
                            self._elem_tf[ea],
                            tf,
                            coal.DistanceResult(),
                        )
                    )
                    r1.append(A.radius)
                    r2.append(s.radius)
                    e1.append(ea)
                    c2.append(s.placement[:3, 3])
            groups.append(g)
        block = _Block(tasks, groups, r1, r2, e1, None, np.array(c2))
        block.set_request(self._req)
        objects = []
        for s, tf in zip(shapes, tfs):
            obj = coal.CollisionObject(s.geometry, tf)
            obj.computeAABB()
            objects.append(obj)
        self._drop(oid)
        ob = _Obstacle(
            oid=oid, ssvs=ssvs, shapes=shapes, transforms=tfs, objects=objects, block=block
        )
        self._obstacles[oid] = ob
        for s, obj in zip(shapes, objects):
            self._owner[s.geometry.id()] = ob
            self._tree.registerObject(obj)
        self._registered += len(objects)
        self._obs_dirty = self._tree_dirty = True
        self._generation += 1

    def remove_obstacle(self, obstacle_id: str, missing_ok: bool = False) -> None:
        if obstacle_id not in self._obstacles:
            if missing_ok:
                return
            raise KeyError(f"no obstacle {obstacle_id!r} (known: {sorted(self._obstacles)})")
        self._drop(obstacle_id)
        self._obs_dirty = True
        self._generation += 1

    def clear_obstacles(self) -> None:
        self._obstacles.clear()
        self._owner.clear()
        self._tree = (
            coal.DynamicAABBTreeCollisionManager()
        )  # clear() would keep the old objects alive
        self._registered = 0
        self._obs_dirty = True
        self._generation += 1

    def _drop(self, oid: str) -> None:
        """Forget obstacle ``oid`` (if known) and take its shapes out of the broadphase tree."""
        ob = self._obstacles.pop(oid, None)
        if ob is None:
            return
        for s, obj in zip(ob.shapes, ob.objects):
            self._tree.unregisterObject(obj)
            del self._owner[s.geometry.id()]
        self._tree_dirty = True

    def _rebuild_tree(self) -> None:
        """A new AABB tree holding only the live shapes: destroying the old one frees the objects
        of removed and moved obstacles, which its binding had kept alive."""
        tree = coal.DynamicAABBTreeCollisionManager()
        n = 0
        for o in self._obstacles.values():
            for obj in o.objects:
                tree.registerObject(obj)
                n += 1
        self._tree, self._registered, self._tree_dirty = tree, n, True

    def _refresh_obstacles(self) -> None:
        """Rebuild the obstacle order, ids and padded index matrices; rebalance the tree."""
        self._obs_order = list(self._obstacles.values())
        self._obs_ids = tuple(self._obstacles)
        for i, o in enumerate(self._obs_order):
            o.index = i
        n_shapes = sum(len(o.objects) for o in self._obs_order)
        if self._registered > 2 * n_shapes + TREE_REBUILD_SLACK:
            self._rebuild_tree()
        self._direct = True if n_shapes <= DIRECT_CULL_MAX_SHAPES else None
        if self._tree_dirty and not self._direct:
            self._tree.setup()
            self._tree_dirty = False
        self._width = max([self._self.width] + [o.block.width for o in self._obs_order])
        self._self_pad = self._self.padded(self._width)
        for o in self._obs_order:
            if o.pad.shape[1:] != (self._width,):
                o.pad = o.block.padded(self._width)
        self._obs_dirty = False

    # -- evaluation -----------------------------------------------------------------------------
    def evaluate(self, q: np.ndarray) -> PairDistances:
        """Run the kinematics (``computeJointJacobians``) for q (nq) and evaluate all pairs."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ValueError(f"q must have shape ({self.model.nq},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(
                f"q must be finite, got non-finite entries at {np.flatnonzero(~np.isfinite(q)).tolist()}"
            )
        pin.computeJointJacobians(self.model, self.data, q)
        return self.evaluate_data(self.data)

    def evaluate_data(
        self, data: pin.Data, detail: tuple[float, float] | None = None
    ) -> PairDistances:
        """Evaluate all pairs from pinocchio data of this model (``robot.model``) on which
        ``computeJointJacobians`` has been run for the current configuration: it fills data.oMi and
        data.J, which is all this reads (the controller's IK data serves as it is).

        ``detail = (d_self, d_obstacle)`` (m): witness points, normals and gradients only of the
        self pairs with d < d_self and the obstacle pairs with d < d_obstacle (``detailed``; the
        other rows are NaN). Every pair's distance is evaluated either way. For the RCA, whose cost
        H_coll(d) and its slope are zero at d >= d_a, the detailed pairs are all it needs, and most
        cycles have none. In this mode the BBL (``bbl_radius``, ``bbl_points``) is only evaluated
        when there are obstacles to cull (else NaN).
        """
        prof = self.profile
        t0 = time.perf_counter() if prof else 0.0
        if self._obs_dirty:
            self._refresh_obstacles()

        # segment and element placements
        oMi = data.oMi.tolist()  # references into data, no copies: faster than indexing data.oMi
        H = self._H_seg
        for i, j in enumerate(self._seg_joint):
            H[i] = oMi[j].homogeneous
        np.matmul(H[self._elem_seg], self._elem_local, out=self._H_elem)
        deque(map(_SET_TRANSFORM, *self._tf_columns), 0)

        # BBL: axis in the world and the radius enclosing every element
        if detail is None or self._obs_order:
            # every core vertex relative to the BBL's centre c; with the unit axis z and half length h,
            # its distance to the axis segment is |w - clamp(w.z, -h, h) z|, w = v - c
            np.matmul(H[self._bbl_seg], self._bbl_local, out=self._bbl_H)
            z = self._bbl_H[:3, 2]
            w = np.matmul(H[:, :3, :], self._vert_pad)  # (S, 3, K) world
            w -= self._bbl_t[:, None]
            s = z @ w  # (S, K): w.z
            s.clip(-self._bbl_h, self._bbl_h, out=s)
            w -= z[:, None] * s[:, None, :]
            bbl_r = float((np.sqrt(np.einsum("ijk,ijk->ik", w, w)) + self._vert_pad_rad).max())
            ends = (self._bbl_H[:3] @ self._bbl_ends).T  # (2, 3): the axis end points
            self._bbl_tf.setTransform(self._bbl_R, self._bbl_t)
        else:  # nothing to cull
            bbl_r, ends = math.nan, _NAN_ENDS
        t1 = time.perf_counter() if prof else 0.0

        # hierarchy: obstacles that intersect the BBL inflated by the activation distance
        active: list[_Obstacle] = []
        if self._obs_order:
            self._query_geom.radius = bbl_r + self.activation + BROADPHASE_MARGIN
            self._query_geom.computeLocalAABB()
            self._query.setTransform(self._bbl_tf)
            self._query.computeAABB()
            if self._direct is not None:  # few shapes: one exact collide() each beats the tree
                creq, cres, query, collide = self._creq, self._cres, self._query, coal.collide
                for ob in self._obs_order:
                    for obj in ob.objects:
                        cres.clear()
                        if collide(query, obj, creq, cres):
                            active.append(ob)
                            break
            else:
                active = self._cull_tree(bbl_r + self.activation, ends)
        active_idx = [o.index for o in active]
        t2 = time.perf_counter() if prof else 0.0

        # narrow phase: every element pair of every segment pair; +inf closes each block (sentinel)
        raw = list(map(_DISTANCE_CALL, *self._self.columns))
        raw.append(math.inf)
        for ob in active:
            raw += map(_DISTANCE_CALL, *ob.block.columns)
            raw.append(math.inf)
        calls = len(raw) - 1 - len(active)
        t3 = time.perf_counter() if prof else 0.0

        if detail is None:
            result = self._assemble(data, raw, active, active_idx, bbl_r, ends, calls)
        else:
            result = self._assemble_detail(
                data, raw, active, active_idx, bbl_r, ends, calls, detail
            )
        if prof:
            t4 = time.perf_counter()
            p = self.last_profile
            p.robot, p.cull, p.narrow = t1 - t0, t2 - t1, t3 - t2
            p.witness, p.gradient = self._t_witness - t3, t4 - self._t_witness
            p.narrow_calls = calls
        return result

    def _cull_tree(self, inflated: float, ends: np.ndarray) -> list[_Obstacle]:
        """The obstacles (in order) with a shape that intersects the BBL capsule of radius
        ``inflated`` = R_BBL + d_a (plus BROADPHASE_MARGIN; ``self._query`` is that capsule).

        The tree is queried with the radius grown by CULL_CACHE_MARGIN, and its hits kept as
        candidates while the cached capsule contains the current one: with the axis ends moved by
        at most s, every point of the new axis is within s of the old axis (segments interpolate
        their ends), so capsule(new axis, r) lies inside capsule(old axis, r + s), and a shape
        outside the cached capsule cannot meet the current one while inflated + s <= the cached
        radius. The candidates are then tested exactly (one collide() per shape, as for a few
        shapes), so the result is the exact query's."""
        c = self._cull_cache
        if c is not None and c[0] == self._generation:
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
            self.cull_queries += 1
            hit: set = set()
            if cb.data.result.numContacts():
                owner, qid = self._owner, self._query_id
                hit = {
                    owner[(k.o2 if k.o1.id() == qid else k.o1).id()]
                    for k in cb.data.result.getContacts()
                }
            c = self._cull_cache = (
                self._generation,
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

    def _layout(self, active: list[_Obstacle], active_idx: list[int]) -> _Layout:
        """The index and metadata arrays of this active set, rebuilt only when the set changes."""
        key = (self._generation, tuple(active_idx))
        lay = self._last_layout
        if lay is not None and lay.key == key:
            return lay
        sb = self._self
        blocks = [sb] + [ob.block for ob in active]
        offsets = np.cumsum([0] + [b.sentinel + 1 for b in blocks[:-1]])
        no = len(self._obstacle_segments)
        results: list = []
        for b in blocks:
            results += b.results
        idx = np.concatenate(
            [self._self_pad] + [ob.pad + off for ob, off in zip(active, offsets[1:])]
        )
        lay = _Layout(
            key=key,
            blocks=blocks,
            offsets=offsets,
            idx=idx,
            rows=np.arange(len(idx)),
            results=results,
            radii=np.concatenate([b.radii for b in blocks]),
            r1=np.concatenate([b.r1 for b in blocks]),
            r2=np.concatenate([b.r2 for b in blocks]),
            kind=np.concatenate(
                [
                    np.full(self._n_self, SELF, dtype=np.int8),
                    np.full(no * len(active), OBSTACLE, dtype=np.int8),
                ]
            ),
            first=np.concatenate([self._self_first, np.tile(self._obstacle_segments, len(active))]),
            second=np.concatenate(
                [self._self_second, np.repeat(np.array(active_idx, dtype=int), no)]
            ),
            mdiff=np.concatenate([self._self_mdiff] + [self._obs_mdiff] * len(active)),
            n_self=self._n_self,
            starts=np.array(
                [off + g[0] for b, off in zip(blocks, offsets.tolist()) for g in b.groups],
                dtype=np.intp,
            ),
            tasks_of=[
                [off + k for k in g] for b, off in zip(blocks, offsets.tolist()) for g in b.groups
            ],
        )
        lay.r12 = np.column_stack([lay.r1, lay.r2])
        # np.minimum.reduceat over ``starts`` is the per-pair minimum only if each pair's tasks are
        # contiguous and in order (each block's +inf sentinel may close the last pair's range)
        assert all(g == list(range(g[0], g[0] + len(g))) for b in blocks for g in b.groups)
        for a in (lay.kind, lay.first, lay.second):
            a.setflags(write=False)
        self._last_layout = lay
        return lay

    def _assemble(
        self,
        data: pin.Data,
        raw: list[float],
        active: list[_Obstacle],
        active_idx: list[int],
        bbl_r: float,
        ends: np.ndarray,
        calls: int,
    ) -> PairDistances:
        """Per pair: the element pair of least distance, its witness points, normal and gradient."""
        lay = self._layout(active, active_idx)
        raw_d = np.array(raw)
        # intersecting cores (or a failed EPA on flat cores: -DBL_MAX, NaN): d = -(r1 + r2)
        ok = raw_d + lay.radii > CORE_CONTACT_EPS
        dist = np.where(ok, raw_d, -lay.radii)
        best = lay.idx[lay.rows, np.argmin(dist[lay.idx], axis=1)]
        d = dist[best]
        sel = [lay.results[j] for j in best.tolist()]
        p1 = np.array([r.getNearestPoint1() for r in sel]).reshape(-1, 3)
        n = np.array([r.normal for r in sel]).reshape(-1, 3)
        r1, r2 = lay.r1[best], lay.r2[best]
        # coal's normal is unit whenever the cores are apart by more than CORE_CONTACT_EPS (ok); NaN
        # or zero normals (EPA on flat cores, crossing capsules) only come with intersecting cores
        ok_best = ok[best]
        if not ok_best.all() or not math.isfinite(float(n.sum())):
            bad = ~ok_best | ~np.isfinite(n).all(axis=1)
            self._fallback(np.flatnonzero(bad), best, lay, p1, n, r1, r2)
        p2 = p1 + d[:, None] * n
        # coal pitfall (measured): after a call that returned d <= 0, a GJK-based result keeps that
        # minimum in later calls unless cleared; clear those results before they are used again
        stale = np.flatnonzero(~(raw_d > 0.0))
        if len(stale):
            results = lay.results
            for j in stale.tolist():
                results[j].clear()
        if self.profile:
            self._t_witness = time.perf_counter()

        # gradients: n^T J_p = n^T J_v + (p x n)^T J_w with p x n = vec(p n^T) E (E: 9 x 3 Levi-Civita),
        # so all rows are [n, vec(p n^T)] @ [J_v; E J_w], masked by (support_2 - support_1)
        J = data.J
        JJ = self._JJ
        JJ[:3] = J[:3]
        np.matmul(_LEVI_CIVITA_9, J[3:], out=JJ[3:])
        coeff = np.concatenate([n, (p1[:, :, None] * n[:, None, :]).reshape(-1, 9)], axis=1)
        grad = (coeff @ JJ) * lay.mdiff
        return PairDistances(
            kind=lay.kind,
            first=lay.first,
            second=lay.second,
            d=d,
            p1=p1,
            p2=p2,
            n=n,
            grad=grad,
            r1=r1,
            r2=r2,
            segment_names=self.segment_names,
            obstacle_ids=self._obs_ids,
            bbl_radius=bbl_r,
            bbl_points=ends,
            obstacles_total=len(self._obs_order),
            obstacles_active=len(active),
            element_pairs=calls,
            n_self=lay.n_self,
        )

    def _assemble_detail(
        self,
        data: pin.Data,
        raw: list[float],
        active: list[_Obstacle],
        active_idx: list[int],
        bbl_r: float,
        ends: np.ndarray,
        calls: int,
        detail: tuple[float, float],
    ) -> PairDistances:
        """``_assemble`` for the pairs closer than ``detail`` only: the same per-pair minimum, then
        witness points, normals and gradient rows of those pairs (NaN rows for the others)."""
        lay = self._layout(active, active_idx)
        raw_d = np.array(raw)
        # all cores apart by more than CORE_CONTACT_EPS (radii >= 0): no contact, no stale result
        apart = raw_d.min() > CORE_CONTACT_EPS
        if apart:
            ok, dist = None, raw_d
        else:  # intersecting cores (or a failed EPA): d = -(r1 + r2), as in _assemble
            ok = raw_d + lay.radii > CORE_CONTACT_EPS
            dist = np.where(ok, raw_d, -lay.radii)
        d = np.minimum.reduceat(dist, lay.starts)  # per pair: the least over its element pairs
        rows = (d < lay.threshold(detail)).nonzero()[0]
        P = len(d)
        # one NaN block for the per-pair details: p1 | p2 | n | r1 | r2 | grad
        block = np.empty((P, 11 + self.nv))
        block.fill(np.nan)
        p1, p2, n = block[:, 0:3], block[:, 3:6], block[:, 6:9]
        r1, r2, grad = block[:, 9], block[:, 10], block[:, 11:]
        if rows.size:
            # the realizing element pair of each detailed pair (a few): the first least, as argmin
            dl = raw if apart else dist.tolist()
            tasks_of = lay.tasks_of
            best = [min(tasks_of[i], key=dl.__getitem__) for i in rows.tolist()]
            results = lay.results
            sel = [results[j] for j in best]
            p1s = np.array([r.getNearestPoint1() for r in sel]).reshape(-1, 3)
            ns = np.array([r.normal for r in sel]).reshape(-1, 3)
            r12 = lay.r12[best]
            if not math.isfinite(float(ns.sum())) or (not apart and not ok[best].all()):
                bad = ~np.isfinite(ns).all(axis=1)
                if not apart:
                    bad |= ~ok[best]
                self._fallback(
                    np.flatnonzero(bad), np.array(best), lay, p1s, ns, r12[:, 0], r12[:, 1]
                )
            # dd/dq = n^T J_v + (p x n)^T J_w with p x n = vec(p n^T) E, both sides' rows at once
            pxn = (p1s[:, :, None] * ns[:, None, :]).reshape(-1, 9) @ _LEVI_CIVITA_9
            g = (np.concatenate([ns, pxn], axis=1) @ data.J) * lay.mdiff[rows]
            block[rows] = np.concatenate([p1s, p1s + d[rows, None] * ns, ns, r12, g], axis=1)
        if not apart:  # coal pitfall (see _assemble): clear results that returned d <= 0 (or NaN)
            results = lay.results
            for j in np.flatnonzero(~(raw_d > 0.0)).tolist():
                results[j].clear()
        if self.profile:
            self._t_witness = time.perf_counter()
        return PairDistances(
            kind=lay.kind,
            first=lay.first,
            second=lay.second,
            d=d,
            p1=p1,
            p2=p2,
            n=n,
            grad=grad,
            r1=r1,
            r2=r2,
            segment_names=self.segment_names,
            obstacle_ids=self._obs_ids,
            bbl_radius=bbl_r,
            bbl_points=ends,
            obstacles_total=len(self._obs_order),
            obstacles_active=len(active),
            element_pairs=calls,
            n_self=lay.n_self,
            detailed=rows,
        )

    def _fallback(
        self,
        rows: np.ndarray,
        best: np.ndarray,
        lay: _Layout,
        p1: np.ndarray,
        n: np.ndarray,
        r1: np.ndarray,
        r2: np.ndarray,
    ) -> None:
        """Intersecting cores: n between the two elements' centroids (z if they coincide); the contact
        point c is coal's (if finite) or the centroids' midpoint; p1 = c + r1 n (and p2 = c - r2 n)."""
        for i in rows.tolist():
            j = int(best[i])
            b = int(np.searchsorted(lay.offsets, j, side="right")) - 1
            block, k = lay.blocks[b], j - int(lay.offsets[b])
            a = self._H_elem[block.e1[k], :3, 3]
            c2 = self._H_elem[block.e2[k], :3, 3] if block.e2 is not None else block.c2[k]
            v = c2 - a
            L = float(np.linalg.norm(v))
            ni = v / L if L > 1e-12 else _Z
            res = block.results[k]
            c = 0.5 * (res.getNearestPoint1() + res.getNearestPoint2())
            if not np.all(np.isfinite(c)):
                c = 0.5 * (a + c2)
            n[i] = ni
            p1[i] = c + r1[i] * ni
