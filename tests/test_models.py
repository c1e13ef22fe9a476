"""Models: FractionalTF evaluation and interconnection, the string parser, validation, FOPID, DC motor.

Every reference value below is computed independently of the code under test: plain
Python ``cmath`` sums of ``c * s**a * exp(-s tau)`` over the *original* (unmerged)
term lists, with the principal branch written out by hand.

Tolerances are relative to the magnitude the floating-point result can honestly
claim: ``_Ref`` carries, next to each reference value, the sum of the absolute
values of the terms that produced it (propagated through +, *, /). The comparison
is ``|got - want| <= rtol * scale``; for well-conditioned points the scale is of
the order of ``|want|``, so a wrong sign, order, branch or delay fails by O(1).
"""

from __future__ import annotations

import cmath
import math

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from autotune.analysis.margins import margins
from autotune.errors import ImproperLoopError, ModelError, ParseError
from autotune.models import FOPID, TABLE_I, DCMotor, FractionalTF, loop, table1_plant
from autotune.models.quasipolynomial import QuasiPolynomial

RTOL = 1e-12
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ----- independent reference arithmetic ------------------------------------------------


class _Ref:
    """A complex value with the absolute-sum magnitude that bounds its rounding error."""

    def __init__(self, v: complex, m: float):
        self.v, self.m = complex(v), float(m)

    def __add__(self, o):
        o = _lift(o)
        return _Ref(self.v + o.v, self.m + o.m)

    __radd__ = __add__

    def __mul__(self, o):
        o = _lift(o)
        return _Ref(self.v * o.v, self.m * o.m)

    __rmul__ = __mul__

    def __neg__(self):
        return _Ref(-self.v, self.m)

    def __sub__(self, o):
        return self + (-_lift(o))

    def __rsub__(self, o):
        return _lift(o) + (-self)

    def __truediv__(self, o):
        o = _lift(o)
        return _Ref(self.v / o.v, self.m / abs(o.v) + abs(self.v) * o.m / abs(o.v) ** 2)

    def __rtruediv__(self, o):
        return _lift(o) / self


def _lift(x) -> _Ref:
    return x if isinstance(x, _Ref) else _Ref(complex(x), abs(complex(x)))


def jpow(w: float, a: float) -> complex:
    """``(j w)**a`` on the principal branch, written out: ``w**a exp(j a pi/2)``."""
    if a == 0:
        return 1.0 + 0j
    return w**a * cmath.exp(1j * a * math.pi / 2)


def qp_at_jw(terms, w: float, delay_s: float = 0.0) -> _Ref:
    """``sum c (j w)**a exp(-j w tau)`` over (c, a[, tau]) terms, plus an extra common delay."""
    v, m = 0j, 0.0
    for t in terms:
        c, a = t[0], t[1]
        tau = (t[2] if len(t) > 2 else 0.0) + delay_s
        x = c * jpow(w, a) * cmath.exp(-1j * w * tau)
        v += x
        m += abs(x)
    return _Ref(v, m)


def qp_at_s(terms, s: complex, delay_s: float = 0.0) -> _Ref:
    """``sum c s**a exp(-s tau)`` with Python's principal-branch complex power."""
    v, m = 0j, 0.0
    for t in terms:
        c, a = t[0], t[1]
        tau = (t[2] if len(t) > 2 else 0.0) + delay_s
        x = c * (s**a if a else 1.0) * cmath.exp(-s * tau)
        v += x
        m += abs(x)
    return _Ref(v, m)


def assert_close(got, want: _Ref, rtol: float = RTOL):
    got = complex(got)
    assert abs(got - want.v) <= rtol * want.m, (got, want.v, want.m)


# ----- strategies --------------------------------------------------------------------

coef = st.builds(lambda mag, neg: -mag if neg else mag, st.floats(0.01, 10.0), st.booleans())
pos_coef = st.floats(0.01, 10.0)
# Orders and delays are drawn on a 1e-9 grid: the model canonicalises both to 12 decimals
# (so that 1.2 + 1.0 merges with 2.2), and at w = 1e3 rounding an arbitrary float order
# at 1e-12 would alone move w**a by ~1e-11 relative.
_grid = lambda x: round(x, 9)
any_order = st.one_of(st.sampled_from([0.0, 0.5, 1.0, 1.2, 2.0, 2.2]), st.floats(0.0, 3.0).map(_grid))
small_order = st.one_of(st.sampled_from([0.0, 0.5, 1.0, 1.5, 2.0]), st.floats(0.0, 2.0).map(_grid))
delay = st.one_of(st.just(0.0), st.floats(0.0, 2.0).map(_grid))
freq = st.floats(-3.0, 3.0).map(lambda x: 10.0**x)
gain = lambda lo, hi: st.floats(lo, hi, allow_subnormal=False)  # subnormals lose relative precision


