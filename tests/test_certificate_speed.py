"""The certificate without a dense grid (issue 8): the certified peak |u| and the certified ISE against the
old dense paths, computed here. Correctness only, not timed.

- peak |u| (:mod:`autotune.analysis.refpeak`): never below any exact sample of the response (the dense 2 ms
  reference grid, and a 1 us grid around its largest sample), and within 1e-9 of the largest of them;
- ISE: the adaptive 20-point Gauss-Legendre quadrature against scipy's quad (the old certificate) to 1e-12;
- the work is bounded (a few hundred exact samples), and the fast path is the one taken on these loops.
"""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest

import autotune.analysis.metrics as metrics
from autotune.analysis import refpeak
from autotune.analysis.metrics import ise_parseval, peak_abs
from autotune.analysis.invlap import invert_with_poles, origin_part
from autotune.analysis.poles import closed_loop_poles
from autotune.analysis.timeresp import _signals, reference_response
from autotune.errors import AccuracyWarning
from autotune.evaluation import evaluate
from autotune.io.problem_file import load_problem
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF
from autotune.tune import with_family

SEED = load_problem("problems/dc_motor_table1.toml")
G_SEED = SEED.plant
G_OSC = FractionalTF.from_terms([(1.0, 0)], [(1.0, 2), (0.2, 1), (1.0, 0)])          # lightly damped
G_FO = FractionalTF.from_terms([(1.0, 0)], [(0.8, 2.2), (0.5, 0.9), (1.0, 0)])       # Podlubny's plant
G_LAG = FractionalTF.from_terms([(1.0, 0)], [(1.0, 8), (8.0, 7), (28.0, 6), (56.0, 5), (70.0, 4), (56.0, 3),
                                             (28.0, 2), (8.0, 1), (1.0, 0)])            # 1/(s+1)^8

CASES = [  # (id, plant, controller, input, horizon)
    ("seed-fopi-optimum", G_SEED, FOPID(3.06246, 6.57071, 0.799715), "setpoint", 20.0),
    ("seed-pi-optimum", G_SEED, FOPID(3.31779, 8.68507, 1.0), "setpoint", 20.0),
    ("seed-high-gain", G_SEED, FOPID(20.0, 50.0, 0.5), "setpoint", 20.0),          # sharp peak at 5 ms
    ("seed-paper-fopi", G_SEED, FOPID(2.5732, 1.45204, 1.2), "setpoint", 20.0),    # peak 31 us after the step
    ("seed-fopi-load", G_SEED, FOPID(3.06246, 6.57071, 0.799715), "load", 20.0),
    ("osc-pi", G_OSC, FOPID(0.3, 0.2, 1.0), "setpoint", 40.0),
    ("osc-fopi", G_OSC, FOPID(0.3, 0.2, 0.7), "setpoint", 40.0),
    ("podlubny-fopi", G_FO, FOPID(1.0, 0.5, 0.9), "setpoint", 30.0),
    ("lag8-pi", G_LAG, FOPID(0.4, 0.1, 1.0), "setpoint", 60.0),
    ("seed-100-50-0.3", G_SEED, FOPID(100.0, 50.0, 0.3), "setpoint", 20.0),     # peak 0.46 ms after the step
    ("seed-100-50-0.3-load", G_SEED, FOPID(100.0, 50.0, 0.3), "load", 20.0),
    ("seed-100-100-0.5-load", G_SEED, FOPID(100.0, 100.0, 0.5), "load", 20.0),  # a 1 ms parabola is 1.2e-7 high
    ("seed-lam-0.2", G_SEED, FOPID(1.0, 3.0, 0.2), "setpoint", 20.0),           # the ray grid down to 1e-40
    ("seed-lam-awkward", G_SEED, FOPID(3.07, 6.55, 0.80027), "setpoint", 20.0),  # orders rounded to 4/5 for the poles
]


