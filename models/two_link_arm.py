"""Analytic twin of ``two_link_arm.xml``: the planar two-link arm of paper eq. (25).

Angles from the horizontal, q2 relative to link 1, gravity along -z. Each link's mass is
lumped into one rigid body per joint (link 1 and link 2), with centre of mass on the link
line at distance ``lc1`` (``l2`` for link 2) from its joint and rotational inertia ``I1``,
``I2`` about the hinge axis through that centre. The paper's point masses at the tips are
the case ``lc1 = l1``, ``l2`` = length of link 2, ``I1 = I2 = 0`` (the MJCF carries 1e-9 kg m^2
so that the bodies are valid; it is included here, so engine and analytic model agree to
rounding). With h = m2 l1 l2 sin q2 (equations note, section 1.1):

    M = [[m1 lc1² + I1 + m2 (l1² + l2² + 2 l1 l2 cos q2) + I2,  m2 (l2² + l1 l2 cos q2) + I2],
         [m2 (l2² + l1 l2 cos q2) + I2,                          m2 l2² + I2              ]]
    C = [[-h q̇2, -h (q̇1 + q̇2)],
         [ h q̇1,  0          ]]          (Christoffel form: Ṁ − 2C is skew-symmetric)
    G = g [(m1 lc1 + m2 l1) cos q1 + m2 l2 cos(q1 + q2),  m2 l2 cos(q1 + q2)]
    passive = −b ⊙ q̇                      (joint damping; zero in the paper)

so that M q̈ + C q̇ + G = u + D + passive. The paper's printed M and C are wrong (garbled
second row; a C whose C q̇ is right but which is not the Christoffel form); see
``PAPER_C`` for the printed C, kept as a negative control.

All functions take arrays with a leading batch axis: q, qvel of shape (..., 2).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
from numba import njit

from el_harness.errors import ModelError
from el_harness import inputs
from el_harness.models import base

NAME = "two_link_arm"
XML_PATH = base.MODELS_DIR / "two_link_arm.xml"
JOINTS = (("q1", mujoco.mjtJoint.mjJNT_HINGE), ("q2", mujoco.mjtJoint.mjJNT_HINGE))
ACTUATED = ("q1", "q2")
NV = 2
# Paper, Part 1: q(0) = q̇(0) = 0 [rad, rad/s].
QPOS0 = (0.0, 0.0)
QVEL0 = (0.0, 0.0)
# Paper, Part 1: q_d = (sin t, sin 2t).
REFERENCE = {"kind": "sinusoid", "amplitude": [1.0, 1.0], "omega": [1.0, 2.0], "phase": [0.0, 0.0],
             "offset": [0.0, 0.0]}
# Half-ranges of the cross-check's random states: q [rad], q̇ [rad/s], q̈ [rad/s²].
SAMPLE_SCALE = (math.pi, 5.0, 20.0)
# Amplitude of the open-loop test inputs (accuracy study, power balance) [N m].
FORCE_SCALE = 20.0
# Start of the unforced energy-drift run (None: the model is damped, no drift study).
DRIFT_QPOS0 = (math.pi / 4, -math.pi / 4)
# The parameter each engine comparison's negative control perturbs.
NEGATIVE_CONTROL_PARAM = {"mass_matrix": "m2", "bias": "g", "passive": "b2",
                          "inverse_dynamics": "m2"}


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params:
    """Physical parameters of the arm, SI units. Defaults are the paper's (Part 1)."""

    m1: float = 1.0
    """Mass of link 1 (lumped at its centre of mass) [kg]."""
    m2: float = 1.0
    """Mass of link 2 and anything it carries [kg]."""
    l1: float = 1.0
    """Length of link 1, joint 1 to joint 2 [m]."""
    l2: float = 1.0
    """Distance from joint 2 to the centre of mass of link 2 [m] (its length for a tip mass)."""
    lc1: float = 1.0
    """Distance from joint 1 to the centre of mass of link 1 [m] (= l1 for a tip mass)."""
    I1: float = 1e-9
    """Rotational inertia of link 1 about its centre of mass, hinge axis [kg m²]."""
    I2: float = 1e-9
    """Rotational inertia of link 2 about its centre of mass, hinge axis [kg m²]."""
    g: float = 9.81
    """Gravitational acceleration along −z [m/s²]."""
    b1: float = 0.0
    """Viscous damping of joint 1 [N m s/rad]."""
    b2: float = 0.0
    """Viscous damping of joint 2 [N m s/rad]."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ModelError(f"{NAME}: parameter {f.name} must be finite, got {v!r}")
        for f in ("m1", "m2", "I1", "I2", "b1", "b2", "l1", "l2", "g"):
            if getattr(self, f) < 0:
                raise ModelError(f"{NAME}: parameter {f} must be >= 0, got {getattr(self, f)!r}")

    def as_array(self) -> np.ndarray:
        """Flat float64 vector in field order, for the compiled kernels."""
        return np.array([getattr(self, f.name) for f in dataclasses.fields(self)], dtype=np.float64)

    def replace(self, **changes) -> "Params":
        return dataclasses.replace(self, **changes)


PARAMS = Params()

# Indices into Params.as_array() used by the kernels.
_M1, _M2, _L1, _L2, _LC1, _I1, _I2, _G, _B1, _B2 = range(10)


@njit(cache=True, error_model="numpy")
def _mass(par, q, M):
    m1, m2, l1, l2, lc1 = par[_M1], par[_M2], par[_L1], par[_L2], par[_LC1]
    c2 = math.cos(q[1])
    M[0, 0] = m1 * lc1 * lc1 + par[_I1] + m2 * (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c2) + par[_I2]
    M[0, 1] = m2 * (l2 * l2 + l1 * l2 * c2) + par[_I2]
    M[1, 0] = M[0, 1]
    M[1, 1] = m2 * l2 * l2 + par[_I2]


@njit(cache=True, error_model="numpy")
def _forces(par, q, qvel):
    """(C q̇, G, passive) as six scalars (no allocation: this runs every control step)."""
    m1, m2, l1, l2, lc1 = par[_M1], par[_M2], par[_L1], par[_L2], par[_LC1]
    h = m2 * l1 * l2 * math.sin(q[1])
    c0 = -h * qvel[1] * qvel[0] - h * (qvel[0] + qvel[1]) * qvel[1]
    c1 = h * qvel[0] * qvel[0]
    c12 = math.cos(q[0] + q[1])
    g0 = par[_G] * ((m1 * lc1 + m2 * l1) * math.cos(q[0]) + m2 * l2 * c12)
    g1 = par[_G] * m2 * l2 * c12
    return c0, c1, g0, g1, -par[_B1] * qvel[0], -par[_B2] * qvel[1]


@njit(cache=True, error_model="numpy")
def dynamics_kernel(par, q, qvel, M, c, g, p):
    """One state: writes M (2,2), c = C q̇ (2,), g = G (2,), p = passive (2,)."""
    _mass(par, q, M)
    c[0], c[1], g[0], g[1], p[0], p[1] = _forces(par, q, qvel)


@njit(cache=True, error_model="numpy")
def coriolis_kernel(par, q, qvel, C):
    """One state: writes the Christoffel-form C(q, q̇) (2,2)."""
    h = par[_M2] * par[_L1] * par[_L2] * math.sin(q[1])
    C[0, 0] = -h * qvel[1]
    C[0, 1] = -h * (qvel[0] + qvel[1])
    C[1, 0] = h * qvel[0]
    C[1, 1] = 0.0


@njit(cache=True, error_model="numpy")
def paper_coriolis_kernel(par, q, qvel, C):
    """The paper's printed C (eq. 25): right C q̇, not the Christoffel form."""
    h = par[_M2] * par[_L1] * par[_L2] * math.sin(q[1])
    C[0, 0] = -2.0 * h * qvel[1]
    C[0, 1] = -h * qvel[1]
    C[1, 0] = h * qvel[0]
    C[1, 1] = 0.0


