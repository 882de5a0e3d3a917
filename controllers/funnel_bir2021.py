"""Funnel control of Berger, Ilchmann & Ryan (MCSS 2021), relative degree 2.

With one funnel function φ = 1/ψ(t) and α(s) = 1/(1 − s):

    w1 = φ e,    w2 = φ ė + α(‖w1‖²) w1,    u = −α(‖w2‖²) w2.

Feasible iff ‖w1(0)‖ < 1 and ‖w2(0)‖ < 1. One of the candidates for the paper's
"Berger [47], controller (20)" (an assumption: the reference list is missing).
"""

from __future__ import annotations

import dataclasses

from numba import njit

from el_harness.controllers import funnel
from el_harness.controllers.funnel import FunnelParams, alpha_gain, norm2

NAME = "funnel-bir2021"
state_size, initial_state, state_names = funnel.state_size, funnel.initial_state, funnel.state_names
time_params, time_terms = funnel.time_params, funnel.time_terms


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params(FunnelParams):
    pass


def signals(ny: int) -> dict[str, int]:
    return {"w2": ny, "alpha1": 1, "alpha2": 1, "psi": 1, "band": 1}


@njit(cache=True, inline="always", error_model="numpy")
def kernel(par, tt, x, ref, nom, z, out):
    """One evaluation, given ``tt = time_terms(par, ny, t)`` (``controllers/contract.py``)."""
    y, ydot, yd, yd1, yd2 = x.y, x.ydot, ref.yd, ref.yd1, ref.yd2
    f, binv, u, zdot, sg = nom.f, nom.binv, out.u, out.zdot, out.sg
    ny = y.shape[0]
    ps, phi = tt[0], tt[2]
    sg[ny + 3] = tt[1]
    sg[ny + 2] = ps
    w1 = phi * (y - yd)
    a1, m1 = alpha_gain(norm2(w1))
    if m1 <= 0.0:
        return m1
    w2 = phi * (ydot - yd1) + a1 * w1
    a2, m2 = alpha_gain(norm2(w2))
    if m2 <= 0.0:
        return m2
    for i in range(ny):
        sg[i] = w2[i]
    sg[ny], sg[ny + 1] = a1, a2
    for a in range(u.shape[0]):
        u[a] = -a2 * w2[a]
    return min(m1, m2)
