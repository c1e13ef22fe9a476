"""Every exact routine returns within a bounded time and memory on every generated input.

``margins``, ``closed_loop_stability`` and ``stability_region`` run in a forked child under a
CPU-time and an address-space limit (``tests/test_bad_input.run_limited``; CPU time, so that a busy
machine cannot fail a bounded case, with a wall-clock backstop for a blocked child) on ordinary and hostile
loops: near-coincident orders (lam = 1 +- 1e-6..1e-12, plant orders a and a + 1e-9), high degree
(60-100), tiny and huge coefficients (scaled by 1e+-40..1e+-150). An answer or a typed autotune
error is fine; a hang, a memory blow-up or any other exception is a failure.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.margins import margins
from autotune.analysis.sbl import stability_region
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AutotuneError
from hypothesis import Phase, example

from tests.properties import n_examples, tally
from tests.strategies import LoopCase, loop_cases
from tests.test_bad_input import run_limited

TIMEOUT_S = 30.0
MEMORY_MB = 1500


@st.composite
def hostile_cases(draw):
    base = draw(loop_cases(kinds=("rational", "rational_delay", "fo_commensurate", "fo_noncommensurate",
                                  "unstable", "integrator")))
    how = draw(st.sampled_from(["near_integer_lam", "near_coincident_plant", "high_degree", "scaled"]))
    num, den, lam = base.num, base.den, base.lam
    if how == "near_integer_lam":
        lam = draw(st.sampled_from([1.0, 0.5, 1.5])) + draw(st.sampled_from([-1, 1])) * 10.0 ** -draw(st.integers(6, 12))
    elif how == "near_coincident_plant":
        top = max(a for _, a in den)
        den = den + ((draw(st.floats(0.1, 2.0)), top - 10.0 ** -draw(st.integers(6, 12))),)
    elif how == "high_degree":
        n = draw(st.integers(60, 100))
        tau = draw(st.floats(0.001, 0.1))
        c = np.polynomial.polynomial.polypow([1.0, tau], n)  # (tau s + 1)^n, lowest power first
        den = tuple((float(v), float(i)) for i, v in enumerate(c) if v != 0.0)
        num = ((draw(st.floats(0.2, 3.0)), 0.0),)
    else:
        kn, kd = 10.0 ** draw(st.integers(-150, 150)), 10.0 ** draw(st.integers(-150, 150))
        num = tuple((v * kn, a) for v, a in num)
        den = tuple((v * kd, a) for v, a in den)
    return how, LoopCase(base.kind, num, den, base.delay_s, base.kp, base.ki, lam)


def _run_all(case):
    def fn():
        for f in (lambda: margins(case.loop), lambda: closed_loop_stability(case.loop),
                  lambda: stability_region(case.plant, case.lam, (-case.kp, 3 * case.kp), (-case.ki, 3 * case.ki),
                                           resolution=40)):
            try:
                f()
            except AutotuneError:
                pass
    return fn


@settings(max_examples=n_examples(200))
@given(loop_cases())
def test_exact_routines_are_bounded_on_ordinary_loops(case):
    tally()
    status, detail = run_limited(_run_all(case), TIMEOUT_S, MEMORY_MB)
    assert status == "ok", (case, status, detail)


@settings(max_examples=n_examples(200))
@given(hostile_cases())
def test_exact_routines_are_bounded_on_hostile_loops(hc):
    tally()
    how, case = hc
    try:
        case.plant
        case.controller
    except AutotuneError:
        return  # the model refuses it with a typed error: bounded
    status, detail = run_limited(_run_all(case), TIMEOUT_S, MEMORY_MB)
    assert status == "ok", (how, case, status, detail)


@settings(phases=[Phase.explicit])
@given(hostile_cases())
@example(("near_coincident_plant", LoopCase("rational", num=((1.0, 0.0),), den=((1.0, 1.0), (1.0, 0.0), (2.0, 0.999999)),
                                             delay_s=0.0, kp=1.0, ki=1.0, lam=1.0)))
def test_class1_near_coincident_plant_orders_regression(hc):
    """1/(s + 2 s^0.999999 + 1): stability_region raised OverflowError (34, 'Numerical result out of range')
    in frequency.break_frequencies (fixed: breaks in log w)."""
    status, detail = run_limited(_run_all(hc[1]), TIMEOUT_S, MEMORY_MB)
    assert status == "ok", detail


@settings(phases=[Phase.explicit])
@given(hostile_cases())
@example(("near_coincident_plant", LoopCase("rational", num=((1.0, 3.0), (1.0, 1.0)),
                                             den=((1.0, 3.0), (3.0, 2.0), (4.0, 1.0), (2.0, 0.0), (1.0, 2.999999)),
                                             delay_s=0.0, kp=1.5, ki=1.0, lam=1.0)))
@example(("near_coincident_plant", LoopCase("rational", num=((1.0, 3.0), (-0.4391242298640474, 2.0), (1.0, 1.0),
                                                            (-0.4391242298640474, 0.0)),
                                             den=((1.0, 3.0), (3.0, 2.0), (4.0, 1.0), (2.0, 0.0), (1.0, 2.999999)),
                                             delay_s=0.0, kp=0.0703125, ki=0.25, lam=1.0)))
def test_near_coincident_orders_gain_crossovers_regression(hc):
    """(s^3 + s)/(s^3 + s^2.999999 + 3 s^2 + 4 s + 2) under 1.5 + 1/s (the long profile on ef9201a): a gain
    crossover isolated at log w > 709 (near-coincident orders) made the crossover polish's math.exp raise
    OverflowError; such a root is now left as isolated, as one beyond 1e150 was. With the numerator's s^2 and
    s^0 terms at -0.439 (the long profile on 48d3d1e) the cell search for its gain crossovers split 2.56 million
    cells in one round and raised MemoryError under the limit: now a typed error before that round
    (local_taylor.MAX_ROUND_ELEMENTS)."""
    status, detail = run_limited(_run_all(hc[1]), TIMEOUT_S, MEMORY_MB)
    assert status == "ok", detail


@settings(phases=[Phase.explicit], deadline=None)
@given(hostile_cases())
@example(("high_degree", LoopCase("rational", num=((1.0, 0.0),),
                                  den=tuple((float(v), float(i)) for i, v in
                                            enumerate(np.polynomial.polynomial.polypow([1.0, 0.01], 60))),
                                  delay_s=0.0, kp=1.0, ki=1.0, lam=1.0)))
@example(("high_degree", LoopCase("rational", num=((1.0, 0.0),),
                                  den=tuple((float(v), float(i)) for i, v in
                                            enumerate(np.polynomial.polynomial.polypow([1.0, 0.001], 100))),
                                  delay_s=0.0, kp=1.0, ki=1.0, lam=1.0)))
def test_high_degree_regression(hc):
    """1/(0.01 s + 1)^60 (the issue's example) and 1/(0.001 s + 1)^100 with 1 + 1/s: all three routines
    well inside the limit (they ran past 30 s: two OpenBLAS threads spinning on a busy machine made the cell
    method's (deg+1)^2 products 40x slower; the same cell search ran twice per verdict; per-pair Python
    loops in the conditioning test). Measured after the fix: ~2 s and ~5.5 s for the three together."""
    status, detail = run_limited(_run_all(hc[1]), 15.0, MEMORY_MB)
    assert status == "ok", detail


@settings(phases=[Phase.explicit], deadline=None)
@given(hostile_cases())
@example(("scaled", LoopCase("rational", num=((1e+27, 0.0),), den=((1e-150, 2.0), (2e-150, 1.0), (1e-150, 0.0)),
                             delay_s=0.0, kp=1.0, ki=1.0, lam=1.5)))
def test_scaled_loop_with_a_far_axis_root_regression(hc):
    """1e27/(1e-150 (s+1)^2), FO-PI lam = 1.5: Q has a zero within 1e-88 of the axis at w = 3.2e88; the
    indentation evaluated Q there unscaled (s^3.5 overflowed): ValueError 'cannot convert float NaN to integer'."""
    status, detail = run_limited(_run_all(hc[1]), TIMEOUT_S, MEMORY_MB)
    assert status == "ok", detail
