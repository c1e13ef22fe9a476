"""The bad-input table (``tests/bad_input_cases``), every case in a forked child under limits.

The limits make a hang or runaway allocation a failed case, never a stalled suite or a
machine out of memory: the child gets ``RLIMIT_AS`` of its current size plus the case's
``memory_mb`` and is killed after ``timeout_s``.
"""

from __future__ import annotations

import os
import pickle
import resource
import signal
import time
import traceback

import pytest

from tests.bad_input_cases import all_cases

CASES = all_cases()


def _vm_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * resource.getpagesize()


def run_limited(fn, timeout_s: float, memory_mb: int) -> tuple[str, str]:
    """Run ``fn`` in a forked child: ``("ok", "")``, ``("fail", traceback)``, ``("timeout"|"killed", why)``."""
    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(rfd)
        status = ("ok", "")
        try:
            limit = _vm_bytes() + memory_mb * 2**20
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
            fn()
        except MemoryError:
            status = ("fail", f"MemoryError: over the {memory_mb} MB limit\n" + traceback.format_exc())
        except BaseException:  # noqa: BLE001 - report every failure to the parent
            status = ("fail", traceback.format_exc())
        with os.fdopen(wfd, "wb") as f:
            f.write(pickle.dumps(status))
        os._exit(0)
    os.close(wfd)
    deadline = time.monotonic() + timeout_s
    while True:
        done, wstatus = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.close(rfd)
            return "timeout", f"still running after {timeout_s:g} s (killed)"
        time.sleep(0.01)
    with os.fdopen(rfd, "rb") as f:
        data = f.read()
    if not data:
        return "killed", f"child ended without a result (wait status {wstatus})"
    return pickle.loads(data)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case):
    status, detail = run_limited(case.run, case.timeout_s, case.memory_mb)
    assert status == "ok", f"{case.id}: {status}\n{detail}"


def test_the_table_is_large_enough():
    assert len(CASES) >= 80, len(CASES)


def test_limits_catch_a_hang_and_a_runaway_allocation():
    def hang():
        while True:
            pass

    def hog():
        blocks = []
        while True:
            blocks.append(bytearray(2**26))

    assert run_limited(hang, 1.0, 100)[0] == "timeout"
    status, detail = run_limited(hog, 30.0, 200)
    assert status == "fail" and "MemoryError" in detail
    assert run_limited(lambda: None, 10.0, 100) == ("ok", "")
