"""Independent paths agree: lam = 1 FO-PI against integer-order tools, python-control's margins,
and the stepping simulation converging to the reference at its stated order.

- lam = 1: ``FOPID(kp, ki, 1.0)`` analysed by autotune's general (fractional) machinery equals the
  integer PI analysed by integer-only tools: stability by np.roots, ISE by the Lyapunov equation
  of E(s) = D/Q, the step response by ``control.forced_response``.
- margins of integer-order loops equal ``control.stability_margins`` (every crossing) on
  well-conditioned loops (crossings apart by 1e-6 relative, no pole on the axis but at 0).
- stepping at h and h/2 against the reference: observed order >= stated - 0.15, the stated order
  being ``autotune.analysis.stepping.stated_order`` (2 for smooth signals, less for t^lam and
  t^beta starts), on integer and fractional-order plants alike.
"""

from __future__ import annotations

import math

import control
import numpy as np
from hypothesis import given, settings
from scipy.linalg import solve_continuous_lyapunov

from autotune.analysis.margins import REAL_AXIS_NOTE, margins
from autotune.analysis.metrics import ise_parseval
from autotune.analysis.poles import closed_loop_poles
from autotune.analysis.simulate import simulate
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.stepping import stated_order
from autotune.analysis.timeresp import reference_response
from autotune.errors import AnalysisError, AutotuneError, ModelError
from autotune.models import FOPID
from hypothesis import Phase, example

from tests.properties import has_axis_pole, has_axis_zero, n_examples, tally, tally_filtered
from tests.properties import _reference as ref
from tests.strategies import LoopCase, loop_cases

INTEGER = ("rational", "high_degree", "unstable", "integrator")


def _pi(case) -> LoopCase:
    return LoopCase(case.kind, case.num, case.den, case.delay_s, case.kp, case.ki, 1.0)


def _control_tf(case):
    p = case.plant
    return control.tf([case.kp, case.ki], [1, 0]) * control.tf(ref.dense(p.num), ref.dense(p.den))


@settings(max_examples=n_examples(200))
@given(loop_cases(kinds=INTEGER))
@example(LoopCase("rational", num=((1.0, 3.0), (6.0, 2.0), (12.0, 1.0), (8.0, 0.0)),
                  den=((1.0, 3.0), (6.0, 2.0), (12.0, 1.0), (8.0, 0.0)), delay_s=0.0, kp=1.0, ki=1.0, lam=1.0))
# long profile: G = (s+2)^3/(s+2)^3, a triple closed-loop pole at -2 split by 4e-5 by rounding (was an AnalysisError)
def test_lam_one_fopi_equals_the_integer_pi(case):
    tally()
    case = _pi(case)
    L = case.loop
    rhp, marginality = ref.roots_count(ref.char_poly_integer(L))
    if marginality < 1e-6:
        tally_filtered()
        return
    try:
        v = closed_loop_stability(L)
    except AutotuneError:
        tally_filtered()
        return
    c, g = case.controller.tf(), case.plant  # Dc Dg + Nc Ng, nothing cancelled: a root at s = 0 is a mode C and G cancel
    cancels = (c.den * g.den + c.num * g.num.without_delay()).lowest_order > 0
    assert v.rhp_poles == rhp and v.stable == (rhp == 0 and not cancels), (case, v, rhp)
    if not v.stable or case.kind == "high_degree":
        return
    p = case.plant
    ise = ise_parseval(p, case.controller)
    if p.num.lowest_order > 0:  # G(0) = 0 (after its own s^k cancel): the PI's integrator cancels that zero, e settles off 0
        assert ise == math.inf, (case, ise)
    else:
        # ISE of e = 1/(s (1 + L)) = D/Q (Q = s D_g + (kp s + ki) N_g) by the Lyapunov equation
        dg, ng = ref.dense(p.den), ref.dense(p.num)
        q = np.polyadd(np.polymul(dg, [1.0, 0.0]), np.polymul(ng, [case.kp, case.ki]))
        e_ss = control.tf2ss(control.tf(np.polymul(dg, [1.0]), q))
        x = solve_continuous_lyapunov(e_ss.A, -e_ss.B @ e_ss.B.T)
        ise_lyap = float((e_ss.C @ x @ e_ss.C.T)[0, 0]) + 0.0
        assert abs(ise - ise_lyap) <= 1e-7 * abs(ise_lyap), (case, ise, ise_lyap)
    # the step response against python-control
    r = reference_response(p, case.controller, "setpoint", 5.0, 1e-2, signals=("y",))
    sys = control.feedback(_control_tf(case))
    y = control.forced_response(sys, r.t_s, np.ones_like(r.t_s)).outputs
    scale = max(1.0, float(np.max(np.abs(y))))
    assert np.max(np.abs(r.y - y)) <= 1e-7 * scale, (case, float(np.max(np.abs(r.y - y))))


