"""Benchmark suites (``problems/suites/*.toml``, schema ``autotune.suite/1``): plants x specifications x families.

A suite file gives a box of controller parameters (``[controller]``, a problem file's table without ``family``),
the controller ``families`` tuned in it, ``[[specification]]`` tables (an ``id``, a ``title``, an ``objective``
and ``constraints`` as in a problem file) and ``[[plant]]`` tables (an ``id``, a ``group`` and any keys of a
problem file's ``[plant]`` table: ``expr``, ``num``/``den``, ``dc_motor``, ``delay_s``). Every (plant,
specification, family) is one problem (:meth:`Suite.problem`). :func:`load_suite` builds the problem of every
(plant, specification) for the first family, and of the first plant for every family, so a bad plant or box is
reported at load time, naming the file, the key path and the plant. Every error is a :class:`SuiteFileError`.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

from autotune.errors import ModelError, ProblemFileError
from autotune.io.problem_file import SCHEMA as PROBLEM_SCHEMA
from autotune.io.problem_file import load_problem_dict, read_toml
from autotune.problem import DERIVATIVE_FAMILIES, FAMILIES, PARAMETERS, Problem

SCHEMA = "autotune.suite/1"
_TOP_KEYS = {"schema", "name", "title", "source", "notes", "families", "controller", "specification", "plant"}
_SPEC_KEYS = {"id", "title", "objective", "constraints"}
_PLANT_KEYS = {"num", "den", "delay_s", "expr", "dc_motor", "description"}  # a problem file's [plant] table
_BOX_KEYS = {"kp", "ki", "lam", "kd", "mu", "filter_n", "tf_s"}
_ID = re.compile(r"^[A-Za-z0-9_.=+-]+$")
MAX_ID_LENGTH = 200


class SuiteFileError(ProblemFileError):
    """A suite file is invalid (or a suite is asked for what it does not hold); the message names the file and
    the key path."""


@dataclass(frozen=True)
class SuitePlant:
    """A plant of a suite: its ``table`` is a problem file's ``[plant]`` table (without ``id`` and ``group``)."""

    id: str
    group: str
    table: dict


@dataclass(frozen=True)
class Specification:
    """What is asked of every plant: an objective table (``metric`` or ``terms``) and constraint tables."""

    id: str
    title: str
    objective: dict
    constraints: tuple[dict, ...]


