"""The result of one check, the model's own scales, and errors relative to them.

A check passes only when its error is within tolerance *and* its negative control (the same
check applied to a deliberately wrong input) fails. A negative control that passes means
the check cannot detect the error it exists for, so the check itself is reported failed.

Every tolerance is relative to a magnitude of the model itself (max |M| over the samples, the
largest generalized force at the sampled states, the largest power along a trajectory), never
to an absolute floor: a 1 g arm and a 100 kg arm are checked alike. The detection threshold of
a check is its tolerance times that scale (``CheckResult.threshold``, in the quantity's unit);
each negative control is a perturbation of ``CONTROL_MULTIPLE`` × that threshold.

``probe_scales`` derives the cross-check's sample ranges and the probe forces (power balance,
accuracy study) from the model's masses, lengths, inertias, limits, stiffness, damping and
gravity (``derived_scales``); a model module's ``SAMPLE_SCALE`` / ``FORCE_SCALE`` override
them, as values for the module's own nominal MJCF, carried to a scaled or edited model by the
ratio of its derived scales to the nominal model's (so the paper's models keep exactly their
inputs at nominal size and scale with a variant).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import mujoco
import numpy as np
from numba import njit

from el_harness.numfmt import num, nums

EPS = float(np.finfo(float).eps)
CONTROL_MULTIPLE = 2.0
"""A negative control moves the checked quantity by this multiple of the check's detection
threshold: twice the smallest change the check can see, so a check that passes its nominal
comparison must fail its control, whatever the model's scale."""


@dataclasses.dataclass(frozen=True)
class Control:
    """A negative control: what was broken and the error the check then measured."""

    description: str
    max_abs_error: float
    max_rel_error: float
    failed: bool
    """True when the check rejected the broken input, as it must."""


@dataclasses.dataclass(frozen=True)
class CheckResult:
    name: str
    max_abs_error: float
    max_rel_error: float
    tolerance: float
    """Relative tolerance: the largest error allowed, divided by ``scale``."""
    reason: str
    within_tolerance: bool
    control: Control
    samples: int
    extra: dict = dataclasses.field(default_factory=dict)
    scale: float = math.nan
    """The model's own magnitude the errors are relative to (in ``unit``)."""
    unit: str = ""
    derivation: str = ""
    """How the tolerance was derived, with the numbers (one line)."""

    @property
    def threshold(self) -> float:
        """Detection threshold in the quantity's unit: tolerance × scale."""
        return self.tolerance * self.scale

    @property
    def passed(self) -> bool:
        return self.within_tolerance and self.control.failed

    def to_json(self) -> dict:
        return {
            "max_abs_error": self.max_abs_error,
            "max_rel_error": self.max_rel_error,
            "tolerance": self.tolerance,
            "tolerance_derivation": self.derivation,
            "threshold": self.threshold,
            "scale": self.scale,
            "unit": self.unit,
            "reason": self.reason,
            "passed": self.passed,
            "within_tolerance": self.within_tolerance,
            "samples": self.samples,
            "negative_control": dataclasses.asdict(self.control),
            **self.extra,
        }


# --- one rule for a quantity that is identically zero -------------------------------------
# A compared quantity can be zero at every sampled state on both sides: the bias forces of a
# slide with gravity across its axis (or off), which no body's inertia and no twin parameter
# reaches. The comparison is then exact (zero against zero) and still catches a bug, a side
# that puts a force where the other has none; but no parameter of the model moves the
# quantity, so a control sized from a parameter's response cannot be built. Both paths (the
# twin against the engine, and either against Pinocchio) apply ``zero_quantity_control``
# where their own control cannot be built: the check is reported, and passes only when both
# sides are zero to within the detection threshold at every state (errors below it pass any
# check, so this admits nothing the comparison itself would reject); its negative control is
# absolute, CONTROL_MULTIPLE × the detection threshold added to one side at every state, which
# the check must reject; and a note says so. A passing check (exit 0) rather than a note: a
# user who turns gravity off expects the bias comparison to be reported and to pass, and it
# did compare, exactly; a note would read as "not compared" and drop the check that catches a
# spurious force. The rule needs a nonzero threshold: a check scaled by the quantity's own
# magnitude (the Pinocchio path's springs and dampers, in a model without any) has none, and
# its control would not fail.
ZERO_NOTE = "identically 0 at every sampled state on both sides"


