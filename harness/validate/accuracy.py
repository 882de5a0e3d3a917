"""Engine accuracy study: MuJoCo's integrators against a high-accuracy analytic solution.

The same seeded multisine input (amplitude: the plant's probe force, ``checks.probe_scales``) drives the engine with each integrator over a ladder of
timesteps and a DOP853 solution of the analytic model. The engine holds ``ctrl`` constant
over each step, so the input here is held constant over a grid of ``HOLD`` = 10 ms that every
timestep of the ladder divides: engine and reference then see exactly the same signal, and
the reference restarts the solver at each hold boundary (a continuous input against a held
one would make every integrator look first order).

Reported per (integrator, dt): the largest position and velocity error at the hold
boundaries, and per integrator the observed order (least-squares slope of log error against
log dt over the points well above the reference's own error). Also the energy drift of the
unforced, undamped arm per integrator.
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np
from scipy.integrate import solve_ivp

from el_harness.models import contract as model_contract
from el_harness.numfmt import num
from el_harness.sim import engine
from el_harness.validate import checks
from el_harness.validate.identities import multisine
from el_harness.sim.plant import INTEGRATORS, Plant

LADDER = (1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 2e-4, 1e-4)
HOLD = 1e-2
DURATION = 1.0
REF_RTOL = 1e-12
REF_ATOL = 1e-12
# Points whose error is within this factor of the reference's own error estimate are too
# close to the reference's accuracy to measure the engine's order.
REF_MARGIN = 100.0
DRIFT_DURATION = 10.0
DRIFT_DT = 1e-3


@dataclasses.dataclass(frozen=True)
class AccuracyResult:
    model: str
    hold: float
    duration: float
    ladder: tuple
    errors: dict
    """integrator -> list of {"dt", "qpos_error", "qvel_error"}."""
    orders: dict
    """integrator -> {"order": slope or None, "points": number of points fitted}."""
    reference_error: float
    """Estimated error of the reference: |rtol 1e-12 solution − rtol 1e-10 solution|."""
    energy_drift: dict
    """integrator -> {"max_abs_drift": J, "relative": drift / max kinetic energy} (undamped arm)."""
    notes: list = dataclasses.field(default_factory=list)
    """Departures from the expected orders and integrators that coincide, with their reason."""

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def _rhs_factory(plant: Plant, u_full: np.ndarray):
    terms = plant.module.terms
    params = plant.params
    nv = plant.nv

    def rhs(_t, x):
        # ``terms`` is over a batch of states (the plant contract): a batch of one
        M, c, g, p = (a[0] for a in terms(x[None, :nv], x[None, nv:], params))
        return np.concatenate([x[nv:], np.linalg.solve(M, u_full - c - g + p)])

    return rhs


def _actuated_force(plant: Plant, ctrl: np.ndarray) -> np.ndarray:
    """Generalized force of a ctrl vector (motors with gear 1 on the actuated joints)."""
    u = np.zeros(plant.nv)
    for a in range(plant.model.nu):
        u[plant.model.jnt_dofadr[plant.model.actuator_trnid[a, 0]]] += ctrl[a]
    return u


def reference(plant: Plant, inputs: np.ndarray, x0: np.ndarray, rtol: float, atol: float) -> np.ndarray:
    """DOP853 solution restarted at each hold boundary; states (nhold + 1, 2 nv)."""
    out = [x0]
    x = x0
    for j, u in enumerate(inputs):
        sol = solve_ivp(_rhs_factory(plant, _actuated_force(plant, u)), (j * HOLD, (j + 1) * HOLD), x,
                        method="DOP853", rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"reference solver failed: {sol.message}")
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def engine_run(plant: Plant, integrator: str, dt: float, inputs: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Engine states at the hold boundaries, (nhold + 1, 2 nv)."""
    model = copy.copy(plant.model)
    model.opt.integrator = INTEGRATORS[integrator]
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    nv = plant.nv
    data.qpos[:] = x0[:nv]
    data.qvel[:] = x0[nv:]
    nsub = int(round(HOLD / dt))
    before = engine.warning_counts(data)
    out = [x0]
    for u in inputs:
        data.ctrl[:] = u
        for _ in range(nsub):
            mujoco.mj_step(model, data)
        out.append(np.concatenate([data.qpos, data.qvel]))
    engine.raise_on_warnings(data, before, f"the accuracy study ({integrator}, dt={dt})")
    return np.array(out)


def observed_order(dts, errors, floor):
    """Slope of log(error) vs log(dt) over the points above ``floor``; None if < 2 points."""
    pts = [(d, e) for d, e in zip(dts, errors) if e > floor and np.isfinite(e)]
    if len(pts) < 2:
        return None, len(pts)
    x = np.log([p[0] for p in pts])
    y = np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0]), len(pts)


