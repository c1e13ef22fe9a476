"""The bad-input table (``tests/bad_input_cases``), every case in a forked child under limits.

The limits make a hang or runaway allocation a failed case, never a stalled suite or a
machine out of memory: the child gets ``RLIMIT_AS`` of its current size plus the case's
``memory_mb`` and ``RLIMIT_CPU`` of ``timeout_s`` (rounded up to whole seconds, the kernel's
unit). The time limit is on the child's CPU time, the work it does, so that a busy machine
(CI on two cores, a campaign beside it) cannot turn a slow-but-bounded case into a "timeout";
a child that blocks without using CPU is killed by a wall-clock backstop of
``WALL_BACKSTOP_FACTOR`` times the limit (at least ``WALL_BACKSTOP_MIN_S``).
"""

from __future__ import annotations

import math
import os
import pickle
import resource
import signal
import time
import traceback

import pytest

from tests.bad_input_cases import all_cases

CASES = all_cases()
WALL_BACKSTOP_FACTOR = 10.0
WALL_BACKSTOP_MIN_S = 30.0


def _vm_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * resource.getpagesize()


def run_limited(fn, timeout_s: float, memory_mb: int, wall_backstop_s: float | None = None) -> tuple[str, str]:
    """Run ``fn`` in a forked child: ``("ok", "")``, ``("fail", traceback)``, ``("timeout"|"killed", why)``.

    ``timeout_s`` bounds the child's CPU time (all its threads); the wall clock only backs it up
    (``wall_backstop_s``, by default ``WALL_BACKSTOP_FACTOR`` x ``timeout_s``, at least ``WALL_BACKSTOP_MIN_S``).
    """
    cpu_s = max(1, math.ceil(timeout_s))
    wall_s = wall_backstop_s or max(WALL_BACKSTOP_FACTOR * timeout_s, WALL_BACKSTOP_MIN_S)
    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(rfd)
        status = ("ok", "")
        try:
            limit = _vm_bytes() + memory_mb * 2**20
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
            resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
            # SIGXCPU at the soft limit (default action: terminate), SIGKILL one second later.
            resource.setrlimit(resource.RLIMIT_CPU, (cpu_s, cpu_s + 1))
            fn()
        except MemoryError:
            status = ("fail", f"MemoryError: over the {memory_mb} MB limit\n" + traceback.format_exc())
        except BaseException:  # noqa: BLE001 - report every failure to the parent
            status = ("fail", traceback.format_exc())
        with os.fdopen(wfd, "wb") as f:
            f.write(pickle.dumps(status))
        os._exit(0)
    os.close(wfd)
    deadline = time.monotonic() + wall_s
    while True:
        done, wstatus, usage = os.wait4(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.close(rfd)
            return "timeout", f"still running after {wall_s:g} s of wall time, the backstop (killed)"
        time.sleep(0.01)
    used_s = usage.ru_utime + usage.ru_stime
    signalled = os.WTERMSIG(wstatus) if os.WIFSIGNALED(wstatus) else None
    if signalled == signal.SIGXCPU or (signalled == signal.SIGKILL and used_s >= cpu_s):  # soft, hard limit
        os.close(rfd)
        name = signal.Signals(os.WTERMSIG(wstatus)).name
        return "timeout", f"used {used_s:.1f} s of CPU time, over the {cpu_s} s limit (killed by {name})"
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

    def sleeper():
        time.sleep(3600)

    status, detail = run_limited(hang, 1.0, 100)
    assert status == "timeout" and "CPU time" in detail, detail
    started = time.monotonic()
    status, detail = run_limited(sleeper, 1.0, 100, wall_backstop_s=1.0)
    assert status == "timeout" and "backstop" in detail, detail
    assert time.monotonic() - started < 10.0
    status, detail = run_limited(hog, 30.0, 200)
    assert status == "fail" and "MemoryError" in detail
    assert run_limited(lambda: None, 10.0, 100) == ("ok", "")
