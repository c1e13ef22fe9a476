"""The bad-input table: valid edge inputs with their right answer, bad inputs with their error.

Each module here holds ``CASES``, a list of :class:`Case`; ``tests/test_bad_input.py``
runs every one in a forked child under a time and a memory limit, so a hang or a
runaway allocation fails that case (and only that case) instead of the machine.

A case is a zero-argument callable that raises ``AssertionError`` when the answer is
wrong. Build them with the helpers below:

- :func:`cli_case`: the ``autotune`` CLI in-process with its exit code, stdout and stderr
  checked (the CLI contract: exit 0 with the answer, warnings only as one-line notes; or
  exit 2 with one line naming the argument, key or file);
- :func:`raises_case`: a Python call that must raise a typed autotune error;
- :func:`value_case`: a Python call whose result a predicate must accept.
"""

from __future__ import annotations

import contextlib
import io
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

ROOT = Path(__file__).resolve().parents[2]
TABLE1 = str(ROOT / "problems" / "dc_motor_table1.toml")
EQ9 = str(ROOT / "problems" / "dc_motor_eq9.toml")


def problem_file(name: str, expr: str, family: str = "pi", kp=(0, 10), ki=(0, 10), lam=None) -> str:
    """The path of a minimal problem file in a fresh temporary directory: the plant ``expr``, the ``family``'s box
    (``lam`` bounds for a FO family), min ISE of the setpoint step."""
    p = Path(tempfile.mkdtemp(prefix=f"{name}-")) / f"{name}.toml"
    box = f"kp = [{kp[0]}, {kp[1]}]\nki = [{ki[0]}, {ki[1]}]\n" + (f"lam = [{lam[0]}, {lam[1]}]\n" if lam else "")
    p.write_text(f'schema = "autotune.problem/1"\nname = "{name}"\n[plant]\nexpr = "{expr}"\n[controller]\n'
                 f'family = "{family}"\n{box}[objective]\nmetric = "ise_setpoint"\n')
    return str(p)


@dataclass(frozen=True)
class Case:
    id: str
    run: Callable[[], None]
    timeout_s: float = 60.0
    memory_mb: int = 2000
    marks: tuple = field(default=())


@dataclass(frozen=True)
class CliResult:
    code: int
    stdout: str
    stderr: str


def run_cli(args: Sequence[str], cwd: Path | None = None) -> CliResult:
    """``autotune ARGS`` in this process; stdout/stderr captured, warnings as the CLI shows them."""
    import os
    import warnings

    from autotune.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    try:
        os.chdir(cwd or ROOT)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.resetwarnings()  # the CLI decides what reaches stderr, not pytest's filters
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:  # argparse
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    finally:
        os.chdir(old)
    return CliResult(int(code or 0), out.getvalue(), err.getvalue())


def cli_case(id: str, args: Sequence[str], *, exit: int, stdout: str | None = None, stderr: str | None = None,
             check: Callable[[CliResult], None] | None = None, **kw) -> Case:
    """The CLI exits with ``exit``; ``stdout``/``stderr`` are regexes searched in the output.

    exit 2 means exactly one stderr line starting ``autotune: error:`` (and ``stderr``, if
    given, must match it). exit 0 means no traceback and no raw Python warning on stderr
    (notes the CLI writes itself start with ``autotune: note:``), and ``stderr`` if given.
    """

    def run():
        r = run_cli(args)
        ctx = f"exit {r.code}\nstdout: {r.stdout[-2000:]}\nstderr: {r.stderr[-2000:]}"
        assert r.code == exit, ctx
        assert "Traceback" not in r.stderr, ctx
        if exit == 2:
            lines = r.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("autotune: error:"), ctx
        else:
            for line in r.stderr.strip().splitlines():
                assert line.startswith("autotune: note:") or line.startswith("autotune: warning:"), ctx
        if stdout is not None:
            assert re.search(stdout, r.stdout), f"stdout does not match {stdout!r}\n{ctx}"
        if stderr is not None:
            assert re.search(stderr, r.stderr), f"stderr does not match {stderr!r}\n{ctx}"
        if check is not None:
            check(r)

    return Case(id, run, **kw)


def raises_case(id: str, fn: Callable[[], object], error: type[BaseException], match: str, **kw) -> Case:
    """``fn()`` raises ``error`` (an autotune error class) with a message matching ``match``."""

    def run():
        try:
            got = fn()
        except error as exc:
            assert re.search(match, str(exc)), f"{type(exc).__name__}: {exc!s} does not match {match!r}"
            return
        raise AssertionError(f"expected {error.__name__} matching {match!r}, got the value {got!r}")

    return Case(id, run, **kw)


def value_case(id: str, fn: Callable[[], object], check: Callable[[object], object], **kw) -> Case:
    """``check(fn())`` is truthy (or raises AssertionError itself)."""

    def run():
        got = fn()
        ok = check(got)
        assert ok is None or ok, f"unexpected value: {got!r}"

    return Case(id, run, **kw)


def all_cases() -> list[Case]:
    import importlib
    import pkgutil

    cases: list[Case] = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        mod = importlib.import_module(f"{__name__}.{info.name}")
        cases.extend(getattr(mod, "CASES", []))
    ids = [c.id for c in cases]
    dup = {i for i in ids if ids.count(i) > 1}
    assert not dup, f"duplicate bad-input case ids: {sorted(dup)}"
    return cases
