"""Stepping on fractional-order plants: the first-order-hold kernels against an independent series,
the kernels' step-response identity against de Hoog, and convergence at ``stated_order`` on a class
of plants (commensurate and not, numerator orders 0..1.8) down to small steps.

Before the fix the kernels near the start were second differences of a ramp response whose modal
sum (the plant's poles subtracted before Talbot) carried an absolute error ~1e-12, i.e. ~1e-12/h per
kernel: the stepping's error had a floor rising like 1/h (order 1.80, then 1.06, on
1/(s^(4/3) + s^(1/3) + 1); the error of (s^1.2 + 0.1)/(s^2 + s + 1) with lam = 0.8 rose from 3.3e-7
to 6.4e-7 when h went from 1.25e-3 to 6.25e-4).
"""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest

from autotune.analysis.fo_kernels import NEAR_START, fo_plant_kernels
from autotune.analysis.invlap import de_hoog
from autotune.analysis.simulate import simulate
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.stepping import stated_order
from autotune.analysis.timeresp import reference_response
from autotune.models import FOPID, FractionalTF, loop

# (numerator terms, denominator c2 s^a2 + c1 s^a1 + c0): commensurate and not, numerator orders 0..1.8
PLANTS = [
    (((1.0, 0.0),), ((1.0, 4 / 3), (1.0, 1 / 3), (1.0, 0.0))),
    (((2.0, 0.0),), ((0.8, 1.8), (0.5, 0.9), (1.0, 0.0))),
    (((1.0, 0.5), (1.0, 0.0)), ((1.0, 1.7), (0.6, 0.35), (1.0, 0.0))),
    (((1.0, 1.2), (0.1, 0.0)), ((1.0, 2.0), (1.0, 1.0), (1.0, 0.0))),
    (((0.5, 1.5), (1.0, 0.0)), ((1.0, 2.3), (1.5, 1.1), (1.0, 0.0))),
    (((1.0, 1.8), (0.7, 0.0)), ((1.0, 2.5), (2.0, 1.25), (1.0, 0.0))),
]


def _ramp_series(num, den, t: float, dps: int = 40) -> mp.mpf:
    """``R(t) = L^-1[N(s) / (D(s) s^2)](t)`` for ``D = c2 s^a2 + c1 s^a1 + c0`` from the expansion at
    s = inf: ``1/D = sum_k sum_i C(k, i) (-1)^k c1^i c0^(k-i) / c2^(k+1) s^(a1 i - a2 (k+1))`` and
    ``L^-1[s^-q] = t^(q-1)/Gamma(q)``. Entire in t; summed until the terms fall below 1e-35."""
    (c2, a2), (c1, a1), (c0, _) = den
    with mp.workdps(dps):
        t = mp.mpf(t)
        total = mp.mpf(0)
        for k in range(400):
            layer = mp.mpf(0)
            for i in range(k + 1):
                coef = mp.binomial(k, i) * (-1) ** k * mp.mpf(c1) ** i * mp.mpf(c0) ** (k - i) / mp.mpf(c2) ** (k + 1)
                for bj, nuj in num:
                    q = mp.mpf(a2) * (k + 1) - mp.mpf(a1) * i - mp.mpf(nuj) + 2
                    layer += coef * mp.mpf(bj) * t ** (q - 1) * mp.rgamma(q)
            total += layer
            if k > 5 and abs(layer) < mp.mpf(10) ** -35 * max(abs(total), mp.mpf(10) ** -300):
                return total
        raise AssertionError("series did not converge")


