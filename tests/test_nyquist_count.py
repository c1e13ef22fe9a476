"""The search's verdict through ``1 + L`` (autotune.analysis.nyquist_count) against the exact test it stands in for."""

import math

import numpy as np
import pytest
from hypothesis import given, settings

from autotune.analysis.nyquist_count import nyquist_verdict
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AnalysisError
from autotune.evaluation import evaluate
from autotune.io.problem_file import load_problem
from autotune.models import FOPID, FractionalTF, loop
from autotune.tune import with_family
from tests.strategies import LOOP_KINDS, loop_cases, random_integer_loop


def _exact(L):
    try:
        return closed_loop_stability(L)
    except AnalysisError:
        return None


@settings(max_examples=600)
@given(loop_cases(kinds=LOOP_KINDS, kp_range=(-5.0, 30.0), ki_range=(-3.0, 30.0)))
def test_where_the_route_gives_a_verdict_it_is_the_exact_tests(case):
    v = nyquist_verdict(case.loop)
    if v is None:
        return
    ref = _exact(case.loop)
    assert ref is not None, case   # the route decided a loop the exact test cannot
    assert (v.stable, v.rhp_poles, v.axis_poles) == (ref.stable, ref.rhp_poles, ref.axis_poles), (case, ref)


def test_the_route_decides_most_random_loops_and_agrees_with_the_exact_test():
    # integer-order loops of degree 1-5 with poles either side of the axis (a fifth with an integrator), under their
    # own gains: the count must agree everywhere the route answers, and it must answer nearly everywhere
    rng = np.random.default_rng(11)
    answered = unstable = 0
    for i in range(1500):
        L = random_integer_loop(rng)
        v = nyquist_verdict(L)
        if v is None:
            continue
        ref = _exact(L)
        assert ref is not None and (v.stable, v.rhp_poles) == (ref.stable, ref.rhp_poles), (i, L, v, ref)
        answered += 1
        unstable += not v.stable
    assert answered >= 1400 and 0.2 * answered < unstable < 0.9 * answered


def test_the_route_answers_on_the_seed_problems_designs_and_the_search_keeps_its_values():
    problem = load_problem("problems/dc_motor_table1.toml")
    rng = np.random.default_rng(3)
    for fam, (kp, ki, lam) in (("fopi", (3.0625, 6.5707, 0.7997)), ("pi", (2.6, 5.9, 1.0))):
        p = with_family(problem, fam)
        for _ in range(15):
            c = FOPID(kp=kp * math.exp(rng.normal(0, 0.7)), ki=ki * math.exp(rng.normal(0, 0.7)),
                      lam=lam if fam == "pi" else float(rng.uniform(0.4, 1.6)))
            L = loop(c, p.plant)
            v = nyquist_verdict(L)
            assert v is not None, c   # the saving is real on the problem the search runs most
            assert (v.stable, v.rhp_poles) == (closed_loop_stability(L).stable, closed_loop_stability(L).rhp_poles)
            s, e = evaluate(p, c, "search"), evaluate(p, c, "certify")
            assert s.stable == e.stable and s.rhp_poles == e.rhp_poles
            if s.stable:   # the margins told the verdict agree with those that ask for it
                assert s.margins.gm_db == pytest.approx(e.margins.gm_db, rel=1e-12)
                assert s.margins.pm_deg == pytest.approx(e.margins.pm_deg, rel=1e-12)


@pytest.mark.parametrize("plant,c,why", [
    ("exp(-0.5 s)/(s + 1)", FOPID(kp=1.0, ki=1.0, lam=1.0), "dead time"),
    ("1/(s^2 + 1)", FOPID(kp=0.5, ki=0.2, lam=1.0), "a pole on the axis"),
    ("(s^2 + 4)/((s + 1)^3)", FOPID(kp=1.0, ki=0.5, lam=0.8), "a zero on the axis"),
    ("s/(s + 1)", FOPID(kp=1.0, ki=1.0, lam=1.0), "C and G cancel s at the origin"),
])
def test_the_route_declines_what_it_does_not_settle(plant, c, why):
    assert nyquist_verdict(loop(c, FractionalTF.parse(plant))) is None, why


def test_a_closed_loop_pole_on_the_axis_is_left_to_the_exact_test():
    # k/(s + 1)^3 at its critical gain k = 8: Q = (s + 1)^3 + 8 has the roots +-j sqrt(3) (and -3)
    L = FractionalTF.parse("8/((s + 1)^3)")
    assert nyquist_verdict(L) is None
    ref = closed_loop_stability(L)
    assert ref.axis_poles and not ref.stable
    # just either side of it the route answers, and as the exact test does
    for k, stable in ((7.99, True), (8.01, False)):
        Lk = FractionalTF.parse(f"{k}/((s + 1)^3)")
        v = nyquist_verdict(Lk)
        assert v is not None and v.stable == stable == closed_loop_stability(Lk).stable


def test_an_unstable_plant_is_counted_with_its_own_poles():
    # (s - 1) in the plant's denominator: the count of 1 + L alone would call 2/(s - 1) unstable and miss that
    # the feedback moved the pole to s = -1; the plant's own increment puts it right
    for text, rhp in (("2/(s - 1)", 0), ("0.5/(s - 1)", 1), ("1/((s - 1)(s + 2))", 1), ("3/((s - 1)(s + 2))", 0)):
        L = FractionalTF.parse(text)
        v = nyquist_verdict(L)
        assert v is not None and v.rhp_poles == rhp == closed_loop_stability(L).rhp_poles, text
