"""The SSV distance engine of the controller's RCA (docs/rca.md, "Distances"): one module per
concept, imported directly.

- ``engine``: ``DistanceEngine``, the evaluation of all pairs for a configuration;
- ``pairs``: the pairs as arrays (``PairDistances``, ``SELF``, ``OBSTACLE``), their narrow-phase
  blocks and the layout of an active set;
- ``witness``: per-pair minima, witness points, normals and gradients;
- ``broadphase``: which obstacles come near the bounding line (AABB tree, cached query);
- ``obstacles``: an obstacle as the engine holds it, and the check of what comes in.
"""
