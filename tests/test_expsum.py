"""Positive roots of generalized polynomials: constructed roots, Descartes, and a dense-grid cross-check."""

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.expsum import _log_roots, merge, positive_log_roots, positive_roots, sign_changes


@settings(max_examples=300, deadline=None)
@given(
    roots=st.lists(st.floats(min_value=-6, max_value=6), min_size=1, max_size=6),
    q=st.sampled_from([0.3, 0.5, 0.9, 1.0, 1.2, 2.0, 2.7]),
    scale=st.floats(min_value=-3, max_value=3),
)
def test_constructed_roots_are_all_found(roots, q, scale):
    """f(w) = c * prod (w^q - r_i) with r_i = 10^x_i > 0: every root w_i = r_i^(1/q), nothing else."""
    r = np.sort(10.0 ** np.array(roots))
    if r.size > 1 and np.min(np.diff(np.log(r))) < 1e-3:  # near-double roots: skip (ill-posed)
        return
    coefs = np.poly(r)[::-1] * 10.0**scale  # ascending powers of u = w^q
    got = positive_roots(coefs, [k * q for k in range(len(coefs))])
    want = r ** (1.0 / q)
    assert got.size == want.size
    np.testing.assert_allclose(got, want, rtol=1e-9)


@settings(max_examples=200, deadline=None)
@given(
    coefs=st.lists(st.floats(min_value=-10, max_value=10).filter(lambda c: abs(c) > 1e-3), min_size=2, max_size=7),
    powers=st.lists(st.floats(min_value=0, max_value=6), min_size=7, max_size=7, unique=True),
)
def test_agrees_with_dense_grid_and_recursion(coefs, powers):
    c, p = merge(coefs, powers[: len(coefs)])
    if len(c) < 2:
        return
    got_x = positive_log_roots(c, p)
    assert got_x.size <= sign_changes(c)  # Descartes' rule of signs
    # the exact derivative recursion is an independent algorithm for the same roots
    rec = np.array(_log_roots(c, p)) if sign_changes(c) else np.empty(0)
    np.testing.assert_allclose(got_x, rec, rtol=1e-12, atol=1e-12)
    # h(x) = sum c e^(p x) vanishes at every root, to rounding relative to the term sizes
    for x in got_x:
        e = np.log(np.abs(c)) + np.array(p) * x
        terms = np.sign(c) * np.exp(e - e.max())
        assert abs(terms.sum()) <= 1e-12 * np.abs(terms).sum() * len(c) * max(1.0, abs(x))
    got = positive_roots(c, p)
    # a dense grid sees no sign change that the roots do not explain
    w = np.geomspace(1e-4, 1e4, 20001)
    f = sum(ci * w**pi for ci, pi in zip(c, p))
    changes = np.nonzero(np.signbit(f[:-1]) != np.signbit(f[1:]))[0]
    in_band = got[(got > 1e-4) & (got < 1e4)]
    assert len(changes) <= len(in_band)


def test_polynomial_roots_match_numpy():
    rng = np.random.default_rng(1)
    for _ in range(200):
        r = np.sort(rng.uniform(0.01, 100, size=rng.integers(1, 6)))
        if r.size > 1 and np.min(np.diff(r) / r[1:]) < 0.05:  # clusters: root conditioning > 1e-9
            continue
        neg = -rng.uniform(0.1, 10, size=rng.integers(0, 3))
        coefs = np.poly(np.concatenate([r, neg]))[::-1]
        got = positive_roots(coefs, range(len(coefs)))
        np.testing.assert_allclose(got, r, rtol=1e-9)


