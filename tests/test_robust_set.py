"""Robust tuning over a plant set (issue 10): the set's evaluation, its tune, its certificate, the verification.

The set's answers are checked against what they must equal: a one-member set is the single-plant tune; the
worst aggregate is the largest member objective (>= the mean, >= each member's own optimum); a member that
dominates the set (worst objective and worst effort) makes the robust optimum its own single-plant optimum,
and a brute-force grid around it finds no feasible design better; every member of a certified design passes
its own single-plant certificate; a member no gain in the box stabilises gives an honest infeasible result.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from autotune.evaluation import evaluate
from autotune.io.problem_file import load_problem, load_problem_dict
from autotune.models.controllers import FOPID
from autotune.problem import PlantSet
from autotune.robust import evaluate_set
from autotune.robust_tune import tune_robust, verify
from autotune.tune import Status, tune, with_family

ROOT = Path(__file__).resolve().parents[1]
SEED = (ROOT / "problems" / "dc_motor_table1.toml").read_text().split("[relay]")[0]
#: the corner of the +-20 % box with the largest peak |u| and ISE: J, b, R, L x 1.2, K x 0.8
CORNER = "{ dc_motor = { J = 0.036, b = 0.0228, K = 0.10648, R = 7.2, L = 5.4e-3 } }"


def _set_problem(plants: str, aggregate: str = "worst", include_nominal: bool = True):
    text = SEED.replace('metric = "ise_setpoint"\n', f'metric = "ise_setpoint"\naggregate = "{aggregate}"\n', 1)
    text += f"\n[plant_set]\ninclude_nominal = {str(include_nominal).lower()}\nplants = [{plants}]\n"
    return load_problem_dict(tomllib.loads(text), "set.toml")


@pytest.fixture(scope="module")
def robust_file():
    return load_problem(ROOT / "problems" / "dc_motor_robust.toml")


def test_the_shipped_problem_is_a_hashable_set_of_17(robust_file):
    ps = robust_file.plant_set
    assert len(ps) == 17 and ps.nominal == 0 and ps.members[0] == robust_file.plant and ps.aggregate == "worst"
    assert ps.box.params == ("J", "b", "K", "R", "L") and ps.box.half_widths == (0.2,) * 5
    again = load_problem(ROOT / "problems" / "dc_motor_robust.toml")
    assert again == robust_file and hash(again) == hash(robust_file)
    assert len(set(ps.members)) == 17  # distinct plants
    with pytest.raises(dataclasses.FrozenInstanceError):
        ps.aggregate = "mean"


def test_a_one_member_set_is_the_single_plant_tune():
    single = load_problem(ROOT / "problems" / "dc_motor_table1.toml")
    one = dataclasses.replace(single, plant_set=PlantSet((single.plant,), ("nominal",), "worst", 0))
    a, b = tune(single, family="fopi"), tune(one, family="fopi")
    assert b.controller == a.controller and b.objective == a.objective and b.status == a.status
    assert abs(b.objective - 0.160274) < 1e-6
    assert b.certificate.members[0].values == a.certificate.values and b.certificate.g == a.certificate.g


@pytest.mark.parametrize("c", [FOPID(0.5, 1.0, 1.0), FOPID(3.0, 6.0, 0.8), FOPID(1.5, 0.2, 1.3)])
def test_worst_is_the_largest_member_and_at_least_the_mean(robust_file, c):
    evs = {k: evaluate_set(dataclasses.replace(robust_file, plant_set=dataclasses.replace(
        robust_file.plant_set, aggregate=k)), c) for k in ("worst", "mean", "nominal")}
    objs = [m.objective for m in evs["worst"].members]
    assert len(objs) == 17 and all(math.isfinite(v) for v in objs)
    assert evs["worst"].objective == max(objs) and evs["mean"].objective == math.fsum(objs) / 17
    assert evs["nominal"].objective == evaluate(robust_file, c).objective == objs[0]
    assert evs["worst"].objective >= evs["mean"].objective > min(objs)
    for i, k in enumerate(robust_file.constraints):  # a constraint's set value is its worst member's
        assert evs["worst"].g[i] == max(m.g[i] for m in evs["worst"].members)


@pytest.fixture(scope="module")
def two_members():
    p = _set_problem(CORNER)
    return p, tune(p, family="pi")


def test_a_dominating_member_makes_the_robust_optimum_its_own(two_members):
    p, r = two_members
    assert r.status == Status.SUCCESS and r.feasible and len(r.certificate.members) == 2
    own = [tune(q, family="pi") for q in p.member_problems()]
    assert all(o.feasible for o in own)
    # the worst aggregate is never below any member's own optimum (1e-6: the single tunes' solver tolerance)
    for o in own:
        assert r.objective >= o.objective * (1 - 1e-6), (r.objective, o.objective)
    # the corner dominates: the robust optimum is the corner's own optimum, where the nominal member is feasible
    assert abs(r.objective - own[1].objective) <= 1e-6 * own[1].objective
    assert r.certificate.members[0].objective < r.certificate.members[1].objective


def test_no_feasible_design_on_a_grid_around_the_robust_optimum_is_better(two_members):
    p, r = two_members
    pi = with_family(p, "pi")
    c, found = r.controller, []
    for kp in np.linspace(0.97 * c.kp, 1.03 * c.kp, 5):
        for ki in np.linspace(0.9 * c.ki, 1.1 * c.ki, 5):
            ev = evaluate_set(pi, dataclasses.replace(c, kp=float(kp), ki=float(ki)))
            if ev.feasible:
                found.append(ev.objective)
    assert found, "the grid holds feasible designs"
    # the search aims BACKOFF = 1e-4 of each bound inside: a grid point may gain up to that much, no more
    assert min(found) >= r.objective * (1 - 1e-4), (min(found), r.objective)


def test_every_member_of_a_certified_design_passes_its_own_certificate(two_members):
    p, r = two_members
    assert r.feasible
    for q in with_family(p, "pi").member_problems():
        ev = evaluate(q, r.controller, "certify")
        assert ev.feasible and ev.stable, ev.reasons
    as_json = r.as_dict(p.objective)
    assert [m["feasible"] for m in as_json["members"]] == [True, True]
    assert as_json["objective"]["aggregate"] == "worst"
    assert as_json["members"][1]["objective"] == r.objective


def test_a_member_no_gain_stabilises_gives_an_honest_infeasible_result():
    p = _set_problem('{ expr = "-1/(s+1)" }')  # s^2 + (1 - Kp) s - Ki: unstable for every Kp, Ki >= 0
    r = tune(p, family="pi")
    assert r.status in (Status.INFEASIBLE, Status.NO_STABILISING_DESIGN) and not r.feasible
    assert not r.certificate.stable and not r.certificate.members[1].stable
    assert any("member 1" in why and "UNSTABLE" in why for why in r.certificate.reasons), r.certificate.reasons


def test_verification_counts_each_violation_and_refine_removes_them():
    from autotune.io.plant_set_file import verification_plants

    p = load_problem(ROOT / "problems" / "dc_motor_robust.toml")
    ps = p.plant_set
    small = dataclasses.replace(p, plant_set=PlantSet(ps.members[:2], ps.labels[:2], "worst", 0, ps.box))
    plants, labels = verification_plants(ps, 6)
    assert len(plants) == 6 + 32 and labels[-1].startswith("corner32")
    rr = tune_robust(small, plants, labels, refine=True, family="pi")
    first = tune(small, family="pi")
    ver0 = verify(small, first.controller, plants, labels)
    own = [evaluate(dataclasses.replace(p, plant=g, plant_set=None), first.controller) for g in plants]
    assert ver0.violations == sum(not e.feasible for e in own) > 0  # the two-member design fails some corners
    assert ver0.worst["u_peak_setpoint"][0] == max(e.values["u_peak_setpoint"] for e in own)
    assert 1 <= rr.rounds <= 4 and rr.verification.ok and rr.result.feasible
    assert len(rr.problem.plant_set) == 2 + rr.rounds and rr.added[0] == ver0.violators[0][0]


def test_the_mean_tune_trades_the_worst_member_for_the_average(two_members):
    p, worst = two_members
    mean_p = _set_problem(CORNER, aggregate="mean")
    mean = tune(mean_p, family="pi")
    assert mean.feasible and mean.certificate.aggregate == "mean"
    at_worst = [m.objective for m in worst.certificate.members]
    at_mean = [m.objective for m in mean.certificate.members]
    assert mean.objective == math.fsum(at_mean) / 2
    # each design is best by its own aggregate (1e-6: the local solver's tolerance)
    assert mean.objective <= math.fsum(at_worst) / 2 * (1 + 1e-6)
    assert worst.objective <= max(at_mean) * (1 + 1e-6)
