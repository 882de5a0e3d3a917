"""The compiled float repr (el_harness.log.float_text) against Python's own ``repr``.

Every check is exact text equality, so there is no tolerance to derive: one wrong character
in one value fails. The value sets cover where a shortest-digits algorithm or its layout can
go wrong: uniformly random bit patterns (every exponent), simulation-like values at every
scale, exact powers and their neighbours (an asymmetric interval at a power of 2), integers
where the small-integer shortcut and the fixed/exponent switch meet, subnormals, short
decimals (the trailing-zero paths), and the decpt boundaries of the notation switch.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from el_harness.log import float_text

pytestmark = pytest.mark.skipif(sys.float_repr_style != "short", reason="repr is not the shortest round trip here")


def _mismatches(got: list[str], values: np.ndarray, limit: int = 5) -> list[tuple[str, str, str]]:
    """``(hex bits, repr, got)`` of the first ``limit`` values whose text differs from ``repr``."""
    want = list(map(repr, values.tolist()))
    assert len(got) == len(want)
    if got == want:
        return []
    bad = [i for i, (g, w) in enumerate(zip(got, want)) if g != w][:limit]
    return [(f"{values.view(np.uint64)[i]:016x}", want[i], got[i]) for i in bad]


def _check(values) -> None:
    values = np.asarray(values, dtype=np.float64).ravel()
    assert np.isfinite(values).all()
    assert _mismatches(float_text.reprs(values), values) == []


def test_tables_equal_ryus_header():
    """A few rows of ryu/d2s_full_table.h (first, middle, last of each), copied from the header."""
    inv, pos = float_text.POW5_INV_SPLIT, float_text.POW5_SPLIT
    assert inv.shape == (342, 2) and pos.shape == (326, 2)
    assert inv[0].tolist() == [1, 2305843009213693952]
    assert inv[1].tolist() == [11068046444225730970, 1844674407370955161]
    assert inv[170].tolist() == [3483374466074094362, 1392346379889585943]
    assert inv[341].tolist() == [673562245690857633, 1345193707530136767]
    assert pos[0].tolist() == [0, 1152921504606846976]
    assert pos[3].tolist() == [0, 2251799813685248000]
    assert pos[163].tolist() == [10028907631919542777, 1601666476146480739]
    assert pos[325].tolist() == [8710297504448807696, 1780059086805761106]


def test_random_bit_patterns():
    bits = np.random.default_rng(20240611).integers(0, 2**64, size=2_100_000, dtype=np.uint64)
    values = bits.view(np.float64)
    _check(values[np.isfinite(values)])


def test_simulation_like_values_at_every_scale():
    rng = np.random.default_rng(7)
    n = 1_000_000
    scale = 10.0 ** rng.integers(-30, 31, n)
    _check(rng.standard_normal(n // 2) * scale[: n // 2])
    _check(rng.uniform(-1.0, 1.0, n // 2) * scale[n // 2:])


def _with_neighbours(x: np.ndarray) -> np.ndarray:
    x = x[np.isfinite(x)]
    return np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf), -x])


def test_powers_of_two_and_ten_and_their_neighbours():
    twos = np.ldexp(1.0, np.arange(-1074, 1024))
    tens = np.array([float(f"1e{k}") for k in range(-323, 309)])
    _check(_with_neighbours(np.concatenate([twos, tens])))


def test_integers_near_2_53_and_around_1e15_to_1e17():
    near = np.arange(-3000, 3000, dtype=np.float64)
    edges = [2.0**53, 1e15, 1e16, 1e17, 9999999999999998.0, 2.0**52, 2.0**54]
    _check(_with_neighbours(np.concatenate([e + near for e in edges])))
    rng = np.random.default_rng(3)
    _check(rng.integers(10**15, 10**17, 200_000).astype(np.float64))
    _check(rng.integers(1, 2**53, 200_000).astype(np.float64))


def test_subnormals_zeros_and_the_largest_finite():
    rng = np.random.default_rng(5)
    smallest, largest_sub = np.array([1, (1 << 52) - 1], dtype=np.uint64).view(np.float64)
    _check([smallest, largest_sub, 2.2250738585072014e-308, 0.0, -0.0, 1.7976931348623157e308,
            -1.7976931348623157e308])
    _check(rng.integers(1, 1 << 52, 200_000, dtype=np.uint64).view(np.float64))
    assert float_text.reprs(np.array([5e-324, -0.0])) == ["5e-324", "-0.0"]


def test_short_decimals():
    rng = np.random.default_rng(11)
    x = rng.standard_normal(200_000) * 10.0 ** rng.integers(-6, 12, 200_000)
    k = rng.integers(0, 12, x.size)
    _check([round(v, d) for v, d in zip(x.tolist(), k.tolist())])
    _check(np.arange(0, 100_000) / 1000.0)  # sim times on a 1 ms grid


@pytest.mark.parametrize("text", [
    "1e-05", "9.999999999999999e-05", "0.0001", "0.00012345", "0.001", "0.1", "1.0", "123.0",
    "1000000000000000.0", "9999999999999998.0", "1e+16", "1.0000000000000002e+16", "1.2345e+16",
    "1234567890123456.8", "123456789012345.67", "1.7976931348623157e+308", "2.2250738585072014e-308",
    "5e-324", "1e+100", "1e-100", "0.3", "2.5", "1e+22", "1e+23", "9007199254740994.0",
])
def test_the_notation_switch_and_named_values(text):
    """The fixed/exponent switch at decpt -4 and 16, ``.0`` of whole numbers, the exponent's two
    or three digits; the expected text is written out, and is Python's own."""
    for s in (text, "-" + text):
        assert repr(float(s)) == s
        assert float_text.reprs(np.array([float(s)])) == [s]


def test_the_comparison_catches_a_wrong_formatter():
    """Negative controls: the value sets above do fail a formatter that is one unit in the last
    place off, or that writes 17 significant digits where fewer read back."""
    rng = np.random.default_rng(13)
    x = np.concatenate([rng.standard_normal(1000), [0.1, 0.3, 1e16, 1e-5]])
    one_ulp_off = float_text.reprs(np.nextafter(x, np.inf))  # what a rounding slip writes
    assert len(_mismatches(one_ulp_off, x)) == 5  # (at least the 5 it reports)
    assert _mismatches([format(v, ".17g") for v in x.tolist()], x)  # reads back, not shortest
    assert _mismatches(float_text.reprs(x), x) == []


def test_reprs_refuses_non_finite_values():
    with pytest.raises(ValueError):
        float_text.reprs(np.array([1.0, np.nan]))
    assert float_text.reprs(np.empty(0)) == []
