"""The closed-loop runner: a scenario on one of three backends, one result structure.

Backends (``BACKENDS``):

- ``engine``: MuJoCo ``mj_step``, controller sampled every control period and held
  (``harness/sim/engine_backend.py``);
- ``engine-ode``: stiff scipy solver, MuJoCo ``mj_forward`` for the plant's accelerations;
- ``analytic``: the same solver with the analytic model as the plant
  (``harness/sim/ode_backend.py``).

The plant the backend simulates is the scenario's model with ``[model]`` variant changes and
``[disturbance.mismatch]``; the controller keeps the nominal analytic model (``[model]``
only). A run stops early, keeping everything up to that point, with status ``diverged``
(non-finite state or input, a MuJoCo warning, time not advancing, |u| past the guard) or
``boundary`` (the law's gain denominator reached zero), or ``interrupted`` (SIGINT/SIGTERM).

The ODE backends integrate to ``simulation.duration``. The engine's horizon is the last whole
timestep not past it (``Scenario.physics_steps``): the controller still runs every K steps
from t = 0, so when the duration is not a whole number of control periods the last held
period is cut short. When the duration is not a whole number of timesteps the result (and
the run record) carries a note saying where the engine stops instead.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Callable, NamedTuple

import mujoco
import numpy as np
from scipy.integrate import DOP853, LSODA, RK45

from el_harness import _compiling
from el_harness.controllers import contract
from el_harness.sim import bundles, capi
from el_harness.sim import closedloop as cl
from el_harness.log import runlog
from el_harness import signals
from el_harness.sim import engine_backend as eb
from el_harness.sim import stiff
from el_harness.sim import ode_backend as ob
from el_harness.log.layout import Layout
from el_harness.sim.plant import Plant, load_plant
from el_harness.errors import InputError
from el_harness.status import Status
from el_harness.sim.scenario import Scenario, is_whole_steps

BACKENDS = ("engine", "engine-ode", "analytic")
BAND_METRICS = ("constraint", "overshoot", "settling_time")
"""The metrics of a law's performance band, absent from a run of a law without one."""
BLOCK_SECONDS = 0.05  # sim time per compiled block (progress, interrupts and log flushes between)


@dataclasses.dataclass
class RunResult:
    scenario: str
    backend: str
    status: Status
    """How the run ended (never ``Status.ERROR``: a run that raises has no result)."""
    message: str
    t_end: float
    steps: int
    """Engine physics steps (engine backend) or right-hand-side evaluations (ODE backends)."""
    wall_time: float
    metrics: dict
    final_state: dict
    layout: Layout
    records: np.ndarray
    """(n, layout.width) rows at the log rate (see el_harness.log.layout)."""
    events: list
    log: str | None = None
    duration: float | None = None
    """The scenario's ``simulation.duration`` [s] (t_end of a completed ODE run; see ``notes``)."""
    notes: list = dataclasses.field(default_factory=list)
    """Lines on where the run is not what the scenario says: the engine's horizon short of a
    duration that is not a whole number of timesteps."""

    def column(self, name: str) -> np.ndarray:
        return self.records[:, self.layout.columns()[name]]

    def to_json(self) -> dict:
        return {"scenario": self.scenario, "backend": self.backend, "status": self.status,
                "message": self.message, "t_end": self.t_end, "steps": self.steps, "log": self.log,
                "duration": self.duration, "notes": self.notes, "metrics": self.metrics,
                "final_state": self.final_state}


@dataclasses.dataclass(frozen=True)
class BackendResult:
    """What a backend hands back for one run; ``assemble`` turns it into a ``RunResult``."""

    status: Status
    message: str
    """Why the run stopped early ("" when it completed)."""
    t_end: float
    """Simulated time reached [s]."""
    steps: int
    """Engine physics steps (engine) or right-hand-side evaluations (ODE backends)."""
    records: np.ndarray
    """(n, layout.width) log rows."""
    per: np.ndarray
    """(ny, closedloop.N_PER_OUTPUT) per-output metric accumulators."""
    glob: np.ndarray
    """(closedloop.N_GLOBAL,) global metric accumulators."""
    final_state: np.ndarray
    """(2 nv + nz,) [q, q̇, z] at t_end (NaN for q, q̇ when a diverged run logged no row)."""


