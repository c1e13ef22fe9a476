"""A certified design on plants of the AMIGO test batch and Podlubny's FO plant (issue 8).

min ISE (setpoint) s.t. Ms <= 1.4, kp, ki in [0, 100] (FO-PI: lam in [0.05, 1.95]); the batch is defined in
benchmarks/amigo.py (Astrom & Hagglund, Advanced PID Control, 2006, Sec. 7.2). The default solver's design must
be certified and within 0.5 % of the best value that any run finds here, the reference being the global
strategy (multistart:LN_COBYLA, 4 local runs of at most 400 evaluations from the best of the SBL starts and
24 box samples) run in the
test: nothing is cached. Before the SBL starts the default solver returned no design (status infeasible) on
1/(s+1)^8 and Podlubny's plant with FO-PI; the whole batch is in the benchmark.
"""

from __future__ import annotations

import pytest

from autotune.solvers import Options
from autotune.tune import tune
from benchmarks.amigo import batch, problem

PLANTS = {(f, label): (expr, delay) for f, label, expr, delay in batch()}
SAMPLE = [  # (family, plant, controller)
    ("P4", "n=8", "fopi"),          # the two FO-PI failures before the SBL starts
    ("FO", "Podlubny", "fopi"),
    ("FO", "Podlubny", "pi"),
    ("P1", "T=10", "pi"),           # a lag-dominated dead-time plant
    ("P2", "T=0.1", "pi"),          # a delay-dominated one
    ("P8", "a=1.1", "fopi"),        # non-minimum-phase
    ("P5", "a=0.5", "pi"),          # four fast poles
    ("P7", "T=5,L1=0.3", "fopi"),   # an FO-PI with dead time
    ("P3", "T=0.5", "fopi"),        # three poles (the paper's P3, no dead time)
    ("P1", "T=0.05", "fopi"),       # COBYLA stalled outside Ms <= 1.4 and returned its start (4 % high): rerun
    ("P2", "T=100", "fopi"),        # the same, but the start came back an ulp off it: taken for an answer, 3.6 %
]                                   # high (the AMIGO comparison's best, cvxpy:CLARABEL: 58.4278)


@pytest.mark.parametrize("family,plant,controller", SAMPLE)
def test_default_solver_certifies_within_half_a_percent_of_the_best(family, plant, controller):
    expr, delay = PLANTS[(family, plant)]
    p = problem(expr, delay, controller)
    r = tune(p)
    assert r.feasible, (r.status, r.notes)
    assert r.certificate.values["ms"] <= 1.4
    ref = tune(p, "multistart:LN_COBYLA", options=Options(max_evals=400, max_time_s=30))
    best = min([r.objective] + ([ref.objective] if ref.feasible else []))
    assert r.objective <= best * 1.005, (r.controller, r.objective, ref.controller, ref.objective)


def test_the_sample_table_names_the_code_that_ran_it():
    """The --sample rows carry the commit like --all's (the table said "before 2026-12-24 (not recorded)" for rows
    it had just run)."""
    import io

    from benchmarks.amigo import _code, run, table

    rows = run([c for c in batch() if c[:2] == ("P4", "n=3")], reference=False, out=io.StringIO())
    assert [r["code"] for r in rows] == [_code()] * 2
    assert f"Rows from runs on: {_code()} (2 tunes)." in table(rows, reference=False)
