"""Every design ``tune`` reports feasible passes an independent check, on random plants and specs.

A cheap local solver (COBYLA, a small evaluation budget) on random plants (rational with and
without dead time, FO commensurate and not, open-loop unstable, with an integrator) and random
specifications (GM both ways, PM, Ms, peak |u|, overshoot; ISE objective). When the certificate
says feasible, the design is checked by other code paths:

- stability: np.roots (integer, delay-free), Matignon (commensurate FO), Pade poles (dead time),
  else the argument principle alone (non-commensurate FO: no second reference);
- GM (both ways), PM and Ms from a dense grid with bracketing (``_reference``);
- peak |u| and overshoot from the reference response at 1 ms and the stepping simulation at 0.25 ms
  (tolerances: the reference's 1e-6 relative, the stepping's 1e-4 relative; a value above that is judged again
  at finer steps: the stepping's order is below 2 under a fractional lam, 1.38 at lam = 0.38, and a parabola
  through reference samples overshoots where u bends like t^lam);
- ISE: the objective against an independent Parseval quadrature (scipy quad on log w) and
  against the time integral of e^2 (a lower bound over the horizon).

Tuning costs ~1-2 s an example (each tune capped at 40 evaluations and 8 s): the ci profile runs 200 examples,
the long profile 10,000 (~5 CPU-hours: run it sharded, ``--shards 33``, each shard kept as it ends; 3,060 ran on
3fbbd3e at the earlier long count of 3,000).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from autotune.analysis.metrics import metric_step_s, response_peak
from autotune.analysis.simulate import simulate
from autotune.analysis.stability import characteristic, closed_loop_stability, matignon
from autotune.analysis.timeresp import check_reference, reference_response
from autotune.errors import AutotuneError
from autotune.io.problem_file import load_problem_dict
from autotune.models import loop
from autotune.solvers import Options
from autotune.tune import tune
from tests.properties import PROFILE, n_examples, tally, tally_filtered
from tests.properties import _reference as ref
from tests.strategies import LoopCase, loop_cases

KINDS = ("rational", "rational_delay", "fo_commensurate", "fo_noncommensurate", "unstable", "integrator")


@st.composite
def specs(draw):
    cons = []
    if draw(st.booleans()):
        cons.append(("gm_db", ">=", draw(st.floats(0.5, 10.0))))
    if draw(st.booleans()):
        cons.append(("pm_deg", ">=", draw(st.floats(5.0, 70.0))))
    if draw(st.booleans()):
        cons.append(("ms", "<=", draw(st.floats(1.2, 3.0))))
    if draw(st.booleans()):
        cons.append(("u_peak_setpoint", "<=", draw(st.floats(1.0, 30.0))))
    if draw(st.booleans()):
        cons.append(("overshoot_pct", "<=", draw(st.floats(2.0, 60.0))))
    family = draw(st.sampled_from(["fopi", "pi"]))
    return family, tuple(cons)


def _problem(case, family, cons):
    return load_problem_dict({
        "schema": "autotune.problem/1", "name": "prop",
        "plant": {"num": [list(t) for t in case.num], "den": [list(t) for t in case.den], "delay_s": case.delay_s},
        "controller": {"family": family, "kp": [0.0, 20.0], "ki": [0.0, 20.0],
                       **({"lam": [0.3, 1.7]} if family in ("fopi", "fopid") else {}),
                       **({"kd": [0.0, 5.0]} if family in ("pid", "fopid") else {})},
        "objective": {"metric": "ise_setpoint"},
        "constraints": [{"metric": m, "op": op, "bound": b} for m, op, b in cons],
    })


def _stable_by_reference(L, case) -> bool | None:
    tau = case.delay_s
    integer = all(float(t.order).is_integer() for t in L.num.terms + L.den.terms)
    if tau > 0:
        if not integer:
            return None
        r1, m1 = ref.pade_rhp(L, 10)
        r2, m2 = ref.pade_rhp(L, 14)
        return (r2 == 0) if (r1 == r2 and min(m1, m2) >= 1e-2) else None
    if integer:
        rhp, marg = ref.roots_count(ref.char_poly_integer(L))
        return (rhp == 0) if marg >= 1e-6 else None
    try:
        return matignon(characteristic(L)).stable
    except AutotuneError:
        return None


def _grid_margins(L):
    w = ref.grid(L)
    wgc, wpc = ref.crossings(L, w)
    lw = L.freqresp(wpc) if wpc.size else np.empty(0, complex)
    gm = 1.0 / np.abs(lw)
    if L.dc_gain() < 0 and math.isfinite(L.dc_gain()):
        gm = np.append(gm, 1.0 / abs(L.dc_gain()))
    up, down = gm[gm > 1], gm[gm < 1]
    gm_both = min(20 * math.log10(up.min()) if up.size else math.inf,
                  -20 * math.log10(down.max()) if down.size else math.inf)
    pm_all = np.remainder(np.angle(L.freqresp(wgc), deg=True), 360.0) - 180.0 if wgc.size else np.empty(0)
    pm = float(pm_all[np.argmin(np.abs(pm_all))]) if pm_all.size else math.inf
    ms, _ = ref.abs_s_max(L, w)
    return gm_both, pm, ms


def _ise_quad(L) -> float:
    """(1/pi) int_0^inf |E(jw)|^2 dw, E = 1/(s (1 + L)), on x = log w in pieces: Gauss-Legendre with 40 and
    80 nodes on each piece (vectorised), scipy's quad where the two disagree (a sharp resonance)."""
    def f(x):
        w = np.exp(np.asarray(x, dtype=float))
        e = 1.0 / (1j * w * (1.0 + L.freqresp(w)))
        return np.abs(e) ** 2 * w

    # x over [-120, 120], plus the power-law tails beyond (an FO error's low-frequency integrand
    # decays only like w^(2 lam - 1)), fitted on the last 10 units of x
    edges = np.concatenate([np.arange(-120.0, -20.0, 5.0), np.arange(-20.0, 20.0, 1.0), np.arange(20.0, 121.0, 5.0)])
    a, b = edges[:-1, None], edges[1:, None]
    rules = []
    for n in (40, 80):
        z, wt = np.polynomial.legendre.leggauss(n)
        with np.errstate(all="ignore"):
            vals = f((0.5 * (a + b) + 0.5 * (b - a) * z).ravel()).reshape(a.size, n)
        rules.append(0.5 * (b - a).ravel() * (vals @ wt))
    coarse, fine = rules
    if not np.all(np.isfinite(fine)):
        return math.inf
    scale = float(np.sum(np.abs(fine)))
    total = 0.0
    for lo, hi, c, v in zip(edges[:-1], edges[1:], coarse, fine):
        ok = abs(c - v) <= 1e-13 * scale
        total += v if ok else quad(lambda x: float(f(x)), lo, hi, epsabs=0.0, epsrel=1e-12, limit=200)[0]
    k_lo = (math.log(float(f(-110.0))) - math.log(float(f(-120.0)))) / 10.0
    k_hi = (math.log(float(f(120.0))) - math.log(float(f(110.0)))) / 10.0
    if k_lo <= 0 or k_hi >= 0:
        return math.inf
    return (total + float(f(-120.0)) / k_lo - float(f(120.0)) / k_hi) / math.pi