@njit(cache=True, error_model="numpy")
def output_kernel(par, q, qvel, y, ydot, f, binv):
    """Fully actuated output map y = q: ÿ = f + M⁻¹ u with f = M⁻¹(passive − C q̇ − G).

    Writes y, ẏ, f (2,) and binv = M (2,2), so that u = binv @ τ realises ÿ = f + τ.
    """
    M = binv
    _mass(par, q, M)
    c0, c1, g0, g1, p0, p1 = _forces(par, q, qvel)
    r0 = p0 - c0 - g0
    r1 = p1 - c1 - g1
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    f[0] = (M[1, 1] * r0 - M[0, 1] * r1) / det
    f[1] = (-M[1, 0] * r0 + M[0, 0] * r1) / det
    y[0] = q[0]
    y[1] = q[1]
    ydot[0] = qvel[0]
    ydot[1] = qvel[1]


@njit(cache=True, error_model="numpy")
def _batch_dynamics(par, Q, V, M, c, g, p):
    for i in range(Q.shape[0]):
        dynamics_kernel(par, Q[i], V[i], M[i], c[i], g[i], p[i])


@njit(cache=True, error_model="numpy")
def _batch_mass(par, Q, M):
    for i in range(Q.shape[0]):
        _mass(par, Q[i], M[i])


