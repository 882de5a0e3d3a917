"""The paper's adaptive nonsingular fast constrained terminal sliding-mode law (NFCTSM).

Xuan-Mung & Golestani (2022), eqs. (6), (12), (13), in the corrected form of the equations
note (section 3). Per output i, with x1 = y − y_d, x2 = ẏ − ẏ_d, φ = 1/ρ(t) (eq. 5) and
sig(z, a) = |z|^a sign z:

    ξ̇_i = (φ / (1 − φ |x1_i|))²,                        ξ_i(0) = 0
    σ_i  = x2_i + (k1_i + ξ_i) x1_i
    S_i  = x1_i + k2_i^(−1/γ1) sig(σ_i, 1/γ1)                               (6)
    Λ_i  = (1/γ1) k2_i^(−1/γ1) |σ_i|^(1/γ1 − 1)
    Y_i  = γ1 k2_i^(1/γ1) sig(σ_i, 2 − 1/γ1) + γ1 (k1_i + ξ_i) σ_i
           + f_i − ÿ_d,i + (k1_i + ξ_i) x2_i + ξ̇_i x1_i                     (corrected)
    τ    = −Y − K3 S − K4 sig(S, γ2) − θ̂/(2ε²) Λ S                          (12)
    θ̂̇   = p1 ( ‖Λ S‖² / (2ε²) − p2 θ̂ ),          θ̂(0) = 0                 (13)
    u    = B⁻¹ τ    (fully actuated: u = M τ; SISO car: u = τ / b)

so that Ṡ = Λ(Y + τ + τ_d) − (K1 + ξ) S holds exactly. ``variant="as_printed"`` uses the
printed eq. (11) forms instead: Y without the γ1 ξ_i σ_i term (its first term with
k2^(−1/γ1)) and Λ with k2^(+1/γ1) (the swapped exponents; identical when K2 = I), for which
Ṡ = Λ(Y + τ + τ_d) − K1 S − ξ x1: the printed identity (11) fails by −ξ x1.

φ|x1_i| ≥ 1 is both a constraint violation and a singularity of ξ̇: the kernel returns the
margin min_i (1 − φ |x1_i|) and the run stops with status ``boundary`` when it reaches 0.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from controllers.band import BandParams
from controllers.base import check_range, per_output, positive
from controllers.performance import rho

LAW_ID = 0
NAME = "nfctsm"
VARIANTS = ("corrected", "as_printed")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params(BandParams):
    """NFCTSM gains; defaults are the paper's (Parts 1 and 2). Gains: scalar or per output."""

    k1: float | tuple = 2.0
    """Sliding-surface gain K1 [1/s], > 0."""
    k2: float | tuple = 1.0
    """Terminal gain K2, > 0."""
    k3: float | tuple = 1.0
    """Reaching-law gain K3 [1/s], > 0."""
    k4: float | tuple = 5.0
    """Reaching-law gain K4, > 0."""
    gamma1: float = 0.9
    """Surface exponent γ1 ∈ (1/2, 1) (Y nonsingular)."""
    gamma2: float = 0.6
    """Reaching exponent γ2 ∈ (0, 1)."""
    p1: float = 0.1
    """Adaptation rate p1, > 0."""
    p2: float = 0.1
    """Leakage p2, > 0."""
    epsilon: float = 0.002
    """Smoothing constant ε, > 0 (small ε: accurate and stiff)."""
    variant: str = "corrected"
    """``corrected`` (default) or ``as_printed`` (the paper's printed Y and Λ)."""

    def __post_init__(self):
        for name in ("k1", "k2", "k3", "k4"):
            positive(name, getattr(self, name))
        check_range("gamma1", self.gamma1, 0.5, 1.0)
        check_range("gamma2", self.gamma2, 0.0, 1.0)
        for name in ("p1", "p2", "epsilon"):
            positive(name, getattr(self, name))
        self._check_band()
        if self.variant not in VARIANTS:
            from harness.errors import InvalidParameter

            raise InvalidParameter(f"variant must be one of {VARIANTS}, got {self.variant!r}")

    def as_array(self, ny: int) -> np.ndarray:
        gains = [per_output(getattr(self, k), ny, k) for k in ("k1", "k2", "k3", "k4")]
        rest = [self.gamma1, self.gamma2, self.p1, self.p2, self.epsilon, *self.band_array(),
                float(VARIANTS.index(self.variant))]
        return np.concatenate([*gains, np.array(rest, dtype=float)])


