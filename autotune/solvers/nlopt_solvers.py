"""nlopt adapters: LN_COBYLA, LD_SLSQP (the problem's gradient, else finite differences), GN_ISRES, GN_ORIG_DIRECT.

Budgets (MAXEVAL, MAXTIME) are reported as such, never as success. Global algorithms that
cannot take inequality constraints natively (DIRECT) see them through nlopt's AUGLAG.
"""

from __future__ import annotations

import numpy as np

from autotune.solvers.base import Counted, Options, PlainProblem, Solver, SolverResult, Status

ALGORITHMS = ("LN_COBYLA", "LD_SLSQP", "GN_ISRES", "GN_ORIG_DIRECT")


class NloptSolver(Solver):
    library = "nlopt"

    def __init__(self, algorithm: str):
        if algorithm not in ALGORITHMS:
            raise ValueError(f"nlopt algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
        self.algorithm = algorithm
        self.name = f"nlopt:{algorithm}"
        kind = "global" if algorithm.startswith("G") else "local"
        caps = {kind, "constraints"}
        if algorithm.startswith("LD"):
            caps.add("gradients")
        self.capabilities = frozenset(caps)
        self.stochastic = algorithm == "GN_ISRES"   # DIRECT is deterministic

    def solve(self, problem: PlainProblem, x0, options: Options = Options()) -> SolverResult:
        import nlopt

        c = Counted(problem, options)
        n, m = problem.n, problem.n_constraints

        def f(x, grad):
            if c.out_of_budget():   # the whole run's budget, whatever nlopt counts (AUGLAG's inner runs, g's points)
                raise nlopt.ForcedStop()
            if grad.size:   # the problem's own gradient, else forward differences
                f0, _, df, _ = c.gradient(x)
                grad[:] = df
                return float(f0)
            return c.f(x)

        def g(result, x, grad):
            if c.out_of_budget():
                raise nlopt.ForcedStop()
            if grad.size:
                _, g0, _, dg = c.gradient(x)
                grad[:, :] = dg
                result[:] = g0
            else:
                result[:] = c.g(x)

        direct = self.algorithm == "GN_ORIG_DIRECT"
        if direct and m:
            opt = nlopt.opt(nlopt.AUGLAG, n)
            local = nlopt.opt(nlopt.GN_ORIG_DIRECT, n)
            local.set_maxeval(max(options.max_evals // 10, 50))
            opt.set_local_optimizer(local)
        else:
            opt = nlopt.opt(getattr(nlopt, self.algorithm), n)
        opt.set_lower_bounds(problem.lb)
        opt.set_upper_bounds(problem.ub)
        opt.set_min_objective(f)
        if m:
            opt.add_inequality_mconstraint(g, np.full(m, 1e-10))
        opt.set_maxeval(options.max_evals)
        opt.set_maxtime(options.max_time_s)
        opt.set_xtol_rel(options.xtol_rel)
        opt.set_xtol_abs(np.full(n, options.xtol_abs))
        opt.set_ftol_rel(options.ftol_rel)
        if self.algorithm == "GN_ISRES":
            opt.set_population(20 * (n + 1))
        nlopt.srand(options.seed)
        x0 = np.clip(np.asarray(x0, float), problem.lb, problem.ub)
        if options.initial_step is not None and not self.algorithm.startswith("G"):
            opt.set_initial_step(np.broadcast_to(np.asarray(options.initial_step, dtype=float), (n,)).copy())
        try:
            x = opt.optimize(x0)
            code = opt.last_optimize_result()
            fun = opt.last_optimum_value()
        except nlopt.RoundoffLimited:
            code, x = nlopt.ROUNDOFF_LIMITED, (c.best[1] if c.best else x0)
            fun = c.best[0] if c.best else np.nan
        except nlopt.ForcedStop:   # the budget ran out inside a callback: the best feasible point seen
            code = nlopt.MAXEVAL_REACHED if c.out_of_budget() == Status.MAX_EVALUATIONS else nlopt.MAXTIME_REACHED
            x, fun = (c.best[1], c.best[0]) if c.best else (x0, np.nan)
        except (RuntimeError, ValueError, getattr(nlopt, "exception", RuntimeError)) as exc:
            # nlopt's generic failure (e.g. SLSQP's "inequality constraints incompatible" on a box where
            # every point is infeasible): FAILURE, at the best feasible point seen if any
            x, fun, why = c.settle(c.best[1] if c.best else x0, c.best[0] if c.best else np.nan)
            return SolverResult(x, fun, Status.FAILURE, c.nfev, c.elapsed,
                                f"nlopt raised {type(exc).__name__}: {exc}" + (f"; {why}" if why else ""), "exception")
        status = {
            nlopt.SUCCESS: Status.SUCCESS, nlopt.STOPVAL_REACHED: Status.SUCCESS,
            nlopt.FTOL_REACHED: Status.SUCCESS, nlopt.XTOL_REACHED: Status.SUCCESS,
            nlopt.MAXEVAL_REACHED: Status.MAX_EVALUATIONS, nlopt.MAXTIME_REACHED: Status.MAX_TIME,
        }.get(code, Status.FAILURE)
        # a global algorithm that "succeeds" only by exhausting its evaluations says so
        if self.algorithm.startswith("G") and code == nlopt.MAXEVAL_REACHED:
            status = Status.MAX_EVALUATIONS
        x, fun, why = c.settle(np.clip(np.asarray(x, float), problem.lb, problem.ub), float(fun))
        return SolverResult(x, fun, status, c.nfev, c.elapsed, f"nlopt code {code}" + (f"; {why}" if why else ""),
                            str(code))


def make(algorithm: str) -> NloptSolver:
    return NloptSolver(algorithm)
