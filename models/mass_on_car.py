"""Analytic twin of ``mass_on_car.xml``: the mass on a car with an inclined ramp, paper eq. (26).

Coordinates q = (x, s): car position and position of the mass along the ramp, which rises
by α in the x-z plane. Eq. (26) has no gravity (g = 0, the paper's case); g is kept as a
parameter so that a model with gravity on is described, not silently mismatched.

    M = [[m1 + m2, m2 cos α], [m2 cos α, m2]]      (constant, so C = 0)
    G = [0, m2 g sin α]
    passive = [0, −(k s + d ṡ)]                    (MuJoCo's qfrc_passive: spring + damper)

so that M q̈ + C q̇ + G = [u, 0] + D + passive. The output y = x + s cos α has relative
degree 2 (equations note, section 1.2):

    ÿ = f(s, ṡ) + b u,   b = sin²α / (m1 + m2 sin²α),
    f = −m1 cos α (k s + d ṡ + m2 g sin α) / (m2 (m1 + m2 sin²α))

and the internal dynamics are stable. All functions take arrays with a leading batch axis:
q, qvel of shape (..., 2).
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

NAME = "mass_on_car"
XML_PATH = base.MODELS_DIR / "mass_on_car.xml"
JOINTS = (("x", mujoco.mjtJoint.mjJNT_SLIDE), ("s", mujoco.mjtJoint.mjJNT_SLIDE))
ACTUATED = ("x",)
NV = 2
# Zero initial state (the literature's Part 3 setting).
QPOS0 = (0.0, 0.0)
QVEL0 = (0.0, 0.0)
# Literature / paper Part 3: y_ref = cos t = sin(t + pi/2).
REFERENCE = {"kind": "sinusoid", "amplitude": [1.0], "omega": [1.0], "phase": [math.pi / 2],
             "offset": [0.0]}
# Half-ranges of the cross-check's random states: q [m], q̇ [m/s], q̈ [m/s²].
SAMPLE_SCALE = (2.0, 5.0, 20.0)
# Amplitude of the open-loop test inputs (accuracy study, power balance) [N].
FORCE_SCALE = 10.0
# Start of the unforced energy-drift run (None: the model is damped, no drift study).
DRIFT_QPOS0 = None
# The parameter each engine comparison's negative control perturbs (g = 0 is perturbed
# absolutely: the bias C q̇ + G of eq. 26 depends on nothing else).
NEGATIVE_CONTROL_PARAM = {"mass_matrix": "m1", "bias": "g", "passive": "d",
                          "inverse_dynamics": "m2"}


@dataclasses.dataclass(frozen=True, kw_only=True)
class Params:
    """Physical parameters of the car, SI units (the funnel-control literature's values)."""

    m1: float = 4.0
    """Car mass [kg]."""
    m2: float = 1.0
    """Mass on the ramp [kg]."""
    k: float = 2.0
    """Spring stiffness along the ramp [N/m]."""
    d: float = 1.0
    """Damper coefficient along the ramp [N s/m]."""
    alpha: float = math.pi / 4
    """Ramp inclination [rad], in (0, π/2]."""
    g: float = 0.0
    """Gravitational acceleration along −z [m/s²]; 0 in eq. (26)."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ModelError(f"{NAME}: parameter {f.name} must be finite, got {v!r}")
        for f in ("m1", "m2"):
            if getattr(self, f) <= 0:
                raise ModelError(f"{NAME}: parameter {f} must be > 0, got {getattr(self, f)!r}")
        for f in ("k", "d", "g"):
            if getattr(self, f) < 0:
                raise ModelError(f"{NAME}: parameter {f} must be >= 0, got {getattr(self, f)!r}")
        if not 0 < self.alpha <= math.pi / 2:
            raise ModelError(f"{NAME}: alpha must lie in (0, pi/2], got {self.alpha!r}")

    def as_array(self) -> np.ndarray:
        """Flat float64 vector in field order, for the compiled kernels."""
        return np.array([getattr(self, f.name) for f in dataclasses.fields(self)], dtype=np.float64)

    def replace(self, **changes) -> "Params":
        return dataclasses.replace(self, **changes)

    @property
    def b(self) -> float:
        """Input gain of the output dynamics, sin²α / (m1 + m2 sin²α) [1/kg]."""
        s2 = math.sin(self.alpha) ** 2
        return s2 / (self.m1 + self.m2 * s2)


PARAMS = Params()

_M1, _M2, _K, _D, _ALPHA, _G = range(6)


@njit(cache=True, error_model="numpy")
def dynamics_kernel(par, q, qvel, M, c, g, p):
    """One state: writes M (2,2), c = C q̇ (2,), g = G (2,), p = passive (2,)."""
    m1, m2, ca = par[_M1], par[_M2], math.cos(par[_ALPHA])
    M[0, 0] = m1 + m2
    M[0, 1] = m2 * ca
    M[1, 0] = m2 * ca
    M[1, 1] = m2
    c[0] = 0.0
    c[1] = 0.0
    g[0] = 0.0
    g[1] = m2 * par[_G] * math.sin(par[_ALPHA])
    p[0] = 0.0
    p[1] = -(par[_K] * q[1] + par[_D] * qvel[1])


@njit(cache=True, error_model="numpy")
def coriolis_kernel(par, q, qvel, C):
    """One state: C = 0 (M is constant)."""
    for i in range(2):
        for j in range(2):
            C[i, j] = 0.0


@njit(cache=True, error_model="numpy")
def output_kernel(par, q, qvel, y, ydot, f, binv):
    """SISO output map: y = x + s cos α, ÿ = f + b u; writes y, ẏ, f (1,) and binv = 1/b (1,1)."""
    m1, m2, k, d, a = par[_M1], par[_M2], par[_K], par[_D], par[_ALPHA]
    ca = math.cos(a)
    sa2 = math.sin(a) ** 2
    y[0] = q[0] + q[1] * ca
    ydot[0] = qvel[0] + qvel[1] * ca
    f[0] = -m1 * ca * (k * q[1] + d * qvel[1] + m2 * par[_G] * math.sin(a)) / (m2 * (m1 + m2 * sa2))
    binv[0, 0] = (m1 + m2 * sa2) / sa2


@njit(cache=True, error_model="numpy")
def _batch_dynamics(par, Q, V, M, c, g, p):
    for i in range(Q.shape[0]):
        dynamics_kernel(par, Q[i], V[i], M[i], c[i], g[i], p[i])


@njit(cache=True, error_model="numpy")
def _batch_output(par, Q, V, y, yd, f, binv):
    for i in range(Q.shape[0]):
        output_kernel(par, Q[i], V[i], y[i], yd[i], f[i], binv[i])


def _flat(q, qvel):
    q = np.asarray(q, dtype=np.float64)
    qvel = np.broadcast_to(np.asarray(qvel, dtype=np.float64), q.shape)
    return q.shape[:-1], np.ascontiguousarray(q.reshape(-1, NV)), np.ascontiguousarray(qvel.reshape(-1, NV))


def terms(q, qvel, params: Params = PARAMS):
    """M (..., 2, 2), C q̇ (..., 2), G (..., 2) and passive forces (..., 2) in one pass."""
    batch, Q, V = _flat(q, qvel)
    n = Q.shape[0]
    M, c, g, p = np.empty((n, 2, 2)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    _batch_dynamics(params.as_array(), Q, V, M, c, g, p)
    return (M.reshape(batch + (2, 2)), c.reshape(batch + (2,)), g.reshape(batch + (2,)),
            p.reshape(batch + (2,)))


def M(q, params: Params = PARAMS) -> np.ndarray:
    """Inertia matrix [kg], shape (..., 2, 2)."""
    q = np.asarray(q, dtype=np.float64)
    return terms(q, np.zeros_like(q), params)[0]


def C(q, qvel, params: Params = PARAMS) -> np.ndarray:
    """Coriolis matrix (zero: M is constant) [kg/s], shape (..., 2, 2)."""
    q = np.asarray(q, dtype=np.float64)
    return np.zeros(q.shape[:-1] + (2, 2))


def G(q, params: Params = PARAMS) -> np.ndarray:
    """Gravity vector [0, m2 g sin α] [N], shape (..., 2) (zero in eq. 26)."""
    q = np.asarray(q, dtype=np.float64)
    return terms(q, np.zeros_like(q), params)[2]


def passive(q, qvel, params: Params = PARAMS) -> np.ndarray:
    """Spring and damper forces [0, −(k s + d ṡ)] [N], shape (..., 2); MuJoCo's qfrc_passive."""
    return terms(q, qvel, params)[3]


def output(q, qvel, params: Params = PARAMS):
    """SISO output map: y, ẏ, f of shape (...,) [m, m/s, m/s²] and b [1/kg] (scalar)."""
    batch, Q, V = _flat(q, qvel)
    n = Q.shape[0]
    y, yd, f, binv = np.empty((n, 1)), np.empty((n, 1)), np.empty((n, 1)), np.empty((n, 1, 1))
    _batch_output(params.as_array(), Q, V, y, yd, f, binv)
    return y.reshape(batch), yd.reshape(batch), f.reshape(batch), params.b


def params_from_model(model: mujoco.MjModel) -> Params:
    """Reads m1, m2, k, d and α from a compiled model, by element name.

    The car is every body joint x moves and s does not; the mass every body s moves.
    α is the angle between the world axes of the two slides at q = 0.

    Raises:
      ModelError: wrong joints or actuator, a spring rest position other than 0.
    """
    dof = base.check_common(model, NAME, JOINTS, ACTUATED)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    jx = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "x")
    js = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "s")
    if model.qpos_spring[model.jnt_qposadr[js]] != 0:
        raise ModelError(f"{NAME}: the spring on joint 's' must rest at s = 0 (springref), got "
                         f"{model.qpos_spring[model.jnt_qposadr[js]]!r}")
    ax, az = data.xaxis[jx], data.xaxis[js]
    if not np.allclose(ax, [1.0, 0.0, 0.0], atol=1e-12, rtol=0):
        raise ModelError(f"{NAME}: slide 'x' must have world axis 1 0 0, got {ax.round(12).tolist()}")
    alpha = math.atan2(az[2], az[0])
    if abs(az[1]) > 1e-12 or not 0 < alpha <= math.pi / 2:
        raise ModelError(f"{NAME}: slide 's' must rise along (cos a, 0, sin a) with a in "
                         f"(0, pi/2], got axis {az.round(12).tolist()}")
    grav = model.opt.gravity
    if grav[0] != 0 or grav[1] != 0 or grav[2] > 0:
        raise ModelError(f"{NAME}: gravity must be zero (eq. 26) or point along -z, got {grav.tolist()}")
    sets = base.joint_body_sets(model, ("x", "s"))
    m1 = float(sum(model.body_mass[b] for b in sets[0]))
    m2 = float(sum(model.body_mass[b] for b in sets[1]))
    if m1 <= 0 or m2 <= 0:
        raise ModelError(f"{NAME}: car and mass must both have mass, got m1={m1}, m2={m2}")
    return Params(m1=m1, m2=m2, k=float(model.jnt_stiffness[js]),
                  d=float(model.dof_damping[dof["s"]]), alpha=alpha, g=0.0 - float(grav[2]))