@dataclass(frozen=True)
class Suite:
    """A loaded suite. ``content_hash``: sha256 of the canonical JSON of what defines its jobs (name, families,
    box, specifications, plants; not comments, layout, title, source, notes or specification titles, so correcting
    a citation keeps a run directory); a :meth:`select`-ed suite keeps the hash of the suite it was selected from."""

    name: str
    title: str
    source: str
    notes: tuple[str, ...]
    families: tuple[str, ...]
    controller: dict
    specifications: tuple[Specification, ...]
    plants: tuple[SuitePlant, ...]
    path: Path | None
    content_hash: str

    @property
    def where(self) -> str:
        """How errors name the suite: its file name, else its name."""
        return self.path.name if self.path is not None else self.name

    def plant(self, plant_id: str) -> SuitePlant:
        for p in self.plants:
            if p.id == plant_id:
                return p
        raise SuiteFileError(f"{self.where}: no plant {plant_id!r} (plants: {_listing([p.id for p in self.plants])})")

    def specification(self, spec_id: str) -> Specification:
        for s in self.specifications:
            if s.id == spec_id:
                return s
        raise SuiteFileError(f"{self.where}: no specification {spec_id!r} "
                             f"(specifications: {_listing([s.id for s in self.specifications])})")

    def problem_dict(self, plant_id: str, spec_id: str, family: str) -> dict:
        """The problem file content (schema ``autotune.problem/1``) of one (plant, specification, family)."""
        plant, spec = self.plant(plant_id), self.specification(spec_id)
        if family not in FAMILIES:
            raise SuiteFileError(f"{self.where}: family must be one of {', '.join(FAMILIES)}, got {family!r}")
        return _problem_dict(self, plant, spec, family)

    def problem(self, plant_id: str, spec_id: str, family: str) -> Problem:
        """The problem of one (plant, specification, family), named ``suite/spec/plant``."""
        plant, spec = self.plant(plant_id), self.specification(spec_id)
        if family not in FAMILIES:
            raise SuiteFileError(f"{self.where}: family must be one of {', '.join(FAMILIES)}, got {family!r}")
        return _build(self, self.plants.index(plant), plant, self.specifications.index(spec), spec, family)

    def select(self, plants: str | None = None, specifications=None, families=None) -> "Suite":
        """The suite restricted to the plants whose id matches the glob ``plants`` (``"P1_*"``; several globs
        separated by commas), the specification ids and the families given (None: all); a filter that selects
        nothing, or names an id the suite does not hold, is a :class:`SuiteFileError`."""
        kept_plants = self.plants
        if plants is not None:
            globs = [g.strip() for g in str(plants).split(",") if g.strip()]
            kept_plants = tuple(p for p in self.plants if any(fnmatch.fnmatchcase(p.id, g) for g in globs))
            if not kept_plants:
                raise SuiteFileError(f"{self.where}: no plant id matches {plants!r} "
                                     f"(plants: {_listing([p.id for p in self.plants])})")
        kept_specs = self.specifications
        if specifications is not None:
            wanted = [specifications] if isinstance(specifications, str) else list(specifications)
            if not wanted:
                raise SuiteFileError(f"{self.where}: the specification filter is empty")
            kept_specs = tuple(self.specification(s) for s in dict.fromkeys(wanted))
        kept_families = self.families
        if families is not None:
            wanted = [families] if isinstance(families, str) else list(families)
            if not wanted:
                raise SuiteFileError(f"{self.where}: the family filter is empty")
            for f in wanted:
                if f not in self.families:
                    raise SuiteFileError(f"{self.where}: family {f!r} is not one of the suite's families "
                                         f"({', '.join(self.families)})")
            kept_families = tuple(dict.fromkeys(wanted))
        return dataclasses.replace(self, plants=kept_plants, specifications=kept_specs, families=kept_families)


def _listing(ids: list[str], most: int = 8) -> str:
    shown = ", ".join(ids[:most])
    return shown + (f", ... ({len(ids)} in all)" if len(ids) > most else "")


def _problem_dict(suite: Suite, plant: SuitePlant, spec: Specification, family: str) -> dict:
    params = set(PARAMETERS[family]) | ({"filter_n", "tf_s"} if family in DERIVATIVE_FAMILIES else set())
    controller = {"family": family, **{k: v for k, v in suite.controller.items() if k in params}}
    data = {"schema": PROBLEM_SCHEMA, "name": f"{suite.name}/{spec.id}/{plant.id}", "plant": dict(plant.table),
            "controller": controller, "objective": dict(spec.objective)}
    if spec.constraints:
        data["constraints"] = [dict(c) for c in spec.constraints]
    return data


def _build(suite: Suite, j: int, plant: SuitePlant, i: int, spec: Specification, family: str) -> Problem:
    """The problem, an error naming the suite's key path (plant[j], specification[i], controller) and the plant."""
    try:
        return load_problem_dict(_problem_dict(suite, plant, spec, family), f"{suite.name}/{spec.id}/{plant.id}")
    except (ProblemFileError, ModelError) as exc:
        msg = str(exc)
        head = msg.split(":", 1)[0]
        if head.startswith(("objective", "constraints")):
            where = f"specification[{i}].{msg}"
        elif head.startswith("controller"):
            where = f"{msg} (family {family!r})"
        else:
            if head.startswith("plant") and isinstance(exc, ProblemFileError):
                msg = f"plant[{j}]{msg[len('plant'):]}"
            where = f"plant {plant.id!r} under specification {spec.id!r}: {msg}"
        raise SuiteFileError(f"{suite.where}: {where}") from None