def zero_quantity_control(name: str, perturbed: np.ndarray, other: np.ndarray, threshold,
                          tolerance: float, measure, labels: tuple[str, str]):
    """The rule above, for a check whose own control cannot be built: (the absolute control,
    the note), or None when either side is not zero at the check's resolution (then the check
    has no control and fails).

    Args:
      perturbed, other: the two sides (n, ...); the control adds to ``perturbed``.
      threshold: the detection threshold, a number or one per state (n,).
      measure: ``measure(bad) -> (max abs error, max relative error)`` of the check with
        ``perturbed`` replaced by ``bad``.
      labels: names of (perturbed, other) for the note ("the twin", "the engine", "Pinocchio").
    """
    n = perturbed.shape[0]
    if n == 0:
        return None
    thr = np.broadcast_to(np.asarray(threshold, dtype=np.float64), (n,))
    for side in (perturbed, other):
        peak = np.abs(np.asarray(side, dtype=np.float64)).reshape(n, -1).max(axis=1, initial=0.0)
        if not np.all(peak <= thr):  # a NaN is not zero either
            return None
    bad = np.array(perturbed, dtype=np.float64)
    bad.reshape(n, -1)[:, 0] += CONTROL_MULTIPLE * thr
    c_abs, c_rel = measure(bad)
    desc = (f"{CONTROL_MULTIPLE:g} × the detection threshold added to {labels[0]}'s {name} "
            f"(absolute: it is 0 on both sides, see the note)")
    note = (f"{name} {ZERO_NOTE} ({labels[0]} and {labels[1]}, to within the detection threshold): "
            f"compared exactly, passes only so; no parameter moves it, so its negative control is "
            f"absolute ({CONTROL_MULTIPLE:g} × the detection threshold added to {labels[0]}'s {name})")
    return Control(desc, c_abs, c_rel, failed=not c_rel <= tolerance), note


def scaled_errors(actual: np.ndarray, expected: np.ndarray, scale: float) -> tuple[float, float]:
    """Max absolute error over a batch and that error relative to ``scale`` (no floor).

    ``scale`` is a magnitude of the model (e.g. max |M| over the samples). A non-finite value
    on either side gives (inf, inf); a zero scale gives a relative error of 0 when the error
    is 0 too, and inf otherwise.
    """
    err = max_abs_difference(actual, expected)
    if not math.isfinite(err):
        return math.inf, math.inf
    if scale > 0:
        return err, err / scale
    return err, (0.0 if err == 0 else math.inf)


def max_abs_difference(actual: np.ndarray, expected: np.ndarray) -> float:
    """max |actual − expected| over every entry (0 for none); inf when either side holds a
    non-finite value."""
    a = np.asarray(actual, dtype=np.float64)
    e = np.asarray(expected, dtype=np.float64)
    if a.shape != e.shape:
        a, e = np.broadcast_arrays(a, e)
    return _max_abs_difference(np.ascontiguousarray(a).reshape(-1), np.ascontiguousarray(e).reshape(-1))


@njit(cache=True, error_model="numpy")
def _max_abs_difference(a, e):
    """max |a − e| in one pass (the cross-check's batches are large); inf at a non-finite entry."""
    m = 0.0
    for i in range(a.shape[0]):
        x, y = a[i], e[i]
        if not (math.isfinite(x) and math.isfinite(y)):
            return math.inf
        d = abs(x - y)
        if d > m:
            m = d
    return m


def units(model: mujoco.MjModel) -> dict[str, str]:
    """Units of the generalized quantities: inertia, force, coordinate, velocity."""
    kinds = {int(model.jnt_type[model.dof_jntid[j]]) for j in range(model.nv)}
    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    if kinds == {hinge}:
        return {"M": "kg m²", "force": "N m", "q": "rad", "v": "rad/s", "a": "rad/s²"}
    if kinds == {slide}:
        return {"M": "kg", "force": "N", "q": "m", "v": "m/s", "a": "m/s²"}
    return {"M": "SI", "force": "SI", "q": "SI", "v": "SI", "a": "SI"}


