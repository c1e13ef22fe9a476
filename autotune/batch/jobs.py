"""A study as jobs: content keys, the worker-side job functions, and :func:`run_study`.

Every (case, strategy) is one job whose key hashes what determines its row: the case's plant table (the
perturbed values), the problem's design space, objective, constraints, relay and evaluation settings, the
strategy (name, kind, spec), the case id and autotune's version; the jobs of a ``nominal`` strategy and of a
``tune`` strategy with ``warm_start = "nominal"`` also hash the key of the one nominal tune they depend on (its
own job, stored too, run first: the held design, or the warm start of every case). Those of a ``robust``
strategy hash the key of its one tune over the plant set of all cases (:func:`robust_key`: every case's plant
values; its own job, stored as kind ``robust``, run first with the nominal tunes).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from autotune.batch.case import held_design
from autotune.batch.progress import Progress
from autotune.batch.runner import Job, Outcome, make_backend
from autotune.batch.store import Store
from autotune.batch.study import Case, Strategy, Study, content_hash, load_study, without_words

try:  # the package's version is part of every job key (autotune/__init__ is the top layer: not imported)
    from importlib.metadata import version as _version

    __version__ = _version("autotune")
except Exception:  # noqa: BLE001 - not installed: the source tree's version line
    __version__ = "unknown"
_PROBLEM_KEYS = ("controller", "objective", "constraints", "relay", "evaluation")


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C during a batch run; the message says what is stored and how to resume."""


def interrupted(store: Store, stored: int, total: int, what: str, source: str) -> BatchInterrupted:
    """End the run in ``store`` as interrupted, close it, print the note saying what is stored and how to resume
    (``what``: "batch", "comparison"; ``source``: "study", "suite"), and return the exception to raise."""
    store.end_run(status="interrupted", jobs_stored=stored)
    store.close()
    msg = (f"{what} interrupted: {stored} of {total} jobs are stored in {store.out_dir / 'results.sqlite'}; run the "
           f"same command again (same {source}, same --out) to resume")
    print(f"autotune: note: {msg}", file=sys.stderr, flush=True)
    return BatchInterrupted(msg)


def _key_plant(plant: dict) -> dict:
    """The plant table as a job key takes it: without its description (see :func:`study.without_words`)."""
    return without_words({"plant": plant})["plant"]


def _problem_rest(study: Study) -> dict:
    return {k: study.problem_data[k] for k in _PROBLEM_KEYS if k in study.problem_data}


def nominal_key(study: Study, strategy: Strategy) -> str:
    return content_hash({"autotune": __version__, "kind": "nominal", "plant": _key_plant(study.problem_data["plant"]),
                         "problem": _problem_rest(study), "strategy": strategy.content()})


def robust_key(study: Study, strategy: Strategy) -> str:
    """The key of a ``robust`` strategy's tune: the base plant table and every case's perturbed values (what
    makes the plant set), the rest of the problem, the strategy."""
    cases = [[c.case_id, dict(c.values)] for c in sorted(study.cases, key=lambda c: c.case_id)]
    return content_hash({"autotune": __version__, "kind": "robust", "plant": _key_plant(study.problem_data["plant"]),
                         "cases": cases, "problem": _problem_rest(study), "strategy": strategy.content()})


def design_key(study: Study, strategy: Strategy) -> str | None:
    """The key of the design job the strategy's case jobs depend on (see :func:`held_design`), or None."""
    kind = held_design(strategy)
    return None if kind is None else (nominal_key if kind == "nominal" else robust_key)(study, strategy)


def case_key(study: Study, case: Case, strategy: Strategy, dep: str | None = None) -> str:
    """``dep``: the strategy's :func:`design_key` when already computed (a robust key reads every case)."""
    dep = design_key(study, strategy) if dep is None else dep
    return content_hash({"autotune": __version__, "kind": "case", "case_id": case.case_id,
                         "plant": _key_plant(study.plant_data_for(case)), "problem": _problem_rest(study),
                         "strategy": strategy.content(), "nominal": dep})


# ------------------------------------------------------------------------------------- worker-side functions
def case_job(problem, strategy, design=None) -> dict:
    from autotune.batch.case import run_case

    return run_case(problem, strategy, design)


def nominal_job(problem, strategy) -> dict:
    from autotune.batch.case import nominal_design

    return nominal_design(problem, strategy)


def robust_job(problem, strategy) -> dict:
    from autotune.batch.case import robust_design

    return robust_design(problem, strategy)


# ------------------------------------------------------------------------------------------------ the run
def _row(case: Case, strategy: Strategy, out: Outcome) -> dict:
    row = dict(out.value) if out.status == "ok" and isinstance(out.value, dict) else {}
    row.update({"case_id": case.case_id, "strategy": strategy.name, "status": out.status, "error": out.error,
                "wall_s": float(out.wall_s)})
    for name in case.values:
        row[f"param_{name}"] = float(case.values[name])
    return row


def _check_args(jobs, backend, job_timeout_s):
    if isinstance(jobs, bool) or not isinstance(jobs, int) or not 1 <= jobs <= 1024:
        raise ValueError(f"jobs must be an integer in [1, 1024], got {jobs!r}")
    if backend not in ("loky", "dask"):
        raise ValueError(f"backend must be 'loky' or 'dask', got {backend!r}")
    if job_timeout_s is not None:
        if isinstance(job_timeout_s, bool) or not isinstance(job_timeout_s, (int, float)) or \
                not math.isfinite(job_timeout_s) or job_timeout_s <= 0:
            raise ValueError(f"job_timeout_s must be a finite number of seconds > 0, got {job_timeout_s!r}")


