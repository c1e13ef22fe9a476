"""Tuning: compile a problem to a plain one, run a solver, and certify the answer independently.

The solver sees normalised variables in the unit box and constraint values scaled by
their bounds. Closed-loop stability is a constraint of its own: minus the signed
distance to the stability boundary locus of the current lam (continuous across the
boundary). Whatever the solver says, ``tune`` re-evaluates its point with the exact
analysis at certification fidelity and reports feasibility from that alone.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from autotune.analysis.threads import blas_single_threaded
from autotune import epigraph
from autotune.errors import AnalysisError, ModelError
from autotune.evaluation import Evaluation
from autotune.models.controllers import FOPID
from autotune.problem import (DEFAULT_BOUNDS, DEFAULT_FILTER_N, DERIVATIVE_FAMILIES, FAMILIES, PARAMETERS, DesignSpace,
                              Problem)
from autotune.member_pool import MemberPool
from autotune.solvers import Options, PlainProblem, SolverResult, Status, get_solver
from autotune.solvers.multistart import starting_points
from autotune.plain_form import (BACKOFF, SearchStats, compile_problem,  # noqa: F401 (re-exported)
                                  evaluate_problem)
from autotune.tune_starts import (_stable_cell, _stable_point_scan,  # noqa: F401 (tests import it from here)
                                  local_starts, warm_unit_point)

#: certificates spent on search points that met every constraint, when the solver's answer fails its own
MAX_EXTRA_CERTIFICATES = 8

def with_family(problem: Problem, family: str | None) -> Problem:
    """The problem with its design space switched to ``family`` (:data:`autotune.problem.FAMILIES`), the same
    bounds for the parameters both families tune, the defaults of a problem file for the others."""
    if family is None or family == problem.design.family:
        return problem
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    d = problem.design
    bounds = tuple((name, *(d.bound_of(name) if name in d.names else DEFAULT_BOUNDS[name]))
                   for name in PARAMETERS[family])
    fixed = tuple((n, 1.0) for n in ("lam", "mu") if n not in PARAMETERS[family])
    filt = d.derivative_filter if d.family in DERIVATIVE_FAMILIES else ("n", DEFAULT_FILTER_N)
    return dataclasses.replace(problem, design=DesignSpace(family, bounds, fixed, filt))


@dataclass(frozen=True)
class TuningResult:
    """A tuned controller and everything the certificate found about it."""

    problem: str
    family: str
    controller: FOPID
    certificate: Evaluation
    solver: str
    status: Status
    nfev: int
    wall_s: float
    active_constraints: tuple[str, ...]
    at_bound: tuple[str, ...]
    runaway: tuple[str, ...]
    notes: tuple[str, ...] = field(default=())
    horizon_s: float = 20.0
    #: search-fidelity evaluations of the whole run (starts, solver, restarts); ``nfev`` counts the solver's
    evaluations: int = 0
    #: (evaluations so far, best search objective meeting every constraint) at each improvement
    history: tuple = ()

    @property
    def feasible(self) -> bool:
        return self.certificate.feasible

    @property
    def objective(self) -> float:
        return self.certificate.objective

    def as_dict(self, objective_metric: str | None) -> dict:
        ev = self.certificate
        out = {
            "problem": self.problem, "family": self.family,
            "controller": self.controller.as_dict(),
            "objective": {"metric": objective_metric, "value": ev.objective},
            "margins": None if ev.margins is None else ev.margins.as_dict(),
            "metrics": dict(ev.values),
            "metrics_horizon_s": {"time_domain": self.horizon_s, "ise": math.inf},
            "stable": ev.stable, "feasible": ev.feasible, "max_violation": ev.max_violation,
            "active_constraints": list(self.active_constraints), "at_bound": list(self.at_bound),
            "infeasible_reasons": list(ev.reasons),
            "runaway": list(self.runaway), "solver": self.solver, "status": self.status.value,
            "nfev": self.nfev, "evaluations": self.evaluations, "wall_s": self.wall_s, "notes": list(self.notes),
        }
        if hasattr(ev, "members"):  # a plant set: each member's own certificate
            out["objective"]["aggregate"] = ev.aggregate
            out["members"] = ev.members_dict()
        return out


def _certify(problem: Problem, c: FOPID, pool: MemberPool | None = None) -> tuple[Evaluation, tuple[str, ...]]:
    ev = evaluate_problem(problem, c, "certify", pool)
    active = tuple(str(k) for k, g in zip(problem.constraints, ev.g)
                   if math.isfinite(g) and abs(g) <= 1e-3 * max(abs(k.bound), 1.0))
    return ev, active


def _bound_analysis(problem: Problem, c: FOPID, ev: Evaluation,
                    pool: MemberPool | None = None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Parameters on a bound, and those where the objective keeps improving past it (a runaway).

    A fixed parameter (equal bounds) is neither: the user fixed it."""
    d = problem.design
    at, runaway = [], []
    for name, lo, hi in d.bounds:
        if not hi > lo:
            continue
        v = getattr(c, name)
        span = hi - lo
        for side, b in (("lower", lo), ("upper", hi)):
            if abs(v - b) <= 1e-6 * span:
                at.append(f"{name} at its {side} bound {b:g}")
                step = (-1 if side == "lower" else 1) * 0.02 * span
                if side == "lower" and b + step < (0.0 if name in ("kp", "ki") else 1e-6):
                    continue
                if name == "lam" and not 0.0 < b + step < 2.0:
                    continue
                pushed = d.replaced(c, **{name: b + step})
                try:
                    ev2 = evaluate_problem(problem, pushed, "certify", pool)
                except Exception:
                    continue
                if ev.feasible and ev2.feasible and ev2.objective < ev.objective * (1 - 1e-6):
                    runaway.append(f"{name}: the objective keeps improving past the {side} bound "
                                   f"({ev.objective:.6g} -> {ev2.objective:.6g} at {name} = {b + step:g})")
    return tuple(at), tuple(runaway)


