"""Loops with open-loop poles on the imaginary axis (issue 7, class 3), as properties.

Random integer-order loops with one or two factors ``s^2 + w0^2`` in the denominator (and
optionally an integrator), random numerators and gains. The reference is independent of
the code under test: ``np.roots`` of ``D + k N`` on a dense log grid of k (1e-4..1e4),
transitions bisected (``tests/bad_input_cases/axis_poles.py``). Checked:

- ``stable_gain_ranges`` is the stable set of k; on a loop stable at k = 1,
  ``gm_increase_db``/``gm_decrease_db`` are the ends of the interval that holds 1;
- scaling L by every reported GM, or rotating it by every reported PM, puts a closed-loop
  pole on the axis (at the gain crossover for the PM); no GM below 1e-8 (the artefact);
- the stability count equals np.roots of ``D + N``; the notes name every axis pole;
- Ms is the peak of ``|S|`` on a dense grid.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.margins import margins, stable_gain_ranges
from autotune.analysis.stability import closed_loop_stability
from autotune.models import FOPID, FractionalTF, loop
from tests.strategies import loop_cases
from tests.bad_input_cases.axis_poles import (
    axis_note,
    axis_root_at,
    poly_arrays,
    ref_gain_ranges,
    ref_rhp,
    ref_stable,
    same_ranges,
)

real_root = st.floats(min_value=-4.0, max_value=1.0, allow_nan=False).filter(lambda r: abs(r) > 0.05)


@st.composite
def axis_loops(draw):
    """``(L, [w0...])``: a strictly proper integer-order loop with 1-2 undamped pairs."""
    n_pairs = draw(st.integers(1, 2))
    w0 = sorted(draw(st.lists(st.floats(0.2, 5.0), min_size=n_pairs, max_size=n_pairs)))
    if n_pairs == 2 and w0[1] < 1.2 * w0[0]:
        w0 = [w0[0], 1.5 * w0[0]]
    den = np.array([1.0])
    for w in w0:
        den = np.polymul(den, [1.0, 0.0, w * w])
    if draw(st.booleans()):
        den = np.polymul(den, [1.0, 0.0])  # an integrator
    den = np.polymul(den, np.atleast_1d(np.poly(draw(st.lists(real_root, max_size=2)))))
    n_num = draw(st.integers(0, min(3, len(den) - 2)))
    num = np.atleast_1d(np.poly(draw(st.lists(real_root, min_size=n_num, max_size=n_num)))) * 10 ** draw(st.floats(-1.0, 1.0))
    L = FractionalTF.from_terms([(c, len(num) - 1 - i) for i, c in enumerate(num)],
                                [(c, len(den) - 1 - i) for i, c in enumerate(den)])
    return L, w0


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(axis_loops(), st.floats(-2.0, 2.0))
def test_axis_pole_loops_against_np_roots(case, log_k):
    L0, w0 = case
    L = L0.series(FractionalTF.gain(10.0 ** log_k))  # a random gain
    N, D = poly_arrays(L)
    m = margins(L)
    v = closed_loop_stability(L)
    ref = ref_gain_ranges(N, D, n=600)

    assert all(g > 1e-8 for g in m.gm_abs_all), (m.gm_abs_all, m.phase_crossovers_rad_s)
    assert axis_note(m.notes, "pole", w0) and axis_note(v.notes, "pole", w0), (m.notes, v.notes)
    ranges = stable_gain_ranges(L)
    assert same_ranges(ranges, ref), (str(L), ranges, ref)
    for g in m.gm_abs_all:
        assert axis_root_at(N, D, g), (str(L), g)
    for p, w in zip(m.pm_deg_all, m.gain_crossovers_rad_s):
        assert axis_root_at(N, D, np.exp(-1j * np.deg2rad(p)), w), (str(L), p, w)

    s1 = ref_stable(N, D, 1.0)
    if s1 is not None:  # (a loop within 1e-7 of marginal is left to the interval check)
        assert v.stable == s1 and v.rhp_poles == ref_rhp(N, D), (str(L), v)
        if s1:
            (lo, hi), = [r for r in ranges if r[0] < 1 < r[1]]
            inc, dec = 10 ** (m.gm_increase_db / 20), 10 ** (m.gm_decrease_db / 20)
            assert inc == hi or math.isclose(inc, hi, rel_tol=1e-9), (str(L), m.gm_increase_db, hi)
            assert dec == lo or math.isclose(dec, lo, rel_tol=1e-9), (str(L), m.gm_decrease_db, lo)

    # Ms is the peak of |S| on a dense grid (|S| = 0 at the axis poles)
    w = np.unique(np.concatenate([np.geomspace(1e-3, 1e3, 20_000), [m.wms_rad_s] if m.wms_rad_s else []]))
    w = w[np.isfinite(w)]
    with np.errstate(all="ignore"):
        s_grid = np.abs(1.0 / (1.0 + L.freqresp(w)))
    s_grid = s_grid[np.isfinite(s_grid)]
    if math.isfinite(m.ms):
        assert s_grid.max() <= m.ms * (1 + 1e-9), (str(L), s_grid.max(), m.ms)
        if m.wms_rad_s is not None and math.isfinite(m.wms_rad_s):
            s_at = abs(1.0 / (1.0 + complex(L.freqresp(m.wms_rad_s))))
            assert math.isclose(s_at, m.ms, rel_tol=1e-9), (s_at, m.ms)


@pytest.mark.parametrize("text, w0", [
    ("(s + 1)/(s (s^2 + 1))", [1.0]),
    ("(2 s + 1)/(s (s^2 + 4)(s + 1))", [2.0]),
    ("(s^2 + 0.4 s + 1)/((s^2 + 1)(s + 1)(0.3 s + 1)^2)", [1.0]),
    ("(s^2 + s + 4)/(s (s^2 + 4)(0.1 s + 1)^2)", [2.0]),
])
def test_integrators_and_resonances_gain_sweep(text, w0):
    """Named loops: the gain sweep on a finer grid (3000 gains) and the notes."""
    L = FractionalTF.parse(text)
    N, D = poly_arrays(L)
    assert same_ranges(stable_gain_ranges(L), ref_gain_ranges(N, D, n=3000))
    assert axis_note(margins(L).notes, "pole", w0)


def test_no_axis_pole_no_note_and_same_margins_as_before():
    """A loop without axis poles gets no axis note and keeps its crossovers (the seed loop)."""
    from autotune.models import fopi, loop, table1_plant

    m = margins(loop(fopi(2.5732, 1.45204, 1.2), table1_plant()))
    assert not any("imaginary axis" in n for n in m.notes)
    assert round(m.pm_deg, 3) == 95.827 and m.gm_db == math.inf


def test_delayed_axis_pole_gain_range_against_pade():
    """Dead time: stable gains of ``k (s + 0.5)/((s^2 + 1)(0.1 s + 1)) e^{-0.05 s}`` vs Pade(8) np.roots.

    Without the delay every k > 0 is stable (Routh); the delay bounds k from above.
    """
    L = FractionalTF.parse("(s + 0.5)/((s^2 + 1)(0.1 s + 1)) exp(-0.05 s)")
    ranges = stable_gain_ranges(L)
    assert len(ranges) == 1 and ranges[0][0] == 0.0 and math.isfinite(ranges[0][1]), ranges
    # e^{-sT} ~ P(s)/Q(s), Pade [8/8] in closed form: c_k = (2n-k)! n! / ((2n)! k! (n-k)!)
    n, T = 8, 0.05
    c = [math.factorial(2 * n - k) * math.factorial(n) / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k))
         for k in range(n + 1)]
    P = np.array([c[k] * (-T) ** k for k in range(n, -1, -1)])
    Qp = np.array([c[k] * T ** k for k in range(n, -1, -1)])
    N0 = np.polymul([1.0, 0.5], P)
    D0 = np.polymul(np.polymul([1.0, 0.0, 1.0], [0.1, 1.0]), Qp)
    N0 = np.concatenate([np.zeros(len(D0) - len(N0)), N0])
    ref = ref_gain_ranges(N0, D0, n=1500)
    assert same_ranges(ranges, ref, rtol=1e-6), (ranges, ref)
    assert axis_note(margins(L).notes, "pole", [1.0])


# ----- fractional orders: FO controllers and FO plants with an axis pole (issue 7, class 3) -----

@st.composite
def fo_axis_loops(draw):
    """``(L, w0)``: ``(kp + ki/s^lam) * b / ((s + a)(s^2 + w0^2) s^nu)``, lam in (0, 2) in tenths, nu in {0, 0.5, 1}.

    The division of ``s^2 + w0^2`` out of D0 left a rounding residue as a lowest-order term
    (with a w0 that is a float root, not exact): a false phase crossover at ``w ~ 1e-15``.
    """
    from autotune.models import fopi, loop

    lam = draw(st.integers(min_value=1, max_value=19)) / 10
    nu = draw(st.sampled_from([0.0, 0.5, 1.0]))
    w0 = draw(st.sampled_from([0.3, 1.0, 2 ** 0.5, 3.0, 7.0]))
    a = draw(st.sampled_from([0.5, 1.0, 2.0]))
    kp, ki = draw(st.sampled_from([0.5, 1.0, 3.0])), draw(st.sampled_from([0.2, 1.0, 4.0]))
    den = f"(s + {a})*(s^2 + {w0 * w0!r})" + (f"*s^{nu}" if nu else "")
    return loop(fopi(kp, ki, lam), FractionalTF.parse(f"1/({den})")), w0


@settings(max_examples=40, deadline=None)
@given(fo_axis_loops())
def test_fo_axis_pole_phase_crossovers_against_grid_and_matignon(case):
    """Reported phase crossovers = a dense grid's (1e-18 .. 1e4 rad/s, 10^4 per decade, the pole's
    bracket excluded, brentq-refined); Matignon's RHP count of ``D0 + k N0`` changes across each GM."""
    from tests.bad_input_cases.axis_poles_fo import grid_phase_crossovers, matignon_rhp

    L, w0 = case
    m = margins(L, sensitivity=False)
    ref = grid_phase_crossovers(L, [w0])
    got = sorted(m.phase_crossovers_rad_s)
    assert len(got) == len(ref), (L, got, m.gm_abs_all, ref)
    for x, r in zip(got, sorted(ref)):
        assert abs(x - r) <= 1e-9 * r, (L, got, ref)
    for k in m.gm_abs_all:
        assert matignon_rhp(L, 0.99 * k) != matignon_rhp(L, 1.01 * k), (L, k, m.gm_abs_all)
    assert axis_note(m.notes, "pole", [w0])


