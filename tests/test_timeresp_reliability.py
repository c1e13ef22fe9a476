"""Reliability of the time responses (issue 7, classes 4, 5 and the step-count caps).

Class 4: the reference response of fractional-order loops with dead time against the closed form
of ``C(s) k e^{-s tau} / s^a`` in unity feedback, at samples right next to every kink, and its
``error_estimate`` must bound the true error.

The closed form: ``1/(1 + L) = sum_j (-L)^j`` with ``L = (Kp + Ki s^-lam) k e^{-s tau} s^-a``, and
``L^j / s`` has the inverse ``sum_i binom(j, i) Kp^(j-i) Ki^i k^j x^p / Gamma(p + 1)``,
``x = t - j tau``, ``p = j a + i lam``: a finite sum on [0, T] (no Mittag-Leffler function),
summed in 50-digit arithmetic (mpmath).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st_

mp = pytest.importorskip("mpmath")

from autotune.analysis.timeresp import reference_response  # noqa: E402
from autotune.models import FOPID, FractionalTF  # noqa: E402


def _power_sum(terms, tt, tau, dt, shift0):
    """sum over (j, sign, coef, p) of sign coef x^p / Gamma(p+1), x = t - (j + shift0) tau (0 for x < 0);
    a sample within 1e-9 dt of a kink is on it (the right limit), as the grid intends."""
    out = []
    for t in tt:
        acc = mp.mpf(0)
        for j, sign, coef, p in terms:
            x = mp.mpf(t) - (j + shift0) * mp.mpf(tau)
            if abs(x) <= 1e-9 * dt:
                x = mp.mpf(0)
            if x < 0:
                continue
            acc += sign * coef * (x**p if p else 1) / mp.gamma(p + 1)
        out.append(float(acc))
    return np.array(out)


def closed_form(which, signal, a, tau, k, kp, ki, lam, tt, dt):
    """y or u of the setpoint step, or y of the load step, by the finite power sums."""
    mp.mp.dps = 50
    j_max = int(max(tt) / tau) + 1
    kp, ki, k = mp.mpf(kp), mp.mpf(ki), mp.mpf(k)
    terms = []
    if which == "setpoint" and signal == "y":      # y = sum_{j>=1} (-1)^(j+1) L^j / s
        for j in range(1, j_max + 1):
            for i in range(j + 1):
                terms.append((j, (-1) ** (j + 1), mp.binomial(j, i) * kp ** (j - i) * ki**i * k**j, j * a + i * lam))
        return _power_sum(terms, tt, tau, dt, 0)
    if which == "setpoint" and signal == "u":      # u = sum_{j>=0} (-1)^j C L^j / s
        for j in range(0, j_max + 1):
            for i in range(j + 2):
                terms.append((j, (-1) ** j, mp.binomial(j + 1, i) * kp ** (j + 1 - i) * ki**i * k**j, j * a + i * lam))
        return _power_sum(terms, tt, tau, dt, 0)
    if which == "load" and signal == "y":          # y = sum_{j>=0} (-1)^j G L^j / s, delay (j+1) tau
        for j in range(0, j_max + 1):
            for i in range(j + 1):
                terms.append((j, (-1) ** j, mp.binomial(j, i) * kp ** (j - i) * ki**i * k ** (j + 1),
                              (j + 1) * a + i * lam))
        return _power_sum(terms, tt, tau, dt, 1)
    raise ValueError(which)


def _samples_next_to_kinks(t, tau, horizon, dt):
    """Indices of the samples on and next to (1, 2, 3 steps either side of) every kink j tau, plus a sparse grid."""
    idx = [np.arange(0, t.size, max(t.size // 60, 1))]
    for j in range(1, int(horizon / tau) + 2):
        c = int(round(j * tau / dt))
        idx.append(np.arange(c - 3, c + 4))
    idx = np.unique(np.concatenate(idx))
    return idx[(idx >= 0) & (idx < t.size)]


# (a, tau, k, kp, ki, lam, horizon): plants k e^{-s tau}/s^a, P and FO-PI control, stable loops
LOOPS = [
    (0.5, 1.0, 1.0, 0.5, 0.0, 1.0, 6.0),
    (0.5, 1.0, 1.0, 0.5, 0.2, 0.8, 6.0),
    (0.5, 1.0, 1.0, 0.5, 0.2, 0.8, 12.0),
    (0.3, 0.7, 1.0, 0.5, 0.3, 0.9, 8.0),
    (1.5, 0.5, 1.0, 0.3, 0.0, 1.0, 5.0),
    (1.2, 0.4, 2.0, 0.2, 0.1, 0.6, 7.0),
    (0.8, 0.3137, 0.7, 0.6, 0.25, 1.0, 4.0),   # the dead time is not a multiple of dt
    (0.5, 2.0, 1.5, 0.3, 0.1, 0.5, 30.0),      # a long horizon (the rest by de Hoog)
]


@pytest.mark.parametrize("loop", LOOPS, ids=[f"a{x[0]}-tau{x[1]}-T{x[6]}-ki{x[4]}" for x in LOOPS])
@pytest.mark.parametrize("which,signal", [("setpoint", "y"), ("setpoint", "u"), ("load", "y")])
def test_fo_dead_time_reference_against_closed_form(loop, which, signal):
    a, tau, k, kp, ki, lam, horizon = loop
    dt = 1e-3
    g = FractionalTF.from_terms([(k, 0)], [(1.0, a)], delay_s=tau)
    r = reference_response(g, FOPID(kp, ki, lam), which, horizon, dt, signals=(signal,))
    idx = _samples_next_to_kinks(r.t_s, tau, horizon, dt)
    exact = closed_form(which, signal, a, tau, k, kp, ki, lam, r.t_s[idx], dt)
    err = float(np.max(np.abs(getattr(r, signal)[idx] - exact)))
    assert err <= r.error_estimate, (err, r.error_estimate)
    # was up to 1e-3 next to the kinks (a = 0.3) with an estimate of 5e-7; now ~1e-11, up to 5e-8 where
    # the integral action makes the method-of-steps terms grow polynomially (long horizons)
    assert err < 1e-7, (err, r.error_estimate)
    assert r.error_estimate < 5e-7, r.error_estimate   # and the bound is not vacuous


def test_fo_dead_time_estimate_does_not_depend_on_the_horizon():
    """The same loop over 6 s and over 12 s: the same samples agree, and each estimate bounds its error."""
    g = FractionalTF.from_terms([(1.0, 0)], [(1.0, 0.5)], delay_s=1.0)
    c = FOPID(0.5, 0.2, 0.8)
    short = reference_response(g, c, "setpoint", 6.0, 1e-3, signals=("y",))
    long = reference_response(g, c, "setpoint", 12.0, 1e-3, signals=("y",))
    diff = float(np.max(np.abs(short.y - long.y[: short.y.size])))
    assert diff <= short.error_estimate + long.error_estimate, (diff, short.error_estimate, long.error_estimate)
    assert math.isfinite(short.error_estimate) and short.error_estimate < 1e-8


# ----- class 5: the step against the loop's fastest closed-loop mode; unstable loops --------------------

def _dense_step(num, den, horizon, n=400_001):
    """python-control's exact (matrix-exponential, first-order hold) step response on a dense grid."""
    import control

    t = np.linspace(0.0, horizon, n)
    return t, control.forced_response(control.tf(num, den), t, np.ones_like(t)).outputs


