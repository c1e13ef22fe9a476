"""The solver comparison report: ``DIR/report.md``, its tables (CSV) and figures (PNG).

Per solver: the success rate (a run is a success at tolerance tau when its design is certified feasible and its
certified objective is within tau, relative, of the best value any run found on that problem), the median and
worst gap, median evaluations, CPU and wall time, and why the other runs failed (the job's status, an infeasible
certificate, a local optimum: certified but more than 1e-2 above the best). Dolan-More performance profiles on
evaluations and on CPU time and More-Wild data profiles (:mod:`autotune.compare.profiles`), a breakdown by plant
group, and the best-known value of every problem.
"""

from __future__ import annotations

import csv
import datetime
import math
from collections import Counter
from pathlib import Path

import numpy as np

from autotune.compare import profiles
from autotune.compare.rules import RULES

TAUS = (1e-2, 1e-4, 1e-6)
#: a certified run this far (relative) above the best value is called a local optimum
LOCAL_GAP = 1e-2
#: report.md lists the best-known value of every problem up to this many (best_known.csv always)
MAX_BEST_ROWS_SHOWN = 60


def _finite(v) -> float:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else math.nan


class Table:
    """The rows as arrays: problems (plant, specification, family) x solvers x repeats."""

    def __init__(self, comparison, rows: list[dict]):
        self.solvers = list(comparison.solvers)
        # the problems every run of which is stored (a partial comparison's others would count as failures)
        want = {s: comparison.repeats_of(s) for s in self.solvers}
        have: dict = {}
        for r in rows:
            if r["solver"] in want:
                have.setdefault((r["plant"], r["specification"], r["family"]), set()).add((r["solver"], r["repeat"]))
        need = sum(want.values())
        self.problems = sorted(p for p, runs in have.items() if len(runs) == need)
        self.incomplete = sorted(p for p, runs in have.items() if len(runs) < need)
        keep = set(self.problems)
        rows = [r for r in rows if (r["plant"], r["specification"], r["family"]) in keep]
        self.repeats = max([comparison.repeats_of(s) for s in self.solvers], default=1)
        P, S, R = len(self.problems), len(self.solvers), self.repeats
        pi = {p: i for i, p in enumerate(self.problems)}
        si = {s: j for j, s in enumerate(self.solvers)}
        self.final = np.full((P, S, R), math.nan)       # certified objective of a feasible design, else nan
        self.evals = np.full((P, S, R), math.nan)
        self.wall = np.full((P, S, R), math.nan)
        self.cpu = np.full((P, S, R), math.nan)         # the tune's CPU time (the profiles' time: see _costs)
        self.ran = np.zeros((P, S, R), dtype=bool)      # a stored job (any status)
        self.why = np.full((P, S, R), "", dtype=object)  # the failure class of a run ("" for a certified run)
        self.rows = np.full((P, S, R), None, dtype=object)
        groups = {p.id: p.group for p in comparison.suite.plants}
        self.group = [groups.get(p[0], "?") for p in self.problems]
        for r in rows:
            if r["solver"] not in si:
                continue
            k = (pi[(r["plant"], r["specification"], r["family"])], si[r["solver"]], int(r["repeat"]))
            if k[2] >= R:
                continue
            self.ran[k] = True
            self.rows[k] = r
            self.wall[k] = _finite(r.get("tune_wall_s", r.get("wall_s")))   # the tune's own, after the warm-up
            self.cpu[k] = _finite(r.get("cpu_s", r.get("tune_wall_s", r.get("wall_s"))))
            self.evals[k] = _finite(r.get("evaluations"))
            if r.get("status") != "ok":   # the job's class of error: "job error (AnalysisError)", "job timeout"
                kind = str(r.get("error") or "").split(":")[0].strip()
                self.why[k] = f"job {r.get('status')}" + (f" ({kind})" if kind and r.get("status") == "error" else "")
            elif not r.get("feasible"):
                self.why[k] = f"not certified feasible ({r.get('tune_status')})"
            else:
                self.final[k] = _finite(r.get("objective"))
        # a deterministic solver's single run stands for every repeat index (profiles average over run indices);
        # ``real`` marks the runs themselves (counts, medians, failure reasons)
        self.real = self.ran.copy()
        for j, s in enumerate(self.solvers):
            if comparison.repeats_of(s) == 1 and R > 1:
                for a in (self.final, self.evals, self.wall, self.cpu, self.ran, self.why, self.rows):
                    a[:, j, 1:] = a[:, j, :1]
        self.best = profiles.best_known(self.final)
        with np.errstate(invalid="ignore"):
            gap = profiles.gaps(self.final, self.best)
        self.gap = gap
        local = self.ran & np.isfinite(gap) & (gap > LOCAL_GAP)
        self.why[local] = "local optimum"

    def histories(self):
        """Each run's (evaluations, best objective) history, as the profiles read it: a run whose design is not
        certified feasible never solves (an empty history)."""
        P, S, R = self.final.shape
        out = [[[[] for _ in range(R)] for _ in range(S)] for _ in range(P)]
        for k in np.ndindex(P, S, R):
            row = self.rows[k]
            if row is not None and math.isfinite(self.final[k]):
                end = int(row.get("evaluations") or 0)
                h = sorted((int(e), _finite(f)) for e, f in row.get("history") or [] if f is not None and e < end)
                out[k[0]][k[1]][k[2]] = h + [(end, self.final[k])]   # the certified end point ends it
        return out

    def start_values(self) -> np.ndarray:
        """f_0 per problem: the worst first recorded feasible objective over its runs (runs start from the same
        geometric starts; a common merit at x0 as OptiProfiler has it does not exist across solvers here)."""
        f0 = np.full(len(self.problems), math.nan)
        for k in np.ndindex(*self.final.shape):
            row = self.rows[k]
            h = [f for _, f in (row or {}).get("history") or [] if f is not None and math.isfinite(f)]
            if h:
                f0[k[0]] = h[0] if math.isnan(f0[k[0]]) else max(f0[k[0]], h[0])
        f0 = np.fmax(f0, self.best)   # never below the least certified value (search values may be, to rounding)
        return np.where(np.isfinite(f0), f0, 0.0)   # 0: a problem nobody solved (its f_best is nan: no cost)

    def n_vars(self) -> np.ndarray:
        n = np.ones(len(self.problems))
        for k in np.ndindex(*self.final.shape):
            row = self.rows[k]
            if row is not None and row.get("n_vars"):
                n[k[0]] = row["n_vars"]
        return n


