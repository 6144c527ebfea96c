"""From the narrow phase's raw distances to each pair's distance, witness points, normal and
gradient.

Per pair the element pair of least distance realizes it. With coal's nearest point c_1 and unit
normal n, p_1 = c_1 + r_1 n and p_2 = p_1 + d n. The gradient row of a pair is

    n^T J_p = n^T J_v + (p x n)^T J_w = [n, vec(p n^T)] [J_v; E J_w]     (E: 9 x 3 Levi-Civita)

(``DistanceEngine`` gives the derivation), masked by the pair's support difference.

If the cores intersect (distance at or below CORE_CONTACT_EPS, which also catches EPA's -DBL_MAX
and NaN normals on flat cores) d = -(r_1 + r_2) and n falls back to the direction between the two
elements' centroids (z if they coincide): d is locally constant there, the fallback only gives a
deterministic push-apart direction.

coal pitfall (measured): a GJK-based ``DistanceResult`` that returned d <= 0 keeps that minimum in
later calls unless cleared, so those results are cleared after use.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin

from tests.old_distance.pairs import ActiveLayout

#: a core distance at or below this (m) counts as intersecting cores (EPA on flat cores returns
#: -DBL_MAX and NaN normals, which this also catches)
CORE_CONTACT_EPS = 1e-9
_Z = np.array([0.0, 0.0, 1.0])


def _levi_civita_9() -> np.ndarray:
    """E (9 x 3) with E[3 j + k, i] = eps_ijk, so that vec(p n^T) @ E = p x n."""
    E = np.zeros((9, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        E[3 * j + k, i] = 1.0
        E[3 * k + j, i] = -1.0
    return E


LEVI_CIVITA_9 = _levi_civita_9()


def assemble_all(
    data: pin.Data,
    raw: list[float],
    lay: ActiveLayout,
    JJ: np.ndarray,
    H_elem: np.ndarray,
    profile: bool,
) -> tuple:
    """Per pair: the element pair of least distance, its witness points, normal and gradient.

    Returns (d, p1, p2, n, grad, r1, r2, t_witness); ``JJ`` (12 x nv) is scratch, ``H_elem`` the
    elements' world placements; t_witness is the time the gradients began (profile only, else 0).
    """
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
        fallback(np.flatnonzero(bad), best, lay, H_elem, p1, n, r1, r2)
    p2 = p1 + d[:, None] * n
    # coal pitfall (measured): after a call that returned d <= 0, a GJK-based result keeps that
    # minimum in later calls unless cleared; clear those results before they are used again
    stale = np.flatnonzero(~(raw_d > 0.0))
    if len(stale):
        results = lay.results
        for j in stale.tolist():
            results[j].clear()
    t_witness = time.perf_counter() if profile else 0.0

    # gradients: n^T J_p = n^T J_v + (p x n)^T J_w with p x n = vec(p n^T) E (E: 9 x 3
    # Levi-Civita), so all rows are [n, vec(p n^T)] @ [J_v; E J_w], masked by (support_2 -
    # support_1)
    J = data.J
    JJ[:3] = J[:3]
    np.matmul(LEVI_CIVITA_9, J[3:], out=JJ[3:])
    coeff = np.concatenate([n, (p1[:, :, None] * n[:, None, :]).reshape(-1, 9)], axis=1)
    grad = (coeff @ JJ) * lay.mdiff
    return d, p1, p2, n, grad, r1, r2, t_witness


def assemble_detail(
    data: pin.Data,
    raw: list[float],
    lay: ActiveLayout,
    detail: tuple[float, float],
    nv: int,
    H_elem: np.ndarray,
    profile: bool,
) -> tuple:
    """``assemble_all`` for the pairs closer than ``detail`` only: the same per-pair minimum, then
    witness points, normals and gradient rows of those pairs (NaN rows for the others).

    Returns (d, p1, p2, n, grad, r1, r2, rows, t_witness), ``rows`` the detailed pairs.
    """
    raw_d = np.array(raw)
    # all cores apart by more than CORE_CONTACT_EPS (radii >= 0): no contact, no stale result
    apart = raw_d.min() > CORE_CONTACT_EPS
    if apart:
        ok, dist = None, raw_d
    else:  # intersecting cores (or a failed EPA): d = -(r1 + r2), as in assemble_all
        ok = raw_d + lay.radii > CORE_CONTACT_EPS
        dist = np.where(ok, raw_d, -lay.radii)
    d = np.minimum.reduceat(dist, lay.starts)  # per pair: the least over its element pairs
    rows = (d < lay.threshold(detail)).nonzero()[0]
    P = len(d)
    # one NaN block for the per-pair details: p1 | p2 | n | r1 | r2 | grad
    block = np.empty((P, 11 + nv))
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
            fallback(
                np.flatnonzero(bad), np.array(best), lay, H_elem, p1s, ns, r12[:, 0], r12[:, 1]
            )
        # dd/dq = n^T J_v + (p x n)^T J_w with p x n = vec(p n^T) E, both sides' rows at once
        pxn = (p1s[:, :, None] * ns[:, None, :]).reshape(-1, 9) @ LEVI_CIVITA_9
        g = (np.concatenate([ns, pxn], axis=1) @ data.J) * lay.mdiff[rows]
        block[rows] = np.concatenate([p1s, p1s + d[rows, None] * ns, ns, r12, g], axis=1)
    if not apart:  # coal pitfall (see assemble_all): clear results that returned d <= 0 (or NaN)
        results = lay.results
        for j in np.flatnonzero(~(raw_d > 0.0)).tolist():
            results[j].clear()
    t_witness = time.perf_counter() if profile else 0.0
    return d, p1, p2, n, grad, r1, r2, rows, t_witness


def fallback(
    rows: np.ndarray,
    best: np.ndarray,
    lay: ActiveLayout,
    H_elem: np.ndarray,
    p1: np.ndarray,
    n: np.ndarray,
    r1: np.ndarray,
    r2: np.ndarray,
) -> None:
    """Intersecting cores: n between the two elements' centroids (z if they coincide); the
    contact point c is coal's (if finite) or the centroids' midpoint; p1 = c + r1 n (and
    p2 = c - r2 n)."""
    for i in rows.tolist():
        j = int(best[i])
        b = int(np.searchsorted(lay.offsets, j, side="right")) - 1
        block, k = lay.blocks[b], j - int(lay.offsets[b])
        a = H_elem[block.e1[k], :3, 3]
        c2 = H_elem[block.e2[k], :3, 3] if block.e2 is not None else block.c2[k]
        v = c2 - a
        L = float(np.linalg.norm(v))
        ni = v / L if L > 1e-12 else _Z
        res = block.results[k]
        c = 0.5 * (res.getNearestPoint1() + res.getNearestPoint2())
        if not np.all(np.isfinite(c)):
            c = 0.5 * (a + c2)
        n[i] = ni
        p1[i] = c + r1[i] * ni
