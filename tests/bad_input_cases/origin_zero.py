"""Plants with a zero at s = 0 under integral action (prefix ``origin0-``): a pole at s = 0 of C or G
cancels a zero of the other in ``L = C G``; the reference response lost that factor (y ~ 0 instead
of 1/2 on s/(s^2+s+1) with 1 + 1/s, u ~ 1/2 instead of a ramp).

Every case failed on the code before the fix (commit 8eabfd2). Right answers:

- ``G = s/(s^2+s+1)``, ``C = 1 + 1/s``: ``Q = s^2 + 2s + 2``; the load step gives ``Y = 1/(s^2+2s+2)``,
  ``y = e^{-t} sin t`` exactly (ISE of e = -y: 1/8); the setpoint step ``y = 1/2 - e^{-t} (cos t - sin t)/2``,
  ``u = 1/2 + t/2 + e^{-t} cos t / 2`` (partial fractions of ``(s+1)/(s Q)`` and ``(s+1)(s^2+s+1)/(s^2 Q)``);
- python-control (``forced_response`` of the transfer functions, nothing cancelled) for integer loops;
- the stepping mode converging to the reference for fractional-order loops and dead time.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from autotune.errors import AnalysisError
from tests.bad_input_cases import Case, cli_case, raises_case, value_case

PROBLEM = 'schema = "autotune.problem/1"\nname = "origin-zero"\n[plant]\nexpr = "s/(s^2 + s + 1)"\n'


def _g(text, delay_s=0.0):
    from autotune.models import FractionalTF

    g = FractionalTF.parse(text)
    return FractionalTF(g.num.shift(delay_s=delay_s), g.den) if delay_s else g


def _ref(text, kp, ki, lam, which, t_final, dt, delay_s=0.0, **kw):
    from autotune.analysis.timeresp import reference_response
    from autotune.models import FOPID

    return reference_response(_g(text, delay_s), FOPID(kp, ki, lam), which, t_final, dt, **kw)


def _vs_control(text, num, den, which):
    """max |reference - python-control| over y, u, e (PI 1 + 1/s), relative to max(1, |signal|)."""
    import control

    ref = _ref(text, 1.0, 1.0, 1.0, which, 10.0, 0.01)
    s = control.tf("s")
    g, c, one = control.tf(num, den), 1 + 1 / s, control.tf([1], [1])
    sys = {"setpoint": {"y": g * c / (one + g * c), "u": c / (one + g * c), "e": one / (one + g * c)},
           "load": {"y": g / (one + g * c), "u": -(g * c) / (one + g * c), "e": -g / (one + g * c)},
           "output": {"y": one / (one + g * c), "u": -c / (one + g * c), "e": -one / (one + g * c)}}[which]
    worst = 0.0
    for name, tf in sys.items():
        want = control.forced_response(tf, ref.t_s, np.ones_like(ref.t_s)).outputs
        worst = max(worst, float(np.max(np.abs(getattr(ref, name) - want))) / max(1.0, float(np.max(np.abs(want)))))
    return worst


def _vs_stepping(text, lam, which, delay_s, t_final=2.0):
    """(errors of the stepping mode at dt = 2e-4 and 1e-4 against the reference, its error estimate)."""
    from autotune.analysis.simulate import simulate
    from autotune.models import FOPID

    ref = _ref(text, 1.0, 1.0, lam, which, t_final, 1e-3, delay_s)
    errs = []
    for dt in (2e-4, 1e-4):
        st = simulate(_g(text, delay_s), FOPID(1.0, 1.0, lam), which, t_final, dt, "stepping")
        errs.append(max(float(np.max(np.abs(getattr(ref, n) - np.interp(ref.t_s, st.t_s, getattr(st, n)))))
                        for n in "yue"))
    return errs, ref.error_estimate


def _converges(got):
    (coarse, fine), est = got
    return fine < coarse / 2.0 and fine < 1.5e-5 and est < 1e-8


def _integer_close(got):
    """integer loops: the stepping mode is exact up to its second-order step error (~1e-9 at 1e-4 s)"""
    return max(got[0]) < 5e-9 and got[1] < 1e-9


def _load_closed_form():
    ref = _ref("s/(s^2 + s + 1)", 1.0, 1.0, 1.0, "load", 10.0, 0.01)
    return float(np.max(np.abs(ref.y - np.exp(-ref.t_s) * np.sin(ref.t_s))))


def _setpoint_ramp():
    ref = _ref("s/(s^2 + s + 1)", 1.0, 1.0, 1.0, "setpoint", 40.0, 0.01)
    return ref.y[-1], ref.u[-1], ref.notes


def _ramp_ok(got):
    from autotune.analysis.timeresp import GROWTH_NOTE

    y_end, u_end, notes = got
    return abs(y_end - 0.5) < 1e-12 and abs(u_end - 20.5) < 1e-10 and notes[0].startswith(GROWTH_NOTE)


def _ise_load():
    from autotune.analysis.metrics import ise_parseval
    from autotune.models import FOPID

    return ise_parseval(_g("s/(s^2 + s + 1)"), FOPID(1.0, 1.0, 1.0), "load")


def _cli_reference_csv(r, csv):
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    t, y, u = data[:, 0], data[:, 2], data[:, 3]
    y_exact = 0.5 - 0.5 * np.exp(-t) * (np.cos(t) - np.sin(t))      # y(10) was -3.8e-5
    u_exact = 0.5 + 0.5 * t + 0.5 * np.exp(-t) * np.cos(t)          # u(10) was 0.50003 (no ramp)
    assert np.max(np.abs(y - y_exact)) < 1e-9 and np.max(np.abs(u - u_exact)) < 1e-9


def _cli_case(id, text, args, check, **kw) -> Case:
    def run():
        with tempfile.TemporaryDirectory() as tmp:
            path, csv = Path(tmp) / "p.toml", Path(tmp) / "o.csv"
            path.write_text(text)
            cli_case(id, [str(a).format(file=path, csv=csv) for a in args], check=lambda r: check(r, csv), **kw).run()

    return Case(id, run)


CASES = [
    # integer loops against python-control, every input (before: y ~ 0 or e^{-t} sin t's derivative, errors O(1))
    value_case("origin0-pi-setpoint-matches-python-control",
               lambda: _vs_control("s/(s^2 + s + 1)", [1, 0], [1, 1, 1], "setpoint"), lambda e: e < 1e-8),
    value_case("origin0-double-zero-output-matches-python-control",
               lambda: _vs_control("s^2/(s^3 + 3 s^2 + 3 s + 1)", [1, 0, 0], [1, 3, 3, 1], "output"),
               lambda e: e < 1e-8),
    value_case("origin0-zero-and-lhp-zero-load-matches-python-control",
               lambda: _vs_control("s (s + 2)/(s^3 + 3 s^2 + 3 s + 1)", [1, 2, 0], [1, 3, 3, 1], "load"),
               lambda e: e < 1e-8),
    # closed forms (before: y_load was the derivative of e^{-t} sin t; u had no ramp)
    value_case("origin0-load-closed-form-exp-sin", _load_closed_form, lambda e: e < 1e-10),
    value_case("origin0-setpoint-u-ramp-with-growth-note", _setpoint_ramp, _ramp_ok),
    # ISE by Parseval over the signal numerators: 1/8 (before 0.25)
    value_case("origin0-ise-load-parseval-one-eighth", _ise_load, lambda v: abs(v - 0.125) < 1e-12),
    # dead time (method of steps) and fractional orders: the stepping mode converges to the reference
    value_case("origin0-delay-integer-vs-stepping",
               lambda: _vs_stepping("s/(s^2 + s + 1)", 1.0, "setpoint", 0.5), _integer_close),
    value_case("origin0-fo-half-zero-lam07-vs-stepping",
               lambda: _vs_stepping("s^0.5/(s + 1)", 0.7, "setpoint", 0.0), _converges),
    value_case("origin0-fo-half-zero-lam05-output-vs-stepping",
               lambda: _vs_stepping("s^0.5/(s + 1)", 0.5, "output", 0.0), _converges),
    value_case("origin0-fo-delay-load-vs-stepping",
               lambda: _vs_stepping("s^0.5/(s + 1)", 0.7, "load", 0.3), _converges),
    # the expansion at s = 0 is bounded (orders down to 1e-4): a typed error, not 10^4 terms
    raises_case("origin0-expansion-bounded",
                lambda: _ref("s/(s^1.0001 + s^0.0001 + 1)", 1.0, 1.0, 1.0, "setpoint", 1.0, 0.01, signals=("u",)),
                AnalysisError, r"needs more than \d+ terms"),
    # the CLI: the reference CSV settles at 1/2 and the ramp of u is warned about on stderr
    _cli_case("origin0-cli-simulate-reference", PROBLEM,
              ["simulate", "{file}", "--kp", "1", "--ki", "1", "--method", "reference", "--t-final", "10",
               "--dt", "0.01", "--out", "{csv}"], _cli_reference_csv, exit=0, stderr=r"warning: the response grows"),
]
