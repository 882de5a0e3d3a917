"""MuJoCo validation harness for Euler–Lagrange control (see README.md).

Installed as ``el_harness``: ``el_harness.sim`` (scenarios, plants, the runner and its
backends), ``el_harness.log`` (MCAP run logs), ``el_harness.validate`` (dynamics checks),
``el_harness.sweep``, ``el_harness.reproduce``, ``el_harness.models`` and
``el_harness.controllers``; ``docs/architecture.md`` maps them.
"""

if __name__ != "el_harness":
    # This folder imported under its own name: ``python -m harness`` from the repository root
    # finds ./harness before the installed package. Its modules import one another as
    # el_harness.*, so the folder hands itself over to the installed package, and no file is
    # loaded under two module names (two copies of every class, two numba caches' worth of
    # compiled kernels).
    import importlib
    import sys

    sys.modules[__name__] = importlib.import_module("el_harness")
else:
    import el_harness._numba_cache  # noqa: F401  (before numba: source-keyed kernel cache)

    __version__ = "0.1.0"
