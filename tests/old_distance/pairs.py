"""Collision pairs as arrays: the result of one evaluation (``PairDistances``), the narrow-phase
work of a run of pairs (``PairBlock``), and the index arrays of one active set (``ActiveLayout``).

A pair is a segment pair (self) or an (obstacle segment, obstacle) pair; its distance is the
minimum over its element pairs, each one coal ``ComputeDistance`` call (a task). A block's tasks
are numbered in order, so each pair's tasks are contiguous and ``np.minimum.reduceat`` over the
pairs' first tasks gives the per-pair minima.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import coal
import numpy as np

from rt_core.model.coal_shapes import CoalSSV

SELF, OBSTACLE = 0, 1
#: coal's default (1e-6) leaves errors up to ~1e-7 m on nearly degenerate cores; 1e-9 is exact there
GJK_TOLERANCE = 1e-9
DISTANCE_CALL = coal.ComputeDistance.__call__  # (functor, tf1, tf2, request, result) -> distance


def distance_request() -> coal.DistanceRequest:
    """Signed distances; coal's GJK is exact for these polytope/analytic cores."""
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    req.gjk_tolerance = GJK_TOLERANCE
    return req


@dataclass(frozen=True)
class PairDistances:
    """All evaluated pairs of one evaluation, as arrays (P pairs, nv tangent dimensions).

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


class PairBlock:
    """Element-pair narrow-phase work for a run of pairs (the self pairs, or one obstacle's pairs).

    ``tasks[k] = (ComputeDistance, transform 1, transform 2, result)``; pair i's element pairs are
    the tasks listed in row i of ``pad`` (padded with the sentinel index ``len(tasks)``, whose
    distance is +inf). Per task (and the sentinel): ``radii`` = r_1 + r_2, ``r1``, ``r2``, ``e1``
    (robot element of side 1), and side 2 as a robot element ``e2`` (self) or a fixed centroid
    (obstacle).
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
        #: ``map(DISTANCE_CALL, *columns)``: a quarter cheaper than unpacking each task tuple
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


def self_pair_block(
    pairs: list[tuple[int, int]],
    seg_elems: list[list[int]],
    elements: list[CoalSSV],
    elem_tf: list[coal.Transform3s],
    req: coal.DistanceRequest,
) -> PairBlock:
    """The self pairs' block: all element pairs of each (segment a, segment b) in ``pairs``."""
    tasks: list = []
    groups: list[list[int]] = []
    r1: list[float] = []
    r2: list[float] = []
    e1: list[int] = []
    e2: list[int] = []
    for a, b in pairs:
        g = []
        for ea in seg_elems[a]:
            for eb in seg_elems[b]:
                A, B = elements[ea], elements[eb]
                g.append(len(tasks))
                tasks.append(
                    (
                        coal.ComputeDistance(A.geometry, B.geometry),
                        elem_tf[ea],
                        elem_tf[eb],
                        coal.DistanceResult(),
                    )
                )
                r1.append(A.radius)
                r2.append(B.radius)
                e1.append(ea)
                e2.append(eb)
        groups.append(g)
    block = PairBlock(tasks, groups, r1, r2, e1, e2, None)
    block.set_request(req)
    return block


def obstacle_pair_block(
    segments: np.ndarray,
    seg_elems: list[list[int]],
    elements: list[CoalSSV],
    elem_tf: list[coal.Transform3s],
    shapes: list[CoalSSV],
    tfs: list[coal.Transform3s],
    req: coal.DistanceRequest,
) -> PairBlock:
    """One obstacle's block: per obstacle segment, its elements x the obstacle's shapes (fixed
    world transforms ``tfs``)."""
    tasks: list = []
    groups: list[list[int]] = []
    r1: list[float] = []
    r2: list[float] = []
    e1: list[int] = []
    c2: list[np.ndarray] = []
    for seg in segments:
        g = []
        for ea in seg_elems[seg]:
            A = elements[ea]
            for s, tf in zip(shapes, tfs):
                g.append(len(tasks))
                tasks.append(
                    (
                        coal.ComputeDistance(A.geometry, s.geometry),
                        elem_tf[ea],
                        tf,
                        coal.DistanceResult(),
                    )
                )
                r1.append(A.radius)
                r2.append(s.radius)
                e1.append(ea)
                c2.append(s.placement[:3, 3])
        groups.append(g)
    block = PairBlock(tasks, groups, r1, r2, e1, None, np.array(c2))
    block.set_request(req)
    return block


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

    @property
    def n_self(self) -> int:
        return len(self.block.groups)


@dataclass
class ActiveLayout:
    """Index and metadata arrays of one active set (the self pairs plus the active obstacles)."""

    key: tuple
    blocks: list[PairBlock]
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
    #: first task index of each pair (a pair's tasks are contiguous)
    starts: np.ndarray | None = None
    tasks_of: list | None = None  # per pair: its task indices (lists)
    r12: np.ndarray | None = None  # (T, 2): r1, r2 per task
    #: detail (d_self, d_obstacle) -> (P,) per-pair bound
    thresholds: dict = field(default_factory=dict)
    _last_detail: tuple | None = None
    _last_threshold: np.ndarray | None = None

    @classmethod
    def build(
        cls,
        key: tuple,
        fixed: FixedPairs,
        self_pad: np.ndarray,
        active: list,
        active_idx: list[int],
    ) -> ActiveLayout:
        """The layout of the self pairs (padded as ``self_pad``) and the ``active`` obstacles
        (``Obstacle``s, at positions ``active_idx`` of the obstacle order)."""
        sb = fixed.block
        blocks = [sb] + [ob.block for ob in active]
        offsets = np.cumsum([0] + [b.sentinel + 1 for b in blocks[:-1]])
        no = len(fixed.obstacle_segments)
        results: list = []
        for b in blocks:
            results += b.results
        idx = np.concatenate([self_pad] + [ob.pad + off for ob, off in zip(active, offsets[1:])])
        n_self = fixed.n_self
        lay = cls(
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
                    np.full(n_self, SELF, dtype=np.int8),
                    np.full(no * len(active), OBSTACLE, dtype=np.int8),
                ]
            ),
            first=np.concatenate([fixed.first, np.tile(fixed.obstacle_segments, len(active))]),
            second=np.concatenate([fixed.second, np.repeat(np.array(active_idx, dtype=int), no)]),
            mdiff=np.concatenate([fixed.mdiff] + [fixed.obstacle_mdiff] * len(active)),
            n_self=n_self,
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
