"""Reference responses of loops where a pole at s = 0 of C or G cancels a zero of the other in L = C G
(a plant zero at the origin, s^a, under integral action s^-lam): the signals keep the part of s^k that
L loses, so y settles where it should and u grows like t^(pow - 1).

Cross-checks: python-control (integer loops, exact state-space simulation of y/r, u/r, ... built
as transfer functions), the stepping mode converging to the reference (fractional loops), the
FO-PI with lam = 1 against the integer PI, ISE by Parseval against the time integral.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from autotune.analysis.metrics import ise_parseval, response_metrics
from autotune.analysis.simulate import simulate
from autotune.analysis.invlap import origin_part as _origin_part
from autotune.analysis.timeresp import GROWTH_NOTE, _signals, reference_response
from autotune.errors import AnalysisError
from autotune.models import FractionalTF, fopi, pi
from autotune.models.quasipolynomial import QuasiPolynomial

S = control.tf("s")

#: integer loops: (label, num, den, kp, ki) of G = num/den, PI kp + ki/s
INTEGER = [
    ("s/(s2+s+1)", [1, 0], [1, 1, 1], 1.0, 1.0),
    ("2s/(s+1)^2", [2, 0], [1, 2, 1], 0.5, 2.0),
    ("s^2/(s+1)^3", [1, 0, 0], [1, 3, 3, 1], 1.0, 1.0),
    ("s(s+2)/(s+1)^3", [1, 2, 0], [1, 3, 3, 1], 2.0, 0.7),
]


def _plant(num, den, delay_s=0.0) -> FractionalTF:
    n, d = len(num) - 1, len(den) - 1
    return FractionalTF.from_terms([(c, n - i) for i, c in enumerate(num) if c],
                                   [(c, d - i) for i, c in enumerate(den) if c], delay_s)


def _control_signals(num, den, kp, ki, which):
    """y, u, e per unit step of ``which`` as python-control transfer functions (no cancellation)."""
    g = control.tf(num, den)
    c = kp + ki / S
    one = control.tf([1], [1])
    if which == "setpoint":
        return {"y": g * c / (one + g * c), "u": c / (one + g * c), "e": one / (one + g * c)}
    if which == "load":
        return {"y": g / (one + g * c), "u": -(g * c) / (one + g * c), "e": -g / (one + g * c)}
    return {"y": one / (one + g * c), "u": -c / (one + g * c), "e": -one / (one + g * c)}


@pytest.mark.parametrize("which", ["setpoint", "load", "output"])
@pytest.mark.parametrize("label,num,den,kp,ki", INTEGER, ids=[c[0] for c in INTEGER])
def test_integer_loops_match_python_control(label, num, den, kp, ki, which):
    t = np.linspace(0.0, 12.0, 1201)
    ref = reference_response(_plant(num, den), pi(kp, ki), which, 12.0, 0.01)
    for name, sys in _control_signals(num, den, kp, ki, which).items():
        want = control.forced_response(sys, t, np.ones_like(t)).outputs
        got = getattr(ref, name)
        scale = max(1.0, float(np.max(np.abs(want))))
        assert np.max(np.abs(got - want)) <= 1e-8 * scale, (name, float(np.max(np.abs(got - want))))


def test_u_ramps_and_says_so():
    """s/(s^2+s+1) with 1 + 1/s: y -> 1/2, and u = 1/2 + t/2 + (decaying) by the final-value
    expansion U(s) = (s+1)(s^2+s+1)/(s^2 (s^2+2s+2)) = 1/(2 s^2) + 1/(2 s) + ..."""
    g = _plant([1, 0], [1, 1, 1])
    ref = reference_response(g, pi(1, 1), "setpoint", 40.0, 0.01)
    assert abs(ref.y[-1] - 0.5) < 1e-12 and abs(ref.e[-1] - 0.5) < 1e-12
    assert abs(ref.u[-1] - (0.5 + 0.5 * 40.0)) < 1e-10
    assert ref.notes[0].startswith(GROWTH_NOTE) and "u ~ t^1" in ref.notes[0]
    with pytest.raises(AnalysisError, match="grows without bound"):
        response_metrics(ref)
    # y alone does not grow: no note, its metrics stand
    only_y = reference_response(g, pi(1, 1), "setpoint", 40.0, 0.01, signals=("y",))
    assert not any(n.startswith(GROWTH_NOTE) for n in only_y.notes)
    assert response_metrics(only_y).overshoot_pct == 0.0


def test_origin_part_integer_closed_form():
    """``(s+1)(s^2+s+1) / (s^2 (s^2+2s+2))`` at s = 0: c_2 = 1/2, c_1 = 1/2 (hand expansion)."""
    num = QuasiPolynomial.from_terms([(1, 3), (2, 2), (2, 1), (1, 0)])
    q = QuasiPolynomial.from_terms([(1, 2), (2, 1), (2, 0)])
    assert _origin_part(num, q, 2.0) == pytest.approx([0.5, 0.5], abs=1e-15)


def test_signal_powers():
    """The signal numerators are divided by as much of the cancelled s^k as they hold."""
    c, g = fopi(1.0, 1.0, 0.7).tf(), FractionalTF.from_terms([(1, 0.5)], [(1, 1), (1, 0)])
    sig = _signals(c, g, "setpoint")   # k = 0.5: y, e hold it; u = nc dg does not
    assert (sig.pow_y, sig.pow_e, sig.pow_u) == (1.0, 1.0, 1.5)
    sig = _signals(c, FractionalTF.from_terms([(1, 1.0)], [(1, 1), (1, 0)]), "load")   # k = 0.7
    assert (sig.pow_y, sig.pow_e, sig.pow_u) == (1.0, 1.0, 1.0)


@pytest.mark.parametrize("which", ["setpoint", "load", "output"])
def test_delayed_integer_loop_matches_stepping(which):
    """s e^{-0.5 s}/(s^2+s+1) with 1 + 1/s: the method of steps against the stepping mode (exact on
    integer loops up to its second-order step error: 1e-4 s gives ~1e-9)."""
    g = _plant([1, 0], [1, 1, 1], 0.5)
    ref = reference_response(g, pi(1, 1), which, 5.0, 1e-3)
    st = simulate(g, pi(1, 1), which, 5.0, 1e-4, "stepping")
    for name in "yue":
        err = np.max(np.abs(getattr(ref, name) - np.interp(ref.t_s, st.t_s, getattr(st, name))))
        assert err < 5e-9, (name, err)
    assert ref.error_estimate < 1e-9
    if which != "load":
        assert ref.notes[0].startswith(GROWTH_NOTE)


FRACTIONAL = [
    ("s^0.5/(s+1), lam 0.7", [(1, 0.5)], [(1, 1), (1, 0)], 0.0, 0.7),
    ("s^0.5/(s+1), lam 0.5", [(1, 0.5)], [(1, 1), (1, 0)], 0.0, 0.5),
    ("s^0.5 e^-0.3s/(s+1), lam 0.7", [(1, 0.5)], [(1, 1), (1, 0)], 0.3, 0.7),
]


@pytest.mark.parametrize("which", ["setpoint", "load", "output"])
@pytest.mark.parametrize("label,num,den,delay,lam", FRACTIONAL, ids=[c[0] for c in FRACTIONAL])
def test_fractional_loops_stepping_converges_to_reference(label, num, den, delay, lam, which):
    """The stepping mode's error against the reference shrinks with its step (order ~1.5 here, the
    t^0.5 start of a fractional loop) down to a few 1e-6: the reference is the limit."""
    g, c = FractionalTF.from_terms(num, den, delay), fopi(1.0, 1.0, lam)
    ref = reference_response(g, c, which, 2.0, 1e-3)
    errs = []
    for dt in (2e-4, 1e-4):
        st = simulate(g, c, which, 2.0, dt, "stepping")
        errs.append(max(float(np.max(np.abs(getattr(ref, n) - np.interp(ref.t_s, st.t_s, getattr(st, n)))))
                        for n in "yue"))
    assert errs[1] < errs[0] / 2.0 and errs[1] < 1.5e-5, errs
    assert ref.error_estimate < 1e-8


@pytest.mark.parametrize("delay", [0.0, 0.4])
@pytest.mark.parametrize("a,lam", [(1.2, 0.8), (0.5, 0.7), (0.3, 1.0), (1.0, 0.6)])
def test_setpoint_y_and_load_u_depend_on_l_only(a, lam, delay):
    """Y_setpoint = L/(s(1+L)) and U_load = -L/(s(1+L)) depend on L = C G alone: the loop built as
    C = 1 + 1/s^lam with G = s^a/(s^2+s+1) (s^min(a, lam) cancelled) equals the same L given as the
    plant under a unit gain (nothing cancels, the path as it was)."""
    g = FractionalTF.from_terms([(1, a)], [(1, 2), (1, 1), (1, 0)], delay)
    c = fopi(1.0, 1.0, lam)
    as_plant = c.tf().series(g)
    unit = fopi(1.0, 0.0, lam)
    ref = reference_response(g, c, "setpoint", 6.0, 1e-3)
    same = reference_response(as_plant, unit, "setpoint", 6.0, 1e-3)
    load = reference_response(g, c, "load", 6.0, 1e-3, signals=("u",))
    bound = 2 * (ref.error_estimate + same.error_estimate + load.error_estimate) + 1e-11
    assert np.max(np.abs(ref.y - same.y)) <= bound
    assert np.max(np.abs(ref.e - same.e)) <= bound
    assert np.max(np.abs(load.u + same.y)) <= bound


def test_fractional_u_growth_closed_form():
    """G = s^0.5/(s+1), C = 1 + 1/s^0.7: U(s) = (1 + s^0.7 + s + s^1.7) / (s^1.5 Q), Q = 1 + s^0.2 + s^0.7
    + s^1.2. By hand, num/Q = 1 - s^0.2 + s^0.4 - s^0.6 + 0 s^0.7 + s^0.8 + s^0.9 + 0 s + O(s^1.1), so
    u(t) = sum c_g t^(0.5 - g) / Gamma(1.5 - g) + O(t^-0.6) for large t (the modes have decayed)."""
    g, c = FractionalTF.from_terms([(1, 0.5)], [(1, 1), (1, 0)]), fopi(1.0, 1.0, 0.7)
    ref = reference_response(g, c, "setpoint", 2000.0, 1.0, signals=("u",))
    assert "u ~ t^0.5" in ref.notes[0]
    series = [(0.0, 1), (0.2, -1), (0.4, 1), (0.6, -1), (0.8, 1), (0.9, 1)]
    for t in (500.0, 2000.0):
        want = sum(cg * t ** (0.5 - gam) / math.gamma(1.5 - gam) for gam, cg in series)
        rest = 3 * t ** -0.6 / math.gamma(0.4)   # the next terms: c_1.1 = -2, c_1.2 = -1, ...
        assert abs(ref.u[int(t)] - want) < rest, (t, ref.u[int(t)], want, rest)


def test_lam_one_equals_integer_pi():
    g = _plant([1, 0], [1, 1, 1])
    a = reference_response(g, fopi(1.0, 1.0, 1.0), "setpoint", 10.0, 0.01)
    b = reference_response(g, pi(1.0, 1.0), "setpoint", 10.0, 0.01)
    for name in "yue":
        assert np.max(np.abs(getattr(a, name) - getattr(b, name))) < 1e-12


@pytest.mark.parametrize("num,den,lam,beta", [([(1, 1)], [(1, 2), (1, 1), (1, 0)], 1.0, math.inf),
                                              ([(1, 1.5)], [(1, 2), (2, 1), (1, 0)], 0.5, 1.5),
                                              ([(1, 1.2)], [(1, 2), (1, 1), (1, 0)], 0.8, 1.2)])
def test_ise_load_parseval_equals_time_integral(num, den, lam, beta):
    """ISE of the load error by Parseval (over the reduced signal numerators) equals the time
    integral of the reference e^2; the load error decays like t^-beta (E ~ s^(beta - 1) at 0), so
    the part beyond the horizon T is about e(T)^2 T / (2 beta - 1)."""
    g, c = FractionalTF.from_terms(num, den), fopi(1.0, 1.0, lam)
    parseval = ise_parseval(g, c, "load")
    ref = reference_response(g, c, "load", 400.0, 1e-3, signals=("e",))
    tail = 2 * ref.e[-1] ** 2 * 400.0 / (2 * beta - 1)
    time_ise = float(np.sum(0.5 * (ref.e[1:] ** 2 + ref.e[:-1] ** 2) * np.diff(ref.t_s)))
    assert abs(parseval - time_ise) < 1e-6 * parseval + tail, (parseval, time_ise, tail)


def test_setpoint_ise_is_infinite_when_e_settles_off_zero():
    """y -> 1/2 on s/(s^2+s+1) with a PI: e -> 1/2, so ISE over 0..inf is infinite."""
    assert ise_parseval(_plant([1, 0], [1, 1, 1]), pi(1, 1), "setpoint") == math.inf


def test_origin_expansion_is_bounded():
    """Orders down to 1e-4 would need ~10^4 terms of Q's expansion at s = 0: a typed error, before the work."""
    g = FractionalTF.from_terms([(1, 1)], [(1, 1.0001), (1, 1e-4), (1, 0)])
    with pytest.raises(AnalysisError, match="needs more than .* terms .*use method='stepping'"):
        reference_response(g, pi(1, 1), "setpoint", 1.0, 0.01, signals=("u",))