@pytest.mark.parametrize("K", [30.0, 300.0, 3000.0])
def test_fast_loop_metrics_match_python_control(K):
    """C = K (1 + 1/s) on 1/((s+1)(0.1 s+1)): overshoot and IAE from loop_metrics (which refines the step
    where the loop needs it) against python-control on a dense grid. On the fixed 1 ms grid K = 3000 gave a
    false overshoot and IAE wrong by a factor ~2."""
    from autotune.analysis.metrics import loop_metrics
    from autotune.models import pi

    g = FractionalTF.parse("1/((s+1)(0.1 s+1))")
    m = loop_metrics(g, pi(K, K), horizon_s=1.0).setpoint
    # T = K (s+1) / (0.1 s^3 + 1.1 s^2 + (1 + K) s + K)
    t, y = _dense_step([K, K], [0.1, 1.1, 1.0 + K, K], 1.0)
    overshoot = 100.0 * max(0.0, float(y.max()) - 1.0)
    iae = float(np.sum(0.5 * (np.abs(1 - y[1:]) + np.abs(1 - y[:-1]))) * (t[1] - t[0]))
    assert m.overshoot_pct == pytest.approx(overshoot, abs=0.05), (m.overshoot_pct, overshoot)
    assert m.iae == pytest.approx(iae, rel=2e-3), (m.iae, iae)


