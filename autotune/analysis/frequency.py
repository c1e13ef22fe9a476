"""Frequency-domain building blocks: break frequencies and exact real/imaginary parts.

Frequencies are angular, in rad/s, everywhere.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from autotune.errors import AnalysisError
from autotune.models.quasipolynomial import QuasiPolynomial, _unit_jpow


def break_frequencies(*qps: QuasiPolynomial) -> np.ndarray:
    """Frequencies where two terms of one quasi-polynomial have equal magnitude.

    Worked in log w: near-coincident orders (``w^1`` and ``w^0.9999999``) or huge coefficient
    ratios put a break at ``10^(1e7)`` rad/s; breaks a float cannot hold are left out. Memoised per
    quasi-polynomial (by content): a search evaluation asks for its loop's N and D from several analyses.
    """
    out = [_breaks(qp) for qp in qps if len(qp.terms) >= 2]
    return np.sort(np.concatenate(out)) if out else np.empty(0)


@lru_cache(maxsize=1024)
def _breaks(qp: QuasiPolynomial) -> np.ndarray:
    """The breaks of the term pairs ``i < j`` (row by row), ``exp((log|c_i| - log|c_j|) / (a_j - a_i))``."""
    la = [math.log(abs(t.coef)) for t in qp.terms]
    a = [t.order for t in qp.terms]
    n = len(a)
    x = [(la[i] - la[j]) / (a[j] - a[i]) for i in range(n) for j in range(i + 1, n) if a[i] != a[j]]
    out = np.exp(np.array([v for v in x if abs(v) < _LOG_FLOAT_MAX], dtype=float))
    out.setflags(write=False)
    return out


_LOG_FLOAT_MAX = math.log(1e300)


def decades(lo: float, hi: float) -> float:
    """``log10(hi / lo)`` for positive finite ends, also where the ratio overflows: the band of a loop whose
    breaks reach both ends of the float range (up to ~1e+-303, e.g. near-coincident orders of an FO-PID's terms)
    spans ~606 decades, and ``hi / lo`` is then inf (int(inf) raised OverflowError from the grids built on it)."""
    return math.log10(hi) - math.log10(lo)


def log_grid(w_lo: float, w_hi: float, per_decade: int = 40) -> np.ndarray:
    n = max(int(np.ceil(decades(w_lo, w_hi) * per_decade)), 2)
    return np.logspace(np.log10(w_lo), np.log10(w_hi), n)


def analysis_band(*qps: QuasiPolynomial, extra=()) -> tuple[float, float]:
    """A band three decades beyond every break frequency (and ``extra``) on each side."""
    pts = np.concatenate([break_frequencies(*qps), np.asarray(list(extra), dtype=float)])
    pts = pts[np.isfinite(pts) & (pts > 0)]
    if pts.size == 0:
        return 1e-3, 1e3
    return float(pts.min()) * 1e-3, float(pts.max()) * 1e3


def cross_parts(p: QuasiPolynomial, q: QuasiPolynomial):
    """``P(jw) conj(Q(jw)) = A(w) + j B(w)`` for delay-free P, Q, as generalized polynomials.

    Returns ``((a_coefs, powers), (b_coefs, powers))``. With ``q = p``, A is ``|P(jw)|^2``.
    """
    a_c, b_c, pw = [], [], []
    for ti in p.terms:
        for tj in q.terms:
            cr, ci = _unit_jpow(ti.order - tj.order) if ti.order >= tj.order else _conj(_unit_jpow(tj.order - ti.order))
            k = ti.coef * tj.coef
            a_c.append(k * cr)
            b_c.append(k * ci)
            pw.append(ti.order + tj.order)
    return (a_c, pw), (b_c, list(pw))


def vanishes_within_rounding(coefs, powers, n_terms: int) -> bool:
    """True if the generalized polynomial ``sum coefs x^powers`` (unmerged products, as from
    :func:`cross_parts`) is identically 0 within its rounding: every merged coefficient at most
    ``4 n_terms eps`` of the sum of the magnitudes it was formed from (``n_terms``: the terms of the two
    factors, whose own coefficients carry that much rounding). E.g. ``Im L(jw)`` of ``L = 0.005/s^2``
    formed from uncancelled factors (computed coefficients ~1e-18 against ~0.1): L is real on the whole
    axis, not at isolated roots of a rounding residue."""
    acc: dict[float, float] = {}
    mag: dict[float, float] = {}
    for c, p in zip(coefs, powers):
        k = round(float(p), 12) + 0.0
        acc[k] = acc.get(k, 0.0) + float(c)
        mag[k] = mag.get(k, 0.0) + abs(float(c))
    tol = 4.0 * max(n_terms, 1) * 2.0**-52
    return all(abs(acc[k]) <= tol * mag[k] for k in acc)


def _conj(z: tuple[float, float]) -> tuple[float, float]:
    return z[0], -z[1]


def abs2_parts(p: QuasiPolynomial) -> tuple[list[float], list[float]]:
    """``|P(jw)|^2`` as a generalized polynomial ``(coefs, powers)`` (delay-free P)."""
    (a, pw), _ = cross_parts(p, p)
    return a, pw


def ratio_stationary_points(p: QuasiPolynomial, q: QuasiPolynomial) -> np.ndarray:
    """Every w > 0 where ``d/dw |P(jw)/Q(jw)|^2 = 0`` (delay-free P, Q), exactly.

    With ``x = log w``: ``d/dx(|P|^2) |Q|^2 - |P|^2 d/dx(|Q|^2) = sum c_i d_j (p_i - q_j) w^(p_i + q_j)``.
    """
    from autotune.analysis.expsum import merge, positive_log_roots

    cp, pp = merge(*abs2_parts(p))
    cq, pq = merge(*abs2_parts(q))
    coefs, powers = [], []
    for ci, ei in zip(cp, pp):
        for cj, ej in zip(cq, pq):
            if ei != ej:
                coefs.append(ci * cj * (ei - ej))
                powers.append(ei + ej)
    x = positive_log_roots(coefs, powers)
    return np.exp(x[np.abs(x) < 690.0])  # stationary points beyond the float range cannot be peaks we can evaluate


# ----- conditioning of the convolved |P(jw)|^2 (which route margins and stability take) --------

U = 2.0**-53


def _pair_table(p: QuasiPolynomial, q: QuasiPolynomial):
    """Every product of a term of P and one of Q: ``(keys, inverse, re, im, log_abs)`` with ``keys`` the
    distinct powers ``a_i + b_j`` (rounded to 12 digits), ``inverse`` each pair's key index, ``re + j im``
    the pair's ``p_i q_j j^(a_i - b_j)`` and ``log_abs`` its ``log |p_i q_j|`` (vectorised: O(|P| |Q|))."""
    cp = np.array([t.coef for t in p.terms])
    ap = np.array([t.order for t in p.terms])
    cq = np.array([t.coef for t in q.terms])
    aq = np.array([t.order for t in q.terms])
    d = (ap[:, None] - aq[None, :]).ravel()
    key = np.round((ap[:, None] + aq[None, :]).ravel(), 12)
    with np.errstate(under="ignore", over="ignore"):
        k = (cp[:, None] * cq[None, :]).ravel()
    log_abs = (np.log(np.abs(cp))[:, None] + np.log(np.abs(cq))[None, :]).ravel()
    kd = np.round(d)
    exact = np.abs(d - kd) < 1e-12
    m = np.mod(kd, 4).astype(int)
    cr = np.where(exact, np.array([1.0, 0.0, -1.0, 0.0])[m], np.cos(d * np.pi / 2))
    ci = np.where(exact, np.array([0.0, 1.0, 0.0, -1.0])[m], np.sin(d * np.pi / 2))
    keys, inverse = np.unique(key, return_inverse=True)
    with np.errstate(invalid="ignore", over="ignore"):  # j^d exact: a 0 part stays 0 (not inf * 0)
        re, im = np.where(cr == 0.0, 0.0, k * cr), np.where(ci == 0.0, 0.0, k * ci)
    return keys, inverse, re, im, k, log_abs


def convolution_loss(p: QuasiPolynomial, q: QuasiPolynomial) -> float:
    """Relative rounding bound of the worst coefficient of ``P(jw) conj Q(jw)`` formed by convolution.

    ``sum |p_i q_j|`` over ``|sum p_i q_j j^(i-j)|`` times ``(terms + 1) u`` for each power, the
    worst over powers with a non-zero coefficient; 0 for at most one term per power.
    """
    if len(p.terms) * len(q.terms) <= SMALL_PAIRS:
        return _convolution_loss_small(p, q)
    keys, inv, re, im, k, _ = _pair_table(p, q)
    if np.any(k == 0.0) or not np.all(np.isfinite(k)):  # a product under- or overflows: the convolution is
        return math.inf                                    # not trustworthy as formed
    nk = keys.size
    sre, sim = np.bincount(inv, re, nk), np.bincount(inv, im, nk)
    mag, cnt = np.bincount(inv, np.abs(k), nk), np.bincount(inv, minlength=nk)
    worst = 0.0
    for part in (sre, sim):
        ok = (cnt >= 2) & (part != 0.0)
        if ok.any():
            worst = max(worst, float(np.max((cnt[ok] + 1) * U * mag[ok] / np.abs(part[ok]))))
    return worst


#: products of at most this many term pairs are tabulated in plain Python (:func:`_convolution_loss_small`)
SMALL_PAIRS = 64
_J_POWERS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def _convolution_loss_small(p: QuasiPolynomial, q: QuasiPolynomial) -> float:
    """:func:`convolution_loss` for a few terms, pair by pair in plain Python: the same keys (``np.round`` to 12
    digits is ``rint(x 1e12) / 1e12``), the same sums in the same order; ``j^d`` of a fractional d by ``math``'s
    cos and sin (numpy's may differ by an ulp)."""
    acc: dict[float, list] = {}
    half_pi = np.pi / 2
    for ti in p.terms:
        for tj in q.terms:
            k = ti.coef * tj.coef  # Python floats: an overflow is inf, an underflow 0, no exception
            if k == 0.0 or not math.isfinite(k):  # a product under- or overflows: not trustworthy as formed
                return math.inf
            d = ti.order - tj.order
            kd = round(d)
            cr, ci = _J_POWERS[int(kd) % 4] if abs(d - kd) < 1e-12 else (math.cos(d * half_pi), math.sin(d * half_pi))
            key = round((ti.order + tj.order) * 1e12) / 1e12
            a = acc.get(key)
            if a is None:
                a = acc[key] = [0.0, 0.0, 0.0, 0]
            a[0] += 0.0 if cr == 0.0 else k * cr
            a[1] += 0.0 if ci == 0.0 else k * ci
            a[2] += abs(k)
            a[3] += 1
    worst = 0.0
    for sre, sim, mag, cnt in acc.values():
        if cnt >= 2:
            for part in (sre, sim):
                if part != 0.0:
                    worst = max(worst, (cnt + 1) * U * mag / abs(part))
    return worst


@lru_cache(maxsize=512)
def function_loss(p: QuasiPolynomial, q: QuasiPolynomial) -> float:
    """How much the convolved ``P(jw) conj Q(jw)`` may be off, relative to ``|P(jw)| |Q(jw)|``.

    Per-coefficient loss (:func:`convolution_loss`) first; when that is large, the bound
    ``sum_k err_k w^k`` is compared with ``|P(jw)||Q(jw)|`` (direct evaluation) on a log grid
    over the break frequencies: a coefficient that is 0 in exact arithmetic and rounding noise
    in floats is harmless, a cancelled coefficient that carries the function is not.
    """
    per_coef = convolution_loss(p, q)
    if per_coef <= CELL_LOSS:
        return per_coef
    keys, inv, _, _, _, log_abs = _pair_table(p, q)  # logs: the products may underflow
    nk = keys.size
    lmax = np.full(nk, -np.inf)
    np.maximum.at(lmax, inv, log_abs)
    lerr = lmax + np.log(np.bincount(inv, np.exp(log_abs - lmax[inv]), nk))  # log of sum |p_i q_j| per power
    cnt = np.bincount(inv, minlength=nk)
    pw = keys
    le = np.log((cnt + 1) * U) + lerr
    bf = break_frequencies(p, q)
    bf = bf[np.isfinite(bf) & (bf > 0)]
    lo, hi = (math.log(bf.min()) - 5.0, math.log(bf.max()) + 5.0) if bf.size else (-5.0, 5.0)
    x = np.linspace(lo, hi, int(min(max(4 * (hi - lo), 16), 800)))  # a trigger, not a certificate: 4 per e-fold
    e = le[:, None] + pw[:, None] * x[None, :]
    m = e.max(axis=0)
    log_err = m + np.log(np.exp(e - m).sum(axis=0))
    with np.errstate(all="ignore"):
        log_val = np.log(np.abs(_scaled_at_log(p, x))) + np.log(np.abs(_scaled_at_log(q, x))) + \
            _log_scale(p, x) + _log_scale(q, x)
    ratio = np.exp(np.clip(log_err - log_val, -700, 700))
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    return float(ratio.max())


def ratio_at_jw(n: QuasiPolynomial, d: QuasiPolynomial, w: np.ndarray) -> np.ndarray:
    """``N(jw) / D(jw)`` of delay-free N, D; where the direct evaluation over- or underflows (not a finite
    nonzero quotient: a band reaching w ~ 1e+-288 makes w^2 overflow), from the terms scaled by their largest
    magnitude, so the quotient is right wherever it is itself a float (inf or 0 only where it is beyond)."""
    w = np.asarray(w, dtype=float)
    with np.errstate(all="ignore"):
        out = n.at_jw(w) / d.at_jw(w)
        bad = ~(np.isfinite(out) & (out != 0))
        if bad.any() and not n.is_zero:
            x = np.log(w[bad])
            scaled = _scaled_at_log(n, x) / _scaled_at_log(d, x)
            out[bad] = scaled * np.exp(_log_scale(n, x) - _log_scale(d, x))
    return out


def _log_scale(q: QuasiPolynomial, x: np.ndarray) -> np.ndarray:
    la = np.array([math.log(abs(t.coef)) for t in q.terms])
    a = np.array([t.order for t in q.terms])
    return (la[:, None] + a[:, None] * x[None, :]).max(axis=0)


def _scaled_at_log(q: QuasiPolynomial, x: np.ndarray) -> np.ndarray:
    """``Q(j e^x)`` divided by its largest term magnitude (delay-free Q)."""
    la = np.array([math.log(abs(t.coef)) for t in q.terms])
    a = np.array([t.order for t in q.terms])
    sg = np.array([math.copysign(1.0, t.coef) for t in q.terms])
    e = la[:, None] + a[:, None] * x[None, :]
    ph = np.array([complex(*_unit_jpow(t.order)) for t in q.terms])
    return (sg[:, None] * ph[:, None] * np.exp(e - e.max(axis=0))).sum(axis=0)


#: a coefficient of |P(jw)|^2 that may have lost more digits than this sends integer-order
#: polynomials to the cell method; non-integer ones beyond RAISE_LOSS get an AnalysisError
CELL_LOSS = 1e-6
RAISE_LOSS = 1e-4


def needs_cells(*qps: QuasiPolynomial, what: str = "analysis") -> bool:
    """True when the convolved ``|P(jw)|^2`` of one of ``qps`` is ill-conditioned and the cell method
    applies to all (delay-free: integer orders, or fractional ones as groups ``s^a P_a``,
    :mod:`autotune.analysis.structured`).

    Raises :class:`AnalysisError` when it is ill-conditioned beyond ``RAISE_LOSS`` and the cell
    method does not apply (dead time, or more than ``structured.MAX_GROUPS`` fractional parts).
    """
    losses = [function_loss(*(2 * (q.without_delay() if q.has_delay else q,))) for q in qps if not q.is_zero]
    worst = max(losses, default=0.0)
    if worst <= CELL_LOSS:
        return False
    from autotune.analysis.local_taylor import cell_coefs

    if all(q.is_zero or cell_coefs(q) is not None for q in qps):  # integer or fractional orders, delay-free
        return True
    if worst > RAISE_LOSS:
        deg = max(q.degree for q in qps)
        raise AnalysisError(f"{what}: the multiplied-out polynomials (degree {deg:g}) cancel so much that "
                            f"|P(jw)|^2 keeps fewer than {-math.log10(worst * 1e-16) - 16:.0f} digits, and the "
                            "certified cell method needs delay-free parts with at most 8 distinct fractional parts of "
                            "the orders; give the plant with fewer or better-scaled factors")
    return False


def cell_note(*qps: QuasiPolynomial) -> str:
    deg = max(q.degree for q in qps)
    loss = max(function_loss(q, q) for q in qps if not q.is_zero)
    return (f"degree-{deg:g} polynomials: crossovers and phase from certified local Taylor cells of N(jw), D(jw) "
            f"(the multiplied-out |D(jw)|^2 would lose {math.log10(loss / U):.0f} of 16 digits)")
