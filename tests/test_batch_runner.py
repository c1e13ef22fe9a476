"""autotune.batch.runner with hostile jobs in real worker processes (no mocks): a job that raises, one that
sleeps past its timeout, one stuck in C code holding the GIL, one that calls os._exit, one that segfaults.
Each is stored with its status and the others complete. Plus the store's idempotence and its study check."""

from __future__ import annotations

import ctypes
import itertools
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from autotune.batch import Job, RunDirError, Store, load_study, run_jobs
from autotune.batch.runner import hard_deadline_s

ROOT = Path(__file__).resolve().parents[1]


def _mark(log_dir, name):
    """Record one run of a job (how many times each ran is part of the contract)."""
    with open(os.path.join(log_dir, f"{name}.{os.getpid()}.{time.monotonic_ns()}"), "w"):
        pass


def ok_job(log_dir, x):
    _mark(log_dir, f"ok{x}")
    time.sleep(0.2)
    return {"x": x, "twice": 2 * x, "pid": os.getpid()}


def raising_job(log_dir):
    _mark(log_dir, "raise")
    raise ZeroDivisionError("boom in the job")


def sleeping_job(log_dir):
    _mark(log_dir, "sleep")
    try:
        time.sleep(60)
    except Exception:  # noqa: BLE001 - a job's own broad handler must not swallow the timeout
        return "swallowed"
    return "slept"


def gil_hog_job(log_dir):
    _mark(log_dir, "hog")
    return sum(itertools.repeat(1, 10**12))  # C loop holding the GIL: SIGALRM's handler never runs


def exit_job(log_dir):
    _mark(log_dir, "exit")
    os._exit(1)


def segfault_job(log_dir):
    _mark(log_dir, "segv")
    return ctypes.string_at(0)


def stopped_job(log_dir):
    _mark(log_dir, "stop")
    os.kill(os.getpid(), signal.SIGSTOP)  # not even faulthandler's watchdog thread runs in a stopped process


def thread_job():
    from threadpoolctl import threadpool_info

    return sorted({(i["internal_api"], i["num_threads"]) for i in threadpool_info()})


def runs_of(log_dir, name):
    return sum(1 for p in os.listdir(log_dir) if p.split(".")[0] == name)


def test_hostile_jobs_each_stored_with_its_status(tmp_path):
    log = str(tmp_path / "log")
    os.mkdir(log)
    timeout = 1.5
    jobs = [Job(f"ok{i}", ok_job, (log, i)) for i in range(4)]
    jobs[1:1] = [Job("raise", raising_job, (log,)), Job("segv", segfault_job, (log,))]
    jobs[4:4] = [Job("sleep", sleeping_job, (log,)), Job("exit", exit_job, (log,)), Job("hog", gil_hog_job, (log,))]
    jobs += [Job(f"ok{i}", ok_job, (log, i)) for i in range(4, 7)]
    got = {}

    def on_outcome(job, out):
        assert job.key not in got, f"{job.key} reported twice"
        got[job.key] = out

    t0 = time.monotonic()
    run_jobs(jobs, on_outcome, jobs_n=2, timeout_s=timeout, marker_dir=tmp_path / "markers")
    wall = time.monotonic() - t0
    assert set(got) == {j.key for j in jobs}
    for i in range(7):
        o = got[f"ok{i}"]
        assert o.status == "ok" and o.value["twice"] == 2 * i, o
    assert got["raise"].status == "error" and got["raise"].error == "ZeroDivisionError: boom in the job"
    assert got["sleep"].status == "timeout" and "1.5 s" in got["sleep"].error
    assert got["hog"].status == "timeout", got["hog"]  # ended by the hard deadline (the worker was replaced)
    assert got["exit"].status == "worker_lost" and got["segv"].status == "worker_lost"
    # a dying job is retried once (alone), then stored as lost; a job that was running beside it when its
    # worker died (loky breaks the whole pool) is run once more, never more
    assert runs_of(log, "exit") == 2 and runs_of(log, "segv") == 2
    for name in ["raise", "sleep", "hog"] + [f"ok{i}" for i in range(7)]:
        assert 1 <= runs_of(log, name) <= 2, name
    # the hog ran at least until its hard deadline, and the whole run did not wait for the 60 s sleep
    assert wall < 60
    assert not list((tmp_path / "markers").glob("*.run"))