def test_simulate_refuses_a_step_the_loop_does_not_resolve():
    from autotune.analysis.metrics import response_metrics
    from autotune.analysis.simulate import simulate
    from autotune.analysis.timeresp import reference_response
    from autotune.errors import AnalysisError, ModelError
    from autotune.models import pi

    g = FractionalTF.parse("1/(s+1)")
    with pytest.raises(ModelError, match=r"dt_s = 0\.001 s \(--dt\) is too coarse.*use dt_s <= 1e-05"):
        simulate(g, pi(1e4, 1e4), "setpoint", 1.0, 1e-3)
    # the reference samples are exact on any grid, but metrics from a grid that misses the transient are not
    with pytest.raises(AnalysisError, match="does not resolve the loop's fastest closed-loop mode"):
        response_metrics(reference_response(g, pi(1e4, 1e4), "setpoint", 1.0, 1e-3))
    ok = simulate(g, pi(1e4, 1e4), "setpoint", 1e-2, 1e-5)   # y = 1 - e^{-K t}
    assert np.max(np.abs(ok.y - (1 - np.exp(-1e4 * ok.t_s)))) < 5e-4


@pytest.mark.parametrize("text,kp,ki,horizon", [
    ("1/((s+1)^3)", 30.0, 0.0, 60.0),     # poles 0.45 +- 2.7j: grows by 1e11
    ("1/(s-1)", 0.5, 0.2, 18.0),          # open-loop unstable too (kernels grow like e^t, the loop e^{t/4})
])
def test_unstable_loops_match_python_control(text, kp, ki, horizon):
    """An unstable loop's response is reported as it is: finite, growing, said so in the notes, and right
    (relative to its envelope) at every sample, the early ones included (they were swamped before)."""
    import control

    from autotune.analysis.simulate import simulate
    from autotune.analysis.timeresp import GROWTH_NOTE
    from autotune.models import pi

    g = FractionalTF.parse(text)
    r = simulate(g, pi(kp, ki), "setpoint", horizon, 1e-3, "stepping")
    n0, d0, _ = g.split_delay()
    num = [c.coef for c in sorted(n0.terms, key=lambda x: -x.order)]
    den = np.zeros(int(d0.degree) + 1)
    for term in d0.terms:
        den[int(d0.degree - term.order)] += term.coef
    sys = control.feedback(control.tf([kp, ki], [1, 0]) * control.tf(num, list(den)))
    exact = control.forced_response(sys, r.t_s, np.ones_like(r.t_s)).outputs
    envelope = np.maximum.accumulate(np.abs(exact))
    # second order: the phase of a growing mode drifts by ~(h |p|)^2 |p| t / 12, 1e-4 over 60 s here
    assert np.max(np.abs(r.y - exact) / np.maximum(envelope, 1.0)) < 2e-4
    assert abs(r.y[1] - exact[1]) < 1e-9
    assert any(note.startswith(GROWTH_NOTE) for note in r.notes), r.notes


def test_unstable_loop_overflow_is_cut_and_said():
    from autotune.analysis.simulate import simulate
    from autotune.models import pi

    g = FractionalTF.parse("exp(-1 s)/(s+1)")
    r = simulate(g, pi(10.0, 5.0), "setpoint", 800.0, 2e-3)
    assert r.t_s[-1] < 800.0 and np.all(np.isfinite(r.y)) and np.max(np.abs(r.y)) > 1e290
    # nothing before the dead time but the FFT products' rounding: ~eps log2(N) of the weighted solution (which
    # ends at ~4 of the inputs with sigma within 2/T of the loop's rate), 2.8e-15 here on 4e5 samples
    assert np.all(r.y[r.t_s <= 1.0] == pytest.approx(0.0, abs=1e-14))
    assert any("truncated" in note for note in r.notes), r.notes


