"""MuJoCo (and a twin, when there is one) against the Pinocchio reference at sampled states.

Scope per quantity (issue #16):

- always compared: the mass matrix (``mj_fullM``, armature included) and the bias forces
  (``qfrc_bias`` = C q̇ + G), and the Coriolis matrix through the skew identity (Ṁ − 2C skew,
  Ṁ by a 5-point difference of MuJoCo's own M along q̇, C from Pinocchio's
  ``computeCoriolisMatrix``);
- passive: joint springs and dampers (``qfrc_spring``, ``qfrc_damper``) against their defining
  formulas; fluid forces and gravity compensation (``qfrc_fluid``, ``qfrc_gravcomp``) are
  excluded and named in a note (they are not rigid-body dynamics);
- inverse and forward dynamics (``mj_inverse``'s ``qfrc_inverse``, ``mj_forward``'s ``qacc``):
  compared at states where no constraint is active (``nefc == 0``: no contact, joint or tendon
  at a limit, equality, friction loss); the sampler draws further states to find them and
  says when it could not. The generalized forces that are inputs there (the engine's
  ``qfrc_passive``, ``qfrc_actuator``, ``qfrc_applied``) are given to the reference as they are.

Every tolerance is relative to the model's own magnitudes at each state (max |M|, the larger
of |G| and |C q̇|, …), never to an absolute floor; every comparison has a negative control: the
reference with one body's inertia or one armature (or a stiffness/damping) perturbed so that the
error it adds is twice the comparison's detection threshold, which the check must reject. A bias
that is zero on both sides and that no inertia reaches (a slide with gravity across it) follows
the rule the twin cross-check follows too (``checks.zero_quantity_control``): a passing check
with an absolute control and a note.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time

import mujoco
import numpy as np

from el_harness.numfmt import num
from el_harness.errors import ModelError
from el_harness.sim import engine
from el_harness.validate import checks, reference
from el_harness.validate.checks import CheckResult, Control

# --- tolerances, each with its reason -------------------------------------------------------
# Both sides are double-precision recursive algorithms (CRBA, RNEA, ABA over trees of ≤ ~100
# bodies): each entry accumulates O(depth) rounded products, ~depth·ε ≈ 1e-14 of the model's
# own magnitude (measured ≤ ~2e-15 on the dm_control suite, docs/validation.md). 1e-11 leaves
# three orders for deeper trees and ill-scaled inertias while sitting far below any modelling
# difference (a missing armature of 1e-6 of |M| fails).
TOLERANCE = 1e-11
REASON = ("rounding of double-precision CRBA/RNEA (≈ depth·ε ≈ 1e-14 of the scale) "
          "with ≥ 3 orders of margin")
SCALES = {
    "mass_matrix": "max |M| per state",
    "bias": "max(|G|, |C q̇|, max|M|·max|q̇|²) per state (the summands and the velocity products inside C q̇)",
    "passive": "max(|spring|, |damper|) per state",
    "inverse_dynamics": "max(|M q̈|, |C q̇|, |G|, max|M|·max|q̇|², |passive|) per state",
    "forward_dynamics": "|q̈| · cond₂(M) per state (a solve loses cond(M)·ε)",
    "skew": "max(|Ṁ|, |2C|, max|M|·max|q̇|) per state",
}
# Ṁ is a 5-point difference of MuJoCo's M along q̇ with a step of 1e-3 (rad or m) of the largest
# coordinate: truncation ≈ (1e-3)⁴/30·|M⁽⁵⁾| ≈ 3e-14, rounding ≈ ε·|M|/1e-3 ≈ 2e-13 of |Ṁ|·(L/1 rad);
# 1e-8 leaves 3–4 orders for short lever arms.
SKEW_TOLERANCE = 1e-8
SKEW_REASON = ("5-point difference of MuJoCo's M, step 1e-3 of the largest coordinate: "
               "truncation ≈ 3e-14, rounding ≈ 2e-13 relative; ≥ 3 orders of margin")
SKEW_STEP = 1e-3
CONTROL_FACTOR = 2.0  # negative controls add twice the detection threshold
MAX_DRAW_ROUNDS = 10  # the sampler draws at most 10·N states looking for constraint-free ones

TINY = np.finfo(float).tiny  # a zero scale: only an exact zero error passes


@dataclasses.dataclass(frozen=True)
class EngineStates:
    """The engine at sampled states (arrays over states)."""

    qpos: np.ndarray
    qvel: np.ndarray
    M: np.ndarray
    bias: np.ndarray
    spring: np.ndarray
    damper: np.ndarray
    Mdot: np.ndarray
    # constraint-free states (possibly from further draws) for inverse/forward dynamics
    free_qpos: np.ndarray
    free_qvel: np.ndarray
    free_qacc: np.ndarray
    inverse: np.ndarray
    passive: np.ndarray
    tau: np.ndarray
    """applied + actuator + passive: the generalized force of the forward comparison."""
    forward: np.ndarray
    drawn: int
    constrained_first: int


# --- sampling -------------------------------------------------------------------------------

def sample_scales(model: mujoco.MjModel) -> tuple[float, float]:
    """(length L [m], rate ω [1/s]) from the model: its extent and the pendulum rate √(|g|/L)
    (1/s without gravity)."""
    L = float(model.stat.extent) if model.stat.extent > 0 else 1.0
    g = float(np.linalg.norm(model.opt.gravity))
    return L, (math.sqrt(g / L) if g > 0 else 1.0)


def draw_states(model: mujoco.MjModel, n: int, rng: np.random.Generator):
    """n random (qpos, qvel, qacc): joints within their ranges (limited) or a full turn / ±L,
    unit quaternions uniform on the sphere (ball limits respected), velocities ±2ω (±2ωL for
    lengths), accelerations ±4ω² (±4ω²L)."""
    J = mujoco.mjtJoint
    L, w = sample_scales(model)
    qpos = np.tile(model.qpos0, (n, 1))
    qvel = np.empty((n, model.nv))
    qacc = np.empty((n, model.nv))
    for j in range(model.njnt):
        a, d, t = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]), int(model.jnt_type[j])
        lim = bool(model.jnt_limited[j])
        lo, hi = model.jnt_range[j]
        if t == J.mjJNT_HINGE:
            qpos[:, a] = rng.uniform(lo, hi, n) if lim else rng.uniform(-math.pi, math.pi, n)
            kinds = "r"
        elif t == J.mjJNT_SLIDE:
            qpos[:, a] = rng.uniform(lo, hi, n) if lim else model.qpos0[a] + rng.uniform(-L, L, n)
            kinds = "l"
        elif t == J.mjJNT_BALL:
            qpos[:, a:a + 4] = _random_quats(rng, n, hi if lim else None)
            kinds = "rrr"
        else:
            qpos[:, a:a + 3] = model.qpos0[a:a + 3] + rng.uniform(-L, L, (n, 3))
            qpos[:, a + 3:a + 7] = _random_quats(rng, n, None)
            kinds = "lllrrr"
        for k, kind in enumerate(kinds):
            s = L if kind == "l" else 1.0
            qvel[:, d + k] = rng.uniform(-2 * w * s, 2 * w * s, n)
            qacc[:, d + k] = rng.uniform(-4 * w * w * s, 4 * w * w * s, n)
    return qpos, qvel, qacc


def _random_quats(rng, n, max_angle):
    if max_angle is None:
        q = rng.normal(size=(n, 4))
        return q / np.linalg.norm(q, axis=1, keepdims=True)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    ang = rng.uniform(0, max_angle, n)
    return np.column_stack([np.cos(ang / 2), axis * np.sin(ang / 2)[:, None]])


def engine_states(model: mujoco.MjModel, n: int, seed: int) -> EngineStates:
    """The engine at n seeded states, and at up to n constraint-free ones for the dynamics.

    M, the bias, springs and dampers (which no constraint changes) are read from a copy of the
    model with contacts and constraints disabled, so an interpenetrating random state cannot
    overflow MuJoCo's constraint arena; the inverse/forward comparison runs the model as it is,
    at states where it has no active constraint (a state MuJoCo cannot solve counts as
    constrained).

    Raises:
      EngineError: MuJoCo warned.
    """
    rng = np.random.default_rng(seed)
    free_model = copy.copy(model)
    free_model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    fdata = mujoco.MjData(free_model)
    data = mujoco.MjData(model)
    before_f = engine.warning_counts(fdata)
    nv = model.nv
    qpos, qvel, qacc = draw_states(model, n, rng)
    M = np.zeros((n, nv, nv))
    Mdot = np.zeros((n, nv, nv))
    bias, spring, damper = (np.empty((n, nv)) for _ in range(3))
    tmp = np.zeros((nv, nv))
    Ms = np.zeros((4, nv, nv))
    for i in range(n):
        fdata.qpos[:] = qpos[i]
        fdata.qvel[:] = qvel[i]
        mujoco.mj_forward(free_model, fdata)
        mujoco.mj_fullM(free_model, fdata, M[i])
        bias[i] = fdata.qfrc_bias
        spring[i] = fdata.qfrc_spring
        damper[i] = fdata.qfrc_damper
        # Ṁ along q̇: 5-point difference of MuJoCo's own M (position stage only).
        vmax = float(np.abs(qvel[i]).max())
        h = SKEW_STEP / vmax if vmax > 0 else 0.0
        if h > 0:
            for k, j in enumerate((-2, -1, 1, 2)):
                fdata.qpos[:] = qpos[i]
                mujoco.mj_integratePos(free_model, fdata.qpos, qvel[i], j * h)
                mujoco.mj_kinematics(free_model, fdata)
                mujoco.mj_comPos(free_model, fdata)
                mujoco.mj_makeM(free_model, fdata)
                mujoco.mj_fullM(free_model, fdata, tmp)
                Ms[k] = tmp
            Mdot[i] = (Ms[0] - 8 * Ms[1] + 8 * Ms[2] - Ms[3]) / (12 * h)
    engine.raise_on_warnings(fdata, before_f, "the reference comparison")
    free = {k: [] for k in ("qpos", "qvel", "qacc", "inverse", "passive", "tau", "forward")}
    found, drawn, constrained_first = 0, 0, 0
    before = engine.warning_counts(data)
    for rnd in range(MAX_DRAW_ROUNDS):
        qpos_r, qvel_r, qacc_r = draw_states(model, n, rng) if rnd else (qpos, qvel, qacc)
        drawn += n
        for i in range(n):
            data.qpos[:] = qpos_r[i]
            data.qvel[:] = qvel_r[i]
            data.qfrc_applied[:] = 0.0
            data.ctrl[:] = 0.0
            try:
                mujoco.mj_forward(model, data)
                constrained = data.nefc > 0
                if engine.new_warnings(data, before):  # e.g. CNSTRFULL: too many contacts here
                    before = engine.warning_counts(data)
                    constrained = True
            except mujoco.FatalError:  # e.g. the constraint arena overflows at a deep interpenetration
                data = mujoco.MjData(model)
                before = engine.warning_counts(data)
                constrained = True
            constrained_first += constrained and rnd == 0
            if constrained or found >= n:
                continue
            passive = data.qfrc_passive.copy()
            actuator = data.qfrc_actuator.copy()
            data.qacc[:] = qacc_r[i]
            mujoco.mj_inverse(model, data)
            inv = data.qfrc_inverse.copy()
            data.qfrc_applied[:] = inv
            mujoco.mj_forward(model, data)
            if data.nefc == 0:  # the same state: still constraint-free
                for k, val in (("qpos", qpos_r[i]), ("qvel", qvel_r[i]), ("qacc", qacc_r[i]),
                               ("inverse", inv), ("passive", passive),
                               ("tau", inv + actuator + passive), ("forward", data.qacc.copy())):
                    free[k].append(np.array(val, dtype=float))
                found += 1
        if found >= n:
            break
    engine.raise_on_warnings(data, before, "the reference comparison")
    arr = {k: (np.array(v) if v else np.empty((0, model.nq if k == "qpos" else nv))) for k, v in free.items()}
    return EngineStates(qpos=qpos, qvel=qvel, M=M, bias=bias, spring=spring, damper=damper, Mdot=Mdot,
                        free_qpos=arr["qpos"], free_qvel=arr["qvel"], free_qacc=arr["qacc"],
                        inverse=arr["inverse"], passive=arr["passive"], tau=arr["tau"],
                        forward=arr["forward"], drawn=drawn, constrained_first=int(constrained_first))


# --- comparison machinery --------------------------------------------------------------------

def _per_state(actual: np.ndarray, expected: np.ndarray, scale: np.ndarray) -> tuple[float, float, np.ndarray]:
    n = actual.shape[0]
    d = np.abs(actual - expected).reshape(n, -1).max(axis=1)
    d = np.where(np.isfinite(d), d, np.inf)
    rel = d / np.maximum(scale, TINY)
    rel = np.where(d == 0, 0.0, rel)
    return float(d.max(initial=0.0)), float(rel.max(initial=0.0)), rel


def _amax(x: np.ndarray) -> np.ndarray:
    n = x.shape[0]
    return np.abs(x).reshape(n, -1).max(axis=1) if x.size else np.zeros(n)


def _result(name, what, actual, expected, scale, tol, reason, control_expected, control_desc,
            extra=None, *, zero_labels=None, notes=None) -> CheckResult:
    """The check of ``actual`` against ``expected`` with its control (``control_expected``; None:
    none could be built, and then, with ``zero_labels`` (actual's, expected's), the shared rule
    for a quantity zero on both sides, ``checks.zero_quantity_control``, whose note goes to
    ``notes``)."""
    a, r, _ = _per_state(actual, expected, scale)
    zero = None
    if control_expected is None and zero_labels is not None:
        zero = checks.zero_quantity_control(name, expected, actual, tol * scale, tol,
                                            lambda bad: _per_state(actual, bad, scale)[:2],
                                            (zero_labels[1], zero_labels[0]))
    if zero is not None:
        control, note = zero
        extra = {**(extra or {}), "note": note}
        if notes is not None:
            notes.append(note)
    elif control_expected is None:
        control = Control(control_desc, math.nan, math.nan, failed=False)
    else:
        ca, cr, _ = _per_state(actual, control_expected, scale)
        control = Control(control_desc, ca, cr, failed=not cr <= tol)
    return CheckResult(name=name, max_abs_error=a, max_rel_error=r, tolerance=tol, reason=reason,
                       within_tolerance=r <= tol, control=control, samples=int(actual.shape[0]),
                       extra={"what": what, "scale": SCALES[name], **(extra or {})})


def _size(delta_effect: np.ndarray, scale: np.ndarray, tol: float) -> float:
    """The multiple of a unit perturbation whose added error is CONTROL_FACTOR× the threshold
    at the state where it shows most (the check is linear in it); inf when it shows nowhere."""
    eff = _amax(delta_effect) / np.maximum(scale, TINY)
    top = float(eff.max(initial=0.0))
    return CONTROL_FACTOR * tol / top if top > 0 else math.inf


def _bias_scale(nom, qvel) -> np.ndarray:
    """max(|G|, |C q̇|, max|M|·max|q̇|²) per state: the Coriolis and centrifugal terms are sums of
    inertia × velocity-pair products that can cancel (a body spinning about its own centre of
    mass), and their rounding is ε·|M|·|q̇|² however small the sum."""
    return np.maximum.reduce([_amax(nom.gravity), _amax(nom.bias - nom.gravity), _amax(nom.M) * _amax(qvel) ** 2])


def _perturbed_inertia(ref: reference.Reference, body: int, eps: float):
    pin = reference.import_pinocchio()
    pm = ref.pin_model.copy()
    jp, X = ref.body_joint[body]
    m = ref.mj
    I = reference.pinocchio_inertia(pin, m, body)
    dI = pin.Inertia(eps * I.mass, I.lever, eps * I.inertia)
    pm.inertias[jp] = pm.inertias[jp] + X.act(dI)
    return pm


def _perturbed_armature(ref: reference.Reference, dof: int, delta: float):
    pm = ref.pin_model.copy()
    arm = np.array(pm.armature)
    arm[dof] += delta
    pm.armature = arm
    return pm


def _bias_body(ref: reference.Reference, qpos, qvel, nom, scale, probe: int = 20):
    """The heaviest moving body whose inertia shows in the bias (tried on the first ``probe``
    states, heaviest first: a cart on a horizontal slide shows in none), and the multiple of
    its inertia that adds twice the threshold."""
    bodies = ref.moving_bodies[np.argsort(-ref.mj.body_mass[ref.moving_bodies], kind="stable")]
    p = slice(0, probe)
    for b in bodies:
        unit = reference.evaluate(ref, qpos[p], qvel[p], pin_model=_perturbed_inertia(ref, b, 1.0), what=("bias",))
        if _amax(unit.bias - nom.bias[p]).max(initial=0.0) > 0:
            unit = reference.evaluate(ref, qpos, qvel, pin_model=_perturbed_inertia(ref, b, 1.0), what=("bias",))
            return int(b), _size(unit.bias - nom.bias, scale, TOLERANCE)
    return int(bodies[0]), math.inf


def _body_name(model, b):
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body {b}"


def _dof_name(model, d):
    j = int(model.dof_jntid[d])
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint {j}"
    k = d - int(model.jnt_dofadr[j])
    return name if int(model.jnt_type[j]) in (2, 3) else f"{name}[{k}]"


def _armature_dof(ref: reference.Reference) -> int:
    """The last dof that is not a free joint's linear one (Pinocchio holds its armature)."""
    lin = {d0 + k for _, d0 in ref.free for k in range(3)}
    return max(d for d in range(ref.nv) if d not in lin)


