"""The contract of a control law: what a law provides, and the bundles its kernel receives.

A law is a module (or any object with these attributes) registered by name (built-ins in
``el_harness.controllers.LAWS``; a plug-in through an entry point or a ``module:attribute``
reference, see docs/extending.md). Required:

- ``NAME`` (str): the name scenarios use (``[controller] law = NAME``).
- ``Params``: a frozen dataclass of the law's parameters, validated at construction
  (``InvalidParameter`` naming the field); ``Params.as_array(ny)`` packs the parameters
  into one float array for the kernel. A law with a performance band ρ(t) carries its
  parameters (``controllers.band.BandParams``: ``rho0``, ``rho_T``, ``kappa``, ``Tf``).
- ``state_size(ny) -> int``, ``initial_state(ny) -> ndarray``, ``state_names(ny) ->
  {name: width}``: the law's own state z (``controllers.base.no_state_*`` for none).
- ``signals(ny) -> {name: width}``: the internal signals the kernel writes into ``out.sg``,
  in order. A law audited against a performance band ends them with ``band`` (width 1), the
  band ρ(t) at t, and its ``Params`` has ``rho_T``; a law without one (e.g. PD) has no
  ``band`` signal, and its runs report no band metrics (absent, not zero: no violations,
  margins or settling time into ρ_T) and log no ρ or margin.
- ``time_params(ny) -> (start, stop)``: the slice of ``as_array`` that ``time_terms`` reads.
- ``time_terms(par, ny, t) -> (a, b, c)``: numba-compiled (``PYTHON``: or Python); what the
  kernel needs of t alone (ρ(t), ψ(t), ...), evaluated once per time for runs that share
  those parameters.
- ``kernel(par, tt, x, ref, nom, z, out) -> margin``: numba-compiled (``PYTHON``: or
  Python), one evaluation: writes ``out.u``, ``out.zdot`` and ``out.sg``; returns the
  distance to the law's own singular boundary (> 0 inside; <= 0 stops the run with status
  ``boundary``; a law that is never singular returns 1.0).

Optional (default):

- ``USES_DYNAMICS`` (False): True when the kernel reads ``nom.M``, ``nom.c``, ``nom.g`` or
  ``nom.p``; only then does the loop evaluate the nominal model's dynamics at the measured
  state (otherwise those arrays hold NaN, so a law that reads them without asking fails loudly).
- ``PYTHON`` (False): True declares a pure-Python law, for prototyping: ``kernel`` and
  ``time_terms`` may be any Python callables (numpy, classes, dicts, scipy), called from the
  compiled loops in numba's object mode (``controllers.kernels``); one of them that is
  numba-compiled all the same is still called as compiled code. A declaration rather than
  detection: a numba law whose ``@njit`` was forgotten is refused at registration, not run
  silently at the cost of a Python call per step. What the Python functions receive: ``par``
  an array, ``tt`` a tuple of three floats, the bundles below as these named tuples of numpy
  arrays; they write ``out.u``, ``out.zdot`` and ``out.sg`` in place and return a number
  (``time_terms``: three). The arrays are the call's own: one the law keeps (a previous
  ``x.y``) holds that call's values, and writing an input changes nothing in the run. An
  exception in either is :class:`LawError` (one line naming the law, the exception and where
  it was raised), which ends the run. The cost per call, and what each backend makes of it:
  docs/extending.md, "Prototyping a law in pure Python".
- ``START_INSIDE_BAND`` (False): True when the law needs the run to start inside its band,
  |e(0)| < ρ(0) (its ``band`` signal at t = 0), as NFCTSM's transformed error does; a run
  that does not is refused before its first step (``InvalidParameter``). Without it only the
  kernel's own margin at t = 0 is checked.
- ``BOUNDARY_EVENT`` ("funnel_boundary"): the name of the event a run that reaches the
  law's boundary (margin <= 0, status ``boundary``) logs.

The kernel's arguments, each a named tuple of float arrays (``ny`` outputs, ``nv`` degrees of
freedom, ``nu`` inputs):

- ``x`` (:class:`Measured`): the measured state (with sensor noise) and the output through the
  controller's nominal output map;
- ``ref`` (:class:`Reference`): y_d and its two derivatives at t;
- ``nom`` (:class:`Nominal`): the controller's nominal model at the measured state;
- ``out`` (:class:`LawOut`): what the kernel writes.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from el_harness.errors import HarnessError


class Measured(NamedTuple):
    q: np.ndarray
    """(nv,) measured generalized positions."""
    qvel: np.ndarray
    """(nv,) measured generalized velocities."""
    y: np.ndarray
    """(ny,) output y = h(q) of the nominal output map."""
    ydot: np.ndarray
    """(ny,) its derivative ẏ."""


class Reference(NamedTuple):
    yd: np.ndarray
    """(ny,) y_d(t)."""
    yd1: np.ndarray
    """(ny,) ẏ_d(t)."""
    yd2: np.ndarray
    """(ny,) ÿ_d(t)."""


class Nominal(NamedTuple):
    M: np.ndarray
    """(nv, nv) mass matrix M(q) (``USES_DYNAMICS`` only)."""
    c: np.ndarray
    """(nv,) Coriolis and centrifugal forces C(q, q̇) q̇ (``USES_DYNAMICS`` only)."""
    g: np.ndarray
    """(nv,) gravity forces G(q) (``USES_DYNAMICS`` only)."""
    p: np.ndarray
    """(nv,) passive forces (springs, dampers) (``USES_DYNAMICS`` only): M q̈ + c + g = p + B u + D."""
    B: np.ndarray
    """(nv, nu) actuation map: generalized force of each input."""
    f: np.ndarray
    """(ny,) drift of the output dynamics ÿ = f + B_y u."""
    binv: np.ndarray
    """(nu, ny) B_y⁻¹, the inverse of the output's input gain."""


