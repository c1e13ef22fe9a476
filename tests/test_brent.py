"""The plain-Python Brent iteration is scipy's brentq step for step: same root, same number of calls."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from autotune.analysis.brent import brent_root


def test_same_root_and_calls_as_scipy_brentq():
    rng = np.random.default_rng(7)
    cases = 0
    for _ in range(300):
        c, p = rng.normal(size=4), np.sort(rng.uniform(0.0, 4.0, 4))

        def f(x, c=c, p=p):
            return float(sum(ci * math.exp(pi * x) for ci, pi in zip(c, p)))

        xs = np.linspace(-5.0, 5.0, 21)
        v = [f(x) for x in xs]
        for i in range(20):
            if v[i] * v[i + 1] < 0:
                for xtol in (1e-15, 2e-12, 1e-6):
                    calls = [0, 0]

                    def fa(x):
                        calls[0] += 1
                        return f(x)

                    def fb(x):
                        calls[1] += 1
                        return f(x)

                    want = brentq(fa, xs[i], xs[i + 1], xtol=xtol, rtol=8.9e-16, maxiter=200)
                    got = brent_root(fb, xs[i], xs[i + 1], xtol=xtol, rtol=8.9e-16, maxiter=200)
                    assert got == want and calls[0] == calls[1], (c, p, xtol)
                    cases += 1
    assert cases > 300


def test_bad_brackets_nan_and_no_convergence_raise():
    with pytest.raises(ValueError, match="different signs"):
        brent_root(lambda x: x * x + 1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="NaN"):
        brent_root(lambda x: math.nan if x > 0.5 else x - 0.7, 0.0, 1.0)
    with pytest.raises(RuntimeError, match="did not converge in 3"):
        brent_root(lambda x: x ** 3 - 0.123, 0.0, 1.0, xtol=1e-15, maxiter=3)
    with pytest.raises(ValueError, match="rtol too small"):
        brent_root(lambda x: x, -1.0, 1.0, rtol=1e-17)
    assert brent_root(lambda x: x - 0.25, 0.25, 1.0) == 0.25  # a root at an end is returned as is
