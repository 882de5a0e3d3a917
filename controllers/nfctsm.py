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

from el_harness.controllers.band import BandParams
from el_harness.controllers.base import check_range, per_output, positive
from el_harness.controllers.performance import rho

NAME = "nfctsm"
VARIANTS = ("corrected", "as_printed")
START_INSIDE_BAND = True  # the transformed error (eq. 6) is defined only for |e| < rho
BOUNDARY_EVENT = "constraint_boundary"  # its boundary is the prescribed band itself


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
            positive(name, getattr(self, name), per_output=True)
        check_range("gamma1", self.gamma1, 0.5, 1.0)
        check_range("gamma2", self.gamma2, 0.0, 1.0)
        for name in ("p1", "p2", "epsilon"):
            positive(name, getattr(self, name))
        self._check_band()
        if self.variant not in VARIANTS:
            from el_harness.errors import InvalidParameter

            raise InvalidParameter(f"variant must be one of {VARIANTS}, got {self.variant!r}")

    def as_array(self, ny: int) -> np.ndarray:
        """[k1, k2, k3, k4 (ny each), γ1, γ2, p1, p2, ε, ρ0, ρ_T, κ, T_f, variant code,
        k2^(−1/γ1), k2^(1/γ1) (ny each)] — the k2 powers precomputed for the kernel."""
        gains = [per_output(getattr(self, k), ny, k) for k in ("k1", "k2", "k3", "k4")]
        rest = [self.gamma1, self.gamma2, self.p1, self.p2, self.epsilon, *self.band_array(),
                float(VARIANTS.index(self.variant))]
        k2 = gains[1]
        return np.concatenate([*gains, np.array(rest, dtype=float), k2 ** (-1.0 / self.gamma1),
                               k2 ** (1.0 / self.gamma1)])


def state_size(ny: int) -> int:
    return ny + 1


def initial_state(ny: int) -> np.ndarray:
    """ξ(0) = 0, θ̂(0) = 0."""
    return np.zeros(ny + 1)


def state_names(ny: int) -> dict[str, int]:
    return {"xi": ny, "theta_hat": 1}


def signals(ny: int) -> dict[str, int]:
    return {"S": ny, "Lambda": ny, "Y": ny, "band": 1}


@njit(cache=True, error_model="numpy")
def sig(z, a):
    return math.copysign(abs(z) ** a, z) if z != 0.0 else 0.0


def time_params(ny: int) -> tuple[int, int]:
    """The slice of ``Params.as_array`` that ``time_terms`` reads (ρ0, ρ_T, κ, T_f)."""
    return 4 * ny + 5, 4 * ny + 9


@njit(cache=True, inline="always", error_model="numpy")
def time_terms(par, ny, t):
    """What the kernel needs of t alone: (ρ(t), φ = 1/ρ(t), unused)."""
    b = 4 * ny
    r, _ = rho(par[b + 5], par[b + 6], par[b + 7], par[b + 8], t)
    return r, 1.0 / r, 0.0


@njit(cache=True, inline="always", error_model="numpy")
def kernel(par, tt, x, ref, nom, z, out):
    """One evaluation, given ``tt = time_terms(par, ny, t)`` (``controllers/contract.py``)."""
    y, ydot, yd, yd1, yd2 = x.y, x.ydot, ref.yd, ref.yd1, ref.yd2
    f, binv, u, zdot, sg = nom.f, nom.binv, out.u, out.zdot, out.sg
    ny = y.shape[0]
    b = 4 * ny
    g1, g2, p1, p2, eps = par[b], par[b + 1], par[b + 2], par[b + 3], par[b + 4]
    printed = par[b + 9] == 1.0
    r, phi = tt[0], tt[1]
    margin = 1.0
    for i in range(ny):
        margin = min(margin, 1.0 - phi * abs(y[i] - yd[i]))
    sg[3 * ny] = r
    if margin <= 0.0:
        return margin
    theta = z[ny]
    inv_g1 = 1.0 / g1
    gain_theta = theta / (2.0 * eps * eps)
    norm2 = 0.0
    for a in range(u.shape[0]):
        u[a] = 0.0
    for i in range(ny):
        k1, k3, k4 = par[i], par[2 * ny + i], par[3 * ny + i]
        k2_neg, k2_pos = par[b + 10 + i], par[b + 10 + ny + i]  # k2^(−1/γ1), k2^(1/γ1)
        x1 = y[i] - yd[i]
        x2 = ydot[i] - yd1[i]
        xi = z[i]
        xidot = (phi / (1.0 - phi * abs(x1))) ** 2
        sigma = x2 + (k1 + xi) * x1
        # One power per output: a = |σ|^(1/γ1 − 1); then sig(σ, 1/γ1) = σ a and
        # sig(σ, 2 − 1/γ1) = σ / a (both 0 at σ = 0, where a = 0 for γ1 < 1).
        pw = abs(sigma) ** (inv_g1 - 1.0)
        sig_1 = sigma * pw
        sig_2 = sigma / pw if pw > 0.0 else 0.0
        S = x1 + k2_neg * sig_1
        if printed:
            Lam = inv_g1 * k2_pos * pw
            Y = g1 * k2_neg * sig_2 + k1 * g1 * sigma + f[i] - yd2[i] + (k1 + xi) * x2 + xidot * x1
        else:
            Lam = inv_g1 * k2_neg * pw
            Y = (g1 * k2_pos * sig_2 + g1 * (k1 + xi) * sigma + f[i] - yd2[i] + (k1 + xi) * x2
                 + xidot * x1)
        tau = -Y - k3 * S - k4 * sig(S, g2) - gain_theta * Lam * S
        norm2 += (Lam * S) ** 2
        for a in range(u.shape[0]):
            u[a] += binv[a, i] * tau
        zdot[i] = xidot
        sg[i] = S
        sg[ny + i] = Lam
        sg[2 * ny + i] = Y
    zdot[ny] = p1 * (norm2 / (2.0 * eps * eps) - p2 * theta)
    return margin
