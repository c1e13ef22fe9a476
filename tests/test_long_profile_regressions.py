"""Defects found by the long hypothesis profile (10,000 examples per property), each with its class.

1. A root cluster (a multiplied-out multiple root) of the characteristic polynomial far from the axis
   raised "not determined in double precision" although its half-plane, all a stability verdict or a
   Talbot inversion that encloses it needs, is certain: now refused only when the rounding disc
   reaches the imaginary axis, or when the caller needs the locations (``locate=True``).
2. A loop whose L(jw) is real at every w (L a function of s^2 after cancellation, e.g. 0.005/s^2)
   listed a "phase crossover" at a root of Im L's rounding residue (~1e-18 coefficients).
3. The parser's total work (term pairs over one expression) was unbounded: sums of long powers.
4. A frequency band wider than the float range: breaks reach ~1e+-288 (terms of near-coincident orders with
   coefficient ratios ~1e100, an FO-PID's s^lam and s^(mu + lam - 1) pieces), so ``hi / lo`` overflowed and the
   grids built on ``log10(hi / lo)`` raised OverflowError (the derivative-family tune property, long profile).
"""

from __future__ import annotations

import math
import time

import control
import numpy as np
import pytest

from autotune.analysis.margins import REAL_AXIS_NOTE, margins
from autotune.analysis.poles import closed_loop_poles
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.timeresp import reference_response
from autotune.errors import AnalysisError, ParseError
from autotune.models import FOPID, FractionalTF
from autotune.models import parse as parse_mod
from autotune.models.parse import parse_tf
from autotune.models.quasipolynomial import QuasiPolynomial
from tests.properties import _reference as ref
from tests.strategies import LoopCase


def _dense_tf(g: FractionalTF, kp: float, ki: float):
    return control.tf([kp, ki], [1, 0]) * control.tf(ref.dense(g.num), ref.dense(g.den))


# ---- 1. root clusters off the axis ----------------------------------------------------------------

CUBE = ((1.0, 3.0), (6.0, 2.0), (12.0, 1.0), (8.0, 0.0))   # (s + 2)^3 multiplied out


def test_cluster_regression_lam_one_case():
    """The long-profile example: G = (s+2)^3/(s+2)^3 under PI 1 + 1/s, Q = (2 s + 1)(s + 2)^3."""
    case = LoopCase("rational", num=CUBE, den=CUBE, delay_s=0.0, kp=1.0, ki=1.0, lam=1.0)
    L = case.loop
    poles = closed_loop_poles(L.den + L.num)
    # the cluster's non-real members (real negative zeros lie on the sheet's edge: not listed, by design)
    assert poles.clustered and poles.s.size == 2
    assert np.all(np.abs(poles.s + 2.0) <= poles.radius) and np.all(poles.radius < 1e-3)   # discs hold -2
    v = closed_loop_stability(L)
    assert v.stable and v.rhp_poles == 0
    r = reference_response(case.plant, case.controller, "setpoint", 5.0, 1e-2, signals=("y",))
    y = control.forced_response(control.feedback(_dense_tf(case.plant, 1.0, 1.0)), r.t_s, np.ones_like(r.t_s)).outputs
    assert np.max(np.abs(r.y - y)) <= 1e-7
    # the closed form: T = (s+1)/(2 s + 1) after the cancellation: y = 1 - 0.5 e^(-t/2)
    assert np.max(np.abs(r.y[1:] - (1 - 0.5 * np.exp(-r.t_s[1:] / 2)))) <= 1e-7


