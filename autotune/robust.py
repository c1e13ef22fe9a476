"""What a design achieves against a plant set: every member evaluated exactly, the objective aggregated.

Each member is the problem with that member's plant (:meth:`autotune.problem.Problem.member_problems`),
evaluated by :func:`autotune.evaluation.evaluate`. The set's objective is the members' aggregate
(``worst``: the largest, ``mean``: the average, ``nominal``: the base plant's); each constraint's value
``g`` is its worst over the members (its largest violation), so a constraint holds on the set exactly when
it holds on every member; the set is stable when every member is. A :class:`SetEvaluation` reads like an
:class:`~autotune.evaluation.Evaluation` (``objective``, ``g``, ``values``, ``stable``, ``feasible``,
``reasons``) and carries the members' own evaluations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

from autotune.evaluation import Evaluation, evaluate
from autotune.models.controllers import FOPID
from autotune.problem import Problem

#: reasons listed per infeasible set (the members' certificates have them all)
MAX_REASONS = 12


@dataclass(frozen=True)
class SetEvaluation:
    """One design against every member of a plant set."""

    controller: FOPID
    members: tuple[Evaluation, ...]
    labels: tuple[str, ...]
    aggregate: str
    objective: float
    #: per constraint, the largest value over the members (<= 0: met on every member)
    g: tuple[float, ...]
    #: per metric, the worst value over the members (the direction of its constraint or objective term)
    values: dict
    fidelity: str
    notes: tuple[str, ...] = field(default=())
    reasons: tuple[str, ...] = field(default=())
    margins: None = None  # per member: ``members[i].margins``

    @property
    def stable(self) -> bool:
        return all(m.stable for m in self.members)

    @property
    def rhp_poles(self) -> int:
        return max(m.rhp_poles for m in self.members)

    @property
    def max_violation(self) -> float:
        return max((math.inf if v != v else max(v, 0.0) for v in self.g), default=0.0)

    @property
    def feasible(self) -> bool:
        """Every member feasible by its own certificate, and the aggregate a finite number."""
        return math.isfinite(self.objective) and all(m.feasible for m in self.members)

    def members_dict(self) -> list[dict]:
        """Per member: label, objective, margins, stability, metrics, constraint values, violations."""
        return [{"label": lab, "objective": m.objective, "stable": m.stable, "rhp_poles": m.rhp_poles,
                 "feasible": m.feasible, "max_violation": m.max_violation,
                 "margins": None if m.margins is None else m.margins.as_dict(),
                 "metrics": dict(m.values), "g": list(m.g), "infeasible_reasons": list(m.reasons)}
                for lab, m in zip(self.labels, self.members)]


@lru_cache(maxsize=16)
def member_problems(problem: Problem) -> tuple[Problem, ...]:
    """The single-plant problem of each member (cached by the problem's content: it is frozen)."""
    return problem.member_problems()


def aggregate(kind: str, objectives, nominal: int | None) -> float:
    """The set's objective from the members' (NaN when a needed member's is NaN)."""
    objs = [float(v) for v in objectives]
    if kind == "nominal":
        return objs[nominal]
    if any(v != v for v in objs):
        return math.nan
    if kind == "worst":
        return max(objs)
    if math.inf in objs and -math.inf in objs:
        return math.nan
    return math.fsum(objs) / len(objs)


def _worse(direction: int, values) -> float:
    vals = list(values)
    if any(v != v for v in vals):
        return math.nan
    return max(vals) if direction > 0 else min(vals)


def _directions(problem: Problem) -> dict:
    """+1 where a larger value is worse (a <= limit, a minimised cost), -1 where smaller is (a >= limit)."""
    out = {m: (1 if w >= 0 else -1) for m, w in problem.objective_parts()}
    for k in problem.constraints:
        out[k.metric] = 1 if k.op == "<=" else -1
    return out


def combine(problem: Problem, c: FOPID, members, fidelity: str) -> SetEvaluation:
    """The set's evaluation from its members' (in the order of ``problem.plant_set.members``)."""
    ps = problem.plant_set
    members = tuple(members)
    obj = aggregate(ps.aggregate, (m.objective for m in members), ps.nominal)
    g = tuple(_worse(1, (m.g[i] for m in members)) for i in range(len(problem.constraints)))
    values = {}
    for name, direction in _directions(problem).items():
        if all(name in m.values for m in members):
            values[name] = _worse(direction, (m.values[name] for m in members))
    reasons = [f"member {lab}: {why}" for lab, m in zip(ps.labels, members) for why in m.reasons]
    if not math.isfinite(obj) and not reasons:
        reasons.append(f"the {ps.aggregate} objective over the set is {obj:g}")
    if len(reasons) > MAX_REASONS:
        bad = sum(not m.feasible for m in members)
        reasons = reasons[:MAX_REASONS] + [f"... {len(reasons) - MAX_REASONS} more reason(s); {bad} of "
                                           f"{len(members)} members are infeasible"]
    notes = tuple(f"member {lab}: {n}" for lab, m in zip(ps.labels, members) for n in m.notes[:2])
    return SetEvaluation(c, members, ps.labels, ps.aggregate, obj, g, values, fidelity, notes[:MAX_REASONS],
                         tuple(reasons))


def evaluate_set(problem: Problem, c: FOPID, fidelity: str = "certify", pool=None) -> SetEvaluation:
    """Every member of the problem's plant set evaluated at ``fidelity``, and their aggregate; through ``pool``
    (an :class:`autotune.member_pool.MemberPool`: in parallel, cached by content) when given."""
    if problem.plant_set is None:
        raise ValueError(f"problem {problem.name!r} has no plant set")
    if pool is None:
        members = (evaluate(p, c, fidelity) for p in member_problems(problem))
    else:
        members = (ev for ev, _ in pool.evaluate(member_problems(problem), c, fidelity))
    return combine(problem, c, members, fidelity)
