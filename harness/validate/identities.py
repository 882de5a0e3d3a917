"""Structural identities every Euler–Lagrange model must satisfy, checked on the plant.

- M(q) symmetric positive definite (engine and analytic);
- Ṁ − 2C skew-symmetric (C in Christoffel form), Ṁ by finite differences of the analytic M;
- power balance along a forced engine trajectory: d(T + V)/dt = q̇ᵀ(actuator + applied +
  damper) with MuJoCo's own energy (its potential already holds the joint springs, so the
  spring force is not counted again).

Errors are relative to the model's own magnitudes (max |M|; max |Ṁ|, |2C|; the largest power
term along the trajectory); the finite-difference steps follow the model's rate and each
tolerance is a margin over that difference's own error bound (rounding from the magnitudes,
truncation by step doubling). Each has a negative control that must fail, sized at
``CONTROL_MULTIPLE`` × the check's detection threshold where the check measures a size: an
asymmetry of M (and an indefinite M), a C moved towards one with the right C q̇ that is not
the Christoffel form, the damper (or applied-force) power misestimated.
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
from numba import njit

from el_harness.models import contract as model_contract
from el_harness.numfmt import num
from el_harness.sim import engine
from el_harness.validate import checks
from el_harness.validate.checks import EPS, CheckResult, Control
from el_harness.validate.crosscheck import EngineSamples
from el_harness.sim.plant import Plant

# M is filled symmetric by both sides (mj_fullM copies one triangle, the analytic kernel
# assigns M[1, 0] = M[0, 1]): an asymmetry beyond the rounding of one entry (eps × max|M|) is
# a bug; 100 eps leaves two orders. Positive definiteness: min eigenvalue > 0 (scale-free).
SPD_TOLERANCE_EPS = 100.0
SPD_TOLERANCE = SPD_TOLERANCE_EPS * EPS
SPD_REASON = ("both sides fill M symmetric; asymmetry beyond the rounding of one entry "
              "(eps × max|M|) is a bug, 100× margin; also requires min eigenvalue > 0")

# Ṁ by a 5-point difference of the analytic M along q̇ with h = SKEW_STEP_RATE / rate, the
# sampling's rate max q̇_half / q_half (2e-4 s on the paper's arm). Its error bound:
# rounding 2 × 1.5 × ROUNDING_EPS × eps × max|M| / h (the stencil's weights sum to 18/12, M
# entries carry a few eps, N + Nᵀ doubles it) plus the truncation estimated by step doubling,
# |Ṁ(2h) − Ṁ(h)| / 15 (5-point error ∝ h⁴), doubled. The tolerance is SKEW_MARGIN × that
# bound, relative to max(|Ṁ|, |2C|) over the samples; measured errors are 1/40–1/100 of it.
SKEW_STEP_RATE = 2e-4 * 5.0 / math.pi
SKEW_MARGIN = 10.0
ROUNDING_EPS = 4.0
SKEW_REASON = ("10 × the 5-point difference's own error bound: rounding 12 eps max|M|/h plus "
               "truncation by step doubling")

# Power balance: d(T+V)/dt by a 5-point difference of MuJoCo's energy along (q̇, q̈) with
# h = POWER_STEP_RATE / rate (1e-4 s on the paper's arm), on a forced RK4 trajectory
# of POWER_STEPS steps of dt = min(1e-3 s, POWER_DT_RATE / rate). Error bound: rounding
# 1.5 × ROUNDING_EPS × eps × max|E| / h (|E| = |T| + |V|) plus the step-doubling truncation
# estimate |D(2h) − D(h)| / 15, plus the sum's own rounding; tolerance POWER_MARGIN × that,
# relative to the largest power term along the trajectory.
POWER_STEP_RATE = 1e-4 * 5.0 / math.pi
POWER_DT_RATE = 0.05
POWER_MARGIN = 10.0
POWER_REASON = ("10 × the 5-point difference's own error bound: rounding 6 eps max|E|/h plus "
                "truncation by step doubling")
POWER_STEPS = 500  # forced RK4 trajectory: 0.5 s at dt = 1e-3 s on the paper's models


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


def _spd_metrics(Ms: np.ndarray, scale: float):
    out = np.empty((Ms.shape[0], 4))
    _spd_kernel(np.ascontiguousarray(Ms), out)
    asym, _, lo, hi = out.T
    tiny = np.finfo(float).tiny
    a = float(asym.max())
    rel = a / scale if scale > 0 else (0.0 if a == 0 else math.inf)
    min_ratio = float((lo / np.maximum(hi, tiny)).min())
    ok = rel <= SPD_TOLERANCE and float(lo.min()) > 0
    return a, rel, float(lo.min()), min_ratio, ok


def check_spd(plant: Plant, s: EngineSamples) -> CheckResult:
    M_analytic = plant.module.M(s.qpos, plant.params)
    Ms = np.concatenate([s.M, M_analytic])
    scale = float(np.abs(Ms).max())
    unit = checks.units(plant.model)["M"]
    threshold = SPD_TOLERANCE * scale
    a, r, lam, ratio, ok = _spd_metrics(Ms, scale)
    # Two controls, both must fail: an asymmetry of 2 × the detection threshold in one
    # off-diagonal entry (the size the check measures), and an indefinite matrix.
    asym = Ms.copy()
    if plant.nv > 1:
        asym[:, 0, -1] += checks.CONTROL_MULTIPLE * threshold
    ca, cr, _, _, aok = _spd_metrics(asym, scale)
    bad = Ms.copy()
    bad[:, -1, -1] *= -1.0  # indefinite: one diagonal entry negated
    _, _, clam, _, cok = _spd_metrics(bad, scale)
    failed = not cok and (plant.nv == 1 or not aok)
    desc = (f"M[0, {plant.nv - 1}] moved by {num(checks.CONTROL_MULTIPLE)} × the detection threshold "
            f"({num(checks.CONTROL_MULTIPLE * threshold)} {unit}); and last diagonal entry negated "
            f"(min eigenvalue {num(clam)})") if plant.nv > 1 else f"diagonal negated (min eigenvalue {num(clam)})"
    control = Control(desc, ca, cr, failed=failed)
    derivation = (f"tolerance {num(threshold)} {unit} = {num(SPD_TOLERANCE_EPS)} × eps × max|M| "
                  f"({num(scale)} {unit}); min eigenvalue > 0")
    return CheckResult("spd", a, r, SPD_TOLERANCE, SPD_REASON, ok, control, Ms.shape[0],
                       extra={"what": "M symmetric positive definite (engine and analytic)",
                              "min_eigenvalue": lam, "min_eigenvalue_ratio": ratio},
                       scale=scale, unit=unit, derivation=derivation)


def _mdot(plant: Plant, q: np.ndarray, qvel: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Ṁ along q̇ by the 5-point difference with step h and with 2h (for the truncation estimate)."""
    Mf = plant.module.M
    p = plant.params
    Mk = {k: Mf(q + k * h * qvel, p) for k in (-4, -2, -1, 1, 2, 4)}
    d1 = (Mk[-2] - 8 * Mk[-1] + 8 * Mk[1] - Mk[2]) / (12 * h)
    d2 = (Mk[-4] - 8 * Mk[-2] + 8 * Mk[2] - Mk[4]) / (24 * h)
    return d1, d2