def _close(a, b, rel=1e-7):
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= rel * max(abs(a), abs(b), 1e-300)


def _apart(ws, rel=1e-6):
    ws = np.sort(np.asarray(ws, dtype=float))
    return ws.size < 2 or bool(np.all(np.diff(ws) > rel * ws[1:]))


@settings(max_examples=n_examples(200))
@given(loop_cases(kinds=("rational", "unstable", "integrator")))
@example(LoopCase("integrator", num=((0.1, 2.0), (0.2, 1.0), (0.1015625, 0.0)),
                  den=((1.0, 4.0), (3.0, 3.0), (3.015625, 2.0), (1.015625, 1.0)), delay_s=0.0, kp=0.05, ki=0.05,
                  lam=1.0))  # long profile: L = 0.005/s^2 after cancellation; a rounding "phase crossover" at 0.8165
def test_integer_margins_equal_python_control(case):
    tally()
    case = _pi(case)
    if has_axis_pole(case) or has_axis_zero(case):  # python-control lists axis poles (issue 7) and axis zeros
        # (L = 0 there, a crossing only in the limit k -> inf) as phase crossovers: no reference
        tally_filtered()
        return
    L = case.loop
    sys = _control_tf(case)
    gm_all, pm_all, sm_all, w180, wc, wstab = control.stability_margins(sys, returnall=True)
    try:
        m = margins(L)
    except AutotuneError:
        tally_filtered()
        return
    if any(n.startswith(REAL_AXIS_NOTE) for n in m.notes):
        # L(jw) real at every w (a function of s^2 after cancellation): no isolated phase crossover, on either
        # side; L is real on python-control's dense frequency response too; the gain crossovers as usual
        w = np.geomspace(1e-3, 1e3, 601)
        lw = np.asarray(sys(1j * w)).ravel()
        assert np.max(np.abs(lw.imag) / np.abs(lw)) <= 1e-9, case
        assert m.phase_crossovers_rad_s == () and np.size(w180) == 0, (case, w180)
        if np.any(lw.real < 0):   # -180 deg on a band: a continuum of critical gains, no one margin
            assert math.isnan(m.gm_abs) and m.wpc_rad_s is None, case
        wc = np.sort(np.asarray(wc, dtype=float))
        assert len(m.gain_crossovers_rad_s) == len(wc) and all(_close(a, b) for a, b in zip(m.gain_crossovers_rad_s, wc))
        return
    w180 = np.sort(np.asarray(w180, dtype=float))
    if math.isinf(L.dc_gain()):
        w180 = w180[w180 > 0]  # python-control lists w = 0 for some loops with an integrator (L is infinite there)
    wc = np.sort(np.asarray(wc, dtype=float))
    dc = L.dc_gain()
    ill = (math.isfinite(dc) and abs(1 + dc) < 1e-9) or L.num.degree == L.den.degree == 0 \
        or any(abs(abs(p) - 180) < 1e-9 for p in m.pm_deg_all)  # a pole at 0, L constant, PM = +-180
    if ill or not (_apart(w180) and _apart(wc) and _apart(m.phase_crossovers_rad_s) and _apart(m.gain_crossovers_rad_s)):
        tally_filtered()
        return
    assert len(m.gain_crossovers_rad_s) == len(wc), (case, m.gain_crossovers_rad_s, wc)
    for a, b in zip(m.gain_crossovers_rad_s, wc):
        assert _close(a, b), (case, a, b)
    ours_pc = [w for w in m.phase_crossovers_rad_s if w > 0]  # python-control does not list w = 0 (L(0) < 0)
    assert len(ours_pc) == len(w180), (case, m.phase_crossovers_rad_s, w180)
    for a, b in zip(ours_pc, w180):
        assert _close(a, b), (case, a, b)
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(sys)
    if math.isnan(m.gm_abs):  # no gain margin (python-control: inf or a crossing's gain): k L is unstable for
        # every k > 0, by python-control's closed-loop poles between and beyond the crossing gains and on a sweep
        ks = np.sort(np.concatenate([np.asarray(gm_all, float)[np.isfinite(gm_all)], [1e-8, 1e8]]))
        ks = np.concatenate([np.sqrt(ks[:-1] * ks[1:]), np.logspace(-6, 6, 25)])
        assert all(np.max(np.real(control.poles(control.feedback(k * sys)))) > -1e-9 for k in ks), case
    elif len(ours_pc) == len(m.phase_crossovers_rad_s):
        assert _close(m.gm_abs, float(gm)), (case, m.gm_abs, gm)
    assert _close(m.pm_deg, float(pm)), (case, m.pm_deg, pm)


