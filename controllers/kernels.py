"""Compiled dispatch over the registered laws: one entry point for every backend.

A law's evaluation is split in two: ``law_time(law_id, ...)`` (the terms that depend on t
alone, such as ρ(t) and ψ(t), a 3-tuple) and ``law_given_time(law_id, ...)`` (the rest, the
law's kernel). numba compiles each if-chain once, so the engine loop, the ODE right-hand side
(both through ``closedloop.controller_eval``, which calls the two in a row) and batched runs
share one compiled law; the batch pass evaluates ``law_time`` once per batch step for the
simulations whose ``time_params`` entries are the same bits, which gives the same values as
each evaluating its own.

A dispatch never falls through: an id without a branch raises (once the last branch ran
computed torque for any unknown id: a registration mistake became another law's physics).
``tests/test_dispatch.py`` walks every registered law through both entry points.
"""

from __future__ import annotations

from numba import njit

from el_harness.controllers import computed_torque, funnel_bir2021, funnel_blr2018, funnel_hackl2013, nfctsm


@njit(cache=True, inline="always", error_model="numpy")
def law_time(law_id, par, ny, t):
    """(a, b, c): what law ``law_id``'s kernel needs of t alone (the law's ``time_terms``)."""
    if law_id == 0:
        return nfctsm.time_terms(par, ny, t)
    if law_id == 1:
        return funnel_blr2018.time_terms(par, ny, t)
    if law_id == 2:
        return funnel_bir2021.time_terms(par, ny, t)
    if law_id == 3:
        return funnel_hackl2013.time_terms(par, ny, t)
    if law_id == 4:
        return computed_torque.time_terms(par, ny, t)
    raise ValueError("law_time: no compiled law has this LAW_ID")


@njit(cache=True, inline="always", error_model="numpy")
def law_given_time(law_id, par, tt, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg):
    if law_id == 0:
        return nfctsm.kernel(par, tt, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    if law_id == 1:
        return funnel_blr2018.kernel(par, tt, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    if law_id == 2:
        return funnel_bir2021.kernel(par, tt, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    if law_id == 3:
        return funnel_hackl2013.kernel(par, tt, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    if law_id == 4:
        return computed_torque.kernel(par, tt, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg)
    raise ValueError("law_given_time: no compiled law has this LAW_ID")
