"""The ``autotune`` command: ``analyze``, ``simulate``, ``sbl``, ``relay``, ``tune``, ``solvers``, ``demo``.

The contract (every subcommand):

- **exit 0**: the answer on stdout. Warnings raised while computing it (numpy, scipy,
  autotune's own :class:`~autotune.errors.AccuracyWarning`) are collected and shown as
  one line each on stderr, ``autotune: warning: <Category>: <message>`` (distinct ones,
  at most ``autotune.io.cli_args.MAX_WARNINGS``); nothing else reaches stderr.
- **exit 2**: bad input. ONE line on stderr, ``autotune: error: ...``, naming the option
  (argparse types reject NaN, inf and out-of-range numbers with the option's name), the
  problem file and key path, or the output file. Raised as
  :class:`~autotune.errors.AutotuneError` (and ``OSError`` for files).
- **exit 3**: an internal error (a bug: any other exception, including RecursionError,
  FloatingPointError and MemoryError). ONE line,
  ``autotune: error: internal error in <command>: <Type>: <message> (please report)``;
  set ``AUTOTUNE_DEBUG=1`` for the traceback. A plain ``ValueError`` from numpy/scipy is
  such an internal error, not an input error: input checks raise typed errors.

Never a traceback on stderr without ``AUTOTUNE_DEBUG``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import warnings
from pathlib import Path

from autotune.errors import AnalysisError, AutotuneError
from autotune.io.cli_args import MIN_ORDER, ORDER, gain, integer, in_range, nonnegative, one_line, positive, real, solver_name, warning_lines

EXIT_OK, EXIT_INPUT, EXIT_INTERNAL = 0, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        self.exit(EXIT_INPUT, f"autotune: error: {' '.join(str(message).split())}\n")

    def _get_values(self, action, arg_strings):
        # argparse drops a lone "--" value (``--lam=--``) and hands the option an empty list, bypassing its type
        if action.option_strings and action.nargs is None and list(arg_strings) == ["--"]:
            self.error(f"argument {'/'.join(action.option_strings)}: expected one value, got '--'")
        return super()._get_values(action, arg_strings)


def _controller(args, problem):
    from autotune.models.controllers import FOPID

    lam = 1.0 if args.lam is None else args.lam
    if problem.design.family == "pi" and args.lam not in (None, 1.0):
        raise AutotuneError(f"problem {problem.name!r} is family 'pi' (lam = 1); --lam {args.lam:g} contradicts it")
    return FOPID(args.kp, args.ki, lam, args.kd, args.mu)


def _print_margins_table(rows) -> None:
    print(f"{'design':<34} {'plant':<9} {'GM dB':>7} {'PM deg':>8} {'w_gc rad/s':>11} {'Ms':>7} {'DM s':>7} {'stable':>6}")
    for label, plant_name, a in rows:
        m = a.margins
        print(f"{label:<34} {plant_name:<9} {m.gm_db:>7.4g} {m.pm_deg:>8.3f} {m.wgc_rad_s or math.nan:>11.5f} "
              f"{m.ms:>7.4f} {m.delay_margin_s:>7.4f} {str(a.stability.stable):>6}")


def _some(ws, shown: int = 12) -> str:
    """A crossover list for a terminal: the first ``shown`` (the JSON output has them all)."""
    head = ", ".join(f"{w:.10g}" for w in ws[:shown])
    return f"[{head}" + (f", ... {len(ws) - shown} more (--json lists all)]" if len(ws) > shown else "]")


def cmd_analyze(args) -> int:
    from autotune.analysis.loop_analysis import analyze_loop
    from autotune.io.jsonout import dumps
    from autotune.io.problem_file import load_problem

    problem = load_problem(args.problem)
    ctrl = _controller(args, problem)
    a = analyze_loop(problem.plant, ctrl)
    if args.bode or args.nyquist or args.wplane:
        from autotune import plots

        title = f"{problem.name}: C = {ctrl}"
        if args.bode:
            plots.plot_bode(a.loop, args.bode, a.margins, title)
        if args.nyquist:
            plots.plot_nyquist(a.loop, args.nyquist, a.margins, title)
        if args.wplane:
            if a.matignon is None:
                raise AutotuneError("--wplane needs commensurate orders without dead time (Matignon's test)")
            plots.plot_wplane(a.matignon, args.wplane, title)
    metrics, metrics_error = None, None
    if not args.no_metrics:
        from autotune.analysis.metrics import loop_metrics
        from autotune.errors import AnalysisError

        if a.stability.stable:
            try:
                metrics = loop_metrics(problem.plant, ctrl, horizon_s=args.horizon, dt_s=args.dt).as_dict()
            except AnalysisError as exc:  # the margins stand; say why the metrics do not
                metrics_error = " ".join(str(exc).split())
                warnings.warn(f"metrics not computed: {metrics_error}", RuntimeWarning)
    if args.json:
        out = {"problem": problem.name, "plant_source": problem.plant_source, **a.as_dict(), "metrics": metrics}
        if metrics_error:
            out["metrics_error"] = metrics_error
        print(dumps(out))
        return 0
    m = a.margins
    print(f"problem   {problem.name}  ({problem.plant_source})")
    print(f"plant     G(s) = {problem.plant}")
    print(f"controller C(s) = {ctrl}")
    print(f"GM        {m.gm_db:.6g} dB (abs {m.gm_abs:.6g}) at {m.wpc_rad_s} rad/s; phase crossovers {_some(m.phase_crossovers_rad_s)}")
    print(f"PM        {m.pm_deg:.6g} deg at {m.wgc_rad_s} rad/s; gain crossovers {_some(m.gain_crossovers_rad_s)}")
    print(f"Ms        {m.ms:.6g} at {m.wms_rad_s} rad/s; delay margin {m.delay_margin_s:.6g} s")
    v = a.stability
    print(f"stability {v.summary} ({v.method})")
    if a.matignon is not None:
        r = a.matignon
        print(f"Matignon  w = s^(1/{r.m}): min |arg w| = {r.min_abs_arg_rad:.6g} rad vs pi/(2m) = {r.threshold_rad:.6g}: "
              f"{'stable' if r.stable else 'unstable'}")
    for note in m.notes + v.notes:
        print(f"note      {note}")
    if metrics is not None:
        print(f"ISE       setpoint {metrics['ise_setpoint']:.8g}, load {metrics['ise_load']:.8g} (0..inf, Parseval)")
        print(f"IAE       setpoint {metrics['iae_setpoint']:.6g}, load {metrics['iae_load']:.6g} (0..{args.horizon:g} s)")
        print(f"step      overshoot {metrics['overshoot_pct']:.4g} %, rise {metrics['rise_time_s']:.4g} s, "
              f"settling (2 %) {metrics['settling_time_s']:.4g} s, peak |u| {metrics['u_peak_setpoint']:.6g}")
    elif metrics_error:
        print(f"metrics   none: {metrics_error}")
    elif not args.no_metrics:
        print("metrics   none: the closed loop is unstable")
    return 0


def cmd_simulate(args) -> int:
    import numpy as np

    from autotune.analysis.simulate import simulate
    from autotune.io.problem_file import load_problem

    problem = load_problem(args.problem)
    ctrl = _controller(args, problem)
    sat = None
    if args.u_min is not None or args.u_max is not None:
        sat = (args.u_min if args.u_min is not None else -math.inf, args.u_max if args.u_max is not None else math.inf)
        if not all(map(math.isfinite, sat)):
            raise AutotuneError("give both --u-min and --u-max for a saturated actuator")
    from autotune.analysis.timeresp import GROWTH_NOTE, grid_steps

    n_steps, exact = grid_steps(args.t_final, args.dt)   # the step cap is checked here, before any work
    if not exact:  # the CSV's grid is exactly 0, dt, ..., t-final: refuse a grid that would stop short or run past
        raise AutotuneError(f"--t-final {args.t_final:g} is not a multiple of --dt {args.dt:g} "
                            f"({args.t_final / args.dt:.6g} steps): choose --dt = --t-final / N, e.g. "
                            f"{args.t_final / n_steps:.6g}")
    resp = simulate(problem.plant, ctrl, args.input, args.t_final, args.dt, args.method, sat, args.anti_windup)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    header = f"t_s,r,y,u,e  # {problem.name}; C = {ctrl}; {args.input} step; {resp.method}"
    np.savetxt(out, np.column_stack([resp.t_s, resp.r, resp.y, resp.u, resp.e]), delimiter=",",
               header="t_s,r,y,u,e", comments="", fmt="%.12g")
    print(f"wrote {out} ({len(resp.t_s)} rows): {header}")
    if resp.approximation:
        print(f"note: {resp.approximation}")
    for note in resp.notes:  # an unstable loop: the finite samples are written, the growth said on stderr
        if note.startswith(GROWTH_NOTE):
            print(f"autotune: warning: {note}", file=sys.stderr)
        else:
            print(f"note: {note}")
    if args.plot:
        from autotune import plots

        plots.plot_response(resp, args.plot, f"{problem.name}: C = {ctrl}, {args.input} step")
        print(f"wrote {args.plot}")
    return 0


def cmd_relay(args) -> int:

    from autotune.analysis.relay import RelaySettings, relay_test
    from autotune.io.jsonout import dumps
    from autotune.io.problem_file import load_problem

    problem = load_problem(args.problem)
    values = dict(problem.relay)
    for key in ("high", "low", "switch_on", "switch_off", "t_final_s", "sample_time_s", "bias", "noise_std"):
        v = getattr(args, key)
        if v is not None:
            values[key] = v
    settings = RelaySettings(**values)  # the problem file checked seed is an integer; never truncate it here
    result = relay_test(problem.plant, settings)
    if args.plot:
        from autotune import plots

        plots.plot_relay(result, args.plot, f"{problem.name}: relay {settings.low:g}/{settings.high:g}, "
                                            f"on below {settings.switch_on:g}, off above {settings.switch_off:g}")
    if args.json:
        print(dumps({"problem": problem.name, **result.as_dict()}))
        return 0
    _print_relay(problem.name, result)
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _print_relay(name, r) -> None:
    s = r.settings
    print(f"relay test on {name}: output {s.low:g}/{s.high:g} (h = {s.h:g}), switch on below {s.switch_on:g}, "
          f"off above {s.switch_off:g}" + (f", sampled every {s.sample_time_s:g} s" if s.sample_time_s else ""))
    print(f"  {'converged' if r.converged else 'NOT converged'}: {r.reason}")
    if r.converged:
        print(f"  a = {r.a:.6g}, Pu = {r.pu_s:.6g} s, Ku = 4h/(pi a) = {r.ku:.6g}, "
              f"Ku (hysteresis-corrected) = {r.ku_corrected:.6g}")
        for name_, c in r.pi_rules.items():
            print(f"  {name_:<18} Kc = {c.kp:.6g}, Ki = {c.ki:.6g}")
    for note in r.notes:
        print(f"  note: {note}")
    print(f"  method: {r.method}")


def cmd_tune(args) -> int:
    from autotune.io.jsonout import dumps
    from autotune.io.problem_file import load_problem
    from autotune.tune import tune

    from autotune.solvers import get_solver

    problem = load_problem(args.problem)
    if problem.objective is None:
        raise AutotuneError(f"{args.problem}: no [objective] to minimise (add [objective] metric = \"ise_setpoint\")")
    for opt, name in (("--solver", args.solver), ("--polish", args.polish)):
        if name is not None and not get_solver(name).available():
            raise AutotuneError(f"{opt} {name}: not installed (pip install {get_solver(name).library})")
    r = tune(problem, args.solver, args.family, args.seed, args.starts, polish=args.polish)
    if args.plot:
        _plot_tuning(problem, r, args.plot)
    if args.json:
        print(dumps(r.as_dict(problem.objective)))
        return 0
    ev = r.certificate
    print(f"problem {problem.name}: minimise {problem.objective} s.t. " + ", ".join(map(str, problem.constraints))
          + f", closed-loop stability; family {r.family}; solver {r.solver}")
    print(f"  controller  C(s) = {r.controller}")
    print(f"  certified   {problem.objective} = {ev.objective:.8g}; feasible {ev.feasible} "
          f"(max violation {ev.max_violation:.3g}); stable {ev.stable}")
    for k, g in zip(problem.constraints, ev.g):
        print(f"    {str(k):<28} value {ev.values.get(k.metric, float('nan')):.6g}  (g = {g:.3g})")
    print(f"  active      {', '.join(r.active_constraints) or 'none'}")
    print(f"  at bound    {', '.join(r.at_bound) or 'none'}")
    for note in r.runaway + r.notes:
        print(f"  NOTE        {note}")
    print(f"  solver      status {r.status.value}, {r.nfev} evaluations, {r.wall_s:.2f} s")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _plot_tuning(problem, r, path) -> None:
    from autotune import plots
    from autotune.analysis.sbl import MarginSpec, stability_region
    from autotune.analysis.simulate import simulate

    c = r.controller
    gm, pm = (getattr(problem.constraint(k), "bound", 0.0) for k in ("gm_db", "pm_deg"))
    kp_range = (min(-1.0, -0.2 * abs(c.kp)), max(2.0 * c.kp, 1.0))
    ki_range = (-0.05 * max(2.0 * c.ki, 1.0), max(2.0 * c.ki, 1.0))
    region = stability_region(problem.plant, c.lam if 0 < c.lam < 2 else 1.0, kp_range, ki_range,
                              spec=MarginSpec(gm, pm) if (gm or pm) else None, resolution=200)
    limit = getattr(problem.constraint("u_peak_setpoint"), "bound", None)
    from autotune.analysis.metrics import metric_step_s  # 1 ms, or finer where the loop's fastest mode needs it

    h = metric_step_s(problem.plant, c, problem.horizon_s, 1e-3)
    plots.plot_tuning(region, simulate(problem.plant, c, "setpoint", problem.horizon_s, h), c.kp, c.ki, path,
                      f"{problem.name}: {r.family} C(s) = {c}, ISE {r.objective:.6g} ({r.solver})", limit)


def cmd_solvers(args) -> int:
    from autotune.io.jsonout import dumps
    from autotune.solvers import list_solvers

    rows = list_solvers()
    if args.json:
        print(dumps(rows))
        return 0
    for r in rows:
        kind = "exact" if r["exact_formulation"] else "surrogate"
        print(f"{r['name']:<32} {'installed' if r['installed'] else 'NOT installed':<14} {kind:<9} "
              f"{', '.join(r['capabilities'])}")
    return 0


def _window(args, problem, lam):
    """Plot window: explicit ranges, else the design bounds widened to show the curve's start."""
    from autotune.analysis.sbl import complex_root_boundary

    for opt, rng in (("--kp-range", args.kp_range), ("--ki-range", args.ki_range)):
        if rng and not rng[0] < rng[1]:
            raise AutotuneError(f"{opt}: LO must be < HI, got {rng[0]:g} {rng[1]:g}")
    if args.kp_range and args.ki_range:
        return tuple(args.kp_range), tuple(args.ki_range)
    kp_lo, kp_hi = problem.design.bound_of("kp")
    ki_lo, ki_hi = problem.design.bound_of("ki")
    kp0, _ = complex_root_boundary(problem.plant, lam, [1e-9])
    start = float(kp0[0]) if math.isfinite(kp0[0]) else kp_lo
    kp_range = tuple(args.kp_range) if args.kp_range else (min(kp_lo, start - 0.1 * abs(start) - 0.5), kp_hi)
    ki_range = tuple(args.ki_range) if args.ki_range else (min(ki_lo, 0.0) - 0.05 * (ki_hi - ki_lo), ki_hi)
    return kp_range, ki_range


