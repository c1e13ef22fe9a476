"""What solvers see: plain problems (arrays and callables, never a plant), and what they return.

A solver adapter is a small module with a ``Solver`` subclass: ``name``, ``capabilities``,
``available()`` (the native library imports lazily), and ``solve(problem, x0, options)``.
Native status codes map to a few canonical ones; a solver's word never certifies anything.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np


class Status(str, enum.Enum):
    SUCCESS = "success"                  # the solver reports convergence (still to be certified)
    MAX_EVALUATIONS = "max_evaluations"  # the evaluation budget ran out
    MAX_TIME = "max_time"                # the time budget ran out
    INFEASIBLE = "infeasible"            # the solver reports no feasible point
    FAILURE = "failure"                  # anything else the native solver reports
    NOT_INSTALLED = "not_installed"
    # outcomes of a whole tune (autotune.tune), never of a solver alone
    NO_STABILISING_DESIGN = "no_stabilising_design"  # no point of the box was found closed-loop stable
    UNBOUNDED = "unbounded"              # a design meeting every constraint has objective -inf


#: Constraint values solvers see are clipped to +-BIG (no inf, no NaN). The objective is not clipped:
#: a non-finite f is replaced by a value above every finite f seen so far and the point is never the
#: best feasible one (no fixed cap that a real objective could exceed).
BIG = 1e6


@dataclass(frozen=True)
class PlainProblem:
    """``min f(x)`` s.t. ``g(x) <= 0``, ``lb <= x <= ub``; f and g never return inf or NaN."""

    names: tuple[str, ...]
    lb: np.ndarray
    ub: np.ndarray
    f: Callable[[np.ndarray], float]
    g: Callable[[np.ndarray], np.ndarray]
    n_constraints: int
    x0: np.ndarray
    extras: dict = field(default_factory=dict)  # structured data some solvers use (frequency grids...)
    #: ``jac(x) -> (df/dx, dg/dx)`` (shapes (n,), (n_constraints, n)) where the problem states its gradient, or
    #: None there (and as the field's value: no gradient form at all): gradient-based solvers then difference f, g
    jac: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray] | None] | None = None

    @property
    def n(self) -> int:
        return len(self.names)


@dataclass(frozen=True)
class Options:
    max_evals: int = 2000
    max_time_s: float = 60.0
    seed: int = 0
    # no digits beyond the certificate's: the search metrics agree with it to ~1e-9 relative and the back-off
    # is 1e-4, so steps below 1e-5 of the unit box or objective changes below 1e-8 buy nothing (measured: the
    # same certified optima to 1e-8 relative with 10-25 % fewer evaluations than 1e-6 / 1e-10)
    xtol_rel: float = 1e-5
    #: and steps below this in the unit box, whatever the variable's value: a relative test alone never ends at a
    #: variable on 0 (measured: a fopid tune from the fopi optimum, Kd = 0 on its bound, ran COBYLA's whole 2000
    #: evaluations there)
    xtol_abs: float = 1e-7
    ftol_rel: float = 1e-8
    #: first step of derivative-free local solvers in the unit box (nlopt's own choice when None); a warm
    #: start near the optimum takes a small one
    initial_step: float | tuple | None = None  # one value, or one per variable


@dataclass(frozen=True)
class SolverResult:
    x: np.ndarray
    fun: float
    status: Status
    nfev: int
    wall_s: float
    message: str = ""
    native_status: str = ""


class Counted:
    """Wraps f and g: counts evaluations, caches the last point, enforces the budgets."""

    def __init__(self, problem: PlainProblem, options: Options):
        self.p, self.o = problem, options
        self.nfev = 0
        self._last_gradient: tuple | None = None
        self.t0 = time.perf_counter()
        self._cache: dict[bytes, tuple[float, np.ndarray]] = {}
        self.best: tuple[float, np.ndarray] | None = None
        self.worst = 0.0  # the largest finite |f| seen

    def _penalty(self) -> float:
        return 2.0 * self.worst + 1.0

    def _eval(self, x) -> tuple[float, np.ndarray]:
        x = np.clip(np.asarray(x, dtype=float), self.p.lb, self.p.ub)
        key = x.tobytes()
        hit = self._cache.get(key)
        if hit is None:
            self.nfev += 1
            f = float(self.p.f(x))
            g = np.clip(np.nan_to_num(np.asarray(self.p.g(x), dtype=float), nan=BIG, posinf=BIG, neginf=-BIG), -BIG, BIG)
            ok = np.isfinite(f)
            if ok:
                self.worst = max(self.worst, abs(f))
            else:
                f = self._penalty()
            hit = (f, g)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = hit
            if ok and np.all(g <= 1e-9) and (self.best is None or f < self.best[0]):
                self.best = (f, x.copy())
        return hit

    def f(self, x) -> float:
        return self._eval(x)[0]

    def gradient(self, x) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(f, g, df/dx, dg/dx)`` at x: the problem's own gradient where it states one (``PlainProblem.jac``), else
        forward differences of f and g (each moved point an evaluation)."""
        x = np.clip(np.asarray(x, dtype=float), self.p.lb, self.p.ub)
        if self._last_gradient is not None and self._last_gradient[0] == x.tobytes():
            # (SLSQP asks for f's and g's at the same point, one after the other); copies: a solver may keep or
            # change the arrays it is given
            f, g, df, dg = self._last_gradient[1]
            return f, g.copy(), df.copy(), dg.copy()
        f, g = self._eval(x)
        stated = self.p.jac(x) if self.p.jac is not None else None
        if stated is not None and np.all(np.isfinite(stated[0])) and np.all(np.isfinite(stated[1])):
            out = (f, g, np.asarray(stated[0], dtype=float), np.asarray(stated[1], dtype=float).reshape(g.size, x.size))
        else:
            _, df = finite_difference_gradient(self.f, x, self.p.lb, self.p.ub)
            _, dg = finite_difference_gradient(self.g, x, self.p.lb, self.p.ub)
            out = (f, g, df[0], dg)
        self._last_gradient = (x.tobytes(), out)
        return out[0], out[1].copy(), out[2].copy(), out[3].copy()

    def g(self, x) -> np.ndarray:
        return self._eval(x)[1]

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def settle(self, x: np.ndarray, fun: float) -> tuple[np.ndarray, float, str]:
        """The final point, or the best feasible one seen when the final one is infeasible."""
        f, g = self._eval(x)
        if np.any(g > 1e-9) and self.best is not None:
            return self.best[1], self.best[0], "final point infeasible; returning the best feasible point seen"
        return np.asarray(x, float), fun, ""

    def out_of_budget(self) -> Status | None:
        if self.nfev >= self.o.max_evals:
            return Status.MAX_EVALUATIONS
        if self.elapsed >= self.o.max_time_s:
            return Status.MAX_TIME
        return None


