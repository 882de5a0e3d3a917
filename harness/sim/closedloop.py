"""Compiled pieces of one closed-loop evaluation, shared by every backend.

The engine loop (``harness/sim/engine_backend.py``) and the ODE right-hand sides
(``harness/sim/ode_backend.py``) call the same functions, so the three backends differ only in
how the plant is advanced:

- ``plant_output``, ``plant_dynamics``: a plant's kernels, dispatched on its tag (``models.tag``);
- ``reference_eval``: y_d and its two derivatives (sinusoid per output);
- ``forces_eval``: generalized-force disturbance D(t) (bias + steps + tones);
- ``controller_eval``: reference and the law's terms of t alone (``kernels.law_time``), then
  measurement (with sensor noise) → output map → law → actuator limit
  (``controller_given_time``), returning the law's boundary margin; it takes the controller
  and its scratch as named bundles (``el_harness.sim.bundles``: ``Controller``, ``Work``);
- ``metrics_update``: the run metrics, accumulated on any time grid.

Array conventions: tones are rows ``[channel, amplitude, omega, phase]`` (value
``amplitude · sin(omega t + phase)`` added to ``out[channel]``); steps are rows
``[channel, t0, amplitude]``; the reference is rows ``[amplitude, omega, phase, offset]``
per output.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from el_harness import _tags, models
from el_harness.controllers.contract import LawOut, Measured, Nominal, Reference
from el_harness.controllers.kernels import has_band, law_given_time, law_time, uses_dynamics
from el_harness.sim.bundles import Work


# Metric accumulator layout: per-output rows and global scalars (see metrics_update).
M_MAX_E, M_FINAL_E, M_VIOL_N, M_MIN_MARGIN, M_LAST_OUT, M_ENTERED, M_OVERSHOOT, M_VIOL_T = range(8)
N_PER_OUTPUT = 8
G_PEAK_U, G_ENERGY, G_TV, G_FIRST_VIOL, G_HAVE_PREV, G_N = range(6)
N_GLOBAL = 6


def _plant(tag):
    plant = models.by_tag(tag.instance_class) if isinstance(tag, types.BaseNamedTuple) else None
    if plant is None:
        raise TypeError(f"not the tag of a registered plant: {tag}")
    return plant


@njit(cache=True, inline="always", error_model="numpy")
def plant_output(plant, par, q, qvel, y, ydot, f, binv):
    """The plant's ``output_kernel``: y, ẏ and the output dynamics' f, B⁻¹ at (q, q̇)."""
    _output(plant, par, q, qvel, y, ydot, f, binv)


@njit(cache=True, error_model="numpy")
def plant_dynamics(plant, par, q, qvel, M, c, g, p):
    """The plant's ``dynamics_kernel``: M(q), C(q, q̇) q̇, G(q) and the passive forces at (q, q̇)."""
    _dynamics(plant, par, q, qvel, M, c, g, p)


# ``plant`` is the plant's tag (``models.tag``): the stubs below are resolved when numba
# compiles a loop for the tag's type, never another plant's physics (tests/test_dispatch.py).
def _output(plant, par, q, qvel, y, ydot, f, binv):
    raise NotImplementedError


def _dynamics(plant, par, q, qvel, M, c, g, p):
    raise NotImplementedError


@overload(_output, inline="never", jit_options={"forceinline": True})
def _plant_output(plant, par, q, qvel, y, ydot, f, binv):
    return _tags.forwarder(_plant(plant).output_kernel, "plant, par, q, qvel, y, ydot, f, binv",
                           "par, q, qvel, y, ydot, f, binv")


@overload(_dynamics, inline="never", jit_options={"forceinline": True})
def _plant_dynamics(plant, par, q, qvel, M, c, g, p):
    return _tags.forwarder(_plant(plant).dynamics_kernel, "plant, par, q, qvel, M, c, g, p", "par, q, qvel, M, c, g, p")


