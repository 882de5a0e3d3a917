"""The largest stable control period of the engine backend, found by log-space bisection.

"Stable at period h" (equations note, section 5): the whole scenario horizon completes
with engine timestep = control period = h (the scenario's integrator), controller states
advanced by forward Euler over each period, and no divergence or boundary event. Because the
paper's loop stiffens as ξ(t) grows, the limit depends on the horizon; it is measured, not
assumed. Bisection stops when high/low ≤ 1.1 (the period is known to within 10 %).
"""

from __future__ import annotations

import dataclasses
import math

from harness import runner
from harness.errors import InputError
from harness.scenario import Scenario

RESOLUTION = 1.1


def stable(sc: Scenario, h: float) -> tuple[bool, str]:
    probe = dataclasses.replace(sc, timestep=h, control_period=h, log_enabled=False)
    result = runner.run(probe, "engine")
    return result.status == "completed", f"{result.status} at t = {result.t_end:.4g} s"


def find_max_period(sc: Scenario, low: float, high: float) -> dict:
    """Bisects in log-space between ``low`` (must be stable) and ``high`` (must be unstable)."""
    if not (0 < low < high) or not math.isfinite(high):
        raise InputError(f"period bounds must satisfy 0 < low < high, got {low!r}, {high!r}")
    probes = []
    ok_high, why = stable(sc, high)
    probes.append({"period": high, "stable": ok_high, "outcome": why})
    if ok_high:
        return _result(sc, high, None, probes, note="stable at the upper bound")
    ok_low, why = stable(sc, low)
    probes.append({"period": low, "stable": ok_low, "outcome": why})
    if not ok_low:
        return _result(sc, None, low, probes, note="unstable at the lower bound")
    while high / low > RESOLUTION:
        mid = math.sqrt(low * high)
        ok, why = stable(sc, mid)
        probes.append({"period": mid, "stable": ok, "outcome": why})
        if ok:
            low = mid
        else:
            high = mid
    return _result(sc, low, high, probes)


def _result(sc, stable_h, unstable_h, probes, note=""):
    return {"scenario": sc.name, "max_stable_period": stable_h, "min_unstable_period": unstable_h,
            "integrator": sc.integrator, "duration": sc.duration, "probes": len(probes),
            "history": probes, "note": note}
