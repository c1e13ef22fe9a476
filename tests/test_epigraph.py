"""The worst case over a plant set as an epigraph (autotune.epigraph), against closed forms.

``min_x max_i |x - c_i|^2`` over the plane is the squared radius of the smallest circle enclosing the points
``c_i`` (a pair's or a triple's circle: found here by brute force over all of them, an independent route), and
with a constraint ``x_1 >= a`` the optimum is a dense grid's, refined. The real solvers (nlopt COBYLA, scipy
SLSQP) see the epigraph ``min t`` s.t. ``|x - c_i|^2 <= t``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune import epigraph
from autotune.solvers import Options, PlainProblem, get_solver


def _problem(centres: np.ndarray, x1_min: float | None = None) -> PlainProblem:
    def member_f(u):
        return np.sum((np.asarray(u, dtype=float)[None, :] - centres) ** 2, axis=1)

    def g(u):
        return np.array([x1_min - u[0]]) if x1_min is not None else np.empty(0)

    return PlainProblem(names=("x0", "x1"), lb=np.zeros(2), ub=np.ones(2), f=lambda u: float(np.max(member_f(u))),
                        g=g, n_constraints=0 if x1_min is None else 1, x0=np.full(2, 0.5),
                        extras={"member_f": member_f, "n_members": len(centres), "aggregate": "worst"})


def enclosing_radius2(c: np.ndarray) -> float:
    """The smallest enclosing circle's squared radius: the smallest circle through 2 or 3 of the points that holds
    all of them (the circle is determined by at most three of them)."""
    best = math.inf
    for i, j in itertools.combinations(range(len(c)), 2):
        m = 0.5 * (c[i] + c[j])
        r2 = float(np.sum((c[i] - m) ** 2))
        if np.all(np.sum((c - m) ** 2, axis=1) <= r2 * (1 + 1e-12) + 1e-15):
            best = min(best, r2)
    for i, j, k in itertools.combinations(range(len(c)), 3):
        a, b, d = c[i], c[j], c[k]
        den = 2 * ((a[0] - d[0]) * (b[1] - d[1]) - (b[0] - d[0]) * (a[1] - d[1]))
        if abs(den) < 1e-12:
            continue
        pa, pb = np.sum(a**2) - np.sum(d**2), np.sum(b**2) - np.sum(d**2)
        m = np.array([(pa * (b[1] - d[1]) - pb * (a[1] - d[1])) / den, ((a[0] - d[0]) * pb - (b[0] - d[0]) * pa) / den])
        r2 = float(np.sum((a - m) ** 2))
        if np.all(np.sum((c - m) ** 2, axis=1) <= r2 * (1 + 1e-12) + 1e-15):
            best = min(best, r2)
    return best


@settings(max_examples=40, deadline=None)
@given(pts=st.lists(st.tuples(st.floats(0.05, 0.95), st.floats(0.05, 0.95)), min_size=2, max_size=7, unique=True),
       solver=st.sampled_from(["nlopt:LN_COBYLA", "scipy:SLSQP"]))
def test_the_epigraph_finds_the_smallest_enclosing_circle(pts, solver):
    c = np.array(pts)
    ref = enclosing_radius2(c)
    s = get_solver(solver)
    plain = _problem(c)
    assert epigraph.applies(s, plain)
    r = epigraph.solve(s, plain, np.array([0.5, 0.5]), Options(max_evals=3000, xtol_rel=1e-10, ftol_rel=1e-12))
    assert r.x.shape == (2,) and r.fun == pytest.approx(plain.f(r.x))
    assert r.fun == pytest.approx(ref, rel=1e-5, abs=1e-9), (r, ref)


def test_the_range_of_t_widens_when_the_optimum_lies_past_it():
    """Start at the points' centre (worst J ~ 0.02) with x1 >= 0.95 forced: the optimum (~0.6) lies far above
    the first range of t ([-0.02, 0.06]); the range is re-centred and widened until it holds it."""
    c = np.array([[0.4, 0.5], [0.5, 0.4], [0.45, 0.6]])
    plain = _problem(c, x1_min=0.95)
    u0 = c.mean(axis=0)
    r = epigraph.solve(get_solver("nlopt:LN_COBYLA"), plain, u0, Options(max_evals=4000, xtol_rel=1e-10,
                                                                            ftol_rel=1e-12))
    g = np.linspace(0.95, 1.0, 501)
    xx, yy = np.meshgrid(g, np.linspace(0.0, 1.0, 2001))
    grid = np.max(np.stack([(xx - a) ** 2 + (yy - b) ** 2 for a, b in c]), axis=0)
    assert float(plain.f(u0)) < 0.03 < grid.min()
    assert r.x[0] >= 0.95 - 1e-7 and "re-centred" in r.message
    assert r.fun == pytest.approx(float(grid.min()), rel=2e-4)
    assert r.fun <= float(grid.min()) * (1 + 1e-9)


def test_only_local_solvers_with_constraints_and_a_worst_case_use_it():
    plain = _problem(np.array([[0.2, 0.2], [0.8, 0.8]]))
    assert epigraph.applies(get_solver("nlopt:LN_COBYLA"), plain)
    assert not epigraph.applies(get_solver("scipy:differential_evolution"), plain)  # global: the max in f
    mean = PlainProblem(**{**plain.__dict__, "extras": dict(plain.extras, aggregate="mean")})
    assert not epigraph.applies(get_solver("nlopt:LN_COBYLA"), mean)
