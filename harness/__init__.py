"""MuJoCo validation harness for Euler–Lagrange control (see README.md)."""

import harness._numba_cache  # noqa: F401  (before numba: source-keyed kernel cache)

__version__ = "0.1.0"
