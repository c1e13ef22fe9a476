"""One job of a batch study: a strategy's controller on one (perturbed) plant, as one row of numbers.

Every number of a row comes from the certificate path (``evaluate(problem, c, "certify")``:
exact margins and Ms, ISE by Parseval over 0..inf, the other time-domain metrics from the
reference response (inverse Laplace, poles subtracted) sampled every 2 ms, or finer where the
loop's fastest mode needs it, over the problem's horizon). ``method`` says how the time-domain
metrics were produced (``reference ...`` or the fine ``stepping`` fallback the certificate uses
when the reference mode cannot take the loop); ``notes`` lists any metric that could not be
computed (NaN) and why.

Strategy kinds (``strategy.kind`` / ``strategy.spec``, see :data:`SPEC_KEYS`):

- ``tune``: :func:`autotune.tune.tune` on this plant (``family``, ``solver``, ``starts``, ``seed``,
  ``polish``); the row is its certificate. ``warm_start = "nominal"``: the strategy is tuned once on the
  nominal plant first (the same job as kind ``nominal``), and each case's tune starts from that optimum
  (``tune(..., warm_start=...)``: a local solver starts there alone when the search finds it feasible, else
  the SBL starts are evaluated too, as for a cold start); the row's notes say so. Every case starts from
  the same point, so the rows do not depend on the order in which the cases run.
- ``relay``: the problem's ``[relay]`` experiment on this plant (:func:`relay_test`), then the controller of
  ``rule`` (:data:`autotune.analysis.tuning_rules.RULE_NAMES` and ``PID_RULE_NAMES``, default
  ``ziegler_nichols``) from the describing-function Ku = 4h/(pi a) and the measured period. A relay that does not settle raises
  :class:`AnalysisError` (no controller: the runner stores the job as an error).
- ``fixed``: the given ``kp``, ``ki``, ``lam`` (default 1), ``kd`` (0), ``mu`` (1), ``tf_s`` (0: no filter).
- ``nominal``: ``design`` from :func:`nominal_design` (tuned once on the nominal plant).
- ``robust``: ``design`` from :func:`robust_design`: tuned once on the study's own cases as one plant set
  (``aggregate`` of the members' objectives, ``worst`` by default, see :data:`autotune.problem.AGGREGATES`;
  every constraint on every member; the search's time budget is the default one per member), then
  certified on each case as ``nominal`` is. Every case is a member, so a design the set's certificate calls
  feasible is feasible on every row, and the largest row objective is the set's worst member objective.
"""

from __future__ import annotations

import math
from typing import Mapping

from autotune.errors import AnalysisError, AutotuneError, ProblemFileError
from autotune.models.controllers import FOPID
from autotune.problem import FAMILIES, Problem

#: The time-domain and loop metrics of every row (problem metric names, units in the names).
ROW_METRICS = ("ise_setpoint", "iae_setpoint", "ise_load", "gm_db", "pm_deg", "ms", "u_peak_setpoint",
               "overshoot_pct", "settling_time_s")
#: What :func:`run_case` returns, in column order.
RESULT_FIELDS = ("strategy", "kp", "ki", "lam", "objective") + ROW_METRICS + (
    "stable", "feasible", "max_violation", "solver_status", "nfev", "relay_a", "relay_pu_s", "relay_ku",
    "method", "notes", "kd", "mu", "tf_s")
#: The fixed columns of runs.csv after ``case_id`` and the ``param_<name>`` columns, in order; ``status``,
#: ``error`` and ``wall_s`` are the runner's.
ROW_COLUMNS = ("strategy", "kp", "ki", "lam", "objective") + ROW_METRICS + (
    "stable", "feasible", "max_violation", "status", "solver_status", "error", "nfev", "wall_s",
    "relay_a", "relay_pu_s", "relay_ku", "method", "notes", "kd", "mu", "tf_s")
