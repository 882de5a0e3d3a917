"""Compiled dispatch over the laws: one entry point for every backend.

A law's evaluation is split in two: ``law_time(law, ...)`` (the terms that depend on t alone,
such as ρ(t) and ψ(t), a 3-tuple) and ``law_given_time(law, ...)`` (the rest, the law's
kernel). ``law`` is the law's tag (``controllers.tag``): numba resolves these calls when it
compiles a loop for that tag's type, so the engine loop, the ODE right-hand side and batched
runs each call the law's own kernel directly. There are no ids: a law that is not
registered cannot be compiled against, and no branch can run another law's physics.
``tests/test_dispatch.py`` walks every registered law through both entry points.

A pure-Python law (``PYTHON``, ``controllers/contract.py``) is reached the same way: its
overload calls ``_python_time`` / ``_python_given_time``, compiled code that copies the
arguments and calls the law's Python function in numba's object mode (``objmode``: it takes
the GIL for the call, also inside the loops that release it). Those are compiled once per
tag type and cached with the loops: they hold no reference to the law's code, which
``_call_*`` looks up by the tag at every call (``contract.compiled_sha256`` says why that
matters). ``tests/test_python_law.py``; the cost per call: ``bench/python_law_bench.py``.
"""

from __future__ import annotations

import sys
import traceback

import numpy as np
from numba import njit, objmode, types
from numba.extending import overload

from el_harness import _tags, controllers
from el_harness.controllers import contract
from el_harness.controllers.contract import LawError, LawOut, Measured, Nominal, Reference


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
    if contract.in_python(_law(law), "time_terms"):
        return _tags.forwarder(_python_time, "law, par, ny, t", "law, par, ny, t")
    return _tags.forwarder(_law(law).time_terms, "law, par, ny, t", "par, ny, t")


@overload(_given_time, inline="never", jit_options={"forceinline": True})
def _law_given_time(law, par, tt, x, ref, nom, z, out):
    if contract.in_python(_law(law), "kernel"):
        return _tags.forwarder(_python_given_time, "law, par, tt, x, ref, nom, z, out",
                               "law, par, tt, x, ref, nom, z, out")
    return _tags.forwarder(_law(law).kernel, "law, par, tt, x, ref, nom, z, out", "par, tt, x, ref, nom, z, out")


@overload(_uses_dynamics, inline="never", jit_options={"forceinline": True})
def _law_uses_dynamics(law):
    return _tags.forwarder(bool(contract.option(_law(law), "USES_DYNAMICS")), "law", None)


@overload(_has_band, inline="never", jit_options={"forceinline": True})
def _law_has_band(law):
    return _tags.forwarder(contract.has_band(_law(law)), "law", None)


# A pure-Python law's calls. The loops pass borrowed views (el_harness.sim.views) and per-call
# scratch, which a Python function could keep past the call (a previous x.y, a history) and
# read after their memory was reused or freed: what Python sees is never those. time_terms
# gets a copy of par. The kernel's bundles are packed into one new array (one object to
# box: boxing the 17 arrays and 4 bundles one by one cost most of a call), which Python
# copies into a workspace of arrays and bundles it keeps between calls (_Workspace). out is
# packed too (a kernel may read what it wrote last) and unpacked after a call that returned.
@njit(cache=True, error_model="numpy")
def _python_time(law, par, ny, t):
    own = par.copy()
    with objmode(tt="UniTuple(float64, 3)"):
        tt = _call_time_terms(law, own, ny, t)
    return tt


@njit(cache=True, inline="always")
def _packed_size(npar, nv, ny, nu, nz, nsig):
    """The length of a kernel call's packed bundles: par; x; ref; nom; z; out."""
    return npar + (2 * nv + 2 * ny) + 3 * ny + (nv * nv + 3 * nv + nv * nu + ny + nu * ny) + nz + (nu + nz + nsig)


@njit(cache=True, inline="always")
def _put(pack, k, a):
    for i in range(a.shape[0]):
        pack[k + i] = a[i]
    return k + a.shape[0]


@njit(cache=True, inline="always")
def _put2(pack, k, a):
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            pack[k] = a[i, j]
            k += 1
    return k


@njit(cache=True, inline="always")
def _get(pack, k, a):
    for i in range(a.shape[0]):
        a[i] = pack[k + i]
    return k + a.shape[0]