def compare_mass_bias(ref, qpos, qvel, M, bias, nominal=None, label="engine") -> list[CheckResult]:
    """M and bias of ``label`` against the reference, with their negative controls."""
    nom = nominal or reference.evaluate(ref, qpos, qvel)
    out = []
    sM = _amax(nom.M)
    k = _armature_dof(ref)
    delta = CONTROL_FACTOR * TOLERANCE * float(sM.max(initial=0.0))
    ctl = reference.evaluate(ref, qpos, qvel, pin_model=_perturbed_armature(ref, k, delta), what=("M",))
    out.append(_result("mass_matrix", f"M(q): {label} vs Pinocchio CRBA (armature included)", M, nom.M, sM,
                       TOLERANCE, REASON, ctl.M,
                       f"reference armature of {_dof_name(ref.mj, k)} + {num(delta)} "
                       f"(2x tolerance x max|M|)"))
    sb = _bias_scale(nom, qvel)
    b, eps = _bias_body(ref, qpos, qvel, nom, sb)
    if math.isfinite(eps):
        ctl_b = reference.evaluate(ref, qpos, qvel, pin_model=_perturbed_inertia(ref, b, eps), what=("bias",)).bias
        desc = f"reference inertia of body {_body_name(ref.mj, b)!r} scaled by 1 + {num(eps)} (2x threshold)"
    else:
        ctl_b, desc = None, f"scaling body {_body_name(ref.mj, b)!r} changes no bias force: cannot be tested"
    # No inertia reaching a bias force (no gravity along any dof, no velocity coupling: a car
    # on a level slide) leaves both sides zero: the shared rule, as in the twin cross-check.
    notes = []
    out.append(_result("bias", f"C(q,q̇)q̇ + G(q): {label} vs Pinocchio RNEA", bias, nom.bias, sb,
                       TOLERANCE, REASON, ctl_b, desc, zero_labels=(f"the {label}", "Pinocchio"), notes=notes))
    return out, nom, notes


