"""Read ``studies/*.toml`` (schema ``autotune.study/1``): a problem, its perturbed plants, the strategies compared.

Every error names its key path (``perturbation.relative.J: ...``, ``strategy[2].tune.family: ...``), as problem
files do. The plant's perturbed parameters are ``[plant.dc_motor]``'s J, b, K, R, L, or for a plant given by
``num``/``den`` terms ``"num[i].coef"``, ``"den[i].order"`` ..., and ``delay_s`` for any plant. Half-widths are
relative: ``J = 0.2`` samples J in [0.8 J0, 1.2 J0]. Case 0 is the unperturbed plant when ``include_nominal``;
sampled cases are numbered from 1.

Strategies (``[[strategy]]`` tables: a ``name`` and one kind, an inline table; see :mod:`autotune.batch.case`):
``tune = { family, solver?, seed?, starts?, polish?, warm_start? }`` tunes on each case;
``nominal = { family, ... }`` tunes once on the nominal plant and certifies that design on each case;
``robust = { family, aggregate = "worst" | "mean" | "nominal", solver?, seed?, starts?, polish? }`` tunes once
on all the study's cases as one plant set (:meth:`Study.robust_problem`; at most
:data:`autotune.problem.MAX_MEMBERS` cases; ``"nominal"`` needs case 0) and certifies that design on each case;
``relay = { rule? }`` runs the problem's ``[relay]`` experiment; ``fixed = { kp, ki, lam? }``.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from autotune.batch.case import WARM_STARTS
from autotune.errors import ProblemFileError
from autotune.io.plant_set_file import half_widths, nominal_value
from autotune.io.problem_file import _fail, _integer, _number, _table, _unknown, load_problem_dict, read_toml
from autotune.models import perturbation
from autotune.problem import AGGREGATES, FAMILIES, MAX_MEMBERS, PlantSet, Problem

SCHEMA = "autotune.study/1"
SAMPLINGS = ("latin_hypercube", "monte_carlo", "grid", "corners", "list")
STRATEGY_KINDS = ("tune", "relay", "fixed", "nominal", "robust")
RELAY_RULES = ("ziegler_nichols", "tyreus_luyben", "amigo_frequency")
#: at most this many cases in one study (checked before sampling or building anything)
MAX_CASES = 100_000
MAX_STRATEGIES = 64
_TUNE_KEYS = {"family", "solver", "seed", "starts", "polish"}  # kind tune: warm_start too; robust: aggregate


class StudyFileError(ProblemFileError):
    """A study file is invalid; the message names the file and the key path."""


def canonical_json(obj) -> str:
    """Canonical text of plain data (sorted keys, floats by repr): equal content, equal text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)


def without_words(data: dict) -> dict:
    """A problem or study table without its free text (``name``, ``description``, the plant's ``description``):
    what its hashes and job keys are taken of, so correcting a description neither orphans a run directory nor
    re-runs its jobs."""
    out = {k: v for k, v in data.items() if k not in ("name", "description")}
    if isinstance(out.get("plant"), dict):
        out["plant"] = {k: v for k, v in out["plant"].items() if k != "description"}
    return out


