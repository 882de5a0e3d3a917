"""Performance bands: the paper's finite-time prescribed performance function and the funnel.

Finite-time prescribed performance function, paper eq. (5), with ρ0 = ρ(0) − ρ_T,
κ ∈ (0, 1) and λ = ρ0^κ / (κ T_f):

    ρ(t) = (ρ0^κ − κ λ t)^(1/κ) + ρ_T = ρ0 (1 − t/T_f)^(1/κ) + ρ_T   for t < T_f
    ρ(t) = ρ_T                                                         for t ≥ T_f

(the second form is the same function, evaluated without a fractional power of a number
that rounding could make negative). The constraint is |x1_i(t)| < ρ(t) for every output.

Exponential funnel of the funnel-control literature (Berger et al.), with ψ0 = ψ(0):

    ψ(t) = (ψ0 − ψ∞) e^(−a t) + ψ∞,    funnel function φ = 1/ψ.

Note the two conventions: the paper's ρ0 is ρ(0) − ρ_T, the funnel's ψ0 is ψ(0).
"""

from __future__ import annotations

import dataclasses
import math

from numba import njit

from controllers.base import check_range, positive


@dataclasses.dataclass(frozen=True, kw_only=True)
class Performance:
    """Prescribed performance ρ(t), paper eq. (5). Defaults: the paper's Parts 1–2."""

    rho0: float = 1.0
    """ρ(0) − ρ_T [output unit], > 0."""
    rho_T: float = 0.01
    """Steady-state bound ρ_T [output unit], > 0."""
    kappa: float = 0.5
    """Exponent κ ∈ (0, 1) (a ratio of an odd to an even integer in the paper)."""
    Tf: float = 1.0
    """Convergence time T_f [s], > 0."""

    def __post_init__(self):
        positive("rho0", self.rho0)
        positive("rho_T", self.rho_T)
        check_range("kappa", self.kappa, 0.0, 1.0)
        positive("Tf", self.Tf)

    def rho(self, t):
        """ρ(t) for a scalar t [s]."""
        return rho(self.rho0, self.rho_T, self.kappa, self.Tf, t)[0]


@njit(cache=True, error_model="numpy")
def rho(rho0, rho_T, kappa, Tf, t):
    """(ρ(t), ρ̇(t)) of paper eq. (5)."""
    if t >= Tf:
        return rho_T, 0.0
    r = 1.0 - t / Tf
    p = 1.0 / kappa
    rp = r**p  # one power per call: r^(p−1) = r^p / r (r > 0 here)
    return rho0 * rp + rho_T, -rho0 * p * (rp / r) / Tf


@dataclasses.dataclass(frozen=True, kw_only=True)
class Funnel:
    """Exponential funnel ψ(t) = (ψ0 − ψ∞) e^(−a t) + ψ∞."""

    psi0: float = 3.0
    """ψ(0) [output unit]; must exceed the initial error (and its derivative, see each law)."""
    psi_inf: float = 0.05
    """Asymptotic width ψ∞ [output unit], in (0, ψ0]."""
    decay: float = 2.0
    """Decay rate a [1/s], > 0."""

    def __post_init__(self):
        positive("psi0", self.psi0)
        check_range("psi_inf", self.psi_inf, 0.0, self.psi0, high_open=False)
        positive("decay", self.decay)


@njit(cache=True, error_model="numpy")
def psi(psi0, psi_inf, decay, t):
    """(ψ(t), ψ̇(t)) of the exponential funnel."""
    e = math.exp(-decay * t)
    return (psi0 - psi_inf) * e + psi_inf, -decay * (psi0 - psi_inf) * e
