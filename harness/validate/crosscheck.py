"""Analytic dynamics against the engine at sampled states.

For N seeded random states (q, q̇, q̈) of a plant, compare:

- M(q)                       against ``mj_fullM``;
- C(q, q̇) q̇ + G(q)          against ``qfrc_bias`` (RNE at zero acceleration);
- passive(q, q̇)              against ``qfrc_passive`` (springs and dampers);
- M q̈ + C q̇ + G − passive   against ``qfrc_inverse`` from ``mj_inverse``.

Errors are relative to the model's own magnitudes: M's to max |M| over the samples, the
forces' to the largest generalized force at the sampled states (|M q̈|, |qfrc_bias|,
|qfrc_passive|, |qfrc_inverse|). Each comparison has a negative control: one analytic
parameter moved just enough to change the compared quantity by ``CONTROL_MULTIPLE`` (2) ×
the check's detection threshold (tolerance × scale), which must fail; a quantity that is zero
on both sides and that no parameter moves gets the absolute control of the rule both this
and the Pinocchio comparison follow (``checks.zero_quantity_control``). The engine is called
in one compiled loop (``el_harness.sim.capi``: MuJoCo's C functions from numba); the analytic
side is evaluated over the whole batch at once by the models' compiled kernels.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

from el_harness.numfmt import num
from el_harness.sim import capi, engine
from el_harness.validate import checks
from el_harness.validate.checks import CheckResult, Control, scaled_errors
from el_harness.errors import EngineError, InputError
from el_harness.sim.plant import Plant
from el_harness.models import contract as model_contract

# All four comparisons are between two double-precision evaluations of the same closed-form
# quantities (CRB/RNE against the analytic formulas, the 1e-9 kg m² tip inertia included), so
# only rounding separates them. Relative to the quantity's largest magnitude over the samples
# that is a few eps: measured ≤ 3 eps (6.8e-16) for M, bias and inverse on the arm and the car
# from 1 g / 5 cm to 100 kg / 5 m (tests/test_scaled_models.py). 1000 eps (2.2e-13) leaves two
# orders for MJCFs that compose bodies differently (rotated frames, composite links) and still
# sees 2.2e-13 of the model's own scale: the paper arm's 1e-9 kg m² tip inertia (2e-10 of max
# |M|) and an unmodelled armature of 0.1 % at any scale.
TOLERANCE_EPS = 1000.0
TOLERANCE = TOLERANCE_EPS * checks.EPS
TOLERANCE_REASON = ("rounding-only difference (measured ≤ 3 eps of the model's own scale at every "
                    "size) with two orders of margin; sees 2.2e-13 of that scale")
MJ_MAXVAL = 1e10  # mjMAXVAL: MuJoCo resets a state beyond this.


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


def sample_states(plant: Plant, n: int, seed: int, scales: checks.Scales | None = None):
    """Seeded uniform states within the plant's probe scales (``checks.probe_scales``): q in
    its sample range, q̇ and q̈ within their half-ranges, per dof."""
    sc = checks.probe_scales(plant) if scales is None else scales
    rng = np.random.default_rng(seed)
    return (_uniform(rng, sc.q_low, sc.q_high, n), _uniform(rng, -sc.v_half, sc.v_half, n),
            _uniform(rng, -sc.a_half, sc.a_half, n))


def _uniform(rng: np.random.Generator, low: np.ndarray, high: np.ndarray, n: int) -> np.ndarray:
    """(n, nv) draws uniform in [low_j, high_j) per column: the numbers ``rng.uniform(low, high,
    (n, nv))`` gives (low + (high − low) · u on the same stream of u, in the same order), one
    column at a time instead of through uniform's per-element broadcasting of the bounds."""
    out = rng.random((n, low.shape[0]))
    for j in range(low.shape[0]):
        col = out[:, j]
        col *= high[j] - low[j]
        col += low[j]
    return out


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
    _engine_loop(EngineCalls(capi.MJ_FORWARD, capi.MJ_INVERSE, capi.MJ_FULLM, capi.address(model), capi.address(data)),
                 States(np.ascontiguousarray(qpos), np.ascontiguousarray(qvel), np.ascontiguousarray(qacc)),
                 DataViews(data.qpos, data.qvel, data.qacc, data.qfrc_bias, data.qfrc_passive, data.qfrc_inverse),
                 Quantities(M, bias, passive, inverse))
    engine.raise_on_warnings(data, before, "the dynamics cross-check")
    for name, arr in (("M", M), ("qfrc_bias", bias), ("qfrc_passive", passive), ("qfrc_inverse", inverse)):
        if not np.all(np.isfinite(arr)):
            raise EngineError(f"the engine returned non-finite {name} during the cross-check")
    return EngineSamples(qpos, qvel, qacc, M, bias, passive, inverse)


class EngineCalls(NamedTuple):
    """MuJoCo's C functions and the model and data they run on, as raw addresses (``capi``)."""

    forward: int
    inverse: int
    full_m: int
    model: int
    data: int


