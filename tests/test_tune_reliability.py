"""Tuning never reports a wrong success (issue 7, class 6).

A tune ends with a certified design, an honest infeasible / unbounded / "no stabilising
design" status, or a clear error. Each test here failed on the code before the fix.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import autotune.plain_form as plain_form
from autotune.errors import AnalysisError, ModelError, ProblemFileError
from autotune.evaluation import evaluate
from autotune.io.problem_file import load_problem_dict
from autotune.analysis.stability import closed_loop_stability
from autotune.models import FOPID, FractionalTF, loop, pi
from autotune.problem import DesignSpace, Problem
from autotune.solvers import Options, Status, get_solver, names
from autotune.tune import compile_problem, tune

from tests.bad_input_cases.tuning import _problem as problem_dict

BUDGET = Options(max_evals=300, max_time_s=20)


def problem(*args, **kw):
    """A small problem file's dict (tests/bad_input_cases/tuning.py builds it), loaded."""
    return load_problem_dict(problem_dict(*args, **kw))


def _installed(solver: str) -> bool:
    return get_solver(solver).available()


def corner_ise(kp, ki):
    """1/(s+1) with PI: E = (s+1)/(s^2 + (1+Kp) s + Ki), ISE = (Ki + 1)/(2 Ki (1 + Kp))."""
    return (ki + 1) / (2 * ki * (1 + kp))


# ---------------------------------------------------------------- fixed parameters
FIXED = {  # name: (controller box, free parameters, the closed-form optimum of ISE over the box)
    "lam": (dict(lam=(1.0, 1.0)), ("kp", "ki"), (2.0, 4.0)),
    "kp+lam": (dict(kp=(1.0, 1.0), lam=(1.0, 1.0)), ("ki",), (1.0, 4.0)),
}


@pytest.mark.parametrize("fixed", sorted(FIXED))
@pytest.mark.parametrize("solver", names())
def test_fixed_parameter_stays_fixed_for_every_adapter(solver, fixed):
    """Equal bounds fix a parameter: it stays exactly at its value, the solver sees only the free ones,
    and a claimed success is the box corner of the PI ISE closed form (ISE decreases in both gains).
    Before: span 1, so kp moved in [1, 2] and lam in [1, 2]."""
    if not _installed(solver):
        pytest.skip(f"{solver} not installed")
    box, free, (kp_opt, ki_opt) = FIXED[fixed]
    p = problem(family="fopi", **box)
    assert compile_problem(p).names == free
    r = tune(p, solver, options=BUDGET)
    c = r.controller
    assert c.lam == 1.0 and (c.kp == 1.0 or "kp" in free), (solver, c)
    assert r.feasible and math.isfinite(r.objective)
    assert r.objective == pytest.approx(corner_ise(c.kp, c.ki), rel=1e-9)
    if r.status == Status.SUCCESS:
        tol = 2e-2 if "global" in get_solver(solver).capabilities else 1e-3
        assert r.objective == pytest.approx(corner_ise(kp_opt, ki_opt), rel=tol), (solver, c)
    fixed_names = {"kp", "ki", "lam"} - set(free)
    assert not any(a.split()[0].rstrip(":") in fixed_names for a in r.at_bound + r.runaway), r.at_bound


def test_fixed_order_near_two_stays_inside_the_order_range():
    """lam = [1.5, 1.5]: before, span 1 let lam reach 2.5 (a ModelError mid-run)."""
    r = tune(problem(family="fopi", lam=(1.5, 1.5)), options=BUDGET)
    assert r.controller.lam == 1.5 and r.feasible


def test_every_parameter_fixed_is_certified_as_given():
    p = problem(family="fopi", kp=(1.0, 1.0), ki=(2.0, 2.0), lam=(1.0, 1.0))
    r = tune(p, options=BUDGET)
    c = r.controller
    assert (c.kp, c.ki, c.lam) == (1.0, 2.0, 1.0)
    assert r.objective == pytest.approx(corner_ise(1.0, 2.0), rel=1e-9) and r.nfev == 0


# ---------------------------------------------------------------- non-finite objectives
@pytest.mark.parametrize("solver", names())
def test_non_finite_objective_is_never_a_feasible_success(solver):
    """PM >= 179 deg on 1/(s+1): Ki = 0 meets it with ISE = inf. Before, inf was replaced by 1e3, beat the
    finite ISEs (> 1000) of the PM-feasible designs and was certified "feasible"."""
    if not _installed(solver):
        pytest.skip(f"{solver} not installed")
    p = problem(ki=(0.0, 4.0), constraints=[("pm_deg", ">=", 179.0)])
    r = tune(p, solver, options=BUDGET)
    if r.feasible:
        assert math.isfinite(r.objective) and r.certificate.values["pm_deg"] >= 179.0
        assert r.objective == pytest.approx(corner_ise(r.controller.kp, r.controller.ki), rel=1e-9)
    else:
        assert r.status != Status.SUCCESS and r.certificate.reasons
    if r.status == Status.SUCCESS:
        assert r.feasible


