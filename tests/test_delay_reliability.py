"""Loops with dead time (issue 7, classes 1 and 2): bounded work and honest answers at any K tau.

References, each independent of the code under test:
- Lambert W: the roots of ``s + 1 + K e^{-s}`` are ``W_k(-K e) - 1`` over the branches k, so the
  number of closed-loop poles of ``K e^{-s}/(s + 1)`` in Re s > 0 is counted branch by branch;
- the closed-form boundary of ``K e^{-s tau}/(T s + 1)`` under P control: the phase is -pi at
  ``w_c`` with ``atan(T w_c) + tau w_c = pi``, the critical gain is ``sqrt(1 + (T w_c)^2)``;
  the later crossings solve ``atan(T w) + tau w = (2 m + 1) pi`` (brentq per m);
- Pade(12) of the delay and ``np.roots`` on loops far from marginal;
- a dense frequency grid (|1 + L| at 1e-4 rad/s spacing) for Ms.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st_
from scipy.optimize import brentq
from scipy.special import lambertw

from autotune.analysis import stability as st
from autotune.analysis.delay_margins import MAX_DELAY_CROSSINGS
from autotune.analysis.margins import margins
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AnalysisError
from autotune.models import FractionalTF, QuasiPolynomial, fopi, loop, pi
from tests.properties import _reference as ref
from tests.properties._reference import delay_tail_stop


def lambert_rhp_count(k_gain: float) -> tuple[int, float]:
    """RHP roots of ``s + 1 + K e^{-s}`` and the smallest |Re s| among them all (Lambert W branches)."""
    m = int(k_gain / (2 * math.pi) * 1.3) + 10  # Re W_k(-K e) ~ ln(K e / (2 pi |k|)): < 1 beyond K / (2 pi)
    s = lambertw(-k_gain * math.e, np.arange(-m, m + 1)) - 1.0
    return int(np.sum(s.real > 0)), float(np.min(np.abs(s.real)))


def p_crossings(t_s: float, tau_s: float, m: np.ndarray) -> np.ndarray:
    """w > 0 with ``atan(T w) + tau w = (2 m + 1) pi``: the phase crossovers of ``K e^{-s tau}/(T s + 1)``."""
    f = lambda w, mm: math.atan(t_s * w) + tau_s * w - (2 * mm + 1) * math.pi
    return np.array([brentq(f, 0.0, (2 * mm + 1) * math.pi / tau_s + 1.0, args=(mm,), xtol=1e-14, rtol=8.9e-16)
                     for mm in m])


def first_order(k_gain: float, t_s: float = 1.0, tau_s: float = 1.0) -> FractionalTF:
    return FractionalTF.from_terms([(k_gain, 0)], [(t_s, 1), (1.0, 0)], delay_s=tau_s)


@pytest.mark.parametrize("k_gain", [0.5, 2.0, 10.0, 1e3, 1e5, 1e7])
def test_rhp_count_matches_lambert_w_at_any_gain(k_gain):
    ref, _ = lambert_rhp_count(k_gain)
    t0 = time.perf_counter()
    v = closed_loop_stability(first_order(k_gain))
    assert time.perf_counter() - t0 < 5.0
    assert v.rhp_poles == ref and v.stable == (ref == 0)


def test_pi_count_at_1e7_equals_the_p_count():
    """PI(1e7, 1): the integral term moves the root at s = 0 of the P loop to s ~ -1e-7 and the others
    by ~1e-14 relative, far less than their distance to the axis (checked): same RHP count."""
    ref, min_re = lambert_rhp_count(1e7)
    assert min_re > 1e-8
    v = closed_loop_stability(loop(pi(1e7, 1.0), first_order(1.0)))
    assert v.rhp_poles == ref == 3183100 and not v.stable


@pytest.mark.parametrize("t_s,tau_s", [(1.0, 1.0), (0.1, 2.0), (10.0, 0.05), (1.0, 0.001)])
def test_critical_gain_closed_form(t_s, tau_s):
    w_c = p_crossings(t_s, tau_s, np.array([0]))[0]
    k_c = math.hypot(1.0, t_s * w_c)
    for f, stable in ((0.999, True), (1.001, False)):
        v = closed_loop_stability(first_order(f * k_c, t_s, tau_s))
        assert v.stable is stable and v.rhp_poles == (0 if stable else 2)
    m = margins(first_order(0.5 * k_c, t_s, tau_s))
    assert m.wpc_rad_s == pytest.approx(w_c, rel=1e-12)
    assert m.gm_abs == pytest.approx(2.0, rel=1e-10)


@pytest.mark.parametrize("k_gain,n_cells", [(0.5, 1), (30.0, 5), (2e3, 300), (3e4, 4800)])
def test_sign_change_refinement_ends_on_adjacent_floats(k_gain, n_cells):
    """Each cell with a sign change of Im L shrinks to two adjacent floats with that sign change, for one
    cell or thousands refined together; the answer is one of the two (their midpoint rounded)."""
    from autotune.analysis.delay_margins import _sign_change_cells, refine_sign_changes

    L = first_order(k_gain)
    im = lambda x: np.imag(L.freqresp(x))
    w = p_crossings(1.0, 1.0, np.arange(n_cells))
    grid = np.sort(np.concatenate([w - 0.3, w + 0.3]))  # one crossing of Im L per cell [w - 0.3, w + 0.3]
    a, b, sa = _sign_change_cells(im, grid, np.empty(0))
    a, b, sa = a[::2], b[::2], sa[::2]  # the cells around the crossings (the others hold Re L > 0 zeros)
    assert a.size == n_cells and np.all((a < w) & (w < b))
    a0, b0 = a.copy(), b.copy()
    r = refine_sign_changes(im, a, b, sa)
    np.testing.assert_array_equal(a, a0)
    np.testing.assert_array_equal(b, b0)
    at_r = np.signbit(im(r)) == sa  # r is the low end of the last cell, or its high end
    lo, hi = np.where(at_r, r, np.nextafter(r, -np.inf)), np.where(at_r, np.nextafter(r, np.inf), r)
    assert np.all((a0 <= lo) & (hi <= b0))
    assert np.all(np.signbit(im(lo)) == sa) and np.all(np.signbit(im(hi)) != sa)
    np.testing.assert_allclose(r, w, rtol=4e-16 * max(1.0, math.log2(k_gain)))


@pytest.mark.parametrize("k_gain", [1e5, 1e7])
def test_high_gain_margins_bounded_and_right(k_gain):
    """Millions of phase crossovers: the first MAX_DELAY_CROSSINGS listed, the rest counted, and the
    crossings beside the last gain crossover (w = sqrt(K^2 - 1)) listed: they hold both GMs."""
    L = first_order(k_gain)
    t0 = time.perf_counter()
    m = margins(L)
    assert time.perf_counter() - t0 < 10.0
    w_g = math.sqrt(k_gain**2 - 1.0)
    mm = np.arange(int(w_g / (2 * math.pi)) - 3, int(w_g / (2 * math.pi)) + 4)
    w = p_crossings(1.0, 1.0, mm)
    before, after = w[w < w_g][-1], w[w > w_g][0]
    gm_inc = math.hypot(1.0, after) / k_gain
    gm_dec = math.hypot(1.0, before) / k_gain
    assert m.gm_increase_db == pytest.approx(20 * math.log10(gm_inc), rel=1e-6, abs=1e-12)
    assert m.gm_decrease_db == pytest.approx(20 * math.log10(gm_dec), rel=1e-6, abs=1e-12)
    listed = np.array(m.phase_crossovers_rad_s)
    n_first = listed.size - 2  # those below the slow-phase frequency and MAX_DELAY_CROSSINGS beyond it
    assert MAX_DELAY_CROSSINGS <= n_first <= MAX_DELAY_CROSSINGS + 5
    np.testing.assert_allclose(listed[:n_first], p_crossings(1.0, 1.0, np.arange(n_first)), rtol=1e-12)
    np.testing.assert_allclose(listed[-2:], [before, after], rtol=1e-12)
    note = next(n for n in m.notes if "not listed" in n)
    n_more = int(note.split(" more up to ")[0].split("; ")[-1])
    w_stop = float(note.split(" more up to ")[1].split(" rad/s")[0])
    ref_more = int((w_stop + math.atan(w_stop) - math.pi) // (2 * math.pi)) + 1 - listed.size
    assert n_more == ref_more


@pytest.mark.parametrize("k_gain", [1e3, 1e5])
def test_delayed_ms_matches_dense_grid(k_gain):
    """|1 + L| is smallest next to a phase crossover near the last gain crossover: a 1e-8 rad/s grid
    over +-2e-3 rad/s around each closed-form crossover within 60 rad/s of it."""
    L = first_order(k_gain)
    m = margins(L)
    w_g = math.sqrt(k_gain**2 - 1.0)
    mm = np.arange(int((w_g - 60) / (2 * math.pi)), int((w_g + 60) / (2 * math.pi)) + 1)
    w = (p_crossings(1.0, 1.0, mm)[:, None] + np.arange(-2e-3, 2e-3, 1e-8)[None, :]).ravel()
    dense = float(np.max(1.0 / np.abs(1.0 + L.freqresp(w))))
    assert m.ms == pytest.approx(dense, rel=1e-6)
    assert m.ms >= dense * (1 - 1e-12)  # the refined peak is at least the grid's


def test_pade_cross_check_pi_and_integrating():
    """PI on random integer plants with delay, verdicts far from marginal: Pade(12) + np.roots agree."""
    import control

    rng = np.random.default_rng(11)
    agreed = unstable = 0
    for _ in range(120):
        nden = int(rng.integers(1, 3))
        poles = rng.uniform(-3.0, 0.0, nden)
        if rng.random() < 0.3:
            poles[0] = 0.0  # an integrating plant
        den = np.real(np.poly(poles))
        k, tau = float(rng.uniform(0.2, 4.0)), float(rng.uniform(0.05, 1.0))
        kp, ki = float(rng.uniform(0.1, 3.0)), float(rng.uniform(0.05, 2.0))
        G = FractionalTF.from_terms([(k, 0)], [(c, nden - i) for i, c in enumerate(den)], delay_s=tau)
        pn, pd = control.pade(tau, 12)
        c = control.tf([kp, ki], [1, 0])
        p = control.poles(control.feedback(c * control.tf([k], den) * control.tf(pn, pd)))
        if np.min(np.abs(p.real)) < 1e-3 or np.any((p.real > 0) & (np.abs(p) * tau > 6)):
            continue
        v = closed_loop_stability(loop(pi(kp, ki), G))
        assert v.rhp_poles == int(np.sum(p.real > 0)), (k, den, tau, kp, ki, p)
        agreed += 1
        unstable += v.rhp_poles > 0
    assert agreed > 60 and 0.15 * agreed < unstable < 0.85 * agreed


def test_exact_count_equals_dense_grid_count():
    """The exact increment between gain crossovers against the adaptive-grid one (moderate K tau)."""
    rng = np.random.default_rng(3)
    for _ in range(60):
        tau = float(rng.uniform(0.05, 1.0))
        if rng.random() < 0.5:
            G = FractionalTF.from_terms([(float(rng.uniform(0.2, 6)), 0)],
                                        [(1, 1.5), (float(rng.uniform(0.2, 2)), 0.7), (1, 0)], delay_s=tau)
        else:
            G = FractionalTF.from_terms([(float(rng.uniform(0.2, 6)) * rng.choice([-1, 1]), 0)],
                                        [(1, 2), (float(rng.uniform(0.1, 3)), 1), (1, 0)], delay_s=tau)
        L = loop(fopi(float(rng.uniform(0.1, 3)), float(rng.uniform(0, 2)), float(rng.uniform(0.5, 1.5))), G)
        exact = st._delayed_arg_increment(L.num, L.den)[0]
        grid = st._delayed_arg_increment_grid(L.num, L.den)[0]
        assert exact == pytest.approx(grid, abs=1e-6)


def test_slow_decay_orders_do_not_overflow():
    """|L| ~ w^-0.01: the tail frequency is ~1e200 rad/s (w^3 overflowed a float before)."""
    L = loop(pi(1, 1), FractionalTF.parse("exp(-0.1 s)*(s^2.99+1)/(s^3+2 s+1)"))
    m = margins(L)
    lw = L.freqresp(np.array(m.phase_crossovers_rad_s))
    assert np.all(np.abs(lw.imag) <= 1e-9 * np.abs(lw)) and np.all(lw.real < 0)
    assert any("not listed" in n for n in m.notes)
    assert math.isfinite(m.gm_db) and math.isfinite(m.ms)


def test_small_gain_fo_loop_is_stable_and_margins_say_why_not_listed():
    """0.9 (s^2.999 + 1)/(s + 1)^3 e^{-0.1 s}: |N0/D0| <= 1 on the axis (shown in the case's docstring),
    so |L| <= 0.9 and the loop is stable by the small-gain theorem; |L| >= 0.01 up to ~1e1950 rad/s."""
    G = FractionalTF.parse("0.9*exp(-0.1 s)*(s^2.999+1)/((s+1)^3)")
    v = closed_loop_stability(G)
    assert v.stable and v.rhp_poles == 0
    with pytest.raises(AnalysisError, match="decays too slowly"):
        margins(G)


def test_several_delays_beyond_the_grid_cap_is_an_error_not_a_guess():
    two = FractionalTF(QuasiPolynomial.from_terms([(1e5, 0, 1.0), (1e5, 0, 2.0)]),
                       QuasiPolynomial.from_terms([(1, 1), (1, 0)]))
    with pytest.raises(AnalysisError, match="grid points"):
        closed_loop_stability(two)


def third_order_crossing(t_s: float, tau_s: float, k: int) -> float:
    """w > 0 with ``3 atan(T w) + tau w = k pi``: where ``e^{-s tau}/(T s + 1)^3`` is real, ``(-1)^k`` signed."""
    f = lambda w: 3 * math.atan(t_s * w) + tau_s * w - k * math.pi
    return brentq(f, 0.0, k * math.pi / tau_s + 1.0, xtol=1e-15, rtol=8.9e-16)


@settings(max_examples=60, deadline=None)
@given(k_gain=st_.floats(1.0, 100.0), t_s=st_.floats(0.1, 2.0), tau_s=st_.floats(0.2, 3.0),
       m=st_.integers(0, 2), log_gap=st_.floats(-7.0, -2.0), below=st_.booleans())
def test_a_phase_crossover_beside_an_axis_zero_is_listed(k_gain, t_s, tau_s, m, log_gap, below):
    """``L = K (s^2 + w0^2) e^{-s tau}/(T s + 1)^3``: the factor is the real ``w0^2 - w^2`` on the axis, so L
    is real where ``e^{-s tau}/(T s + 1)^3`` is (closed form, brentq) and the zero at w0 only scales it. With
    w0 a relative 1e-7 .. 1e-2 above the crossing w_c (k = 2 m + 1, factor > 0) w_c is a phase crossover with
    ``|L| = K (w0^2 - w_c^2)/(1 + T^2 w_c^2)^1.5`` (listed when below the stated listing end); with w0 as far
    below (factor < 0, L > 0 there) it is none. The zero's sign flip of Im L shared a grid cell with the crossing and the two
    cancelled: the crossing was missed (the long profile's 1.7394 rad/s beside a zero at 1.75)."""
    tau_s = round(tau_s, 12)  # as a Term stores it (orders and delays to 12 decimals)
    w_c = third_order_crossing(t_s, tau_s, 2 * m + 1)
    gap = 10.0 ** log_gap
    w0 = w_c * (1 - gap if below else 1 + gap)
    num = QuasiPolynomial.from_terms([(k_gain, 2), (k_gain * w0**2, 0)])
    den = QuasiPolynomial.from_terms([(t_s**3, 3), (3 * t_s**2, 2), (3 * t_s, 1), (1.0, 0)])
    L = FractionalTF(num.shift(delay_s=tau_s), den)
    m_ = margins(L, sensitivity=False)
    wpc = np.array(m_.phase_crossovers_rad_s)
    near = wpc[np.abs(wpc - w_c) <= 2 * gap * w_c]
    assume(w_c < 0.99 * delay_tail_stop(m_.notes))
    if below:
        assert near.size == 0, (w_c, w0, m_.phase_crossovers_rad_s)
        return
    assert near.size == 1 and near[0] == pytest.approx(w_c, rel=1e-12, abs=0), (w_c, w0, m_.phase_crossovers_rad_s)
    mag = k_gain * (w0**2 - w_c**2) / (1 + (t_s * w_c) ** 2) ** 1.5
    gm = m_.gm_abs_all[int(np.argmin(np.abs(wpc - w_c)))]
    assert gm == pytest.approx(1.0 / mag, rel=1e-6)


@pytest.mark.parametrize("kp, ki", [(float(k), 7.125) for k in np.linspace(0.0500, 0.0510, 11)]
                         + [(float(k), 5.0) for k in np.linspace(0.0350, 0.0360, 11)] + [(0.04, 10.0), (0.07, 7.125)])
def test_a_crossing_just_past_a_listing_round_is_listed(kp, ki):
    """e^{-0.01 s}/(s + 3.375) under kp + ki/s: the first phase crossing (~33 rad/s) has |L| < 0.01, so the
    listing's first round (|L| >= 0.01) ends just below it and the second round started at its first log-grid
    point past that end: a crossing in between was in neither round (the long profile's kp = 0.0508: 33.46
    rad/s missed, 33.12 .. 33.95; a scan of kp in [0.03, 0.08] x ki in {5, 7.125, 10} missed it on 11 of 1503
    loops, in the two kp bands here). Every crossing of a dense bracketing grid below the stated listing end is
    listed (tests.properties._reference: 10 points per delay period and 200 per decade)."""
    L = loop(pi(kp, ki), FractionalTF.from_terms([(1.0, 0)], [(1.0, 1), (3.375, 0)], delay_s=0.01))
    m = margins(L, sensitivity=False)
    w = ref.grid(L)
    _, wpc = ref.crossings(L, w)
    wpc = wpc[wpc <= delay_tail_stop(m.notes)]
    listed = np.array(m.phase_crossovers_rad_s)
    missed = [x for x in wpc if not np.any(np.abs(listed - x) <= 1e-7 * x)]
    assert not missed, (missed, listed[:4], m.notes)
