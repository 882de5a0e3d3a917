"""Funnel control of Hackl, Hopfe, Ilchmann, Mueller & Trenn (SIAM J. Control Optim. 2013).

PD-like funnel controller for relative degree 2, with φ0 = 1/ψ(t) on the error and
φ1 = 1/(s ψ(t)) on its derivative (s = ``psi1_scale``; the equations note uses s = 1):

    k0 = 1 / (1 − φ0 ‖e‖),    k1 = 1 / (1 − φ1 ‖ė‖),    u = −k0² e − k1 ė.

Feasible iff φ0(0)‖e(0)‖ < 1 and φ1(0)‖ė(0)‖ < 1. The derivative funnel must leave room
for the error dynamics: with s = 1 on the arm's funnel (ψ∞ = 0.05) the law reaches its
boundary within a second (measured; see the arm scenario).
"""

from __future__ import annotations

import dataclasses
import math

from numba import njit

from el_harness.controllers import funnel
from el_harness.controllers.funnel import FunnelParams, alpha_gain, norm2

NAME = "funnel-hackl2013"
state_size, initial_state, state_names = funnel.state_size, funnel.initial_state, funnel.state_names
time_params, time_terms = funnel.time_params, funnel.time_terms


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params(FunnelParams):
    psi1_scale: float = 1.0
    """Width of the derivative funnel relative to ψ(t) [1/s], > 0."""

    def __post_init__(self):
        super().__post_init__()
        from el_harness.controllers.base import positive

        positive("psi1_scale", self.psi1_scale)

    def as_array(self, ny: int):
        import numpy as np

        return np.append(super().as_array(ny), self.psi1_scale)


def signals(ny: int) -> dict[str, int]:
    return {"k0": 1, "k1": 1, "psi": 1, "band": 1}


@njit(cache=True, inline="always", error_model="numpy")
def kernel(par, tt, x, ref, nom, z, out):
    """One evaluation, given ``tt = time_terms(par, ny, t)`` (``controllers/contract.py``)."""
    y, ydot, yd, yd1, yd2 = x.y, x.ydot, ref.yd, ref.yd1, ref.yd2
    f, binv, u, zdot, sg = nom.f, nom.binv, out.u, out.zdot, out.sg
    ny = y.shape[0]
    ps, phi = tt[0], tt[2]
    sg[3] = tt[1]
    sg[2] = ps
    e = y - yd
    edot = ydot - yd1
    k0, m0 = alpha_gain(phi * math.sqrt(norm2(e)))
    if m0 <= 0.0:
        return m0
    k1, m1 = alpha_gain(phi / par[7] * math.sqrt(norm2(edot)))
    if m1 <= 0.0:
        return m1
    sg[0], sg[1] = k0, k1
    for a in range(u.shape[0]):
        u[a] = -k0 * k0 * e[a] - k1 * edot[a]
    return min(m0, m1)