def compare_passive(model, qpos, qvel, spring, damper, label="engine"):
    """Joint springs + dampers against their formulas; (check or None, notes)."""
    notes = []
    excl = reference.passive_exclusions(model)
    if excl:
        return None, [f"passive not compared: the model has {'; '.join(excl)}"]
    if not (np.any(model.jnt_stiffness != 0) or np.any(model.dof_damping != 0)):
        return None, ["passive not compared: the model has no joint springs or dampers "
                      "(nothing a perturbation could show)"]
    rs, rd = reference.passive_terms(model, qpos, qvel)
    scale = np.maximum(_amax(rs), _amax(rd))
    actual = spring + damper
    # Control: the joint whose stiffness (or dof whose damping) shows most, sized linearly.
    best = None
    for j in np.nonzero(model.jnt_stiffness)[0]:
        k = np.zeros(model.njnt)
        k[j] = 1.0
        s1, _ = reference.passive_terms(model, qpos, qvel, stiffness=k, damping=np.zeros(model.nv))
        eps = _size(s1, scale, TOLERANCE)
        if best is None or eps < best[0]:
            best = (eps, "stiffness", j, s1)
    for d in np.nonzero(model.dof_damping)[0]:
        b = np.zeros(model.nv)
        b[d] = 1.0
        _, d1 = reference.passive_terms(model, qpos, qvel, stiffness=np.zeros(model.njnt), damping=b)
        eps = _size(d1, scale, TOLERANCE)
        if best is None or eps < best[0]:
            best = (eps, "damping", d, d1)
    eps, kind, idx, unit = best
    if math.isfinite(eps):
        ctl = rs + rd + eps * unit
        name = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, idx) or f"joint {idx}") if kind == "stiffness" \
            else _dof_name(model, idx)
        desc = f"{kind} of {name} + {num(eps)} in the reference (2x threshold)"
    else:
        ctl, desc = None, "no spring or damper acts at the sampled states: cannot be tested"
    return _result("passive", f"joint springs + dampers: {label} vs −k(q − q_spring) − b q̇",
                   actual, rs + rd, scale, TOLERANCE, REASON, ctl, desc), notes


