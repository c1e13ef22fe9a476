"""The gain crossovers' roots refined on the loop evaluated directly (:func:`polished_gain_crossings`).

The exact crossovers of :mod:`autotune.analysis.margins` are the roots of ``|N0(jw)|^2 - |D0(jw)|^2``, a
multiplied-out form; here each is checked, and where needed moved, on ``log|N0(jw)| - log|D0(jw)|`` itself.
"""

from __future__ import annotations

import cmath
import math

import numpy as np

from autotune.analysis.few_terms import unit_terms, value_and_scale
from autotune.models.quasipolynomial import QuasiPolynomial


def polished_gain_crossings(x: np.ndarray, n0: QuasiPolynomial, d0: QuasiPolynomial, steps: int = 16) -> np.ndarray:
    """The roots ``x = log w`` of ``|N0|^2 - |D0|^2`` refined by Newton steps on ``h = log|N0(jw)| - log|D0(jw)|``
    evaluated directly, and only those kept where h then vanishes to what that evaluation resolves.

    The squared, multiplied-out form cancels where |N0| and |D0| are both small: beside a zero on the axis with a
    pole 2e-5 from it ((s^2 + 4)/(s^2 - 2e-5 s + 4.0000000001) under 2 + 1/s) its roots were 1.2e-11 off in w
    (|L| = 1 + 3.4e-6 there), 70 % of the distance to the zero off at 1e-7, and a spurious pair stood at w0 where
    |L| <= 0.5 throughout (no crossing at all). A step is taken while |h| is above a thousandth of what the
    evaluation resolves (a certified cell root at high degree is not moved by the rounding of the multiplied-out
    sums), while it shrinks |h| and stays within 1e-6 of the root (bounded: ``steps``); a root is kept when
    ``|h| <= 1e-10 + 64 u (cond N0 + cond D0)`` there (``cond``: the term magnitudes over the value, the
    evaluation's own rounding)."""
    kept = []
    terms = (unit_terms(n0), unit_terms(d0)) if len(x) else ()
    for xi in np.asarray(x, dtype=float):
        if not abs(xi) < 345.0:   # w outside (1e-150, 1e150): left as isolated (math.exp overflows past 709)
            kept.append(xi)
            continue
        best, h_best, tol, cur = xi, None, math.inf, xi
        for _ in range(steps):
            w = math.exp(cur)
            try:   # N0(jw), D0(jw) and their term magnitudes, in plain Python (a point: numpy's cost is the call's)
                (n, mag_n), (d, mag_d) = (value_and_scale(t, w) for t in terms)
            except OverflowError:
                break
            if n == 0 or d == 0:  # L = 0 or inf there: no crossing (a root the squared form shares with N0 or D0)
                h_best, tol = math.inf, 0.0
                break
            if not (cmath.isfinite(n) and cmath.isfinite(d)):
                break
            h = math.log(abs(n)) - math.log(abs(d))
            if h_best is not None and not abs(h) < abs(h_best):
                break
            cond = mag_n / abs(n) + mag_d / abs(d)
            best, h_best, tol = cur, h, 1e-10 + 64 * 2.0**-53 * cond
            if abs(h) <= 1e-3 * tol:  # resolved: no step (the derivatives are not needed)
                break
            with np.errstate(all="ignore"):
                nw, dw = complex(n0.at_jw_dw(np.array([w]))[0]), complex(d0.at_jw_dw(np.array([w]))[0])
            slope = w * ((nw / n) - (dw / d)).real
            if slope == 0 or not math.isfinite(slope):  # no slope to follow
                break
            nxt = cur - h / slope
            if not abs(nxt - xi) <= 1e-6:
                break
            cur = nxt
        if h_best is None or abs(h_best) <= tol:
            kept.append(best)
    return np.array(kept, dtype=float)


__all__ = ["polished_gain_crossings"]
