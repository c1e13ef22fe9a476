"""A global strategy on the stability region: sample the design box, rank the samples by
constraint violation (the first constraint is the signed distance to the stability boundary
locus, so stable points come first) and objective, and start a local solver from the best.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from autotune.solvers.base import Options, PlainProblem, Solver, SolverResult, Status


def starting_points(plain: PlainProblem, n: int = 24, seed: int = 0,
                    options: Options | None = None, own: bool = True) -> list[np.ndarray]:
    """Start points for local solvers, feasible and best first.

    The problem's own starts (``plain.extras["starts"]()``, e.g. the tuner's points from the stability
    boundary locus; ``own=False`` leaves them out) and Latin-hypercube samples of the unit box (gains log-uniformly over three decades of
    their range: effort and margin limits usually leave only small gains), scored by their
    constraint violation (the stability distance among them, so stable points come first)
    and objective. When no sample is feasible, a feasibility phase (COBYLA on the summed
    violation) from the least violating one supplies a feasible start.
    """
    rng = np.random.default_rng(seed)
    k = plain.n
    cuts = (np.arange(n)[:, None] + rng.random((n, k))) / n
    pts = np.column_stack([rng.permutation(cuts[:, j]) for j in range(k)])
    for j, name in enumerate(plain.names):
        if name in ("kp", "ki", "kd"):
            pts[:, j] = 10.0 ** (-3.0 + 3.0 * pts[:, j])
    given = plain.extras.get("starts") if own else None
    scored = []
    for u in (list(given()) if callable(given) else []) + list(pts):
        f, g = plain.f(u), plain.g(u)
        viol = float(np.sum(np.maximum(g, 0.0))) + (1e3 if g[0] > 0 else 0.0)  # unstable: last
        scored.append((viol, f, u))
    scored.sort(key=lambda s: (s[0] > 1e-9, s[0] if s[0] > 1e-9 else s[1]))
    if scored[0][0] > 1e-9:
        scored.insert(0, (0.0, 0.0, _feasibility_phase(plain, scored[0][2], options or Options())))
    return [s[2] for s in scored]


def _feasibility_phase(plain: PlainProblem, u0: np.ndarray, options: Options) -> np.ndarray:
    """COBYLA on the summed violation, within the run's budgets (at most 300 evaluations)."""
    import nlopt

    opt = nlopt.opt(nlopt.LN_COBYLA, plain.n)
    opt.set_lower_bounds(plain.lb)
    opt.set_upper_bounds(plain.ub)
    # aim a little inside (g <= -0.01, in scaled units) so that the summed violation reaches exactly 0
    opt.set_min_objective(lambda u, grad: float(np.sum(np.maximum(plain.g(u) + 0.01, 0.0))))
    opt.set_stopval(0.0)
    opt.set_maxeval(max(1, min(300, options.max_evals)))
    opt.set_maxtime(options.max_time_s)
    try:
        return np.asarray(opt.optimize(np.asarray(u0, float)), float)
    except (RuntimeError, ValueError, nlopt.RoundoffLimited, getattr(nlopt, "exception", RuntimeError)):
        return np.asarray(u0, float)  # nlopt's own exceptions are not all RuntimeErrors (2.11: runtime_error)



def _start_steps(plain: PlainProblem, u0, options: Options) -> Options:
    """First steps sized to the start (30 % of each gain's unit value, in [1e-4, 0.1]; 0.05 otherwise) unless
    given: with designs at gains ~1e-3 of the box, a box-sized step wanders for thousands of evaluations."""
    if options.initial_step is not None:
        return options
    step = tuple(float(np.clip(0.3 * u, 1e-4, 0.1)) if n in ("kp", "ki", "kd") else 0.05
                 for n, u in zip(plain.names, np.asarray(u0, dtype=float)))
    return dataclasses.replace(options, initial_step=step)


class MultiStart(Solver):
    """``multistart:<LOCAL>``: the local solver from the ``k`` best sampled starts; the best result."""

    library = "nlopt"
    capabilities = frozenset({"global", "constraints"})
    stochastic = True   # the seeded sample the local runs start from

    def __init__(self, local: str, k: int = 4):
        self.local, self.k = local, k
        self.name = f"multistart:{local}"

    def solve(self, problem: PlainProblem, x0, options: Options = Options()) -> SolverResult:
        from autotune.solvers import get_solver

        inner = get_solver({"LN_COBYLA": "nlopt:LN_COBYLA", "SLSQP": "scipy:SLSQP"}[self.local])
        t0 = time.perf_counter()
        n_sample = max(24, 6 * self.k)
        starts = starting_points(problem, n=n_sample, seed=options.seed, options=options)[: self.k]
        best, nfev, wall = None, n_sample, 0.0
        for i, u0 in enumerate(starts):
            # the budgets are the whole run's (the sample included): each local run gets its share of what is left
            left_evals = options.max_evals - nfev
            left_s = options.max_time_s - (time.perf_counter() - t0)
            if left_evals < 2 * (problem.n + 1) or left_s <= 0:
                break
            share = dataclasses.replace(options, max_evals=max(left_evals // (len(starts) - i), 2 * (problem.n + 1)),
                                        max_time_s=left_s / (len(starts) - i))
            r = inner.solve(problem, u0, _start_steps(problem, u0, share))
            nfev, wall = nfev + r.nfev, wall + r.wall_s
            feasible = bool(np.all(problem.g(r.x) <= 1e-9))
            key = (not feasible, r.fun)
            if best is None or key < best[0]:
                best = (key, r)
        if best is None:   # the sample alone spent the budget
            u = starts[0]
            return SolverResult(u, float(problem.f(u)), Status.MAX_EVALUATIONS, nfev, time.perf_counter() - t0,
                                "the start sample spent the evaluation or time budget")
        r = best[1]
        status = r.status if not best[0][0] else Status.INFEASIBLE
        return SolverResult(r.x, r.fun, status, nfev, wall, f"best of {len(starts)} starts: {r.message}", r.native_status)


def make(local: str) -> MultiStart:
    if local not in ("LN_COBYLA", "SLSQP"):
        raise ValueError(f"multistart local solver must be LN_COBYLA or SLSQP, got {local!r}")
    return MultiStart(local)
