"""Imports point one way: solvers < models < analysis < problem < tune < io < plots < batch < compare < cli.

``solvers`` sees only plain forms (arrays and callables), so it may import nothing above
``errors``.

A module may import from its own layer or lower ones. ``autotune.errors`` may be
imported by anyone and imports nothing from autotune; ``autotune/__init__.py`` (the
top) may import anything. Imports inside functions count. matplotlib is imported only
in ``autotune/plots.py``; no module exceeds 600 lines.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "autotune"
LAYERS = ("errors", "solvers", "models", "analysis", "problem", "tune", "io", "plots", "batch", "compare", "cli", "top")
RANK = {name: i for i, name in enumerate(LAYERS)}
MAX_LINES = 600


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def is_package(name: str) -> bool:
    return (PKG.parent / Path(*name.split("."))).is_dir()


def layer_of(name: str) -> str:
    """The layer of an autotune module, from its dotted name (i.e. its path)."""
    parts = name.split(".")
    assert parts[0] == "autotune", name
    if len(parts) == 1:
        return "top"
    head = parts[1]
    if head in ("models", "analysis", "io", "solvers", "batch", "compare", "cli"):
        return head
    if len(parts) == 2 and head in ("problem", "plots", "cli", "errors", "tune"):
        return head
    if len(parts) == 2 and head in ("evaluation", "search_gradient", "robust", "member_pool"):  # design vs problem
        return "problem"
    if len(parts) == 2 and head == "workers":  # how worker processes start: imports nothing from autotune
        return "errors"
    if len(parts) == 2 and head in ("tune_starts", "robust_tune", "plain_form", "epigraph"):  # starts; sets; the solver's view
        return "tune"
    raise AssertionError(f"{name}: no layer for this module; add it to the layering rule")


def _resolve_relative(importer: str, importer_is_pkg: bool, level: int, module: str | None) -> str:
    base = importer.split(".") if importer_is_pkg else importer.split(".")[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def imported_modules(source: str, importer: str, importer_is_pkg: bool = False) -> list[tuple[int, str]]:
    """Every module imported anywhere in ``source`` (functions included), as (line, dotted name).

    ``from pkg import name`` counts as importing ``pkg.name`` when that is a module of
    autotune, else ``pkg``. ``importlib.import_module("x")`` and ``__import__("x")`` with
    a literal name count too.
    """
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                mod = _resolve_relative(importer, importer_is_pkg, node.level, node.module)
            for a in node.names:
                sub = f"{mod}.{a.name}"
                if sub.startswith("autotune.") and (is_package(sub) or (PKG.parent / (sub.replace(".", "/") + ".py")).is_file()):
                    out.append((node.lineno, sub))
                else:
                    out.append((node.lineno, mod))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            if name in ("import_module", "__import__"):
                out.append((node.lineno, node.args[0].value))
    return out


def violations(source: str, importer: str, importer_is_pkg: bool = False) -> list[str]:
    """Layering and matplotlib rule violations of one module."""
    src_layer = layer_of(importer)
    bad = []
    for line, mod in imported_modules(source, importer, importer_is_pkg):
        top = mod.split(".")[0]
        if top == "matplotlib" and importer != "autotune.plots":
            bad.append(f"{importer}:{line} imports {mod} (matplotlib is for autotune.plots only)")
        if top != "autotune":
            continue
        dst_layer = layer_of(mod)
        if src_layer == "top":
            continue
        if src_layer == "errors":
            bad.append(f"{importer}:{line} imports {mod} (autotune.errors imports nothing from autotune)")
        elif RANK[dst_layer] > RANK[src_layer]:
            bad.append(f"{importer}:{line} ({src_layer}) imports {mod} ({dst_layer}), a higher layer")
    return bad


def modules():
    files = sorted(PKG.rglob("*.py"))
    assert files, PKG
    return files


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(PKG.parent)))
def test_imports_point_down(path):
    name = module_name(path)
    assert violations(path.read_text(encoding="utf-8"), name, path.name == "__init__.py") == []


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(PKG.parent)))
def test_module_size(path):
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{path} has {n} lines (max {MAX_LINES})"


def test_every_module_has_a_layer():
    names = {module_name(p) for p in modules()}
    layers = {layer_of(n) for n in names}
    assert {"errors", "models", "analysis", "problem", "io", "plots", "cli"} <= layers
    assert "autotune.errors" in names and "autotune.cli" in names and "autotune.plots" in names


def test_the_scanner_sees_real_imports():
    # guard against a vacuous walk: known imports, including ones inside functions, are found
    def found(rel):
        p = PKG / rel
        return {m for _, m in imported_modules(p.read_text(encoding="utf-8"), module_name(p), p.name == "__init__.py")}

    cli = (set().union(*(found(f"cli/{p.name}") for p in (PKG / "cli").glob("*.py"))) if (PKG / "cli").is_dir()
           else found("cli.py"))
    assert {"autotune.errors", "autotune.io.problem_file", "autotune.plots", "autotune.analysis.loop_analysis"} <= cli
    assert "matplotlib" in found("plots.py") and "matplotlib.pyplot" in found("plots.py")
    assert "autotune.problem" in found("io/problem_file.py")
    assert not {m for m in found("errors.py") if m.startswith("autotune")}


@pytest.mark.parametrize(
    "importer,source,expect",
    [
        ("autotune.models.fractional_tf", "def f():\n    from autotune.analysis import margins\n", "higher layer"),
        ("autotune.models.parse", "import autotune.problem\n", "higher layer"),
        ("autotune.analysis.sbl", "from autotune.io.jsonout import dumps\n", "higher layer"),
        ("autotune.analysis.sbl", "from ..io import jsonout\n", "higher layer"),
        ("autotune.problem", "from autotune import cli\n", "higher layer"),
        ("autotune.io.jsonout", "from autotune.plots import plot_bode\n", "higher layer"),
        ("autotune.plots", "import autotune.cli\n", "higher layer"),
        ("autotune.analysis.margins", "import importlib\nimportlib.import_module('autotune.plots')\n", "higher layer"),
        ("autotune.errors", "from autotune.models import FOPID\n", "imports nothing"),
        ("autotune.analysis.sbl", "def f():\n    import matplotlib.pyplot as plt\n", "matplotlib"),
        ("autotune.cli", "from matplotlib import pyplot\n", "matplotlib"),
    ],
)
def test_checker_catches_violations(importer, source, expect):
    bad = violations(source, importer)
    assert len(bad) == 1 and expect in bad[0], bad


@pytest.mark.parametrize(
    "importer,source",
    [
        ("autotune.cli", "from autotune.plots import plot_bode\nfrom autotune.models import fopi\n"),
        ("autotune.io.problem_file", "from autotune.problem import Problem\nfrom autotune.errors import ModelError\n"),
        ("autotune.analysis.sbl", "from .margins import margins\nfrom autotune.models.controllers import loop\n"),
        ("autotune.models.parse", "from autotune.models.fractional_tf import FractionalTF\nimport numpy\n"),
        ("autotune.plots", "import matplotlib\nimport matplotlib.pyplot as plt\n"),
        ("autotune", "from autotune.cli import main\n"),
    ],
)
def test_checker_allows_downward_imports(importer, source):
    assert violations(source, importer, importer_is_pkg=importer == "autotune") == []