@njit(cache=True, error_model="numpy")
def _batch_coriolis(kernel_id, par, Q, V, C):
    for i in range(Q.shape[0]):
        if kernel_id == 0:
            coriolis_kernel(par, Q[i], V[i], C[i])
        else:
            paper_coriolis_kernel(par, Q[i], V[i], C[i])


def terms(q, qvel, params: Params = PARAMS):
    """M (..., 2, 2), C q̇ (..., 2), G (..., 2) and passive forces (..., 2) in one pass."""
    q = np.asarray(q, dtype=np.float64)
    qvel = np.broadcast_to(np.asarray(qvel, dtype=np.float64), q.shape)
    batch = q.shape[:-1]
    Q = np.ascontiguousarray(q.reshape(-1, NV))
    V = np.ascontiguousarray(qvel.reshape(-1, NV))
    n = Q.shape[0]
    M, c, g, p = np.empty((n, 2, 2)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    _batch_dynamics(params.as_array(), Q, V, M, c, g, p)
    return (M.reshape(batch + (2, 2)), c.reshape(batch + (2,)), g.reshape(batch + (2,)),
            p.reshape(batch + (2,)))


def M(q, params: Params = PARAMS) -> np.ndarray:
    """Inertia matrix M(q) [kg m²], shape (..., 2, 2): the same ``_mass`` as ``terms``, without
    the forces (the skew check evaluates M alone at six shifted states per sample)."""
    q = np.asarray(q, dtype=np.float64)
    Q = np.ascontiguousarray(q.reshape(-1, NV))
    out = np.empty((Q.shape[0], 2, 2))
    _batch_mass(params.as_array(), Q, out)
    return out.reshape(q.shape[:-1] + (2, 2))


def C(q, qvel, params: Params = PARAMS, *, form: str = "christoffel") -> np.ndarray:
    """Coriolis/centrifugal matrix C(q, q̇) [kg m²/s], shape (..., 2, 2).

    ``form="paper"`` gives the paper's printed matrix (same C q̇, not Christoffel).
    """
    if form not in ("christoffel", "paper"):
        raise ValueError(f"form must be 'christoffel' or 'paper', got {form!r}")
    q = np.asarray(q, dtype=np.float64)
    qvel = np.broadcast_to(np.asarray(qvel, dtype=np.float64), q.shape)
    Q = np.ascontiguousarray(q.reshape(-1, NV))
    V = np.ascontiguousarray(qvel.reshape(-1, NV))
    out = np.empty((Q.shape[0], 2, 2))
    _batch_coriolis(0 if form == "christoffel" else 1, params.as_array(), Q, V, out)
    return out.reshape(q.shape[:-1] + (2, 2))


def G(q, params: Params = PARAMS) -> np.ndarray:
    """Gravity vector G(q) [N m], shape (..., 2)."""
    q = np.asarray(q, dtype=np.float64)
    return terms(q, np.zeros_like(q), params)[2]


def passive(q, qvel, params: Params = PARAMS) -> np.ndarray:
    """Passive generalized forces (joint damping) [N m], shape (..., 2); MuJoCo's qfrc_passive."""
    return terms(q, qvel, params)[3]


def params_from_model(model: mujoco.MjModel) -> Params:
    """Reads the analytic parameters from a compiled model, by element name.

    Link 1 is every body that joint q1 moves and q2 does not; link 2 every body q2 moves
    (so a payload body attached to link 2 is part of it). Masses, centres of mass and
    inertias about the hinge axis are composed per link at q = 0.

    Raises:
      ModelError: the model does not have the arm's structure (joints, axes, gravity
        direction, centres of mass off the link lines).
    """
    dof = base.check_common(model, NAME, JOINTS, ACTUATED)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j, _ in JOINTS]
    axis = np.array([0.0, -1.0, 0.0])
    for j, name in zip(jid, ("q1", "q2")):
        if not np.allclose(data.xaxis[j], axis, atol=1e-12, rtol=0):
            raise ModelError(f"{NAME}: hinge {name!r} must have world axis 0 -1 0 "
                             f"(positive angle raises the tip), got {data.xaxis[j].round(12).tolist()}")
    grav = model.opt.gravity
    if grav[0] != 0 or grav[1] != 0 or grav[2] > 0:
        raise ModelError(f"{NAME}: gravity must point along -z, got {grav.tolist()}")
    a1, a2 = data.xanchor[jid[0]].copy(), data.xanchor[jid[1]].copy()
    link = a2 - a1
    l1 = float(np.hypot(link[0], link[2]))
    if l1 <= 0 or abs(link[2]) > 1e-12 * max(l1, 1.0) or link[0] <= 0:
        raise ModelError(f"{NAME}: joint q2 must lie on the +x axis from q1 at q = 0 "
                         f"(angles from the horizontal), offset {link.tolist()}")
    sets = base.joint_body_sets(model, ("q1", "q2"))
    out = {}
    for k, (bodies, origin) in enumerate(zip(sets, (a1, a2))):
        m = float(sum(model.body_mass[b] for b in bodies))
        if m <= 0:
            raise ModelError(f"{NAME}: link {k + 1} has no mass")
        com = sum(model.body_mass[b] * data.xipos[b] for b in bodies) / m
        rel = com - origin
        if abs(rel[2]) > 1e-12 * max(abs(rel[0]), 1.0):
            raise ModelError(f"{NAME}: centre of mass of link {k + 1} must lie on the link line "
                             f"(z offset {rel[2]:.3g} m at q = 0)")
        inertia = 0.0
        for b in bodies:
            R = data.ximat[b].reshape(3, 3)
            Iw = R @ np.diag(model.body_inertia[b]) @ R.T
            d = data.xipos[b] - com
            inertia += float(axis @ Iw @ axis) + float(model.body_mass[b]) * (d[0] ** 2 + d[2] ** 2)
        out[k] = (m, float(rel[0]), float(inertia))
    return Params(m1=out[0][0], m2=out[1][0], l1=l1, lc1=out[0][1], l2=out[1][1],
                  I1=out[0][2], I2=out[1][2], g=0.0 - float(grav[2]),
                  b1=float(model.dof_damping[dof["q1"]]), b2=float(model.dof_damping[dof["q2"]]))


