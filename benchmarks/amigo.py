"""The AMIGO test batch and Podlubny's FO plant, tuned: min ISE (setpoint) s.t. Ms <= 1.4, kp, ki in [0, 100].

Source of the batch: K. J. Astrom and T. Hagglund, "Revisiting the Ziegler-Nichols step response method for PID
control", J. Process Control 14 (2004) 635-650, Sec. 3, the test batch behind the AMIGO rules (also *Advanced
PID Control*, ISA 2006, Sec. 7.2); the 133 plants, numbered and valued as there (and as issue 12 lists them):

    P1  e^{-s} / (1 + sT)                          T = 0.02 ... 1000 (21 values)
    P2  e^{-s} / (1 + sT)^2                        T = 0.01 ... 500 (21 values)
    P3  1 / ((s + 1)(1 + sT)^2)                    T = 0.005 ... 10 (10 values)
    P4  1 / (s + 1)^n                              n = 3 ... 8
    P5  1 / ((1 + s)(1 + a s)(1 + a^2 s)(1 + a^3 s))  a = 0.1 ... 0.9
    P6  e^{-s L1} / (s (1 + s T1)), T1 + L1 = 1    L1 = 0.01 ... 1
    P7  T e^{-s L1} / ((1 + sT)(1 + s T1)), T1 + L1 = 1   T = 1, 2, 5, 10; L1 = 0.01 ... 1
    P8  (1 - a s) / (s + 1)^3                      a = 0.1 ... 1.1
    P9  1 / ((s + 1)((sT)^2 + 1.4 sT + 1))         T = 0.1 ... 1.0
    FO  1 / (0.8 s^2.2 + 0.5 s^0.9 + 1)            Podlubny (1999), the classic FO benchmark plant

(Until 2026-12-23 this file gave P3 a dead time e^{-s}; the paper's P3 has none.)

Per (plant, family): the default solver's certified ISE, its search evaluations, wall and CPU time, and a slower
global reference (``multistart:LN_COBYLA``); the gap is to the best certified value of the two.

    python -m benchmarks.amigo [--sample]        a sample of every family -> results/benchmarks/amigo.md
    python -m benchmarks.amigo --all [--jobs 2]  all 134 plants -> results/benchmarks/amigo_all.jsonl (one row
                                                 per tune, appended as it completes; a re-run skips the rows
                                                 already there) and its table results/benchmarks/amigo_all.md
    python -m benchmarks.amigo --table           amigo_all.md from the rows so far (e.g. of an interrupted run)
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

MS_MAX = 1.4
_L1 = (0.01, 0.02, 0.05, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0)


def _lag(t: float, power: int = 1) -> str:
    return f"({t:g}*s + 1)" + (f"^{power}" if power > 1 else "")


def batch() -> list[tuple[str, str, str, float]]:
    """(family, label, plant expression without its delay, delay_s) for every plant of the batch."""
    out = []
    for t in (0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1, 1.3, 1.5, 2, 4, 6, 8, 10, 20, 50, 100, 200, 500, 1000):
        out.append(("P1", f"T={t:g}", f"1/{_lag(t)}", 1.0))
    for t in (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1, 1.3, 1.5, 2, 4, 6, 8, 10, 20, 50, 100, 200, 500):
        out.append(("P2", f"T={t:g}", f"1/{_lag(t, 2)}", 1.0))
    for t in (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 2, 5, 10):
        out.append(("P3", f"T={t:g}", f"1/((s + 1)*{_lag(t, 2)})", 0.0))
    for n in (3, 4, 5, 6, 7, 8):
        out.append(("P4", f"n={n}", f"1/(s + 1)^{n}", 0.0))
    for a in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9):
        out.append(("P5", f"a={a:g}", f"1/((s + 1)*{_lag(a)}*{_lag(a ** 2)}*{_lag(a ** 3)})", 0.0))
    for l1 in _L1:
        t1 = 1.0 - l1
        out.append(("P6", f"L1={l1:g}", f"1/(s*{_lag(t1)})" if t1 > 0 else "1/s", l1))
    for t in (1, 2, 5, 10):
        for l1 in _L1:
            t1 = 1.0 - l1
            den = f"{_lag(t)}*{_lag(t1)}" if t1 > 0 else _lag(t)
            out.append(("P7", f"T={t:g},L1={l1:g}", f"{t:g}/({den})", l1))
    for a in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1):
        out.append(("P8", f"a={a:g}", f"(1 - {a:g}*s)/(s + 1)^3", 0.0))
    for t in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0):
        out.append(("P9", f"T={t:g}", f"1/((s + 1)*({t * t:g}*s^2 + {1.4 * t:g}*s + 1))", 0.0))
    out.append(("FO", "Podlubny", "1/(0.8*s^2.2 + 0.5*s^0.9 + 1)", 0.0))
    return out


#: a sample of every family: its ends and one value inside (the --sample benchmark)
SAMPLE = {("P1", "T=0.1"), ("P1", "T=1"), ("P1", "T=1000"), ("P2", "T=0.01"), ("P2", "T=1"), ("P2", "T=500"),
          ("P3", "T=0.005"), ("P3", "T=10"), ("P4", "n=3"), ("P4", "n=8"), ("P5", "a=0.1"), ("P5", "a=0.9"),
          ("P6", "L1=0.01"), ("P6", "L1=1"), ("P7", "T=1,L1=0.1"), ("P7", "T=10,L1=0.9"), ("P8", "a=0.1"),
          ("P8", "a=1.1"), ("P9", "T=0.1"), ("P9", "T=1"), ("FO", "Podlubny")}


def problem(expr: str, delay_s: float, family: str):
    """min ISE s.t. Ms <= 1.4 over kp, ki in [0, 100] (lam in [0.05, 1.95] for an FO-PI)."""
    from autotune.io.problem_file import load_problem_dict

    controller = {"family": family, "kp": [0, 100], "ki": [0, 100]}
    if family == "fopi":
        controller["lam"] = [0.05, 1.95]
    plant = {"expr": expr}
    if delay_s:
        plant["delay_s"] = delay_s
    return load_problem_dict({"schema": "autotune.problem/1", "name": "amigo", "plant": plant,
                              "controller": controller, "objective": {"metric": "ise_setpoint"},
                              "constraints": [{"metric": "ms", "op": "<=", "bound": MS_MAX}]})


def tune_case(fam: str, label: str, expr: str, delay: float, family: str, reference: bool = True) -> dict:
    """One (plant, controller) row: the default solver's certified tune, its wall and CPU time (this process),
    the multistart reference, the gap to the best certified value; an exception is a row with its error."""
    from autotune.tune import tune

    row = {"family": fam, "plant": label, "delay_s": delay, "controller": family, "ise": None, "feasible": False,
           "status": "error", "evaluations": None, "wall_s": None, "cpu_s": None, "design": "",
           "reference": None, "gap_pct": None, "error": None}
    try:
        p = problem(expr, delay, family)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0, c0 = time.perf_counter(), time.process_time()
            r = tune(p)
            row["wall_s"], row["cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
            row.update(ise=_num(r.objective), feasible=bool(r.feasible), status=r.status.value,
                       evaluations=r.evaluations, design=str(r.controller))
            g = tune(p, "multistart:LN_COBYLA") if reference else None
    except Exception as exc:  # an honest row, not a crashed batch
        row["error"] = f"{type(exc).__name__}: {exc}"
        return row
    vals = [x.objective for x in (r, g) if x is not None and x.feasible]
    if g is not None and g.feasible:
        row["reference"] = _num(g.objective)
    if r.feasible and vals:
        row["gap_pct"] = _num(100.0 * (r.objective / min(vals) - 1.0))
    return row


def _num(x: float) -> float | None:
    """A float for JSON (NaN/inf as None)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _f(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _progress(row: dict, out=sys.stdout, prefix: str = "") -> None:
    print(f"{prefix}{row['family']} {row['plant']:16s} {row['controller']:4s} ISE {_f(row['ise'], '.6g')} "
          f"feasible {row['feasible']} evals {row['evaluations']} wall {_f(row['wall_s'], '.2f')} s "
          f"cpu {_f(row['cpu_s'], '.2f')} s ref {_f(row['reference'], '.6g')} gap {_f(row['gap_pct'], '.3f')} %"
          + (f" ERROR {row['error']}" if row["error"] else ""), file=out, flush=True)


def run(cases, reference: bool = True, out=sys.stdout) -> list[dict]:
    rows = []
    for fam, label, expr, delay in cases:
        for family in ("pi", "fopi"):
            rows.append(tune_case(fam, label, expr, delay, family, reference))
            _progress(rows[-1], out)
    return rows


def _key(fam: str, label: str, family: str) -> str:
    return f"{fam}|{label}|{family}"


def interleaved(cases):
    """The cases family by family in turn (P1 first, P2 first, ..., P1 second, ...): a run cut short has
    covered every family."""
    by: dict[str, list] = {}
    for c in cases:
        by.setdefault(c[0], []).append(c)
    out, i = [], 0
    while len(out) < len(cases):
        out += [v[i] for v in by.values() if i < len(v)]
        i += 1
    return out


def read_rows(path: Path) -> list[dict]:
    """The rows of a JSONL file; a line cut off by an interruption is skipped."""
    rows = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return rows


def run_all(path: Path, jobs: int = 2, reference: bool = True, out=sys.stdout) -> list[dict]:
    """Every (plant, controller) of the batch not yet in ``path``, in ``jobs`` loky workers; each row is
    appended to ``path`` as it completes (an interruption loses only the tunes in flight)."""
    done = {_key(r["family"], r["plant"], r["controller"]) for r in read_rows(path)}
    todo = [(c, fam) for c in interleaved(batch()) for fam in ("pi", "fopi") if _key(c[0], c[1], fam) not in done]
    total = len(done) + len(todo)
    print(f"amigo --all: {len(done)} of {total} tunes already in {path}; {len(todo)} to run with {jobs} worker(s)",
          file=out, flush=True)
    if jobs > 1:
        from joblib import Parallel, delayed

        results = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")(
            delayed(tune_case)(*c, fam, reference) for c, fam in todo)
    else:
        results = (tune_case(*c, fam, reference) for c, fam in todo)
    n = len(done)
    code = _code()
    with path.open("a") as f:
        for row in results:
            f.write(json.dumps({**row, "code": code}) + "\n")
            f.flush()
            os.fsync(f.fileno())
            n += 1
            _progress(row, out, f"[{n}/{total}] ")
    return read_rows(path)