def term_lists(c=coef, order=any_order, min_size=1, max_size=4, unique=False):
    kw = {"unique_by": lambda t: round(t[1], 9)} if unique else {}
    return st.lists(st.tuples(c, order), min_size=min_size, max_size=max_size, **kw)


# right-half-plane points in the sector |arg s| <= pi/6: with positive coefficients and
# orders <= 2 every term of a denominator has Re > 0, so denominators are well conditioned
rhp_point = st.builds(
    lambda r, th: cmath.rect(r, th), st.floats(-1.3, 1.3).map(lambda x: 10.0**x), st.floats(-math.pi / 6, math.pi / 6)
)


@st.composite
def tf_and_terms(draw, delayed=None, proper=False):
    num = draw(term_lists(coef, small_order, 1, 3))
    den = draw(term_lists(pos_coef, small_order, 1, 3, unique=True))
    top = max(a for _, a in num)
    if proper and max(a for _, a in den) < top:
        den.append((draw(pos_coef), top))
    tau = draw(delay) if delayed is None else (round(draw(st.floats(0.05, 2.0)), 9) if delayed else 0.0)
    return FractionalTF.from_terms(num, den, tau), num, den, tau


def ref_tf_at_s(num, den, tau, s) -> _Ref:
    return qp_at_s(num, s, tau) / qp_at_s(den, s)


# ----- evaluation ----------------------------------------------------------------------


@SETTINGS
@given(term_lists(), term_lists(unique=True), delay, st.lists(freq, min_size=1, max_size=5))
def test_freqresp_is_the_direct_formula(num, den, tau, ws):
    G = FractionalTF.from_terms(num, den, tau)
    got = G.freqresp(np.array(ws))
    assert got.shape == (len(ws),)
    for w, g in zip(ws, got):
        want = qp_at_jw(num, w, tau) / qp_at_jw(den, w)
        assert_close(g, want)


@SETTINGS
@given(term_lists(), term_lists(unique=True), delay, st.lists(freq, min_size=1, max_size=5))
def test_call_on_the_imaginary_axis_agrees_with_freqresp(num, den, tau, ws):
    G = FractionalTF.from_terms(num, den, tau)
    w = np.array(ws)
    via_call = G(1j * w)
    via_freqresp = G.freqresp(w)
    for w1, a, b in zip(ws, via_call, via_freqresp):
        scale = (qp_at_jw(num, w1, tau) / qp_at_jw(den, w1)).m
        assert abs(a - b) <= RTOL * scale, (w1, a, b)


def test_principal_branch_matches_python_complex_power():
    # the hand formula used above is the principal branch of Python's own complex power
    for w in (0.01, 0.7, 3.0, 250.0):
        for a in (0.3, 1.0, 1.2, 2.0, 2.7):
            assert abs(jpow(w, a) - (1j * w) ** a) <= 1e-13 * w**a


def test_freqresp_principal_branch_by_hand():
    G = FractionalTF.from_terms([(1.0, 1.5)], [(1.0, 0)])
    # (j 4)^1.5 = 8 exp(j 3 pi / 4) = 8 (-1 + j)/sqrt(2)
    assert G.freqresp(4.0) == pytest.approx(8 * (-1 + 1j) / math.sqrt(2), rel=1e-14)
    D = FractionalTF.from_terms([(1.0, 0)], [(1.0, 0)], delay_s=0.25)
    assert D.freqresp(math.pi) == pytest.approx(cmath.exp(-1j * math.pi / 4), rel=1e-14)
    assert abs(D.freqresp(np.array([0.1, 10.0, 1e3]))) == pytest.approx([1, 1, 1], rel=1e-14)


def test_terms_merge_by_order_and_sort():
    G = FractionalTF.from_terms([(1.0, 1.2), (2.0, 0.0), (0.5, 1.2), (3.0, 2.2)], [(1.0, 0)])
    assert [(t.coef, t.order) for t in G.num.terms] == [(3.0, 2.2), (1.5, 1.2), (2.0, 0.0)]
    # 1.2 + 1.0 must be the same order as 2.2 (orders are canonicalised)
    H = G * FractionalTF.from_terms([(1.0, 1.0)], [(1.0, 0)])
    assert H.num.orders == (1.0, 2.2, 3.2)
    K = FractionalTF.from_terms([(1.0, 1.2), (-1.0, 1.2), (4.0, 0)], [(2.0, 0)])
    assert [(t.coef, t.order) for t in K.num.terms] == [(4.0, 0.0)]