@pytest.mark.parametrize("solver", names())
def test_every_design_non_finite_is_an_honest_infeasible_for_every_adapter(solver):
    """lam fixed at 1/2: the error decays like t^-1/2, so ISE = inf for every design of the box. Before, lam
    left 0.5 (span 1) and the tune reported a "feasible" lam 0.82. Now lam stays, no status is success, and
    the certificate says the objective is inf."""
    if not _installed(solver):
        pytest.skip(f"{solver} not installed")
    r = tune(problem(family="fopi", lam=(0.5, 0.5)), solver, options=Options(max_evals=150, max_time_s=15))
    assert r.controller.lam == 0.5 and not r.feasible and r.status != Status.SUCCESS
    assert any(why.startswith("objective is inf") for why in r.certificate.reasons), r.certificate.reasons


def test_compiled_problem_marks_a_non_finite_objective_infeasible():
    """At Ki = 0 (Kp = 0.5, stable, PM = inf) ISE = inf: the plain g has a violated row, f stays finite."""
    p = problem(ki=(0.0, 4.0), constraints=[("pm_deg", ">=", 179.0)])
    plain = compile_problem(p)
    u = np.array([0.25, 0.0])  # Kp = 0.5, Ki = 0
    f, g = plain.f(u), plain.g(u)
    assert math.isfinite(f) and np.max(g) > 0 and plain.extras["g_layout"][-1].startswith("objective")
    ev = evaluate(p, pi(0.5, 0.0))
    assert ev.stable and math.isinf(ev.objective) and not ev.feasible
    assert any("objective" in why for why in ev.reasons)
    finite = plain.f(np.array([0.25, 0.5]))  # a real design: its f is below the non-finite one's
    assert finite < f


def test_nan_metric_is_not_feasible_and_says_why():
    """horizon_s = 1e9: IAE is NaN (the time-domain limit refuses); before, "feasible"."""
    p = problem(objective="iae_setpoint", horizon_s=1e9)
    ev = evaluate(p, pi(1.0, 1.0))
    assert not ev.feasible
    assert any("iae_setpoint" in why for why in ev.reasons), ev.reasons
    r = tune(p, options=Options(max_evals=40))
    assert not r.feasible and r.status != Status.SUCCESS
    assert any("iae_setpoint" in why for why in r.certificate.reasons)


def test_nan_in_a_constraint_metric_is_not_feasible(monkeypatch):
    import autotune.evaluation as evaluation

    real = evaluation.metric_value

    def fake(name, *a, **k):
        return math.nan if name == "ms" else real(name, *a, **k)

    monkeypatch.setattr(evaluation, "metric_value", fake)
    ev = evaluate(problem(constraints=[("ms", "<=", 2.0)]), pi(1.0, 1.0))
    assert ev.stable and math.isfinite(ev.objective) and not ev.feasible
    assert any("ms" in why for why in ev.reasons)


# ---------------------------------------------------------------- analysis errors mid-run
@pytest.mark.parametrize("error", [AnalysisError("could not bound the characteristic function near s = 0"),
                                   OverflowError(34, "Numerical result out of range")])
def test_an_analysis_error_at_one_point_is_an_infeasible_point(monkeypatch, error):
    """An AnalysisError (or an overflow inside an analysis) in the search at small Ki counts as infeasible
    there (and in the notes); the run goes on and the answer's certificate is the exact one."""
    real = plain_form.evaluate
    raised = []

    def flaky(problem_, c, fidelity="certify"):
        if fidelity == "search" and c.ki < 1.0:
            raised.append(c.ki)
            raise error
        return real(problem_, c, fidelity)

    monkeypatch.setattr(plain_form, "evaluate", flaky)
    p = problem(ki=(0.0, 4.0))
    # the SBL starts lie near the optimum (Ki = 4): a warm start at small Ki makes the search meet the error
    r = tune(p, options=BUDGET, warm_start={"kp": 1.0, "ki": 0.5})
    assert raised and r.feasible
    assert any("analysis error" in n and str(len(set(raised))) in n for n in r.notes), r.notes
    exact = real(p, r.controller, "certify")
    assert r.certificate.fidelity == "certify" and r.objective == exact.objective
    assert r.objective == pytest.approx(5 / 24, rel=1e-3)


