"""The distance engine as it was before issue 16 (one coal call per element pair from Python,
witness points assembled in numpy), kept only as the reference of tests/test_distance_fast.py."""