def content_hash(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(canonical_json(p).encode())
        h.update(b"\x00")
    return h.hexdigest()


@dataclass(frozen=True)
class Strategy:
    name: str
    kind: str  # "tune" | "relay" | "fixed" | "nominal" | "robust"
    spec: Mapping  # the inline table as given (tune/nominal/robust: family, solver?, ...; relay: rule; fixed: kp, ki, lam?)

    def content(self) -> dict:
        return {"name": self.name, "kind": self.kind, "spec": dict(self.spec)}


@dataclass(frozen=True)
class Case:
    case_id: int  # 0 = nominal (only when include_nominal); sampled cases from 1
    multipliers: Mapping[str, float]  # parameter -> factor (1.0 = nominal)
    values: Mapping[str, float]  # parameter -> actual value in its units (column param_<name>)


@dataclass(frozen=True)
class Study:
    name: str
    path: Path
    problem_path: Path
    problem: Problem  # nominal
    params: tuple[str, ...]
    cases: tuple[Case, ...]
    strategies: tuple[Strategy, ...]
    content_hash: str  # study + problem content
    problem_hash: str
    sampling: str = "list"
    seed: int | None = None
    problem_data: Mapping = field(default_factory=dict, repr=False, compare=False)

    def describe(self) -> dict:
        """What a run directory's meta.json records of the study (:class:`autotune.batch.store.Store`)."""
        return {"problem_path": str(self.problem_path), "problem_hash": self.problem_hash, "sampling": self.sampling,
                "seeds": {"perturbation": self.seed, **{s.name: s.spec.get("seed", 0) for s in self.strategies
                                                        if s.kind in ("tune", "nominal", "robust")}},
                "n_cases": len(self.cases), "params": list(self.params),
                "strategies": [s.content() for s in self.strategies]}

    def plant_data_for(self, case: Case) -> dict:
        """The ``[plant]`` table of the case (the problem file's, with the perturbed values)."""
        data = copy.deepcopy(dict(self.problem_data["plant"]))
        for name, value in case.values.items():
            perturbation.set_param(data, name, value)
        return data

    def problem_data_for(self, case: Case) -> dict:
        data = copy.deepcopy(dict(self.problem_data))
        data["plant"] = self.plant_data_for(case)
        return data

    def problem_for(self, case: Case) -> Problem:
        """The perturbed Problem (nominal objective, constraints, design space, relay; this case's plant)."""
        if all(m == 1.0 for m in case.multipliers.values()):
            return self.problem
        try:
            return load_problem_dict(self.problem_data_for(case), str(self.problem_path))
        except ProblemFileError as exc:
            where = ", ".join(f"{k} x {m:.6g} = {case.values[k]:.6g}" for k, m in case.multipliers.items())
            raise StudyFileError(f"{self.path}: perturbation: case {case.case_id} ({where}) gives an invalid "
                                 f"plant: {exc}") from None

    def robust_problem(self, aggregate: str = "worst") -> Problem:
        """The nominal problem over the plant set of every case (in case-id order, labelled ``case <id>``; case 0,
        when the study has it, is the set's nominal member): what a ``robust`` strategy tunes on."""
        cases = sorted(self.cases, key=lambda c: c.case_id)
        plants = tuple(self.problem_for(c).plant for c in cases)
        ids = [c.case_id for c in cases]
        ps = PlantSet(plants, tuple(f"case {i}" for i in ids), aggregate, ids.index(0) if 0 in ids else None)
        return dataclasses.replace(self.problem, plant_set=ps)


def _sample(kind: str, pert: dict, half: dict[str, float], seed: int) -> np.ndarray:
    """Multipliers, one row per sampled case (parameters in file order): the study's counts checked, then
    :func:`autotune.models.perturbation.sample` (the sampler of plant sets too)."""
    d = len(half)
    n, levels = 0, 2
    if kind in ("latin_hypercube", "monte_carlo"):
        if "cases" not in pert:
            _fail("perturbation.cases", f"missing (sampling {kind!r} needs the number of cases)")
        n = _integer(pert["cases"], "perturbation.cases")
        if not 1 <= n <= MAX_CASES:
            _fail("perturbation.cases", f"must lie in [1, {MAX_CASES}], got {n}")
    elif "cases" in pert:
        _fail("perturbation.cases", f"not used with sampling {kind!r} (its cases follow from the parameters)")
    elif kind == "grid":
        if "levels" not in pert:
            _fail("perturbation.levels", "missing (sampling 'grid' needs levels per parameter, >= 2)")
        levels = _integer(pert["levels"], "perturbation.levels")
        if levels < 2:
            _fail("perturbation.levels", f"must be >= 2, got {levels}")
        if levels ** d > MAX_CASES:
            _fail("perturbation.levels", f"{levels} levels over {d} parameters make {levels ** d} cases; the limit "
                                         f"is {MAX_CASES}")
    elif 2 ** d > MAX_CASES:  # corners
        _fail("perturbation.relative", f"{d} parameters have {2 ** d} corners; the limit is {MAX_CASES}")
    return perturbation.sample(kind, list(half.values()), n, seed, levels)


def _list_cases(raw, key: str) -> tuple[list[str], np.ndarray]:
    if not isinstance(raw, list) or not raw:
        _fail(key, "missing or empty: sampling 'list' takes [[perturbation.cases]] tables of multipliers")
    if len(raw) > MAX_CASES:
        _fail(key, f"{len(raw)} cases; the limit is {MAX_CASES}")
    names: list[str] = []
    rows = []
    for i, t in enumerate(raw):
        t = _table(t, f"{key}[{i}]")
        row = {}
        for name, m in t.items():
            v = _number(m, f"{key}[{i}].{name}")
            if v <= 0:
                _fail(f"{key}[{i}].{name}", f"a multiplier must be > 0, got {v:g}")
            row[name] = v
            if name not in names:
                names.append(name)
        rows.append(row)
    return names, np.array([[r.get(n, 1.0) for n in names] for r in rows], dtype=float).reshape(len(rows), -1)


def _strategy(raw, i: int, problem: Problem) -> Strategy:
    key = f"strategy[{i}]"
    t = _table(raw, key)
    _unknown(t, {"name", *STRATEGY_KINDS}, key)
    name = t.get("name")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.\-]+", name or ""):
        _fail(f"{key}.name", f"expected a name of letters, digits, '_', '-', '.', got {name!r}")
    kinds = [k for k in STRATEGY_KINDS if k in t]
    if len(kinds) != 1:
        _fail(key, f"give exactly one of {', '.join(STRATEGY_KINDS)}" + (f" (found {', '.join(kinds)})" if kinds else ""))
    kind = kinds[0]
    spec = dict(_table(t[kind], f"{key}.{kind}"))
    p = f"{key}.{kind}"
    if kind in ("tune", "nominal", "robust"):
        _unknown(spec, _TUNE_KEYS | {"tune": {"warm_start"}, "robust": {"aggregate"}}.get(kind, set()), p)
        if kind == "robust" and spec.setdefault("aggregate", "worst") not in AGGREGATES:
            _fail(f"{p}.aggregate", f"must be one of {', '.join(AGGREGATES)} (how the cases' objectives make the "
                                    f"one tuned), got {spec['aggregate']!r}")
        if "warm_start" in spec and spec["warm_start"] not in WARM_STARTS:
            _fail(f"{p}.warm_start", f"must be one of {', '.join(map(repr, WARM_STARTS))} (\"nominal\": each case's "
                                     f"tune starts from the strategy's optimum on the nominal plant), "
                                     f"got {spec['warm_start']!r}")
        family = spec.setdefault("family", problem.design.family)
        if family not in FAMILIES:
            _fail(f"{p}.family", f"must be one of {', '.join(FAMILIES)}, got {family!r}")
        if problem.objective is None:
            _fail(key, f"kind {kind!r} tunes, but the problem has no [objective]")
        if "solver" in spec:
            from autotune.solvers import names as solver_names

            if spec["solver"] not in solver_names():
                _fail(f"{p}.solver", f"unknown solver {spec['solver']!r}; known: {', '.join(solver_names())}")
        if "polish" in spec and not isinstance(spec["polish"], str):
            _fail(f"{p}.polish", f"expected a local solver name, got {spec['polish']!r}")
        for k in ("seed", "starts"):
            if k in spec:
                _integer(spec[k], f"{p}.{k}")
        if spec.get("starts", 1) < 1:
            _fail(f"{p}.starts", f"must be >= 1, got {spec['starts']}")
    elif kind == "relay":
        _unknown(spec, {"rule"}, p)
        spec.setdefault("rule", "ziegler_nichols")
        if spec.get("rule") not in RELAY_RULES:
            _fail(f"{p}.rule", f"must be one of {', '.join(RELAY_RULES)}, got {spec.get('rule')!r}")
        if not problem.relay:
            _fail(key, "kind 'relay' runs the problem's [relay] experiment, but the problem has no [relay]")
    else:
        _unknown(spec, {"kp", "ki", "lam"}, p)
        for k in ("kp", "ki"):
            if k not in spec:
                _fail(f"{p}.{k}", "missing")
            spec[k] = _number(spec[k], f"{p}.{k}")
        if "lam" in spec:
            spec["lam"] = _number(spec["lam"], f"{p}.lam")
            if not 0.0 < spec["lam"] < 2.0:
                _fail(f"{p}.lam", f"orders must lie in (0, 2), got {spec['lam']:g}")
    strategy = Strategy(name, kind, spec)
    from autotune.batch.case import check_strategy  # the job's own check, as a backstop

    try:
        check_strategy(strategy)
    except ProblemFileError as exc:
        _fail(key, str(exc))
    return strategy


