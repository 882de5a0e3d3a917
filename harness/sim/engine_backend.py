"""The ``engine`` backend: MuJoCo ``mj_step`` with a sampled controller, in compiled code.

Every ``control_period`` (a whole multiple of the timestep) the controller is evaluated on
the engine's state, its output is held in ``ctrl`` until the next control step, and its
states are advanced by forward Euler over the period (z ← z + h ż). The disturbance D(t)
is written to ``qfrc_applied`` at every physics step (held over the step, like ``ctrl``).

The loop runs in numba and calls ``mj_step`` through ``el_harness.sim.capi``; per step it checks,
at the cost of a few compares, that the state and input are finite, |u| is below the
divergence guard, the engine's time advanced and no MuJoCo warning was raised (MuJoCo would
otherwise reset the state silently). The Python driver runs blocks of steps, hands each
block's log rows to the logger and keeps everything computed before a stop. The loop
releases the GIL (``nogil``), so the logger's thread encodes block k while block k + 1 runs.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from el_harness.controllers.contract import LawOut
from el_harness.controllers.kernels import has_band
from el_harness.sim import capi
from el_harness.sim import closedloop as cl
from el_harness.sim.bundles import Dynamics, Sample, TrueOut, Work
from el_harness.sim.closedloop import plant_dynamics, plant_output
from el_harness.sim.views import borrow, borrow_all

# Stop codes: ints, as the compiled loops write them; ``runner.engine_stop`` maps each to its
# ``Status`` and message. ENGINE_ERROR only the batch sets, from Python (MuJoCo raised an error).
# STATUS_TEXT: the message of each code that ends a run as diverged.
OK, BOUNDARY, NONFINITE, GUARD, WARNING, TIME_STUCK, ENGINE_ERROR = range(7)
STATUS_TEXT = {NONFINITE: "non-finite state or input", GUARD: "|u| beyond the divergence guard",
               WARNING: "MuJoCo warning (the engine reset its state)", TIME_STUCK: "simulation time did not advance"}


@njit(cache=True, inline="always", error_model="numpy")
def input_status(u, zdot, u_guard):
    """After a controller evaluation: OK, GUARD (|u| beyond the divergence guard) or NONFINITE
    (u or ż not finite, which wins)."""
    code = OK
    finite = True
    for a in range(u.shape[0]):
        if not np.isfinite(u[a]):
            finite = False
        elif abs(u[a]) > u_guard:
            code = GUARD
    for j in range(zdot.shape[0]):
        if not np.isfinite(zdot[j]):
            finite = False
    return code if finite else NONFINITE


@njit(cache=True, inline="always", error_model="numpy")
def step_status(warn, warn0, t_now, t_before, q, qvel):
    """After an engine step: WARNING (the warning count moved: MuJoCo may have reset the state),
    TIME_STUCK, NONFINITE (state) or OK."""
    if warn != warn0:
        return WARNING
    if not t_now > t_before:
        return TIME_STUCK
    for j in range(q.shape[0]):
        if not (np.isfinite(q[j]) and np.isfinite(qvel[j])):
            return NONFINITE
    return OK


@njit(cache=True, inline="always", error_model="numpy")
def true_error(plant, truth, q, qvel, w, tr):
    """The true plant's output and error e = y − y_d into ``tr`` (``bundles.TrueOut``), which
    metrics and logs use; the measured output ``w.y``, ``w.ydot`` when it cannot differ
    (``truth.differs`` false)."""
    if truth.differs:
        plant_output(plant, truth.par, q, qvel, tr.y, tr.ydot, tr.f, tr.binv)
    else:
        for i in range(w.y.shape[0]):
            tr.y[i] = w.y[i]
            tr.ydot[i] = w.ydot[i]
    yd = w.ref.yd
    for i in range(yd.shape[0]):
        tr.e[i] = tr.y[i] - yd[i]


@njit(cache=True, inline="always", error_model="numpy")
def sample_row(rec, cols, law, t, q, qvel, dist, w, tr, z, margin):
    """A row's sampled columns (``cols``, a ``bundles.Columns``) at a control tick: all but the
    residual and the extremes. A law without a band logs NaN as ρ and margin (absent)."""
    nv = q.shape[0]
    sg = w.out.sg
    band = sg[sg.shape[0] - 1] if has_band(law) else np.nan
    rec[0] = t
    for j in range(nv):
        rec[cols.q + j] = q[j]
        rec[cols.qvel + j] = qvel[j]
        rec[cols.dist + j] = dist[j]
    ref = w.ref
    for i in range(ref.yd.shape[0]):
        rec[cols.yd + i] = ref.yd[i]
        rec[cols.yd1 + i] = ref.yd1[i]
        rec[cols.yd2 + i] = ref.yd2[i]
        rec[cols.y + i] = tr.y[i]
        rec[cols.ydot + i] = tr.ydot[i]
        rec[cols.e + i] = tr.e[i]
        rec[cols.edot + i] = tr.ydot[i] - ref.yd1[i]
        rec[cols.margin + i] = band - abs(tr.e[i])
    rec[cols.rho] = band
    u = w.out.u
    for a in range(u.shape[0]):
        rec[cols.u + a] = u[a]
    for j in range(z.shape[0]):
        rec[cols.z + j] = z[j]
    for j in range(sg.shape[0]):
        rec[cols.sig + j] = sg[j]
    rec[cols.law_margin] = margin


@njit(cache=True, inline="always", error_model="numpy")
def residual(rec, cols, plant, truth, at, dyn):
    """The true analytic model's residual M q̈ + C q̇ + G − passive − actuator − D at the
    engine's q̈ (``at``, a ``bundles.Sample`` after ``mj_forward``; ``dyn``: scratch)."""
    q, qvel = at.q, at.qvel
    nv = q.shape[0]
    plant_dynamics(plant, truth.par, q, qvel, dyn.M, dyn.c, dyn.g, dyn.p)
    for j in range(nv):
        acc = dyn.c[j] + dyn.g[j] - dyn.p[j] - at.actuator[j] - at.dist[j]
        for l in range(nv):
            acc += dyn.M[j, l] * at.qacc[l]
        rec[cols.residual + j] = acc


