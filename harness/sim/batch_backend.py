"""The ``engine`` backend for many runs at once: one ``mujoco.batch.Batch``, one compiled controller pass.

Runs that share a compiled model (``group_key``: model and variant, structural mismatch,
timestep, integrator, law, control period, horizon and log rate) differ only in what is
per simulation: controller gains, reference, disturbances, sensor noise, initial state,
limits and the mass mismatch, which becomes per-simulation ``body_mass`` (followed by
``Batch.set_const``, so every constant the compiler derives from the masses follows too).
Each batch step is

1. one compiled pass over the batch axis (``pre_step``): the previous step's checks, then
   for every running simulation what ``engine_backend.run_block`` does before ``mj_step``:
   D(t) into ``qfrc_applied``; at control steps the reference and the law's terms of t
   alone (``kernels.law_time``: ρ(t), ψ(t)), each evaluated once for the simulations that
   share its parameters, the controller (``closedloop.controller_given_time``), the
   boundary / finite / |u| guard checks, ``closedloop.metrics_update``, ``ctrl`` and
   z ← z + K h ż;
2. at log ticks, ``Batch.forward`` and a second pass (``log_rows``) that writes the log row
   (with the true model's residual at the engine's qacc) before advancing z, as run_block does;
3. ``Batch.step`` on the simulations still running.

The same functions in the same order as run_block, on per-simulation state, so a batched
run gives bit-identical records and metrics to the one-by-one engine backend (tested).
The steps of a block run in one compiled loop (``run_steps``) whose only Python is the
batch's own calls (``Batch.step`` and, at log ticks, ``Batch.forward``), so Python is paid
per batch step, not per simulation step. A simulation that stops (boundary, non-finite,
|u| guard, MuJoCo warning, time not advancing) keeps its status and everything up to that
point; the others continue.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
import types
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import mujoco.batch
import numpy as np
from numba import njit, objmode
from numba.core.errors import NumbaWarning

from el_harness import _compiling, models
from el_harness.controllers.contract import LawOut, Nominal, Reference
from el_harness.controllers.kernels import law_time
from el_harness.sim import closedloop as cl
from el_harness.sim import capi
from el_harness.sim import engine_backend as eb
from el_harness.log import runlog
from el_harness.sim import runner
from el_harness.errors import InputError
from el_harness.status import Status
from el_harness.sim.plant import load_plant, variant_root
from el_harness.sim.scenario import Scenario
from el_harness.sim import bundles
from el_harness.sim.bundles import Controller, Dynamics, Sample, TrueOut, Truth
from el_harness.sim.bundles import Work as WorkBundle
from el_harness.sim.views import borrow, head, row

FIELD_KEYS = ("mass_scale",)
"""Variant keys a batch gives each simulation as model fields (the rest change the model's structure)."""


def _canon(d: dict) -> str:
    return json.dumps(d, sort_keys=True, default=repr)


def split_variant(sc: Scenario) -> tuple[dict, dict]:
    """(structural, per-simulation) parts of the simulated plant's variant ``{**variant, **mismatch}``.

    ``mass_scale`` is per simulation for models that name the bodies it scales
    (``MASS_SCALE_BODIES``); every other key is structural (one compiled model per value).
    """
    true_variant = {**sc.variant, **sc.mismatch}
    module = models.get(sc.model)
    fields = {k: true_variant.pop(k) for k in FIELD_KEYS
              if k in true_variant and hasattr(module, "MASS_SCALE_BODIES")}
    return true_variant, fields


def group_key(sc: Scenario) -> tuple:
    """Runs with equal keys step together in one batch (one compiled model, one step count)."""
    structural, _ = split_variant(sc)
    block, log_every, _ = runner.engine_block(sc)
    return (sc.model, _canon(sc.variant), _canon(structural), float(sc.timestep), sc.integrator,
            sc.law.NAME, sc.steps_per_control, sc.physics_steps, log_every)


def mass_scale_of(sc: Scenario) -> np.ndarray:
    """The simulated plant's mass factors, one per ``MASS_SCALE_BODIES`` (validated, ModelError)."""
    module = models.get(sc.model)
    if not hasattr(module, "MASS_SCALE_BODIES"):
        return np.ones(0)  # a plant without a per-simulation mass_scale (models/contract.py)
    _, fields = split_variant(sc)
    return np.array(module.mass_scales(fields.get("mass_scale", 1.0)), dtype=float)


def _groups(rows: np.ndarray) -> np.ndarray:
    """Per simulation, the first simulation whose row has the same bits (int64 (nsim,))."""
    first: dict[bytes, int] = {}
    return np.array([first.setdefault(np.ascontiguousarray(r).tobytes(), s) for s, r in enumerate(rows)],
                    dtype=np.int64)


def _stack(arrays: list[np.ndarray], width: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of differing counts padded into (n, max rows, width), with the counts (n,)."""
    counts = np.array([a.shape[0] for a in arrays], dtype=np.int64)
    out = np.zeros((len(arrays), max(1, int(counts.max(initial=0))), width))
    for i, a in enumerate(arrays):
        out[i, :a.shape[0]] = a
    return out, counts


class Run(NamedTuple):
    """Per-simulation progress of a batch (each (nsim,))."""

    running: np.ndarray
    """uint8: 1 while the simulation runs."""
    status: np.ndarray
    """int64 stop code (``engine_backend``'s, ``ENGINE_ERROR`` included)."""
    done: np.ndarray
    """int64 steps taken."""
    warn0: np.ndarray
    """int64 MuJoCo warning count at the start."""
    t_before: np.ndarray
    """Engine time before the step being taken."""


class Bound(NamedTuple):
    """The batch's live ``mujoco.batch`` arrays (``Batch.bind``), a simulation per row."""

    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    applied: np.ndarray
    """``qfrc_applied``."""
    time: np.ndarray
    warning: np.ndarray
    """(nsim, mjNWARN, 2) MuJoCo's warnings; [:, :, 1] the counts."""
    qacc: np.ndarray
    actuator: np.ndarray
    """``qfrc_actuator``."""


class Fixed(NamedTuple):
    """Per-simulation inputs of a batch (a row each) and the batch's shared constants."""

    plant: Any
    """The plant's tag (``models.tag``)."""
    mpar: np.ndarray
    """Nominal (controller's) plant parameters."""
    tpar: np.ndarray
    """True (simulated) plant parameters."""
    law: Any
    """The law's tag (``controllers.tag``)."""
    lpar: np.ndarray
    ref: np.ndarray
    """(nsim, ny, 4) reference rows."""
    noise: np.ndarray
    """(nsim, max tones, 4) sensor-noise tones; the first ``n_noise[s]`` rows are simulation s's."""
    n_noise: np.ndarray
    u_max: np.ndarray
    bias: np.ndarray
    fsteps: np.ndarray
    """(nsim, max steps, 3) force steps, the first ``n_fsteps[s]`` simulation s's."""
    n_fsteps: np.ndarray
    tones: np.ndarray
    """(nsim, max tones, 4) force tones, the first ``n_tones[s]`` simulation s's."""
    n_tones: np.ndarray
    u_guard: np.ndarray
    t_final: np.ndarray
    rho_T: np.ndarray
    true_out: np.ndarray
    """uint8: metrics and logs evaluate the true plant's output (``bundles.Truth.differs``)."""
    ref_group: np.ndarray
    """The first simulation with the same reference rows (``_groups``)."""
    time_group: np.ndarray
    """The same for the law's ``time_params`` entries."""
    act: np.ndarray
    """(nv, nu) the nominal actuation map."""
    tact: np.ndarray
    """(nv, nu) the simulated plant's."""
    h: float
    K: int
    log_every: int
    cols: bundles.Columns
    """Where each quantity sits in a row (``el_harness.log.layout``)."""
    extremes: bool
    """Whether rows carry the extremes since the previous row (the batch writes logs)."""


class Work(NamedTuple):
    """Per-simulation scratch (a row each), kept from ``pre_step`` for ``log_rows``."""

    meas: np.ndarray
    y: np.ndarray
    ydot: np.ndarray
    yd: np.ndarray
    yd1: np.ndarray
    yd2: np.ndarray
    f: np.ndarray
    binv: np.ndarray
    zdot: np.ndarray
    sg: np.ndarray
    margin: np.ndarray
    dist: np.ndarray
    e: np.ndarray
    yt: np.ndarray
    """The true plant's output (``bundles.TrueOut``) and ẏ, f, B⁻¹ below."""
    ydt: np.ndarray
    ft: np.ndarray
    binvt: np.ndarray
    cur: np.ndarray
    """(nsim, layout width) the sampled columns of the last control tick."""
    ext: np.ndarray
    """(nsim, 2, n) the extremes since each simulation's previous row (``engine_backend.new_extremes``)."""


class Log(NamedTuple):
    """A block's log rows."""

    buf: np.ndarray
    """(nsim, rows per block, layout width)."""
    rows: np.ndarray
    """int64 (nsim,) rows written so far in this block, advanced by ``log_rows``."""


class Pass(NamedTuple):
    """What one ``pre_step`` pass does."""

    check_prev: bool
    """First check the step the batch just took (warnings, time, finite state)."""
    control: bool
    """Then prepare this step (disturbance, controller, checks, metrics, ctrl)."""
    defer_log: bool
    """A log tick: leave the row and z ← z + K h ż to ``log_rows``."""


@njit(cache=True, inline="always")
def _sim(fixed, work, state, s, nom):
    """Simulation s's controller, its scratch and the true plant's (``el_harness.sim.bundles``),
    as borrowed rows."""
    ctl = Controller(fixed.plant, row(fixed.mpar, s), fixed.law, row(fixed.lpar, s), row(fixed.ref, s),
                     head(fixed.noise, s, fixed.n_noise[s]), row(fixed.u_max, s), borrow(fixed.act))
    w = WorkBundle(row(work.meas, s), row(work.y, s), row(work.ydot, s),
                   Reference(row(work.yd, s), row(work.yd1, s), row(work.yd2, s)), nom,
                   LawOut(row(state.u, s), row(work.zdot, s), row(work.sg, s)))
    truth = Truth(row(fixed.tpar, s), borrow(fixed.tact), fixed.true_out[s])
    tr = TrueOut(row(work.yt, s), row(work.ydt, s), row(work.ft, s), row(work.binvt, s), row(work.e, s))
    return ctl, w, truth, tr


@njit(cache=True, error_model="numpy", nogil=True)
def pre_step(step, what, run, bound, fixed, state, work, ids, n_ids):
    """One batch step's compiled pass before the engine steps; returns how many still run.

    Args:
      step: the step about to be taken (t = step h [s]).
      what: a ``Pass``.
      run, bound, fixed, state, work: the batch's ``Run``, ``Bound``, ``Fixed``,
        ``bundles.State`` (a row per simulation) and ``Work``.
      ids, n_ids: the simulations to visit, ``ids[:n_ids]`` (at least those still running).
        Loading each index keeps LLVM from strength-reducing the ~40 per-simulation row
        addresses into induction variables, which it spilled to the stack and updated for
        every simulation visited (a ``for s in range(nsim)`` loop is several times slower over
        stopped simulations; docs/architecture.md).
    """
    running, status, done, warn0, t_before = run.running, run.status, run.done, run.warn0, run.t_before
    qpos, qvel, ctrl, applied, d_time, warning = bound.qpos, bound.qvel, bound.ctrl, bound.applied, bound.time, \
        bound.warning
    law, h, K = fixed.law, fixed.h, fixed.K
    z = state.z
    nv = qpos.shape[1]
    nu = state.u.shape[1]
    nz = z.shape[1]
    t = step * h
    n_running = 0
    ref_src = -1  # a simulation whose (yd, yd1, yd2) rows hold its reference at t
    time_src = -1  # the simulation whose law terms of t alone ``tt`` holds
    tt = (0.0, 0.0, 0.0)
    ny = work.y.shape[1]
    # The nominal model's terms, shared by the simulations visited one after the other: NaN
    # unless the law asks for them (controllers/contract.py, USES_DYNAMICS).
    nM, nc, ng, npas = np.full((nv, nv), np.nan), np.full(nv, np.nan), np.full(nv, np.nan), np.full(nv, np.nan)
    for k in range(n_ids):
        s = ids[k]
        if running[s] == 0:
            continue
        if what.check_prev:
            wsum = 0
            for j in range(warning.shape[1]):
                wsum += warning[s, j, 1]
            stop = eb.step_status(wsum, warn0[s], d_time[s], t_before[s], row(qpos, s), row(qvel, s))
            done[s] += 1
            if stop != eb.OK:
                status[s] = stop
                running[s] = 0
                continue
        if what.control:
            # Per-simulation rows as borrowed views (el_harness.sim.views: no reference counting).
            dist_s = row(work.dist, s)
            cl.forces_eval(row(fixed.bias, s), head(fixed.fsteps, s, fixed.n_fsteps[s]),
                           head(fixed.tones, s, fixed.n_tones[s]), t, dist_s)
            for j in range(nv):
                applied[s, j] = dist_s[j]
            if step % K == 0:
                nom = Nominal(borrow(nM), borrow(nc), borrow(ng), borrow(npas), borrow(fixed.act), row(work.f, s),
                              row(work.binv, s))
                ctl, w, truth, tr = _sim(fixed, work, state, s, nom)
                ref = w.ref
                # The reference once per batch step for the simulations whose reference rows are
                # the same bits (a copy of the same function's values: results unchanged).
                if ref_src >= 0 and fixed.ref_group[s] == fixed.ref_group[ref_src]:
                    for i in range(ref.yd.shape[0]):
                        ref.yd[i] = work.yd[ref_src, i]
                        ref.yd1[i] = work.yd1[ref_src, i]
                        ref.yd2[i] = work.yd2[ref_src, i]
                else:
                    cl.reference_eval(ctl.ref, t, ref.yd, ref.yd1, ref.yd2)
                    ref_src = s
                # Likewise the law's terms of t alone (ρ(t), ψ(t)): the same function of the same bits.
                if time_src < 0 or fixed.time_group[s] != fixed.time_group[time_src]:
                    tt = law_time(law, ctl.lpar, ny, t)
                    time_src = s
                m = cl.controller_given_time(ctl, tt, t, row(qpos, s), row(qvel, s), row(z, s), w)
                work.margin[s] = m
                band = cl.band_of(law, w.out.sg)
                if m <= 0.0:
                    status[s] = eb.BOUNDARY
                    running[s] = 0
                    continue
                u_s = w.out.u
                code = eb.input_status(u_s, w.out.zdot, fixed.u_guard[s])
                if code != eb.OK:
                    status[s] = code
                    running[s] = 0
                    continue
                eb.true_error(fixed.plant, truth, row(qpos, s), row(qvel, s), w, tr)
                cur_s = row(work.cur, s)
                if fixed.extremes or what.defer_log:  # a log tick, whose row log_rows copies from cur
                    eb.sample_row(cur_s, fixed.cols, law, t, row(qpos, s), row(qvel, s), dist_s, w, tr, row(z, s), m)
                    eb.extremes_update(cur_s, fixed.cols, row(work.ext, s))
                cl.metrics_update(row(state.per, s), row(state.glob, s), t, K * h, tr.e, band, fixed.rho_T[s], u_s,
                                  row(state.u_prev, s), fixed.t_final[s])
                for a in range(nu):
                    ctrl[s, a] = u_s[a]
                if not what.defer_log:
                    for j in range(nz):
                        z[s, j] += K * h * w.out.zdot[j]
            t_before[s] = d_time[s]
        n_running += 1
    return n_running


@njit(cache=True, error_model="numpy", nogil=True)
def log_rows(step, run, bound, fixed, state, work, log):
    """The log rows of a log tick, after ``Batch.forward``; then z ← z + K h ż (as run_block)."""
    running = run.running
    qpos, qvel, qacc, actuator = bound.qpos, bound.qvel, bound.qacc, bound.actuator
    z = state.z
    h, K = fixed.h, fixed.K
    nsim = running.shape[0]
    nv = qpos.shape[1]
    nz = z.shape[1]
    ny = work.y.shape[1]
    nu = state.u.shape[1]
    t = step * h
    dyn = Dynamics(np.empty((nv, nv)), np.empty(nv), np.empty(nv), np.empty(nv))
    # The true plant's bundle only is read here; the nominal terms stay unread.
    nom = Nominal(np.empty((nv, nv)), np.empty(nv), np.empty(nv), np.empty(nv), fixed.act, np.empty(ny),
                  np.empty((nu, ny)))
    rows, buf, cols = log.rows, log.buf, fixed.cols
    for s in range(nsim):
        if running[s] == 0:
            continue
        if rows[s] < buf.shape[1]:
            _, _, truth, _ = _sim(fixed, work, state, s, nom)
            rec, cur = buf[s, rows[s]], row(work.cur, s)
            for j in range(rec.shape[0]):
                rec[j] = cur[j]
            at = Sample(t, row(qpos, s), row(qvel, s), row(qacc, s), row(actuator, s), row(work.dist, s))
            eb.residual(rec, cols, fixed.plant, truth, at, dyn)
            eb.extremes_flush(rec, cols, row(work.ext, s), fixed.extremes)
            rows[s] += 1
        for j in range(nz):
            z[s, j] += K * h * work.zdot[s, j]


class Plants:
    """The group's compiled model and, per simulation, the mass factors and MJCF texts."""

    def __init__(self, scenarios: list[Scenario]):
        sc0 = scenarios[0]
        self.module = models.get(sc0.model)
        self.structural, _ = split_variant(sc0)
        self.nominal = load_plant(sc0.model, variant=sc0.variant)
        self.base = load_plant(sc0.model, variant=self.structural, timestep=sc0.timestep, integrator=sc0.integrator)
        self.scales = np.stack([mass_scale_of(sc) for sc in scenarios]) if hasattr(
            self.module, "MASS_SCALE_BODIES") else None
        self._sc0 = sc0
        self._root = None

    def scaled(self, s: int) -> bool:
        """Whether simulation s has masses other than the compiled model's."""
        return self.scales is not None and bool(np.any(self.scales[s] != 1.0))

    def _tree(self) -> None:
        """The group's PyMJCF tree (made once), its scaled bodies and their unscaled masses."""
        if self._root is None:
            sc = self._sc0
            self._root = variant_root(sc.model, variant=self.structural, timestep=sc.timestep,
                                      integrator=sc.integrator)
            self._bodies = [self._root.find("body", n) for n in self.module.MASS_SCALE_BODIES]
            self._masses = [b.inertial.mass for b in self._bodies]

    def _apply(self, s: int) -> list[float]:
        """Scales the group's MJCF tree as ``load_plant`` would for simulation s; returns the
        scaled bodies' masses, exactly as the MJCF text carries them (%.17g round-trips)."""
        self._tree()
        for b, m in zip(self._bodies, self._masses):
            b.inertial.mass = m
        self.module.scale_masses(self._root, self.scales[s])
        return [float(b.inertial.mass) for b in self._bodies]

    def masses(self) -> np.ndarray:
        """Per-simulation ``body_mass`` (nsim, nbody): what each simulation's MJCF compiles to."""
        ids = [mujoco.mj_name2id(self.base.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in self.module.MASS_SCALE_BODIES]
        out = np.tile(self.base.model.body_mass, (self.scales.shape[0], 1))
        for s in range(out.shape[0]):
            if self.scaled(s):
                out[s, ids] = self._apply(s)
        return out

    def true_xml(self, s: int) -> str:
        """The MJCF ``load_plant`` compiles for simulation s (the log's ``model.xml``).

        The same text ``to_xml_string`` gives for the scaled tree (tested), built from a
        template of the tree with only the scaled masses left open: serializing the whole
        tree per simulation was a large share of a sweep of short runs (docs/performance.md).
        """
        if not self.scaled(s):
            return self.base.xml
        self._apply(s)
        template = self.xml_template()
        if template is None:
            return self._root.to_xml_string()
        return template.format(*(b.inertial.get_attribute_xml_string("mass") for b in self._bodies))

    def serialized_xml(self, s: int) -> str:
        """Simulation s's MJCF serialized from the whole scaled tree: what ``true_xml``'s
        template must reproduce (the slow path, taken when no template can be made)."""
        self._apply(s)
        return self._root.to_xml_string()

    def xml_template(self) -> str | None:
        """The tree's XML with each scaled body's mass text as a ``str.format`` field (``mass="{i}"``),
        or None if a mass text is not unique in it (then every call serializes the tree)."""
        if not hasattr(self, "_template"):
            self._tree()
            saved = [b.inertial.mass for b in self._bodies]
            try:
                # Sentinels: values no model carries, each with its own text.
                for i, b in enumerate(self._bodies):
                    b.inertial.mass = 7.0e12 + 1.0e11 * i + 0.123456789
                texts = [f'mass="{b.inertial.get_attribute_xml_string("mass")}"' for b in self._bodies]
                xml = self._root.to_xml_string().replace("{", "{{").replace("}", "}}")
                self._template = None
                if len(set(texts)) == len(texts) and all(xml.count(t) == 1 for t in texts):
                    for i, t in enumerate(texts):
                        xml = xml.replace(t, f'mass="{{{i}}}"')
                    self._template = xml
            finally:
                for b, m in zip(self._bodies, saved):
                    b.inertial.mass = m
        return self._template


def run_batch(scenarios: list[Scenario], *, log_files: list | None = None, nthread: int = 1,
              keep_records: bool = True, persistent: bool = False) -> list[runner.RunResult]:
    """Runs scenarios of one ``group_key`` together on the engine backend.

    Args:
      scenarios: the runs, all with the same ``group_key``.
      log_files: an MCAP path per run (None: no log for that run); logging as each
        scenario's ``[logging]`` says. Default: no logs.
      nthread: threads of the batch (``mujoco.batch``); the compiled passes run on the
        caller's thread.
      keep_records: keep every log row in the results (False: only the last row, which is
        what a diverged run's final state needs; bounds memory in long sweeps).
      persistent: True keeps one MjData per simulation (``mujoco.batch``'s persistent
        mode); False, the default (as it is ``mujoco.batch``'s), steps every simulation's
        state rows on one MjData per thread. Same results bit for bit (tested on every
        group of tests/test_batch_backend.py); non-persistent is the faster (no
        per-simulation MjData competing for the cache; docs/architecture.md).

    Returns:
      One RunResult per scenario, in order; ``wall_time`` is the batch's wall time divided by
      the number of simulations (their share of it).

    Raises:
      InputError: scenarios of different groups; what ``runner.run`` raises for a bad start.
    """
    if not scenarios:
        return []
    capi.require_jit("a batched sweep")
    nsim = len(scenarios)
    key = group_key(scenarios[0])
    for sc in scenarios[1:]:
        if group_key(sc) != key:
            raise InputError("run_batch needs runs that share one compiled model (el_harness.sim.batch_backend.group_key)")
    sc0 = scenarios[0]
    plants = Plants(scenarios)
    nominal, base = plants.nominal, plants.base
    layout = runner.layout_for(sc0, base)
    ny, nv, nu = sc0.ny, base.model.nv, base.model.nu
    for sc in scenarios:
        runner.check_start(sc, nominal)
    y0s = [runner.initial_error(sc, nominal) for sc in scenarios]

    batch = mujoco.batch.Batch(base.model, nsim, nthread, persistent=persistent)
    trues = [base] * nsim
    if any(plants.scaled(s) for s in range(nsim)):
        batch.expand("body_mass")[...] = plants.masses()
        batch.set_const()  # every constant the compiler derives from the masses follows
        for s in range(nsim):
            if plants.scaled(s):
                trues[s] = dataclasses.replace(base, params=plants.module.params_from_model(batch.get_model(s)))
    tpars = np.stack([p.params.as_array() for p in trues])
    true_out = np.array([runner.true_output_differs(sc, nominal, p) for sc, p in zip(scenarios, trues)],
                        dtype=np.uint8)
    qpos, qvel = batch.bind("qpos"), batch.bind("qvel")
    qpos[...] = np.stack([sc.qpos0 for sc in scenarios])
    qvel[...] = np.stack([sc.qvel0 for sc in scenarios])
    bound = Bound(qpos, qvel, batch.bind("ctrl"), batch.bind("qfrc_applied"), batch.bind("time"), batch.warning,
                  batch.bind("qacc"), batch.bind("qfrc_actuator"))

    noise, n_noise = _stack([sc.noise for sc in scenarios], 4)
    fsteps, n_fsteps = _stack([sc.forces.steps for sc in scenarios], 3)
    tones, n_tones = _stack([sc.forces.tones for sc in scenarios], 4)
    fixed_ref = np.stack([sc.reference for sc in scenarios])
    lpars = np.stack([sc.law_params.as_array(ny) for sc in scenarios])
    lo, hi = sc0.law.time_params(ny)
    _, log_every, _ = runner.engine_block(sc0)
    fixed = Fixed(sc0.plant_tag, np.tile(nominal.params.as_array(), (nsim, 1)), tpars, sc0.law_tag,
                  lpars, fixed_ref,
                  noise, n_noise, np.stack([sc.u_max for sc in scenarios]),
                  np.stack([sc.forces.bias for sc in scenarios]), fsteps, n_fsteps, tones, n_tones,
                  np.array([sc.u_guard for sc in scenarios], dtype=float),
                  np.array([sc.t_final for sc in scenarios]),
                  np.array([sc.rho_T for sc in scenarios]), true_out, _groups(fixed_ref),
                  _groups(lpars[:, lo:hi]), runner.actuation(nominal), runner.actuation(base),
                  float(sc0.timestep), int(sc0.steps_per_control), int(log_every), runner.engine_columns(layout),
                  any(sc.log_enabled and f is not None for sc, f in zip(scenarios, log_files or [None] * nsim)))
    nz = sc0.law.state_size(ny)
    metrics = [cl.new_metrics(ny) for _ in scenarios]
    state = bundles.State(np.stack([sc.law.initial_state(ny).astype(float) for sc in scenarios]),
                          np.zeros((nsim, nu)), np.zeros((nsim, nu)), np.stack([m[0] for m in metrics]),
                          np.stack([m[1] for m in metrics]))
    work = Work(np.empty((nsim, 2 * nv)), np.empty((nsim, ny)), np.empty((nsim, ny)), np.empty((nsim, ny)),
                np.empty((nsim, ny)), np.empty((nsim, ny)), np.empty((nsim, ny)), np.empty((nsim, nu, ny)),
                np.empty((nsim, nz)), np.empty((nsim, layout.nsig)), np.empty(nsim), np.empty((nsim, nv)),
                np.empty((nsim, ny)), np.empty((nsim, ny)), np.empty((nsim, ny)), np.empty((nsim, ny)),
                np.empty((nsim, nu, ny)), np.empty((nsim, layout.width)),
                np.stack([eb.new_extremes(layout.n_extremes)] * nsim))
    warn0 = batch.warning[:, :, 1].sum(axis=1).astype(np.int64)
    run = Run(np.ones(nsim, dtype=np.uint8), np.zeros(nsim, dtype=np.int64), np.zeros(nsim, dtype=np.int64), warn0,
              np.zeros(nsim))
    running, status, done = run.running, run.status, run.done

    errors: dict[int, str] = {}
    sinks: list = [None] * nsim
    log_files = list(log_files) if log_files is not None else [None] * nsim
    try:
        for s, sc in enumerate(scenarios):
            if sc.log_enabled and log_files[s] is not None:
                true_like = types.SimpleNamespace(xml=plants.true_xml(s))
                sinks[s] = runlog.RunLog(Path(log_files[s]), sc, "engine", layout, true_like, nominal)
        t0, compiled0 = time.perf_counter(), _compiling.total()
        with runner.Interrupt() as intr, capi.engine_timers_off():
            blocks, flags = _loop(sc0, batch, run, bound, fixed, state, work, layout, sinks, keep_records, intr,
                                  errors)
        compiled = _compiling.total() - compiled0
        wall = time.perf_counter() - t0 - compiled  # compiling is not the runs' speed
    except BaseException as exc:
        for sink in sinks:
            if sink is not None:
                sink.abort(exc)
        raise

    h = sc0.timestep
    results = []
    final_q, final_v = np.array(qpos), np.array(qvel)
    z = state.z
    cols = layout.columns()
    for s, sc in enumerate(scenarios):
        steps = int(done[s])
        code = int(status[s])
        if code != eb.OK:
            st, message = runner.engine_stop(sc, code, steps * h, batch.warning[s, :, 1], errors.get(s, ""))
        elif flags[s]:
            st, message = Status.INTERRUPTED, f"{flags[s]} at t = {steps * h:.6g} s"
        else:
            st, message = Status.COMPLETED, ""
        records = np.concatenate(blocks[s]) if blocks[s] else np.empty((0, layout.width))
        if st != Status.DIVERGED:
            fin = np.concatenate([final_q[s], final_v[s], z[s]])
        elif len(records):
            last = records[-1]
            fin = np.concatenate([last[cols["q"]], last[cols["qvel"]], z[s]])
        else:
            fin = np.concatenate([np.full(2 * nv, np.nan), z[s]])
        out = runner.BackendResult(st, message, steps * h, steps, records, state.per[s], state.glob[s], fin)
        result = runner.assemble(sc, "engine", layout, out, wall / nsim, y0s[s])
        result.metrics["compile_time"] = compiled / nsim  # each run's share, as its wall time
        if sinks[s] is not None:
            try:
                result.log = str(sinks[s].finish(result))
            except BaseException as exc:
                for sink in sinks[s + 1:]:
                    if sink is not None:
                        sink.abort(exc)
                raise
        results.append(result)
    return results


def _loop(sc0, batch, run, bound, fixed, state, work, layout, sinks, keep_records, intr, errors):
    """Steps the batch block by block; returns each simulation's row blocks and interrupt flags."""
    n_total = sc0.physics_steps  # the last whole step not past the duration, as runner.run_engine
    block, _, rows_per_block = runner.engine_block(sc0)
    running = run.running
    nsim = running.shape[0]
    blocks = [[] for _ in range(nsim)]
    flags = [None] * nsim
    rows = np.zeros(nsim, dtype=np.int64)
    ids = np.arange(nsim, dtype=np.int32)
    n_running = nsim
    step = 0
    _current.batch = _Current(batch, ids, run, errors)
    try:
        while step < n_total and n_running:
            n = min(block, n_total - step)
            logbuf = np.empty((nsim, rows_per_block, layout.width))
            rows[:] = 0
            n_running = run_steps(step, n, n_running, run, bound, fixed, state, work, Log(logbuf, rows), ids)
            step += n
            for s in range(nsim):
                r = int(rows[s])
                if r:
                    chunk = logbuf[s, :r].copy()
                    if keep_records:
                        blocks[s].append(chunk)
                    else:
                        blocks[s] = [chunk[-1:]]
                    if sinks[s] is not None:
                        sinks[s].rows(chunk)
            if intr.flag and n_running:
                for s in np.flatnonzero(running):
                    flags[s] = intr.flag
                running[:] = 0
                n_running = 0
    finally:
        _current.batch = None
    return blocks, flags


class _Current:
    """The Python side of the batch ``run_steps`` is stepping (its ``objmode`` calls)."""

    def __init__(self, batch, ids, run, errors):
        self.batch, self.ids, self.run, self.errors = batch, ids, run, errors
        self.nsim = ids.shape[0]

    def running(self, nid: int):
        """The ids ``mujoco.batch`` takes: None for all, else the first nid of ``ids``."""
        return None if nid == self.nsim else self.ids[:nid]


_current = threading.local()
"""Per thread (a Dask worker may run batches on several): the batch being stepped."""


def _forward(nid: int) -> None:
    cur = _current.batch
    cur.batch.forward(cur.running(nid))


def _batch_step(nid: int) -> None:
    cur = _current.batch
    _step(cur.batch, cur.running(nid), cur.run, cur.errors)


@njit(cache=True, inline="always")
def _running_ids(running, ids):
    n = 0
    for s in range(running.shape[0]):
        if running[s]:
            ids[n] = s
            n += 1


# numba notes at compile time that the objmode calls hold the GIL (the passes between them do not).
warnings.filterwarnings("ignore", message="Code running in object mode won't allow parallel execution",
                        category=NumbaWarning)


@njit(cache=True, error_model="numpy", nogil=True)
def run_steps(step0, n, n_running, run, bound, fixed, state, work, log, ids):
    """Up to n batch steps from step0 in compiled code, the last one checked; returns n_running.

    Each step: ``pre_step``; at a log tick ``Batch.forward`` and ``log_rows``; ``Batch.step``.
    The two batch calls are the only Python in the loop (``objmode``, on the simulations in
    ``ids[:n_running]``): a Python loop calling ``pre_step`` would pay numba's dispatch of its
    arguments at every step instead.
    """
    running = run.running
    K, log_every = fixed.K, fixed.log_every
    pending = False
    for j in range(n):
        st = step0 + j
        tick = st % K == 0 and (st // K) % log_every == 0
        now = pre_step(st, Pass(pending, True, tick), run, bound, fixed, state, work, ids, n_running)
        pending = False
        if now != n_running:
            n_running = now
            _running_ids(running, ids)
        if now == 0:
            break
        if tick:
            with objmode():
                _forward(n_running)
            log_rows(st, run, bound, fixed, state, work, log)
        with objmode():
            _batch_step(n_running)
        pending = True
    if pending:  # check the block's last step
        now = pre_step(step0 + n, Pass(True, False, False), run, bound, fixed, state, work, ids, n_running)
        if now != n_running:
            n_running = now
            _running_ids(running, ids)
    return n_running


def _step(batch, ids, run, errors: dict) -> None:
    """Batch.step; a simulation MuJoCo raised an error in stops with ``ENGINE_ERROR`` (its state is kept)."""
    try:
        batch.step(ids)
    except mujoco.batch.SimulationError as exc:
        running, status = run.running, run.status
        for s in exc.ids:
            running[s] = 0
            status[s] = eb.ENGINE_ERROR
            errors[int(s)] = batch.error(int(s))


def warm_up() -> None:
    """Compiles (or loads from numba's cache) the batch passes, e.g. before forking workers."""
    from el_harness.sim import scenario

    sc = scenario.load("arm-nfctsm", ["logging.enabled=false"], duration=1e-5)
    # Two simulations: with one, mujoco.batch's bound (1, n) views count as C-contiguous and
    # numba compiles a specialization no real batch uses (each worker then compiled its own).
    run_batch([sc, sc])