#: Column dtypes (pandas): the rest are float64.
INT_COLUMNS = ("case_id", "nfev")
BOOL_COLUMNS = ("stable", "feasible")
STR_COLUMNS = ("strategy", "status", "solver_status", "error", "method", "notes")

KINDS = ("tune", "relay", "fixed", "nominal", "robust")
#: The keys each strategy kind accepts (``None``: required).
SPEC_KEYS = {
    "tune": {"family": None, "solver": "nlopt:LN_COBYLA", "starts": 1, "seed": 0, "polish": None,
             "warm_start": "none"},
    "nominal": {"family": None, "solver": "nlopt:LN_COBYLA", "starts": 1, "seed": 0, "polish": None},
    "robust": {"family": None, "aggregate": "worst", "solver": "nlopt:LN_COBYLA", "starts": 1, "seed": 0,
               "polish": None},
    "relay": {"rule": "ziegler_nichols"},
    "fixed": {"kp": None, "ki": None, "lam": 1.0, "kd": 0.0, "mu": 1.0, "tf_s": 0.0},
}
_CERTIFY = "certify"
#: where a ``tune`` strategy's searches start: "none" (cold: the SBL starts), "nominal" (the strategy's own
#: optimum on the nominal plant, tuned once before the cases)
WARM_STARTS = ("none", "nominal")


def uses_nominal(strategy) -> bool:
    """Whether the strategy's case jobs need its nominal tune first (kind ``nominal``, or a ``tune`` warm-started
    from the nominal optimum)."""
    return strategy.kind == "nominal" or (strategy.kind == "tune" and
                                          dict(strategy.spec or {}).get("warm_start", "none") == "nominal")


def held_design(strategy) -> str | None:
    """The job a strategy's case jobs depend on: ``"nominal"`` (:func:`uses_nominal`), ``"robust"`` (its tune on
    the plant set of all cases) or None."""
    if uses_nominal(strategy):
        return "nominal"
    return "robust" if strategy.kind == "robust" else None


def _fail(strategy, key: str | None, msg: str):
    where = f"strategy {strategy.name!r}" + (f" {strategy.kind}.{key}" if key else "")
    raise ProblemFileError(f"{where}: {msg}")