def test_an_analysis_error_in_every_certificate_is_a_clear_error(monkeypatch):
    real = plain_form.evaluate

    def broken(problem_, c, fidelity="certify"):
        if fidelity == "certify":
            raise AnalysisError("could not bound the characteristic function near s = 0")
        return real(problem_, c, fidelity)

    monkeypatch.setattr(plain_form, "evaluate", broken)
    with pytest.raises(AnalysisError, match="certif"):
        tune(problem(), options=Options(max_evals=60))


def test_integrating_process_with_dead_time_and_ki_near_zero():
    """e^{-s}/(s (s+1)), PI, ki from 0: feasible (the seed issue saw one evaluation abort the run)."""
    p = problem("1/(s*(s+1))", ki=(0.0, 0.2), kp=(0.0, 1.0), delay_s=1.0, constraints=[("pm_deg", ">=", 30.0)])
    r = tune(p, options=Options(max_evals=150))
    assert r.feasible and r.certificate.values["pm_deg"] >= 30.0
    assert math.isfinite(r.objective)


# ---------------------------------------------------------------- no stabilising design
def test_unstabilisable_plant_ends_with_an_honest_status():
    """1/(s - 1) e^{-2s}: no PI stabilises it (delay/time constant 2 > 1)."""
    p = problem("1/(s - 1)", kp=(0.0, 10.0), ki=(0.0, 10.0), delay_s=2.0)
    r = tune(p, options=Options(max_evals=150))
    assert r.status == Status.NO_STABILISING_DESIGN
    assert not r.feasible and not r.certificate.stable
    assert any(n.startswith("no stabilising design in the box") for n in r.notes)