def _reference_at(plant, c, which, t):
    """u(t) by the dense reference path's own computation (timeresp._reference: Talbot, closed-loop poles
    subtracted) at arbitrary times t > 0."""
    c_tf = c.tf()
    loop = c_tf.series(plant)
    q = loop.den + loop.num
    num = _signals(c_tf, plant, which).u
    poles = closed_loop_poles(q)
    step = origin_part(num, q, 1.0)[0]
    res = num(poles.s) / (poles.s * poles.dq)
    return invert_with_poles(lambda s: num(s) / (s * q(s)), t, poles.s, res, 32, step_value=step)


def _exact_samples_max(plant, c, which, horizon):
    """The old dense path (the reference response on its 2 ms certificate grid), and the largest |u| over
    a 1 us grid around that grid's largest sample and a 1 ns grid around that one's: exact samples, the
    truth to the inversion's accuracy."""
    dense = reference_response(plant, c, which, horizon, 2e-3, signals=("u",))
    i = int(np.argmax(np.abs(dense.u)))
    lo, hi = max(dense.t_s[i] - 2.2e-3, 1e-9), min(dense.t_s[i] + 2.2e-3, horizon)
    t = np.linspace(lo, hi, 4401)
    fine = np.abs(_reference_at(plant, c, which, t))
    k = int(np.argmax(fine))      # and a 1 ns grid around the 1 us grid's largest sample (sharp early peaks)
    finer = np.abs(_reference_at(plant, c, which, np.linspace(max(t[k] - 2e-6, 1e-9), min(t[k] + 2e-6, horizon), 4001)))
    dense_max = float(np.max(np.abs(dense.u)))
    return dense, dense_max, max(float(np.max(fine)), float(np.max(finer)), dense_max)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_certified_peak_never_below_an_exact_sample_and_within_1e9(case):
    _, plant, c, which, horizon = case
    pk = refpeak.reference_peak(plant, c, which, horizon)
    assert pk is not None, f"fast path not taken (check {refpeak.LAST_FALLBACK[0]})"
    dense, dense_max, fine_max = _exact_samples_max(plant, c, which, horizon)
    # never under-reported: the bound is above every exact sample (the inversion's own accuracy ~1e-11)
    assert pk.value >= fine_max - 1e-11 * max(1.0, fine_max), (pk, fine_max)
    assert pk.value >= dense_max - 1e-11 * max(1.0, dense_max)
    # the same certified value as the dense path refined near its peak
    assert pk.value - fine_max <= 1e-9 * max(1.0, fine_max), (pk, fine_max)
    assert pk.attained <= pk.value
    assert pk.samples <= 800      # bounded work: a few hundred exact samples instead of the dense grid


def test_old_dense_peak_under_reports_where_the_new_one_does_not():
    """Why the dense grid is not the reference: on the high-gain design the 2 ms grid (with its parabola)
    misses the 5 ms peak by 4.5e-3; the paper's FO-PI rises above Kp for 31 us, between samples."""
    for c in (FOPID(20.0, 50.0, 0.5), FOPID(2.5732, 1.45204, 1.2)):
        dense, _, fine_max = _exact_samples_max(G_SEED, c, "setpoint", 20.0)
        pk = refpeak.reference_peak(G_SEED, c, "setpoint", 20.0)
        assert peak_abs(dense.u) < fine_max - 1e-7
        assert pk.value >= fine_max - 1e-11 * fine_max


def test_small_lam_falls_back_to_the_dense_reference_with_the_same_certificate():
    """lam = 0.05: the ray grid would need x below 1e-64 (refused, checked before the work); the certificate
    then takes the dense reference's peak, re-sampled 16x finer up to just past it (evaluation.peak_resampled:
    the parabola through the 2 ms samples was 2.7e-5 high here)."""
    c = FOPID(1.0, 3.0, 0.05)
    assert refpeak.reference_peak(G_SEED, c, "setpoint", 20.0) is None
    ev = evaluate(SEED, c, "certify")
    dense = reference_response(G_SEED, c, "setpoint", 20.0, 2e-3, signals=("u",))
    i = int(np.argmax(np.abs(dense.u)))
    t_end = float(dense.t_s[i + 2])
    fine = reference_response(G_SEED, c, "setpoint", t_end, max(2e-3 / 16, t_end / 8000), signals=("u",))
    assert ev.values["u_peak_setpoint"] == peak_abs(fine.u)
    assert abs(peak_abs(fine.u) - peak_abs(dense.u)) <= 1e-4 * peak_abs(dense.u)


