"""The result of one check: errors, tolerance with its reason, and its negative control.

A check passes only when its error is within tolerance *and* its negative control (the same
check applied to a deliberately wrong input) fails. A negative control that passes means
the check cannot detect the error it exists for, so the check itself is reported failed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit


@dataclasses.dataclass(frozen=True)
class Control:
    """A negative control: what was broken and the error the check then measured."""

    description: str
    max_abs_error: float
    max_rel_error: float
    failed: bool
    """True when the check rejected the broken input, as it must."""


@dataclasses.dataclass(frozen=True)
class CheckResult:
    name: str
    max_abs_error: float
    max_rel_error: float
    tolerance: float
    reason: str
    within_tolerance: bool
    control: Control
    samples: int
    extra: dict = dataclasses.field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.within_tolerance and self.control.failed

    def to_json(self) -> dict:
        return {
            "max_abs_error": self.max_abs_error,
            "max_rel_error": self.max_rel_error,
            "tolerance": self.tolerance,
            "reason": self.reason,
            "passed": self.passed,
            "within_tolerance": self.within_tolerance,
            "samples": self.samples,
            "negative_control": dataclasses.asdict(self.control),
            **self.extra,
        }


def relative_errors(actual: np.ndarray, expected: np.ndarray, floor: float) -> tuple[float, float]:
    """Max absolute and max normwise-relative error over a batch, with an absolute floor.

    Per sample i: |a_i − e_i|_∞ / max(|e_i|_∞, floor). The floor (in the quantity's SI unit)
    keeps a zero expected value (e.g. no passive force) from turning rounding into ∞.

    Args:
      actual, expected: arrays of shape (n, ...).
      floor: the absolute scale below which errors are compared absolutely.
    """
    n = actual.shape[0]
    a = np.ascontiguousarray(actual, dtype=np.float64).reshape(n, -1)
    e = np.ascontiguousarray(expected, dtype=np.float64).reshape(n, -1)
    return _relative_errors(a, e, float(floor))


@njit(cache=True, error_model="numpy")
def _relative_errors(a, e, floor):
    max_abs = 0.0
    max_rel = 0.0
    for i in range(a.shape[0]):
        diff = 0.0
        scale = floor
        for j in range(a.shape[1]):
            d = abs(a[i, j] - e[i, j])
            if not (math.isfinite(d) and math.isfinite(e[i, j])):
                return math.inf, math.inf
            diff = max(diff, d)
            scale = max(scale, abs(e[i, j]))
        max_abs = max(max_abs, diff)
        max_rel = max(max_rel, diff / scale)
    return max_abs, max_rel
