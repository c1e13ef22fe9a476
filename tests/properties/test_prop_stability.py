"""The argument-principle count against independent references, on random loops.

- integer-order delay-free loops: np.roots of the characteristic polynomial D + N;
- commensurate FO loops: Matignon's test on the polynomial in w = s^(1/m) (its own root finder);
- integer-order loops with dead time: the poles of the [n/n] Pade loop for two orders n that
  agree, when the verdict is far from marginal.

Loops within a relative 1e-6 (np.roots, Matignon) or 1e-2 (Pade) of marginal are not judged
(the references are ill-conditioned there): they are counted as filtered.
"""

from __future__ import annotations


import numpy as np
import pytest
from hypothesis import example, given, settings

from autotune.analysis.stability import characteristic, closed_loop_stability, matignon
from autotune.errors import AutotuneError, ModelError
from tests.properties import n_examples, tally, tally_filtered
from tests.properties import _reference as ref
from tests.strategies import LoopCase, loop_cases


def _verdict(L):
    try:
        return closed_loop_stability(L)
    except AutotuneError:
        tally_filtered()
        return None


@settings(max_examples=n_examples(200))
@given(loop_cases(kinds=("rational", "high_degree", "unstable", "integrator"), kp_range=(-2.0, 20.0),
                  ki_range=(-1.0, 20.0)))
@example(LoopCase("rational", num=((1.0, 3.0), (3.0, 2.0), (3.0, 1.0), (1.0, 0.0)),
                  den=((1.0, 3.0), (3.0, 2.0), (3.0, 1.0), (1.0, 0.0)), delay_s=0.0, kp=-1.0, ki=0.0, lam=1.0))
@example(LoopCase("rational", num=((1.0, 3.0),), den=((1.0, 3.0), (3.0, 2.0), (3.0, 1.0), (1.0, 0.0)), delay_s=0.0,
                  kp=-1.0, ki=0.0, lam=1.0))
def test_stability_equals_np_roots_on_integer_loops(case):
    tally()
    if case.lam != 1.0:
        case = type(case)(case.kind, case.num, case.den, case.delay_s, case.kp, case.ki, 1.0)
    L = case.loop
    q = L.den + L.num
    if q.is_zero:  # 1 + L = 0 identically (C = -1 on G = 1, found by the long profile): a typed refusal
        with pytest.raises(ModelError):
            closed_loop_stability(L)
        return
    rhp, marginality = ref.roots_count(ref.dense(q))
    if marginality < 1e-6:
        tally_filtered()
        return
    v = _verdict(L)
    if v is None:
        return
    # 1 + L -> 0 as s -> inf (the leading terms of D and N cancel: -1 on s^3/(s + 1)^3, the long profile's case):
    # the loop is ill-posed, T = L/(1 + L) improper, a closed-loop pole at infinity: not stable whatever Q's roots
    ill_posed = q.degree < max(L.num.degree, L.den.degree)
    assert v.rhp_poles == rhp, (case, v, rhp)
    assert v.stable == (rhp == 0 and not _cancels_at_origin(case) and not ill_posed), (case, v, rhp)


def _cancels_at_origin(case) -> bool:
    """``Dc Dg + Nc Ng`` (nothing cancelled; all four closed-loop maps share it) vanishes at s = 0 although
    the reduced Q does not (the callers filter marginal loops): a mode C and G cancel there."""
    c, g = case.controller.tf(), case.plant
    return (c.den * g.den + c.num * g.num.without_delay()).lowest_order > 0


@settings(max_examples=n_examples(200))
@given(loop_cases(kinds=("fo_commensurate", "rational", "unstable", "integrator"), kp_range=(-2.0, 20.0),
                  ki_range=(-1.0, 20.0)))
@example(LoopCase("rational", num=((1.0, 1.0), (1.0, 0.0)), den=((1.0, 1.0), (1.0, 0.0)), delay_s=0.0, kp=-1.0,
                  ki=0.0, lam=1.0))  # the rerun (2822a2d): 1 + L = 0 identically (Matignon raised OverflowError)
@example(LoopCase("rational", num=((1.0, 1.0),), den=((1.0, 1.0), (1.0, 0.0)), delay_s=0.0, kp=-1.0, ki=0.0,
                  lam=1.0))  # and an ill-posed loop, 1 + L(inf) = 0
def test_stability_equals_matignon_on_commensurate_loops(case):
    tally()
    L = case.loop
    q = characteristic(L)
    try:
        r = matignon(q)
    except AutotuneError:  # not commensurate with a small denominator, or too high a degree
        tally_filtered()
        return
    roots = np.asarray(r.roots_w)
    if roots.size and np.min(np.abs(np.abs(np.angle(roots)) - r.threshold_rad)) < 1e-6:
        tally_filtered()
        return
    v = _verdict(L)
    if v is None:
        return
    ill_posed = q.degree < max(L.num.degree, L.den.degree)  # 1 + L(inf) = 0: a closed-loop pole at infinity
    assert v.rhp_poles == r.rhp_poles, (case, v, r.rhp_poles, r.m)
    assert v.stable == (r.stable and not ill_posed), (case, v, r.stable)


@settings(max_examples=n_examples(200))
@given(loop_cases(kinds=("rational_delay",), kp_range=(0.05, 5.0), ki_range=(0.01, 5.0)))
def test_stability_with_dead_time_equals_pade_poles_far_from_marginal(case):
    tally()
    L = case.loop
    if not L.is_strictly_proper:
        tally_filtered()
        return
    tau = case.delay_s
    # the Pade loop's poles converge to the true ones within |s tau| << n: compare two orders
    (r1, m1), (r2, m2) = ref.pade_rhp(L, 10), ref.pade_rhp(L, 14)
    if r1 != r2 or min(m1, m2) < 1e-2:
        tally_filtered()
        return
    v = _verdict(L)
    if v is None:
        return
    assert v.rhp_poles == r2, (case, v, r2, tau)
    assert v.stable == (r2 == 0 and not _cancels_at_origin(case))
