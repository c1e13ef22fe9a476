"""Run picklable jobs in worker processes (joblib's loky, or Dask) and stream their outcomes as they finish.

:func:`run_jobs` takes :class:`Job` records (a key, a top-level function, its arguments) and calls
``on_outcome(job, outcome)`` in the coordinating process for each one as it finishes, whatever happened:

- ``ok``: the function returned (``outcome.value``);
- ``error``: it raised (``outcome.error`` = ``"ExceptionClass: message"``); the run goes on;
- ``timeout``: it ran past ``timeout_s``. In the worker a soft deadline raises :class:`JobTimeout` (a
  ``BaseException``, so ``except Exception`` in the job does not swallow it; SIGALRM in a loky worker's main
  thread, an asynchronous exception in a Dask worker thread). A job stuck in C code that holds the GIL never
  sees it: ``faulthandler``'s C watchdog thread (no GIL needed) then ends the worker process at the hard
  deadline, and the worker is replaced;
- ``worker_lost``: its worker process died (segfault, ``os._exit``, OOM kill). loky breaks the whole pool
  when a worker dies, so every job running then is lost; each is retried once *alone* (a job that kills its
  worker while running alone is the culprit), and a second loss is stored ``worker_lost``. On Dask the
  scheduler reschedules the lost task itself (``allowed-failures``, set to 1 on clusters started here);
  ``KilledWorker`` is stored ``worker_lost`` (``timeout`` if it ran past its deadline).

In-flight jobs are bounded (2 per loky worker, 1 per Dask thread), workers ignore SIGINT (Ctrl-C reaches the
coordinator, which stops them), and each worker process runs BLAS/OpenMP with one thread.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from autotune.errors import AutotuneError
from autotune.workers import kill_pool, limit_threads, process_pool

STATUSES = ("ok", "error", "timeout", "worker_lost")
#: a job past its soft deadline by this much more is ended by killing its worker
HARD_GRACE_S = 2.0
_TIMEOUT_MARK = "Timeout ("  # what faulthandler writes when its watchdog fires


def hard_deadline_s(timeout_s: float) -> float:
    return 1.2 * timeout_s + HARD_GRACE_S


class ClusterError(AutotuneError, ConnectionError):
    """The Dask scheduler cannot be reached (the message names the address)."""


class JobTimeout(BaseException):
    """Raised inside a job at its soft deadline (BaseException: generic handlers in the job let it pass)."""


@dataclass(frozen=True)
class Job:
    key: str
    fn: Callable
    args: tuple = ()
    info: Mapping = field(default_factory=dict)  # stays in the coordinator (case_id, strategy ...)


@dataclass(frozen=True)
class Outcome:
    status: str
    value: Any = None
    error: str = ""
    wall_s: float = 0.0
    attempts: int = 1


# ---------------------------------------------------------------------------------------------- worker side
class _SoftDeadline:
    """Raise JobTimeout in the calling thread after ``timeout_s`` (SIGALRM in the main thread, else an
    asynchronous exception set from a timer thread)."""

    def __init__(self, timeout_s: float | None):
        self.timeout_s = timeout_s
        self.lock = threading.Lock()
        self.done = False
        self.timer = None
        self.old = None

    def _alarm(self, signum, frame):
        if not self.done:
            raise JobTimeout()

    def _inject(self, tid):
        import ctypes

        with self.lock:
            if not self.done:
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid), ctypes.py_object(JobTimeout))

    def __enter__(self):
        if self.timeout_s:
            if threading.current_thread() is threading.main_thread():
                self.old = signal.signal(signal.SIGALRM, self._alarm)
                signal.setitimer(signal.ITIMER_REAL, self.timeout_s)
            else:
                self.timer = threading.Timer(self.timeout_s, self._inject, (threading.get_ident(),))
                self.timer.daemon = True
                self.timer.start()
        return self

    def disarm(self):
        with self.lock:
            self.done = True
        if self.old is not None:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self.old)
            self.old = None
        if self.timer is not None:
            self.timer.cancel()

    def __exit__(self, *exc):
        self.disarm()
        return False


def _local_marker(key: str) -> str:
    """A Dask job's marker, in its worker host's temporary directory (a restarted worker finds it there)."""
    import tempfile

    d = os.path.join(tempfile.gettempdir(), "autotune-batch-markers")
    os.makedirs(d, exist_ok=True)
    return os.path.join(d, f"{key}.run")


def take_local_marker(key: str) -> str | None:
    """Run on each Dask worker: the text a lost job's attempts left on this host (then removed), or None."""
    p = _local_marker(key)
    try:
        with open(p, errors="replace") as fh:
            text = fh.read()
        os.unlink(p)
        return text
    except OSError:
        return None


