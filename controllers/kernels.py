"""Compiled dispatch over the laws: one entry point for every backend.

A law's evaluation is split in two: ``law_time(law, ...)`` (the terms that depend on t alone,
such as ρ(t) and ψ(t), a 3-tuple) and ``law_given_time(law, ...)`` (the rest, the law's
kernel). ``law`` is the law's tag (``controllers.tag``): numba resolves these calls when it
compiles a loop for that tag's type, so the engine loop, the ODE right-hand side and batched
runs each call the law's own kernel directly. There are no ids: a law that is not
registered cannot be compiled against, and no branch can run another law's physics.
``tests/test_dispatch.py`` walks every registered law through both entry points.
"""

from __future__ import annotations

from numba import njit, types
from numba.extending import overload

from el_harness import _tags, controllers
from el_harness.controllers import contract


def _law(tag):
    law = controllers.by_tag(tag.instance_class) if isinstance(tag, types.BaseNamedTuple) else None
    if law is None:
        raise TypeError(f"not the tag of a registered law: {tag}")
    return law


@njit(cache=True, inline="always", error_model="numpy")
def law_time(law, par, ny, t):
    """(a, b, c): what ``law``'s kernel needs of t alone (the law's ``time_terms``)."""
    return _time(law, par, ny, t)


@njit(cache=True, inline="always", error_model="numpy")
def law_given_time(law, par, tt, x, ref, nom, z, out):
    """The law's ``kernel`` (``controllers/contract.py``): writes out.u, out.zdot, out.sg; the margin."""
    return _given_time(law, par, tt, x, ref, nom, z, out)


@njit(cache=True, inline="always")
def uses_dynamics(law):
    """Whether ``law`` reads the nominal model's M, c, g, p (a compile-time constant)."""
    return _uses_dynamics(law)


@njit(cache=True, inline="always")
def has_band(law):
    """Whether ``law`` reports a performance band (its last signal, ``band``; a compile-time
    constant, ``contract.has_band``)."""
    return _has_band(law)


# The stubs numba resolves per tag type (overloads compiled on their own and inlined by LLVM:
# _tags.forwarder says why); Python never calls them.
def _time(law, par, ny, t):
    raise NotImplementedError


def _given_time(law, par, tt, x, ref, nom, z, out):
    raise NotImplementedError


def _uses_dynamics(law):
    raise NotImplementedError


def _has_band(law):
    raise NotImplementedError


@overload(_time, inline="never", jit_options={"forceinline": True})
def _law_time(law, par, ny, t):
    return _tags.forwarder(_law(law).time_terms, "law, par, ny, t", "par, ny, t")


@overload(_given_time, inline="never", jit_options={"forceinline": True})
def _law_given_time(law, par, tt, x, ref, nom, z, out):
    return _tags.forwarder(_law(law).kernel, "law, par, tt, x, ref, nom, z, out", "par, tt, x, ref, nom, z, out")


@overload(_uses_dynamics, inline="never", jit_options={"forceinline": True})
def _law_uses_dynamics(law):
    return _tags.forwarder(bool(contract.option(_law(law), "USES_DYNAMICS")), "law", None)


@overload(_has_band, inline="never", jit_options={"forceinline": True})
def _law_has_band(law):
    return _tags.forwarder(contract.has_band(_law(law)), "law", None)
