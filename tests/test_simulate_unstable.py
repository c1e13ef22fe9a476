"""A loop that is not closed-loop stable says so in every linear response ``simulate`` returns, also where its
growth is not visible within the horizon (it said nothing until the fix, and its metrics were computed)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.metrics import response_metrics
from autotune.analysis.simulate import simulate
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.timeresp import GROWTH_NOTE, UNSTABLE_NOTE
from autotune.errors import AnalysisError
from autotune.models.controllers import FOPID, loop
from autotune.models.fractional_tf import FractionalTF

PODLUBNY = FractionalTF.from_terms(((1.0, 0.0),), ((0.8, 2.2), (0.5, 0.9), (1.0, 0.0)))
#: 1 + 0.5/s^0.8 on Podlubny's plant: two closed-loop poles just right of the axis; over 20 s y stays within
#: within 3.3 (no sample 10x the first quarter's: the growth check said nothing)
SLOW = FOPID(1.0, 0.5, 0.8)


def _says_unstable(resp) -> bool:
    return any(n.startswith(UNSTABLE_NOTE) for n in resp.notes)


@pytest.mark.parametrize("method", ["auto", "reference", "stepping"])
def test_a_slowly_growing_loop_says_it_is_not_stable(method):
    assert not closed_loop_stability(loop(SLOW, PODLUBNY)).stable
    resp = simulate(PODLUBNY, SLOW, "setpoint", 20.0, 1e-2, method)
    assert np.max(np.abs(resp.y)) < 3.5   # nothing in the samples shows it
    assert _says_unstable(resp) and any("UNSTABLE: 2 closed-loop pole(s)" in n for n in resp.notes)
    with pytest.raises(AnalysisError, match="not stable"):
        response_metrics(resp)


def test_a_marginal_loop_says_so():
    g = FractionalTF.from_terms(((1.0, 0.0),), ((1.0, 2.0),))   # 1/s^2 under C = 4: poles at +-2j
    resp = simulate(g, FOPID(4.0, 0.0, 1.0), "setpoint", 10.0, 1e-3)
    assert np.max(np.abs(resp.y)) <= 2.0 + 1e-6   # y = 1 - cos 2t: bounded, never settles
    assert _says_unstable(resp) and any("MARGINAL" in n for n in resp.notes)


def test_visible_growth_keeps_its_own_note_only():
    g = FractionalTF.from_terms(((1.0, 0.0),), ((1.0, 1.0), (-1.0, 0.0)))   # 1/(s - 1) under C = 0.5: pole at 0.5
    resp = simulate(g, FOPID(0.5, 0.0, 1.0), "setpoint", 20.0, 1e-2, "stepping")   # y ~ e^(t/2)
    assert resp.notes[0].startswith(GROWTH_NOTE) and not _says_unstable(resp)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.2, 5.0), st.floats(0.05, 2.0), st.floats(0.5, 1.5))
def test_the_note_is_the_exact_verdict(kp, ki, lam):
    """On Podlubny's plant under FO-PI designs either side of the stability boundary: the note (or the growth
    note) exactly where the exact test says not stable."""
    c = FOPID(kp, ki, lam)
    stable = closed_loop_stability(loop(c, PODLUBNY)).stable
    resp = simulate(PODLUBNY, c, "setpoint", 10.0, 1e-2, "stepping")
    flagged = _says_unstable(resp) or any(n.startswith(GROWTH_NOTE) for n in resp.notes)
    assert flagged == (not stable), (c, resp.notes)


def test_a_caller_verdict_skips_the_test_and_saturation_is_not_judged():
    resp = simulate(PODLUBNY, SLOW, "setpoint", 20.0, 1e-2, "stepping", stable=True)
    assert not _says_unstable(resp)
    sat = simulate(PODLUBNY, SLOW, "setpoint", 20.0, 1e-2, "stepping", saturation=(-2.0, 2.0))
    assert not _says_unstable(sat)   # a saturated loop is nonlinear: the linear verdict is no statement on it


def test_a_loop_the_exact_test_cannot_decide_says_so():
    """A biproper plant with dead time ((s + 1) e^-s / (s + 2) under C = 3): the characteristic function is of
    neutral type, the exact test declines; the response (which grows here: |L(inf)| = 1.5 > 1) says the verdict is
    missing instead of raising the test's error (it did, from the growth check)."""
    g = FractionalTF.from_terms(((1.0, 1.0), (1.0, 0.0)), ((1.0, 1.0), (2.0, 0.0)), delay_s=1.0)
    resp = simulate(g, FOPID(3.0, 0.0, 1.0), "setpoint", 10.0, 1e-2, "stepping")
    assert any(n.startswith("closed-loop stability not decided (characteristic function is of neutral type")
               for n in resp.notes)
    assert not _says_unstable(resp) and np.max(np.abs(resp.y)) > 1e3
