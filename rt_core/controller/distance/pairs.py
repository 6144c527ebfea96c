"""Collision pairs as arrays: the result of one evaluation (``PairDistances``), the narrow-phase
work of a run of pairs (``PairBlock``), and the index arrays of one active set (``ActiveLayout``).

A pair is a segment pair (self) or an (obstacle segment, obstacle) pair; its distance is the
minimum over its element pairs (tasks), each one collision pair of the block's pinocchio
GeometryModel. A block's tasks are numbered in order, so each pair's tasks are contiguous and
``np.minimum.reduceat`` over the pairs' first tasks gives the per-pair minima.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin

from rt_core.controller.distance import views
from rt_core.model.coal_shapes import CoalSSV

SELF, OBSTACLE = 0, 1
#: coal's default (1e-6) leaves errors up to ~1e-7 m on nearly degenerate cores; 1e-9 is exact there
GJK_TOLERANCE = 1e-9


def configure_request(req: coal.DistanceRequest) -> coal.DistanceRequest:
    """Signed distances; coal's GJK is exact for these polytope/analytic cores. No warm start
    (pinocchio's GeometryData asks for the last result's guess): an evaluation depends only on
    its configuration, as a fresh request's does."""
    req.enable_signed_distance = True
    req.gjk_tolerance = GJK_TOLERANCE
    with warnings.catch_warnings():  # deprecated in coal 3 for gjk_initial_guess, still read
        warnings.simplefilter("ignore", DeprecationWarning)
        req.enable_cached_gjk_guess = False
    req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
    return req


_REQUESTS: dict[int, coal.StdVec_DistanceRequest] = {}


def configure_requests(gd: pin.GeometryData) -> None:
    """``configure_request`` for every pair of ``gd``: one assignment of a vector of configured
    requests (cached per size; 44 requests set one by one cost about 30 us)."""
    n = len(gd.distanceRequests)
    v = _REQUESTS.get(n)
    if v is None:
        req = configure_request(coal.DistanceRequest())
        v = _REQUESTS[n] = coal.StdVec_DistanceRequest()
        for _ in range(n):
            v.append(req)
    gd.distanceRequests = v


@dataclass(slots=True)
class PairDistances:
    """All evaluated pairs of one evaluation, as arrays (P pairs, nv tangent dimensions); read-only
    by convention (a plain slotted class: a frozen dataclass's construction costs 2-3 us).

    Pairs are ordered: the model's self pairs first (in file order), then per active obstacle (in
    the order obstacles were last set) one pair per obstacle segment (in ``obstacle_segments``
    order). ``first`` indexes ``segment_names``; ``second`` indexes ``segment_names`` for self
    pairs and ``obstacle_ids`` for obstacle pairs.
    """

    # kind/first/second are read-only and shared between evaluations while the active set does
    # not change
    kind: np.ndarray  # (P,) int8: SELF (0) or OBSTACLE (1)
    first: np.ndarray  # (P,) int
    second: np.ndarray  # (P,) int
    d: np.ndarray  # (P,) signed distance (m)
    grad: np.ndarray  # (P, nv) dd/dq (m per unit tangent displacement)
    #: (P, 12 + nv): d | p1 | p2 | n | r1 | r2 | grad, whose columns ``p1``, ``p2``, ``n``, ``r1``
    #: and ``r2`` give (views made when asked for: the RCA reads only d and grad)
    block: np.ndarray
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
    def p1(self) -> np.ndarray:
        """(P, 3) witness point on the first body (world, m)."""
        return self.block[:, 1:4]

    @property
    def p2(self) -> np.ndarray:
        """(P, 3) witness point on the second body or obstacle (world, m)."""
        return self.block[:, 4:7]

    @property
    def n(self) -> np.ndarray:
        """(P, 3) unit normal, core 1 -> core 2."""
        return self.block[:, 7:10]

    @property
    def r1(self) -> np.ndarray:
        """(P,) radius of the element of body 1 that realizes d."""
        return self.block[:, 10]

    @property
    def r2(self) -> np.ndarray:
        """(P,) radius of the element of body 2 that realizes d."""
        return self.block[:, 11]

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


