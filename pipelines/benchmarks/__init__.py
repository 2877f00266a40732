"""Benchmarks run by ``fvrs bench NAME``.

Each module here defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> dict``: ``run`` logs or prints its human-readable figures and returns
the machine-readable result, which ``fvrs bench`` prints as the final JSON line.
"""
