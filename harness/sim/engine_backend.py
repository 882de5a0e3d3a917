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

import numpy as np
from numba import njit

from el_harness.sim import capi
from el_harness.sim import closedloop as cl
from el_harness.sim.views import borrow

OK, BOUNDARY, NONFINITE, GUARD, WARNING, TIME_STUCK = range(6)
STATUS_TEXT = {BOUNDARY: "boundary", NONFINITE: "non-finite state or input", GUARD: "|u| beyond the divergence guard",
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
def true_error(plant, tpar, true_out, q, qvel, y, ydot, yd, yt, ydt, ft, binvt, e):
    """The true plant's output (yt, ẏt) and error e = yt − y_d, which metrics and logs use; the
    measured output (y, ẏ) when it cannot differ (``true_out`` false)."""
    if true_out:
        cl.plant_output(plant, tpar, q, qvel, yt, ydt, ft, binvt)
    else:
        for i in range(y.shape[0]):
            yt[i] = y[i]
            ydt[i] = ydot[i]
    for i in range(y.shape[0]):
        e[i] = yt[i] - yd[i]


@njit(cache=True, inline="always", error_model="numpy")
def log_row(rec, cols, plant, tpar, t, q, qvel, qacc, actuator, dist, yd, yd1, yd2, yt, ydt, e, u, z, sg,
            margin, M, c, g, p):
    """One log row (``runner.engine_columns`` layout) at an engine state after ``mj_forward``,
    with the true analytic model's residual M q̈ + C q̇ + G − passive − actuator − D at the
    engine's q̈ (M, c, g, p: scratch)."""
    nv = q.shape[0]
    band = sg[sg.shape[0] - 1]
    cl.plant_dynamics(plant, tpar, q, qvel, M, c, g, p)
    rec[0] = t
    for j in range(nv):
        rec[cols[0] + j] = q[j]
        rec[cols[1] + j] = qvel[j]
        rec[cols[12] + j] = dist[j]
        acc = c[j] + g[j] - p[j] - actuator[j] - dist[j]
        for l in range(nv):
            acc += M[j, l] * qacc[l]
        rec[cols[16] + j] = acc
    for i in range(yd.shape[0]):
        rec[cols[2] + i] = yd[i]
        rec[cols[3] + i] = yd1[i]
        rec[cols[4] + i] = yd2[i]
        rec[cols[5] + i] = yt[i]
        rec[cols[6] + i] = ydt[i]
        rec[cols[7] + i] = e[i]
        rec[cols[8] + i] = ydt[i] - yd1[i]
        rec[cols[10] + i] = band - abs(e[i])
    rec[cols[9]] = band
    for a in range(u.shape[0]):
        rec[cols[11] + a] = u[a]
    for j in range(z.shape[0]):
        rec[cols[13] + j] = z[j]
    for j in range(sg.shape[0]):
        rec[cols[14] + j] = sg[j]
    rec[cols[15]] = margin


@njit(cache=True, error_model="numpy", nogil=True)
def run_block(mj_step, mj_forward, mp, dp, d_qpos, d_qvel, d_qacc, d_ctrl, d_applied, d_actuator, d_time, d_warn,
              plant, mpar, tpar, law, lpar, act, ref, noise, u_max, bias, steps, tones, u_guard,
              h, K, n_steps, step0, log_every, t_final, rho_T, true_out, z, u, u_prev, per, glob, logbuf, cols,
              out):
    """Advances up to n_steps physics steps. out[0] status, out[1] steps done, out[2] rows.

    Metrics and logged errors use the true output of the simulated plant; the controller sees
    the measured one. They differ only with sensor noise or an output map changed by the
    mismatch (``true_out``: then the true output is evaluated with ``tpar``).

    cols: int array of column starts [q, qvel, yd, yd1, yd2, y, ydot, e, edot, rho, margin,
    u, dist, z, sig, law_margin, residual] (see el_harness.log.layout).
    """
    nv = d_qpos.shape[0]
    ny = ref.shape[0]
    nz = z.shape[0]
    nsig = cols[15] - cols[14]
    meas = np.empty(2 * nv)
    y = np.empty(ny)
    ydot = np.empty(ny)
    yd = np.empty(ny)
    yd1 = np.empty(ny)
    yd2 = np.empty(ny)
    nom = cl.new_nominal(act.copy(), ny)
    zdot = np.empty(nz)
    sg = np.empty(nsig)
    dist = np.empty(nv)
    M = np.empty((nv, nv))
    c = np.empty(nv)
    g = np.empty(nv)
    p = np.empty(nv)
    e = np.empty(ny)
    yt = np.empty(ny)
    ydt = np.empty(ny)
    ft = np.empty(ny)
    binvt = np.empty((u.shape[0], ny))
    return _steps(mj_step, mj_forward, mp, dp, d_qpos, d_qvel, d_qacc, d_ctrl, d_applied, d_actuator, d_time, d_warn,
                  plant, mpar, tpar, law, lpar, ref, noise, u_max, bias, steps, tones, u_guard,
                  h, K, n_steps, step0, log_every, t_final, rho_T, true_out, z, u, u_prev, per, glob, logbuf, cols,
                  out,
                  meas, y, ydot, yd, yd1, yd2, nom, zdot, sg, dist, M, c, g, p, e, yt, ydt, ft, binvt)


@njit(cache=True, error_model="numpy", nogil=True)
def _steps(mj_step, mj_forward, mp, dp, d_qpos, d_qvel, d_qacc, d_ctrl, d_applied, d_actuator, d_time, d_warn,
           plant, mpar, tpar, law, lpar, ref, noise, u_max, bias, steps, tones, u_guard,
           h, K, n_steps, step0, log_every, t_final, rho_T, true_out, z, u, u_prev, per, glob, logbuf, cols,
           out,
           meas, y, ydot, yd, yd1, yd2, nom, zdot, sg, dist, M, c, g, p, e, yt, ydt, ft, binvt):
    """run_block's loop, on borrowed views of its arrays (``el_harness.sim.views``: the run_block frame
    owns them for the whole call), so the inlined kernels take no atomic references per step."""
    d_qpos, d_qvel, d_qacc, d_ctrl = borrow(d_qpos), borrow(d_qvel), borrow(d_qacc), borrow(d_ctrl)
    d_applied, d_actuator, d_time, d_warn = borrow(d_applied), borrow(d_actuator), borrow(d_time), borrow(d_warn)
    mpar, tpar, lpar, ref, noise = borrow(mpar), borrow(tpar), borrow(lpar), borrow(ref), borrow(noise)
    u_max, bias, steps, tones, z = borrow(u_max), borrow(bias), borrow(steps), borrow(tones), borrow(z)
    u, u_prev, per, glob, logbuf = borrow(u), borrow(u_prev), borrow(per), borrow(glob), borrow(logbuf)
    cols, out, meas, y, ydot = borrow(cols), borrow(out), borrow(meas), borrow(y), borrow(ydot)
    yd, yd1, yd2, nom = borrow(yd), borrow(yd1), borrow(yd2), cl.borrow_nominal(nom)
    zdot, sg, dist, M, c = borrow(zdot), borrow(sg), borrow(dist), borrow(M), borrow(c)
    g, p, e, yt, ydt = borrow(g), borrow(p), borrow(e), borrow(yt), borrow(ydt)
    ft, binvt = borrow(ft), borrow(binvt)
    nv = d_qpos.shape[0]
    nz = z.shape[0]
    nsig = cols[15] - cols[14]
    warn0 = 0
    for j in range(d_warn.shape[0]):
        warn0 += d_warn[j]
    rows = 0
    status = OK
    k = 0
    while k < n_steps:
        step = step0 + k
        t = step * h
        cl.forces_eval(bias, steps, tones, t, dist)
        for j in range(nv):
            d_applied[j] = dist[j]
        if step % K == 0:
            tick = step // K
            margin = cl.controller_eval(plant, mpar, law, lpar, ref, noise, u_max, t, d_qpos, d_qvel, z,
                                        meas, y, ydot, yd, yd1, yd2, nom, u, zdot, sg)
            band = sg[nsig - 1]
            if margin <= 0.0:
                status = BOUNDARY
                break
            status = input_status(u, zdot, u_guard)
            if status != OK:
                break
            true_error(plant, tpar, true_out, d_qpos, d_qvel, y, ydot, yd, yt, ydt, ft, binvt, e)
            cl.metrics_update(per, glob, t, K * h, e, band, rho_T, u, u_prev, t_final)
            for a in range(u.shape[0]):
                d_ctrl[a] = u[a]
            if tick % log_every == 0 and rows < logbuf.shape[0]:
                capi.call2(mj_forward, mp, dp)
                log_row(logbuf[rows], cols, plant, tpar, t, d_qpos, d_qvel, d_qacc, d_actuator, dist, yd, yd1,
                        yd2, yt, ydt, e, u, z, sg, margin, M, c, g, p)
                rows += 1
            for j in range(nz):
                z[j] += K * h * zdot[j]
        t_before = d_time[0]
        capi.call2(mj_step, mp, dp)
        warn = 0
        for j in range(d_warn.shape[0]):
            warn += d_warn[j]
        status = step_status(warn, warn0, d_time[0], t_before, d_qpos, d_qvel)
        if status != OK:
            k += 1
            break
        k += 1
    out[0] = status
    out[1] = k
    out[2] = rows
