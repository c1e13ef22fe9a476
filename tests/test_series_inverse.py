"""``series_inverse``: the stepping's triangular Toeplitz solve, by FFT products or direct ones (one Newton
iteration, two product kinds): each is the inverse series, and the two agree to rounding."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.stepping import series_inverse
from autotune.errors import AnalysisError


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 300), st.integers(0, 2**32 - 1), st.floats(0.5, 4.0))
def test_both_products_give_the_inverse_series(n, seed, lead):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal(n) * 0.9 ** np.arange(n)   # kernels of a stable block decay
    a[0] = 0.0
    a *= 0.9 * lead / max(np.sum(np.abs(a)), 1e-300)   # sum |a_k|, k >= 1, below a_0: 1/a has bounded terms
    a[0] = lead
    for direct in (False, True):
        b = series_inverse(a, n, direct=direct)
        ab = np.convolve(a, b)[:n]
        one = np.zeros(n)
        one[0] = 1.0
        scale = np.convolve(np.abs(a), np.abs(b))[:n].max()
        assert np.max(np.abs(ab - one)) <= 1e-14 * scale * max(np.log2(n), 1.0), direct
    fft, exact = series_inverse(a, n), series_inverse(a, n, direct=True)
    assert np.max(np.abs(fft - exact)) <= 1e-12 * max(np.max(np.abs(exact)), 1.0)


@pytest.mark.parametrize("direct", [False, True])
def test_a_zero_leading_coefficient_is_an_analysis_error(direct):
    with pytest.raises(AnalysisError, match="leading coefficient is zero"):
        series_inverse(np.array([0.0, 1.0, 2.0]), 3, direct=direct)


def test_the_stepping_state_space_refuses_an_improper_plant():
    """(s^2 + 1)/(s + 1): the coefficient helper cannot pad the numerator to the denominator's degree (the loop
    it replaced wrote the s^2 coefficient at index -1, silently)."""
    from autotune.analysis.stepping import _state_space
    from autotune.errors import ModelError
    from autotune.models.fractional_tf import FractionalTF

    with pytest.raises(ModelError, match="proper plant"):
        _state_space(FractionalTF.from_terms([(1.0, 2.0), (1.0, 0.0)], [(1.0, 1.0), (1.0, 0.0)]))
