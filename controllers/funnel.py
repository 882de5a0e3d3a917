"""What the three funnel laws share: the funnel ψ(t) parameters and the gain α(s) = 1/(1 − s).

All three are model-free (they use only e = y − y_d and ė) and written for systems of
relative degree 2, ÿ = f + B u with B positive definite (equations note, section 4). The
funnel function is φ(t) = 1/ψ(t) with the exponential funnel of
``controllers.performance.psi``. A gain denominator reaching 0 means the error reached the
funnel boundary: the kernel returns that margin and the run stops with ``boundary``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from el_harness.controllers.band import BandParams
from el_harness.controllers.base import no_initial_state, no_state_names, no_state_size, positive
from el_harness.controllers.performance import psi, rho


@dataclasses.dataclass(frozen=True, kw_only=True)
class FunnelParams(BandParams):
    """Funnel ψ(t) = (ψ0 − ψ∞) e^(−a t) + ψ∞; defaults are the arm's (equations note, §3)."""

    psi0: float = 3.0
    """ψ(0) [output unit], > ψ∞; must exceed the initial error measure of the law."""
    psi_inf: float = 0.05
    """Asymptotic funnel width ψ∞ [output unit], > 0."""
    decay: float = 2.0
    """Funnel decay rate a [1/s], > 0."""

    def __post_init__(self):
        positive("psi0", self.psi0)
        positive("psi_inf", self.psi_inf)
        if not self.psi_inf <= self.psi0:
            from el_harness.errors import InvalidParameter

            raise InvalidParameter(f"psi_inf must not exceed psi0 (psi_inf = {self.psi_inf!r}, psi0 = {self.psi0!r})")
        positive("decay", self.decay)
        self._check_band()

    def as_array(self, ny: int) -> np.ndarray:
        return np.array([self.psi0, self.psi_inf, self.decay, *self.band_array()], dtype=float)


# A funnel law has no internal state.
state_size, initial_state, state_names = no_state_size, no_initial_state, no_state_names


def time_params(ny: int) -> tuple[int, int]:
    """The slice of ``Params.as_array`` that ``time_terms`` reads (ψ0, ψ∞, a, ρ0, ρ_T, κ, T_f)."""
    return 0, 7


@njit(cache=True, inline="always", error_model="numpy")
def time_terms(par, ny, t):
    """What the kernel needs of t alone: (ψ(t), ρ(t), φ = 1/ψ(t))."""
    ps, _ = psi(par[0], par[1], par[2], t)
    r, _ = rho(par[3], par[4], par[5], par[6], t)
    return ps, r, 1.0 / ps


@njit(cache=True, error_model="numpy")
def alpha_gain(s):
    """α(s) = 1/(1 − s) and the margin 1 − s (gain singular at s = 1)."""
    m = 1.0 - s
    return (1.0 / m if m > 0.0 else np.inf), m


@njit(cache=True, error_model="numpy")
def norm2(v):
    acc = 0.0
    for x in v:
        acc += x * x
    return acc
