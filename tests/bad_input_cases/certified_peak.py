"""Certified peak |u| without a dense grid (autotune.analysis.refpeak, issue 8): closed forms and bad inputs.

PI ``K + K/s`` on ``1/(s + 1)``: ``U(s) = K (s + 1) / (s (s + K))``, ``u(t) = 1 + (K - 1) e^(-K t)``: for K > 1
the sup over (0, T] is ``u(0+) = K`` (approached, never attained), for K < 1 it is ``u(T)``. The fast path
must report it within 1e-9 and never below. Before issue 8 the module did not exist (every case fails on
the old code; the closed-form cases would pass through the old dense path only to its 2 ms grid)."""

from __future__ import annotations

import math

from autotune.errors import ModelError
from tests.bad_input_cases import raises_case, value_case


def _peak(k: float, t_final: float = 20.0, which: str = "setpoint", **kw):
    from autotune.analysis.refpeak import reference_peak
    from autotune.models.controllers import FOPID
    from autotune.models.fractional_tf import FractionalTF

    g = FractionalTF.from_terms([(1.0, 0)], [(1.0, 1), (1.0, 0)])
    return reference_peak(g, FOPID(k, k, 1.0), which, t_final, **kw)


def _close(expected: float):
    def check(pk):
        assert pk is not None, "the fast path was not taken"
        assert expected - 1e-11 * max(1.0, expected) <= pk.value <= expected + 1e-9 * max(1.0, expected), \
            (pk, expected)
        return True

    return check


def _dense_max(k: float) -> float:
    import numpy as np

    from autotune.analysis.timeresp import reference_response
    from autotune.models.controllers import FOPID
    from autotune.models.fractional_tf import FractionalTF

    g = FractionalTF.from_terms([(1.0, 0)], [(1.0, 1), (1.0, 0)])
    return float(np.max(np.abs(reference_response(g, FOPID(k, k, 1.0), "setpoint", 20.0, 2e-3, signals=("u",)).u)))


def _declined_then(expected: float):
    def check(got):
        from autotune.analysis import refpeak

        pk, dense = got
        assert pk is None and "root cluster" in refpeak.LAST_FALLBACK[0], (pk, refpeak.LAST_FALLBACK)
        assert abs(dense - expected) <= 1e-9 * max(1.0, expected), dense
        return True

    return check


def _flat_resampled():
    """The certificate's peak re-sampling of a flat signal on a long grid: the K = 1 loop's u = 1 exactly, 2,000,001
    samples at 10 us (the metrics' step limit). Every sample is a candidate for the peak, so its windows would be
    the whole grid: 32 million fine samples, counted before any is made (then [0, just past the peak] as for dead
    time). It allocated them first (three 256 MB arrays)."""
    import numpy as np

    from autotune.analysis.metrics import response_metrics
    from autotune.analysis.timeresp import TimeResponse
    from autotune.evaluation import peak_resampled
    from autotune.models.controllers import FOPID
    from autotune.models.fractional_tf import FractionalTF

    g = FractionalTF.from_terms([(1.0, 0)], [(1.0, 1), (1.0, 0)])
    t = np.arange(2_000_001) * 1e-5
    one = np.ones(t.size)
    resp = TimeResponse(t, one, 1.0 - np.exp(-t), one, np.exp(-t), "setpoint", "reference (Talbot, poles subtracted)")
    return peak_resampled(g, FOPID(1.0, 1.0, 1.0), 20.0, resp, response_metrics(resp)).u_peak


CASES = [
    value_case("certpeak-pi-peak-at-0plus", lambda: _peak(5.0), _close(5.0)),
    value_case("certpeak-pi-peak-at-horizon", lambda: _peak(0.5, 3.0), _close(1.0 - 0.5 * math.exp(-1.5))),
    # u = 1 exactly; Q = (s + 1)^2, a double pole split by rounding: the fast path declines (a root cluster's
    # simple-pole residues are not its modes) and the dense reference gives 1
    value_case("certpeak-pi-k1-constant", lambda: (_peak(1.0), _dense_max(1.0)), _declined_then(1.0)),
    value_case("certpeak-tiny-horizon", lambda: _peak(5.0, 1e-6), _close(5.0)),
    value_case("certpeak-flat-signal-resampling-bounded", _flat_resampled, lambda v: abs(v - 1.0) <= 1e-9,
               memory_mb=400),
    raises_case("certpeak-t-final-nan", lambda: _peak(5.0, math.nan), ModelError,
                "t_final_s must be a finite number > 0"),
    raises_case("certpeak-t-final-negative", lambda: _peak(5.0, -1.0), ModelError,
                "t_final_s must be a finite number > 0"),
    raises_case("certpeak-bad-input-name", lambda: _peak(5.0, 20.0, "ramp"), ModelError,
                "input must be one of"),
    raises_case("certpeak-bad-signal", lambda: _peak(5.0, 20.0, signal="v"), ModelError,
                "signal must be"),
    raises_case("certpeak-bad-tolerance", lambda: _peak(5.0, 20.0, rel_tol=0.0), ModelError,
                "rel_tol must be"),
]