def compare_dynamics(ref, es: EngineStates) -> list[CheckResult]:
    """Inverse and forward dynamics at the constraint-free states."""
    q, v, a = es.free_qpos, es.free_qvel, es.free_qacc
    nom = reference.evaluate(ref, q, v, qacc=a, tau=es.tau)
    inv_ref = nom.inverse - es.passive
    Ma = nom.inverse - nom.bias
    s_inv = np.maximum.reduce([_amax(Ma), _bias_scale(nom, v), _amax(es.passive)])
    # armature is linear in M q̈: the dof where it shows most
    eff = np.abs(a) / np.maximum(s_inv, TINY)[:, None]
    lin = {d0 + k for _, d0 in ref.free for k in range(3)}
    eff[:, sorted(lin)] = 0.0
    k = int(np.argmax(eff.max(axis=0)))
    top = float(eff[:, k].max())
    out = []
    what_i = "M q̈ + C q̇ + G − passive: mj_inverse vs Pinocchio RNEA"
    if top > 0:
        delta = CONTROL_FACTOR * TOLERANCE / top
        ctl = reference.evaluate(ref, q, v, qacc=a, pin_model=_perturbed_armature(ref, k, delta), what=())
        out.append(_result("inverse_dynamics", what_i, es.inverse, inv_ref, s_inv, TOLERANCE, REASON,
                           ctl.inverse - es.passive,
                           f"reference armature of {_dof_name(ref.mj, k)} + {num(delta)} (2x threshold)"))
    else:
        out.append(_result("inverse_dynamics", what_i, es.inverse, inv_ref, s_inv, TOLERANCE, REASON, None,
                           "no acceleration at the sampled states: cannot be tested"))
    cond = np.linalg.cond(nom.M)
    s_fwd = _amax(nom.forward) * cond
    # forward dynamics is not linear in the armature: size from a small trial perturbation
    d0 = 1e-6 * float(_amax(nom.M).max())
    trial = reference.evaluate(ref, q, v, tau=es.tau, pin_model=_perturbed_armature(ref, k, d0), what=())
    eps = _size(trial.forward - nom.forward, s_fwd, TOLERANCE)
    what_f = "q̈ = M⁻¹(τ − C q̇ − G): mj_forward vs Pinocchio ABA"
    raw = float((_amax(es.forward - nom.forward) / np.maximum(_amax(nom.forward), TINY)).max(initial=0.0))
    extra = {"max_rel_qacc_error": raw, "max_cond_M": float(cond.max(initial=0.0))}
    if math.isfinite(eps):
        delta = eps * d0
        ctl = reference.evaluate(ref, q, v, tau=es.tau, pin_model=_perturbed_armature(ref, k, delta), what=())
        out.append(_result("forward_dynamics", what_f, es.forward, nom.forward, s_fwd, TOLERANCE, REASON,
                           ctl.forward, f"reference armature of {_dof_name(ref.mj, k)} + {num(delta)} "
                           "(2x threshold, linearised)", extra))
    else:
        out.append(_result("forward_dynamics", what_f, es.forward, nom.forward, s_fwd, TOLERANCE, REASON,
                           None, "the armature changes no acceleration: cannot be tested", extra))
    return out


