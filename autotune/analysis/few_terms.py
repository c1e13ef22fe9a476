"""Quasi-polynomials and loops at a few points, in plain Python.

The search evaluates a loop of a handful of terms at a handful of frequencies many times per design
(the crossovers' ``L(jw)``, the boundary curve's closest point): there numpy's per-call cost is most of
the work. These give the broadcast's values to rounding: the unit ``e^{j a pi/2}`` is formed as
:meth:`QuasiPolynomial.at_jw` forms it (``cmath.exp`` gives its bits), never snapped to ``j^k`` for an
order within 1e-12 of an integer (an order ``1 - 1e-12`` keeps its ``1.6e-12`` real part).
"""

from __future__ import annotations

import cmath
import math

import numpy as np

#: (points x terms) up to which :func:`response_at_few` works in plain Python
SMALL_RESPONSE = 64


def unit_terms(q) -> list[tuple[float, float, float, complex]]:
    """``(coef, order, delay, e^{j order pi/2})`` per term of ``q``."""
    return [(t.coef, t.order, t.delay_s, cmath.exp(1j * t.order * math.pi / 2)) for t in q.terms]


def value_and_log_slope(terms, x: float) -> tuple[complex, complex]:
    """``(P(jw), w dP/dw)`` at ``w = e^x`` from :func:`unit_terms` (``w dP/dw = sum term (a - j tau w)``)."""
    w = math.exp(x)
    v = dv = 0j
    for coef, a, tau, unit in terms:
        term = coef * math.exp(a * x) * (unit * cmath.exp(-1j * w * tau) if tau else unit)
        v += term
        dv += term * (a - 1j * tau * w)
    return v, dv


def value_and_scale(terms, w: float) -> tuple[complex, float]:
    """``(P(jw), sum |c| w^a)`` from :func:`unit_terms` of a delay-free P (the broadcast's value to rounding)."""
    v, mag = 0j, 0.0
    for c, a, _, unit in terms:
        p = w**a
        v += c * p * unit
        mag += abs(c) * p
    return v, mag


def response_at_few(loop, w: np.ndarray) -> np.ndarray:
    """``loop.freqresp(w)``; at a few points (``w > 0`` finite, at most SMALL_RESPONSE points x terms) in plain
    Python, else (or where a value divides by 0 or overflows) numpy's."""
    n_terms = len(loop.num.terms) + len(loop.den.terms)
    if w.ndim != 1 or w.size * n_terms > SMALL_RESPONSE or not (np.isfinite(w).all() and (w > 0).all()):
        return loop.freqresp(w)
    num, den = unit_terms(loop.num), unit_terms(loop.den)

    def at(terms, x):
        v = 0j
        for c, a, tau, unit in terms:
            v += c * x ** a * (unit * cmath.exp(-1j * x * tau) if tau else unit)
        return v

    try:
        return np.array([at(num, x) / at(den, x) for x in w.tolist()], dtype=complex)
    except (ZeroDivisionError, OverflowError):
        return loop.freqresp(w)


__all__ = ["SMALL_RESPONSE", "response_at_few", "unit_terms", "value_and_log_slope", "value_and_scale"]
