"""How fast a certified tune is, next to the peer workflow, all measured in the same processes.

Each repeat is a fresh Python process (``python -m benchmarks.tuning_speed --one``: imports done before any
clock starts, then the measurements in a fixed order, JSON on stdout); the table shows the median over the
repeats. Per process:

1. per-evaluation cost by metric at search fidelity, on distinct designs near the FO-PI optimum (so no
   per-design cache answers twice): stability (the certificate's exact test, and the search's route through
   1 + L), margins, Parseval ISE, peak |u| (stepping), the distance to the stability boundary, one whole search
   evaluation as the tuner makes it, the peer workflow's evaluation of the same designs (the same-process
   baseline of that row), and the gradient the plain form states at a point just evaluated (what an SLSQP
   iterate adds);
2. the certificate (``autotune.tune._certify``) of distinct designs near each optimum;
3. ``tune()`` of the seed problem for fopi and pi with each local solver in ``LOCAL`` (the default among
   them), wall time, evaluations, and the time spent in certificates inside the tune;
4. the peer-workflow baseline (:mod:`benchmarks.peer_workflow`) for fopi and pi, and autotune's
   certificate of the baseline's answer.

Apart from these, the CLI's start-up (:func:`startup`): fresh processes doing what ``autotune tune PROBLEM`` does
before ``tune()`` starts (interpreter, imports, argument parsing, the problem file), the bytecode cache filled.

``python -m benchmarks.tuning_speed`` writes results/benchmarks/tuning_speed.md.
"""

from __future__ import annotations

import datetime
import inspect
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

PROBLEM = "problems/dc_motor_table1.toml"
#: the local solvers timed (the default is one of them); the others measured 2-40x slower in tuning.md
LOCAL = ("nlopt:LN_COBYLA", "scipy:SLSQP", "nlopt:LD_SLSQP")
#: autotune's certified optima of the seed problem (results/benchmarks/tuning.md, issue 8)
CERTIFIED_OPTIMUM = {"fopi": 0.160274, "pi": 0.170606}
OPTIMUM_DESIGN = {"fopi": (3.06246, 6.57071, 0.799715), "pi": (3.31779, 8.68507, 1.0)}
TARGET_S = {"fopi": 0.15, "pi": 0.12}
TARGET_EVAL_MS = 1.5
TARGET_CERT_MS = 20.0
TARGET_STARTUP_S = 0.3
#: what ``autotune tune PROBLEM`` runs before ``tune()`` (autotune.cli.commands.cmd_tune), timed by stage
_STARTUP_PROBE = f"""
import json, time
t0 = time.perf_counter()
import numpy
t1 = time.perf_counter()
from autotune.cli import build_parser
build_parser().parse_args(["tune", "{PROBLEM}"])
from autotune.io.jsonout import dumps
from autotune.io.problem_file import load_problem
from autotune.solvers import get_solver
from autotune.tune import tune
load_problem("{PROBLEM}")
get_solver("nlopt:LN_COBYLA").available()
t3 = time.perf_counter()
import sys
scipy_loaded = sorted(m for m in sys.modules if m.split(".")[0] == "scipy")
print(json.dumps({{"numpy_s": t1 - t0, "autotune_s": t3 - t1, "scipy_modules": len(scipy_loaded)}}))
"""
#: this benchmark's first run (2026-12-15 20:56 UTC, load 6-11, commit 5dac403), for the record
BEFORE_CERT = "447 ms fopi, 408 ms pi per certificate (wall)"
REPEATS = 3
N_DESIGNS = 12


def _designs(family: str, n: int = N_DESIGNS):
    from autotune.models.controllers import FOPID

    kp, ki, lam = OPTIMUM_DESIGN[family]
    out = []
    for i in range(n):  # deterministic spread of +-2 % in the gains, +-1 % in lam
        a = (i + 0.5) / n - 0.5
        b = ((7 * i) % n + 0.5) / n - 0.5
        out.append(FOPID(kp=kp * (1 + 0.04 * a), ki=ki * (1 + 0.04 * b),
                         lam=lam if family == "pi" else lam * (1 + 0.02 * (a - b) / 2)))
    return out


def _median_ms(fn, items, cpu: list | None = None, before=None) -> float:
    """Median wall ms of ``fn`` over ``items``; the median CPU ms (this process) appended to ``cpu``; ``before(x)``
    run untimed before each."""
    ts, cs = [], []
    for x in items:
        if before is not None:
            before(x)
        c0, t0 = time.process_time(), time.perf_counter()
        fn(x)
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    if cpu is not None:
        cpu.append(1e3 * statistics.median(cs))
    return 1e3 * statistics.median(ts)


