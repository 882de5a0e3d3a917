"""The largest stable control period of the engine backend, found by log-space bisection.

"Stable at period h" (equations note, section 5): the whole scenario horizon completes
with engine timestep = control period = h (the scenario's integrator), controller states
advanced by forward Euler over each period, and no divergence or boundary event. Because the
paper's loop stiffens as ξ(t) grows, the limit depends on the horizon; it is measured, not
assumed. Bisection stops when high/low ≤ 1.1 (the period is known to within 10 %).

A probe runs the engine's whole-step horizon (``Scenario.physics_steps`` at timestep h); one
with less than one period in the horizon would run no step at all, so it is an InputError
before any probe (the upper bound is the longest), and a probe that ran no step never counts
as stable.
"""

from __future__ import annotations

import dataclasses
import math

from el_harness.sim import runner
from el_harness.errors import InputError
from el_harness.status import Status
from el_harness.sim.scenario import Scenario, whole_steps

RESOLUTION = 1.1
DEFAULT_BOUNDS = (1e-7, 1e-2)
"""(low, high) [s] of ``harness run --find-max-period`` without ``--period-bounds``."""


def stable(sc: Scenario, h: float) -> tuple[bool, str]:
    """Whether the scenario completes at timestep = control period = h, and how it ended."""
    return _stable(sc, h)


def _stable(sc: Scenario, h: float) -> tuple[bool, str]:
    _check_horizon(sc, h)
    probe = dataclasses.replace(sc, timestep=h, control_period=h, log_enabled=False)
    result = runner.run(probe, "engine")
    ok = result.status == Status.COMPLETED and result.steps >= probe.steps_per_control
    return ok, f"{result.status} at t = {result.t_end:.4g} s"


def _check_horizon(sc: Scenario, h: float) -> None:
    """InputError unless the horizon holds at least one control period h (= the probe's timestep)."""
    if whole_steps(sc.duration, h) < 1:
        raise InputError(f"--find-max-period: the horizon {sc.duration:g} s is shorter than the control period "
                         f"{h:g} s (a probe there would run no step); lengthen --duration or lower the upper "
                         f"--period-bounds")


def find_max_period(sc: Scenario, low: float, high: float, progress=None) -> dict:
    """Bisects in log-space between ``low`` (must be stable) and ``high`` (must be unstable).

    ``progress(fraction, detail)``, if given, after each probe (the fraction of the probes a
    full bisection takes)."""
    if not (0 < low < high) or not math.isfinite(high):
        raise InputError(f"period bounds must satisfy 0 < low < high, got {low!r}, {high!r}")
    _check_horizon(sc, high)  # the longest period any probe uses
    expected = 2 + max(0, math.ceil(math.log2(math.log(high / low) / math.log(RESOLUTION))))
    probes = []

    def stable(sc_, h):
        out = _stable(sc_, h)
        if progress:
            progress(min(1.0, (len(probes) + 1) / expected), f"probe {len(probes) + 1} of ~{expected}: "
                                                              f"{h:.3g} s {'stable' if out[0] else 'unstable'}")
        return out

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
