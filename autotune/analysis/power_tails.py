"""The power-law tails of a Parseval integrand beyond its band: where they start, and their log-log slopes.

A closed-loop integrand (the ISE's error spectrum, the tail bound's ``|W'|^2 w``) is a power law of w far below and
far above the loop's breaks; :func:`tail_slopes` finds a point on each side where the log-log slope is constant over
the last two decades (to ``slope_tol``) and that slope, so the integral beyond is analytic
(:func:`autotune.analysis.metrics.ise_parseval`, :mod:`autotune.analysis.search_ise`,
:func:`autotune.analysis.search_peak.tail_decay`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from autotune.errors import AnalysisError


def tail_slope(g, x_edge: float, side: float, which: str, slope_tol: float = 1e-7) -> tuple[float, float]:
    """``(x, k)``: a point beyond the band edge (``side`` -1 low, +1 high) and the log-log slope of g there.

    Ten e-folds beyond the edge when the integrand is representable there; closer (down to the
    edge) when it over/underflows, provided the slope is the same over the last two decades
    (a power law); otherwise an AnalysisError, never a log of 0 or a NaN slope.
    """
    xs = _slope_candidates(x_edge, side)
    return _picked_slope(g, xs, g(xs.ravel()).reshape(xs.shape), x_edge, side, which, slope_tol)


def tail_slopes(g, x_lo_edge: float, x_hi_edge: float, which: str, slope_tol: float = 1e-7,
                probe=None) -> tuple[tuple[float, float], tuple[float, float]]:
    """:func:`tail_slope` at both ends of a band, ``((x_lo, k_lo), (x_hi, k_hi))``, the candidate points of both
    in one evaluation of g, or of ``probe`` (the search's ISE and tail bound share one plant response there)."""
    lo, hi = _slope_candidates(x_lo_edge, -1.0), _slope_candidates(x_hi_edge, +1.0)
    vals = (probe or g)(np.concatenate([lo.ravel(), hi.ravel()]))
    v_lo, v_hi = vals[: lo.size].reshape(lo.shape), vals[lo.size:].reshape(hi.shape)
    return (_picked_slope(g, lo, v_lo, x_lo_edge, -1.0, which, slope_tol),
            _picked_slope(g, hi, v_hi, x_hi_edge, +1.0, which, slope_tol))


@functools.lru_cache(maxsize=16)   # (read-only arrays: the search's ISE and tail bound ask at one design's band ends)
def _slope_candidates(x_edge: float, side: float) -> np.ndarray:
    """The points :func:`tail_slope` looks at first: rows ``(x, x - 1 decade, x - 2 decades)`` (inwards) at
    ``x = x_edge + side e``, e = 10 e-folds and its doublings while inside w = 1e+-280."""
    # fractional orders make the tail a sum of power laws whose ratio decays only like w^delta (delta may
    # be small): go further out (at most to w = 1e+-280, a bounded number of doublings) until the slope is
    # constant over the last two decades, so the analytic tail is a pure power law to ~1e-7 of itself.
    # Every candidate point (at most 7 doublings x 3 points) in one vectorised evaluation
    exts = [10.0]
    while abs(x_edge + side * 2 * exts[-1]) < 645.0:
        exts.append(2 * exts[-1])
    out = np.array([[x_edge + side * e, x_edge + side * e - side * 2.3, x_edge + side * e - side * 4.6]
                    for e in exts])
    out.setflags(write=False)
    return out


def _picked_slope(g, xs: np.ndarray, vals: np.ndarray, x_edge: float, side: float, which: str,
                  slope_tol: float) -> tuple[float, float]:
    """:func:`tail_slope` from g's values ``vals`` at the candidate points ``xs`` (``slope_tol``: the constancy
    of the slope over the last two decades, relative)."""
    def slopes_of(v):
        v = [float(x) for x in v]
        if not all(math.isfinite(x) and x > 0 for x in v):
            return None
        return (side * (math.log(v[0]) - math.log(v[1])) / 2.3, side * (math.log(v[1]) - math.log(v[2])) / 2.3)

    far = slopes_of(vals[0])
    if far is not None:
        best = (float(xs[0, 0]), far[0])
        for k in range(1, len(xs)):
            if not abs(far[0] - far[1]) > slope_tol * max(1.0, abs(far[0])):
                break
            nxt = slopes_of(vals[k])
            if nxt is None:
                break
            far, best = nxt, (float(xs[k, 0]), nxt[0])
        return best
    for ext in (5.0, 2.5, 1.0, 0.0):
        x = x_edge + side * ext
        sl = slopes_of(g(np.array([x, x - side * 2.3, x - side * 4.6])))
        if sl is None:
            continue
        k, k_inner = sl
        if abs(k - k_inner) <= 1e-3 * max(1.0, abs(k)):
            return x, k
    raise AnalysisError(f"ISE ({which}) by Parseval: the error spectrum is not representable in double precision "
                        f"near w = {math.exp(x_edge):.3g} rad/s (over/underflow), so its tail cannot be bounded")


__all__ = ["tail_slope", "tail_slopes"]
