"""autotune.analysis.special and .matrices (what the tune path and the relay test take instead of scipy.special,
scipy.linalg and scipy.signal) and the stepping's FFT length, against closed forms and scipy, an independent
implementation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import fft, linalg, signal, special as sp

from autotune.analysis.matrices import balance, controllable_form, expm
from autotune.analysis.special import binom, even_binoms, rgamma
from autotune.analysis.stepping import fast_len


@settings(max_examples=300, deadline=None)
@given(st.floats(-30.0, 170.0, allow_nan=False))
def test_rgamma_equals_scipy(x):
    assert rgamma(x) == pytest.approx(float(sp.rgamma(x)), rel=1e-13, abs=1e-300)


def test_rgamma_poles_and_closed_forms():
    assert [rgamma(x) for x in (0.0, -1.0, -7.0)] == [0.0, 0.0, 0.0]
    assert rgamma(0.5) == pytest.approx(1.0 / math.sqrt(math.pi), rel=1e-15)
    assert rgamma(5.0) == pytest.approx(1.0 / 24.0, rel=1e-15)
    assert rgamma(200.0) == 0.0   # 1/Gamma(200) underflows


@settings(max_examples=300, deadline=None)
@given(st.floats(-2.5, 3.5).filter(lambda a: abs(a - round(a)) > 1e-9 or a >= 0), st.integers(0, 14))
def test_binom_equals_scipy(a, k):
    assert binom(a, k) == pytest.approx(float(sp.binom(a, k)), rel=1e-12, abs=1e-14)


@settings(max_examples=300, deadline=None)
@given(st.floats(-2.5, 3.5), st.integers(0, 8))
def test_even_binoms_are_binom_at_even_k_to_the_bit(a, n):
    assert even_binoms(a, n) == [binom(a, 2 * k) for k in range(n + 1)]


def test_binom_integer_cases():
    assert [binom(5, k) for k in range(7)] == [1, 5, 10, 10, 5, 1, 0]
    assert binom(-1.0, 3) == -1.0 and binom(2.5, -1) == 0.0


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 12), st.floats(-3.0, 1.0), st.integers(0, 2**32 - 1))
def test_expm_equals_scipy(n, log_scale, seed):
    a = np.random.default_rng(seed).normal(size=(n, n)) * 10.0 ** log_scale
    want = linalg.expm(a)
    assert np.linalg.norm(expm(a) - want, 1) <= 1e-12 * np.linalg.norm(want, 1)


def test_expm_closed_forms():
    w, t = 3.0, 0.7   # a rotation
    rot = expm(np.array([[0.0, -w], [w, 0.0]]) * t)
    np.testing.assert_allclose(rot, [[math.cos(w * t), -math.sin(w * t)], [math.sin(w * t), math.cos(w * t)]],
                               rtol=0, atol=1e-15)
    jordan = expm(np.array([[-2.0, 1.0], [0.0, -2.0]]))   # e^-2 [[1, 1], [0, 1]]
    np.testing.assert_allclose(jordan, math.exp(-2.0) * np.array([[1.0, 1.0], [0.0, 1.0]]), rtol=1e-15, atol=0)
    # the seed plant's stiff mode over one 5 ms step (norm ~ 6.7: three squarings)
    np.testing.assert_allclose(expm(np.diag([-1333.33 * 5e-3, -0.6 * 5e-3])),
                               np.diag(np.exp([-1333.33 * 5e-3, -0.6 * 5e-3])), rtol=1e-14, atol=0)
    assert expm(np.zeros((0, 0))).shape == (0, 0)
    with pytest.raises(ValueError, match="square"):
        expm(np.zeros((2, 3)))


def test_expm_of_a_stack_is_each_matrix_scaled_alone():
    rng = np.random.default_rng(3)
    ms = rng.normal(size=(5, 4, 4)) * np.array([1e-3, 0.1, 1.0, 10.0, 30.0])[:, None, None]
    got = expm(ms)
    for m, e in zip(ms, got):
        np.testing.assert_allclose(e, linalg.expm(m), rtol=1e-11, atol=1e-13 * np.abs(linalg.expm(m)).max())


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 10), st.integers(0, 2**32 - 1))
def test_balance_is_an_exact_similarity_that_evens_rows_and_columns(n, seed):
    """Companion matrices of polynomials with coefficients over 12 decades (the relay's realisations): B = D^-1 A D
    exactly (powers of 2), the eigenvalues kept, and the row/column norm ratios no worse than scipy's
    matrix_balance leaves them (LAPACK's xGEBAL, the same algorithm)."""
    rng = np.random.default_rng(seed)
    den = np.concatenate([[1.0], 10.0 ** rng.uniform(-6, 6, n)])
    a = controllable_form([1.0], den)[0]
    b, d = balance(a)
    assert np.all(np.log2(d) == np.round(np.log2(d)))
    np.testing.assert_array_equal(b, a / d[:, None] * d[None, :])

    def spread(m):
        off = m - np.diag(np.diag(m))
        c, r = np.linalg.norm(off, axis=0), np.linalg.norm(off, axis=1)
        ok = (c > 0) & (r > 0)
        return float(np.max(np.abs(np.log2(c[ok] / r[ok])), initial=0.0))

    ref, _ = linalg.matrix_balance(a, permute=False, separate=True)
    assert spread(b) <= spread(ref) + 2.0   # within a factor 4 of LAPACK's balance (norm conventions differ)
    assert spread(b) <= spread(a)


_COEF = st.one_of(st.just(0.0), st.floats(0.01, 10), st.floats(-10, -0.01))   # (tf2ss drops leading ~1e-14s)


@settings(max_examples=100, deadline=None)
@given(st.lists(_COEF, min_size=1, max_size=6), st.lists(st.floats(0.1, 10), min_size=2, max_size=7))
def test_controllable_form_equals_tf2ss(num, den):
    if len(num) > len(den):
        num = num[: len(den)]
    for got, want in zip(controllable_form(num, den), signal.tf2ss(num, den)):
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)


def test_controllable_form_of_a_static_gain_has_no_state():
    a, b, c, d = controllable_form([3.0], [2.0])   # (tf2ss gives 1 x 1 zero matrices here; the callers want none)
    assert a.shape == (0, 0) and b.shape == (0, 1) and c.shape == (1, 0) and d[0, 0] == 1.5
    with pytest.raises(ValueError, match="improper"):
        controllable_form([1.0, 2.0, 3.0], [1.0, 1.0])


def test_fast_len_is_scipys_next_fast_len():
    assert [fast_len(n) for n in range(1, 5000)] == [fft.next_fast_len(n, real=True) for n in range(1, 5000)]
    assert fast_len(2**20 + 1) == fft.next_fast_len(2**20 + 1, real=True)
