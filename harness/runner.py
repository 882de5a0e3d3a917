"""The closed-loop runner: a scenario on one of three backends, one result structure.

Backends (``BACKENDS``):

- ``engine``: MuJoCo ``mj_step``, controller sampled every control period and held
  (``harness/engine_backend.py``);
- ``engine-ode``: stiff scipy solver, MuJoCo ``mj_forward`` for the plant's accelerations;
- ``analytic``: the same solver with the analytic model as the plant
  (``harness/ode_backend.py``).

The plant the backend simulates is the scenario's model with ``[model]`` variant changes and
``[disturbance.mismatch]``; the controller keeps the nominal analytic model (``[model]``
only). A run stops early, keeping everything up to that point, with status ``diverged``
(non-finite state or input, a MuJoCo warning, time not advancing, |u| past the guard) or
``boundary`` (the law's gain denominator reached zero), or ``interrupted`` (SIGINT/SIGTERM).
"""

from __future__ import annotations

import dataclasses
import math
import signal
import time
from typing import Callable

import mujoco
import numpy as np
from scipy.integrate import solve_ivp

from harness import capi
from harness import closedloop as cl
from harness import engine_backend as eb
from harness import ode_backend as ob
from harness.layout import Layout
from harness.plant import Plant, load_plant, set_integrator
from harness.scenario import Scenario

BACKENDS = ("engine", "engine-ode", "analytic")
BLOCK_SECONDS = 0.05  # sim time per compiled block (progress, interrupts and log flushes between)


@dataclasses.dataclass
class RunResult:
    scenario: str
    backend: str
    status: str
    """completed | diverged | boundary | interrupted"""
    message: str
    t_end: float
    steps: int
    """Engine physics steps (engine backend) or right-hand-side evaluations (ODE backends)."""
    wall_time: float
    metrics: dict
    final_state: dict
    layout: Layout
    records: np.ndarray
    """(n, layout.width) rows at the log rate (see harness.layout)."""
    events: list
    log: str | None = None

    def column(self, name: str) -> np.ndarray:
        return self.records[:, self.layout.columns()[name]]

    def to_json(self) -> dict:
        return {"scenario": self.scenario, "backend": self.backend, "status": self.status,
                "message": self.message, "t_end": self.t_end, "steps": self.steps, "log": self.log,
                "metrics": self.metrics, "final_state": self.final_state}


class Interrupt:
    """Turns SIGINT/SIGTERM into a flag the runner checks between blocks."""

    def __init__(self):
        self.flag = None
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def _handle(self, signum, _frame):
        self.flag = signal.Signals(signum).name

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def plants(sc: Scenario) -> tuple[Plant, Plant]:
    """(nominal plant for the controller, simulated plant with mismatch, timestep, integrator)."""
    nominal = load_plant(sc.model, variant=sc.variant)
    true = load_plant(sc.model, variant={**sc.variant, **sc.mismatch}, timestep=sc.timestep,
                      integrator=sc.integrator)
    return nominal, true


def layout_for(sc: Scenario, plant: Plant) -> Layout:
    ny = sc.ny
    return Layout(nv=plant.nv, ny=ny, nu=plant.model.nu, nz=sc.law.state_size(ny),
                  signals=sc.law.signals(ny), states=sc.law.state_names(ny))


def _rho_T(sc: Scenario) -> float:
    return float(sc.law_params.rho_T)


def _actuation(plant: Plant) -> np.ndarray:
    act = np.zeros((plant.nv, plant.model.nu))
    for a in range(plant.model.nu):
        act[plant.model.jnt_dofadr[plant.model.actuator_trnid[a, 0]], a] = 1.0
    return act


