"""Analytic dynamics against the engine at sampled states.

For N seeded random states (q, q̇, q̈) of a plant, compare:

- M(q)                       against ``mj_fullM``;
- C(q, q̇) q̇ + G(q)          against ``qfrc_bias`` (RNE at zero acceleration);
- passive(q, q̇)              against ``qfrc_passive`` (springs and dampers);
- M q̈ + C q̇ + G − passive   against ``qfrc_inverse`` from ``mj_inverse``.

Each comparison has a negative control: the same comparison with one analytic parameter
perturbed by 10× the tolerance (relatively, or absolutely when the parameter is 0), which
must fail. The engine is called in one compiled loop (``el_harness.sim.capi``: MuJoCo's C functions from
numba); the analytic side is evaluated over the whole batch at once by the models' compiled
kernels.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from numba import njit

from el_harness.sim import capi, engine
from el_harness.validate.checks import CheckResult, Control, relative_errors
from el_harness.errors import EngineError, InputError
from el_harness.sim.plant import Plant

# All four comparisons are between two double-precision evaluations of the same closed-form
# quantities (CRB/RNE against the analytic formulas, 1e-9 kg m² tip inertia included), so only
# rounding separates them: ~1e-15 relative on O(1–100) magnitudes. 1e-10 leaves five orders
# for rounding yet sits below the smallest modelled effect (the 1e-9 inertia, 2e-10 of |M|).
TOLERANCE = 1e-10
TOLERANCE_REASON = ("rounding-only difference (~1e-15) with 5 orders of margin, below the "
                    "1e-9 kg m² tip inertia so a missing term fails")
FLOOR = 1.0
MJ_MAXVAL = 1e10  # mjMAXVAL: MuJoCo resets a state beyond this  # SI unit of each quantity: below 1 N (N m, kg m²) errors count absolutely.


@dataclasses.dataclass(frozen=True)
class EngineSamples:
    """Engine quantities at sampled states, arrays of shape (n, nv[, nv])."""

    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    M: np.ndarray
    bias: np.ndarray
    passive: np.ndarray
    inverse: np.ndarray


def sample_states(plant: Plant, n: int, seed: int):
    """Seeded uniform states within the module's ``SAMPLE_SCALE`` (q, q̇, q̈ half-ranges)."""
    rng = np.random.default_rng(seed)
    sq, sv, sa = plant.module.SAMPLE_SCALE
    nv = plant.nv
    return (rng.uniform(-sq, sq, (n, nv)), rng.uniform(-sv, sv, (n, nv)),
            rng.uniform(-sa, sa, (n, nv)))


def engine_samples(plant: Plant, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray) -> EngineSamples:
    """Evaluates the engine at every state: ``mj_forward`` + ``mj_fullM`` + ``mj_inverse``.

    Raises:
      InputError: a state is non-finite or beyond MuJoCo's 1e10 limit (the engine would
        silently produce NaN or reset).
      EngineError: MuJoCo warned, or produced a non-finite quantity.
    """
    for name, arr in (("qpos", qpos), ("qvel", qvel), ("qacc", qacc)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"cross-check states: {name} holds non-finite values")
        if np.abs(arr).max(initial=0.0) > MJ_MAXVAL:
            raise InputError(f"cross-check states: |{name}| exceeds MuJoCo's limit 1e10")
    model = plant.model
    data = mujoco.MjData(model)
    n, nv = qpos.shape
    M = np.empty((n, nv, nv))
    bias = np.empty((n, nv))
    passive = np.empty((n, nv))
    inverse = np.empty((n, nv))
    before = engine.warning_counts(data)
    _engine_loop(capi.MJ_FORWARD, capi.MJ_INVERSE, capi.MJ_FULLM, capi.address(model),
                 capi.address(data), np.ascontiguousarray(qpos), np.ascontiguousarray(qvel),
                 np.ascontiguousarray(qacc), data.qpos, data.qvel, data.qacc, data.qfrc_bias,
                 data.qfrc_passive, data.qfrc_inverse, M, bias, passive, inverse)
    engine.raise_on_warnings(data, before, "the dynamics cross-check")
    for name, arr in (("M", M), ("qfrc_bias", bias), ("qfrc_passive", passive), ("qfrc_inverse", inverse)):
        if not np.all(np.isfinite(arr)):
            raise EngineError(f"the engine returned non-finite {name} during the cross-check")
    return EngineSamples(qpos, qvel, qacc, M, bias, passive, inverse)