@pytest.mark.parametrize("num,den", PLANTS)
def test_near_start_kernels_against_the_series_at_infinity(num, den):
    """k_m = (R((m+1)h) - 2 R(m h) + R((m-1)h))/h for m <= NEAR_START + 1 (the ramp-difference cells) against the
    series in extended precision: 1e-11 (m + 1)^2 relative (was ~1e-6: the 1e-12 modal error over h)."""
    g = FractionalTF.from_terms(num, den)
    h, m_max = 1e-3, NEAR_START + 1
    k, _ = fo_plant_kernels(g, h, 200)
    with mp.workdps(40):
        R = [_ramp_series(num, den, m * h) if m > 0 else mp.mpf(0) for m in range(m_max + 2)]
        exact = np.array([float((R[m + 1] - 2 * R[m] + (R[m - 1] if m else 0)) / h) for m in range(m_max + 1)])
    # Talbot's relative error (~1e-13 at small t) grows by the cancellation of the second difference,
    # ~R/(h^2 R'') ~ m^2
    rel = np.abs(k[: m_max + 1] - exact) / np.abs(exact) / (np.arange(m_max + 1) + 1.0) ** 2
    assert np.max(rel) < 1e-11, (int(np.argmax(rel)), float(np.max(rel)))


@pytest.mark.parametrize("num,den", PLANTS)
def test_kernels_rebuild_the_step_response(num, den):
    """Unit input: ``sum_{m<n} k_m + kappa0_n = S(t_n)``; S by de Hoog (no poles, no Talbot) up to 10 s at
    h = 5e-4. 1e-9 (was 1e-7 .. 3e-7 at t = 10 s: the near-start kernels' 1e-12/h errors add up)."""
    g = FractionalTF.from_terms(num, den)
    h, n = 5e-4, 20000
    k, kappa0 = fo_plant_kernels(g, h, n)
    s_rec = np.concatenate([[kappa0[0]], np.cumsum(k)[:-1] + kappa0[1:]])
    idx = np.unique(np.concatenate([np.arange(1, 200, 7), np.arange(200, n + 1, 400), [n]]))
    s_ref = de_hoog(lambda z: g(z) / z, idx * h)
    assert np.max(np.abs(s_rec[idx] - s_ref)) < 1e-9, float(np.max(np.abs(s_rec[idx] - s_ref)))


CONTROLLERS = [FOPID(1.0, 1.0, 1.0), FOPID(1.0, 1.0, 0.8), FOPID(0.7, 0.9, 1.3), FOPID(2.0, 0.5, 0.5)]


def _errors(g, c, hs, t_final_s):
    ref = reference_response(g, c, "setpoint", t_final_s, hs[-1], signals=("y",))
    out = []
    for h in hs:
        s = simulate(g, c, "setpoint", t_final_s, h, "stepping")
        out.append(float(np.max(np.abs(s.y - ref.y[:: int(round(h / hs[-1]))]))))
    return out


@pytest.mark.parametrize("c", CONTROLLERS, ids=lambda c: f"lam{c.lam}")
@pytest.mark.parametrize("num,den", PLANTS)
def test_stepping_converges_at_the_stated_order_on_fo_plants(num, den, c):
    """Errors at h = 2e-3 .. 2.5e-4 (5 s) against the reference: the order over the three halvings is at
    least ``stated_order - 0.15`` (the old kernels' floor, ~1e-7 rising like 1/h, broke it).

    Measured (new kernels) the orders match the stated ones within 0.05 on 22 of these 24 loops. The
    order is asymptotic: where two terms of opposite sign compete (lam = 0.5 on beta = 0.8: h^1.3
    against a larger h^1.6, halvings 1.12, 1.17, 1.20; on beta = 0.7: h^1.2 against h^1.4, which cross
    near h = 4e-4: 2.16, 1.81, -0.12, then 0.6, 0.8, 0.9, 1.0 down to h = 1.6e-5) one halving says
    little, so the test takes the mean over three."""
    g = FractionalTF.from_terms(num, den)
    assert closed_loop_stability(loop(c, g)).stable
    errs = _errors(g, c, (2e-3, 1e-3, 5e-4, 2.5e-4), 5.0)
    p = stated_order(g, c)
    order = math.log2(errs[0] / errs[-1]) / 3.0
    assert order >= p - 0.15, (errs, order, p)