def test_dead_time_falls_back_to_the_dense_reference():
    """A loop the cut representation does not cover (dead time) returns None, and the certificate still
    gives the dense reference's value."""
    g = FractionalTF.from_terms([(1.0, 0)], [(1.0, 1), (1.0, 0)], delay_s=0.5)
    c = FOPID(0.5, 0.4, 1.0)
    assert refpeak.reference_peak(g, c, "setpoint", 20.0) is None
    assert refpeak.certified_peak(g, c, "setpoint", 20.0) is None


@pytest.mark.parametrize("family,c", [("fopi", FOPID(3.06246, 6.57071, 0.799715)), ("pi", FOPID(3.31779, 8.68507, 1.0)),
                                      ("fopi", FOPID(3.1, 6.4, 0.82)), ("pi", FOPID(2.0, 3.0, 1.0))])
def test_certificate_values_match_the_old_dense_certificate(family, c, monkeypatch):
    """evaluate(..., "certify"): ISE, GM and PM to 1e-9 (relative) of the old certificate (quad; computed
    here by switching the adaptive quadrature off), peak |u| to 1e-9 of the exact samples near the peak."""
    p = with_family(SEED, family)
    new = evaluate(p, c, "certify")
    with monkeypatch.context() as m:
        m.setattr(metrics, "MAX_CERTIFY_PANELS", 0)                    # the old quad path
        m.setattr(refpeak, "reference_peak", lambda *a, **k: None)     # the old dense peak
        old = evaluate(p, c, "certify")
    for k in ("ise_setpoint", "gm_db", "pm_deg"):
        a, b = new.values[k], old.values[k]
        assert a == b or abs(a - b) <= 1e-9 * abs(b), (k, a, b)
    _, dense_max, fine_max = _exact_samples_max(p.plant, c, "setpoint", p.horizon_s)
    u = new.values["u_peak_setpoint"]
    assert fine_max - 1e-11 * fine_max <= u <= fine_max + 1e-9 * fine_max
    assert u >= dense_max
    assert new.feasible == old.feasible


@pytest.mark.parametrize("plant,c", [(G_SEED, FOPID(3.06246, 6.57071, 0.799715)), (G_SEED, FOPID(20.0, 50.0, 0.6)),
                                     (G_OSC, FOPID(0.3, 0.2, 0.7)), (G_FO, FOPID(1.0, 0.5, 0.9)),
                                     (FractionalTF.from_terms([(1.0, 0)], [(0.1, 1), (1.0, 0)], delay_s=1.0),
                                      FOPID(0.3, 0.4, 1.0))])
def test_adaptive_ise_quadrature_matches_quad(plant, c, monkeypatch):
    """The certificate's ISE (adaptive 20-point Gauss-Legendre to 1e-13) against scipy's quad (the old
    certificate) to 1e-12, or to quad's own stated accuracy where quad warns that it missed 1e-12 (the
    delayed loop: quad states 8e-9; the two agree to 4e-11 there)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", AccuracyWarning)   # the new path meets its target without a warning
        new = ise_parseval(plant, c)
    monkeypatch.setattr(metrics, "MAX_CERTIFY_PANELS", 0)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always", AccuracyWarning)
        old = ise_parseval(plant, c)
    stated = [float(re.search(r"certified to ([0-9.e+-]+) relative", str(x.message)).group(1)) for x in w
              if issubclass(x.category, AccuracyWarning)]
    assert math.isfinite(new) and abs(new - old) <= max([1e-12] + stated) * abs(old), (new, old, stated)
