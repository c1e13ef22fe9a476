"""One design evaluated on many single-plant problems: a plant set's members, a verification sample.

A :class:`MemberPool` evaluates ``(problem, design, fidelity)`` for each problem of a tuple, in this process
(``jobs`` = 1), in loky worker processes (``jobs`` > 1, started as the batch runner's: one BLAS thread,
Ctrl-C left to this process) or on a Dask cluster (``client``). Each member's evaluation is a pure function
of its problem's content, the design and the fidelity, and runs the same code wherever it runs, so the
results are the serial ones. They are cached by that content (``max_cached`` entries, least recently used
dropped): a member seen before with the same design is not evaluated again (the refine loop's re-tune
starting from the last design, a verification plant that is also a member, a repeated member).

With ``distance``, each member's signed distance to its stability boundary locus comes back too
(:func:`autotune.evaluation.stability_distance`, the search's stability constraint), computed beside the
evaluation with a per-member cache of the sampled curves.
"""

from __future__ import annotations

import hashlib
import pickle
from collections import OrderedDict

from autotune.evaluation import evaluate, stability_distance
from autotune.models.controllers import FOPID
from autotune.problem import Problem
from autotune.workers import kill_pool, limit_threads, process_pool

#: member results kept (each ~1 KB)
MAX_CACHED = 2048
#: member tuples whose pickled form is kept for the workers, and per process the tuples unpickled there
MAX_SETS = 8
#: members whose stability-boundary curves are kept per process
MAX_CURVE_CACHES = 64

_SETS: OrderedDict = OrderedDict()     # token -> tuple of problems (in each process that evaluates)
_CURVES: OrderedDict = OrderedDict()   # (token, index) -> {lam: curves}


def _members_of(token: str, blob: bytes) -> tuple[Problem, ...]:
    problems = _SETS.get(token)
    if problems is None:
        problems = pickle.loads(blob)
        _SETS[token] = problems
        while len(_SETS) > MAX_SETS:
            _SETS.popitem(last=False)
    else:
        _SETS.move_to_end(token)
    return problems


def _curves_of(token: str, i: int) -> dict:
    key = (token, i)
    cache = _CURVES.get(key)
    if cache is None:
        cache = _CURVES[key] = {}
        while len(_CURVES) > MAX_CURVE_CACHES:
            _CURVES.popitem(last=False)
    return cache


def _evaluate_indices(problems, token: str, indices, c: FOPID, fidelity: str, distance: bool) -> list:
    out = []
    for i in indices:
        try:
            ev = evaluate(problems[i], c, fidelity)
            d = stability_distance(problems[i], c, ev.stable, _curves_of(token, i)) if distance else None
        except ArithmeticError as exc:
            out.append((i, None, None, exc))
        else:
            out.append((i, ev, d, None))
    return out


def evaluate_members(token: str, blob, indices, c: FOPID, fidelity: str, distance: bool) -> list:
    """Worker side: ``(i, evaluation, distance, error)`` for each member index (``error``: the member's
    ArithmeticError, e.g. an AnalysisError, returned rather than raised so the others still count)."""
    limit_threads()  # a Dask worker was not started by us
    return _evaluate_indices(_members_of(token, blob), token, indices, c, fidelity, distance)


