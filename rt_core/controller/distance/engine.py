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
is < the activation distance d_a (``broadphase``).

The element pairs are collision pairs of pinocchio GeometryModels of the coal shapes: one for the
self pairs, one per obstacle (its shapes on the universe joint); an evaluation is one
``updateGeometryPlacements`` and one ``computeDistances`` per block (the self pairs and each
active obstacle), and the results are read through views of the result vectors (``views``). The
engine reads only ``data.oMi`` and ``data.J``: ``computeJointJacobians(model, data, q)`` is all
``evaluate_data`` needs. Placements fixed in a body frame are stored in its parent joint's frame.
Costs and coal pitfalls: docs/rca.md, "Distances".
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from rt_core.controller.distance import views
from rt_core.controller.distance.broadphase import BROADPHASE_MARGIN, ObstacleBroadphase
from rt_core.controller.distance.fast import _fast
from rt_core.controller.distance.obstacles import Obstacle, collision_objects, validate_obstacle
from rt_core.controller.distance.pairs import (
    ActiveLayout,
    FixedPairs,
    PairBlock,
    PairDistances,
    narrow_of,
    obstacle_pair_block,
    robot_geometry,
    self_pair_block,
)
from rt_core.controller.distance.witness import assemble, pair_minima
from rt_core.model.coal_shapes import CoalSSV, coal_ssv, transform_of
from rt_core.model.robot_model import RobotModel
from rt_core.model.ssv_model import SSV, SSVModel