def _thin(c, kp_range, ki_range, max_points=400):
    import numpy as np

    (k0, k1), (i0, i1) = kp_range, ki_range
    inside = (c.kp >= k0) & (c.kp <= k1) & (c.ki >= i0) & (c.ki <= i1)
    if c.kind != "complex-root":
        return {"kind": c.kind, "kp": c.kp, "ki": c.ki}
    idx = np.nonzero(inside | np.roll(inside, 1) | np.roll(inside, -1))[0]
    if idx.size > max_points:
        idx = idx[np.linspace(0, idx.size - 1, max_points).astype(int)]
    return {"kind": c.kind, "w_rad_s": c.w_rad_s[idx], "kp": c.kp[idx], "ki": c.ki[idx]}


def cmd_sbl(args) -> int:
    from autotune.analysis.sbl import MarginSpec, stability_region
    from autotune.io.jsonout import dumps
    from autotune.io.problem_file import load_problem

    problem = load_problem(args.problem)
    gm = args.gm_db if args.gm_db is not None else getattr(problem.constraint("gm_db"), "bound", 0.0)
    pm = args.pm_deg if args.pm_deg is not None else getattr(problem.constraint("pm_deg"), "bound", 0.0)
    spec = MarginSpec(gm, pm) if (gm or pm) else None
    kp_range, ki_range = _window(args, problem, args.lam)
    reg = stability_region(problem.plant, args.lam, kp_range, ki_range, spec=spec, resolution=args.resolution)
    if args.plot:
        from autotune import plots

        plots.plot_regions([reg], args.plot, title=f"{problem.name}: C = Kp + Ki/s^{args.lam:g}")
    if args.json:
        out = {
            "problem": problem.name,
            "lam": args.lam,
            "spec": None if spec is None else {"gm_db_min": spec.gm_db_min, "pm_deg_min": spec.pm_deg_min},
            "kp_range": kp_range, "ki_range": ki_range,
            "boundaries": [
                {"tester": {"gain_abs": t.gain_abs, "phase_deg": t.phase_deg},
                 "curves": [_thin(c, kp_range, ki_range) for c in cs]}
                for t, cs in reg.curves
            ],
            "cells": [{"index": c.index, "inside": c.inside, "rhp_poles": c.rhp_poles,
                       "test_point": {"kp": c.test_point[0], "ki": c.test_point[1]},
                       "area_fraction": c.area_fraction} for c in reg.cells],
            "inside_area_fraction": float(reg.inside_mask().mean()),
        }
        print(dumps(out))
        return 0
    print(f"problem {problem.name}, lam = {args.lam:g}, window Kp {kp_range}, Ki {ki_range}")
    if spec:
        print(f"spec: GM >= {spec.gm_db_min:g} dB, PM >= {spec.pm_deg_min:g} deg (gain-phase margin tester)")
    for c in sorted(reg.cells, key=lambda c: -c.area_fraction):
        print(f"  cell {c.index:3d}: {'INSIDE ' if c.inside else 'outside'} rhp_poles={c.rhp_poles} "
              f"test point ({c.test_point[0]:.4g}, {c.test_point[1]:.4g}), {100 * c.area_fraction:.2f} % of window")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def cmd_demo(args) -> int:
    from autotune.analysis.loop_analysis import analyze_loop
    from autotune.analysis.sbl import MarginSpec, stability_region
    from autotune import plots
    from autotune.models import eq9_plant, fopi, pi, table1_plant

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    designs = [("seed FO-PI 2.5732 + 1.45204/s^1.2", fopi(2.5732, 1.45204, 1.2)),
               ("seed relay-ZN PI 1.431 + 0.72/s", pi(1.431, 0.72))]
    plants = [("Table I", table1_plant()), ("eq. 9", eq9_plant())]
    print("Exact margins and stability of the seed's two designs (unity negative feedback)")
    print("Table I plant: 1.01051/(0.00102494 s^2 + 1.36723 s + 1); eq. 9 as printed: 1.01/(0.0021025 s^2 + 1.367 s + 1)")
    rows, analyses = [], {}
    for dl, c in designs:
        for pl, g in plants:
            a = analyze_loop(g, c)
            analyses[(dl, pl)] = a
            rows.append((dl, pl, a))
    _print_margins_table(rows)
    fo = analyses[(designs[0][0], "Table I")]
    r = fo.matignon
    print(f"\nMatignon (FO-PI, Table I): w = s^(1/{r.m}), polynomial degree {len(r.coefficients) - 1}, "
          f"min |arg w| = {r.min_abs_arg_rad:.5f} rad > pi/{2 * r.m} = {r.threshold_rad:.5f}: "
          f"{'stable' if r.stable else 'unstable'}; dominant poles "
          + ", ".join(f"{p.real:.4f}{p.imag:+.4f}j" for p in sorted(r.poles_s, key=abs)[:2]))
    print("\nThe seed claims GM 4.5 dB / PM 20 deg for its FO-PI; exactly, it has PM "
          f"{fo.margins.pm_deg:.1f} deg and no phase crossover (GM = inf): the claim does not reproduce.")
    spec = MarginSpec(4.5, 20.0)
    lams = (0.2, 0.6, 1.0, 1.2, 1.4, 1.8)
    regions = [stability_region(table1_plant(), lam, (-2.0, 20.0), (-1.0, 20.0), spec=spec, resolution=250) for lam in lams]
    pts = [(2.5732, 1.45204, "seed FO-PI", 1.2), (1.431, 0.72, "seed relay-ZN PI", 1.0)]
    f1 = plots.plot_regions(regions, out / "sbl_regions_table1.png", points=pts,
                            title="Stability boundary locus, Table I plant, C = Kp + Ki/s^lam")
    print("\nSpec region (stable, GM >= 4.5 dB, PM >= 20 deg) by lam, share of the window Kp [-2, 20] x Ki [-1, 20]:")
    for reg in regions:
        print(f"  lam = {reg.lam:<4g} {100 * reg.inside_mask().mean():6.2f} % of the window")
    print("Every lam shown admits designs meeting GM >= 4.5 dB and PM >= 20 deg (the seed says only 1.15 < lam < 1.25).")
    seed_region = regions[lams.index(1.2)]
    print(f"Seed FO-PI (2.5732, 1.45204) in the lam = 1.2 spec region (exact test): {seed_region.contains(2.5732, 1.45204)}; "
          f"distance to the nearest boundary {seed_region.distance(2.5732, 1.45204):.4f}")
    L = fo.loop
    f2 = plots.plot_bode(L, out / "bode_seed_fopi.png", fo.margins, "seed FO-PI, Table I")
    f3 = plots.plot_nyquist(L, out / "nyquist_seed_fopi.png", fo.margins, "seed FO-PI, Table I")
    f4 = plots.plot_wplane(r, out / "wplane_seed_fopi.png", "seed FO-PI, Table I: closed-loop roots in w = s^(1/5)")
    from autotune.analysis.relay import RelaySettings, relay_test
    from autotune.analysis.metrics import loop_metrics

    print("\nThe seed's relay experiment (0/1 relay, h = 0.5, on below 0.3, off above 0.7), Table I plant:")
    rel = relay_test(table1_plant(), RelaySettings(high=1.0, low=0.0, switch_on=0.3, switch_off=0.7))
    _print_relay("Table I plant", rel)
    sampled = relay_test(table1_plant(), RelaySettings(high=1.0, low=0.0, switch_on=0.3, switch_off=0.7,
                                                       sample_time_s=0.1))
    print(f"  with the relay sampled every 0.1 s: Pu = {sampled.pu_s:.4g} s (the seed's 2.4 s), a = {sampled.a:.4g}")
    from autotune.analysis.relay import tuning_rules

    zn = tuning_rules(3.18, 2.4)["ziegler_nichols"]
    print(f"  the seed's ZN arithmetic from its printed Ku = 3.18, Pu = 2.4 s: Kc = {zn.kp:.4g}, Ki = {zn.ki:.4g} "
          "(printed 1.431, 0.72): reproduces")
    f5 = plots.plot_relay(rel, out / "relay_limit_cycle.png", "seed relay test, Table I plant")
    print("\nTime-domain metrics (unit steps; ISE over 0..inf by Parseval, the rest over 0..20 s):")
    print(f"{'design':<34} {'ISE sp':>9} {'ISE load':>9} {'IAE sp':>8} {'overshoot %':>11} {'settling s':>10} {'peak |u|':>8}")
    for dl, c in designs:
        mt = loop_metrics(table1_plant(), c).named()
        print(f"{dl:<34} {mt['ise_setpoint']:>9.6f} {mt['ise_load']:>9.6f} {mt['iae_setpoint']:>8.5f} "
              f"{mt['overshoot_pct']:>11.3f} {mt['settling_time_s']:>10.3f} {mt['u_peak_setpoint']:>8.4f}")
    from autotune.analysis.simulate import simulate

    f6 = plots.plot_response(simulate(table1_plant(), designs[0][1]), out / "step_seed_fopi.png",
                             "seed FO-PI, Table I: unit setpoint step")
    f7 = _demo_tuning(out)
    print("\nwrote " + ", ".join(str(f) for f in (f1, f2, f3, f4, f5, f6, f7)))
    return 0