@njit(cache=True, inline="always", error_model="numpy")
def extremes_update(rec, cols, ext):
    """Folds a row's sampled columns into ``ext`` (2, n): minima and maxima since the last
    logged row. A NaN sample is passed over (a select, which the compiler vectorizes; a run
    stops at a non-finite state or input, so only a column that is always NaN, a bandless
    law's ρ, has them)."""
    lo, hi = ext[0], ext[1]
    base = cols.q
    for k in range(lo.shape[0]):
        v = rec[base + k]
        lo[k] = v if v < lo[k] else lo[k]
        hi[k] = v if v > hi[k] else hi[k]


@njit(cache=True, inline="always", error_model="numpy")
def extremes_flush(rec, cols, ext, tracked):
    """Writes ``ext`` into a logged row's extremes blocks (NaN for a column with no number in
    the window, and everywhere when the extremes are not ``tracked``) and starts the next window."""
    lo, hi = ext[0], ext[1]
    for k in range(lo.shape[0]):
        empty = lo[k] > hi[k] or not tracked
        rec[cols.lo + k] = np.nan if empty else lo[k]
        rec[cols.hi + k] = np.nan if empty else hi[k]
        lo[k] = np.inf
        hi[k] = -np.inf


def new_extremes(n: int) -> np.ndarray:
    """An empty extremes window (2, n): +inf minima, -inf maxima."""
    ext = np.empty((2, n))
    ext[0], ext[1] = np.inf, -np.inf
    return ext


class Scratch(NamedTuple):
    """run_block's scratch for its loop."""

    w: Work
    tr: TrueOut
    dyn: Dynamics
    dist: np.ndarray
    cur: np.ndarray
    """A row's sampled columns at a control tick that is not logged."""