def compare_skew(ref, qpos, qvel, Mdot, M_ref, C) -> CheckResult:
    """Ṁ − 2C skew with Ṁ from MuJoCo's M and C from Pinocchio. The negative control adds to C a
    term N with N q̇ = 0 (so C q̇, and the bias, stay right) that breaks the identity by twice
    the threshold at every state."""
    N = Mdot - 2 * C
    sym = N + np.swapaxes(N, 1, 2)
    # |M|·|q̇| is Ṁ's own magnitude (∂M/∂q ~ M per radian); it keeps a constant M (Ṁ = C = 0)
    # from comparing the difference's rounding against zero.
    scale = np.maximum.reduce([_amax(Mdot), _amax(2 * C), _amax(M_ref) * _amax(qvel)])
    # control: C' = C + c·u wᵀ with wᵀq̇ = 0 -> (Ṁ − 2C') + (…)ᵀ = sym − 2c(u wᵀ + w uᵀ)
    n, nv = qvel.shape
    bad = np.empty_like(sym)
    for i in range(n):
        vi = qvel[i]
        u = np.zeros(nv)
        u[int(np.argmax(np.abs(vi)))] = 1.0
        w = np.ones(nv) - vi * (vi.sum() / max(vi @ vi, TINY))
        if not np.any(w) or nv == 1:
            w = np.ones(nv)  # nv = 1: no w ⟂ q̇ exists; the control then also changes C q̇
        P = np.outer(u, w)
        P = P + P.T
        c = CONTROL_FACTOR * SKEW_TOLERANCE * max(scale[i], TINY) / (2 * max(np.abs(P).max(), TINY))
        bad[i] = sym[i] - 2 * c * P
    return _skew_result(sym, bad, scale)