def _demo_tuning(out: Path) -> Path:
    """The honest version of the seed's comparison: FO-PI and PI optimized under the same constraints."""
    from autotune.io.problem_file import load_problem
    from autotune.tune import tune

    root = Path(__file__).resolve().parents[1] / "problems"
    practical = load_problem(root / "dc_motor_table1.toml")
    print("\nTuning (problems/dc_motor_table1.toml): min ISE s.t. " + ", ".join(map(str, practical.constraints))
          + ", closed-loop stability; certified by the exact analysis")
    res = {}
    for fam in ("fopi", "pi"):
        r = tune(practical, "nlopt:LN_COBYLA", family=fam)
        res[fam] = r
        print(f"  {fam:<5} C(s) = {str(r.controller):<32} ISE {r.objective:.6f}  feasible {r.feasible}  "
              f"active: {', '.join(r.active_constraints) or 'none'}  ({r.nfev} evaluations, {r.wall_s:.2f} s)")
    from autotune.analysis.metrics import ise_parseval
    from autotune.models import fopi, pi

    fo, pi_ = res["fopi"].objective, res["pi"].objective
    seed_fo = ise_parseval(practical.plant, fopi(2.5732, 1.45204, 1.2))
    seed_pi = ise_parseval(practical.plant, pi(1.431, 0.72))
    print(f"  optimized FO-PI beats optimized PI by {100 * (1 - fo / pi_):.2f} % ISE under the same constraints; "
          f"the seed's FO-PI (ISE {seed_fo:.6f}) and relay-ZN PI ({seed_pi:.6f}) have {seed_fo / fo:.2f}x and "
          f"{seed_pi / fo:.2f}x the optimized FO-PI's ISE")
    degenerate = tune(load_problem(root / "dc_motor_eq9.toml"), "nlopt:LN_COBYLA")
    print(f"  margins-only problem (the seed's form): C(s) = {degenerate.controller}, ISE {degenerate.objective:.6g}")
    for note in degenerate.runaway + degenerate.notes:
        print(f"    NOTE {note}")
    path = out / "tuned_fopi.png"
    _plot_tuning(practical, res["fopi"], path)
    return path


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="autotune", description="Exact analysis and tuning of FO-PI^lam and PI controllers")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    a = sub.add_parser("analyze", help="margins (all crossings), Ms, stability of one controller")
    a.add_argument("problem", help="problem file (TOML)")
    a.add_argument("--kp", type=gain, required=True)
    a.add_argument("--ki", type=gain, required=True)
    a.add_argument("--lam", type=ORDER, default=None, help=f"integral order in [{MIN_ORDER:g}, 2] (default 1)")
    a.add_argument("--kd", type=gain, default=0.0)
    a.add_argument("--mu", type=ORDER, default=1.0, help=f"derivative order in [{MIN_ORDER:g}, 2] (default 1)")
    a.add_argument("--json", action="store_true", help="one strict JSON object on stdout")
    a.add_argument("--bode", metavar="FILE.png")
    a.add_argument("--nyquist", metavar="FILE.png")
    a.add_argument("--wplane", metavar="FILE.png", help="Matignon w-plane root plot")
    a.add_argument("--horizon", type=positive, default=20.0, help="horizon of the time-domain metrics (s)")
    a.add_argument("--dt", type=positive, default=1e-3, help="time step of the metrics' responses (s)")
    a.add_argument("--no-metrics", action="store_true", help="margins and stability only")
    a.set_defaults(func=cmd_analyze)

    m = sub.add_parser("simulate", help="closed-loop step response to CSV (t_s, r, y, u, e)")
    m.add_argument("problem")
    m.add_argument("--kp", type=gain, required=True)
    m.add_argument("--ki", type=gain, required=True)
    m.add_argument("--lam", type=ORDER, default=None, help=f"integral order in [{MIN_ORDER:g}, 2] (default 1)")
    m.add_argument("--kd", type=gain, default=0.0)
    m.add_argument("--mu", type=ORDER, default=1.0)
    m.add_argument("--input", choices=["setpoint", "load", "output"], default="setpoint")
    m.add_argument("--t-final", type=positive, default=20.0, help="s")
    m.add_argument("--dt", type=positive, default=1e-3, help="s")
    m.add_argument("--method", choices=["auto", "reference", "stepping", "oustaloup"], default="auto",
                   help="oustaloup: an explicitly flagged approximation (N=5, 1e-3..1e3 rad/s)")
    m.add_argument("--u-min", type=real, default=None, help="actuator lower limit (controller output)")
    m.add_argument("--u-max", type=real, default=None, help="actuator upper limit")
    m.add_argument("--anti-windup", choices=["back-calculation", "clamping", "none"], default="back-calculation")
    m.add_argument("--out", required=True, metavar="FILE.csv")
    m.add_argument("--plot", metavar="FILE.png")
    m.set_defaults(func=cmd_simulate)

    s = sub.add_parser("sbl", help="stability boundary locus and labelled regions for one lam")
    s.add_argument("problem")
    s.add_argument("--lam", type=in_range(MIN_ORDER, 2.0, open_hi=True), required=True, help=f"in [{MIN_ORDER:g}, 2)")
    s.add_argument("--gm-db", type=in_range(0.0, 120.0), default=None,
                   help="GM spec in dB, [0, 120] (default: the problem's gm_db constraint)")
    s.add_argument("--pm-deg", type=in_range(0.0, 180.0, open_hi=True), default=None,
                   help="PM spec in deg, [0, 180) (default: the problem's pm_deg constraint)")
    s.add_argument("--kp-range", type=real, nargs=2, metavar=("LO", "HI"))
    s.add_argument("--ki-range", type=real, nargs=2, metavar=("LO", "HI"))
    s.add_argument("--resolution", type=integer(2), default=300, help="raster size for the cells (pixels per side)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--plot", metavar="FILE.png")
    s.set_defaults(func=cmd_sbl)

    r = sub.add_parser("relay", help="relay-feedback experiment: limit cycle, Ku, Pu and PI tuning rules")
    r.add_argument("problem")
    r.add_argument("--high", type=real, default=None, help="relay output when y falls below --switch-on")
    r.add_argument("--low", type=real, default=None, help="relay output when y rises above --switch-off")
    r.add_argument("--switch-on", dest="switch_on", type=real, default=None)
    r.add_argument("--switch-off", dest="switch_off", type=real, default=None)
    r.add_argument("--t-final", dest="t_final_s", type=positive, default=None, help="s")
    r.add_argument("--sample-time", dest="sample_time_s", type=positive, default=None, help="sampled relay (s)")
    r.add_argument("--bias", type=real, default=None)
    r.add_argument("--noise-std", dest="noise_std", type=nonnegative, default=None, help="needs --sample-time")
    r.add_argument("--json", action="store_true")
    r.add_argument("--plot", metavar="FILE.png")
    r.set_defaults(func=cmd_relay)

    t = sub.add_parser("tune", help="minimise the problem's objective under its constraints, certified")
    t.add_argument("problem")
    t.add_argument("--family", choices=["fopi", "pi"], default=None, help="default: the problem's")
    t.add_argument("--solver", type=solver_name, default="nlopt:LN_COBYLA", help="see `autotune solvers`")
    t.add_argument("--seed", type=integer(0, 2**63 - 1), default=0)
    t.add_argument("--starts", type=integer(1, 1000), default=1, help="local runs from the best sampled start points")
    t.add_argument("--polish", type=solver_name, default=None, metavar="LOCAL",
                   help="a local solver run from the answer, e.g. nlopt:LN_COBYLA")
    t.add_argument("--json", action="store_true")
    t.add_argument("--plot", metavar="FILE.png", help="the optimum in its (Kp, Ki) region and its step response")
    t.set_defaults(func=cmd_tune)

    v = sub.add_parser("solvers", help="solver adapters: names, installed or not, capabilities")
    v.add_argument("--json", action="store_true")
    v.set_defaults(func=cmd_solvers)

    d = sub.add_parser("demo", help="analyze the seed's two designs and draw the stability regions")
    d.add_argument("--out", default="results/demo", help="folder for the figures")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv=None) -> int:
    """Run one subcommand under the contract of the module docstring; returns the exit code."""
    args = build_parser().parse_args(argv)
    debug = bool(os.environ.get("AUTOTUNE_DEBUG"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = args.func(args)
        except AutotuneError as exc:
            where = ""
            if isinstance(exc, AnalysisError) and getattr(args, "problem", None):
                where = f"{args.problem}: "  # an analysis that cannot answer for this problem's loop: name the file
            print(f"autotune: error: {where}{one_line(exc)}", file=sys.stderr)
            return EXIT_INPUT
        except OSError as exc:  # output files (input files are read by load_problem, which names them)
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            print(f"autotune: error: {where}{exc.strerror or one_line(exc)}", file=sys.stderr)
            return EXIT_INPUT
        except KeyboardInterrupt:
            print("autotune: error: interrupted", file=sys.stderr)
            return 130
        except (Exception, RecursionError, MemoryError) as exc:  # noqa: BLE001 - a bug: one line, never a traceback
            if debug:
                raise
            msg = "out of memory" if isinstance(exc, MemoryError) else one_line(exc)
            print(f"autotune: error: internal error in {args.command}: {type(exc).__name__}: {msg[:300]} "
                  "(please report)", file=sys.stderr)
            return EXIT_INTERNAL
    for line in warning_lines(caught):
        print(line, file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
