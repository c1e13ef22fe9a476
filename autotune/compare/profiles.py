"""Performance and data profiles of solvers on a benchmark suite (pure numpy).

Definitions followed:

- E. D. Dolan and J. J. More, "Benchmarking optimization software with performance profiles",
  Math. Program. 91 (2002) 201-213: the performance ratio r_{p,s} = t_{p,s} / min_s' t_{p,s'}
  and the performance profile rho_s(alpha) = |{p : r_{p,s} <= alpha}| / |P|.
- J. J. More and S. M. Wild, "Benchmarking derivative-free optimization algorithms",
  SIAM J. Optim. 20 (2009) 172-191: the convergence test f_k <= f_L + tau (f_0 - f_L) and the
  data profile d_s(alpha) = |{p : t_{p,s} / (n_p + 1) <= alpha}| / |P| (budget in simplex gradients).
- OptiProfiler (optprof.com) conventions: f_L is the least merit any run of any solver reached on p,
  f_0 the merit at the start; t_{p,s} is the first evaluation count at which the test holds (inf if
  never); a problem no solver solves has ratio inf for everyone; performance profiles are drawn over
  log2(alpha) in [0, 1.1 log2(max finite ratio)]; with R runs of a stochastic solver the profile of
  each run index r is computed separately and the mean curve is drawn with the min/max band.

Costs are (P, S) or (P, S, R) arrays (problems x solvers x runs), inf where the run did not solve p.

>>> solve_cost([(1, 10.0), (4, 2.0), (9, 0.5)], f_low=0.0, f_start=10.0, tau=0.1)
9.0
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Curves = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _check_tau(tau: float) -> float:
    tau = float(tau)
    if not 0.0 < tau < 1.0:
        raise ValueError(f"tau must lie in (0, 1), got {tau!r}")
    return tau


def _as_psr(costs: np.ndarray, name: str = "costs", allow_zero: bool = True) -> np.ndarray:
    """A (P, S) or (P, S, R) array of costs as float (P, S, R); >= 0 (or > 0), inf = not solved."""
    c = np.asarray(costs, dtype=float)
    if c.ndim not in (2, 3):
        raise ValueError(f"{name} must have shape (P, S) or (P, S, R), got ndim {c.ndim} (shape {c.shape})")
    if c.ndim == 2:
        c = c[:, :, None]
    if 0 in c.shape:
        raise ValueError(f"{name} must be non-empty, got shape {c.shape}")
    bad = np.isnan(c) | (c < 0) | ((c == 0) & (not allow_zero))
    if bad.any():
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {bound} or inf (no nan), got {c[bad].flat[0]!r}")
    return c


def solve_cost(history: Sequence[tuple[int, float]], f_low: float, f_start: float, tau: float) -> float:
    """First evaluation count at which the convergence test f_k <= f_L + tau (f_0 - f_L) holds.

    ``history`` holds (evaluations, best merit so far) pairs, evaluations increasing; the merit may be
    inf (or nan) before the first feasible point. A slack of 1e-12 max(1, |f_L|) is added to the
    threshold so that a run that reached f_L up to rounding passes; with f_0 == f_L the test is reaching
    f_L. A problem with f_L = inf or nan (no run reached a finite merit) is solved by nobody: inf.
    Returns the count as a float, math.inf if the test never holds. f_start must be finite and not
    below f_low.
    """
    tau = _check_tau(tau)
    f_low, f_start = float(f_low), float(f_start)
    if math.isnan(f_low) or f_low == math.inf:
        return math.inf
    if not (math.isfinite(f_low) and math.isfinite(f_start)):
        raise ValueError(f"f_start and f_low must be finite, got f_start={f_start!r}, f_low={f_low!r}")
    slack = 1e-12 * max(1.0, abs(f_low))
    if f_start < f_low - slack:
        raise ValueError(f"f_start must not be below f_low (the least merit reached), got {f_start!r} < {f_low!r}")
    threshold = f_low + tau * max(f_start - f_low, 0.0) + slack
    last = -math.inf
    for evals, best in history:
        if not evals > last or evals < 0:
            raise ValueError(f"history evaluations must be >= 0 and increasing, got {evals!r} after {last!r}")
        last = evals
        if float(best) <= threshold:
            return float(evals)
    return math.inf


def convergence_costs(histories, f_low, f_start, tau: float) -> np.ndarray:
    """Costs t_{p,s,r} (shape (P, S, R), inf where not solved) of nested histories ``[p][s][r]``.

    ``f_low`` and ``f_start`` have length P. Every problem must have the same number S of solvers and
    every solver the same number R of runs (ragged nesting raises ValueError).
    """
    tau = _check_tau(tau)
    P = len(histories)
    S = len(histories[0]) if P else 0
    R = len(histories[0][0]) if S else 0
    if P == 0 or S == 0 or R == 0:
        raise ValueError(f"histories must have shape (P, S, R) with all sizes >= 1, got ({P}, {S}, {R})")
    for p, per_solver in enumerate(histories):
        if len(per_solver) != S:
            raise ValueError(f"histories must have a rectangular shape (P, S, R) = ({P}, {S}, {R}): problem {p} has {len(per_solver)} solvers")
        for s, runs in enumerate(per_solver):
            if len(runs) != R:
                raise ValueError(f"histories must have a rectangular shape (P, S, R) = ({P}, {S}, {R}): problem {p}, solver {s} has {len(runs)} runs")
    f_low, f_start = np.asarray(f_low, dtype=float), np.asarray(f_start, dtype=float)
    if f_low.shape != (P,) or f_start.shape != (P,):
        raise ValueError(f"f_low and f_start must have shape ({P},), got {f_low.shape} and {f_start.shape}")
    out = np.empty((P, S, R))
    for p in range(P):
        for s in range(S):
            for r in range(R):
                out[p, s, r] = solve_cost(histories[p][s][r], f_low[p], f_start[p], tau)
    return out


def time_costs(solved: np.ndarray, seconds: np.ndarray) -> np.ndarray:
    """Costs for a performance profile on time: the run's total time (wall or CPU) where it solved p, else inf.

    ``solved`` are per-run booleans (e.g. ``np.isfinite(convergence_costs(...))``), ``seconds`` the
    runs' total times, both of shape (P, S) or (P, S, R).
    """
    ok = np.asarray(solved)
    t = np.asarray(seconds, dtype=float)
    if ok.dtype != bool:
        raise ValueError(f"solved must be a boolean array, got dtype {ok.dtype}")
    if ok.shape != t.shape:
        raise ValueError(f"solved and seconds must have the same shape, got {ok.shape} and {t.shape}")
    if ok.any() and not (np.isfinite(t[ok]).all() and (t[ok] > 0).all()):
        raise ValueError("seconds must be finite and > 0 for every run that solved its problem")
    return _as_psr(np.where(ok, t, np.inf), "seconds", allow_zero=False).reshape(t.shape)


def _fractions(values: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, min and max over r of |{p : values[p, s, r] <= grid[i]}| / P, each (len(grid), S)."""
    P = values.shape[0]
    counts = (values[None, :, :, :] <= grid[:, None, None, None]).sum(axis=1)  # (n, S, R) integers
    # sum of integers, then one division: the mean cannot leave [min, max] by rounding
    mean = counts.sum(axis=2) / (P * values.shape[2])
    return mean, counts.min(axis=2) / P, counts.max(axis=2) / P


