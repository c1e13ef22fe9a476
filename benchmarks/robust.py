"""Robust tuning on the DC motor with +-20 % on J, b, K, R, L (problems/dc_motor_robust.toml; issue 10).

For FO-PI and PI: the robust design (worst-case ISE over the set of 17, every constraint and stability on
each member) with the refine loop against a verification sample (256 further Latin-hypercube motors of the
box, an independent seed, plus its 32 corners), certified on each plant; next to it the nominal-tuned design
(the seed problem's optimum) certified on the same plants (its worst case, its effort violations) and the
per-plant re-tuned optimum of each set member and of the worst verification plant (the price of robustness).
Times are wall seconds of single runs (``time.perf_counter``): the members and the verification plants are
evaluated in ``--jobs`` worker processes (default 2, :class:`autotune.member_pool.MemberPool`); the first
round's tune is also timed in one process, next to one nominal tune, and must give the same design.

``python -m benchmarks.robust [--members K] [--verify N] [--jobs J]`` writes results/benchmarks/robust.md (the
default run; a smaller run prints its table only).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "robust.md"


def _wall(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def run(members: int | None = None, n_verify: int = 256, families=("fopi", "pi"), log=print, jobs: int = 2) -> dict:
    from autotune.io.plant_set_file import verification_plants
    from autotune.member_pool import MemberPool
    from autotune.io.problem_file import load_problem
    from autotune.problem import PlantSet
    from autotune.robust_tune import verify, tune_robust
    from autotune.tune import tune, with_family

    problem = load_problem(ROOT / "problems" / "dc_motor_robust.toml")
    ps = problem.plant_set
    if members is not None:
        ps = PlantSet(ps.members[:members], ps.labels[:members], ps.aggregate, ps.nominal, ps.box)
        problem = dataclasses.replace(problem, plant_set=ps)
    nominal = dataclasses.replace(problem, plant_set=None)
    plants, labels = verification_plants(ps, n_verify)
    out = {"members": len(ps), "verify": len(plants), "families": {}, "jobs": jobs}
    pool = MemberPool(jobs)
    for fam in families:
        log(f"{fam}: robust tune on {len(ps)} members, refine against {len(plants)} plants ...")
        rr, t_robust = _wall(lambda: tune_robust(problem, plants, labels, refine=True, family=fam, jobs=jobs))
        first, t_first = _wall(lambda: tune(problem, family=fam))  # the tune alone (no verification), 1 process
        first_j, t_first_j = _wall(lambda: tune(problem, family=fam, jobs=jobs))  # and in `jobs` workers
        if first_j.controller != first.controller:
            raise AssertionError(f"{fam}: --jobs {jobs} tuned {first_j.controller}, one process {first.controller}")
        as_max, t_max = _wall(lambda: tune(problem, family=fam, jobs=jobs, worst_case="max"))  # the max in f
        nom, t_nom = _wall(lambda: tune(nominal, family=fam))
        log(f"  robust {rr.result.controller} ({t_robust:.1f} s with verification), nominal {nom.controller}")
        fam_problem = with_family(nominal, fam)
        set_plants = rr.problem.plant_set.members

        def on(plist, c):
            rows = pool.evaluate([dataclasses.replace(fam_problem, plant=g) for g in plist], c, "certify")
            return [ev for ev, _ in rows]

        rob_set, rob_ver = rr.result.certificate.members, on(plants, rr.result.controller)
        nom_set, nom_ver = on(set_plants, nom.controller), on(plants, nom.controller)
        effort = problem.constraint("u_peak_setpoint")

        def eff_bad(evs):
            return sum(1 for e in evs if not e.stable or effort.violation(e.values["u_peak_setpoint"]) > 1e-9)

        worst_i = max(range(len(plants)), key=lambda i: rob_ver[i].objective) if plants else None
        retune_plants = list(set_plants) + ([plants[worst_i]] if worst_i is not None else [])
        log(f"  re-tuning {len(retune_plants)} plants one by one ...")
        own = [tune(dataclasses.replace(fam_problem, plant=g), family=fam) for g in retune_plants]
        rob_on = [e.objective for e in rob_set] + ([rob_ver[worst_i].objective] if worst_i is not None else [])
        prices = [r / o.objective - 1.0 for r, o in zip(rob_on[:len(set_plants)], own) if o.feasible]
        ver2 = verify(problem, nom.controller, plants, labels, pool=pool)
        ver1 = verify(problem, first.controller, plants, labels, pool=pool)  # the 17-member design, before refine
        corner = [lab.startswith("corner") for lab in labels]
        out["families"][fam] = {
            "robust": rr, "t_robust": t_robust, "t_tune": t_first, "t_tune_jobs": t_first_j, "first": first,
            "first_j": first_j,
            "nominal": nom, "t_nominal": t_nom, "as_max": as_max, "t_max": t_max,
            "robust_worst_set": max(e.objective for e in rob_set),
            "robust_worst_verify": max((e.objective for e in rob_ver), default=math.nan),
            "nominal_worst_set": max(e.objective for e in nom_set),
            "nominal_worst_verify": max((e.objective for e in nom_ver), default=math.nan),
            "nominal_effort_bad_set": eff_bad(nom_set),
            "nominal_effort_bad_lhs": eff_bad([e for e, k in zip(nom_ver, corner) if not k]),
            "nominal_effort_bad_corners": eff_bad([e for e, k in zip(nom_ver, corner) if k]),
            "first_bad_lhs": sum(1 for lab, _, _ in ver1.violators if not lab.startswith("corner")),
            "first_bad_corners": sum(1 for lab, _, _ in ver1.violators if lab.startswith("corner")),
            "first_worst": ver1.worst, "n_corners": sum(corner),
            "nominal_infeasible_verify": ver2.violations,
            "retuned_worst_plant": own[-1].objective if worst_i is not None else math.nan,
            "worst_plant": labels[worst_i] if worst_i is not None else "",
            "price_worst_pct": 100 * (rob_on[-1] / own[-1].objective - 1) if worst_i is not None else math.nan,
            "price_mean_pct": 100 * sum(prices) / len(prices) if prices else math.nan,
            "price_max_pct": 100 * max(prices) if prices else math.nan,
            "retuned_infeasible": sum(not o.feasible for o in own),
        }
    pool.close()
    return out


def table(res: dict) -> str:
    n, nv = res["members"], res["verify"]
    lines = [
        f"# Robust tuning: DC motor, +-20 % on J, b, K, R, L ({n} members; verified on {nv} further plants)",
        "",
        f"{datetime.date.today()} · Python {platform.python_version()} · {platform.machine()} · problems/"
        "dc_motor_robust.toml (GM >= 4.5 dB, PM >= 20 deg, peak |u| <= 10/3 on a 15 % step, stability; worst-case "
        "ISE). Verification: 256 Latin-hypercube plants of the box (seed independent of the set's) + its 32 "
        f"corners, each certified exactly (certify fidelity). Wall seconds of one run each; members and verification "
        f"plants in {res['jobs']} worker processes (`--jobs {res['jobs']}`).",
        "",
        "| family | design | C(s) | worst ISE on the set | worst ISE on the verification plants | constraints "
        "on the verification plants | refine rounds | wall s |",
        "|---|---|---|---:|---:|---|---:|---:|",
    ]
    for fam, r in res["families"].items():
        rr = r["robust"]
        v = rr.verification
        lines.append(f"| {fam} | robust (worst, {len(rr.problem.plant_set)} members after refine) | "
                     f"{rr.result.controller} | {r['robust_worst_set']:.6f} | {r['robust_worst_verify']:.6f} | "
                     f"{'no violation' if v is None or v.ok else str(v.violations) + ' plants violate'}; "
                     + ", ".join(f"worst {m} {val:.4g}" for m, (val, _) in (v.worst.items() if v else ())
                                 if m != "objective")
                     + f" | {rr.rounds} | {r['t_robust']:.1f} |")
        lines.append(f"| {fam} | nominal-tuned (seed problem optimum) | {r['nominal'].controller} | "
                     f"{r['nominal_worst_set']:.6f} | {r['nominal_worst_verify']:.6f} | effort limit violated on "
                     f"{r['nominal_effort_bad_set']} of {len(rr.problem.plant_set)} set members, "
                     f"{r['nominal_effort_bad_lhs']} of {nv - r['n_corners']} Latin-hypercube plants and "
                     f"{r['nominal_effort_bad_corners']} of {r['n_corners']} corners "
                     f"({r['nominal_infeasible_verify']} infeasible in all) | - | {r['t_nominal']:.1f} |")
    lines += ["", f"Before refine (the design tuned on the set's {n} members alone), on the same plants:", "",
              "| family | C(s) | violating Latin-hypercube plants | violating corners | worst peak abs(u) there |",
              "|---|---|---:|---:|---:|"]
    for fam, r in res["families"].items():
        lines.append(f"| {fam} | {r['first'].controller} | {r['first_bad_lhs']} of {nv - r['n_corners']} | "
                     f"{r['first_bad_corners']} of {r['n_corners']} | "
                     f"{r['first_worst']['u_peak_setpoint'][0]:.6g} ({r['first_worst']['u_peak_setpoint'][1]}) |")
    lines += ["", "Price of robustness (robust design's ISE over the per-plant re-tuned optimum, each plant certified):",
              "", "| family | worst verification plant | its re-tuned ISE | robust ISE there | price | mean price "
                  "over the set's members | largest over the members |", "|---|---|---:|---:|---:|---:|---:|"]
    for fam, r in res["families"].items():
        lines.append(f"| {fam} | {r['worst_plant']} | {r['retuned_worst_plant']:.6f} | {r['robust_worst_verify']:.6f}"
                     f" | {r['price_worst_pct']:.1f} % | {r['price_mean_pct']:.1f} % | {r['price_max_pct']:.1f} % |")
    j = res["jobs"]
    lines += ["", f"Time of the tune alone (no verification; the same design both ways) next to one nominal tune in the "
                  f"same run (wall s; target: under 30 s with --jobs 2 on 17 members):", "",
              f"| family | members | robust tune, 1 process | robust tune, --jobs {j} | speed-up | nominal tune | "
              f"ratio (--jobs {j} / nominal) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for fam, r in res["families"].items():
        lines.append(f"| {fam} | {n} | {r['t_tune']:.1f} | {r['t_tune_jobs']:.1f} | {r['t_tune'] / r['t_tune_jobs']:.2f}x"
                     f" | {r['t_nominal']:.2f} | {r['t_tune_jobs'] / r['t_nominal']:.1f} |")
    lines += ["", f"The worst case for the local solver (nlopt:LN_COBYLA): as an epigraph (min t s.t. each member's ISE "
                  f"<= t; the default) or as the max over the members in f (tune's worst_case=\"max\"), the tune alone "
                  f"on the 17 members with --jobs {j}:", "",
              "| family | worst case as | C(s) | certified worst ISE | search evaluations | wall s |",
              "|---|---|---|---:|---:|---:|"]
    for fam, r in res["families"].items():
        for how, t, w in (("epigraph", r["first_j"], r["t_tune_jobs"]), ("max in f", r["as_max"], r["t_max"])):
            lines.append(f"| {fam} | {how} | {t.controller} | {t.objective:.10g} | {t.evaluations} | {w:.1f} |")
    notes = []
    for fam, r in res["families"].items():
        for note in r["robust"].notes:
            notes.append(f"- {fam}: {note}")
        if r["retuned_infeasible"]:
            notes.append(f"- {fam}: {r['retuned_infeasible']} re-tuned plant(s) had no certified design (left out "
                         "of the price)")
    if notes:
        lines += ["", "Notes:", ""] + notes
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=None, help="the first K members of the set (development)")
    ap.add_argument("--verify", type=int, default=256)
    ap.add_argument("--family", choices=["fopi", "pi"], default=None)
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for the members and verification plants")
    a = ap.parse_args(argv)
    fams = (a.family,) if a.family else ("fopi", "pi")
    res = run(a.members, a.verify, fams, log=lambda s: print(s, file=sys.stderr, flush=True), jobs=a.jobs)
    text = table(res)
    print(text)
    if a.members is None and a.verify == 256 and a.family is None:
        OUT.parent.mkdir(parents=True, exist_ok=True)
        OUT.write_text(text)
        print(f"wrote {OUT}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