class Narrow:
    """A GeometryModel of element pairs and its GeometryData: one ``updateGeometryPlacements`` and
    one ``computeDistances`` evaluate them all, and a view of the data's results reads them
    (``views.results_view``; None: through the bindings)."""

    def __init__(self, gm: pin.GeometryModel) -> None:
        self.gm = gm
        self.gd = pin.GeometryData(gm)
        configure_requests(self.gd)
        self.view = views.results_view(self.gd)
        self._checked = self.view is None

    def run(self, model: pin.Model, data: pin.Data) -> np.ndarray:
        """Evaluate every pair for data's placements; returns the (T, 10) results d | n | p1 | p2
        (a view where possible: valid until the next run). The view is checked against the
        bindings on first use."""
        pin.updateGeometryPlacements(model, data, self.gm, self.gd)
        pin.computeDistances(self.gm, self.gd)
        if not self._checked:
            self._checked = True
            if not views.check_results(self.view, self.gd):
                self.view = None
        if self.view is None:
            return views.read_results(self.gd)
        return self.view


class PairBlock:
    """The element pairs of a run of pairs (the self pairs, or one obstacle's pairs).

    Pair i's element pairs are tasks ``groups[i]`` (contiguous, in order); task k is the collision
    pair of geometries ``g1[k]`` (a robot element) and ``g2[k]`` (a robot element, or for an
    obstacle the index of its shape in ``shapes``). Per task: ``r1``, ``r2``, ``radii`` = r_1 +
    r_2, ``e1`` (robot element of side 1), and side 2 as a robot element ``e2`` (self) or a fixed
    centroid ``c2`` (obstacle).
    """

    def __init__(
        self,
        groups: list[list[int]],
        g2: list[int],
        r1: list[float],
        r2: list[float],
        e1: list[int],
        e2: list[int] | None,
        c2: np.ndarray | None,
        shapes: list[CoalSSV] | None = None,
    ) -> None:
        self.groups = groups
        self.size = len(r1)
        self.g1 = list(e1)
        self.g2 = g2
        self.r1 = np.array(r1, dtype=float)
        self.r2 = np.array(r2, dtype=float)
        self.radii = self.r1 + self.r2
        self.e1 = np.array(e1, dtype=int)
        self.e2 = None if e2 is None else np.array(e2, dtype=int)
        self.c2 = c2
        self.shapes = shapes
        self.width = max([1] + [len(g) for g in groups])


def _geometry_object(name: str, joint: int, H: np.ndarray, geometry) -> pin.GeometryObject:
    M = pin.SE3(np.ascontiguousarray(H[:3, :3]), np.ascontiguousarray(H[:3, 3]))
    return pin.GeometryObject(name, int(joint), M, geometry)


def robot_geometry(
    elements: list[CoalSSV], elem_joint: np.ndarray, elem_local: np.ndarray
) -> pin.GeometryModel:
    """A GeometryModel of the robot elements (geometry e is element e), each on its segment's
    parent joint at its placement in that joint's frame."""
    gm = pin.GeometryModel()
    for e, el in enumerate(elements):
        gm.addGeometryObject(_geometry_object(f"e{e}", elem_joint[e], elem_local[e], el.geometry))
    return gm


def narrow_of(robot: pin.GeometryModel, blocks: list[PairBlock]) -> Narrow:
    """The GeometryModel of the robot elements (a copy of ``robot``), the obstacle blocks'
    shapes (on the universe joint at their world placements) and every block's tasks as
    collision pairs, in block order."""
    gm = pin.GeometryModel(robot)
    for b, block in enumerate(blocks):
        if block.shapes is None:
            g2 = block.g2
        else:
            ids = [
                gm.addGeometryObject(_geometry_object(f"b{b}.{i}", 0, s.placement, s.geometry))
                for i, s in enumerate(block.shapes)
            ]
            g2 = [ids[k] for k in block.g2]
        for a, c in zip(block.g1, g2):
            gm.addCollisionPair(pin.CollisionPair(a, c))
    return Narrow(gm)


