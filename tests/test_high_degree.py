"""High-degree plants (issue 7, class 2): margins and verdicts against the factored form.

The references (``tests/bad_input_cases/high_degree.py``) never multiply a polynomial out:
the loop is evaluated factor by factor. The code under test only sees the parser's expanded
coefficients, where ``|D(jw)|^2`` formed by convolution loses every digit at degree ~55.
"""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from autotune.analysis.frequency import function_loss, needs_cells
from autotune.analysis.margins import margins
from autotune.analysis.stability import StabilityVerdict, closed_loop_stability
from autotune.errors import AnalysisError
from tests.bad_input_cases.high_degree import SYMPTOM, Factored, ref_margins, ref_rhp_count


def test_symptom_gain_crossover_and_delay_margin_against_mpmath():
    """1/(0.01 s + 1)^60, PI 1 + 1/s: one crossover, the root of |L| = 1 in exact product form (50 digits)."""
    mp.mp.dps = 50

    def abs_l(w):
        s = 1j * mp.mpf(w)
        return abs((1 + 1 / s) / (mp.mpf("0.01") * s + 1) ** 60) - 1

    m = margins(SYMPTOM.loop())
    assert len(m.gain_crossovers_rad_s) == 1
    w_ref = mp.findroot(abs_l, m.gain_crossovers_rad_s[0])
    assert abs(m.wgc_rad_s - float(w_ref)) <= 1e-12 * float(w_ref)
    s = 1j * w_ref
    phase = mp.arg(1 + 1 / s) - 60 * mp.atan(mp.mpf("0.01") * w_ref)  # unwrapped: factor by factor
    pm_ref = float(mp.degrees(phase)) % 360 - 180
    assert abs(m.pm_deg - pm_ref) <= 1e-9
    assert abs(m.delay_margin_s - math.radians(pm_ref) / float(w_ref)) <= 1e-12
    assert 0.2 < m.delay_margin_s < 0.21  # the 0.206 s, not 0.016 s


def test_symptom_verdict_agrees_with_its_count():
    v = closed_loop_stability(SYMPTOM.loop())
    z, _ = ref_rhp_count(SYMPTOM)
    assert (v.stable, v.rhp_poles, v.axis_poles) == (True, 0, False) and z == 0
    assert v.summary == "stable: 0 closed-loop pole(s) in Re s > 0"


@pytest.mark.parametrize("n", [10, 30, 55])
def test_degree_up_to_55_matches_the_factored_reference(n):
    ref = Factored([(1.0, 0.01)] * n)
    m, r = margins(ref.loop()), ref_margins(ref)
    np.testing.assert_allclose(m.gain_crossovers_rad_s, r["wgc"], rtol=1e-10)
    assert abs(m.pm_deg - r["pm"]) <= 1e-8
    assert closed_loop_stability(ref.loop()).rhp_poles == ref_rhp_count(ref)[0]


def test_the_route_is_chosen_by_conditioning_not_degree():
    """The seed loop keeps the exact generalized-polynomial route; (0.01 s + 1)^60 does not."""
    from autotune.models import fopi, loop, table1_plant

    seed = loop(fopi(2.5732, 1.45204, 1.2), table1_plant())
    n0, d0, _ = seed.split_delay()
    assert not needs_cells(n0, d0)
    n0, d0, _ = SYMPTOM.loop().split_delay()
    assert needs_cells(n0, d0) and function_loss(d0, d0) > 1e3  # would lose more than all 16 digits


def test_summary_never_says_unstable_without_a_pole():
    for axis, notes, start in ((True, (), "MARGINAL: closed-loop pole(s) on the imaginary axis, 0 in"),
                               (False, ("a closed-loop pole at infinity",), "NOT STABLE: a closed-loop pole at infinity")):
        assert StabilityVerdict(False, 0, axis, "m", notes).summary.startswith(start)
    assert StabilityVerdict(False, 2, True, "m").summary.startswith("UNSTABLE: 2 closed-loop pole(s) in Re s > 0; ")


# ----- property: repeated and distinct factors, scalings 1e-3..1e2, with and without dead time ----

def _factors(draw_n, a, kind, rng_seed):
    rng = np.random.default_rng(rng_seed)
    if kind == "repeated":
        return [(1.0, a)] * draw_n
    fs = []
    for _ in range(draw_n):
        if rng.random() < 0.7:
            fs.append((1.0, float(a * 10 ** rng.uniform(-1, 1))))
        else:
            w0, zeta = float(10 ** rng.uniform(-1, 1) / a), float(rng.uniform(0.2, 1.0))
            fs.append((1.0, 2 * zeta / w0, 1 / w0**2))
    return fs


@settings(max_examples=20, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 100), log_a=st.floats(-3, 2), kind=st.sampled_from(["repeated", "distinct"]),
       gains=st.sampled_from([(1.0, 1.0), (0.3, 0.05), (3.0, 2.0)]), delayed=st.booleans(), seed=st.integers(0, 99))
@example(n=60, log_a=-2.0, kind="repeated", gains=(1.0, 1.0), delayed=False, seed=0)
@example(n=100, log_a=-3.0, kind="repeated", gains=(1.0, 1.0), delayed=True, seed=0)
def test_high_degree_property(n, log_a, kind, gains, delayed, seed):
    a = 10.0**log_a
    fs = _factors(n if kind == "repeated" else max(1, n // 3), a, kind, seed)
    kp, ki = gains[0] / max(a, 1.0), gains[1] / max(a, 1.0) ** 2  # slow plants get slow controllers
    r0 = ref_margins(Factored(fs, kp, ki))
    tau = 0.3 * (r0["dm"] if np.isfinite(r0["dm"]) else 1.0) if delayed else 0.0
    ref = Factored(fs, kp, ki, tau)
    z, dist = ref_rhp_count(ref)
    if dist < 1e-6:  # the reference itself is at the edge of marginal
        return
    try:
        v, m = closed_loop_stability(ref.loop()), margins(ref.loop())
    except AnalysisError as exc:  # a clear, typed error is allowed (e.g. a dead-time work limit); a wrong answer is not
        assert len(str(exc)) > 20, str(exc)
        assert not (n == 60 and log_a == -2.0), "the issue's loop must be answered"
        return
    r = ref_margins(ref)
    assert v.rhp_poles == z and v.stable == (z == 0), (v, z)
    got = np.array(m.gain_crossovers_rad_s)
    assert got.size == r["wgc"].size, (got, r["wgc"])
    np.testing.assert_allclose(got, r["wgc"], rtol=1e-8)
    assert abs(m.pm_deg - r["pm"]) <= 1e-6
    assert abs(m.delay_margin_s - r["dm"]) <= 1e-8 * r["dm"]
