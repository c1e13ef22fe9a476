"""Starting points from the stability boundary locus, warm starts, and a search that does not trust itself.

Cross-checks between independent methods: the raster's stable cells against the exact stability test pixel
by pixel, the grid's Ms and ISE against the exact margins and Parseval; the certificate-rejects-the-answer
tests build an optimistic search on purpose (a scaled peak |u|) and check the tuner still returns a design
the certificate accepts, at the optimum. Each failed on the code before tune_starts (no module, no
warm_start, the infeasible end point returned).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import autotune.tune as tune_mod
import autotune.plain_form as plain_form
from autotune.analysis.margins import margins
from autotune.analysis.metrics import ise_parseval
from autotune.analysis.stability import closed_loop_stability
from autotune.evaluation import evaluate
from autotune.io.problem_file import load_problem_dict
from autotune.models.controllers import FOPID, loop
from autotune.tune import tune
import autotune.tune_starts as ts
from autotune.tune_starts import MAX_CELL_TESTS, RESOLUTION, _grid_checks, _stable_mask, _symlog, design_starts

from tests.bad_input_cases.tuning import _problem


def ms_problem(expr, family, delay_s=None, ms=1.4):
    return load_problem_dict(_problem(expr=expr, family=family, kp=(0, 100), ki=(0, 100),
                                      lam=(0.05, 1.95) if family == "fopi" else None,
                                      constraints=[("ms", "<=", ms)], delay_s=delay_s))


@pytest.mark.parametrize("expr,delay_s,lam", [("1/(s + 1)^8", None, 1.0), ("1/(s + 1)^8", None, 1.3),
                                              ("1/(0.1*s + 1)", 1.0, 1.0),
                                              ("1/(0.8*s^2.2 + 0.5*s^0.9 + 1)", None, 0.8)])
def test_stable_cells_agree_with_the_exact_test(expr, delay_s, lam):
    """Pixels away from the curves (their 5x5 neighbourhood one verdict): the raster's stable-cell verdict
    is the exact test's, on a random sample and on every marked-stable pixel sampled."""
    p = ms_problem(expr, "pi", delay_s)
    box = ((0.0, 100.0), (0.0, 100.0))
    maps = (_symlog(*box[0]), _symlog(*box[1]))
    mask, tests = _stable_mask(p.plant, lam, maps, box, RESOLUTION, MAX_CELL_TESTS)
    assert 0 < tests <= MAX_CELL_TESTS and mask.any()
    axis = np.linspace(0.0, 1.0, RESOLUTION)
    rng = np.random.default_rng(7)
    rows, cols = np.nonzero(mask)
    pick = [(int(r), int(c)) for r, c in zip(*np.unravel_index(rng.choice(mask.size, 40, replace=False), mask.shape))]
    pick += [(int(rows[i]), int(cols[i])) for i in rng.choice(rows.size, min(20, rows.size), replace=False)]
    checked = 0
    for r, c in pick:
        block = mask[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3]
        if block.all() != block.any():
            continue  # next to a boundary: a pixel there is either side
        kp, ki = float(maps[0][1](axis[c])), float(maps[1][1](axis[r]))
        exact = closed_loop_stability(loop(FOPID(kp, ki, lam), p.plant)).stable
        assert exact == bool(mask[r, c]), (kp, ki, lam, exact)
        checked += 1
    assert checked >= 25


@pytest.mark.parametrize("expr,family", [("1/(s + 1)^8", "fopi"), ("1/(0.8*s^2.2 + 0.5*s^0.9 + 1)", "fopi"),
                                         ("1/(s + 1)^3", "pi")])
def test_sbl_starts_are_stable_and_near_the_ms_limit_by_the_exact_analysis(expr, family):
    """Every start is exactly stable; those the grid finds Ms-feasible have exact Ms within 2 % of the limit
    (the grid can miss the peak between samples); the grid ISE is Parseval's within 1 % (5 % at lam < 0.8)."""
    p = ms_problem(expr, family)
    starts, notes = design_starts(p)
    assert starts, notes
    feasible = [s for s in starts if "feasible part" in s.why]
    assert len(feasible) >= (4 if family == "fopi" else 2)
    for s in starts:
        L = loop(s.controller, p.plant)
        assert closed_loop_stability(L).stable, s
    for s in feasible:
        m = margins(loop(s.controller, p.plant))
        assert m.ms <= 1.4 * 1.02, (s, m.ms)
        assert m.ms * 0.98 <= s.grid_ms <= m.ms * (1 + 1e-9)  # a grid's min |1 + L| is never below the true one
        if math.isfinite(s.grid_objective):  # lam near 1/2: the low-frequency tail ~ w^(2 lam - 1) is slow
            rel = 0.01 if s.controller.lam >= 0.8 else 0.05
            assert s.grid_objective == pytest.approx(ise_parseval(p.plant, s.controller), rel=rel)