@njit(cache=True, error_model="numpy")
def _engine_loop(forward, inverse_fn, fullM, mp, dp, qpos, qvel, qacc, d_qpos, d_qvel, d_qacc,
                 d_bias, d_passive, d_inverse, M, bias, passive, inverse):
    """The engine side of the cross-check, compiled: per state mj_forward, mj_fullM, mj_inverse."""
    n, nv = qpos.shape
    for i in range(n):
        for j in range(nv):
            d_qpos[j] = qpos[i, j]
            d_qvel[j] = qvel[i, j]
        capi.call2(forward, mp, dp)
        capi.call3(fullM, mp, dp, M[i].ctypes.data)
        for j in range(nv):
            bias[i, j] = d_bias[j]
            passive[i, j] = d_passive[j]
            d_qacc[j] = qacc[i, j]
        capi.call2(inverse_fn, mp, dp)
        for j in range(nv):
            inverse[i, j] = d_inverse[j]


def analytic_terms(plant: Plant, params, s: EngineSamples) -> dict[str, np.ndarray]:
    """The analytic counterparts of each engine quantity, over the whole batch."""
    M, c, g, p = plant.module.terms(s.qpos, s.qvel, params)
    inverse = np.einsum("nij,nj->ni", M, s.qacc) + c + g - p
    return {"mass_matrix": M, "bias": c + g, "passive": p, "inverse_dynamics": inverse}


COMPARISONS = (
    ("mass_matrix", "M", "M(q) vs mj_fullM"),
    ("bias", "bias", "C(q,q̇)q̇ + G(q) vs qfrc_bias"),
    ("passive", "passive", "passive(q,q̇) vs qfrc_passive"),
    ("inverse_dynamics", "inverse", "M q̈ + C q̇ + G − passive vs mj_inverse"),
)


def perturbed(params, name: str, tolerance: float):
    """``params`` with one field moved by 10× the tolerance (relative, or absolute at 0)."""
    value = getattr(params, name)
    new = value * (1 + 10 * tolerance) if value != 0 else 10 * tolerance
    return params.replace(**{name: new})


def compare(plant: Plant, s: EngineSamples) -> list[CheckResult]:
    """The four engine comparisons, each with its negative control."""
    results = []
    nominal = analytic_terms(plant, plant.params, s)
    controls = {}  # one analytic evaluation per perturbed parameter
    for name, field, what in COMPARISONS:
        expected = getattr(s, field)
        abs_err, rel_err = relative_errors(nominal[name], expected, FLOOR)
        pname = plant.module.NEGATIVE_CONTROL_PARAM[name]
        if pname not in controls:
            controls[pname] = analytic_terms(plant, perturbed(plant.params, pname, TOLERANCE), s)
        bad = controls[pname][name]
        c_abs, c_rel = relative_errors(bad, expected, FLOOR)
        control = Control(f"{pname} perturbed by 10x tolerance", c_abs, c_rel,
                          failed=not c_rel <= TOLERANCE)
        results.append(CheckResult(name=name, max_abs_error=abs_err, max_rel_error=rel_err,
                                   tolerance=TOLERANCE, reason=TOLERANCE_REASON,
                                   within_tolerance=rel_err <= TOLERANCE, control=control,
                                   samples=s.qpos.shape[0], extra={"what": what}))
    return results