def test_grid_ends_at_t_final():
    """A t_final that is not a multiple of dt: the grid is uniform and ends at t_final (the step reduced,
    said in the notes) in every method; it stopped at 0.9 s for dt = 0.3 before."""
    from autotune.analysis.simulate import simulate
    from autotune.models import pi

    g = FractionalTF.parse("1/(s+1)")
    for method in ("stepping", "reference"):
        r = simulate(g, pi(0.1, 0.05), "setpoint", 1.0, 0.3, method)
        assert r.t_s[-1] == 1.0 and np.allclose(np.diff(r.t_s), 0.25), (method, r.t_s)
        assert any("not a multiple" in n for n in r.notes), (method, r.notes)


def _cancelled_double_pole_plant(k, a, t):
    """``K (s + a)^2 / ((s + a)^2 (T s + 1))`` multiplied out (T = 0: no lag): the double pole at -a cancels."""
    num = np.polymul([1.0, a], [1.0, a]) * k
    den = np.polymul(np.polymul([1.0, a], [1.0, a]), [t, 1.0] if t else [1.0])
    terms = lambda c: [(float(v), len(c) - 1 - i) for i, v in enumerate(c) if v != 0]
    return FractionalTF.from_terms(terms(num), terms(den))


@pytest.mark.parametrize("k, a, t, kp, ki", [(3.6648470982752746, 4.0, 0.0, 0.05821497241430862, 1.5),
                                             (3.66, 4.0, 0.0, 0.2, 1.5), (1.5, 2.0, 0.0, 0.5, 1.0),
                                             (2.5, 3.0, 0.0, 0.1, 2.0), (3.66, 4.0, 0.01, 0.058, 1.5), (1.0, 1.0, 0.5, 0.8, 1.2),
                                             (2.0, 0.3, 2.0, 1.5, 0.4), (0.7, 7.5, 0.1, 2.0, 3.0)])
def test_a_double_pole_cancelled_in_the_plant_matches_the_reduced_loop(k, a, t, kp, ki):
    """Q keeps the cancelled factor (s + a)^2: np.roots splits it by ~1e-7, both halves polish to one point,
    and that point's simple-pole residue num/(s Q') (Q' ~ 0) was subtracted as a mode: the reference was off
    by 6.6e-5 (the long profile's 3.665 (s + 4)^2/(s + 4)^2) and its estimate under the true error. The
    response is the reduced loop K/(T s + 1) under the PI's (python-control, an independent route)."""
    control = pytest.importorskip("control")
    g = _cancelled_double_pole_plant(k, a, t)
    r = reference_response(g, FOPID(kp, ki, 1.0), "setpoint", 5.0, 1e-2, signals=("y",))
    red = control.feedback(control.tf([kp, ki], [1.0, 0.0]) * control.tf([k], [t, 1.0] if t else [1.0]))
    y = control.forced_response(red, r.t_s, np.ones_like(r.t_s)).outputs
    err = float(np.max(np.abs(r.y - y)))
    assert err <= 1e-9, (err, r.error_estimate, r.notes)
    assert r.error_estimate is None or max(r.error_estimate, 1e-10) >= err


@settings(max_examples=40, deadline=None)
@given(k=st_.floats(0.5, 5.0), a=st_.floats(0.5, 8.0), kp=st_.floats(0.01, 2.0), ki=st_.floats(0.1, 3.0))
def test_cancelled_double_poles_match_the_reduced_loop_on_random_loops(k, a, kp, ki):
    """The class of the case above: K (s + a)^2/(s + a)^2 under random PI gains."""
    test_a_double_pole_cancelled_in_the_plant_matches_the_reduced_loop(k, a, 0.0, kp, ki)
