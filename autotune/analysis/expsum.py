"""Every positive real root of a generalized polynomial ``f(w) = sum_k c_k w**p_k``.

Real exponents allowed. The work is done in ``x = log w``, where
``h(x) = sum c_k e^(p_k x)`` never overflows (each evaluation is scaled by its largest
term), so roots at 1e-300 or 1e3000 rad/s are found as well (``positive_log_roots``).

1. Descartes' rule of signs (valid for real exponents) bounds the number of roots.
2. A term-dominance bound encloses every root in ``[x_lo, x_hi]``.
3. Cells of that interval are *proved* root-free or single-root with Taylor bounds on
   ``e^(-p* x) h`` (same roots), ``p*`` the exponent of the cell's largest term, split
   until each is one or the other; their roots are refined with Brent's method.
   Re-centring at the dominant term is what keeps near-coincident exponents cheap:
   ``c1 w^1 + c2 w^0.9999999`` is ``w (c1 + c2 e^(-1e-7 x))``, a factor that varies on
   the scale ``1/1e-7`` in x, so cells that far apart are certified whole (exactly: no
   exponent is merged or rounded).
4. Should a cell resist (a double root, a tight cluster), the exact derivative
   recursion takes over: ``d/dx [e^(-p0 x) h]`` has one term fewer, and between two of
   its roots ``e^(-p0 x) h`` is monotone.

Bounded work: the number of terms, the cells per round (memory), the cells over all
rounds and the recursion's function evaluations are capped, each checked *before* the
work; past the caps the answer is an :class:`~autotune.errors.AnalysisError`, never a
hang. Where the terms cancel to rounding level over a whole band (an ill-conditioned,
multiplied-out high-degree polynomial), the roots there are not determined by the
coefficients in double precision: that is an AnalysisError too, not a guess.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from autotune.analysis.brent import brent_root
from autotune.errors import AnalysisError

#: log of the largest and smallest w that positive_roots returns as a float
LOG_W_MAX = math.log(1e300)

#: Work limits, each checked before the work it bounds.
MAX_TERMS = 5000  # terms of one generalized polynomial, after merging equal powers
MAX_ROUND_ELEMENTS = 2_000_000  # terms x cells evaluated in one grid round (about 16 MB per array)
MAX_GRID_ELEMENTS = 20_000_000  # terms x cells over all grid rounds (about 1 s)
MAX_ROUNDS = 60  # halvings of the initial cells
MAX_RECURSION_EVALS = 6_000_000  # term evaluations in the derivative recursion (about 3 s)

#: |h| below this many units of rounding (times the term magnitudes) is indistinguishable from 0.
_NOISE_ULPS = 8.0
#: A band of x at least this wide where h is rounding noise: its roots are undetermined (error).
NOISE_SPAN = 1e-3


def merge(coefs, powers) -> tuple[list[float], list[float]]:
    """Merge equal powers (to 12 digits), drop zero coefficients, sort by ascending power."""
    acc: dict[float, float] = {}
    for c, p in zip(coefs, powers):
        p = round(float(p), 12) + 0.0
        acc[p] = acc.get(p, 0.0) + float(c)
    items = sorted((p, c) for p, c in acc.items() if c != 0.0)
    return [c for _, c in items], [p for p, _ in items]


def sign_changes(coefs: list[float]) -> int:
    """Descartes' bound on the number of positive roots (coefficients in power order)."""
    signs = [c > 0 for c in coefs if c != 0]
    return sum(1 for a, b in zip(signs, signs[1:]) if a != b)


def _scaled(coefs, log_abs, q, x: float) -> float:
    """``h(x) e^(-M)`` with M the largest log-term: same sign and roots, never overflows.

    Exponent differences are formed before multiplying by x, so at ``|x| ~ 1e12`` the
    ratio of two terms with powers 1e-12 apart is still accurate.
    """
    exps = [la + qk * x for la, qk in zip(log_abs, q)]
    k = max(range(len(exps)), key=exps.__getitem__)
    lk, qk_ = log_abs[k], q[k]
    exp = math.exp
    return sum([exp((la - lk) + (qj - qk_) * x) if c > 0 else -exp((la - lk) + (qj - qk_) * x)
                for c, la, qj in zip(coefs, log_abs, q)])


