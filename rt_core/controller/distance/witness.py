"""From the element pairs' results to each pair's distance, witness points, normal and gradient.

Per pair the element pair of least distance realizes it (the first, on ties). With coal's
nearest point p_1 on the surface of body 1 and unit normal n, p_2 = p_1 + d n. The gradient row of
a pair is

    n^T J_p = n^T J_v + (p x n)^T J_w = [n, p x n] J,    p x n = vec(p n^T) E   (E: 9 x 3)

(``DistanceEngine`` gives the derivation), masked by the pair's support difference.

If the cores intersect (distance at or below CORE_CONTACT_EPS, which also catches EPA's -DBL_MAX
and NaN normals on flat cores) d = -(r_1 + r_2) and n falls back to the direction between the two
elements' centroids (z if they coincide): d is locally constant there, the fallback only gives a
deterministic push-apart direction. (pinocchio clears each result before its computation, so no
stale minimum survives a contact.)
"""

from __future__ import annotations

import math

import numpy as np

from rt_core.controller.distance.pairs import ActiveLayout
from rt_core.controller.distance.views import P1, D, N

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


def pair_minima(raw: np.ndarray, lay: ActiveLayout) -> tuple[np.ndarray, np.ndarray, bool]:
    """Per pair the least distance over its element pairs. ``raw`` (T, 10) is the blocks' results
    (``views``). Returns (d (P,), the tasks' distances with the sentinel (T + 1,), apart): apart
    if no cores intersect; else intersecting cores (or a failed EPA: -DBL_MAX, NaN) count as
    d = -(r1 + r2)."""
    dist = lay.dist
    T = len(dist) - 1
    if T == 0:  # no pairs at all (a model without self pairs, no active obstacle)
        return np.zeros(0), dist, True
    dist[:T] = raw[:, D]
    apart = bool(dist[:T].min() > CORE_CONTACT_EPS)  # radii >= 0: no contact anywhere
    if not apart:
        tasks = dist[:T]
        bad = ~(tasks + lay.radii > CORE_CONTACT_EPS)
        tasks[bad] = -lay.radii[bad]
    return np.minimum.reduceat(dist[:T], lay.starts), dist, apart


def assemble(
    J: np.ndarray,
    raw: np.ndarray,
    lay: ActiveLayout,
    rows: np.ndarray | None,
    d: np.ndarray,
    dist: np.ndarray,
    apart: bool,
    centroids,
) -> tuple:
    """Witness points, normals, radii and gradient rows of the pairs ``rows`` (None: every pair).

    Returns (p1, p2, n, r1, r2, grad) of those rows; ``J`` is pinocchio's data.J (6 x nv, WORLD),
    ``centroids(block, k)`` the world centroids of task k's two elements (the fallback's)."""
    idx = lay.idx if rows is None else lay.idx[rows]
    best = idx[np.arange(len(idx)), np.argmin(dist[idx], axis=1)]
    sel = raw[best]
    p1, n = sel[:, P1], sel[:, N]
    r12 = lay.r12[best]
    r1, r2 = r12[:, 0], r12[:, 1]
    dr = d if rows is None else d[rows]
    # coal's normal is unit whenever the cores are apart by more than CORE_CONTACT_EPS; NaN or
    # zero normals (EPA on flat cores, crossing capsules) only come with intersecting cores
    if not apart or not math.isfinite(float(n.sum())):
        bad = ~np.isfinite(n).all(axis=1)
        if not apart:
            bad |= ~(raw[best, D] + lay.radii[best] > CORE_CONTACT_EPS)
        p1, n = p1.copy(), n.copy()
        fallback(np.flatnonzero(bad), best, lay, raw, centroids, p1, n, r1)
    p2 = p1 + dr[:, None] * n
    # dd/dq = n^T J_v + (p x n)^T J_w with p x n = vec(p n^T) E, both sides' rows at once
    pxn = (p1[:, :, None] * n[:, None, :]).reshape(-1, 9) @ LEVI_CIVITA_9
    mdiff = lay.mdiff if rows is None else lay.mdiff[rows]
    grad = (np.concatenate([n, pxn], axis=1) @ J) * mdiff
    return p1, p2, n, r1, r2, grad


def fallback(
    bad: np.ndarray,
    best: np.ndarray,
    lay: ActiveLayout,
    raw: np.ndarray,
    centroids,
    p1: np.ndarray,
    n: np.ndarray,
    r1: np.ndarray,
) -> None:
    """Intersecting cores: n between the two elements' centroids (z if they coincide); the
    contact point c is coal's (if finite) or the centroids' midpoint; p1 = c + r1 n (and
    p2 = c - r2 n)."""
    for i in bad.tolist():
        j = int(best[i])
        b = int(np.searchsorted(lay.offsets, j, side="right")) - 1
        a, c2 = centroids(lay.blocks[b], j - int(lay.offsets[b]))
        v = c2 - a
        L = float(np.linalg.norm(v))
        ni = v / L if L > 1e-12 else _Z
        c = 0.5 * (raw[j, 4:7] + raw[j, 7:10])
        if not np.all(np.isfinite(c)):
            c = 0.5 * (a + c2)
        n[i] = ni
        p1[i] = c + r1[i] * ni
