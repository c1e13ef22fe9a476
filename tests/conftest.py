"""Hypothesis profiles for the whole suite (``HYPOTHESIS_PROFILE`` selects one; ``ci`` is the default).

- ``ci`` (default: CI, ``make test``): 200 examples per property unless a test states its own
  count, no deadline, derandomized (the same examples on every run, so CI is reproducible),
  no example database.
- ``long`` (``make test-long``): 10,000 examples per property, random, may run an hour.
- ``dev``: 20 examples, for a quick local look at a property while writing it.

Tests that state ``max_examples`` themselves keep it; the property tests in
``tests/properties`` scale theirs with the profile (``tests.properties.n_examples``).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

_COMMON = dict(
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
)

settings.register_profile("ci", max_examples=200, derandomize=True, database=None, **_COMMON)
settings.register_profile("long", max_examples=10_000, **_COMMON)
settings.register_profile("dev", max_examples=20, **_COMMON)

PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
if PROFILE not in ("ci", "long", "dev"):
    raise ValueError(f"HYPOTHESIS_PROFILE must be ci, long or dev, got {PROFILE!r}")
settings.load_profile(PROFILE)
