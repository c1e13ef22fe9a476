"""Issue 7, class 3 with fractional orders: an axis pole (a factor ``s^2 + w0^2``) with a FO
controller ``1 + 1/s^lam`` or a FO plant with an integrator.

Dividing ``s^2 + w0^2`` out of D0 by the forward recurrence, with w0 a root refined to
machine precision (``1 + 4e-16``), left the rounding residue of a cancellation as a term where
the exact quotient has none (``-8.9e-16 s^0.5`` in ``s^2.5 + s^1.5``). As the lowest order it
dominates ``Im(M conj P)`` as ``w -> 0``: a false phase crossover at ``w ~ 1e-15`` with
``GM ~ 1e-23``. Every case below failed on the code before the fix (commit 4ebe1f8): the false
crossover was listed (the ones with true crossovers list both). The references are independent
of the code under test: a dense log grid (10^4 per decade, 1e-18 .. 1e4 rad/s) bracketing sign
changes of ``Im L`` with ``Re L < 0`` at both ends (brackets holding the pole excluded), each
refined by brentq; and for every reported GM, Matignon's count of RHP poles of ``D0 + k N0``
differs between ``k = 0.99 GM`` and ``k = 1.01 GM`` (a pair crosses the axis there).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from tests.bad_input_cases import value_case


def grid_phase_crossovers(L, poles_w, lo_exp: float = -18.0, hi_exp: float = 4.0) -> list[float]:
    """Phase crossovers of L from a dense log grid: Im L changes sign, Re L < 0 at both ends."""
    w = np.logspace(lo_exp, hi_exp, int((hi_exp - lo_exp) * 10_000) + 1)
    with np.errstate(all="ignore"):
        v = L.freqresp(w)
    out = []
    for i in np.nonzero(np.sign(v.imag[:-1]) != np.sign(v.imag[1:]))[0]:
        a, b = w[i], w[i + 1]
        if any(a <= p <= b for p in poles_w) or not (v.real[i] < 0 and v.real[i + 1] < 0):
            continue
        if max(abs(v.imag[i]) / abs(v[i]), abs(v.imag[i + 1]) / abs(v[i + 1])) < 1e-13:
            continue  # a sign of rounding only: (0.5 s + 1)/(s^2 (s + 0.5)(s^2 + 0.09)) has arg L + 180 ~ -1.5 w, and
            # "changes sign" at w = 8e-17 where |Im L| / |L| ~ 1e-16 (a 10^4-per-decade step moves a real one by 1e-4)
        out.append(brentq(lambda x: complex(L.freqresp(x)).imag, a, b, xtol=1e-300, rtol=1e-14))
    return out


def matignon_rhp(L, k: float) -> int:
    from autotune.analysis.stability import matignon

    n0, d0, _ = L.split_delay()
    return matignon(d0 + n0.scale(k)).rhp_poles


def check_margins(L, poles_w, n_expected: int):
    """The reported phase crossovers are the grid's, and each GM changes Matignon's RHP count."""
    from autotune.analysis.margins import margins

    m = margins(L, sensitivity=False)
    ref = grid_phase_crossovers(L, poles_w)
    got = list(m.phase_crossovers_rad_s)
    assert len(ref) == n_expected, ("reference", ref)
    assert len(got) == len(ref), ("reported", got, m.gm_abs_all, "grid", ref)
    for x, r in zip(sorted(got), sorted(ref)):
        assert abs(x - r) <= 1e-9 * r, (got, ref)
    for k in m.gm_abs_all:
        assert matignon_rhp(L, 0.99 * k) != matignon_rhp(L, 1.01 * k), ("no stability change across GM", k)
    return True


def _case(id: str, plant: str, lam: float, poles_w, n_expected: int):
    def run():
        from autotune.models import FractionalTF, fopi, loop

        L = loop(fopi(1.0, 1.0, lam), FractionalTF.parse(plant))
        return L

    return value_case(id, run, lambda L: check_margins(L, poles_w, n_expected))


CASES = [
    _case("axisfo-fopi15-unit-mode-no-crossover", "1/((s+1)*(s^2+1))", 1.5, [1.0], 0),
    _case("axisfo-fopi13-mode-0.3-no-crossover", "1/((s+1)*(s^2+0.09))", 1.3, [0.3], 0),
    _case("axisfo-fopi13-mode-sqrt2-no-crossover", "1/((s+1)*(s^2+2))", 1.3, [2 ** 0.5], 0),
    _case("axisfo-fopi15-zero-and-mode-3", "(s+2)/((s+1)*(s^2+9))", 1.5, [3.0], 0),
    _case("axisfo-fopi19-unit-mode-two-crossings", "1/((s+1)*(s^2+1))", 1.9, [1.0], 2),
    _case("axisfo-fopi19-mode-0.3-one-crossing", "1/((s+1)*(s^2+0.09))", 1.9, [0.3], 1),
    _case("axisfo-fopi19-zero-and-mode-3-two-crossings", "(s+2)/((s+1)*(s^2+9))", 1.9, [3.0], 2),
    _case("axisfo-fo-integrator-plant-pi", "1/((s+1)*(s^2+1)*s^0.5)", 1.0, [1.0], 0),
]