# ----- interconnection -----------------------------------------------------------------


@SETTINGS
@given(tf_and_terms(), tf_and_terms(), st.lists(rhp_point, min_size=1, max_size=4))
def test_series_is_the_product(g, h, ss):
    G, gn, gd, gt = g
    H, hn, hd, ht = h
    for P in (G.series(H), G * H, H * G):
        got = P(np.array(ss))
        for s, p in zip(ss, got):
            assert_close(p, ref_tf_at_s(gn, gd, gt, s) * ref_tf_at_s(hn, hd, ht, s))


@SETTINGS
@given(tf_and_terms(), tf_and_terms(), st.lists(rhp_point, min_size=1, max_size=4))
def test_parallel_is_the_sum(g, h, ss):
    G, gn, gd, gt = g
    H, hn, hd, ht = h
    for P in (G.parallel(H), G + H):
        got = P(np.array(ss))
        for s, p in zip(ss, got):
            assert_close(p, ref_tf_at_s(gn, gd, gt, s) + ref_tf_at_s(hn, hd, ht, s))
    got = (G - H)(np.array(ss))
    for s, p in zip(ss, got):
        assert_close(p, ref_tf_at_s(gn, gd, gt, s) + (-1) * ref_tf_at_s(hn, hd, ht, s))


@SETTINGS
@given(tf_and_terms(delayed=True, proper=True), st.lists(rhp_point, min_size=1, max_size=4))
def test_unity_feedback_of_a_delayed_loop(g, ss):
    G, gn, gd, gt = g
    assert G.is_proper
    T = G.feedback()
    # the dead time stays exact, inside the denominator terms (unless the numerator cancelled to 0)
    assert T.den.has_delay == (not G.num.is_zero)
    got = T(np.array(ss))
    for s, t in zip(ss, got):
        gs = ref_tf_at_s(gn, gd, gt, s)
        assert_close(t, gs / (1 + gs))


@SETTINGS
@given(
    tf_and_terms(delayed=False, proper=True), tf_and_terms(delayed=False, proper=True), st.sampled_from([-1, 1]),
    st.lists(rhp_point, min_size=1, max_size=4),
)
def test_feedback_through_h_with_either_sign(g, h, sign, ss):
    G, gn, gd, gt = g
    H, hn, hd, ht = h
    try:
        T = G.feedback(H, sign=sign)
    except ModelError as exc:  # 1 -+ G H identically zero: rare, and must say so
        assert "degenerate" in str(exc)
        return
    got = T(np.array(ss))
    for s, t in zip(ss, got):
        gs, hs = ref_tf_at_s(gn, gd, gt, s), ref_tf_at_s(hn, hd, ht, s)
        assume(abs((1 - sign * gs * hs).v) > 1e-6 * (1 + (gs * hs).m))
        assert_close(t, gs / (1 + (-sign) * gs * hs))


def test_feedback_by_hand():
    # 1/(s+1) in unity feedback is 1/(s+2); with a 0.5 s dead time: e^{-s/2}/(s + 1 + e^{-s/2})
    G = FractionalTF.parse("1/(s+1)")
    T = G.feedback()
    assert [(t.coef, t.order) for t in T.den.terms] == [(1.0, 1.0), (2.0, 0.0)]
    Gd = FractionalTF.from_terms([(1.0, 0)], [(1.0, 1), (1.0, 0)], delay_s=0.5)
    s = 0.3 + 2.0j
    e = cmath.exp(-0.5 * s)
    assert Gd.feedback()(s) == pytest.approx(e / (s + 1 + e), rel=1e-14)
    with pytest.raises(ModelError, match="sign"):
        G.feedback(sign=0)


def test_division_and_scalars():
    G = FractionalTF.parse("2/(s+1)")
    H = FractionalTF.parse("(s+3)/(s^0.5+2)")
    s = 1.5 + 0.5j
    assert (G / H)(s) == pytest.approx((2 / (s + 1)) / ((s + 3) / (s**0.5 + 2)), rel=1e-13)
    assert (3 * G)(s) == pytest.approx(6 / (s + 1), rel=1e-14)
    assert (G + 1)(s) == pytest.approx(2 / (s + 1) + 1, rel=1e-14)
    with pytest.raises(ModelError, match="advance"):
        G / FractionalTF.from_terms([(1, 0)], [(1, 0)], delay_s=1.0)


