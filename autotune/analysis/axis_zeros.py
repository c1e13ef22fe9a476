"""Zeros of a delay-free quasi-polynomial on the imaginary axis, ``Q(jw) = 0`` for w > 0, within rounding.

A root counts when ``|Q(jw)|`` is below ``AXIS_TOL`` times the sum of Q's term magnitudes there, whichever
path found it: the candidates of :func:`_direct_axis_roots` (exact root isolation of the shorter part of
``Q(jw)``), and at high degree also the certified local Taylor cells (:func:`cell_axis_roots`).
"""

from __future__ import annotations

import cmath
import functools
import math

import numpy as np

from autotune.analysis.expsum import positive_log_roots
from autotune.analysis.frequency import needs_cells
from autotune.analysis.local_taylor import arg_change_log, cell_axis_roots, cell_coefs
from autotune.errors import AnalysisError, ModelError
from autotune.models.quasipolynomial import QuasiPolynomial

#: |Q(jw)| below this fraction of the sum of its term magnitudes counts as a root on the axis.
AXIS_TOL = 1e-9


def axis_roots(q: QuasiPolynomial, tol: float = AXIS_TOL) -> np.ndarray:
    """Every ``w > 0`` (floats, sorted) with ``Q(jw) = 0`` for a delay-free Q, any multiplicity.

    Memoised on Q and on ``Q / s^a``, ``a`` the lowest order (margins and stability ask for a loop's ``s^lam D``
    alike, several times per design; the isolation is done once per plant, not per design).
    """
    return np.array(_axis_roots_of(q, float(tol)))


@functools.lru_cache(maxsize=256)
def _axis_roots_of(q: QuasiPolynomial, tol: float) -> tuple[float, ...]:
    if q.is_zero:
        raise ModelError("axis_roots: the quasi-polynomial is identically zero")
    if q.has_delay:
        raise AnalysisError("axis_roots needs a delay-free quasi-polynomial")
    a = q.lowest_order
    if a > 0:  # (jw)^a has no zero at w > 0: Q / s^a has the same ones, and the same content for every lam of a
        key = (q.content_above_lowest(), tol)   # loop's s^lam D (its shift, by content)
        hit = _SHIFTED.get(key)
        if hit is None:
            hit = _SHIFTED[key] = _axis_roots(q.shift(order=-a), tol)
            if len(_SHIFTED) > 256:
                _SHIFTED.clear()
        return hit
    return _axis_roots(q, tol)


_SHIFTED: dict = {}


@functools.lru_cache(maxsize=512)
def _axis_roots(q: QuasiPolynomial, tol: float) -> tuple[float, ...]:
    """:func:`axis_roots` as a tuple: :func:`_direct_axis_roots`, and at high degree the certified cells' too."""
    if needs_cells(q, what="axis roots"):  # ill-conditioned: zeros on the axis from certified cells
        return _cell_axis_roots(q, tol)
    return _direct_axis_roots(q, tol)


def _cell_axis_roots(q: QuasiPolynomial, tol: float) -> tuple[float, ...]:
    """Axis zeros of an ill-conditioned Q: the certified cells', and the candidates of
    :func:`_direct_axis_roots` that the cells confirm.

    The cells call a zero on the axis only when they cannot decide its side down to a relative width 1e-12;
    a zero 1e-11 off the axis, on the side rounding chose, was counted as a pole in or out of Re s > 0 (the
    SBL's boundary points of (0.1 s + 0.5)/(s + 3) at lam = 0.5, Q with terms cancelled to 4e-12, were
    called stable or 2 RHP poles by turns). A candidate is kept when ``arg Q(jw)`` turns by more than
    pi/2 over ``w (1 -+ tol)`` in the cells' certified tracking: a zero within about ``tol w`` of the axis
    (a zero at distance d turns it by ``2 atan(tol w / d)``). The multiplied-out sum's own test
    (``|Q| <= tol`` times its terms) is not used here: a degree-60 Q cancels far below that on purpose.
    """
    c = cell_coefs(q)
    try:
        direct = _direct_axis_roots(q, tol)
    except AnalysisError:  # the candidates' work limit: the cells' answer alone
        direct = ()
    kept = []
    for v in direct:
        x = math.log(v)
        delta, on_axis, _ = arg_change_log(c, x - tol, x + tol, what="axis roots")
        if on_axis or abs(delta) > math.pi / 2:
            kept.append(v)
    out: list[float] = []
    for v in sorted([float(v) for v in cell_axis_roots(q)] + kept):
        if not out or v > out[-1] * (1 + 1e-9):
            out.append(v)
    return tuple(out)


