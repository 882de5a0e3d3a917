"""Float64 to text, compiled: exactly the characters of Python's ``repr(float)``, and the JSON rows
of a block of samples written with it (the run log's messages, :mod:`el_harness.log.format`).

``repr`` (CPython's ``float_repr_style == 'short'``) is the shortest decimal string that reads
back to the same float64, the closest one to the exact binary value among the shortest. Its
digits come here from Ryu (Ulf Adams, "Ryū: fast float-to-string conversion", PLDI 2018; the
reference implementation's ``ryu/d2s.c``, ported with its 64-bit-only multiply
``mulShiftAll64`` of ``ryu/d2s_intrinsics.h``, as numba has no 128-bit integers), and their
layout is CPython's ``format_float_short`` (``Python/pystrtod.c``) for ``repr``: digits
``d1…dn`` and decimal point position ``decpt`` (value ``0.d1…dn × 10^decpt``), written
``d1[.d2…dn]e±XX`` when ``decpt <= -4`` or ``decpt > 16``, else in fixed notation with ``.0``
added when there is no fractional part (``1e-05``, ``0.0001``, ``123.0``, ``1e+16``).

Python's repr costs ~0.55 µs per float of a simulation (17 digits), the larger part of a run's
logging; this is ~7× faster (``bench/encode_bench.py``, docs/performance.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_U = np.uint64
_POW5_INV_BITCOUNT = 125
_POW5_BITCOUNT = 125


def _pow5_tables() -> tuple[np.ndarray, np.ndarray]:
    """Ryu's ``DOUBLE_POW5_INV_SPLIT`` (342 rows) and ``DOUBLE_POW5_SPLIT`` (326 rows) of
    ``ryu/d2s_full_table.h``, each row ``(low 64 bits, high 64 bits)``, by exact integer
    arithmetic (as Ryu's generator, ``PrintDoubleLookupTable``, makes them): ``5^i`` cut or
    widened to its top 125 bits, and ``floor(2^(bitlength(5^i) - 1 + 125) / 5^i) + 1``."""
    mask = (1 << 64) - 1
    inv = np.empty((342, 2), dtype=np.uint64)
    for i in range(342):
        p = 5 ** i
        v = (1 << (p.bit_length() - 1 + _POW5_INV_BITCOUNT)) // p + 1
        inv[i] = v & mask, v >> 64
    pos = np.empty((326, 2), dtype=np.uint64)
    for i in range(326):
        p = 5 ** i
        shift = p.bit_length() - _POW5_BITCOUNT
        v = p >> shift if shift >= 0 else p << -shift
        pos[i] = v & mask, v >> 64
    return inv, pos


POW5_INV_SPLIT, POW5_SPLIT = _pow5_tables()
_MASK32 = _U(0xFFFFFFFF)
_ZERO = _U(0)
_ONE = _U(1)
_TEN = _U(10)


@njit(cache=True, inline="always", error_model="numpy")
def _umul128(a, b):
    """``a * b`` as (low, high) 64-bit halves, from 32-bit limbs (Ryu's portable ``umul128``)."""
    a_lo = a & _MASK32
    a_hi = a >> _U(32)
    b_lo = b & _MASK32
    b_hi = b >> _U(32)
    b00 = a_lo * b_lo
    b01 = a_lo * b_hi
    b10 = a_hi * b_lo
    b11 = a_hi * b_hi
    mid1 = b10 + (b00 >> _U(32))
    mid2 = b01 + (mid1 & _MASK32)
    hi = b11 + (mid1 >> _U(32)) + (mid2 >> _U(32))
    lo = ((mid2 & _MASK32) << _U(32)) | (b00 & _MASK32)
    return lo, hi


@njit(cache=True, inline="always", error_model="numpy")
def _shiftright128(lo, hi, dist):
    """Bits ``dist .. dist + 63`` of the 128-bit ``hi:lo``, for ``0 < dist < 64``."""
    return (hi << (_U(64) - dist)) | (lo >> dist)


@njit(cache=True, inline="always", error_model="numpy")
def _carry(c):
    return _ONE if c else _ZERO


@njit(cache=True, inline="always", error_model="numpy")
def _mul_shift_all(m, mul0, mul1, j, mm_shift):
    """``(4m, 4m + 2, 4m - 1 - mm_shift) * mul >> j`` with one 64×128-bit product (Ryu's
    ``mulShiftAll64`` without 128-bit integers). Returns (vr, vp, vm)."""
    m = m << _ONE
    lo, tmp = _umul128(m, mul0)
    low1, hi = _umul128(m, mul1)
    mid = tmp + low1
    hi += _carry(mid < tmp)
    lo2 = lo + mul0
    mid2 = mid + mul1 + _carry(lo2 < lo)
    hi2 = hi + _carry(mid2 < mid)
    vp = _shiftright128(mid2, hi2, _U(j - 65))
    if mm_shift:
        lo3 = lo - mul0
        mid3 = mid - mul1 - _carry(lo3 > lo)
        hi3 = hi - _carry(mid3 > mid)
        vm = _shiftright128(mid3, hi3, _U(j - 65))
    else:
        lo3 = lo + lo
        mid3 = mid + mid + _carry(lo3 < lo)
        hi3 = hi + hi + _carry(mid3 < mid)
        lo4 = lo3 - mul0
        mid4 = mid3 - mul1 - _carry(lo4 > lo3)
        hi4 = hi3 - _carry(mid4 > mid3)
        vm = _shiftright128(mid4, hi4, _U(j - 64))
    vr = _shiftright128(mid, hi, _U(j - 65))
    return vr, vp, vm


@njit(cache=True, inline="always", error_model="numpy")
def _pow5_factor(value):
    """The exponent of 5 in ``value > 0``, by multiplying with the inverse of 5 modulo 2^64."""
    count = 0
    while True:
        value = value * _U(14757395258967641293)
        if value > _U(3689348814741910323):
            return count
        count += 1


@njit(cache=True, inline="always", error_model="numpy")
def _pow5bits(e):
    return ((e * 1217359) >> 19) + 1


@njit(cache=True, error_model="numpy")
def shortest_digits(bits):
    """The shortest decimal ``(digits, exponent)`` with ``digits × 10^exponent`` reading back to
    the positive finite float64 whose IEEE bits are ``bits`` (sign bit clear, not zero); the
    closest to it among the shortest, ties to an even last digit (Ryu's ``d2d`` and its small-
    integer shortcut ``d2d_small_int``)."""
    ieee_mantissa = bits & _U((1 << 52) - 1)
    ieee_exponent = np.int64(bits >> _U(52))
    if 1075 - 52 <= ieee_exponent <= 1075:
        # an integer in [1, 2^53): its own digits are the shortest (no other integer is
        # within half a unit), less the trailing zeros, which go to the exponent
        shift = _U(1075 - ieee_exponent)
        m = (_ONE << _U(52)) | ieee_mantissa
        if m & ((_ONE << shift) - _ONE) == _ZERO:
            m = m >> shift
            e = 0
            while m % _TEN == _ZERO:
                m = m // _TEN
                e += 1
            return m, e
    if ieee_exponent == 0:
        e2 = 1 - 1023 - 52 - 2
        m2 = ieee_mantissa
    else:
        e2 = ieee_exponent - 1023 - 52 - 2
        m2 = (_ONE << _U(52)) | ieee_mantissa
    accept_bounds = m2 & _ONE == _ZERO
    mv = _U(4) * m2
    mm_shift = ieee_mantissa != _ZERO or ieee_exponent <= 1
    vm_trailing_zeros = False
    vr_trailing_zeros = False
    if e2 >= 0:
        q = ((e2 * 78913) >> 18) - (1 if e2 > 3 else 0)
        e10 = q
        k = _POW5_INV_BITCOUNT + _pow5bits(q) - 1
        i = -e2 + q + k
        vr, vp, vm = _mul_shift_all(m2, POW5_INV_SPLIT[q, 0], POW5_INV_SPLIT[q, 1], i, mm_shift)
        if q <= 21:
            # only one of mp, mv and mm can be a multiple of 5, if any
            if mv % _U(5) == _ZERO:
                vr_trailing_zeros = _pow5_factor(mv) >= q
            elif accept_bounds:
                vm_trailing_zeros = _pow5_factor(mv - _ONE - (_ONE if mm_shift else _ZERO)) >= q
            elif _pow5_factor(mv + _U(2)) >= q:
                vp -= _ONE
    else:
        q = ((-e2 * 732923) >> 20) - (1 if -e2 > 1 else 0)
        e10 = q + e2
        i = -e2 - q
        k = _pow5bits(i) - _POW5_BITCOUNT
        j = q - k
        vr, vp, vm = _mul_shift_all(m2, POW5_SPLIT[i, 0], POW5_SPLIT[i, 1], j, mm_shift)
        if q <= 1:
            # mv = 4 m2 has at least two trailing zero bits, mp = mv + 2 one
            vr_trailing_zeros = True
            if accept_bounds:
                vm_trailing_zeros = mm_shift
            else:
                vp -= _ONE
        elif q < 63:
            vr_trailing_zeros = mv & ((_ONE << _U(q)) - _ONE) == _ZERO
    removed = 0
    last_removed = _ZERO
    if vm_trailing_zeros or vr_trailing_zeros:
        # the general case (~0.7 % of values): exact ties and an inclusive lower bound
        while vp // _TEN > vm // _TEN:
            vm_trailing_zeros = vm_trailing_zeros and vm % _TEN == _ZERO
            vr_trailing_zeros = vr_trailing_zeros and last_removed == _ZERO
            last_removed = vr % _TEN
            vr = vr // _TEN
            vp = vp // _TEN
            vm = vm // _TEN
            removed += 1
        if vm_trailing_zeros:
            while vm % _TEN == _ZERO:
                vr_trailing_zeros = vr_trailing_zeros and last_removed == _ZERO
                last_removed = vr % _TEN
                vr = vr // _TEN
                vp = vp // _TEN
                vm = vm // _TEN
                removed += 1
        if vr_trailing_zeros and last_removed == _U(5) and vr % _U(2) == _ZERO:
            last_removed = _U(4)  # exactly ...50..0: round to even
        up = (vr == vm and (not accept_bounds or not vm_trailing_zeros)) or last_removed >= _U(5)
    else:
        round_up = False
        if vp // _U(100) > vm // _U(100):
            round_up = vr % _U(100) >= _U(50)
            vr = vr // _U(100)
            vp = vp // _U(100)
            vm = vm // _U(100)
            removed += 2
        while vp // _TEN > vm // _TEN:
            round_up = vr % _TEN >= _U(5)
            vr = vr // _TEN
            vp = vp // _TEN
            vm = vm // _TEN
            removed += 1
        up = vr == vm or round_up
    return vr + (_ONE if up else _ZERO), e10 + removed


_POW10 = np.array([10 ** k for k in range(20)], dtype=np.uint64)
_DIGIT_PAIRS = np.frombuffer("".join(f"{k:02d}" for k in range(100)).encode(), dtype=np.uint8).copy()
"""``"00" "01" … "99"``: two digits per lookup, as Ryu's ``DIGIT_TABLE``."""


@njit(cache=True, inline="always", error_model="numpy")
def _decimal_length(v):
    """Digits of ``0 < v < 10^17``, checked from the longest (a simulation value has 15–17)."""
    n = 17
    while n > 1 and v < _POW10[n - 1]:
        n -= 1
    return n


@njit(cache=True, inline="always", error_model="numpy")
def _write_pairs(out, end, v, pairs):
    """Writes the ``2 * pairs`` last digits of ``v`` so that they end at ``end`` (exclusive)."""
    for p in range(pairs):
        d = np.int64(v % _U(100)) * 2
        v = v // _U(100)
        out[end - 2 * p - 1] = _DIGIT_PAIRS[d + 1]
        out[end - 2 * p - 2] = _DIGIT_PAIRS[d]


@njit(cache=True, inline="always", error_model="numpy")
def _write_digits(out, start, v, n):
    """Writes the ``n`` digits of ``v`` at ``out[start:start + n]``, eight at a time from the
    right, each eight as two independent runs of four (fewer dependent divisions)."""
    end = start + n
    while n >= 8:
        low = v % _U(100000000)
        v = v // _U(100000000)
        _write_pairs(out, end, low % _U(10000), 2)
        _write_pairs(out, end - 4, low // _U(10000), 2)
        end -= 8
        n -= 8
    _write_pairs(out, end, v, n >> 1)
    if n & 1:
        out[start] = 48 + np.uint8(v // _POW10[n - 1])


@njit(cache=True, error_model="numpy")
def write_repr(out, pos, bits):
    """Writes ``repr(x)`` of the finite float64 ``x`` whose IEEE bits are ``bits`` (uint64) into
    the uint8 array ``out`` at ``pos`` (at most 24 bytes) and returns the position after it.

    The layout is ``format_float_short``'s for ``repr``: exponent notation when
    ``decpt <= -4`` or ``decpt > 16`` (``decpt`` = exponent + digit count), else fixed.
    """
    if bits >> _U(63):
        out[pos] = 45  # '-'
        pos += 1
        bits &= _U((1 << 63) - 1)
    if bits == _ZERO:
        out[pos] = 48
        out[pos + 1] = 46
        out[pos + 2] = 48
        return pos + 3
    digits, exponent = shortest_digits(bits)
    n = _decimal_length(digits)
    decpt = exponent + n
    if decpt <= -4 or decpt > 16:
        # d1[.d2…dn]e±XX: the digits one place right, then d1 moved back before the '.'
        _write_digits(out, pos + 1, digits, n)
        out[pos] = out[pos + 1]
        if n > 1:
            out[pos + 1] = 46
            pos += n + 1
        else:
            pos += 1
        e = decpt - 1
        out[pos] = 101  # 'e'
        out[pos + 1] = 45 if e < 0 else 43
        e = abs(e)
        if e >= 100:
            out[pos + 2] = 48 + e // 100
            out[pos + 3] = 48 + e // 10 % 10
            out[pos + 4] = 48 + e % 10
            return pos + 5
        out[pos + 2] = 48 + e // 10
        out[pos + 3] = 48 + e % 10
        return pos + 4
    if decpt <= 0:
        out[pos] = 48  # 0.0…0d1…dn
        out[pos + 1] = 46
        for z in range(-decpt):
            out[pos + 2 + z] = 48
        _write_digits(out, pos + 2 - decpt, digits, n)
        return pos + 2 - decpt + n
    if decpt < n:
        # d1…d(decpt).d(decpt+1)…dn: the digits one place right, the integer part moved back
        _write_digits(out, pos + 1, digits, n)
        for z in range(decpt):
            out[pos + z] = out[pos + z + 1]
        out[pos + decpt] = 46
        return pos + n + 1
    _write_digits(out, pos, digits, n)  # d1…dn0…0.0
    pos += n
    for z in range(decpt - n):
        out[pos + z] = 48
    pos += decpt - n
    out[pos] = 46
    out[pos + 1] = 48
    return pos + 2


@njit(cache=True, inline="always", error_model="numpy")
def _write_json_number(out, pos, x, bits):
    """``repr(x)`` (``bits``: its IEEE bits), or for JSON, which has no NaN or infinity:
    ``null``, ``1e999``, ``-1e999``."""
    if x - x == 0.0:
        return write_repr(out, pos, bits)
    if x != x:
        out[pos] = 110  # null
        out[pos + 1] = 117
        out[pos + 2] = 108
        out[pos + 3] = 108
        return pos + 4
    if x < 0.0:
        out[pos] = 45
        pos += 1
    out[pos] = 49  # 1e999
    out[pos + 1] = 101
    out[pos + 2] = 57
    out[pos + 3] = 57
    out[pos + 4] = 57
    return pos + 5


MAX_NUMBER_BYTES = 24
"""The longest text ``_write_json_number`` writes: ``-2.2250738585072014e-308``."""


@njit(cache=True, error_model="numpy", nogil=True)
def write_rows(block, literals, starts, out):
    """Writes one JSON text per row of ``block``, separated by ``\\n``, into ``out``.

    Args:
        block: ``(n, columns)`` float64, C-contiguous.
        literals: uint8, the fixed text around the numbers: piece ``c`` (``literals[starts[c]:
            starts[c + 1]]``) goes before column ``c``, piece ``columns`` after the last.
        starts: int64, ``(columns + 2,)``.
        out: uint8, at least ``n * (len(literals) + columns * MAX_NUMBER_BYTES + 1)`` long.

    Returns:
        The number of bytes written.
    """
    n, columns = block.shape
    bits = block.view(np.uint64)
    pos = 0
    for r in range(n):
        if r:
            out[pos] = 10
            pos += 1
        for c in range(columns + 1):
            for k in range(starts[c], starts[c + 1]):
                out[pos] = literals[k]
                pos += 1
            if c < columns:
                pos = _write_json_number(out, pos, block[r, c], bits[r, c])
    return pos


def reprs(values: np.ndarray) -> list[str]:
    """``repr`` of each finite float64 of ``values`` (any shape, flattened), by the compiled
    path: what the tests compare with Python's own ``repr``."""
    flat = np.ascontiguousarray(values, dtype=np.float64).reshape(-1, 1)
    if flat.shape[0] == 0:
        return []
    if not np.isfinite(flat).all():
        raise ValueError("reprs takes finite values only")
    out = np.empty(flat.shape[0] * (MAX_NUMBER_BYTES + 1), dtype=np.uint8)
    end = write_rows(flat, np.empty(0, dtype=np.uint8), np.zeros(3, dtype=np.int64), out)
    return out[:end].tobytes().decode("ascii").split("\n")
