"""The certificate's overshoot and peak |u| re-sample the reference only around the samples where the peak can be
(:func:`autotune.evaluation.peak_resampled`, delay-free loops): the same value as re-sampling the whole of
[0, just past the sampled peak] on the same fine grid (nothing is lost outside the windows), for a small part of
its samples. Before, the whole span was re-sampled, up to 8,000 inversions a certificate or a batch row (about
half a row's extra metrics); and where the sampled peak came late (past 1 s at 2 ms) its grid was coarser than
dt/16, for u too: u's peak on the seed's motor under 3.02 + 5.84/s was 3.4e-7 high, 4e-9 now."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from autotune.analysis import timeresp
from autotune.analysis.metrics import peak_abs, response_metrics
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.timeresp import reference_at, reference_response
from autotune.errors import AutotuneError
from autotune.evaluation import PEAK_RESAMPLING, _peak_windows, certify_step_s, peak_resampled
from autotune.models import FractionalTF
from autotune.models.controllers import FOPID, loop

from tests.properties import n_examples
from tests.strategies import _f, rational_plants

HORIZON_S = 10.0
SEED_MOTOR = FractionalTF.parse("1.01051/(0.00102494 s^2 + 1.36723 s + 1)")


def _spans(g, c):
    """The coarse reference (y and u) and, per signal, the whole fine re-sampling of [0, t_(i+2)] at dt/16."""
    r = reference_response(g, c, "setpoint", HORIZON_S, certify_step_s(g, c, HORIZON_S), signals=("y", "u"))
    dt = float(r.t_s[1] - r.t_s[0])
    whole = {}
    for name, x in (("y", np.clip(r.y, 0.0, None)), ("u", np.abs(r.u))):
        i = int(np.argmax(x))
        if i >= x.size - 2:
            continue
        n = (i + 2) * PEAK_RESAMPLING
        fine = reference_at(g, c, "setpoint", np.arange(n + 1) * (dt / PEAK_RESAMPLING), signals=(name,))
        fx = getattr(fine, name)
        whole[name] = max(peak_abs(np.clip(fx, 0.0, None) if name == "y" else fx, dt / PEAK_RESAMPLING),
                          float(x[i]) if name == "y" else 0.0)
    return r, whole


@st.composite
def loops(draw):
    num, den = draw(rational_plants(n_max=3, re_lo=-5.0, re_hi=-0.1, strictly_proper=draw(st.booleans())))
    lam = draw(st.one_of(st.just(1.0), _f(0.4, 1.6)))
    return FractionalTF.from_terms(num, den), FOPID(draw(_f(0.05, 6.0)), draw(_f(0.05, 8.0)), lam)


@settings(max_examples=n_examples(40, long=400, dev=8), deadline=None)
@given(loops())
def test_windows_lose_nothing_of_the_whole_span(case):
    g, c = case
    assume(closed_loop_stability(loop(c, g)).stable)
    try:
        r, whole = _spans(g, c)
        got = peak_resampled(g, c, HORIZON_S, r, response_metrics(r))
    except AutotuneError:
        return   # a loop the reference refuses (its self-check): not the windows' business
    if "u" in whole:
        assert got.u_peak >= whole["u"] - 1e-9 * max(1.0, whole["u"]), (g, c, got.u_peak, whole["u"])
    if "y" in whole and response_metrics(r).overshoot_pct > 0:
        assert got.overshoot_pct >= 100.0 * (whole["y"] - 1.0) - 1e-7, (g, c, got.overshoot_pct, whole["y"])


@pytest.mark.parametrize("c", [FOPID(3.020497603529987, 5.842056188153768, 1.0), FOPID(3.06246, 6.57071, 0.799715),
                               FOPID(0.5, 2.0, 1.3)], ids=str)
def test_a_few_inversions_and_the_value_of_the_whole_span(c, monkeypatch):
    """On the seed's motor: the windows cover a few hundred fine samples at most, where the whole span was
    thousands, and give its value (u to 1e-12, y's overshoot to 1e-9 percentage points)."""
    r, whole = _spans(SEED_MOTOR, c)
    asked = []
    real = timeresp.reference_at

    def spy(plant, controller, which, times_s, n_nodes=32, signals=("y", "e", "u")):
        asked.append(len(times_s))
        return real(plant, controller, which, times_s, n_nodes, signals)

    monkeypatch.setattr(timeresp, "reference_at", spy)
    got = peak_resampled(SEED_MOTOR, c, HORIZON_S, r, response_metrics(r))
    assert asked and sum(asked) <= 400, asked
    assert got.u_peak == pytest.approx(whole["u"], rel=1e-12)
    if "y" in whole:
        assert got.overshoot_pct == pytest.approx(100.0 * (whole["y"] - 1.0), abs=1e-9)


def test_candidate_windows_cover_every_sample_that_can_hide_the_peak():
    """Two near-equal maxima far apart (within a second difference of each other) both get a window; a lower
    one does not; the windows are merged and clipped to the grid."""
    x = np.zeros(200)
    x[50], x[49], x[51] = 1.0, 0.9, 0.9
    x[150], x[149], x[151] = 0.99, 0.9, 0.9      # 1e-2 below the top, second differences ~0.2: a candidate
    x[100], x[99], x[101] = 0.5, 0.45, 0.45      # far below: none
    x[0], x[1] = 0.95, 0.94                       # at the grid's start, clipped to it
    assert _peak_windows(x) == [(0, 2), (48, 52), (148, 152)]


def test_dead_time_loops_resample_from_t0():
    """A loop with dead time has no pointwise reference: reference_at refuses it, and peak_resampled re-samples
    [0, just past the peak] as before (its value the dense fine grid's)."""
    g = FractionalTF.parse("exp(-0.3 s)/(1 + s)")
    c = FOPID(1.0, 1.2, 1.0)
    with pytest.raises(AutotuneError, match="dead time"):
        reference_at(g, c, "setpoint", np.linspace(0.0, 1.0, 11))
    r = reference_response(g, c, "setpoint", HORIZON_S, certify_step_s(g, c, HORIZON_S), signals=("y", "u"))
    got = peak_resampled(g, c, HORIZON_S, r, response_metrics(r))
    assert got.overshoot_pct >= response_metrics(r).overshoot_pct