def test_from_control_matches_python_control():
    sys = control.tf([1, 2], [1, 3, 2])
    G = FractionalTF.from_control(sys)
    w = np.logspace(-3, 3, 61)
    want = np.asarray(sys(1j * w)).ravel()
    assert np.allclose(G.freqresp(w), want, rtol=1e-13, atol=0)
    resp = control.frequency_response(sys, w)
    assert np.allclose(G.freqresp(w), resp.magnitude.ravel() * np.exp(1j * resp.phase.ravel()), rtol=1e-12, atol=0)
    assert [(t.coef, t.order) for t in G.num.terms] == [(1.0, 1.0), (2.0, 0.0)]
    assert [(t.coef, t.order) for t in G.den.terms] == [(1.0, 2.0), (3.0, 1.0), (2.0, 0.0)]
    Gd = FractionalTF.from_control(sys, delay_s=0.2)
    assert np.allclose(Gd.freqresp(w), want * np.exp(-0.2j * w), rtol=1e-13, atol=0)


# ----- parser --------------------------------------------------------------------------


def _terms(qp):
    return [(t.coef, t.order, t.delay_s) for t in qp.terms]


def assert_terms(qp, expected, rel=1e-14, abs_=0.0):
    """The (coef, order, delay) triples of ``qp`` equal ``expected``, in order."""
    got = _terms(qp)
    assert len(got) == len(expected), (got, expected)
    for g, e in zip(got, expected):
        assert g == pytest.approx(tuple(float(x) for x in e), rel=rel, abs=abs_), (got, expected)


@pytest.mark.parametrize(
    "text,num,den",
    [
        ("1.01/(0.0021025 s^2 + 1.367 s + 1)", [(1.01, 0, 0)], [(0.0021025, 2, 0), (1.367, 1, 0), (1, 0, 0)]),
        ("1/(0.8 s^2.2 + 0.5 s^0.9 + 1)", [(1, 0, 0)], [(0.8, 2.2, 0), (0.5, 0.9, 0), (1, 0, 0)]),
        # (s+1)(0.1 s+1) = 0.1 s^2 + 1.1 s + 1
        ("2 exp(-0.5 s)/((s+1)(0.1s+1))", [(2, 0, 0.5)], [(0.1, 2, 0), (1.1, 1, 0), (1, 0, 0)]),
        ("1.367s+1", [(1.367, 1, 0), (1, 0, 0)], [(1, 0, 0)]),
        ("(s+1)^2/s^3.5", [(1, 2, 0), (2, 1, 0), (1, 0, 0)], [(1, 3.5, 0)]),
        ("s**2/(s+1)", [(1, 2, 0)], [(1, 1, 0), (1, 0, 0)]),
        ("3*s^1.2 - 2 s^0.2", [(3, 1.2, 0), (-2, 0.2, 0)], [(1, 0, 0)]),
        ("-(s - 1)/(s + 1)", [(-1, 1, 0), (1, 0, 0)], [(1, 1, 0), (1, 0, 0)]),
        ("5 exp(-0.2*s) s^0.5 / (s^1.5 + 4)", [(5, 0.5, 0.2)], [(1, 1.5, 0), (4, 0, 0)]),
        # the common factor s is cancelled exactly
        ("(2 s^1.2 + s)/(s^2.2 + s)", [(2, 0.2, 0), (1, 0, 0)], [(1, 1.2, 0), (1, 0, 0)]),
    ],
)
def test_parser_terms_from_hand_algebra(text, num, den):
    G = FractionalTF.parse(text)
    assert_terms(G.num, num)
    assert_terms(G.den, den)


@pytest.mark.parametrize(
    "text,formula",
    [
        ("1.01/(0.0021025 s^2 + 1.367 s + 1)", lambda s: 1.01 / (0.0021025 * s**2 + 1.367 * s + 1)),
        ("1/(0.8 s^2.2 + 0.5 s^0.9 + 1)", lambda s: 1 / (0.8 * s**2.2 + 0.5 * s**0.9 + 1)),
        ("2 exp(-0.5 s)/((s+1)(0.1s+1))", lambda s: 2 * cmath.exp(-0.5 * s) / ((s + 1) * (0.1 * s + 1))),
        ("1.367s+1", lambda s: 1.367 * s + 1),
        ("(s+1)^2/s^3.5", lambda s: (s + 1) ** 2 / s**3.5),
        ("s**2/(s+1)", lambda s: s**2 / (s + 1)),
    ],
)
def test_parser_frequency_response_equals_formula(text, formula):
    G = FractionalTF.parse(text)
    for w in (0.01, 0.3, 1.0, 4.7, 120.0):
        assert G.freqresp(w) == pytest.approx(formula(1j * w), rel=1e-12)


