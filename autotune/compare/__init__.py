"""Solver comparison on benchmark suites: suites, jobs, profiles, the report (issue 12)."""

#: repeats of a stochastic solver by default (deterministic ones run once)
DEFAULT_REPEATS = 5
#: a comparison job running longer is stored as ``timeout`` (its worker replaced)
DEFAULT_JOB_TIMEOUT_S = 900.0
