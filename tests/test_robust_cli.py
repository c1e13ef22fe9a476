"""``autotune tune`` on a problem with a [plant_set] (issue 10): per-member JSON, the verification, --verify 0."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from autotune.evaluation import evaluate
from autotune.io.problem_file import load_problem
from autotune.models.controllers import FOPID
from tests.bad_input_cases import run_cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    text = (ROOT / "problems" / "dc_motor_robust.toml").read_text().replace("cases = 16", "cases = 1")
    p = tmp_path_factory.mktemp("robust") / "small.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def tuned(small):
    r = run_cli(["tune", small, "--family", "pi", "--verify", "4", "--json"])
    assert r.code == 0, r.stderr
    assert all(line.startswith("autotune: note: verify") for line in r.stderr.strip().splitlines()), r.stderr
    return json.loads(r.stdout)


def test_the_json_has_each_member_and_the_verification(small, tuned):
    problem = load_problem(small)
    assert [m["label"] for m in tuned["members"]] == list(problem.plant_set.labels)
    assert tuned["objective"]["aggregate"] == "worst"
    assert tuned["objective"]["value"] == max(m["objective"] for m in tuned["members"])
    assert tuned["feasible"] == all(m["feasible"] for m in tuned["members"])
    ver = tuned["verification"]
    assert ver["plants"] == 4 + 32 and ver["ok"] == (ver["violations"] == 0)
    assert tuned["refine"] == {"rounds": 0, "added": [], "notes": []}
    # the worst effort of the verification is that of one of its plants, certified again here
    from autotune.io.plant_set_file import verification_plants
    import dataclasses

    plants, labels = verification_plants(problem.plant_set, 4)
    c = FOPID(tuned["controller"]["kp"], tuned["controller"]["ki"], 1.0)
    worst = ver["worst"]["u_peak_setpoint"]
    g = dict(zip(labels, plants))[worst["plant"]]
    ev = evaluate(dataclasses.replace(problem, plant=g, plant_set=None), c)
    assert ev.values["u_peak_setpoint"] == worst["value"]
    bad = sum(not evaluate(dataclasses.replace(problem, plant=p, plant_set=None), c).feasible for p in plants)
    assert ver["violations"] == bad


def test_verify_0_is_the_set_alone_and_the_text_says_so(small, tuned):
    r = run_cli(["tune", small, "--family", "pi", "--verify", "0"])
    assert r.code == 0 and r.stderr == "", r.stderr
    assert "verified    not beyond the set (--verify 0)" in r.stdout
    assert f"C(s) = {FOPID(tuned['controller']['kp'], tuned['controller']['ki'], 1.0)}" in r.stdout
    assert r.stdout.count("  True") + r.stdout.count("  False") >= 2  # one line per member


def test_a_formulation_solver_is_refused_for_a_set(small):
    r = run_cli(["tune", small, "--solver", "cvxpy:CLARABEL", "--verify", "0"])
    assert r.code == 2 and "--solver cvxpy:CLARABEL: formulates the nominal plant alone" in r.stderr, r.stderr
    from autotune.tune import tune

    with pytest.raises(ValueError, match="a plant set needs a solver of f and g"):
        tune(load_problem(small), polish="casadi:ipopt")