@settings(max_examples=n_examples(200, long=10_000, dev=5))
@given(loop_cases(kinds=KINDS), specs())
@example(LoopCase("rational_delay", num=((10.0, 0.0),), den=((1.0, 1.0), (4.0, 0.0)), delay_s=0.01, kp=1.0, ki=1.0,
                  lam=1.0), ("fopi", (("overshoot_pct", "<=", 3.0),)))  # long profile: stepping at 1 ms said 3.0114 %
@example(LoopCase("rational_delay", num=((1.0, 0.0),), den=((1.0, 1.0), (4.0, 0.0)), delay_s=0.01, kp=1.0, ki=1.0,
                  lam=1.0), ("fopi", (("u_peak_setpoint", "<=", 11.0),)))  # seed 1: a parabola across u's kink at tau
@example(LoopCase("unstable", num=((-11.220184543019636, 2.0), (-12.747695935019644, 1.0), (-6.2469092703993345, 0.0)),
                  den=((1.0, 2.0), (-1.3302325855917054, 1.0), (1.3757976598488775, 0.0)), delay_s=0.0,
                  kp=7.083058004153292, ki=9.57355873986874, lam=1.0),
         ("fopi", (("ms", "<=", 2.3), ("u_peak_setpoint", "<=", 10.613358267886055))))  # long: the stepping refused