def _sym(N: np.ndarray) -> np.ndarray:
    return N + np.swapaxes(N, -1, -2)


def check_skew(plant: Plant, s: EngineSamples) -> CheckResult:
    sc = checks.probe_scales(plant)
    h = SKEW_STEP_RATE / sc.rate
    Mdot, Mdot2 = _mdot(plant, s.qpos, s.qvel, h)
    C = plant.module.C(s.qpos, s.qvel, plant.params)
    Mmax = float(np.abs(s.M).max())
    # Relative to the largest of |Ṁ|, |2C| and max|M| × the sampling's rate (the size Ṁ and
    # C take on a configuration-dependent M; it keeps a constant M, whose Ṁ and C are 0 up to
    # rounding, from being compared relative to its own rounding).
    scale = float(max(np.abs(Mdot).max(), np.abs(2 * C).max(), Mmax * sc.rate))
    rounding = 2 * 1.5 * ROUNDING_EPS * EPS * Mmax / h + 2 * ROUNDING_EPS * EPS * scale
    truncation = 2 * float(np.abs(Mdot2 - Mdot).max()) / 15
    threshold = float(SKEW_MARGIN * (rounding + truncation))
    tol = threshold / scale if scale > 0 else math.inf
    a = float(np.abs(_sym(Mdot - 2 * C)).max())
    r = a / scale if scale > 0 else (0.0 if a == 0 else math.inf)
    # Control: C moved towards one with the same C q̇ that is not the Christoffel form, by
    # just enough to change |N + Nᵀ| by 2 × the detection threshold.
    negative = model_contract.option(plant.module, "C_negative_control")  # optional in the contract
    D = negative(s.qpos, s.qvel, plant.params) - C if negative is not None else np.zeros_like(C)
    sens = float(np.abs(_sym(2 * D)).max())
    unit = checks.units(plant.model)["M"] + "/s"
    if sens > 0 and scale > 0:
        delta = checks.CONTROL_MULTIPLE * threshold / sens
        Cbad = C + delta * D
        ca = float(np.abs(_sym(Mdot - 2 * Cbad)).max())
        cr = ca / scale
        same = float(np.abs(np.einsum("nij,nj->ni", Cbad - C, s.qvel)).max())
        what = model_contract.option(plant.module, "C_CONTROL_DESCRIPTION") or "the plant's C_negative_control"
        desc = (f"C moved by {num(delta)} × ({what} − C): "
                f"{num(checks.CONTROL_MULTIPLE)} × the detection threshold")
        failed = not cr <= tol
    else:
        ca = cr = same = 0.0
        desc = ("the plant module defines no C_negative_control: no control" if negative is None
                else "the control C equals C at these samples: no control")
        failed = False
    control = Control(desc, ca, cr, failed=failed)
    derivation = (f"tolerance {num(threshold)} {unit} = {num(SKEW_MARGIN)} × (rounding {num(rounding)} "
                  f"[12 eps max|M| ({num(Mmax)}) / h] + truncation {num(truncation)} [step doubling]), "
                  f"h = {num(h)} s; relative to max(|Ṁ|, |2C|, max|M| × rate) = {num(scale)} {unit}")
    return CheckResult("skew", a, r, tol, SKEW_REASON, r <= tol, control, s.qpos.shape[0],
                       extra={"what": "Ṁ − 2C skew-symmetric (|N + Nᵀ|, relative to max |Ṁ|, |2C|, |M| × rate)",
                              "control_cqdot_difference": same, "step": h},
                       scale=scale, unit=unit, derivation=derivation)


