"""Bounded work in the frequency domain (issue 7, class 1): root isolation and the SBL raster.

Valid edge inputs with their right answer: lam within 1e-12..1e-4 of 1 (near-coincident
exponents such as w^1 and w^0.9999999 in the crossing polynomials) must give the integer
PI's answer (python-control, or a closed form) to O(|lam - 1|); high-degree plants either
the answer of a well-conditioned evaluation or a typed AnalysisError, never a hang. Bad
inputs (a raster of 10^10 pixels, resolution 0 or 2.5, garbage coefficients) raise a typed
error naming the argument and the limit. Every case ran out of memory, hung or returned a
silently wrong value on the code before the fix (commit ac0e92e~1), except
bounded-seed-lam-1+1e-7 (lam > 1 on the seed loop happened to work; kept as the mirror case).
"""

from __future__ import annotations

import math

import numpy as np

from autotune.errors import AnalysisError, ModelError
from tests.bad_input_cases import TABLE1, cli_case, raises_case, value_case

MEM = 1500  # MB: the old root isolation asked for 10+ GB on every lam case below


def _seed_reference():
    """The integer PI 2.5732 + 1.45204/s on the Table I plant, by python-control."""
    import control

    from autotune.models import table1_plant

    g = table1_plant()
    num = [t.coef for t in g.num.terms]
    den = [t.coef for t in g.den.terms]
    sys = control.tf([2.5732, 1.45204], [1, 0]) * control.tf(num, den)
    gm, pm, _, _, wgc, _ = control.stability_margins(sys)
    return pm, wgc


def _seed_margins(lam):
    from autotune.analysis.margins import margins
    from autotune.models import fopi, loop, table1_plant

    return margins(loop(fopi(2.5732, 1.45204, lam), table1_plant()))


def _near_seed(lam):
    """Crossovers and PM within 2 |lam - 1| (relative) of python-control's integer PI; no phase crossover."""

    def check(m):
        pm, wgc = _seed_reference()
        tol = 2 * abs(lam - 1) + 1e-12
        assert len(m.gain_crossovers_rad_s) == 1 and abs(m.wgc_rad_s / wgc - 1) <= tol, (m.wgc_rad_s, wgc)
        assert abs(m.pm_deg / pm - 1) <= tol, (m.pm_deg, pm)
        assert m.phase_crossovers_rad_s == () and m.gm_db == math.inf
        if lam < 1:  # the lam < 1 phase crossing exists but sits far beyond the float range: said in a note
            assert any("beyond the float range" in n for n in m.notes), m.notes
        return True

    return check


def _first_order(lam):
    """1/(s+1) with 1 + 1/s^lam: at lam = 1, L = 1/s exactly (w_gc = 1, PM = 90 deg, stable)."""
    from autotune.analysis.margins import margins
    from autotune.analysis.stability import closed_loop_stability
    from autotune.models import FractionalTF, fopi, loop

    L = loop(fopi(1.0, 1.0, lam), FractionalTF.parse("1/(s+1)"))
    return margins(L), closed_loop_stability(L)


def _first_order_ok(lam):
    def check(got):
        m, v = got
        tol = 2 * abs(lam - 1) + 1e-13
        assert len(m.gain_crossovers_rad_s) == 1 and abs(m.wgc_rad_s - 1) <= tol, m.gain_crossovers_rad_s
        assert abs(m.pm_deg - 90) <= 90 * tol, m.pm_deg
        assert v.stable and v.rhp_poles == 0
        return True

    return check


def _integer_pi_reference(plant_text, kp, ki):
    """python-control on the integer PI loop: (wgc list, wpc list, closed-loop stable)."""
    import control

    from autotune.models import FractionalTF

    g = FractionalTF.parse(plant_text)
    n, d = int(g.num.degree), int(g.den.degree)
    num, den = np.zeros(n + 1), np.zeros(d + 1)
    for t in g.num.terms:
        num[n - int(t.order)] += t.coef
    for t in g.den.terms:
        den[d - int(t.order)] += t.coef
    sys = control.tf([kp, ki], [1, 0]) * control.tf(num, den)
    gm_all, pm_all, _, wpc, wgc, _ = control.stability_margins(sys, returnall=True)
    poles = control.feedback(sys, 1).poles()
    return sorted(np.asarray(wgc, float)), sorted(np.asarray(wpc, float)), bool(np.all(poles.real < 0))


