"""Warm starts across the cases of a batch: ``warm_start = "nominal"`` on a tune strategy.

The strategy is tuned once on the nominal plant (a stored nominal job, run first); every case's tune starts
from that optimum. Checked: the study file's key and its errors; a warm-started case reaches the cold start's
certified objective with fewer search evaluations and says it was warm-started; an infeasible warm start (or
none) gives the cold start's design; through the runner, the rows do not depend on the order in which the
cases run or on the number of workers. Each failed before the option existed (unknown key warm_start).
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from autotune.batch import load_study, run_study
from autotune.batch.case import check_strategy, nominal_design, run_case, uses_nominal
from autotune.batch.jobs import case_key, n_jobs_of, nominal_key
from autotune.batch.study import Strategy, StudyFileError
from autotune.errors import ProblemFileError
from autotune.io.problem_file import load_problem_dict

from tests.bad_input_cases.tuning import _problem
from tests.study_files import short_seed_problem

STUDY = """schema = "autotune.study/1"
name = "warm"
problem = "p.toml"
[perturbation]
sampling = "monte_carlo"
cases = {cases}
seed = 5
include_nominal = true
[perturbation.relative]
J = 0.2
R = 0.2
[[strategy]]
name = "pi"
tune = {{ family = "pi" }}
[[strategy]]
name = "pi_warm"
tune = {{ family = "pi", warm_start = {warm} }}
"""


def _pi(expr):
    return load_problem_dict(_problem(expr=expr, family="pi", kp=(0, 100), ki=(0, 100),
                                      constraints=[("ms", "<=", 1.4)]))


def _study(tmp_path, cases=3, warm='"nominal"'):
    problem = short_seed_problem()
    (tmp_path / "p.toml").write_text(problem)
    (tmp_path / "s.toml").write_text(STUDY.format(cases=cases, warm=warm))
    return tmp_path / "s.toml"


def test_the_study_key_and_its_errors(tmp_path):
    study = load_study(_study(tmp_path))
    cold, warm = study.strategies
    assert not uses_nominal(cold) and uses_nominal(warm)
    assert check_strategy(warm)["warm_start"] == "nominal" and check_strategy(cold)["warm_start"] == "none"
    assert n_jobs_of(study) == 2 * len(study.cases) + 1  # the warm strategy's nominal tune is a job of its own
    case = study.cases[1]
    assert case_key(study, case, warm) != case_key(study, case, Strategy("pi_warm", "tune", {"family": "pi"}))
    assert nominal_key(study, warm) != nominal_key(study, cold)  # each warm strategy has its own nominal tune
    with pytest.raises(StudyFileError, match=r"strategy\[1\]\.tune\.warm_start: must be one of 'none', 'nominal'"):
        load_study(_study(tmp_path, warm='"neighbour"'))
    bad = STUDY.format(cases=2, warm='"nominal"').replace('name = "pi_warm"\ntune =', 'name = "pi_warm"\nnominal =')
    (tmp_path / "s.toml").write_text(bad)
    with pytest.raises(StudyFileError, match=r"strategy\[1\]\.nominal.*warm_start"):
        load_study(tmp_path / "s.toml")
    with pytest.raises(ProblemFileError, match="warm_start"):
        check_strategy(Strategy("x", "tune", {"family": "pi", "warm_start": True}))


@pytest.fixture(scope="module")
def neighbours():
    """Two neighbouring plants, the strategy's nominal design on the first, the cold row on the second."""
    strategy = Strategy("pi_warm", "tune", {"family": "pi", "warm_start": "nominal"})
    nominal, case = _pi("1/(s + 1)^3"), _pi("1/(1.1*s + 1)^3")
    design = nominal_design(nominal, strategy)
    cold = run_case(case, Strategy("pi", "tune", {"family": "pi"}))
    return strategy, case, design, cold


def test_a_warm_started_case_reaches_the_cold_optimum_with_fewer_evaluations(neighbours):
    strategy, case, design, cold = neighbours
    warm = run_case(case, strategy, design)
    assert cold["feasible"] and warm["feasible"]
    assert warm["objective"] == pytest.approx(cold["objective"], rel=1e-6)
    assert warm["nfev"] < cold["nfev"]
    assert f"warm start from the nominal optimum kp = {design['kp']:.6g}" in warm["notes"]
    assert "the search started there alone" in warm["notes"]
    assert "warm start" not in cold["notes"]


def test_an_infeasible_or_missing_warm_start_gives_the_cold_design(neighbours):
    """A warm start the search finds infeasible (an unstable loop) is set aside: the SBL starts decide, as cold."""
    strategy, case, design, cold = neighbours
    far = run_case(case, strategy, {"kp": 100.0, "ki": 100.0, "lam": 1.0})
    assert "not feasible on this plant at search fidelity" in far["notes"]
    none = run_case(case, strategy, None)
    assert "no nominal design was given, cold start" in none["notes"]
    for row in (far, none):
        assert (row["kp"], row["ki"], row["objective"]) == (cold["kp"], cold["ki"], cold["objective"])


def test_through_the_runner_rows_do_not_depend_on_the_order_or_the_workers(tmp_path):
    """Two workers in case order, then one worker with the cases reversed: the same rows. The warm rows meet the
    cold rows' certified objectives to 1e-6 with fewer evaluations in all, and name the nominal design."""
    path = _study(tmp_path)
    study = load_study(path)
    a = run_study(study, tmp_path / "a", jobs=2, quiet=True, report=False)
    b = run_study(dataclasses.replace(study, cases=tuple(reversed(study.cases))), tmp_path / "b", jobs=1,
                  quiet=True, report=False)
    cols = ["case_id", "strategy", "kp", "ki", "lam", "objective", "nfev", "feasible", "notes"]
    a, b = (df.sort_values(["strategy", "case_id"])[cols].reset_index(drop=True) for df in (a, b))
    assert a.equals(b)
    cold, warm = (a[a.strategy == s].set_index("case_id") for s in ("pi", "pi_warm"))
    assert len(warm) == len(study.cases) and warm.feasible.all() and cold.feasible.all()
    assert ((warm.objective - cold.objective).abs() <= 1e-6 * cold.objective).all()
    assert warm.nfev.sum() < 0.8 * cold.nfev.sum()
    nominal = cold.loc[0]  # case 0 is the nominal plant: its cold design is the warm start of every case
    assert all(f"warm start from the nominal optimum kp = {nominal.kp:.6g}" in n for n in warm.notes)
    assert math.isfinite(nominal.objective)