@example(LoopCase("rational", num=((5.623413251903491, 0.0),), den=((1.0, 1.0), (4.0, 0.0)), delay_s=0.0, kp=1.0,
                  ki=1.0, lam=1.0), ("fopi", (("u_peak_setpoint", "<=", 5.0),)))  # long: a parabola through t = 0
@example(LoopCase("fo_commensurate", num=((1.5428833831894946, 0.0),), den=((0.05, 1.2), (2.8087869915832187, 0.8),
                                                                            (0.2, 0.0)), delay_s=0.0, kp=2.0,
                  ki=18.02263271479934, lam=0.2),
         ("pi", (("gm_db", ">=", 4.215321013361482), ("pm_deg", ">=", 5.0), ("ms", "<=", 1.2),
                 ("u_peak_setpoint", "<=", 21.200557606689017))))  # long: the time ISE's trapezoid at 1 ms
@example(LoopCase("unstable", num=((1.0, 1.0), (1.0, 0.0)), den=((1.0, 1.0),), delay_s=0.0, kp=1.0, ki=1.0, lam=1.0),
         ("fopi", ()))  # long (ce7167c, seed 1001): the check's own time step refused a 2e5 rad/s mode (20 + 20/s^0.3)
@example(LoopCase("integrator", num=((31.622776601683793, 3.0), (31.622776601683793, 2.0), (7.905694150420948, 1.0),
                                     (7.905694150420948, 0.0)), den=((1.0, 4.0), (9.0, 3.0), (24.25, 2.0), (16.25, 1.0)),
                  delay_s=0.0, kp=1.5, ki=0.5, lam=1.0),
         ("fopi", (("u_peak_setpoint", "<=", 2.760330232240454),)))  # long (11c5d1e, seed 1030): 0.865 + 20/s^0.38,
# certified peak |u| 2.75751 (the reference at dt/50: 2.7575097); the stepping at h/4 said 2.76170 (order 1.38:
# 2.7855, 2.7617, 2.7581, 2.7576 at h, h/4, h/16, h/64), past the bound by 5e-4: the check's own error
@example(LoopCase("rational", num=((5.747903869619745, 3.0), (5.7479038696197454e-05, 2.0), (49.95751780942935, 1.0),
                                   (0.0004995751780942935, 0.0)),
                  den=((1.0, 4.0), (14.03940681402741, 3.0), (72.47288176832893, 2.0), (161.8915270733157, 1.0),
                       (130.52203609775427, 0.0)), delay_s=0.0, kp=0.05, ki=0.05, lam=1.0),
         ("fopi", ()))  # long (11c5d1e, seed 1022): the check's time ISE took a reference whose self-check failed
@example(LoopCase("integrator", num=((31.622776601683793, 1.0), (29.63390119223262, 0.0)), den=((1.0, 2.0), (4.0, 1.0)),
                  delay_s=0.0, kp=1.0, ki=1.0, lam=1.0),
         ("fopi", (("u_peak_setpoint", "<=", 3.0),)))  # long (11c5d1e, seed 1019): the reference's parabola said
# 3.000708 at h = 0.8 ms; the certified 2.9977030 is the attained peak (the reference and the stepping at 1 us)
def test_every_feasible_design_passes_an_independent_check(case, spec):
    tally()
    _check_tuned(case, *spec)


@st.composite
def derivative_specs(draw):
    """The specs of :func:`specs` for the derivative families (pid in the CI profile; fopid too in the long one,
    ~10x the cost per tune: its FO derivative's kernels are inverse Laplace transforms per design)."""
    _, cons = draw(specs())
    return draw(st.sampled_from(["pid"] if PROFILE == "ci" else ["pid", "fopid"])), cons


@settings(max_examples=n_examples(20, long=600, dev=3))
@example(LoopCase("rational", num=((1.0, 0.0),), den=((1.0, 1.0), (4.0, 0.0)), delay_s=0.0, kp=1.0, ki=1.0, lam=1.0),
         ("fopid", ()))   # long profile (0419d73): its FO-PID optimum's band spans > 308 decades (OverflowError)