def test_wide_dynamic_range():
    """Roots nine decades apart (like a crossing near 1e10 rad/s) are found in one call."""
    coefs = np.poly([1e-3, 1e6])[::-1]
    got = positive_roots(coefs, [0.0, 0.5, 1.0])  # u = w^0.5: w = 1e-6 and 1e12
    np.testing.assert_allclose(got, [1e-6, 1e12], rtol=1e-12)
    assert math.isclose(positive_roots([1.0, -1.0], [0.0, 3.3])[0], 1.0)
    assert positive_roots([1.0, 2.0, 3.0], [0.0, 1.5, 2.5]).size == 0
    # orders 1e-7 apart: the root sits at w = 2^(1e7), found in log space, not as a float
    x = positive_log_roots([-2.0, 1.0], [0.0, 1e-7])
    assert x.size == 1 and math.isclose(x[0], math.log(2.0) / 1e-7, rel_tol=1e-9)
    assert positive_roots([-2.0, 1.0], [0.0, 1e-7]).size == 0


# ----- bounded work (issue 7, class 1) ------------------------------------------------------

def _in_child(fn, timeout_s=120.0, memory_mb=800):
    """Run ``fn`` in a forked child under a time and memory limit (the bad-input harness)."""
    from tests.test_bad_input import run_limited

    status, detail = run_limited(fn, timeout_s, memory_mb)
    assert status == "ok", f"{status}\n{detail}"


def _h_rel(c, p, x):
    """|sum c e^(p x)| / sum |c e^(p x)|, exponent differences formed first (accurate at |x| ~ 1e12)."""
    la, q = np.log(np.abs(c)), np.array(p) - p[0]
    k = int(np.argmax(la + q * x))
    e = (la - la[k]) + (q - q[k]) * x
    t = np.sign(c) * np.exp(e)
    return abs(t.sum()) / np.abs(t).sum()


def test_near_coincident_exponents_exact_roots():
    """(w^d - r)(w^a - s): roots ln(s)/a and ln(r)/gap, gap = the float distance of the paired exponents.

    Exponent pairs 1e-12..1e-3 apart: the old grid split cells of width ~1/gap down to ~1/a
    and asked for 10+ GB; the roots are exact for the float exponents, nothing is merged.
    """

    @settings(max_examples=200, deadline=None)
    @given(
        u=st.integers(min_value=3, max_value=12),
        a=st.integers(min_value=3, max_value=24).map(lambda m: m / 8),  # exact at the 12 digits powers merge to
        log_r=st.floats(min_value=-3.0, max_value=3.0).filter(lambda v: abs(v) > 0.1),
        log_s=st.floats(min_value=-3.0, max_value=3.0),
    )
    def prop(u, a, log_r, log_s):
        d, r, s = 10.0**-u, math.exp(log_r), math.exp(log_s)
        c, p = merge([r * s, -s, -r, 1.0], [0.0, d, a, a + d])
        x = positive_log_roots(c, p)
        assert x.size == 2, (x, c, p)
        near = math.log(s) / (p[2] - p[0])
        far = math.log(r) / ((p[3] - p[2]) if r > 1 else (p[1] - p[0]))  # the dominant pair at that end
        got_near, got_far = (x[0], x[1]) if abs(x[0] - near) < abs(x[1] - near) else (x[1], x[0])
        assert abs(got_near - near) <= 1e-12 * max(1.0, abs(near)), (got_near, near)
        assert abs(got_far / far - 1) <= 1e-9, (got_far, far)

    _in_child(prop)


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(min_value=3, max_value=120),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    log_span=st.sampled_from([1.0, 30.0, 300.0]),
    near=st.sampled_from([0.0, 1e-12, 1e-8, 1e-4]),
)
def test_any_coefficients_return_in_bounded_time_and_memory(n, seed, log_span, near):
    """Garbage in (coefficients 1e-300..1e300, up to 120 terms, near-duplicate powers): either
    roots that are roots (residual at rounding level, Descartes' count respected) or a typed
    AnalysisError, within 20 s and 600 MB. The old code hung or ran out of memory on many."""
    rng = np.random.default_rng(seed)
    c = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-log_span, log_span, n)
    p = np.sort(rng.uniform(0.0, 60.0, n))
    if near:  # every other power shadowed by one `near` away: w^p and w^(p + near)
        p[1::2] = p[0::2][: p[1::2].size] + near

    def run():
        from autotune.errors import AnalysisError

        t0 = time.monotonic()
        try:
            x = positive_log_roots(list(c), list(p))
        except AnalysisError:
            return
        assert time.monotonic() - t0 < 20.0
        cm, pm = merge(list(c), list(p))
        assert np.all(np.diff(x) > 0) and x.size <= sign_changes(cm)
        for xi in x:
            assert _h_rel(np.array(cm), pm, xi) <= 1e-12 * len(cm) * max(1.0, abs(xi)) * max(1.0, pm[-1] - pm[0])

    _in_child(run, timeout_s=30.0, memory_mb=600)