VARIANT_KEYS = ("payload_mass", "mass_scale", "length_scale")
MASS_SCALE_BODIES = ("link1", "link2")
"""Bodies whose masses ``mass_scale`` multiplies, in its order (a sweep writes them per simulation)."""


def mass_scales(mass_scale) -> np.ndarray:
    """``mass_scale`` (scalar or per body) as one factor per ``MASS_SCALE_BODIES``, shape (2,).

    Raises:
      ModelError: a factor that is not positive and finite.
    """
    return base.mass_scales(mass_scale, MASS_SCALE_BODIES, NAME)


def scale_masses(root, scale) -> None:
    """Multiplies the masses of ``MASS_SCALE_BODIES`` in a PyMJCF tree by ``scale`` (2,), in place."""
    base.scale_masses(root, MASS_SCALE_BODIES, scale)


def build(*, payload_mass: float = 0.0, mass_scale: float | tuple[float, float] = 1.0,
          length_scale: float = 1.0, root=None):
    """The arm's PyMJCF tree with variant changes applied (the base model when no change).

    Args:
      payload_mass: a point payload [kg] at the tip of link 2 (a child body ``payload``).
      mass_scale: factor on the link masses, scalar or (link 1, link 2).
      length_scale: factor on every length (link lengths, centres of mass, geometry) and,
        squared, on the bodies' rotational inertias (``models.base.scale_lengths``); the
        payload goes to the scaled tip.
      root: start from this tree instead of ``two_link_arm.xml`` (e.g. a user's MJCF).

    Returns:
      dm_control.mjcf.RootElement; compile it with ``models.base.compile_root``.
    """
    root = base.load_root(XML_PATH) if root is None else root
    scale = mass_scales(mass_scale)
    lscale = base.length_scale(length_scale, NAME)
    payload_mass = inputs.real(payload_mass, f"{NAME}: payload_mass", ModelError)
    if not math.isfinite(payload_mass) or payload_mass < 0:
        raise ModelError(f"{NAME}: payload_mass must be >= 0 and finite, got {payload_mass!r}")
    scale_masses(root, scale)
    base.scale_lengths(root, lscale, NAME)
    if payload_mass > 0:
        link2 = root.find("body", "link2")
        tip = root.find("site", "tip")
        payload = link2.add("body", name="payload", pos=tip.pos)
        payload.add("inertial", pos=[0, 0, 0], mass=payload_mass, diaginertia=[1e-9] * 3)
    return root


C_CONTROL_DESCRIPTION = "the paper's printed C [[-2h q̇2, -h q̇2], [h q̇1, 0]] (same C q̇)"


def C_negative_control(q, qvel, params: Params = PARAMS) -> np.ndarray:
    """A C with the right C q̇ that is not the Christoffel form: the paper's printed one."""
    return C(q, qvel, params, form="paper")