def _skew_result(sym, bad, scale) -> CheckResult:
    zero = np.zeros_like(sym)
    a, r, _ = _per_state(sym, zero, scale)
    ca, cr, _ = _per_state(bad, zero, scale)
    control = Control("C + c·u wᵀ with wᵀq̇ = 0 (C q̇ unchanged), c sized to 2x threshold", ca, cr,
                      failed=not cr <= SKEW_TOLERANCE)
    return CheckResult(name="skew", max_abs_error=a, max_rel_error=r, tolerance=SKEW_TOLERANCE,
                       reason=SKEW_REASON, within_tolerance=r <= SKEW_TOLERANCE, control=control,
                       samples=int(sym.shape[0]),
                       extra={"what": "Ṁ − 2C skew: Ṁ from MuJoCo's M (5-point), C from Pinocchio "
                                      "computeCoriolisMatrix", "scale": SCALES["skew"]})


# --- the report -------------------------------------------------------------------------------

PAIR_ENGINE = "engine-pinocchio"
PAIR_TWIN = "twin-pinocchio"


@dataclasses.dataclass(frozen=True)
class ReferenceReport:
    """MuJoCo (and a twin) against Pinocchio: checks per pair, notes for what was not compared."""

    source: str
    nv: int
    pairs: dict
    """pair name -> list[CheckResult]."""
    notes: list
    sampling: dict
    seconds: float

    @property
    def passed(self) -> bool:
        return all(c.passed for checks in self.pairs.values() for c in checks)

    def failed(self) -> list[str]:
        return [f"{pair}:{c.name}" for pair, checks in self.pairs.items() for c in checks if not c.passed]

    def to_json(self) -> dict:
        return {"source": self.source, "nv": self.nv, "passed": self.passed,
                "pairs": {p: {c.name: c.to_json() for c in checks} for p, checks in self.pairs.items()},
                "notes": list(self.notes), "sampling": dict(self.sampling), "seconds": self.seconds}


