"""A solver comparison as batch jobs: every (plant, specification, family, solver, repeat) of a suite is one job,
and the tuning rules' controllers under every (plant, specification) one more.

:class:`Comparison` names what is compared (a suite and its selection, the solvers, the repeats of the stochastic
ones, the evaluation budget); :func:`run_comparison` runs its jobs on the batch runner (joblib's loky workers or a
Dask cluster, :mod:`autotune.batch.runner`) into a run directory (:class:`autotune.batch.store.Store`: one sqlite
row per job, kept as it finishes), so an interrupted comparison resumes where it stopped. A job's key hashes what
determines its row (the plant table, the specification, the box, the family, the solver, the seed, the budget and
autotune's version), so widening a comparison (another solver, more repeats) in the same directory runs only the
new jobs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

from autotune.batch.jobs import __version__, interrupted
from autotune.batch.progress import Progress
from autotune.batch.runner import Job, Outcome, make_backend
from autotune.batch.store import Store
from autotune.batch.study import content_hash, without_words
from autotune.compare import DEFAULT_JOB_TIMEOUT_S, DEFAULT_REPEATS
from autotune.compare.rules import rules_job
from autotune.compare.suite import Suite
from autotune.errors import AutotuneError



#: the solver name of a rules job (the tuning rules' controllers, certified)
RULES = "rules"


class ComparisonError(AutotuneError, ValueError):
    """A comparison cannot be set up as asked (an unknown solver, a repeat count out of range ...)."""


@dataclass(frozen=True)
class Run:
    """One job of a comparison."""

    plant: str
    specification: str
    family: str
    solver: str
    repeat: int

    @property
    def seed(self) -> int:
        return self.repeat


@dataclass(frozen=True)
class Comparison:
    """The solvers compared on a suite (already selected: plants, specifications, families)."""

    suite: Suite
    solvers: tuple[str, ...]
    repeats: int = DEFAULT_REPEATS
    budget_evals: int | None = None
    #: also certify the tuning rules' controllers (:mod:`autotune.compare.rules`) under every (plant,
    #: specification): one job each, solver ``"rules"``
    rules: bool = True

    def __post_init__(self):
        from autotune.solvers import get_solver

        if not self.solvers:
            raise ComparisonError("a comparison needs at least one solver")
        if len(set(self.solvers)) != len(self.solvers):
            raise ComparisonError(f"solvers listed twice: {', '.join(self.solvers)}")
        for s in self.solvers:
            try:
                solver = get_solver(s)
            except ValueError as exc:  # naming the known ones
                raise ComparisonError(str(exc)) from None
            if not solver.available():
                raise ComparisonError(f"solver {s!r} is not installed (its library {solver.library!r} is missing)")
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, int) or not 1 <= self.repeats <= 100:
            raise ComparisonError(f"repeats must be an integer in [1, 100], got {self.repeats!r}")
        b = self.budget_evals
        if b is not None and (isinstance(b, bool) or not isinstance(b, int) or not 10 <= b <= 10**6):
            raise ComparisonError(f"budget_evals must be an integer in [10, 1e6], got {b!r}")

    # what a run directory (Store) records of it: the directory belongs to the suite's plants and specifications
    @property
    def name(self) -> str:
        return f"compare-solvers:{self.suite.name}"

    @property
    def path(self) -> Path:
        return self.suite.path

    @property
    def content_hash(self) -> str:
        return self.suite.content_hash

    def describe(self) -> dict:
        return {"kind": "solver comparison", "suite": self.suite.name, "solvers": list(self.solvers),
                "families": list(self.suite.families), "repeats": self.repeats, "budget_evals": self.budget_evals,
                "n_plants": len(self.suite.plants), "specifications": [s.id for s in self.suite.specifications]}

    def repeats_of(self, solver: str) -> int:
        from autotune.solvers import get_solver

        return self.repeats if get_solver(solver).stochastic else 1

    def runs(self) -> list[Run]:
        """Every job, plant by plant (so a partial comparison covers whole plants)."""
        rules = self.rules and bool({"pi", "fopi"} & set(self.suite.families))
        return [run for p in self.suite.plants for s in self.suite.specifications for run in (
            [Run(p.id, s.id, f, v, r) for f in self.suite.families for v in self.solvers
             for r in range(self.repeats_of(v))] + ([Run(p.id, s.id, "pi", RULES, 0)] if rules else []))]

    def key(self, run: Run) -> str:
        plant, spec = self.suite.plant(run.plant), self.suite.specification(run.specification)
        table = without_words({"plant": plant.table})["plant"]   # a plant's description is no part of its jobs
        if run.solver == RULES:   # the rules' controllers do not depend on the box, the solver or a seed
            return content_hash({"autotune": __version__, "kind": "rules", "plant": table,
                                 "objective": spec.objective, "constraints": list(spec.constraints)})
        return content_hash({"autotune": __version__, "kind": "compare", "plant": table,
                             "objective": spec.objective, "constraints": list(spec.constraints),
                             "controller": self.suite.controller, "family": run.family, "solver": run.solver,
                             "seed": run.seed, "budget_evals": self.budget_evals})


# ------------------------------------------------------------------------------------------- worker side
#: the tune's own wall-clock limit in a comparison: none that binds (the job's timeout ends a run that hangs)
NO_TIME_LIMIT_S = 1e6


def compare_job(problem, solver: str, seed: int, budget_evals: int | None) -> dict:
    """One certified tune and what a comparison reads of it (an exception is the job's ``error`` outcome)."""
    import dataclasses
    import warnings

    from autotune.evaluation import evaluate
    from autotune.solvers import get_solver
    from autotune.tune import default_options, tune

    # the budget is evaluations only: the tuner's wall-clock limit (60 s) made a run's result depend on the
    # machine's load (a loaded run stopped FO-PI tunes at 4-10 s of CPU, 'max_time'); the job timeout bounds it
    opts = dataclasses.replace(default_options(problem, seed), max_time_s=NO_TIME_LIMIT_S)
    if budget_evals is not None:
        opts = dataclasses.replace(opts, max_evals=budget_evals)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # warm up before the clock starts: the solver's library imported, the plant's cached kernels and
        # frequency grids filled (by content), so the first job of a worker or of a plant pays no more than
        # the others and wall-time profiles compare solvers, not their place in the queue
        get_solver(solver).available()
        try:
            lo = [b[1] + 0.1 * (b[2] - b[1]) for b in problem.design.bounds]
            evaluate(problem, problem.design.controller(lo), "search")
        except ArithmeticError:
            pass
        c0 = time.process_time()
        r = tune(problem, solver, seed=seed, options=opts)
    ev = r.certificate
    return {"objective": _num(r.objective), "feasible": bool(r.feasible), "tune_status": r.status.value,
            "nfev": int(r.nfev), "evaluations": int(r.evaluations), "tune_wall_s": float(r.wall_s),
            "cpu_s": time.process_time() - c0, "controller": r.controller.as_dict(),
            "n_vars": sum(hi > lo for _, lo, hi in problem.design.bounds),
            "history": [[int(k), _num(f)] for k, f in r.history], "reasons": list(ev.reasons),
            "ms": _num(ev.values.get("ms")), "notes": list(r.notes)}


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else (None if v != v else (math.inf if v > 0 else -math.inf))


# ---------------------------------------------------------------------------------------------- the run
def _row(run: Run, out: Outcome) -> dict:
    row = dict(out.value) if out.status == "ok" and isinstance(out.value, dict) else {}
    if out.status == "ok" and isinstance(out.value, list):   # a rules job: one entry per rule
        row = {"rules": out.value}
    row.update({"plant": run.plant, "specification": run.specification, "family": run.family,
                "solver": run.solver, "repeat": run.repeat, "seed": run.seed, "status": out.status,
                "error": out.error, "wall_s": float(out.wall_s)})
    return row


def run_comparison(comparison: Comparison, out, jobs: int = 1, client=None, scheduler: str | None = None,
                   job_timeout_s: float | None = DEFAULT_JOB_TIMEOUT_S, quiet: bool = False,
                   report: bool = True) -> list[dict]:
    """Run (or resume) the comparison's jobs into the run directory ``out``; the rows of its jobs (stored ones).

    ``jobs`` loky worker processes, or a Dask cluster (``scheduler`` address or ``client``). Ctrl-C raises
    :class:`autotune.batch.BatchInterrupted` after stopping the workers; every finished job is stored.
    ``report``: write ``out/report.md`` with its tables and figures (:mod:`autotune.compare.report`)."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or not 1 <= jobs <= 1024:
        raise ComparisonError(f"jobs must be an integer in [1, 1024], got {jobs!r}")
    out = Path(out)
    runs = comparison.runs()
    keys = {r: comparison.key(r) for r in runs}
    kind = "dask" if (client is not None or scheduler) else "loky"
    store = Store.open_locked(out, comparison, {"backend": kind, "jobs": jobs, "scheduler": scheduler,
                                                "job_timeout_s": job_timeout_s, "jobs_total": len(runs)})
    done = store.keys()
    todo = [r for r in runs if keys[r] not in done]
    store.meta["runs"][-1]["jobs_stored_before"] = len(runs) - len(todo)
    store.save_meta()
    progress = Progress(len(runs), len(runs) - len(todo), quiet, label="compare-solvers")
    t0 = time.monotonic()
    b = None
    counts: dict[str, int] = {}

    def on_outcome(job, outcome):
        run = job.info["run"]
        if store.put(job.key, "compare", None, run.solver, outcome.status, _row(run, outcome)):
            counts[outcome.status] = counts.get(outcome.status, 0) + 1
            progress.update()

    try:
        if todo:
            b = make_backend(kind, jobs, client, scheduler, out / ".running")
            problems: dict = {}
            batch = []
            for r in todo:
                pk = (r.plant, r.specification, r.family)
                if pk not in problems:
                    problems[pk] = comparison.suite.problem(*pk)
                if r.solver == RULES:
                    batch.append(Job(keys[r], rules_job, (problems[pk],), {"run": r}))
                else:
                    batch.append(Job(keys[r], compare_job, (problems[pk], r.solver, r.seed,
                                                            comparison.budget_evals), {"run": r}))
            b.run(batch, on_outcome, job_timeout_s)
    except KeyboardInterrupt:
        if b is not None:
            b.kill()
            b = None
        progress.close()
        stored = store.keys()   # one query, not one per job
        raise interrupted(store, sum(k in stored for k in keys.values()), len(runs), "comparison", "suite") from None
    finally:
        if b is not None:
            b.close()
    progress.close()
    try:
        rows = [row for row in (store.get(keys[r]) for r in runs) if row is not None]
        if report:
            from autotune.compare.report import write_report

            write_report(out, comparison, rows)
        el = time.monotonic() - t0
        ran = sum(counts.values())
        store.end_run(status="complete", jobs_run=ran, jobs_by_status=counts, run_wall_s=round(el, 3),
                      jobs_per_s=round(ran / el, 4) if el > 0 and ran else None)
    finally:
        store.close()
    return rows


def stored_rows(comparison: Comparison, out) -> list[dict]:
    """The rows of the comparison's jobs already stored in ``out`` (for a report without running); a directory
    without a stored comparison is a :class:`ComparisonError` (a report of nothing is not written)."""
    if not (Path(out) / "results.sqlite").is_file():
        raise ComparisonError(f"{out}: no stored comparison (no results.sqlite); run the comparison first "
                              f"(the same command without --report-only)")
    store = Store.open(out, comparison)
    try:
        return [row for row in (store.get(comparison.key(r)) for r in comparison.runs()) if row is not None]
    finally:
        store.close()