def test_1_367s_is_a_product_not_an_exponent():
    G = FractionalTF.parse("1.367s+1")
    assert G.freqresp(2.0) == pytest.approx(1 + 2.734j, rel=1e-15)
    assert G.num.degree == 1.0


def _fmt_sum(terms, rng_signs):
    out = []
    for i, (c, a) in enumerate(terms):
        body = f"{abs(c)!r}" if a == 0 and rng_signs[i % len(rng_signs)] else f"{abs(c)!r} s^{a!r}"
        if i == 0:
            out.append(("-" if c < 0 else "") + body)
        else:
            out.append((" - " if c < 0 else " + ") + body)
    return "".join(out)


@SETTINGS
@given(
    term_lists(coef, any_order, 1, 4, unique=True),
    term_lists(pos_coef, any_order, 1, 4, unique=True),
    delay,
    st.lists(st.booleans(), min_size=1, max_size=4),
    st.lists(freq, min_size=1, max_size=3),
)
def test_parser_round_trip(num, den, tau, omit_s0, ws):
    text = f"({_fmt_sum(num, omit_s0)})/({_fmt_sum(den, omit_s0)})"
    if tau:
        text = f"exp(-{tau!r} s) " + text
    G = FractionalTF.parse(text)
    ref = FractionalTF.from_terms(num, den, tau)
    assert_terms(G.num, _terms(ref.num), rel=1e-12, abs_=1e-12)
    assert_terms(G.den, _terms(ref.den), rel=1e-12, abs_=1e-12)
    for w in ws:
        assert_close(G.freqresp(w), qp_at_jw(num, w, tau) / qp_at_jw(den, w))


# ----- validation ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "num,den,delay_s,word",
    [
        ([(math.nan, 0)], [(1, 0)], 0.0, "finite"),
        ([(1, 0)], [(math.inf, 1), (1, 0)], 0.0, "finite"),
        ([(1, -1)], [(1, 0)], 0.0, "order"),
        ([(1, 0)], [(1, math.nan)], 0.0, "order"),
        ([(1, 0)], [], 0.0, "denominator"),
        ([(1, 0)], [(0, 1)], 0.0, "denominator"),
        ([(1, 0)], [(1, 1), (1, 0, 0.5)], 0.0, "delay_s"),
        ([(1, 0)], [(1, 1)], -0.1, "delay_s"),
        ([(1, 0)], [(1, 1)], math.inf, "delay_s"),
        ([(1, 0, -0.2)], [(1, 1)], 0.0, "delay_s"),
        ([("a", 0)], [(1, 1)], 0.0, "real numbers"),
        ([(1, 0, 0, 0)], [(1, 1)], 0.0, "coefficient, order"),
    ],
)
def test_invalid_systems_raise_model_error(num, den, delay_s, word):
    with pytest.raises(ModelError, match=word):
        FractionalTF.from_terms(num, den, delay_s)


def test_model_errors_name_the_side_and_index():
    with pytest.raises(ModelError, match=r"den\[1\]"):
        FractionalTF.from_terms([(1, 0)], [(1, 1), (1, -2)])
    with pytest.raises(ModelError, match=r"num\[0\]"):
        FractionalTF.from_terms([(math.nan, 0)], [(1, 1)])
    assert issubclass(ModelError, ValueError)


def test_freqresp_rejects_bad_frequencies():
    G = table1_plant()
    for w in (-1.0, math.nan, math.inf):
        with pytest.raises(ModelError, match="w_rad_s"):
            G.freqresp(np.array([1.0, w]))


@pytest.mark.parametrize(
    "kwargs,word",
    [
        (dict(kp=math.nan, ki=1.0), "kp"),
        (dict(kp=1.0, ki=math.inf), "finite"),
        (dict(kp=1.0, ki=1.0, kd=math.nan), "kd"),
        (dict(kp=1.0, ki=1.0, lam=2.5), "lam"),
        (dict(kp=1.0, ki=1.0, lam=-0.1), "lam"),
        (dict(kp=1.0, ki=1.0, mu=2.01), "mu"),
        (dict(kp="1", ki=1.0), "kp"),
        (dict(kp=True, ki=1.0), "kp"),
    ],
)
def test_fopid_validation(kwargs, word):
    with pytest.raises(ModelError, match=word):
        FOPID(**kwargs)


