"""The continuous-time backends: a stiff scipy solver integrates plant + controller states.

- ``engine-ode``: the plant's forward dynamics come from MuJoCo (``mj_forward`` → ``qacc``)
  at every right-hand side evaluation;
- ``analytic``: the same solver with the analytic model of the (true, possibly mismatched)
  plant.

engine-ode against analytic isolates the engine's dynamics; engine against engine-ode
isolates sampling and integration. The state is X = [q, q̇, z]; the controller is evaluated
continuously (no sample-and-hold). The right-hand side is compiled (numba, MuJoCo through
``el_harness.sim.capi``). The law's boundary margin and the divergence guard are solver events, so
a run stops exactly where the gain denominator reaches zero or |u| passes the guard.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numba import njit

from el_harness.controllers.contract import LawOut
from el_harness.sim import bundles, capi
from el_harness.sim import closedloop as cl
from el_harness.sim.views import borrow, borrow_all

ANALYTIC, ENGINE = 0, 1


class Fixed(NamedTuple):
    """A run's arguments of the right-hand side that do not change between evaluations."""

    eng: bundles.Engine
    """The MuJoCo model and data (``ENGINE``: its forward dynamics give q̈)."""
    ctl: bundles.Controller
    truth: bundles.Truth
    """The simulated plant (``ANALYTIC``: its analytic dynamics give q̈)."""
    forces: bundles.Forces
    u_guard: float


@njit(cache=True, inline="always", error_model="numpy")
def _control(ctl, forces, u_guard, t, X, dX, u, sg, dist):
    """The controller's part of dX: ż, q̇, D(t) into ``dist``; returns (margin, whether the
    plant's q̈ is still to be computed).

    An input beyond the divergence guard (or non-finite) gives dX = NaN without calling the
    engine: MuJoCo would warn and zero the actuator force, a silently wrong derivative. The
    solver rejects such trial steps; an accepted state past the guard ends the run (event).
    """
    nv = ctl.act.shape[0]
    ny = ctl.ref.shape[0]
    z = X[2 * nv:]
    w = cl.new_work(ctl.act, ny, LawOut(u, np.empty(z.shape[0]), sg))
    margin = cl.controller_eval(ctl, t, X[:nv], X[nv:2 * nv], z, w)
    if margin <= 0.0:
        for j in range(dX.shape[0]):
            dX[j] = 0.0
        return margin, False
    for a in range(u.shape[0]):
        if not abs(u[a]) <= u_guard:
            for j in range(dX.shape[0]):
                dX[j] = np.nan
            return margin, False
    cl.forces_eval(forces.bias, forces.steps, forces.tones, t, dist)
    for j in range(nv):
        dX[j] = X[nv + j]
    for j in range(z.shape[0]):
        dX[2 * nv + j] = w.out.zdot[j]
    return margin, True


# Two right-hand sides, so each unboxes only the bundles it reads at every evaluation from
# Python (the analytic one no MuJoCo arrays). X = [q, q̇, z]; each returns the law's margin,
# and u and sg receive the input and the law's signals. The arguments are borrowed
# (el_harness.sim.views): the caller holds them for the call.

@njit(cache=True, error_model="numpy")
def rhs_analytic(t, X, dX, ctl, truth, forces, u_guard, u, sg):
    """dX with the simulated plant's analytic dynamics (``truth``) giving q̈."""
    ctl, truth, forces = borrow_all(ctl), borrow_all(truth), borrow_all(forces)
    X, dX, u, sg = borrow(X), borrow(dX), borrow(u), borrow(sg)
    nv = ctl.act.shape[0]
    dist = np.empty(nv)
    margin, go = _control(ctl, forces, u_guard, t, X, dX, u, sg, dist)
    if not go:
        return margin
    q, qvel = X[:nv], X[nv:2 * nv]
    M = np.empty((nv, nv))
    c = np.empty(nv)
    g = np.empty(nv)
    p = np.empty(nv)
    cl.plant_dynamics(ctl.plant, truth.par, q, qvel, M, c, g, p)
    rhs_f = np.empty(nv)
    act = truth.act
    for j in range(nv):
        acc = dist[j] - c[j] - g[j] + p[j]
        for a in range(u.shape[0]):
            acc += act[j, a] * u[a]
        rhs_f[j] = acc
    qacc = np.linalg.solve(M, rhs_f)
    for j in range(nv):
        dX[nv + j] = qacc[j]
    return margin