def load_study_dict(data: dict, path: Path) -> Study:
    """Validate a parsed study (``path``: where it lives, for the relative problem path)."""
    _unknown(data, {"schema", "name", "description", "problem", "perturbation", "strategy"}, "")
    if data.get("schema") != SCHEMA:
        _fail("schema", f"expected {SCHEMA!r}, got {data.get('schema')!r}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        _fail("name", "expected a non-empty string")
    if not isinstance(data.get("problem"), str) or not data["problem"]:
        _fail("problem", "missing: the problem file (path relative to the study file)")
    problem_path = (path.parent / data["problem"]).resolve()
    try:
        pdata = read_toml(problem_path, "problem file", ProblemFileError)
        problem = load_problem_dict(pdata, str(problem_path))
    except ProblemFileError as exc:
        msg = str(exc)
        _fail("problem", msg if msg.startswith(str(problem_path)) else f"{problem_path}: {msg}")
    plant = pdata["plant"]

    pert = _table(data.get("perturbation", {"sampling": "list", "cases": [{}]}), "perturbation")
    _unknown(pert, {"sampling", "cases", "seed", "include_nominal", "relative", "levels"}, "perturbation")
    kind = pert.get("sampling")
    if kind not in SAMPLINGS:
        _fail("perturbation.sampling", f"must be one of {', '.join(SAMPLINGS)}, got {kind!r}")
    seed = _integer(pert.get("seed", 0), "perturbation.seed")
    nominal = pert.get("include_nominal", True)
    if not isinstance(nominal, bool):
        _fail("perturbation.include_nominal", f"expected true or false, got {nominal!r}")
    if kind == "list":
        if "relative" in pert:
            _fail("perturbation.relative", "not used with sampling 'list' (its cases give multipliers)")
        if "levels" in pert:
            _fail("perturbation.levels", "only for sampling 'grid'")
        params, mult = _list_cases(pert.get("cases"), "perturbation.cases")
        keys = {n: f"perturbation.cases.{n}" for n in params}
    else:
        if "relative" not in pert:
            _fail("perturbation.relative", f"missing (sampling {kind!r} needs the relative half-widths)")
        if "levels" in pert and kind != "grid":
            _fail("perturbation.levels", "only for sampling 'grid'")
        half = half_widths(pert["relative"], "perturbation.relative")
        params = list(half)
        keys = {n: f"perturbation.relative.{n}" for n in params}
        for n in params:
            nominal_value(plant, n, keys[n])
        mult = _sample(kind, pert, half, seed)
    nominal_values = {n: nominal_value(plant, n, keys[n]) for n in params}
    if "plant" in pdata and "expr" in plant and any(n != "delay_s" for n in params):
        _fail(keys[next(n for n in params if n != "delay_s")], "an expr plant cannot be perturbed term by term; "
                                                                 "give it as num/den terms")
    cases = [Case(0, {}, {})] if nominal else []
    for j, row in enumerate(mult):
        m = {n: float(v) for n, v in zip(params, row)}
        cases.append(Case(j + 1, m, {n: m[n] * nominal_values[n] for n in params}))
    if not cases:
        _fail("perturbation", "no cases")
    # nominal values of the columns param_<name> for case 0
    if nominal:
        cases[0] = Case(0, {n: 1.0 for n in params}, dict(nominal_values))

    raw = data.get("strategy")
    if not isinstance(raw, list) or not raw:
        _fail("strategy", "missing: at least one [[strategy]] table")
    if len(raw) > MAX_STRATEGIES:
        _fail("strategy", f"{len(raw)} strategies; the limit is {MAX_STRATEGIES}")
    strategies = [_strategy(s, i, problem) for i, s in enumerate(raw)]
    for i, s in enumerate(strategies):
        if s.kind != "robust":
            continue
        if len(cases) > MAX_MEMBERS:
            _fail(f"strategy[{i}].robust", f"tunes over all {len(cases)} cases as one plant set; a plant set has at "
                                           f"most {MAX_MEMBERS} members")
        if s.spec["aggregate"] == "nominal" and not nominal:
            _fail(f"strategy[{i}].robust.aggregate", "'nominal' needs the nominal plant among the cases "
                                                      "(perturbation.include_nominal = true)")
    seen = set()
    for i, s in enumerate(strategies):
        if s.name in seen:
            _fail(f"strategy[{i}].name", f"{s.name!r} is used twice (names are the table's strategy column)")
        seen.add(s.name)

    study_content = {k: v for k, v in data.items() if k not in ("problem", "description")}
    problem_hash = content_hash(without_words(pdata))
    study = Study(name, path, problem_path, problem, tuple(params), tuple(cases), tuple(strategies),
                  content_hash(study_content, without_words(pdata)), problem_hash, kind, seed if kind in ("latin_hypercube",
                                                                                         "monte_carlo") else None,
                  pdata)
    # every perturbed plant is valid (an order that crosses another, a proper plant made improper ...)
    for c in study.cases:
        study.problem_for(c)
    return study


def load_study(path) -> Study:
    """Read a study file; errors (StudyFileError, a ProblemFileError) name the file and the key path."""
    p = Path(path).resolve()
    data = read_toml(p, "study file", StudyFileError)
    try:
        return load_study_dict(data, p)
    except StudyFileError:
        raise
    except ProblemFileError as exc:
        raise StudyFileError(f"{p}: {exc}") from None