# ------------------------------------------------------------------------------------------------- reading
def _fail(path: str, msg: str):
    raise SuiteFileError(f"{path}: {msg}")


def _unknown(table: dict, allowed: set[str], path: str, hint: str = ""):
    extra = sorted(set(table) - allowed)
    if extra:
        where = f"{path}." if path else ""
        _fail(f"{where}{extra[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))}){hint}")


def _require(table: dict, keys, path: str, kind: str) -> None:
    """Every key of ``keys`` absent from ``table``, in one error (a first suite would otherwise meet them one run at
    a time), each with what it is for (``_WHAT[kind.key]``)."""
    absent = [k for k in keys if k not in table]
    if not absent:
        return
    where = ", ".join(f"{path}.{k}" if path else k for k in absent)
    what = [_WHAT[f"{kind}.{k}" if kind else k] for k in absent]
    _fail(where, "missing (" + ("; ".join(f"{k}: {w}" for k, w in zip(absent, what)) if len(absent) > 1 else what[0])
          + ")")


def _string(value, path: str, empty: bool = False) -> str:
    if not isinstance(value, str):
        _fail(path, f"expected a string, got {type(value).__name__}")
    if not empty and not value.strip():
        _fail(path, "expected a non-empty string")
    return value


def _ident(value, path: str) -> str:
    _string(value, path)
    if len(value) > MAX_ID_LENGTH or not _ID.match(value):
        _fail(path, f"bad id {value!r}: at most {MAX_ID_LENGTH} characters of A-Z a-z 0-9 _ . = + -")
    return value


def _tables(data: dict, key: str) -> list[dict]:
    value = data[key]   # present: _require checked
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        _fail(key, f"expected an array of tables [[{key}]]")
    if not value:
        _fail(key, f"empty: give at least one [[{key}]] table")
    return value


def _unique(ids: list[str], key: str) -> None:
    seen: dict[str, int] = {}
    for n, x in enumerate(ids):
        if x in seen:
            _fail(f"{key}[{n}].id", f"duplicate id {x!r} (also {key}[{seen[x]}])")
        seen[x] = n