VARIANT_KEYS = ("mass_scale", "length_scale", "alpha", "k", "d")
MASS_SCALE_BODIES = ("car", "mass")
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


def build(*, mass_scale: float | tuple[float, float] = 1.0, length_scale: float = 1.0,
          alpha: float | None = None, k: float | None = None, d: float | None = None, root=None):
    """The car's PyMJCF tree with variant changes applied (the base model when no change).

    Args:
      mass_scale: factor on the masses, scalar or (car, mass).
      length_scale: factor on every length (geometry, positions; ``models.base.scale_lengths``).
        The slides' dynamics has no length in it, but the cross-check's sample ranges and
        probe forces are derived from the model's size, so they follow.
      alpha: ramp inclination [rad] in (0, π/2]; rewrites the axis of joint s.
      k: spring stiffness [N/m]; d: damper coefficient [N s/m].
      root: start from this tree instead of ``mass_on_car.xml``.
    """
    root = base.load_root(XML_PATH) if root is None else root
    scale_masses(root, mass_scales(mass_scale))
    base.scale_lengths(root, base.length_scale(length_scale, NAME), NAME)
    joint_s = root.find("joint", "s")
    if alpha is not None:
        alpha = inputs.real(alpha, f"{NAME}: alpha", ModelError)
        if not (math.isfinite(alpha) and 0 < alpha <= math.pi / 2):
            raise ModelError(f"{NAME}: alpha must lie in (0, pi/2], got {alpha!r}")
        joint_s.axis = [math.cos(alpha), 0.0, math.sin(alpha)]
    for attr, value in (("stiffness", k), ("damping", d)):
        if value is not None:
            value = inputs.real(value, f"{NAME}: {attr}", ModelError)
            if not (math.isfinite(value) and value >= 0):
                raise ModelError(f"{NAME}: {attr} must be >= 0 and finite, got {value!r}")
            setattr(joint_s, attr, value)
    return root


C_CONTROL_DESCRIPTION = "C + w wᵀ with w = (−ṡ, ẋ) (same C q̇ = 0, not skew)"


def C_negative_control(q, qvel, params: Params = PARAMS) -> np.ndarray:
    """A C with the right C q̇ (zero) that is not the Christoffel form."""
    qvel = np.asarray(qvel, dtype=np.float64)
    w = np.stack([-qvel[..., 1], qvel[..., 0]], axis=-1)
    return C(q, qvel, params) + w[..., :, None] * w[..., None, :]
