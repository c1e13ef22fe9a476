"""Fuzzing the readers: the plant-expression parser and the problem-file, study-file and suite-file loaders.

Only typed errors (``autotune.errors.AutotuneError``), no other exception, no hang: each example
runs under a 5 s wall-time limit and a 1 GB address-space limit (``tests.properties.limited``).
Inputs: random text over the grammar's alphabet and over all of unicode, and grammar-aware
near-valid inputs (valid expressions / problem, study and suite files, then mutated: characters deleted,
inserted, replaced, substrings duplicated; keys dropped, values retyped, numbers made hostile).
CI: 3000 inputs per test (random text: 300); long: 100,000 (random text of a study or suite: 10,000).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.batch import load_study
from autotune.compare.suite import load_suite
from autotune.errors import AutotuneError
from autotune.io.problem_file import load_problem
from autotune.models import FractionalTF
from tests.properties import limited, n_examples, tally

N_FUZZ = n_examples(3000, long=100_000, dev=100)
TIME_S, MEMORY_MB = 5.0, 1000

ALPHABET = "0123456789.eE+-*/^() sxp\t"


def _parse(text):
    with limited(TIME_S, MEMORY_MB):
        try:
            FractionalTF.parse(text)
        except AutotuneError:
            pass


# ----- grammar-aware expressions ---------------------------------------------------------------

numbers = st.one_of(
    st.integers(0, 1000).map(str),
    st.floats(0, 1e6, allow_nan=False).map(lambda x: f"{x:g}"),
    st.sampled_from(["0", "0.0", "1e-300", "1e308", "1e999", ".5", "5.", "0.000001", "2.2", "1.2e3"]),
)
powers = st.one_of(st.floats(0, 3, allow_nan=False).map(lambda x: f"{x:.3g}"), st.integers(0, 12).map(str),
                   st.sampled_from(["-1", "(2)", "0.9999999", "1e-9", "1000", "-0.5"]))


def _exprs():
    atom = st.one_of(numbers, st.just("s"), st.builds(lambda p: f"s^{p}", powers),
                     st.builds(lambda t: f"exp(-{t} s)", numbers))
    return st.recursive(
        atom,
        lambda inner: st.one_of(
            st.builds(lambda a, b, op: f"{a} {op} {b}", inner, inner, st.sampled_from(["+", "-", "*", "/", ""])),
            st.builds(lambda a: f"({a})", inner),
            st.builds(lambda a, p: f"({a})^{p}", inner, st.integers(0, 6)),
        ),
        max_leaves=12,
    )


@st.composite
def mutated(draw, base):
    text = draw(base)
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(["delete", "insert", "replace", "duplicate", "nest"]))
        i = draw(st.integers(0, len(text)))
        if op == "delete" and text:
            j = draw(st.integers(i, min(len(text), i + 3)))
            text = text[:i] + text[j:]
        elif op == "insert":
            text = text[:i] + draw(st.text(ALPHABET + "\x00é∞", min_size=1, max_size=3)) + text[i:]
        elif op == "replace" and i < len(text):
            text = text[:i] + draw(st.sampled_from(ALPHABET)) + text[i + 1:]
        elif op == "duplicate":
            text = text[:i] + text[i:] * draw(st.integers(2, 4))
        else:
            k = draw(st.integers(1, 60))
            text = "(" * k + text + ")" * k
    return text


@settings(max_examples=N_FUZZ)
@given(st.one_of(st.text(ALPHABET, max_size=60), st.text(max_size=40)))
def test_fuzz_parser_random_text(text):
    tally()
    _parse(text)


@settings(max_examples=N_FUZZ)
@given(mutated(_exprs()))
def test_fuzz_parser_near_valid_expressions(text):
    tally()
    _parse(text)


# ----- problem files ---------------------------------------------------------------------------

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {_toml_value(x)}' for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    """A minimal TOML writer: top-level keys, tables as inline tables, [[constraints]] arrays."""
    lines = []
    for k, v in doc.items():
        if k == "constraints" and isinstance(v, list) and all(isinstance(c, dict) for c in v):
            continue
        lines.append(f'"{k}" = {_toml_value(v)}')
    for c in doc.get("constraints", []) if isinstance(doc.get("constraints"), list) else []:
        if isinstance(c, dict):
            lines.append("[[constraints]]")
            lines += [f'"{k}" = {_toml_value(x)}' for k, x in c.items()]
    return "\n".join(lines) + "\n"


hostile_numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20),
                            st.sampled_from([0, -1, 1e-300, 1e300, 0.9999999999, 1 + 1e-12, 2, 1e9]))
any_value = st.one_of(hostile_numbers, st.text(max_size=10), st.booleans(), st.lists(hostile_numbers, max_size=3),
                      st.just({}), st.just([[1, 0]]), st.just([]))


def _mutate(draw, doc: dict) -> dict:
    """Structural mutations of a parsed document: drop keys, retype values, add unknown keys, at any depth
    (into arrays of tables too)."""
    for _ in range(draw(st.integers(0, 4))):
        node = parent = doc
        while draw(st.booleans()):
            if isinstance(node, dict) and node:
                key = draw(st.sampled_from(sorted(node)))
            elif isinstance(node, list) and node and isinstance(node[0], dict):
                key = draw(st.integers(0, len(node) - 1))
            else:
                break
            parent, node = node, node[key]
        target = node if isinstance(node, dict) else (parent if isinstance(parent, dict) else doc)
        if not isinstance(target, dict) or not target:
            continue
        key = draw(st.sampled_from(sorted(target)))
        op = draw(st.sampled_from(["drop", "retype", "unknown"]))
        if op == "drop":
            del target[key]
        elif op == "retype":
            target[key] = draw(any_value)
        else:
            target[draw(st.text("abcxyz_", min_size=1, max_size=6))] = draw(any_value)
    return doc


@st.composite
def problem_docs(draw):
    plant_form = draw(st.sampled_from(["terms", "expr", "dc_motor"]))
    if plant_form == "terms":
        plant = {"num": [[draw(st.floats(0.1, 5)), 0]],
                 "den": [[draw(st.floats(0.1, 5)), draw(st.sampled_from([2, 1.5, 1.2]))], [1, 1], [1, 0]]}
        if draw(st.booleans()):
            plant["delay_s"] = draw(st.floats(0, 2))
    elif plant_form == "expr":
        plant = {"expr": draw(st.sampled_from(["1/(s+1)", "1/(0.8 s^2.2 + 0.5 s^0.9 + 1)",
                                               "2 exp(-0.5 s)/((s+1)(0.1s+1))"]))}
    else:
        plant = {"dc_motor": {"J": 0.03, "b": 0.019, "K": 0.1331, "R": 6.0, "L": 4.5e-3}}
    doc = {"schema": "autotune.problem/1", "name": "fuzz", "plant": plant,
           "controller": {"family": draw(st.sampled_from(["fopi", "pi"])), "kp": [0, 100], "ki": [0, 100]},
           "objective": {"metric": "ise_setpoint"},
           "constraints": [{"metric": m, "op": ">=", "bound": b}
                           for m, b in draw(st.lists(st.tuples(st.sampled_from(["gm_db", "pm_deg"]), st.floats(0, 60)),
                                                     max_size=2))]}
    if draw(st.booleans()):
        doc["evaluation"] = {"horizon_s": draw(st.floats(1, 100))}
    if draw(st.booleans()):
        doc["relay"] = {"high": 1.0, "low": 0.0, "switch_on": 0.3, "switch_off": 0.7}
    return _mutate(draw, doc)


@st.composite
def texts(draw, docs):
    """A document of ``docs`` written as TOML, then, half the time, mutated as text."""
    text = to_toml(draw(docs))
    if draw(st.booleans()):
        text = draw(mutated(st.just(text)))
    return text


def _load_with(loader, tmp_path_factory, text: str, time_s: float = TIME_S):
    """``loader`` on ``text`` written to a file, under the time and memory limits: a typed error or nothing."""
    path = tmp_path_factory.getbasetemp() / f"fuzz_{loader.__name__}.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with limited(time_s, MEMORY_MB):
        try:
            loader(path)
        except AutotuneError:
            pass


def _load(tmp_path_factory, text: str):
    _load_with(load_problem, tmp_path_factory, text)


@settings(max_examples=N_FUZZ)
@given(st.one_of(st.text(max_size=200), st.text("[]=\"'.,# \nabcdefghijklmnoprstuvwxyz0123456789-+", max_size=200)))
def test_fuzz_problem_loader_random_text(tmp_path_factory, text):
    tally()
    _load(tmp_path_factory, text)


@settings(max_examples=N_FUZZ)
@given(texts(problem_docs()))
def test_fuzz_problem_loader_near_valid_files(tmp_path_factory, text):
    tally()
    _load(tmp_path_factory, text)


@settings(max_examples=n_examples(300, long=10_000, dev=20))
@given(st.binary(max_size=200))
def test_fuzz_problem_loader_raw_bytes(tmp_path_factory, data):
    """Not UTF-8, NUL bytes, BOMs: still a ProblemFileError naming the file, never a UnicodeDecodeError."""
    tally()
    path = tmp_path_factory.getbasetemp() / "fuzz_bytes.toml"
    path.write_bytes(data)
    with limited(TIME_S, MEMORY_MB):
        try:
            load_problem(path)
        except AutotuneError as exc:
            assert "fuzz_bytes.toml" in str(exc), str(exc)


# ------------------------------------------------------------------------------------------ study files
ROOT = Path(__file__).resolve().parents[2]
#: a valid study of up to MAX_CASES (100,000) cases checks every perturbed plant as it loads (~0.6 ms a case:
#: ~60 s at the limit), so the study fuzzers allow that; a hang is still caught
STUDY_TIME_S = 180.0


@st.composite
def study_docs(draw):
    sampling = draw(st.sampled_from(["latin_hypercube", "monte_carlo", "grid", "corners", "list"]))
    pert = {"sampling": sampling, "seed": draw(st.integers(0, 5)), "include_nominal": draw(st.booleans())}
    if sampling == "list":
        pert["cases"] = [{"J": draw(st.floats(0.5, 2)), "R": 1.1}, {"K": 0.9}]
    else:
        pert["relative"] = {"J": 0.2, "R": draw(st.floats(0, 0.5)), "L": 0.1}
        if sampling in ("latin_hypercube", "monte_carlo"):
            pert["cases"] = draw(st.integers(1, 6))
        if sampling == "grid":
            pert["levels"] = draw(st.integers(2, 3))
    strategies = [{"name": "pi", "tune": {"family": "pi"}}, {"name": "f", "fixed": {"kp": 2.0, "ki": 1.0}},
                  {"name": "relay", "relay": {"rule": "ziegler_nichols"}},
                  {"name": "rob", "robust": {"family": "fopi", "aggregate": "worst"}},
                  {"name": "nom", "nominal": {"family": "fopi"}}]
    doc = {"schema": "autotune.study/1", "name": "fuzz", "problem": str(ROOT / "problems" / "dc_motor_table1.toml"),
           "perturbation": pert,
           "strategy": draw(st.lists(st.sampled_from(strategies), min_size=1, max_size=3, unique_by=lambda d: d["name"]))}
    return _mutate(draw, copy.deepcopy(doc))


def _load_study(tmp_path_factory, text: str):
    _load_with(load_study, tmp_path_factory, text, STUDY_TIME_S)


@settings(max_examples=N_FUZZ)
@given(texts(study_docs()))
def test_fuzz_study_loader_near_valid_files(tmp_path_factory, text):
    tally()
    _load_study(tmp_path_factory, text)


@settings(max_examples=n_examples(300, long=10_000, dev=20))
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_fuzz_study_loader_random_text(tmp_path_factory, text):
    tally()
    _load_study(tmp_path_factory, text)


# ------------------------------------------------------------------------------------------ suite files
@st.composite
def suite_docs(draw):
    plants = [{"id": "lag", "group": "g", "expr": "1/(s + 1)^2", "delay_s": draw(st.floats(0, 1))},
              {"id": "fo", "group": "h", "expr": "1/(0.8 s^2.2 + 0.5 s^0.9 + 1)"},
              {"id": "motor", "group": "g", "dc_motor": {"J": 0.03, "b": 0.019, "K": 0.1331, "R": 6.0, "L": 4.5e-3}}]
    doc = {"schema": "autotune.suite/1", "name": "fuzz", "title": "t", "source": "s",
           "families": draw(st.sampled_from([["pi"], ["fopi"], ["pi", "fopi"]])),
           "controller": {"kp": [0, 100], "ki": [0, 100], "lam": [0.05, 1.95]},
           "specification": [{"id": "ise", "objective": {"metric": "ise_setpoint"},
                              "constraints": [{"metric": "ms", "op": "<=", "bound": draw(st.floats(1.1, 3))}]}],
           "plant": draw(st.lists(st.sampled_from(plants), min_size=1, max_size=3, unique_by=lambda d: d["id"]))}
    return _mutate(draw, copy.deepcopy(doc))


def _load_suite(tmp_path_factory, text: str):
    _load_with(load_suite, tmp_path_factory, text)


@settings(max_examples=N_FUZZ)
@given(texts(suite_docs()))
def test_fuzz_suite_loader_near_valid_files(tmp_path_factory, text):
    tally()
    _load_suite(tmp_path_factory, text)


@settings(max_examples=n_examples(300, long=10_000, dev=20))
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_fuzz_suite_loader_random_text(tmp_path_factory, text):
    tally()
    _load_suite(tmp_path_factory, text)