def test_two_sided_deflation_leaves_no_residue_term():
    """``(s^4.5 + s^3.5 + s^2.5 + s^1.5) / (s^2 + w0^2)`` at a w0 two ulps off 1 is ``s^2.5 + s^1.5`` exactly
    (the forward recurrence gave ``- 8.9e-16 s^0.5`` besides); a genuine low-order term stays."""
    from autotune.analysis.axis_factors import divide_axis_factor
    from autotune.models.quasipolynomial import QuasiPolynomial

    w0 = 1.0000000000000004
    q = QuasiPolynomial.from_terms([(1.0, 4.5), (1.0, 3.5), (1.0, 2.5), (1.0, 1.5)])
    p = divide_axis_factor(q, w0)
    assert sorted((t.order, t.coef) for t in p.terms) == [(1.5, 1.0), (2.5, 1.0)], p
    # (s^2 + 4)(s^2.5 + 3 s^0.5) = s^4.5 + 7 s^2.5 + 12 s^0.5: the 3 s^0.5 is a term, not a residue
    q = QuasiPolynomial.from_terms([(1.0, 4.5), (7.0, 2.5), (12.0, 0.5)])
    p = divide_axis_factor(q, 2.0000000000000004)
    got = {t.order: t.coef for t in p.terms}
    assert set(got) == {2.5, 0.5} and abs(got[2.5] - 1) <= 1e-15 and abs(got[0.5] - 3) <= 4e-15, p