def _margin_probes(problem: Problem, c: FOPID) -> list[FOPID]:
    """Where a maximised margin can jump to +inf (the objective to -inf) though the search saw finite values:
    a crossover disappears only on a set of measure zero, such as Ki = 0. ``c`` with each parameter that is
    within 1e-6 of the box span of a bound put on it exactly; then ``c`` with one parameter on each of its
    bounds; then ``c`` with Ki = 0 when the box holds it."""
    d = problem.design
    free = [(n, lo, hi) for n, lo, hi in d.bounds if hi > lo]
    snapped = {}
    for name, lo, hi in free:
        v = getattr(c, name)
        for b in (lo, hi):
            if v != b and abs(v - b) <= 1e-6 * (hi - lo):
                snapped[name] = b
    out = [d.replaced(c, **snapped)] if snapped else []
    out += [d.replaced(c, **{name: b}) for name, lo, hi in free for b in (lo, hi) if getattr(c, name) != b]
    if any(n == "ki" and lo < 0.0 < hi for n, lo, hi in free):
        out.append(d.replaced(c, ki=0.0))
    return out


#: restarts of a local solver from its own answer while they improve it (each a fresh trust region)
LOCAL_RESTARTS = 4


def _scaled_steps(plain: PlainProblem, u0, opts: Options, fraction: float = 0.3) -> Options:
    """A first step of each gain sized to its start (``fraction`` of its unit-box value, in [1e-4, 0.1]; lam
    ``fraction``/6; a warm start takes 0.1, the SBL starts 0.3) unless the caller
    set one: the designs of a [0, 100] box often sit at gains ~0.05 (unit 5e-4), where a step sized to the box
    leaves the region and one sized by the solver's default from the bound next to it does not move at all."""
    if opts.initial_step is not None:
        return opts
    u0 = np.asarray(u0, dtype=float)
    step = [float(np.clip(fraction * u, 1e-4, 0.1)) if n in ("kp", "ki") else fraction / 6
            for n, u in zip(plain.names, u0)]
    return dataclasses.replace(opts, initial_step=tuple(step))


#: first-step fractions of the reruns from the best feasible search point (a local run that ended infeasible,
#: or on its own start)
FEASIBLE_RERUN_STEPS = (0.1, 0.03)