class Interrupt:
    """Turns SIGINT/SIGTERM into a flag the runner checks between blocks."""

    def __init__(self):
        self.flag = signals.latched()  # a pool worker told to stop: this run starts stopped
        self._scope = signals.handled(self._set)

    def __enter__(self):
        self._scope.__enter__()
        return self

    def _set(self, name: str):
        self.flag = name

    def __exit__(self, *exc):
        self._scope.__exit__(None, None, None)
        return False


def plants(sc: Scenario, mjcf_xml: str | None = None, nominal_xml: str | None = None) -> tuple[Plant, Plant]:
    """(nominal plant for the controller, simulated plant: variant + mismatch, timestep, integrator)."""
    if nominal_xml is not None:
        nominal = load_plant(sc.model, xml=nominal_xml)
    else:
        nominal = load_plant(sc.model, mjcf_path=sc.mjcf_path, variant=sc.variant)
    if mjcf_xml is not None:
        true = load_plant(sc.model, xml=mjcf_xml, timestep=sc.timestep, integrator=sc.integrator)
    else:
        true = load_plant(sc.model, mjcf_path=sc.mjcf_path, variant={**sc.variant, **sc.mismatch},
                          timestep=sc.timestep, integrator=sc.integrator)
    return nominal, true


def layout_for(sc: Scenario, plant: Plant) -> Layout:
    ny = sc.ny
    return Layout(nv=plant.nv, ny=ny, nu=plant.model.nu, nz=sc.law.state_size(ny),
                  signals=sc.law.signals(ny), states=sc.law.state_names(ny))


def controller_of(sc: Scenario, nominal: Plant) -> bundles.Controller:
    """The controller of a run, as the compiled loops take it (``bundles.Controller``)."""
    return bundles.Controller(sc.plant_tag, nominal.params.as_array(), sc.law_tag, sc.law_params.as_array(sc.ny),
                              sc.reference, sc.noise, sc.u_max, actuation(nominal))


def truth_of(sc: Scenario, nominal: Plant, true: Plant) -> bundles.Truth:
    """The simulated plant of a run (``bundles.Truth``)."""
    return bundles.Truth(true.params.as_array(), actuation(true), true_output_differs(sc, nominal, true))


def forces_of(sc: Scenario) -> bundles.Forces:
    """The run's disturbance D(t) (``bundles.Forces``)."""
    return bundles.Forces(sc.forces.bias, sc.forces.steps, sc.forces.tones)


def engine_of(model: mujoco.MjModel, data: mujoco.MjData) -> bundles.Engine:
    """``model`` and ``data`` as the compiled loops reach them (``bundles.Engine``)."""
    return bundles.Engine(capi.MJ_STEP, capi.MJ_FORWARD, capi.address(model), capi.address(data), data.qpos,
                          data.qvel, data.qacc, data.ctrl, data.qfrc_applied, data.qfrc_actuator,
                          capi.time_view(data), data.warning.number)


def actuation(plant: Plant) -> np.ndarray:
    """The (nv, nu) actuation map: the generalized force of each actuator per unit input."""
    act = np.zeros((plant.nv, plant.model.nu))
    for a in range(plant.model.nu):
        act[plant.model.jnt_dofadr[plant.model.actuator_trnid[a, 0]], a] = 1.0
    return act