def test_improper_loop_is_refused_by_margins():
    with pytest.raises(ImproperLoopError, match="improper"):
        margins(FractionalTF.parse("s^2/(s+1)"))
    with pytest.raises(ImproperLoopError, match="order"):
        margins(FractionalTF.parse("s^1.5/(s^0.5+1)"))
    assert issubclass(ImproperLoopError, ModelError)
    with pytest.raises(ImproperLoopError):
        FractionalTF.parse("s^2/(s+1)").feedback()


@pytest.mark.parametrize(
    "text,word",
    [
        ("1/(s+", "end of input"),
        ("s^s", "expected a number"),
        ("(s+1)^0.5", "fractional"),
        ("exp(0.3s)", "advance"),
        ("", "empty"),
        ("   ", "empty"),
        ("x+1", "cannot read"),
        ("s2 + 1", "cannot read"),  # s must stand alone: "s2" is not s * 2
        ("1/0", "division by zero"),
        ("(s+1", r"expected '\)'"),
        ("s+1)", "unexpected"),
        ("1/(1 - exp(-s))", "delayed system"),  # exp(-s) is exp(-1 s)
        ("1/(s + exp(-0.1 s))", "delayed system"),
    ],
)
def test_parse_errors(text, word):
    with pytest.raises(ParseError, match=word):
        FractionalTF.parse(text)


def test_parse_limits_are_checked_before_the_work():
    """Depth, power, length and term count are bounded; the limit itself is accepted."""
    from autotune.models import parse

    ok = FractionalTF.parse("(" * parse.MAX_DEPTH + "s+1" + ")" * parse.MAX_DEPTH)
    assert ok.freqresp(2.0) == pytest.approx(1 + 2j, rel=1e-15)
    with pytest.raises(ParseError, match=f"nested deeper than {parse.MAX_DEPTH} levels"):
        FractionalTF.parse("(" * (parse.MAX_DEPTH + 1) + "s+1" + ")" * (parse.MAX_DEPTH + 1))
    with pytest.raises(ParseError, match="nested deeper"):  # far beyond Python's recursion limit
        FractionalTF.parse("(" * 9000 + "s" + ")" * 9000)
    g = FractionalTF.parse(f"1/(0.5 s + 1)^{parse.MAX_POWER}")
    assert g.den.degree == parse.MAX_POWER and len(g.den.terms) == parse.MAX_POWER + 1
    lead, const = g.den.terms[0].coef, g.den.terms[-1].coef
    assert lead == pytest.approx(0.5**parse.MAX_POWER, rel=1e-12) and const == 1.0
    with pytest.raises(ParseError, match=f"power {parse.MAX_POWER + 1} exceeds the limit {parse.MAX_POWER}"):
        FractionalTF.parse(f"(s+1)^{parse.MAX_POWER + 1}")
    with pytest.raises(ParseError, match="exceeds the limit"):  # was range(int(1e300)): a hang
        FractionalTF.parse("(s+1)^1e300")
    with pytest.raises(ParseError, match=f"longer than {parse.MAX_LENGTH} characters"):
        FractionalTF.parse("1" + "+1" * parse.MAX_LENGTH)
    with pytest.raises(ParseError, match=f"at most {parse.MAX_TERMS}"):
        FractionalTF.parse("(s^0.1 + s^0.1234567 + s^0.1765432 + s^0.1913579 + s^0.2312345)^60")


@pytest.mark.parametrize("text", ["1/(0.01 s + 1)^200", "1e-200*1e-200/(s+1)", "1/(1e-200 s + 1) + 1/(1e-200 s + 1)"])
def test_parse_refuses_an_expansion_that_underflows(text):
    """(0.01 s + 1)^200 has a leading coefficient 1e-400: it used to vanish, leaving a degree-176 plant."""
    with pytest.raises(ParseError, match="multiplying out underflows double precision"):
        FractionalTF.parse(text)


