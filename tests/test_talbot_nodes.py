"""The reference inversion where a node of the Talbot contour falls on a closed-loop pole: the subtracted form
``F - res/(s - p)`` cancels there (0/0), and the sample was NaN on the node, 170x off 1e-10 beside it. Each t
whose contour comes within NODE_CLEARANCE of a pole now takes a nearby contour (invlap._contour_times)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.invlap import _talbot_row
from autotune.analysis.timeresp import reference_response
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF


@settings(max_examples=40, deadline=None)
@given(st.floats(0.05, 20.0), st.sampled_from([0.0, 1e-13, -1e-12, 1e-10, 3e-9, -1e-7, 1e-6]))
def test_a_real_unstable_pole_on_the_real_node(p, rel):
    """1/(s - a) under C = 0.5 with a = p + 0.5: the closed-loop pole p > 0, y = 0.5 (e^(p t) - 1) / p; the real
    node of the contour of t = 12.8/p sits on it."""
    a = 1.0 - 0.5 + p   # plant 1/(s - a): closed loop s - a + 0.5 = s - p
    g = FractionalTF.from_terms(((1.0, 0.0),), ((1.0, 1.0), (-a, 0.0)))
    c = FOPID(0.5, 0.0, 1.0)
    t_hit = float(_talbot_row(32)[0][0].real) / p * (1.0 + rel)
    resp = reference_response(g, c, "setpoint", t_hit, t_hit / 4, signals=("y",))
    exact = 0.5 * np.expm1(p * resp.t_s) / p
    assert np.all(np.isfinite(resp.y))
    assert np.max(np.abs(resp.y - exact) / np.maximum(1.0, np.abs(exact))) <= 1e-9


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 31), st.floats(0.5, 20.0), st.sampled_from([0.0, 1e-12, -1e-10, 1e-8]))
def test_a_stable_complex_pole_pair_on_a_node(k, t0, rel):
    """Closed-loop poles placed on node k of the contour of t0: 1/(s (s + a)) under C = kp with
    s^2 + a s + kp = (s - p)(s - conj p), p = row_k / t0 (every node k >= 1 is complex; the large k lie in
    Re s < 0). y = 1 - e^(sigma t) (cos w t - sigma/w sin w t)."""
    p = complex(_talbot_row(32)[0][k]) / t0
    if p.imag < 0:
        p = p.conjugate()
    sigma, w = p.real, p.imag
    if not (sigma < 0 and w > 1e-3 and abs(p) < 1e4):
        return   # a stable pair the test's closed form covers
    a, kp = -2.0 * sigma, abs(p) ** 2
    g = FractionalTF.from_terms(((1.0, 0.0),), ((1.0, 2.0), (a, 1.0)))
    t_hit = t0 * (1.0 + rel)
    resp = reference_response(g, FOPID(kp, 0.0, 1.0), "setpoint", t_hit, t_hit / 4, signals=("y",))
    t = resp.t_s
    exact = 1.0 - np.exp(sigma * t) * (np.cos(w * t) - sigma / w * np.sin(w * t))
    assert np.all(np.isfinite(resp.y))
    assert np.max(np.abs(resp.y - exact)) <= 1e-9, (p, t_hit)


def test_shifted_contours_are_only_taken_where_needed():
    from autotune.analysis.invlap import NODE_CLEARANCE, _contour_times

    t = np.arange(1, 3001) * 0.01   # holds t* = 12.8 / 0.5 = 25.6
    p = np.array([0.5 + 0j])
    x = _contour_times(t, p, 32)
    moved = x != t
    t_star = 12.8 / 0.5
    assert np.all(np.abs(t[moved] / t_star - 1.0) <= 2 * NODE_CLEARANCE) and moved.sum() >= 1
    assert math.isclose(float(np.max(np.abs(x / t - 1.0))), 1e-2)


@settings(max_examples=30, deadline=None)
@given(st.integers(17, 31), st.floats(2.0, 12.0))
def test_the_dead_time_path_keeps_its_nodes_off_the_poles_it_subtracts(k, x0):
    """The method of steps inverts each delay-free term with the open-loop poles outside the M = 24 contour taken
    out (delayed_response._invert_term): a pole pair on node k of the contour of x0 gave 1.5e9 at x0 (k = 20,
    x0 = 6). F = b/(s d(s)), d = (s - p)(s - conj p): the step response of the pair, in closed form."""
    from autotune.analysis.delayed_response import _invert_term
    from autotune.models.quasipolynomial import QuasiPolynomial

    p = complex(_talbot_row(32)[0][k]) / x0
    p = p.conjugate() if p.imag < 0 else p
    sigma, w = p.real, p.imag
    if not (sigma < 0 and w > 1e-3):
        return
    a, b = -2.0 * sigma, abs(p) ** 2
    d = QuasiPolynomial.from_terms([(1.0, 2.0), (a, 1.0), (b, 0.0)])
    x = np.linspace(0.0, x0, 401)
    out, err, subtracted = _invert_term(lambda s: b / (s * d(s)), x, 1e-12, 0.0, np.array([p, p.conjugate()]), 1, d)
    exact = 1.0 - np.exp(sigma * x) * (np.cos(w * x) - sigma / w * np.sin(w * x))
    assert np.all(np.isfinite(out)) and np.max(np.abs(out - exact)) <= 1e-8, (p, subtracted, err)
