"""Issue 7, class 2: high-degree plants (the multiplied-out ``|D(jw)|^2`` is ill-conditioned).

``1/(0.01 s + 1)^60`` with PI ``1 + 1/s`` was reported ``UNSTABLE: 0 closed-loop pole(s)``
(a false closed-loop pole "on the axis" at 100 rad/s, where ``|D|`` is 1e-9 of its term
sum), with false gain crossovers at 95 and 131 rad/s (``|L| ~ 1e-9``) and a delay margin of
0.016 s instead of 0.206 s; degree 80 raised from root isolation. Every reference here is
independent of the code under test: the loop is evaluated in its *factored* form (each
first- or second-order factor at ``jw`` in double precision, no expansion), gain crossovers
bracketed on a dense log grid of ``log|L|`` and refined by Brent; the phase unwrapped factor
by factor; the closed-loop count by the argument principle on ``Q = D (1 + L)`` with the
exact per-factor change of ``arg D`` and ``arg(1 + L)`` followed on an adaptive grid.
These helpers are shared with ``tests/test_high_degree.py``.

Every case fails on the code before the fix (commit 17f7d9d): a wrong verdict, a false
crossover, the wrong delay margin, an AnalysisError from root isolation, or (``hideg-summary-*``)
no ``summary`` on the verdict.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from tests.bad_input_cases import Case, cli_case, problem_file, raises_case, value_case

# ----- independent references (factored form) ----------------------------------------------


class Factored:
    """``L(s) = (kp + ki/s) e^{-s tau} / prod f_i(s)``; each f_i = (c0, c1[, c2]) ascending, real, stable."""

    def __init__(self, factors, kp=1.0, ki=1.0, tau=0.0):
        self.factors = [tuple(float(c) for c in f) for f in factors]
        self.kp, self.ki, self.tau = float(kp), float(ki), float(tau)

    def expr(self) -> str:
        """The plant for the parser, one factor at a time (the parser multiplies them out)."""
        parts = []
        for f in self.factors:
            if len(f) == 2:
                parts.append(f"({f[1]!r} s + {f[0]!r})")
            else:
                parts.append(f"({f[2]!r} s^2 + {f[1]!r} s + {f[0]!r})")
        delay = f"exp(-{self.tau!r} s)" if self.tau else "1"
        return f"{delay}/({'*'.join(parts)})"

    def degree(self) -> int:
        return sum(len(f) - 1 for f in self.factors)

    def loop(self):
        from autotune.models import FractionalTF, loop, pi

        return loop(pi(self.kp, self.ki), FractionalTF.parse(self.expr()))

    def L(self, w):
        w = np.asarray(w, dtype=float)
        s = 1j * w
        out = (self.kp + self.ki / s) * np.exp(-s * self.tau)
        for f in self.factors:
            out = out / np.polyval(f[::-1], s)
        return out

    def log_abs_L(self, w):
        w = np.asarray(w, dtype=float)
        s = 1j * w
        out = np.log(np.abs(self.kp + self.ki / s))
        for f in self.factors:
            out = out - np.log(np.abs(np.polyval(f[::-1], s)))
        return out

    def phase(self, w):
        """Unwrapped ``arg L(jw)`` (rad): each factor's phase is continuous on w > 0."""
        w = np.asarray(w, dtype=float)
        s = 1j * w
        out = np.angle(self.kp + self.ki / s) - w * self.tau
        for f in self.factors:
            out = out - np.angle(np.polyval(f[::-1], s))
        return out

    def band(self) -> tuple[float, float]:
        rates = [abs(f[0] / f[-1]) ** (1.0 / (len(f) - 1)) for f in self.factors] + [self.ki / max(self.kp, 1e-300)]
        return min(rates) * 1e-4, max(rates) * 1e4


def ref_gain_crossovers(ref: Factored, per_decade: int = 400) -> np.ndarray:
    lo, hi = ref.band()
    w = np.geomspace(lo, hi, int(per_decade * math.log10(hi / lo)) + 2)
    g = ref.log_abs_L(w)
    out = []
    for i in np.nonzero(np.sign(g[:-1]) != np.sign(g[1:]))[0]:
        r = brentq(lambda v: float(ref.log_abs_L(v)), w[i], w[i + 1], xtol=1e-15, rtol=8.9e-16)
        if not out or r > out[-1] * (1 + 1e-12):  # a grid point on the root brackets it twice
            out.append(r)
    return np.array(out)


