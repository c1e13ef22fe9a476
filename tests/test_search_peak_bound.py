"""The search's peak |u| over an adaptive window (:func:`autotune.analysis.search_peak.search_peak_u`) is never
optimistic: on random stable FO-PI / PI loops of random rational plants it is

- the same value as the search's peak from the stepping run over the whole horizon (the window's tail bound
  ``|u(t) - u_inf| <= M / sqrt(t)`` proved that nothing later is higher; an optimistic bound cuts the window
  before a late peak and the two differ), and
- never below the certified peak (:func:`autotune.analysis.refpeak.certified_peak`) by more than the search's
  stated accuracy against the certificate (the tuner's back-off, 1e-4 relative).

And the tail bound itself holds on the dense reference response.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis import search_peak
from autotune.analysis.metrics import metric_step_s, search_peak_abs
from autotune.analysis.search_peak import search_peak_u, tail_decay
from autotune.analysis.refpeak import certified_peak
from autotune.analysis.simulate import simulate
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AutotuneError
from autotune.models import FractionalTF
from autotune.models.controllers import FOPID, loop

from tests.properties import n_examples
from tests.strategies import _f, rational_plants

HORIZON_S = 10.0
DT_S = 5e-3
#: the search's accuracy against the certificate (tune.BACKOFF)
BACKOFF = 1e-4


@st.composite
def designs(draw):
    num, den = draw(rational_plants(n_max=3, re_lo=-5.0, re_hi=-0.1, strictly_proper=draw(st.booleans())))
    lam = draw(st.one_of(st.just(1.0), _f(0.3, 1.6)))
    kp, ki = draw(_f(0.05, 8.0)), draw(_f(0.05, 8.0))
    return FractionalTF.from_terms(num, den), FOPID(kp, ki, lam), draw(st.sampled_from(["setpoint", "load"]))


def _whole_horizon_peak(plant, c, which):
    h = metric_step_s(plant, c, HORIZON_S, DT_S)
    return search_peak_abs(plant, c, simulate(plant, c, which, HORIZON_S, h, "stepping"))


@settings(max_examples=n_examples(200, long=2000, dev=20), deadline=None)
@given(designs())
def test_window_peak_is_the_whole_horizon_peak_and_never_below_the_certified_one(case):
    plant, c, which = case
    if not closed_loop_stability(loop(c, plant)).stable:
        return
    try:
        whole = _whole_horizon_peak(plant, c, which)
        cert = certified_peak(plant, c, which, HORIZON_S)
    except AutotuneError:
        return   # a loop the time-domain metrics refuse (e.g. too many steps): not the window's business
    got = search_peak_u(plant, c, which, HORIZON_S, DT_S)
    assert got == pytest.approx(whole, rel=1e-9, abs=1e-12), (plant, c, which, got, whole)
    if cert is not None:
        assert got >= cert * (1 - BACKOFF), (plant, c, which, got, cert, (got - cert) / cert)


def test_the_window_is_shorter_than_the_horizon_at_the_seed_optimum(monkeypatch):
    """The point of the window: near the seed's FO-PI optimum it ends within the first second (not 20 s),
    and the value is the whole horizon's."""
    from autotune.io.problem_file import load_problem

    plant = load_problem("problems/dc_motor_table1.toml").plant
    c = FOPID(3.06246, 6.57071, 0.799715)
    import autotune.analysis.stepping as stepping

    lengths = []
    real = stepping.stepping_linear

    def spy(plant_, c_, which_, t_s, signals=None, kernel_samples=None):
        lengths.append(len(t_s))
        return real(plant_, c_, which_, t_s, signals, kernel_samples)

    monkeypatch.setattr(stepping, "stepping_linear", spy)
    got = search_peak_u(plant, c, "setpoint", 20.0, DT_S)
    assert max(lengths) * DT_S <= 1.0, lengths
    monkeypatch.undo()
    assert got == pytest.approx(_whole_horizon_peak_20(plant, c), rel=1e-12)


def _whole_horizon_peak_20(plant, c):
    h = metric_step_s(plant, c, 20.0, DT_S)
    return search_peak_abs(plant, c, simulate(plant, c, "setpoint", 20.0, h, "stepping"))


@pytest.mark.parametrize("which", ["setpoint", "load"])
@pytest.mark.parametrize("c", [FOPID(3.06246, 6.57071, 0.799715), FOPID(1.5, 1.0, 0.8), FOPID(0.5, 2.0, 1.3),
                               FOPID(2.0, 1.0, 1.0), FOPID(20, 50, 0.7)], ids=str)
def test_tail_bound_holds_on_the_reference_response(c, which):
    """``|u(t) - u_inf| <= M / sqrt(t)`` at every sample of the exact response (inverse Laplace, 2 ms grid),
    and M is within a factor 10 of the tightest constant (the bound is not vacuous)."""
    from autotune.analysis.timeresp import reference_response
    from autotune.io.problem_file import load_problem

    plant = load_problem("problems/dc_motor_table1.toml").plant
    u_inf, big_m = tail_decay(plant, c, which)
    r = reference_response(plant, c, which, 20.0, 2e-3, signals=("u",))
    t, u = r.t_s[1:], r.u[1:]
    ratio = np.abs(u - u_inf) * np.sqrt(t)
    assert float(np.max(ratio)) <= big_m, (float(np.max(ratio)), big_m)
    assert big_m <= 10 * float(np.max(ratio))


def test_no_tail_bound_where_it_would_not_hold():
    """lam <= 1/2 (``u - u_inf ~ t^-lam``: ``t u'`` not square-integrable) and a plant blocking s = 0 with
    integral action (u grows): no bound, and the search simulates the whole horizon."""
    from autotune.io.problem_file import load_problem

    plant = load_problem("problems/dc_motor_table1.toml").plant
    assert tail_decay(plant, FOPID(20, 50, 0.5), "setpoint") is None
    assert tail_decay(plant, FOPID(2, 1, 0.4), "load") is None
    assert tail_decay(FractionalTF.parse("s/(s+1)^2"), FOPID(1, 1, 0.9), "setpoint") is None


def test_an_optimistic_tail_bound_is_caught(monkeypatch):
    """The property's first check fails when the bound is made optimistic (M / 1e6): the window (here from
    1.7 s on) then ends as soon as |u| has passed |u_inf|, before the load step's peak (u undershoots -1 to
    -1.51 at ~2.9 s)."""
    from autotune.io.problem_file import load_problem

    plant = load_problem("problems/dc_motor_table1.toml").plant
    c = FOPID(0.5, 2.0, 1.3)
    h = metric_step_s(plant, c, 20.0, DT_S)
    whole = search_peak_abs(plant, c, simulate(plant, c, "load", 20.0, h, "stepping"))
    assert search_peak_u(plant, c, "load", 20.0, DT_S) == pytest.approx(whole, rel=1e-12)
    monkeypatch.setattr(search_peak, "TAIL_MARGIN", search_peak.TAIL_MARGIN / 1e6)
    monkeypatch.setattr(search_peak, "MIN_WINDOW_STEPS", 340)
    search_peak.peak_window.cache_clear()   # (its values are cached by design: the patched bound is a new one)
    assert search_peak_u(plant, c, "load", 20.0, DT_S) < whole * (1 - 1e-3)