def _code() -> str:
    """The short commit hash of the code that runs (rows name it: a resumed batch may span commits)."""
    import subprocess

    try:
        r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parent,
                           capture_output=True, text=True, timeout=5)
        return r.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def table(rows: list[dict], reference: bool, title_note: str = "") -> str:
    lines = [
        "# AMIGO test batch + Podlubny's FO plant: min ISE s.t. Ms <= 1.4, kp, ki in [0, 100] (FO-PI: lam in [0.05, 1.95])",
        "",
        f"{datetime.date.today()} · Python {platform.python_version()} · default solver nlopt:LN_COBYLA; "
        + ("reference multistart:LN_COBYLA" if reference else "no reference run") + title_note,
        "",
        "| family | plant | delay (s) | controller | certified ISE | feasible | gap to best (%) | evaluations | wall (s) "
        "| CPU (s) | design |",
        "|---|---|---:|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        design = r["design"] or (f"error: {r['error']}" if r.get("error") else r["status"])
        lines.append(f"| {r['family']} | {r['plant']} | {r['delay_s']:g} | {r['controller']} | {_f(r['ise'], '.6g')} | "
                     f"{r['feasible']} | {_f(r['gap_pct'], '.3f')} | {_f(r['evaluations'], 'd')} | "
                     f"{_f(r['wall_s'], '.2f')} | {_f(r.get('cpu_s'), '.2f')} | {design} |")
    codes = sorted({r.get("code", "before 2026-12-24 (not recorded)") for r in rows})
    ok = [r for r in rows if r["feasible"]]
    lines += ["", "Rows from runs on: " + ", ".join(
        f"{c} ({sum(1 for r in rows if r.get('code', 'before 2026-12-24 (not recorded)') == c)} tunes)"
        for c in codes) + "."]
    gaps = [r["gap_pct"] for r in ok if r["gap_pct"] is not None]
    lines += ["", f"Certified designs: {len(ok)} of {len(rows)} tunes."]
    errors = [r for r in rows if r.get("error")]
    if errors:
        lines.append(f"Errors (no design, an exception): {len(errors)}.")
    if gaps:
        within = sum(1 for x in gaps if x <= 0.5)
        lines.append(f"Within 0.5 % of the best value found: {within} of {len(gaps)} (worst gap {max(gaps):.3f} %).")
    for what in ("wall_s", "cpu_s"):
        delayed = [r[what] for r in rows if r["delay_s"] > 0 and r.get(what) is not None]
        if delayed:
            med, worst = statistics.median(delayed), max(delayed)
            lines.append(f"Dead-time plants, {'wall' if what == 'wall_s' else 'CPU'} time: median {med:.2f} s, worst "
                         f"{worst:.2f} s per tune over {len(delayed)} tunes (target median <= 2 s, worst <= 10 s: "
                         f"{'met' if med <= 2 and worst <= 10 else 'NOT met'}).")
    evals = [r["evaluations"] for r in rows if r["evaluations"] is not None]
    if evals:
        lines.append(f"Search evaluations per tune: median {statistics.median(evals):g}, worst {max(evals)}.")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--sample", action="store_true", help="a sample of every family (SAMPLE); the default")
    mode.add_argument("--all", action="store_true", help="the whole batch, resumable, into amigo_all.jsonl/.md")
    mode.add_argument("--table", action="store_true", help="only write amigo_all.md from the rows in amigo_all.jsonl")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for --all (loky; default 2)")
    ap.add_argument("--no-reference", action="store_true", help="skip the multistart reference runs")
    a = ap.parse_args(argv)
    out = Path("results/benchmarks")
    out.mkdir(parents=True, exist_ok=True)
    if a.all or a.table:
        rows = run_all(out / "amigo_all.jsonl", a.jobs, not a.no_reference) if a.all else read_rows(out / "amigo_all.jsonl")
        order = {_key(c[0], c[1], fam): 2 * i + j for i, c in enumerate(batch()) for j, fam in enumerate(("pi", "fopi"))}
        rows.sort(key=lambda r: order.get(_key(r["family"], r["plant"], r["controller"]), 1 << 30))
        n_all = 2 * len(batch())
        note = "" if len(rows) >= n_all else f" · partial: {len(rows)} of {n_all} tunes (re-run --all to resume)"
        ref = any(r["reference"] is not None for r in rows)
        text = table(rows, ref, (f" · {a.jobs} worker(s)" if a.all else "") + note)
        (out / "amigo_all.md").write_text(text)
        print(text)
        return 0
    cases = [c for c in batch() if (c[0], c[1]) in SAMPLE]
    rows: list[dict] = []
    for i, case in enumerate(cases, start=1):  # the table is rewritten after each plant: a long run can be read
        rows += run([case], reference=not a.no_reference)
        text = table(rows, not a.no_reference)
        if i < len(cases):
            text += f"\n(partial: {i} of {len(cases)} plants so far)\n"
        (out / "amigo.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