@pytest.mark.parametrize("num,den,c,expect", [
    # 2 beta (u carries Kp t^beta into the plant's t^(beta - 1) kernel): beta = 0.8, 0.5, 0.3
    ((((1.0, 1.2), (0.1, 0.0)), ((1.0, 2.0), (1.0, 1.0), (1.0, 0.0)), FOPID(1.0, 1.0, 1.0), 1.6)),
    ((((1.0, 1.5), (1.0, 0.0)), ((1.0, 2.0), (1.0, 1.0), (1.0, 0.0)), FOPID(1.0, 1.0, 1.0), 1.0)),
    ((((0.5, 1.7), (1.0, 0.0)), ((1.0, 2.0), (1.5, 0.6), (1.0, 0.0)), FOPID(1.0, 1.0, 1.5), 0.6)),
    # 1 + lam with a smooth-enough plant (beta = 1.5): lam = 0.5
    ((((1.0, 0.0),), ((1.0, 1.5), (0.5, 0.5), (1.0, 0.0)), FOPID(1.0, 1.0, 0.5), 1.5)),
])
def test_the_stated_order_is_the_observed_one(num, den, c, expect):
    """The stated order is not only a lower bound: measured over h = 1e-2 .. 1.25e-3 it is met within 0.1
    (the derivation: first-cell defects h^(kappa + gamma), carried-on ones h^(1 + gamma))."""
    g = FractionalTF.from_terms(num, den)
    assert stated_order(g, c) == pytest.approx(expect, abs=1e-12)
    assert f"order {expect:.3g} in h" in simulate(g, c, "setpoint", 1.0, 1e-2, "stepping").method
    errs = _errors(g, c, (1e-2, 5e-3, 2.5e-3, 1.25e-3), 10.0)
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(3)]
    assert all(abs(o - expect) <= 0.1 for o in orders), (errs, orders)


@pytest.mark.parametrize("num,den", [p for p in PLANTS if max(a for _, a in p[0]) > 1.0])
def test_error_keeps_falling_as_dt_shrinks_with_fo_numerators_above_one(num, den):
    """FO numerators of order > 1 (e.g. (s^1.2 + 0.1)/(s^2 + s + 1), lam = 0.8): down to h = 2.5e-4 the
    error falls at every halving by at least 2^(stated - 0.15) (it rose: 3.3e-7 -> 6.4e-7 at 6.25e-4)."""
    g = FractionalTF.from_terms(num, den)
    c = FOPID(1.0, 1.0, 0.8)
    errs = _errors(g, c, (1e-3, 5e-4, 2.5e-4), 10.0)
    p = stated_order(g, c)
    assert all(errs[i + 1] <= errs[i] * 2.0 ** -(p - 0.15) for i in range(2)), (errs, p)


def test_the_controllers_kernels_do_not_depend_on_what_was_asked_before():
    # fractional_integral_kernels takes its step-free sequences from the longest run of the same lam asked so far
    # (the search's fine window after its coarse one): every order of asking gives the formula's own values
    import autotune.analysis.stepping as S

    def direct(lam, h, n):
        m = np.arange(1, n + 1).astype(float)
        a = lam + 1.0
        k = np.concatenate([[h**lam / math.gamma(lam + 2.0)],
                            h**lam / math.gamma(lam + 2.0) * S._second_difference_power(a, m)])
        k0 = np.concatenate([[0.0], h**lam * (m**lam / math.gamma(lam + 1.0)
                                              - (m**a - (m - 1) ** a) / math.gamma(lam + 2.0))])
        return k, k0

    rng = np.random.default_rng(2)
    for _ in range(40):
        lam = float(rng.uniform(0.05, 1.95))
        for h, n in ((5e-3, int(rng.integers(2, 400))), (5e-3 / 16, 64), (1e-3, int(rng.integers(2, 900))), (0.1, 3)):
            S.fractional_integral_kernels.cache_clear()
            got, want = S.fractional_integral_kernels(lam, h, n), direct(lam, h, n)
            assert all(np.array_equal(g, w) for g, w in zip(got, want)), (lam, h, n)