@given(loop_cases(kinds=KINDS), derivative_specs())
def test_every_feasible_derivative_design_passes_an_independent_check(case, spec):
    """Issue 11: pid/fopid tunes pass the same independent checks (the loop is rational or FO either way); a
    smaller budget per stage (a derivative tune runs its PI part first): ~6 s per example on one core."""
    tally()
    _check_tuned(case, *spec, evals=25)


def _check_tuned(case, family, cons, evals: int = 40):
    spec = (family, cons)   # for the failure messages
    p = _problem(case, family, cons)
    try:
        r = tune(p, "nlopt:LN_COBYLA", options=Options(max_evals=evals, max_time_s=8))
    except AutotuneError:
        tally_filtered()
        return
    if not r.feasible:
        return
    c = r.controller
    L = loop(c, p.plant)
    assert closed_loop_stability(L).stable
    s = _stable_by_reference(L, case)
    assert s in (True, None), ("certified feasible but unstable by the reference", case, spec, c)
    try:
        gm, pm, ms = _grid_margins(L)
    except ref.GridTooLarge:
        tally_filtered()
        gm = pm = ms = None
    tol = 1e-6
    horizon = p.horizon_s
    resp_ref = resp_step = None
    for metric, op, bound in cons:
        if metric == "gm_db" and gm is not None:
            assert gm >= bound - tol * max(1, abs(bound)), (case, spec, c, "gm", gm)
        elif metric == "pm_deg" and pm is not None:
            assert pm >= bound - tol * max(1, abs(bound)), (case, spec, c, "pm", pm)
        elif metric == "ms" and ms is not None:
            assert ms <= bound * (1 + tol), (case, spec, c, "ms", ms)
        elif metric in ("u_peak_setpoint", "overshoot_pct"):
            if resp_ref is None:
                try:   # the certificate's step: fast loops need a finer one (past the step-count limit: not judged)
                    h = metric_step_s(p.plant, c, horizon, 1e-3)
                except AutotuneError:
                    tally_filtered()
                    resp_ref = resp_step = False
            if resp_ref is None:
                # the stepping at h / 4: at h its own error (order 2) passes 1e-4 on fast loops (overshoot 3.0114 %
                # at h = 1 ms, 3.00010 at 0.1 ms, 2.99996 at 0.01 ms on the long profile's case below); a value
                # above the bound at h / 4 is judged again finer (_refined: a lower order under lam < 1)
                # the stepping refuses where its rounding would pass its limit (an open-loop unstable plant over
                # 20 s): the reference alone judges then
                try:
                    resp_step = simulate(p.plant, c, "setpoint", horizon, h / 4, "stepping")
                except AutotuneError:
                    resp_step = False
                try:   # a reference whose own self-check fails is no judge (the certificate does not take it either)
                    resp_ref = reference_response(p.plant, c, "setpoint", horizon, h)
                    check_reference(resp_ref)
                except AutotuneError:
                    resp_ref = False
            for resp, rtol in ((resp_ref, 1e-6), (resp_step, 1e-4)):
                if not resp:
                    continue
                got, limit = _time_metric(resp, metric, bound, rtol)
                if got > limit:
                    got, limit, resp = _refined(p, c, metric, bound, rtol, resp, h, resp is resp_ref)
                assert got <= limit, (case, spec, c, resp.method, metric, got)
    # the objective: ISE by an independent Parseval quadrature, and the time integral below it
    ise = _ise_quad(L)
    if not math.isfinite(ise):  # the reference quadrature cannot judge it (e.g. Ki ~ 1e-33 on an integrating plant)
        tally_filtered()
        return
    assert abs(r.objective - ise) <= 1e-6 * ise, (case, spec, c, r.objective, ise)
    if case.delay_s == 0:
        try:
            h = metric_step_s(p.plant, c, horizon, 1e-3)
        except AutotuneError:   # a mode too fast for a bounded step count over the horizon: time ISE not judged
            tally_filtered()
            return
        # the trapezoid's error is O(h^2) only where e is smooth: an FO loop's e starts like 1 - c t^beta, whose
        # error at h = 1 ms put the time ISE 1.1e-5 above Parseval (long profile: 1.5429/(0.05 s^1.2 + 2.81 s^0.8
        # + 0.2) under 20 + 20/s; at h/4 it is 0.0269318957 < 0.0269319451): a value above is judged at h/4, h/16
        for k in (1, 4, 16):
            ise_t = _time_ise(p, c, horizon, h / k)
            if ise_t is None:
                tally_filtered()
                return
            if ise_t <= ise * (1 + 1e-5):
                break
        assert ise_t <= ise * (1 + 1e-5), (case, spec, c, "time ISE over the horizon above Parseval", ise_t, ise)