class States(NamedTuple):
    """The sampled states, (n, nv) each."""

    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray


class DataViews(NamedTuple):
    """The MjData arrays the loop writes the state into and reads the results from, (nv,) each."""

    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    qfrc_bias: np.ndarray
    qfrc_passive: np.ndarray
    qfrc_inverse: np.ndarray


class Quantities(NamedTuple):
    """The engine quantities per state: M (n, nv, nv), the forces (n, nv)."""

    M: np.ndarray
    bias: np.ndarray
    passive: np.ndarray
    inverse: np.ndarray


@njit(cache=True, error_model="numpy")
def _engine_loop(calls, states, views, out):
    """The engine side of the cross-check, compiled: per state mj_forward, mj_fullM, mj_inverse."""
    n, nv = states.qpos.shape
    for i in range(n):
        for j in range(nv):
            views.qpos[j] = states.qpos[i, j]
            views.qvel[j] = states.qvel[i, j]
        capi.call2(calls.forward, calls.model, calls.data)
        capi.call3(calls.full_m, calls.model, calls.data, out.M[i].ctypes.data)
        for j in range(nv):
            out.bias[i, j] = views.qfrc_bias[j]
            out.passive[i, j] = views.qfrc_passive[j]
            views.qacc[j] = states.qacc[i, j]
        capi.call2(calls.inverse, calls.model, calls.data)
        for j in range(nv):
            out.inverse[i, j] = views.qfrc_inverse[j]


def analytic_terms(plant: Plant, params, s: EngineSamples, only: str | None = None) -> dict[str, np.ndarray]:
    """The analytic counterparts of each engine quantity, over the whole batch (``only``: just
    that one, for the negative controls)."""
    M, c, g, p = plant.module.terms(s.qpos, s.qvel, params)
    if only == "mass_matrix":
        return {"mass_matrix": M}
    if only == "passive":
        return {"passive": p}
    if only == "bias":
        return {"bias": c + g}
    inverse = np.einsum("nij,nj->ni", M, s.qacc) + c + g - p
    return {"mass_matrix": M, "bias": c + g, "passive": p, "inverse_dynamics": inverse}


COMPARISONS = (
    ("mass_matrix", "M", "M(q) vs mj_fullM"),
    ("bias", "bias", "C(q,q̇)q̇ + G(q) vs qfrc_bias"),
    ("passive", "passive", "passive(q,q̇) vs qfrc_passive"),
    ("inverse_dynamics", "inverse", "M q̈ + C q̇ + G − passive vs mj_inverse"),
)


# The probe that seeds each control's secant sees a subset of the states: every k-th one
# (the states are independent draws, so a random sample of about PROBE_STATES) and, per
# quantity, the state where it is largest (a parameter that scales a term moves it most where
# it is largest; the sample alone misses the corner maxima of M q̈ + C q̇ + G over q, q̇, q̈).
# The probe only gives the secant its first step: every step after it is evaluated, and
# accepted within 5 % of the target, on all the states, so the subset decides how many
# full-batch evaluations a control costs (one for a linear parameter when the subset holds the
# batch's largest change, else two), never how large the control is.
PROBE_STATES = 1000


@dataclasses.dataclass
class Probe:
    """The probe states of one comparison, shared by its controls, and one analytic
    evaluation there per probed parameter."""

    idx: np.ndarray | None
    """Indices of the probe states; None: every state (a batch under 2 PROBE_STATES)."""
    states: EngineSamples
    terms: dict = dataclasses.field(default_factory=dict)
    """parameter name -> (params, analytic terms at the probe states)."""


