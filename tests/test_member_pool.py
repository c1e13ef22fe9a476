"""A plant set's members evaluated in worker processes or on a Dask cluster, cached by content (issue 10, item 4).

Cross-checks against the serial path: the members' evaluations (search fidelity with the stability distance,
and the certificate) from 2 loky workers and from a real LocalCluster on loopback are the ones computed in this
process, field by field; a tune and a verification with ``jobs = 2`` return the serial design and verdicts
exactly; a member seen before at the same design is not evaluated again (a repeat in the set, a second call).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import tomllib
from pathlib import Path

import pytest

from autotune.evaluation import evaluate, stability_distance
from autotune.io.plant_set_file import verification_plants
from autotune.io.problem_file import load_problem_dict
from autotune.member_pool import MemberPool
from autotune.models.controllers import FOPID
from autotune.robust import evaluate_set, member_problems
from autotune.robust_tune import tune_robust
from autotune.tune import tune
from tests.bad_input_cases import run_cli

ROOT = Path(__file__).resolve().parents[1]
#: a stable design, one on the effort limit's wrong side, an unstable one (kp, ki of the seed's box)
DESIGNS = (FOPID(3.08, 5.11, 0.82), FOPID(9.0, 30.0, 1.1), FOPID(90.0, 95.0, 1.9))


@pytest.fixture(scope="module")
def set_problem():
    """The shipped robust problem with the nominal and 3 Latin-hypercube members and a 2 s horizon."""
    text = (ROOT / "problems" / "dc_motor_robust.toml").read_text().replace("cases = 16", "cases = 3")
    return load_problem_dict(tomllib.loads(text + "\n[evaluation]\nhorizon_s = 2.0\n"), "small_set.toml")


def _same(a, b):
    """Two evaluations of one member agree in every number (NaN equal to NaN)."""
    assert a.stable == b.stable and a.rhp_poles == b.rhp_poles and a.feasible == b.feasible
    assert a.objective == b.objective or (math.isnan(a.objective) and math.isnan(b.objective))
    assert list(a.g) == list(b.g) and a.values.keys() == b.values.keys()
    for k in a.values:
        assert a.values[k] == b.values[k] or (math.isnan(a.values[k]) and math.isnan(b.values[k])), k


def _serial(problems, c, fidelity):
    out = []
    for p in problems:
        ev = evaluate(p, c, fidelity)
        out.append((ev, stability_distance(p, c, ev.stable, {})))
    return out


@pytest.mark.parametrize("fidelity", ["search", "certify"])
def test_two_workers_give_the_serial_evaluations(set_problem, fidelity):
    members = member_problems(set_problem)
    with MemberPool(jobs=2) as pool:
        for c in DESIGNS:
            got = pool.evaluate(members, c, fidelity, distance=True)
            for (ev, d), (ev0, d0) in zip(got, _serial(members, c, fidelity)):
                _same(ev, ev0)
                assert d == d0
        assert pool.evaluations == len(DESIGNS) * len(members) and pool.fallbacks == 0
        assert pool._executor is not None  # they ran in the workers, not here
    assert pool._executor is None  # ended with the pool


def test_a_dask_cluster_gives_the_serial_evaluations(set_problem):
    import dask
    import distributed

    members = member_problems(set_problem)
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                           dashboard_address=None, silence_logs=logging.ERROR)
    try:
        with distributed.Client(cluster) as client, MemberPool(client=client) as pool:
            for c in DESIGNS[:2]:
                for (ev, d), (ev0, d0) in zip(pool.evaluate(members, c, "search", distance=True),
                                              _serial(members, c, "search")):
                    _same(ev, ev0)
                    assert d == d0
            assert pool.stats()["ran_on"] == "dask"
    finally:
        cluster.close()


def test_a_member_seen_before_is_not_evaluated_again(set_problem):
    members = member_problems(set_problem)
    pool = MemberPool()
    c = DESIGNS[0]
    first = pool.evaluate(members, c, "search")
    assert (pool.evaluations, pool.hits) == (len(members), 0)
    again = pool.evaluate(members + (members[0], members[2]), c, "search")  # repeats, and the same design again
    assert (pool.evaluations, pool.hits) == (len(members), len(members) + 2)
    assert [e for e, _ in again[:len(members)]] == [e for e, _ in first] and again[-2][0] is first[0][0]
    pool.evaluate(members, c, "certify")  # another fidelity is another result
    pool.evaluate(members, dataclasses.replace(c, kp=c.kp + 1e-9), "search")  # and so is another design
    assert pool.evaluations == 3 * len(members)
    # the set's evaluation through the pool is the serial one
    a, b = evaluate_set(set_problem, c, "certify"), evaluate_set(set_problem, c, "certify", pool)
    assert a.objective == b.objective and a.g == b.g and a.feasible == b.feasible
    assert pool.evaluations == 3 * len(members)  # (the certificate was cached)


def test_the_cache_is_bounded():
    pool = MemberPool(max_cached=5)
    from autotune.io.problem_file import load_problem

    p = load_problem(ROOT / "problems" / "dc_motor_table1.toml")
    for k in range(9):
        pool.evaluate((p,), FOPID(1.0 + k, 1.0, 1.0), "search")
    assert len(pool._cache) == 5 and pool.evaluations == 9


def test_a_tune_and_its_verification_with_two_jobs_are_the_serial_ones(set_problem):
    plants, labels = verification_plants(set_problem.plant_set, 6, with_corners=False)
    serial = tune_robust(set_problem, plants, labels, family="pi")
    parallel = tune_robust(set_problem, plants, labels, family="pi", jobs=2)
    assert parallel.result.controller == serial.result.controller
    assert parallel.result.objective == serial.result.objective and parallel.result.status == serial.result.status
    assert parallel.verification.as_dict() == serial.verification.as_dict()
    assert any("2 worker processes" in n for n in parallel.result.notes), parallel.result.notes
    one = tune(set_problem, family="pi")  # tune's own pool (jobs = 1): the same design again
    assert one.controller == serial.result.controller


def test_cli_jobs_on_a_single_plant_problem_is_refused():
    r = run_cli(["tune", ROOT / "problems" / "dc_motor_table1.toml", "--jobs", "2"])
    assert r.code == 2 and "--jobs" in r.stderr and "[plant_set]" in r.stderr, r.stderr
    r = run_cli(["tune", ROOT / "problems" / "dc_motor_robust.toml", "--scheduler", "tcp://127.0.0.1:9"])
    assert r.code == 2 and "tcp://127.0.0.1:9" in r.stderr and "Traceback" not in r.stderr, r.stderr