@njit(cache=True, error_model="numpy")
def rhs_engine(t, X, dX, eng, ctl, forces, u_guard, u, sg):
    """dX with MuJoCo's forward dynamics (``eng``, ``mj_forward``) giving q̈."""
    eng, ctl, forces = borrow_all(eng), borrow_all(ctl), borrow_all(forces)
    X, dX, u, sg = borrow(X), borrow(dX), borrow(u), borrow(sg)
    nv = ctl.act.shape[0]
    dist = np.empty(nv)
    margin, go = _control(ctl, forces, u_guard, t, X, dX, u, sg, dist)
    if not go:
        return margin
    for j in range(nv):
        eng.qpos[j] = X[j]
        eng.qvel[j] = X[nv + j]
        eng.applied[j] = dist[j]
    for a in range(u.shape[0]):
        eng.ctrl[a] = u[a]
    capi.call2(eng.forward, eng.model, eng.data)
    for j in range(nv):
        dX[nv + j] = eng.qacc[j]
    return margin


@njit(cache=True, error_model="numpy")
def sample_point(ref, bias, steps, tones, t, weight, margin, has_band, rho_T, t_final, fill, y, ydot, u, sg, per,
                 glob, u_prev, yd, yd1, yd2, e, dist, row, at):
    """What the runner makes of one point of an ODE solution once the right-hand side (u, the
    law's signals ``sg`` and its ``margin``) and the true output (y, ẏ) are evaluated there: the
    reference at t, the metrics (``closedloop.metrics_update``, weight ``weight`` [s]) while the
    law's margin is positive, and when ``fill`` the row's sampled columns: reference, output,
    u, signals, D(t), ρ (NaN for a law without a band) and the margin. ``at``: the columns'
    first indices (yd, ẏd, ÿd, y, ẏ, u, sig, disturbance, ρ, law margin); ``e``, ``dist``:
    scratch. One compiled call per point instead of five from Python, for laws and plants alike."""
    cl.reference_eval(ref, t, yd, yd1, yd2)
    band = sg[sg.shape[0] - 1] if has_band else np.inf
    ny = y.shape[0]
    for i in range(ny):
        e[i] = y[i] - yd[i]
    if margin > 0:
        cl.metrics_update(per, glob, t, weight, e, band, rho_T, u, u_prev, t_final)
    if not fill:
        return
    cl.forces_eval(bias, steps, tones, t, dist)
    for i in range(ny):
        row[at[0] + i] = yd[i]
        row[at[1] + i] = yd1[i]
        row[at[2] + i] = yd2[i]
        row[at[3] + i] = y[i]
        row[at[4] + i] = ydot[i]
    for a in range(u.shape[0]):
        row[at[5] + a] = u[a]
    for k in range(sg.shape[0]):
        row[at[6] + k] = sg[k]
    for j in range(dist.shape[0]):
        row[at[7] + j] = dist[j]
    row[at[8]] = band if has_band else np.nan
    row[at[9]] = margin


def bind(kind: int, fixed: Fixed, u: np.ndarray, sg: np.ndarray, n: int):
    """The right-hand side of ``kind`` (``ANALYTIC`` or ``ENGINE``) with one run's fixed
    arguments, as ``call(t, X, dX) -> margin``.

    Calls the compiled entry point for those arguments' types directly: numba's per-call type
    resolution would type the plant's and the law's tags (named tuples, outside its C fast
    path) at every evaluation, and the solver evaluates the right-hand side from Python tens
    of thousands of times per run. ``X`` and ``dX`` must be what the signature says, float64,
    1-D, C-contiguous (``call`` makes ``X`` so; ``dX`` is the caller's).
    """
    if kind == ENGINE:
        fn, args = rhs_engine, (fixed.eng, fixed.ctl, fixed.forces, float(fixed.u_guard), u, sg)
    else:
        fn, args = rhs_analytic, (fixed.ctl, fixed.truth, fixed.forces, float(fixed.u_guard), u, sg)
    entry = entry_point(fn, (0.0, np.zeros(n), np.zeros(n), *args))

    def call(t, X, dX):
        return entry(float(t), np.ascontiguousarray(X, dtype=np.float64), dX, *args)

    return call


def entry_point(fn, args: tuple):
    """The compiled entry point of the numba function ``fn`` for the types of ``args`` (compiled
    or loaded from the cache first): a call that skips numba's type resolution, for a function
    called from Python many times with arguments of the same types (see ``bind``)."""
    sig = tuple(numba.typeof(a) for a in args)
    if sig not in fn.overloads:
        fn.compile(sig)
    return fn.overloads[sig].entry_point