def _per_metric(problem) -> dict:
    from autotune.analysis.margins import margins
    from autotune.analysis.search_ise import search_ise
    from autotune.analysis.stability import closed_loop_stability
    from autotune.evaluation import evaluate, metric_value
    from autotune.models.controllers import loop
    from autotune.evaluation import stability_distance
    from autotune.analysis.nyquist_count import nyquist_verdict
    from benchmarks import peer_workflow as pw

    g = problem.plant
    out = {}
    # each row on its own set of designs, so no row profits from a cache another row filled
    sets = {k: _designs("fopi", N_DESIGNS + 3 * j)[3 * j:] if j else _designs("fopi")
            for j, k in enumerate(("stability", "margins", "ise", "u_peak", "boundary_distance", "search_eval",
                                   "stated_gradient", "search_verdict"))}
    out["stability"] = _median_ms(lambda c: closed_loop_stability(loop(c, g)), sets["stability"])
    out["search_verdict"] = _median_ms(lambda c: nyquist_verdict(loop(c, g)), sets["search_verdict"])
    out["margins"] = _median_ms(lambda c: margins(loop(c, g), sensitivity=False), sets["margins"])
    out["ise"] = _median_ms(lambda c: search_ise(g, c, "setpoint"), sets["ise"])

    def upeak(c):
        m = margins(loop(c, g), sensitivity=False)
        metric_value("u_peak_setpoint", problem, c, m, {}, "search", ("u_peak_setpoint",))

    out["u_peak"] = _median_ms(upeak, sets["u_peak"]) - out["margins"]
    out["boundary_distance"] = _median_ms(lambda c: stability_distance(problem, c, True), sets["boundary_distance"])
    out["search_eval"] = _median_ms(lambda c: (evaluate(problem, c, "search"), stability_distance(problem, c, True)),
                                    sets["search_eval"])
    # the peer workflow's evaluation of the same designs (Oustaloup, python-control, trapezoid ISE): the same-process
    # baseline of the row above
    out["peer_eval"] = _median_ms(lambda c: pw.evaluate(c.kp, c.ki, c.lam), sets["search_eval"])
    # what an SLSQP iterate adds to its evaluation: the gradient the plain form states at the point just evaluated
    import numpy as np

    from autotune.plain_form import compile_problem
    from autotune.tune import with_family

    plain = compile_problem(with_family(problem, "fopi"))
    lo, hi = plain.extras["spec"]["lo"], plain.extras["spec"]["hi"]
    units = [(np.array([c.kp, c.ki, c.lam]) - lo) / (hi - lo) for c in sets["stated_gradient"]]
    out["stated_gradient"] = _median_ms(plain.jac, units, before=plain.g)   # each point evaluated first, as SLSQP
    return out


def one() -> dict:
    """One fresh process's measurements (see the module docstring)."""
    import autotune.tune as at
    from autotune.evaluation import evaluate
    from autotune.io.problem_file import load_problem
    from autotune.models.controllers import FOPID
    from benchmarks import peer_workflow as pw

    from autotune.analysis.threads import single_blas_thread

    problem = load_problem(PROBLEM)
    with single_blas_thread():   # as inside tune(): the BLAS limit set once, not at each metric's call
        per_metric = _per_metric(problem)
    res: dict = {"load_start": os.getloadavg()[0], "per_metric_ms": per_metric, "certificate_ms": {},
                 "certificate_cpu_ms": {}, "tunes": [], "baseline": []}
    for fam in ("fopi", "pi"):
        pf = at.with_family(problem, fam)
        cpu: list = []
        res["certificate_ms"][fam] = _median_ms(lambda c: at._certify(pf, c), _designs(fam), cpu)
        res["certificate_cpu_ms"][fam] = cpu[0]
    real_certify = at._certify
    spent = [0.0, 0]

    def timed_certify(p, c, *rest):   # (the member pool of a plant set, when tune passes one)
        t0 = time.perf_counter()
        try:
            return real_certify(p, c, *rest)
        finally:
            spent[0] += time.perf_counter() - t0
            spent[1] += 1

    at._certify = timed_certify
    try:
        for fam in ("fopi", "pi"):
            for solver in LOCAL:
                spent[:] = [0.0, 0]
                c0, t0 = time.process_time(), time.perf_counter()
                r = at.tune(problem, solver, family=fam)
                wall = time.perf_counter() - t0
                res["tunes"].append({"family": fam, "solver": solver, "wall_s": wall, "nfev": r.nfev,
                                     "cpu_s": time.process_time() - c0,
                                     "ise": r.objective, "feasible": r.feasible, "status": r.status.value,
                                     "certify_s": spent[0], "certificates": spent[1]})
    finally:
        at._certify = real_certify
    for fam in ("fopi", "pi"):
        c0 = time.process_time()
        b = pw.tune(fam)
        b["cpu_s"] = time.process_time() - c0
        ev = evaluate(at.with_family(problem, fam), FOPID(kp=b["kp"], ki=b["ki"], lam=b["lam"]), "certify")
        b.update({"ise_certified": ev.objective, "feasible_certified": ev.feasible,
                  "u_peak_certified": ev.values.get("u_peak_setpoint"), "reasons": list(ev.reasons)})
        res["baseline"].append({k: (float(v) if hasattr(v, "dtype") else v) for k, v in b.items()})
    res["load_end"] = os.getloadavg()[0]
    return res


