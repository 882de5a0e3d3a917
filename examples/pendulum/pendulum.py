"""Single pendulum, an example plug-in plant (docs/extending.md): the MJCF ``pendulum.xml`` and
its analytic twin, meeting ``el_harness.models.contract``.

    M(q) = m l² + I,   C(q, q̇) = 0,   G(q) = m g l cos q,   passive = −b q̇,

the angle q measured from the horizontal, y = q, so ÿ = f + M⁻¹ u with f = M⁻¹ (−b q̇ − G).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from el_harness.errors import ModelError
from el_harness.models import base

NAME = "pendulum"
XML_PATH = Path(__file__).resolve().parent / "pendulum.xml"
JOINTS = (("q", mujoco.mjtJoint.mjJNT_HINGE),)
ACTUATED = ("q",)
NV = 1
QPOS0 = (0.0,)
QVEL0 = (0.0,)
REFERENCE = {"kind": "sinusoid", "amplitude": [0.5], "omega": [1.0], "phase": [0.0], "offset": [0.0]}
# harness validate: the parameter each engine comparison's negative control perturbs
NEGATIVE_CONTROL_PARAM = {"mass_matrix": "m", "bias": "g", "passive": "b", "inverse_dynamics": "m"}
C_CONTROL_DESCRIPTION = "C = m l² q̇ (one degree of freedom: the Christoffel C is 0)"


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params:
    m: float = 0.8
    """Tip mass [kg]."""
    l: float = 0.5  # noqa: E741 (the symbol of the length)
    """Distance of the centre of mass from the hinge [m]."""
    I: float = 1e-4  # noqa: E741
    """Inertia about the hinge axis through the centre of mass [kg m²]."""
    g: float = 9.81
    """Gravity [m/s²]."""
    b: float = 0.05
    """Hinge damping [N m s/rad]."""

    def as_array(self) -> np.ndarray:
        return np.array([self.m, self.l, self.I, self.g, self.b])


@njit(cache=True, error_model="numpy")
def dynamics_kernel(par, q, qvel, M, c, g, p):
    m, l, inertia, grav, b = par[0], par[1], par[2], par[3], par[4]
    M[0, 0] = m * l * l + inertia
    c[0] = 0.0
    g[0] = m * grav * l * math.cos(q[0])
    p[0] = -b * qvel[0]


@njit(cache=True, error_model="numpy")
def output_kernel(par, q, qvel, y, ydot, f, binv):
    m, l, inertia, grav, b = par[0], par[1], par[2], par[3], par[4]
    mass = m * l * l + inertia
    f[0] = (-b * qvel[0] - m * grav * l * math.cos(q[0])) / mass
    binv[0, 0] = mass
    y[0] = q[0]
    ydot[0] = qvel[0]


def terms(q, qvel, params: Params):
    """(M, c, g, p) over a batch of states (n, 1)."""
    q, qvel = np.atleast_2d(q), np.atleast_2d(qvel)
    n = q.shape[0]
    M = np.full((n, 1, 1), params.m * params.l ** 2 + params.I)
    g = params.m * params.g * params.l * np.cos(q)
    return M, np.zeros((n, 1)), g, -params.b * qvel


def M(q, params: Params):
    return terms(q, np.zeros_like(np.atleast_2d(q)), params)[0]


def C(q, qvel, params: Params):
    return np.zeros((np.atleast_2d(q).shape[0], 1, 1))


def C_negative_control(q, qvel, params: Params):
    return params.m * params.l ** 2 * np.atleast_2d(qvel)[:, :, None]


def params_from_model(model: mujoco.MjModel) -> Params:
    """m, l, I, g, b read back from the compiled model (the MJCF is the source of truth)."""
    dof = base.check_common(model, NAME, JOINTS, ACTUATED)
    if model.nbody != 2:
        raise ModelError(f"{NAME}: expected one moving body, got {model.nbody - 1}")
    grav = model.opt.gravity
    if grav[0] != 0 or grav[1] != 0 or grav[2] > 0:
        raise ModelError(f"{NAME}: gravity must point along -z, got {grav.tolist()}")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    axis = data.xaxis[0]
    if not np.allclose(axis, [0.0, -1.0, 0.0], atol=1e-12, rtol=0):
        raise ModelError(f"{NAME}: the hinge's world axis must be 0 -1 0, got {axis.round(12).tolist()}")
    rel = data.xipos[1] - data.xanchor[0]
    if abs(rel[1]) > 1e-12 or abs(rel[2]) > 1e-12 or rel[0] <= 0:
        raise ModelError(f"{NAME}: the centre of mass must lie on +x from the hinge at q = 0, offset {rel.tolist()}")
    R = data.ximat[1].reshape(3, 3)
    inertia = float(np.array([0, -1.0, 0]) @ (R @ np.diag(model.body_inertia[1]) @ R.T) @ np.array([0, -1.0, 0]))
    return Params(m=float(model.body_mass[1]), l=float(rel[0]), I=inertia, g=-float(grav[2]),
                  b=float(model.dof_damping[dof["q"]]))