def _pade_max_real_pole(kp: float, ki: float, delay_s: float, order: int = 8) -> float:
    """Largest real part of the closed-loop poles of (Kp + Ki/s) e^{-Ls}/(s - 1), e^{-Ls} by its (8, 8) Pade
    approximant and np.roots (independent of the argument-principle count the tuner uses)."""
    import warnings

    from scipy.interpolate import pade

    taylor = [(-delay_s) ** k / math.factorial(k) for k in range(2 * order + 1)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p, q = pade(taylor, order)
    char = np.poly1d([1.0, -1.0, 0.0]) * np.poly1d(q.coeffs) + np.poly1d([kp, ki]) * np.poly1d(p.coeffs)
    return float(np.max(np.roots(char.coeffs).real))


@pytest.mark.parametrize("delay_s, box", [(0.95, (0.0, 100.0)), (0.9, (0.0, 10.0))])
def test_a_thin_stable_region_of_an_unstable_delayed_plant_is_found(delay_s, box):
    """e^{-Ls}/(s - 1) with L < 1 is PI-stabilisable, in a sliver (Kp ~ 1..1.1, Ki < 0.003 for L = 0.95) that
    neither the search nor a raster of the SBL hit: the SBL scan finds it, and the tuned design is stable
    by an independent Pade + np.roots check. Before: "no stabilising design in the box" (or an error)."""
    p = problem("1/(s - 1)", kp=box, ki=box, delay_s=delay_s)
    r = tune(p, options=Options(max_evals=100))
    assert r.status != Status.NO_STABILISING_DESIGN and r.certificate.stable and r.feasible, r.notes
    assert _pade_max_real_pole(r.controller.kp, r.controller.ki, delay_s) < 0
    assert _pade_max_real_pole(1.2, 0.01, delay_s) > 0  # the check can fail: a design outside the sliver


@pytest.mark.parametrize("delay_s", [1.2, 2.0])
def test_no_pi_stabilises_an_unstable_plant_with_long_dead_time(delay_s):
    """e^{-Ls}/(s - 1) with L >= 1: no PI stabilises it (the known P/PI condition L/T < 1)."""
    r = tune(problem("1/(s - 1)", kp=(0.0, 10.0), ki=(0.0, 10.0), delay_s=delay_s), options=Options(max_evals=100))
    assert r.status == Status.NO_STABILISING_DESIGN and not r.certificate.stable


# ---------------------------------------------------------------- schema and unboundedness
def test_unknown_family_is_rejected_at_load_time():
    with pytest.raises(ProblemFileError, match=r"controller\.family.*fopi, pi, pid, fopid"):
        problem(family="pd")
    with pytest.raises(ModelError, match="fopid"):
        DesignSpace("pd", (("kp", 0, 1), ("kd", 0, 1)))


def test_negative_weight_on_a_cost_is_rejected_at_load_time():
    """-1 * ise_setpoint: ISE >= 0 grows without bound towards the stability boundary, so maximising it is
    unbounded on every plant; the file says so (key path), and so does the Python API."""
    with pytest.raises(ProblemFileError, match=r"objective\.terms\[0\]\[1\].*ise_setpoint"):
        problem(terms=[("ise_setpoint", -1.0)])
    good = problem()
    with pytest.raises(ModelError, match="ise_setpoint"):
        Problem("t", good.plant, "", good.design, "x", (), objective_terms=(("ise_setpoint", -1.0),))


def test_maximising_a_margin_that_reaches_infinity_is_unbounded():
    """-1 * gm_db on 1/(s+1): the phase never reaches -180 deg, GM = inf for every PI, so the objective is
    -inf: "unbounded", never a feasible success (before: success, objective -inf, feasible)."""
    r = tune(problem(terms=[("gm_db", -1.0)]), options=BUDGET)
    assert r.status == Status.UNBOUNDED and not r.feasible
    assert r.objective == -math.inf
    assert any(n.startswith("unbounded") for n in r.notes)


@pytest.mark.parametrize("solver", ["nlopt:LN_COBYLA", "nlopt:GN_ORIG_DIRECT"])
def test_a_margin_infinite_only_on_the_box_boundary_is_found_unbounded(solver):
    """-1 * delay_margin_s on 1/(s+1), Kp <= 0.5: for Ki > 0 the delay margin is finite (~1/Ki), at Ki = 0
    there is no crossover and it is +inf. Before, DIRECT reported success at Ki = 0.002 (objective -883)."""
    r = tune(problem(kp=(0.0, 0.5), ki=(0.0, 1.0), terms=[("delay_margin_s", -1.0)]), solver, options=BUDGET)
    assert r.status == Status.UNBOUNDED and r.objective == -math.inf and not r.feasible
    assert r.controller.ki == 0.0 and r.certificate.margins.delay_margin_s == math.inf


def test_maximising_a_bounded_margin_is_allowed():
    """-1 * pm_deg with a box that keeps a crossover (Kp >= 2): a finite, certified optimum."""
    r = tune(problem(kp=(2.0, 4.0), terms=[("pm_deg", -1.0)]), options=BUDGET)
    assert r.feasible and math.isfinite(r.objective)
    assert r.objective == pytest.approx(-r.certificate.values["pm_deg"], rel=1e-12)


# ---------------------------------------------------------------- property: feasible means feasible
def _independent_margins(G, kp, ki):
    """GM (both ways, dB) and PM (deg) of L = (Kp + Ki/s) G from a dense log grid with bracketing."""
    w = np.geomspace(1e-5, 1e5, 200001)
    L = (kp + ki / (1j * w)) * G(1j * w)
    mag, ph = np.abs(L), np.unwrap(np.angle(L))
    pm = math.inf
    for i in np.nonzero(np.diff(np.sign(mag - 1.0)))[0]:
        t = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        p = ph[i] + t * (ph[i + 1] - ph[i])
        pm = min(pm, 180.0 + math.degrees((p + math.pi) % (2 * math.pi) - math.pi))
    up, down = math.inf, -math.inf
    k = np.round((ph + math.pi) / (2 * math.pi))  # phase crossings of -180 deg (mod 360)
    x = ph + math.pi - 2 * math.pi * k
    for i in np.nonzero((np.diff(np.sign(x)) != 0) & (np.diff(k) == 0))[0]:
        t = x[i] / (x[i] - x[i + 1])
        m = mag[i] + t * (mag[i + 1] - mag[i])
        db = -20 * math.log10(m)
        if db > 0:
            up = min(up, db)
        else:
            down = max(down, db)
    return min(up, -down), pm


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(order=st.sampled_from([1, 2]), t1=st.floats(0.1, 5.0), t2=st.floats(0.05, 2.0), k=st.floats(0.2, 5.0),
       gm=st.floats(2.0, 12.0), pm=st.floats(20.0, 70.0))
def test_reported_feasible_designs_pass_an_independent_check(order, t1, t2, k, gm, pm):
    """Random stable first/second-order plants, random GM/PM specs: every design that tune reports
    feasible meets them by a dense-grid margin computation and is stable by np.roots (lam = 1)."""
    den = np.poly1d([t1, 1.0]) if order == 1 else np.poly1d([t1, 1.0]) * np.poly1d([t2, 1.0])
    expr = f"{k!r}/(({t1!r} s + 1)" + (f"({t2!r} s + 1))" if order == 2 else ")")
    p = problem(expr, kp=(0.0, 20.0), ki=(0.0, 20.0), constraints=[("gm_db", ">=", gm), ("pm_deg", ">=", pm)])
    r = tune(p, options=Options(max_evals=150, max_time_s=20))
    if not r.feasible:
        assert r.status != Status.SUCCESS
        return
    kp, ki = r.controller.kp, r.controller.ki
    assert r.controller.lam == 1.0
    # s D(s) + k (Kp s + Ki): every root in the open left half-plane
    char = np.poly1d([1.0, 0.0]) * den + k * np.poly1d([kp, ki])
    assert np.all(np.roots(char.coeffs).real < 0), (expr, kp, ki)
    gm_ind, pm_ind = _independent_margins(lambda s: k / den(s), kp, ki)
    assert gm_ind >= gm - 1e-3 and pm_ind >= pm - 1e-3, (expr, kp, ki, gm_ind, pm_ind)
    ev = r.certificate
    assert ev.values["pm_deg"] == pytest.approx(pm_ind, abs=1e-3) or (math.isinf(pm_ind) and math.isinf(ev.values["pm_deg"]))


def test_stable_point_scan_finds_no_design_that_cancels_the_plants_zero_at_the_origin():
    """G = s/(s^2 + s + 0.5): the reduced PI loop is stable iff Kp > -1 and Ki > -0.5 (Q = s^2 + (1+Kp) s + 0.5 + Ki),
    but every Ki != 0 puts the controller's pole on the plant's zero at s = 0: a hidden closed-loop pole at the
    origin, so no design of a box without Ki = 0 is internally stable (was: a design at Ki in (-0.5, -0.4) returned
    as stable, the u it drives ramping)."""
    from autotune.tune import _stable_point_scan

    g = FractionalTF.from_terms([(1.0, 1)], [(1.0, 2), (1.0, 1), (0.5, 0)])
    assert np.all(np.roots([1.0, 1.0 + 1.0, 0.5 - 0.45]).real < 0)  # (1, -0.45) is stable for the reduced loop
    assert not closed_loop_stability(loop(FOPID(1.0, -0.45, 1.0), g)).stable
    for box in (((0.0, 2.0), (-3.0, -0.4)), ((0.0, 2.0), (-3.0, -0.6))):
        found, tests = _stable_point_scan(g, 1.0, box)
        assert found is None and tests > 0


@pytest.mark.parametrize("solver", ["scipy:SLSQP", "nlopt:LN_COBYLA", "nlopt:LD_SLSQP"])
@pytest.mark.parametrize("plant", ["1/(s + 1)^3", "1/(s + 1)^5", "(1 - 0.5*s)/(s + 1)^3"])
def test_never_worse_than_a_feasible_point_the_search_visited(solver, plant):
    """The answer's certified objective is at most the best feasible search objective, to VISITED_BETTER (what
    the back-off from the bounds may cost is below it). Before the fix SLSQP ended on 1/(s+1)^3 under Ms <= 1.4 at
    ISE 2.0841 after visiting a feasible 2.0414 (a failed line search)."""
    from autotune.tune import VISITED_BETTER

    from benchmarks.amigo import problem as amigo_problem

    r = tune(amigo_problem(plant, 0.0, "pi"), solver)
    assert r.feasible and r.history, (r.status, r.notes)
    best_seen = min(f for _, f in r.history)
    assert r.objective <= best_seen * (1 + VISITED_BETTER), (r.objective, best_seen, r.notes)


@pytest.mark.parametrize("solver", [s for s in names() if _installed(s)])
def test_every_adapter_keeps_to_its_evaluation_budget(solver):
    """A solver comparison gives every run the same budget (compare-solvers --budget-evals): the exact
    evaluations an adapter makes stay within max_evals (casadi's ipopt, which counts iterations, within one
    iteration's 2 n + 2 more). Before: differential evolution made 383 of 60 (its population's constraints were
    not counted against the budget), DIRECT through AUGLAG 82, multistart 3055 of 1000 (each local run had the
    whole budget), ipopt 287."""
    from benchmarks.amigo import problem as amigo_problem

    plain = compile_problem(amigo_problem("1/(s + 1)^3", 0.0, "fopi"))
    r = get_solver(solver).solve(plain, plain.x0, Options(max_evals=60, max_time_s=30))
    slack = 2 * plain.n + 2 if solver.startswith("casadi") else 0
    assert r.nfev <= 60 + slack, (r.nfev, r.status)
