"""A problem file's [plant_set] samples its members as a study file samples its cases (issue 10)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from autotune.io.plant_set_file import verification_plants
from autotune.io.problem_file import load_problem, load_problem_dict
from autotune.models import perturbation
from autotune.models.dc_motor import DCMotor

ROOT = Path(__file__).resolve().parents[1]
BASE = dict(J=0.03, b=0.019, K=0.1331, R=6.0, L=4.5e-3)


def _motor(m: dict):
    v = {k: BASE[k] * m.get(k, 1.0) for k in BASE}
    return DCMotor(v["J"], v["b"], v["K"], v["R"], v["L"]).tf()


@pytest.mark.parametrize("kind,extra", [("latin_hypercube", "cases = 5\nseed = 3\n"), ("monte_carlo", "cases = 4\n"),
                                        ("grid", "levels = 3\n"), ("corners", "")])
def test_members_are_the_study_cases_of_the_same_box(kind, extra, tmp_path):
    """The same [perturbation] keys give a plant set's members and a study's cases: the same plants, in the same
    order, each the DC motor built directly from its multipliers (both read the box through the models layer's
    sampler and parameter paths; this checks everything around it: the nominal values, the scaling, the order)."""
    from autotune.batch.study import load_study

    text = (ROOT / "problems" / "dc_motor_robust.toml").read_text()
    head, tail = text.split("[plant_set.perturbation]")
    body = tail.split("[controller]")[1]
    pert = f'sampling = "{kind}"\n{extra}relative = {{ J = 0.2, R = 0.1 }}\n'
    p = load_problem_dict(tomllib.loads(head + "[plant_set.perturbation]\n" + pert + "[controller]" + body))
    single = head.split("[plant_set]")[0] + "[controller]" + body.replace('aggregate = "worst"', "")
    (tmp_path / "p.toml").write_text(single)
    (tmp_path / "s.toml").write_text('schema = "autotune.study/1"\nproblem = "p.toml"\n[perturbation]\n' + pert
                                     + '[[strategy]]\nname = "f"\nfixed = { kp = 2, ki = 1 }\n')
    study = load_study(tmp_path / "s.toml")
    assert len(p.plant_set) == len(study.cases) > 1 and p.plant_set.members[0] == p.plant
    assert study.cases[0].multipliers == {"J": 1.0, "R": 1.0}
    for g, case in zip(p.plant_set.members, study.cases):
        want = _motor(case.multipliers)
        assert study.problem_for(case).plant == g
        assert g.num.terms == want.num.terms and g.den.terms == want.den.terms
    rows = np.array([[c.multipliers["J"], c.multipliers["R"]] for c in study.cases[1:]])
    assert len({tuple(r) for r in rows}) == len(rows) and (np.abs(rows - 1.0) <= [0.2 + 1e-15, 0.1 + 1e-15]).all()


def test_the_verification_sample_is_independent_and_holds_the_corners():
    p = load_problem(ROOT / "problems" / "dc_motor_robust.toml")
    plants, labels = verification_plants(p.plant_set, 256)
    assert len(plants) == 256 + 32 and len(set(plants)) == 288
    assert not set(plants) & set(p.plant_set.members)  # no member of the set is drawn again
    rows = perturbation.latin_hypercube([0.2] * 5, 256, perturbation.independent_seed(0))
    # one plant in each of the 256 strata of each parameter (a Latin hypercube of its own seed)
    for j in range(5):
        strata = np.sort(np.floor((rows[:, j] - 0.8) / 0.4 * 256).astype(int))
        assert strata.tolist() == list(range(256))
    corner = _motor({"J": 1.2, "b": 1.2, "K": 1.2, "R": 1.2, "L": 1.2})
    assert plants[-1].den.terms == corner.den.terms and labels[-1].startswith("corner32")
    assert verification_plants(p.plant_set, 0, with_corners=False) == ((), ())
