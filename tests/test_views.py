"""el_harness.sim.views: borrowed views are the same views numba's slicing makes, minus the reference.

The hot loops (engine run_block, the batch pass) take these instead of ``a[s]``; if a view
pointed at the wrong row, had the wrong shape or strides, or copied instead of aliasing,
the bit-identical batch/one-by-one tests would catch it only through whole runs. These pin
it down directly, on C-contiguous arrays and on the strided views ``mujoco.batch`` binds.
"""

from __future__ import annotations

import mujoco.batch
import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from el_harness.sim import runner, scenario
from el_harness.sim.views import borrow, head, row


@njit
def _rows_sum_and_bump(a, s):
    r = row(a, s)
    total = 0.0
    for j in range(r.shape[0]):
        total += r[j]
    r[0] += 100.0  # writes go to a itself
    return total, r.shape[0]


@njit
def _head_copy(a, s, n):
    return head(a, s, n).copy()


@njit
def _row_copy(a, s):
    return row(a, s).copy()


@njit
def _borrow_bump(a):
    b = borrow(a)
    b[1, 2] = -7.0
    return b.shape[0], b.shape[1], b.strides[0]


def test_row_is_the_slice_and_aliases_it():
    a = np.arange(24.0).reshape(4, 6)
    expect = a[2].copy()
    total, n = _rows_sum_and_bump(a, 2)
    assert (total, n) == (expect.sum(), 6)
    assert a[2, 0] == expect[0] + 100.0
    assert np.array_equal(a[[0, 1, 3]], np.arange(24.0).reshape(4, 6)[[0, 1, 3]])  # other rows untouched


def test_row_of_3d_array_is_2d_row_block():
    a = np.arange(60.0).reshape(3, 4, 5)
    for s in range(3):
        assert np.array_equal(_row_copy(a, s), a[s])


@pytest.mark.parametrize("n", [0, 1, 3, 4])
def test_head_is_the_leading_rows(n):
    a = np.arange(60.0).reshape(3, 4, 5)
    got = _head_copy(a, 1, n)
    assert got.shape == (n, 5)
    assert np.array_equal(got, a[1, :n])


def test_borrow_keeps_shape_strides_and_aliases():
    a = np.zeros((3, 4))
    assert _borrow_bump(a) == (3, 4, 32)
    assert a[1, 2] == -7.0


def test_views_of_strided_mujoco_batch_bindings():
    """mujoco.batch binds qpos as a strided (non-contiguous) view of its state rows."""
    sc = scenario.load("arm-nfctsm", [])
    _, true = runner.plants(sc)
    b = mujoco.batch.Batch(true.model, 5, 1, persistent=True)
    qpos = b.bind("qpos")
    assert not qpos.flags.c_contiguous
    qpos[...] = np.arange(10.0).reshape(5, 2)
    for s in range(5):
        assert np.array_equal(_row_copy(qpos, s), [2.0 * s, 2.0 * s + 1.0])
    _rows_sum_and_bump(qpos, 3)
    assert b.bind("qpos")[3, 0] == 106.0  # the write reached the batch's own state


def test_non_arrays_are_refused_at_typing():
    with pytest.raises(TypingError):
        _row_copy(3.0, 0)
    with pytest.raises(TypingError):
        _row_copy(np.zeros(4), 0)  # 1-D: a row would be a scalar
