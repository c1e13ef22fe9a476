"""Stated gradients of the search's metrics against differences of the search's own values (independent routes).

Each metric's gradient (autotune.analysis.design_gradient, search_peak.peak_gradient, sbl_distance) is checked
against central differences of the value the search evaluates, on random stable loops; the far phase crossover's
gain margin also against 60-digit arithmetic (mpmath), where the complex quotient's phase slope is all rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from autotune.analysis.design_gradient import PARAMS, ise_gradient, log_slope, margin_gradients
from autotune.analysis.margins import margins
from autotune.analysis.sbl import Tester, boundary_curves
from autotune.analysis.sbl_distance import boundary_distance, boundary_distance_gradient
from autotune.analysis.search_ise import search_ise
from autotune.analysis.search_peak import peak_gradient, search_peak_u
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AutotuneError
from autotune.models import table1_plant
from autotune.models.controllers import FOPID, loop
from autotune.models.fractional_tf import FractionalTF
from tests.strategies import loop_cases

DELAY_FREE = ("rational", "high_degree", "fo_commensurate", "fo_noncommensurate")


def _moved(c: FOPID, name: str, h: float) -> FOPID:
    v = {"kp": c.kp, "ki": c.ki, "lam": c.lam}
    v[name] += h
    return FOPID(v["kp"], v["ki"], v["lam"])


def _central(fun, c: FOPID, rel: float = 1e-6) -> np.ndarray:
    out = []
    for name in PARAMS:
        h = rel * max(abs(getattr(c, name)), 1e-2)
        out.append((fun(_moved(c, name, h)) - fun(_moved(c, name, -h))) / (2 * h))
    return np.array(out)


def _stable(case) -> None:
    try:
        assume(closed_loop_stability(case.loop).stable)
    except AutotuneError:
        assume(False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(loop_cases(kinds=DELAY_FREE), st.sampled_from(["setpoint", "load"]))
def test_ise_gradient_is_the_search_values_slope(case, which):
    """To 1e-6 of the gradient (measured ~4e-9): fails without the tails' slope term (5e-5 on 5.4 + 19/s^0.6)."""
    _stable(case)
    g, c = case.plant, case.controller
    assume(c.lam > 0.05)
    try:
        grad = ise_gradient(g, c, which, PARAMS)
        ref = _central(lambda x: search_ise(g, x, which), c)
    except AutotuneError:
        assume(False)
    assume(grad is not None and np.all(np.isfinite(ref)))
    assert np.max(np.abs(grad - ref)) <= 1e-6 * np.max(np.abs(ref)) + 1e-12 * abs(search_ise(g, c, which)), (grad, ref)


def _gm_both_ways(x: FOPID, g) -> float:
    m = margins(loop(x, g), sensitivity=True)
    return min(m.gm_increase_db, -m.gm_decrease_db)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(loop_cases(kinds=DELAY_FREE + ("rational_delay",)))
def test_margin_gradients_are_the_margins_slopes(case):
    """PM, GM both ways and Ms to 1e-5 of each gradient (measured ~5e-7) where the central differences are smooth
    (two step sizes agree)."""
    _stable(case)
    g, c = case.plant, case.controller
    try:
        m = margins(loop(c, g), sensitivity=True)
        grads = margin_gradients(g, c, m, PARAMS)
    except AutotuneError:
        assume(False)
    checked = 0
    for name, value in (("pm_deg", lambda x: margins(loop(x, g)).pm_deg), ("gm_db", lambda x: _gm_both_ways(x, g)),
                        ("ms", lambda x: margins(loop(x, g), sensitivity=True).ms)):
        if name not in grads or not math.isfinite(value(c)):
            continue
        try:
            ref, coarse = _central(value, c), _central(value, c, rel=1e-5)
        except AutotuneError:
            continue
        if not (np.all(np.isfinite(ref)) and np.allclose(ref, coarse, rtol=1e-4, atol=1e-9)):
            continue   # a crossing appears or swaps within the step: no slope to compare
        floor = 1e-7 * max(1.0, abs(value(c)))   # the differences' own rounding: the value's ~1e-15 over h ~ 1e-8
        assert np.max(np.abs(grads[name] - ref)) <= 1e-5 * np.max(np.abs(ref)) + floor, (name, grads[name], ref)
        checked += 1
    assume(checked)