def test_parse_messages_are_short_and_exp_minus_s_is_a_unit_delay():
    with pytest.raises(ParseError) as info:
        FractionalTF.parse("1+" * 3000 + "x")
    msg = str(info.value)
    assert "(6001 characters)" in msg and len(msg) < 200 and "\n" not in msg
    g = FractionalTF.parse("exp(-s)/(s+1)")
    assert g.split_delay()[2] == 1.0
    assert g.freqresp(2.0) == pytest.approx(cmath.exp(-2j) / (2j + 1), rel=1e-15)


def test_parse_error_is_a_model_error_and_rejects_non_strings():
    assert issubclass(ParseError, ModelError)
    with pytest.raises(ParseError, match="string"):
        FractionalTF.parse(1.0)


# ----- controllers -----------------------------------------------------------------------


@SETTINGS
@given(gain(-50, 50), gain(-50, 50), st.lists(freq, min_size=1, max_size=5))
def test_fopid_with_lam_1_is_the_integer_pi(kp, ki, ws):
    c = FOPID(kp, ki, 1.0)
    assert c.family == "pi"
    # structurally (kp s + ki)/s (just kp when ki = 0) ...
    assert c.tf() == FractionalTF.from_terms([(kp, 1), (ki, 0)], [(1, 1)])
    if ki != 0:
        assert _terms(c.tf().den) == [(1.0, 1.0, 0.0)]
        assert _terms(c.tf().num) == [t for t in [(kp, 1.0, 0.0), (ki, 0.0, 0.0)] if t[0] != 0]
    # ... and its frequency response is kp + ki/(j w) to rounding
    w = np.array(ws)
    got = c.tf().freqresp(w)
    want = kp + ki / (1j * w)
    assert np.all(np.abs(got - want) <= 1e-14 * (abs(kp) + abs(ki) / w))


@SETTINGS
@given(
    gain(-20, 20), gain(-20, 20), st.floats(0.05, 1.95).map(_grid), gain(-5, 5),
    st.floats(0.05, 1.95).map(_grid), st.lists(freq, min_size=1, max_size=4),
)
def test_fopid_frequency_response(kp, ki, lam, kd, mu, ws):
    c = FOPID(kp, ki, lam, kd, mu)
    got = c.tf().freqresp(np.array(ws))
    for w, g in zip(ws, got):
        parts = [kp, ki / jpow(w, lam), kd * jpow(w, mu)]
        assert abs(g - sum(parts)) <= 1e-12 * sum(abs(p) for p in parts)


@SETTINGS
@given(st.floats(0.1, 20), st.floats(0.05, 1.95))
def test_fopid_without_integral_action_is_a_gain(k, lam):
    G = table1_plant()
    c = FOPID(k, 0.0, lam)
    assert _terms(c.tf().num) == [(k, 0.0, 0.0)] and _terms(c.tf().den) == [(1.0, 0.0, 0.0)]
    L = loop(c, G)
    assert L.den == G.den
    assert_terms(L.num, [(k * G.num.terms[0].coef, 0.0, 0.0)], rel=1e-15)


def test_fopid_families():
    assert FOPID(1, 1, 1.0).family == "pi"
    assert FOPID(1, 1, 1.2).family == "fopi"
    assert FOPID(1, 1, 1.2, 0.3, 0.8).family == "fopid"


# ----- DC motor --------------------------------------------------------------------------


def _motor_formula(m: DCMotor, w: float) -> complex:
    s = 1j * w
    return m.K_N_m_per_A / ((m.J_kg_m2 * s + m.b_N_m_s) * (m.L_H * s + m.R_ohm) + m.K_N_m_per_A**2)


@SETTINGS
@given(st.lists(freq, min_size=1, max_size=6))
def test_table1_motor_is_the_physical_formula(ws):
    for normalize in (True, False):
        G = TABLE_I.tf(normalize=normalize)
        got = G.freqresp(np.array(ws))
        for w, g in zip(ws, got):
            assert g == pytest.approx(_motor_formula(TABLE_I, w), rel=1e-12)
    Gn = TABLE_I.tf()
    const = [t.coef for t in Gn.den.terms if t.order == 0.0]
    assert const == [1.0]
    assert Gn.den.orders == (0.0, 1.0, 2.0) and Gn.num.orders == (0.0,)
    # DC gain K / (b R + K^2) by hand: 0.1331 / (0.019 * 6 + 0.1331^2)
    assert Gn.dc_gain() == pytest.approx(0.1331 / (0.114 + 0.1331**2), rel=1e-14)