def energy_drift(plant: Plant, integrator: str) -> dict:
    """Energy drift of the unforced, undamped plant from a raised rest state."""
    model = copy.copy(plant.model)
    model.opt.integrator = INTEGRATORS[integrator]
    model.opt.timestep = DRIFT_DT
    model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    model.dof_damping[:] = 0.0
    data = mujoco.MjData(model)
    data.qpos[:] = model_contract.option(plant.module, "DRIFT_QPOS0")
    mujoco.mj_forward(model, data)
    E0 = data.energy.sum()
    before = engine.warning_counts(data)
    n = int(round(DRIFT_DURATION / DRIFT_DT))
    drift = 0.0
    kinetic = 0.0
    for _ in range(n):
        mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)  # energy of the state after the step, for every integrator
        drift = max(drift, abs(data.energy.sum() - E0))
        kinetic = max(kinetic, data.energy[1])
    engine.raise_on_warnings(data, before, f"the energy-drift run ({integrator})")
    return {"dt": DRIFT_DT, "duration": DRIFT_DURATION, "max_abs_drift": float(drift),
            "relative": float(drift / kinetic) if kinetic > 0 else float("nan")}


def study(plant: Plant, seed: int = 0, ladder=LADDER, integrators=tuple(INTEGRATORS),
          duration: float = DURATION) -> AccuracyResult:
    nhold = int(round(duration / HOLD))
    rng = np.random.default_rng(seed)
    # The probe-force amplitude per actuator (checks.probe_scales: the module's FORCE_SCALE on
    # its nominal model, scaled with a variant; derived from the model otherwise).
    force = checks.probe_scales(plant).force
    act_dof = [plant.model.jnt_dofadr[plant.model.actuator_trnid[a, 0]] for a in range(plant.model.nu)]
    inputs = multisine(rng, np.arange(nhold) * HOLD, plant.model.nu, force[act_dof])
    x0 = np.concatenate([plant.module.QPOS0, plant.module.QVEL0]).astype(float)
    ref = reference(plant, inputs, x0, REF_RTOL, REF_ATOL)
    ref_loose = reference(plant, inputs, x0, REF_RTOL * 100, REF_ATOL * 100)
    ref_err = float(np.abs(ref - ref_loose).max())
    nv = plant.nv
    errors, orders = {}, {}
    for integ in integrators:
        rows = []
        for dt in ladder:
            x = engine_run(plant, integ, dt, inputs, x0)
            rows.append({"dt": dt, "qpos_error": float(np.abs(x[:, :nv] - ref[:, :nv]).max()),
                         "qvel_error": float(np.abs(x[:, nv:] - ref[:, nv:]).max())})
        errors[integ] = rows
        order, npts = observed_order([r["dt"] for r in rows], [r["qpos_error"] for r in rows],
                                     REF_MARGIN * max(ref_err, 1e-15))
        orders[integ] = {"order": order, "points": npts}
    drift = {}
    if model_contract.option(plant.module, "DRIFT_QPOS0") is not None:  # optional in the contract
        drift = {integ: energy_drift(plant, integ) for integ in integrators}
    result = AccuracyResult(model=plant.name, hold=HOLD, duration=duration, ladder=tuple(ladder),
                            errors=errors, orders=orders, reference_error=ref_err, energy_drift=drift)
    return dataclasses.replace(result, notes=explain(result, plant))


EXPECTED_ORDER = {"Euler": 1.0, "implicit": 1.0, "implicitfast": 1.0, "RK4": 4.0}
ORDER_SLACK = 0.3  # a 7-point ladder's pre-asymptotic curvature stays well inside this (measured ±0.05)


def explain(result: AccuracyResult, plant: Plant) -> list[str]:
    """Notes on the measured orders: departures and coinciding integrators, with the reason."""
    notes = []
    for integ, o in result.orders.items():
        exp = EXPECTED_ORDER.get(integ)
        if o["order"] is None:
            notes.append(f"{integ}: fewer than two errors above the reference's accuracy; no order measured")
        elif exp is not None and abs(o["order"] - exp) > ORDER_SLACK:
            notes.append(f"{integ}: observed order {num(o['order'])}, expected about {num(exp)}")
    names = list(result.errors)
    damped = bool(np.any(plant.model.dof_damping > 0))
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            ea = np.array([r["qpos_error"] for r in result.errors[a]])
            eb = np.array([r["qpos_error"] for r in result.errors[b]])
            if np.all(np.abs(ea - eb) <= 1e-9 * np.maximum(ea, 1e-300)):
                if damped:
                    why = ("the only velocity-dependent force is the joint damper, which MuJoCo's Euler already "
                           "integrates implicitly (eulerdamp) and which is all implicit/implicitfast linearise")
                else:
                    why = ("implicitfast drops the Coriolis/centrifugal velocity derivatives, and with no damper "
                           "nothing else is linearised, so it reduces to semi-implicit Euler")
                notes.append(f"{a} and {b} give the same errors: {why}")
    return notes