def canonical_json(obj) -> str:
    """Canonical text of plain data (sorted keys, floats by repr): equal content, equal text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)


#: what each required key is for, in its "missing" error (a user writing a first suite meets them one by one)
_WHAT = {
    "name": "the suite's id, e.g. name = \"my-plants\": it names the run directory's study",
    "title": "one line the report opens with",
    "source": "where the plants come from, a paper or a toolbox: the report cites it",
    "families": f"a list of {', '.join(FAMILIES)}",
    "specification": "at least one [[specification]] table",
    "plant": "at least one [[plant]] table",
    "plant.id": "a unique id of the plant, e.g. id = \"P1_T=0.1\"",
    "plant.group": "the plant family the report breaks results down by, e.g. group = \"P1\"; the id again for a "
                   "plant of its own",
    "specification.id": "a unique id, e.g. id = \"ise-ms1.4\"",
    "specification.objective": "a table, e.g. objective = { metric = \"ise_setpoint\" }",
}


#: the top-level keys a suite must have
_REQUIRED = ("name", "title", "source", "families", "specification", "plant")


def suite_from_dict(data: dict, path: Path | None = None) -> Suite:
    """Validate a parsed suite document and build the :class:`Suite` (checking every plant's problems)."""
    if not isinstance(data, dict):
        _fail("suite", "expected a table")
    _unknown(data, _TOP_KEYS, "")
    if data.get("schema") != SCHEMA:
        _fail("schema", f"expected {SCHEMA!r}, got {data.get('schema')!r}")
    _require(data, _REQUIRED, "", "")
    name = _ident(data["name"], "name")
    title, source = _string(data["title"], "title"), _string(data["source"], "source")
    notes = data.get("notes", [])
    if not isinstance(notes, list):
        _fail("notes", "expected an array of strings")
    notes = tuple(_string(x, f"notes[{n}]") for n, x in enumerate(notes))
    families = data["families"]
    if not isinstance(families, list) or not families:
        _fail("families", f"expected a non-empty list of {', '.join(FAMILIES)}")
    for n, f in enumerate(families):
        if f not in FAMILIES:
            _fail(f"families[{n}]", f"must be one of {', '.join(FAMILIES)}, got {f!r}")
        if f in families[:n]:
            _fail(f"families[{n}]", f"{f!r} is listed twice")
    controller = data.get("controller", {})
    if not isinstance(controller, dict):
        _fail("controller", f"expected a table, got {type(controller).__name__}")
    if "family" in controller:
        _fail("controller.family", "the suite's families name the families; the [controller] table is the box")
    _unknown(controller, _BOX_KEYS, "controller")

    specs = []
    for i, t in enumerate(_tables(data, "specification")):
        p = f"specification[{i}]"
        _unknown(t, _SPEC_KEYS, p)
        _require(t, ("id", "objective"), p, "specification")
        sid = _ident(t["id"], f"{p}.id")
        if not isinstance(t["objective"], dict):
            _fail(f"{p}.objective", f"expected a table, got {type(t['objective']).__name__}")
        if "aggregate" in t["objective"]:
            _fail(f"{p}.objective.aggregate", "a suite's plants are tuned one at a time (no plant set to aggregate)")
        cons = t.get("constraints", [])
        if not isinstance(cons, list) or not all(isinstance(c, dict) for c in cons):
            _fail(f"{p}.constraints", "expected an array of tables (e.g. [{ metric = \"ms\", op = \"<=\", bound = 1.4 }])")
        specs.append(Specification(sid, _string(t.get("title", ""), f"{p}.title", empty=True), dict(t["objective"]),
                                   tuple(dict(c) for c in cons)))
    _unique([s.id for s in specs], "specification")

    plants = []
    for j, t in enumerate(_tables(data, "plant")):
        p = f"plant[{j}]"
        _unknown(t, _PLANT_KEYS | {"id", "group"}, p)
        _require(t, ("id", "group"), p, "plant")
        plants.append(SuitePlant(_ident(t["id"], f"{p}.id"), _ident(t["group"], f"{p}.group"),
                                 {k: v for k, v in t.items() if k not in ("id", "group")}))
    _unique([q.id for q in plants], "plant")

    # what defines the jobs, not the words about them: a corrected title, source or note keeps the run directory
    content = {"schema": SCHEMA, "name": name, "families": list(families), "controller": controller,
               "specification": [{"id": s.id, "objective": s.objective, "constraints": list(s.constraints)}
                                 for s in specs],
               "plant": [{"id": q.id, "group": q.group, **q.table} for q in plants]}
    try:
        digest = hashlib.sha256(canonical_json(content).encode()).hexdigest()
    except (TypeError, ValueError) as exc:  # a TOML date or time where a number or string belongs
        _fail("suite", f"holds a value that is not plain data ({exc})")
    suite = Suite(name, title, source, notes, tuple(families), dict(controller), tuple(specs), tuple(plants),
                  Path(path) if path is not None else None, digest)
    _check(suite)
    return suite


def _check(suite: Suite) -> None:
    """Build (and discard) the problem of the first plant and specification for every family, then of every
    (plant, specification) for the first family."""
    p0, s0 = suite.plants[0], suite.specifications[0]
    for family in suite.families:
        _build(suite, 0, p0, 0, s0, family)
    for j, plant in enumerate(suite.plants):
        for i, spec in enumerate(suite.specifications):
            _build(suite, j, plant, i, spec, suite.families[0])


def load_suite(path) -> Suite:
    """Read and check a suite file; every error is a :class:`SuiteFileError` naming the file and the key path."""
    p = Path(path)
    data = read_toml(p, "suite file", SuiteFileError)
    try:
        return suite_from_dict(data, p)
    except SuiteFileError as exc:
        msg = str(exc)
        if msg.startswith(f"{p.name}: "):  # already named by the suite's own checks
            msg = msg[len(p.name) + 2:]
        raise SuiteFileError(f"{p}: {msg}") from None
