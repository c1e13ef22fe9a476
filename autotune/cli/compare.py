"""``autotune compare-solvers SUITE.toml --out DIR``: every solver on every problem of a benchmark suite, certified,
as batch jobs (resumable), and the report (see :mod:`autotune.compare`)."""

from __future__ import annotations

from pathlib import Path


def _names(text: str) -> list[str]:
    import argparse

    items = [t.strip() for t in text.split(",")]
    if not all(items):
        raise argparse.ArgumentTypeError(f"expected a comma-separated list without empty items, got {text!r}")
    return items


def comparison_of(args):
    from autotune.compare.runs import Comparison
    from autotune.compare.suite import load_suite
    from autotune.solvers import list_solvers

    suite = load_suite(args.suite).select(plants=args.plants, specifications=args.specifications,
                                          families=args.families)
    solvers = args.solvers or [s["name"] for s in list_solvers() if s["installed"]]
    return Comparison(suite, tuple(solvers), args.repeats, args.budget_evals)


def cmd_compare_solvers(args) -> int:
    from autotune.compare.runs import run_comparison, stored_rows

    comparison = comparison_of(args)
    out = Path(args.out)
    if args.report_only:
        from autotune.compare.report import write_report

        rows = stored_rows(comparison, out)
        write_report(out, comparison, rows)
    else:
        rows = run_comparison(comparison, out, jobs=args.jobs, scheduler=args.scheduler,
                              job_timeout_s=args.job_timeout, quiet=args.quiet)
    n = len(comparison.runs())
    ok = sum(r.get("feasible") is True for r in rows)
    print(f"suite {comparison.suite.name}: {len(rows)} of {n} jobs stored, {ok} certified feasible; "
          f"wrote {out / 'report.md'}")
    return 0


def add_parsers(sub) -> None:
    from autotune.compare import DEFAULT_JOB_TIMEOUT_S, DEFAULT_REPEATS
    from autotune.io.cli_args import integer, positive

    c = sub.add_parser("compare-solvers", help="every solver on every problem of a benchmark suite, and the report")
    c.add_argument("suite", help="suite file (TOML, schema autotune.suite/1), e.g. problems/suites/amigo.toml")
    c.add_argument("--out", required=True, metavar="DIR", help="run directory (resumed when it holds this suite)")
    c.add_argument("--solvers", type=_names, default=None, metavar="A,B",
                   help="solvers by name (default: every installed one that `autotune solvers` lists)")
    c.add_argument("--families", type=_names, default=None, metavar="pi,fopi",
                   help="controller families (default: the suite's)")
    c.add_argument("--specifications", type=_names, default=None, metavar="ID,ID",
                   help="specification ids of the suite (default: all)")
    c.add_argument("--plants", default=None, metavar="GLOB", help="plant ids matching this pattern, e.g. 'P1_*'")
    c.add_argument("--repeats", type=integer(1, 100), default=DEFAULT_REPEATS,
                   help=f"seeds of each stochastic solver (default {DEFAULT_REPEATS}; deterministic ones run once)")
    c.add_argument("--budget-evals", dest="budget_evals", type=integer(10, 10**6), default=None, metavar="N",
                   help="evaluation budget of each solver run (default: the tuner's, 2000)")
    where = c.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=integer(1, 1024), default=1, help="worker processes (default 1)")
    where.add_argument("--scheduler", metavar="ADDR", default=None, help="an existing Dask scheduler, tcp://HOST:PORT")
    c.add_argument("--job-timeout", dest="job_timeout", type=positive, default=DEFAULT_JOB_TIMEOUT_S, metavar="S",
                   help=f"a job running longer is stored as 'timeout' (default {DEFAULT_JOB_TIMEOUT_S:g} s)")
    c.add_argument("--report-only", action="store_true", help="write the report from the stored jobs, run none")
    c.add_argument("--quiet", action="store_true", help="no progress output")
    c.set_defaults(func=cmd_compare_solvers)
