"""A batch process SIGKILLed at random moments (and one stopped by Ctrl-C) resumes to the same table as an
uninterrupted run: no row lost, none duplicated, no orphan worker left computing."""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest

from autotune.batch import run_study
from tests.study_files import short_seed_problem
from tests.subprocesses import default_sigint

ROOT = Path(__file__).resolve().parents[1]
N_CASES = 14  # + the nominal case: 30 jobs, so 5 kills never reach the end even on a fast machine
STUDY = f"""schema = "autotune.study/1"
name = "resume"
problem = "p.toml"
[perturbation]
sampling = "monte_carlo"  # numpy only: no scipy.stats import on each restart
cases = {N_CASES}
seed = 3
include_nominal = true
[perturbation.relative]
J = 0.2
R = 0.2
[[strategy]]
name = "pi_tuned"  # a tune per case (~0.3 s): certificates alone finish the study before an interrupt lands
tune = {{ family = "pi" }}
[[strategy]]
name = "pi_nominal"
nominal = {{ family = "pi" }}
"""
N_ROWS = (N_CASES + 1) * 2
SCRIPT = """import sys
from autotune.batch import BatchInterrupted, run_study
try:
    run_study(sys.argv[1], sys.argv[2], jobs=2, quiet=True, report=False)
except BatchInterrupted:
    sys.exit(130)
"""


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("resume")
    problem = short_seed_problem()
    (d / "p.toml").write_text(problem)
    (d / "s.toml").write_text(STUDY)
    return d


@pytest.fixture(scope="module")
def reference(study_dir):
    return run_study(study_dir / "s.toml", study_dir / "ref", jobs=2, quiet=True, report=False)


def _rows(out: Path) -> int:
    db = out / "results.sqlite"
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as c:
            return c.execute("SELECT COUNT(*) FROM results").fetchone()[0]
    except sqlite3.OperationalError:  # the table is not created yet
        return 0


def _start(study_dir: Path, out: Path) -> subprocess.Popen:
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, "-c", SCRIPT, str(study_dir / "s.toml"), str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)


def _same_table(got: pd.DataFrame, want: pd.DataFrame):
    assert len(got) == N_ROWS and not got.duplicated(["case_id", "strategy"]).any()
    assert (got["status"] == "ok").all(), got[["case_id", "strategy", "status", "error"]]
    pd.testing.assert_frame_equal(got.drop(columns="wall_s"), want.drop(columns="wall_s"), check_exact=False,
                                  rtol=1e-9, atol=0)


def _wait_more_rows(p: subprocess.Popen, out: Path, before: int, more: int = 1, limit_s: float = 40.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        if p.poll() is not None:
            return False
        if _rows(out) >= before + more:
            return True
        time.sleep(0.02)
    return False


def test_sigkill_at_random_moments_then_resume(study_dir, reference):
    out = study_dir / "killed"
    rng = random.Random(20261215)
    kills, history = 0, []
    while kills < 5:
        before = _rows(out)
        p = _start(study_dir, out)
        if not _wait_more_rows(p, out, before, rng.choice((1, 2))):
            p.wait(timeout=60)
            pytest.fail(f"the run ended (or stalled) before kill {kills + 1}: {p.returncode} {p.stderr.read()[-2000:]}")
        time.sleep(rng.uniform(0.0, 0.15))  # a random moment after it stored one or two more jobs
        children = psutil.Process(p.pid).children(recursive=True)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        p.stdout.close()
        p.stderr.close()
        kills += 1
        n = _rows(out)
        history.append(n)
        assert n < N_ROWS + 1, f"kill {kills} came too late to interrupt anything ({history})"
        # no orphan worker goes on computing for a coordinator that is gone
        gone, alive = psutil.wait_procs(children, timeout=5)
        assert not [c for c in alive if c.is_running() and c.status() != psutil.STATUS_ZOMBIE], alive
    assert history == sorted(history) and history[-1] >= 5, history  # each run added to the last, none lost
    df = run_study(study_dir / "s.toml", out, jobs=2, quiet=True, report=False)
    _same_table(df, reference)
    with sqlite3.connect(out / "results.sqlite") as c:
        assert c.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM results").fetchone() == (N_ROWS + 1, N_ROWS + 1)
    meta = json.loads((out / "meta.json").read_text())
    assert len(meta["runs"]) == 6 and meta["runs"][-1]["status"] == "complete"
    assert meta["runs"][-1]["jobs_stored_before"] == history[-1]


def test_ctrl_c_stops_cleanly_and_says_how_to_resume(study_dir, reference):
    out = study_dir / "interrupted"
    p = _start(study_dir, out)
    assert _wait_more_rows(p, out, 0), p.stderr.read()[-2000:] if p.poll() is not None else "no row in 40 s"
    children = psutil.Process(p.pid).children(recursive=True)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130 and time.monotonic() - t0 < 15, (p.returncode, err)
    n = _rows(out)
    assert 1 <= n < N_ROWS + 1
    assert f"{n} of {N_ROWS + 1} jobs are stored in" in err and "run the same command again" in err, err
    assert "Traceback" not in err, err
    assert json.loads((out / "meta.json").read_text())["runs"][-1]["status"] == "interrupted"
    _, alive = psutil.wait_procs(children, timeout=5)
    assert not [c for c in alive if c.is_running() and c.status() != psutil.STATUS_ZOMBIE], alive
    _same_table(run_study(study_dir / "s.toml", out, jobs=2, quiet=True, report=False), reference)