def _rerun_from_feasible(s, plain: PlainProblem, stats: SearchStats, r, u0, opts: Options):
    """``(answer, evaluations)``: a local run that ended outside the constraints (at search fidelity), or that
    returned its start ``u0`` (no feasible point better than it seen), is run again from the best search point
    that met them, with a smaller first step each time (FEASIBLE_RERUN_STEPS). COBYLA's linear models of a kinked
    constraint (max|S| with dead time) can step out of the feasible set and stall outside it: on
    e^-s/(0.05 s + 1) under Ms <= 1.4 (the AMIGO batch's P1, T = 0.05) the FO-PI run from the SBL start
    (ISE 1.4919) stalled at Ms = 1.453 and returned the start, 4 % above the multistart reference; rerun at a
    third of the step it ends feasible at 1.42747."""
    if "local" not in s.capabilities:
        return r, 0
    extra = 0
    for fraction in FEASIBLE_RERUN_STEPS:
        # "returned its start": within the solver's own step tolerance of it, not bit-equal (the unit-box round
        # trip moves it by an ulp: on P2_T=100 under Ms <= 1.4 the FO-PI run that stalled outside the constraints
        # returned its SBL start 2e-18 off it, was taken for an answer, 3.6 % above the best any solver found)
        moved = bool(np.all(np.isfinite(r.x))) and float(np.max(np.abs(np.asarray(r.x, dtype=float) - u0),
                                                              initial=0.0)) > opts.xtol_abs
        done = moved and np.all(plain.g(r.x) <= 1e-9)
        if stats.best is None or done:
            break
        u0 = np.asarray(stats.best[1], dtype=float)
        again = epigraph.solve(s, plain, u0, _scaled_steps(plain, u0, opts, fraction))
        extra += again.nfev
        r = dataclasses.replace(again, nfev=r.nfev + again.nfev)
    return r, extra


#: reruns of the search with a back-off raised where the certificate rejected the search's answer
MAX_RECALIBRATIONS = 2


def _recalibrate(problem: Problem, plain: PlainProblem, c: FOPID, cert: Evaluation, notes: list) -> bool:
    """Raise the back-off of each constraint the certificate finds violated at ``c`` while the search found it
    met or less violated, by 1.1 times the disagreement there; False when no constraint is of that kind."""
    if not cert.stable:
        return False
    try:
        ev = evaluate_problem(problem, c, "search", plain.extras.get("pool"))
    except ArithmeticError:
        return False
    backoff, raised = plain.extras["backoff"], []
    for i, (k, gc, gs) in enumerate(zip(problem.constraints, cert.g, ev.g)):
        gap = gc - gs
        if gc > 1e-9 and math.isfinite(gap) and gap > 0:
            backoff[i] += 1.1 * gap
            raised.append(f"{k}: search {ev.values.get(k.metric, math.nan):.8g}, certificate "
                          f"{cert.values.get(k.metric, math.nan):.8g}, back-off now {backoff[i]:.3g}")
    if raised:
        plain.extras["clear_cache"]()
        notes.append(f"the solver's answer C(s) = {c} failed its certificate where the search was optimistic ("
                     + "; ".join(raised) + "); the search was rerun from it")
    return bool(raised)