def test_sbl_starts_respect_the_peak_u_necessary_condition():
    """u(0+) = Kp for a unit setpoint step on a strictly proper plant: no start has Kp above a peak-|u| bound."""
    p = load_problem_dict(_problem(expr="1/(s + 1)^3", family="fopi", kp=(0, 100), ki=(0, 100), lam=(0.05, 1.95),
                                   constraints=[("ms", "<=", 1.6), ("u_peak_setpoint", "<=", 0.5)]))
    starts, _ = design_starts(p)
    assert starts and all(s.controller.kp <= 0.5 for s in starts)


def _grid_checks_complex(kp, ki, lam, w, g_jw, spec, ise_terms):
    """The grid checks written directly in complex arithmetic (abs, angle at every sample): the reference."""
    L = (kp[:, None] + ki[:, None] * (1j * w[None, :]) ** (-lam)) * g_jw[None, :]
    one, mag = 1.0 + L, np.abs(L)
    dmin = np.abs(one).min(axis=1)
    ok = dmin >= 1.0 / spec["ms"]
    cross = (mag[:, :-1] - 1.0) * (mag[:, 1:] - 1.0) <= 0
    pm = np.remainder(np.angle(L[:, :-1], deg=True), 360.0) - 180.0
    ok &= ~np.any(cross & (pm >= 0) & (pm < spec["pm_deg"]), axis=1)
    A = 10 ** (spec["gm_db"] / 20.0)
    cross = (L.imag[:, :-1] * L.imag[:, 1:] <= 0) & (L.real[:, :-1] < 0)
    ok &= ~np.any(cross & (mag[:, :-1] > 1.0 / A) & (mag[:, :-1] < A), axis=1)
    lw = np.log(w)
    obj = np.zeros(kp.size)
    for which, weight in ise_terms:
        y = np.abs((1.0 if which == "setpoint" else g_jw[None, :]) / (1j * w[None, :] * one)) ** 2 * w[None, :]
        val = np.sum(0.5 * (y[:, 1:] + y[:, :-1]) * np.diff(lw)[None, :], axis=1)
        slope = np.log(y[:, 1] / y[:, 0]) / (lw[1] - lw[0])
        obj += weight * (val + y[:, -1] + np.where(slope > 0.05, y[:, 0] / np.maximum(slope, 0.05), np.inf)) / math.pi
    return ok, dmin, obj


@pytest.mark.parametrize("expr,lam", [("1/(s + 1)^3", 0.8), ("1/(s + 1)^3", 1.3), ("(1 - s)/(s + 1)^2", 1.0)])
def test_grid_checks_in_real_arithmetic_match_the_complex_formulas(expr, lam):
    """Squared moduli, the phase only at the crossings, the trapezoid as a matrix-vector product, blocks of
    PIXEL_CHUNK pixels: the same verdicts as the complex formulas on pixels spread over the stable and
    unstable parts of the plane (each test, Ms, PM and GM, rejecting some), min |1 + L| and the ISE to 1e-12."""
    p = ms_problem(expr, "pi")
    w = np.geomspace(1e-3, 1e2, 400)
    g = p.plant.freqresp(w)
    rng = np.random.default_rng(3)
    kp, ki = 10.0 ** rng.uniform(-3, 1.3, 700), 10.0 ** rng.uniform(-3, 1.3, 700)
    spec = {"ms": 1.6, "gm_db": 6.0, "pm_deg": 45.0, "kp_max": math.inf}
    terms = [("setpoint", 1.0), ("load", 0.5)]
    ok, dmin, obj = _grid_checks(kp, ki, lam, w, g, spec, terms)
    ok_ref, dmin_ref, obj_ref = _grid_checks_complex(kp, ki, lam, w, g, spec, terms)
    assert np.array_equal(ok, ok_ref)
    assert 50 < ok.sum() < kp.size - 50
    for only in ({"gm_db": 0.0, "pm_deg": 0.0}, {"ms": math.inf, "gm_db": 0.0}, {"ms": math.inf, "pm_deg": 0.0}):
        one = dict(spec, **only)  # each test alone: the reference's verdicts, and it rejects some pixels
        alone = _grid_checks(kp, ki, lam, w, g, one, [])[0]
        assert np.array_equal(alone, _grid_checks_complex(kp, ki, lam, w, g, one, [])[0])
        assert 20 < kp.size - alone.sum() < kp.size - 20
    np.testing.assert_allclose(dmin, dmin_ref, rtol=1e-12)
    fin = np.isfinite(obj_ref)
    assert fin.sum() > 300 and np.array_equal(np.isfinite(obj), fin)
    np.testing.assert_allclose(obj[fin], obj_ref[fin], rtol=1e-10)


