"""The plain form of a tuning problem: unit-box variables, the objective f and the scaled constraints g.

What the solvers see (:class:`autotune.solvers.PlainProblem`): normalised variables in the unit box, constraint
values scaled by their bounds, closed-loop stability as a constraint of its own (minus the signed distance to the
stability boundary locus of the current lam, continuous across the boundary), and the search statistics the
tuner's verdicts read. Over a plant set the members' own objectives are kept too (``extras["member_f"]``: the
worst case as an epigraph, :mod:`autotune.epigraph`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autotune.errors import AnalysisError, ModelError
from autotune.evaluation import evaluate, stability_distance, stability_distance_gradient
from autotune.models.controllers import FOPID
from autotune.problem import Problem
from autotune.member_pool import MemberPool
from autotune.robust import combine, evaluate_set, member_problems
from autotune.search_gradient import metric_gradients
from autotune.solvers import PlainProblem
from autotune.solvers.base import forward_steps
from autotune.tune_starts import design_starts

BACKOFF = 1e-4


def evaluate_problem(problem: Problem, c: FOPID, fidelity: str, pool: MemberPool | None = None):
    """The problem's plant alone (an Evaluation), or every member of its plant set through ``pool``."""
    return evaluate(problem, c, fidelity) if problem.plant_set is None else evaluate_set(problem, c, fidelity, pool)


def _search_point(problem: Problem, c: FOPID, curves: dict, pool: MemberPool | None):
    """A search evaluation and the signed distance to the stability boundary (+ inside the stable region);
    over a plant set the least over its members."""
    if problem.plant_set is None:
        ev = evaluate(problem, c, "search")
        return ev, stability_distance(problem, c, ev.stable, curves)
    rows = (pool or MemberPool()).evaluate(member_problems(problem), c, "search", distance=True)
    return combine(problem, c, (e for e, _ in rows), "search"), min(d for _, d in rows)


@dataclass
class SearchStats:
    """What the search saw, for the tuner's verdicts (filled by the compiled problem's evaluations)."""

    evaluations: int = 0
    stable: int = 0
    #: (controller, message) of evaluations whose analysis raised an AnalysisError (infeasible there)
    errors: list = field(default_factory=list)
    #: controllers meeting every constraint with objective -inf (the problem is unbounded)
    unbounded: list = field(default_factory=list)
    #: (f, u) of the best search point meeting every constraint with a finite objective
    best: tuple | None = None
    #: the unit-box point of one design the search found unstable (its certificate is quick and exact)
    unstable: np.ndarray | None = None
    #: (f, u) of search points meeting every constraint, the best MAX_FEASIBLE_KEPT: the candidates the tuner
    #: certifies when the solver's answer fails its certificate (a search metric can be optimistic)
    feasible: list = field(default_factory=list)
    #: (evaluations so far, f) each time the best feasible search objective improved: the run's convergence
    #: history (solver comparisons draw data profiles from it)
    history: list = field(default_factory=list)


#: search points meeting every constraint kept for certification along the way
MAX_FEASIBLE_KEPT = 64


def _keep_feasible(stats: SearchStats, f: float, u: np.ndarray) -> None:
    if stats.best is None or f < stats.best[0]:
        stats.best = (f, u)
        stats.history.append((stats.evaluations, f))
    kept = stats.feasible
    if len(kept) < MAX_FEASIBLE_KEPT or f < kept[-1][0]:
        kept.append((f, u))
        kept.sort(key=lambda t: t[0])
        del kept[MAX_FEASIBLE_KEPT:]