def ref_margins(ref: Factored) -> dict:
    wgc = ref_gain_crossovers(ref)
    pm = (np.degrees(ref.phase(wgc)) % 360.0) - 180.0 if wgc.size else np.empty(0)
    dm = float(np.min(np.remainder(np.radians(pm), 2 * np.pi) / wgc)) if wgc.size else math.inf
    k = int(np.argmin(np.abs(pm))) if wgc.size else None
    return {"wgc": wgc, "pm_all": pm, "pm": float(pm[k]) if k is not None else math.inf, "dm": dm}


def ref_rhp_count(ref: Factored) -> tuple[int, float]:
    """``(Z, min |1 + L|)``: closed-loop poles in Re s > 0 by the argument principle on the factored form.

    ``Q = D + N e^{-s tau}`` with ``D = s prod f_i``: ``Z = (deg Q pi - 2 Delta_{0+..inf} arg Q) / (2 pi)``
    (``|N e^{-s tau}| <= |N|`` on the right half plane, so D sets the large arc), and
    ``Delta arg Q = Delta arg D + Delta arg(1 + L)``; ``Delta arg D`` is ``pi/2`` per first-order
    and ``pi`` per second-order factor exactly, ``arg(1 + L)`` goes from ``-pi/2`` (w -> 0+) and
    is followed on an adaptive grid until ``|L| < 1/4`` for good.
    """
    lo, hi = ref.band()
    w = np.geomspace(lo * 1e-2, hi * 1e2, 20000)
    if ref.tau:
        w = np.unique(np.concatenate([w, np.linspace(lo, hi, int(min(hi * ref.tau * 8, 200000)) + 2)]))
    for _ in range(30):
        a = np.angle(1.0 + ref.L(w))
        big = np.nonzero(np.abs(np.diff(np.unwrap(a))) > 0.2)[0]
        if not big.size:
            break
        w = np.sort(np.concatenate([w, 0.5 * (w[big] + w[big + 1])]))
    v = 1.0 + ref.L(w)
    ua = np.unwrap(np.angle(v))
    assert abs(ua[0] + math.pi / 2) < 0.3 and abs(ref.L(w[-1])) < 0.25, "reference grid too short"
    d_one_plus_l = 2 * math.pi * round(ua[-1] / (2 * math.pi)) + math.pi / 2  # -pi/2 at 0+ to 0 (mod 2 pi) at inf
    d_d = sum((len(f) - 1) * math.pi / 2 for f in ref.factors)
    n = ref.degree() + 1
    z = (n * math.pi - 2 * (d_d + d_one_plus_l)) / (2 * math.pi)
    return int(round(z)), float(np.min(np.abs(v)))


# ----- cases -------------------------------------------------------------------------------

SYMPTOM = Factored([(1.0, 0.01)] * 60)


def _rel(a, b, tol):
    return abs(a - b) <= tol * max(abs(b), 1e-300)


def _margins_matches(ref: Factored, pm_tol_deg=1e-7, w_tol=1e-9):
    from autotune.analysis.margins import margins

    def check(m):
        r = ref_margins(ref)
        got = np.array(m.gain_crossovers_rad_s)
        assert got.size == r["wgc"].size, (got, r["wgc"])
        assert np.all(np.abs(got - r["wgc"]) <= w_tol * r["wgc"]), (got, r["wgc"])
        assert abs(m.pm_deg - r["pm"]) <= pm_tol_deg, (m.pm_deg, r["pm"])
        assert _rel(m.delay_margin_s, r["dm"], 1e-8), (m.delay_margin_s, r["dm"])
        return True

    return (lambda: margins(ref.loop())), check


def _stability_matches(ref: Factored):
    from autotune.analysis.stability import closed_loop_stability

    def check(v):
        z, dist = ref_rhp_count(ref)
        assert dist > 1e-6, "the reference loop is too close to marginal for this case"
        assert v.rhp_poles == z and v.stable == (z == 0) and not v.axis_poles, (v, z)
        assert ("stable" if z == 0 else "UNSTABLE") == v.summary.split(":")[0], v.summary
        return True

    return (lambda: closed_loop_stability(ref.loop())), check


def _m(id_, ref, **kw):
    fn, check = _margins_matches(ref, **kw)
    return value_case(id_, fn, check)


def _s(id_, ref):
    fn, check = _stability_matches(ref)
    return value_case(id_, fn, check)


def _no_axis_note():
    from autotune.analysis.margins import margins

    return value_case("hideg-60-no-false-axis-pole-note", lambda: margins(SYMPTOM.loop()),
                      lambda m: not any("imaginary axis" in n for n in m.notes) and len(m.phase_crossovers_rad_s) == 15)