def test_one_blas_thread_per_worker(tmp_path):
    got = {}
    run_jobs([Job(f"t{i}", thread_job) for i in range(2)], lambda j, o: got.setdefault(j.key, o), jobs_n=2,
             marker_dir=tmp_path)
    for o in got.values():
        assert o.status == "ok" and o.value, o
        assert all(n == 1 for _, n in o.value), o.value


def test_soft_timeout_is_exact_when_the_job_returns_to_python(tmp_path):
    got = {}
    run_jobs([Job("sleep", sleeping_job, (str(tmp_path),))], lambda j, o: got.setdefault(j.key, o), jobs_n=1,
             timeout_s=1.0, marker_dir=tmp_path / "m")
    o = got["sleep"]
    assert o.status == "timeout" and 1.0 <= o.wall_s < hard_deadline_s(1.0), o


STUDY = """schema = "autotune.study/1"
name = "{name}"
problem = "{problem}"
[perturbation]
sampling = "list"
cases = [{{ J = 1.1 }}, {{ J = 0.9 }}]
[[strategy]]
name = "pi_fixed"
fixed = {{ kp = 3.3, ki = 8.6 }}
"""


def _study(tmp_path, name):
    p = tmp_path / f"{name}.toml"
    p.write_text(STUDY.format(name=name, problem=ROOT / "problems" / "dc_motor_table1.toml"))
    return load_study(p)


def test_store_is_idempotent_and_belongs_to_one_study(tmp_path):
    study = _study(tmp_path, "a")
    out = tmp_path / "run"
    s = Store.open(out, study)
    assert s.put("k1", "case", 1, "pi_fixed", "ok", {"objective": 1.5})
    assert not s.put("k1", "case", 1, "pi_fixed", "error", {"objective": 9.0})  # a job Dask ran twice
    assert s.put("k2", "case", 2, "pi_fixed", "ok", {"objective": float("inf")})
    s.close()
    s = Store.open(out, study)  # reopened: the same rows, the first write of k1 kept
    assert s.count() == 2 and s.keys() == {"k1", "k2"}
    assert s.get("k1") == {"status": "ok", "objective": 1.5}
    assert s.get("k2")["objective"] == float("inf")
    assert s.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    s.close()


def test_run_dir_of_another_study_is_refused(tmp_path):
    out = tmp_path / "run"
    Store.open(out, _study(tmp_path, "a")).close()
    with pytest.raises(RunDirError, match=r"another study \('a' .*use another --out"):
        Store.open(out, _study(tmp_path, "b"))


def test_a_stopped_worker_is_ended_by_the_coordinator(tmp_path):
    """The last resort: a job still running 10 s past its hard deadline (its process is stopped, so its own
    watchdog cannot act) is stored as a timeout and its worker killed; the job beside it is run again."""
    log = str(tmp_path)
    got = {}
    jobs = [Job("stop", stopped_job, (log,)), Job("ok0", ok_job, (log, 0)), Job("ok1", ok_job, (log, 1))]
    t = threading.Thread(target=run_jobs, args=(jobs, lambda j, o: got.setdefault(j.key, o)), daemon=True,
                         kwargs=dict(jobs_n=2, timeout_s=0.5, marker_dir=tmp_path / "m"))
    t.start()
    t.join(60)
    assert not t.is_alive(), "the run hangs on a stopped worker"
    assert got["stop"].status == "timeout" and "hard deadline" in got["stop"].error, got["stop"]
    assert got["ok0"].status == "ok" and got["ok1"].status == "ok"
    assert runs_of(log, "stop") == 1


class _Stream:
    def __init__(self, tty):
        self.tty, self.text = tty, ""

    def write(self, s):
        self.text += s

    def flush(self):
        pass

    def isatty(self):
        return self.tty


