"""The search's ISE on the cached plant grid (:mod:`autotune.analysis.search_ise`) against the certificate's.

Two independent quadratures of the same Parseval integral: the search's 12-point Gauss-Legendre on whole decades
of a per-plant grid (G(jw) cached, the controller applied to it), against the certificate's adaptive 20-point
rule on the loop's quasi-polynomials (scipy's quad where that does not converge). Over random loops of every
kind (rational with and without dead time, high degree, FO commensurate and not, open-loop unstable, integrating)
and the three inputs, on stable loops: equal to TOL (1e-7: the tails' own tolerance, see there) relative, both
infinite together. A tail that the power
law does not describe, a split decade, a fallback: any of them wrong shows here.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from autotune.analysis import search_ise as si
from autotune.analysis.metrics import ise_parseval
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AutotuneError
from autotune.io.problem_file import load_problem
from autotune.models.controllers import FOPID, loop
from autotune.models.fractional_tf import FractionalTF
from tests.strategies import LoopCase, loop_cases


#: the two start their power-law tails from different bands (the search: the plant's, the controller's and Q's
#: breaks; the certificate: the error numerator's and Q's), and a tail is taken as a power law once its slope is
#: constant to 1e-7 (power_tails.tail_slope): a slow FO tail whose slope still drifts there (1/(s^1.5 + 2 s^0.0625
#: + 1) under 1 + 1/s^0.53125, load: slope 0.0625 - 5e-9 at x = -38, the tail 47 % of the ISE) puts the two
#: 9e-9 apart (mpmath: the certificate's is the closer, 2e-11). Elsewhere they agree to ~1e-15.
TOL = 1e-7

TINY_GAIN = LoopCase("high_degree", num=((0.1, 0.0),), den=(
    (1.0, 10.0), (80.0, 9.0), (2840.0, 8.0), (58820.0, 7.0), (785659.0, 6.0), (7057540.0, 5.0), (43088500.0, 4.0),
    (176180000.0, 3.0), (460850000.0, 2.0), (695400000.0, 1.0), (459000000.0, 0.0)), delay_s=0.0, kp=0.0625,
    ki=0.0625, lam=1.0)


@settings(max_examples=150, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(loop_cases(), st.sampled_from(["setpoint", "load", "output"]))
@example(TINY_GAIN, "setpoint")   # the error spectrum turns at |C G| = 1, ~1.4e-11 rad/s: Q's break, not G's
@example(LoopCase("fo_noncommensurate", num=((1.0, 0.0),), den=((1.0, 1.5), (2.0, 0.0625), (1.0, 0.0)), delay_s=0.0,
                  kp=1.0, ki=1.0, lam=0.53125), "load")   # CI (hypothesis 6.177.3): the tail from the decade edge
def test_search_ise_equals_the_certificates(case, which):
    g, c = case.plant, case.controller
    try:
        assume(closed_loop_stability(case.loop).stable)
        ref = ise_parseval(g, c, which)
    except AutotuneError:
        assume(False)
    got = si.search_ise(g, c, which)
    if math.isinf(ref):
        assert math.isinf(got), (got, ref)
    else:
        assert abs(got - ref) <= TOL * abs(ref), (got, ref, (got - ref) / ref)


def test_a_break_of_the_characteristic_function_below_every_break_of_plant_and_controller():
    """0.1/D(s) (degree 10, D(0) = 4.59e8) under 0.0625 + 0.0625/s: the tails start beyond Q's break at ~1.4e-11
    rad/s (fitted above it, the slope -1 there made the ISE infinite; the certificate's is 3.672e10)."""
    g, c = TINY_GAIN.plant, TINY_GAIN.controller
    ref = ise_parseval(g, c, "setpoint")
    assert 3.6e10 < ref < 3.8e10
    assert si.search_ise(g, c, "setpoint") == pytest.approx(ref, rel=1e-9)


def test_seed_problem_values():
    """The seed's FO-PI optimum and the paper's PI (values of the certificate, ``ise_parseval``)."""
    p = load_problem("problems/dc_motor_table1.toml")
    for c in (FOPID(3.06246, 6.57071, 0.799715), FOPID(1.431, 0.72, 1.0), FOPID(20.0, 50.0, 0.5)):
        for which in ("setpoint", "load"):
            ref = ise_parseval(p.plant, c, which)
            assert si.search_ise(p.plant, c, which) == pytest.approx(ref, rel=1e-10)


def test_outside_the_grid_it_takes_the_quasi_polynomial_path():
    """A plant gain of 1e160 (|G| above the cached range) under a 1e-160 controller: the value is
    ise_parseval's fast path's, exactly (and the certificate's to 1e-9); derivative action takes it too."""
    g = FractionalTF.from_terms([(1e160, 0)], [(1.0, 1), (1.0, 0)])
    c = FOPID(1e-160, 1e-160, 1.0)
    got = si.search_ise(g, c, "setpoint")
    assert got == ise_parseval(g, c, "setpoint", fast=True)
    assert got == pytest.approx(ise_parseval(g, c, "setpoint"), rel=1e-9)
    d = FOPID(1.0, 1.0, 1.0, kd=0.1)
    g1 = FractionalTF.from_terms([(1.0, 0)], [(1.0, 2), (1.0, 1), (1.0, 0)])
    assert si.search_ise(g1, d, "setpoint") == ise_parseval(g1, d, "setpoint", fast=True)


@pytest.mark.parametrize("gain", [10.0, 31.622776601683793, 100.0, 300.0])
def test_a_closed_loop_resonance_near_the_axis_is_integrated(gain):
    """-K (s^2 + 1) / (s (s + 1)) under 5 + 6/s: the plant's zeros at +-j leave closed-loop poles just left of them
    (-0.00025 +- 1.0029j at K = 31.6, the ISE property's case), a resonance narrower than ten halvings of a decade.
    Split at most ten times, the search's ISE was off by 1e-5 (K = 31.6) to 38 % (K = 300), the certificate's fast
    quadrature by up to 3.5 %; under the panel budget both equal the certificate's to 1e-9."""
    g = FractionalTF.parse(f"-{gain} (s^2 + 1)/(s^2 + s)")
    c = FOPID(5.0, 6.0, 1.0)
    assert closed_loop_stability(loop(c, g)).stable
    ref = ise_parseval(g, c, "setpoint")
    assert si.search_ise(g, c, "setpoint") == pytest.approx(ref, rel=1e-9)
    assert ise_parseval(g, c, "setpoint", fast=True) == pytest.approx(ref, rel=1e-9)
