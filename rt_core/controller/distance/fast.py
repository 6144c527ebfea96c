"""The compiled loops of one evaluation (``_fast.c``, built by ``python -m deploy.build_ext``), or
None where the module is not built: the engine then takes its numpy path (``witness``), with the
same results to rounding (tests/test_distance_fast.py).

- ``bbl(oMi, seg_joint, verts, vrad, K, bbl_joint, bbl_local, h, out_H, out_ends) -> radius``:
  the BBL placement (out_H, 4 x 4), its axis end points (out_ends, 2 x 3) and its radius, the
  largest distance + radius of the core vertices (``verts``: K per segment, in the segment's joint
  frame; ``oMi``: ``views.placements_view``) to the axis segment (half length h). With six more
  arguments (extra, then ``cull``'s cores, counts, radii, owner, out) it also runs ``cull`` with
  radius + extra and returns (radius, count).
- ``cull(ends, radius, cores, counts, radii, owner, out) -> count``: the obstacles (``owner``
  values, in order, into ``out``) with a shape whose core (1-3 points of ``cores``' row) is
  closer to the axis segment ``ends`` than ``radius`` + the shape's radius
  (``broadphase.Cores``).
- ``pairs(blocks, radii, starts, thr, J, mdiff, out, rows) -> count``: per pair (its element
  pairs starts[p]..starts[p+1] of the concatenated ``blocks``, ``views.results_view``s; ``radii``
  (T, 3): r1 + r2, r1, r2 per element pair) the least element pair (the first on ties); for every
  pair (thr None) or those with d < thr[p], its row of ``out``: d | p1 | p2 | n | r1 | r2 | grad
  (the others: d, then NaN), their indices in ``rows``. Returns -1 without a result where the
  numpy path must decide: some cores intersect, or a detailed normal is not finite
  (``witness.fallback``).
"""

from __future__ import annotations

try:
    from rt_core.controller.distance import _fast
except ImportError:  # not built: the numpy path
    _fast = None

__all__ = ["_fast"]