@dataclasses.dataclass(frozen=True)
class Scales:
    """The magnitudes the checks probe a model at, per dof, each with how it was obtained."""

    q_low: np.ndarray
    q_high: np.ndarray
    """Sample range of each coordinate (rad or m)."""
    v_half: np.ndarray
    a_half: np.ndarray
    """Half-ranges of the sampled velocities and accelerations."""
    force: np.ndarray
    """Amplitude of the open-loop probe forces per dof (N m or N)."""
    omega: float
    """The model's characteristic rate [1/s] (derived, before any override)."""
    length: float
    """The model's characteristic length [m] (derived)."""
    derivation: dict
    """"samples", "force", "omega", "length" -> one line each."""

    @property
    def rate(self) -> float:
        """The sampling's rate [1/s]: max over dofs of velocity half-range / coordinate half-range."""
        return float(np.max(self.v_half / (0.5 * (self.q_high - self.q_low))))

    def to_json(self) -> dict:
        return {"q_low": self.q_low.tolist(), "q_high": self.q_high.tolist(),
                "v_half": self.v_half.tolist(), "a_half": self.a_half.tolist(),
                "force": self.force.tolist(), "omega": self.omega, "length": self.length,
                "rate": self.rate, "derivation": dict(self.derivation)}


def _subtree(model: mujoco.MjModel, body: int) -> list[int]:
    out = []
    for b in range(1, model.nbody):
        a = b
        while a > 0 and a != body:
            a = int(model.body_parentid[a])
        if a == body:
            out.append(b)
    return out


def derived_scales(model: mujoco.MjModel) -> Scales:
    """Sample ranges and probe forces from the model's own magnitudes (hinge and slide joints).

    At the reference pose qpos0, per dof j: the inertia M_jj (``mj_fullM``, armature included);
    the characteristic length L (the largest distance of a body's centre of mass from a hinge
    axis moving it; MuJoCo's ``stat.extent`` for a model without such a lever, e.g. slides); the
    largest gravity force G_j = |g| Σ m_b r_b (hinge, r_b the lever) or |g·axis| Σ m_b (slide);
    the rate ω = max(√(G_j / (M_jj q_j)), √(k_j / M_jj), b_j / M_jj) with q_j = 1 rad (hinge) or
    L (slide), the fastest of gravity, joint stiffness and damping (for a model with none of
    them, 1/(1000 timesteps)). Then: coordinates within the joint range, or ±π (hinge) / ±L
    (slide); velocities ±ω q_half; accelerations ±ω² q_half; probe force M_jj ω² q_j.
    """
    if model.nv != model.njnt or np.any((model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE)
                                        & (model.jnt_type != mujoco.mjtJoint.mjJNT_SLIDE)):
        raise ValueError("derived_scales handles hinge and slide joints only")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    Mjj = np.diag(M).copy()
    nv = model.nv
    hinge = np.array([model.jnt_type[model.dof_jntid[j]] == mujoco.mjtJoint.mjJNT_HINGE for j in range(nv)])
    gnorm = float(np.linalg.norm(model.opt.gravity))
    lever = 0.0
    G = np.zeros(nv)
    for j in range(nv):
        jnt = int(model.dof_jntid[j])
        bodies = _subtree(model, int(model.jnt_bodyid[jnt]))
        axis, anchor = data.xaxis[jnt], data.xanchor[jnt]
        if hinge[j]:
            for b in bodies:
                d = data.xipos[b] - anchor
                r = float(np.linalg.norm(d - (d @ axis) * axis))
                lever = max(lever, r)
                G[j] += gnorm * float(model.body_mass[b]) * r
        else:
            G[j] = abs(float(model.opt.gravity @ axis)) * float(sum(model.body_mass[b] for b in bodies))
    if lever > 0:
        length, length_why = lever, f"L = {num(lever)} m, the largest centre-of-mass distance from a hinge axis"
    else:
        length = float(model.stat.extent)
        length_why = f"L = {num(length)} m, MuJoCo's stat.extent (no hinge lever in the model)"
    qc = np.where(hinge, 1.0, length)
    stiff = np.array([model.jnt_stiffness[model.dof_jntid[j]] for j in range(nv)])
    rates = {"gravity": float(np.sqrt(np.max(G / (Mjj * qc)))),
             "stiffness": float(np.sqrt(np.max(stiff / Mjj))),
             "damping": float(np.max(model.dof_damping / Mjj))}
    source = max(rates, key=rates.get)
    omega = rates[source]
    if omega > 0:
        omega_why = (f"ω = {num(omega)}/s from {source} (gravity {num(rates['gravity'])}, stiffness "
                     f"{num(rates['stiffness'])}, damping {num(rates['damping'])}; M_jj = "
                     f"{nums(Mjj)})")
    else:
        omega = 1.0 / (1000.0 * float(model.opt.timestep))
        omega_why = f"ω = {num(omega)}/s = 1/(1000 timesteps): no gravity, stiffness or damping"
    lo, hi = np.empty(nv), np.empty(nv)
    for j in range(nv):
        jnt = int(model.dof_jntid[j])
        if model.jnt_limited[jnt]:
            lo[j], hi[j] = model.jnt_range[jnt]
        else:
            half = math.pi if hinge[j] else length
            lo[j], hi[j] = -half, half
    half = 0.5 * (hi - lo)
    u = units(model)
    samples_why = (f"q within the joint ranges or ±π rad (hinge) / ±L (slide); q̇ ±ω·q_half, "
                   f"q̈ ±ω²·q_half: q̇ half-range {nums(omega * half)} {u['v']}")
    force = Mjj * omega ** 2 * qc
    force_why = (f"M_jj ω² q_j (q_j = 1 rad or L): {nums(force)} {u['force']}")
    return Scales(lo, hi, omega * half, omega ** 2 * half, force, omega, length,
                  {"samples": samples_why, "force": force_why, "omega": omega_why, "length": length_why})


