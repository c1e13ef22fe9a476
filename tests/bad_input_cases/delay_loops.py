"""Issue 7, classes 1 and 2 with dead time: bounded work and honest answers whatever K tau is.

Before the fix (commit 748efbf and its neighbours): the tail frequency of margins and of the
stability count was found with ``w**order`` for w up to 2^400 (OverflowError for orders >= 2.6
when |L| decays slowly); the phase crossovers were bracketed on a linear grid capped at 200k
points (under-resolved once ``w_stop tau > ~1e4``, with one scalar Brent per sign change:
pi(1e5, 1) on e^-s/(s+1) took 116 s), the delayed Ms grid was capped at 100k points (Ms 450
instead of 6.5e4), and the stability count's grid under-resolved the delay's roll (651772 RHP
poles for Kp = 1e7, true 3183100). References: Lambert W branches for ``s + 1 + K e^{-s}``, the
closed-form crossings ``atan(w) + w = (2m + 1) pi`` of ``K e^{-s}/(s + 1)``, a dense local grid,
the small-gain theorem. Every case here but one fails on the code before the fix (checked on an
export of 748efbf: timeouts of the wrong counts and of the 116 s margins, OverflowError, or a value
where a typed error is due); ``delay-ms-k1e3-dense`` passed before (its listed crossovers, added to
the Ms grid, resolved the peak) and stays as a regression guard.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.errors import AnalysisError
from tests.bad_input_cases import Case, cli_case, problem_file, raises_case, value_case


def _lambert(k_gain: float) -> int:
    from scipy.special import lambertw

    m = int(k_gain / (2 * math.pi) * 1.3) + 10
    s = lambertw(-k_gain * math.e, np.arange(-m, m + 1)) - 1.0
    return int(np.sum(s.real > 0))


def _p_crossings(m) -> np.ndarray:
    from scipy.optimize import brentq

    f = lambda w, mm: math.atan(w) + w - (2 * mm + 1) * math.pi
    return np.array([brentq(f, 0.0, (2 * mm + 1) * math.pi + 1.0, args=(mm,), xtol=1e-14, rtol=8.9e-16) for mm in m])


def _first_order(k_gain: float):
    from autotune.models import FractionalTF

    return FractionalTF.from_terms([(k_gain, 0)], [(1.0, 1), (1.0, 0)], delay_s=1.0)


def _stab(L):
    from autotune.analysis.stability import closed_loop_stability

    return closed_loop_stability(L)


def _margins(L):
    from autotune.analysis.margins import margins

    return margins(L)


def _tf(expr):
    from autotune.models import FractionalTF

    return FractionalTF.parse(expr)


def _pi_loop(kp, ki, expr):
    from autotune.models import FractionalTF, loop, pi

    return loop(pi(kp, ki), FractionalTF.parse(expr))


def _check_gms(k_gain):
    """gm_increase/decrease from the crossings beside the last gain crossover w = sqrt(K^2 - 1)."""
    w_g = math.sqrt(k_gain**2 - 1.0)
    c = int(w_g / (2 * math.pi))
    w = _p_crossings(np.arange(c - 3, c + 4))
    up = 20 * math.log10(math.hypot(1.0, w[w > w_g][0]) / k_gain)
    down = 20 * math.log10(math.hypot(1.0, w[w < w_g][-1]) / k_gain)

    def check(m):
        assert abs(m.gm_increase_db - up) <= 1e-6 * abs(up), (m.gm_increase_db, up)
        assert abs(m.gm_decrease_db - down) <= 1e-6 * abs(down), (m.gm_decrease_db, down)
        return True

    return check


def _check_ms(k_gain, L):
    """Ms against |1 + L| on a 1e-8 rad/s grid around each closed-form crossover within 60 rad/s of w_g."""
    def check(m):
        w_g = math.sqrt(k_gain**2 - 1.0)
        mm = np.arange(int((w_g - 60) / (2 * math.pi)), int((w_g + 60) / (2 * math.pi)) + 1)
        w = (_p_crossings(mm)[:, None] + np.arange(-2e-3, 2e-3, 1e-8)[None, :]).ravel()
        dense = float(np.max(1.0 / np.abs(1.0 + L.freqresp(w))))
        assert abs(m.ms - dense) <= 1e-6 * dense, (m.ms, dense)
        return True

    return check


def _genuine_crossings(L):
    def check(m):
        lw = L.freqresp(np.array(m.phase_crossovers_rad_s))
        assert np.all(np.abs(lw.imag) <= 1e-9 * np.abs(lw)) and np.all(lw.real < 0)
        assert any("not listed" in n for n in m.notes), m.notes
        return math.isfinite(m.gm_db) and math.isfinite(m.ms)

    return check


def _two_delays():
    from autotune.models import FractionalTF, QuasiPolynomial

    return FractionalTF(QuasiPolynomial.from_terms([(1e5, 0, 1.0), (1e5, 0, 2.0)]),
                        QuasiPolynomial.from_terms([(1, 1), (1, 0)]))


def _cli_pi1e5() -> Case:
    # 31832: the Lambert W count of the P loop (the integral term moves only the root at 0, into the LHP)
    def run():
        cli_case("delay-cli-analyze-pi1e5", ["analyze", problem_file("fast", "exp(-s)/(s+1)"), "--kp", "1e5", "--ki", "1", "--no-metrics"],
                 exit=0, stdout=r"UNSTABLE: 31832 closed-loop[\s\S]*23217[0-9][0-9] more up to [\s\S]*not listed").run()

    return Case("delay-cli-analyze-pi1e5", run, timeout_s=30.0)


S299 = "exp(-0.1 s)*(s^2.99+1)/(s^3+2 s+1)"
# |N0/D0| <= 1 on the axis: (w^2 + 1)^1.5 >= 1 + w^3 >= 1 + w^2.999 for w >= 1 (square both sides:
# 3 w^4 + 3 w^2 >= 2 w^3) and >= 1 + 1.5 w^2 >= 1 + w^2.999 for w < 1; so |L| <= 0.9, open-loop stable:
# closed-loop stable by the small-gain theorem. |L| ~ 0.9 w^-0.001 stays >= 0.01 to ~1e1950 rad/s.
S2999 = "0.9*exp(-0.1 s)*(s^2.999+1)/((s+1)^3)"

CASES = [
    value_case("delay-stab-k1e7-lambert", lambda: _stab(_first_order(1e7)).rhp_poles,
               lambda z: z == _lambert(1e7) == 3183100, timeout_s=20.0),
    value_case("delay-stab-pi1e7-count", lambda: _stab(_pi_loop(1e7, 1.0, "exp(-s)/(s+1)")),
               lambda v: v.rhp_poles == _lambert(1e7) and not v.stable, timeout_s=20.0),
    value_case("delay-margins-k1e5-gms", lambda: _margins(_first_order(1e5)), _check_gms(1e5), timeout_s=30.0),
    value_case("delay-margins-k1e7-gms", lambda: _margins(_first_order(1e7)), _check_gms(1e7), timeout_s=30.0),
    value_case("delay-ms-k1e5-dense", lambda: _margins(_first_order(1e5)), _check_ms(1e5, _first_order(1e5)),
               timeout_s=30.0),
    value_case("delay-ms-k1e3-dense", lambda: _margins(_first_order(1e3)), _check_ms(1e3, _first_order(1e3)),
               timeout_s=30.0),
    value_case("delay-margins-slow-decay-no-overflow", lambda: _margins(_pi_loop(1, 1, S299)),
               _genuine_crossings(_pi_loop(1, 1, S299)), timeout_s=30.0),
    value_case("delay-stab-small-gain-fo", lambda: _stab(_tf(S2999)),
               lambda v: v.stable and v.rhp_poles == 0, timeout_s=20.0),
    raises_case("delay-margins-too-slow-decay", lambda: _margins(_tf(S2999)), AnalysisError,
                r"\|L\| stays above 0\.01 up to 1e300 rad/s", timeout_s=20.0),
    raises_case("delay-stab-two-delays-grid-cap", lambda: _stab(_two_delays()), AnalysisError,
                r"needs [0-9.e+]+ grid points \(limit 400000\)", timeout_s=20.0),
    _cli_pi1e5(),
]