def log_root_bounds(coefs: list[float], powers: list[float]) -> tuple[float, float]:
    """``(x_lo, x_hi)`` with ``log w`` of every positive root strictly inside.

    At a root no term can exceed the sum of the others, so the top term cannot exceed
    ``(n - 1)`` times each lower one, and likewise the bottom term.
    """
    n = len(coefs)
    lc = [math.log(abs(c)) for c in coefs]
    ln1 = math.log(n - 1)
    hi = max((ln1 + lc[k] - lc[-1]) / (powers[-1] - powers[k]) for k in range(n - 1))
    lo = min((lc[0] - ln1 - lc[k]) / (powers[k] - powers[0]) for k in range(1, n))
    return lo, hi


def _checked(coefs, powers) -> tuple[list[float], list[float]]:
    c, p = merge(coefs, powers)
    if not all(math.isfinite(v) for v in c + p):
        raise AnalysisError("root isolation: a coefficient or power of the generalized polynomial is not finite")
    if len(c) > MAX_TERMS:
        raise AnalysisError(f"root isolation: the generalized polynomial has {len(c)} distinct powers; "
                            f"the limit is {MAX_TERMS}")
    return c, p


def positive_log_roots(coefs, powers) -> np.ndarray:
    """``log w`` of every root ``w > 0`` of ``sum c_k w**p_k``, sorted, to machine precision.

    Raises :class:`~autotune.errors.AnalysisError` when the roots cannot be isolated within
    the work limits or are not determined in double precision (terms cancelling to rounding).
    """
    c, p = _checked(coefs, powers)
    if len(c) < 2 or sign_changes(c) == 0:
        return np.empty(0)
    limits = (MAX_ROUND_ELEMENTS, MAX_GRID_ELEMENTS, MAX_ROUNDS, MAX_RECURSION_EVALS)
    return np.array(_merged_log_roots(tuple(c), tuple(p), limits))


@functools.lru_cache(maxsize=512)
def _merged_log_roots(c: tuple, p: tuple, limits: tuple) -> tuple[float, ...]:
    """:func:`positive_log_roots` of merged terms, memoised by content and work limits (stability and margins
    ask for the same parts: ``axis_roots(Q)`` and ``arg_increment(Q)`` both isolate the roots of ``Im Q(jw)``)."""
    c, p = list(c), list(p)
    if len(c) == 2:
        return tuple(_log_roots(c, p))
    if sign_changes(c) == 1:
        one = _single_root(c, p)
        if one is not None:
            return (one,)
    fast = _certified_grid_roots(c, p)
    return tuple(fast if fast is not None else _log_roots(c, p))


def positive_roots(coefs, powers) -> np.ndarray:
    """All roots ``w > 0`` of ``sum c_k w**p_k`` with ``1e-300 < w < 1e300``, sorted.

    Roots outside that range exist only in :func:`positive_log_roots`.

    >>> positive_roots([1.0, -3.0, 2.0], [0.0, 1.0, 2.0])
    array([0.5, 1. ])
    """
    x = positive_log_roots(coefs, powers)
    return np.exp(x[np.abs(x) < LOG_W_MAX])


def _brent(f, a: float, b: float, xtol: float) -> float:
    try:  # scipy's brentq iteration without its per-call overhead (the same points and root, to the bit)
        return brent_root(f, a, b, xtol=xtol, rtol=8.9e-16, maxiter=200)
    except (RuntimeError, ValueError) as exc:  # no convergence in 200 steps, or a NaN from garbage input
        raise AnalysisError(f"root isolation: Brent's method failed on [{a:.6g}, {b:.6g}] in log w ({exc})") from None


#: the fast path of one sign change needs the powers either side of it at least this far apart
SINGLE_ROOT_GAP = 1e-6


