"""The closed-loop verdict of a delay-free loop from the real-axis crossings of ``1 + L``: the search's route.

``Q = D + N = D (1 + L)``, so ``Delta arg Q(jw) = Delta arg D(jw) + Delta arg (1 + L(jw))`` over ``0+ -> inf``, and
the count of :mod:`autotune.analysis.stability` applies to the sum. ``1 + L`` is real exactly where
``Im(N(jw) conj D(jw)) = 0``: the generalized polynomial whose roots the phase crossovers of
:mod:`autotune.analysis.margins` isolate, memoised by content, so the margins that follow find them done. Between two
such roots ``1 + L`` stays in one open half plane, so its phase is tracked exactly by sampling each interval once (as
the stability test tracks Q between the roots of its two parts); ``Delta arg D`` is the plant's (``s^lam`` adds a
constant phase), once per plant. One root isolation, shared with the margins, instead of two of the test's own: the
search's verdict costs a tenth of the exact test's.

The certificate keeps :func:`autotune.analysis.stability.closed_loop_stability`. Where the argument is not clear-cut
this route declines (None) and the caller runs that test: dead time, a mode cancelled at s = 0, poles or zeros of L on
the imaginary axis, a degree that needs the cell method, a leading or lowest term of Q lost or a coefficient of Q
cancelled to rounding, ``|Q|`` within NEAR_AXIS of its term magnitudes at a crossing (a closed-loop pole near the
axis), a step of the phase between consecutive samples within HALF_TURN_MARGIN of a half turn, or a count not
within COUNT_TOL of an integer.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.axis_zeros import axis_roots, relative_abs_at_log
from autotune.analysis.expsum import positive_log_roots
from autotune.analysis.frequency import cross_parts, needs_cells, vanishes_within_rounding
from autotune.analysis.stability import (StabilityVerdict, _angles_at_log, _direction, _high_term, _low_term, _wrap,
                                         arg_increment, cancelled_to_rounding, characteristic)
from autotune.errors import AnalysisError, ModelError
from autotune.models.fractional_tf import FractionalTF
from autotune.models.quasipolynomial import QuasiPolynomial

#: ``|Q(jw)|`` over its term magnitudes at a crossing at most this: a closed-loop pole near the axis (declined)
NEAR_AXIS = 1e-6
#: consecutive samples lie in one closed half plane, so the phase moves by less than pi between them (the true
#: step); a computed step within this of pi is declined (rounding could take it either way round)
HALF_TURN_MARGIN = 1e-6
#: the count ``(-2 Delta + (a_hi - a_lo) pi) / 2 pi`` further than this from an integer: declined
COUNT_TOL = 1e-6
METHOD = "argument principle through 1 + L, exact real-axis crossings (the search's route)"


def nyquist_verdict(loop: FractionalTF) -> StabilityVerdict | None:
    """The verdict of ``1 + L = 0`` from the exact crossings of ``Im L = 0`` (see the module), or None where this route
    declines (the caller then runs :func:`autotune.analysis.stability.closed_loop_stability`)."""
    n, d = loop.num, loop.den
    if loop.hidden_origin_order or n.is_zero or n.has_delay or not loop.is_proper:
        return None
    try:
        if needs_cells(n, d, what="stability") or axis_roots(d).size or axis_roots(n).size:
            return None
        q = characteristic(loop)
        if q.is_zero or q.degree < max(n.degree, d.degree) - 1e-12 or cancelled_to_rounding(q, d, n) is not q:
            return None
        a_lo, a_hi = _low_term(q)[0], _high_term(q)[0]
        d_delta = _plant_increment(d)
        _, (b, pb) = cross_parts(n, d)
        if a_lo > 0 or d_delta is None or vanishes_within_rounding(b, pb, len(n.terms) + len(d.terms)):
            return None
        pts = np.unique(positive_log_roots(b, pb))
    except (AnalysisError, ModelError):
        return None
    if pts.size and not bool(np.all(relative_abs_at_log(q, pts) > NEAR_AXIS)):
        return None
    lo, hi = (pts[0] - 1.5, pts[-1] + 1.5) if pts.size else (0.0, 1.5)
    knots = np.concatenate([[lo], pts, [hi]])
    samples = np.empty(2 * knots.size - 1)
    samples[0::2], samples[1::2] = knots, 0.5 * (knots[:-1] + knots[1:])
    ang = _angles_at_log(q, samples) - _angles_at_log(d, samples)   # arg (1 + L) = arg Q - arg D
    start = _direction(*_low_term(q)) - _direction(*_low_term(d))
    end = _direction(*_high_term(q)) - _direction(*_high_term(d))
    steps = _wrap(np.diff(np.concatenate([[start], ang, [end]])))
    if not bool(np.all(np.abs(steps) < math.pi - HALF_TURN_MARGIN)):
        return None   # a step near a half turn: rounding could take it either way round
    delta = float(np.sum(steps)) + d_delta
    z = (-2.0 * delta + (a_hi - a_lo) * math.pi) / (2 * math.pi)
    if not (math.isfinite(z) and abs(z - round(z)) <= COUNT_TOL and round(z) >= 0):
        return None
    rhp = int(round(z))
    return StabilityVerdict(rhp == 0, rhp, False, METHOD)


_INCREMENTS: dict = {}


def _plant_increment(d: QuasiPolynomial) -> float | None:
    """``Delta arg D(jw)`` over ``0+ -> inf`` (:func:`arg_increment` of ``D / s^a``, a its lowest order: the same
    increment, the same for every lam of a loop's ``s^lam D_G``); None with a root on the axis. Memoised by the terms'
    coefficients and orders above the lowest (bounded)."""
    key = d.content_above_lowest()
    if key not in _INCREMENTS:
        delta, on_axis = arg_increment(d.shift(order=-d.lowest_order))
        if len(_INCREMENTS) >= 64:
            _INCREMENTS.clear()
        _INCREMENTS[key] = None if on_axis else delta
    return _INCREMENTS[key]


__all__ = ["nyquist_verdict", "NEAR_AXIS", "HALF_TURN_MARGIN", "COUNT_TOL"]