def compile_problem(problem: Problem, pool: MemberPool | None = None) -> PlainProblem:
    """The plain form: unit-box variables, f = objective, g = [stability, scaled constraints, finite objective].

    A parameter whose bounds are equal is fixed: it is not a variable of the plain problem (the
    solver never sees it) and every controller built from a plain point carries its value exactly.
    A design whose analysis raises an AnalysisError, an unstable one, or one whose objective is not
    a finite number (ISE = inf without integral action, IAE = NaN) is infeasible in g; its f is
    above every finite objective seen so far (no fixed cap that a real objective could exceed).
    """
    d = problem.design
    lo_all = np.array([b[1] for b in d.bounds])
    hi_all = np.array([b[2] for b in d.bounds])
    free = hi_all > lo_all
    names = tuple(n for n, f in zip(d.names, free) if f)
    lo, hi = lo_all[free], hi_all[free]
    fixed = dict(d.fixed)
    fixed.update({n: float(a) for n, a, b in d.bounds if not b > a})
    scales = [max(abs(k.bound), 1.0) for k in problem.constraints]
    # search-fidelity values differ from the certificate's by up to ~1e-4 relative (peak |u| on a 5 ms grid
    # against the reference on a 2 ms one): aim inside by BACKOFF of each bound
    backoff = [BACKOFF * s for s in scales]
    n_g = 2 + len(scales)
    cache: dict[bytes, tuple[float, np.ndarray]] = {}
    designs: dict[bytes, tuple] = {}   # (controller, Evaluation) of the cached points with a finite objective
    curves_by_lam: dict = {}
    stats = SearchStats()
    worst = [0.0]  # the largest finite |objective| seen

    def physical(u):
        """The full parameter vector (``d.names`` order) at unit-box point ``u`` of the free ones."""
        x = lo_all.copy()
        x[free] = np.minimum(lo + np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * (hi - lo), hi)
        return x

    def evaluate_unit(u):
        key = np.asarray(u, dtype=float).tobytes()
        if key in cache:
            return cache[key]
        c = d.controller(physical(u))
        stats.evaluations += 1
        try:
            ev, dist = _search_point(problem, c, curves_by_lam, pool)
        except ArithmeticError as exc:  # AnalysisError, or an overflow inside an analysis: infeasible here
            stats.errors.append((c, str(exc) if isinstance(exc, AnalysisError) else f"{type(exc).__name__}: {exc}"))
            out = (2.0 * worst[0] + 1.0, np.ones(n_g))
        else:
            if not ev.stable:
                out = (2.0 * worst[0] + 1.0, np.array([-dist] + [1.0] * len(scales) + [1.0]))
                if stats.unstable is None:
                    stats.unstable = np.asarray(u, dtype=float).copy()
            else:
                stats.stable += 1
                g = [float(np.clip((gi + b) / s, -1e3, 1e3)) for gi, b, s in zip(ev.g, backoff, scales)]
                met = all(gi <= 0 for gi in ev.g)
                if math.isfinite(ev.objective):
                    f = float(ev.objective)
                    worst[0] = max(worst[0], abs(f))
                    out = (f, np.array([-dist] + g + [-1.0]),
                           None if problem.plant_set is None else np.array([m.objective for m in ev.members]))
                    if met and dist >= 0:
                        _keep_feasible(stats, f, np.asarray(u, dtype=float).copy())
                    designs[key] = (c, ev)
                else:
                    if ev.objective == -math.inf and met:
                        stats.unbounded.append(c)
                    out = (2.0 * worst[0] + 1.0, np.array([-dist] + g + [1.0]))
        if len(cache) > 256:
            cache.clear()
            designs.clear()
        if len(out) == 2:  # no finite objective here: every member's is the penalty f
            out = out + (None,)
        cache[key] = out
        return out

    def jac(u):
        """``(df/du, dg/du)`` at the unit-box point ``u`` from the metrics' own gradients
        (:mod:`autotune.search_gradient`; the distance to the stability boundary's from its nearest point,
        :func:`stability_distance_gradient`), or None where those do not apply: the solver then differences f, g."""
        u = np.asarray(u, dtype=float)
        if problem.plant_set is not None or not np.all((u >= 0.0) & (u <= 1.0)):
            return None
        key = u.tobytes()
        _, g, _ = evaluate_unit(u)
        if key not in designs:   # unstable, an analysis error, a non-finite objective: no gradient form
            return None
        c, ev = designs[key]
        span = hi - lo
        steps = tuple(float(v) for v in forward_steps(u, np.ones(u.size)) * span)   # finite_difference_gradient's
        grads = metric_gradients(problem, ev, names, steps)
        if grads is None:
            return None
        df = sum(w * grads[m] for m, w in problem.objective_parts() if w != 0) * span
        dg = np.zeros((n_g, len(names)))
        dd = stability_distance_gradient(problem, c, curves_by_lam)
        if dd is not None:
            dg[0] = -dd[[("kp", "ki", "lam").index(p) for p in names]]
        else:   # forward differences (the same steps)
            for i, (p, h) in enumerate(zip(names, steps)):
                moved = d.replaced(c, **{p: getattr(c, p) + h})
                dg[0, i] = (g[0] + stability_distance(problem, moved, True, curves_by_lam if p != "lam" else {})) / -h
        dg[0] *= span
        for j, (k, sc) in enumerate(zip(problem.constraints, scales)):
            if abs(g[1 + j]) < 1e3:   # (a clipped value is constant nearby)
                dg[1 + j] = (grads[k.metric] if k.op == "<=" else -grads[k.metric]) / sc * span
        return np.asarray(df, dtype=float), dg

    def member_f(u):
        """Each member's objective at ``u`` (the plant's alone without a set; the penalty f where not finite)."""
        f, _, per = evaluate_unit(u)
        return np.full(1 if problem.plant_set is None else len(problem.plant_set), f) if per is None else per

    # structured, plain data for formulation-based solvers (casadi, cvxpy): the plant on a
    # frequency grid, the specification by metric name, and the unit-box mapping
    n0, d0, _ = problem.plant.split_delay()
    from autotune.analysis.frequency import analysis_band

    w_lo, w_hi = analysis_band(n0, d0, extra=[1.0])
    w = np.geomspace(max(w_lo, 1e-4), min(w_hi, 1e6), 600)
    plant = problem.plant
    geo: dict = {}

    def geometric_starts() -> list:
        """Unit-box starts from the SBL's labelled stable cells (:func:`autotune.tune_starts.design_starts`),
        computed once, best guess first; empty when the geometry gives none."""
        if "u" not in geo:
            try:
                found, why = design_starts(problem)
            except (AnalysisError, ModelError, ArithmeticError) as exc:
                found, why = [], [f"no SBL starts: {exc}"]
            geo["starts"], geo["notes"] = found, why
            geo["u"] = [np.clip([(getattr(st.controller, n) - a) / (b - a) for n, a, b in zip(names, lo, hi)], 0.0, 1.0)
                        for st in found]
        return [u.copy() for u in geo["u"]]

    extras = {
        "member_f": member_f,
        "n_members": 1 if problem.plant_set is None else len(problem.plant_set),
        "aggregate": None if problem.plant_set is None else problem.plant_set.aggregate,
        "physical": physical,
        "stats": stats,
        "starts": geometric_starts,
        "starts_info": geo,
        "backoff": backoff,  # per constraint, in its units; the tuner raises one where the certificate disagrees
        "clear_cache": cache.clear,
        "pool": pool,  # a plant set's member evaluations (parallel, cached), or None
        "frequency": {"w_rad_s": w, "G_jw": plant.freqresp(w)},
        "plant": {"num_terms": tuple((t.coef, t.order, t.delay_s) for t in plant.num.terms),
                  "den_terms": tuple((t.coef, t.order, t.delay_s) for t in plant.den.terms),
                  "freqresp": plant.freqresp},
        "spec": {
            "names": names, "lo": lo, "hi": hi, "fixed": fixed,
            "objective_terms": problem.objective_parts(),
            "constraints": [(k.metric, k.op, k.bound, sc) for k, sc in zip(problem.constraints, scales)],
            "backoff": BACKOFF,
        },
        "g_layout": (["stability: -(signed distance to the SBL boundary)"] + [str(k) for k in problem.constraints]
                     + ["objective finite: -1 when it is a number, +1 when not (inf, NaN)"]),
    }
    return PlainProblem(
        names=names, lb=np.zeros(len(lo)), ub=np.ones(len(lo)),
        f=lambda u: evaluate_unit(u)[0], g=lambda u: evaluate_unit(u)[1], jac=jac,
        n_constraints=n_g, x0=np.full(len(lo), 0.5), extras=extras,
    )
