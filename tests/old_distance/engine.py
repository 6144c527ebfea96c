"""SSV distance engine: signed distances, witness points, normals and distance gradients of the
robot's collision pairs (method.md section 1, paper III-C), for the 2 ms controller.

Per pair l, with SSVs of core C_i and radius r_i:

    d_l   = dist(C_1, C_2) - r_1 - r_2            (negative when penetrating, never NaN)
    n_l   = (c_2 - c_1) / |c_2 - c_1|             c_i the closest core points (core-to-core)
    p_1   = c_1 + r_1 n,   p_2 = c_2 - r_2 n      witness points on the surfaces, p_2 - p_1 = d n
    dd/dq = n^T (J_p2 - J_p1)                     (1 x nv, tangent space)

J_p is the translational Jacobian of the witness point held fixed in its link. With pinocchio's
joint Jacobians ``data.J`` (spatial, WORLD convention: the linear part is the velocity of the
body point at the world origin) the point velocity is v_p = v_O + w x p, so J_p = J_v - [p]x J_w
and n^T J_p = n^T J_v + (p x n)^T J_w, restricted to the link's supporting joints. Since
p_2 - p_1 = d n, p_2 x n = p_1 x n: both sides of a pair share one coefficient row, and
dd/dq = row [J_v; E J_w] * (support_2 - support_1), one matrix product for all pairs
(``witness``). An obstacle's J_p is zero (support_2 = 0).

The hierarchy (III-C-2): the whole-robot bounding line (BBL) is a line fixed in one segment's
frame; per evaluation its radius is the smallest that encloses every robot SSV, max over all core
vertices v of dist(v, axis) + r(v) (exact: the distance to a segment is convex and a core is the
hull of its vertices). An obstacle is paired with the segments only if its distance to the BBL
is < the activation distance d_a (``broadphase``). The engine reads only ``data.oMi`` and
``data.J``: ``computeJointJacobians(model, data, q)`` is all ``evaluate_data`` needs. Placements
fixed in a body frame are stored in its parent joint's frame. Costs and coal pitfalls:
docs/rca.md, "Distances".
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from rt_core.model.coal_shapes import CoalSSV, coal_ssv, transform_of
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV, SSVModel
from tests.old_distance.broadphase import ObstacleBroadphase
from tests.old_distance.obstacles import Obstacle, collision_objects, validate_obstacle
from tests.old_distance.pairs import (
    DISTANCE_CALL,
    ActiveLayout,
    FixedPairs,
    PairDistances,
    distance_request,
    obstacle_pair_block,
    self_pair_block,
)
from tests.old_distance.witness import assemble_all, assemble_detail

_SET_TRANSFORM = coal.Transform3s.setTransform
_NAN_ENDS = np.full((2, 3), np.nan)
_NAN_ENDS.setflags(write=False)


@dataclass
class _Profile:
    """Stage times of the last evaluation (s), filled when ``DistanceEngine.profile`` is set."""

    robot: float = 0.0  # segment and element placements, BBL radius
    cull: float = 0.0  # the broadphase query of the inflated BBL
    narrow: float = 0.0  # coal calls of all element pairs
    witness: float = 0.0  # per-pair minima, witness points, normals
    gradient: float = 0.0  # Jacobian products and result assembly
    narrow_calls: int = 0


def _check_activation(obstacle_activation: object) -> float:
    if (
        isinstance(obstacle_activation, bool)
        or not isinstance(obstacle_activation, (int, float))
        or not math.isfinite(obstacle_activation)
        or obstacle_activation <= 0.0
    ):
        raise ValueError(
            f"obstacle_activation must be a finite number > 0 (m), got {obstacle_activation!r}"
        )
    return float(obstacle_activation)


class DistanceEngine:
    """Evaluates all collision pairs of the robot and the current obstacle set.

    ``obstacle_activation`` (m) is the distance below which an obstacle is paired with the
    segments. Obstacles are set between evaluations (``set_obstacle``, ``remove_obstacle``,
    ``clear_obstacles``); the robot side is built once.
    """

    def __init__(self, robot: RobotModel, obstacle_activation: float = 0.15) -> None:
        self.activation = _check_activation(obstacle_activation)
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.nv = robot.model.nv
        self.profile = False
        self.last_profile = _Profile()
        ssv = robot.ssv
        self.segment_names: tuple[str, ...] = tuple(ssv.segments)
        seg_index = {s: i for i, s in enumerate(self.segment_names)}
        jMf = self._init_segments(robot)
        self._init_elements(ssv, jMf)
        self._init_bbl(ssv, jMf, seg_index)
        self._req = distance_request()
        self._fixed = self._init_pairs(ssv, seg_index)
        self._tf_columns = self._transforms_in_pairs()
        self._init_obstacles()

    # -- construction ---------------------------------------------------------------------------
    def _init_segments(self, robot: RobotModel) -> np.ndarray:
        """Each segment's parent joint and support mask; returns the segments' frame placements in
        their joints (S, 4, 4).

        Each segment is a BODY frame; everything fixed in it is stored in its parent joint's frame
        (jMf folded in), because data.oMi is cheaper to read than data.oMf and is filled by
        computeJointJacobians alone."""
        frames = [self.model.frames[robot.frame_id(s)] for s in self.segment_names]
        self._seg_joint = [f.parentJoint for f in frames]
        self._seg_mask = np.zeros((len(self.segment_names), self.nv))
        for i, joint in enumerate(self._seg_joint):
            for j in self.model.supports[joint]:
                if j == 0:
                    continue
                jm = self.model.joints[j]
                self._seg_mask[i, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        return np.stack([f.placement.homogeneous for f in frames])

    def _init_elements(self, ssv: SSVModel, jMf: np.ndarray) -> None:
        """Robot elements: shapes, their placement in the link, persistent world transforms."""
        S = len(self.segment_names)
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

    def _init_bbl(self, ssv: SSVModel, jMf: np.ndarray, seg_index: dict[str, int]) -> None:
        """The BBL: a line fixed in its segment's frame, whose core as a radius-0 capsule is the
        broadphase query (coal's capsule frame: centred on the line, z along it, half length
        h), and the core vertices whose distances to it give its radius."""
        S = len(self.segment_names)
        verts, vseg, vrad = [], [], []
        for e, el in enumerate(self._elements):
            for p in el.core_points:
                verts.append(p)
                vseg.append(int(self._elem_seg[e]))
                vrad.append(el.radius)
        self._bbl_seg = seg_index[ssv.bbl.segment]
        bbl_points = np.asarray(ssv.bbl.points, dtype=float)
        self._bbl_shape = coal_ssv(SSV("line", bbl_points, 0.0))
        self._bbl_local = jMf[self._bbl_seg] @ self._bbl_shape.placement
        g = self._bbl_shape.geometry
        self._bbl_h = float(g.halfLength) if isinstance(g, coal.Capsule) else 0.0
        self._bbl_ends = np.array([[0.0, 0.0], [0.0, 0.0], [-self._bbl_h, self._bbl_h], [1.0, 1.0]])
        # core vertices per segment, homogeneous in the parent joint frame, padded to the same
        # count with copies of the segment's first vertex (so that the maximum is unchanged):
        # (S, 4, K)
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

    def _init_pairs(self, ssv: SSVModel, seg_index: dict[str, int]) -> FixedPairs:
        """The self pairs (all element pairs of each segment pair) and the obstacle segments."""
        first = np.array([seg_index[a] for a, _ in ssv.self_pairs], dtype=int)
        second = np.array([seg_index[b] for _, b in ssv.self_pairs], dtype=int)
        block = self_pair_block(
            [(seg_index[a], seg_index[b]) for a, b in ssv.self_pairs],
            self._seg_elems,
            self._elements,
            self._elem_tf,
            self._req,
        )
        segments = np.array([seg_index[s] for s in ssv.obstacle_segments], dtype=int)
        return FixedPairs(
            block=block,
            first=first,
            second=second,
            mdiff=self._seg_mask[second] - self._seg_mask[first],
            obstacle_segments=segments,
            obstacle_mdiff=-self._seg_mask[segments],
        )

    def _transforms_in_pairs(self) -> tuple:
        """The coal transforms of the elements in some pair, with views of their rotation and
        translation in ``_H_elem``, as columns for ``map`` (the other elements enter only the
        BBL radius)."""
        fixed = self._fixed
        used = set(fixed.block.e1[:-1].tolist()) | set(fixed.block.e2[:-1].tolist())
        for seg in fixed.obstacle_segments:
            used |= set(self._seg_elems[seg])
        views = [
            (tf, self._H_elem[e, :3, :3], self._H_elem[e, :3, 3])
            for e, tf in enumerate(self._elem_tf)
            if e in used
        ]
        return tuple(list(c) for c in zip(*views))  # transforms, R views, t views

    def _init_obstacles(self) -> None:
        """No obstacles yet; the broadphase queries with the BBL core's capsule."""
        self._obstacles: dict[str, Obstacle] = {}
        self._obs_order: list[Obstacle] = []
        self._obs_ids: tuple[str, ...] = ()
        self._broadphase = ObstacleBroadphase(self._bbl_shape.geometry, self._bbl_tf)
        self._width = self._fixed.block.width
        self._self_pad = self._fixed.block.pad
        self._obs_dirty = False
        self._generation = 0
        self._last_layout: ActiveLayout | None = None
        self._JJ = np.zeros((12, self.nv))
        self._t_witness = 0.0

    # -- obstacles ------------------------------------------------------------------------------
    @property
    def obstacle_ids(self) -> tuple[str, ...]:
        return tuple(self._obstacles)

    @property
    def cull_queries(self) -> int:
        """Broadphase tree queries made (the others used the cached candidates)."""
        return self._broadphase.queries

    def set_obstacle(self, obstacle_id: str, ssvs: Sequence[SSV]) -> None:
        """Add the obstacle or replace (move) the one with this id; SSV points in the world
        frame."""
        oid, ssvs = validate_obstacle(obstacle_id, ssvs)
        shapes = [coal_ssv(s) for s in ssvs]
        tfs = [transform_of(s.placement) for s in shapes]
        block = obstacle_pair_block(
            self._fixed.obstacle_segments,
            self._seg_elems,
            self._elements,
            self._elem_tf,
            shapes,
            tfs,
            self._req,
        )
        objects = collision_objects(shapes, tfs)
        self._drop(oid)
        ob = Obstacle(
            oid=oid, ssvs=ssvs, shapes=shapes, transforms=tfs, objects=objects, block=block
        )
        self._obstacles[oid] = ob
        self._broadphase.add(ob)
        self._obs_dirty = True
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
        self._broadphase.clear()
        self._obs_dirty = True
        self._generation += 1

    def _drop(self, oid: str) -> None:
        """Forget obstacle ``oid`` (if known) and take its shapes out of the broadphase tree."""
        ob = self._obstacles.pop(oid, None)
        if ob is None:
            return
        self._broadphase.remove(ob)

    def _refresh_obstacles(self) -> None:
        """Rebuild the obstacle order, ids and padded index matrices; rebalance the tree."""
        self._obs_order = list(self._obstacles.values())
        self._obs_ids = tuple(self._obstacles)
        for i, o in enumerate(self._obs_order):
            o.index = i
        self._broadphase.rebalance(self._obs_order)
        self._width = max([self._fixed.block.width] + [o.block.width for o in self._obs_order])
        self._self_pad = self._fixed.block.padded(self._width)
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
                "q must be finite, got non-finite entries at "
                f"{np.flatnonzero(~np.isfinite(q)).tolist()}"
            )
        pin.computeJointJacobians(self.model, self.data, q)
        return self.evaluate_data(self.data)

    def evaluate_data(
        self, data: pin.Data, detail: tuple[float, float] | None = None
    ) -> PairDistances:
        """Evaluate all pairs from pinocchio data of this model (``robot.model``) on which
        ``computeJointJacobians`` has been run for the current configuration: it fills data.oMi
        and data.J, which is all this reads (the controller's IK data serves as it is).

        ``detail = (d_self, d_obstacle)`` (m): witness points, normals and gradients only of the
        self pairs with d < d_self and the obstacle pairs with d < d_obstacle (``detailed``; the
        other rows are NaN). Every pair's distance is evaluated either way. For the RCA, whose
        cost H_coll(d) and its slope are zero at d >= d_a, the detailed pairs are all it needs,
        and most cycles have none. In this mode the BBL (``bbl_radius``, ``bbl_points``) is only
        evaluated when there are obstacles to cull (else NaN).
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
            # every core vertex relative to the BBL's centre c; with the unit axis z and half
            # length h, its distance to the axis segment is |w - clamp(w.z, -h, h) z|, w = v - c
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
        active = self._broadphase.active(
            self._obs_order, bbl_r + self.activation, self._bbl_tf, ends, self._generation
        )
        active_idx = [o.index for o in active]
        t2 = time.perf_counter() if prof else 0.0

        # narrow phase: every element pair of every segment pair; +inf closes each block (sentinel)
        raw = list(map(DISTANCE_CALL, *self._fixed.block.columns))
        raw.append(math.inf)
        for ob in active:
            raw += map(DISTANCE_CALL, *ob.block.columns)
            raw.append(math.inf)
        calls = len(raw) - 1 - len(active)
        t3 = time.perf_counter() if prof else 0.0

        lay = self._layout(active, active_idx)
        if detail is None:
            d, p1, p2, n, grad, r1, r2, t_witness = assemble_all(
                data, raw, lay, self._JJ, self._H_elem, prof
            )
            rows = None
        else:
            d, p1, p2, n, grad, r1, r2, rows, t_witness = assemble_detail(
                data, raw, lay, detail, self.nv, self._H_elem, prof
            )
        if prof:
            self._t_witness = t_witness
        result = PairDistances(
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
        if prof:
            t4 = time.perf_counter()
            p = self.last_profile
            p.robot, p.cull, p.narrow = t1 - t0, t2 - t1, t3 - t2
            p.witness, p.gradient = self._t_witness - t3, t4 - self._t_witness
            p.narrow_calls = calls
        return result

    def _layout(self, active: list[Obstacle], active_idx: list[int]) -> ActiveLayout:
        """The index and metadata arrays of this active set, rebuilt only when the set changes."""
        key = (self._generation, tuple(active_idx))
        lay = self._last_layout
        if lay is not None and lay.key == key:
            return lay
        lay = ActiveLayout.build(key, self._fixed, self._self_pad, active, active_idx)
        self._last_layout = lay
        return lay
