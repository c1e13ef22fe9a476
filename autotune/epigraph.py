"""The worst case over a plant set as an epigraph, for local solvers that take constraints.

``min_x max_i J_i(x)`` (``aggregate = "worst"``) has a kink wherever the worst member changes, and a local solver's
models of the max stall there. A solver that takes constraints is given the smooth equivalent instead: one more
variable ``t`` and ``min t`` subject to ``J_i(x) - t <= 0`` on every member, next to the problem's own constraints
(stability, margins, effort: each already the worst over the members). At its solution ``t = max_i J_i(x)``.

``t`` lives in the unit box like the design: ``t = t_lo + t_span v``, ``v`` in [0, 1], centred on the worst
objective at the start with a half-width of twice its size; when the answer ends on an end of that range (the
optimum lies beyond it), the range is re-centred there and widened 4x, at most WIDENINGS times. The answer is
given back in the problem's own variables: the design ``x`` and ``fun`` = the worst objective there.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from autotune.solvers import Options, PlainProblem, Solver, SolverResult

#: re-centrings of the range of t when the answer ends on one of its ends
WIDENINGS = 3
#: the first step of derivative-free solvers in t's unit variable (an eighth of the start's half-width)
T_STEP = 0.0625


def applies(solver: Solver, plain: PlainProblem) -> bool:
    """Whether :func:`solve` poses ``plain`` as an epigraph for ``solver``: a worst case over a plant set (not asked
    as the max in f: ``extras["worst_case"] = "max"``) of two or more members (the max of one is its objective), a
    local solver that takes constraints, a free parameter."""
    return (plain.extras.get("aggregate") == "worst" and plain.extras.get("worst_case", "epigraph") == "epigraph"
            and plain.extras.get("n_members", 1) > 1 and {"local", "constraints"} <= solver.capabilities
            and plain.n > 0)


def epigraph_problem(plain: PlainProblem, t_lo: float, t_span: float, scale: float) -> PlainProblem:
    """``min t`` s.t. ``g(x) <= 0`` and ``(J_i(x) - t)/scale <= 0``, ``t = t_lo + t_span v``; variables ``(x, v)``."""
    member_f, n_members = plain.extras["member_f"], int(plain.extras["n_members"])

    def t_of(z):
        return t_lo + t_span * float(np.clip(z[-1], 0.0, 1.0))

    def g(z):
        z = np.asarray(z, dtype=float)
        return np.concatenate([plain.g(z[:-1]), np.clip((member_f(z[:-1]) - t_of(z)) / scale, -1e3, 1e3)])

    return PlainProblem(
        names=plain.names + ("t_worst",), lb=np.append(plain.lb, 0.0), ub=np.append(plain.ub, 1.0),
        f=t_of, g=g, n_constraints=plain.n_constraints + n_members, x0=np.append(plain.x0, 0.5),
        extras=dict(plain.extras, g_layout=list(plain.extras.get("g_layout", []))
                    + [f"member {i}: (objective - t) / {scale:.3g}" for i in range(n_members)]))


def solve(solver: Solver, plain: PlainProblem, u0, options: Options) -> SolverResult:
    """``solver.solve(plain, u0, options)``, through the epigraph when :func:`applies`; the answer in ``plain``'s
    variables either way."""
    if not applies(solver, plain):
        return solver.solve(plain, u0, options)
    t0 = time.perf_counter()
    u = np.asarray(u0, dtype=float)
    j0 = float(np.max(plain.extras["member_f"](u)))
    scale = max(abs(j0), 1e-12)
    centre, half = j0, 2.0 * scale
    step = (None if options.initial_step is None
            else tuple(np.broadcast_to(options.initial_step, (plain.n,))) + (T_STEP,))
    nfev, note = 0, ""
    for k in range(WIDENINGS + 1):
        ep = epigraph_problem(plain, centre - half, 2.0 * half, scale)
        z0 = np.append(u, float(np.clip((j0 - (centre - half)) / (2.0 * half), 0.0, 1.0)))
        budget = max(options.max_evals - nfev, 1)
        r = solver.solve(ep, z0, dataclasses.replace(options, max_evals=budget, initial_step=step))
        nfev += r.nfev
        z = np.asarray(r.x, dtype=float)
        if z.shape != (plain.n + 1,) or not np.all(np.isfinite(z)):
            return dataclasses.replace(r, nfev=nfev, wall_s=time.perf_counter() - t0)
        u, v = z[:-1], float(z[-1])
        j0 = float(np.max(plain.extras["member_f"](u)))
        if not (v <= 1e-6 or v >= 1.0 - 1e-6) or k == WIDENINGS or nfev >= options.max_evals:
            break
        centre, half = j0, 4.0 * half  # the optimum lies past an end of t's range: re-centre and widen
        note = f"; t's range re-centred {k + 1} time(s)"
    return SolverResult(u, float(plain.f(u)), r.status, nfev, time.perf_counter() - t0,
                        f"{r.message} (worst case as an epigraph{note})".strip(), r.native_status)


def note(solver: Solver, plain: PlainProblem) -> str | None:
    """The tuner's note when :func:`solve` used the epigraph."""
    if not applies(solver, plain):
        return None
    return (f"worst case posed as an epigraph for {solver.name}: min t s.t. J_i <= t on each of the "
            f"{plain.extras['n_members']} members "
            "(one more variable; the constraints hold on every member)")