def _check_grid(grid, n_points: int) -> np.ndarray | None:
    if grid is not None:
        g = np.asarray(grid, dtype=float)
        if g.ndim != 1 or g.size == 0 or not np.isfinite(g).all():
            raise ValueError(f"grid must be a non-empty 1-D finite array, got shape {g.shape}")
        return g
    if int(n_points) != n_points or n_points < 2:
        raise ValueError(f"n_points must be an integer >= 2, got {n_points!r}")
    return None


def performance_profile(costs: np.ndarray, n_points: int = 200, *, grid: np.ndarray | None = None) -> Curves:
    """Performance profile rho_s(alpha) of costs (P, S) or (P, S, R) (Dolan & More 2002).

    Returns (log2_alpha, mean, lower, upper); each curve has shape (n_points, S) and is the
    right-continuous step function rho_s evaluated at alpha = 2**log2_alpha (a ratio equal to alpha
    counts; the comparison log2(r_{p,s}) <= log2_alpha is made in log2, so an alpha given as np.log2(a)
    matches a ratio a exactly). Ratios are taken per run index r; mean/lower/upper are the mean/min/max
    over r. The grid
    runs from 0 to 1.1 log2(largest finite ratio) (to 1 if every finite ratio is 1); pass ``grid``
    (log2 alpha values) to evaluate on a given axis instead. Costs must be > 0 (or inf).
    """
    c = _as_psr(costs, allow_zero=False)
    g = _check_grid(grid, n_points)
    best = c.min(axis=1, keepdims=True)  # (P, 1, R)
    with np.errstate(invalid="ignore"):
        log_ratio = np.where(np.isfinite(best), np.log2(c / best), np.inf)  # inf/inf -> nan masked: inf
    if g is None:
        finite = log_ratio[np.isfinite(log_ratio)]
        top = float(finite.max()) if finite.size else 0.0
        g = np.linspace(0.0, 1.1 * top if top > 0 else 1.0, int(n_points))
    mean, lower, upper = _fractions(log_ratio, g)
    return g, mean, lower, upper


