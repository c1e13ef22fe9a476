"""The plain-Python paths for a few terms at a few points (stability's axis checks and phases, margins' L(jw)
at the crossovers) give numpy's values to rounding, and the same verdicts."""

from __future__ import annotations

import numpy as np
import pytest

from autotune.analysis import few_terms, margins as M
from autotune.analysis.few_terms import response_at_few
from autotune.analysis import axis_zeros as AZ, stability as S
from autotune.models import loop, table1_plant
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF

LOOPS = [(FOPID(2.2, 1.4, 0.9), "table1"), (FOPID(1.0, 0.7, 1.3), "1/((s+1)^3)"),
         (FOPID(0.8, 0.5, 0.6), "1/(0.8 s^2.2 + 0.5 s^0.9 + 1)"), (FOPID(3.0, 2.0, 1.0), "(s^2+4)/((s+1)^3)"),
         (FOPID(0.5, 0.3, 0.7), "exp(-0.5 s)/(s+1)")]


def _loop(c, text):
    return loop(c, table1_plant() if text == "table1" else FractionalTF.parse(text))


@pytest.mark.parametrize("c, text", LOOPS)
def test_small_paths_match_the_broadcast(monkeypatch, c, text):
    L = _loop(c, text)
    q = S.characteristic(L.reduced)
    if q.has_delay:
        q = L.den
    x = np.linspace(-6.0, 6.0, 7)
    small_rel, small_ang = AZ.relative_abs_at_log(q, x), S._angles_at_log(q, x)
    w = np.exp(x)
    small_l = response_at_few(L, w)
    monkeypatch.setattr(AZ, "SMALL_EVALUATION", 0)
    monkeypatch.setattr(few_terms, "SMALL_RESPONSE", 0)
    np.testing.assert_allclose(small_rel, AZ.relative_abs_at_log(q, x), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(small_ang, S._angles_at_log(q, x), rtol=0, atol=1e-13)
    np.testing.assert_allclose(small_l, L.freqresp(w), rtol=1e-13)


@pytest.mark.parametrize("c, text", LOOPS)
def test_small_paths_give_the_same_verdict_and_margins(monkeypatch, c, text):
    L = _loop(c, text)
    v, m = S._closed_loop_stability.__wrapped__(L), M.margins(L)
    monkeypatch.setattr(AZ, "SMALL_EVALUATION", 0)
    monkeypatch.setattr(few_terms, "SMALL_RESPONSE", 0)
    AZ._axis_roots.cache_clear()  # the axis-root candidates checked again, by the broadcast
    AZ._axis_roots_of.cache_clear()
    AZ._SHIFTED.clear()
    v2, m2 = S._closed_loop_stability.__wrapped__(L), M.margins(L)
    assert (v.stable, v.rhp_poles, v.axis_poles) == (v2.stable, v2.rhp_poles, v2.axis_poles)
    for k in ("gm_abs", "pm_deg", "ms", "delay_margin_s"):
        a, b = getattr(m, k), getattr(m2, k)
        assert a == b or abs(a - b) <= 1e-13 * abs(a), (k, a, b)


def test_a_loop_with_an_axis_pole_keeps_its_note():
    L = loop(FOPID(1.0, 0.5, 1.0), FractionalTF.parse("1/(s^2+4)"))
    v = S.closed_loop_stability(L)
    assert any("imaginary axis at w = 2" in n for n in v.notes)