def execute(fn: Callable, args: tuple, timeout_s: float | None = None, marker: str | None = None) -> dict:
    """Run ``fn(*args)`` in a worker: never raises for the job's own errors (they come back as data).

    ``marker``: a file that exists while the job runs (the coordinator's evidence of which jobs were running
    when a worker died); the hard-deadline watchdog writes its traceback there before ending the process."""
    limit_threads()
    t0 = time.perf_counter()
    if marker and marker.startswith("dask:"):
        marker = _local_marker(marker[5:])
    fh = open(marker, "a") if marker else None  # noqa: SIM115 - closed in finally
    try:
        if fh is not None:
            fh.write(f"pid {os.getpid()} started {time.time():.3f}\n")
            fh.flush()
        if timeout_s:
            faulthandler.dump_traceback_later(hard_deadline_s(timeout_s), exit=True, file=fh or sys.stderr)
        try:
            with _SoftDeadline(timeout_s) as soft:
                try:
                    value = fn(*args)
                finally:
                    soft.disarm()
            out = {"status": "ok", "value": value, "error": ""}
        except JobTimeout:
            out = {"status": "timeout", "value": None, "error": f"JobTimeout: ran past the job timeout of "
                                                                 f"{timeout_s:g} s"}
        except Exception as exc:  # noqa: BLE001 - any failure of the job is its row's error
            out = {"status": "error", "value": None, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
        except RecursionError as exc:  # pragma: no cover - RecursionError is an Exception; kept explicit
            out = {"status": "error", "value": None, "error": f"RecursionError: {exc}"}
        finally:
            if timeout_s:
                faulthandler.cancel_dump_traceback_later()
    finally:
        if fh is not None:
            fh.close()
            try:
                os.unlink(marker)
            except OSError:
                pass
    out["wall_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------------------ coordinator side
class LokyBackend:
    """``n_workers`` loky processes (one executor, replaced when a worker dies)."""

    name = "loky"

    def __init__(self, n_workers: int, marker_dir: Path):
        self.n_workers = int(n_workers)
        self.marker_dir = Path(marker_dir)
        self.marker_dir.mkdir(parents=True, exist_ok=True)
        for p in self.marker_dir.glob("*.run"):  # left by a run that was killed
            p.unlink(missing_ok=True)
        self.executor = None

    def _executor(self):
        if self.executor is None:
            self.executor = process_pool(self.n_workers)
        return self.executor

    def kill(self):
        if self.executor is not None:
            kill_pool(self.executor)
            self.executor = None

    def close(self):
        self.kill()
        try:
            self.marker_dir.rmdir()  # empty once every attempt is accounted for
        except OSError:
            pass

    def _submit(self, ex, job: Job, timeout_s, inflight: dict, solo: bool = False) -> None:
        self.n_submitted += 1
        m = self.marker_dir / f"{job.key}.{self.n_submitted}.run"  # one marker per attempt: never a stale one
        inflight[ex.submit(execute, job.fn, job.args, timeout_s, str(m))] = (job, time.monotonic(), m, solo)

    def run(self, jobs: Iterable[Job], on_outcome, timeout_s, progress=None):
        from concurrent.futures import FIRST_COMPLETED, wait

        from joblib.externals.loky.process_executor import BrokenProcessPool

        pending = deque(jobs)
        alone: deque = deque()  # suspects of a worker loss, retried one at a time with nothing beside them
        losses: dict[str, int] = {}
        inflight: dict = {}  # future -> (job, t_submit, marker, solo)
        cap = 2 * self.n_workers
        self.n_submitted = getattr(self, "n_submitted", 0)
        while pending or alone or inflight:
            ex = self._executor()
            solo_running = any(v[3] for v in inflight.values())
            try:
                if alone or solo_running:
                    if not inflight:
                        self._submit(ex, alone.popleft(), timeout_s, inflight, solo=True)
                else:
                    while pending and len(inflight) < cap:
                        self._submit(ex, pending[0], timeout_s, inflight)
                        pending.popleft()
            except BrokenProcessPool:
                self.kill()
                continue
            done, _ = wait(list(inflight), timeout=1.0, return_when=FIRST_COMPLETED)
            lost = []
            for f in done:
                job, t_sub, m, _ = entry = inflight.pop(f)
                try:
                    res = f.result()
                except BrokenProcessPool:
                    lost.append(entry)
                    continue
                except Exception as exc:  # noqa: BLE001 - e.g. a result that does not pickle
                    on_outcome(job, Outcome("error", None, f"{type(exc).__name__}: {exc}",
                                            time.monotonic() - t_sub, losses.get(job.key, 0) + 1))
                    continue
                on_outcome(job, Outcome(res["status"], res["value"], res["error"], res["wall_s"],
                                        losses.get(job.key, 0) + 1))
            if not lost and timeout_s and self._overdue(inflight, timeout_s):
                self.kill()  # every in-flight future now fails; their markers say which were running
                lost = [inflight.pop(f) for f in list(inflight)]
            if lost:
                # the pool is broken: every job still in flight is lost with it
                for f in list(inflight):
                    job, t_sub, m, _ = entry = inflight.pop(f)
                    try:
                        res = f.result(timeout=10.0)
                    except Exception:  # noqa: BLE001 - BrokenProcessPool, or a worker we killed
                        lost.append(entry)
                        continue
                    on_outcome(job, Outcome(res["status"], res["value"], res["error"], res["wall_s"]))
                self.kill()
                for job, t_sub, m, _ in lost:
                    self._classify(job, t_sub, m, losses, alone, pending, on_outcome, timeout_s)
        for m in self.marker_dir.glob("*.run"):  # of attempts a killed worker had just started
            m.unlink(missing_ok=True)

    def _overdue(self, inflight, timeout_s) -> bool:
        """Last resort: a job whose marker says it started more than its hard deadline + 10 s ago (its watchdog
        could not end it, e.g. a stopped process) is marked timed out; True when the workers must be killed."""
        now = time.time()
        over = False
        for _, _, m, _ in inflight.values():
            try:
                started = float(m.read_text(errors="replace").split()[3])
            except (OSError, IndexError, ValueError):  # not started yet (or just finished)
                continue
            if now - started > hard_deadline_s(timeout_s) + 10.0:
                with open(m, "a") as fh:
                    fh.write(f"{_TIMEOUT_MARK}coordinator)\n")
                over = True
        return over

    def _classify(self, job, t_sub, m: Path, losses, alone, pending, on_outcome, timeout_s):
        try:
            text = m.read_text(errors="replace")
        except OSError:
            text = None
        m.unlink(missing_ok=True)
        elapsed = time.monotonic() - t_sub
        if text is None:  # it never started: just run it again
            pending.appendleft(job)
        elif _TIMEOUT_MARK in text:
            on_outcome(job, Outcome("timeout", None, f"JobTimeout: still running at its hard deadline "
                                                     f"({hard_deadline_s(timeout_s):g} s after it started; job timeout "
                                                     f"{timeout_s:g} s): its worker was ended", elapsed,
                                    losses.get(job.key, 0) + 1))
        else:
            n = losses[job.key] = losses.get(job.key, 0) + 1
            if n >= 2:
                on_outcome(job, Outcome("worker_lost", None, "WorkerLost: its worker process died twice while "
                                        "running it (segfault, os._exit, out of memory or killed)", elapsed, n))
            else:
                alone.append(job)


class DaskBackend:
    """A ``distributed.Client``: given, connected to ``scheduler``, or a LocalCluster started here."""

    name = "dask"

    def __init__(self, client=None, scheduler: str | None = None, n_workers: int = 1):
        import dask
        import distributed

        self.cluster = None
        self.own_client = client is None
        if client is None:
            if scheduler:
                try:
                    client = distributed.Client(scheduler, timeout=10)
                except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, ValueError (a bad address) ...
                    raise ClusterError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler there "
                                       f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
            else:
                import logging

                with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
                    self.cluster = distributed.LocalCluster(n_workers=int(n_workers), threads_per_worker=1,
                                                            processes=True, dashboard_address=None,
                                                            silence_logs=logging.ERROR, host="127.0.0.1")
                client = distributed.Client(self.cluster)
        self.client = client

    def close(self):
        if self.own_client:
            try:
                self.client.close()
            finally:
                if self.cluster is not None:
                    self.cluster.close()

    kill = close

    def run(self, jobs: Iterable[Job], on_outcome, timeout_s, progress=None):
        from distributed import as_completed
        from distributed.scheduler import KilledWorker  # noqa: N806 - passed on as a class

        pending = deque(jobs)
        inflight = {}  # future key -> (future, job, t_submit)
        ac = as_completed()
        try:
            self._loop(pending, inflight, ac, on_outcome, timeout_s, KilledWorker)
        except BaseException:  # Ctrl-C or a failure here: nothing of ours goes on running on the cluster
            try:
                self.client.cancel([f for f, _, _ in inflight.values()])
            except Exception:  # noqa: BLE001 - the cluster may be gone already
                pass
            raise

    def _timed_out(self, key: str) -> bool:
        """Whether a lost job's worker was ended by its own hard-deadline watchdog (its marker says so)."""
        try:
            texts = self.client.run(take_local_marker, key, on_error="return")
        except Exception:  # noqa: BLE001 - no worker to ask: say lost, not timeout
            return False
        return any(isinstance(t, str) and _TIMEOUT_MARK in t for t in texts.values())

    def _loop(self, pending, inflight, ac, on_outcome, timeout_s, KilledWorker):  # noqa: N803
        fetch_failures: dict[str, int] = {}
        while pending or inflight:
            cap = max(1, sum(self.client.nthreads().values()))
            while pending and len(inflight) < cap:
                job = pending.popleft()
                n = fetch_failures.get(job.key, 0)
                fut = self.client.submit(execute, job.fn, job.args, timeout_s, f"dask:{job.key}" if timeout_s else None,
                                         key=f"autotune-job-{job.key}" + (f"-{n}" if n else ""), pure=False,
                                         retries=0)
                inflight[fut.key] = (fut, job, time.monotonic())
                ac.add(fut)
            fut = next(ac)
            if fut.key not in inflight:
                continue
            _, job, t_sub = inflight.pop(fut.key)
            elapsed = time.monotonic() - t_sub
            try:
                res = fut.result() if fut.status == "finished" else None
                exc = fut.exception() if res is None else None
            except Exception as e:  # noqa: BLE001 - the result was lost in transfer, the future cancelled ...
                fut.release()
                n = fetch_failures[job.key] = fetch_failures.get(job.key, 0) + 1
                if n <= 2:
                    pending.appendleft(job)  # run it again under a fresh key
                else:
                    on_outcome(job, Outcome("worker_lost", None, f"WorkerLost: its result could not be fetched "
                                                                 f"({type(e).__name__}: {e})", elapsed))
                continue
            if res is not None:
                on_outcome(job, Outcome(res["status"], res["value"], res["error"], res["wall_s"]))
            else:
                if isinstance(exc, KilledWorker):
                    if timeout_s and self._timed_out(job.key):
                        on_outcome(job, Outcome("timeout", None, f"JobTimeout: still running at its hard deadline "
                                                                 f"({hard_deadline_s(timeout_s):g} s; job timeout "
                                                                 f"{timeout_s:g} s): its workers were ended", elapsed))
                    else:
                        on_outcome(job, Outcome("worker_lost", None, f"WorkerLost: {' '.join(str(exc).split())}",
                                                elapsed))
                else:
                    on_outcome(job, Outcome("error", None, f"{type(exc).__name__}: {exc}", elapsed))
            fut.release()


def make_backend(backend: str = "loky", jobs: int = 1, client=None, scheduler: str | None = None,
                 marker_dir: Path | None = None):
    if client is not None or scheduler or backend == "dask":
        return DaskBackend(client, scheduler, jobs)
    if backend != "loky":
        raise ValueError(f"backend must be 'loky' or 'dask', got {backend!r}")
    import tempfile

    return LokyBackend(jobs, marker_dir or Path(tempfile.mkdtemp(prefix="autotune-markers-")))


def run_jobs(jobs: Iterable[Job], on_outcome: Callable[[Job, Outcome], None], *, jobs_n: int = 1,
             backend: str = "loky", client=None, scheduler: str | None = None, timeout_s: float | None = None,
             marker_dir: Path | None = None, backend_obj=None) -> None:
    """Run every job in worker processes; ``on_outcome(job, outcome)`` for each as it finishes.

    ``backend_obj``: an open backend (from :func:`make_backend`) to reuse; otherwise one is made and closed."""
    own = backend_obj is None
    b = backend_obj or make_backend(backend, jobs_n, client, scheduler, marker_dir)
    try:
        b.run(jobs, on_outcome, timeout_s)
    finally:
        if own:
            b.close()