@njit(cache=True, inline="always", error_model="numpy")
def reference_eval(ref, t, yd, yd1, yd2):
    for i in range(ref.shape[0]):
        a, w, ph, off = ref[i, 0], ref[i, 1], ref[i, 2], ref[i, 3]
        s = math.sin(w * t + ph)
        c = math.cos(w * t + ph)
        yd[i] = a * s + off
        yd1[i] = a * w * c
        yd2[i] = -a * w * w * s


@njit(cache=True, inline="always", error_model="numpy")
def tones_eval(tones, t, out):
    for k in range(tones.shape[0]):
        out[int(tones[k, 0])] += tones[k, 1] * math.sin(tones[k, 2] * t + tones[k, 3])


@njit(cache=True, inline="always", error_model="numpy")
def forces_eval(bias, steps, tones, t, out):
    """D(t) into out (nv,)."""
    for j in range(out.shape[0]):
        out[j] = bias[j]
    for k in range(steps.shape[0]):
        if t >= steps[k, 1]:
            out[int(steps[k, 0])] += steps[k, 2]
    tones_eval(tones, t, out)


@njit(cache=True, inline="always", error_model="numpy")
def controller_eval(ctl, t, q, qvel, z, w):
    """One controller evaluation at time t from the true state (q, q̇).

    ``ctl`` is the controller (``bundles.Controller``), ``w`` its ``bundles.Work``: writes the
    measured state and output, the reference, the nominal model terms ``w.nom``, u (clipped to
    ±u_max), ż and the law's signals; returns the law's margin.
    """
    reference_eval(ctl.ref, t, w.ref.yd, w.ref.yd1, w.ref.yd2)
    return controller_given_time(ctl, law_time(ctl.law, ctl.lpar, w.y.shape[0], t), t, q, qvel, z, w)


@njit(cache=True, inline="always", error_model="numpy")
def controller_given_time(ctl, tt, t, q, qvel, z, w):
    """``controller_eval`` with ``w.ref`` holding the reference at t and ``tt`` the law's terms
    of t alone (``kernels.law_time``): the batch pass evaluates both once per batch step for
    the simulations that share their parameters."""
    nv = q.shape[0]
    meas = w.meas
    for j in range(nv):
        meas[j] = q[j]
        meas[nv + j] = qvel[j]
    if ctl.noise.shape[0] != 0:
        tones_eval(ctl.noise, t, meas)
    mq, mv = meas[:nv], meas[nv:]
    nom = w.nom
    if ctl.noise.shape[0] == 0:
        plant_output(ctl.plant, ctl.par, q, qvel, w.y, w.ydot, nom.f, nom.binv)
    else:
        plant_output(ctl.plant, ctl.par, mq, mv, w.y, w.ydot, nom.f, nom.binv)
    if uses_dynamics(ctl.law):
        plant_dynamics(ctl.plant, ctl.par, mq, mv, nom.M, nom.c, nom.g, nom.p)
    margin = law_given_time(ctl.law, ctl.lpar, tt, Measured(mq, mv, w.y, w.ydot), w.ref, nom, z, w.out)
    u, u_max = w.out.u, ctl.u_max
    for a in range(u.shape[0]):
        if u[a] > u_max[a]:
            u[a] = u_max[a]
        elif u[a] < -u_max[a]:
            u[a] = -u_max[a]
    return margin


@njit(cache=True, inline="always")
def band_of(law, sg):
    """The band the law reports at its last evaluation (its last signal, ``band``), or inf for
    a law without one (``kernels.has_band``), which no error violates."""
    if has_band(law):
        return sg[sg.shape[0] - 1]
    return np.inf


