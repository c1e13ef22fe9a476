"""The plain form's stated gradient (PlainProblem.jac) against differences of its own f and g, and the tunes that
use it against the same tunes by forward differences (issue 8: FD cost three of every four evaluations of an FO-PI
SLSQP tune)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import autotune.tune as at
from autotune.io.problem_file import load_problem
from autotune.plain_form import compile_problem
from benchmarks.amigo import problem as amigo_problem

SEED = "problems/dc_motor_table1.toml"


def _problems():
    """name -> (problem, the largest unit-box kp, ki sampled: stable loops)."""
    seed = load_problem(SEED)
    return {"seed-fopi": (at.with_family(seed, "fopi"), 0.2), "seed-pi": (at.with_family(seed, "pi"), 0.2),
            "amigo-ms-fopi": (amigo_problem("1/(s+1)^3", 0.0, "fopi"), 0.02),   # Ms <= 1.4: the Ms gradient
            "amigo-delay-pi": (amigo_problem("1/(1+10 s)", 1.0, "pi"), 0.05)}


@pytest.mark.parametrize("name", ["seed-fopi", "seed-pi", "amigo-ms-fopi", "amigo-delay-pi"])
def test_the_stated_gradient_is_the_slope_of_f_and_g(name):
    """Central differences of the plain f and g at random unit-box points (stable, finite objective: where the
    gradient is stated), to 1e-4 of each row (measured ~1e-7; the peak |u| and the boundary distance are
    forward differences inside, at 1e-5 of the box)."""
    p, top = _problems()[name]
    plain = compile_problem(p)
    rng = np.random.default_rng(11)
    stated = 0
    for _ in range(30):
        u = rng.uniform(0.002, top, plain.n)
        if "lam" in plain.names:
            u[plain.names.index("lam")] = rng.uniform(0.2, 0.6)
        jac = plain.jac(u)
        if jac is None:
            continue
        df, dg = jac
        ref_f, ref_g = np.zeros(plain.n), np.zeros((plain.n_constraints, plain.n))
        for i in range(plain.n):
            h = 1e-6 * max(u[i], 1e-3)
            up, down = u.copy(), u.copy()
            up[i] += h
            down[i] -= h
            ref_f[i] = (plain.f(up) - plain.f(down)) / (2 * h)
            ref_g[:, i] = (plain.g(up) - plain.g(down)) / (2 * h)
        assert np.max(np.abs(df - ref_f)) <= 1e-4 * np.max(np.abs(ref_f)), (u, df, ref_f)
        for row, ref in zip(dg, ref_g):
            assert np.max(np.abs(row - ref)) <= 1e-4 * max(np.max(np.abs(ref)), 1e-6), (u, dg, ref_g)
        stated += 1
    assert stated >= 10


def _without_stated_gradients(monkeypatch):
    real = at.compile_problem
    monkeypatch.setattr(at, "compile_problem", lambda problem, pool=None: dataclasses.replace(real(problem, pool),
                                                                                              jac=None))


@pytest.mark.parametrize("solver", ["scipy:SLSQP", "nlopt:LD_SLSQP"])
@pytest.mark.parametrize("family", ["fopi", "pi"])
def test_stated_gradients_reach_the_differenced_tunes_optimum_in_fewer_evaluations(family, solver, monkeypatch):
    """The certified ISE of the seed problem with stated gradients equals the forward-difference tune's to 1e-6
    (0.160274 fopi, 0.170606 pi) in fewer evaluations (measured 51 -> 16 fopi, 37 -> 15 pi with scipy:SLSQP)."""
    p = load_problem(SEED)
    stated = at.tune(p, solver, family=family)
    _without_stated_gradients(monkeypatch)
    differenced = at.tune(p, solver, family=family)
    assert stated.feasible and differenced.feasible
    assert stated.objective == pytest.approx(differenced.objective, rel=1e-6)
    assert stated.objective == pytest.approx({"fopi": 0.160274, "pi": 0.170606}[family], abs=1e-6)
    assert stated.nfev < differenced.nfev
