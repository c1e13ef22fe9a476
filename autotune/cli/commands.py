"""The single-design subcommands: ``analyze``, ``simulate``, ``relay``, ``tune``, ``sbl`` (see :mod:`autotune.cli`)."""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

from autotune.errors import AutotuneError


def _controller(args, problem):
    from autotune.models.controllers import FOPID

    lam = 1.0 if args.lam is None else args.lam
    if problem.design.family == "pi" and args.lam not in (None, 1.0):
        raise AutotuneError(f"problem {problem.name!r} is family 'pi' (lam = 1); --lam {args.lam:g} contradicts it")
    return FOPID(args.kp, args.ki, lam, args.kd, args.mu, args.tf_s)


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
    from autotune.analysis.timeresp import GROWTH_NOTE, UNSTABLE_NOTE, grid_steps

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
        if note.startswith((GROWTH_NOTE, UNSTABLE_NOTE)):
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
            print(f"  {name_:<19} Kc = {c.kp:.6g}, Ki = {c.ki:.6g}")
        for name_, c in r.derivative_rules.items():
            print(f"  {name_:<19} C(s) = {c}")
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
    if problem.plant_set is not None:
        return _tune_set(problem, args)
    for opt, given in (("--refine", args.refine), ("--jobs", args.jobs > 1), ("--scheduler", args.scheduler)):
        if given:
            raise AutotuneError(f"{opt}: the problem has no [plant_set] (it applies to a plant set's members)")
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


class _PassProgress:
    """A progress bar per verification pass (the refine loop runs several), on stderr as the batch's."""

    def __init__(self, total: int, quiet: bool):
        self.total, self.quiet, self.bar, self.passes = total, quiet, None, 0

    def __call__(self) -> None:
        from autotune.batch.progress import Progress

        if self.bar is None:
            self.passes += 1
            self.bar = Progress(self.total, quiet=self.quiet, label=f"verify (pass {self.passes})")
        self.bar.update()
        if self.bar.done >= self.total:
            self.bar.close()
            self.bar = None


def _tune_set(problem, args) -> int:
    """``tune`` on a problem with a [plant_set]: tuned and certified on every member, then verified on
    ``--verify`` further plants of its box (and refined with ``--refine``)."""
    from autotune.io.jsonout import dumps
    from autotune.io.plant_set_file import verification_plants
    from autotune.robust_tune import MAX_REFINE_ROUNDS, tune_robust

    ps = problem.plant_set
    for opt, name in (("--solver", args.solver), ("--polish", args.polish)):
        if name is not None and name.split(":")[0] in ("casadi", "cvxpy"):
            raise AutotuneError(f"{opt} {name}: formulates the nominal plant alone; a plant set needs a solver of "
                                "f and g (nlopt, scipy, multistart)")
    plants, labels = verification_plants(ps, args.verify, with_corners=args.verify > 0)
    if args.refine and not plants:
        raise AutotuneError("--refine needs a verification sample: a [plant_set.perturbation] and --verify > 0")
    progress = _PassProgress(len(plants), quiet=False)
    cluster = None
    if args.scheduler:
        from autotune.batch.runner import DaskBackend

        cluster = DaskBackend(None, args.scheduler, args.jobs)  # ClusterError (exit 2) naming the address
    try:
        rr = tune_robust(problem, plants, labels, args.refine, on_done=progress, jobs=args.jobs,
                         client=None if cluster is None else cluster.client, solver=args.solver,
                         family=args.family, seed=args.seed, starts=args.starts, polish=args.polish)
    finally:
        if cluster is not None:
            cluster.close()
    r, ev = rr.result, rr.result.certificate
    if args.plot:
        _plot_tuning(problem, r, args.plot)
    if args.json:
        print(dumps(rr.as_dict(problem.objective)))
        return 0
    print(f"problem {problem.name}: minimise the {ps.aggregate} {problem.objective} over {len(rr.problem.plant_set)} "
          f"plants s.t. " + ", ".join(map(str, problem.constraints)) + f", closed-loop stability on each; family "
          f"{r.family}; solver {r.solver}")
    print(f"  controller  C(s) = {r.controller}")
    print(f"  certified   {ps.aggregate} {problem.objective} = {ev.objective:.8g} on the set; feasible "
          f"{ev.feasible} (max violation {ev.max_violation:.3g}); stable on every member {ev.stable}")
    for k, g in zip(problem.constraints, ev.g):
        print(f"    {str(k):<28} worst member value {ev.values.get(k.metric, float('nan')):.6g}  (g = {g:.3g})")
    print(f"  {'member':<44} {'objective':>10} {'GM dB':>8} {'PM deg':>8} " + " ".join(
        f"{k.metric:>15}" for k in problem.constraints if k.metric not in ("gm_db", "pm_deg")) + "  feasible")
    for lab, m in zip(ev.labels, ev.members):
        gm = m.values.get("gm_db", m.margins.gm_db if m.margins else float("nan"))
        pm = m.values.get("pm_deg", m.margins.pm_deg if m.margins else float("nan"))
        print(f"  {lab[:44]:<44} {m.objective:>10.6g} {gm:>8.4g} {pm:>8.4g} " + " ".join(
            f"{m.values.get(k.metric, float('nan')):>15.6g}" for k in problem.constraints
            if k.metric not in ("gm_db", "pm_deg")) + f"  {m.feasible}")
    ver = rr.verification
    if ver is None:
        why = "--verify 0" if ps.box is not None else "the set is an explicit list of plants (no box to sample)"
        print(f"  verified    not beyond the set ({why})")
    else:
        print(f"  verified    {'certified on the set; ' if ev.feasible else ''}{ver.summary()}")
        for lab, mv, reasons in ver.violators[:5]:
            print(f"    violated at {lab}: {'; '.join(reasons[:2])}")
    if args.refine:
        print(f"  refine      {rr.rounds} round(s) (at most {MAX_REFINE_ROUNDS}); added "
              f"{', '.join(rr.added) or 'none'}")
    print(f"  active      {', '.join(r.active_constraints) or 'none'}")
    print(f"  at bound    {', '.join(r.at_bound) or 'none'}")
    for note in r.runaway + r.notes + rr.notes:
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
