"""``QuasiPolynomial.at_jw_and_dw``: the value and the w-derivative on the axis in one broadcast.

Cross-checked against the two separate methods (the per-term loop of ``at_jw_dw``: the same numbers to a few
ulps, NaN and infinity in the same places), and ``at_jw_dw`` itself against a central difference of ``at_jw``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.models.quasipolynomial import QuasiPolynomial

coef = st.floats(-1e3, 1e3, allow_nan=False).filter(lambda c: abs(c) > 1e-3)
order = st.one_of(st.sampled_from([0.0, 1.0, 2.0, 3.0]), st.floats(0.0, 4.0))
delay = st.one_of(st.just(0.0), st.floats(0.0, 3.0))
terms = st.lists(st.tuples(coef, order, delay), min_size=1, max_size=7)
freqs = st.lists(st.floats(1e-4, 1e4), min_size=1, max_size=24)


def _q(ts):
    return QuasiPolynomial.from_terms(ts)


@settings(max_examples=300, deadline=None)
@given(terms, freqs, st.booleans())
def test_value_and_derivative_equal_the_separate_methods(ts, ws, with_zero):
    q = _q(ts)
    w = np.array(([0.0] if with_zero else []) + ws)
    v, dv = q.at_jw_and_dw(w)
    with np.errstate(all="ignore"):
        v0, dv0 = q.at_jw(w), q.at_jw_dw(w)
    for got, want in ((v, v0), (dv, dv0)):
        assert np.array_equal(np.isfinite(got), np.isfinite(want))
        ok = np.isfinite(want)
        scale = np.array([sum(abs(c) * x ** a for c, a, _ in ts) for x in w])   # no cancellation in the bound
        dscale = np.array([sum(abs(c) * (a * x ** (a - 1) if a else 0.0) + abs(c * t) * x ** a for c, a, t in ts)
                           if x > 0 else 0.0 for x in w])
        bound = (scale if got is v else dscale)[ok] * 1e-14 + 1e-300
        assert np.all(np.abs(got[ok] - want[ok]) <= bound), (got, want)


@settings(max_examples=200, deadline=None)
@given(terms, st.floats(1e-2, 1e2))
def test_the_derivative_is_the_slope_of_the_value(ts, w0):
    q = _q(ts)
    h = 1e-5 * w0
    fd = (q.at_jw(np.array([w0 + h]))[0] - q.at_jw(np.array([w0 - h]))[0]) / (2 * h)
    _, dv = q.at_jw_and_dw(np.array([w0]))
    scale = sum(abs(c) * (a * w0 ** (a - 1) + abs(t) * w0 ** a + (a * a + t * t * w0 * w0 + 1) * w0 ** (a - 2))
                for c, a, t in ts)
    assert abs(dv[0] - fd) <= 1e-6 * scale, (dv[0], fd)
