"""``autotune compare-solvers`` (issue 12): refused commands, one line each, and no run directory left behind.

Each command names the argument at fault and exits 2 before a job runs; none of them may create its ``--out``
directory (a refused command that left an empty run directory would make the next, valid, command resume
into it). Tested elsewhere with a small suite (tests/test_compare_runs.py); here on the committed FO suite. All
passed when added (the checks came with the command): the rows keep the contract in the table.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from tests.bad_input_cases import ROOT, Case, cli_case

SUITE = ROOT / "problems" / "suites" / "fractional.toml"


def refused(id: str, args: list, stderr: str, suite: Path = SUITE) -> Case:
    def run():
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run"
            cli_case(id, ["compare-solvers", suite, "--out", out, *args], exit=2, stderr=stderr).run()
            assert not out.exists(), f"{id}: the refused command created {out}"

    return Case(id, run)


CASES = [
    refused("compare-report-only-no-run", ["--report-only"], r"no stored comparison"),
    refused("compare-unknown-solver", ["--solvers", "nope:X"], r"unknown solver 'nope:X'"),
    refused("compare-no-plant-matches", ["--plants", "zz*"], r"zz"),
    refused("compare-unknown-family", ["--families", "pd"], r"pd"),
    refused("compare-unknown-specification", ["--specifications", "ise-ms9"], r"ise-ms9"),
    refused("compare-repeats-zero", ["--repeats", "0"], r"argument --repeats"),
    refused("compare-budget-too-small", ["--budget-evals", "3"], r"argument --budget-evals"),
    refused("compare-jobs-zero", ["--jobs", "0"], r"argument --jobs"),
    refused("compare-job-timeout-negative", ["--job-timeout", "-1"], r"argument --job-timeout"),
    refused("compare-missing-suite", [], r"nope\.toml", suite=SUITE.with_name("nope.toml")),
]