class LawOut(NamedTuple):
    u: np.ndarray
    """(nu,) the input (clipped to the scenario's u_max afterwards)."""
    zdot: np.ndarray
    """(nz,) the derivative of the law's state."""
    sg: np.ndarray
    """The signals, ``signals(ny)`` widths in order (the last is the band, if the law has one)."""


@runtime_checkable
class Law(Protocol):
    """The attributes a law provides (see the module docstring for each)."""

    NAME: str
    Params: type

    def state_size(self, ny: int) -> int: ...
    def initial_state(self, ny: int) -> np.ndarray: ...
    def state_names(self, ny: int) -> dict[str, int]: ...
    def signals(self, ny: int) -> dict[str, int]: ...
    def time_params(self, ny: int) -> tuple[int, int]: ...
    time_terms: Any
    kernel: Any


REQUIRED = ("NAME", "Params", "state_size", "initial_state", "state_names", "signals", "time_params",
            "time_terms", "kernel")
OPTIONAL = {"USES_DYNAMICS": False, "PYTHON": False, "START_INSIDE_BAND": False, "BOUNDARY_EVENT": "funnel_boundary"}
COMPILED = ("time_terms", "kernel")
"""The functions the compiled loops call: numba-compiled, unless the law declares ``PYTHON``."""


class LawError(HarnessError):
    """A pure-Python law (``PYTHON``) raised, or returned what is not a margin or three time
    terms: the run stops, and the CLI prints this one line (exit 2)."""


def is_compiled(fn) -> bool:
    """Whether ``fn`` is a numba-compiled function (a dispatcher)."""
    return hasattr(fn, "py_func")


def in_python(law, name: str) -> bool:
    """Whether the loops call ``law``'s ``name`` (one of ``COMPILED``) in object mode: a law
    that declares ``PYTHON`` and whose ``name`` is not numba-compiled."""
    return option(law, "PYTHON") is True and not is_compiled(getattr(law, name))


def missing(law) -> list[str]:
    """The required names ``law`` lacks, and the compiled ones that are not numba functions
    (callables, for a law that declares ``PYTHON``)."""
    gone = [n for n in REQUIRED if not hasattr(law, n)]
    python = getattr(law, "PYTHON", False)
    if not isinstance(python, bool):
        gone.append(f"PYTHON (must be True or False, got {python!r})")
        python = False
    if not isinstance(option(law, "START_INSIDE_BAND"), bool):
        gone.append(f"START_INSIDE_BAND (must be True or False, got {law.START_INSIDE_BAND!r})")
    event = option(law, "BOUNDARY_EVENT")
    if not (isinstance(event, str) and event):
        gone.append(f"BOUNDARY_EVENT (must be a non-empty string, got {event!r})")
    for n in COMPILED:
        if not hasattr(law, n):
            continue
        fn = getattr(law, n)
        if python and not callable(fn):
            gone.append(f"{n} (must be callable)")
        elif not python and not is_compiled(fn):
            gone.append(f"{n} (must be numba-compiled: @numba.njit; or set PYTHON = True for a pure-Python law)")
    if hasattr(law, "signals") and callable(law.signals):
        sig = law.signals(1)
        if "band" in sig and (list(sig)[-1] != "band" or sig["band"] != 1):
            gone.append("signals: a 'band' signal must come last, of width 1")
        params = getattr(law, "Params", None)
        if "band" in sig and params is not None and "rho_T" not in _field_names(params):
            gone.append("Params.rho_T (a law with a 'band' signal states its final band ρ_T, which the settling "
                        "and steady-state metrics are measured against)")
    return gone


def _field_names(params) -> set[str]:
    """The fields of a ``Params`` dataclass (any attribute name of another class)."""
    if dataclasses.is_dataclass(params):
        return {f.name for f in dataclasses.fields(params)}
    return set(dir(params))


def has_band(law) -> bool:
    """Whether the law reports a performance band (a ``band`` signal, which must come last)."""
    return "band" in law.signals(1)


def compiled_sha256(law) -> str:
    """The hash ``law``'s tag carries (``el_harness._tags``): of what the compiled loops take
    from it. A law whose ``time_terms`` and ``kernel`` both run in Python has none of its code
    compiled into them, only ``USES_DYNAMICS`` (the loops look the functions up at each call):
    its tag does not change when its source does, so an edited prototype reuses the loops
    already compiled (and cached) instead of compiling them again."""
    if all(in_python(law, n) for n in COMPILED):
        flags = f"pure-Python law; USES_DYNAMICS={bool(option(law, 'USES_DYNAMICS'))}"
        return hashlib.sha256(flags.encode()).hexdigest()
    from el_harness import _tags

    return _tags.sources_sha256(law)


def option(law, name: str):
    """An optional attribute of ``law``, or its default."""
    return getattr(law, name, OPTIONAL[name])