def exclusion_notes(model: mujoco.MjModel) -> list[str]:
    """The always-excluded terms, named, with whether this model has them."""
    fluid = model.opt.density > 0 or model.opt.viscosity > 0
    gravcomp = bool(np.any(model.body_gravcomp != 0))
    return [
        f"excluded: qfrc_fluid (fluid forces; this model {'has' if fluid else 'has none'}) and "
        f"qfrc_gravcomp (gravity compensation; this model {'has' if gravcomp else 'has none'}): not "
        "rigid-body dynamics, no independent reference; qfrc_bias holds neither",
        "inputs, not compared: qfrc_passive, qfrc_actuator and qfrc_applied enter the inverse/"
        "forward comparison as given by the engine",
    ]


def _always_active(model: mujoco.MjModel) -> str:
    why = []
    if model.neq:
        why.append(f"{model.neq} equality constraint{'s' if model.neq > 1 else ''}")
    nfl = int(np.count_nonzero(model.dof_frictionloss))
    if nfl:
        why.append(f"friction loss on {nfl} dof{'s' if nfl > 1 else ''}")
    if model.ntendon and np.any(model.tendon_frictionloss):
        why.append("tendon friction loss")
    return ("always active: " + ", ".join(why)) if why else "a contact or limit at every drawn state"


def validate_model(model: mujoco.MjModel, samples: int, seed: int, *, source: str = "",
                   ref: reference.Reference | None = None) -> ReferenceReport:
    """MuJoCo against Pinocchio on a compiled model (any MJCF).

    Raises:
      MissingReference: Pinocchio not installed (exit 2, names the extra).
      ModelError: no degrees of freedom, or a structure the reference cannot represent.
      EngineError: MuJoCo warned at a sampled state.
    """
    t0 = time.perf_counter()
    if model.nv == 0:
        raise ModelError(f"{source or 'the model'} has no degrees of freedom: nothing to validate")
    ref = ref or reference.build(model)
    es = engine_states(model, samples, seed)
    checks, nominal, notes = compare_mass_bias(ref, es.qpos, es.qvel, es.M, es.bias)
    notes = exclusion_notes(model) + notes
    passive, pnotes = compare_passive(model, es.qpos, es.qvel, es.spring, es.damper)
    notes += pnotes
    if passive is not None:
        checks.append(passive)
    nfree = es.free_qpos.shape[0]
    if nfree:
        checks += compare_dynamics(ref, es)
        if nfree < samples:
            notes.append(f"inverse/forward dynamics at {nfree} constraint-free states (of {es.drawn} drawn)")
    else:
        notes.append(f"inverse/forward dynamics not compared: no constraint-free state in {es.drawn} "
                     f"drawn ({_always_active(model)})")
    C = reference.evaluate(ref, es.qpos, es.qvel, coriolis=True, what=()).coriolis
    checks.append(compare_skew(ref, es.qpos, es.qvel, es.Mdot, nominal.M, C))
    sampling = {"states": samples, "drawn": es.drawn, "constrained_in_first_draw": es.constrained_first,
                "constraint_free_used": nfree, "seed": seed}
    return ReferenceReport(source=source, nv=model.nv, pairs={PAIR_ENGINE: checks}, notes=notes,
                           sampling=sampling, seconds=time.perf_counter() - t0)