def run(repeats: int = REPEATS) -> list[dict]:
    """``repeats`` fresh processes, each running :func:`one`."""
    out = []
    env = dict(os.environ, PYTHONPATH=os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for _ in range(repeats):
        p = subprocess.run([sys.executable, "-m", "benchmarks.tuning_speed", "--one"], capture_output=True,
                           text=True, env=env, timeout=600)
        if p.returncode != 0:
            raise RuntimeError(f"benchmark process failed:\n{p.stderr[-3000:]}")
        out.append(json.loads(p.stdout.strip().splitlines()[-1]))
    return out


def startup(repeats: int = REPEATS) -> list[dict]:
    """The CLI's start-up, ``repeats`` fresh processes (after one that fills the bytecode cache, as a user's Python
    does by default; this benchmark lets it even where the environment says PYTHONDONTWRITEBYTECODE): wall (the
    whole child, interpreter included), CPU (the child's, from the parent's rusage) and the probe's stages."""
    import resource

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", "")
    out = []
    for i in range(repeats + 1):
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-c", _STARTUP_PROBE], capture_output=True, text=True, env=env,
                           timeout=120)
        wall = time.perf_counter() - t0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if p.returncode != 0:
            raise RuntimeError(f"start-up probe failed:\n{p.stderr[-3000:]}")
        if i:   # the first fills the bytecode cache
            out.append({"wall_s": wall, "load": os.getloadavg()[0],
                        "cpu_s": (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime),
                        **json.loads(p.stdout.strip().splitlines()[-1])})
    return out


def startup_table(rows: list[dict]) -> list[str]:
    wall = _med([r["wall_s"] for r in rows])
    loads = [r["load"] for r in rows]
    return ["", "## CLI start-up (a fresh process up to `tune()`: interpreter, imports, arguments, the problem file)",
            "", "| median wall (s) | median CPU (s) | of it numpy (wall s) | autotune and the rest | scipy modules "
            "loaded | target (wall) |",
            "|---:|---:|---:|---:|---:|---|",
            f"| {wall:.3f} | {_med([r['cpu_s'] for r in rows]):.3f} | {_med([r['numpy_s'] for r in rows]):.3f} | "
            f"{_med([r['autotune_s'] for r in rows]):.3f} | {max(r['scipy_modules'] for r in rows)} | "
            f"<= {TARGET_STARTUP_S:g} s: {'met' if wall <= TARGET_STARTUP_S else 'NOT met'} |",
            "", f"Median of {len(rows)} processes with the bytecode cache filled, 1-min load {min(loads):.2f}-"
            f"{max(loads):.2f}. Not imported on this path: scipy (none of its modules: the tune of the seed problem "
            "needs none either, a test says so), cvxpy, casadi, matplotlib, python-control. Until 11c5d1e this path "
            "imported scipy.linalg, .fft, .special and .ndimage: 0.29 s of the 0.62 s for the first three alone."]


def _med(xs):
    return statistics.median(xs)


