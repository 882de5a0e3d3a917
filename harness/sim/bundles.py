"""The named bundles the compiled loops take: one definition of every field they read.

Each is a ``typing.NamedTuple``, which numba compiles as a named tuple (its fields read by
name, at no cost); each loop function takes a few of them instead of a long positional list.
The law's own bundles (``Measured``, ``Reference``, ``Nominal``, ``LawOut``) are the law
contract's, in ``el_harness.controllers.contract``. Who builds which:

- ``runner`` builds ``Engine``, ``Controller``, ``Truth``, ``Forces``, ``Loop``, ``State`` and
  ``Rows`` for a run (``engine_backend.run_block``, ``ode_backend.rhs_engine`` and ``rhs_analytic``);
- the loops build ``Work``, ``TrueOut``, ``Dynamics`` and ``Sample`` from their own scratch;
- ``batch_backend`` has its own per-batch bundles, with a simulation axis first.

Arrays are float64 unless a field says otherwise; ``nv`` degrees of freedom, ``nu`` inputs,
``ny`` outputs, ``nz`` law states.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from el_harness.controllers.contract import LawOut, Nominal, Reference


class Engine(NamedTuple):
    """One MjModel/MjData pair as compiled code reaches it (``el_harness.sim.capi``)."""

    step: int
    """Address of ``mj_step``."""
    forward: int
    """Address of ``mj_forward``."""
    model: int
    """Address of the ``mjModel``."""
    data: int
    """Address of the ``mjData``."""
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    ctrl: np.ndarray
    applied: np.ndarray
    """``qfrc_applied``: the disturbance D(t)."""
    actuator: np.ndarray
    """``qfrc_actuator``."""
    time: np.ndarray
    """(1,) view of ``data.time`` (``capi.time_view``)."""
    warn: np.ndarray
    """int32 ``data.warning.number`` (mjNWARN,): a change means MuJoCo warned (and may have reset)."""


class Controller(NamedTuple):
    """What the controller is, fixed for a run: the nominal plant, the law, its inputs."""

    plant: Any
    """The plant's tag (``models.tag``): selects its compiled kernels."""
    par: np.ndarray
    """The nominal (controller's) plant parameters (``Params.as_array``)."""
    law: Any
    """The law's tag (``controllers.tag``)."""
    lpar: np.ndarray
    """The law's parameters (``Params.as_array(ny)``)."""
    ref: np.ndarray
    """(ny, 4) reference rows [amplitude, omega, phase, offset] (``closedloop.reference_eval``)."""
    noise: np.ndarray
    """(n, 4) sensor-noise tones on the measured [q, q̇] (``closedloop.tones_eval``)."""
    u_max: np.ndarray
    """(nu,) actuator limit: u is clipped to ±u_max."""
    act: np.ndarray
    """(nv, nu) the nominal actuation map, the law's ``nom.B``."""


class Truth(NamedTuple):
    """The simulated (true) plant, where metrics, logs and the analytic backend need it."""

    par: np.ndarray
    """Its analytic parameters (differ from the nominal under model mismatch)."""
    act: np.ndarray
    """(nv, nu) its actuation map."""
    differs: bool
    """Whether its output can differ from the measured one (sensor noise, a changed output map):
    then metrics and logs evaluate it; otherwise they take the measured output."""


class Forces(NamedTuple):
    """The disturbance D(t) (``closedloop.forces_eval``)."""

    bias: np.ndarray
    """(nv,) constant generalized force."""
    steps: np.ndarray
    """(n, 3) rows [channel, t0, amplitude]."""
    tones: np.ndarray
    """(n, 4) rows [channel, amplitude, omega, phase]."""


class Loop(NamedTuple):
    """The engine loop's constants for a run."""

    h: float
    """Physics timestep [s]."""
    K: int
    """Physics steps per control period."""
    log_every: int
    """Control ticks per log row."""
    t_final: float
    """Start of the final-error window [s]."""
    rho_T: float
    """The law's steady-state band ρ_T (inf for a law without a band)."""
    u_guard: float
    """Divergence guard on |u|."""
    extremes: bool
    """Whether rows carry the extremes since the previous row: the run writes a log, whose
    decimated channels they are for (folding every control tick in has a cost per tick)."""


class State(NamedTuple):
    """What a run carries from one block to the next (the batch: one row per simulation)."""

    z: np.ndarray
    """(nz,) the law's state."""
    u: np.ndarray
    """(nu,) the input held in ``ctrl``."""
    u_prev: np.ndarray
    """(nu,) the previous control tick's input (total variation)."""
    per: np.ndarray
    """(ny, closedloop.N_PER_OUTPUT) per-output metric accumulators."""
    glob: np.ndarray
    """(closedloop.N_GLOBAL,) global metric accumulators."""


class Columns(NamedTuple):
    """Where each quantity starts in a log row (``el_harness.log.layout``; column 0 is t)."""

    q: int
    qvel: int
    yd: int
    yd1: int
    yd2: int
    y: int
    ydot: int
    e: int
    edot: int
    rho: int
    margin: int
    u: int
    dist: int
    z: int
    sig: int
    law_margin: int
    residual: int
    lo: int
    """The minima of columns q .. law_margin since the previous row, in their order."""
    hi: int
    """Their maxima."""


class Rows(NamedTuple):
    """A block's log rows."""

    buf: np.ndarray
    """(rows, layout width) the rows, filled from the top."""
    cols: Columns


class Work(NamedTuple):
    """One controller evaluation's inputs and outputs (``closedloop.controller_eval``)."""

    meas: np.ndarray
    """(2 nv,) the measured state [q, q̇] (with sensor noise)."""
    y: np.ndarray
    """(ny,) the measured output."""
    ydot: np.ndarray
    ref: Reference
    nom: Nominal
    out: LawOut


class TrueOut(NamedTuple):
    """The true plant's output and the tracking error metrics and logs use."""

    y: np.ndarray
    ydot: np.ndarray
    f: np.ndarray
    """(ny,) scratch for the output kernel."""
    binv: np.ndarray
    """(nu, ny) scratch for the output kernel."""
    e: np.ndarray
    """(ny,) e = y − y_d."""


class Dynamics(NamedTuple):
    """Scratch for a plant's ``dynamics_kernel``: M(q), C(q, q̇) q̇, G(q), passive forces."""

    M: np.ndarray
    c: np.ndarray
    g: np.ndarray
    p: np.ndarray


class Sample(NamedTuple):
    """The engine's state at a log row (after ``mj_forward``)."""

    t: float
    q: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    actuator: np.ndarray
    """``qfrc_actuator``."""
    dist: np.ndarray
    """(nv,) D(t) applied over the step."""


def columns(starts: dict[str, int]) -> Columns:
    """``Columns`` from a layout's column starts by log name (``Layout.columns``)."""
    names = {"yd1": "yd_dot", "yd2": "yd_ddot", "ydot": "y_dot", "edot": "e_dot", "dist": "disturbance",
             "lo": "min_q", "hi": "max_q"}
    return Columns(*(int(starts[names.get(f, f)]) for f in Columns._fields))
