"""A study on a real Dask cluster (LocalCluster(processes=True): a scheduler and two worker processes on
loopback): the same table as the loky run, and every row exactly once when a worker is killed mid-run."""

from __future__ import annotations

import logging
import os
import signal
import sqlite3
import threading
import time

import dask
import pandas as pd
import pytest

from autotune.batch import Job, run_jobs, run_study
from tests.test_batch_runner import exit_job, gil_hog_job, raising_job, runs_of
from tests.study_files import short_seed_problem

distributed = pytest.importorskip("distributed")

N_CASES = 5
STUDY = f"""schema = "autotune.study/1"
name = "dask"
problem = "p.toml"
[perturbation]
sampling = "latin_hypercube"
cases = {N_CASES}
seed = 11
include_nominal = true
[perturbation.relative]
J = 0.2
K = 0.1
R = 0.2
[[strategy]]
name = "seed_fopi"
fixed = {{ kp = 2.5732, ki = 1.45204, lam = 1.2 }}
[[strategy]]
name = "pi_fixed"
fixed = {{ kp = 3.3, ki = 8.6 }}
"""
N_ROWS = (N_CASES + 1) * 2


def busy_job(n):
    x = 0
    while True:  # pure Python: the soft deadline's asynchronous exception stops it in a Dask worker thread
        x += n


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("dask")
    (d / "p.toml").write_text(short_seed_problem())
    (d / "s.toml").write_text(STUDY)
    return d


@pytest.fixture(scope="module")
def cluster():
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                     dashboard_address=None, silence_logs=logging.ERROR)
    try:
        yield c
    finally:
        c.close()


@pytest.fixture(scope="module")
def loky_table(study):
    return run_study(study / "s.toml", study / "loky", jobs=2, quiet=True, report=False)


def _same(got, want):
    assert len(got) == N_ROWS and not got.duplicated(["case_id", "strategy"]).any()
    assert (got["status"] == "ok").all(), got[["case_id", "strategy", "status", "error"]]
    pd.testing.assert_frame_equal(got.drop(columns="wall_s"), want.drop(columns="wall_s"), check_exact=False,
                                  rtol=1e-9, atol=0)


def test_dask_cluster_gives_the_loky_table(study, cluster, loky_table):
    with distributed.Client(cluster) as client:
        assert all(a.startswith("tcp://127.0.0.1:") for a in client.scheduler_info()["workers"])
        pids = set(client.run(os.getpid).values())
        assert len(pids) == 2 and os.getpid() not in pids  # two worker processes, not this one
        got = run_study(study / "s.toml", study / "dask", client=client, quiet=True, report=False)
    _same(got, loky_table)


def test_dask_job_errors_soft_timeout_and_lost_worker(cluster, tmp_path):
    got = {}
    log = str(tmp_path)
    jobs = [Job("raise", raising_job, (log,)), Job("busy", busy_job, (1,)), Job("exit", exit_job, (log,)),
            Job("hog", gil_hog_job, (log,))]
    run_jobs(jobs, lambda j, o: got.setdefault(j.key, o), scheduler=cluster.scheduler_address, timeout_s=1.0)
    assert got["raise"].status == "error" and got["raise"].error == "ZeroDivisionError: boom in the job"
    assert got["busy"].status == "timeout" and 1.0 <= got["busy"].wall_s < 3.0, got["busy"]
    # a job that kills its worker: rescheduled once by the scheduler (allowed-failures = 1), then lost; one
    # stuck in C code: its worker ended by the hard-deadline watchdog, each time, then stored as a timeout
    assert got["exit"].status == "worker_lost" and got["exit"].error.startswith("WorkerLost:"), got["exit"]
    assert got["hog"].status == "timeout" and "hard deadline" in got["hog"].error, got["hog"]
    assert runs_of(log, "exit") == 2 and runs_of(log, "hog") == 2
    with distributed.Client(cluster) as client:
        client.wait_for_workers(2, timeout=180)   # the nanny restarts the killed worker: slow on a loaded machine


def test_worker_killed_mid_run_every_row_exactly_once(study, cluster, loky_table):
    out = study / "killed"
    with distributed.Client(cluster) as client:
        pids = client.run(os.getpid)
    killed = []

    def killer():
        db = out / "results.sqlite"
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            try:
                with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
                    n = c.execute("SELECT COUNT(*) FROM results").fetchone()[0]
            except sqlite3.Error:
                n = 0
            if n >= 2:
                pid = sorted(pids.values())[0]
                os.kill(pid, signal.SIGKILL)
                killed.append((pid, n))
                return
            time.sleep(0.02)

    t = threading.Thread(target=killer)
    t.start()
    got = run_study(study / "s.toml", out, scheduler=cluster.scheduler_address, quiet=True, report=False)
    t.join()
    assert killed and killed[0][1] < N_ROWS, killed  # killed while jobs were left
    _same(got, loky_table)
    with sqlite3.connect(out / "results.sqlite") as c:
        assert c.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM results").fetchone() == (N_ROWS, N_ROWS)
    with distributed.Client(cluster) as client:  # the nanny replaced the killed worker
        client.wait_for_workers(2, timeout=180)   # the nanny restarts the killed worker: slow on a loaded machine
        assert killed[0][0] not in client.run(os.getpid).values()
