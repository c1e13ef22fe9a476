"""Peaks on the kinks of the dead time: a parabola is never fitted across one.

With dead time tau in the loop, u and e have kinks (a derivative jumps) at the multiples of tau, and the
peak of |u| of a setpoint step often sits on the first: u(t) = Kp + Ki t^lam / Gamma(1 + lam) for
0 < t < tau (e = 1 until y moves), then y pulls u down at once. The parabola through the largest sample and
its neighbours is then not the signal: on 1/(s + 4) e^{-0.01 s} under 10.68 + 20/s^0.909 it put 11.0013
for the exact 10.99778 at 1 ms (found by the tune property: the certified design was judged infeasible).

- The class: ``k e^{-s tau}/(s + a)`` under a FO-PI whose u turns down at tau; the peak reported by the
  metrics of the reference response equals the closed form u(tau) to 1e-9 on grids through tau, and
  is within 1e-4 of it on grids that straddle it (never below a sample).
- Unit level: a piecewise smooth signal with its maximum on a kink (on a sample and between samples), and a
  smooth peak that is still refined.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.metrics import peak_abs, response_metrics, response_peak
from autotune.analysis.timeresp import reference_response
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF


def _u_at_tau(c: FOPID, tau: float) -> float:
    return c.kp + c.ki * tau**c.lam / math.gamma(1.0 + c.lam)


@st.composite
def kinked_loops(draw):
    """(plant, controller, tau): u of the setpoint step rises on (0, tau) and falls right after tau.

    Right after tau, y' = k Kp (the plant k/(s + a) driven by u(0+) = Kp), so u' drops from
    Ki tau^(lam - 1)/Gamma(lam) to that minus Kp k Kp: it falls when Kp^2 k > Ki tau^(lam - 1)/Gamma(lam),
    drawn with a factor of 2 to spare; Kp > a/k (u's final value) keeps the later u below u(tau)."""
    tau = draw(st.sampled_from([0.005, 0.01, 0.02, 0.05]))
    k = draw(st.floats(0.5, 2.0))
    a = draw(st.floats(1.0, 6.0))
    lam = draw(st.floats(0.6, 1.0))
    ki = draw(st.floats(1.0, 20.0))
    slope = ki * tau ** (lam - 1.0) / math.gamma(lam)
    kp_min = max(math.sqrt(2.0 * slope / k), 2.0 * a / k)
    kp = draw(st.floats(kp_min, 3.0 * kp_min))
    return FractionalTF.from_terms([(k, 0)], [(1.0, 1), (a, 0)], delay_s=tau), FOPID(kp, ki, lam), tau


@settings(max_examples=40)
@given(kinked_loops(), st.sampled_from([1, 2, 5]))
def test_peak_on_the_dead_time_kink_is_the_closed_form(case, steps_per_tau):
    g, c, tau = case
    dt = tau / steps_per_tau
    resp = reference_response(g, c, "setpoint", 0.5, dt, signals=("u", "y", "e"))
    exact = _u_at_tau(c, tau)
    i = int(np.argmax(np.abs(resp.u)))
    assert abs(resp.t_s[i] - tau) <= 1e-12, "the drawn loops peak at tau"
    assert abs(response_peak(resp, resp.u) - exact) <= 1e-9 * exact


@settings(max_examples=20)
@given(kinked_loops(), st.floats(0.1, 0.9))
def test_peak_on_a_kink_between_samples(case, frac):
    """tau between samples 10 and 11: each side's parabola extrapolated to the kink, the higher taken (right of
    tau, u carries Ki I^lam y ~ (t - tau)^(1 + lam); left, Ki t^lam well away from t = 0). Never below a
    sample, and within 1e-4 of u(tau) (the parabola across the kink at 1 ms was 3e-4 off on a sample)."""
    g, c, tau = case
    exact = _u_at_tau(c, tau)
    resp = reference_response(g, c, "setpoint", 0.05, tau / (10.0 + frac), signals=("u", "y", "e"))
    got = response_peak(resp, resp.u)
    assert float(np.max(np.abs(resp.u))) <= got
    assert abs(got - exact) <= 1e-4 * exact


def test_the_tune_propertys_case():
    """The case the tune property found (seed 1 of its CI profile): the parabola put 11.0013 on a 1 ms grid."""
    g = FractionalTF.from_terms([(1.0, 0)], [(1.0, 1), (4.0, 0)], delay_s=0.01)
    c = FOPID(10.682565439401108, 20.0, 0.9089790805887288)
    resp = reference_response(g, c, "setpoint", 20.0, 1e-3)
    exact = _u_at_tau(c, 0.01)
    assert abs(response_metrics(resp).u_peak - exact) <= 1e-9 * exact
    assert peak_abs(resp.u) > exact + 3e-3       # the kink-blind parabola


def test_unit_kink_on_a_sample_and_between():
    dt = 0.01
    t = np.arange(0, 1.0 + dt / 2, dt)
    tk = 0.3
    f = np.where(t <= tk, 1.0 + 2.0 * t, 1.0 + 2.0 * tk - 1.0 * (t - tk))
    assert peak_abs(f, dt, tk) == pytest.approx(1.6, abs=1e-12)
    assert peak_abs(f) > 1.6 + 4e-4                    # the parabola across it
    tk2 = 0.3037
    g = np.where(t <= tk2, 1.0 + 2.0 * t, 1.0 + 2.0 * tk2 - 1.0 * (t - tk2))
    assert peak_abs(g, dt, tk2) == pytest.approx(1.0 + 2.0 * tk2, abs=1e-12)   # straight sides: exact
    assert np.max(g) < 1.0 + 2.0 * tk2 - 1e-3


def test_unit_smooth_peak_away_from_kinks_is_refined():
    dt = 0.01
    t = np.arange(0, 1.0 + dt / 2, dt)
    x = 1.0 - (t - 0.5037) ** 2
    assert peak_abs(x, dt, 0.2) == pytest.approx(1.0, abs=1e-14)     # kinks at 0.2, 0.4, 0.6, ...: none next to it
    assert np.max(x) < 1.0 - 1e-6


def test_no_parabola_through_the_sample_at_t0():
    """t = 0 is a kink of every step response (u jumps to Kp e(0+); a FO-PI's Ki t^lam has an unbounded slope
    there): on 5.62/(s + 4) under 4.89 + 20/s^0.651 (the tune property's long run on c18f398) the parabola
    through the samples at 0, 1 and 2 ms put 5.00799 for the exact 4.99905 (at 1.347 ms, a 1 us grid); the
    right side's parabola is used instead, never above the exact peak here and never below a sample."""
    g = FractionalTF.from_terms([(5.623413251903491, 0)], [(1.0, 1), (4.0, 0)])
    c = FOPID(4.889548441494064, 19.996848883431767, 0.6511516902522048)
    resp = reference_response(g, c, "setpoint", 1.0, 1e-3)
    fine = reference_response(g, c, "setpoint", 0.005, 1e-6)
    exact = float(np.max(np.abs(fine.u)))
    got = response_metrics(resp).u_peak
    assert float(np.max(np.abs(resp.u))) <= got <= exact
    assert peak_abs(resp.u) == got                    # t = 0 is a kink with or without the step
    old = resp.u[1] - 0.125 * (resp.u[2] - resp.u[0]) ** 2 / (resp.u[0] - 2 * resp.u[1] + resp.u[2])
    assert old > exact + 8e-3                         # the parabola through t = 0


def test_unit_kink_on_a_neighbour_sample():
    """A smooth peak between samples 1 and 2 with a jump at sample 0: the right side's parabola, exact for a
    parabola; a kink on the sample after the largest: the left side's."""
    x = np.array([0.0] + [1.0 - 0.05 * (k - 1.4) ** 2 for k in range(1, 8)])
    assert peak_abs(x) == pytest.approx(1.0, abs=1e-12)
    y = np.array([1.0 - 0.05 * (k - 3.6) ** 2 for k in range(0, 5)] + [0.0, 0.0])   # a kink at sample 5 (t = 5 dt)
    assert peak_abs(y, 1.0, 5.0) == pytest.approx(1.0, abs=1e-12)
