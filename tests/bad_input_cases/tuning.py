"""Bad-input cases of the tuner (issue 7, class 6): never a wrong "success".

Each valid edge problem has its right answer derived independently (the closed-form ISE of
1/(s+1) under PI, ISE = (Ki + 1)/(2 Ki (1 + Kp)); lam <= 1/2 makes the error decay like t^-lam,
so ISE diverges; a PI cannot stabilise e^{-2s}/(s - 1), dead time / time constant 2 > 1). Each
case failed on the code before the fix (noted where the old failure was an exception).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

from tests.bad_input_cases import Case, cli_case, raises_case, value_case

SMALL = dict(max_evals=200, max_time_s=15)


def _problem(expr="1/(s + 1)", family="pi", kp=(0.0, 2.0), ki=(0.5, 4.0), lam=None, objective="ise_setpoint",
             constraints=(), terms=None, horizon_s=None, delay_s=None, **controller):
    d = {"schema": "autotune.problem/1", "name": "t", "plant": {"expr": expr},
         "controller": {"family": family, "kp": list(kp), "ki": list(ki), **controller},
         "objective": {"terms": [list(t) for t in terms]} if terms else {"metric": objective},
         "constraints": [{"metric": m, "op": op, "bound": b} for m, op, b in constraints]}
    if lam is not None:
        d["controller"]["lam"] = list(lam)
    if horizon_s is not None:
        d["evaluation"] = {"horizon_s": horizon_s}
    if delay_s is not None:
        d["plant"]["delay_s"] = delay_s
    return d


def _load(**kw):
    from autotune.io.problem_file import load_problem_dict

    return load_problem_dict(_problem(**kw))


def _tune(solver="nlopt:LN_COBYLA", max_evals=200, **kw):
    from autotune.solvers import Options
    from autotune.tune import tune

    return tune(_load(**kw), solver, options=Options(max_evals=max_evals, max_time_s=15))


def _corner_ise(kp, ki):
    return (ki + 1) / (2 * ki * (1 + kp))


def _close(a, b, rel):
    return abs(a - b) <= rel * abs(b)


def _not_a_success(r, *words):
    """Not feasible, status not success, and the certificate says why (every word in some reason)."""
    assert not r.feasible and r.status.value != "success", (r.status, r.controller, r.objective)
    for w in words:
        assert any(w in why for why in r.certificate.reasons), (w, r.certificate.reasons)
    return True


def _fixed_lam_06():
    """lam = [0.6, 0.6]: ISE decreases with both gains, so the optimum is the box corner (2, 4) at lam 0.6
    (before: lam moved to 0.746 inside [0.6, 1.6])."""
    from autotune.analysis.metrics import ise_parseval
    from autotune.models import FOPID

    r = _tune(family="fopi", lam=(0.6, 0.6), max_evals=500)
    c = r.controller
    assert c.lam == 0.6 and r.feasible, c
    if r.status.value == "success":
        corner = ise_parseval(_load().plant, FOPID(2.0, 4.0, 0.6))
        assert _close(r.objective, corner, 1e-4), (c, r.objective, corner)
    return True


def _analysis_error_counted():
    import autotune.plain_form as plain_form
    import autotune.tune as tune_mod
    from autotune.errors import AnalysisError

    real = plain_form.evaluate
    raised = []

    def flaky(problem, c, fidelity="certify"):
        if fidelity == "search" and c.ki < 1.0:
            raised.append(c.ki)
            raise AnalysisError("could not bound the characteristic function near s = 0")
        return real(problem, c, fidelity)

    plain_form.evaluate = flaky  # this runs in a forked child: the patch dies with it
    from autotune.solvers import Options

    # the SBL starts lie near the optimum (Ki = 4): a warm start at small Ki makes the search meet the error
    r = tune_mod.tune(_load(ki=(0.0, 4.0)), options=Options(max_evals=200, max_time_s=15),
                      warm_start={"kp": 1.0, "ki": 0.5})
    assert raised and r.feasible and _close(r.objective, 5 / 24, 1e-3), (r.controller, r.objective)
    assert any(f"{len(raised)} of " in n and "analysis error" in n for n in r.notes), r.notes
    assert r.objective == real(_load(ki=(0.0, 4.0)), r.controller, "certify").objective
    return True


def _plain_g_flags_infinite_objective():
    import numpy as np

    from autotune.tune import compile_problem

    plain = compile_problem(_load(ki=(0.0, 4.0), constraints=[("pm_deg", ">=", 179.0)]))
    u = np.array([0.25, 0.0])  # Kp = 0.5, Ki = 0: stable, PM = inf, ISE = inf
    g = plain.g(u)
    assert np.max(g) > 0 and math.isfinite(plain.f(u)), g
    return True


def _evaluation_infinite_objective():
    from autotune.evaluation import evaluate
    from autotune.models import pi

    ev = evaluate(_load(ki=(0.0, 4.0)), pi(0.5, 0.0))
    assert ev.stable and ev.objective == math.inf and not ev.feasible
    assert any("objective is inf" in why for why in ev.reasons), ev.reasons
    return True


def _api_negative_weight():
    from autotune.problem import Problem

    p = _load()
    return Problem("t", p.plant, "", p.design, "x", (), objective_terms=(("iae_setpoint", -2.0),))


_UNSTABLE_TOML = """schema = "autotune.problem/1"
name = "unstabilisable"
[plant]
expr = "1/(s - 1)"
delay_s = 2.0
[controller]
family = "pi"
kp = [0.0, 10.0]
ki = [0.0, 10.0]
[objective]
metric = "ise_setpoint"
"""

_FOPID_TOML = """schema = "autotune.problem/1"
name = "fopid"
[plant]
expr = "1/(s + 1)"
[controller]
family = "fopid"
[objective]
metric = "ise_setpoint"
"""


def _file_cli_case(id: str, text: str, args: tuple, **kw) -> Case:
    path = Path(tempfile.gettempdir()) / f"autotune-bad-input-{id}.toml"
    inner = cli_case(id, ["tune", str(path), *args], **kw)

    def run():
        path.write_text(text, encoding="utf-8")
        inner.run()

    return Case(id, run, timeout_s=inner.timeout_s, memory_mb=inner.memory_mb)


def _raises_problem_file(id, match, **kw):
    from autotune.errors import ProblemFileError

    return raises_case(id, lambda: _load(**kw), ProblemFileError, match, timeout_s=20)


def _raises_model(id, fn, match):
    from autotune.errors import ModelError

    return raises_case(id, fn, ModelError, match, timeout_s=20)


CASES = [
    # fixed parameters (equal bounds) stay fixed; before: span 1, lam moved (0.82 "feasible", or past 2)
    value_case("tune-fixed-lam-0.6-optimum-at-the-corner", _fixed_lam_06, lambda ok: ok, timeout_s=20),
    value_case("tune-fixed-lam-1.5-stays-in-range", lambda: _tune(family="fopi", lam=(1.5, 1.5)),
               lambda r: r.controller.lam == 1.5 and r.feasible, timeout_s=20),  # before: ModelError lam 2.43
    value_case("tune-fixed-lam-0.5-ise-diverges", lambda: _tune(family="fopi", lam=(0.5, 0.5)),
               lambda r: r.controller.lam == 0.5 and _not_a_success(r, "objective is inf"), timeout_s=20),
    value_case("tune-fixed-kp-optimum-on-ki-bound", lambda: _tune(kp=(1.0, 1.0)),
               lambda r: r.controller.kp == 1.0 and _close(r.controller.ki, 4.0, 1e-4)
               and _close(r.objective, _corner_ise(1.0, r.controller.ki), 1e-9),
               timeout_s=20),
    value_case("tune-every-parameter-fixed", lambda: _tune(family="fopi", kp=(1.0, 1.0), ki=(2.0, 2.0), lam=(1.0, 1.0)),
               lambda r: (r.controller.kp, r.controller.ki, r.controller.lam) == (1.0, 2.0, 1.0) and r.nfev == 0
               and _close(r.objective, 3 / 8, 1e-9), timeout_s=20),
    value_case("tune-fixed-lam-global-solver",
               lambda: _tune("scipy:differential_evolution", family="fopi", lam=(1.0, 1.0)),
               lambda r: r.controller.lam == 1.0 and r.feasible, timeout_s=20),
    # a non-finite objective is never feasible; before: inf -> 1e3 beat the finite ISEs (> 1000)
    value_case("tune-infinite-ise-not-a-success", lambda: _tune("scipy:SLSQP", ki=(0.0, 4.0),
                                                                constraints=[("pm_deg", ">=", 179.0)]),
               lambda r: (math.isfinite(r.objective) and r.certificate.values["pm_deg"] >= 179.0) if r.feasible
               else _not_a_success(r), timeout_s=20),
    value_case("tune-plain-g-flags-infinite-objective", _plain_g_flags_infinite_objective, lambda ok: ok, timeout_s=20),
    value_case("tune-evaluation-infinite-objective", _evaluation_infinite_objective, lambda ok: ok, timeout_s=20),
    value_case("tune-nlopt-slsqp-no-raw-error", lambda: _tune("nlopt:LD_SLSQP", ki=(0.0, 4.0),
                                                              constraints=[("pm_deg", ">=", 179.0)]),
               lambda r: r.status.value != "success" or r.feasible, timeout_s=20),  # before: nlopt runtime_error
    # NaN anywhere: not feasible, and the certificate says why; before: IAE = nan "feasible", success
    value_case("tune-horizon-1e9-nan-not-feasible",
               lambda: _tune(objective="iae_setpoint", horizon_s=1e9, max_evals=40),
               lambda r: _not_a_success(r, "iae_setpoint"), timeout_s=20),
    # one evaluation's AnalysisError is an infeasible point, counted; before: it aborted the run
    value_case("tune-analysis-error-is-an-infeasible-point", _analysis_error_counted, lambda ok: ok, timeout_s=20),
    # no PI stabilises e^{-2s}/(s-1); before: AnalysisError from one evaluation
    value_case("tune-unstabilisable-plant-status",
               lambda: _tune(expr="1/(s - 1)", kp=(0.0, 10.0), ki=(0.0, 10.0), delay_s=2.0, max_evals=150),
               lambda r: r.status.value == "no_stabilising_design" and not r.certificate.stable
               and any(n.startswith("no stabilising design in the box") for n in r.notes), timeout_s=20),
    # L = 0.95 < 1: PI-stabilisable, but only in a sliver (Kp ~ 1..1.1, Ki < 0.003); the SBL scan finds it
    value_case("tune-thin-stable-region-found",
               lambda: _tune(expr="1/(s - 1)", kp=(0.0, 20.0), ki=(0.0, 20.0), delay_s=0.95, max_evals=100),
               lambda r: r.certificate.stable and r.feasible and 1.0 < r.controller.kp < 1.1
               and 0 < r.controller.ki < 3e-3, timeout_s=20),
    _file_cli_case("tune-cli-unstabilisable-plant", _UNSTABLE_TOML, (), exit=0,
                   stdout=r"(?s)no stabilising design in the box.*status no_stabilising_design", timeout_s=20),
    # an unknown family: rejected at load time naming the key and the families (before issue 11, fopid was: accepted
    # by the schema, then ImproperLoopError)
    _raises_problem_file("tune-unknown-family-rejected-at-load", r"controller\.family: .*fopi, pi, pid, fopid",
                         family="pd"),
    _raises_problem_file("tune-kd-key-rejected", r"controller\.kd: family 'fopi' has no derivative action.*fopid",
                         family="fopi", kd=[0.0, 1.0]),
    _raises_problem_file("tune-pid-mu-fixed", r"controller\.mu: family 'pid' fixes mu = 1", family="pid",
                         mu=[0.5, 1.5]),
    _raises_problem_file("tune-filter-both-rejected", r"controller\.tf_s: give filter_n .* or tf_s", family="pid",
                         filter_n=10, tf_s=0.01),
    _raises_problem_file("tune-filter-tf-s-negative-rejected",
                         r"controller\.tf_s: must be 0 \(the ideal derivative\) or in \[1e-100, 1e\+100\] s, got -0\.01",
                         family="pid", tf_s=-0.01),
    _raises_problem_file("tune-filter-n-zero-rejected", r"controller\.filter_n: must be in \(0, 1e6\]", family="pid",
                         filter_n=0),
    # fopid on 1/(s + 1), min ISE alone: a certified design that runs away along the box (said so), exit 0
    _file_cli_case("tune-cli-fopid-runaway", _FOPID_TOML, (), exit=0,
                   stdout=r"(?s)family fopid.*feasible True.*degenerate: the optimum runs away", timeout_s=40),
    _raises_model("tune-designspace-unknown-family-rejected",
                  lambda: __import__("autotune.problem", fromlist=["DesignSpace"]).DesignSpace(
                      "pd", (("kp", 0, 1), ("kd", 0, 1))),
                  r"fopi, pi, pid, fopid"),
    # maximising a cost is unbounded: rejected at load time (file and API); before: "success"
    _raises_problem_file("tune-negative-ise-weight-rejected", r"objective\.terms\[0\]\[1\]: .*ise_setpoint.*unbounded",
                         terms=[("ise_setpoint", -1.0)]),
    _raises_model("tune-negative-weight-api-rejected", _api_negative_weight, r"iae_setpoint.*unbounded"),
    # maximising a margin that reaches +inf: "unbounded", not a feasible success with objective -inf
    value_case("tune-unbounded-gm-objective", lambda: _tune(terms=[("gm_db", -1.0)]),
               lambda r: r.status.value == "unbounded" and r.objective == -math.inf and not r.feasible
               and any(n.startswith("unbounded") for n in r.notes), timeout_s=20),
    # the delay margin is finite for Ki > 0 and +inf at Ki = 0 (no crossover); before: DIRECT "success", -883
    value_case("tune-unbounded-delay-margin-on-the-bound",
               lambda: _tune("nlopt:GN_ORIG_DIRECT", kp=(0.0, 0.5), ki=(0.0, 1.0), terms=[("delay_margin_s", -1.0)]),
               lambda r: r.status.value == "unbounded" and r.controller.ki == 0.0 and r.objective == -math.inf,
               timeout_s=20),
]
