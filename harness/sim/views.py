"""Borrowed array views for compiled hot loops: ``borrow(a)``, ``borrow_all(bundle)``, ``row(a, s)``
and ``head(a, s, n)``.

In numba, ``a[s]`` and ``a[s, :n]`` build a new array that holds a reference on ``a``'s
memory: an atomic increment when it is made and an atomic decrement when it dies. The
batch backend's per-simulation pass takes some 30 such views per simulation step, and
those lock-prefixed instructions (``NRT_incref``/``NRT_decref``) cost more than the
controller's arithmetic (``perf``; figures in docs/architecture.md).

The same holds for every array argument of an inlined kernel (``inline="always"``): each
call increfs and decrefs them, in the one-by-one engine loop as in the batch.

These return the same views with no reference (a null ``meminfo``, as ``numba.carray``'s
arrays have), so making and dropping one costs a test of a null pointer. They are borrowed:
valid only while ``a`` lives. Take them only of a compiled function's own arguments (the
caller holds those for the whole call), never of an array the function allocated (numba
frees it after its last use, which may be before the view's), and never return or store one.
"""

from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload
from numba.np.arrayobj import make_array, populate_array


def _view(context, builder, aty, rty, arr, index, count):
    """arr[index, :count] (count None: arr[index]) as a reference-free array of type rty."""
    a = make_array(aty)(context, builder, arr)
    shapes = cgutils.unpack_tuple(builder, a.shape, aty.ndim)
    strides = cgutils.unpack_tuple(builder, a.strides, aty.ndim)
    zero = context.get_constant(types.intp, 0)
    ptr = cgutils.get_item_pointer2(context, builder, a.data, shapes, strides, aty.layout,
                                    [index] + [zero] * (aty.ndim - 1))
    shape = list(shapes[1:])
    if count is not None:
        shape[0] = count
    out = make_array(rty)(context, builder)
    populate_array(out, data=ptr, shape=cgutils.pack_array(builder, shape),
                   strides=cgutils.pack_array(builder, list(strides[1:])),
                   itemsize=a.itemsize, meminfo=None, parent=None)
    return out._getvalue()


def _plain(context, builder, aty, arr):
    """arr itself with a null meminfo and parent."""
    a = make_array(aty)(context, builder, arr)
    out = make_array(aty)(context, builder)
    populate_array(out, data=a.data, shape=a.shape, strides=a.strides, itemsize=a.itemsize, meminfo=None,
                   parent=None)
    return out._getvalue()


@intrinsic
def borrow(typingctx, arr):
    """``arr`` as a borrowed view (same type, no reference)."""
    if not isinstance(arr, types.Array):
        return None
    sig = arr(arr)

    def codegen(context, builder, signature, args):
        return _plain(context, builder, signature.args[0], args[0])

    return sig, codegen


def _check(arr, *ints):
    return (isinstance(arr, types.Array) and arr.ndim >= 2 and arr.layout in "CA"
            and all(isinstance(i, types.Integer) for i in ints))


@intrinsic
def row(typingctx, arr, index):
    """``arr[index]`` of an array (ndim ≥ 2, C or any layout), borrowed; index not bounds-checked."""
    if not _check(arr, index):
        return None
    rty = types.Array(arr.dtype, arr.ndim - 1, arr.layout, readonly=not arr.mutable)
    sig = rty(arr, index)

    def codegen(context, builder, signature, args):
        i = context.cast(builder, args[1], signature.args[1], types.intp)
        return _view(context, builder, signature.args[0], signature.return_type, args[0], i, None)

    return sig, codegen


@intrinsic
def head(typingctx, arr, index, count):
    """``arr[index, :count]`` of an array (ndim ≥ 2, C or any layout), borrowed; 0 ≤ count ≤ arr.shape[1]
    is the caller's to ensure."""
    if not _check(arr, index, count):
        return None
    rty = types.Array(arr.dtype, arr.ndim - 1, arr.layout, readonly=not arr.mutable)
    sig = rty(arr, index, count)

    def codegen(context, builder, signature, args):
        i = context.cast(builder, args[1], signature.args[1], types.intp)
        n = context.cast(builder, args[2], signature.args[2], types.intp)
        return _view(context, builder, signature.args[0], signature.return_type, args[0], i, n)

    return sig, codegen


def borrow_all(bundle):
    """``bundle`` (a named tuple, nested ones included) with every array a borrowed view."""
    raise NotImplementedError  # compiled code only (the overload below)


@overload(borrow_all, inline="never", jit_options={"forceinline": True})
def _borrow_all(bundle):
    if isinstance(bundle, types.Array):
        return lambda bundle: borrow(bundle)
    if not isinstance(bundle, types.BaseNamedTuple):
        return lambda bundle: bundle
    cls = bundle.instance_class
    fields = ", ".join(f"borrow_all(bundle.{f})" for f in bundle.fields)
    namespace = {"cls": cls, "borrow_all": borrow_all}
    exec(f"def impl(bundle):\n    return cls({fields})\n", namespace)  # noqa: S102 (our own text)
    return namespace["impl"]
