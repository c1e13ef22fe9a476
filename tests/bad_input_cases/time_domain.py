"""Issue 7, classes 4, 5 and the time-domain step caps (prefix ``time-``).

Every case failed on the code before the fix (commit 3f262ee); what it did then is noted per case.
Right answers are closed forms:

- ``C = K + K/s`` with ``G = 1/(s+1)`` gives ``L = K/s``: ``e = e^{-K t}`` (IAE ``1/K``), no overshoot;
- P control ``K`` of ``1/(s - 1)``: ``y = K/(K - 1) (1 - e^{(1 - K) t})`` (unstable for K < 1);
- P control ``K`` of ``e^{-tau s}/(s+1)``: ``y = sum_{j>=1} (-1)^(j+1) K^j P(j, t - j tau)``
  (P the regularised lower incomplete gamma function: ``1/(s (s+1)^j)``);
- ``C k e^{-tau s}/s^a``: ``y = sum_j (-1)^(j+1) L^j/s``, finite power sums (see
  tests/test_timeresp_reliability.py).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from autotune.errors import AnalysisError, ModelError
from tests.bad_input_cases import Case, cli_case, raises_case, value_case

HEAD = 'schema = "autotune.problem/1"\nname = "t"\n'
FIRST_ORDER = HEAD + '[plant]\nexpr = "1/(s+1)"\n'
DELAYED = HEAD + '[plant]\nexpr = "exp(-1 s)/(s+1)"\n'
SLOW = HEAD + '[plant]\nexpr = "1/(s+1)"\n'


def _file_cli(id: str, text: str, args, check=None, **kw) -> Case:
    """``cli_case`` on a problem file (``{file}``) and an output CSV (``{csv}``) in a temporary folder;
    ``check(result, csv_path)`` inspects both."""
    def run():
        with tempfile.TemporaryDirectory() as tmp:
            path, csv = Path(tmp) / "p.toml", Path(tmp) / "o.csv"
            path.write_text(text)
            extra = {k: v for k, v in kw.items() if k in ("exit", "stdout", "stderr")}
            cli_case(id, [str(a).format(file=path, csv=csv) for a in args],
                     check=(lambda r: check(r, csv)) if check else None, **extra).run()

    return Case(id, run, **{k: v for k, v in kw.items() if k in ("timeout_s", "memory_mb")})


def _g(text):
    from autotune.models import FractionalTF

    return FractionalTF.parse(text)


def _pi(kp, ki, lam=1.0):
    from autotune.models import FOPID

    return FOPID(kp, ki, lam)


def _loop_metrics(text, kp, ki, horizon=20.0):
    from autotune.analysis.metrics import loop_metrics

    return loop_metrics(_g(text), _pi(kp, ki), horizon_s=horizon)


def _fast_metrics_right(m) -> bool:
    # L = 1e4/s: e = e^{-1e4 t}, IAE = 1e-4, no overshoot (was 66.6 % on the 1 ms grid)
    s = m.setpoint
    assert s.overshoot_pct < 1e-6, s.overshoot_pct
    assert abs(s.iae - 1e-4) < 1e-7, s.iae
    return True


def _read_csv(csv: Path) -> np.ndarray:
    return np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)


def _unstable_csv_ok(r, csv, truncated: bool):
    data = _read_csv(csv)
    assert np.all(np.isfinite(data)), "non-finite samples written"
    assert abs(data[0, 2]) < 1e-12 and abs(data[1, 2]) < 1e-12, data[:2]   # y = 0 before the dead time (was 4.7e10)
    assert "grows without bound" in r.stderr, r.stderr
    assert ("truncated" in r.stderr) == truncated, r.stderr


def _unstable_p(K=0.5, T=30.0, dt=1e-3):
    from autotune.analysis.simulate import simulate

    return simulate(_g("1/(s - 1)"), _pi(K, 0.0), "setpoint", T, dt, "stepping")


def _unstable_matches_closed_form(r) -> bool:
    K = 0.5
    exact = K / (K - 1) * (1 - np.exp((1 - K) * r.t_s))
    rel = np.abs(r.y - exact) / np.maximum(np.abs(exact), 1e-300)
    assert abs(r.y[1] - exact[1]) < 1e-9, (r.y[:3], exact[:3])     # the early samples (were swamped: ~1e6)
    assert np.max(rel[1:]) < 1e-6, np.max(rel[1:])
    assert any(n.startswith("the response grows without bound") for n in r.notes), r.notes
    return True


def _unstable_metrics():
    from autotune.analysis.metrics import response_metrics

    return response_metrics(_unstable_p())


def _grid_api():
    from autotune.analysis.simulate import simulate

    return simulate(_g("1/(s+1)"), _pi(0.1, 0.05), "setpoint", 1.0, 0.3)


def _grid_api_ok(r) -> bool:
    assert r.t_s[-1] == 1.0 and len(r.t_s) == 5, r.t_s       # was 0 .. 0.9
    assert np.allclose(np.diff(r.t_s), 0.25)
    assert any("not a multiple" in n for n in r.notes), r.notes
    return True


def _p_delay_closed_form(K, tau, t):
    from scipy.special import gammainc

    y = np.zeros_like(t)
    for j in range(1, int(t.max() / tau) + 1):
        x = t - j * tau
        m = x > 1e-12
        y[m] += (-1) ** (j + 1) * K**j * gammainc(j, x[m])
    return y


def _delayed_first_order():
    from autotune.analysis.timeresp import reference_response

    return reference_response(_g("exp(-0.3137 s)/(s+1)"), _pi(0.8, 0.0), "setpoint", 5.0, 1e-3, signals=("y",))


def _delayed_first_order_ok(r) -> bool:
    exact = _p_delay_closed_form(0.8, 0.3137, r.t_s)
    err = float(np.max(np.abs(r.y - exact)))
    assert err <= r.error_estimate and err < 1e-8, (err, r.error_estimate)   # was err 1e-7 > estimate
    return True


def _fo_power_sum(a, tau, k, kp, ki, lam, t):
    """y of the setpoint step of (kp + ki s^-lam) k e^{-s tau}/s^a, in floats (short horizons: no cancellation)."""
    y = np.zeros_like(t)
    for j in range(1, int(t.max() / tau) + 1):
        x = t - j * tau
        m = x > 1e-9 * 1e-3
        for i in range(j + 1):
            p = j * a + i * lam
            y[m] += (-1) ** (j + 1) * math.comb(j, i) * kp ** (j - i) * ki**i * k**j * x[m] ** p / math.gamma(p + 1)
    return y


def _fo_delay(a, tau, k, kp, ki, lam, T):
    from autotune.analysis.timeresp import reference_response
    from autotune.models import FractionalTF

    g = FractionalTF.from_terms([(k, 0)], [(1.0, a)], delay_s=tau)
    return reference_response(g, _pi(kp, ki, lam), "setpoint", T, 1e-3, signals=("y",))


def _fo_delay_ok(a, tau, k, kp, ki, lam):
    def check(r) -> bool:
        exact = _fo_power_sum(a, tau, k, kp, ki, lam, r.t_s)
        err = float(np.max(np.abs(r.y - exact)))
        assert err <= r.error_estimate and err < 1e-8, (err, r.error_estimate)
        return True

    return check


def _no_false_overshoot(r, csv):
    assert "1.2e+13" not in r.stdout and "overshoot" not in r.stdout, r.stdout
    assert "fastest closed-loop mode" in r.stdout + r.stderr, r.stdout + r.stderr


def _bad_csv_ok(r, csv):
    assert not csv.exists(), "a CSV was written"


CASES = [
    # class 5: Kp = Ki = 1e4 on 1/(s+1): was "overshoot 66.6 %" (exact: none); now the step is refined
    value_case("time-fast-loop-metrics-no-overshoot", lambda: _loop_metrics("1/(s+1)", 1e4, 1e4),
               _fast_metrics_right, timeout_s=90),
    # Kp = Ki = 1e12: was "overshoot 1.2e13 %"; now a typed refusal naming the fastest mode and the cap
    raises_case("time-fast-loop-metrics-refused", lambda: _loop_metrics("1/(s+1)", 1e12, 1e12),
                AnalysisError,
                r"fastest closed-loop mode .* needs .* steps .* the limit is"),
    _file_cli("time-cli-analyze-fast-loop-no-false-overshoot", FIRST_ORDER,
              ["analyze", "{file}", "--kp", "1e12", "--ki", "1e12"], exit=0,
              check=_no_false_overshoot),
    # simulate refuses a step that does not resolve the loop (was exit 0, a CSV with a false 66 % overshoot)
    _file_cli("time-cli-simulate-fast-loop-refused", FIRST_ORDER,
              ["simulate", "{file}", "--kp", "1e4", "--ki", "1e4", "--out", "{csv}"], exit=2,
              stderr=r"--dt.*too coarse.*use dt_s <= 1e-05", check=_bad_csv_ok),
    # an unstable delayed loop: was exit 0 with y(0) = 4.7e10 (50 s) or a CSV of NaN (longer); now finite
    # samples, y = 0 before the dead time, and a one-line warning (exit 0, documented in the README)
    _file_cli("time-cli-simulate-unstable-grows-warned", DELAYED,
              ["simulate", "{file}", "--kp", "10", "--ki", "5", "--t-final", "50", "--out", "{csv}"], exit=0,
              check=lambda r, csv: _unstable_csv_ok(r, csv, truncated=False)),
    _file_cli("time-cli-simulate-unstable-overflow-truncated", DELAYED,
              ["simulate", "{file}", "--kp", "10", "--ki", "5", "--t-final", "800", "--dt", "0.002",
               "--out", "{csv}"], exit=0,
              check=lambda r, csv: _unstable_csv_ok(r, csv, truncated=True), timeout_s=120),
    # the same in Python, against the closed form (the early samples were swamped by FFT rounding of the late ones)
    value_case("time-unstable-stepping-closed-form", _unstable_p, _unstable_matches_closed_form),
    # over 100 s the open-loop pole (e^t) outgrows the closed loop's (e^{t/2}): the convolutions cancel
    # e^{50}; was a silently wrong response (relative error 1e269), now a typed refusal
    raises_case("time-unstable-plant-rounding-refused", lambda: _unstable_p(T=100.0), AnalysisError,
                r"rounding errors up to .*\(open-loop unstable\); shorten t_final_s"),
    raises_case("time-unstable-no-step-metrics", _unstable_metrics,
                AnalysisError, r"grows without bound"),
    # grids: --dt 0.3 --t-final 1 stopped at 0.9 s, --dt 1.5 --t-final 1 ran past to 1.5 s (both exit 0)
    _file_cli("time-cli-dt-not-a-divisor", SLOW,
              ["simulate", "{file}", "--kp", "0.1", "--ki", "0.05", "--dt", "0.3", "--t-final", "1", "--out", "{csv}"],
              exit=2, stderr=r"--t-final 1 is not a multiple of --dt 0\.3", check=_bad_csv_ok),
    _file_cli("time-cli-dt-beyond-t-final", SLOW,
              ["simulate", "{file}", "--kp", "0.1", "--ki", "0.05", "--dt", "1.5", "--t-final", "1", "--out", "{csv}"],
              exit=2, stderr=r"--t-final 1 is not a multiple of --dt 1\.5", check=_bad_csv_ok),
    value_case("time-api-grid-ends-at-t-final", _grid_api, _grid_api_ok),
    # step caps, checked before allocating (was "1e+12 steps requested; at most 2e7" / a nan IAE in tuning)
    _file_cli("time-cli-step-cap", SLOW,
              ["simulate", "{file}", "--kp", "1", "--ki", "1", "--t-final", "1e6", "--dt", "1e-6", "--out", "{csv}"],
              exit=2, stderr=r"1e\+12 steps need 4e\+05 GB; the limit is 2 GB", check=_bad_csv_ok),
    raises_case("time-metrics-horizon-cap", lambda: _loop_metrics("1/(s+1)", 1.0, 1.0, horizon=1e9),
                ModelError, r"steps need .* GB; the limit is"),
    raises_case("time-metrics-refinement-cap", lambda: _loop_metrics("1/(s+1)", 1e6, 1e6),
                AnalysisError,
                r"needs 2e\+08 steps .* the limit is 2e\+06 steps"),
    # class 4: dead time, reference mode, closed forms next to the kinks; the estimate must bound the error
    value_case("time-reference-delay-first-order-closed-form", _delayed_first_order, _delayed_first_order_ok),
    value_case("time-reference-fo-delay-p-closed-form", lambda: _fo_delay(0.5, 1.0, 1.0, 0.5, 0.0, 1.0, 4.0),
               _fo_delay_ok(0.5, 1.0, 1.0, 0.5, 0.0, 1.0)),        # was 6e-5 next to t = 2 tau, estimate 1e-5
    value_case("time-reference-fo-delay-fopi-closed-form", lambda: _fo_delay(0.3, 0.7, 1.0, 0.5, 0.3, 0.9, 3.0),
               _fo_delay_ok(0.3, 0.7, 1.0, 0.5, 0.3, 0.9)),        # was 1e-3 at t = 2 tau, estimate 5e-7
]