def run(sc: Scenario, backend: str = "engine", *, sink=None,
        progress: Callable[[float], None] | None = None) -> RunResult:
    """Runs a scenario. ``sink`` (optional) receives ``rows(block)`` and ``event(...)`` as the run goes."""
    if backend not in BACKENDS:
        from harness.errors import InputError

        raise InputError(f"unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
    nominal, true = plants(sc)
    layout = layout_for(sc, true)
    ny = sc.ny
    y0 = _initial_error(sc, nominal)
    t0 = time.perf_counter()
    with Interrupt() as intr:
        if backend == "engine":
            out = _run_engine(sc, nominal, true, layout, sink, progress, intr)
        else:
            out = _run_ode(sc, nominal, true, layout, backend, sink, progress, intr)
    wall = time.perf_counter() - t0
    status, message, t_end, steps, rows, per, glob, state = out
    metrics = finalize_metrics(per, glob, t_end, sc, wall, steps, backend)
    metrics["initial_error"] = y0
    nz_names = sc.law.state_names(ny)
    final, k = {"q": state[:true.nv].tolist(), "qvel": state[true.nv:2 * true.nv].tolist()}, 2 * true.nv
    for name, w in nz_names.items():
        final[name] = state[k:k + w].tolist()
        k += w
    events = [{"t": 0.0, "level": "INFO", "name": "start", "message": f"{sc.name} on {backend}"}]
    if glob[cl.G_FIRST_VIOL] < math.inf:
        events.append({"t": float(glob[cl.G_FIRST_VIOL]), "level": "WARNING", "name": "constraint_violation",
                       "message": "|e| reached the prescribed band rho(t)"})
    if status != "completed":
        events.append({"t": t_end, "level": "ERROR" if status == "diverged" else "WARNING",
                       "name": {"boundary": "funnel_boundary" if sc.law.NAME != "nfctsm" else "constraint_boundary",
                                "diverged": "divergence", "interrupted": "interrupted"}[status], "message": message})
    events.append({"t": t_end, "level": "INFO", "name": "end", "message": f"status {status}"})
    return RunResult(sc.name, backend, status, message, t_end, steps, wall, metrics, final, layout, rows, events)


def _initial_error(sc: Scenario, plant: Plant) -> list:
    ny = sc.ny
    y, yd_, f, binv = np.empty(ny), np.empty(ny), np.empty(ny), np.empty((plant.model.nu, ny))
    plant.module.output_kernel(plant.params.as_array(), sc.qpos0, sc.qvel0, y, yd_, f, binv)
    yd, yd1, yd2 = np.empty(ny), np.empty(ny), np.empty(ny)
    cl.reference_eval(sc.reference, 0.0, yd, yd1, yd2)
    return (y - yd).tolist()


def check_start(sc: Scenario, plant: Plant) -> None:
    """|e(0)| < ρ(0) and a law that is not already at its boundary, before any step."""
    from harness.errors import InvalidParameter

    ny = sc.ny
    nsig = sum(sc.law.signals(ny).values())
    y, ydot, f, binv = np.empty(ny), np.empty(ny), np.empty(ny), np.empty((plant.model.nu, ny))
    meas = np.empty(2 * plant.nv)
    yd, yd1, yd2 = np.empty(ny), np.empty(ny), np.empty(ny)
    u = np.empty(plant.model.nu)
    z = sc.law.initial_state(ny)
    zdot = np.empty_like(z)
    sg = np.empty(nsig)
    margin = cl.controller_eval(cl.MODEL_IDS[sc.model], plant.params.as_array(), sc.law.LAW_ID,
                                sc.law_params.as_array(ny), sc.reference, sc.noise, sc.u_max, 0.0,
                                sc.qpos0, sc.qvel0, z, meas, y, ydot, yd, yd1, yd2, f, binv, u, zdot, sg)
    band = sg[-1]
    e = np.abs(y - yd)
    if sc.law.NAME == "nfctsm" and np.any(e >= band):
        raise InvalidParameter(f"initial error |e(0)| = {e.max():.4g} must be below rho(0) = {band:.4g} "
                               f"(raise controller.rho0)")
    if margin <= 0:
        raise InvalidParameter(f"{sc.law.NAME}: the initial state is outside the law's funnel "
                               f"(gain denominator {margin:.3g} <= 0 at t = 0; widen psi0)")


def _run_engine(sc, nominal, true, layout, sink, progress, intr):
    check_start(sc, nominal)
    model = true.model
    data = mujoco.MjData(model)
    data.qpos[:] = sc.qpos0
    data.qvel[:] = sc.qvel0
    d_time = capi.time_view(data)
    ny, nu = sc.ny, model.nu
    h = sc.timestep
    K = sc.steps_per_control
    n_total = int(round(sc.duration / h))
    log_every = max(1, int(round((1.0 / sc.log_rate_hz) / sc.control_period)))
    block = max(K, int(round(BLOCK_SECONDS / h)) // K * K)
    cols = layout.columns()
    col_starts = np.array([cols[n].start for n in ("q", "qvel", "yd", "yd_dot", "yd_ddot", "y", "y_dot", "e",
                                                     "e_dot", "rho", "margin", "u", "disturbance", "z", "sig",
                                                     "law_margin", "residual")], dtype=np.int64)
    per, glob = cl.new_metrics(ny)
    z = sc.law.initial_state(ny).astype(float)
    u = np.zeros(nu)
    u_prev = np.zeros(nu)
    out = np.zeros(3, dtype=np.int64)
    rows_per_block = block // (K * log_every) + 2
    args_fixed = (capi.MJ_STEP, capi.MJ_FORWARD, capi.address(model), capi.address(data), data.qpos, data.qvel,
                  data.qacc, data.ctrl, data.qfrc_applied, data.qfrc_actuator, d_time, data.warning.number,
                  cl.MODEL_IDS[sc.model], nominal.params.as_array(), true.params.as_array(), sc.law.LAW_ID,
                  sc.law_params.as_array(ny), sc.reference, sc.noise, sc.u_max, sc.forces.bias,
                  sc.forces.steps, sc.forces.tones, sc.u_guard, h, K)
    blocks, step, status, message = [], 0, "completed", ""
    t_final = 0.9 * sc.duration
    while step < n_total:
        n = min(block, n_total - step)
        buf = np.empty((rows_per_block, layout.width))
        eb.run_block(*args_fixed, n, step, log_every, t_final, _rho_T(sc), z, u, u_prev, per, glob, buf,
                     col_starts, out)
        code, done, rows = int(out[0]), int(out[1]), int(out[2])
        blocks.append(buf[:rows])
        if sink is not None and rows:
            sink.rows(buf[:rows])
        step += done
        if code != eb.OK:
            status = "boundary" if code == eb.BOUNDARY else "diverged"
            message = (f"{eb.STATUS_TEXT[code]} at t = {step * h:.6g} s" if code != eb.BOUNDARY else
                       f"{sc.law.NAME}: gain denominator reached zero at t = {step * h:.6g} s")
            if code == eb.WARNING:
                from harness.engine import WARNING_NAMES

                names = [WARNING_NAMES[i] for i, v in enumerate(data.warning.number) if v]
                message = f"MuJoCo warning {', '.join(names)} at t = {step * h:.6g} s: the engine reset its state"
            break
        if progress:
            progress(step * h / sc.duration)
        if intr.flag:
            status, message = "interrupted", f"{intr.flag} at t = {step * h:.6g} s"
            break
    state = np.concatenate([data.qpos, data.qvel, z]) if status != "diverged" else np.concatenate(
        [np.full(2 * model.nv, np.nan), z])
    if status == "diverged" and blocks and sum(len(b) for b in blocks):
        last = np.concatenate(blocks)[-1]
        state = np.concatenate([last[cols["q"]], last[cols["qvel"]], z])
    records = np.concatenate(blocks) if blocks else np.empty((0, layout.width))
    return status, message, step * h, step, records, per, glob, state


def _run_ode(sc, nominal, true, layout, backend, sink, progress, intr):
    check_start(sc, nominal)
    model = true.model
    data = mujoco.MjData(model)
    ny, nv, nu = sc.ny, model.nv, model.nu
    kind = ob.ENGINE if backend == "engine-ode" else ob.ANALYTIC
    z0 = sc.law.initial_state(ny).astype(float)
    nsig = layout.nsig
    u = np.empty(nu)
    sg = np.empty(nsig)
    act = _actuation(true)
    fixed = (capi.MJ_FORWARD, capi.address(model), capi.address(data), data.qpos, data.qvel, data.qacc,
             data.ctrl, data.qfrc_applied, cl.MODEL_IDS[sc.model], nominal.params.as_array(),
             true.params.as_array(), act, sc.law.LAW_ID, sc.law_params.as_array(ny), sc.reference, sc.noise,
             sc.u_max, sc.forces.bias, sc.forces.steps, sc.forces.tones)
    from harness import engine

    warn0 = engine.warning_counts(data)
    nfev = [0]

    def fun(t, X):
        dX = np.empty_like(X)
        ob.rhs(kind, t, X, dX, *fixed, u, sg)
        nfev[0] += 1
        return dX

    def boundary(t, X):
        dX = np.empty_like(X)
        return ob.rhs(kind, t, X, dX, *fixed, u, sg)

    boundary.terminal = True
    boundary.direction = -1

    def guard(t, X):
        dX = np.empty_like(X)
        ob.rhs(kind, t, X, dX, *fixed, u, sg)
        return sc.u_guard - np.abs(u).max()

    guard.terminal = True
    guard.direction = -1

    X = np.concatenate([sc.qpos0, sc.qvel0, z0])
    t, status, message = 0.0, "completed", ""
    chunk = 1.0
    log_dt = 1.0 / sc.log_rate_hz
    per, glob = cl.new_metrics(ny)
    u_prev = np.zeros(nu)
    blocks = []
    next_log = 0.0
    t_final = 0.9 * sc.duration
    while t < sc.duration - 1e-12:
        t_stop = min(sc.duration, t + chunk)
        try:
            sol = solve_ivp(fun, (t, t_stop), X, method=sc.method, rtol=sc.rtol, atol=sc.atol,
                            dense_output=True, events=(boundary, guard))
        except (ValueError, np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError) as exc:
            status, message = "diverged", f"solver failed at t = {t:.6g} s: {exc}"
            break
        new_warn = engine.new_warnings(data, warn0)
        t_reached = float(sol.t[-1])
        # Sample the solution: metrics on solver steps ∪ log grid, log rows on the log grid.
        n_log = int(np.floor((t_reached - next_log) / log_dt + 1e-9)) + 1 if t_reached >= next_log else 0
        t_log = next_log + log_dt * np.arange(n_log)
        t_log = t_log[t_log <= t_reached + 1e-12]
        if t_log.size:
            next_log = t_log[-1] + log_dt
        grid = np.union1d(sol.t, t_log)
        Xg = sol.sol(grid) if grid.size > 1 else sol.y[:, -1:]
        rows = _sample(sc, layout, kind, fixed, grid, Xg.T, t_log, per, glob, u_prev, t_final, data)
        blocks.append(rows)
        if sink is not None and len(rows):
            sink.rows(rows)
        X = sol.y[:, -1].copy()
        t = t_reached
        if new_warn:
            status, message = "diverged", f"MuJoCo warning {', '.join(new_warn)} at t <= {t:.6g} s"
            break
        if not np.all(np.isfinite(X)):
            status, message = "diverged", f"non-finite state at t = {t:.6g} s"
            break
        if sol.status == 1:
            if sol.t_events[0].size:
                status, message = "boundary", f"{sc.law.NAME}: gain denominator reached zero at t = {t:.6g} s"
            else:
                status, message = "diverged", f"|u| beyond the divergence guard at t = {t:.6g} s"
            break
        if sol.status < 0:
            status, message = "diverged", f"solver failed at t = {t:.6g} s: {sol.message}"
            break
        if progress:
            progress(t / sc.duration)
        if intr.flag:
            status, message = "interrupted", f"{intr.flag} at t = {t:.6g} s"
            break
    records = np.concatenate(blocks) if blocks else np.empty((0, layout.width))
    return status, message, t, nfev[0], records, per, glob, X


def _sample(sc, layout, kind, fixed, grid, Xg, t_log, per, glob, u_prev, t_final, data):
    """Re-evaluates the controller on the solution: metrics on ``grid``, rows at ``t_log``."""
    cols = layout.columns()
    nv, ny, nu = layout.nv, layout.ny, layout.nu
    rows = np.full((t_log.size, layout.width), np.nan)
    log_idx = np.searchsorted(grid, t_log)
    is_log = np.zeros(grid.size, dtype=bool)
    is_log[log_idx] = True
    u = np.empty(nu)
    sg = np.empty(layout.nsig)
    dX = np.empty(Xg.shape[1])
    dist = np.empty(nv)
    weights = np.diff(grid, append=grid[-1])
    r = 0
    for k, (tk, x) in enumerate(zip(grid, Xg)):
        margin = ob.rhs(kind, tk, x, dX, *fixed, u, sg)
        yd, yd1, yd2 = np.empty(ny), np.empty(ny), np.empty(ny)
        cl.reference_eval(sc.reference, tk, yd, yd1, yd2)
        y, ydot, f, binv = np.empty(ny), np.empty(ny), np.empty(ny), np.empty((nu, ny))
        cl.plant_output(cl.MODEL_IDS[sc.model], fixed[9], x[:nv], x[nv:2 * nv], y, ydot, f, binv)
        band = sg[-1]
        e = y - yd
        if margin > 0:
            cl.metrics_update(per, glob, tk, weights[k], e, band, _rho_T(sc), u, u_prev, t_final)
        if is_log[k] and r < rows.shape[0]:
            row = rows[r]
            cl.forces_eval(sc.forces.bias, sc.forces.steps, sc.forces.tones, tk, dist)
            row[0] = tk
            row[cols["q"]] = x[:nv]
            row[cols["qvel"]] = x[nv:2 * nv]
            row[cols["yd"]], row[cols["yd_dot"]], row[cols["yd_ddot"]] = yd, yd1, yd2
            row[cols["y"]], row[cols["y_dot"]] = y, ydot
            row[cols["e"]], row[cols["e_dot"]] = e, ydot - yd1
            row[cols["rho"]] = band
            row[cols["margin"]] = band - np.abs(e)
            row[cols["u"]] = u
            row[cols["disturbance"]] = dist
            row[cols["z"]] = x[2 * nv:]
            row[cols["sig"]] = sg
            row[cols["law_margin"]] = margin
            r += 1
    return rows[:r]


def finalize_metrics(per, glob, t_end, sc: Scenario, wall: float, steps: int, backend: str) -> dict:
    ny = per.shape[0]
    settled = []
    for i in range(ny):
        last_out = per[i, cl.M_LAST_OUT]
        settled.append(None if last_out >= t_end - 1.5 * sc.control_period and t_end > 0 else max(last_out, 0.0))
    first = glob[cl.G_FIRST_VIOL]
    return {
        "constraint": {
            "violations": per[:, cl.M_VIOL_N].astype(int).tolist(),
            "violation_time": per[:, cl.M_VIOL_T].tolist(),
            "first_violation": None if not math.isfinite(first) else float(first),
            "min_margin": per[:, cl.M_MIN_MARGIN].tolist(),
        },
        "max_abs_error": per[:, cl.M_MAX_E].tolist(),
        "final_abs_error": per[:, cl.M_FINAL_E].tolist(),
        "overshoot": [float(per[i, cl.M_OVERSHOOT]) if per[i, cl.M_ENTERED] else None for i in range(ny)],
        "settling_time": settled,
        "peak_abs_u": float(glob[cl.G_PEAK_U]),
        "control_energy": float(glob[cl.G_ENERGY]),
        "total_variation_u": float(glob[cl.G_TV]),
        "wall_time": wall,
        "steps_per_second": steps / wall if wall > 0 else None,
        "steps_kind": "physics steps" if backend == "engine" else "rhs evaluations",
        "samples": int(glob[cl.G_N]),
    }
