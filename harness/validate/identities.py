"""Structural identities every Euler–Lagrange model must satisfy, checked on the plant.

- M(q) symmetric positive definite (engine and analytic);
- Ṁ − 2C skew-symmetric (C in Christoffel form), Ṁ by finite differences of the analytic M;
- power balance along a forced engine trajectory: d(T + V)/dt = q̇ᵀ(actuator + applied +
  damper) with MuJoCo's own energy (its potential already holds the joint springs, so the
  spring force is not counted again).

Each has a negative control that must fail: an indefinite matrix, a C with the right C q̇
that is not the Christoffel form, the power balance with the damper term dropped.
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
from numba import njit

from el_harness.sim import engine
from el_harness.validate.checks import CheckResult, Control
from el_harness.validate.crosscheck import EngineSamples
from el_harness.sim.plant import Plant

SPD_TOLERANCE = 1e-12
SPD_REASON = ("both sides fill M from one expression per entry pair; asymmetry beyond "
              "rounding (1e-16) is a bug; also requires min eigenvalue > 0")

SKEW_TOLERANCE = 1e-9
SKEW_REASON = ("5-point difference of M with h = 2e-4 s: truncation h⁴|M⁽⁵⁾|/30 ≈ 3e-13, "
               "rounding ≈ 1e-16·|M|/h ≈ 4e-12; 1e-9 leaves 2 orders")
SKEW_STEP = 2e-4

POWER_TOLERANCE = 1e-8
POWER_REASON = ("5-point difference of MuJoCo's energy along (q̇, q̈) with h = 1e-4 s: "
                "truncation ≈ 1e-11, rounding ≈ 1e-16·|E|/h ≈ 2e-11 W; 1e-8 leaves 2 orders")
POWER_STEP = 1e-4
POWER_STEPS = 500  # 0.5 s of forced RK4 trajectory at dt = 1e-3 s


@njit(cache=True, error_model="numpy")
def _spd_kernel(Ms, out):
    """Per matrix: max |M − Mᵀ|, max |M|, min and max eigenvalue (closed form for 2×2)."""
    n, nv, _ = Ms.shape
    for k in range(n):
        A = Ms[k]
        asym = 0.0
        scale = 0.0
        for i in range(nv):
            for j in range(nv):
                asym = max(asym, abs(A[i, j] - A[j, i]))
                scale = max(scale, abs(A[i, j]))
        if nv == 2:
            a, d, b = A[0, 0], A[1, 1], 0.5 * (A[0, 1] + A[1, 0])
            mid, rad = 0.5 * (a + d), math.hypot(0.5 * (a - d), b)
            lo, hi = mid - rad, mid + rad
        else:
            eig = np.linalg.eigvalsh(0.5 * (A + A.T))
            lo, hi = eig[0], eig[-1]
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = asym, scale, lo, hi


def _spd_metrics(Ms: np.ndarray):
    out = np.empty((Ms.shape[0], 4))
    _spd_kernel(np.ascontiguousarray(Ms), out)
    asym, scale, lo, hi = out.T
    tiny = np.finfo(float).tiny
    rel = float((asym / np.maximum(scale, tiny)).max())
    min_ratio = float((lo / np.maximum(hi, tiny)).min())
    ok = rel <= SPD_TOLERANCE and float(lo.min()) > 0
    return float(asym.max()), rel, float(lo.min()), min_ratio, ok


def check_spd(plant: Plant, s: EngineSamples) -> CheckResult:
    M_analytic = plant.module.M(s.qpos, plant.params)
    Ms = np.concatenate([s.M, M_analytic])
    a, r, lam, ratio, ok = _spd_metrics(Ms)
    bad = Ms.copy()
    bad[:, -1, -1] *= -1.0  # indefinite: one diagonal entry negated
    ca, cr, clam, _, cok = _spd_metrics(bad)
    control = Control(f"last diagonal entry negated (min eigenvalue {clam:.3g})", ca, cr, failed=not cok)
    return CheckResult("spd", a, r, SPD_TOLERANCE, SPD_REASON, ok, control, Ms.shape[0],
                       extra={"what": "M symmetric positive definite (engine and analytic)",
                              "min_eigenvalue": lam, "min_eigenvalue_ratio": ratio})


def _mdot(plant: Plant, q: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    h = SKEW_STEP
    Mf = plant.module.M
    p = plant.params
    return (Mf(q - 2 * h * qvel, p) - 8 * Mf(q - h * qvel, p) + 8 * Mf(q + h * qvel, p)
            - Mf(q + 2 * h * qvel, p)) / (12 * h)


def _skew_error(Mdot: np.ndarray, C: np.ndarray):
    N = Mdot - 2 * C
    sym = N + np.swapaxes(N, -1, -2)
    scale = np.maximum(np.abs(Mdot), np.abs(2 * C))
    return _rel(sym, scale)


def _rel(err: np.ndarray, scale: np.ndarray):
    n = err.shape[0]
    e = np.abs(err).reshape(n, -1).max(axis=1)
    sc = np.maximum(np.abs(scale).reshape(n, -1).max(axis=1), 1.0)
    return float(e.max()), float((e / sc).max())


def check_skew(plant: Plant, s: EngineSamples) -> CheckResult:
    Mdot = _mdot(plant, s.qpos, s.qvel)
    C = plant.module.C(s.qpos, s.qvel, plant.params)
    a, r = _skew_error(Mdot, C)
    Cbad = plant.module.C_negative_control(s.qpos, s.qvel, plant.params)
    ca, cr = _skew_error(Mdot, Cbad)
    same = float(np.abs(np.einsum("nij,nj->ni", Cbad - C, s.qvel)).max())
    control = Control(plant.module.C_CONTROL_DESCRIPTION, ca, cr, failed=not cr <= SKEW_TOLERANCE)
    return CheckResult("skew", a, r, SKEW_TOLERANCE, SKEW_REASON, r <= SKEW_TOLERANCE, control,
                       s.qpos.shape[0],
                       extra={"what": "Ṁ − 2C skew-symmetric (|N + Nᵀ|, relative to |Ṁ|, |2C|)",
                              "control_cqdot_difference": same})


def multisine(rng: np.random.Generator, t: np.ndarray, width: int, amplitude: float,
              n_tones: int = 4, max_freq: float = 3.0) -> np.ndarray:
    """Seeded multisine, shape (len(t), width): random frequencies [Hz], phases, amplitudes."""
    freq = rng.uniform(0.2, max_freq, (n_tones, width))
    phase = rng.uniform(0, 2 * np.pi, (n_tones, width))
    amp = rng.uniform(0.3, 1.0, (n_tones, width)) * amplitude / n_tones
    return np.einsum("kw,tkw->tw", amp, np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None]))


def check_power(plant: Plant, seed: int) -> CheckResult:
    """Power balance along a forced RK4 trajectory (0.5 s, dt = 1e-3 s) with MuJoCo's energy."""
    model = copy.copy(plant.model)
    model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.timestep = 1e-3
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    t = np.arange(POWER_STEPS) * model.opt.timestep
    ctrl = multisine(rng, t, model.nu, plant.module.FORCE_SCALE)
    applied = multisine(rng, t, model.nv, 0.5 * plant.module.FORCE_SCALE)
    data.qvel[:] = rng.uniform(-1, 1, model.nv)
    before = engine.warning_counts(data)
    dEdt = np.empty(POWER_STEPS)
    terms = np.empty((POWER_STEPS, 3))  # actuator, applied, damper power [W]
    h = POWER_STEP
    for k in range(POWER_STEPS):
        data.ctrl[:] = ctrl[k]
        data.qfrc_applied[:] = applied[k]
        mujoco.mj_forward(model, data)
        q, v, a = data.qpos.copy(), data.qvel.copy(), data.qacc.copy()
        terms[k] = [v @ data.qfrc_actuator, v @ data.qfrc_applied, v @ data.qfrc_damper]
        E = []
        for j in (-2, -1, 1, 2):
            data.qpos[:] = q + j * h * v
            data.qvel[:] = v + j * h * a
            mujoco.mj_forward(model, data)
            E.append(data.energy[0] + data.energy[1])
        dEdt[k] = (E[0] - 8 * E[1] + 8 * E[2] - E[3]) / (12 * h)
        data.qpos[:] = q
        data.qvel[:] = v
        mujoco.mj_step(model, data)
    engine.raise_on_warnings(data, before, "the power-balance trajectory")
    P = terms.sum(axis=1)
    scale = np.abs(terms).max(axis=1)
    a_err, r_err = _rel((dEdt - P)[:, None], scale[:, None])
    has_damper = bool(np.any(model.dof_damping > 0))
    drop = 2 if has_damper else 1
    what = "damper" if has_damper else "applied-force (the model has no damper)"
    ca, cr = _rel((dEdt - (P - terms[:, drop]))[:, None], scale[:, None])
    control = Control(f"{what} power term dropped", ca, cr, failed=not cr <= POWER_TOLERANCE)
    return CheckResult("power_balance", a_err, r_err, POWER_TOLERANCE, POWER_REASON,
                       r_err <= POWER_TOLERANCE, control, POWER_STEPS,
                       extra={"what": "d(T+V)/dt = q̇ᵀ(actuator + applied + damper), MuJoCo energy"})
