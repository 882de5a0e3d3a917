"""What every control law provides, and the validation its parameters share.

A law is pure: given time, the measured output (y, ẏ), the reference (y_d, ẏ_d, ÿ_d), the
controller's nominal plant terms (f, B⁻¹ with ÿ = f + B u) and its own state z, it returns
the input u, the state derivative ż and its internal signals. The state (ξ, θ̂, ...) is
explicit: the continuous-time backends integrate ż with the plant, the engine backend
advances z by forward Euler over each control period (``z + h ż``), and a batch of runs is a
leading axis. One compiled kernel per law serves all three paths (``controllers.kernels``).

What each law module provides, and the bundles its kernel receives, is the contract in
``controllers/contract.py``.
"""

from __future__ import annotations

import math

import numpy as np

from el_harness.errors import InvalidParameter


def _numbers(name: str, value, per_output: bool) -> np.ndarray:
    """``value`` as a float array: one real number, or (``per_output``) a flat list/tuple/array
    of them. Strings, booleans, tables and nested lists raise InvalidParameter naming ``name``."""
    def real(v):
        return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))

    if real(value):
        items = [value]
    elif per_output and (isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim == 1)):
        items = list(value)
    else:
        items = None
    if items is None or not all(real(v) for v in items):
        want = "a number or a list of numbers (one per output)" if per_output else "a number"
        shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
        raise InvalidParameter(f"{name} must be {want}, got {shown}")
    try:
        return np.array([float(v) for v in items])
    except OverflowError:  # an integer beyond float range
        raise InvalidParameter(f"{name} must lie in a finite range, got {value!r}") from None


def check_range(name: str, value, low: float, high: float, *, low_open=True, high_open=True,
                per_output=False) -> None:
    """Raises InvalidParameter unless ``value`` is a number (``per_output``: or a list of
    numbers) and every element lies in the interval."""
    arr = _numbers(name, value, per_output)
    lo_ok = arr > low if low_open else arr >= low
    hi_ok = arr < high if high_open else arr <= high
    if arr.size == 0 or not np.all(np.isfinite(arr)) or not np.all(lo_ok & hi_ok):
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        shown = value if np.ndim(value) == 0 else arr.tolist()
        raise InvalidParameter(f"{name} must lie in {lb}{low:g}, {high:g}{hb}, got {shown!r}")


def positive(name: str, value, *, per_output=False) -> None:
    check_range(name, value, 0.0, math.inf, per_output=per_output)


def per_output(value, ny: int, name: str) -> np.ndarray:
    """Broadcasts a scalar or length-ny gain to shape (ny,)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(ny, float(arr))
    if arr.shape != (ny,):
        raise InvalidParameter(f"{name} must be a scalar or have {ny} entries, got {arr.tolist()}")
    return arr.copy()


def no_state_size(ny: int) -> int:
    """``state_size`` of a law without internal state."""
    return 0


def no_initial_state(ny: int) -> np.ndarray:
    """``initial_state`` of a law without internal state."""
    return np.zeros(0)


def no_state_names(ny: int) -> dict[str, int]:
    """``state_names`` of a law without internal state."""
    return {}
