"""Evaluating quasi-polynomials: ``at_jw_and_dw`` (value and w-derivative on the axis in one broadcast) and
``__call__`` on large complex arrays (grouped by fractional order).

Cross-checked against the two separate methods (the per-term loop of ``at_jw_dw``: the same numbers to a few
ulps, NaN and infinity in the same places), and ``at_jw_dw`` itself against a central difference of ``at_jw``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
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


# ----- __call__ on large arrays: grouped by fractional order, Horner's rule for the integer parts
points = st.tuples(st.floats(-2.0, 4.0), st.floats(-3.1, 3.1))   # (log10 |s|, arg s)


def _term_by_term(ts, s):
    out = np.zeros(s.shape, complex)
    with np.errstate(all="ignore"):
        for c, a, tau in ts:
            v = np.full(s.shape, complex(c)) if a == 0 else c * np.exp(a * np.log(s))
            out = out + (v * np.exp(-s * tau) if tau else v)
    return out


@settings(max_examples=200, deadline=None)
@given(terms, st.lists(points, min_size=4, max_size=16))
@example([(1.0, 2.0, 1.4375)], [(0.0, 0.0)] * 3 + [(2.71875, 0.0)])   # CI: e^{-752} underflows (exact 5.5e-322)
def test_grouped_evaluation_equals_the_terms_to_rounding(ts, pts):
    """Large arrays (>= _GROUPED_MIN_SIZE points) take the grouped path: the same values as the terms added one
    by one, and both within rounding of extended precision (mpmath) at sampled points."""
    import mpmath as mp

    from autotune.models.quasipolynomial import _GROUPED_MIN_SIZE

    q = _q(ts)
    base = np.array([10.0 ** r * np.exp(1j * th) for r, th in pts])
    s = np.resize(base, max(_GROUPED_MIN_SIZE, base.size))
    got, want = q(s), _term_by_term([(t.coef, t.order, t.delay_s) for t in q.terms], s)
    assert np.array_equal(np.isfinite(got), np.isfinite(want))
    # the bound: no cancellation, and e^{-s tau}'s phase |s| tau known to its own rounding (both methods share it)
    with np.errstate(all="ignore"):
        scale = sum((abs(t.coef) * np.abs(s) ** t.order * np.exp(-s.real * t.delay_s) * (1.0 + np.abs(s) * t.delay_s)
                     for t in q.terms), np.zeros(s.shape))   # (terms that cancel: the zero quasi-polynomial)
    ok = np.isfinite(want) & np.isfinite(scale)
    assert np.all(np.abs(got[ok] - want[ok]) <= 1e-13 * scale[ok] + 1e-300)
    mp.mp.dps = 40
    for z, g, sc in zip(base, got, scale):
        if not (np.isfinite(g) and np.isfinite(sc)):
            continue
        zz = mp.mpc(z.real, z.imag)
        exact = sum(mp.mpf(t.coef) * mp.exp(mp.mpf(t.order) * mp.log(zz) - zz * mp.mpf(t.delay_s)) for t in q.terms)
        assert abs(complex(exact) - g) <= 1e-13 * sc + 1e-300, (z, g, complex(exact))   # + underflow


def test_grouped_evaluation_at_zero_and_for_high_degree():
    """s = 0: the constant term (orders > 0 vanish, fractional ones too); a degree past the Horner limit is
    evaluated term by term (bounded work either way), with the same values."""
    from autotune.models.quasipolynomial import _GROUPED_MAX_DEGREE, _GROUPED_MIN_SIZE, _power_groups

    q = _q([(2.0, 0.0, 0.0), (3.0, 1.5, 0.0), (1.0, 2.0, 0.0)])
    s = np.zeros(_GROUPED_MIN_SIZE, complex)
    assert np.all(q(s) == 2.0)
    big = _q([(1.0, float(_GROUPED_MAX_DEGREE + 1), 0.0), (1.0, 0.0, 0.0)])
    assert _power_groups(big.terms) is None
    s = np.full(_GROUPED_MIN_SIZE, 1.001 + 0.001j)
    assert np.allclose(big(s), s ** (_GROUPED_MAX_DEGREE + 1) + 1.0, rtol=1e-12)


# ----- on_rays: the Talbot grid s = inv_t row, a delay-free term as an outer product
@settings(max_examples=200, deadline=None)
@given(terms, st.lists(st.floats(1e-3, 1e3), min_size=1, max_size=12))
def test_on_rays_equals_the_values_on_the_grid(ts, times):
    """``on_rays`` equals ``__call__`` on the grid ``s = row / t`` of the 32-node Talbot rule, within rounding of a
    no-cancellation bound (a delayed term: the grid evaluation itself)."""
    from autotune.analysis.invlap import _talbot_row

    q = _q(ts)
    row, _ = _talbot_row(32)
    inv = 1.0 / np.array(times)
    s = np.outer(inv, row)
    got, want = q.on_rays(inv, row), q(s)
    assert got.shape == s.shape and np.array_equal(np.isfinite(got), np.isfinite(want))
    with np.errstate(all="ignore"):
        scale = sum((abs(t.coef) * np.abs(s) ** t.order * np.exp(-s.real * t.delay_s) * (1.0 + np.abs(s) * t.delay_s)
                     for t in q.terms), np.zeros(s.shape))   # (terms that cancel: the zero quasi-polynomial)
    ok = np.isfinite(want) & np.isfinite(scale)
    assert np.all(np.abs(got[ok] - want[ok]) <= 1e-13 * scale[ok])


def test_talbot_on_rays_equals_talbot_on_the_flat_grid():
    """The reference inversion through ``OnRays`` (the rays) and through the plain callable (every node) agree
    to the rule's rounding floor on a FO loop's step response, with and without poles taken out: the weights of
    the 32-node rule reach ~e^12.8, so a rounding-level change of F moves f(t) by up to ~1e-11 (measured 7e-12)."""
    from autotune.analysis.invlap import OnRays, invert_with_poles, talbot

    num = _q([(2.0, 0.9, 0.0), (1.0, 0.0, 0.0)])
    den = _q([(0.8, 3.1, 0.0), (0.5, 1.9, 0.0), (1.0, 1.0, 0.0), (2.0, 0.9, 0.0), (1.0, 0.0, 0.0)])

    def flat(s):
        return num(s) / (s * den(s))

    def rays(inv, row):
        return num.on_rays(inv, row) / (np.outer(inv, row) * den.on_rays(inv, row))

    t = np.linspace(0.01, 30.0, 3001)
    a, b = talbot(OnRays(flat, rays), t), talbot(flat, t)
    assert np.max(np.abs(a - b)) <= 5e-11 * max(1.0, float(np.max(np.abs(b))))
    p, r = np.array([-0.5 + 2j, -0.5 - 2j]), np.array([0.1 - 0.2j, 0.1 + 0.2j])   # any poles: the same algebra
    a, b = invert_with_poles(OnRays(flat, rays), t, p, r, step_value=1.0), invert_with_poles(flat, t, p, r, step_value=1.0)
    assert np.max(np.abs(a - b)) <= 5e-11 * max(1.0, float(np.max(np.abs(b))))
