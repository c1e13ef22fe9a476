"""``compare-solvers`` end to end on a two-plant suite (issue 12): every (plant, specification, family, solver,
repeat) a batch job in real worker processes (loky, and a real Dask cluster on loopback), every feasible row
certified again here by an independent check, the report's tables agreeing with the rows, resume and widening
without re-running a stored job, and the CLI's contract."""

from __future__ import annotations

import csv
import json
import logging
import math

import numpy as np
import pytest

from autotune.cli import main
from autotune.compare.runs import Comparison, ComparisonError, run_comparison
from autotune.compare.suite import load_suite
from autotune.evaluation import evaluate
from autotune.models.controllers import FOPID, loop
from tests.subprocesses import default_sigint

SUITE = """schema = "autotune.suite/1"
name = "tiny"
title = "two plants"
source = "tests/test_compare_runs.py"
notes = ["a third-order lag and a lag with dead time"]
families = ["pi", "fopi"]
[controller]
kp = [0, 100]
ki = [0, 100]
lam = [0.05, 1.95]
[[specification]]
id = "ise-ms1.4"
title = "min ISE s.t. Ms <= 1.4"
objective = { metric = "ise_setpoint" }
constraints = [{ metric = "ms", op = "<=", bound = 1.4 }]
[[plant]]
id = "lag3"
group = "lags"
expr = "1/(s + 1)^3"
[[plant]]
id = "fotd"
group = "dead-time"
expr = "1/(s + 1)"
delay_s = 0.5
"""
SOLVERS = ("nlopt:LN_COBYLA", "scipy:SLSQP", "nlopt:GN_ISRES")


@pytest.fixture(scope="module")
def suite_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("suite")
    (d / "tiny.toml").write_text(SUITE)
    return d / "tiny.toml"


@pytest.fixture(scope="module")
def comparison(suite_file):
    return Comparison(load_suite(suite_file).select(families=["pi"]), SOLVERS, repeats=2, budget_evals=300)


