"""Batch strategy kind ``robust``: one tune over the plant set of all the study's cases, certified on each case.

Checked: the study file's keys and errors; the plant set is the study's cases (case 0 the nominal member); the
job key of the robust tune follows the cases' plants and not the other strategies; through the runner, the
robust design is the same on every row, every row of a design certified on the set meets the constraints, and
the largest row objective is the set's worst member objective (the rows certify it on exactly those plants).
Each failed before the kind existed (study: "give exactly one of tune, relay, fixed, nominal").
"""

from __future__ import annotations


import pytest

from autotune.batch import load_study, run_study
from autotune.batch.case import check_strategy, held_design, robust_design, run_case
from autotune.batch.jobs import case_key, n_jobs_of, robust_key
from autotune.batch.store import Store
from autotune.batch.study import Strategy, StudyFileError
from autotune.errors import ProblemFileError
from tests.study_files import short_seed_problem

STUDY = """schema = "autotune.study/1"
name = "robust"
problem = "p.toml"
[perturbation]
sampling = "monte_carlo"
cases = 2
seed = {seed}
include_nominal = {nominal}
[perturbation.relative]
J = 0.2
R = 0.2
[[strategy]]
name = "rob"
robust = {{ family = "fopi"{extra} }}
"""


def _study(tmp_path, seed=5, nominal="true", extra=', aggregate = "worst"', more=""):
    problem = short_seed_problem()
    tmp_path.mkdir(exist_ok=True)
    (tmp_path / "p.toml").write_text(problem)
    (tmp_path / "s.toml").write_text(STUDY.format(seed=seed, nominal=nominal, extra=extra) + more)
    return tmp_path / "s.toml"


def test_the_study_keys_the_plant_set_and_the_errors(tmp_path, monkeypatch):
    study = load_study(_study(tmp_path))
    (rob,) = study.strategies
    assert held_design(rob) == "robust" and check_strategy(rob)["aggregate"] == "worst"
    assert n_jobs_of(study) == len(study.cases) + 1  # the robust tune is a job of its own
    p = study.robust_problem("worst")
    ps = p.plant_set
    assert ps.labels == ("case 0", "case 1", "case 2") and ps.nominal == 0 and ps.aggregate == "worst"
    assert ps.members == tuple(study.problem_for(c).plant for c in study.cases) and ps.members[0] == study.problem.plant
    assert len(set(ps.members)) == 3

    key = robust_key(study, rob)
    assert case_key(study, study.cases[1], rob) == case_key(study, study.cases[1], rob, key)
    other = load_study(_study(tmp_path / "o", seed=6))
    assert robust_key(other, rob) != key  # other cases, another plant set
    more = load_study(_study(tmp_path / "m", more='[[strategy]]\nname = "f"\nfixed = { kp = 2, ki = 1 }\n'))
    assert robust_key(more, rob) == key  # another strategy does not change the set

    assert load_study(_study(tmp_path, extra="")).strategies[0].spec["aggregate"] == "worst"
    with pytest.raises(StudyFileError, match=r"strategy\[0\]\.robust\.aggregate: must be one of worst, mean, nominal"):
        load_study(_study(tmp_path, extra=', aggregate = "median"'))
    with pytest.raises(StudyFileError, match=r"strategy\[0\]\.robust\.aggregate: 'nominal' needs the nominal plant"):
        load_study(_study(tmp_path, nominal="false", extra=', aggregate = "nominal"'))
    with pytest.raises(StudyFileError, match=r"strategy\[0\]\.robust\.warm_start: unknown key"):
        load_study(_study(tmp_path, extra=', warm_start = "nominal"'))
    monkeypatch.setattr("autotune.batch.study.MAX_MEMBERS", 2)
    with pytest.raises(StudyFileError, match=r"strategy\[0\]\.robust: tunes over all 3 cases as one plant set; a plant "
                                             r"set has at most 2 members"):
        load_study(_study(tmp_path))
    monkeypatch.undo()
    with pytest.raises(ProblemFileError, match=r"robust\.solver: 'casadi:ipopt' formulates one plant alone"):
        check_strategy(Strategy("x", "robust", {"family": "pi", "solver": "casadi:ipopt"}))
    with pytest.raises(ValueError, match="kind 'robust' needs its design"):
        run_case(study.problem, rob, None)


def test_through_the_runner_the_design_is_held_certified_and_its_worst_row_is_the_sets(tmp_path):
    study = load_study(_study(tmp_path))
    (rob,) = study.strategies
    df = run_study(study, tmp_path / "out", jobs=1, quiet=True, report=False)
    store = Store.open(tmp_path / "out", study)
    try:
        stored = store.get(robust_key(study, rob))
    finally:
        store.close()
    assert stored["status"] == "ok"
    d = stored["design"]
    assert d["members"] == len(study.cases) == len(df) and d["aggregate"] == "worst"
    assert d == robust_design(study.robust_problem("worst"), rob)  # the stored job is the tune over the cases
    assert sorted(df.case_id) == [c.case_id for c in study.cases] and (df.status == "ok").all()
    assert (df.kp == d["kp"]).all() and (df.ki == d["ki"]).all() and (df.lam == d["lam"]).all()
    assert d["feasible"]  # certified on the set, so on each of its members: every row
    assert df.feasible.all() and (df.max_violation == 0.0).all()
    assert df.objective.max() == pytest.approx(d["worst_objective"], rel=0, abs=1e-9)
    assert d["objective"] == d["worst_objective"]  # aggregate worst
    assert (df.solver_status == f"robust ({d['solver_status']})").all()
    assert df.notes.str.contains(f"robust design over 3 cases \\(worst\\): set objective {d['objective']:.9g}").all()


def test_the_search_time_budget_is_per_member(tmp_path):
    """Each evaluation over the set costs one per member: tune()'s default time budget is one per member, so that
    a budget the set's search reaches (a wall clock, machine load) does not decide the design; the seed goes with
    it; a single plant keeps the default."""
    from autotune.solvers import Options
    from autotune.tune import default_options

    study = load_study(_study(tmp_path))
    assert default_options(study.robust_problem("worst"), 3) == Options(seed=3, max_time_s=3 * Options.max_time_s)
    assert default_options(study.problem, 3) == Options(seed=3)