@functools.lru_cache(maxsize=8)
def _nominal_scales(module_name: str, xml_path: str) -> Scales:
    from el_harness.models import base

    return derived_scales(base.compile_path(xml_path))


def probe_scales(plant) -> Scales:
    """The sample ranges and probe forces the checks use on ``plant``.

    Derived from the model (``derived_scales``) unless the model module sets ``SAMPLE_SCALE``
    (q, q̇, q̈ half-ranges) or ``FORCE_SCALE`` (probe-force amplitude). Such a value is the
    module's choice for its own nominal MJCF (``XML_PATH``); on another model with the same
    twin (a variant, a user's MJCF) it is multiplied per dof by the ratio of that model's
    derived scale to the nominal model's, so it keeps its meaning at every size (ratio 1, the
    value itself, on the nominal model).
    """
    d = derived_scales(plant.model)
    module = plant.module
    sample = getattr(module, "SAMPLE_SCALE", None)
    force = getattr(module, "FORCE_SCALE", None)
    if sample is None and force is None:
        return d
    nominal = None
    xml = getattr(module, "XML_PATH", None)
    if xml is not None:
        nom = _nominal_scales(module.__name__, str(xml))
        if nom.force.shape == d.force.shape:
            nominal = nom
    why = dict(d.derivation)
    q_low, q_high, v_half, a_half, f = d.q_low, d.q_high, d.v_half, d.a_half, d.force
    name = module.__name__.rsplit(".", 1)[-1]
    if sample is not None:
        sq, sv, sa = (float(x) for x in sample)
        if nominal is None:
            rq = rv = ra = np.ones(plant.nv)
            why["samples"] = f"{name}.SAMPLE_SCALE ({nums(sample)}) (fixed)"
        else:
            rq = (d.q_high - d.q_low) / (nominal.q_high - nominal.q_low)
            rv, ra = d.v_half / nominal.v_half, d.a_half / nominal.a_half
            why["samples"] = (f"{name}.SAMPLE_SCALE (±{num(sq)}, ±{num(sv)}, ±{num(sa)}) of its nominal model, × this "
                              f"model's derived ranges / nominal: q {_ratios(rq)}, q̇ {_ratios(rv)}, q̈ {_ratios(ra)}")
        q_high = sq * rq
        q_low = -q_high
        v_half, a_half = sv * rv, sa * ra
    if force is not None:
        if nominal is None:
            f = np.full(plant.nv, float(force))
            why["force"] = f"{name}.FORCE_SCALE {num(float(force))} (fixed)"
        else:
            r = d.force / nominal.force
            f = float(force) * r
            why["force"] = (f"{name}.FORCE_SCALE {num(float(force))} of its nominal model × derived force / nominal "
                            f"{_ratios(r)} = {nums(f)} {units(plant.model)['force']}")
    return Scales(q_low, q_high, v_half, a_half, f, d.omega, d.length, why)


def _ratios(r: np.ndarray) -> str:
    r = np.asarray(r, dtype=float)
    return num(r[0]) if np.all(r == r[0]) else f"({nums(r)})"