def run(sc: Scenario, backend: str = "engine", *, out_dir=None, log_file=None, mjcf_xml: str | None = None,
        nominal_xml: str | None = None, progress: Callable[[float], None] | None = None) -> RunResult:
    """Runs a scenario; with logging enabled in the scenario, writes its MCAP as it goes.

    Args:
      out_dir: folder for the log (default ``logs/``); ``log_file`` names the file exactly.
      mjcf_xml, nominal_xml: the exact MJCF of the simulated and nominal plants (replay
        re-runs from a log's attachments); default: built from the scenario.
    """
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
    if backend != "analytic":
        capi.require_jit(f"the {backend} backend")
    compiled0 = _compiling.total()
    nominal, true = plants(sc, mjcf_xml, nominal_xml)
    layout = layout_for(sc, true)
    y0 = initial_error(sc, nominal)
    check_start(sc, nominal)  # before any step, and before a log claims anything
    sink = None
    if sc.log_enabled:
        path = Path(log_file) if log_file else runlog.log_path(Path(out_dir) if out_dir else runlog.default_dir(), sc.name, backend)
        sink = runlog.RunLog(path, sc, backend, layout, true, nominal)
    t0, compiled1 = time.perf_counter(), _compiling.total()
    try:
        with Interrupt() as intr, capi.engine_timers_off():
            if backend == "engine":
                threaded = runlog.ThreadedSink(sink) if sink is not None else None
                try:
                    out = run_engine(sc, nominal, true, layout, threaded, progress, intr)
                finally:
                    if threaded is not None:
                        threaded.join()
            else:
                out = run_ode(sc, nominal, true, layout, backend, sink, progress, intr)
    except BaseException as exc:
        if sink is not None:
            sink.abort(exc)
        raise
    # A loop compiled on its first call is not the run's speed: its compile time is reported
    # on its own.
    wall = time.perf_counter() - t0 - (_compiling.total() - compiled1)
    result = assemble(sc, backend, layout, out, wall, y0)
    result.metrics["compile_time"] = _compiling.total() - compiled0
    if sink is not None:
        result.log = str(sink.finish(result))
    return result


def assemble(sc: Scenario, backend: str, layout: Layout, out: BackendResult, wall: float, y0: list) -> RunResult:
    """The RunResult of a backend's output (metrics, final state, events); no log path yet.

    Args:
      out: what the backend returned.
      wall: wall time of the run [s]; y0: the initial output error (ny,).
    """
    status, message, t_end, steps = out.status, out.message, out.t_end, out.steps
    rows, per, glob, state = out.records, out.per, out.glob, out.final_state
    nv = layout.nv
    metrics = finalize_metrics(per, glob, t_end, sc, wall, steps, backend)
    metrics["initial_error"] = y0
    nz_names = sc.law.state_names(sc.ny)
    final, k = {"q": state[:nv].tolist(), "qvel": state[nv:2 * nv].tolist()}, 2 * nv
    for name, w in nz_names.items():
        final[name] = state[k:k + w].tolist()
        k += w
    events = [{"t": 0.0, "level": "INFO", "name": "start", "message": f"{sc.name} on {backend}"}]
    if glob[cl.G_FIRST_VIOL] < math.inf:
        events.append({"t": float(glob[cl.G_FIRST_VIOL]), "level": "WARNING", "name": "constraint_violation",
                       "message": "|e| reached the prescribed band rho(t)"})
    if status != Status.COMPLETED:
        events.append({"t": t_end, "level": "ERROR" if status == Status.DIVERGED else "WARNING",
                       "name": stop_event(sc.law, status), "message": message})
    events.append({"t": t_end, "level": "INFO", "name": "end", "message": f"status {status}"})
    note = horizon_note(sc) if backend == "engine" else ""
    notes = [note] if note else []
    return RunResult(sc.name, backend, status, message, t_end, steps, wall, metrics, final, layout, rows, events,
                     duration=sc.duration, notes=notes)


def stop_event(law, status: Status) -> str:
    """The name of the event a run that stopped early with ``status`` logs."""
    if status == Status.BOUNDARY:
        return contract.option(law, "BOUNDARY_EVENT")
    return {Status.DIVERGED: "divergence", Status.INTERRUPTED: Status.INTERRUPTED.value}[status]


def horizon_note(sc: Scenario) -> str:
    """Where the engine stops when the duration is not a whole number of timesteps ("" when it is)."""
    if is_whole_steps(sc.duration, sc.timestep):
        return ""
    n = sc.physics_steps
    return (f"simulation.duration {sc.duration:.12g} s is not a whole number of {sc.timestep:.12g} s timesteps: "
            f"the engine stops at the last whole step not past it, t = {n * sc.timestep:.12g} s "
            f"({n} step{'' if n == 1 else 's'})")