def table(runs: list[dict], total_s: float, starts: list[dict] | None = None) -> str:
    from autotune.tune import tune

    default = inspect.signature(tune).parameters["solver"].default
    n = len(runs)
    loads = [x["load_start"] for x in runs] + [x["load_end"] for x in runs]
    lines = [
        "# Certified tuning speed on the seed problem, next to the peer workflow (same processes)",
        "",
        f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC · Python {platform.python_version()} · "
        f"{platform.machine()} · {os.cpu_count()} cores · median of {n} fresh processes · "
        f"1-min load average {min(loads):.2f}-{max(loads):.2f} during the runs (shared machine) · "
        f"benchmark total {total_s:.0f} s",
        "",
        f"Problem `{PROBLEM}`: min ISE (setpoint, 0..inf) s.t. GM >= 4.5 dB both ways, PM >= 20 deg, "
        "peak |u| of the unit setpoint step <= 10/3, closed-loop stability.",
        "",
        "## Per search evaluation, by metric (FO-PI designs near the optimum, ms)",
        "",
        "| metric | median ms |",
        "|---|---:|",
    ]
    names = {"stability": "closed-loop stability, the exact test (winding of Q = D + N; the certificate's)",
             "search_verdict": "closed-loop stability, the search's route (1 + L over the roots of Im(N conj D), "
                               "which the margins then reuse)",
             "margins": "margins (all crossings)",
             "ise": "ISE (Parseval, search quadrature on the plant's cached grid)", "u_peak": "peak |u| (stepping, search grid)",
             "boundary_distance": "distance to the stability boundary", "search_eval": "one whole search evaluation",
             "stated_gradient": "the stated gradient at a point just evaluated (an SLSQP iterate's second part; by "
                                "forward differences: three more evaluations)",
             "peer_eval": "peer workflow: one evaluation of the same designs (Oustaloup N = 5, python-control "
                          "margins, two forced_response runs on 0..20 s, trapezoid ISE)"}
    for k, label in names.items():
        vals = [x["per_metric_ms"][k] for x in runs if k in x["per_metric_ms"]]
        if vals:
            lines.append(f"| {label} | {_med(vals):.2f} |")
    ev = _med([x["per_metric_ms"]["search_eval"] for x in runs])
    per_run = ", ".join(f"{x['per_metric_ms']['search_eval']:.2f}" for x in runs)
    lines += ["", f"One whole search evaluation: {ev:.2f} ms (median of the processes' medians; each process: "
              f"{per_run} ms); target <= {TARGET_EVAL_MS:g} ms: {'met' if ev <= TARGET_EVAL_MS else 'NOT met'}."]
    if all("peer_eval" in x["per_metric_ms"] for x in runs):
        ratios = [x["per_metric_ms"]["peer_eval"] / x["per_metric_ms"]["search_eval"] for x in runs]
        lines[-1] += (f" The peer workflow's (approximate) evaluation of the same designs in the same processes "
                      f"costs {_med(ratios):.1f}x as much ({min(ratios):.1f}-{max(ratios):.1f}x across the "
                      "processes). The milliseconds follow this shared machine's state: the same code measured "
                      "1.3-2.4 ms a search evaluation within one hour of 2026-12-25, at 1-min load averages under 1.5.")
    lines += ["", "## Certificate (`_certify`: exact analysis, reference response of u, certified ISE)", "",
              "| family | median wall ms per certificate | median CPU ms | target (wall) |", "|---|---:|---:|---|"]
    for fam in ("fopi", "pi"):
        ms = _med([x["certificate_ms"][fam] for x in runs])
        cpu = _med([x.get("certificate_cpu_ms", {}).get(fam, math.nan) for x in runs])
        lines.append(f"| {fam} | {ms:.1f} | {cpu:.1f} | <= {TARGET_CERT_MS:g} ms: "
                     f"{'met' if ms <= TARGET_CERT_MS else 'NOT met'} |")
    lines.append(f"\nBefore issue 8's certificate work: {BEFORE_CERT} (the dense 10,001-point reference of u and "
                 "quad for the ISE).")
    lines += ["", "## tune() of the seed problem", "",
              "| family | solver | certified ISE | feasible | evaluations | median wall (s) | median CPU (s) | "
              "of it certificates (wall s, count) |",
              "|---|---|---:|---|---:|---:|---:|---:|"]
    best = {}
    for fam in ("fopi", "pi"):
        for solver in LOCAL:
            rows = [t for x in runs for t in x["tunes"] if t["family"] == fam and t["solver"] == solver]
            wall = _med([t["wall_s"] for t in rows])
            r = rows[-1]
            tag = " (default)" if solver == default else ""
            lines.append(f"| {fam} | {solver}{tag} | {r['ise']:.8f} | {r['feasible']} | {r['nfev']} | {wall:.3f} | "
                         f"{_med([t.get('cpu_s', math.nan) for t in rows]):.3f} | "
                         f"{_med([t['certify_s'] for t in rows]):.3f}, {r['certificates']} |")
            ok = all(t["feasible"] and abs(t["ise"] / CERTIFIED_OPTIMUM[fam] - 1) < 1e-5 for t in rows)
            if ok and (fam not in best or wall < best[fam][1]):
                best[fam] = (solver, wall)
    lines += ["", "## Peer-workflow baseline (Oustaloup N = 5 on 1e-3..1e3 rad/s, python-control margins and "
              "forced_response, trapezoid ISE on 0..20 s at 0.01 s, scipy SLSQP, same constraints)", "",
              "| family | wall (s) | CPU (s) | evaluations | its ISE | its error vs the certified optimum | "
              "certified ISE of its design | its peak abs u | certified peak abs u | feasible by the certificate |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    base = {}
    for fam in ("fopi", "pi"):
        rows = [b for x in runs for b in x["baseline"] if b["family"] == fam]
        wall = _med([b["wall_s"] for b in rows])
        b = rows[-1]
        base[fam] = (wall, b)
        err = 100 * (b["ise_claimed"] / CERTIFIED_OPTIMUM[fam] - 1)
        cerr = 100 * (b["ise_certified"] / CERTIFIED_OPTIMUM[fam] - 1)
        lines.append(f"| {fam} | {wall:.2f} | {_med([x.get('cpu_s', math.nan) for x in rows]):.2f} | {b['nfev']} | "
                     f"{b['ise_claimed']:.6f} | {err:+.3f} % | {b['ise_certified']:.6f} ({cerr:+.3f} %) | "
                     f"{b['u_peak_claimed']:.6f} | {b['u_peak_certified']:.6f} | "
                     f"{b['feasible_certified']}{'' if b['feasible_certified'] else ': ' + '; '.join(b['reasons'])} |")
    lines += ["", "## Against the targets", ""]
    for fam in ("fopi", "pi"):
        if fam not in best:
            lines.append(f"- {fam}: no local solver reached the certified optimum in every repeat")
            continue
        solver, wall = best[fam]
        dwall = _med([t["wall_s"] for x in runs for t in x["tunes"] if t["family"] == fam and t["solver"] == default])
        bwall, b = base[fam]
        lines.append(
            f"- {fam}: default solver {dwall:.3f} s, fastest local ({solver}) {wall:.3f} s; target "
            f"<= {TARGET_S[fam]:g} s inside tune(): {'met' if wall <= TARGET_S[fam] else 'NOT met'}. "
            f"Baseline {bwall:.2f} s, {bwall / wall:.2f}x the fastest local tune's time "
            f"({bwall / dwall:.2f}x the default's; target >= 5x: {'met' if bwall / wall >= 5 else 'NOT met'}); "
            f"the baseline's own ISE is {abs(b['ise_claimed'] / CERTIFIED_OPTIMUM[fam] - 1):.1e} relative off the "
            f"certified optimum, its design is {'feasible' if b['feasible_certified'] else 'NOT feasible'} by the "
            f"certificate (certified ISE {b['ise_certified']:.6f}).")
    if starts:
        lines += startup_table(starts)
    lines += ["", "Wall times are what a user on this shared machine saw; CPU times (this process) are the load-"
              "independent cost. Per-metric rows are measured one metric at a time on distinct designs (they "
              "share no cache); "
              "the whole search evaluation shares work between metrics, so the rows need not add up. The first "
              "tune in each process pays the plant's cached kernels."]
    return "\n".join(lines) + "\n"


def main(repeats: int = REPEATS) -> str:
    t0 = time.perf_counter()
    runs = run(repeats)
    starts = startup(repeats)
    text = table(runs, time.perf_counter() - t0, starts)
    out = Path("results/benchmarks")
    out.mkdir(parents=True, exist_ok=True)
    (out / "tuning_speed.md").write_text(text)
    return text


if __name__ == "__main__":
    if "--one" in sys.argv:
        os.environ.setdefault("MPLBACKEND", "Agg")
        print(json.dumps(one(), default=str))
    else:
        print(main(int(sys.argv[1]) if len(sys.argv) > 1 else REPEATS))