def _near_integer_pi(plant_text, kp, ki, lam):
    from autotune.analysis.margins import margins
    from autotune.analysis.stability import closed_loop_stability
    from autotune.models import FractionalTF, fopi, loop

    def run():
        L = loop(fopi(kp, ki, lam), FractionalTF.parse(plant_text))
        return margins(L), closed_loop_stability(L)

    def check(got):
        m, v = got
        wgc, wpc, stable = _integer_pi_reference(plant_text, kp, ki)
        tol = 10 * abs(lam - 1) + 1e-9  # python-control's crossings are good to ~1e-10
        assert len(m.gain_crossovers_rad_s) == len(wgc), (m.gain_crossovers_rad_s, wgc)
        assert np.all(np.abs(np.array(m.gain_crossovers_rad_s) / wgc - 1) <= tol)
        assert len(m.phase_crossovers_rad_s) == len(wpc), (m.phase_crossovers_rad_s, wpc)
        assert np.all(np.abs(np.array(m.phase_crossovers_rad_s) / wpc - 1) <= tol)
        assert v.stable == stable and (v.rhp_poles == 0) == stable
        return True

    return run, check


def _high_order_truth(n):
    """PI 1 + 1/s on 1/(0.01 s + 1)^n in factored form: |L| and arg L term by term (well conditioned)."""
    from scipy.optimize import brentq

    def log_gain(w):
        return 0.5 * math.log1p(1 / w**2) - n / 2 * math.log1p(1e-4 * w * w)

    wgc = brentq(log_gain, 1e-3, 1e3, xtol=1e-14)
    pm = 180 - math.degrees(math.atan(1 / wgc)) - n * math.degrees(math.atan(0.01 * wgc))
    return wgc, pm


def _high_order(n, what):
    """Either the right answer (a single gain crossover, stable for PM > 0) or a typed AnalysisError."""
    from autotune.analysis.margins import margins
    from autotune.analysis.stability import closed_loop_stability
    from autotune.models import FractionalTF, fopi, loop

    def run():
        L = loop(fopi(1.0, 1.0, 1.0), FractionalTF.parse(f"1/(0.01 s + 1)^{n}"))
        wgc, pm = _high_order_truth(n)
        try:
            if what == "margins":
                m = margins(L)
                assert len(m.gain_crossovers_rad_s) == 1, m.gain_crossovers_rad_s
                assert abs(m.wgc_rad_s / wgc - 1) < 1e-8 and abs(m.pm_deg - pm) < 1e-6, (m.wgc_rad_s, wgc, m.pm_deg, pm)
            else:
                v = closed_loop_stability(L)
                assert v.stable == (pm > 0) and v.rhp_poles == 0, v
        except AnalysisError as exc:
            assert "root isolation" in str(exc) or "conditioned" in str(exc), exc
        return True

    return run


def _roots(c, p):
    from autotune.analysis.expsum import positive_log_roots

    return positive_log_roots(c, p)


def _near_pair(delta):
    """(w^d - 3)(w - 2) = w^(1+d) - 2 w^d - 3 w + 6: log-roots ln 2 and ln 3 / d, d = the float gap."""

    def run():
        return _roots([6.0, -2.0, -3.0, 1.0], [0.0, delta, 1.0, 1.0 + delta])

    def check(x):
        from autotune.analysis.expsum import merge

        p = merge([6.0, -2.0, -3.0, 1.0], [0.0, delta, 1.0, 1.0 + delta])[1]
        gap = p[3] - p[2]  # the exponents the function really has (powers are merged at 12 digits)
        assert x.size == 2, x
        assert abs(x[0] - math.log(2)) < 1e-14 and abs(x[1] / (math.log(3) / gap) - 1) < 1e-9, (x, math.log(3) / gap)
        return True

    return run, check


def _sbl(resolution=300, per_decade=None, lam=1.2):
    from autotune.analysis.sbl import boundary_curves, stability_region
    from autotune.models import table1_plant

    if per_decade is not None:
        return lambda: boundary_curves(table1_plant(), lam, per_decade=per_decade)
    return lambda: stability_region(table1_plant(), lam, (-2, 20), (-1, 20), resolution=resolution)


def _seed_region(lam):
    from autotune.analysis.sbl import MarginSpec, stability_region
    from autotune.models import table1_plant

    return lambda: stability_region(table1_plant(), lam, (-2, 20), (-1, 20), spec=MarginSpec(4.5, 20.0), resolution=120)


def _seed_region_near_one(reg):
    """lam = 1 - 1e-7 with the seed specs: the PI picture (one unbounded stable region holding the seed PI)."""
    inside = [c for c in reg.cells if c.inside]
    assert inside and reg.contains(1.431, 0.72) and not reg.contains(-3.0, 1.0)
    return True