def self_pair_block(
    pairs: list[tuple[int, int]], seg_elems: list[list[int]], elements: list[CoalSSV]
) -> PairBlock:
    """The self pairs' block: all element pairs of each (segment a, segment b) in ``pairs``."""
    groups: list[list[int]] = []
    r1: list[float] = []
    r2: list[float] = []
    e1: list[int] = []
    e2: list[int] = []
    for a, b in pairs:
        g = []
        for ea in seg_elems[a]:
            for eb in seg_elems[b]:
                g.append(len(r1))
                r1.append(elements[ea].radius)
                r2.append(elements[eb].radius)
                e1.append(ea)
                e2.append(eb)
        groups.append(g)
    return PairBlock(groups, list(e2), r1, r2, e1, e2, None)


def obstacle_pair_block(
    segments: np.ndarray,
    seg_elems: list[list[int]],
    elements: list[CoalSSV],
    shapes: list[CoalSSV],
) -> PairBlock:
    """One obstacle's block: per obstacle segment, its elements x the obstacle's shapes."""
    groups: list[list[int]] = []
    g2: list[int] = []
    r1: list[float] = []
    r2: list[float] = []
    e1: list[int] = []
    c2: list[np.ndarray] = []
    for seg in segments:
        g = []
        for ea in seg_elems[seg]:
            for i, s in enumerate(shapes):
                g.append(len(r1))
                g2.append(i)
                r1.append(elements[ea].radius)
                r2.append(s.radius)
                e1.append(ea)
                c2.append(s.placement[:3, 3])
        groups.append(g)
    return PairBlock(groups, g2, r1, r2, e1, None, np.array(c2), shapes)


@dataclass(frozen=True)
class FixedPairs:
    """The robot's side of every pair, fixed at construction: the self pairs (their block, segment
    indices and support masks) and the obstacle segments (and their negated masks)."""

    block: PairBlock
    first: np.ndarray  # (n_self,) first segment of each self pair
    second: np.ndarray  # (n_self,) second segment
    #: (n_self, nv) support mask of the second segment minus the first's: dd/dq = (n^T [I, -[p]x]
    #: J_world) * (mask_2 - mask_1), since p_2 - p_1 = d n gives p_2 x n = p_1 x n
    mdiff: np.ndarray
    obstacle_segments: np.ndarray
    obstacle_mdiff: np.ndarray  # (segments, nv) minus the obstacle segments' masks
    robot: pin.GeometryModel  # the robot elements (geometry e is element e)
    narrow: Narrow  # the robot elements and the self pairs

    @property
    def n_self(self) -> int:
        return len(self.block.groups)