def test_design_starts_are_kept_by_content(monkeypatch):
    """A second call with the same plant, box and specs returns the kept starts without drawing a raster; a
    different Ms limit, plant or box is computed afresh; the store stays within MAX_CACHED."""
    calls = []
    real = ts._design_starts
    monkeypatch.setattr(ts, "_design_starts", lambda *a: calls.append(a) or real(*a))
    monkeypatch.setattr(ts, "MAX_CACHED", 2)
    ts._CACHE.clear()
    p = ms_problem("1/(s + 1)^3", "pi")
    first = design_starts(p)
    again = design_starts(ms_problem("1/(s + 1)^3", "pi"))  # another Problem object, the same content
    assert len(calls) == 1 and again == first and again[0] is not first[0]
    design_starts(ms_problem("1/(s + 1)^3", "pi", ms=1.6))
    design_starts(ms_problem("1/(s + 2)^3", "pi"))
    assert len(calls) == 3 and len(ts._CACHE) == 2
    design_starts(p)  # dropped as the least recently used: computed again, the same starts
    assert len(calls) == 4 and design_starts(p) == first and len(calls) == 4


def test_warm_start_from_the_neighbouring_case():
    """The neighbour's optimum as warm start: the same certified optimum with fewer search evaluations."""
    p1 = ms_problem("1/(s + 1)^3", "pi")
    p2 = ms_problem("1/(1.1*s + 1)^3", "pi")
    r1 = tune(p1)
    cold = tune(p2)
    warm = tune(p2, warm_start=r1)
    assert cold.feasible and warm.feasible
    assert warm.objective == pytest.approx(cold.objective, rel=1e-4)
    assert warm.evaluations < cold.evaluations
    assert tune(p2, warm_start={"kp": r1.controller.kp, "ki": r1.controller.ki}).objective == pytest.approx(
        warm.objective, rel=1e-9)
    with pytest.raises(ValueError, match="warm_start: ki must be a finite number"):
        tune(p2, warm_start={"kp": 1.0, "ki": math.nan})


# ------------------------------------------------------- a search that is optimistic on purpose
U_MAX = 2.0


def _u_limited():
    """1/(s + 1) under PI, min ISE s.t. peak |u| <= 2: the effort limit binds at the optimum."""
    return load_problem_dict(_problem(expr="1/(s + 1)", family="pi", kp=(0.0, 10.0), ki=(0.5, 10.0),
                                      constraints=[("u_peak_setpoint", "<=", U_MAX)]))


def _optimistic_search(monkeypatch, factor=0.97):
    """The search sees peak |u| times ``factor`` (3 % low, 300x the back-off): its answer fails the certificate."""
    real = plain_form.evaluate

    def optimistic(problem, c, fidelity="certify"):
        ev = real(problem, c, fidelity)
        if fidelity != "search" or not ev.stable or "u_peak_setpoint" not in ev.values:
            return ev
        values = dict(ev.values, u_peak_setpoint=ev.values["u_peak_setpoint"] * factor)
        return dataclasses.replace(ev, values=values,
                                   g=tuple(k.violation(values[k.metric]) for k in problem.constraints))

    monkeypatch.setattr(plain_form, "evaluate", optimistic)
    return real


def test_an_answer_the_certificate_rejects_is_not_the_end(monkeypatch):
    """The optimistic search ends outside the certified feasible set; the tuner raises that constraint's
    back-off from the disagreement it measured and returns the certified optimum of the honest search."""
    p = _u_limited()
    honest = tune(p)
    assert honest.feasible and "u_peak_setpoint <= 2" in honest.active_constraints
    real = _optimistic_search(monkeypatch)
    r = tune(p)
    assert r.feasible and r.certificate.values["u_peak_setpoint"] <= U_MAX
    assert r.objective <= honest.objective * 1.005  # within 0.5 % of the honest optimum
    assert r.objective >= honest.objective * (1 - 1e-4)  # a certified design cannot beat the certified optimum
    assert any("failed its certificate where the search was optimistic" in n for n in r.notes), r.notes
    assert real(p, r.controller, "certify").feasible


def test_the_best_certified_search_point_is_returned(monkeypatch):
    """Without reruns, the answer is the lowest-objective search point that met every constraint and passes
    its certificate: every kept point with a lower search objective fails it."""
    monkeypatch.setattr(tune_mod, "MAX_RECALIBRATIONS", 0)
    real = _optimistic_search(monkeypatch)
    seen = {}
    compile_real = tune_mod.compile_problem

    def spy(problem, pool=None):
        plain = compile_real(problem, pool)
        seen["stats"] = plain.extras["stats"]
        return plain

    monkeypatch.setattr(tune_mod, "compile_problem", spy)
    p = _u_limited()
    r = tune(p)
    assert r.feasible and r.status.value == "failure"
    assert any("search point(s) that met every constraint and were certified" in n for n in r.notes), r.notes
    kept = seen["stats"].feasible
    d = p.design
    f_r = real(p, r.controller, "search").objective
    lower = [(f, u) for f, u in kept if f < f_r * (1 - 1e-12)]
    assert lower, "the optimistic search saw better points than the answer"
    for f, u in lower[:4]:
        c = d.controller([lo + ui * (hi - lo) for (_, lo, hi), ui in zip(d.bounds, u)])
        assert not evaluate(p, c, "certify").feasible, c