def run_jobs_into(store: Store, study: Study, backend, timeout_s, progress: Progress) -> dict:
    """Run every job of ``study`` not yet in ``store`` (the design jobs first: nominal and robust tunes);
    returns counts by status."""
    done = store.keys()
    counts: dict[str, int] = {}

    def stored(key, kind, case_id, strategy, status, row):
        if store.put(key, kind, case_id, strategy, status, row):
            counts[status] = counts.get(status, 0) + 1
            progress.update()

    held = {s.name: design_key(study, s) for s in study.strategies if held_design(s)}
    design_jobs = []
    for s in study.strategies:
        kind = held_design(s)
        if kind is None or held[s.name] in done:
            continue
        fn, problem = ((nominal_job, study.problem) if kind == "nominal" else
                       (robust_job, study.robust_problem(s.spec.get("aggregate", "worst"))))
        design_jobs.append(Job(held[s.name], fn, (problem, s), {"strategy": s, "kind": kind}))

    def on_design(job, out):
        s = job.info["strategy"]
        stored(job.key, job.info["kind"], None, s.name, out.status,
               {"strategy": s.name, "status": out.status, "error": out.error, "wall_s": out.wall_s,
                "design": out.value if out.status == "ok" else None})

    if design_jobs:
        backend.run(design_jobs, on_design, timeout_s)
    designs = {name: store.get(key) for name, key in held.items()}

    case_jobs = []
    for case in study.cases:
        problem = None
        for s in study.strategies:
            key = case_key(study, case, s, held.get(s.name))
            if key in done:
                continue
            design = None
            if s.name in held:
                d = designs[s.name]
                if s.kind == "tune":  # a warm start: without the nominal design the case starts cold (notes say)
                    design = d["design"] if d is not None and d["status"] == "ok" else None
                elif d is None or d["status"] != "ok":
                    kind = held_design(s)
                    why = "was not run" if d is None else f"ended {d['status']}: {d.get('error', '')}"
                    stored(key, "case", case.case_id, s.name, "error",
                           _row(case, s, Outcome("error", None, f"{kind.capitalize()}DesignFailed: the {kind} tune "
                                                               f"of {s.name!r} {why}")))
                    continue
                else:
                    design = d["design"]
            if problem is None:
                problem = study.problem_for(case)
            case_jobs.append(Job(key, case_job, (problem, s, design), {"case": case, "strategy": s}))

    def on_case(job, out):
        case, s = job.info["case"], job.info["strategy"]
        stored(job.key, "case", case.case_id, s.name, out.status, _row(case, s, out))

    if case_jobs:
        backend.run(case_jobs, on_case, timeout_s)
    return counts


def n_jobs_of(study: Study) -> int:
    return len(study.cases) * len(study.strategies) + sum(held_design(s) is not None for s in study.strategies)


def table_of(store: Store, study: Study):
    """The study's table from the stored rows (H9b's table.frame)."""
    from autotune.batch.table import frame

    return frame(store.rows("case"), study.params, [s.name for s in study.strategies])


def run_study(study, out, jobs: int = 1, backend: str = "loky", client=None, scheduler: str | None = None,
              job_timeout_s: float | None = None, quiet: bool = False, report: bool = True):
    """Run (or resume) ``study`` (a Study or a study file) into the run directory ``out``; the table.

    Jobs already stored in ``out`` are skipped. ``jobs`` loky worker processes (or Dask workers of a
    LocalCluster started here with ``backend="dask"``); ``scheduler`` (an address) or ``client`` (a
    ``distributed.Client``) run on an existing cluster. ``report``: write report.md and its figures too.
    Ctrl-C raises :class:`BatchInterrupted` after stopping the workers; everything finished is stored."""
    if not isinstance(study, Study):
        study = load_study(study)
    _check_args(jobs, backend, job_timeout_s)
    out = Path(out)
    kind = "dask" if (client is not None or scheduler or backend == "dask") else "loky"
    total = n_jobs_of(study)
    store = Store.open_locked(out, study, {"backend": kind, "jobs": jobs, "scheduler": scheduler,
                                           "job_timeout_s": job_timeout_s, "jobs_total": total})
    already = store.count()
    store.meta["runs"][-1]["jobs_stored_before"] = already
    store.save_meta()
    progress = Progress(total, already, quiet)
    t0 = time.monotonic()
    b = None
    try:
        if already < total:
            b = make_backend(kind, jobs, client, scheduler, out / ".running")
            counts = run_jobs_into(store, study, b, job_timeout_s, progress)
        else:
            counts = {}
    except KeyboardInterrupt:
        if b is not None:
            b.kill()
            b = None
        progress.close()
        raise interrupted(store, store.count(), total, "batch", "study") from None
    finally:
        if b is not None:
            b.close()
    progress.close()
    el = time.monotonic() - t0
    ran = sum(counts.values())
    try:
        df = table_of(store, study)
        from autotune.batch.table import write_tables

        write_tables(out, df, [s.name for s in study.strategies])
        if report:
            from autotune.batch.report import write_report

            write_report(out, study, df)
        store.end_run(status="complete", jobs_run=ran, jobs_by_status=counts, run_wall_s=round(el, 3),
                      jobs_per_s=round(ran / el, 4) if el > 0 and ran else None)
    finally:
        store.close()
    return df
