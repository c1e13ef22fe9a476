"""``report.md`` of a batch study with its figures (PNG, matplotlib Agg through :mod:`autotune.plots`).

Figures (``figures/``): the objective's distribution per strategy; phase margin against gain margin;
the nominal plant's stability region for lam = 1 and for the median lam of the fractional designs
(with the margin specs of the problem), every case's design marked; the unit setpoint step of every
strategy on the worst case (the case whose best feasible design has the largest objective: the
hardest plant of the study).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from autotune.batch.table import summary

FIGURES = ("objective_by_strategy.png", "margins_scatter.png", "design_regions.png", "worst_case_steps.png")


def _strategies(study, df) -> list[str]:
    names = [s.name for s in getattr(study, "strategies", ())]
    return names or list(dict.fromkeys(df["strategy"]))


def _ok(df):
    return df[(df["status"] == "ok").to_numpy(dtype=bool)]


def worst_case(df) -> int | None:
    """The case_id whose best (lowest) objective over finished feasible rows is the largest (over stable rows
    when no row is feasible); None if no row is stable."""
    ok = _ok(df)
    ok = ok[ok["stable"].fillna(False).to_numpy(dtype=bool) & np.isfinite(ok["objective"].to_numpy(dtype=float))]
    feasible = ok[ok["feasible"].fillna(False).to_numpy(dtype=bool)]
    ok = feasible if len(feasible) else ok
    if ok.empty:
        return None
    best = ok.groupby("case_id")["objective"].min()
    return int(best.idxmax())


def _window(kp, ki):
    kp, ki = np.asarray(kp, float), np.asarray(ki, float)
    k1 = max(float(np.nanmax(kp)) * 1.3, 1.0) if kp.size else 10.0
    i1 = max(float(np.nanmax(ki)) * 1.3, 1.0) if ki.size else 10.0
    k0 = min(float(np.nanmin(kp)) * 1.3, 0.0) - 0.05 * k1 if kp.size else -1.0
    return (k0, k1), (-0.05 * i1, i1)


def _region_figure(study, df, path: Path) -> tuple[Path, str]:
    from autotune import plots
    from autotune.analysis.sbl import MarginSpec, stability_region

    problem = study.problem
    ok = _ok(df)
    ok = ok[np.isfinite(ok["kp"].to_numpy(dtype=float)) & np.isfinite(ok["ki"].to_numpy(dtype=float))]
    lam = ok["lam"].to_numpy(dtype=float)
    integer = lam == 1.0
    lams = [1.0]
    fo = lam[~integer]
    if fo.size:
        med = float(np.median(fo))
        if 0.0 < med < 2.0 and med != 1.0:
            lams.append(med)
    gm, pm = (getattr(problem.constraint(k), "bound", 0.0) for k in ("gm_db", "pm_deg"))
    spec = MarginSpec(gm, pm) if (gm or pm) else None
    kp_range, ki_range = _window(ok["kp"], ok["ki"])
    regions = [stability_region(problem.plant, v, kp_range, ki_range, spec=spec, resolution=200) for v in lams]
    marks = {}
    for i, v in enumerate(lams):
        sel = integer if v == 1.0 else ~integer
        part = ok[sel]
        marks[i] = {name: (g["kp"].to_numpy(dtype=float), g["ki"].to_numpy(dtype=float))
                    for name, g in part.groupby("strategy", sort=False)}
    plots.plot_design_regions(regions, marks, path, f"{study.name}: every case's design on the nominal plant's region")
    note = "integer PI designs (lam = 1) on the left"
    if len(lams) > 1:
        note += (f"; fractional designs (lam in [{fo.min():.4g}, {fo.max():.4g}]) on the region of their median lam "
                 f"{lams[1]:.4g}, so a marker there is at its own lam, not exactly the panel's")
    return path, note


def _steps_figure(study, df, case_id: int, path: Path) -> Path:
    from autotune import plots
    from autotune.analysis.metrics import metric_step_s
    from autotune.analysis.simulate import simulate
    from autotune.models.controllers import FOPID

    case = next(c for c in study.cases if c.case_id == case_id)
    problem = study.problem_for(case)
    rows = _ok(df)
    rows = rows[(rows["case_id"] == case_id).to_numpy(dtype=bool) & rows["stable"].fillna(False).to_numpy(dtype=bool)]
    responses = []
    for _, r in rows.iterrows():
        c = FOPID(float(r["kp"]), float(r["ki"]), float(r["lam"]))
        h = metric_step_s(problem.plant, c, problem.horizon_s, 2e-3)
        responses.append((f"{r['strategy']}: {c} (objective {r['objective']:.4g})",
                          simulate(problem.plant, c, "setpoint", problem.horizon_s, h)))
    limit = getattr(problem.constraint("u_peak_setpoint"), "bound", None)
    params = ", ".join(f"{k} x {v:.4g}" for k, v in case.multipliers.items())
    return plots.plot_step_family(responses, path, f"{study.name}, worst case {case_id} ({params})", limit)


def _md_table(sdf, cols) -> str:
    def fmt(v):
        if isinstance(v, float):
            return "inf" if v == math.inf else "-inf" if v == -math.inf else "" if v != v else f"{v:.5g}"
        return str(v)

    head = "| " + " | ".join(cols) + " |\n|" + "|".join("---" for _ in cols) + "|\n"
    return head + "".join("| " + " | ".join(fmt(r[c]) for c in cols) + " |\n" for _, r in sdf.iterrows())


def _gm_note(stable) -> list[str]:
    """What a huge finite gain margin means (numerics.md: lam < 1 designs cross -180 deg near 1e14 rad/s)."""
    gm = stable["gm_db"].to_numpy(dtype=float)
    big = np.isfinite(gm) & (gm > 100.0)
    if not big.any():
        return []
    return [f"{int(big.sum())} designs have a finite GM above 100 dB (up to {gm[big].max():.4g} dB): their loop's phase "
            "reaches -180 deg only at a frequency far above the model's validity (a FO-PI with lam < 1 against a "
            "second-order plant). Exact for the model, reported as it is; no margin against the real motor's "
            "unmodelled fast dynamics.", ""]


def _findings(sdf, df) -> list[str]:
    """One line per strategy in words: on how many plants it is feasible, its objective against the best."""
    out = []
    for _, r in sdf.iterrows():
        n, name = int(r["n_jobs"]), r["strategy"]
        part = df[(df["strategy"] == name).to_numpy(dtype=bool)]
        feas = int(part["feasible"].fillna(False).to_numpy(dtype=bool).sum())
        line = f"- `{name}`: feasible on {feas} of {n} plants"
        if r["ratio_median"] == r["ratio_median"]:
            line += (f"; its objective is {r['ratio_median']:.3f}x the best feasible one on the median plant, "
                     f"{r['ratio_worst']:.3f}x at worst")
            if feas < int(r["n_ok"]):
                line += " (counting its infeasible designs, whose objective may be lower by breaking a constraint)"
        bad = part[(part["status"] != "ok").to_numpy(dtype=bool)]
        if len(bad):
            first = str(bad["error"].iloc[0])
            line += f"; {len(bad)} job(s) gave no design ({bad['status'].iloc[0]}: {first[:300]})"
        out.append(line + ".")
    return out + [""]


def write_report(out_dir: Path, study, df) -> Path:
    """``out_dir/report.md`` and ``out_dir/figures/*.png`` (see the module docstring); returns the report's path."""
    from autotune import plots

    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    names = _strategies(study, df)
    problem = study.problem
    sdf = summary(df, names)
    ok = _ok(df)
    objective = " + ".join(f"{w:g} {m}" if w != 1 else m for m, w in problem.objective_parts()) or "none"
    groups = {n: ok[(ok["strategy"] == n).to_numpy(dtype=bool)]["objective"].to_numpy(dtype=float) for n in names}
    pos = [v[np.isfinite(v)] for v in groups.values()]
    log = bool(pos) and all(p.size == 0 or p.min() > 0 for p in pos)
    infeasible = {n: ~ok[(ok["strategy"] == n).to_numpy(dtype=bool)]["feasible"].fillna(False).to_numpy(dtype=bool)
                  for n in names}
    plots.plot_distributions(groups, fig_dir / FIGURES[0], f"objective ({objective})",
                             f"{study.name}: certified objective per strategy over {df['case_id'].nunique()} cases "
                             "(black x: the design misses a constraint)", log=log, marked=infeasible,
                             marked_label="infeasible")
    stable = ok[ok["stable"].fillna(False).to_numpy(dtype=bool)]
    mg = {n: (g["gm_db"].to_numpy(dtype=float), g["pm_deg"].to_numpy(dtype=float))
          for n, g in ((n, stable[(stable["strategy"] == n).to_numpy(dtype=bool)]) for n in names) if len(g)}
    gm_c, pm_c = problem.constraint("gm_db"), problem.constraint("pm_deg")
    plots.plot_margin_scatter(mg, fig_dir / FIGURES[1], getattr(gm_c, "bound", None), getattr(pm_c, "bound", None),
                              f"{study.name}: exact margins of every stable design")
    _, region_note = _region_figure(study, df, fig_dir / FIGURES[2])
    wc = worst_case(df)
    figs = list(FIGURES[:3])
    if wc is not None:
        _steps_figure(study, df, wc, fig_dir / FIGURES[3])
        figs.append(FIGURES[3])
    status = df["status"].value_counts().to_dict()
    lines = [
        f"# Batch study `{study.name}`", "",
        f"Problem `{problem.name}`: minimise {objective} subject to "
        + (", ".join(map(str, problem.constraints)) or "no constraints") + ", closed-loop stability. "
        f"{df['case_id'].nunique()} cases (case 0 is the nominal plant when the study includes it) perturbing "
        + (", ".join(f"`{p}`" for p in study.params) or "nothing") + f"; {len(names)} strategies; {len(df)} jobs: "
        + ", ".join(f"{v} {k}" for k, v in sorted(status.items())) + ".", "",
        "Every number is the certificate's (`evaluate(problem, c, \"certify\")` on the case's own plant): exact "
        "margins and Ms, ISE by Parseval over 0..inf, the other time-domain metrics from the reference response "
        f"over 0..{problem.horizon_s:g} s sampled every <= 2 ms, the overshoot peak re-sampled 16x finer (each row's `method` column says how it was made).", "",
        "## Findings", "",
    ] + _findings(sdf, df) + [
        "## Summary", "",
        "Shares are over all jobs of a strategy (a job that did not finish counts as neither stable nor feasible); "
        "median/p90/worst over its finished jobs, on the bad side (largest cost, smallest margin). `ratio`: the "
        "strategy's objective over the best feasible objective of the same case.", "",
        _md_table(sdf, ["strategy", "n_jobs", "n_ok", "share_stable", "share_feasible", "objective_median",
                        "objective_p90", "objective_worst", "ratio_median", "ratio_worst"]),
        _md_table(sdf, ["strategy", "gm_db_median", "gm_db_worst", "pm_deg_median", "pm_deg_worst", "ms_worst",
                        "u_peak_setpoint_worst", "overshoot_pct_worst", "settling_time_s_worst", "ise_load_worst"]),
        "All columns: `summary.csv`; every job: `runs.csv` / `runs.parquet`.", "",
        "## Figures", "",
        f"![objective per strategy](figures/{FIGURES[0]})", "",
        f"![GM/PM scatter](figures/{FIGURES[1]})", "",
    ] + _gm_note(stable) + [
        f"![designs on the nominal stability region](figures/{FIGURES[2]})", "",
        f"Stability regions of the nominal plant ({region_note}).", "",
    ]
    if wc is not None:
        lines += [f"![worst case](figures/{FIGURES[3]})", "",
                  f"Worst case: case {wc} (the largest best feasible objective of the study), every strategy's unit "
                  "setpoint step on that plant.", ""]
    bad = df[(df["status"] != "ok").to_numpy(dtype=bool)]
    if len(bad):
        lines += ["## Jobs that did not finish", ""]
        lines += [f"- case {r['case_id']}, `{r['strategy']}`: {r['status']} {r['error']}" for _, r in bad.head(20).iterrows()]
        if len(bad) > 20:
            lines.append(f"- ... and {len(bad) - 20} more (runs.csv)")
        lines.append("")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


__all__ = ["write_report", "worst_case", "FIGURES"]
