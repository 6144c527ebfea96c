"""numpy views of pinocchio's and coal's result vectors, so that one evaluation reads every
pair's distance, normal and witness points, and every joint placement, without a Python call per
element.

``GeometryData.distanceResults`` is a ``std::vector<coal::DistanceResult>`` and ``Data.oMi`` a
``std::vector<SE3>``: contiguous arrays of fixed-size structs. Through the bindings each field
costs one Python call per element (0.1-0.2 us each, 10-20 us for the 44 element pairs of one
evaluation, more than the distances themselves); a strided view over the vector's memory reads
them all in one numpy operation. The layout (the fields' offsets and the struct size) is not
assumed: ``probe`` finds it on a scratch model by matching the bindings' values byte for byte,
and every view is checked against the bindings when made (``results_view``, ``placements_view``).
Where either fails (another coal or pinocchio build), ``None`` tells the caller to read through
the bindings instead. A view is valid while its vector is neither freed nor resized: the engine
keeps the owning GeometryData or Data alive and never adds pairs to a built GeometryData.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache

import coal
import numpy as np
import pinocchio as pin

#: columns of a results view: d | normal (3) | nearest point 1 (3) | nearest point 2 (3)
D, N, P1, P2 = 0, slice(1, 4), slice(4, 7), slice(7, 10)


def _address(a: np.ndarray) -> int:
    return int(a.__array_interface__["data"][0])


def _strided(base: int, rows: int, row_stride: int, cols: int) -> np.ndarray:
    """A read-only (rows, cols) float64 view of memory at ``base`` with the given row stride."""
    nbytes = (rows - 1) * row_stride + cols * 8 if rows else 0
    buf = (ctypes.c_char * max(nbytes, 8)).from_address(base)
    v = np.ndarray((rows, cols), dtype=np.float64, buffer=buf, strides=(row_stride, 8))
    v.flags.writeable = False
    return v


@lru_cache(maxsize=1)
def probe() -> tuple[int, list[int]] | None:
    """The DistanceResult layout: (offset of the 10-double block from ``normal``, the block's
    column of each of d, n, p1, p2 in memory order) or None if the four fields do not form one
    contiguous block of 10 doubles."""
    gm = pin.GeometryModel()
    for i, (r, x) in enumerate(((0.1, 0.0), (0.2, 1.0), (0.3, 2.5))):
        M = pin.SE3(np.eye(3), np.array([x, 0.1 * i + 0.01, 0.3 * i - 0.02]))
        gm.addGeometryObject(pin.GeometryObject(f"s{i}", 0, M, coal.Sphere(r)))
    for a, b in ((0, 1), (1, 2), (0, 2)):
        gm.addCollisionPair(pin.CollisionPair(a, b))
    gd = pin.GeometryData(gm)
    model = pin.Model()
    pin.updateGeometryPlacements(model, model.createData(), gm, gd)
    pin.computeDistances(gm, gd)
    r = gd.distanceResults[0]
    n_addr = _address(r.normal)
    window = 256
    raw = np.frombuffer((ctypes.c_char * (2 * window)).from_address(n_addr - window), np.uint8)
    offsets = []
    for val in (r.min_distance, r.normal, r.getNearestPoint1(), r.getNearestPoint2()):
        b = np.asarray(val, dtype=float).tobytes()
        hits = [o for o in range(0, 2 * window - len(b), 8) if raw[o : o + len(b)].tobytes() == b]
        if len(hits) != 1:
            return None
        offsets.append(hits[0] - window)
    start = min(offsets)
    sizes = (1, 3, 3, 3)
    spans = sorted((o, s) for o, s in zip(offsets, sizes))
    if any(o + 8 * s != nxt for (o, s), (nxt, _) in zip(spans, spans[1:])):
        return None  # not one contiguous block
    return start, [(o - start) // 8 for o in offsets]


def results_view(gd: pin.GeometryData) -> np.ndarray | None:
    """(P, 10) view of gd's distance results, columns d | n | p1 | p2 (``D``, ``N``, ``P1``,
    ``P2``), or None where the layout is not known. Checked against the bindings' values once
    distances have been computed (``check_results``)."""
    lay = probe()
    res = gd.distanceResults
    P = len(res)
    if lay is None or not P:
        return None
    start, cols = lay
    # a std::vector is contiguous: the first two and the last element give its stride
    ks = sorted({0, min(1, P - 1), P - 1})
    addr = {k: _address(res[k].normal) for k in ks}
    stride = addr[1] - addr[0] if P > 1 else 80
    if stride < 80 or any(addr[k] != addr[0] + k * stride for k in ks):
        return None
    raw = _strided(addr[0] + start, P, stride, 10)
    order = np.empty(10, dtype=np.intp)  # memory column of each output column
    for field, width, col in zip((D, N.start, P1.start, P2.start), (1, 3, 3, 3), cols):
        order[field : field + width] = np.arange(col, col + width)
    if (order == np.arange(10)).all():
        return raw
    return None  # another order: read through the bindings


def check_results(view: np.ndarray, gd: pin.GeometryData, every: bool = False) -> bool:
    """True if the view shows exactly what the bindings return for the first and the last
    result (``every``: for every result; the rows between share the layout and the stride)."""
    res = gd.distanceResults
    P = len(res)
    for k in range(P) if every else sorted({0, P - 1}):
        r = res[k]
        row = view[k]
        if not (
            row[D] == r.min_distance
            and (row[N] == r.normal).all()
            and (row[P1] == r.getNearestPoint1()).all()
            and (row[P2] == r.getNearestPoint2()).all()
        ):
            return False
    return True


def read_results(gd: pin.GeometryData) -> np.ndarray:
    """The (P, 10) block through the bindings (the fallback of ``results_view``)."""
    out = np.empty((len(gd.distanceResults), 10))
    for k, r in enumerate(gd.distanceResults):
        out[k, D] = r.min_distance
        out[k, N] = r.normal
        out[k, P1] = r.getNearestPoint1()
        out[k, P2] = r.getNearestPoint2()
    return out


def placements_view(data: pin.Data) -> np.ndarray | None:
    """(njoints, 12) view of data.oMi: columns 0-8 the rotation column by column (R[i, j] in
    column 3 j + i), 9-11 the translation; None where the layout is not that."""
    oMi = data.oMi
    if len(oMi) < 2:
        return None
    rot = [oMi[k].rotation for k in range(len(oMi))]
    if any(r.strides != (8, 24) or r.flags.owndata for r in rot):
        return None
    addr = [_address(r) for r in rot]
    stride = addr[1] - addr[0]
    if stride < 96 or any(a != addr[0] + k * stride for k, a in enumerate(addr)):
        return None
    if any(_address(oMi[k].translation) != addr[k] + 72 for k in range(len(oMi))):
        return None
    v = _strided(addr[0], len(oMi), stride, 12)
    for k in range(len(oMi)):
        M = oMi[k]
        if not ((v[k, :9] == M.rotation.T.ravel()).all() and (v[k, 9:] == M.translation).all()):
            return None
    return v
