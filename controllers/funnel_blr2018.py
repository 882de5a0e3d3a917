"""Funnel control of Berger, Lê & Reis (Automatica 2018), relative degree 2.

With funnel functions φ0 = φ1 = φ = 1/ψ(t) (one funnel for both; equations note, §4):

    k0 = 1 / (1 − φ² ‖e‖²),    e1 = ė + k0 e,
    k1 = 1 / (1 − φ² ‖e1‖²),   u  = −k1 e1.

Feasible iff φ(0)‖e(0)‖ < 1 and φ(0)‖e1(0)‖ < 1. One of the candidates for the paper's
"Berger [47], controller (5)" (the paper's reference list is missing: an assumption).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from el_harness.controllers import funnel
from el_harness.controllers.funnel import FunnelParams, alpha_gain, norm2

NAME = "funnel-blr2018"
state_size, initial_state, state_names = funnel.state_size, funnel.initial_state, funnel.state_names
time_params, time_terms = funnel.time_params, funnel.time_terms


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params(FunnelParams):
    pass


def signals(ny: int) -> dict[str, int]:
    return {"e1": ny, "k0": 1, "k1": 1, "psi": 1, "band": 1}


@njit(cache=True, inline="always", error_model="numpy")
def kernel(par, tt, x, ref, nom, z, out):
    """One evaluation, given ``tt = time_terms(par, ny, t)`` (``controllers/contract.py``)."""
    y, ydot, yd, yd1, yd2 = x.y, x.ydot, ref.yd, ref.yd1, ref.yd2
    f, binv, u, zdot, sg = nom.f, nom.binv, out.u, out.zdot, out.sg
    ny = y.shape[0]
    ps, phi = tt[0], tt[2]
    sg[ny + 3] = tt[1]
    sg[ny + 2] = ps
    e = y - yd
    edot = ydot - yd1
    k0, m0 = alpha_gain(phi * phi * norm2(e))
    if m0 <= 0.0:
        return m0
    e1 = edot + k0 * e
    k1, m1 = alpha_gain(phi * phi * norm2(e1))
    if m1 <= 0.0:
        return m1
    for i in range(ny):
        sg[i] = e1[i]
    sg[ny], sg[ny + 1] = k0, k1
    for a in range(u.shape[0]):
        u[a] = -k1 * e1[a]
    return min(m0, m1)