def _time_metric(resp, metric: str, bound: float, rtol: float) -> tuple[float, float]:
    """``(value, limit)`` of peak |u| or the overshoot on a response's samples against the spec's bound."""
    if metric == "u_peak_setpoint":
        return response_peak(resp, resp.u), bound * (1 + rtol)   # no parabola across a kink of the dead time
    return (max(0.0, 100.0 * (float(np.max(resp.y)) - 1.0)),
            bound + 100 * rtol * max(1.0, float(np.max(np.abs(resp.y)))))


#: finer steps (h / k) where a check's value is above the bound: the stepping's (at h / 4) error falls as h^p, p its
#: stated order (1.38 for lam = 0.38: 1.5e-3 of peak |u| at h / 4 on the long profile's case); the reference's
#: samples are exact, but the parabola through three of them overshoots a peak where u bends like t^lam (3.000708
#: against the attained 2.997703 at h = 0.8 ms under lam = 0.445)
REFINE_STEPS = {"stepping": (16, 64), "reference": (16, 256)}
#: a finer reference is computed on at most this many samples (~0.1 ms each)
REFINE_REFERENCE_SAMPLES = 20_000


def _refined(p, c, metric, bound, rtol, resp, h, reference: bool):
    """The value re-judged at finer steps (REFINE_STEPS) over the part of the horizon up to the last sample above
    the limit (or the largest sample): both methods converge to the response as the step falls, so a value above
    the bound at every step is a failure and one that falls below it was the step's error. A step a method
    refuses (or a reference past REFINE_REFERENCE_SAMPLES, or failing its self-check) leaves the last value
    judged."""
    x = np.abs(resp.u) if metric == "u_peak_setpoint" else resp.y
    got, limit = _time_metric(resp, metric, bound, rtol)
    over = np.flatnonzero(x > (limit if metric == "u_peak_setpoint" else 1.0 + limit / 100.0))
    last = int(over[-1]) if over.size else int(np.argmax(x))   # (none above: the peak the parabola raised)
    t_end = float(resp.t_s[min(max(last, 1) + 2, resp.t_s.size - 1)])
    for k in REFINE_STEPS["reference" if reference else "stepping"]:
        dt = h / k
        try:
            if reference:
                if t_end / dt > REFINE_REFERENCE_SAMPLES:
                    break
                fine = reference_response(p.plant, c, "setpoint", t_end, dt)
                check_reference(fine)
            else:
                fine = simulate(p.plant, c, "setpoint", t_end, dt, "stepping")
        except AutotuneError:
            break
        resp = fine
        got, limit = _time_metric(resp, metric, bound, rtol)
        if got <= limit:
            break
    return got, limit, resp


def _time_ise(p, c, horizon, h):
    """ISE over the horizon from the reference e: trapezoid at h and 2h, Richardson-extrapolated (a fast loop's
    e^2 is convex: the trapezoid overestimates); None when the reference cannot be computed or its self-check
    fails (long profile, seed 1022: 20 + 20/s^1.68766 on a plant with a zero at s = -1e-5, closed-loop roots
    hugging the cut there: the self-check said 5.8e4, e sat at 0.34 where the stepping decays; time ISE 2.68
    against Parseval's 0.0647, which the stepping's 0.0631 confirms)."""
    try:
        resp = reference_response(p.plant, c, "setpoint", horizon, h, signals=("e",))
        check_reference(resp)
    except AutotuneError:
        return None
    e = resp.e
    e = e[: (len(e) - 1) // 2 * 2 + 1]  # an even number of steps, so that e[::2] spans the same time
    i_h = float(np.sum(0.5 * (e[1:] ** 2 + e[:-1] ** 2)) * h)
    e2 = e[::2]
    i_2h = float(np.sum(0.5 * (e2[1:] ** 2 + e2[:-1] ** 2)) * 2 * h)
    return (4 * i_h - i_2h) / 3
