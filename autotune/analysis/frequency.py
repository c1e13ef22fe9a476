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
    ratios put a break at ``10^(1e7)`` rad/s; breaks a float cannot hold are left out.
    """
    out = []
    for qp in qps:
        terms = [t for t in qp.terms]
        for i, a in enumerate(terms):
            for b in terms[i + 1:]:
                if a.order != b.order:
                    x = (math.log(abs(a.coef)) - math.log(abs(b.coef))) / (b.order - a.order)
                    if abs(x) < _LOG_FLOAT_MAX:
                        out.append(math.exp(x))
    return np.array(sorted(out))


_LOG_FLOAT_MAX = math.log(1e300)


def log_grid(w_lo: float, w_hi: float, per_decade: int = 40) -> np.ndarray:
    n = max(int(np.ceil(np.log10(w_hi / w_lo) * per_decade)), 2)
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


def convolution_loss(p: QuasiPolynomial, q: QuasiPolynomial) -> float:
    """Relative rounding bound of the worst coefficient of ``P(jw) conj Q(jw)`` formed by convolution.

    ``sum |p_i q_j|`` over ``|sum p_i q_j j^(i-j)|`` times ``(terms + 1) u`` for each power, the
    worst over powers with a non-zero coefficient; 0 for at most one term per power.
    """
    acc: dict[float, list[float]] = {}
    for ti in p.terms:
        for tj in q.terms:
            k = ti.coef * tj.coef
            if k == 0.0:  # the product underflows: the convolution is not trustworthy as formed
                return math.inf
            d = ti.order - tj.order
            key = round(ti.order + tj.order, 12)
            e = acc.setdefault(key, [0.0, 0.0, 0.0, 0])
            kd = round(d)
            if abs(d - kd) < 1e-12:  # j^d exact
                re, im = ((k, 0.0), (0.0, k), (-k, 0.0), (0.0, -k))[int(kd) % 4]
            else:
                re, im = k * math.cos(d * math.pi / 2), k * math.sin(d * math.pi / 2)
            e[0] += re
            e[1] += im
            e[2] += abs(k)
            e[3] += 1
    worst = 0.0
    for re, im, mag, cnt in acc.values():
        if cnt < 2:
            continue
        for part in (re, im):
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
    lerr: dict[float, float] = {}  # log of sum |p_i q_j| per power (logs: the products may underflow)
    cnt: dict[float, int] = {}
    for ti in p.terms:
        for tj in q.terms:
            key = round(ti.order + tj.order, 12)
            lk = math.log(abs(ti.coef)) + math.log(abs(tj.coef))
            lerr[key] = float(np.logaddexp(lerr[key], lk)) if key in lerr else lk
            cnt[key] = cnt.get(key, 0) + 1
    pw = np.array(sorted(lerr))
    le = np.array([math.log((cnt[k] + 1) * U) + lerr[k] for k in sorted(lerr)])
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
    """True when the convolved ``|P(jw)|^2`` of one of ``qps`` is ill-conditioned and all are integer-order.

    Raises :class:`AnalysisError` when it is ill-conditioned beyond ``RAISE_LOSS`` and the cell
    method does not apply (fractional orders or dead time).
    """
    losses = [function_loss(*(2 * (q.without_delay() if q.has_delay else q,))) for q in qps if not q.is_zero]
    worst = max(losses, default=0.0)
    if worst <= CELL_LOSS:
        return False
    from autotune.analysis.local_taylor import integer_coefs

    if all(q.is_zero or integer_coefs(q) is not None for q in qps):
        return True
    if worst > RAISE_LOSS:
        deg = max(q.degree for q in qps)
        raise AnalysisError(f"{what}: the multiplied-out polynomials (degree {deg:g}) cancel so much that "
                            f"|P(jw)|^2 keeps fewer than {-math.log10(worst * 1e-16) - 16:.0f} digits, and the "
                            "certified cell method needs integer orders; give the plant with fewer or "
                            "better-scaled factors")
    return False


def cell_note(*qps: QuasiPolynomial) -> str:
    deg = max(q.degree for q in qps)
    loss = max(function_loss(q, q) for q in qps if not q.is_zero)
    return (f"degree-{deg:g} polynomials: crossovers and phase from certified local Taylor cells of N(jw), D(jw) "
            f"(the multiplied-out |D(jw)|^2 would lose {math.log10(loss / U):.0f} of 16 digits)")
