"""ISE by Parseval when the error spectrum's tails are sums of power laws (fractional orders).

Before the fix the analytic tail was a single power law fitted 10 e-folds beyond the band edge;
with orders 0.25 apart the next term had not died out there and the ISE of a certified tune was
6.6e-6 relative off (found by the tune property). Reference: mpmath quadrature at 30 digits.
"""

from __future__ import annotations

import mpmath as mp
import pytest

from autotune.analysis.metrics import ise_parseval
from autotune.models import FOPID, FractionalTF

CASES = [  # (plant num, plant den, kp, ki, lam)
    (((1.0, 0.0),), ((1.0, 1.25), (2.0, 0.25), (2.0, 0.0)), 5.2147594517053, 19.999999999999996, 0.6585583648812005),
    (((1.0, 0.0),), ((1.0, 1.1), (1.0, 0.1), (1.0, 0.0)), 2.0, 3.0, 0.55),
    (((0.5, 0.3), (1.0, 0.0)), ((1.0, 2.0), (1.0, 0.9), (1.0, 0.0)), 1.0, 1.0, 0.8),
]


def _mpmath_ise(num, den, kp, ki, lam):
    mp.mp.dps = 30

    def e2(w):
        s = 1j * w
        g = sum(c * s ** mp.mpf(a) for c, a in num) / sum(c * s ** mp.mpf(a) for c, a in den)
        e = 1 / (s * (1 + (kp + ki / s ** mp.mpf(lam)) * g))
        return abs(e) ** 2

    f = lambda x: e2(mp.e ** x) * mp.e ** x  # noqa: E731
    return float(mp.quad(f, [-mp.inf, -60, -20, -5, 0, 5, 20, 60, mp.inf]) / mp.pi)


@pytest.mark.parametrize("num, den, kp, ki, lam", CASES)
@pytest.mark.parametrize("fast", [False, True])
def test_fractional_tails_match_mpmath(num, den, kp, ki, lam, fast):
    g = FractionalTF.from_terms(num, den)
    ref = _mpmath_ise(num, den, kp, ki, lam)
    got = ise_parseval(g, FOPID(kp, ki, lam), fast=fast)
    assert abs(got - ref) <= 1e-10 * ref, (got, ref)