@njit(cache=True, inline="always", error_model="numpy")
def new_work(act, ny, out):
    """A ``bundles.Work`` of scratch arrays for a controller with actuation map ``act`` (nv, nu)
    that writes into ``out`` (a ``LawOut``)."""
    nv = act.shape[0]
    return Work(np.empty(2 * nv), np.empty(ny), np.empty(ny), Reference(np.empty(ny), np.empty(ny), np.empty(ny)),
                new_nominal(act, ny), out)


@njit(cache=True, inline="always", error_model="numpy")
def new_nominal(act, ny):
    """A ``Nominal`` bundle of scratch arrays around the actuation map ``act`` (nv, nu): M, c,
    g, p NaN until a law that uses them has them evaluated (controllers/contract.py)."""
    nv, nu = act.shape[0], act.shape[1]
    return Nominal(np.full((nv, nv), np.nan), np.full(nv, np.nan), np.full(nv, np.nan), np.full(nv, np.nan),
                   act, np.empty(ny), np.empty((nu, ny)))


def nominal_scratch(nv: int, nu: int, ny: int, act: np.ndarray) -> Nominal:
    """``new_nominal`` from Python, with a copy of ``act`` (nv, nu)."""
    return new_nominal(np.ascontiguousarray(act, dtype=float).reshape(nv, nu).copy(), ny)


def work_scratch(act: np.ndarray, ny: int, nz: int, nsig: int) -> Work:
    """``new_work`` from Python, with a copy of ``act`` (nv, nu) and new output arrays."""
    act = np.ascontiguousarray(act, dtype=float).copy()
    return new_work(act, ny, LawOut(np.empty(act.shape[1]), np.empty(nz), np.empty(nsig)))


@njit(cache=True, inline="always", error_model="numpy")
def metrics_update(per, glob, t, weight, e, band, rho_T, u, u_prev, t_final):
    """Accumulates the run metrics at one sample of weight ``weight`` [s].

    per (ny, N_PER_OUTPUT): max |e|, max |e| over t ≥ t_final, violation count, min margin
    band − |e|, last time outside the ρ_T band, entered-ρ_T flag, overshoot (max |e| after
    first entering the ρ_T band), time in violation. glob (N_GLOBAL): peak |u|, ∫‖u‖² dt,
    total variation of u, first violation time (inf if none), has-previous-u flag, samples.
    """
    for i in range(e.shape[0]):
        ae = abs(e[i])
        per[i, M_MAX_E] = max(per[i, M_MAX_E], ae)
        if t >= t_final:
            per[i, M_FINAL_E] = max(per[i, M_FINAL_E], ae)
        margin = band - ae
        per[i, M_MIN_MARGIN] = min(per[i, M_MIN_MARGIN], margin)
        if margin <= 0.0:
            per[i, M_VIOL_N] += 1.0
            per[i, M_VIOL_T] += weight
            if t < glob[G_FIRST_VIOL]:
                glob[G_FIRST_VIOL] = t
        if ae >= rho_T:
            per[i, M_LAST_OUT] = t
        elif per[i, M_ENTERED] == 0.0:
            per[i, M_ENTERED] = 1.0
        if per[i, M_ENTERED] == 1.0:
            per[i, M_OVERSHOOT] = max(per[i, M_OVERSHOOT], ae)
    n2 = 0.0
    for a in range(u.shape[0]):
        glob[G_PEAK_U] = max(glob[G_PEAK_U], abs(u[a]))
        n2 += u[a] * u[a]
        if glob[G_HAVE_PREV] == 1.0:
            glob[G_TV] += abs(u[a] - u_prev[a])
        u_prev[a] = u[a]
    glob[G_HAVE_PREV] = 1.0
    glob[G_ENERGY] += n2 * weight
    glob[G_N] += 1.0


def new_metrics(ny: int):
    per = np.zeros((ny, N_PER_OUTPUT))
    per[:, M_MIN_MARGIN] = np.inf
    per[:, M_LAST_OUT] = -1.0
    glob = np.zeros(N_GLOBAL)
    glob[G_FIRST_VIOL] = np.inf
    return per, glob