@settings(max_examples=n_examples(200))
@given(loop_cases(kinds=("rational", "fo_commensurate", "fo_noncommensurate", "integrator")))
@example(LoopCase("rational", num=((0.5623413251903491, 0.0),), den=((1.0, 1.0), (1.0, 0.0)), delay_s=0.0,
                  kp=8.0, ki=5.0, lam=0.8))  # long profile: 1.62 at h = 5e-3 -> 2.5e-3 against 1.8
@example(LoopCase("rational", num=((0.31622776601683794, 0.0),), den=((1.0, 1.0), (3.0, 0.0)), delay_s=0.0,
                  kp=9.0, ki=3.0, lam=0.8))  # 2.08, 1.60, 1.64: rising towards 1.8
@example(LoopCase("fo_commensurate", num=((1.0, 0.0),), den=((0.0625, 1.25), (2.0, 0.5), (1.0, 0.0)), delay_s=0.0,
                  kp=1.0, ki=1.0, lam=1.0))  # long profile: 1.43, 1.59 at h = 1.25e-3, then 1.75, 1.82 against 2
@example(LoopCase("fo_noncommensurate", num=((0.25, 0.0),), den=((0.0625, 1.0625), (1.0, 0.5), (1.0, 0.0)),
                  delay_s=0.0, kp=1.0, ki=1.0, lam=0.875))  # still rising at the reference's floor (filtered)
@example(LoopCase("fo_commensurate", num=((1.0, 0.0),), den=((2.5, 1.2), (2.0, 0.6), (2.0, 0.0)), delay_s=0.0,
                  kp=2.5, ki=1.25, lam=1.4))  # long profile (2822a2d): 2.02, 1.87, 1.84 at 1.25e-3 against 2 (a dip)
