"""Margins mean what they say, on random loops of every kind, and a grid finds the same crossings.

- GM: scaling L by each reported ``gm_abs_all`` (above 1: gm_increase, below: gm_decrease)
  puts a closed-loop pole on the axis at the reported crossing (|1 + k L(j w_pc)| ~ 0), and
  the closed-loop RHP count differs between k (1 - eps) and k (1 + eps).
- PM: rotating L by each reported phase margin (e^{-j pm}) puts a pole on the axis at the
  reported gain crossover; the delay margin is where the RHP count of L e^{-s T} changes.
- Ms: the reported Ms is attained at the reported frequency and no point of a dense grid
  exceeds it.
- A dense log grid (linear too with dead time) with bracketing + brentq on log|L| and Im L finds
  every reported crossing in its range, and reports nothing that is not there.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import Phase, example, given, settings

from autotune.analysis.margins import margins
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AutotuneError
from autotune.models import FractionalTF
from tests.properties import n_examples, tally, tally_filtered
from tests.properties import _reference as ref
from tests.strategies import LoopCase, loop_cases

EPS = 1e-4  # relative step across a crossing for the RHP-count change
ON_AXIS_TOL = 1e-8  # |1 + k L| at a reported crossing (|k L| = 1 there)


def _analyse(case, sensitivity=False):
    """(L, margins) or None when the analysis refuses with a typed error (counted as filtered)."""
    L = case.loop
    try:
        return L, margins(L, sensitivity=sensitivity)
    except AutotuneError:
        tally_filtered()
        return None


def _gain(k):
    return FractionalTF.gain(float(k))


def _separated(values, i, rel):
    v = values[i]
    return all(abs(math.log(x / v)) > rel for j, x in enumerate(values) if j != i and x > 0)


def _counts_across(L, gains, i):
    """``(rhp below, rhp above, step)``: the RHP counts of ``k (1 -+ step) L`` across the i-th crossing gain k,
    from the step EPS widened (x10, at most 3 times) while either side is still reported on the axis: at a
    flat phase crossing the pole leaves the axis slowly (1/(s^2 + 0.125 s^0.9 + 1) under 3 + 2/s^1.3: damping
    1.1e-10 at k (1 -+ 1e-4), mpmath's root; inside AXIS_TOL, so "marginal"). None when the step would reach
    another crossing first (two crossings at the same gain may cancel in the count) or none leaves the axis."""
    k = gains[i]
    for step in (EPS, 10 * EPS, 100 * EPS, 1000 * EPS):
        if not _separated(gains, i, 20 * step):
            return None
        lo, hi = (closed_loop_stability(L.series(_gain(k * (1 + sgn * step)))) for sgn in (-1, 1))
        if not (lo.axis_poles or hi.axis_poles):
            return lo.rhp_poles, hi.rhp_poles, step
    return None


@settings(max_examples=n_examples(200))
@given(loop_cases())
@example(LoopCase("fo_commensurate", num=((1.0, 0.0),), den=((1.0, 2.0), (0.125, 0.9), (1.0, 0.0)), delay_s=0.0,
                  kp=3.0, ki=2.0, lam=1.3))  # a flat crossing: the long profile's finding (see _counts_across)
@example(LoopCase("high_degree", num=((1.0, 2.0), (-3.3961554350868776e-06, 1.0), (4.000000000002883, 0.0)),
                  den=((1.0, 14.0), (18.0, 13.0), (153.0, 12.0), (816.0, 11.0), (3056.0, 10.0), (8512.0, 9.0),
                       (18200.0, 8.0), (30368.0, 7.0), (39760.0, 6.0), (40672.0, 5.0), (32016.0, 4.0), (18816.0, 3.0),
                       (7808.0, 2.0), (2048.0, 1.0), (256.0, 0.0)), delay_s=0.0, kp=1.0, ki=1.0, lam=1.0))
def test_scaling_by_the_gain_margin_puts_a_pole_on_the_axis(case):
    tally()
    got = _analyse(case)
    if got is None:
        return
    L, m = got
    assert len(m.gm_abs_all) == len(m.phase_crossovers_rad_s)
    for i, (k, w) in enumerate(zip(m.gm_abs_all, m.phase_crossovers_rad_s)):
        if not math.isfinite(k):
            continue
        lw = complex(L.freqresp(w)) if w > 0 else L.dc_gain()
        # L(jw) here is the multiplied-out sums' (margins may take high degrees from certified cells): as exact as
        # their rounding allows, 64 ulps of each sum's terms over its value (the rerun's degree-14 loop with a zero
        # 1.7e-6 off the axis at 2 rad/s: |1 + k L| = 1.1e-8 from freqresp's rounding)
        assert abs(1 + k * lw) <= ON_AXIS_TOL + _rounding(L, w), (case, i, k, w, lw)
        if not (1e-8 < k < 1e8):
            continue  # extreme k: see the bounded-time property
        try:
            counts = _counts_across(L, m.gm_abs_all, i)
        except AutotuneError:
            tally_filtered()
            continue
        if counts is None:  # crossings too close to step across one alone, or a pole too slow to leave the axis
            continue
        below, above, step = counts
        assert below != above, (case, i, k, w, below, above, step)
    # the headline numbers are the crossings they name
    up = [g for g in m.gm_abs_all if g > 1]
    down = [g for g in m.gm_abs_all if 0 < g < 1]
    assert m.gm_increase_db == (20 * math.log10(min(up)) if up else math.inf)
    assert m.gm_decrease_db == (20 * math.log10(max(down)) if down else -math.inf)


#: relative accuracy of a reported crossing frequency that the on-axis checks allow for (times |d log|L| / d log w|)
W_REL_TOL = 1e-11


def _rounding(L, w):
    """64 ulps of ``L.freqresp(w)``'s relative rounding: each part's term magnitudes over its value at jw."""
    if not w > 0:
        return 0.0
    out = 0.0
    for q in (L.num, L.den):
        val = abs(complex(q.at_jw(np.array([w]))[0]))
        size = sum(abs(t.coef) * w**t.order for t in q.terms)
        out += size / val if val > 0 else math.inf
    return 64 * 2.0**-53 * out


def _phase_tol(L, w):
    """How far (relative) a double-precision search may put the zero of Im L at w: 64 ulps of |L| over the
    slope ``|d arg L / d log w|`` there (a flat crossing, the phase within 1e-8 of -180 deg over decades, is
    located only to ~1e-7; the dense grid's brentq put 52729.1577 for the true 52729.15140 of (7 + 1/s^1.5) /
    (0.25 s^3.5 + s^1.75 + s^1.5), which margins listed to 2e-15), and at least 1e-7."""
    a, b = np.angle(L.freqresp(np.array([w * (1 - 1e-6), w * (1 + 1e-6)])))
    slope = abs(math.remainder(b - a, 2 * math.pi)) / 2e-6
    return max(1e-7, 64 * 2.0**-53 / slope) if slope > 0 else math.inf


def _log_slope(L, w):
    """``|d log|L| / d log w|`` at w (central difference over 1e-7 relative)."""
    a, b = np.log(np.abs(L.freqresp(np.array([w * (1 - 1e-7), w * (1 + 1e-7)]))))
    return abs(b - a) / 2e-7 if np.isfinite(a) and np.isfinite(b) else 0.0


@settings(max_examples=n_examples(200))
@given(loop_cases())
@example(LoopCase("unstable", num=((1.0, 2.0), (1.0, 0.0)), den=((1.0, 2.0), (1.0, 0.0)), delay_s=0.0, kp=1.0,
                  ki=1.0, lam=1.0))  # the long profile's finding: s^2 + 1 cancels on the axis (no crossover at w = 1)
@example(LoopCase("unstable", num=((1.0, 2.0), (1.0, 0.0)), den=((1.0, 2.0), (-2e-05, 1.0), (1.0000000001, 0.0)),
                  delay_s=0.0, kp=1.0, ki=1.0, lam=1.0))  # the rerun (2822a2d): a pole 5e-8 from the zero at j:
# d log|L| / d log w = 5e4 at the crossover 1.00001, where |L| = 1 - 5.7e-8 (w known to 1.1e-12 relative)
@example(LoopCase("fo_commensurate", num=((2.355411393044064, 0.0),), den=((0.5, 2.5), (2.64950250806058, 1.5),
                  (0.2, 0.0)), delay_s=0.0, kp=19.303738132965453, ki=0.01, lam=0.5))  # the rerun (06a517c)
def test_rotating_by_the_phase_margin_puts_a_pole_on_the_axis(case):
    tally()
    got = _analyse(case)
    if got is None:
        return
    L, m = got
    assert len(m.pm_deg_all) == len(m.gain_crossovers_rad_s)
    for pm, w in zip(m.pm_deg_all, m.gain_crossovers_rad_s):
        lw = complex(L.freqresp(w))
        tol = ON_AXIS_TOL + W_REL_TOL * _log_slope(L, w)  # a steep crossing: |L| there is known as well as w is
        assert abs(abs(lw) - 1) <= tol, (case, w, lw, tol)
        assert abs(1 + complex(math.cos(math.radians(pm)), -math.sin(math.radians(pm))) * lw) <= tol, (case, pm, w)
    if not m.gain_crossovers_rad_s or not L.is_strictly_proper:
        return
    try:
        stable = closed_loop_stability(L).stable
    except AutotuneError:
        tally_filtered()
        return
    if not stable:
        return
    # the delay margin: the smallest extra dead time that rotates a gain crossover onto -1
    ratios = sorted(np.remainder(np.deg2rad(m.pm_deg_all), 2 * np.pi) / np.array(m.gain_crossovers_rad_s))
    dm = m.delay_margin_s
    assert dm == ratios[0]
    if len(ratios) > 1 and ratios[1] < dm * (1 + 20 * EPS) or not (1e-6 < dm < 1e4):
        tally_filtered()
        return

    def with_delay(t):
        return L.series(FractionalTF.from_terms([(1.0, 0)], [(1.0, 0)], delay_s=t))

    # a PM of 4e-4 deg (the rerun's (2.355/(0.5 s^2.5 + 2.65 s^1.5 + 0.2)) under 19.3 + 0.01/s^0.5): dm (1 -+ 1e-4)
    # leaves the pole ~1e-10 from the axis, "marginal" within AXIS_TOL; the step is widened (x10, at most 3 times)
    # while either side is reported on the axis, as for the gain margin (_counts_across)
    for step in (EPS, 10 * EPS, 100 * EPS, 1000 * EPS):
        if len(ratios) > 1 and ratios[1] < dm * (1 + 20 * step):
            break
        try:
            below, above = (closed_loop_stability(with_delay(dm * (1 + sgn * step))) for sgn in (-1, 1))
        except AutotuneError:
            break
        if below.axis_poles or above.axis_poles:
            continue
        assert below.stable and not above.stable, (case, dm, step, below, above)
        return
    tally_filtered()


@settings(max_examples=n_examples(200))
@given(loop_cases())
def test_ms_is_the_peak_of_the_sensitivity(case):
    tally()
    got = _analyse(case, sensitivity=True)
    if got is None:
        return
    L, m = got
    try:
        w = ref.grid(L)
    except ref.GridTooLarge:
        tally_filtered()
        return
    peak, w_peak = ref.abs_s_max(L, w)
    assert peak <= m.ms * (1 + 1e-9), (case, m.ms, m.wms_rad_s, peak, w_peak)
    if m.wms_rad_s is not None and 0 < m.wms_rad_s < math.inf:
        at = 1.0 / abs(1 + complex(L.freqresp(m.wms_rad_s)))
        assert abs(at - m.ms) <= 1e-9 * m.ms, (case, m.ms, at)
        near = m.wms_rad_s * np.linspace(1 - 1e-3, 1 + 1e-3, 2001)
        local, _ = ref.abs_s_max(L, near)
        assert local <= m.ms * (1 + 1e-9), (case, m.ms, local)


def _match(found, reported, rel=1e-7):
    """Indices of ``found`` with no reported value within ``rel``."""
    reported = np.asarray(reported, dtype=float)
    return [x for x in found if not np.any(np.abs(reported - x) <= rel * x)]


@settings(max_examples=n_examples(200))
@given(loop_cases())
@example(LoopCase("rational", num=((31.622776601683793, 3.0), (126.49110640673517, 1.0)),
                  den=((1.0, 3.0), (3.0, 2.0), (4.0, 1.0), (2.0, 0.0)), delay_s=0.0, kp=9.0, ki=1.0, lam=1.0))
@example(LoopCase("unstable", num=((-1.0, 0.0),), den=((1.0, 4.0), (-1.0078125, 3.0), (0.4950971876000001, 2.0),
                  (-1.0077923438507814, 1.0), (-0.5048727148942382, 0.0)), delay_s=0.0, kp=1.0, ki=1.0, lam=1.0))
# the rerun (2822a2d): degree 5, the cells' phase crossovers listed the axis pole at 0.99999 (GM 8e-17)
@example(LoopCase("rational_delay", num=((-1.0, 2.0), (-3.0625, 0.0)), den=((1.0, 3.0), (5.5, 2.0), (6.5625, 1.0),
                  (2.25, 0.0)), delay_s=1.546875, kp=1.25, ki=2.5, lam=1.0))
# the rerun (b0cac1a): the crossing at 1.7394 rad/s, 0.6 % below the axis zero at 1.75, shared a grid cell with
# the zero's sign flip of Im L and was missed
@example(LoopCase("unstable", num=((1.0, 2.0), (4.0, 0.0)), den=((1.0, 2.0), (-2e-05, 1.0), (4.0000000001, 0.0)),
                  delay_s=0.0, kp=2.0, ki=1.0, lam=1.0))
# the rerun (710083e): gain crossovers beside the axis zero at 2 (a pole 2e-5 from it) 1.2e-11 off in w, |L| - 1 = 3e-6
@example(LoopCase("unstable", num=((1.0, 2.0), (2.25, 0.0)), den=((1.0, 4.0), (4.5, 2.0), (5.0625, 0.0)), delay_s=0.0,
                  kp=1.0, ki=0.125, lam=1.0))
# the rerun (072a26a): the double axis pole (s^2 + 2.25)^2 over the zero s^2 + 2.25 was not cancelled (its root
# 1.49999999, 1e-8 from the zero's); "gain crossovers" at the pole, where |L| is infinite
@example(LoopCase("rational_delay", num=((1.0, 0.0),), den=((1.0, 1.0), (3.375, 0.0)), delay_s=0.01, kp=0.05078125,
                  ki=7.125, lam=1.0))
# the rerun (40aca28): the crossing at 33.46 rad/s lay between the first listing round's end and the second's
# first grid point
@example(LoopCase("fo_commensurate", num=((1.0, 0.0),), den=((0.25, 2.0), (1.0, 0.25), (1.0, 0.0)), delay_s=0.0,
                  kp=7.0, ki=1.0, lam=1.5))
# the rerun (06a517c): a flat crossing (phase within 1e-8 of -180 deg) that the reference's brentq put 1.2e-7 off
def test_a_dense_grid_finds_the_reported_crossings_and_no_others(case):
    tally()
    got = _analyse(case)
    if got is None:
        return
    L, m = got
    try:
        w = ref.grid(L)
    except ref.GridTooLarge:
        tally_filtered()
        return
    wgc, wpc = ref.crossings(L, w)
    lo, hi = w[0], w[-1]
    rep_gc = [x for x in m.gain_crossovers_rad_s if lo < x < hi]
    rep_pc = [x for x in m.phase_crossovers_rad_s if lo < x < hi]
    stop = ref.delay_tail_stop(m.notes)
    wpc = wpc[wpc <= stop]
    assert not _match(wgc, rep_gc), ("gain crossover missed", case, _match(wgc, rep_gc), m.gain_crossovers_rad_s)
    missed = [x for x in _match(wpc, rep_pc)
              if not np.any(np.abs(np.asarray(rep_pc, dtype=float) - x) <= _phase_tol(L, x) * x)]
    assert not missed, ("phase crossover missed", case, missed, m.phase_crossovers_rad_s)
    # reported but not on the grid: a tangency (no sign change), or a crossing narrower than the grid's step (the
    # dip of |L| beside an axis zero: 1.9956 and 2.0044 rad/s around the zero at 2 of 31.6 s (s^2 + 4) / ((s + 1)
    # (s^2 + 2 s + 2)) under 9 + 1/s, found by the long profile): either way it must be one, |L| = 1 or arg L = -180
    for x in _match(rep_gc, wgc):
        lw = complex(L.freqresp(x))
        assert abs(math.log(abs(lw))) <= ON_AXIS_TOL + W_REL_TOL * _log_slope(L, x), (
            "reported gain crossover is none", case, x, lw)
    for x in _match(rep_pc, wpc):
        lw = complex(L.freqresp(x))
        assert abs(lw.imag) <= ON_AXIS_TOL * abs(lw) and lw.real < 0, ("reported phase crossover is none", case, x, lw)


@settings(phases=[Phase.explicit])
@given(loop_cases())
@example(LoopCase("unstable", num=((1.0, 0.0),), den=((1.0, 3.0), (1.0, 2.0), (1.0, 1.0), (1.0, 0.0)), delay_s=0.0,
                  kp=1.0, ki=1.0, lam=1.5))
@example(LoopCase("unstable", num=((1.0, 0.0),), den=((1.0, 3.0), (1.0, 2.0), (0.09, 1.0), (0.09, 0.0)), delay_s=0.0,
                  kp=1.0, ki=1.0, lam=1.3))
@example(LoopCase("unstable", num=((1.0, 0.0),), den=((1.0, 3.0), (1.0, 2.0), (1.0, 1.0), (1.0, 0.0)), delay_s=0.0,
                  kp=1.0, ki=1.0, lam=1.9))
def test_class3_axis_pole_with_fo_controller_regression(case):
    """1/((s+1)(s^2+1)) with 1 + 1/s^1.5 (was: a false phase crossover at 8.9e-16 rad/s, GM 2.6e-23,
    from the rounding residue the division by s^2 + w0^2 left as a lowest-order term). The reported
    phase crossovers are the grid's (1e-18 .. 1e4 rad/s, Im L bracketed, the pole excluded) and
    Matignon's RHP count of D0 + k N0 changes across each GM (0.99 GM vs 1.01 GM)."""
    from tests.bad_input_cases.axis_poles_fo import grid_phase_crossovers, matignon_rhp

    L = case.loop
    m = margins(L, sensitivity=False)
    grid_pc = grid_phase_crossovers(L, [1.0, 0.3])
    assert len(m.phase_crossovers_rad_s) == len(grid_pc), (case, m.phase_crossovers_rad_s, grid_pc)
    for x, r in zip(sorted(m.phase_crossovers_rad_s), sorted(grid_pc)):
        assert abs(x - r) <= 1e-9 * r, (case, m.phase_crossovers_rad_s, grid_pc)
    assert all(g > 1e-8 for g in m.gm_abs_all), (case, m.gm_abs_all)
    for k, w in zip(m.gm_abs_all, m.phase_crossovers_rad_s):
        assert abs(1 + k * complex(L.freqresp(w))) <= ON_AXIS_TOL, (case, k, w)
        assert matignon_rhp(L, 0.99 * k) != matignon_rhp(L, 1.01 * k), (case, k)
