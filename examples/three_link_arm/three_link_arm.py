"""Three-link planar arm, an example plug-in plant (docs/extending.md): ``three_link_arm.xml``
and its analytic twin, meeting ``el_harness.models.contract``.

Tip i at p_i = Σ_{k≤i} l_k (cos θ_k, sin θ_k), θ_k = q_1 + … + q_k, carries m_i and an
inertia I_i about its own axis. With J_i = ∂p_i/∂q (columns j ≤ i: Σ_{k=j..i} l_k
(−sin θ_k, cos θ_k)):

    M = Σ_i m_i J_iᵀ J_i + I_i s_i s_iᵀ   (s_i: ones up to i),
    C = Σ_i m_i J_iᵀ J̇_i   (Ṁ − 2C is skew),   C q̇ = Σ_i m_i J_iᵀ (J̇_i q̇),
    G_j = g Σ_i m_i J_i[1, j],   passive = −b q̇;

the output is y = q (fully actuated): ÿ = f + M⁻¹ u with f = M⁻¹ (passive − C q̇ − G).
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

NAME = "three_link_arm"
XML_PATH = Path(__file__).resolve().parent / "three_link_arm.xml"
JOINTS = tuple((f"q{i}", mujoco.mjtJoint.mjJNT_HINGE) for i in (1, 2, 3))
ACTUATED = ("q1", "q2", "q3")
NV = 3
QPOS0 = (0.0, 0.0, 0.0)
QVEL0 = (0.0, 0.0, 0.0)
REFERENCE = {"kind": "sinusoid", "amplitude": [0.5, 0.4, 0.3], "omega": [1.0, 1.5, 2.0], "phase": [0.0] * 3,
             "offset": [0.0] * 3}
# harness validate: the parameter each engine comparison's negative control perturbs
NEGATIVE_CONTROL_PARAM = {"mass_matrix": "m3", "bias": "g", "passive": "b2", "inverse_dynamics": "m3"}
C_CONTROL_DESCRIPTION = "C + (Cᵀ − C) P with P q̇ = 0 (the same C q̇, Ṁ − 2C no longer skew)"


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params:
    m1: float = 1.2
    m2: float = 0.9
    m3: float = 0.4
    l1: float = 0.6
    l2: float = 0.5
    l3: float = 0.3
    I1: float = 1e-4
    I2: float = 1e-4
    I3: float = 1e-4
    g: float = 9.81
    b1: float = 0.02
    b2: float = 0.02
    b3: float = 0.02

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, f.name) for f in dataclasses.fields(self)], dtype=np.float64)


@njit(cache=True, error_model="numpy")
def _jacobians(par, q, qvel, J, Jdq):
    """J (3 tips, 2, 3) and J̇_i q̇ (3, 2) at one state."""
    th0 = q[0]
    th1 = q[0] + q[1]
    th2 = q[0] + q[1] + q[2]
    w0 = qvel[0]
    w1 = qvel[0] + qvel[1]
    w2 = qvel[0] + qvel[1] + qvel[2]
    ths = (th0, th1, th2)
    ws = (w0, w1, w2)
    ls = (par[3], par[4], par[5])
    for i in range(3):
        for r in range(2):
            for j in range(3):
                J[i, r, j] = 0.0
            Jdq[i, r] = 0.0
        for k in range(i + 1):
            s, c = math.sin(ths[k]), math.cos(ths[k])
            for j in range(k + 1):
                J[i, 0, j] += -ls[k] * s
                J[i, 1, j] += ls[k] * c
            Jdq[i, 0] += -ls[k] * c * ws[k] * ws[k]
            Jdq[i, 1] += -ls[k] * s * ws[k] * ws[k]


@njit(cache=True, error_model="numpy")
def dynamics_kernel(par, q, qvel, M, c, g, p):
    J = np.empty((3, 2, 3))
    Jdq = np.empty((3, 2))
    _jacobians(par, q, qvel, J, Jdq)
    for j in range(3):
        c[j] = 0.0
        g[j] = 0.0
        p[j] = -par[10 + j] * qvel[j]
        for k in range(3):
            M[j, k] = 0.0
    for i in range(3):
        m, inertia = par[i], par[6 + i]
        for j in range(3):
            for k in range(3):
                M[j, k] += m * (J[i, 0, j] * J[i, 0, k] + J[i, 1, j] * J[i, 1, k])
                if j <= i and k <= i:
                    M[j, k] += inertia
            c[j] += m * (J[i, 0, j] * Jdq[i, 0] + J[i, 1, j] * Jdq[i, 1])
            g[j] += par[9] * m * J[i, 1, j]


@njit(cache=True, error_model="numpy")
def output_kernel(par, q, qvel, y, ydot, f, binv):
    c = np.empty(3)
    g = np.empty(3)
    p = np.empty(3)
    dynamics_kernel(par, q, qvel, binv, c, g, p)  # binv = M: u = M τ realises ÿ = f + τ
    # f = M⁻¹ (p − c − g) by the adjugate (M is 3 × 3, symmetric positive definite): no LAPACK
    # call inside the control loop, whose error would be a traceback from compiled code.
    M = binv
    r0, r1, r2 = p[0] - c[0] - g[0], p[1] - c[1] - g[1], p[2] - c[2] - g[2]
    a00 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    a01 = M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]
    a02 = M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]
    a11 = M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]
    a12 = M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]
    a22 = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    det = M[0, 0] * a00 + M[0, 1] * (M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]) + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])
    f[0] = (a00 * r0 + a01 * r1 + a02 * r2) / det
    f[1] = (a01 * r0 + a11 * r1 + a12 * r2) / det
    f[2] = (a02 * r0 + a12 * r1 + a22 * r2) / det
    for j in range(3):
        y[j] = q[j]
        ydot[j] = qvel[j]


@njit(cache=True, error_model="numpy")
def _coriolis(par, q, qvel, C):
    J = np.empty((3, 2, 3))
    Jdq = np.empty((3, 2))
    _jacobians(par, q, qvel, J, Jdq)
    # J̇_i: d/dt of column j = Σ_{k=j..i} l_k (−cos θ_k, −sin θ_k) θ̇_k
    ths = (q[0], q[0] + q[1], q[0] + q[1] + q[2])
    ws = (qvel[0], qvel[0] + qvel[1], qvel[0] + qvel[1] + qvel[2])
    ls = (par[3], par[4], par[5])
    for j in range(3):
        for k in range(3):
            C[j, k] = 0.0
    for i in range(3):
        Jd = np.zeros((2, 3))
        for kk in range(i + 1):
            s, cth = math.sin(ths[kk]), math.cos(ths[kk])
            for col in range(kk + 1):
                Jd[0, col] += -ls[kk] * cth * ws[kk]
                Jd[1, col] += -ls[kk] * s * ws[kk]
        for j in range(3):
            for k in range(3):
                C[j, k] += par[i] * (J[i, 0, j] * Jd[0, k] + J[i, 1, j] * Jd[1, k])


def terms(q, qvel, params: Params):
    """(M, c, g, p) over a batch of states (n, 3)."""
    q, qvel = np.atleast_2d(q), np.atleast_2d(qvel)
    n, par = q.shape[0], params.as_array()
    M, c, g, p = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for s in range(n):
        dynamics_kernel(par, q[s], qvel[s], M[s], c[s], g[s], p[s])
    return M, c, g, p


def M(q, params: Params):
    return terms(q, np.zeros_like(np.atleast_2d(q)), params)[0]


def C(q, qvel, params: Params):
    q, qvel = np.atleast_2d(q), np.atleast_2d(qvel)
    par, out = params.as_array(), np.empty((q.shape[0], 3, 3))
    for s in range(q.shape[0]):
        _coriolis(par, q[s], qvel[s], out[s])
    return out


def C_negative_control(q, qvel, params: Params):
    """The same C q̇ from another matrix: C + (skew-breaking) N with N q̇ = 0, N = C − Cᵀ
    projected off q̇ would keep Ṁ − 2C skew; Cᵀ-type forms do not: C + (Cᵀ − C)(1 − q̇q̇ᵀ/|q̇|²)."""
    Cm = C(q, qvel, params)
    v = np.atleast_2d(qvel)
    n2 = np.maximum((v * v).sum(axis=1), 1e-300)[:, None, None]
    P = np.eye(3)[None] - v[:, :, None] * v[:, None, :] / n2
    return Cm + (np.transpose(Cm, (0, 2, 1)) - Cm) @ P


def params_from_model(model: mujoco.MjModel) -> Params:
    """Masses, lengths, inertias, gravity and damping read back from the compiled model."""
    dof = base.check_common(model, NAME, JOINTS, ACTUATED)
    if model.nbody != 4:
        raise ModelError(f"{NAME}: expected three moving bodies, got {model.nbody - 1}")
    grav = model.opt.gravity
    if grav[0] != 0 or grav[1] != 0 or grav[2] > 0:
        raise ModelError(f"{NAME}: gravity must point along -z, got {grav.tolist()}")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    axis = np.array([0.0, -1.0, 0.0])
    vals = {}
    for i in (1, 2, 3):
        j = i - 1
        if not np.allclose(data.xaxis[j], axis, atol=1e-12, rtol=0):
            raise ModelError(f"{NAME}: hinge q{i} must have world axis 0 -1 0, got {data.xaxis[j].round(12).tolist()}")
        rel = data.xipos[i] - data.xanchor[j]
        if abs(rel[1]) > 1e-12 or abs(rel[2]) > 1e-12 or rel[0] <= 0:
            raise ModelError(f"{NAME}: link {i}'s mass must lie on +x from its hinge at q = 0, offset {rel.tolist()}")
        if i < 3 and not np.allclose(data.xanchor[j + 1], data.xipos[i], atol=1e-12, rtol=0):
            raise ModelError(f"{NAME}: joint q{i + 1} must sit at link {i}'s tip mass")
        R = data.ximat[i].reshape(3, 3)
        vals[f"m{i}"] = float(model.body_mass[i])
        vals[f"l{i}"] = float(rel[0])
        vals[f"I{i}"] = float(axis @ (R @ np.diag(model.body_inertia[i]) @ R.T) @ axis)
        vals[f"b{i}"] = float(model.dof_damping[dof[f"q{i}"]])
    return Params(g=-float(grav[2]), **vals)