def _single_root(c: list[float], p: list[float]) -> float | None:
    """The one root when the coefficients (ascending powers) change sign once, else None.

    Descartes' rule: exactly one positive root, and a simple one. It is also well conditioned: with
    ``p_m`` between the last power before the sign change and the first after it, ``e^(-p_m x) h(x)`` is
    the decreasing sum of the terms before minus the increasing sum of those after (or the reverse), so
    its slope is at least ``min |p_k - p_m|`` times the sum of the term magnitudes. Brent's method on the
    whole enclosure of :func:`log_root_bounds` (the signs at its ends are those of the end terms) refines
    it as the grid's cells would. None (the grid decides) when the powers either side of the change are
    closer than :data:`SINGLE_ROOT_GAP` (the root then moves by ``eps / gap`` under rounding).
    """
    k = next(i for i in range(1, len(c)) if (c[i] > 0) != (c[0] > 0))
    if p[k] - p[k - 1] < SINGLE_ROOT_GAP:
        return None
    x_lo, x_hi = log_root_bounds(c, p)
    q = [pk - p[0] for pk in p]
    las = [math.log(abs(ck)) for ck in c]
    return _brent(_scaled_at(c, las, q), x_lo - 0.5, x_hi + 0.5, 1e-15)


def _scaled_at(coefs, log_abs, q):
    """``x -> _scaled(coefs, log_abs, q, x)``, the same operations in the same order (the same bits), with
    the term data bound once (Brent's method calls it ~10 times per root)."""
    terms = [(la, qk, c > 0) for c, la, qk in zip(coefs, log_abs, q)]
    exp = math.exp

    def at(x: float) -> float:
        top, lk, qk_ = -math.inf, log_abs[0], q[0]
        for la, qk, _ in terms:  # the first largest log-term, as max() picks it
            v = la + qk * x
            if v > top:
                top, lk, qk_ = v, la, qk
        total = 0
        for la, qj, pos in terms:
            t = exp((la - lk) + (qj - qk_) * x)
            total = total + t if pos else total + -t
        return total

    return at


