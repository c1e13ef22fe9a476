"""Property tests of constraint satisfaction at scale (hypothesis), and fuzzing of the readers.

Each property is one test; its body calls :func:`tally` once per generated example (and
:func:`tally_filtered` / :func:`tally_excluded` for examples it cannot judge or that belong
to a known open defect class, with the class named), so a run can report how many examples
each property really checked (``tests/properties/report.py``).
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
from collections import Counter

PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")


SHARDS = max(1, int(os.environ.get("PROPERTIES_SHARDS") or 1))


def n_examples(ci: int, long: int = 10_000, dev: int = 20) -> int:
    """The example count of a property under the active profile: one shard's part of it when the run is split
    into ``PROPERTIES_SHARDS`` runs with distinct seeds (``tests.properties.report --shards``)."""
    count = {"ci": ci, "long": long, "dev": dev}[PROFILE]
    return -(-count // SHARDS)


class _Tally:
    def __init__(self):
        self.reset()

    def reset(self):
        self.examples = 0
        self.filtered = 0
        self.excluded: Counter[str] = Counter()


TALLY = _Tally()


def tally() -> None:
    """One generated example reached the body of the property."""
    TALLY.examples += 1


def tally_filtered() -> None:
    """The example could not be judged (e.g. too close to marginal for the reference)."""
    TALLY.filtered += 1


def tally_excluded(reason: str) -> None:
    """The example is in a known open defect class (``reason`` names it); tested separately."""
    TALLY.excluded[reason] += 1


class ExampleTimeout(BaseException):
    """One example ran past its time limit (a BaseException, so ``except Exception`` cannot swallow it)."""


@contextlib.contextmanager
def limited(timeout_s: float, memory_mb: int):
    """Run the block in this process under a wall-time limit (SIGALRM) and an address-space limit.

    The soft ``RLIMIT_AS`` is lowered to the current size plus ``memory_mb`` and restored after,
    so a runaway allocation raises MemoryError here instead of taking the machine down.
    """
    with open("/proc/self/statm") as f:
        vm = int(f.read().split()[0]) * resource.getpagesize()
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    new = vm + memory_mb * 2**20
    if hard != resource.RLIM_INFINITY:
        new = min(new, hard)

    def on_alarm(signum, frame):
        raise ExampleTimeout(f"example still running after {timeout_s:g} s")

    old_handler = signal.signal(signal.SIGALRM, on_alarm)
    resource.setrlimit(resource.RLIMIT_AS, (new, hard))
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.signal(signal.SIGALRM, old_handler)


# ----- known open defect classes of issue 7 (excluded from the main properties, tested apart) ---

def _has_axis_root(terms) -> bool:
    import numpy as np

    if not all(float(a).is_integer() for _, a in terms):
        return False
    deg = int(max(a for _, a in terms))
    c = np.zeros(deg + 1)
    for v, a in terms:
        c[deg - int(a)] += v
    r = np.roots(c)
    return bool(np.any((np.abs(r.real) <= 1e-9 * np.abs(r)) & (np.abs(r.imag) > 1e-9)))


def has_axis_pole(case) -> bool:
    """The plant has a pole on the imaginary axis other than s = 0 (a factor s^2 + w0^2)."""
    return _has_axis_root(case.den)


def has_axis_zero(case) -> bool:
    """The plant has a zero on the imaginary axis other than s = 0."""
    return _has_axis_root(case.num)