_seed_run = {lam: (lambda lam=lam: _seed_margins(lam)) for lam in (1 - 1e-7, 1 + 1e-7, 1 - 1e-12, 1 - 1e-9)}
_zero_run, _zero_check = _near_integer_pi("(s+2)/(s^2+s+1)", 0.5, 2.0, 1 - 1e-8)
_third_run, _third_check = _near_integer_pi("4/(s+1)^3", 1.0, 0.3, 1 + 1e-6)
_third_run2, _third_check2 = _near_integer_pi("4/(s+1)^3", 1.0, 0.3, 1 - 1e-11)
_pair7_run, _pair7_check = _near_pair(1e-7)
_pair12_run, _pair12_check = _near_pair(2.0**-40)

CASES = [
    cli_case("bounded-cli-analyze-seed-lam-0.9999999",
             ["analyze", TABLE1, "--kp", "2.5732", "--ki", "1.45204", "--lam", "0.9999999"], exit=0,
             stdout=r"PM\s+94\.54 deg at 1\.84994", memory_mb=MEM),
    value_case("bounded-seed-lam-1-1e-7", _seed_run[1 - 1e-7], _near_seed(1 - 1e-7), memory_mb=MEM),
    value_case("bounded-seed-lam-1+1e-7", _seed_run[1 + 1e-7], _near_seed(1 + 1e-7), memory_mb=MEM),
    value_case("bounded-seed-lam-1-1e-12", _seed_run[1 - 1e-12], _near_seed(1 - 1e-12), memory_mb=MEM),
    value_case("bounded-seed-lam-1-1e-9", _seed_run[1 - 1e-9], _near_seed(1 - 1e-9), memory_mb=MEM),
    value_case("bounded-first-order-lam-1+1e-10", lambda: _first_order(1 + 1e-10), _first_order_ok(1 + 1e-10),
               memory_mb=MEM),
    value_case("bounded-first-order-lam-1-1e-10", lambda: _first_order(1 - 1e-10), _first_order_ok(1 - 1e-10),
               memory_mb=MEM),
    value_case("bounded-zero-plant-lam-1-1e-8", _zero_run, _zero_check, memory_mb=MEM),
    value_case("bounded-third-order-lam-1+1e-6", _third_run, _third_check, memory_mb=MEM),
    value_case("bounded-third-order-lam-1-1e-11", _third_run2, _third_check2, memory_mb=MEM),
    value_case("bounded-order-80-margins", _high_order(80, "margins"), bool, memory_mb=MEM, timeout_s=120),
    value_case("bounded-order-80-stability", _high_order(80, "stability"), bool, memory_mb=MEM, timeout_s=120),
    value_case("bounded-order-120-margins", _high_order(120, "margins"), bool, memory_mb=MEM, timeout_s=120),
    value_case("bounded-expsum-near-pair-1e-7", _pair7_run, _pair7_check, memory_mb=MEM),
    value_case("bounded-expsum-near-pair-2^-40", _pair12_run, _pair12_check, memory_mb=MEM),
    raises_case("bounded-expsum-multiplied-out-(w-1)^30",
                lambda: _roots(list(np.poly(np.ones(30))[::-1]), list(range(31))), AnalysisError,
                r"cancel to rounding level for w in \[0\.\d+, [12]\.\d+\] rad/s", memory_mb=MEM),
    raises_case("bounded-expsum-nan-coefficient", lambda: _roots([1.0, math.nan, -1.0], [0.0, 1.0, 2.0]),
                AnalysisError, r"not finite", memory_mb=MEM),
    raises_case("bounded-expsum-too-many-terms",
                lambda: _roots(list(np.resize([1.0, -1.0], 6001)), list(np.linspace(0.0, 30.0, 6001))),
                AnalysisError, r"6001 distinct powers; the limit is 5000", memory_mb=MEM),
    cli_case("bounded-cli-sbl-resolution-100000",
             ["sbl", TABLE1, "--lam", "1.2", "--resolution", "100000"], exit=2,
             stderr=r"resolution 100000: a 100000 x 100000 raster .* needs about 560 GB .*the limit is 3000 x 3000",
             memory_mb=MEM),
    raises_case("bounded-sbl-resolution-0", _sbl(resolution=0), ModelError, r"resolution must be an integer in \[2, 3000\]"),
    raises_case("bounded-sbl-resolution-fraction", _sbl(resolution=2.5), ModelError, r"resolution .* got 2\.5"),
    raises_case("bounded-sbl-resolution-1e5-library", _sbl(resolution=1e5), ModelError,
                r"100000 x 100000 raster .*GB.*limit is 3000 x 3000", memory_mb=300),
    raises_case("bounded-sbl-per-decade-1e9", _sbl(per_decade=10**9), ModelError, r"per_decade must be an integer in \[2, 10000\]",
                memory_mb=300),
    value_case("bounded-sbl-seed-specs-lam-1-1e-7", _seed_region(1 - 1e-7), _seed_region_near_one, memory_mb=MEM,
               timeout_s=120),
]