@SETTINGS
@given(
    st.floats(1e-3, 1.0), st.floats(0.0, 0.5), st.floats(0.01, 2.0), st.floats(0.1, 20.0), st.floats(0.0, 0.05),
    st.lists(freq, min_size=1, max_size=4),
)
def test_random_motor_is_the_physical_formula(J, b, K, R, L, ws):
    m = DCMotor(J, b, K, R, L)
    G = m.tf()
    assert [t.coef for t in G.den.terms if t.order == 0.0] == [1.0]
    for w, g in zip(ws, G.freqresp(np.array(ws))):
        assert g == pytest.approx(_motor_formula(m, w), rel=1e-12)


@pytest.mark.parametrize(
    "kwargs,word",
    [
        (dict(K_N_m_per_A=0.0), "K_N_m_per_A"),
        (dict(R_ohm=-1.0), "R_ohm"),
        (dict(L_H=math.nan), "L_H"),
        (dict(J_kg_m2="big"), "J_kg_m2"),
    ],
)
def test_motor_validation(kwargs, word):
    params = dict(J_kg_m2=0.03, b_N_m_s=0.019, K_N_m_per_A=0.1331, R_ohm=6.0, L_H=4.5e-3)
    params.update(kwargs)
    with pytest.raises(ModelError, match=word):
        DCMotor(**params)


@given(st.lists(st.tuples(st.floats(-1e3, 1e3).filter(lambda c: c != 0.0), st.floats(0.0, 5.0)), min_size=1,
                max_size=5),
       st.floats(0.0, 2.0))
def test_the_cached_hash_is_the_contents_hash(terms, hidden):
    """QuasiPolynomial and FractionalTF cache their hash (lru caches key on them): equal contents, built apart,
    hash alike before and after a pickle round trip, and a cached hash takes no part in equality."""
    import pickle

    a = FractionalTF(QuasiPolynomial.from_terms([(1.0, 0.0)]), QuasiPolynomial.from_terms(terms + [(1.0, 6.0)]),
                     hidden)
    b = FractionalTF(QuasiPolynomial.from_terms([(1.0, 0.0)]), QuasiPolynomial.from_terms(terms + [(1.0, 6.0)]),
                     hidden)
    assert hash(a) == hash((a.num, a.den, a.hidden_origin_order)) and hash(a.den) == hash(a.den.terms)
    assert a == b and hash(b) == hash(a)   # b's hash computed now, a's cached
    c = pickle.loads(pickle.dumps(a))
    assert c == a and hash(c) == hash(a) and {a: 1}[c] == 1
    other = FractionalTF(a.num, QuasiPolynomial.from_terms(terms + [(2.0, 6.0)]), hidden)
    assert other != a


def test_polynomial_coefficients_highest_power_first_and_padded():
    q = QuasiPolynomial.from_terms([(2.0, 3.0), (-1.0, 1.0), (0.5, 0.0)])
    assert q.polynomial_coefficients().tolist() == [2.0, 0.0, -1.0, 0.5]
    assert q.polynomial_coefficients(5).tolist() == [0.0, 0.0, 2.0, 0.0, -1.0, 0.5]
    assert QuasiPolynomial.from_terms([]).polynomial_coefficients().tolist() == [0.0]
    with pytest.raises(ValueError, match="below the polynomial's own"):
        q.polynomial_coefficients(2)
    for bad in ([(1.0, 1.5)], [(1.0, 1.0, 0.2)]):
        with pytest.raises(ValueError, match="integer-order"):
            QuasiPolynomial.from_terms(bad).polynomial_coefficients()


@given(st.lists(st.tuples(st.floats(-1e3, 1e3).filter(lambda c: c != 0.0), st.sampled_from([0.0, 0.5, 1.0, 1.3, 2.0]),
                          st.sampled_from([0.0, 0.0, 0.7])), max_size=5))
def test_the_cached_structure_is_the_terms(terms):
    """degree, lowest_order, has_delay and is_integer_order are computed once per quasi-polynomial (cached):
    each equals its direct definition over the terms, also for the zero quasi-polynomial."""
    q = QuasiPolynomial.from_terms(terms)
    for _ in range(2):   # the first call computes, the second reads the cache
        assert q.degree == max((t.order for t in q.terms), default=-math.inf)
        assert q.lowest_order == min((t.order for t in q.terms), default=math.inf)
        assert q.has_delay == any(t.delay_s > 0 for t in q.terms)
        assert q.is_integer_order == all(float(t.order).is_integer() for t in q.terms)
    assert (-q).degree == q.degree and q.shift(order=1.0).degree == q.degree + 1.0 if q.terms else True