def _direct_axis_roots(q: QuasiPolynomial, tol: float) -> tuple[float, ...]:
    """:func:`_axis_roots` from candidates, each kept when ``|Q(jw)|`` is below ``tol`` times its term magnitudes.

    Candidates are the positive roots of ``R(w)``, the shorter of ``Re Q(jw)`` and ``Im Q(jw)``
    (not identically 0), and of ``dR/dlog w``: a root of Q of any multiplicity is a root of R
    of odd multiplicity or of R' of odd multiplicity, so a sign change of one of them (a factor
    ``s^2 + w0^2`` multiplied out in floating point is off the axis by rounding only). Bounded work: at most two root
    isolations (R' only when R has fewer roots than Descartes' bound, the room a root of even
    multiplicity needs), none when Descartes' rule excludes a root of Re Q or of Im Q.
    """
    from autotune.analysis.expsum import LOG_W_MAX, merge, sign_changes

    (ac, ap), (bc, bp) = q.jw_parts()
    parts = [merge(ac, ap), merge(bc, bp)]
    # a root on the axis needs Re Q = Im Q = 0: each part is identically 0 or changes sign
    if any(len(c) and sign_changes(c) == 0 for c, _ in parts):
        return ()
    c, p = min((pt for pt in parts if len(pt[0])), key=lambda pt: len(pt[0]))  # the shorter part
    x = positive_log_roots(c, p)
    if x.size < sign_changes(c):  # Descartes leaves room for a root of even multiplicity: R' finds it
        dc, dp = merge([ck * pk for ck, pk in zip(c, p)], p)
        if len(dc):
            x = np.unique(np.concatenate([x, positive_log_roots(dc, dp)]))
    x = np.sort(x[np.abs(x) < LOG_W_MAX])
    if x.size == 0:
        return ()
    close = np.diff(x) < 1e-6  # a double root of R split by rounding (|Q| ~ sqrt(eps) at each): their midpoint
    x = np.unique(np.concatenate([x, 0.5 * (x[1:] + x[:-1])[close]]))
    rel = relative_abs_at_log(q, x)
    hit = rel <= tol
    if not hit.any():
        return ()
    # a multiple root leaves a band of candidates (|Q| ~ |w - w0|^m): one per cluster, the smallest |Q|
    # (consecutive candidates are one root when |Q| stays below tol between them too)
    xs, rs = x[hit], rel[hit]
    gap_low = relative_abs_at_log(q, 0.5 * (xs[1:] + xs[:-1])) <= tol if xs.size > 1 else np.empty(0, bool)
    out, start = [], 0
    for i in range(1, xs.size + 1):
        if i == xs.size or not gap_low[i - 1]:
            j = start + int(np.argmin(rs[start:i]))
            out.append(xs[j])
            start = i
    return tuple(float(v) for v in np.exp(np.array(out)))


def term_magnitudes(q: QuasiPolynomial, w):
    """The sum of the term magnitudes of ``q(jw)`` (delay-free; the scale its evaluation rounds to): a float for a
    float ``w``, an array for an array."""
    if np.ndim(w) == 0:
        w = float(w)
        return float(sum(abs(t.coef) * w**t.order for t in q.terms))
    w = np.asarray(w, dtype=float)
    return sum(abs(t.coef) * np.power(w, t.order) for t in q.terms)


def relative_abs_at_log(q: QuasiPolynomial, x) -> np.ndarray:
    """``|Q(j e^x)|`` over the sum of its term magnitudes (delay-free Q), scaled: no overflow."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if x.size * len(q.terms) <= SMALL_EVALUATION:
        return np.array([abs(v) / t for v, t in (scaled_sum(log_terms(q), float(xi)) for xi in x)])
    coef = np.array([t.coef for t in q.terms])
    orders = np.array([t.order for t in q.terms])
    e = np.log(np.abs(coef))[:, None] + orders[:, None] * x[None, :]
    m = e.max(axis=0)
    total = np.exp(e - m).sum(axis=0)
    val = np.abs((np.sign(coef)[:, None] * np.exp(e - m) * np.exp(1j * orders * np.pi / 2)[:, None]).sum(axis=0))
    return val / total


#: evaluations of at most this many (terms x points) are done in plain Python (numpy's per-call cost dominates)
SMALL_EVALUATION = 64


def log_terms(q: QuasiPolynomial) -> list[tuple[float, float, complex]]:
    """``(log |c|, order, sign(c) e^{j order pi/2})`` per term of a delay-free Q (the unit as the broadcast forms
    it: at a root on the axis, e.g. ``1 - w^2`` at w = 1, its phase is the broadcast's, not atan2(0, 0))."""
    return [(math.log(abs(t.coef)), t.order, math.copysign(1.0, t.coef) * cmath.exp(1j * t.order * math.pi / 2))
            for t in q.terms]


def scaled_sum(terms, x: float) -> tuple[complex, float]:
    """``(Q(j e^x), sum |terms|)`` both divided by the largest term magnitude (plain Python, one point)."""
    e = [la + a * x for la, a, _ in terms]
    m = max(e)
    w = [math.exp(v - m) for v in e]
    return sum(wi * u for wi, (_, _, u) in zip(w, terms)), sum(w)