def initial_error(sc: Scenario, plant: Plant) -> list:
    """e(0) = y(q0) − y_d(0) (ny,) through ``plant``'s output map (the run's ``initial_error``
    metric; the batch computes it per simulation the same way)."""
    ny = sc.ny
    y, yd_, f, binv = np.empty(ny), np.empty(ny), np.empty(ny), np.empty((plant.model.nu, ny))
    plant.module.output_kernel(plant.params.as_array(), sc.qpos0, sc.qvel0, y, yd_, f, binv)
    yd, yd1, yd2 = np.empty(ny), np.empty(ny), np.empty(ny)
    cl.reference_eval(sc.reference, 0.0, yd, yd1, yd2)
    return (y - yd).tolist()


def check_start(sc: Scenario, plant: Plant) -> None:
    """|e(0)| < ρ(0) (a law that declares ``START_INSIDE_BAND``) and a law that is not already
    at its boundary, before any step.

    Evaluates the law as ``closedloop.controller_eval`` does at t = 0, from Python with the
    plant's and the law's own kernels: a compiled controller here would be one more
    specialization per (plant, law) pair to compile before a first run.
    """
    from el_harness.errors import InvalidParameter

    ny, nv, nu = sc.ny, plant.nv, plant.model.nu
    par, lpar = plant.params.as_array(), sc.law_params.as_array(ny)
    q, qvel = np.asarray(sc.qpos0, dtype=float), np.asarray(sc.qvel0, dtype=float)
    meas = np.concatenate([q, qvel])
    if sc.noise.shape[0]:
        cl.tones_eval(sc.noise, 0.0, meas)
        q, qvel = meas[:nv], meas[nv:]
    y, ydot, f, binv = np.empty(ny), np.empty(ny), np.empty(ny), np.empty((nu, ny))
    plant.module.output_kernel(par, q, qvel, y, ydot, f, binv)
    M, c, g, p = np.full((nv, nv), np.nan), np.full(nv, np.nan), np.full(nv, np.nan), np.full(nv, np.nan)
    if contract.option(sc.law, "USES_DYNAMICS"):
        plant.module.dynamics_kernel(par, q, qvel, M, c, g, p)
    ref = contract.Reference(np.empty(ny), np.empty(ny), np.empty(ny))
    cl.reference_eval(sc.reference, 0.0, ref.yd, ref.yd1, ref.yd2)
    z = sc.law.initial_state(ny).astype(float)
    sg = np.empty(sum(sc.law.signals(ny).values()))
    margin = sc.law.kernel(lpar, sc.law.time_terms(lpar, ny, 0.0), contract.Measured(q, qvel, y, ydot), ref,
                           contract.Nominal(M, c, g, p, actuation(plant), f, binv), z,
                           contract.LawOut(np.empty(nu), np.empty_like(z), sg))
    e = np.abs(y - ref.yd)
    if contract.option(sc.law, "START_INSIDE_BAND") and np.any(e >= sg[-1]):
        raise InvalidParameter(f"initial error |e(0)| = {e.max():.4g} must be below rho(0) = {sg[-1]:.4g} "
                               f"(raise controller.rho0)")
    if margin <= 0:
        raise InvalidParameter(f"{sc.law.NAME}: the initial state is outside the law's funnel "
                               f"(gain denominator {margin:.3g} <= 0 at t = 0; widen psi0)")


def engine_columns(layout: Layout) -> bundles.Columns:
    """Column starts the compiled engine loops write rows with (see ``engine_backend.sample_row``)."""
    return bundles.columns({name: c.start for name, c in layout.columns().items()})


