"""Foxglove: the 3D scene, joint states and plots of a run in Foxglove's own schemas (``scene``),
the processes' log lines (``logs``), the vendored JSON schemas (``schemas``) and the live server
(``live``). docs/foxglove.md has the channels and how to open a recording."""
