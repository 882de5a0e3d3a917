"""Computed-torque PD baseline: exact feedback linearisation with the nominal model.

    τ = ÿ_d − K_d ė − K_p e,    u = B⁻¹ (τ − f)

so that with a perfect model ë + K_d ė + K_p e = 0 (fully actuated: u = M(τ − f) =
M τ + C q̇ + G − passive; SISO car: u = (τ − f) / b). Defaults K_p = 100 [1/s²],
K_d = 20 [1/s] (critically damped, ω = 10 rad/s). Never singular: the margin is 1.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from el_harness.controllers.band import BandParams
from el_harness.controllers.base import no_initial_state, no_state_names, no_state_size, per_output, positive
from el_harness.controllers.performance import rho

NAME = "computed-torque"


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params(BandParams):
    kp: float | tuple = 100.0
    """Proportional gain K_p [1/s²], > 0."""
    kd: float | tuple = 20.0
    """Derivative gain K_d [1/s], > 0."""

    def __post_init__(self):
        positive("kp", self.kp, per_output=True)
        positive("kd", self.kd, per_output=True)
        self._check_band()

    def as_array(self, ny: int) -> np.ndarray:
        return np.concatenate([per_output(self.kp, ny, "kp"), per_output(self.kd, ny, "kd"),
                               np.array(self.band_array(), dtype=float)])


# No internal state.
state_size, initial_state, state_names = no_state_size, no_initial_state, no_state_names


def signals(ny: int) -> dict[str, int]:
    return {"tau": ny, "band": 1}


def time_params(ny: int) -> tuple[int, int]:
    """The slice of ``Params.as_array`` that ``time_terms`` reads (ρ0, ρ_T, κ, T_f)."""
    return 2 * ny, 2 * ny + 4


@njit(cache=True, inline="always", error_model="numpy")
def time_terms(par, ny, t):
    """What the kernel needs of t alone: (ρ(t), unused, unused)."""
    r, _ = rho(par[2 * ny], par[2 * ny + 1], par[2 * ny + 2], par[2 * ny + 3], t)
    return r, 0.0, 0.0


@njit(cache=True, inline="always", error_model="numpy")
def kernel(par, tt, x, ref, nom, z, out):
    """One evaluation, given ``tt = time_terms(par, ny, t)`` (``controllers/contract.py``)."""
    y, ydot, yd, yd1, yd2 = x.y, x.ydot, ref.yd, ref.yd1, ref.yd2
    f, binv, u, zdot, sg = nom.f, nom.binv, out.u, out.zdot, out.sg
    ny = y.shape[0]
    sg[ny] = tt[0]
    v = np.empty(ny)
    for i in range(ny):
        tau = yd2[i] - par[ny + i] * (ydot[i] - yd1[i]) - par[i] * (y[i] - yd[i])
        sg[i] = tau
        v[i] = tau - f[i]
    for a in range(u.shape[0]):
        acc = 0.0
        for i in range(ny):
            acc += binv[a, i] * v[i]
        u[a] = acc
    return 1.0