def state_size(ny: int) -> int:
    return ny + 1


def initial_state(ny: int) -> np.ndarray:
    """ξ(0) = 0, θ̂(0) = 0."""
    return np.zeros(ny + 1)


def state_names(ny: int) -> dict[str, int]:
    return {"xi": ny, "theta_hat": 1}


def signals(ny: int) -> dict[str, int]:
    return {"S": ny, "Lambda": ny, "Y": ny, "band": 1}


@njit(cache=True)
def sig(z, a):
    return math.copysign(abs(z) ** a, z) if z != 0.0 else 0.0


@njit(cache=True)
def kernel(par, t, y, ydot, yd, yd1, yd2, f, binv, z, u, zdot, sg):
    ny = y.shape[0]
    g1, g2, p1, p2, eps = par[4 * ny], par[4 * ny + 1], par[4 * ny + 2], par[4 * ny + 3], par[4 * ny + 4]
    rho0, rho_T, kappa, Tf = par[4 * ny + 5], par[4 * ny + 6], par[4 * ny + 7], par[4 * ny + 8]
    printed = par[4 * ny + 9] == 1.0
    r, _ = rho(rho0, rho_T, kappa, Tf, t)
    phi = 1.0 / r
    margin = 1.0
    for i in range(ny):
        margin = min(margin, 1.0 - phi * abs(y[i] - yd[i]))
    sg[3 * ny] = r
    if margin <= 0.0:
        return margin
    theta = z[ny]
    tau = np.empty(ny)
    norm2 = 0.0
    for i in range(ny):
        k1, k2, k3, k4 = par[i], par[ny + i], par[2 * ny + i], par[3 * ny + i]
        x1 = y[i] - yd[i]
        x2 = ydot[i] - yd1[i]
        xi = z[i]
        xidot = (phi / (1.0 - phi * abs(x1))) ** 2
        sigma = x2 + (k1 + xi) * x1
        S = x1 + k2 ** (-1.0 / g1) * sig(sigma, 1.0 / g1)
        if printed:
            Lam = (1.0 / g1) * k2 ** (1.0 / g1) * abs(sigma) ** (1.0 / g1 - 1.0)
            Y = (g1 * k2 ** (-1.0 / g1) * sig(sigma, 2.0 - 1.0 / g1) + k1 * g1 * sigma
                 + f[i] - yd2[i] + (k1 + xi) * x2 + xidot * x1)
        else:
            Lam = (1.0 / g1) * k2 ** (-1.0 / g1) * abs(sigma) ** (1.0 / g1 - 1.0)
            Y = (g1 * k2 ** (1.0 / g1) * sig(sigma, 2.0 - 1.0 / g1) + g1 * (k1 + xi) * sigma
                 + f[i] - yd2[i] + (k1 + xi) * x2 + xidot * x1)
        tau[i] = -Y - k3 * S - k4 * sig(S, g2) - theta / (2.0 * eps * eps) * Lam * S
        norm2 += (Lam * S) ** 2
        zdot[i] = xidot
        sg[i] = S
        sg[ny + i] = Lam
        sg[2 * ny + i] = Y
    zdot[ny] = p1 * (norm2 / (2.0 * eps * eps) - p2 * theta)
    for a in range(u.shape[0]):
        acc = 0.0
        for i in range(ny):
            acc += binv[a, i] * tau[i]
        u[a] = acc
    return margin