def test_a_far_phase_crossovers_gain_margin_slope_against_60_digits():
    """5.40265 + 2.75938/s^0.936443 on the seed's motor: the phase crossover sits at 6.25e53 rad/s (2077 dB). The
    slope of GM in (Kp, Ki, lam) from 60-digit arithmetic (mpmath: the crossing by findroot, central differences at
    1e-12) is (48.98, -99.05, 33813.8) dB; from the complex quotient L'/L the phase slope was all rounding and the
    gradient (-5.0, 6.7, -2295) dB."""
    import mpmath as mp   # (a test dependency)
    mp.mp.dps = 60
    g = table1_plant()
    num = [(mp.mpf(t.coef), mp.mpf(t.order)) for t in g.num.terms]
    den = [(mp.mpf(t.coef), mp.mpf(t.order)) for t in g.den.terms]
    kp, ki, lam = mp.mpf("5.40265"), mp.mpf("2.75938"), mp.mpf("0.936443")

    def gm(kp, ki, lam, w0):
        def im_l(lw):
            s = mp.mpc(0, mp.e ** lw)
            return mp.im((kp + ki * s ** (-lam)) * sum(a * s ** b for a, b in num) / sum(a * s ** b for a, b in den))
        lw = mp.findroot(im_l, mp.log(w0))
        s = mp.mpc(0, mp.e ** lw)
        return -20 * mp.log10(abs((kp + ki * s ** (-lam)) * sum(a * s ** b for a, b in num)
                                  / sum(a * s ** b for a, b in den)))

    c = FOPID(5.40265, 2.75938, 0.936443)
    m = margins(loop(c, g))
    assert m.phase_crossovers_rad_s[0] > 1e53 and m.gm_increase_db > 2000
    h, w0 = mp.mpf("1e-12"), m.phase_crossovers_rad_s[0]
    ref = []
    for name in ("kp", "ki", "lam"):
        up, down = {"kp": kp, "ki": ki, "lam": lam}, {"kp": kp, "ki": ki, "lam": lam}
        up[name] += h
        down[name] -= h
        ref.append(float((gm(**up, w0=w0) - gm(**down, w0=w0)) / (2 * h)))
    got = margin_gradients(g, c, m, PARAMS)["gm_db"]
    assert np.allclose(got, ref, rtol=1e-4), (got, ref)


def test_log_slope_is_the_quotient_where_that_is_exact():
    """Away from cancellation the pairs' formula is the quotient P'/P of the sums (delays included)."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        terms = [(rng.uniform(-3, 3), a, rng.choice([0.0, rng.uniform(0, 2)])) for a in rng.uniform(0, 3, 4)]
        w = 10 ** rng.uniform(-1, 1)
        p = sum(c * (1j * w) ** a * np.exp(-1j * w * t) for c, a, t in terms)
        dp = sum(c * (a / w - 1j * t) * (1j * w) ** a * np.exp(-1j * w * t) for c, a, t in terms)
        assert abs(log_slope(terms, w) - dp / p) <= 1e-9 * abs(dp / p)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(loop_cases(kinds=("rational", "fo_commensurate", "fo_noncommensurate")), st.sampled_from(["setpoint", "load"]))
def test_peak_gradient_is_the_search_values_forward_difference(case, which):
    """The same forward differences as of search_peak_u over the whole proved window, to 1e-6 (measured 6e-8)."""
    _stable(case)
    g, c = case.plant, case.controller
    steps = [1e-5 * max(abs(getattr(c, n)), 1e-3) for n in PARAMS]
    moved = [(_moved(c, n, h), h) for n, h in zip(PARAMS, steps)]
    try:
        base = search_peak_u(g, c, which, 20.0, 5e-3)
        ref = np.array([(search_peak_u(g, x, which, 20.0, 5e-3) - base) / h for x, h in moved])
        got = peak_gradient(g, c, which, 20.0, 5e-3, moved)
    except AutotuneError:
        assume(False)
    assume(got is not None and np.all(np.isfinite(ref)))
    assert np.max(np.abs(got - ref)) <= 1e-6 * np.max(np.abs(ref)) + 1e-9, (got, ref)


@pytest.mark.parametrize("text", ["table1", "1/((s+1)^3)", "1/(0.8 s^2.2 + 0.5 s^0.9 + 1)", "exp(-s)/(1+0.1 s)"])
@pytest.mark.parametrize("lam", [0.6, 1.0, 1.3])
def test_boundary_distance_gradient_is_its_slope(text, lam):
    """d(distance)/d(Kp, Ki, lam) from the nearest point against central differences (new curves for lam), 1e-5."""
    g = table1_plant() if text == "table1" else FractionalTF.parse(text)
    rng = np.random.default_rng(7)
    h = 1e-6
    curves, up, down = (boundary_curves(g, x, per_decade=40) for x in (lam, lam + h, lam - h))
    checked = 0
    for _ in range(25):
        kp, ki = rng.uniform(-3, 15), rng.uniform(-3, 15)
        got = boundary_distance_gradient(curves, g, lam, Tester(), kp, ki)
        if got is None:
            continue
        d = lambda a, b, cs=curves, la=lam: boundary_distance(cs, g, la, Tester(), a, b)   # noqa: E731
        ref = np.array([(d(kp + h, ki) - d(kp - h, ki)) / (2 * h), (d(kp, ki + h) - d(kp, ki - h)) / (2 * h),
                        (d(kp, ki, up, lam + h) - d(kp, ki, down, lam - h)) / (2 * h)])
        coarse = (d(kp, ki, *(boundary_curves(g, lam + 1e-4, per_decade=40), lam + 1e-4))
                  - d(kp, ki, *(boundary_curves(g, lam - 1e-4, per_decade=40), lam - 1e-4))) / 2e-4
        if abs(coarse - ref[2]) > 1e-3 * max(1.0, abs(ref[2])):
            continue   # the nearest point jumps to another branch within the step
        assert np.max(np.abs(got - ref)) <= 1e-5 * max(1.0, np.max(np.abs(ref))), (kp, ki, got, ref)
        checked += 1
    assert checked >= 10
