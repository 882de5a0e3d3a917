"""``examples/pd_gravity.py``'s law, PD control with gravity compensation, written in pure
Python (numpy) and declared ``PYTHON = True`` (docs/extending.md, "Prototyping a law in pure
Python"): nothing of it is compiled, an edit runs at once, and each call costs what the guide
states. The arithmetic is the compiled law's, element by element.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from el_harness.controllers.base import no_initial_state, no_state_names, no_state_size, per_output, positive

NAME = "pd-gravity-python"
USES_DYNAMICS = True
PYTHON = True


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
    return {"tau": ny}  # no performance band, as the compiled law


def time_params(ny: int) -> tuple[int, int]:
    return 2 * ny, 2 * ny  # nothing of t alone


def time_terms(par, ny, t):
    return 0.0, 0.0, 0.0


def kernel(par, tt, x, ref, nom, z, out):
    ny = x.y.shape[0]
    tau = nom.g[:ny] - par[:ny] * (x.y - ref.yd) - par[ny:2 * ny] * (x.ydot - ref.yd1)
    out.sg[:ny] = tau
    out.u[:] = nom.B[:ny].T @ tau
    return 1.0
