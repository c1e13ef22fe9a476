"""Batch throughput: jobs per second for 32 DC-motor cases x {fopi, pi, relay_zn_pi} with 1 and 2 workers, and the
32 cases x {fopi, pi} with warm starts (issue 8's target batch: >= 6 tunes per second with 2 workers).

The study is studies/dc_motor_20pct.toml's perturbation (Latin hypercube, seed 7, +-20 % on J, b, K, R, L)
without the nominal case, and three of its strategies. The runs happen in this process one after the other,
each into a fresh run directory, timed from run_study's start to its tables (the report is not drawn). The
two tables must agree to 1e-9 (the same study gives the same table whatever the number of workers). A third
run, with 2 workers, is the batch of issue 8's target: the cases x {fopi, pi} alone (no relay designs), tuned with
``warm_start = "nominal"`` (each tuned once on the nominal plant, every case started there: the batch runner's warm
starts); its optima are compared with the cold ones.

``python -m benchmarks.batch [--cases N]`` writes results/benchmarks/batch.md.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDY = """schema = "autotune.study/1"
name = "bench-batch-{cases}{suffix}"
problem = "{problem}"
[perturbation]
sampling = "latin_hypercube"
cases = {cases}
seed = 7
include_nominal = false
[perturbation.relative]
J = 0.2
b = 0.2
K = 0.2
R = 0.2
L = 0.2
[[strategy]]
name = "fopi"
tune = {{ family = "fopi", solver = "nlopt:LN_COBYLA"{warm} }}
[[strategy]]
name = "pi"
tune = {{ family = "pi"{warm} }}
{relay}"""
RELAY = """[[strategy]]
name = "relay_zn_pi"
relay = { rule = "ziegler_nichols" }
"""
NUMERIC = ("kp", "ki", "lam", "objective", "ise_setpoint", "iae_setpoint", "ise_load", "gm_db", "pm_deg", "ms",
           "u_peak_setpoint", "overshoot_pct", "settling_time_s", "max_violation")


def code_hash() -> str:
    """sha256 of every autotune source file: a change during the benchmark voids its table comparison."""
    import hashlib

    h = hashlib.sha256()
    for f in sorted((ROOT / "autotune").rglob("*.py")):
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def run(cases: int = 32) -> dict:
    import numpy as np

    from autotune.batch import load_study, run_study

    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        tmp = Path(tmp)
        problem = ROOT / "problems" / "dc_motor_table1.toml"
        studies = {}
        for name, warm in (("cold", ""), ("warm", ', warm_start = "nominal"')):
            path = tmp / f"study_{name}.toml"
            cold = name == "cold"   # the warm run: the tunes alone
            path.write_text(STUDY.format(cases=cases, problem=problem, warm=warm, suffix="" if cold else "-warm",
                                         relay=RELAY if cold else ""))
            studies[name] = load_study(path)
        study = studies["cold"]
        n_tunes = len(study.cases) * sum(s.kind == "tune" for s in study.strategies)
        out = {"cases": cases, "jobs": len(study.cases) * len(study.strategies), "tunes": n_tunes}
        tables = {}
        hashes = [code_hash()]
        for workers, jobs, name in ((1, 1, "cold"), (2, 2, "cold"), ("2w", 2, "warm")):   # "2w": the warm run's key
            t0 = time.perf_counter()
            df = run_study(studies[name], tmp / f"run{workers}", jobs=jobs, quiet=True, report=False)
            wall = time.perf_counter() - t0
            n_jobs = len(df)
            tables[workers] = df
            ok = int((df["status"] == "ok").sum())
            out[workers] = {"wall_s": wall, "jobs_per_s": n_jobs / wall, "cases_per_s": cases / wall, "ok": ok,
                            "tunes_per_s": n_tunes / wall,
                            "job_wall_s": {s: float(df[df["strategy"] == s]["wall_s"].median())
                                           if (df["strategy"] == s).any() else math.nan
                                           for s in ("fopi", "pi", "relay_zn_pi")},
                            "nfev": {s: float(df[df["strategy"] == s]["nfev"].median()) for s in ("fopi", "pi")}}
            hashes.append(code_hash())
        out["code_hashes"] = hashes
        a, b = tables[1], tables[2]
        worst, where = 0.0, ""
        for col in NUMERIC:
            x, y = a[col].to_numpy(dtype=float), b[col].to_numpy(dtype=float)
            same = (x == y) | (np.isnan(x) & np.isnan(y))
            if same.all():
                continue
            rel = np.abs(x[~same] - y[~same]) / np.maximum(np.abs(x[~same]), 1.0)  # inf vs finite: inf
            i = int(np.nanargmax(np.where(np.isnan(rel), np.inf, rel)))
            if not rel[i] <= worst:
                worst = float(rel[i]) if rel[i] == rel[i] else math.inf
                row = a[~same].iloc[i]
                where = f"{col} of case {row['case_id']} {row['strategy']}"
        out["max_rel_diff"], out["max_rel_diff_at"] = worst, where
        out["same_status"] = bool((a["status"].to_numpy() == b["status"].to_numpy()).all())
        out["speedup"] = out[1]["wall_s"] / out[2]["wall_s"]
        key = ["case_id", "strategy"]
        both = b[b["strategy"] != "relay_zn_pi"].merge(tables["2w"], on=key, suffixes=("", "_warm"))
        x, y = both["objective"].to_numpy(dtype=float), both["objective_warm"].to_numpy(dtype=float)
        rel = (y - x) / np.maximum(np.abs(x), 1e-300)   # > 0: the warm start's optimum is higher (worse)
        out["warm_rel_diff"] = (float(rel.min()), float(rel.max())) if x.size else (math.nan, math.nan)
        out["warm_feasible_equal"] = bool((both["feasible"].to_numpy() == both["feasible_warm"].to_numpy()).all())
    return out


def table(r: dict) -> str:
    s = r["speedup"]
    c2 = r[2]["cases_per_s"]
    lines = [
        f"# Batch throughput: {r['cases']} DC-motor cases (+-20 %, LHS seed 7) x {{fopi, pi, relay_zn_pi}} = "
        f"{r['jobs']} jobs (a third run: the {r['tunes']} tunes alone, warm-started from the nominal optimum)",
        "",
        f"{datetime.date.today()} · Python {platform.python_version()} · {platform.machine()} · {os.cpu_count()} "
        f"CPUs · load average before the run {r.get('load', 'n/a')} · loky workers, one BLAS thread each",
        "",
        "| workers | wall (s) | jobs/s | cases/s | jobs ok | median job wall s: fopi / pi / relay | tunes/s | "
        "median evaluations: fopi / pi |",
        "|---|---:|---:|---:|---:|---|---:|---|",
    ]
    for w in (1, 2, "2w"):
        x = r[w]
        jw = x["job_wall_s"]
        label = "2, tunes alone, warm starts" if w == "2w" else str(w)
        relay = "-" if jw["relay_zn_pi"] != jw["relay_zn_pi"] else f"{jw['relay_zn_pi']:.2f}"
        lines.append(f"| {label} | {x['wall_s']:.1f} | {x['jobs_per_s']:.3f} | {x['cases_per_s']:.3f} | {x['ok']} | "
                     f"{jw['fopi']:.2f} / {jw['pi']:.2f} / {relay} | {x['tunes_per_s']:.2f} | "
                     f"{x['nfev']['fopi']:.0f} / {x['nfev']['pi']:.0f} |")
    lines += [
        "",
        f"Speed-up from 1 to 2 workers: {s:.2f}x (target >= 1.7x: {'met' if s >= 1.7 else 'NOT met'}).",
        f"Cases (all three strategies) per second with 2 workers: {c2:.3f} (target >= 3: "
        f"{'met' if c2 >= 3 else 'NOT met'}; a case costs one FO-PI tune, one PI tune and one relay design, each "
        "certified, so the target needs each tune well under a second of CPU).",
        f"Tunes per second with 2 workers ({r['tunes']} certified tunes over the run's whole wall time): cold starts "
        f"{r[2]['tunes_per_s']:.2f} (the relay designs' time included), the batch of {r['cases']} motors x "
        f"{{fopi, pi}} alone with warm starts {r['2w']['tunes_per_s']:.2f} (target "
        f">= 6: {'met' if max(r[2]['tunes_per_s'], r['2w']['tunes_per_s']) >= 6 else 'NOT met'}); the warm starts' "
        f"certified optima against the cold ones: (warm - cold) / cold from {r['warm_rel_diff'][0]:.1e} to "
        f"{r['warm_rel_diff'][1]:.1e} (> 0: the warm start ends higher), feasibility "
        f"{'the same' if r['warm_feasible_equal'] else 'DIFFERS'} on every case.",
        f"Same table with 1 and 2 workers: statuses {'equal' if r['same_status'] else 'DIFFER'}, largest relative "
        f"difference of a number {r['max_rel_diff']:.1e}" + (f" ({r['max_rel_diff_at']})" if r["max_rel_diff_at"] else "")
        + f" (target <= 1e-9: "
        f"{'met' if r['max_rel_diff'] <= 1e-9 and r['same_status'] else 'NOT met'}).",
    ]
    try:
        busy = float(str(r.get("load", "0")).split("/")[0]) > (os.cpu_count() or 1)
    except ValueError:
        busy = False
    if busy:
        lines.append(f"The machine was shared (load average {r['load']} on {os.cpu_count()} CPUs): the wall times and the "
                     "speed-up measure the share of the CPUs this run got, which changed between the two runs, as much "
                     "as the code.")
    hs = r.get("code_hashes", [])
    if len(set(hs)) > 1:
        lines.append(f"The autotune sources changed while the benchmark ran (hashes {' -> '.join(hs)}: a shared "
                     "working tree): the two runs did not run the same code, so their comparison is void.")
    return "\n".join(lines) + "\n"


def main(argv=None) -> str:
    p = argparse.ArgumentParser(prog="python -m benchmarks.batch")
    p.add_argument("--cases", type=int, default=32)
    p.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "batch.md"))
    args = p.parse_args(argv)
    load = " / ".join(f"{v:.1f}" for v in os.getloadavg())
    r = run(args.cases)
    r["load"] = load
    text = table(r)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text


if __name__ == "__main__":
    print(main(sys.argv[1:]))