@pytest.mark.parametrize("expr, kp, ki, center", [
    ("(s+2)^3/(s+2)^4", 1.0, 1.0, -2.0),
    ("(s+3)^4/((s+3)^4*(s+1))", 2.0, 1.0, -3.0),
    ("(s+1)^5/((s+1)^5*(s+2))", 1.0, 1.0, -1.0),
    ("(s^2+2*s+5)^3/((s^2+2*s+5)^3*(s+1))", 1.0, 0.5, complex(-1, 2)),
])
def test_cluster_class_off_axis_is_stable_with_its_poles(expr, kp, ki, center):
    # the plant written with its cancelling factor multiplied out (parse_tf would reduce it away)
    num_s, den_s = expr.split("/", 1)
    n, d = parse_tf(num_s), parse_tf(den_s)
    g = FractionalTF(n.num, d.num)
    c = FOPID(kp=kp, ki=ki, lam=1.0)
    L = c.tf().series(g)
    poles = closed_loop_poles(L.den + L.num)
    assert poles.clustered and np.all(poles.s.real + poles.radius < 0)   # every disc in Re s < 0
    cl = np.abs(poles.s - center) <= poles.radius
    cl |= np.abs(poles.s - np.conj(center)) <= poles.radius
    assert cl.all() and cl.sum() >= 2   # every listed pole is a cluster member whose disc holds the centre
    assert closed_loop_stability(L).stable
    with pytest.raises(AnalysisError, match="the location is needed here"):
        closed_loop_poles(L.den + L.num, locate=True)
    r = reference_response(g, c, "setpoint", 5.0, 1e-2, signals=("y",))
    y = control.forced_response(control.feedback(_dense_tf(g, kp, ki)), r.t_s, np.ones_like(r.t_s)).outputs
    assert np.max(np.abs(r.y - y)) <= 1e-7


def test_cluster_whose_disc_reaches_the_axis_is_refused():
    """(s^2 + 2e-7 s + 1)^3: a triple pair at -1e-7 +- j whose rounding disc (~1e-5) crosses the axis."""
    q = QuasiPolynomial.from_terms([(c, 6 - i) for i, c in enumerate(np.poly([complex(-1e-7, 1)] * 3
                                                                                + [complex(-1e-7, -1)] * 3).real)])
    with pytest.raises(AnalysisError, match="half-plane is undetermined"):
        closed_loop_poles(q)
    # the same cluster moved to -0.1 +- j: off the axis, returned
    q2 = QuasiPolynomial.from_terms([(c, 6 - i) for i, c in enumerate(np.poly([complex(-0.1, 1)] * 3
                                                                                 + [complex(-0.1, -1)] * 3).real)])
    p = closed_loop_poles(q2)
    assert p.clustered and p.s.size == 6
    assert np.all(np.minimum(np.abs(p.s - complex(-0.1, 1)), np.abs(p.s - complex(-0.1, -1))) <= p.radius)


# ---- 2. L(jw) real on the whole axis -------------------------------------------------------------

INTEGRATOR_CASE = LoopCase("integrator", num=((0.1, 2.0), (0.2, 1.0), (0.1015625, 0.0)),
                           den=((1.0, 4.0), (3.0, 3.0), (3.015625, 2.0), (1.015625, 1.0)),
                           delay_s=0.0, kp=0.05, ki=0.05, lam=1.0)


def test_real_loop_regression_python_control_case():
    """0.1 (s^2+2s+1.015625)/(s (s+1)(s^2+2s+1.015625)) under (0.05 s + 0.05)/s: L = 0.005/s^2."""
    L = INTEGRATOR_CASE.loop
    m = margins(L)
    assert m.phase_crossovers_rad_s == () and math.isnan(m.gm_abs) and m.wpc_rad_s is None
    assert any(n.startswith(REAL_AXIS_NOTE) for n in m.notes)
    w_gc = math.sqrt(0.005)   # |L| = 0.005/w^2 = 1
    assert len(m.gain_crossovers_rad_s) == 1 and abs(m.gain_crossovers_rad_s[0] - w_gc) <= 1e-12 * w_gc
    assert abs(m.pm_deg) <= 1e-9
    v = closed_loop_stability(L)   # marginal: closed-loop poles at +-j sqrt(0.005)
    assert not v.stable and v.axis_poles and v.rhp_poles == 0
    sys = control.feedback(_dense_tf(INTEGRATOR_CASE.plant, 0.05, 0.05))
    _, _, _, w180, _, _ = control.stability_margins(_dense_tf(INTEGRATOR_CASE.plant, 0.05, 0.05), returnall=True)
    assert np.size(w180) == 0 and np.min(np.abs(np.abs(control.poles(sys)) - w_gc)) <= 1e-9


