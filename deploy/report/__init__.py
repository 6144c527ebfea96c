"""The report of a recorded run: ``build`` (the ``lola.report/1`` figures and their text),
``cmd`` (``lola report``), ``plots`` (its PNG plots) and ``ssta_plot`` (the paper's Fig. 3)."""
