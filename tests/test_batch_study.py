"""Study files (schema autotune.study/1): key-path errors, sampling, perturbed problems."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autotune.batch import StudyFileError, load_study
from autotune.models.dc_motor import DCMotor
from autotune.models.fractional_tf import FractionalTF

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "problems" / "dc_motor_table1.toml"
NOMINAL = dict(J=0.03, b=0.019, K=0.1331, R=6.0, L=4.5e-3)

HEAD = 'schema = "autotune.study/1"\nname = "t"\nproblem = "{problem}"\n'
STRATS = '[[strategy]]\nname = "pi"\ntune = {{ family = "pi" }}\n[[strategy]]\nname = "f"\nfixed = {{ kp = 2, ki = 1 }}\n'
LHS = ('[perturbation]\nsampling = "latin_hypercube"\ncases = {n}\nseed = {seed}\ninclude_nominal = true\n'
       '[perturbation.relative]\nJ = 0.2\nb = 0.1\nK = 0.05\nR = 0.2\nL = 0.3\n')
TERMS_PROBLEM = """schema = "autotune.problem/1"
name = "terms"
[plant]
num = [[2.0, 0]]
den = [[0.5, 2.2], [1.5, 0.9], [1.0, 0]]
delay_s = 0.1
[objective]
metric = "ise_setpoint"
"""


def write(tmp_path, body, problem=TABLE1, name="s.toml"):
    p = tmp_path / name
    p.write_text(HEAD.format(problem=problem) + body)
    return p


def lhs(tmp_path, n=16, seed=7, name="s.toml"):
    return load_study(write(tmp_path, LHS.format(n=n, seed=seed) + STRATS.format(), name=name))


@pytest.mark.parametrize("body, path, why", [
    ('[perturbation]\nsampling = "sobol"\n', r"perturbation\.sampling", "must be one of"),
    ('[perturbation]\nsampling = "latin_hypercube"\n[perturbation.relative]\nJ = 0.2\n', r"perturbation\.cases",
     "missing"),
    ('[perturbation]\nsampling = "latin_hypercube"\ncases = 2.5\n[perturbation.relative]\nJ = 0.2\n',
     r"perturbation\.cases", "integer"),
    ('[perturbation]\nsampling = "monte_carlo"\ncases = 4\n[perturbation.relative]\nJ = 1.0\n',
     r"perturbation\.relative\.J", r"\[0, 1\)"),
    ('[perturbation]\nsampling = "corners"\n[perturbation.relative]\nQ = 0.1\n', r"perturbation\.relative\.Q",
     "unknown parameter"),
    ('[perturbation]\nsampling = "corners"\n[perturbation.relative]\n"den[1].coef" = 0.1\n',
     r"perturbation\.relative\.den\[1\]\.coef", "num/den terms"),
    ('[perturbation]\nsampling = "grid"\n[perturbation.relative]\nJ = 0.1\n', r"perturbation\.levels", "missing"),
    ('[perturbation]\nsampling = "grid"\nlevels = 400\n[perturbation.relative]\nJ = 0.1\nR = 0.1\n',
     r"perturbation\.levels", "160000 cases; the limit is 100000"),
    ('[perturbation]\nsampling = "corners"\ncases = 3\n[perturbation.relative]\nJ = 0.1\n',
     r"perturbation\.cases", "not used"),
    ('[perturbation]\nsampling = "list"\ncases = [{ J = -1.1 }]\n', r"perturbation\.cases\[0\]\.J", "> 0"),
    ('[perturbation]\nsampling = "list"\ninclude_nominal = "yes"\ncases = [{ J = 1.1 }]\n',
     r"perturbation\.include_nominal", "true or false"),
    ('[perturbation]\nsampling = "list"\ncases = [{ J = 1.1 }]\nextra = 1\n', r"perturbation\.extra", "unknown key"),
])
def test_perturbation_errors_name_their_key_path(tmp_path, body, path, why):
    with pytest.raises(StudyFileError, match=rf"s\.toml: {path}: .*{why}"):
        load_study(write(tmp_path, body + STRATS.format()))


@pytest.mark.parametrize("strategies, path, why", [
    ('', r"strategy", "missing"),
    ('[[strategy]]\nname = "a"\n', r"strategy\[0\]", "exactly one of tune, relay, fixed, nominal"),
    ('[[strategy]]\nname = "a"\ntune = { family = "pd" }\n', r"strategy\[0\]\.tune\.family", "must be one of"),
    ('[[strategy]]\nname = "a"\ntune = { solver = "nlopt:NOPE" }\n', r"strategy\[0\]\.tune\.solver",
     "unknown solver"),
    ('[[strategy]]\nname = "a"\nfixed = { kp = 1 }\n', r"strategy\[0\]\.fixed\.ki", "missing"),
    ('[[strategy]]\nname = "a"\nfixed = { kp = 1, ki = 1, lam = 2.5 }\n', r"strategy\[0\]\.fixed\.lam", r"\(0, 2\)"),
    ('[[strategy]]\nname = "a"\nrelay = { rule = "zn" }\n', r"strategy\[0\]\.relay\.rule", "must be one of"),
    ('[[strategy]]\nname = "a"\nfixed = { kp = 1, ki = 1 }\n[[strategy]]\nname = "a"\nfixed = { kp = 1, ki = 2 }\n',
     r"strategy\[1\]\.name", "used twice"),
    ('[[strategy]]\nname = "a b"\nfixed = { kp = 1, ki = 1 }\n', r"strategy\[0\]\.name", "letters"),
])
def test_strategy_errors_name_their_key_path(tmp_path, strategies, path, why):
    body = '[perturbation]\nsampling = "list"\ncases = [{ J = 1.1 }]\n' + strategies
    with pytest.raises(StudyFileError, match=rf"s\.toml: {path}: .*{why}"):
        load_study(write(tmp_path, body))


def test_top_level_errors(tmp_path):
    with pytest.raises(StudyFileError, match=r"s\.toml: schema: expected 'autotune.study/1'"):
        p = tmp_path / "s.toml"
        p.write_text('schema = "autotune.problem/1"\n')
        load_study(p)
    with pytest.raises(StudyFileError, match=r"s\.toml: problem: .*nope\.toml: no such problem file"):
        load_study(write(tmp_path, STRATS.format(), problem="nope.toml"))
    with pytest.raises(StudyFileError, match=r"missing\.toml: no such study file"):
        load_study(tmp_path / "missing.toml")


def test_problem_path_is_relative_to_the_study_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "p.toml").write_text(TABLE1.read_text())
    s = load_study(write(tmp_path / "sub", '[perturbation]\nsampling = "list"\ncases = [{ J = 1.1 }]\n'
                         + STRATS.format(), problem="../p.toml"))
    assert s.problem_path == (tmp_path / "p.toml").resolve()


def test_latin_hypercube_is_reproducible_stratified_and_within_the_half_widths(tmp_path):
    n = 16
    a, b, c = lhs(tmp_path, n, 7, "a.toml"), lhs(tmp_path, n, 7, "b.toml"), lhs(tmp_path, n, 8, "c.toml")
    ma = np.array([[k.multipliers[p] for p in a.params] for k in a.cases[1:]])
    mb = np.array([[k.multipliers[p] for p in b.params] for k in b.cases[1:]])
    mc = np.array([[k.multipliers[p] for p in c.params] for k in c.cases[1:]])
    assert np.array_equal(ma, mb) and not np.allclose(ma, mc)
    assert a.content_hash == b.content_hash != c.content_hash
    half = np.array([0.2, 0.1, 0.05, 0.2, 0.3])
    assert a.params == ("J", "b", "K", "R", "L") and ma.shape == (n, 5)
    u = (ma - 1.0) / half  # in [-1, 1]
    assert np.all(np.abs(u) <= 1.0)
    # a Latin hypercube: each of the n equal strata of each parameter holds exactly one case
    strata = np.floor((u + 1.0) / 2.0 * n).astype(int)
    for j in range(5):
        assert sorted(strata[:, j]) == list(range(n)), j
    for k in a.cases[1:]:  # actual values = multiplier x nominal
        for p in a.params:
            assert k.values[p] == k.multipliers[p] * NOMINAL[p]


def test_case_zero_is_the_nominal_plant(tmp_path):
    s = lhs(tmp_path, 4)
    assert [k.case_id for k in s.cases] == [0, 1, 2, 3, 4]
    assert s.cases[0].multipliers == {p: 1.0 for p in s.params}
    assert s.cases[0].values == NOMINAL
    assert s.problem_for(s.cases[0]) is s.problem
    s2 = load_study(write(tmp_path, (LHS.format(n=4, seed=7) + STRATS.format()).replace(
        "include_nominal = true", "include_nominal = false")))
    assert [k.case_id for k in s2.cases] == [1, 2, 3, 4]
    assert [k.multipliers for k in s2.cases] == [k.multipliers for k in s.cases[1:]]


def test_grid_corners_and_list_cases(tmp_path):
    g = load_study(write(tmp_path, '[perturbation]\nsampling = "grid"\nlevels = 3\ninclude_nominal = false\n'
                                   '[perturbation.relative]\nJ = 0.2\nR = 0.1\n' + STRATS.format()))
    assert sorted((round(k.multipliers["J"], 12), round(k.multipliers["R"], 12)) for k in g.cases) == sorted(
        (j, r) for j in (0.8, 1.0, 1.2) for r in (0.9, 1.0, 1.1))
    c = load_study(write(tmp_path, '[perturbation]\nsampling = "corners"\n[perturbation.relative]\nJ = 0.2\n'
                                   'K = 0.1\nL = 0.5\n' + STRATS.format()))
    assert len(c.cases) == 1 + 8
    assert {tuple(round(k.multipliers[p], 12) for p in "JKL") for k in c.cases[1:]} == {
        (j, k, l) for j in (0.8, 1.2) for k in (0.9, 1.1) for l in (0.5, 1.5)}
    li = load_study(write(tmp_path, '[perturbation]\nsampling = "list"\ninclude_nominal = false\n'
                                    '[[perturbation.cases]]\nJ = 1.1\nK = 0.9\n[[perturbation.cases]]\nR = 1.3\n'
                          + STRATS.format()))
    assert li.params == ("J", "K", "R")
    assert [dict(k.multipliers) for k in li.cases] == [{"J": 1.1, "K": 0.9, "R": 1.0}, {"J": 1.0, "K": 1.0, "R": 1.3}]


def test_problem_for_changes_exactly_the_named_dc_motor_parameter(tmp_path):
    s = load_study(write(tmp_path, '[perturbation]\nsampling = "list"\ninclude_nominal = false\n'
                                   'cases = [{ R = 1.25 }]\n' + STRATS.format()))
    p = s.problem_for(s.cases[0])
    want = DCMotor(0.03, 0.019, 0.1331, 6.0 * 1.25, 4.5e-3).tf()
    assert p.plant.num.terms == want.num.terms and p.plant.den.terms == want.den.terms
    assert p.plant.num.terms != s.problem.plant.num.terms
    assert (p.constraints, p.objective, p.design, p.relay) == (s.problem.constraints, s.problem.objective,
                                                               s.problem.design, s.problem.relay)


@pytest.mark.parametrize("param, mult, change", [
    ("den[1].coef", 1.2, lambda num, den, d: (num, [den[0], (1.5 * 1.2, 0.9), den[2]], d)),
    ("den[0].order", 0.95, lambda num, den, d: (num, [(0.5, 2.2 * 0.95), den[1], den[2]], d)),
    ("num[0].coef", 0.8, lambda num, den, d: ([(2.0 * 0.8, 0)], den, d)),
    ("delay_s", 1.5, lambda num, den, d: (num, den, 0.1 * 1.5)),
])
def test_problem_for_changes_exactly_the_named_term(tmp_path, param, mult, change):
    (tmp_path / "terms.toml").write_text(TERMS_PROBLEM)
    s = load_study(write(tmp_path, f'[perturbation]\nsampling = "list"\ninclude_nominal = false\n'
                                   f'cases = [{{ "{param}" = {mult} }}]\n' + STRATS.format(), problem="terms.toml"))
    assert s.params == (param,)
    num, den, d = change([(2.0, 0)], [(0.5, 2.2), (1.5, 0.9), (1.0, 0)], 0.1)
    want = FractionalTF.from_terms(num, den, d)
    got = s.problem_for(s.cases[0]).plant
    assert got.num.terms == want.num.terms and got.den.terms == want.den.terms
    assert got.delay_s == want.delay_s
    assert s.cases[0].values[param] == pytest.approx(dict(zip(("den[1].coef", "den[0].order", "num[0].coef",
                                                               "delay_s"), (1.8, 2.09, 1.6, 0.15)))[param],
                                                     rel=1e-15)


def test_invalid_perturbed_order_is_refused(tmp_path):
    (tmp_path / "terms.toml").write_text(TERMS_PROBLEM.replace("num = [[2.0, 0]]", "num = [[2.0, 2.0]]"))
    with pytest.raises(StudyFileError, match=r"perturbation: case 1 \(den\[0\]\.order x 0\.9 = 1\.98\) gives an "
                                             r"invalid plant: .*plant"):
        load_study(write(tmp_path, '[perturbation]\nsampling = "list"\ninclude_nominal = false\n'
                                   'cases = [{ "den[0].order" = 0.9 }]\n' + STRATS.format(), problem="terms.toml"))
    with pytest.raises(StudyFileError, match=r"perturbation\.relative\.delay_s: delay_s is 0"):
        load_study(write(tmp_path, '[perturbation]\nsampling = "corners"\n[perturbation.relative]\ndelay_s = 0.1\n'
                         + STRATS.format()))


def test_descriptions_change_neither_the_study_hash_nor_a_job_key(tmp_path):
    """Correcting free text (the study's description, the problem's name and description, the plant's
    description) keeps the run directory and every stored job; a number changes both."""
    from autotune.batch.jobs import case_key, nominal_key

    def study(problem_text: str, extra: str = "", name: str = "s.toml"):
        (tmp_path / f"p_{name}").write_text(problem_text)
        return load_study(write(tmp_path, extra + LHS.format(n=3, seed=7) + STRATS.format(), problem=f"p_{name}",
                                name=name))

    def keys(s):
        return [s.content_hash] + [nominal_key(s, g) for g in s.strategies] + [
            case_key(s, c, g) for c in s.cases for g in s.strategies]

    base = TABLE1.read_text()
    reworded = (base.replace('name = "dc-motor-table1"', 'name = "renamed"')
                .replace("FO-PI speed control", "FO-PI^lam speed control")
                .replace("[plant.dc_motor]", '[plant]\ndescription = "the seed motor"\n[plant.dc_motor]'))
    assert reworded.count("renamed") == 1 and "the seed motor" in reworded
    a = study(base)
    b = study(reworded, 'description = "corrected"\n', "b.toml")
    c = study(base.replace("R = 6.0", "R = 6.5"), name="c.toml")
    assert keys(a) == keys(b)
    assert a.content_hash != c.content_hash and not set(keys(a)[1:]) & set(keys(c)[1:])