@settings(max_examples=60, deadline=None)
@given(case=loop_cases(kinds=("rational", "rational_delay", "fo_commensurate", "unstable")),
       w0=st.floats(min_value=0.05, max_value=20.0, allow_nan=False))
def test_a_factor_cancelling_on_the_axis_leaves_the_reduced_loops_crossovers(case, w0):
    """L0 (s^2 + w0^2) / (s^2 + w0^2): L has neither a pole nor a zero at w0, so its crossovers and phase margins
    are L0's (the long profile found a gain crossover reported at the cancellation point, |L| = 2.03 there, on
    (s^2 + 1)/(s^2 + 1) under 1 + 1/s); the factor is a closed-loop mode on the axis for every gain (Ms = inf,
    not stable, no gain margin)."""
    from autotune.errors import AutotuneError
    from autotune.models import QuasiPolynomial

    L0 = case.loop
    f = QuasiPolynomial.from_terms([(1.0, 2.0), (w0 * w0, 0.0)])
    L = FractionalTF(L0.num * f, L0.den * f, L0.hidden_origin_order)
    try:
        m0, m = margins(L0), margins(L)
    except AutotuneError:
        return  # refused with a typed error (the property suites count these)
    assert any("cancel on the imaginary axis" in n for n in m.notes), m.notes
    for a, b in ((m.gain_crossovers_rad_s, m0.gain_crossovers_rad_s), (m.pm_deg_all, m0.pm_deg_all),
                 (m.phase_crossovers_rad_s, m0.phase_crossovers_rad_s)):
        # (1e-7: orders such as 1/3 + 2 - 2 come back off by an ulp after the division; 1.6e-9 seen on PM)
        assert len(a) == len(b) and np.allclose(a, b, rtol=1e-7, atol=1e-12), (case, w0, a, b)
    assert m.ms == math.inf and not closed_loop_stability(L).stable
    assert not m.gm_abs == m.gm_abs or m.gm_abs == math.inf, m.gm_abs  # no finite gain margin to instability