def _cli_symptom() -> Case:
    def run():
        r = ref_margins(SYMPTOM)
        cli_case("hideg-cli-analyze-60", ["analyze", problem_file("high-degree", "1/(0.01 s + 1)^60"), "--kp", "1", "--ki", "1",
                                          "--no-metrics"], exit=0,
                 stdout=r"stability stable: 0 closed-loop", check=lambda res: _cli_check(res, r)).run()

    return Case("hideg-cli-analyze-60", run, timeout_s=120)


def _cli_check(res, r):
    assert "UNSTABLE: 0" not in res.stdout, res.stdout
    assert f"{r['pm']:.3f}"[:5] in res.stdout, (r["pm"], res.stdout)


def _summary_marginal():
    from autotune.analysis.stability import closed_loop_stability
    from autotune.models import FractionalTF

    return value_case("hideg-summary-marginal", lambda: closed_loop_stability(FractionalTF.parse("1/(s^2 + 1)")),
                      lambda v: (not v.stable and v.rhp_poles == 0 and v.axis_poles
                                 and v.summary.startswith("MARGINAL: closed-loop pole(s) on the imaginary axis")))


def _summary_is_never_unstable_with_zero():
    from autotune.analysis.stability import StabilityVerdict

    def fn():
        return [StabilityVerdict(False, 0, ax, "m", notes).summary
                for ax, notes in ((True, ()), (False, ("a closed-loop pole at infinity",)), (False, ()))]

    return value_case("hideg-summary-never-unstable-with-0", fn,
                      lambda s: all(not x.startswith("UNSTABLE") for x in s) and s[0].startswith("MARGINAL")
                      and "infinity" in s[1])


def _fo_high_degree_error():
    from autotune.analysis.margins import margins
    from autotune.errors import AnalysisError
    from autotune.models import FractionalTF, fopi, loop

    # (was a clear error, "needs integer orders"; answered since the cells take fractional orders: the count
    # and the gain crossovers against the factored form, tests/test_high_degree.py's FO reference)
    def run():
        from autotune.analysis.stability import closed_loop_stability
        from tests.test_high_degree import FOFactored, fo_ref_rhp_count  # here: that module imports this one

        ref = FOFactored([(1.0, 0.01)] * 60, 1.0, 1.0, 0.5)

        L = loop(fopi(1.0, 1.0, 0.5), FractionalTF.parse("1/(0.01 s + 1)^60"))
        v, m = closed_loop_stability(L), margins(L)
        assert v.rhp_poles == fo_ref_rhp_count(ref) == 2 and not v.stable, v
        np.testing.assert_allclose(m.gain_crossovers_rad_s, ref_gain_crossovers(ref), rtol=1e-9)
        return True

    return value_case("hideg-fo-pi-on-60th-order-answered", run, lambda ok: ok is True)


_SPREAD = [(1.0, a) for a in np.geomspace(1e-3, 1e-1, 30)] + [(1.0, 2 * 0.3 / w0, 1 / w0**2) for w0 in (5.0, 40.0, 300.0)]

CASES = [
    _s("hideg-pi-60-stable", SYMPTOM),
    _m("hideg-pi-60-margins", SYMPTOM),
    _no_axis_note(),
    _cli_symptom(),
    _s("hideg-pi-60-delay-stable", Factored([(1.0, 0.01)] * 60, tau=0.05)),
    _m("hideg-pi-60-delay-margins", Factored([(1.0, 0.01)] * 60, tau=0.05)),
    _s("hideg-pi-80-stable", Factored([(1.0, 0.01)] * 80)),
    _m("hideg-pi-80-margins", Factored([(1.0, 0.01)] * 80)),
    _s("hideg-pi-100-unstable-two", Factored([(1.0, 0.01)] * 100)),
    _m("hideg-pi-100-a1e-3-margins", Factored([(1.0, 0.001)] * 100)),
    _s("hideg-pi-100-a1e2-stable", Factored([(1.0, 100.0)] * 100, kp=0.01, ki=1e-4)),
    _m("hideg-distinct-factors-margins", Factored(_SPREAD, kp=2.0, ki=0.5)),
    _s("hideg-distinct-factors-stable", Factored(_SPREAD, kp=2.0, ki=0.5)),
    _summary_marginal(),
    _summary_is_never_unstable_with_zero(),
    _fo_high_degree_error(),
]
