"""Factors ``s^2 + w0^2`` of a quasi-polynomial: roots on the imaginary axis divided out exactly.

An open-loop pole on the axis (a resonant controller, an undamped mode) is a factor of D0; a zero there a
factor of N0; the same factor in both (a pole-zero cancellation on the axis, e.g. a plant written
``(s^2 + 1) / (s^2 + 1)``) is a hidden closed-loop mode on the axis for every gain.
"""

from __future__ import annotations

import numpy as np

from autotune.analysis.axis_zeros import AXIS_TOL, axis_roots
from autotune.models.quasipolynomial import QuasiPolynomial


def _two_sided_quotient(a: list[float], c: float) -> tuple[list[float], float]:
    """``(b, rem)``: ``a(u) = (u + c) b(u) + rem`` (coefficients highest power first), each coefficient
    of b from the forward or the backward recurrence, whichever has the smaller rounding-error bound.

    The forward recurrence ``b_i = a_i - c b_{i-1}`` cancels where the exact quotient has a zero
    coefficient, leaving ``~eps`` for the 0 (with an inexact root w0, ``1 - w0^2 = -8.9e-16``): as the
    lowest-order term, that residue dominates ``Im(M conj P)`` as ``w -> 0`` and makes a false
    phase crossover at ``w ~ 1e-15``. The backward recurrence ``q_j = (alpha_j - q_{j-1}) / c``
    (lowest power first) gives such low-order coefficients exactly (``0 / c = 0``) and the forward one
    the high-order ones, so each is taken where its bound is smaller; a coefficient within its
    bound of 0 is 0 (the data do not determine it, and a residue there is not a term of L).
    """
    eps = np.finfo(float).eps
    dc = 8 * eps * c  # w0 is a root refined to machine precision: c = w0^2 to a few ulps
    n = len(a) - 1
    fwd, efwd = [a[0]], [0.0]
    for i in range(1, n + 1):
        v = a[i] - c * fwd[-1]
        efwd.append(eps * (abs(a[i]) + 2 * abs(c * fwd[-1])) + c * efwd[-1] + dc * abs(fwd[-1]))
        fwd.append(v)
    rem = fwd.pop()
    efwd.pop()
    alpha = a[::-1]  # lowest power first
    bwd, ebwd = [], []
    for j in range(n):
        prev, eprev = (bwd[-1], ebwd[-1]) if bwd else (0.0, 0.0)
        v = (alpha[j] - prev) / c
        bwd.append(v)
        ebwd.append((eps * (abs(alpha[j]) + abs(prev)) + eprev) / c + abs(v) * (eps + dc / c))
    bwd, ebwd = bwd[::-1], ebwd[::-1]  # highest power first, like fwd
    out = []
    for f, ef, g, eg in zip(fwd, efwd, bwd, ebwd):
        v, e = (f, ef) if ef <= eg else (g, eg)
        out.append(0.0 if abs(v) <= e else v)
    return out, rem


def divide_axis_factor(q: QuasiPolynomial, w0: float, tol: float = AXIS_TOL) -> QuasiPolynomial | None:
    """``Q / (s^2 + w0^2)`` when Q has that factor (to ``tol``, relative), else None.

    The terms of Q whose orders agree mod 2 form ``s^r`` times a polynomial in ``u = s^2``;
    each such group is divided by ``u + w0^2`` (:func:`_two_sided_quotient`: no rounding residue
    left as a term where the exact quotient has none), and must leave no remainder.
    """
    groups: dict[float, dict[int, float]] = {}
    for t in q.terms:
        r = round(t.order % 2.0, 9) % 2.0
        groups.setdefault(r, {})[int(round((t.order - r) / 2))] = t.coef
    out = []
    c = w0 * w0
    for r, g in groups.items():
        top = max(g)
        if top == 0:  # a constant group has no factor u + w0^2 (w0 > 0)
            return None
        b, rem = _two_sided_quotient([g.get(k, 0.0) for k in range(top, -1, -1)], c)
        if abs(rem) > tol * sum(abs(v) * w0 ** (2 * k) for k, v in g.items()):
            return None
        out += [(v, r + 2 * (top - 1 - i)) for i, v in enumerate(b) if v != 0.0]
    p = QuasiPolynomial.from_terms(out)
    return None if p.is_zero else p


def deflate_axis_roots(q: QuasiPolynomial) -> tuple[QuasiPolynomial, list[float]]:
    """``(P, [w...])`` with ``Q = P * prod (s^2 + w^2)``: every factor of Q found on the axis divided out.

    Bounded: at most ``deg Q / 2`` divisions. Roots on the axis that are not such a factor
    (a coincidence of fractional terms) stay in P.
    """
    p, used = q, []
    for _ in range(int(q.degree // 2) + 1):
        for w in axis_roots(p):
            r = divide_axis_factor(p, float(w))
            if r is not None:
                p = r
                used.append(float(w))
                break
        else:
            break
    return p, used


def cancel_common_axis_factors(n0: QuasiPolynomial, d0: QuasiPolynomial
                               ) -> tuple[QuasiPolynomial, QuasiPolynomial, list[float]]:
    """``(N, D, [w...])``: each factor ``s^2 + w^2`` that both N0 and D0 have divided out of both.

    L = N0/D0 has no pole and no zero at such a w (the values beside it are those of N/D), so its
    crossovers are those of N/D; the factor stays a root of D0 + k N0 for every k (a closed-loop mode on
    the axis that no gain moves). Bounded: at most ``deg D0 / 2`` divisions."""
    used: list[float] = []
    if n0.is_zero:
        return n0, d0, used
    for _ in range(int(d0.degree // 2) + 1):
        zeros = axis_roots(n0)
        found = False
        for w in axis_roots(d0):
            # a multiple root is located to ~sqrt(u) only (1.49999999 for the double 1.5 of (s^2 + 2.25)^2): pair
            # within 1e-6, and the division (exact to rounding, or refused) decides, at either estimate
            near = zeros[np.abs(zeros - w) <= 1e-6 * max(w, 1.0)] if zeros.size else zeros
            if not near.size:
                continue
            for v in [float(z) for z in near] + [float(w)]:
                rn, rd = divide_axis_factor(n0, v), divide_axis_factor(d0, v)
                if rn is not None and rd is not None:
                    n0, d0, found = rn, rd, True
                    used.append(v)
                    break
            if found:
                break
        if not found:
            break
    return n0, d0, used


def cancel_loop_axis_factors(loop) -> tuple:
    """``(reduced loop, [w...])``: L = N0/D0 e^(-sT) with each factor ``s^2 + w^2`` common to N0 and D0 divided
    out (:func:`cancel_common_axis_factors`); the loop itself and [] when there is none (or several dead times:
    not of that form). The winding count of the reduced 1 + L is the closed loop's other poles."""
    from autotune.models.fractional_tf import FractionalTF

    if loop.num.is_zero or loop.den.has_delay or len(loop.num.delays()) > 1:
        return loop, []
    n0, d0, delay_s = loop.split_delay()
    n, d, used = cancel_common_axis_factors(n0, d0)
    if not used:
        return loop, []
    return FractionalTF(n.shift(delay_s=delay_s), d, loop.hidden_origin_order), used