@njit(cache=True, error_model="numpy")
def _python_given_time(law, par, tt, x, ref, nom, z, out):
    # the contract's shapes (controllers/contract.py), which every caller's bundles have
    npar, nv, ny, nu, nz, nsig = par.shape[0], x.q.shape[0], x.y.shape[0], out.u.shape[0], z.shape[0], out.sg.shape[0]
    sizes = (npar, nv, ny, nu, nz, nsig)
    pack = np.empty(_packed_size(npar, nv, ny, nu, nz, nsig))
    k = _put(pack, 0, par)
    k = _put(pack, k, x.q)
    k = _put(pack, k, x.qvel)
    k = _put(pack, k, x.y)
    k = _put(pack, k, x.ydot)
    k = _put(pack, k, ref.yd)
    k = _put(pack, k, ref.yd1)
    k = _put(pack, k, ref.yd2)
    k = _put2(pack, k, nom.M)
    k = _put(pack, k, nom.c)
    k = _put(pack, k, nom.g)
    k = _put(pack, k, nom.p)
    k = _put2(pack, k, nom.B)
    k = _put(pack, k, nom.f)
    k = _put2(pack, k, nom.binv)
    k = _put(pack, k, z)
    o = k
    k = _put(pack, k, out.u)
    k = _put(pack, k, out.zdot)
    k = _put(pack, k, out.sg)
    with objmode(margin="float64"):
        margin = _call_kernel(law, sizes, tt, pack)
    o = _get(pack, o, out.u)
    o = _get(pack, o, out.zdot)
    o = _get(pack, o, out.sg)
    return margin


class _Workspace:
    """The arrays and bundles a Python kernel is called with, views into one buffer in
    ``_python_given_time``'s packing order, kept between calls (making them anew at each call
    cost more than the rest of the crossing). One the kernel kept a reference to (an array, a
    view of one, a bundle: their counts of references say so) is never written again: the next
    call gets a new one, so what a law keeps holds the values of its call, as if each call had
    arrays of its own."""

    def __init__(self, sizes: tuple):
        npar, nv, ny, nu, nz, nsig = sizes
        self.buf = np.empty(_packed_size(npar, nv, ny, nu, nz, nsig))
        at = [0]

        def take(*shape):
            n = int(np.prod(shape))
            a = self.buf[at[0]:at[0] + n].reshape(shape)
            at[0] += n
            return a

        par = take(npar)
        x = Measured(take(nv), take(nv), take(ny), take(ny))
        ref = Reference(take(ny), take(ny), take(ny))
        nom = Nominal(take(nv, nv), take(nv), take(nv), take(nv), take(nv, nu), take(ny), take(nu, ny))
        z = take(nz)
        self.out_at = at[0]
        out = LawOut(take(nu), take(nz), take(nsig))
        self.args = (par, x, ref, nom, z, out)
        self._objs = (self.buf, par, z, x, ref, nom, out, *x, *ref, *nom, *out)
        del par, x, ref, nom, z, out  # the counts to compare with are those once this frame is gone
        self._free = self._counts()

    def _counts(self) -> list:
        return list(map(sys.getrefcount, self._objs))

    def unshared(self) -> bool:
        """Whether nothing but the workspace refers to its arrays and bundles."""
        return self._counts() == self._free


_WORKSPACES: dict[tuple, _Workspace] = {}
"""Free workspaces by shape. One in use is out of it (popped, put back after the call): a
second thread, or a call inside the kernel, makes its own."""


def _python_law(tag):
    law = controllers.by_tag(type(tag))
    if law is None:  # the loops run only for registered tags; a cache entry cannot outlive its law
        raise LawError(f"no law is registered for {type(tag).__name__} in this process")
    return law


def _raised(law, name: str, exc: BaseException) -> str:
    """One line: which law's function raised what, where (the innermost frame in the
    function's own file, else the innermost)."""
    fn = getattr(law, name)
    code = getattr(getattr(fn, "__func__", fn), "__code__", None)
    frames = traceback.extract_tb(exc.__traceback__)[1:]  # [0] is _call_*'s own
    own = [f for f in frames if code is not None and f.filename == code.co_filename]
    where = (own or frames or [None])[-1]
    text = " ".join(str(exc).split())
    at = f" ({where.filename}:{where.lineno})" if where is not None else ""
    return f"law {controllers.reference(law)!r}: {name} raised {type(exc).__name__}" + (f": {text}" if text else "") + at


def _call_time_terms(tag, par, ny, t):
    law = _python_law(tag)
    try:
        terms = law.time_terms(par, ny, t)
    except Exception as exc:
        raise LawError(_raised(law, "time_terms", exc) + f" at t = {t:.6g} s") from exc
    try:
        a, b, c = terms
        return float(a), float(b), float(c)
    except (TypeError, ValueError):
        raise LawError(f"law {controllers.reference(law)!r}: time_terms must return three numbers, got "
                       f"{_shown(terms)}") from None


def _call_kernel(tag, sizes, tt, pack):
    law = _python_law(tag)
    ws = _WORKSPACES.pop(sizes, None) or _Workspace(sizes)
    ws.buf[:] = pack
    a = ws.args
    try:
        margin = law.kernel(a[0], tt, a[1], a[2], a[3], a[4], a[5])
    except Exception as exc:  # the workspace goes with the traceback, which holds it
        raise LawError(_raised(law, "kernel", exc)) from exc
    del a
    pack[ws.out_at:] = ws.buf[ws.out_at:]
    if ws.unshared():
        _WORKSPACES[sizes] = ws
    try:
        return float(margin)
    except (TypeError, ValueError):
        raise LawError(f"law {controllers.reference(law)!r}: kernel must return its margin, a number, got "
                       f"{_shown(margin)}") from None


def _shown(value) -> str:
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."
