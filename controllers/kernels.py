"""Compiled dispatch over the registered laws: one entry point for every backend.

``law_step(law_id, ...)`` calls the law's kernel; numba compiles the whole if-chain once,
so the engine loop, the ODE right-hand side and batched runs share one compiled law.
"""

from __future__ import annotations

from numba import njit

from controllers import computed_torque, funnel_bir2021, funnel_blr2018, funnel_hackl2013, nfctsm


@njit(cache=True, inline="always", error_model="numpy")
def law_step(law_id, par, t, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg):
    if law_id == 0:
        return nfctsm.kernel(par, t, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    if law_id == 1:
        return funnel_blr2018.kernel(par, t, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    if law_id == 2:
        return funnel_bir2021.kernel(par, t, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    if law_id == 3:
        return funnel_hackl2013.kernel(par, t, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    return computed_torque.kernel(par, t, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