@pytest.mark.parametrize("k", range(4, 13))
@pytest.mark.parametrize("plant", ["table1", "1/(s+1)", "(s+2)/(s^2+s+1)", "4/(s+1)^3",
                                   "1/(0.8 s^2.2 + 0.5 s^0.9 + 1)", "exp(-0.2 s)/(s + 1)"])
def test_lam_near_one_converges_to_the_integer_pi(plant, k):
    """lam = 1 -+ 10^-k: every listed crossing, PM, GM and Ms within 10 |lam - 1| (relative) of
    lam = 1, and the same stability verdict, in bounded memory (the old code needed 10+ GB).
    lam = 1 itself is checked against python-control in test_integer_pi_reference_is_python_control."""
    from autotune.analysis.margins import margins
    from autotune.analysis.stability import closed_loop_stability
    from autotune.models import FractionalTF, fopi, loop, table1_plant

    g = table1_plant() if plant == "table1" else FractionalTF.parse(plant)
    kp, ki = _GAINS[plant]

    def summary(lam):
        L = loop(fopi(kp, ki, lam), g)
        m, v = margins(L), closed_loop_stability(L)
        return (np.array(m.gain_crossovers_rad_s), np.array(m.phase_crossovers_rad_s),
                np.array([m.pm_deg, m.gm_abs, m.ms]), (v.stable, v.rhp_poles))

    def run():
        ref = summary(1.0)
        for lam in (1 - 10.0**-k, 1 + 10.0**-k):
            got = summary(lam)
            assert got[3] == ref[3], (lam, got[3], ref[3])
            for a, b in zip(got[:3], ref[:3]):
                assert a.shape == b.shape, (lam, a, b)
                fin = np.isfinite(b)
                assert np.array_equal(np.isfinite(a), fin)
                assert np.all(np.abs(a[fin] - b[fin]) <= 10 * 10.0**-k * np.abs(b[fin]) + 1e-13), (lam, a, b)

    _in_child(run, timeout_s=60.0, memory_mb=800)


_GAINS = {"table1": (2.5732, 1.45204), "1/(s+1)": (1.0, 1.0), "(s+2)/(s^2+s+1)": (0.5, 2.0),
          "4/(s+1)^3": (1.0, 0.3), "1/(0.8 s^2.2 + 0.5 s^0.9 + 1)": (1.0, 0.5), "exp(-0.2 s)/(s + 1)": (1.0, 1.0)}


@pytest.mark.parametrize("plant", ["table1", "1/(s+1)", "(s+2)/(s^2+s+1)", "4/(s+1)^3"])
def test_integer_pi_reference_is_python_control(plant):
    import control

    from autotune.analysis.margins import margins
    from autotune.analysis.stability import closed_loop_stability
    from autotune.models import FractionalTF, fopi, loop, table1_plant

    g = table1_plant() if plant == "table1" else FractionalTF.parse(plant)
    kp, ki = _GAINS[plant]
    num = [t.coef for t in g.num.terms]
    den = [t.coef for t in g.den.terms]  # descending powers, every power present in these plants
    assert len(den) == int(g.den.degree) + 1 and len(num) == int(g.num.degree) + 1
    sys = control.tf([kp, ki], [1, 0]) * control.tf(num, den)
    _, pm_all, _, wpc, wgc, _ = control.stability_margins(sys, returnall=True)
    L = loop(fopi(kp, ki, 1.0), g)
    m = margins(L)
    np.testing.assert_allclose(m.gain_crossovers_rad_s, sorted(wgc), rtol=1e-9)
    np.testing.assert_allclose(m.phase_crossovers_rad_s, sorted(wpc), rtol=1e-9)
    assert closed_loop_stability(L).stable == bool(np.all(control.feedback(sys, 1).poles().real < 0))


