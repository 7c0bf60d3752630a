"""sim.fma: the fused multiply-add rounds once; transposed_times is m^T v accumulated with it."""

from fractions import Fraction

import numpy as np
from numba import njit

from sim.fma import fma, transposed_times


@njit(cache=True)
def _fma_many(a, b, c, out):
    for i in range(a.size):
        out[i] = fma(a[i], b[i], c[i])


def test_fma_rounds_the_exact_result_once():
    """Against exact rational arithmetic, on products whose plain a * b + c rounds twice and differs."""
    rng = np.random.default_rng(1)
    a, b = rng.standard_normal(2000), rng.standard_normal(2000)
    c = -a * b * (1 + 1e-15 * rng.standard_normal(2000))  # near cancellation: the product's rounding shows
    out = np.empty(2000)
    _fma_many(a, b, c, out)
    exact = [float(Fraction(x) * Fraction(y) + Fraction(z)) for x, y, z in zip(a, b, c)]
    np.testing.assert_array_equal(out, exact)
    assert np.count_nonzero(out != a * b + c) > 1000


def test_transposed_times_is_m_transposed_times_v():
    """Each component is ((m0j v0) + m1j v1) + m2j v2 with the last two additions fused, and within rounding of
    the exact m^T v."""
    rng = np.random.default_rng(2)
    for _ in range(200):
        m, v = rng.standard_normal((3, 3)), rng.standard_normal(3)
        out = transposed_times(m, v)
        for j in range(3):
            first = float(Fraction(m[0, j]) * Fraction(v[0]))
            second = float(Fraction(m[1, j]) * Fraction(v[1]) + Fraction(first))
            assert out[j] == float(Fraction(m[2, j]) * Fraction(v[2]) + Fraction(second))
        np.testing.assert_allclose(out, m.T @ v, rtol=1e-12, atol=1e-14)
