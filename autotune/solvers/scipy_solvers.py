"""scipy.optimize adapters: SLSQP, trust-constr (local) and differential_evolution (global)."""

from __future__ import annotations

import numpy as np

from autotune.solvers.base import Counted, Options, PlainProblem, Solver, SolverResult, Status


class _Budget(Exception):
    pass


class ScipySolver(Solver):
    library = "scipy"

    def __init__(self, method: str):
        self.method = method
        self.name = f"scipy:{method}"
        self.stochastic = method == "differential_evolution"
        self.capabilities = frozenset({"global", "constraints"} if method == "differential_evolution"
                                      else {"local", "constraints", "gradients"})

    def solve(self, problem: PlainProblem, x0, options: Options = Options()) -> SolverResult:
        from scipy import optimize

        c = Counted(problem, options)

        def f(x):
            if c.out_of_budget():
                raise _Budget()
            return c.f(x)

        def g(x):
            if c.out_of_budget():   # differential evolution evaluates the constraints of a population too
                raise _Budget()
            return -c.g(x)  # scipy: fun(x) >= 0

        # the problem's own gradient, else forward differences with a 1e-5 step: the exact metrics have kinks at the
        # 1e-6 level (a peak moving between samples), which scipy's default 1e-8 steps turn into noise
        def f_jac(x):
            if c.out_of_budget():
                raise _Budget()
            return c.gradient(x)[2]

        def g_jac(x):
            if c.out_of_budget():
                raise _Budget()
            return -c.gradient(x)[3]

        bounds = optimize.Bounds(problem.lb, problem.ub)
        status, msg, native, x, fun = Status.FAILURE, "", "", np.asarray(x0, float), np.nan
        try:
            if self.method == "SLSQP":
                r = optimize.minimize(f, x0, method="SLSQP", bounds=bounds, jac=f_jac,
                                      constraints=[{"type": "ineq", "fun": g, "jac": g_jac}] if problem.n_constraints else [],
                                      options={"maxiter": 500, "ftol": 1e-10})
                native = str(r.status)
                status = {0: Status.SUCCESS, 9: Status.MAX_EVALUATIONS}.get(r.status, Status.FAILURE)
                if r.status == 4 or "incompatible" in r.message.lower():
                    status = Status.INFEASIBLE
            elif self.method == "trust-constr":
                cons = ([optimize.NonlinearConstraint(g, 0.0, np.inf, jac=g_jac, hess=optimize.BFGS())]
                        if problem.n_constraints else [])
                r = optimize.minimize(f, x0, method="trust-constr", bounds=bounds, constraints=cons, jac=f_jac,
                                      hess=optimize.BFGS(),
                                      options={"maxiter": 300, "xtol": 1e-12, "gtol": 1e-10, "barrier_tol": 1e-12,
                                               # a small barrier and trust radius in the unit box: the
                                               # optimum sits on a constraint (measured: from 0.199 to
                                               # the optimum 0.160274 on the seed FO-PI problem)
                                               "initial_barrier_parameter": 1e-4, "initial_tr_radius": 0.05})
                native = str(r.status)
                status = {1: Status.SUCCESS, 2: Status.SUCCESS, 0: Status.MAX_EVALUATIONS}.get(r.status, Status.FAILURE)
            elif self.method == "differential_evolution":
                cons = [optimize.NonlinearConstraint(g, 0.0, np.inf)] if problem.n_constraints else ()
                r = optimize.differential_evolution(f, bounds, constraints=cons, seed=options.seed, polish=False,
                                                    maxiter=60, popsize=12, tol=1e-8, x0=x0)
                native = str(r.success)
                status = Status.SUCCESS if r.success else Status.MAX_EVALUATIONS
            else:
                raise ValueError(f"unknown scipy method {self.method!r}")
            x, fun, msg = np.asarray(r.x, float), float(r.fun), str(r.message)
        except _Budget:
            status = c.out_of_budget() or Status.MAX_EVALUATIONS
            msg = "budget exhausted"
            if c.best is not None:
                fun, x = c.best
        x, fun, why = c.settle(np.clip(x, problem.lb, problem.ub), fun)
        return SolverResult(x, fun, status, c.nfev, c.elapsed, (msg + "; " + why) if why else msg, native)


def make(method: str) -> ScipySolver:
    return ScipySolver(method)


METHODS = ("SLSQP", "trust-constr", "differential_evolution")