def test_real_loop_class_pi_on_a_cancelling_plant():
    """The regression's family: k (s^2+bs+c)/(s (s+1)(s^2+bs+c)) under (kp s + kp)/s is L = k kp/s^2 after
    cancellation. The old code listed a rounding "phase crossover" on 254 of these 360 loops."""
    import itertools

    for k, kp, b, c in itertools.product([0.1, 0.3, 0.7, 1.3, 0.2], [0.05, 0.3, 0.15], [2.0, 1.0, 3.0, 0.6],
                                         [1.015625, 0.375, 1.5, 2.1, 0.3, 5.0]):
        num = ((k, 2.0), (round(k * b, 10), 1.0), (round(k * c, 10), 0.0))
        den = np.polymul([1, 1, 0], [1, b, c])
        case = LoopCase("integrator", num=num, den=tuple((float(x), float(4 - i)) for i, x in enumerate(den[:4])),
                        delay_s=0.0, kp=kp, ki=kp, lam=1.0)
        m = margins(case.loop)
        assert m.phase_crossovers_rad_s == () and math.isnan(m.gm_abs), (k, kp, b, c, m)
        assert any(n.startswith(REAL_AXIS_NOTE) for n in m.notes), (k, kp, b, c)
        w_gc = math.sqrt(k * kp)   # |L| = k kp / w^2 = 1 (up to the coefficients' rounding)
        assert len(m.gain_crossovers_rad_s) == 1 and abs(m.gain_crossovers_rad_s[0] - w_gc) <= 1e-9 * w_gc


def _cancelled(core_num, core_den, c):
    """core_num/core_den written with an extra factor (s + c) in both (coefficients rounded)."""
    f = [1.0, c]
    return FractionalTF.from_terms([(x, len(n) - 1 - i) for n in [np.polymul(core_num, f)] for i, x in enumerate(n)],
                                   [(x, len(d) - 1 - i) for d in [np.polymul(core_den, f)] for i, x in enumerate(d)])


@pytest.mark.parametrize("core_num, core_den, negative", [
    ([0.37], [1.0, 0.0, 0.0], True),                          # k/s^2
    ([0.7], [1.0, 0.0, 0.3], True),                           # k/(s^2 + a): negative above sqrt(a)
    ([0.9, 0.0, 0.45], [1.0, 0.0, 1.3, 0.0, 0.0], True),      # k (s^2 + b)/(s^2 (s^2 + a))
    ([0.2], [-1.0, 0.0, 0.6], False),                         # k/(a - s^2): L(jw) = k/(w^2 + a) > 0
])
@pytest.mark.parametrize("c", [0.3, 1.7, 11.1])
def test_real_loop_class_has_no_isolated_phase_crossovers(core_num, core_den, negative, c):
    L = _cancelled(np.array(core_num), np.array(core_den), c)
    w = np.geomspace(1.01e-3, 1.01e3, 2001)   # independent (no grid point on a crossover): L(jw) on a dense grid is real to rounding
    lw = np.polyval(core_num, 1j * w) / np.polyval(core_den, 1j * w)
    assert np.max(np.abs(lw.imag) / np.abs(lw)) <= 1e-12
    m = margins(L)
    assert m.phase_crossovers_rad_s == () and any(n.startswith(REAL_AXIS_NOTE) for n in m.notes)
    assert bool(np.any(lw.real < 0)) == negative
    if negative:   # -180 deg on a band: no one gain margin
        assert math.isnan(m.gm_abs) and m.wpc_rad_s is None
    else:
        assert any(n.endswith("the phase is 0 on the whole axis") for n in m.notes)
    # gain crossovers: sign changes of |core_num(jw)| - |core_den(jw)| on the dense grid
    nj = np.polyval(core_num, 1j * w)
    dj = np.polyval(core_den, 1j * w)
    g = np.abs(nj) - np.abs(dj)
    brackets = np.nonzero(np.sign(g[:-1]) != np.sign(g[1:]))[0]
    assert len(m.gain_crossovers_rad_s) == brackets.size
    for wc, i in zip(m.gain_crossovers_rad_s, brackets):
        assert w[i] <= wc <= w[i + 1]


