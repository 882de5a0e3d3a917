"""Values a user gives (scenario, sweep and variant keys) and the one-line messages about them.

One copy of each: what counts as a real number, a value cut short for a message, an exception
on one line, an unknown key with the closest valid one suggested.
"""

from __future__ import annotations

import difflib
import math

import numpy as np

from el_harness.errors import HarnessError, InputError, InvalidParameter


def short(value, width: int = 60, encode=repr) -> str:
    """``encode(value)`` cut to at most ``width`` characters (ending "..." when cut)."""
    text = encode(value)
    return text if len(text) <= width else text[:width - 3] + "..."


def one_line(exc: BaseException, *, typed: bool = False) -> str:
    """The exception's text with its white space folded onto one line. ``typed``: an exception
    that is not a ``HarnessError`` (not the harness's own one-line message) is prefixed with its
    type's name, which is all that says what went wrong for some (``KeyError: 'x'``)."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if typed and not isinstance(exc, HarnessError) else text


def unknown_key(key, valid, where: str) -> InputError:
    """The error for ``key`` (in table ``where``, e.g. ``"controller."``) not among ``valid``
    (listed in the message in the order given), with the closest valid key suggested."""
    valid = [str(v) for v in valid]
    near = difflib.get_close_matches(str(key), valid, n=1, cutoff=0.5)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return InputError(f"unknown key '{where}{key}'{hint} (valid: {', '.join(valid)})")


def is_real(v) -> bool:
    """Whether ``v`` is one real number: a Python or numpy int or float, not a bool."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def real_array(value, what: str, error: type[InputError] = InvalidParameter) -> np.ndarray:
    """A number or a flat list of numbers as a float array (0-d for a number); ``error`` naming
    ``what`` otherwise (strings, booleans, tables, nested lists are not numbers)."""
    listed = isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim == 1)
    items = list(value) if listed else [value.item() if isinstance(value, np.ndarray) and value.ndim == 0 else value]
    if not all(is_real(v) for v in items):
        raise error(f"{what} must be a number or a list of numbers, got {short(value)}")
    try:
        arr = np.array([float(v) for v in items])
    except OverflowError:  # an integer beyond float range
        raise error(f"{what} is too large, got {short(value)}") from None
    return arr if listed else arr.reshape(())


def real(value, what: str, error: type[InputError] = InvalidParameter) -> float:
    """One number (not a bool, string or list) as a float; ``error`` naming ``what`` otherwise."""
    arr = real_array(value, what, error)
    if arr.ndim:
        raise error(f"{what} must be a number, got {short(value)}")
    return float(arr)


def number(value, key: str, *, positive: bool = False, allow_inf: bool = False, allow_none: bool = False):
    """A scenario or sweep number as a float: finite (``allow_inf``: or ±inf), ``positive``: > 0,
    ``allow_none``: None passes through; InputError naming ``key`` otherwise."""
    if value is None and allow_none:
        return None
    if not is_real(value):
        raise InputError(f"{key} must be a number, got {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise InputError(f"{key} must be finite, got {value!r}")
    if positive and not value > 0:
        raise InputError(f"{key} must be > 0, got {value!r}")
    return value