def multisine(rng: np.random.Generator, t: np.ndarray, width: int, amplitude: float,
              n_tones: int = 4, max_freq: float = 3.0) -> np.ndarray:
    """Seeded multisine, shape (len(t), width): random frequencies [Hz], phases, amplitudes."""
    freq = rng.uniform(0.2, max_freq, (n_tones, width))
    phase = rng.uniform(0, 2 * np.pi, (n_tones, width))
    amp = rng.uniform(0.3, 1.0, (n_tones, width)) * amplitude / n_tones
    return np.einsum("kw,tkw->tw", amp, np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None]))


def check_power(plant: Plant, seed: int) -> CheckResult:
    """Power balance along a forced RK4 trajectory with MuJoCo's energy (module comments:
    step, duration and tolerance follow the model's scales)."""
    sc = checks.probe_scales(plant)
    model = copy.copy(plant.model)
    model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.timestep = min(1e-3, POWER_DT_RATE / sc.rate)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    t = np.arange(POWER_STEPS) * model.opt.timestep
    act_dof = np.array([model.jnt_dofadr[model.actuator_trnid[a, 0]] for a in range(model.nu)], dtype=int)
    ctrl = multisine(rng, t, model.nu, sc.force[act_dof])
    applied = multisine(rng, t, model.nv, 0.5 * sc.force)
    data.qvel[:] = rng.uniform(-1, 1, model.nv) * (0.2 * sc.v_half)
    before = engine.warning_counts(data)
    D1 = np.empty(POWER_STEPS)
    D2 = np.empty(POWER_STEPS)
    Emax = 0.0
    terms = np.empty((POWER_STEPS, 3))  # actuator, applied, damper power [W]
    h = POWER_STEP_RATE / sc.rate
    for k in range(POWER_STEPS):
        data.ctrl[:] = ctrl[k]
        data.qfrc_applied[:] = applied[k]
        mujoco.mj_forward(model, data)
        q, v, a = data.qpos.copy(), data.qvel.copy(), data.qacc.copy()
        terms[k] = [v @ data.qfrc_actuator, v @ data.qfrc_applied, v @ data.qfrc_damper]
        E = {}
        for j in (-4, -2, -1, 1, 2, 4):
            data.qpos[:] = q + j * h * v
            data.qvel[:] = v + j * h * a
            mujoco.mj_forward(model, data)
            E[j] = data.energy[0] + data.energy[1]
            Emax = max(Emax, float(abs(data.energy[0]) + abs(data.energy[1])))
        D1[k] = (E[-2] - 8 * E[-1] + 8 * E[1] - E[2]) / (12 * h)
        D2[k] = (E[-4] - 8 * E[-2] + 8 * E[2] - E[4]) / (24 * h)
        data.qpos[:] = q
        data.qvel[:] = v
        mujoco.mj_step(model, data)
    engine.raise_on_warnings(data, before, "the power-balance trajectory")
    P = terms.sum(axis=1)
    scale = float(np.abs(terms).max())
    rounding = 1.5 * ROUNDING_EPS * EPS * Emax / h + 3 * ROUNDING_EPS * EPS * scale
    truncation = float(np.abs(D2 - D1).max()) / 15
    threshold = float(POWER_MARGIN * (rounding + truncation))
    tol = threshold / scale if scale > 0 else math.inf
    a_err = float(np.abs(D1 - P).max())
    r_err = a_err / scale if scale > 0 else (0.0 if a_err == 0 else math.inf)
    has_damper = bool(np.any(model.dof_damping > 0))
    drop = 2 if has_damper else 1
    what = "damper" if has_damper else "applied-force (the model has no damper)"
    term_max = float(np.abs(terms[:, drop]).max())
    if term_max > 0 and scale > 0:
        frac = checks.CONTROL_MULTIPLE * threshold / term_max
        ca = float(np.abs(D1 - (P - frac * terms[:, drop])).max())
        cr = ca / scale
        desc = (f"{what} power scaled by (1 − {num(frac)}): changes the balance by "
                f"{num(checks.CONTROL_MULTIPLE)} × the detection threshold")
        failed = not cr <= tol
    else:
        ca = cr = 0.0
        desc = f"no {what} power along the trajectory: no control"
        failed = False
    control = Control(desc, ca, cr, failed=failed)
    derivation = (f"tolerance {num(threshold)} W = {num(POWER_MARGIN)} × (rounding {num(rounding)} "
                  f"[6 eps max|E| ({num(Emax)} J) / h] + truncation {num(truncation)} [step doubling]), "
                  f"h = {num(h)} s, dt = {num(model.opt.timestep)} s; relative to the largest power term "
                  f"{num(scale)} W")
    return CheckResult("power_balance", a_err, r_err, tol, POWER_REASON,
                       r_err <= tol, control, POWER_STEPS,
                       extra={"what": "d(T+V)/dt = q̇ᵀ(actuator + applied + damper), MuJoCo energy",
                              "step": h, "timestep": float(model.opt.timestep),
                              "force_amplitude": sc.force.tolist()},
                       scale=scale, unit="W", derivation=derivation)
