"""PD control with gravity compensation, an example plug-in law (docs/extending.md) meeting
``el_harness.controllers.contract``:

    τ = G(q) − K_p (q − q_d) − K_d (q̇ − q̇_d),    u = Bᵀ τ,

for a fully actuated plant whose output is its configuration (y = q). It reads the nominal
model's G (``USES_DYNAMICS``), which a law built on the output map (f, B⁻¹) alone cannot
express. Never singular: the margin is 1. It prescribes no performance band (no ``band``
signal), so its runs report no band metrics.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from el_harness.controllers.base import no_initial_state, no_state_names, no_state_size, per_output, positive

NAME = "pd-gravity"
USES_DYNAMICS = True


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params:
    kp: float | tuple = 30.0
    """Proportional gain K_p [N m/rad], > 0."""
    kd: float | tuple = 5.0
    """Derivative gain K_d [N m s/rad], > 0."""

    def __post_init__(self):
        positive("kp", self.kp, per_output=True)
        positive("kd", self.kd, per_output=True)

    def as_array(self, ny: int) -> np.ndarray:
        return np.concatenate([per_output(self.kp, ny, "kp"), per_output(self.kd, ny, "kd")])


state_size, initial_state, state_names = no_state_size, no_initial_state, no_state_names


def signals(ny: int) -> dict[str, int]:
    return {"tau": ny}


def time_params(ny: int) -> tuple[int, int]:
    return 2 * ny, 2 * ny  # nothing of t alone


@njit(cache=True, error_model="numpy")
def time_terms(par, ny, t):
    return 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def kernel(par, tt, x, ref, nom, z, out):
    ny = x.y.shape[0]
    for i in range(ny):
        tau = nom.g[i] - par[i] * (x.y[i] - ref.yd[i]) - par[ny + i] * (x.ydot[i] - ref.yd1[i])
        out.sg[i] = tau
    for a in range(out.u.shape[0]):
        acc = 0.0
        for j in range(ny):
            acc += nom.B[j, a] * out.sg[j]
        out.u[a] = acc
    return 1.0
