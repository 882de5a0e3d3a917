"""MuJoCo validation harness for Euler–Lagrange control (see README.md)."""

__version__ = "0.1.0"