def test_stepping_converges_to_the_reference_at_its_stated_order(case):
    """The order observed at the finest halving (h = 2.5e-3 -> 1.25e-3) is at least the stated one - 0.15,
    or, within 0.3 of it, still rising towards it.

    The stated order is asymptotic: with two error terms of opposite sign (``a h^p - b h^q``, q > p)
    the local order dips below p before it rises to it, slowly when q - p is small (1/(s+1) under
    8 + 5/s^0.8: 1.74, 1.62, 1.66, 1.69 over h = 1e-2 .. 6.25e-4 against p = 1.8; 0.316/(s+3) under
    9 + 3/s^0.8: 2.08, 1.60, 1.64, 1.67, 1.70, 1.71 down to h = 1.6e-4; beta = 1.2, p = 2, q = 2.2:
    1.80, 1.85, 1.88). Where the order is still rising at h = 1.25e-3 but not yet within 0.3, up to two more
    halvings are taken (long profile: 1/(0.0625 s^1.25 + 2 s^0.5 + 1) under 1 + 1/s, a term 32 times the
    leading one: 2.29, 1.43, 1.59, then 1.75, 1.82 against 2). A wrong order (a flat 1.5 against 1.8) neither
    reaches p - 0.15 nor rises."""
    tally()
    L = case.loop
    try:
        if not closed_loop_stability(L).stable:
            tally_filtered()
            return
        poles = closed_loop_poles(L.den + L.num)
    except AutotuneError:
        tally_filtered()
        return
    h = 1e-2
    fastest = float(np.max(np.abs(poles.s))) if poles.s.size else 0.0
    slowest = float(np.min(np.abs(poles.s.real))) if poles.s.size else 1.0
    if fastest * h > 0.5 or slowest < 0.05:  # outside the asymptotic regime of h, or not settled in 10 s
        tally_filtered()
        return
    g, c = case.plant, FOPID(case.kp, case.ki, case.lam)

    floor = [1e-8]

    def errors(ks):
        """max |y_stepping - y_reference| at h / k for each k (the reference on the finest grid); ``floor``: 100
        times the reference's own error estimate (at least 1e-10), below which no order can be read."""
        r = reference_response(g, c, "setpoint", 10.0, h / ks[-1], signals=("y",))
        floor[0] = max(1e-10, 100.0 * (r.error_estimate or 0.0))
        return [float(np.max(np.abs(simulate(g, c, "setpoint", 10.0, h / k, "stepping").y - r.y[:: ks[-1] // k])))
                for k in ks]

    try:
        errs = errors((1, 2, 4, 8))
    except ModelError:  # the step is refused as too coarse for the loop's fastest mode (documented)
        tally_filtered()
        return
    except AnalysisError as exc:  # a FO plant whose denominator's poles need a w-polynomial of degree > 600
        assert "method='reference'" in str(exc), exc
        tally_filtered()
        return
    if errs[-1] < floor[0]:  # at the reference's accuracy: no order to observe
        tally_filtered()
        return
    stated = stated_order(g, c)  # min(2, 1 + lam, 1 + beta, lam + beta, 2 beta, [2 lam]) over the non-integer ones
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]
    if orders[-1] < stated - 0.15:  # pre-asymptotic (a dip or a slow rise): up to two more halvings
        errs = errors((1, 2, 4, 8, 16, 32))
        while len(errs) > 3 and errs[-1] < floor[0]:  # the new halvings reached the reference's accuracy
            errs.pop()
        orders = [math.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]
    order = orders[-1]
    if order < stated - 0.15 and errs[-1] < 1e-7 and all(b > a + 0.02 for a, b in zip(orders[-3:], orders[-2:])):
        # still rising steadily when the errors meet the reference's accuracy (0.72, 1.09, 1.48, 1.57 towards
        # 1.875 on 0.25/(0.0625 s^1.0625 + s^0.5 + 1) under 1 + 1/s^0.875, the long profile's case): no
        # asymptotic order can be observed above the reference's floor; a flat wrong order still fails
        tally_filtered()
        return
    rising = order >= stated - 0.3 and order > orders[-2] + 0.02
    assert order >= stated - 0.15 or rising, (case, errs, orders, stated)


@settings(phases=[Phase.explicit])
@given(loop_cases())
@example(LoopCase("rational", num=((1.0, 1.0),), den=((1.0, 2.0), (1.0, 1.0), (1.0, 0.0)), delay_s=0.0, kp=1.0,
                  ki=1.0, lam=1.0))
def test_zero_at_origin_reference_response_regression(case):
    """G = s/(s^2 + s + 1), PI 1 + 1/s: y -> 1/2; python-control and stepping agree, the reference gives ~0."""
    r = reference_response(case.plant, case.controller, "setpoint", 10.0, 1e-2, signals=("y",))
    y = control.forced_response(control.feedback(_control_tf(case)), r.t_s, np.ones_like(r.t_s)).outputs
    assert np.max(np.abs(r.y - y)) <= 1e-7


@settings(phases=[Phase.explicit])
@given(loop_cases())
@example(LoopCase("fo_commensurate", num=((1.0, 0.0),), den=((1.0, 4 / 3), (1.0, 1 / 3), (1.0, 0.0)), delay_s=0.0,
                  kp=1.0, ki=1.0, lam=1.0))
def test_fo_plant_stepping_order_regression(case):
    """Was the known class (order 1.80, errors 3.4e-6, 8.8e-7, 2.5e-7 at h = 1e-2, 5e-3, 2.5e-3): the
    near-start kernels of a FO plant came from second differences of a ramp response whose modal sum
    cancelled to ~1e-12, an error ~1e-12/h per kernel. Now 3.35e-6, 8.59e-7, 2.19e-7 (order 1.97)."""
    g, c, h = case.plant, case.controller, 1e-2
    r = reference_response(g, c, "setpoint", 10.0, h / 4, signals=("y",))
    errs = [float(np.max(np.abs(simulate(g, c, "setpoint", 10.0, h / k, "stepping").y - r.y[:: 4 // k])))
            for k in (1, 2, 4)]
    assert math.log2(errs[1] / errs[2]) >= 2.0 - 0.15, errs


def test_double_pole_cancelled_in_the_plant_reference_response_regression():
    """The long profile's case (on ebc4d6d): G = 3.665 (s + 4)^2 / (s + 4)^2 under 0.0582 + 1.5/s. Q = (s + 4)^2
    (1.213 s + 5.497): np.roots splits the double root to -4 +- 3.5e-7j, Newton takes both to one point, the
    de-duplication keeps one simple pole (its cluster radius 2.6e-6 is under the 1e-6 |s| threshold) whose
    residue num/(s Q') is wrong at a double root, and the real pole -4.53 is dropped (the m = 1 sheet filter
    excludes arg = pi; Talbot covers such poles elsewhere, 3e-11 on three loops). The reference was off by 6.6e-5
    against python-control, flagged "treat with care" with an estimate of 6.2e-5 (under the true error). Now the
    two polished roots at one point mark a cluster, left to Talbot whole (2.3e-11 off, estimate 1.5e-11: both at
    the rounding floor of the two methods, 1e-10 here)."""
    case = LoopCase("rational", num=((3.6648470982752746, 2.0), (29.318776786202196, 1.0), (58.63755357240439, 0.0)),
                    den=((1.0, 2.0), (8.0, 1.0), (16.0, 0.0)), delay_s=0.0, kp=0.05821497241430862, ki=1.5, lam=1.0)
    r = reference_response(case.plant, case.controller, "setpoint", 5.0, 1e-2, signals=("y",))
    y = control.forced_response(control.feedback(_control_tf(case)), r.t_s, np.ones_like(r.t_s)).outputs
    err = float(np.max(np.abs(r.y - y)))
    assert err <= 1e-9 and (r.error_estimate is None or max(r.error_estimate, 1e-10) >= err), (err, r.error_estimate)
