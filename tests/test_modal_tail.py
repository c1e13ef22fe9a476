"""The modal tail bound of an integer-order PI loop (:mod:`autotune.analysis.modal_tail`) holds on the exact
response, and lets the search's peak |u| (:func:`autotune.analysis.search_peak.search_peak_u`) end its window
long before the horizon where the loop rings slowly (the power-law bound M / sqrt(t) proved it only past 20 s:
the whole horizon was simulated, ~2.7 ms a search evaluation, on 20 of the 77 of a PI tune of the seed problem)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from autotune.analysis import modal_tail as mt
from autotune.analysis import search_peak
from autotune.analysis.metrics import metric_step_s, search_peak_abs
from autotune.analysis.modal_tail import modal_tail
from autotune.analysis.search_peak import search_peak_u
from autotune.analysis.simulate import simulate
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.timeresp import reference_response
from autotune.errors import AutotuneError
from autotune.models import FractionalTF
from autotune.models.controllers import FOPID, loop

from tests.properties import n_examples
from tests.strategies import _f, rational_plants

SEED_MOTOR = FractionalTF.parse("1.01051/(0.00102494 s^2 + 1.36723 s + 1)")
RINGING = FOPID(0.429457, 8.1486, 1.0)   # slow pair -0.523 +- 2.40j on the motor: a design a PI tune visits


@st.composite
def pi_loops(draw):
    num, den = draw(rational_plants(n_max=3, re_lo=-5.0, re_hi=-0.1))
    return (FractionalTF.from_terms(num, den), FOPID(draw(_f(0.05, 6.0)), draw(_f(0.05, 8.0)), 1.0),
            draw(st.sampled_from(["setpoint", "load"])))


@settings(max_examples=n_examples(60, long=600, dev=10), deadline=None)
@given(pi_loops())
def test_the_modal_bound_holds_on_the_reference_response(case):
    """``|u(t) - u_inf| <= B(t)`` at every sample of the inverse-Laplace response where that is above its
    rounding floor (1e-9 of the step), and B is not vacuous (within 10x of the tightest at t = 0+)."""
    g, c, which = case
    assume(closed_loop_stability(loop(c, g)).stable)
    b = modal_tail(g, c, which)
    assume(b is not None)
    try:
        r = reference_response(g, c, which, 10.0, 1e-2, signals=("u",))
    except AutotuneError:
        return
    t, x = r.t_s[1:], np.abs(r.u[1:] - b.u_inf)
    bound = np.exp(np.outer(t, b.rates)) @ b.weights
    assert np.all(x <= bound + 1e-9 * max(1.0, abs(b.u_inf))), (g, c, which, float(np.max(x - bound)))


def test_not_stated_where_it_does_not_apply():
    """FO-PI (lam != 1), no integral action, dead time, a fractional plant, a double pole: None (the power law
    alone)."""
    assert modal_tail(SEED_MOTOR, FOPID(1.0, 1.0, 0.9), "setpoint") is None
    assert modal_tail(SEED_MOTOR, FOPID(1.0, 0.0, 1.0), "setpoint") is None
    assert modal_tail(FractionalTF.parse("exp(-s)/(s + 1)"), FOPID(0.3, 0.3, 1.0), "setpoint") is None
    assert modal_tail(FractionalTF.parse("1/(s^1.5 + 1)"), FOPID(0.3, 0.3, 1.0), "setpoint") is None
    assert modal_tail(FractionalTF.parse("1/(s + 1)"), FOPID(1.0, 1.0, 1.0), "setpoint") is None   # Q = (s + 1)^2
    assert modal_tail(SEED_MOTOR, RINGING, "setpoint") is not None


def test_a_ringing_pi_design_ends_its_window_early_with_the_whole_horizons_value(monkeypatch):
    import autotune.analysis.stepping as stepping

    lengths = []
    real = stepping.stepping_linear

    def spy(plant_, c_, which_, t_s, signals=None, kernel_samples=None):
        lengths.append(len(t_s) - 1)
        return real(plant_, c_, which_, t_s, signals, kernel_samples)

    monkeypatch.setattr(stepping, "stepping_linear", spy)
    got = search_peak_u(SEED_MOTOR, RINGING, "setpoint", 20.0, 5e-3)
    assert max(lengths) * 5e-3 <= 5.0, lengths      # not the 4,000 steps of the horizon
    monkeypatch.undo()
    h = metric_step_s(SEED_MOTOR, RINGING, 20.0, 5e-3)
    whole = search_peak_abs(SEED_MOTOR, RINGING, simulate(SEED_MOTOR, RINGING, "setpoint", 20.0, h, "stepping"))
    assert got == pytest.approx(whole, rel=1e-12)


def test_an_optimistic_modal_bound_is_caught(monkeypatch):
    """The window check fails when the bound is made optimistic (its margin 1e-3): on a PI loop whose u jumps
    above u_inf at t = 0+ (Kp = 1.5) and rings up to a later, higher peak, the first window then ends before it."""
    c = FOPID(1.5, 20.0, 1.0)
    h = metric_step_s(SEED_MOTOR, c, 20.0, 5e-3)
    whole = search_peak_abs(SEED_MOTOR, c, simulate(SEED_MOTOR, c, "setpoint", 20.0, h, "stepping"))
    assert whole > 1.5 * 1.1
    assert search_peak_u(SEED_MOTOR, c, "setpoint", 20.0, 5e-3) == pytest.approx(whole, rel=1e-12)
    monkeypatch.setattr(mt, "MODAL_MARGIN", 1e-3)
    monkeypatch.setattr(search_peak, "FURTHER_BOUND_AFTER", float("inf"))   # the modes' bound alone (lam = 1: first)
    search_peak.peak_window.cache_clear()   # (its values are cached by design: the patched bound is a new one)
    assert search_peak_u(SEED_MOTOR, c, "setpoint", 20.0, 5e-3) < whole * (1 - 1e-2)