def data_profile(costs: np.ndarray, n_vars: np.ndarray, max_budget: float | None = None,
                 n_points: int = 200, *, grid: np.ndarray | None = None) -> Curves:
    """Data profile d_s(alpha) of costs (P, S) or (P, S, R) in evaluations (More & Wild 2009).

    ``n_vars`` (length P) are the numbers of variables n_p; the budget alpha is in units of n_p + 1
    evaluations (simplex gradients). Returns (budget grid, mean, lower, upper), curves (n_points, S),
    right-continuous steps (t_{p,s} / (n_p + 1) == alpha counts). The grid runs from 0 to
    ``max_budget`` (default: 1.05 times the largest finite scaled cost, at least 1); ``grid`` overrides.
    """
    c = _as_psr(costs)
    g = _check_grid(grid, n_points)
    n = np.asarray(n_vars, dtype=float)
    if n.shape != (c.shape[0],) or not (np.isfinite(n).all() and (n >= 1).all()):
        raise ValueError(f"n_vars must be {c.shape[0]} numbers >= 1 (one per problem), got {np.asarray(n_vars)!r}")
    scaled = c / (n[:, None, None] + 1.0)
    if g is None:
        if max_budget is None:
            finite = scaled[np.isfinite(scaled)]
            max_budget = max(1.0, 1.05 * float(finite.max())) if finite.size else 1.0
        if not (math.isfinite(max_budget) and max_budget > 0):
            raise ValueError(f"max_budget must be finite and > 0, got {max_budget!r}")
        g = np.linspace(0.0, float(max_budget), int(n_points))
    mean, lower, upper = _fractions(scaled, g)
    return g, mean, lower, upper


def _finals(values: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.ndim != 3 or 0 in v.shape:
        raise ValueError(f"{name} must be a non-empty (P, S, R) array, got shape {v.shape}")
    return v


def best_known(values: np.ndarray) -> np.ndarray:
    """Least finite final certified objective per problem over solvers and runs, (P,); nan where none.

    ``values`` is (P, S, R); nan or +-inf mean the run has no certified answer.
    """
    v = _finals(values, "values")
    fin = np.where(np.isfinite(v), v, np.inf).min(axis=(1, 2))
    return np.where(np.isfinite(fin), fin, np.nan)


def _check_best(best: np.ndarray, P: int) -> np.ndarray:
    b = np.asarray(best, dtype=float)
    if b.shape != (P,):
        raise ValueError(f"best must have shape ({P},) (one value per problem), got {b.shape}")
    return b


def success_rate(final: np.ndarray, best: np.ndarray, tau: float) -> np.ndarray:
    """Per solver (S,), the fraction of runs with ``final - best <= tau * max(|best|, 1e-300)``.

    ``final`` is (P, S, R) final certified objectives (nan/inf: no certified answer, a failure),
    ``best`` the (P,) best known values. Problems whose best is nan (or +-inf) are left out of the
    denominator; if every problem is left out the rate is nan.
    """
    tau = _check_tau(tau)
    f = _finals(final, "final")
    b = _check_best(best, f.shape[0])
    keep = np.isfinite(b)
    f, b = f[keep], b[keep, None, None]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(f) & (f - b <= tau * np.maximum(np.abs(b), 1e-300))
    n = f.shape[0] * f.shape[2]
    return ok.sum(axis=(0, 2)) / n if n else np.full(f.shape[1], np.nan)


def gaps(final: np.ndarray, best: np.ndarray) -> np.ndarray:
    """Relative gaps (final - best) / max(|best|, 1e-300), shape (P, S, R); inf where no certified answer.

    The floor 1e-300 (used by ``success_rate`` too) keeps best == 0 finite, so that gap <= tau
    when the run counts as a success (up to rounding at the boundary). Where best is nan or +-inf
    the gap is inf.
    """
    f = _finals(final, "final")
    b = _check_best(best, f.shape[0])[:, None, None]
    with np.errstate(invalid="ignore", over="ignore"):
        g = (f - b) / np.maximum(np.abs(b), 1e-300)
    return np.where(np.isfinite(f) & np.isfinite(b), g, np.inf)