def twin_checks(plant, ref: reference.Reference, qpos, qvel, qacc) -> tuple[list[CheckResult], list[str]]:
    """The analytic twin against Pinocchio at the twin's own states (no constraints on either);
    (checks, notes)."""
    M, c, g, p = plant.module.terms(qpos, qvel, plant.params)
    checks, nom, notes = compare_mass_bias(ref, qpos, qvel, M, c + g, label="twin")
    notes = [f"twin-pinocchio: {n}" for n in notes]
    model = plant.model
    passive, _ = compare_passive(model, qpos, qvel, p, np.zeros_like(p), label="twin")
    if passive is not None:
        checks.append(passive)
    rs, rd = reference.passive_terms(model, qpos, qvel)
    inv_twin = np.einsum("nij,nj->ni", M, qacc) + c + g - p
    full = reference.evaluate(ref, qpos, qvel, qacc=qacc, what=("M", "bias"))
    inv_ref = full.inverse - rs - rd
    Ma = full.inverse - full.bias
    s_inv = np.maximum.reduce([_amax(Ma), _bias_scale(full, qvel), _amax(rs + rd)])
    eff = np.abs(qacc) / np.maximum(s_inv, TINY)[:, None]
    k = int(np.argmax(eff.max(axis=0)))
    top = float(eff[:, k].max(initial=0.0))
    if top > 0:
        delta = CONTROL_FACTOR * TOLERANCE / top
        ctl = reference.evaluate(ref, qpos, qvel, qacc=qacc, pin_model=_perturbed_armature(ref, k, delta), what=())
        checks.append(_result("inverse_dynamics", "M q̈ + C q̇ + G − passive: twin vs Pinocchio RNEA − springs/dampers",
                              inv_twin, inv_ref, s_inv, TOLERANCE, REASON, ctl.inverse - rs - rd,
                              f"reference armature of {_dof_name(model, k)} + {num(delta)} (2x threshold)"))
    return checks, notes


def format_text(r: ReferenceReport) -> str:
    """The report as a table per pair, notes after."""
    def fmt(x):  # NaN: not computed (no sample to compare)
        return num(None if isinstance(x, float) and math.isnan(x) else x)
    lines = [f"{r.source}: nv={r.nv}, against Pinocchio {pin_version()} built from the compiled model "
             f"({r.sampling['states']} states, seed {r.sampling['seed']}, {num(r.seconds, 's')})"]
    for pair, checks in r.pairs.items():
        lines.append(f"  [{pair}]")
        lines.append(f"  {'check':<17} {'max abs':>9} {'max rel':>9} {'tol':>9}  {'result':<6}  negative control")
        for c in checks:
            ctl = c.control
            verdict = "fails, as required" if ctl.failed else "PASSES: check cannot detect it"
            lines.append(f"  {c.name:<17} {fmt(c.max_abs_error):>9} {fmt(c.max_rel_error):>9} "
                         f"{num(c.tolerance):>9}  {'pass' if c.passed else 'FAIL':<6}  "
                         f"{ctl.description}: rel {fmt(ctl.max_rel_error)} ({verdict})")
        for c in checks:
            lines.append(f"    {c.name}: relative to {c.extra.get('scale')}; tolerance: {c.reason}")
    for note in r.notes:
        lines.append(f"  note: {note}")
    return "\n".join(lines)


def pin_version() -> str:
    """The installed Pinocchio's version, ``"?"`` if it does not import."""
    try:
        return reference.import_pinocchio().__version__
    except Exception:
        return "?"