@pytest.fixture(scope="module")
def loky_run(comparison, tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "run"
    return out, run_comparison(comparison, out, jobs=2, quiet=True)


def _ms_dense(plant, c: FOPID) -> float:
    """sup |1/(1 + L(jw))| on a dense log grid (not the margins code)."""
    w = np.geomspace(1e-3, 1e3, 200001)
    L = loop(c, plant).freqresp(w)
    return float(np.max(np.abs(1.0 / (1.0 + L))))


def test_every_job_runs_once_and_every_feasible_row_passes_an_independent_check(comparison, loky_run):
    out, all_rows = loky_run
    # deterministic solvers once, the stochastic one (ISRES) on seeds 0 and 1, and one rules job per plant
    assert len(all_rows) == 2 * (1 + 1 + 2 + 1) == len(comparison.runs())
    rows = [r for r in all_rows if r["solver"] != "rules"]
    assert sorted((r["plant"], r["solver"], r["repeat"]) for r in rows) == sorted(
        (p, s, k) for p in ("lag3", "fotd") for s in SOLVERS for k in range(2 if s == "nlopt:GN_ISRES" else 1))
    assert all(r["status"] == "ok" for r in rows), [(r["solver"], r["error"]) for r in rows]
    feasible = [r for r in rows if r["feasible"]]
    assert len(feasible) >= 4   # COBYLA and SLSQP certify on both plants
    for r in feasible:
        problem = comparison.suite.problem(r["plant"], r["specification"], r["family"])
        c = FOPID(**{k: r["controller"][k] for k in ("kp", "ki", "lam", "kd", "mu", "tf_s")})
        ev = evaluate(problem, c, "certify")
        assert ev.feasible and abs(ev.objective - r["objective"]) <= 1e-12 * abs(r["objective"])
        assert _ms_dense(problem.plant, c) <= 1.4 * (1 + 1e-9), r
        h = r["history"]   # (evaluations, best feasible search objective), improving
        assert h and all(a[0] < b[0] and b[1] < a[1] for a, b in zip(h, h[1:])), h
        assert h[-1][0] <= r["evaluations"] and abs(h[-1][1] - r["objective"]) <= 1e-3 * r["objective"]


def test_the_report_tables_agree_with_the_rows(comparison, loky_run):
    out, rows = loky_run
    rows = [r for r in rows if r["solver"] != "rules"]
    text = (out / "report.md").read_text()
    assert all(s in text for s in SOLVERS) and "ise-ms1.4" in text and "budget" in text.lower()
    over = [r["evaluations"] for r in rows if r["evaluations"] > comparison.budget_evals]   # reruns get their own
    if over:
        assert f"so {len(over)} of {len(rows)} stored runs used more (at most {max(over)})" in text
    else:
        assert "used more" not in text
    best = {}
    for r in rows:
        if r["feasible"]:
            best[r["plant"]] = min(best.get(r["plant"], math.inf), r["objective"])
    with open(out / "best_known.csv") as f:
        got = {row["plant"]: float(row["best"]) for row in csv.DictReader(f)}
    assert got == best
    with open(out / "runs.csv") as f:
        assert len(list(csv.DictReader(f))) == len(rows)
    png = (out / "profiles.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    import matplotlib.image

    assert matplotlib.image.imread(out / "profiles.png").shape[0] > 500


def test_a_second_run_resumes_and_a_wider_one_runs_only_the_new_jobs(comparison, loky_run):
    out, rows = loky_run
    again = run_comparison(comparison, out, jobs=1, quiet=True)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["runs"][-1]["jobs_stored_before"] == len(rows) and meta["runs"][-1]["jobs_run"] == 0
    assert sorted(json.dumps(r, sort_keys=True) for r in again) == sorted(json.dumps(r, sort_keys=True) for r in rows)
    wider = Comparison(comparison.suite, SOLVERS, repeats=3, budget_evals=300)
    got = run_comparison(wider, out, jobs=2, quiet=True, report=False)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["runs"][-1]["jobs_stored_before"] == len(rows) and meta["runs"][-1]["jobs_run"] == 2  # ISRES seed 2
    assert len(got) == len(rows) + 2


def test_the_dask_path_gives_the_same_rows(comparison, loky_run, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, rows = loky_run
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        got = run_comparison(comparison, tmp_path / "dask", scheduler=cluster.scheduler_address, quiet=True,
                             report=False)
    key = lambda r: (r["plant"], r["solver"], r["repeat"])   # noqa: E731
    rows = [r for r in rows if r["solver"] != "rules"]
    got = [r for r in got if r["solver"] != "rules"]
    want = {key(r): r for r in rows}
    assert sorted(map(key, got)) == sorted(want)
    for r in got:
        w = want[key(r)]
        assert r["feasible"] == w["feasible"] and r["controller"] == w["controller"], (r, w)
        assert r["objective"] == w["objective"] and r["history"] == w["history"]


def test_bad_comparisons_are_typed_errors(comparison):
    with pytest.raises(ComparisonError, match="unknown solver 'nlopt:LN_NOPE'"):
        Comparison(comparison.suite, ("nlopt:LN_NOPE",))
    with pytest.raises(ComparisonError, match="listed twice"):
        Comparison(comparison.suite, ("scipy:SLSQP", "scipy:SLSQP"))
    with pytest.raises(ComparisonError, match=r"repeats must be an integer in \[1, 100\], got 0"):
        Comparison(comparison.suite, SOLVERS, repeats=0)
    with pytest.raises(ComparisonError, match="budget_evals"):
        Comparison(comparison.suite, SOLVERS, budget_evals=5)


def test_cli_contract(suite_file, tmp_path, capsys):
    out = tmp_path / "cli"
    code = main(["compare-solvers", str(suite_file), "--out", str(out), "--solvers", "scipy:SLSQP", "--families",
                 "pi", "--plants", "lag*", "--quiet"])
    text = capsys.readouterr().out
    assert code == 0 and "2 of 2 jobs stored, 1 certified feasible" in text and (out / "report.md").is_file()
    assert main(["compare-solvers", str(suite_file), "--out", str(out), "--solvers", "scipy:SLSQP", "--families",
                 "pi", "--plants", "lag*", "--report-only"]) == 0
    for args, msg in ((["--solvers", "nope:X"], "unknown solver 'nope:X'"),
                      (["--plants", "zz*"], "zz"),
                      (["--repeats", "0"], "argument --repeats"),
                      (["--families", "pd"], "pd"),
                      (["--report-only"], "no stored comparison")):
        try:
            code = main(["compare-solvers", str(suite_file), "--out", str(tmp_path / "bad"), *args])
        except SystemExit as exc:   # argparse's own errors (exit 2, one line)
            code = exc.code
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("autotune: error:") and msg in err[0], (args, err)
        assert not (tmp_path / "bad").exists(), args   # a refused command leaves no run directory behind


def test_rules_are_certified_under_the_same_specification_and_the_tuned_pi_is_never_worse(comparison, loky_run):
    """On e^{-0.5 s}/(s + 1) the FOTD fit through the exact ultimate point is the plant itself, so the AMIGO PI is
    the rule's own on (K, L, T) = (1, 0.5, 1) (tuning_rules.fotd_rules); its certified ISE is the evaluation's, and
    the tuned PI (min ISE s.t. the same Ms <= 1.4) is no worse where that PI meets Ms <= 1.4."""
    from autotune.analysis.tuning_rules import fotd_rules

    out, rows = loky_run
    rules = {r["plant"]: {x["rule"]: x for x in r["rules"]} for r in rows if r["solver"] == "rules"}
    assert set(rules) == {"lag3", "fotd"} and all(set(v) == {"amigo_pi", "relay_zn_pi", "f_migo"}
                                                  for v in rules.values())
    want = fotd_rules(1.0, 0.5, 1.0)["amigo_pi_fotd"]
    got = rules["fotd"]["amigo_pi"]
    assert got["controller"]["kp"] == pytest.approx(want.kp, rel=1e-9)
    assert got["controller"]["ki"] == pytest.approx(want.ki, rel=1e-9)
    problem = comparison.suite.problem("fotd", "ise-ms1.4", "pi")
    ev = evaluate(problem, want, "certify")
    assert got["objective"] == pytest.approx(ev.objective, rel=1e-9) and got["ms"] == pytest.approx(ev.values["ms"])
    cobyla = {r["plant"]: r for r in rows if r["solver"] == "nlopt:LN_COBYLA"}
    for plant, rs in rules.items():
        if rs["amigo_pi"]["feasible"]:
            assert cobyla[plant]["objective"] <= rs["amigo_pi"]["objective"] * (1 + 1e-9)
    text = (out / "report.md").read_text()
    assert "Controllers against tuning rules" in text and (out / "rules_ise-ms1.4.png").is_file()
    with open(out / "rules.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 2
    for row in table:   # the tuned PI's achieved Ms is its certified run's, and meets the specification
        assert float(row["pi_ms"]) == pytest.approx(cobyla[row["plant"]]["ms"], rel=1e-12)
        assert float(row["pi_ms"]) <= 1.4 + 1e-9
    assert "Achieved Ms (certified" in text and "| group | tuned PI | tuned FO-PI | AMIGO PI |" in text


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_ctrl_c_or_sigterm_keeps_every_finished_job_and_the_same_command_resumes(suite_file, tmp_path, sig, code):
    """SIGINT (Ctrl-C) or SIGTERM (``kill``, a cluster scheduler) to a running ``autotune compare-solvers`` after its
    first stored job: exit 130 / 143 with the note naming what is stored and how to resume, the run recorded as
    interrupted; the same command then runs only the jobs not stored."""
    import os
    import signal
    import sqlite3
    import subprocess
    import sys
    import time

    out = tmp_path / "int"
    cmd = [sys.executable, "-m", "autotune.cli", "compare-solvers", str(suite_file), "--out", str(out),
           "--solvers", "nlopt:LN_COBYLA,scipy:SLSQP", "--families", "pi,fopi", "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, MPLBACKEND="Agg"), preexec_fn=default_sigint)

    def stored() -> int:
        try:
            with sqlite3.connect(f"file:{out / 'results.sqlite'}?mode=ro", uri=True) as c:
                return c.execute("SELECT COUNT(*) FROM results").fetchone()[0]
        except sqlite3.Error:
            return 0

    t0 = time.monotonic()
    while stored() == 0 and p.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()[1][-2000:]
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=60)
    n = stored()
    total = 2 * (2 * 2 + 1)   # 2 plants x (2 families x 2 solvers + rules)
    assert p.returncode == code and 1 <= n < total, (p.returncode, n, err)
    assert f"{n} of {total} jobs are stored" in err and "run the same command again" in err, err
    r = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, MPLBACKEND="Agg"), timeout=600)
    assert r.returncode == 0 and f"{total} of {total} jobs stored" in r.stdout, (r.stdout, r.stderr)
    meta = json.loads((out / "meta.json").read_text())
    assert [x["status"] for x in meta["runs"]] == ["interrupted", "complete"]
    assert meta["runs"][-1]["jobs_stored_before"] == n and meta["runs"][-1]["jobs_run"] == total - n


def test_rules_say_why_they_do_not_apply():
    """An integrating plant (AMIGO P6) has no static gain, so no FOTD model and no AMIGO PI or F-MIGO (said so);
    the relay experiment still runs on it (a symmetric relay oscillates an integrator with dead time) and its
    ZN PI is the rule of the measured ultimate point: the describing function puts Ku 8.3 % below the exact one
    here and Pu 5.2 % above (the relay's square wave is far from a sine through this plant); a wrong rule constant
    (ZN's 0.45 Ku, Pu / 1.2) is off by far more."""
    from autotune.analysis.margins import margins
    from autotune.compare.rules import rule_controllers
    from autotune.models.parse import parse_tf

    g = parse_tf("exp(-0.3*s)/(s*(0.7*s + 1))")
    rules = rule_controllers(g)
    for name in ("amigo_pi", "f_migo"):
        c, why = rules[name]
        assert c is None and "no FOTD model: static gain inf" in why
    zn, why = rules["relay_zn_pi"]
    m = margins(loop(FOPID(1.0, 0.0, 1.0), g), sensitivity=False)
    ku, pu = m.gm_abs, 2 * math.pi / m.wpc_rad_s
    assert why == "" and zn.kp == pytest.approx(0.45 * ku, rel=0.10), (zn.kp / (0.45 * ku))
    assert zn.kp / zn.ki == pytest.approx(pu / 1.2, rel=0.10), (zn.kp / zn.ki, pu / 1.2)


def test_a_partial_comparison_reports_only_problems_with_every_run(comparison, loky_run, tmp_path):
    """A run missing (an interrupted comparison) leaves its problem out of the statistics, said so, instead of
    counting it as a failure of the solver whose run is missing."""
    from autotune.compare.report import write_report

    _, rows = loky_run
    partial = [r for r in rows if not (r["plant"] == "lag3" and r["solver"] == "nlopt:LN_COBYLA")]
    write_report(tmp_path, comparison, partial)
    text = (tmp_path / "report.md").read_text()
    assert "Partial: 1 problems have every run stored and are reported; 1 more have some" in text
    with open(tmp_path / "best_known.csv") as f:
        assert [row["plant"] for row in csv.DictReader(f)] == ["fotd"]
    cobyla = next(line for line in text.splitlines() if line.startswith("| nlopt:LN_COBYLA |"))
    assert cobyla.split("|")[2].strip() == "1" and "100.0 %" in cobyla, cobyla


@pytest.mark.parametrize("kp, counted", [(50.0, "worse"), (250.0, "outside")])
def test_a_rule_better_than_the_tuned_pi_is_a_defect_only_inside_the_box(comparison, loky_run, tmp_path, kp,
                                                                         counted):
    """A rule's design outside the box (the AMIGO PI of e^{-s}/(1 + 500 s) has kp = 174 > 100) can beat every
    tune without a solver failing: the report counts it apart from the tuned PI being worse inside the box."""
    import copy

    from autotune.compare.report import write_report

    _, rows = loky_run
    rows = copy.deepcopy(rows)
    rule = next(x for r in rows if r["solver"] == "rules" and r["plant"] == "fotd" for x in r["rules"]
                if x["rule"] == "amigo_pi")
    rule.update(feasible=True, objective=1e-3, why="", controller={**rule["controller"], "kp": kp})
    write_report(tmp_path, comparison, rows)
    line = next(x for x in (tmp_path / "report.md").read_text().splitlines() if x.startswith("Tuned PI certified"))
    if counted == "worse":
        assert "lies in the box: 1 plants (fotd)" in line and "outside the box" not in line, line
    else:
        assert "lies in the box: 0 plants" in line and "outside the box: 1 plants (fotd)" in line, line
    with open(tmp_path / "rules.csv") as f:
        got = {r["plant"]: r["amigo_pi_in_box"] for r in csv.DictReader(f)}
    assert got["fotd"] == str(counted == "worse")


def test_a_comparison_run_is_bounded_by_evaluations_not_by_the_tuners_clock(comparison, monkeypatch):
    """The tuner's default wall-clock limit stands in for a loaded machine here (shrunk to 1 ns): a comparison's
    run must still spend its evaluation budget, not stop at 'max_time' (a result that depends on the load)."""
    import dataclasses

    import autotune.tune
    from autotune.compare.runs import compare_job

    real = autotune.tune.default_options
    monkeypatch.setattr(autotune.tune, "default_options",
                        lambda problem, seed=0: dataclasses.replace(real(problem, seed), max_time_s=1e-9))
    problem = comparison.suite.problem("lag3", "ise-ms1.4", "pi")
    row = compare_job(problem, "nlopt:LN_COBYLA", 0, 300)
    assert row["tune_status"] == "success" and row["feasible"] and row["evaluations"] > 10, row["tune_status"]
