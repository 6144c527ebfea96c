"""Micro-benchmarks, one module each, run as ``lola bench NAME`` (``NAME.main(argv)``).

Every module of this package is a benchmark: ``deploy.cli`` lists them by name.
"""
