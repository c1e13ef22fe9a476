"""Robust tuning beyond the set: verify a design on further plants of the box, and refine the set.

:func:`autotune.tune.tune` tunes and certifies a design on a plant set's members. :func:`verify` then
certifies it (certify fidelity, each plant exactly) on a denser, independent sample of the same uncertainty
box and reports the worst value of each constraint metric found there and every violation. With
``refine``, :func:`tune_robust` adds the worst violator to the set and re-tunes from the design (an outer
cutting-plane loop), until the sample shows no violation or MAX_REFINE_ROUNDS rounds are spent.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from autotune.member_pool import MemberPool
from autotune.models.controllers import FOPID
from autotune.problem import Problem
from autotune.tune import TuningResult, tune

#: re-tunes of the refine loop at most (each adds the verification's worst violator to the set)
MAX_REFINE_ROUNDS = 4
#: violators listed by a verification (all are counted)
MAX_LISTED = 10


@dataclass(frozen=True)
class Verification:
    """A design certified on plants beyond the set: what the worst of them achieve."""

    plants: int
    #: per constraint metric and the objective: (worst value, label of the plant where it is)
    worst: dict
    #: (label, max violation, reasons) of each plant where the design is not feasible, worst first
    violators: tuple = ()
    violations: int = 0
    notes: tuple[str, ...] = field(default=())
    #: the name ``worst["objective"]`` is shown by (the problem's objective)
    objective_name: str = "objective"

    @property
    def ok(self) -> bool:
        return self.violations == 0

    def summary(self) -> str:
        shown = ", ".join(f"worst {self.objective_name if m == 'objective' else m} {v:.6g}"
                          for m, (v, _) in self.worst.items())
        tail = "no violation" if self.ok else (f"{self.violations} violation(s), worst at {self.violators[0][0]}: "
                                               + "; ".join(self.violators[0][2][:2]))
        return f"verified on {self.plants} further plants: {shown}; {tail}"

    def as_dict(self) -> dict:
        return {"plants": self.plants, "violations": self.violations, "ok": self.ok,
                "worst": {m: {"value": v, "plant": lab} for m, (v, lab) in self.worst.items()},
                "violators": [{"plant": lab, "max_violation": mv, "reasons": list(rs)}
                              for lab, mv, rs in self.violators[:MAX_LISTED]],
                "summary": self.summary(), "notes": list(self.notes)}


def _worse(direction: int, a: float, b: float) -> bool:
    """Whether ``a`` is worse than ``b`` (NaN is worst)."""
    if a != a:
        return b == b
    return a > b if direction > 0 else a < b


def verify(problem: Problem, c: FOPID, plants, labels, on_done=None, pool: MemberPool | None = None) -> Verification:
    """Certify ``c`` on each of ``plants`` (the problem's objective, constraints and stability; certify
    fidelity). ``on_done``: called once per plant (a progress bar). An analysis error at a plant counts as
    a violation there. ``pool``: the plants in parallel (and cached by content), a batch at a time."""
    single = dataclasses.replace(problem, plant_set=None)
    directions = {k.metric: (1 if k.op == "<=" else -1) for k in problem.constraints}
    worst: dict = {}
    bad = []
    pool = pool or MemberPool()
    problems = [dataclasses.replace(single, plant=plant) for plant in plants]
    step = 4 * pool.jobs if pool.client is None else 64
    for start in range(0, len(problems), step):
        rows = pool.evaluate_each(problems[start:start + step], c, "certify")
        for (ev, _, exc), label in zip(rows, labels[start:start + step]):
            if exc is not None:
                bad.append((label, math.inf, (f"analysis error: {type(exc).__name__}: {exc}",)))
            else:
                metrics = [("objective", 1, ev.objective)] + [(m, d, ev.values.get(m, math.nan))
                                                             for m, d in directions.items()]
                if not ev.stable:
                    metrics = [("objective", 1, math.inf)]
                for m, d, v in metrics:
                    if m not in worst or _worse(d, v, worst[m][0]):
                        worst[m] = (float(v), label)
                if not ev.feasible:
                    bad.append((label, ev.max_violation, ev.reasons))
            if on_done is not None:
                on_done()
    bad.sort(key=lambda t: -t[1] if t[1] == t[1] else -math.inf)
    return Verification(len(plants), worst, tuple(bad), len(bad), objective_name=problem.objective or "objective")


@dataclass(frozen=True)
class RobustResult:
    """A tuned, certified design on a plant set, its verification beyond the set, the refine rounds."""

    result: TuningResult
    problem: Problem  # the final set (with the refine loop's added members)
    verification: Verification | None
    rounds: int = 0
    added: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    def as_dict(self, objective_metric: str | None) -> dict:
        out = self.result.as_dict(objective_metric)
        out["verification"] = None if self.verification is None else self.verification.as_dict()
        out["refine"] = {"rounds": self.rounds, "added": list(self.added), "notes": list(self.notes)}
        return out


def tune_robust(problem: Problem, verify_plants=(), verify_labels=(), refine: bool = False,
                max_rounds: int = MAX_REFINE_ROUNDS, on_done=None, jobs: int = 1, client=None,
                **tune_kwargs) -> RobustResult:
    """Tune on the set, verify on ``verify_plants``; with ``refine``, add the worst violator and re-tune
    (from the last design) until the verification finds none, at most ``max_rounds`` times. Members and
    verification plants run in ``jobs`` worker processes (or on the Dask ``client``), through one
    :class:`autotune.member_pool.MemberPool` whose cache spans the rounds (the old members at the warm start,
    a verification plant added to the set)."""
    if problem.plant_set is None:
        raise ValueError(f"problem {problem.name!r} has no plant set")
    with MemberPool(jobs, client) as pool:
        return _tune_robust(problem, list(verify_plants), list(verify_labels), refine, max_rounds, on_done, pool,
                            tune_kwargs)


def _tune_robust(problem, verify_plants, verify_labels, refine, max_rounds, on_done, pool, tune_kwargs):
    r = tune(problem, pool=pool, **tune_kwargs)
    ver = verify(problem, r.controller, verify_plants, verify_labels, on_done, pool) if len(verify_plants) else None
    rounds, added, notes = 0, [], []
    by_label = dict(zip(verify_labels, verify_plants))
    while refine and ver is not None and not ver.ok:
        if rounds >= max_rounds:
            notes.append(f"refine stopped after {rounds} round(s) (the limit) with {ver.violations} violation(s) "
                         "on the verification sample")
            break
        label = ver.violators[0][0]
        problem = dataclasses.replace(problem, plant_set=problem.plant_set.with_member(by_label[label], label))
        kw = dict(tune_kwargs, warm_start=r.controller)
        r = tune(problem, pool=pool, **kw)
        rounds += 1
        added.append(label)
        ver = verify(problem, r.controller, verify_plants, verify_labels, on_done, pool)
    if added:
        notes.append(f"refine: {rounds} round(s), added {', '.join(added)}; the verification sample then holds "
                     "those members (it is no longer wholly independent of the set)")
    return RobustResult(r, problem, ver, rounds, tuple(added), tuple(notes))
