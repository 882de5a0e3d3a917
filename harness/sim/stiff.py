"""scipy's implicit solvers, Radau and BDF, with their dense LU steps calling LAPACK directly.

Both solvers factor and solve their Newton systems through ``scipy.linalg.lu_factor`` and
``lu_solve``. Around LAPACK's ``getrf``/``getrs`` those add a batching decorator, a lookup of
the routine for the arrays' types and argument checks, a Python cost per call many times that
of factoring the few-by-few systems of these plants; an ODE run calls them thousands of
times. ``Radau`` and ``BDF`` here are scipy's classes with only those two steps replaced:
the same LAPACK routine, chosen by the same rule (``get_lapack_funcs`` on the arrays' types
and memory order, looked up once per combination), called with the same arguments, so every
solution is scipy's bit for bit. scipy's checks are kept: a non-finite matrix or right-hand
side raises the same ``ValueError``, a singular factor warns the same ``LinAlgWarning``.
Sparse Jacobians and batched arrays keep scipy's own functions.

scipy's solvers call ``self.lu`` and ``self.solve_lu``, set in their ``__init__``: the
subclasses replace those two attributes and nothing else (tests/test_stiff.py holds them to
scipy's solvers, and fails if scipy stopped calling them).
"""

from __future__ import annotations

from warnings import warn

import numpy as np
from scipy import integrate
from scipy.linalg import LinAlgWarning, get_lapack_funcs, lu_factor, lu_solve
from scipy.sparse import issparse


class _Lapack:
    """``getrf``/``getrs`` per combination of the arrays' dtypes and memory orders: what
    ``get_lapack_funcs`` chooses from (``scipy.linalg.blas.find_best_blas_type``)."""

    def __init__(self):
        self._funcs: dict = {}

    def __call__(self, name: str, arrays: tuple):
        key = (name,) + tuple((a.dtype.char, a.flags.f_contiguous) for a in arrays)
        f = self._funcs.get(key)
        if f is None:
            f = self._funcs[key] = get_lapack_funcs((name,), arrays)[0]
        return f


def _direct(solver) -> None:
    """Replaces ``solver.lu`` and ``solver.solve_lu`` (dense case) by direct LAPACK calls that
    do what ``lu_factor(A, overwrite_a=True)`` and ``lu_solve(LU, b, overwrite_b=True)`` do."""
    if issparse(solver.J):
        return
    lapack = _Lapack()

    def lu(A):
        solver.nlu += 1
        a = np.asarray_chkfinite(A)
        if a.ndim != 2 or a.size == 0:
            return lu_factor(a, overwrite_a=True)
        lu_, piv, info = lapack("getrf", (a,))(a, overwrite_a=True)
        if info < 0:
            raise ValueError(f"illegal value in {-info}th argument of internal getrf (lu_factor)")
        if info > 0:
            warn(f"Diagonal number {info} is exactly zero. Singular matrix.", LinAlgWarning, stacklevel=2)
        return lu_, piv

    def solve_lu(LU, b):
        lu_, piv = LU
        b1 = np.asarray_chkfinite(b)
        if lu_.ndim != 2 or b1.ndim > 2 or b1.size == 0:
            return lu_solve(LU, b1, overwrite_b=True)
        if lu_.shape[0] != b1.shape[0]:
            raise ValueError(f"Shapes of lu {lu_.shape} and b {b1.shape} are incompatible")
        x, info = lapack("getrs", (lu_, b1))(lu_, piv, b1, trans=0, overwrite_b=True)
        if info == 0:
            return x
        raise ValueError(f"illegal value in {-info}th argument of internal gesv|posv")

    solver.lu = lu
    solver.solve_lu = solve_lu


class Radau(integrate.Radau):
    __doc__ = "scipy's ``Radau``, its LU steps calling LAPACK directly (module docstring).\n\n" + (
        integrate.Radau.__doc__ or "")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        _direct(self)


class BDF(integrate.BDF):
    __doc__ = "scipy's ``BDF``, its LU steps calling LAPACK directly (module docstring).\n\n" + (
        integrate.BDF.__doc__ or "")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        _direct(self)