@dataclass
class ActiveLayout:
    """Index and metadata arrays of one active set (the self pairs plus the active obstacles);
    its tasks are the blocks' element pairs, concatenated in block order (T in all)."""

    key: tuple
    blocks: list[PairBlock]
    offsets: np.ndarray  # start of each block in the concatenated task list
    #: (P, W) task indices per pair, padded with the sentinel T (whose distance is +inf)
    idx: np.ndarray
    rows: np.ndarray  # arange(P)
    radii: np.ndarray  # (T,) r1 + r2
    r1: np.ndarray
    r2: np.ndarray
    kind: np.ndarray
    first: np.ndarray
    second: np.ndarray
    mdiff: np.ndarray  # (P, nv) support mask of body 2 minus body 1 (obstacles: 0)
    starts: np.ndarray  # first task index of each pair (a pair's tasks are contiguous)
    r12: np.ndarray  # (T, 2): r1, r2 per task
    narrow: Narrow  # the GeometryModel of all these tasks
    dist: np.ndarray  # (T + 1,) scratch: the tasks' distances and the sentinel's +inf
    starts_end: np.ndarray  # (P + 1,) int64: ``starts`` and T (the compiled loop's)
    rows_buf: np.ndarray  # (P,) int64 scratch: the detailed pairs (the compiled loop's)
    r3: np.ndarray  # (T, 3): radii, r1, r2 (the compiled loop's)
    n_self: int = 0
    n_pairs: int = 0
    active: list = field(default_factory=list)  # the active obstacles (in order)
    #: detail (d_self, d_obstacle) -> (P,) per-pair bound
    thresholds: dict = field(default_factory=dict)
    _last_detail: tuple | None = None
    _last_threshold: np.ndarray | None = None

    @classmethod
    def build(cls, key: tuple, fixed: FixedPairs, active: list, active_idx: list[int]):
        """The layout of the self pairs and the ``active`` obstacles (``Obstacle``s, at
        positions ``active_idx`` of the obstacle order)."""
        blocks = [fixed.block] + [ob.block for ob in active]
        offsets = np.cumsum([0] + [b.size for b in blocks])
        T = int(offsets[-1])
        groups = [
            [off + k for k in g] for b, off in zip(blocks, offsets.tolist()) for g in b.groups
        ]
        W = max(b.width for b in blocks)
        idx = np.full((len(groups), W), T, dtype=np.intp)
        for i, g in enumerate(groups):
            idx[i, : len(g)] = g
        # np.minimum.reduceat over ``starts`` is the per-pair minimum only if each pair's tasks
        # are contiguous, in order, and together cover all tasks
        assert all(g == list(range(g[0], g[0] + len(g))) for g in groups)
        assert sum(len(g) for g in groups) == T
        n_self, no = fixed.n_self, len(fixed.obstacle_segments)
        r1 = np.concatenate([b.r1 for b in blocks])
        r2 = np.concatenate([b.r2 for b in blocks])
        dist = np.empty(T + 1)
        dist[T] = np.inf
        lay = cls(
            key=key,
            blocks=blocks,
            offsets=offsets,
            idx=idx,
            rows=np.arange(len(idx)),
            radii=r1 + r2,
            r1=r1,
            r2=r2,
            kind=np.concatenate(
                [
                    np.full(n_self, SELF, dtype=np.int8),
                    np.full(no * len(active), OBSTACLE, dtype=np.int8),
                ]
            ),
            first=np.concatenate([fixed.first, np.tile(fixed.obstacle_segments, len(active))]),
            second=np.concatenate([fixed.second, np.repeat(np.array(active_idx, dtype=int), no)]),
            mdiff=np.concatenate([fixed.mdiff] + [fixed.obstacle_mdiff] * len(active)),
            starts=np.array([g[0] for g in groups], dtype=np.intp),
            r12=np.column_stack([r1, r2]),
            narrow=fixed.narrow if not active else narrow_of(fixed.robot, blocks),
            dist=dist,
            starts_end=np.array([g[0] for g in groups] + [T], dtype=np.int64),
            rows_buf=np.zeros(len(groups), dtype=np.int64),
            r3=np.column_stack([r1 + r2, r1, r2]),
            n_self=n_self,
            n_pairs=len(groups),
        )
        for a in (lay.kind, lay.first, lay.second):
            a.setflags(write=False)
        return lay

    def threshold(self, detail: tuple[float, float]) -> np.ndarray:
        """Per pair: d_self for self pairs, d_obstacle for obstacle pairs (cached per
        ``detail``)."""
        if detail is self._last_detail:
            return self._last_threshold
        t = self.thresholds.get(detail)
        if t is None:
            t = self.thresholds[detail] = np.where(
                self.kind == SELF, float(detail[0]), float(detail[1])
            )
        self._last_detail, self._last_threshold = detail, t
        return t