def check_strategy(strategy) -> dict:
    """The strategy's spec with defaults filled in; ProblemFileError naming the key when it is not valid.

    (The study loader may call this, so a bad strategy is reported before any job runs.)"""
    from autotune.analysis.tuning_rules import PID_RULE_NAMES, RULE_NAMES
    from autotune.solvers import names as solver_names

    if strategy.kind not in KINDS:
        _fail(strategy, None, f"kind must be one of {', '.join(KINDS)}, got {strategy.kind!r}")
    spec = dict(strategy.spec or {})
    allowed = SPEC_KEYS[strategy.kind]
    for key in spec:
        if key not in allowed:
            _fail(strategy, key, f"unknown key (allowed: {', '.join(allowed)})")
    out = {k: spec.get(k, v) for k, v in allowed.items()}
    if strategy.kind in ("tune", "nominal", "robust"):
        if out["family"] is not None and out["family"] not in FAMILIES:
            _fail(strategy, "family", f"must be one of {', '.join(FAMILIES)}, got {out['family']!r}")
        for key in ("solver", "polish"):
            if out[key] is not None and out[key] not in solver_names():
                _fail(strategy, key, f"unknown solver {out[key]!r}; known: {', '.join(solver_names())}")
        for key, lo in (("starts", 1), ("seed", 0)):
            v = out[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < lo or (key == "starts" and v > 1000):
                _fail(strategy, key, f"expected an integer >= {lo}" + (" and <= 1000" if key == "starts" else "")
                      + f", got {v!r}")
        if strategy.kind == "tune" and out["warm_start"] not in WARM_STARTS:
            _fail(strategy, "warm_start", f"must be one of {', '.join(map(repr, WARM_STARTS))}, "
                                          f"got {out['warm_start']!r}")
        if strategy.kind == "robust":
            from autotune.problem import AGGREGATES

            if out["aggregate"] not in AGGREGATES:
                _fail(strategy, "aggregate", f"must be one of {', '.join(AGGREGATES)}, got {out['aggregate']!r}")
            for key in ("solver", "polish"):
                if (out[key] or "").split(":")[0] in ("casadi", "cvxpy"):
                    _fail(strategy, key, f"{out[key]!r} formulates one plant alone; a plant set needs a solver of "
                                         "f and g (nlopt, scipy, multistart)")
    elif strategy.kind == "relay":
        if out["rule"] not in RULE_NAMES + PID_RULE_NAMES:
            _fail(strategy, "rule", f"must be one of {', '.join(RULE_NAMES + PID_RULE_NAMES)}, got {out['rule']!r}")
    else:
        for key in ("kp", "ki", "lam", "kd", "mu", "tf_s"):
            v = out[key]
            if v is None:
                _fail(strategy, key, "required")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                _fail(strategy, key, f"expected a finite number, got {v!r}")
        try:
            FOPID(out["kp"], out["ki"], out["lam"], out["kd"], out["mu"], out["tf_s"])
        except AutotuneError as exc:
            _fail(strategy, None, str(exc))
    return out


def _tune(problem: Problem, spec: dict, warm_start=None):
    """tune() with the spec's settings (over a plant set, tune() gives the search the default wall-clock budget
    once per member)."""
    from autotune.tune import tune

    return tune(problem, spec["solver"], spec["family"], seed=spec["seed"], starts=spec["starts"],
                polish=spec["polish"], warm_start=warm_start)


def nominal_design(problem: Problem, strategy) -> dict:
    """kind ``nominal`` (or a ``tune`` with ``warm_start = "nominal"``): tune once on ``problem`` (the nominal
    plant), from a cold start; the design's ``kp, ki, lam, kd, mu, tf_s`` plus ``solver_status`` and ``nfev``."""
    spec = check_strategy(strategy)
    r = _tune(problem, spec)
    c = r.controller
    return {**c.as_dict(), "solver_status": r.status.value, "nfev": int(r.nfev)}


def robust_design(problem: Problem, strategy) -> dict:
    """kind ``robust``: tune once on ``problem``, whose plant set is the study's cases; the design as
    :func:`nominal_design` gives it, plus the set's certificate: its ``objective`` (the aggregate),
    ``worst_objective`` (the largest member objective), ``feasible``, ``max_violation`` and ``members``."""
    if problem.plant_set is None:
        raise ValueError(f"strategy {strategy.name!r}: kind 'robust' tunes over a plant set; the problem has none")
    spec = check_strategy(strategy)
    r = _tune(problem, spec)
    c, ev = r.controller, r.certificate
    return {**c.as_dict(), "solver_status": r.status.value, "nfev": int(r.nfev),
            "aggregate": spec["aggregate"], "objective": float(ev.objective),
            "worst_objective": max(float(m.objective) for m in ev.members), "feasible": bool(ev.feasible),
            "max_violation": float(ev.max_violation), "members": len(ev.members)}


#: setpoint-step metrics that y alone gives (e = r - y, the library's definition of e)
_FROM_Y = ("iae_setpoint", "overshoot_pct", "settling_time_s")


def _setpoint_from_y(problem: Problem, c: FOPID, cache: dict, with_u: bool) -> None:
    """The certificate's setpoint-step response (the reference mode on its grid, see
    :func:`autotune.evaluation.metric_value`) computing y (and u if asked) only: e = r - y exactly, so the
    inverse Laplace transform of E is not run a second time (half the cost of a row's extra metrics). When
    the reference mode cannot take the loop the cache stays empty and metric_value uses its own fallback."""
    import dataclasses

    from autotune.analysis.metrics import response_metrics
    from autotune.analysis.timeresp import check_reference, reference_response
    from autotune.evaluation import certify_step_s, peak_resampled

    g, horizon = problem.plant, problem.horizon_s
    try:
        resp = reference_response(g, c, "setpoint", horizon, certify_step_s(g, c, horizon),
                                  signals=("y", "u") if with_u else ("y",))
        resp = dataclasses.replace(resp, e=resp.r - resp.y)
        check_reference(resp)
        cache["setpoint"] = peak_resampled(g, c, horizon, resp, response_metrics(resp))  # as the certificate
    except AnalysisError:  # metric_value tries again its own way and says why a metric is NaN
        return


def row_metrics(problem: Problem, c: FOPID, ev=None) -> tuple[dict, str, list[str]]:
    """The row metrics of ``c`` on the problem's plant by the certificate path; (values, method, notes).

    ``ev``: the design's certificate (``evaluate(problem, c, "certify")``) when already computed. Metrics
    the problem itself names are taken from it; the others are computed by the same routines
    (:func:`autotune.evaluation.metric_value` at certification fidelity, one response cache)."""
    from autotune.evaluation import evaluate, metric_value

    if ev is None:
        ev = evaluate(problem, c, _CERTIFY)
    notes = list(ev.notes)
    if not ev.stable:
        return {m: math.nan for m in ROW_METRICS}, "closed loop unstable: no metrics", notes
    values, cache = {}, {}
    wanted = tuple(m for m in ROW_METRICS if m not in ev.values)
    if any(m in wanted for m in _FROM_Y):
        _setpoint_from_y(problem, c, cache, with_u="u_peak_setpoint" in wanted)
    for m in ROW_METRICS:
        if m in ev.values:
            values[m] = float(ev.values[m])
            continue
        try:
            values[m] = float(metric_value(m, problem, c, ev.margins, cache, _CERTIFY, wanted))
        except AutotuneError as exc:
            values[m] = math.nan
            notes.append(f"{m}: {' '.join(str(exc).split())}")
    steps = "; ".join(f"{w}: {cache[w].method}" for w in ("setpoint", "load") if w in cache)
    method = (f"certify: margins {ev.margins.method}, ISE by Parseval over 0..inf, time-domain metrics over "
              f"0..{problem.horizon_s:g} s sampled every <= 2 ms (the overshoot peak re-sampled 16x finer; settling "
              "time to the sample)"
              + (f"; {steps}" if steps else ""))
    return values, method, notes


def _row(strategy, problem: Problem, c: FOPID, ev, solver_status: str, nfev: int, relay=None,
         extra_notes=()) -> dict:
    values, method, notes = row_metrics(problem, c, ev)
    row = {"strategy": strategy.name, "kp": c.kp, "ki": c.ki, "lam": c.lam, "objective": float(ev.objective)}
    row.update(values)
    row.update({
        "stable": bool(ev.stable), "feasible": bool(ev.feasible), "max_violation": float(ev.max_violation),
        "solver_status": solver_status, "nfev": int(nfev),
        "relay_a": math.nan if relay is None else float(relay.a),
        "relay_pu_s": math.nan if relay is None else float(relay.pu_s),
        "relay_ku": math.nan if relay is None else float(relay.ku),
        "method": method, "notes": "; ".join(list(extra_notes) + notes + list(ev.reasons)),
        "kd": c.kd, "mu": c.mu, "tf_s": c.tf_s,
    })
    return row


def _warm_start(spec: dict, design: Mapping | None):
    """(the warm start for tune(), [note]) of a ``tune`` strategy: the nominal design when it asks for one."""
    if spec.get("warm_start", "none") != "nominal":
        return None, []
    if design is None or not all(isinstance(design.get(k), (int, float)) and math.isfinite(design[k])
                                 for k in ("kp", "ki", "lam")):
        return None, ["warm_start = 'nominal': no nominal design was given, cold start"]
    c = {k: float(design[k]) for k in ("kp", "ki", "lam", "kd", "mu") if isinstance(design.get(k), (int, float))}
    return c, ["warm start from the nominal optimum " + ", ".join(f"{k} = {v:.6g}" for k, v in c.items())]


def run_case(problem: Problem, strategy, design: Mapping | None = None) -> dict:
    """The result fields (:data:`RESULT_FIELDS`) of ``strategy`` on ``problem`` (one perturbed plant).

    ``design``: the strategy's nominal design (:func:`nominal_design`) for kind ``nominal`` (tuned here when
    None) and for a ``tune`` with ``warm_start = "nominal"`` (its warm start; a cold start when None); the
    robust design (:func:`robust_design`, required) for kind ``robust``.

    A design that misses the problem's constraints is a row with ``feasible = False``; an analysis that
    cannot answer raises (the runner stores the job with its error)."""
    from autotune.evaluation import evaluate

    spec = check_strategy(strategy)
    kind = strategy.kind
    if kind == "tune":
        warm, why = _warm_start(spec, design)
        r = _tune(problem, spec, warm)
        if warm is not None:
            from autotune.solvers import get_solver

            if any(n.startswith("warm start:") for n in r.notes):
                how = "the search started there alone (it finds it feasible on this plant)"
            elif "local" not in get_solver(spec["solver"]).capabilities or spec["starts"] > 1:
                how = "one of the starts (a global method, or several starts)"
            else:
                how = "not feasible on this plant at search fidelity: the cold (SBL) starts were evaluated with it"
            why = [f"{why[0]}: {how}"]
        return _row(strategy, problem, r.controller, r.certificate, r.status.value, r.nfev, extra_notes=why)
    if kind == "relay":
        from autotune.analysis.relay import RelaySettings, relay_test

        if not problem.relay:
            raise ProblemFileError(f"strategy {strategy.name!r}: the problem {problem.name!r} has no [relay] "
                                   "experiment (add a [relay] table to the problem file)")
        res = relay_test(problem.plant, RelaySettings(**dict(problem.relay)))
        rules = {**res.pi_rules, **res.derivative_rules}
        if not res.converged or spec["rule"] not in rules:
            why = res.reason if not res.converged else f"rule {spec['rule']!r} not available ({'; '.join(res.notes)})"
            raise AnalysisError(f"relay experiment gives no {spec['rule']} controller on this plant: {why}")
        c = rules[spec["rule"]]
        return _row(strategy, problem, c, evaluate(problem, c, _CERTIFY), "relay_converged", 0, relay=res)
    if kind == "fixed":
        c = FOPID(float(spec["kp"]), float(spec["ki"]), float(spec["lam"]), float(spec["kd"]), float(spec["mu"]),
                  float(spec["tf_s"]))
        return _row(strategy, problem, c, evaluate(problem, c, _CERTIFY), "fixed", 0)
    # nominal, robust: a design tuned once (on the nominal plant, on the set of all cases), held on this case
    if kind == "robust":
        if design is None:
            raise ValueError(f"strategy {strategy.name!r}: kind 'robust' needs its design (robust_design over "
                             "the study's cases)")
        d = dict(design)
    else:
        d = dict(design) if design is not None else nominal_design(problem, strategy)
    for key in ("kp", "ki", "lam"):
        if key not in d:
            raise ValueError(f"strategy {strategy.name!r}: the {kind} design lacks {key!r}")
    c = FOPID(float(d["kp"]), float(d["ki"]), float(d["lam"]))
    status = f"{kind} ({d['solver_status']})" if "solver_status" in d else kind
    why = []
    if kind == "robust" and "members" in d:
        why = [f"robust design over {d['members']} cases ({d['aggregate']}): set objective {d['objective']:.9g}, "
               + ("feasible on every case" if d["feasible"] else f"infeasible (max violation {d['max_violation']:.3g})")]
    return _row(strategy, problem, c, evaluate(problem, c, _CERTIFY), status, 0, extra_notes=why)


__all__ = ["ROW_COLUMNS", "RESULT_FIELDS", "ROW_METRICS", "SPEC_KEYS", "WARM_STARTS", "check_strategy",
           "held_design", "nominal_design", "robust_design", "row_metrics", "run_case", "uses_nominal"]