def test_progress_plain_lines_per_tenth_a_bar_on_a_terminal_or_nothing():
    from autotune.batch.progress import Progress

    s = _Stream(False)
    p = Progress(20, stream=s)
    for _ in range(20):
        p.update()
    p.close()
    lines = s.text.splitlines()
    assert [ln.split(": ")[3].split("%")[0] for ln in lines] == [str(10 * k) for k in range(1, 11)], lines
    assert all(ln.startswith("autotune: note: batch: ") for ln in lines) and "jobs/s, ETA" in lines[0]
    s = _Stream(False)  # resumed with 7 of 20 stored: a line saying so, then 40 % .. 100 %
    p = Progress(20, done=7, stream=s)
    for _ in range(13):
        p.update()
    lines = s.text.splitlines()
    assert "resuming: 7/20" in lines[0] and [ln.split(": ")[3].split("%")[0] for ln in lines[1:]] == [
        str(10 * k) for k in range(4, 11)], lines
    s = _Stream(False)
    p = Progress(20, stream=s, quiet=True)
    for _ in range(20):
        p.update()
    assert s.text == ""
    s = _Stream(True)  # a terminal: tqdm with its rate and ETA
    p = Progress(20, stream=s)
    for _ in range(5):
        p.update()
        time.sleep(0.01)
    p.close()
    assert "5/20" in s.text and "job/s" in s.text and "<" in s.text and "\r" in s.text, s.text


def test_run_study_stores_timed_out_jobs_as_rows(tmp_path):
    """Through run_study: every job past a tiny job timeout is a row with status "timeout" and its error, the
    case's parameter values filled, no metric; the rows are stored (a second run skips them)."""
    from autotune.batch import run_study

    study = _study(tmp_path, "a")
    # 0.1 ms: no job can finish in it (a fixed PI's certificate alone is ~7 ms; at the 10 ms this test had,
    # case 0 of a warm worker finished in time once and was stored 'ok')
    df = run_study(study, tmp_path / "run", jobs=2, job_timeout_s=1e-4, quiet=True, report=False)
    assert list(df["case_id"]) == [0, 1, 2] and list(df["status"]) == ["timeout"] * 3, df
    assert all("job timeout of 0.0001 s" in e or "hard deadline" in e for e in df["error"]), list(df["error"])
    assert list(df["param_J"]) == [0.03, 0.03 * 1.1, 0.03 * 0.9]  # case 0: the nominal value
    assert df["objective"].isna().all() and df["feasible"].isna().all()
    again = run_study(study, tmp_path / "run", jobs=2, quiet=True, report=False)  # nothing left to run
    assert list(again["status"]) == ["timeout"] * 3
    with pytest.raises(RunDirError):
        run_study(_study(tmp_path, "b"), tmp_path / "run", quiet=True, report=False)


def test_one_coordinator_per_run_directory(tmp_path):
    study = _study(tmp_path, "a")
    s1 = Store.open(tmp_path / "run", study)
    s1.lock()
    s2 = Store.open(tmp_path / "run", study)
    with pytest.raises(RunDirError, match=rf"another batch process \(pid {os.getpid()}\) is running"):
        s2.lock()
    s1.close()
    s2.lock()  # released with the first
    s2.close()


def test_killing_the_pool_with_jobs_just_submitted_leaves_no_thread_traceback(tmp_path, monkeypatch):
    """Ctrl-C lands while the coordinator has just submitted a job: loky's shutdown(kill_workers=True) dropped its
    pending items while their ids still waited in its id queue, and its manager thread died on a KeyError
    (a traceback on stderr, leaked semaphores). Reproduced 12-19 times in 20 rounds before the fix."""
    from autotune.batch.runner import LokyBackend

    errors = []
    monkeypatch.setattr(threading, "excepthook", lambda a: errors.append(repr(a.exc_value)))
    b = LokyBackend(1, tmp_path / "markers")
    try:
        for _ in range(10):
            ex = b._executor()
            ex.submit(time.sleep, 0).result()  # the worker is up and the manager thread idle
            for _ in range(3):
                ex.submit(time.sleep, 5)
            b.kill()
        time.sleep(0.5)
    finally:
        b.close()
    assert errors == []