@njit(cache=True, error_model="numpy", nogil=True)
def run_block(eng, ctl, truth, forces, loop, state, rows, ext, step0, n_steps, out):
    """Advances up to n_steps physics steps from step ``step0``. out[0] status, out[1] steps
    done, out[2] log rows written into ``rows.buf``.

    The bundles (``el_harness.sim.bundles``): ``eng`` the MuJoCo model and data, ``ctl`` the
    controller, ``truth`` the simulated plant, ``forces`` the disturbance, ``loop`` the run's
    constants, ``state`` what carries over between blocks (updated), ``ext`` the extremes
    window of the rows (``new_extremes``, carried over too). Metrics and logged errors use the
    true output of the simulated plant; the controller sees the measured one.
    """
    nv = eng.qpos.shape[0]
    ny = ctl.ref.shape[0]
    nsig = rows.cols.law_margin - rows.cols.sig
    w = cl.new_work(ctl.act.copy(), ny, LawOut(state.u, np.empty(state.z.shape[0]), np.empty(nsig)))
    tr = TrueOut(np.empty(ny), np.empty(ny), np.empty(ny), np.empty((state.u.shape[0], ny)), np.empty(ny))
    dyn = Dynamics(np.empty((nv, nv)), np.empty(nv), np.empty(nv), np.empty(nv))
    scratch = Scratch(w, tr, dyn, np.empty(nv), np.empty(rows.buf.shape[1]))
    return _steps(eng, ctl, truth, forces, loop, state, rows, ext, scratch, step0, n_steps, out)


@njit(cache=True, error_model="numpy", nogil=True)
def _steps(eng, ctl, truth, forces, loop, state, rows, ext, scratch, step0, n_steps, out):
    """run_block's loop, on borrowed views of every array (``el_harness.sim.views``: the
    run_block frame owns them for the whole call), so the inlined kernels take no atomic
    references per step."""
    eng, ctl, truth, forces = borrow_all(eng), borrow_all(ctl), borrow_all(truth), borrow_all(forces)
    state, rows, scratch, out, ext = borrow_all(state), borrow_all(rows), borrow_all(scratch), borrow(out), borrow(ext)
    w, tr, dyn, dist = scratch.w, scratch.tr, scratch.dyn, scratch.dist
    cols = rows.cols
    h, K = loop.h, loop.K
    u, z = state.u, state.z
    nv = eng.qpos.shape[0]
    nz = z.shape[0]
    warn0 = 0
    for j in range(eng.warn.shape[0]):
        warn0 += eng.warn[j]
    n_rows = 0
    status = OK
    k = 0
    while k < n_steps:
        step = step0 + k
        t = step * h
        cl.forces_eval(forces.bias, forces.steps, forces.tones, t, dist)
        for j in range(nv):
            eng.applied[j] = dist[j]
        if step % K == 0:
            tick = step // K
            margin = cl.controller_eval(ctl, t, eng.qpos, eng.qvel, z, w)
            band = cl.band_of(ctl.law, w.out.sg)
            if margin <= 0.0:
                status = BOUNDARY
                break
            status = input_status(u, w.out.zdot, loop.u_guard)
            if status != OK:
                break
            true_error(ctl.plant, truth, eng.qpos, eng.qvel, w, tr)
            cl.metrics_update(state.per, state.glob, t, K * h, tr.e, band, loop.rho_T, u, state.u_prev,
                              loop.t_final)
            for a in range(u.shape[0]):
                eng.ctrl[a] = u[a]
            logged = tick % loop.log_every == 0 and n_rows < rows.buf.shape[0]
            if logged or loop.extremes:
                rec = rows.buf[n_rows] if logged else scratch.cur
                sample_row(rec, cols, ctl.law, t, eng.qpos, eng.qvel, dist, w, tr, z, margin)
                extremes_update(rec, cols, ext)
            if logged:
                capi.call2(eng.forward, eng.model, eng.data)
                residual(rec, cols, ctl.plant, truth, Sample(t, eng.qpos, eng.qvel, eng.qacc, eng.actuator, dist),
                         dyn)
                extremes_flush(rec, cols, ext, loop.extremes)
                n_rows += 1
            for j in range(nz):
                z[j] += K * h * w.out.zdot[j]
        t_before = eng.time[0]
        capi.call2(eng.step, eng.model, eng.data)
        warn = 0
        for j in range(eng.warn.shape[0]):
            warn += eng.warn[j]
        status = step_status(warn, warn0, eng.time[0], t_before, eng.qpos, eng.qvel)
        if status != OK:
            k += 1
            break
        k += 1
    out[0] = status
    out[1] = k
    out[2] = n_rows