def engine_block(sc: Scenario) -> tuple[int, int, int]:
    """(steps per compiled block, control ticks per log row, rows a block can hold) of the engine loop."""
    h, K = sc.timestep, sc.steps_per_control
    # Capped at the run's control ticks (+1: a longer log period still logs t = 0 only), so a
    # tiny log rate cannot overflow the compiled loop's int64 counter.
    ticks = sc.physics_steps // K + 1
    log_every = max(1, int(round(min((1.0 / sc.log_rate_hz) / sc.control_period, ticks))))
    block = max(K, int(round(BLOCK_SECONDS / h)) // K * K)
    return block, log_every, block // (K * log_every) + 2


def engine_stop(sc: Scenario, code: int, t: float, warnings, error: str = "") -> tuple[Status, str]:
    """(status, message) of an engine loop that stopped with ``code`` at time t [s]: the one
    place the compiled loops' integer stop codes (``engine_backend``) become a ``Status``.

    Args:
      warnings: MuJoCo's warning counters (mjNWARN,), named in the message of a warning stop.
      error: MuJoCo's error text, for ``engine_backend.ENGINE_ERROR`` (batches only).
    """
    if code == eb.BOUNDARY:
        return Status.BOUNDARY, f"{sc.law.NAME}: gain denominator reached zero at t = {t:.6g} s"
    if code == eb.WARNING:
        from el_harness.sim.engine import WARNING_NAMES

        names = [WARNING_NAMES[i] for i, v in enumerate(warnings) if v]
        return Status.DIVERGED, f"MuJoCo warning {', '.join(names)} at t = {t:.6g} s: the engine reset its state"
    if code == eb.ENGINE_ERROR:
        return Status.DIVERGED, f"MuJoCo error at t = {t:.6g} s: {error}"
    return Status.DIVERGED, f"{eb.STATUS_TEXT[code]} at t = {t:.6g} s"


def run_engine(sc: Scenario, nominal: Plant, true: Plant, layout: Layout, sink, progress, intr) -> BackendResult:
    """The engine backend for one run (``run`` calls it; tests and fault campaigns replace it).

    Args:
      nominal, true: the controller's and the simulated plant (``plants``).
      sink: where each block's log rows go (``runlog.ThreadedSink``) or None.
      progress: called with the fraction simulated, or None; intr: the run's ``Interrupt``.
    """
    model = true.model
    data = mujoco.MjData(model)
    data.qpos[:] = sc.qpos0
    data.qvel[:] = sc.qvel0
    ny, nu = sc.ny, model.nu
    h = sc.timestep
    K = sc.steps_per_control
    n_total = sc.physics_steps  # the last whole step not past the duration
    block, log_every, rows_per_block = engine_block(sc)
    cols = layout.columns()
    col_starts = engine_columns(layout)
    per, glob = cl.new_metrics(ny)
    z = sc.law.initial_state(ny).astype(float)
    state = bundles.State(z, np.zeros(nu), np.zeros(nu), per, glob)
    out = np.zeros(3, dtype=np.int64)
    # The final-error window is the last tenth of the scenario's duration, as on the ODE
    # backends (which end at the duration itself), not of the engine's whole-step horizon.
    loop = bundles.Loop(h, K, log_every, sc.t_final, sc.rho_T, sc.u_guard, sink is not None)
    fixed = (engine_of(model, data), controller_of(sc, nominal), truth_of(sc, nominal, true), forces_of(sc), loop,
             state)
    ext = eb.new_extremes(layout.n_extremes)
    blocks, step, status, message = [], 0, Status.COMPLETED, ""
    while step < n_total:
        n = min(block, n_total - step)
        buf = np.empty((rows_per_block, layout.width))
        eb.run_block(*fixed, bundles.Rows(buf, col_starts), ext, step, n, out)
        code, done, rows = int(out[0]), int(out[1]), int(out[2])
        blocks.append(buf[:rows])
        if sink is not None and rows:
            sink.rows(buf[:rows])
        step += done
        if code != eb.OK:
            status, message = engine_stop(sc, code, step * h, data.warning.number)
            break
        if progress:
            progress(step / n_total)
        if intr.flag:
            status, message = Status.INTERRUPTED, f"{intr.flag} at t = {step * h:.6g} s"
            break
    state = np.concatenate([data.qpos, data.qvel, z]) if status != Status.DIVERGED else np.concatenate(
        [np.full(2 * model.nv, np.nan), z])
    if status == Status.DIVERGED and blocks and sum(len(b) for b in blocks):
        last = np.concatenate(blocks)[-1]
        state = np.concatenate([last[cols["q"]], last[cols["qvel"]], z])
    records = np.concatenate(blocks) if blocks else np.empty((0, layout.width))
    return BackendResult(status, message, step * h, step, records, per, glob, state)


def true_output_differs(sc: Scenario, nominal: Plant, true: Plant) -> bool:
    """Whether the measured output can differ from the true one (sensor noise, or the output
    map of the simulated plant differs from the controller's: e.g. a changed ramp angle); the
    compiled loops then evaluate the true output apart (``bundles.Truth``)."""
    if sc.noise.shape[0]:
        return True
    probe = np.array([0.3, -0.2])
    outs = []
    for plant in (nominal, true):
        y, yd_, f, binv = np.empty(sc.ny), np.empty(sc.ny), np.empty(sc.ny), np.empty((true.model.nu, sc.ny))
        plant.module.output_kernel(plant.params.as_array(), probe, probe, y, yd_, f, binv)
        outs.append(np.concatenate([y, yd_]))
    return not np.array_equal(outs[0], outs[1])


def run_ode(sc: Scenario, nominal: Plant, true: Plant, layout: Layout, backend: str, sink, progress,
            intr) -> BackendResult:
    """The ``engine-ode`` or ``analytic`` backend (``backend``) for one run; arguments as
    ``run_engine``'s (``sink``: a ``runlog.RunLog`` or None)."""
    model = true.model
    data = mujoco.MjData(model)
    ny, nv, nu = sc.ny, model.nv, model.nu
    kind = ob.ENGINE if backend == "engine-ode" else ob.ANALYTIC
    z0 = sc.law.initial_state(ny).astype(float)
    nsig = layout.nsig
    u = np.empty(nu)
    sg = np.empty(nsig)
    fixed = ob.Fixed(engine_of(model, data), controller_of(sc, nominal), truth_of(sc, nominal, true), forces_of(sc),
                     float(sc.u_guard))
    from el_harness.sim import engine

    warn0 = engine.warning_counts(data)
    nfev = [0]
    rhs = ob.bind(kind, fixed, u, sg, 2 * nv + z0.shape[0])

    def fun(t, X):
        dX = np.empty(X.shape[0])
        rhs(t, X, dX)
        nfev[0] += 1
        return dX

    def margins(t, X):
        """(law margin, guard margin) at an accepted state; both > 0 inside."""
        dX = np.empty(X.shape[0])
        m = rhs(t, X, dX)
        return m, (sc.u_guard - np.abs(u).max()) if m > 0 else 1.0

    solvers = {"Radau": stiff.Radau, "BDF": stiff.BDF, "LSODA": LSODA, "RK45": RK45, "DOP853": DOP853}
    X0 = np.concatenate([sc.qpos0, sc.qvel0, z0])
    try:
        solver = solvers[sc.method](fun, 0.0, X0, sc.duration, rtol=sc.rtol, atol=sc.atol)
    except ValueError as exc:
        raise InputError(f"solver {sc.method}: {exc}") from None
    status, message = Status.COMPLETED, ""
    log_dt = 1.0 / sc.log_rate_hz
    per, glob = cl.new_metrics(ny)
    u_prev = np.zeros(nu)
    blocks = []
    t_final = sc.t_final
    X, t = X0, 0.0
    # Sample points since the last emit: solver points and log-grid points, in time order.
    pend_t, pend_x, pend_log = [0.0], [X0.copy()], [True]
    n_log = 1
    prev_t = [0.0]
    ext = eb.new_extremes(layout.n_extremes)  # the points since the last row, across emits

    def emit():
        ts = np.array(pend_t)
        weights = np.diff(ts, prepend=prev_t[0])
        rows = _sample(sc, layout, kind, fixed, ts, np.array(pend_x), np.array(pend_log), weights,
                       _Accumulated(per, glob, u_prev, t_final, ext, sink is not None))
        blocks.append(rows)
        if sink is not None and len(rows):
            sink.rows(rows)
        prev_t[0] = ts[-1]
        pend_t.clear(), pend_x.clear(), pend_log.clear()

    while solver.status == "running":
        t_prev = solver.t
        try:
            msg = solver.step()
        except (ValueError, np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError) as exc:
            status, message = Status.DIVERGED, f"solver failed at t = {t_prev:.6g} s: {exc}"
            break
        if solver.status == "failed":
            status, message = Status.DIVERGED, f"solver failed at t = {t_prev:.6g} s: {msg}"
            break
        t_new, X_new = solver.t, solver.y.copy()
        dense = solver.dense_output()
        stop = None
        if not np.all(np.isfinite(X_new)):
            stop = (Status.DIVERGED, f"non-finite state at t = {t_new:.6g} s")
        else:
            m_law, m_guard = margins(t_new, X_new)
            if m_law <= 0 or m_guard <= 0:
                # Locate the crossing on the step's interpolant (bisection to ~1e-12 s).
                which = 0 if m_law <= 0 else 1
                lo, hi = t_prev, t_new
                while hi - lo > 1e-12 * max(1.0, hi):
                    mid = 0.5 * (lo + hi)
                    if margins(mid, dense(mid))[which] > 0:
                        lo = mid
                    else:
                        hi = mid
                t_new, X_new = lo, dense(lo)
                stop = ((Status.BOUNDARY, f"{sc.law.NAME}: gain denominator reached zero at t = {hi:.9g} s")
                        if which == 0 else (Status.DIVERGED, f"|u| beyond the divergence guard at t = {hi:.6g} s"))
        new_warn = engine.new_warnings(data, warn0)
        if new_warn:
            stop = (Status.DIVERGED, f"MuJoCo warning {', '.join(new_warn)} at t <= {t_new:.6g} s")
        while n_log * log_dt <= t_new + 1e-12 * max(1.0, t_new):
            tl = n_log * log_dt
            if tl < t_new:
                pend_t.append(tl), pend_x.append(dense(tl)), pend_log.append(True)
            n_log += 1
        on_grid = abs(t_new - (n_log - 1) * log_dt) <= 1e-12 * max(1.0, t_new)
        pend_t.append(t_new), pend_x.append(X_new), pend_log.append(on_grid)
        X, t = X_new, t_new
        if stop:
            status, message = stop
        elif progress:
            progress(t / sc.duration)
        if not stop and intr.flag:
            status, message = Status.INTERRUPTED, f"{intr.flag} at t = {t:.6g} s"
        if pend_t[-1] - prev_t[0] >= BLOCK_SECONDS or status != Status.COMPLETED or solver.status != "running":
            emit()
        if status != Status.COMPLETED:
            break
    if pend_t:
        emit()
    records = np.concatenate(blocks) if blocks else np.empty((0, layout.width))
    return BackendResult(status, message, t, nfev[0], records, per, glob, X)


class _Accumulated(NamedTuple):
    """What ``_sample`` accumulates over a run's points: the metrics, the input of the previous
    point, and the extremes of the points not yet in a row (tracked only for a run with a log)."""

    per: np.ndarray
    glob: np.ndarray
    u_prev: np.ndarray
    t_final: float
    ext: np.ndarray
    track: bool


def _sample(sc, layout, kind, fixed, ts, xs, is_log, weights, acc: _Accumulated):
    """Re-evaluates the controller on the solution: metrics at every point, rows where ``is_log``,
    each with the extremes of the points since the previous row (``acc.ext``: those before
    ``ts`` not yet in a row; updated) when ``acc.track``, else NaN."""
    per, glob, u_prev, t_final, ext, track = acc
    xs = np.ascontiguousarray(xs, dtype=np.float64)  # its rows' slices are what the compiled calls take
    cols = layout.columns()
    nv, ny, nu = layout.nv, layout.ny, layout.nu
    n = ts.size
    pts = np.full((n, layout.width), np.nan)  # every point's sampled columns
    u = np.empty(nu)
    sg = np.empty(layout.nsig)
    dX = np.empty(xs.shape[1])
    dist, e = np.empty(nv), np.empty(ny)
    yd, yd1, yd2 = np.empty(ny), np.empty(ny), np.empty(ny)
    y, ydot, f, binv = np.empty(ny), np.empty(ny), np.empty(ny), np.empty((nu, ny))
    rhs = ob.bind(kind, fixed, u, sg, xs.shape[1])
    tpar = fixed.truth.par
    # Once, not per point: each resolves the plant or asks the law.
    plant_tag, has_band, rho_T, t_final = sc.plant_tag, bool(sc.has_band), float(sc.rho_T), float(t_final)
    q0, v0 = xs[0, :nv].copy(), xs[0, nv:2 * nv].copy()
    output = ob.entry_point(cl.plant_output, (plant_tag, tpar, q0, v0, y, ydot, f, binv))
    c_yd, c_yd1, c_y, c_ydot, c_rho = cols["yd"], cols["yd_dot"], cols["y"], cols["y_dot"], cols["rho"]
    at = np.array([cols[c].start for c in ("yd", "yd_dot", "yd_ddot", "y", "y_dot", "u", "sig", "disturbance", "rho",
                                           "law_margin")], dtype=np.int64)
    forces = sc.forces
    point_args = (sc.reference, forces.bias, forces.steps, forces.tones)
    point = ob.entry_point(ob.sample_point, (*point_args, 0.0, 0.0, 0.0, has_band, rho_T, t_final, True, y, ydot,
                                             u, sg, per, glob, u_prev, yd, yd1, yd2, e, dist, pts[0], at))
    fill = np.asarray(is_log, dtype=bool) | bool(track)
    for k in range(n):
        tk, x = float(ts[k]), xs[k]
        margin = rhs(tk, x, dX)
        # The true output of the simulated plant (the law saw the measured one).
        output(plant_tag, tpar, x[:nv], x[nv:2 * nv], y, ydot, f, binv)
        point(*point_args, tk, float(weights[k]), float(margin), has_band, rho_T, t_final, bool(fill[k]), y, ydot,
              u, sg, per, glob, u_prev, yd, yd1, yd2, e, dist, pts[k], at)
    # The columns that follow from those, for all points at once.
    pts[:, 0] = ts
    pts[:, cols["q"]], pts[:, cols["qvel"]], pts[:, cols["z"]] = xs[:, :nv], xs[:, nv:2 * nv], xs[:, 2 * nv:]
    pts[:, cols["e"]] = pts[:, c_y] - pts[:, c_yd]
    pts[:, cols["e_dot"]] = pts[:, c_ydot] - pts[:, c_yd1]
    pts[:, cols["margin"]] = pts[:, c_rho] - np.abs(pts[:, cols["e"]])
    # Extremes over each row's window: the points after the previous row up to its own.
    lo, hi = cols["min_q"].start, cols["max_q"].start
    sampled = pts[:, 1:1 + layout.n_extremes]
    logged = np.flatnonzero(is_log)
    rows = pts[logged].copy()
    if not track:
        return rows
    if len(logged):
        starts = np.r_[0, logged[:-1] + 1]
        head = sampled[:logged[-1] + 1]
        rows[:, lo:lo + layout.n_extremes] = np.minimum.reduceat(head, starts)
        rows[:, hi:hi + layout.n_extremes] = np.maximum.reduceat(head, starts)
        rows[0, lo:lo + layout.n_extremes] = np.minimum(rows[0, lo:lo + layout.n_extremes], ext[0])
        rows[0, hi:hi + layout.n_extremes] = np.maximum(rows[0, hi:hi + layout.n_extremes], ext[1])
        ext[0], ext[1] = np.inf, -np.inf
    tail = sampled[logged[-1] + 1:] if len(logged) else sampled
    if len(tail):
        ext[0] = np.minimum(ext[0], tail.min(axis=0))
        ext[1] = np.maximum(ext[1], tail.max(axis=0))
    return rows


def finalize_metrics(per, glob, t_end, sc: Scenario, wall: float, steps: int, backend: str) -> dict:
    ny = per.shape[0]
    settled = []
    for i in range(ny):
        last_out = per[i, cl.M_LAST_OUT]
        settled.append(None if last_out >= t_end - 1.5 * sc.control_period and t_end > 0 else max(last_out, 0.0))
    first = glob[cl.G_FIRST_VIOL]
    out = {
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
    if not sc.has_band:  # no band, no band metrics: absent, not zero (controllers/contract.py)
        for name in BAND_METRICS:
            del out[name]
    return out