@settings(max_examples=60, deadline=None)
@given(w0=st.floats(0.3, 5.0), eps=st.floats(1e-7, 1e-3), delta=st.floats(1e-12, 1e-6), kp=st.floats(0.5, 4.0),
       ki=st.floats(0.1, 2.0))
def test_gain_crossovers_beside_a_near_cancellation_on_the_axis_are_crossings(w0, eps, delta, kp, ki):
    """G = (s^2 + w0^2)/(s^2 - eps s + w0^2 (1 + delta)) under PI: a zero on the axis and a pole pair just beside it,
    so |L| runs from 0 to huge within ~eps of w0 and crosses 1 twice there. The crossings were the roots of the
    multiplied-out |N|^2 - |D|^2, which cancels there (1.2e-11 off in w, |L| = 1 + 3.4e-6 at w0 = 2, eps = 2e-5,
    the long profile's case); now each is polished on log|N| - log|D| evaluated directly. Checked in 40-digit
    arithmetic (mpmath) on L's own coefficients: |L| = 1 at every reported gain crossover to what double
    precision can resolve there, 64 ulps of each of N's and D's term sums over their values (cancellation near
    the zero), plus 1e-12."""
    mp = pytest.importorskip("mpmath")
    g = FractionalTF.from_terms([(1.0, 2), (w0 * w0, 0)], [(1.0, 2), (-eps, 1), (w0 * w0 * (1 + delta), 0)])
    L = loop(FOPID(kp, ki, 1.0), g)
    m = margins(L, sensitivity=False)
    mp.mp.dps = 40
    num = [(mp.mpf(t.coef), int(t.order)) for t in L.num.terms]
    den = [(mp.mpf(t.coef), int(t.order)) for t in L.den.terms]
    for w in m.gain_crossovers_rad_s:
        s = 1j * mp.mpf(w)
        nv, dv = sum(c * s**k for c, k in num), sum(c * s**k for c, k in den)
        cond = sum(abs(c) * abs(s) ** k for c, k in num) / abs(nv) + sum(abs(c) * abs(s) ** k for c, k in den) / abs(dv)
        tol = 1e-12 + 64 * 2.0**-53 * float(cond)
        assert abs(float(mp.log(abs(nv / dv)))) <= tol, (w, float(abs(nv / dv)) - 1, tol, m.gain_crossovers_rad_s)


@settings(max_examples=40, deadline=None)
@given(w0=st.floats(0.3, 5.0), a=st.floats(0.0, 3.0), kp=st.floats(0.5, 4.0), ki=st.floats(0.05, 2.0))
def test_a_double_axis_pole_over_a_simple_zero_cancels_once(w0, a, kp, ki):
    """G = (s^2 + w0^2)/((s^2 + w0^2)^2 (s + a)) multiplied out: the double pole's root is located to ~sqrt(u)
    only (1.49999999 for w0 = 1.5), so the common factor was not paired with the zero (1e-9 apart required) and
    "gain crossovers" were listed at the pole itself, where |L| is infinite (the long profile's (s^2 + 2.25) /
    (s^2 + 2.25)^2). The factor cancels once (said in the notes), and every listed gain crossover has |L| = 1."""
    num = FractionalTF.from_terms([(1.0, 2), (w0 * w0, 0)], [(1.0, 0)]).num
    d = np.polymul(np.polymul([1.0, 0.0, w0 * w0], [1.0, 0.0, w0 * w0]), [1.0, a])
    den = FractionalTF.from_terms([(1.0, 0)], [(float(c), len(d) - 1 - i) for i, c in enumerate(d) if c]).den
    L = loop(FOPID(kp, ki, 1.0), FractionalTF(num, den))
    m = margins(L, sensitivity=False)
    assert any("cancel on the imaginary axis" in n for n in m.notes), m.notes
    for w in m.gain_crossovers_rad_s:
        assert abs(w - w0) > 1e-6 * w0, (w, m.gain_crossovers_rad_s)
        assert abs(abs(complex(L.freqresp(w))) - 1.0) <= 1e-8, (w, abs(complex(L.freqresp(w))))