def _certify_seen(problem: Problem, plain: PlainProblem, stats: SearchStats, consider, current, notes) -> None:
    """The solver's answer failed its certificate: certify the search points that met every constraint, best
    objective first (then an even spread of the rest), until one passes; at most MAX_EXTRA_CERTIFICATES."""
    kept = stats.feasible
    head = min(len(kept), MAX_EXTRA_CERTIFICATES // 2)
    rest = kept[head:]
    spread = [rest[i] for i in np.unique(np.linspace(0, len(rest) - 1, MAX_EXTRA_CERTIFICATES - head).astype(int))] \
        if rest else []
    failed, failed_ev = current()[2], current()[3]
    for tried, (f, u) in enumerate(kept[:head] + spread, start=1):
        c = problem.design.controller(plain.extras["physical"](u))
        if c == failed:
            continue
        consider(SolverResult(u, f, Status.FAILURE, 0, 0.0, "a search point certified along the way"), c)
        if current()[3].feasible:
            notes.append(f"the solver's answer C(s) = {failed} failed its certificate "
                         f"({'; '.join(failed_ev.reasons[:2])}); the best of {tried} search point(s) that "
                         f"met every constraint and were certified is returned: C(s) = {current()[2]}")
            return
    notes.append(f"the solver's answer failed its certificate, and so did the {tried} best search points that met "
                 "every constraint at search fidelity")


def _sub_family_optima(problem: Problem, solver: str, seed: int, starts: int, options, polish, pool,
                       worst_case: str, notes: list) -> list:
    """A derivative family's first stage: the certified optima of the families it contains, on the same problem
    (pid: pi; fopid: fopi and pid, which runs pi first), best first. The derivative search starts from the best
    (continuation: each is this family's design at Kd = 0 or lam = mu = 1), and each is a candidate, so the
    answer is never worse than any of them; with the N-ratio filter every Kd > 0 adds N Kp to u(0+) of a setpoint
    step, a jump a local solver does not cross from Kd = 0 alone. Kd = 0 outside the box: pid alone (fopid)."""
    lo, hi = problem.design.bound_of("kd")
    fopid = "lam" in problem.design.names
    with_zero = lo <= 0.0 <= hi
    families = ((["fopi"] if with_zero else []) + ["pid"]) if fopid else (["pi"] if with_zero else [])
    found = []
    for family in families:
        try:
            r = _tune(with_family(problem, family), solver, None, seed, starts, options, polish, None, pool,
                      worst_case)
        except (AnalysisError, ModelError) as exc:
            notes.append(f"no {family} optimum to start from ({exc})")
            continue
        if not r.certificate.feasible:
            notes.append(f"the {family} family has no certified design ({r.status.value})")
            continue
        notes.append(f"stage 1: the certified {family} optimum C(s) = {r.controller} ({r.objective:.8g}, {r.nfev} "
                     "evaluations) is a candidate and a start")
        found.append(r)
    return sorted(found, key=lambda r: r.objective)


def _with_derivative(problem: Problem, c: FOPID) -> FOPID:
    """The PI part's optimum with the derivative of the classic ratio Td = Ti/4 (Kd = Kp^2 / (4 Ki), mu = 1),
    in the box: a start inside the derivative family (at Kd = 0 the N-ratio filter's kick N Kp appears at once,
    a jump a local solver probes without end: COBYLA spent its 2000 evaluations there on the seed problem)."""
    d = problem.design
    lo, hi = d.bound_of("kd")
    kd = c.kp * c.kp / (4.0 * c.ki) if c.ki > 0 and c.kp > 0 else 0.1 * max(c.kp, 0.0)
    kd = min(max(kd, lo), hi) if hi > 0 else lo
    mu = min(max(1.0, *d.bound_of("mu")[:1]), d.bound_of("mu")[1]) if "mu" in d.names else 1.0
    return d.replaced(c, kd=kd, mu=mu)


def _unit_point(problem: Problem, plain: PlainProblem, c: FOPID) -> np.ndarray:
    d = problem.design
    out = []
    for name in plain.names:
        lo, hi = d.bound_of(name)
        out.append((getattr(c, name) - lo) / (hi - lo))
    return np.clip(np.array(out, dtype=float), 0.0, 1.0)


def default_options(problem: Problem, seed: int = 0) -> Options:
    """The solver options of a tune that gives none: over a plant set each evaluation costs one per member, so
    the wall-clock budget is the default once per member (a budget the set's search reaches would make the design
    depend on the machine's load); the evaluation budget is the same."""
    members = 1 if problem.plant_set is None else len(problem.plant_set)
    return Options(seed=seed, max_time_s=Options.max_time_s * members)


#: a feasible search point this much (relative) below the answer's certified objective is certified too: well
#: beyond what the back-off from the bounds costs (~BACKOFF), so only a solver that did not end at its best
#: feasible point (SLSQP after a failed line search: 2 % worse on 1/(s+1)^3 under Ms <= 1.4) is affected
VISITED_BETTER = 1e-3


@blas_single_threaded
def tune(problem: Problem, solver: str = "nlopt:LN_COBYLA", family: str | None = None, seed: int = 0,
         starts: int = 1, options: Options | None = None, polish: str | None = None,
         warm_start=None, pool: MemberPool | None = None, jobs: int = 1, worst_case: str = "epigraph") -> TuningResult:
    """Minimise the problem's objective under its constraints and certify the answer.

    ``starts`` local runs from the best starts the stability boundary locus gives
    (:mod:`autotune.tune_starts`: its labelled stable cells at a few lam, inside the Ms/GM/PM
    limits; feasible first), or from Latin-hypercube points of the box when it gives none.
    ``warm_start``: a design (FOPID, TuningResult, or {parameter: value}) to start from, e.g. the
    neighbouring case's optimum in a batch; a local solver starts there alone when the search finds
    it feasible. When the solver's answer fails its certificate (a search-fidelity metric can be
    optimistic by more than the back-off), the best search points that met every constraint are
    certified in turn and the best certified one is returned (status ``failure``, notes say so).
    ``polish``: a local solver (e.g. "nlopt:LN_COBYLA") run from the first solver's answer, as
    global methods are used in practice; the status is then the polish's, and notes say so.

    The outcome is a certified design (``feasible``), or an honest status: ``infeasible`` (never
    ``success`` when the certificate finds the design infeasible; ``certificate.reasons`` says
    why), ``no_stabilising_design`` (no stable point was found in the box, and the stability
    boundary locus has no stable cell there), ``unbounded`` (a design meeting every constraint has
    objective -inf); or an AnalysisError when no candidate design can be certified at all. A search
    evaluation whose analysis raises counts as infeasible at that point (counted in the notes).

    A plant set's members are evaluated through ``pool`` (:class:`autotune.member_pool.MemberPool`: worker
    processes or a Dask cluster, each member's result cached by content), or a pool of ``jobs`` worker
    processes made for this call (``jobs`` = 1: in this process, still cached). ``worst_case``: how a local solver
    that takes constraints sees ``aggregate = "worst"``: "epigraph" (``min t`` s.t. every member's objective
    <= t, :mod:`autotune.epigraph`) or "max" (the max over the members as f, as every other solver sees it).
    """
    if worst_case not in ("epigraph", "max"):
        raise ValueError(f"worst_case must be 'epigraph' or 'max', got {worst_case!r}")
    if problem.plant_set is None or pool is not None:
        return _tune(problem, solver, family, seed, starts, options, polish, warm_start, pool, worst_case)
    with MemberPool(jobs) as own:
        return _tune(problem, solver, family, seed, starts, options, polish, warm_start, own, worst_case)


def _tune(problem: Problem, solver: str, family, seed: int, starts: int, options, polish, warm_start,
          pool: MemberPool | None, worst_case: str = "epigraph") -> TuningResult:
    t0 = time.perf_counter()
    problem = with_family(problem, family)
    if problem.objective is None:
        raise ValueError(f"problem {problem.name!r} has no [objective]")
    s = get_solver(solver)
    if problem.design.family in DERIVATIVE_FAMILIES and any(n.split(":")[0] in ("casadi", "cvxpy")
                                                            for n in (solver, polish or "")):
        raise ValueError(f"solver {solver!r}, polish {polish!r}: casadi and cvxpy formulate the PI families (pi, "
                         f"fopi) alone; family {problem.design.family!r} needs a solver of f and g (nlopt, scipy, "
                         "multistart)")
    if problem.plant_set is not None and any(n.split(":")[0] in ("casadi", "cvxpy") for n in (solver, polish or "")):
        raise ValueError(f"solver {solver!r}, polish {polish!r}: casadi and cvxpy formulate the nominal plant alone; "
                         "a plant set needs a solver of f and g (nlopt, scipy, multistart)")
    plain = compile_problem(problem, pool)
    plain.extras["worst_case"] = worst_case
    pool_before = None if pool is None else (pool.evaluations, pool.hits)
    stats: SearchStats = plain.extras["stats"]
    physical = plain.extras["physical"]
    if not s.available():
        raise ValueError(f"solver {solver!r} is not installed (pip install {s.library})")
    opts = options or default_options(problem, seed)
    notes: list[str] = []
    bases = []
    if problem.design.family in DERIVATIVE_FAMILIES and warm_start is None and "kd" in plain.names:
        bases = _sub_family_optima(problem, solver, seed, starts, options, polish, pool, worst_case, notes)
        if bases:
            best_base = bases[0].controller
            warm_start = _with_derivative(problem, best_base) if best_base.kd == 0.0 else best_base
            notes.append("stage 2 starts from the best of them" + (" with the classic Td = Ti/4" if
                         best_base.kd == 0.0 else "") + f": C(s) = {warm_start}")
    warm_u = None if warm_start is None or plain.n == 0 else warm_unit_point(problem, plain.names, warm_start)
    best = None
    nfev = 0
    cert_errors: list[str] = []
    no_stable_why, scanned = "the stability boundary locus was not consulted", False

    def consider(r, c):
        nonlocal best
        try:
            ev, active = _certify(problem, c, pool)
        except ArithmeticError as exc:  # AnalysisError (or an overflow): this candidate has no certificate
            cert_errors.append(f"C(s) = {c}: {exc}" if isinstance(exc, AnalysisError)
                               else f"C(s) = {c}: {type(exc).__name__}: {exc}")
            return
        key = (not ev.feasible, not ev.stable, ev.max_violation if not ev.feasible else ev.objective)
        if best is None or key < best[0]:
            best = (key, r, c, ev, active)

    def run_from(u0):
        nonlocal nfev
        warm = warm_u is not None and np.array_equal(np.asarray(u0, dtype=float), warm_u)
        r = epigraph.solve(s, plain, u0, _scaled_steps(plain, u0, opts, 0.1 if warm else 0.3))
        nfev += r.nfev
        for _ in range(LOCAL_RESTARTS if "local" in s.capabilities and not polish else 0):
            # a fresh trust region from the answer: COBYLA's linear models stall at a kink of max|S| or of a
            # margin, or in a narrow curved valley (measured: 3.785 -> 3.763 on Podlubny's plant under Ms <= 1.4);
            # restart while that gains more than 1e-7 relative
            if r.status != Status.SUCCESS or not np.all(np.isfinite(r.x)) or not np.all(plain.g(r.x) <= 1e-9):
                break
            if np.any(plain.g(r.x)[1:-1] >= -1e-5):  # it stopped on a constraint: a KKT point, not a stall
                break
            again = epigraph.solve(s, plain, r.x, _scaled_steps(plain, r.x, opts))
            nfev += again.nfev
            ok = again.status == Status.SUCCESS and bool(np.all(plain.g(again.x) <= 1e-9))  # the solvers' tolerance
            gained = ok and again.fun < r.fun - 1e-7 * abs(r.fun)
            if ok and again.fun <= r.fun:
                r = dataclasses.replace(again, nfev=r.nfev + again.nfev)
            if not gained:
                break
        r, extra = _rerun_from_feasible(s, plain, stats, r, u0, opts)
        nfev += extra
        if polish:
            first = r
            r = epigraph.solve(get_solver(polish), plain, r.x, opts)
            nfev += r.nfev
            notes.append(f"{solver} ended with status {first.status.value} after {first.nfev} evaluations; "
                         f"polished by {polish}")
        x = np.asarray(r.x, dtype=float)
        if x.shape != (plain.n,) or not np.all(np.isfinite(x)):  # a solver answer that is no point at all
            notes.append(f"{r.status.value}: the solver returned no finite point ({r.message}); its start is used")
            x = np.asarray(u0, dtype=float)
        consider(r, problem.design.controller(physical(x)))

    for b in bases:   # each sub-family's certified optimum is a design of this family: never worse
        nfev += b.nfev
        consider(SolverResult(_unit_point(problem, plain, b.controller), b.objective, b.status, b.nfev, 0.0,
                              f"the {b.family} optimum"), b.controller)
    if plain.n == 0:  # every parameter fixed by its bounds: the design is the one given
        notes.append("every parameter is fixed by its bounds: the design is certified as given (no solver run)")
        consider(SolverResult(np.zeros(0), math.nan, Status.SUCCESS, 0, 0.0, "no free parameter"),
                 problem.design.controller(physical(np.zeros(0))))
    else:
        if "local" in s.capabilities:
            u_starts, why = local_starts(plain, max(starts, 1), warm_u,
                                         lambda k: starting_points(plain, seed=k, options=opts, own=False), seed)
            notes += why
        else:  # a global method explores the box itself: from the warm start or the box centre
            u_starts = [warm_u] if warm_u is not None else [plain.x0]
        for u0 in u_starts[: max(starts, 1)]:
            run_from(u0)
        for _ in range(MAX_RECALIBRATIONS):  # the search was optimistic where the answer failed: back off, rerun
            if best is None or best[3].feasible or not _recalibrate(problem, plain, best[2], best[3], notes):
                break
            run_from(_unit_point(problem, plain, best[2]))
        if best is not None and not best[3].feasible and stats.feasible:
            _certify_seen(problem, plain, stats, consider, lambda: best, notes)
        if stats.stable == 0 and (best is None or not best[3].stable):
            found, why, complete = _stable_cell(problem)
            if found is not None:  # the search missed the stable region: start again inside it
                notes.append(f"the search found no stable design; restarted from the stable SBL cell at C(s) = {found}")
                run_from(_unit_point(problem, plain, found))
            else:
                no_stable_why, scanned = why, complete
    if best is not None and best[3].feasible and stats.best is not None and \
            stats.best[0] < best[3].objective - VISITED_BETTER * abs(best[3].objective):
        # the solver ended at a design worse than a feasible point it had visited (SLSQP after a failed line
        # search): certify that point too, the better certified design is the answer
        before = best[2]
        consider(dataclasses.replace(best[1], x=stats.best[1], fun=stats.best[0], message="the best search point"),
                 problem.design.controller(physical(stats.best[1])))
        if best[2] is not before:
            notes.append(f"the solver ended at a design worse than a feasible point it had visited (search objective "
                         f"{stats.best[0]:.6g}); that point, certified, is the answer")
    # no solver answer could be certified: the best search point, else (when nothing stable was seen)
    # one the search found unstable, so that a "no stabilising design" verdict still has its certificate
    fallback = stats.best[1] if stats.best is not None else (stats.unstable if stats.stable == 0 else None)
    if best is None and fallback is not None:
        consider(SolverResult(fallback, math.nan, Status.FAILURE, 0, 0.0, "a search point"),
                 problem.design.controller(physical(fallback)))
    if best is None:
        raise AnalysisError("no candidate design could be certified: " + "; ".join(cert_errors[:3]))
    _, r, c, ev, active = best
    status = r.status
    if cert_errors:
        notes.append(f"{len(cert_errors)} candidate certificate(s) raised an analysis error and were set aside "
                     f"(first: {cert_errors[0]})")
    if stats.errors:
        c0, msg = stats.errors[0]
        notes.append(f"{len(stats.errors)} of {stats.evaluations} search evaluations raised an analysis error and "
                     f"counted as infeasible points (first at C(s) = {c0}: {msg})")
    unbounded = [cu for cu in stats.unbounded[:3]]
    if any(w < 0 for _, w in problem.objective_parts()):  # a maximised margin: can it reach +inf?
        unbounded[:0] = _margin_probes(problem, c)
    if ev.stable and ev.objective == -math.inf and ev.max_violation <= 1e-9:
        unbounded.insert(0, c)
    for cu in unbounded:
        try:
            evu = ev if cu is c else evaluate_problem(problem, cu, "certify", pool)
        except ArithmeticError:
            continue
        if evu.stable and evu.objective == -math.inf and evu.max_violation <= 1e-9:
            c, ev, status = cu, evu, Status.UNBOUNDED
            active = ()
            what = ", ".join(f"{m} = {evu.values.get(m, math.nan):g}" for m, _ in problem.objective_parts())
            notes.append(f"unbounded: the objective is -inf at C(s) = {cu} ({what}), which meets every constraint; "
                         "bound the maximised metric by a constraint or change the objective")
            break
    if status != Status.UNBOUNDED and not ev.stable and stats.stable == 0 and plain.n:
        unknown = f", {len(stats.errors)} of them could not be analysed" if stats.errors else ""
        evidence = (f"none of the {stats.evaluations} designs evaluated was closed-loop stable{unknown}, and "
                    f"{no_stable_why}")
        if scanned:
            status = Status.NO_STABILISING_DESIGN
            notes.append(f"no stabilising design in the box: {evidence}")
        else:  # the scan could not vouch for the whole box: no stable design found, not "none exists"
            status = Status.INFEASIBLE
            notes.append(f"no stabilising design found (not proved absent): {evidence}")
    elif ev.feasible and status == Status.INFEASIBLE:
        status = Status.FAILURE
        notes.append("the solver stopped with 'infeasible', but the certificate finds its point feasible "
                     "(not claimed optimal)")
    elif not ev.feasible:
        if status == Status.SUCCESS:
            status = Status.INFEASIBLE
            notes.append("the solver reported success but the certificate finds the point infeasible")
        notes.append("not feasible: " + "; ".join(ev.reasons))
    at, runaway = _bound_analysis(problem, c, ev, pool)
    if runaway:
        notes.append("degenerate: the optimum runs away along a bound; add an effort or bandwidth limit")
    for used in {epigraph.note(x, plain) for x in [s] + ([get_solver(polish)] if polish else [])} - {None}:
        notes.append(used)
    if pool_before is not None:
        ran, hits = pool.evaluations - pool_before[0], pool.hits - pool_before[1]
        notes.append(f"plant set: {ran} member evaluations ({pool.stats()['ran_on']}), {hits} more taken from the "
                     "cache of members already evaluated at the same design")
    name = f"{solver}+{polish}" if polish else solver
    return TuningResult(problem.name, problem.design.family, c, ev, name, status, nfev,
                        time.perf_counter() - t0, active, at, runaway, tuple(notes), problem.horizon_s,
                        stats.evaluations, tuple(stats.history))