def _costs(t: Table, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Evaluation costs and time costs (inf: not solved at tau) of every run. The time is the tune's CPU time:
    a job is single-threaded (BLAS limited to one thread), so on an idle machine its wall time is its CPU time,
    and on a shared one the wall time measures the load (rows of a loaded run had wall times up to 14x their
    CPU times), not the solver; both are in runs.csv."""
    evals = profiles.convergence_costs(t.histories(), t.best, t.start_values(), tau)
    return evals, profiles.time_costs(np.isfinite(evals), t.cpu)


def _fmt(v, spec: str = ".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _solver_table(t: Table) -> list[str]:
    head = ("| solver | runs | " + " | ".join(f"success tau = {tau:.0e}" for tau in TAUS)
            + " | median gap | worst gap | median evaluations | median CPU (s) | median wall (s) | failures (why) |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for j, s in enumerate(t.solvers):
        ran = t.real[:, j, :]
        g = t.gap[:, j, :][ran & ~np.isnan(t.best)[:, None]]
        rates = [profiles.success_rate(t.final[:, j:j + 1, :], t.best, tau)[0] for tau in TAUS]
        why = Counter(w for w in t.why[:, j, :][ran] if w)
        lines.append(
            f"| {s} | {int(ran.sum())} | " + " | ".join(f"{100 * r:.1f} %" for r in rates)
            + f" | {_fmt(float(np.median(g)) if g.size else math.nan, '.2e')} | "
            f"{_fmt(float(np.max(g)) if g.size else math.nan, '.2e')} | "
            f"{_fmt(float(np.nanmedian(t.evals[:, j, :][ran])) if ran.any() else math.nan, '.0f')} | "
            f"{_fmt(float(np.nanmedian(t.cpu[:, j, :][ran])) if ran.any() else math.nan, '.2f')} | "
            f"{_fmt(float(np.nanmedian(t.wall[:, j, :][ran])) if ran.any() else math.nan, '.2f')} | "
            + ("; ".join(f"{n} {w}" for w, n in why.most_common()) or "none") + " |")
    return lines


def _group_table(t: Table) -> list[str]:
    groups = sorted(set(t.group))
    head = "| group | problems | " + " | ".join(t.solvers) + " |"
    lines = [head, "|" + "---|" * (len(t.solvers) + 2)]
    for g in groups:
        idx = [i for i, x in enumerate(t.group) if x == g]
        cells = []
        for j in range(len(t.solvers)):
            rate = profiles.success_rate(t.final[idx][:, j:j + 1, :], t.best[idx], TAUS[0])[0]
            why = Counter(w for w in t.why[idx][:, j, :][t.real[idx][:, j, :]] if w)
            cells.append(f"{100 * rate:.0f} %" + (f" ({why.most_common(1)[0][0].split(' (')[0]})" if why else ""))
        lines.append(f"| {g} | {len(idx)} | " + " | ".join(cells) + " |")
    return lines


def _plot_profiles(t: Table, path: Path) -> None:
    from autotune.plots import plot_profiles

    panels = [[], [], []]
    for tau in TAUS:
        evals, cpu = _costs(t, tau)
        for row, (title, curve, xlabel) in zip(panels, (
                ("performance profile: evaluations", profiles.performance_profile(evals), "log2 ratio to the best"),
                ("performance profile: CPU time", profiles.performance_profile(cpu), "log2 ratio to the best"),
                ("data profile", profiles.data_profile(evals, t.n_vars()), "budget, units of (n + 1) evaluations"))):
            x, mean, lo, hi = curve
            row.append({"x": x, "mean": mean, "lower": lo, "upper": hi, "title": f"{title}, tau = {tau:g}",
                        "xlabel": xlabel})
    plot_profiles(panels, t.solvers, path, "fraction of problems solved")


def _write_csv(path: Path, header: list[str], rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


#: the tuned controllers the rules are compared with: the default solver's, else the best-known value
DEFAULT_SOLVER = "nlopt:LN_COBYLA"
_RATIOS = (("amigo_pi", "pi", "AMIGO PI / tuned PI"), ("relay_zn_pi", "pi", "relay-ZN PI / tuned PI"),
           ("fopi", "pi", "tuned FO-PI / tuned PI"), ("f_migo", "fopi", "F-MIGO FO-PI / tuned FO-PI"))


def _tuned(t: Table, solver: str | None) -> dict:
    """(plant, spec, family) -> the tuned controller's certified objective and Ms (nan when none; the Ms only of
    ``solver``'s run, not of a best-known value)."""
    out = {}
    j = t.solvers.index(solver) if solver in t.solvers else None
    for i, p in enumerate(t.problems):
        if j is None:
            out[p] = (float(t.best[i]), math.nan)
            continue
        f = float(t.final[i, j, 0])
        out[p] = (f, _finite((t.rows[i, j, 0] or {}).get("ms")) if math.isfinite(f) else math.nan)
    return out


def rules_table(t: Table, rule_rows: list[dict], comparison) -> list[dict]:
    """One row per (plant, specification): the tuned PI and FO-PI and each rule's certified objective and Ms."""
    solver = DEFAULT_SOLVER if DEFAULT_SOLVER in t.solvers else None
    tuned = _tuned(t, solver)
    groups = {p.id: p.group for p in comparison.suite.plants}
    out = []
    for r in rule_rows:
        row = {"plant": r["plant"], "specification": r["specification"], "group": groups.get(r["plant"], "?")}
        for fam in ("pi", "fopi"):
            row[fam], row[fam + "_ms"] = tuned.get((r["plant"], r["specification"], fam), (math.nan, math.nan))
        for rule in r.get("rules") or []:
            row[rule["rule"]] = _finite(rule["objective"]) if rule["feasible"] else math.nan
            row[rule["rule"] + "_ms"] = _finite(rule["ms"])
            row[rule["rule"] + "_why"] = rule.get("why", "")
            row[rule["rule"] + "_given"] = rule.get("controller") is not None   # the rule gave a controller
            row[rule["rule"] + "_in_box"] = _in_box(rule.get("controller"), comparison.suite.controller)
        out.append(row)
    return out


def _in_box(controller: dict | None, box: dict) -> bool | None:
    """Whether a rule's controller lies in the suite's box (None: no controller); a tuned controller cannot
    leave the box, so a rule's design outside it can beat every tune without any solver failing."""
    if controller is None:
        return None
    return all(lo <= controller.get(name, lo) <= hi for name, (lo, hi) in box.items())


_MS_COLUMNS = (("pi", "tuned PI"), ("fopi", "tuned FO-PI"), ("amigo_pi", "AMIGO PI"), ("relay_zn_pi", "relay-ZN PI"),
               ("f_migo", "F-MIGO FO-PI"))


def _ms_cell(rows: list[dict], key: str) -> str:
    """Median [max] of the achieved Ms of one controller over ``rows``; designs without a finite Ms (an unstable
    loop, or a rule that gave no design) are counted apart."""
    tuned = key in ("pi", "fopi")   # a tuned design is there when certified; a rule's when the rule gave one
    given = [r for r in rows if (math.isfinite(r.get(key, math.nan)) if tuned else r.get(key + "_given"))]
    ms = np.array([r.get(key + "_ms", math.nan) for r in given], dtype=float)   # nan: unstable (no Ms)
    ok = ms[np.isfinite(ms) & (ms > 0)]
    text = f"{np.median(ok):.3g} [{np.max(ok):.3g}]" if ok.size else "-"
    bad = len(given) - ok.size
    return text + (f", {bad} unstable" if bad else "")


def _ratio(row: dict, a: str, b: str) -> float:
    x, y = row.get(a, math.nan), row.get(b, math.nan)
    return x / y if math.isfinite(x) and math.isfinite(y) and y > 0 else math.nan


def _rules_section(t: Table, rule_rows: list[dict], comparison, out: Path) -> list[str]:
    from autotune.plots import plot_distributions

    table = rules_table(t, rule_rows, comparison)
    if not table:
        return []
    who = DEFAULT_SOLVER if DEFAULT_SOLVER in t.solvers else "the best-known value"
    lines = ["", "## Controllers against tuning rules", "",
             f"Tuned: {who}'s certified design per plant. Rules (`autotune.compare.rules`): AMIGO PI on the FOTD model "
             "through the static gain and the exact ultimate point, Ziegler-Nichols PI from a relay experiment, "
             "F-MIGO FO-PI on the same FOTD model; each certified under the same specification. A ratio is of "
             "certified objectives (< 1: the numerator is better); a rule's design that misses the specification "
             "(unstable, or a violated constraint) has no ratio (counted in 'misses'); a rule that gives no design "
             "(no FOTD model, a relay that does not settle) is neither: `rules.csv` says why.", ""]
    for spec in comparison.suite.specifications:
        rows = [r for r in table if r["specification"] == spec.id]
        if not rows:
            continue
        lines += [f"### `{spec.id}`", "",
                  "| group | plants | " + " | ".join(f"{name}: median (n)" for *_, name in _RATIOS)
                  + " | AMIGO PI misses | relay-ZN misses | F-MIGO misses |",
                  "|---|---:|" + "---|" * (len(_RATIOS) + 3)]
        for g in sorted({r["group"] for r in rows}):
            rs = [r for r in rows if r["group"] == g]
            cells = []
            for a, b, _ in _RATIOS:
                v = [x for x in (_ratio(r, a, b) for r in rs) if math.isfinite(x)]
                cells.append(f"{np.median(v):.3f} ({len(v)})" if v else "-")
            miss = [sum(1 for r in rs if r.get(k + "_given") and not math.isfinite(r.get(k, math.nan))) for k in RULES]
            lines.append(f"| {g} | {len(rs)} | " + " | ".join(cells) + " | " + " | ".join(map(str, miss)) + " |")
        lines += ["", "Achieved Ms (certified; median, max in brackets, over the plants where the design is "
                  "stable; 'unstable' counts the others):", "",
                  "| group | " + " | ".join(name for _, name in _MS_COLUMNS) + " |",
                  "|---|" + "---|" * len(_MS_COLUMNS)]
        for g in sorted({r["group"] for r in rows}):
            rs = [r for r in rows if r["group"] == g]
            lines.append(f"| {g} | " + " | ".join(_ms_cell(rs, k) for k, _ in _MS_COLUMNS) + " |")
        ms = next((c["bound"] for c in spec.constraints if c["metric"] == "ms" and c["op"] == "<="), None)
        worse = [r for r in rows if math.isfinite(r.get("amigo_pi", math.nan)) and
                 not r["pi"] <= r["amigo_pi"] * (1 + 1e-9)]
        outside = [r["plant"] for r in worse if r.get("amigo_pi_in_box") is False]
        worse = [r["plant"] for r in worse if r.get("amigo_pi_in_box") is not False]
        untuned = [r["plant"] for r in rows if not math.isfinite(r["pi"])]
        lines += ["", f"Tuned PI certified on {len(rows) - len(untuned)} of {len(rows)} plants"
                  + (f" (none on {', '.join(untuned[:10])})" if untuned else "")
                  + (f", each meeting Ms <= {ms:g}" if ms is not None else "") + "; worse in the objective than the "
                  f"AMIGO PI where that PI also meets the specification and lies in the box: {len(worse)} plants"
                  + (f" ({', '.join(worse[:10])})" if worse else "")
                  + (f"; better than every tune because its design lies outside the box: {len(outside)} plants "
                     f"({', '.join(outside[:10])})" if outside else "") + "."]
        name = f"rules_{spec.id}.png"
        groups = {nm: [_ratio(r, a, b) for r in rows] for a, b, nm in _RATIOS}
        plot_distributions(groups, out / name, "ratio of certified objectives",
                           f"{spec.id}: rules and FO-PI against the tuned PI (and F-MIGO against the tuned FO-PI)",
                           log=True)
        lines += ["", f"![ratios]({name})", ""]
    keys = ["plant", "specification", "group", "pi", "pi_ms", "fopi", "fopi_ms"] + [f"{k}{x}" for k in RULES
                                                                  for x in ("", "_ms", "_why", "_in_box")]
    _write_csv(out / "rules.csv", keys, [[r.get(k, "") for k in keys] for r in table])
    lines += ["Per plant: `rules.csv` (a rule's objective is empty where its design misses the specification)."]
    return lines


def write_report(out, comparison, rows: list[dict]) -> Path:
    """``out/report.md``, ``out/runs.csv``, ``out/best_known.csv``, ``out/solvers.csv``, ``out/profiles.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    suite = comparison.suite
    n_jobs = len(comparison.runs())
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [f"# Solver comparison: {suite.title or suite.name}", "",
             f"{now} · suite `{suite.name}` ({suite.path}) · {len(rows)} of {n_jobs} jobs stored"
             + ("" if len(rows) == n_jobs else " (partial: run the same command again to resume)") + ".", "",
             f"Source: {suite.source}", ""]
    lines += [f"- {n}" for n in suite.notes]
    lines += ["", "## What was run", "",
              f"- Solvers: {', '.join(comparison.solvers)}; stochastic ones over {comparison.repeats} seeds "
              "(0 .. repeats-1), deterministic ones once.",
              f"- Budget: {comparison.budget_evals or 'the tuner default (2000 solver evaluations, 60 s)'} per run; "
              "every run is a whole certified tune (`autotune.tune.tune`: geometric starts, the solver, the "
              "certificate).",
              f"- Box: {', '.join(f'{k} in {v}' for k, v in suite.controller.items())}; families "
              f"{', '.join(suite.families)}.",
              "- Specifications (closed-loop stability is a constraint of every tune):"]
    for s in suite.specifications:
        cons = ", ".join(f"{c['metric']} {c['op']} {c['bound']:g}" for c in s.constraints) or "none"
        lines.append(f"  - `{s.id}`: minimise {s.objective.get('metric')} s.t. {cons}")
    if not rows:
        lines += ["", "No job has finished yet."]
        (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        return out / "report.md"
    rule_rows = [r for r in rows if r["solver"] == "rules" and r.get("status") == "ok"]
    rows = [r for r in rows if r["solver"] != "rules"]
    if not rows:
        lines += ["", "No solver run has finished yet."]
        (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        return out / "report.md"
    budget = comparison.budget_evals
    over = [e for e in (int(r.get("evaluations") or 0) for r in rows) if budget and e > budget]
    if over:
        lines += [f"- The budget bounds each solver call: a tune's reruns (from its best feasible search point, "
                  f"after a failed certificate, from the stable cell of the boundary locus) get their own, so {len(over)} of "
                  f"{len(rows)} stored runs used more (at most {max(over)}); the profiles count every evaluation."]
    lines += ["- Gradient-based solvers (SLSQP, LD_SLSQP, trust-constr, multistart:SLSQP) get the gradients the search "
              "states (`autotune.search_gradient`; not counted as evaluations) and difference f and g (each moved point "
              "an evaluation) only where no form applies."]
    t = Table(comparison, rows)
    solved = int(np.sum(~np.isnan(t.best)))
    if t.incomplete:
        lines += [f"- Partial: {len(t.problems)} problems have every run stored and are reported; {len(t.incomplete)} "
                  "more have some (left out until the comparison resumes)."]
    if not t.problems:
        lines += ["", "No problem has every run stored yet."]
        (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        return out / "report.md"
    lines += ["- Targets: a run succeeds at tau when its design is certified feasible and its certified objective "
              "f satisfies f - f_best <= tau |f_best|, f_best the best certified value any run found on the "
              f"problem (the best-known value; {solved} of {len(t.problems)} problems have one). Profiles use "
              "OptiProfiler's convergence test f_k <= f_best + tau (f_0 - f_best) on each run's history of best "
              "feasible objective against evaluations (f_0: the worst first feasible value of the problem's runs); "
              "a run whose final design fails its certificate never converges. A 'local optimum' is a certified run more "
              "than 1e-2 above the best.", "",
              "## Per solver", ""] + _solver_table(t)
    lines += ["", "## By plant group (success at tau = 1e-2; the most frequent failure in brackets)", ""]
    lines += _group_table(t)
    _plot_profiles(t, out / "profiles.png")
    lines += ["", "## Profiles", "", "![performance and data profiles](profiles.png)", "",
              "Rows: performance profile on evaluations, on CPU time (each job is single-threaded, so this is its "
              "wall time on an idle machine; wall times on this shared machine measured its load too), data "
              "profile; columns: tau = "
              + ", ".join(f"{tau:g}" for tau in TAUS) + ". Bands: min-max over the seeds of stochastic solvers."]
    best_rows = []
    for i, p in enumerate(t.problems):
        who = sorted({t.solvers[j] for j, _ in zip(*np.nonzero(t.final[i] == t.best[i]))}) if not math.isnan(
            t.best[i]) else []
        best_rows.append([*p, t.group[i], "" if math.isnan(t.best[i]) else repr(float(t.best[i])), " ".join(who)])
    if len(best_rows) <= MAX_BEST_ROWS_SHOWN:
        lines += ["", "## Best-known values", "", "| plant | specification | family | best | found by |",
                  "|---|---|---|---:|---|"]
        lines += [f"| {a} | {b} | {c} | {_fmt(float(v) if v else math.nan, '.8g')} | {w or '-'} |"
                  for a, b, c, _, v, w in best_rows]
    lines += _rules_section(t, rule_rows, comparison, out)
    unsolved = [p for p, b in zip(t.problems, t.best) if math.isnan(b)]
    if unsolved:
        lines += ["", f"## Problems without a certified design ({len(unsolved)})", ""]
        lines += [f"- {'/'.join(p)}" for p in unsolved[:50]] + (["- ..."] if len(unsolved) > 50 else [])
    lines += ["", "Tables: `runs.csv` (every run), `best_known.csv` (the best value per problem and who found it), "
              "`solvers.csv` (the per-solver table)."]
    (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    _write_csv(out / "runs.csv",
               ["plant", "specification", "family", "solver", "repeat", "status", "feasible", "objective", "gap",
                "evaluations", "nfev", "wall_s", "cpu_s", "ms", "controller", "error"],
               [[r["plant"], r["specification"], r["family"], r["solver"], r["repeat"], r.get("status"),
                 r.get("feasible"), r.get("objective"), _gap_of(t, r), r.get("evaluations"), r.get("nfev"),
                 r.get("wall_s"), r.get("cpu_s"), r.get("ms"), _controller_text(r.get("controller")),
                 r.get("error", "")] for r in rows])
    _write_csv(out / "best_known.csv", ["plant", "specification", "family", "group", "best", "found_by"], best_rows)
    table = _solver_table(t)
    _write_csv(out / "solvers.csv", [c.strip() for c in table[0].strip("|").split("|")],
               [[c.strip() for c in line.strip("|").split("|")] for line in table[2:]])
    return out / "report.md"


def _gap_of(t: Table, r: dict):
    key = (r["plant"], r["specification"], r["family"])
    if key not in t.problems:   # a problem not every run of which is stored yet
        return ""
    i = t.problems.index(key)
    j = t.solvers.index(r["solver"]) if r["solver"] in t.solvers else None
    if j is None or int(r["repeat"]) >= t.repeats:
        return ""
    g = t.gap[i, j, int(r["repeat"])]
    return "" if not math.isfinite(g) else f"{g:.3e}"


def _controller_text(c) -> str:
    if not isinstance(c, dict):
        return ""
    return " ".join(f"{k}={v:.6g}" for k, v in c.items() if isinstance(v, (int, float)))