def probe(s: EngineSamples, nominal: dict[str, np.ndarray]) -> Probe:
    """The probe states for the controls of ``nominal``'s quantities (module comment)."""
    n = s.qpos.shape[0]
    stride = n // PROBE_STATES
    if stride < 2:
        return Probe(None, s)
    # per quantity, the state of its largest entry
    tops = [int(np.argmax(np.abs(q.reshape(-1)))) // (q.size // n) for q in nominal.values()]
    idx = np.union1d(np.arange(0, n, stride), tops)
    # the analytic side reads the states alone
    return Probe(idx, EngineSamples(s.qpos[idx], s.qvel[idx], s.qacc[idx], None, None, None, None))


def sized_perturbation(plant: Plant, s: EngineSamples, pname: str, quantity: str, base: np.ndarray,
                       target: float, probed: Probe | None = None):
    """``plant.params`` with ``pname`` moved so that the analytic ``quantity`` changes by
    ``target`` (max abs over the samples): (params, their analytic terms, the change).

    A probe (relative 1e-6, or 1 in the parameter's unit when it is 0: only the starting
    point) at the probe states (``probed``, or this quantity's own from ``probe``; every state
    when those show no change) gives the response; secant steps on every state then rescale
    the change until it is within 5 % of ``target`` (one step for the linear parameters the
    models name when the probe states hold the batch's largest change). The change is 0 when
    the parameter does not move the quantity at these samples.
    """
    value = float(getattr(plant.params, pname))
    step = value * 1e-6 if value != 0 else 1.0
    probed = probe(s, {quantity: base}) if probed is None else probed
    if pname not in probed.terms:
        new = dataclasses.replace(plant.params, **{pname: value + step})
        probed.terms[pname] = (new, analytic_terms(plant, new, probed.states))
    new, terms = probed.terms[pname]
    on_all = probed.idx is None
    change = checks.max_abs_difference(terms[quantity], base if on_all else base[probed.idx])
    if not on_all and not (change > 0 and np.isfinite(change)):
        terms = analytic_terms(plant, new, s, only=quantity)  # no change at the probe states
        on_all = True
        change = checks.max_abs_difference(terms[quantity], base)
    if not (change > 0 and np.isfinite(change)):
        return new, terms, 0.0  # not moved at any state (or a non-finite response)
    if on_all and abs(change / target - 1.0) <= 0.05:
        return new, terms, change
    for _ in range(4):
        step = (getattr(new, pname) - value) * target / change
        new = dataclasses.replace(plant.params, **{pname: value + step})
        terms = analytic_terms(plant, new, s, only=quantity)
        change = checks.max_abs_difference(terms[quantity], base)
        if not (change > 0 and np.isfinite(change)):
            return new, terms, 0.0
        if abs(change / target - 1.0) <= 0.05:
            break
    return new, terms, change


def force_scale(plant: Plant, s: EngineSamples) -> float:
    """The largest generalized force at the sampled states: |M q̈|, |bias|, |passive|, |inverse|."""
    Mqacc = np.einsum("nij,nj->ni", s.M, s.qacc)
    return float(max(np.abs(x).max(initial=0.0) for x in (Mqacc, s.bias, s.passive, s.inverse)))


def compare(plant: Plant, s: EngineSamples) -> list[CheckResult]:
    """The four engine comparisons, each with its negative control."""
    results = []
    nominal = analytic_terms(plant, plant.params, s)
    u = checks.units(plant.model)
    scales = {"M": (float(np.abs(s.M).max(initial=0.0)), "max|M|", u["M"]),
              "F": (force_scale(plant, s), "max generalized force", u["force"])}
    probe_json = checks.probe_scales(plant).to_json()
    probed = probe(s, nominal)  # shared by the four controls
    for name, field, what in COMPARISONS:
        # The sample ranges' derivation travels with the first comparison (report and JSON).
        extra = {"what": what, **({"probe_scales": probe_json} if name == "mass_matrix" else {})}
        expected = getattr(s, field)
        scale, scale_name, unit = scales["M" if name == "mass_matrix" else "F"]
        abs_err, rel_err = scaled_errors(nominal[name], expected, scale)
        threshold = TOLERANCE * scale
        derivation = (f"tolerance {num(threshold)} {unit} = {num(TOLERANCE_EPS)} × eps × {scale_name} "
                      f"({num(scale)} {unit})")
        pname = model_contract.option(plant.module, "NEGATIVE_CONTROL_PARAM").get(name)
        target = checks.CONTROL_MULTIPLE * threshold
        change = 0.0
        if pname is not None:
            bad_params, bad_terms, change = sized_perturbation(plant, s, pname, name, nominal[name], target, probed)
        if change > 0:
            bad = bad_terms[name]
            c_abs, c_rel = scaled_errors(bad, expected, scale)
            old, new = getattr(plant.params, pname), getattr(bad_params, pname)
            moved = f"relatively by {num((new - old) / old)}" if old != 0 else f"from 0 to {num(new)}"
            desc = (f"{pname} moved {moved}: changes {name} by {num(change)} {unit} "
                    f"= {num(change / threshold)} × the detection threshold")
            control = Control(desc, c_abs, c_rel, failed=not c_rel <= TOLERANCE)
        else:
            zero = checks.zero_quantity_control(name, nominal[name], expected, threshold, TOLERANCE,
                                                lambda bad: scaled_errors(bad, expected, scale),
                                                ("the twin", "the engine"))
            if zero is not None:  # zero on both sides: the one rule of both paths
                control, extra["note"] = zero
            else:
                desc = (f"{pname} does not change {name} at these samples: no control" if pname is not None
                        else f"the twin names no parameter for the {name} control (NEGATIVE_CONTROL_PARAM): "
                             "no control")
                control = Control(desc, 0.0, 0.0, failed=False)
        results.append(CheckResult(name=name, max_abs_error=abs_err, max_rel_error=rel_err,
                                   tolerance=TOLERANCE, reason=TOLERANCE_REASON,
                                   within_tolerance=rel_err <= TOLERANCE, control=control,
                                   samples=s.qpos.shape[0], extra=extra,
                                   scale=scale, unit=unit, derivation=derivation))
    return results