def test_work_limits_fall_back_or_raise(monkeypatch):
    """Past the grid's budget the recursion gives the same roots; past the recursion's, an AnalysisError."""
    from autotune.analysis import expsum
    from autotune.errors import AnalysisError

    r = np.array([0.05, 0.7, 3.0, 40.0])
    coefs = list(np.poly(np.concatenate([r, [-2.0, -9.0]]))[::-1])
    want = np.log(r)
    np.testing.assert_allclose(positive_log_roots(coefs, range(7)), want, rtol=1e-12, atol=1e-12)
    monkeypatch.setattr(expsum, "MAX_GRID_ELEMENTS", 10)  # the grid gives up before its first round
    assert expsum._certified_grid_roots(*merge(coefs, range(7))) is None
    np.testing.assert_allclose(positive_log_roots(coefs, range(7)), want, rtol=1e-12, atol=1e-12)
    monkeypatch.setattr(expsum, "MAX_RECURSION_EVALS", 50)
    with pytest.raises(AnalysisError, match="term evaluations"):
        positive_log_roots(coefs, range(7))
    monkeypatch.setattr(expsum, "MAX_TERMS", 6)
    with pytest.raises(AnalysisError, match="7 distinct powers; the limit is 6"):
        positive_log_roots(coefs, range(7))
    with pytest.raises(AnalysisError, match="not finite"):
        positive_log_roots([1.0, math.inf, -1.0], [0.0, 1.0, 2.0])


def test_rounding_noise_band_is_an_error_and_a_double_root_is_not():
    """(w - 1)^30 multiplied out cancels to rounding over w in ~[0.5, 2]: its roots are not
    determined by the float coefficients (AnalysisError). A double root leaves a noise band of
    ~sqrt(eps): left to the recursion, the simple root beside it is found."""
    from autotune.errors import AnalysisError

    with pytest.raises(AnalysisError, match=r"cancel to rounding level for w in \[0\.\d+, [12]\.\d+\]"):
        positive_log_roots(list(np.poly(np.ones(30))[::-1]), range(31))
    t0 = time.monotonic()
    got = positive_roots(list(np.poly([1.0, 1.0, 2.0])[::-1]), range(4))
    assert time.monotonic() - t0 < 1.0
    assert np.any(np.abs(got - 2.0) < 1e-12) and np.all(np.abs(got - 1.0) < 1e-6) | (np.abs(got - 2.0) < 1e-12)


def test_one_sign_change_root_agrees_with_the_certified_cells():
    """One sign change (Descartes: exactly one simple root): the fast path's root is the cells' root to
    rounding; powers closer than SINGLE_ROOT_GAP across the change go to the cells."""
    from autotune.analysis import expsum

    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(400):
        p = sorted(set(np.round(rng.uniform(0.0, 8.0, int(rng.integers(3, 8))), 6).tolist()))
        if len(p) < 3:
            continue
        j = int(rng.integers(1, len(p)))
        c = [float(10 ** rng.uniform(-8, 8)) * (1 if i < j else -1) for i in range(len(p))]
        c, p = merge(c, p)
        one = expsum._single_root(c, p)
        cells = expsum._certified_grid_roots(c, p)
        cells = cells if cells is not None else expsum._log_roots(c, p)
        assert len(cells) == 1
        assert abs(one - cells[0]) <= 4e-15 * (1 + abs(cells[0]))
        checked += 1
    assert checked > 300
    assert expsum._single_root([1.0, 2.0, -1.0], [0.0, 1.0, 1.0 + 1e-7]) is None
    x = positive_log_roots([1.0, 2.0, -1.0], [0.0, 1.0, 1.0 + 1e-7])  # the cells decide that one
    assert x.size == 1 and abs(x[0] * 1e-7 - math.log(2.0)) < 1e-9  # e^-x h = e^-x + 2 - e^(1e-7 x) = 0
