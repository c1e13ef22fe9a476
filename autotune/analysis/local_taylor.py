"""Certified frequency analysis of high-degree integer-order polynomials, by local Taylor cells.

Why: a multiplied-out ``(0.01 s + 1)^60`` has accurate coefficients, and ``D(jw)`` evaluated
from them loses only ``log10(sum |d_k| w^k / |D(jw)|)`` digits (9 at ``w = 100``). But the
generalized polynomial ``|D(jw)|^2 = A^2 + B^2`` formed by convolving them squares that loss:
its coefficients are alternating sums of terms ``~C(120, 2k)`` whose true value is
``C(60, k) 1e-4^k`` (18 digits cancel), so no double-precision root isolation of it can be
trusted. Factoring numerically does not help either: roots of the expanded polynomial
reproduce its coefficients to 1e-13, yet the ``|.|^2`` built from them is as wrong.

What works is to never leave ``P(jw)`` itself: on a cell ``w = w0 (1 + tau)``,
``|tau| <= rho``, ``P(j w0 (1 + tau)) = M sum_k V_k tau^k`` with ``V_k = sum_i C(i, k) g_i j^i``,
``g_i = p_i w0^i / M`` (one matrix product for all cells). Each ``V_k`` carries a rigorous
rounding bound ``E_k``, so ``|P - M V_0| <= M R0`` and ``|dP/dtau - M V_1| <= M R1`` over the
whole cell, with ``R0, R1`` from ``|V_k| + E_k``. Near a root cluster the local series is
well conditioned where the monomial one is not. Cells are proved free of a root, or to hold
exactly one (the function is monotone there and changes sign), or split; the work (cells
times degree^2) is capped before it is spent and an :class:`AnalysisError` says when the cap
or the precision is reached. The stored float coefficients are the model (exact input).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from autotune.analysis.lazy_scipy import brentq   # scipy.optimize on first use, not at import

from autotune.errors import AnalysisError
from autotune.models.quasipolynomial import QuasiPolynomial

U = 2.0**-53
#: largest degree handled by the cell method (C(400, 200) ~ 1e119 is still a float)
MAX_DEGREE = 400
#: work cap: sum over rounds of cells * (degree + 1)^2 multiply-adds
MAX_WORK = 4e8
#: memory cap: cells * (degree + 1) of one round (each local series array is that many complex values, 16 bytes,
#: a few alive at once): near-coincident orders (s^3 and s^2.999999) left 2.56 million 4-term cells undecided
#: in one round, 156 MiB an array, and raised MemoryError under a 1.5 GB limit before the work cap was reached
MAX_ROUND_ELEMENTS = 4_000_000
MAX_ROUNDS = 60
#: a cell narrower than this (in log w) that still cannot be decided holds a zero within rounding
MIN_HALF_WIDTH = 1e-12
_JPOW = np.array([1.0, 1j, -1.0, -1j])
#: log of the relative size below which a term of the local series is dropped (and bounded) in double precision
_DROP_LOG = -600.0


def integer_coefs(qp: QuasiPolynomial) -> np.ndarray | None:
    """Ascending coefficients of a delay-free integer-order quasi-polynomial, else None."""
    if qp.is_zero or qp.has_delay or not qp.is_integer_order:
        return None
    c = np.zeros(int(qp.degree) + 1)
    for t in qp.terms:
        c[int(t.order)] += t.coef
    return c


def cell_coefs(qp: QuasiPolynomial):
    """What the certified searches take: the groups ``sum_a s^a P_a`` of a delay-free quasi-polynomial
    (:mod:`autotune.analysis.structured`; integer orders: one group), None when none applies."""
    from autotune.analysis.structured import structure

    return structure(qp)


def _sp(c):
    """An ascending integer coefficient array or a Structured, as a Structured."""
    from autotune.analysis.structured import Structured

    return c if isinstance(c, Structured) else Structured(((0.0, np.asarray(c, dtype=float)),))


def _enc(sp, xm, r):
    from autotune.analysis.structured import enclose

    return enclose(sp, xm, r)


def _val(sp, x, tau=None):
    from autotune.analysis.structured import value_at

    return value_at(sp, x, tau)


@lru_cache(maxsize=16)
def _binom(n: int) -> np.ndarray:
    b = np.zeros((n + 1, n + 1))
    for i in range(n + 1):
        for k in range(i + 1):
            b[k, i] = float(math.comb(i, k))
    return b


def local_taylor(c: np.ndarray, x: np.ndarray, ext: bool | None = None, rows: int | None = None):
    """``(V, E, logM)``: ``P(j e^x (1 + tau)) = e^logM sum_k V_k tau^k``, ``|V_k - exact| <= E_k``.

    ``c`` ascending real coefficients, ``x`` log-frequencies (m,); V, E are (deg + 1, m), or
    (rows, m) with ``rows``: the first Taylor coefficients only (``rows=1``: the value, O(deg) work
    per point instead of O(deg^2), e.g. for root refinement).
    ``ext=None``: double precision, and the cells where that leaves less than 3 digits of
    ``V_0`` again in extended precision (``np.longdouble``, 64-bit mantissa on x86).
    """
    n = c.size - 1
    if n > MAX_DEGREE:
        raise AnalysisError(f"a polynomial of degree {n} exceeds the cell method's limit of {MAX_DEGREE}")
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if ext is None:
        v, e, logm = local_taylor(c, x, ext=False, rows=rows)
        bad = ~(e[0] <= 1e-3 * np.abs(v[0]))
        if bad.any() and np.finfo(np.longdouble).eps < np.finfo(float).eps:
            v2, e2, _ = local_taylor(c, x[bad], ext=True, rows=rows)
            v[:, bad], e[:, bad] = v2, e2
        return v, e, logm
    ft = np.longdouble if ext else np.float64
    u = float(np.finfo(ft).eps) / 2
    nz = c != 0
    i = np.arange(n + 1, dtype=ft)
    la = np.full(n + 1, -np.inf, dtype=ft)
    la[nz] = np.log(np.abs(c[nz].astype(ft)))
    e = la[:, None] + i[:, None] * x.astype(ft)[None, :]
    logm = e.max(axis=0)
    with np.errstate(invalid="ignore"):
        d = e - logm[None, :]
        # terms below e^-600 of the largest (|g_i| < 1e-260) are dropped and bounded instead (added to the
        # error below): in double precision they would be subnormal, and subnormal arithmetic makes the
        # products ~200x slower (a (0.001 s + 1)^100 spans 300 decades)
        small = d < _DROP_LOG if not ext else np.zeros(d.shape, bool)
        g = np.where(nz[:, None] & ~small, np.sign(c).astype(ft)[:, None] * np.exp(np.where(small, ft(0), d)), ft(0))
    dropped = (small & nz[:, None]).any(axis=0)
    arg_err = (float(np.abs(la[nz]).max()) + float(i[nz].max()) * np.abs(x) + np.abs(logm.astype(float))) * 4 * u
    if ext:  # products c_i w^i by repeated multiplication: relative error <= (i + 2) u, no log cancellation
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            wp = np.cumprod(np.vstack([np.ones((1, x.size), dtype=ft),
                                       np.repeat(np.exp(x.astype(ft))[None, :], n, axis=0)]), axis=0)
            t = c.astype(ft)[:, None] * wp
            mx = np.abs(t).max(axis=0)
            gp = t / mx[None, :]
        ok = np.isfinite(mx) & (mx > 0) & np.all(np.isfinite(gp), axis=0)
        g[:, ok] = gp[:, ok]  # (no term is dropped in extended precision)
        logm[ok] = np.log(mx[ok])
        arg_err = np.where(ok, (n + 3 + 4) * u, arg_err)  # + exp(x) rounded: (n) u more
    b = _binom(n)[: (n + 1 if rows is None else max(1, min(rows, n + 1)))].astype(ft)
    re_mask = (np.arange(n + 1) % 2 == 0)
    sign = np.array([1, 1, -1, -1], dtype=ft)[np.arange(n + 1) % 4]
    v_re = b @ np.where(re_mask[:, None], g * sign[:, None], ft(0))
    v_im = b @ np.where(~re_mask[:, None], g * sign[:, None], ft(0))
    a = b @ np.abs(g)
    # g_i: relative error arg_err (the exponent's absolute error, or the products'); matmul: gamma_{n+2}
    rel = (arg_err + (2 * n + 4) * u) * 1.1
    v = v_re.astype(float) + 1j * v_im.astype(float)
    err = rel[None, :] * a.astype(float) + 2 * U * np.abs(v)  # + the rounding to double
    if dropped.any():  # each dropped |g_i| < e^_DROP_LOG contributes C(i, k) of it to V_k: sum_i C(i, k) bounds all
        err = err + math.exp(_DROP_LOG) * b.astype(float).sum(axis=1)[:, None] * dropped[None, :]
    return v, err, logm.astype(float)


def _bounds(v: np.ndarray, err: np.ndarray, rho: np.ndarray):
    """``(R0, R1)``: over ``|tau| <= rho``, ``|sum V_k tau^k - V_0| <= R0`` and ``|d/dtau - V_1| <= R1``."""
    n = v.shape[0] - 1
    mag = np.abs(v) + err
    k = np.arange(n + 1)[:, None]
    pw = rho[None, :] ** k
    r0 = err[0] + (mag[1:] * pw[1:]).sum(axis=0)
    if n >= 1:
        r1 = err[1] + (k[2:] * mag[2:] * pw[1:-1]).sum(axis=0)
        v1 = v[1]
    else:
        r1, v1 = np.zeros_like(rho), np.zeros(rho.shape, complex)
    return r0, v1, r1


def _at_tau(v: np.ndarray, err: np.ndarray, tau: np.ndarray):
    """``sum V_k tau^k`` and its bound (incl. the rounding of this sum)."""
    n = v.shape[0] - 1
    # powers by repeated products (relative error <= k u for tau^k; a float power per element is ~10x slower)
    pw = np.cumprod(np.vstack([np.ones((1, tau.size)), np.repeat(tau[None, :], n, axis=0)]), axis=0)
    val = (v * pw).sum(axis=0)
    bnd = (err * np.abs(pw)).sum(axis=0) + (2 * n + 3) * U * (np.abs(v) * np.abs(pw)).sum(axis=0)
    return val, bnd


def _work_check(spent: float, cells: int, n: int, what: str) -> float:
    """Count a round of ``cells`` cells against MAX_WORK and its arrays against MAX_ROUND_ELEMENTS, before it
    runs."""
    if cells * (n + 1) > MAX_ROUND_ELEMENTS:
        raise AnalysisError(f"{what}: the certified cell search for a degree-{n} polynomial would hold {cells} "
                            f"cells in one round ({cells * (n + 1) * 16 / 1e6:.0f} MB an array; the limit is "
                            f"{MAX_ROUND_ELEMENTS * 16 / 1e6:.0f} MB); the frequency response is too ill-conditioned")
    spent += cells * (n + 1) ** 2
    if spent > MAX_WORK:
        raise AnalysisError(f"{what}: the certified cell search for a degree-{n} polynomial needs more than "
                            f"{MAX_WORK:.0e} operations (work limit); the frequency response is too ill-conditioned")
    return spent


def dominance_range(c, factor: float = 2.0) -> tuple[float, float]:
    """``(x_lo, x_hi)``: for ``log w < x_lo`` the lowest term of P exceeds ``factor`` times the rest,
    for ``log w > x_hi`` the highest term does (so ``arg P`` is within ``asin(1/factor)`` of theirs).
    ``c``: ascending integer coefficients or a Structured (real orders)."""
    o, cf = _sp(c).terms()
    la = np.log(np.abs(cf))
    ln_f = math.log(factor)
    if o.size == 1:  # one term: it dominates everywhere
        return math.inf, -math.inf
    # top term exceeds factor * sum of others if it exceeds factor * (count) * each: a sufficient bound
    ln_cnt = math.log(o.size - 1)
    hi = max((ln_f + ln_cnt + la[j] - la[-1]) / (o[-1] - o[j]) for j in range(o.size - 1))
    lo = min((la[0] - ln_f - ln_cnt - la[j]) / (o[j] - o[0]) for j in range(1, o.size))
    return lo, hi


# ----- the three certified searches ---------------------------------------------------------

def _split(left, right, todo):
    mid = 0.5 * (left[todo] + right[todo])
    return np.concatenate([left[todo], mid]), np.concatenate([mid, right[todo]])


def _initial_cells(x_lo: float, x_hi: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    width = min(0.25, 4.0 / max(n, 1))
    k = int(min(max(math.ceil((x_hi - x_lo) / width), 4), 20_000))
    x = np.linspace(x_lo, x_hi, k + 1)
    return x[:-1], x[1:]


def _ratio_bound(v0, r0, v1, r1):
    """Enclosure ``Re(z'/z) in [mid - d, mid + d]`` when ``|z - v0| <= r0 < |v0|``, ``|z' - v1| <= r1``."""
    a0 = np.abs(v0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mid = np.real(v1 / v0)
        d = (r1 * a0 + np.abs(v1) * r0) / ((a0 - r0) * a0)
    d = np.where(a0 > r0, d, np.inf)
    return mid, d


def _isolate(classify, f_point, x_lo: float, x_hi: float, n: int, what: str) -> np.ndarray:
    """Roots of a continuous f on ``(x_lo, x_hi)`` (none outside, f != 0 at both ends), certified.

    ``classify(left, right) -> (sign, dsign, floor)``: ``sign`` +-1 where f is proved non-zero
    on the cell, ``dsign`` +-1 where f is proved monotone there, ``floor`` where neither can be
    proved any more by splitting (the precision is exhausted). Adjacent monotone cells share the
    sign of f' (it cannot vanish at their common end), so a maximal run of them between two
    sign-proved cells (or the range ends) holds one root iff the signs differ. ``sign`` 3: a cell
    proved to hold no root of interest (e.g. ``Re L > 0`` for phase crossovers): its roots, if any,
    are not listed, and the sign of f at its ends comes from ``f_point``.
    """
    s_lo, s_hi = np.sign(f_point(x_lo)), np.sign(f_point(x_hi))
    if s_lo == 0 or s_hi == 0:
        raise AnalysisError(f"{what}: the search range ends on a root (internal bound error)")
    left, right = _initial_cells(x_lo, x_hi, n)
    done_l, done_r, done_s = [], [], []
    spent = 0.0
    for _ in range(MAX_ROUNDS):
        spent = _work_check(spent, left.size * 2, n, what)
        sign, dsign, floor = classify(left, right)
        decided = (sign != 0) | (dsign != 0)
        if (floor & ~decided).any():
            w = math.exp(float(0.5 * (left + right)[floor & ~decided][0]))
            raise AnalysisError(f"{what}: not resolved near w = {w:.6g} rad/s even in extended precision (the "
                                "degree-{n} polynomials cancel there to rounding level, or L has a pole or zero on "
                                "the imaginary axis)".replace("{n}", str(n)))
        done_l.append(left[decided])
        done_r.append(right[decided])
        done_s.append(np.where(sign != 0, sign, 2 * dsign)[decided])  # +-1: sign of f; +-2: monotone
        todo = ~decided
        if not todo.any():
            break
        left, right = _split(left, right, todo)
    else:
        raise AnalysisError(f"{what}: the certified cell search did not finish in {MAX_ROUNDS} rounds")
    cl, cr, cs = np.concatenate(done_l), np.concatenate(done_r), np.concatenate(done_s)
    order = np.argsort(cl)
    cl, cr, cs = cl[order], cr[order], cs[order]
    roots, prev, i = [], s_lo, 0
    while i < cs.size:
        if abs(cs[i]) == 1:
            prev, i = cs[i], i + 1
            continue
        if cs[i] == 3:
            prev, i = np.sign(f_point(float(cr[i]))), i + 1
            continue
        j = i
        while j < cs.size and abs(cs[j]) == 2:
            j += 1
        nxt = (cs[j] if abs(cs[j]) == 1 else np.sign(f_point(float(cl[j])))) if j < cs.size else s_hi
        if nxt != prev and nxt != 0 and prev != 0:  # (f = 0 at a skipped cell's end: not a root of interest)
            roots.append(_refine(f_point, float(cl[i]), float(cr[j - 1])))
        i = j
    return np.array(roots)


def gain_crossings_log(nc, dc, what: str = "gain crossovers") -> np.ndarray:
    """``log w`` of every ``w > 0`` with ``|N(jw)| = |D(jw)|`` (integer-order coefficients or Structured
    N, D), certified."""
    nc, dc = _sp(nc), _sp(dc)
    x_lo, x_hi = _crossing_range(nc, dc)
    n = int(math.ceil(max(nc.degree, dc.degree)))

    def classify(left, right):
        xm, r = 0.5 * (left + right), 0.5 * (right - left)
        vn0, rn0, vn1, rn1, en0, en1, mn, an_ref = _enc(nc, xm, r)
        vd0, rd0, vd1, rd1, ed0, ed1, md, ad_ref = _enc(dc, xm, r)
        an, ad = np.abs(vn0), np.abs(vd0)
        da = an_ref - ad_ref  # log|N/D| = log|Nt/Dt| + da log(1 + tau), |log(1 + tau)| <= r on the cell
        with np.errstate(divide="ignore", invalid="ignore"):
            lr_hi = mn - md + np.log(an + rn0) - np.log(np.maximum(ad - rd0, 0.0)) + np.abs(da) * r
            lr_lo = mn - md + np.log(np.maximum(an - rn0, 0.0)) - np.log(ad + rd0) - np.abs(da) * r
        sign = np.where(lr_lo > 0, 1, np.where(lr_hi < 0, -1, 0))
        mid_n, dn = _ratio_bound(vn0, rn0, vn1, rn1)
        mid_d, dd = _ratio_bound(vd0, rd0, vd1, rd1)
        slope = mid_n - mid_d + da  # d/dtau of da log(1 + tau) is da/(1 + tau), within |da| (e^r - 1) of da
        dsign = np.where((sign == 0) & (np.abs(slope) > dn + dd + np.abs(da) * np.expm1(r)), np.sign(slope), 0).astype(int)
        floor = _at_floor(r, (rn0, en0), (rd0, ed0), (rn1, en1), (rd1, ed1))
        return sign, dsign, floor

    return _isolate(classify, lambda x: _log_abs(nc, x) - _log_abs(dc, x), x_lo, x_hi, n, what)


def _e1(e: np.ndarray) -> np.ndarray:
    return e[1] if e.shape[0] > 1 else np.zeros(e.shape[1])


def _at_floor(r, *pairs) -> np.ndarray:
    """Cells where splitting cannot help: narrower than MIN_HALF_WIDTH, or every bound is mostly rounding."""
    out = r < MIN_HALF_WIDTH
    most = np.ones_like(r, dtype=bool)
    for total, irreducible in pairs:
        most &= total <= 2.0 * irreducible
    return out | (most & (r < 1e-3))


def _log_abs(c, x: float) -> float:
    v, _, logm = _val(_sp(c), np.array([x]))
    return float(logm[0] + math.log(abs(v[0])))


def _refine(f, a: float, b: float) -> float:
    fa, fb = f(a), f(b)
    if fa == 0.0:
        return a
    if fb == 0.0 or (fa > 0) == (fb > 0):
        return b if abs(fb) < abs(fa) else a
    return brentq(f, a, b, xtol=1e-15, rtol=8.9e-16, maxiter=200)


def _crossing_range(nc, dc) -> tuple[float, float]:
    """``log w`` outside which ``|N| != |D|`` for good: leading (lowest) terms dominate and differ."""
    out = []
    on, cn = nc.terms()
    od, cd = dc.terms()
    n_lo, n_hi = dominance_range(nc, 4.0)
    d_lo, d_hi = dominance_range(dc, 4.0)
    for end in ("lo", "hi"):
        kn, kd = (0, 0) if end == "lo" else (-1, -1)
        ln_ratio = math.log(abs(cn[kn])) - math.log(abs(cd[kd]))
        x = min(n_lo, d_lo) if end == "lo" else max(n_hi, d_hi)
        p = on[kn] - od[kd]  # log|N/D| ~ ln_ratio + p x within log(5/3) either way
        margin = math.log(5.0 / 3.0) + 1e-9
        if abs(p) < 1e-12:
            if abs(ln_ratio) <= margin:
                raise AnalysisError("|N(jw)| and |D(jw)| have equal leading terms: the gain crossovers at "
                                    f"{'low' if end == 'lo' else 'high'} frequency cannot be bounded")
        else:
            xs = [(margin - ln_ratio) / p, (-margin - ln_ratio) / p]
            x = min(x, *xs) if end == "lo" else max(x, *xs)
        out.append(x - 0.5 if end == "lo" else x + 0.5)
    return out[0], out[1]


def phase_crossings_log(nc, dc, what: str = "phase crossovers", negative_only: bool = False) -> np.ndarray:
    """``log w`` of every ``w > 0`` with ``Im(N(jw) conj D(jw)) = 0`` (integer-order coefficients or
    Structured N, D), certified; ``negative_only``: at least every such w with ``Re(N conj D) < 0``.

    With ``negative_only`` the range ends where N and D are each within a factor 2 of their extreme
    terms and those terms' phases differ by a multiple of 2 pi: there ``|arg L| < 2 asin(1/2) < pi/2``,
    so ``Re L > 0`` (no phase crossover), however slowly ``Im L / |L|`` decays (fractional orders:
    like ``w^-0.5``, which no cell search could follow over the decades to where a coefficient of
    ``Im(N conj D)`` dominates).
    """
    nc, dc = _sp(nc), _sp(dc)
    x_lo, x_hi = _phase_range(nc, dc)
    if negative_only:
        on, cn = nc.terms()
        od, cd = dc.terms()
        n_lo, n_hi = dominance_range(nc, 2.0)
        d_lo, d_hi = dominance_range(dc, 2.0)
        for k, end in ((-1, "hi"), (0, "lo")):
            dphi = _dir(on[k], cn[k]) - _dir(od[k], cd[k])
            if abs(math.remainder(dphi, 2 * math.pi)) < 1e-9:
                if end == "hi" and math.isfinite(max(n_hi, d_hi)):
                    x_hi = min(x_hi, max(n_hi, d_hi) + 0.5)
                elif end == "lo" and math.isfinite(min(n_lo, d_lo)):
                    x_lo = max(x_lo, min(n_lo, d_lo) - 0.5)
    if x_lo >= x_hi:
        return np.empty(0)
    n = int(math.ceil(max(nc.degree, dc.degree)))

    def classify(left, right):
        xm, r = 0.5 * (left + right), 0.5 * (right - left)
        vn0, rn0, vn1, rn1, en0, en1, _, _ = _enc(nc, xm, r)  # positive factors (1 + tau)^a_ref: same signs
        vd0, rd0, vd1, rd1, ed0, ed1, _, _ = _enc(dc, xm, r)
        an, ad = np.abs(vn0), np.abs(vd0)
        # g = N conj D (scaled): |g - g0| <= rg0, |g' - g1| <= rg1 over the cell
        g0 = vn0 * np.conj(vd0)
        rg0 = rn0 * (ad + rd0) + an * rd0 + 4 * U * an * ad
        g1 = vn1 * np.conj(vd0) + vn0 * np.conj(vd1)
        rg1 = rn1 * (ad + rd0) + np.abs(vn1) * rd0 + rn0 * (np.abs(vd1) + rd1) + an * rd1
        sign = np.where(g0.imag > rg0, 1, np.where(g0.imag < -rg0, -1, 0))
        dsign = np.where((sign == 0) & (np.abs(g1.imag) > rg1), np.sign(g1.imag), 0).astype(int)
        if negative_only:  # Re(N conj D) > 0 on the whole cell: no phase crossover there, whatever Im does
            sign = np.where((sign == 0) & (dsign == 0) & (g0.real > rg0), 3, sign)
        floor = _at_floor(r, (rn0, en0), (rd0, ed0), (rn1, en1), (rd1, ed1))
        return sign, dsign, floor

    def f_point(x):
        vn, _, _ = _val(nc, np.array([x]))
        vd, _, _ = _val(dc, np.array([x]))
        return float((vn[0] * np.conj(vd[0])).imag)

    return _isolate(classify, f_point, x_lo, x_hi, n, what)


def _phase_range(nc, dc) -> tuple[float, float]:
    """``log w`` outside which ``Im(N conj D)`` keeps one sign: its extreme non-zero coefficient dominates.

    The coefficients of ``Im(N(jw) conj D(jw))`` in w are sums of few products at both ends, so
    they are resolved there; magnitudes of the products bound every other coefficient.
    """
    im, mag = {}, {}
    on, cn = nc.terms()
    od, cd = dc.terms()
    for oi, ci in zip(on, cn):
        for ok, ck in zip(od, cd):
            d = float(oi - ok)
            kd = round(d)
            s = (0.0, 1.0, 0.0, -1.0)[int(kd) % 4] if abs(d - kd) < 1e-12 else math.sin(d * math.pi / 2)
            if s:
                key = round(float(oi + ok), 12)
                im[key] = im.get(key, 0.0) + s * ci * ck
                mag[key] = mag.get(key, 0.0) + abs(ci * ck)
    if not im:
        return 0.0, -1.0  # L(jw) real at every w: no isolated crossovers
    tol = 4 * (on.size + od.size + 2) * U
    pw = sorted(mag)
    cert = [p for p in pw if abs(im[p]) > tol * mag[p]]
    if not cert or cert[-1] != pw[-1] or cert[0] != pw[0]:
        raise AnalysisError("phase crossovers: the extreme coefficients of Im(N conj D) cancel to rounding level")
    top, bot = pw[-1], pw[0]
    if top == bot:
        return 0.0, -1.0  # a single power of w: no positive root
    ln_cnt = math.log(len(pw) - 1)
    lead_hi = abs(im[top]) - tol * mag[top]
    lead_lo = abs(im[bot]) - tol * mag[bot]
    x_hi = max((ln_cnt + math.log(mag[p]) - math.log(lead_hi)) / (top - p) for p in pw if p != top)
    x_lo = min((math.log(lead_lo) - ln_cnt - math.log(mag[p])) / (p - bot) for p in pw if p != bot)
    return x_lo - 0.5, x_hi + 0.5


def arg_change_log(c: np.ndarray, x_from: float = -math.inf, x_to: float = math.inf,
                   what: str = "stability") -> tuple[float, bool, list[float]]:
    """Continuous change of ``arg P(j e^x)`` over ``(x_from, x_to)`` (infinite ends are limits), certified.

    Returns ``(delta_rad, root_on_axis, w_axis)``: a zero of P on the axis (within rounding) is a
    cell that cannot be decided down to a relative width 1e-12; it is stepped over (indented).
    Memoised on the coefficients and the range (a verdict asks for the axis roots, then for the
    increment over the same axis: one cell search); an error is not memoised.
    """
    sp = _sp(c)
    try:
        delta, on_axis, axis = _arg_change_cached(sp.key(), float(x_from), float(x_to))
    except AnalysisError as exc:
        raise AnalysisError(str(exc).replace("{what}", what)) from None
    return delta, on_axis, list(axis)


@lru_cache(maxsize=64)
def _arg_change_cached(key: tuple, x_from: float, x_to: float) -> tuple[float, bool, tuple[float, ...]]:
    from autotune.analysis.structured import Structured

    sp = Structured((a, np.frombuffer(b, dtype=float)) for a, b in key)
    delta, on_axis, axis = _arg_change_log(sp, x_from, x_to, "{what}")
    return delta, on_axis, tuple(axis)


def _arg_change_log(c, x_from: float, x_to: float, what: str) -> tuple[float, bool, list[float]]:
    o, cf = c.terms()
    d_lo, d_hi = dominance_range(c, 2.0)
    if not (math.isfinite(d_lo) and math.isfinite(d_hi)):
        raise AnalysisError(f"{what}: a single-term polynomial needs no cell tracking (internal)")
    lo, hi = max(x_from, d_lo), min(x_to, d_hi)
    start_dir = _dir(o[0], cf[0]) if x_from == -math.inf else None
    end_dir = _dir(o[-1], cf[-1]) if x_to == math.inf else None
    if lo >= hi:  # the lowest term dominates up to x_lo and the highest from x_hi on: no cell between
        mid = 0.5 * (d_lo + d_hi) if math.isfinite(d_lo + d_hi) else 0.0
        mid = min(max(mid, x_from), x_to)
        a = _arg(c, x_from) if start_dir is None else start_dir
        b = _arg(c, x_to) if end_dir is None else end_dir
        return float(_wrap(_arg(c, mid) - a) + _wrap(b - _arg(c, mid))), False, []
    n = int(math.ceil(c.degree))
    left, right = _initial_cells(lo, hi, n)
    good_l, good_r, axis, arg_l, arg_r = [], [], [], [], []
    spent = 0.0
    for _ in range(MAX_ROUNDS):
        spent = _work_check(spent, left.size, n, what)
        xm, r = 0.5 * (left + right), 0.5 * (right - left)
        v0, r0, _, _, _, _, _, _ = _enc(c, xm, r)  # the phase of P / (1 + tau)^a_ref is P's
        ok = r0 <= 0.5 * np.abs(v0)  # arg varies by < 60 deg over the cell
        if ok.any():
            idx = np.nonzero(ok)[0]
            z_l, _, _ = _val(c, xm[idx], np.expm1(-r[idx]))
            z_r, _, _ = _val(c, xm[idx], np.expm1(r[idx]))
            arg_l.append(np.angle(z_l))
            arg_r.append(np.angle(z_r))
        good_l.append(left[ok])
        good_r.append(right[ok])
        todo = ~ok
        tiny = todo & (r < MIN_HALF_WIDTH)
        if tiny.any():
            axis.extend(np.exp(xm[tiny]).tolist())
            todo &= ~tiny
        if not todo.any():
            break
        left, right = _split(left, right, todo)
    else:
        raise AnalysisError(f"{what}: the certified phase tracking did not finish in {MAX_ROUNDS} rounds")
    gl, gr = np.concatenate(good_l), np.concatenate(good_r)
    order = np.argsort(gl)
    gl, gr = gl[order], gr[order]
    a_l, a_r = np.concatenate(arg_l)[order], np.concatenate(arg_r)[order]
    total = float(np.sum(_wrap(a_r - a_l)))
    # joins: consecutive good cells share an end, except across an axis zero (a tiny gap): indent
    gaps = gl[1:] - gr[:-1]
    total += float(np.sum(_wrap(a_l[1:] - a_r[:-1])[gaps > 0])) if gaps.size else 0.0
    first = start_dir if start_dir is not None else _arg(c, x_from)
    if x_from < lo:
        total += float(_wrap(a_l[0] - first))
    last = end_dir if end_dir is not None else _arg(c, x_to)
    if x_to > hi:
        total += float(_wrap(last - a_r[-1]))
    return total, bool(axis), axis


def _dir(order: float, coef: float) -> float:
    return math.atan2(0.0, coef) + float(order) * math.pi / 2


def _arg(c, x):
    """``arg P(j e^x)`` from the local series (extended precision where double is not enough)."""
    xs = np.atleast_1d(np.asarray(x, dtype=float))
    v, e, _ = _val(_sp(c), xs)
    if not np.all(e < 0.5 * np.abs(v)):
        raise AnalysisError(f"arg P(jw) is not resolved at w = {math.exp(float(xs[0])):.6g} rad/s in extended precision")
    out = np.angle(v)
    return out if np.ndim(x) else float(out[0])


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def cell_phase_crossovers(n0: QuasiPolynomial, d0: QuasiPolynomial, log_w_max: float) -> tuple[np.ndarray, np.ndarray]:
    """``(w, far_x)``: w > 0 where ``N0/D0`` is real and negative, certified; as above."""
    nc, dc = cell_coefs(n0), cell_coefs(d0)
    x = phase_crossings_log(nc, dc, negative_only=True)
    if x.size:
        vn, _, _ = _val(nc, x)
        vd, _, _ = _val(dc, x)
        re = (vn * np.conj(vd)).real
        x = x[re < 0]
    ok = np.abs(x) < log_w_max
    return np.exp(x[ok]), x[~ok]


def cell_axis_roots(q: QuasiPolynomial) -> np.ndarray:
    """``w > 0`` where the integer-order Q vanishes on the axis within rounding (certified elsewhere)."""
    _, _, w = arg_change_log(cell_coefs(q), what="axis roots")
    out: list[float] = []
    for v in sorted(w):
        if not out or v > out[-1] * (1 + 1e-9):
            out.append(v)
    return np.array(out)
