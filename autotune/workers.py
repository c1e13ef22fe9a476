"""Worker processes for parallel work (the batch runner's jobs, a plant set's members): how they start and end.

Each loky worker ignores SIGINT (Ctrl-C is the coordinator's to handle), runs BLAS/OpenMP with one thread
(the matrices here are tiny; threads only contend), and ends itself when its coordinator dies, so a killed
run leaves no orphan computing. :func:`kill_pool` ends a pool at once, whatever it was doing.
"""

from __future__ import annotations

import os
import queue
import signal
import threading
import time

THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}
_THREADS_LIMITED = False


def limit_threads() -> None:
    """One BLAS/OpenMP thread in this process (once; also in a Dask worker, whose environment is not ours)."""
    global _THREADS_LIMITED
    if not _THREADS_LIMITED:
        for k, v in THREAD_ENV.items():
            os.environ.setdefault(k, v)
        try:
            from threadpoolctl import threadpool_limits

            threadpool_limits(1)
        except Exception:  # noqa: BLE001 - thread limits are an optimisation, never a job failure
            pass
        _THREADS_LIMITED = True


def _orphan_watch(parent: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:  # the coordinator died (SIGKILL, OOM): its jobs are nobody's
            os.kill(os.getpid(), signal.SIGKILL)


def worker_init() -> None:
    """loky worker initializer: Ctrl-C is the coordinator's to handle; one BLAS thread; the worker ends
    itself when the coordinator dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    limit_threads()
    threading.Thread(target=_orphan_watch, args=(os.getppid(),), daemon=True, name="autotune-orphan-watch").start()


def process_pool(n_workers: int):
    """A loky process pool of ``n_workers`` workers started by :func:`worker_init`."""
    from joblib.externals.loky.process_executor import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=int(n_workers), initializer=worker_init, env=dict(THREAD_ENV))


def kill_pool(executor) -> None:
    """End the pool now: its workers killed, every future not finished fails.

    loky's ``shutdown(kill_workers=True)`` drops its pending work items while their ids may still wait in its
    internal id queue; its manager thread then looks one up and dies on a KeyError (a traceback on stderr,
    leaked semaphores: seen on Ctrl-C right after a submission). Nothing is submitted after a kill, so that
    queue is emptied first: every id left is of a future the shutdown fails anyway."""
    ids = getattr(executor, "_work_ids", None)
    while ids is not None:
        try:
            ids.get_nowait()
        except queue.Empty:
            break
    try:
        executor.shutdown(wait=False, kill_workers=True)
    except Exception:  # noqa: BLE001 - a broken executor may fail to shut down; its workers are gone
        pass
