"""Solver adapters by name, e.g. ``get_solver("nlopt:LN_COBYLA")``; see ``list_solvers()``."""

from __future__ import annotations

from autotune.solvers.base import Options, PlainProblem, Solver, SolverResult, Status

_FAMILIES = {
    "scipy": ("autotune.solvers.scipy_solvers", ("SLSQP", "trust-constr", "differential_evolution")),
    "nlopt": ("autotune.solvers.nlopt_solvers", ("LN_COBYLA", "LD_SLSQP", "GN_ISRES", "GN_ORIG_DIRECT")),
    "multistart": ("autotune.solvers.multistart", ("LN_COBYLA", "SLSQP")),
    "casadi": ("autotune.solvers.casadi_solver", ("ipopt",)),
    "cvxpy": ("autotune.solvers.cvxpy_solver", ("CLARABEL", "SCS")),
}


def names() -> tuple[str, ...]:
    return tuple(f"{lib}:{m}" for lib, (_, methods) in _FAMILIES.items() for m in methods)


def get_solver(name: str) -> Solver:
    """The adapter called ``library:METHOD``; ValueError naming the known ones otherwise."""
    lib, _, method = str(name).partition(":")
    if lib not in _FAMILIES or method not in _FAMILIES[lib][1]:
        raise ValueError(f"unknown solver {name!r}; known: {', '.join(names())}")
    import importlib

    return importlib.import_module(_FAMILIES[lib][0]).make(method)


def list_solvers() -> list[dict]:
    out = []
    for n in names():
        s = get_solver(n)
        out.append({"name": n, "installed": s.available(), "capabilities": sorted(s.capabilities),
                    "exact_formulation": s.exact_formulation, "stochastic": s.stochastic})
    return out


__all__ = ["Options", "PlainProblem", "Solver", "SolverResult", "Status", "get_solver", "list_solvers", "names"]