def _certified_grid_roots(c: list[float], p: list[float], per_decade: int = 8, rounds: int = MAX_ROUNDS):
    """Roots on cells of x, each cell *proved* to hold no root or exactly one.

    On a cell with half-width r and midpoint m, let ``g(x) = e^(-q* x) h(x)`` with ``q*``
    the exponent of the largest term at m: same roots, and ``d_k = q_k - q*`` of either
    sign, so each term's magnitude on the cell is largest at one end (``|term(m)| e^(|d_k| r)``),
    which bounds every derivative. Taylor with remainder, with a rounding allowance:
    - no root if ``|g(m)| - r |g'(m)| - r^2/2 max|g''| > noise``;
    - at most one root (g monotone) if ``|g'(m)| - r |g''(m)| - r^2/2 max|g'''| > noise'``,
      and then exactly one when the end values differ in sign.
    Other cells are split. ``None`` (the caller falls back to the recursion) when some
    cells still fail after ``rounds`` halvings or a round would exceed the cell limits;
    an AnalysisError when the failing cells are rounding noise over a band of x wider
    than :data:`NOISE_SPAN` (the roots there are not determined by the coefficients).
    """
    x_lo, x_hi = log_root_bounds(c, p)
    q = np.array(p) - p[0]
    ca = np.array(c)
    log_abs = np.log(np.abs(ca))
    sgn = np.sign(ca)
    n_terms = len(c)
    eps = np.finfo(float).eps
    n_cells = int(min(max(per_decade * (x_hi - x_lo) / math.log(10), 8), 4000, max(MAX_ROUND_ELEMENTS // n_terms, 1)))
    x = np.linspace(x_lo - 0.5, x_hi + 0.5, n_cells + 1)
    left, right = x[:-1], x[1:]
    brackets = []
    examined = 0
    stuck: list[tuple[np.ndarray, np.ndarray]] = []  # cells left unsplit: rounding noise, or too narrow to split
    resolved = False
    for _ in range(rounds):
        k = left.size
        if k == 0:
            resolved = True
            break
        if k * n_terms > MAX_ROUND_ELEMENTS or examined + k * n_terms > MAX_GRID_ELEMENTS:  # before allocating
            break
        examined += k * n_terms
        mid = 0.5 * (left + right)
        r = 0.5 * (right - left)
        e_mid = log_abs[:, None] + q[:, None] * mid[None, :]
        star = np.argmax(e_mid, axis=0)
        d = q[:, None] - q[star][None, :]
        # log|term| at m relative to the largest term (differences first: accurate at |x| ~ 1e12)
        g_mid = (log_abs[:, None] - log_abs[star][None, :]) + d * mid[None, :]
        del e_mid
        g_end = g_mid + np.abs(d) * r[None, :]  # the largest value of each log|term| on the cell
        s_cell = g_end.max(axis=0)
        tm = sgn[:, None] * np.exp(g_mid - s_cell[None, :])
        tr_abs = np.exp(g_end - s_cell[None, :])
        del g_mid, g_end
        h0, h1, h2 = tm.sum(axis=0), (d * tm).sum(axis=0), (d * d * tm).sum(axis=0)
        abs_d = np.abs(d)
        m2, m3 = (d * d * tr_abs).sum(axis=0), (abs_d * d * d * tr_abs).sum(axis=0)
        noise0 = _NOISE_ULPS * n_terms * eps * np.abs(tm).sum(axis=0)
        noise1 = _NOISE_ULPS * n_terms * eps * (abs_d * np.abs(tm)).sum(axis=0)
        del d, tm, tr_abs, abs_d
        free = np.abs(h0) - r * np.abs(h1) - 0.5 * r * r * m2 > noise0
        mono = np.abs(h1) - r * np.abs(h2) - 0.5 * r * r * m3 > noise1
        keep = mono & ~free
        brackets.extend(zip(left[keep], right[keep]))
        todo = ~(free | mono)
        # splitting cannot help a narrow cell where h is rounding noise, nor one at the float resolution
        halt = todo & (((np.abs(h0) <= noise0) & (r < NOISE_SPAN)) | (r <= 64 * eps * (1.0 + np.abs(mid))))
        if halt.any():
            stuck.append((left[halt], right[halt]))
        todo &= ~halt
        m = mid[todo]
        left, right = np.concatenate([left[todo], m]), np.concatenate([m, right[todo]])
    resolved = resolved or left.size == 0  # the last round may have settled every cell
    if stuck:
        _raise_if_noise_band(np.concatenate([a for a, _ in stuck]), np.concatenate([b for _, b in stuck]))
    if not resolved or stuck:
        return None
    if not brackets:
        return []
    ends = np.array(brackets)
    fa, fb = _scaled_many(log_abs, sgn, q, ends[:, 0]), _scaled_many(log_abs, sgn, q, ends[:, 1])
    qs, las = list(q), list(log_abs)
    out = list(ends[fa == 0.0, 0]) + list(ends[(fb == 0.0) & (fa != 0.0), 1])
    for a, b in ends[(fa != 0.0) & (fb != 0.0) & (np.signbit(fa) != np.signbit(fb))]:
        out.append(_brent(_scaled_at(c, las, qs), float(a), float(b), 1e-15))
    return sorted(set(float(v) for v in out))


def _scaled_many(log_abs: np.ndarray, sgn: np.ndarray, q: np.ndarray, x: np.ndarray) -> np.ndarray:
    """:func:`_scaled` at many points (only the signs and zeros are used), in chunks of bounded size."""
    out = np.empty(x.size)
    step = max(MAX_ROUND_ELEMENTS // q.size, 1)
    for i in range(0, x.size, step):
        xi = x[i:i + step]
        star = np.argmax(log_abs[:, None] + q[:, None] * xi[None, :], axis=0)
        e = (log_abs[:, None] - log_abs[star][None, :]) + (q[:, None] - q[star][None, :]) * xi[None, :]
        out[i:i + step] = (sgn[:, None] * np.exp(e)).sum(axis=0)
    return out


def _raise_if_noise_band(left: np.ndarray, right: np.ndarray) -> None:
    """AnalysisError if the cells where h is rounding noise form a band at least NOISE_SPAN wide.

    Cells less than NOISE_SPAN apart belong to one band. A double root leaves a band of
    about ``sqrt(eps)`` (left to the recursion); a multiplied-out ``(w - 1)^30`` one of ~1.5.
    """
    order = np.argsort(left)
    lo, hi = left[order], right[order]
    start, reach = lo[0], hi[0]
    for a, b in zip(lo[1:], hi[1:]):
        if a - reach >= NOISE_SPAN:  # a gap: the band so far is complete
            if reach - start >= NOISE_SPAN:
                break
            start = a
        reach = max(reach, b)
    if reach - start >= NOISE_SPAN:
        raise AnalysisError(
            f"root isolation: the terms cancel to rounding level for w in [{math.exp(start):.6g}, "
            f"{math.exp(reach):.6g}] rad/s, so the roots there are not determined in double precision "
            "(ill-conditioned coefficients, e.g. a high-degree polynomial multiplied out)")


def _log_roots(c: list[float], p: list[float], xtol: float = 1e-15) -> list[float]:
    """Roots (in x) by the derivative recursion, iteratively (depth = number of terms).

    Level ``i + 1`` is ``d/dx [e^(-p0 x) h_i]`` (one term fewer); the roots of level i+1
    split the bounding interval of level i into pieces where ``h_i`` is monotone. Critical
    points (inner levels) need only a loose tolerance: an error dx there changes the
    extremum's value by O(dx^2). Work: at most MAX_RECURSION_EVALS term evaluations,
    checked before each root search (AnalysisError past it).
    """
    levels = [(list(c), list(p))]
    while True:  # bounded: each level has one term fewer
        ci, pi = levels[-1]
        if len(ci) <= 2 or sign_changes(ci) == 0:
            break
        qi = [pk - pi[0] for pk in pi]
        levels.append(merge([ck * qk for ck, qk in zip(ci[1:], qi[1:])], qi[1:]))
    budget = MAX_RECURSION_EVALS
    roots: list[float] = []
    for depth in range(len(levels) - 1, -1, -1):
        ci, pi = levels[depth]
        tol = xtol if depth == 0 else 1e-10
        if len(ci) < 2 or sign_changes(ci) == 0:
            roots = []
            continue
        q = [pk - pi[0] for pk in pi]
        if len(ci) == 2:
            r = -ci[0] / ci[1]
            roots = [math.log(r) / q[1]] if r > 0 else []
            continue
        lo, hi = log_root_bounds(ci, pi)
        xs = [lo - 1.0] + [x for x in roots if lo < x < hi] + [hi + 1.0]
        log_abs = [math.log(abs(ck)) for ck in ci]
        n = len(ci)
        budget -= n * len(xs)
        if budget < 0:
            raise _over_budget(len(c))
        vals = [_scaled(ci, log_abs, q, x) for x in xs]
        found: list[float] = []
        for (xa, fa), (xb, fb) in zip(zip(xs, vals), zip(xs[1:], vals[1:])):
            if fa == 0.0:
                found.append(xa)
            elif fa * fb < 0:
                if budget < 202 * n:  # Brent's method: at most 200 iterations (+ the two ends)
                    raise _over_budget(len(c))
                calls = [0]

                def f(x, ci=ci, log_abs=log_abs, q=q, calls=calls):
                    calls[0] += 1
                    return _scaled(ci, log_abs, q, x)

                found.append(_brent(f, xa, xb, tol))
                budget -= calls[0] * n
        if vals[-1] == 0.0:
            found.append(xs[-1])
        roots = sorted(set(found))
    return roots


def _over_budget(n_terms: int) -> AnalysisError:
    return AnalysisError(f"root isolation: the derivative recursion on {n_terms} terms needs more than "
                         f"{MAX_RECURSION_EVALS} term evaluations, the limit")