_NAN_ENDS = np.full((2, 3), np.nan)
_NAN_ENDS.setflags(write=False)
#: active sets whose layouts are kept until the obstacles change
MAX_LAYOUTS = 16
#: views of data.oMi kept per pinocchio Data (the engine's own and the IK's, in the controller)
_MAX_DATA_VIEWS = 4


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
        self._fixed = self._init_pairs(ssv, seg_index)
        self._init_obstacles()
        #: per Data: (data, the view of its oMi or None, its J: a view of the same memory always)
        self._data_views: dict[int, tuple] = {}
        self._last_view: tuple | None = None
        #: the compiled loops (``fast``); False: the numpy path (``witness``; also where the
        #: environment sets LOLA_DISTANCE_NUMPY=1)
        self.use_fast = _fast is not None and os.environ.get("LOLA_DISTANCE_NUMPY") != "1"

    # -- construction ---------------------------------------------------------------------------
    def _init_segments(self, robot: RobotModel) -> np.ndarray:
        """Each segment's parent joint and support mask; returns the segments' frame placements in
        their joints (S, 4, 4).

        Each segment is a BODY frame; everything fixed in it is stored in its parent joint's frame
        (jMf folded in), because data.oMi is cheaper to read than data.oMf and is filled by
        computeJointJacobians alone."""
        frames = [self.model.frames[robot.frame_id(s)] for s in self.segment_names]
        self._seg_joint = np.array([f.parentJoint for f in frames], dtype=np.intp)
        self._seg_mask = np.zeros((len(self.segment_names), self.nv))
        for i, joint in enumerate(self._seg_joint.tolist()):
            for j in self.model.supports[joint]:
                if j == 0:
                    continue
                jm = self.model.joints[j]
                self._seg_mask[i, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        return np.stack([f.placement.homogeneous for f in frames])

    def _init_elements(self, ssv: SSVModel, jMf: np.ndarray) -> None:
        """Robot elements: shapes and their placement in their segment's parent joint's frame."""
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
        self._elem_joint = self._seg_joint[self._elem_seg]
        self._elem_radius = np.array([e.radius for e in self._elements])
        self._elem_local = jMf[self._elem_seg] @ np.stack([e.placement for e in self._elements])
        # the segments' world placements (only the BBL reads them); row 3 stays (0, 0, 0, 1)
        self._H_seg = np.zeros((S, 4, 4))
        self._H_seg[:, 3, 3] = 1.0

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
        # the same vertices for the compiled loop: (S K, 3), K per segment
        self._verts_flat = np.ascontiguousarray(self._vert_pad.transpose(0, 2, 1)[:, :, :3])
        self._verts_flat = self._verts_flat.reshape(-1, 3)
        self._vrad_flat = np.ascontiguousarray(self._vert_pad_rad.ravel())
        self._verts_per_segment = int(self._vert_pad.shape[2])
        self._bbl_joint = int(self._seg_joint[self._bbl_seg])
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
        )
        segments = np.array([seg_index[s] for s in ssv.obstacle_segments], dtype=int)
        robot = robot_geometry(self._elements, self._elem_joint, self._elem_local)
        return FixedPairs(
            block=block,
            first=first,
            second=second,
            mdiff=self._seg_mask[second] - self._seg_mask[first],
            obstacle_segments=segments,
            obstacle_mdiff=-self._seg_mask[segments],
            robot=robot,
            narrow=narrow_of(robot, [block]),
        )

    def _init_obstacles(self) -> None:
        """No obstacles yet; the broadphase queries with the BBL core's capsule."""
        self._obstacles: dict[str, Obstacle] = {}
        self._obs_order: list[Obstacle] = []
        self._obs_ids: tuple[str, ...] = ()
        self._broadphase = ObstacleBroadphase(self._bbl_shape.geometry, self._bbl_tf)
        self._obs_dirty = False
        self._generation = 0
        self._last_layout: ActiveLayout | None = None
        self._layouts: dict[tuple, ActiveLayout] = {}

    # -- obstacles ------------------------------------------------------------------------------
    @property
    def obstacle_ids(self) -> tuple[str, ...]:
        return tuple(self._obstacles)

    @property
    def obstacle_count(self) -> int:
        return len(self._obstacles)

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
            self._fixed.obstacle_segments, self._seg_elems, self._elements, shapes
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
        """Rebuild the obstacle order and ids; rebalance the tree."""
        self._obs_order = list(self._obstacles.values())
        self._obs_ids = tuple(self._obstacles)
        for i, o in enumerate(self._obs_order):
            o.index = i
        self._broadphase.rebalance(self._obs_order)
        self._obs_dirty = False
        self._last_layout = None  # the obstacles' positions may have changed
        self._layouts.clear()

    # -- evaluation -----------------------------------------------------------------------------
    def evaluate(self, q: np.ndarray) -> PairDistances:
        """Run the kinematics (``computeJointJacobians``) for q (nq) and evaluate all pairs."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ValueError(f"q must have shape ({self.model.nq},), got {q.shape}")
        if not math.isfinite(q @ q):  # one reduction instead of isfinite + all
            raise ValueError(
                "q must be finite, got non-finite entries at "
                f"{np.flatnonzero(~np.isfinite(q)).tolist()}"
            )
        pin.computeJointJacobians(self.model, self.data, q)
        return self.evaluate_data(self.data)

    def _placements(self, data: pin.Data) -> np.ndarray | None:
        """The (njoints, 12) view of data.oMi (``views.placements_view``), made once per Data."""
        last = self._last_view
        if last is not None and last[0] is data:
            return last[1]
        entry = self._data_views.get(id(data))
        if entry is None or entry[0] is not data:
            if len(self._data_views) >= _MAX_DATA_VIEWS:
                self._data_views.clear()
            entry = self._data_views[id(data)] = (data, views.placements_view(data), data.J)
        self._last_view = entry
        return entry[1]

    def _segment_placements(self, data: pin.Data) -> np.ndarray:
        """The segments' world placements (S, 4, 4), read from data.oMi."""
        H = self._H_seg
        v = self._placements(data)
        if v is None:
            oMi = data.oMi
            for i, j in enumerate(self._seg_joint.tolist()):
                H[i] = oMi[j].homogeneous
        else:
            rows = v[self._seg_joint]
            H[:, :3, :3] = rows[:, :9].reshape(-1, 3, 3).transpose(0, 2, 1)
            H[:, :3, 3] = rows[:, 9:]
        return H

    def _bbl(self, data: pin.Data) -> tuple[float, np.ndarray]:
        """The BBL's radius and axis end points (2, 3); sets the broadphase query's transform.

        Every core vertex relative to the BBL's centre c; with the unit axis z and half length h,
        its distance to the axis segment is |w - clamp(w.z, -h, h) z|, w = v - c."""
        H = self._segment_placements(data)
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
        return bbl_r, ends

    def _centroids(self, data: pin.Data):
        """For the contact fallback: task k of a block -> the world centroids of its elements."""

        def of(block: PairBlock, k: int) -> tuple[np.ndarray, np.ndarray]:
            def world(e: int) -> np.ndarray:
                return (data.oMi[int(self._elem_joint[e])].homogeneous @ self._elem_local[e])[:3, 3]

            a = world(int(block.e1[k]))
            c2 = world(int(block.e2[k])) if block.e2 is not None else block.c2[k]
            return a, c2

        return of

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
        model = self.model
        oMi = self._placements(data) if self.use_fast else None
        active = None
        if not (detail is None or self._obs_order):  # nothing to cull
            bbl_r, ends = math.nan, _NAN_ENDS
        elif oMi is not None:
            ends = np.empty((2, 3))
            args = (
                oMi,
                self._seg_joint,
                self._verts_flat,
                self._vrad_flat,
                self._verts_per_segment,
                self._bbl_joint,
                self._bbl_local,
                self._bbl_h,
                self._bbl_H,
                ends,
            )
            cores = self._broadphase.direct_cores(self._obs_order)
            if cores is not None:  # the BBL and the exact test of a few obstacles in one call
                bbl_r, n = _fast.bbl(
                    *args,
                    self.activation + BROADPHASE_MARGIN,
                    cores.cores,
                    cores.counts,
                    cores.radii,
                    cores.owner,
                    cores.out,
                )
                active = cores.pick(n)
            else:
                bbl_r = _fast.bbl(*args)
                if self._broadphase.needs_transform:  # coal's query
                    self._bbl_tf.setTransform(self._bbl_R, self._bbl_t)
        else:
            bbl_r, ends = self._bbl(data)
        t1 = time.perf_counter() if prof else 0.0

        # hierarchy: obstacles that intersect the BBL inflated by the activation distance
        if active is None:
            active = self._broadphase.active(
                self._obs_order, bbl_r + self.activation, self._bbl_tf, ends, self._generation
            )
        t2 = time.perf_counter() if prof else 0.0

        # narrow phase: every element pair of the self pairs and of each active obstacle, one
        # GeometryModel per active set
        lay = self._layout(active)
        raw = lay.narrow.run(model, data)
        t3 = time.perf_counter() if prof else 0.0
        J = self._last_view[2] if oMi is not None else data.J  # the same view of data.J
        k = -1
        if oMi is not None:
            out = np.empty((lay.n_pairs, 12 + self.nv))
            thr = None if detail is None else lay.threshold(detail)
            k = _fast.pairs(
                (raw,),
                lay.r3,
                lay.starts_end,
                thr,
                J,
                lay.mdiff,
                out,
                lay.rows_buf,
            )
        if k >= 0:
            d, grad = out[:, 0], out[:, 12:]
            rows = None if detail is None else lay.rows_buf[:k].copy()
        else:
            d, p1, p2, n, r1, r2, grad, rows = self._assemble_numpy(data, raw, lay, detail)
            out = np.concatenate([d[:, None], p1, p2, n, r1[:, None], r2[:, None], grad], axis=1)
            d, grad = out[:, 0], out[:, 12:]
        t4 = time.perf_counter() if prof else 0.0
        result = PairDistances(
            kind=lay.kind,
            first=lay.first,
            second=lay.second,
            d=d,
            grad=grad,
            block=out,
            segment_names=self.segment_names,
            obstacle_ids=self._obs_ids,
            bbl_radius=bbl_r,
            bbl_points=ends,
            obstacles_total=len(self._obs_order),
            obstacles_active=len(active),
            element_pairs=len(lay.radii),
            n_self=lay.n_self,
            detailed=rows,
        )
        if prof:
            t5 = time.perf_counter()
            p = self.last_profile
            p.robot, p.cull, p.narrow = t1 - t0, t2 - t1, t3 - t2
            p.witness, p.gradient = t4 - t3, t5 - t4
            p.narrow_calls = len(lay.radii)
        return result

    def _assemble_numpy(self, data: pin.Data, raw: np.ndarray, lay: ActiveLayout, detail) -> tuple:
        """The numpy path of ``evaluate_data``'s per-pair results (``witness``)."""
        d, dist, apart = pair_minima(raw, lay)
        J = data.J
        if detail is None:
            rows = None
            p1, p2, n, r1, r2, grad = assemble(
                J, raw, lay, None, d, dist, apart, self._centroids(data)
            )
        else:
            rows = (d < lay.threshold(detail)).nonzero()[0]
            # one NaN block for the per-pair details: p1 | p2 | n | r1 | r2 | grad
            block = np.empty((len(d), 11 + self.nv))
            block.fill(np.nan)
            p1, p2, n = block[:, 0:3], block[:, 3:6], block[:, 6:9]
            r1, r2, grad = block[:, 9], block[:, 10], block[:, 11:]
            if rows.size:
                parts = assemble(J, raw, lay, rows, d, dist, apart, self._centroids(data))
                block[rows] = np.concatenate(
                    [parts[0], parts[1], parts[2], parts[3][:, None], parts[4][:, None], parts[5]],
                    axis=1,
                )
        return d, p1, p2, n, r1, r2, grad, rows

    def _layout(self, active: list[Obstacle]) -> ActiveLayout:
        """The index and metadata arrays and the GeometryModel of this active set (about 100 us to
        build): the last one, or one of the sets seen since the obstacles last changed (an
        obstacle on the edge of the inflated BBL comes and goes from cycle to cycle)."""
        lay = self._last_layout
        if lay is not None and lay.active == active:  # Obstacle compares by identity
            return lay
        key = tuple(active)
        lay = self._layouts.get(key)
        if lay is None:
            if len(self._layouts) >= MAX_LAYOUTS:
                self._layouts.clear()
            active_idx = [o.index for o in active]
            lay = ActiveLayout.build((tuple(active_idx), key), self._fixed, active, active_idx)
            lay.active = list(active)
            self._layouts[key] = lay
        self._last_layout = lay
        return lay