def test_nearly_cancelled_loop_keeps_its_phase_crossovers():
    """Control: (s + 0.301)/((s + 0.3) s (s + 1)(s + 2)), a near-cancellation whose L(jw) is not real: its
    phase crossover is found and equals python-control's."""
    L = FractionalTF.from_terms([(1.0, 1), (0.301, 0)], [(1.0, 4), (3.3, 3), (2.9, 2), (0.6, 1)])
    m = margins(L)
    assert not any(n.startswith(REAL_AXIS_NOTE) for n in m.notes)
    sys = control.tf([1.0, 0.301], [1.0, 3.3, 2.9, 0.6, 0.0])
    gm, _, _, wpc, _, _ = control.stability_margins(sys)
    assert len(m.phase_crossovers_rad_s) == 1 and abs(m.phase_crossovers_rad_s[0] - wpc) <= 1e-9 * wpc
    assert abs(m.gm_abs - gm) <= 1e-9 * gm


# ---- 3. the parser's total work ------------------------------------------------------------------

def test_parse_work_budget_regression_sum_of_long_powers():
    """20 copies of (1+s+...+s^5)^166 (each ~4e5 term pairs): took 5.5 s; refused by the term-product budget now,
    in ~0.65 s of CPU on a quiet machine (1.07 s measured in CI with both cores busy: CPU time inflates under
    contention, so the bound is 2.5 s; the budget's exact count is test_parse_work_budget_counts_every_pair)."""
    expr = "+".join(["(1+s+s^2+s^3+s^4+s^5)^166"] * 20)
    t0 = time.process_time()
    with pytest.raises(ParseError, match=rf"needs at least \d+ term products to multiply out; the limit is "
                                         rf"{parse_mod.MAX_TERM_PRODUCTS}"):
        parse_tf(expr)
    assert time.process_time() - t0 < 2.5


def test_parse_work_budget_counts_every_pair(monkeypatch):
    """(s+1)^10: the sum s + 1 (1x1 + 1x1 numerator, 1x1 denominator pairs: 3), then the power's products
    1x2, 2x2, ..., 10x2 numerator and 10 1x1 denominator pairs (120): 123 in all."""
    monkeypatch.setattr(parse_mod, "MAX_TERM_PRODUCTS", 123)
    g = parse_tf("(s+1)^10")
    assert [t.coef for t in sorted(g.num.terms, key=lambda t: t.order)] == [math.comb(10, k) for k in range(11)]
    monkeypatch.setattr(parse_mod, "MAX_TERM_PRODUCTS", 122)
    with pytest.raises(ParseError, match="needs at least 123 term products"):
        parse_tf("(s+1)^10")
    # a sum counts its cross products too: each 1/(s+k) is 3 (its sum) + 3 (the division) pairs, and the
    # final sum 1x2 + 1x2 numerator and 2x2 denominator pairs (8): 20 in all
    monkeypatch.setattr(parse_mod, "MAX_TERM_PRODUCTS", 20)
    parse_tf("1/(s+1)+1/(s+2)")
    monkeypatch.setattr(parse_mod, "MAX_TERM_PRODUCTS", 19)
    with pytest.raises(ParseError, match="needs at least 20 term products"):
        parse_tf("1/(s+1)+1/(s+2)")


@pytest.mark.parametrize("fac, k", [("(s^2+0.2*s+4)", 3), ("(s^2+0.02*s+100)", 3), ("(s^2+0.2*s+4)", 4)])
def test_cluster_outside_the_contour_is_refused_not_guessed(fac, k):
    """Guard (refused before too): a cancelled resonant cluster whose modes outlast the Talbot contour has
    undetermined residues (returned, it gave errors 4e-6..6e-5 against y = 1 - e^-t): an AnalysisError."""
    n, d = parse_tf(f"{fac}^{k}"), parse_tf(f"{fac}^{k}*(s+1)")
    g = FractionalTF(n.num, d.num)
    with pytest.raises(AnalysisError, match="root cluster .* not determined in double precision"):
        reference_response(g, FOPID(kp=1.0, ki=1.0, lam=1.0), "setpoint", 20.0, 1e-2, signals=("y",))