class Solver:
    """Base of the adapters. ``capabilities``: subset of {"local", "global", "gradients", "constraints"}."""

    name: str = ""
    library: str = ""
    capabilities: frozenset = frozenset()
    exact_formulation: bool = True   # False: a convex or smooth surrogate, labelled as such
    #: the answer depends on ``Options.seed`` (a random population or sample): comparisons repeat it over seeds
    stochastic: bool = False

    def available(self) -> bool:
        try:
            __import__(self.library)
        except ImportError:
            return False
        return True

    def solve(self, problem: PlainProblem, x0: np.ndarray, options: Options = Options()) -> SolverResult:
        raise NotImplementedError


def forward_steps(x: np.ndarray, ub: np.ndarray, rel: float = 1e-5) -> np.ndarray:
    """The forward-difference step of each variable: ``rel * max(|x|, 1e-3)``, negative where it would pass ``ub``."""
    h = rel * np.maximum(np.abs(x), 1e-3)
    return np.where(x + h > ub, -h, h)


def finite_difference_gradient(fun, x: np.ndarray, lb: np.ndarray, ub: np.ndarray, rel: float = 1e-5):
    """Forward differences, stepping inward at the bounds (values are vectors or scalars)."""
    f0 = np.atleast_1d(fun(x))
    jac = np.empty((f0.size, x.size))
    steps = forward_steps(x, ub, rel)
    for i in range(x.size):
        h = float(steps[i])
        xi = x.copy()
        xi[i] += h
        jac[:, i] = (np.atleast_1d(fun(xi)) - f0) / h
    return f0, jac


__all__ = ["Status", "PlainProblem", "Options", "SolverResult", "Counted", "Solver", "BIG",
           "finite_difference_gradient", "forward_steps"]