class MemberPool:
    """Evaluate one design on each problem of a tuple, in parallel when asked, each result cached by content.

    Use as a context manager (or call :meth:`close`): worker processes started here are ended there."""

    def __init__(self, jobs: int = 1, client=None, max_cached: int = MAX_CACHED):
        if int(jobs) < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs!r}")
        self.jobs = int(jobs)
        self.client = client
        self.max_cached = int(max_cached)
        self._executor = None
        self._cache: OrderedDict = OrderedDict()
        self._sets: OrderedDict = OrderedDict()  # problems tuple -> (token, blob, dask future of blob)
        self.evaluations = 0  # member evaluations run (cache misses)
        self.hits = 0         # member results taken from the cache
        self.fallbacks = 0    # calls run here because the worker pool broke

    @property
    def parallel(self) -> bool:
        return self.client is not None or self.jobs > 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        if self._executor is not None:
            kill_pool(self._executor)
            self._executor = None

    def _set(self, problems: tuple[Problem, ...]):
        entry = self._sets.get(problems)
        if entry is None:
            blob = pickle.dumps(problems, protocol=pickle.HIGHEST_PROTOCOL)
            token = hashlib.sha1(blob).hexdigest()
            remote = None
            if self.client is not None:
                remote = self.client.scatter(blob, broadcast=True, hash=False)
            entry = self._sets[problems] = (token, blob, remote)
            while len(self._sets) > MAX_SETS:
                self._sets.popitem(last=False)
        else:
            self._sets.move_to_end(problems)
        return entry

    def evaluate(self, problems: tuple[Problem, ...], c: FOPID, fidelity: str, distance: bool = False) -> list:
        """``(evaluation, distance or None)`` of each problem, in order. The first member whose analysis
        raised an ArithmeticError (in member order, as in series) raises it here."""
        rows = self.evaluate_each(problems, c, fidelity, distance)
        for _, _, err in rows:
            if err is not None:
                raise err
        return [(ev, d) for ev, d, _ in rows]

    def evaluate_each(self, problems, c: FOPID, fidelity: str, distance: bool = False) -> list:
        """``(evaluation, distance, error)`` of each problem, in order (``error``: the ArithmeticError its
        analysis raised, evaluation None; a verification counts it as a violation there)."""
        problems = tuple(problems)
        results: list = [None] * len(problems)
        missing = []
        for i, p in enumerate(problems):
            hit = self._cache.get((p, c, fidelity))
            if hit is not None and (hit[1] is not None or not distance or hit[2] is not None):
                self._cache.move_to_end((p, c, fidelity))
                results[i] = hit
                self.hits += 1
            else:
                missing.append(i)
        if missing:
            first: dict = {}  # a member repeated in the tuple is evaluated once
            for i in missing:
                first.setdefault(problems[i], i)
            run = sorted(first.values())
            for i, ev, d, err in self._run(problems, run, c, fidelity, distance):
                self._cache[(problems[i], c, fidelity)] = (ev, d, err)
            for i in missing:
                results[i] = self._cache[(problems[i], c, fidelity)]
            self.evaluations += len(run)
            self.hits += len(missing) - len(run)
            while len(self._cache) > self.max_cached:
                self._cache.popitem(last=False)
        return results

    def _chunks(self, missing: list) -> list:
        n = min(len(missing), max(1, self.jobs if self.client is None else len(missing)))
        return [missing[k::n] for k in range(n)]

    def _run(self, problems, missing, c, fidelity, distance) -> list:
        token, blob, remote = self._set(problems)
        if not self.parallel or len(missing) == 1:
            return _evaluate_indices(problems, token, missing, c, fidelity, distance)
        if self.client is not None:
            futures = [self.client.submit(evaluate_members, token, remote, idx, c, fidelity, distance, pure=False)
                       for idx in self._chunks(missing)]
            return [row for rows in self.client.gather(futures) for row in rows]
        from joblib.externals.loky.process_executor import BrokenProcessPool

        if self._executor is None:
            self._executor = process_pool(self.jobs)
        try:
            futures = [self._executor.submit(evaluate_members, token, blob, idx, c, fidelity, distance)
                       for idx in self._chunks(missing)]
            return [row for f in futures for row in f.result()]
        except BrokenProcessPool:  # a worker died (killed, out of memory): evaluate here, a new pool next time
            self.close()
            self.fallbacks += 1
            return _evaluate_indices(problems, token, missing, c, fidelity, distance)

    def stats(self) -> dict:
        """Member evaluations run, results reused from the cache, and where they ran."""
        where = "dask" if self.client is not None else (f"{self.jobs} worker processes" if self.jobs > 1
                                                        else "in process")
        return {"member_evaluations": self.evaluations, "cache_hits": self.hits, "ran_on": where,
                "pool_fallbacks": self.fallbacks}