# ---- 4. bands wider than the float range ------------------------------------------------------------

FOPID_1_S4 = FOPID(kp=20.0, ki=20.0, lam=0.9946577722821808, kd=5.0, mu=1.045742516008146, tf_s=0.02656287713712661)
#: breaks at ~1e-285.7 and ~1e+285.7 rad/s: (1e-100 s^1.35, s) and (s, 1e-100 s^0.65)
WIDE = "1 / (1e-100 s^1.35 + s + 1e-100 s^0.65 + 1)"


def test_wide_band_regression_fopid_fastest_mode():
    """The long profile's case (0419d73): the tuner's FO-PID design 20 + 20/s^0.99466 + 5 s^1.0457/(0.02656 s + 1)
    on 1/(s + 4): its loop's band spans more than 308 decades; the step for the time-domain check raised
    OverflowError."""
    from autotune.analysis.frequency import analysis_band, decades
    from autotune.analysis.metrics import metric_step_s
    from autotune.analysis.timeresp import fastest_mode_rad_s
    from autotune.models.controllers import loop

    plant = parse_tf("1/(s + 4)")
    L = loop(FOPID_1_S4, plant)
    lo, hi = analysis_band(L.num.without_delay(), L.den.without_delay(), extra=[1.0])
    assert hi / lo == math.inf and 308 < decades(lo, hi) < 620   # the class: the ratio is not a float
    w = fastest_mode_rad_s(plant, FOPID_1_S4)
    assert math.isfinite(w) and w > 0
    h = metric_step_s(plant, FOPID_1_S4, 20.0, 1e-3)
    assert 0 < h <= 1e-3


def test_wide_band_class_every_grid_on_the_band_is_bounded():
    """Every routine that lays a grid over a plant's or a loop's whole band, on a plant whose breaks reach
    both ends of the float range: a bounded grid (10, 20, 40 or 400 per decade over ~577 decades) or the
    routine's own typed error naming its limit, never OverflowError."""
    from autotune.analysis import refpeak
    from autotune.analysis.frequency import analysis_band, decades, log_grid
    from autotune.analysis.sbl import boundary_curves
    from autotune.analysis.timeresp import fastest_mode_rad_s
    from autotune.errors import ModelError
    from autotune.models.oustaloup import _oustaloup_pairs
    from autotune.tune_starts import _complex_root_samples

    plant = parse_tf(WIDE)
    lo, hi = analysis_band(plant.num, plant.den, extra=[1.0])
    assert hi / lo == math.inf and 570 < decades(lo, hi) < 580
    grid = log_grid(lo, hi, 20)
    assert grid.size == math.ceil(20 * decades(lo, hi)) and np.all(np.isfinite(grid))
    assert grid[0] == pytest.approx(lo, rel=1e-12) and grid[-1] == pytest.approx(hi, rel=1e-12)
    a, b = refpeak._panels(lo, hi, 4)
    assert a.size == math.ceil(4 * decades(lo, hi)) and np.all(np.isfinite(b - a))
    assert math.isfinite(fastest_mode_rad_s(plant, FOPID(kp=1.0, ki=1.0, lam=1.0)))
    try:
        curves = boundary_curves(plant, 1.0, per_decade=40)
        assert curves and all(c.kp.size == c.ki.size <= 40 * 580 + 1 for c in curves)
    except ModelError as exc:   # its sample limit, named
        assert "limit" in str(exc)
    kp, ki = _complex_root_samples(plant, 1.0, ((0.0, 10.0), (0.0, 10.0)))
    assert kp.size == ki.size <= 400 * 580
    zeros, poles = _oustaloup_pairs(0.5, 1e-200, 1e200, 5)
    assert np.all(np.isfinite(zeros)) and np.all(np.isfinite(poles)) and poles[-1] < 1e200
