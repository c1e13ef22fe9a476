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
def test_members_are_the_study_sampling_of_the_box(kind, extra):
    from autotune.batch.study import _sample  # the study's own sampler: the two must agree row for row

    text = (ROOT / "problems" / "dc_motor_robust.toml").read_text()
    head, tail = text.split("[plant_set.perturbation]")
    body = tail.split("[controller]")[1]
    pert = f'sampling = "{kind}"\n{extra}relative = {{ J = 0.2, R = 0.1 }}\n'
    p = load_problem_dict(tomllib.loads(head + "[plant_set.perturbation]\n" + pert + "[controller]" + body))
    table = tomllib.loads(pert)
    rows = _sample(kind, table, {"J": 0.2, "R": 0.1}, table.get("seed", 0))
    assert len(p.plant_set) == 1 + len(rows) and p.plant_set.members[0] == p.plant
    for g, row in zip(p.plant_set.members[1:], rows):
        want = _motor({"J": row[0], "R": row[1]})
        assert g.num.terms == want.num.terms and g.den.terms == want.den.terms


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
