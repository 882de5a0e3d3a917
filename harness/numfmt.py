"""Numbers as the harness's text output shows them: one format for every command.

Floats (Python's or numpy's) get ``DIGITS`` significant digits; integers are printed whole (a
count or a seed rounded to 4 digits would be another number); None is ``-``. numpy scalars
never show their repr (``np.float64(0.3573)``), wherever they come from. JSON output and the
sweep's CSV are data and keep every digit; only text meant for reading goes through here.
"""

from __future__ import annotations

import math
import numbers

DIGITS = 4
"""Significant digits of a float in text output."""


def num(x, unit: str = "") -> str:
    """One value: a float to ``DIGITS`` significant digits, an integer whole, None as ``-``, a
    sequence as ``nums``; anything else as ``str``. ``unit`` follows a number after a space."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, numbers.Integral):
        text = str(int(x))
    elif isinstance(x, numbers.Real):
        v = float(x)
        text = str(v) if not math.isfinite(v) else f"{v:.{DIGITS}g}"
    elif _seq(x):
        return nums(x, unit=unit)
    else:
        return str(x)
    return f"{text} {unit}" if unit else text


def _seq(x) -> bool:
    return isinstance(x, (list, tuple)) or hasattr(x, "tolist") and not isinstance(x, numbers.Number)


def nums(values, sep: str = ", ", unit: str = "") -> str:
    """Several values, each as ``num``, joined by ``sep`` (nested sequences in brackets); a
    scalar is formatted alone."""
    if hasattr(values, "tolist"):
        values = values.tolist()
    if not isinstance(values, (list, tuple)):
        return num(values, unit)
    return sep.join(f"[{nums(v, sep, unit)}]" if _seq(v) else num(v, unit) for v in values)


def mapping(d: dict, sep: str = ", ") -> str:
    """``key value`` pairs (a final state, a record), each value as ``num``, sequences in brackets."""
    return sep.join(f"{k} [{nums(v)}]" if _seq(v) else f"{k} {num(v)}" for k, v in d.items())


def json_default(obj):
    """``json.dumps``' ``default`` for numpy values: a scalar as its Python number, an array as
    nested lists (every digit kept); anything else is not JSON (TypeError)."""
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")
