"""Performance bands: the paper's finite-time prescribed performance function and the funnel.

Finite-time prescribed performance function, paper eq. (5), with ρ0 = ρ(0) − ρ_T,
κ ∈ (0, 1) and λ = ρ0^κ / (κ T_f):

    ρ(t) = (ρ0^κ − κ λ t)^(1/κ) + ρ_T = ρ0 (1 − t/T_f)^(1/κ) + ρ_T   for t < T_f
    ρ(t) = ρ_T                                                         for t ≥ T_f

(the second form is the same function, evaluated without a fractional power of a number
that rounding could make negative). The constraint is |x1_i(t)| < ρ(t) for every output.

Exponential funnel of the funnel-control literature (Berger et al.), with ψ0 = ψ(0):

    ψ(t) = (ψ0 − ψ∞) e^(−a t) + ψ∞,    funnel function φ = 1/ψ.

Note the two conventions: the paper's ρ0 is ρ(0) − ρ_T, the funnel's ψ0 is ψ(0). Their
parameters are validated where the laws carry them: ``controllers/band.py`` (ρ) and
``controllers/funnel.py`` (ψ).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def rho(rho0, rho_T, kappa, Tf, t):
    """(ρ(t), ρ̇(t)) of paper eq. (5)."""
    if t >= Tf:
        return rho_T, 0.0
    r = 1.0 - t / Tf
    p = 1.0 / kappa
    rp = r**p  # one power per call: r^(p−1) = r^p / r (r > 0 here)
    return rho0 * rp + rho_T, -rho0 * p * (rp / r) / Tf


@njit(cache=True, error_model="numpy")
def psi(psi0, psi_inf, decay, t):
    """(ψ(t), ψ̇(t)) of the exponential funnel."""
    e = math.exp(-decay * t)
    return (psi0 - psi_inf) * e + psi_inf, -decay * (psi0 - psi_inf) * e
