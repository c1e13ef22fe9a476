"""Closed-loop stability of ``1 + L(s) = 0`` for any real orders, with dead time.

Main method: the argument principle on the characteristic quasi-polynomial
``Q = D + N`` of ``L = N/D`` along the imaginary axis, indented around the branch
point at 0, closed by a large arc in the right half plane. On the principal sheet

    Z_rhp = (-2 * Delta_{0+ -> inf} arg Q(jw) + (a_hi - a_lo) pi) / (2 pi)

where ``a_lo`` and ``a_hi`` are the lowest and highest orders of Q. Delay-free Q:
``Q(jw) = A(w) + j B(w)`` with generalized polynomials A and B whose every
positive root is found exactly; between consecutive roots Q stays in one quadrant,
so the phase is tracked exactly by sampling once per interval. With dead time the
phase is tracked exactly between the gain crossovers of ``L = N0/D0 e^{-s tau}``: where
``|L| < 1`` through ``D (1 + L)``, where ``|L| > 1`` through ``N0 e^{-s tau} (1 + 1/L)``, each
factor ``1 + .`` staying in ``Re > 0`` (:func:`_delayed_arg_increment`): no grid, whatever
the gain or the delay (a loop with several delays falls back to an adaptive grid).

Internal stability: a loop ``L = C G`` whose product cancelled a factor ``s^k`` between C and G
(``FractionalTF.hidden_origin_order``, e.g. the integrator of a PI against a plant zero at s = 0)
keeps that mode in ``C/(1 + L)`` or ``G/(1 + L)``: the verdict is "not internally stable" whatever
the count of the reduced ``1 + L``. Other common factors of N and D stay in ``Q = D + N`` (FractionalTF cancels
only ``s^k``) and are counted; one on the axis makes the loop marginal whatever the gain.

Cross-check: Matignon's theorem on the polynomial in ``w = s**(1/m)`` for commensurate
orders (:mod:`autotune.analysis.matignon`, re-exported here).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from autotune.analysis import axis_zeros as az
from autotune.analysis.axis_zeros import AXIS_TOL, axis_roots
from autotune.analysis.expsum import positive_log_roots
from autotune.analysis.frequency import decades, needs_cells
from autotune.analysis.local_taylor import arg_change_log, cell_coefs
from autotune.analysis.structured import value_at
from autotune.analysis.matignon import MatignonResult, commensurate_m, matignon  # noqa: F401 (re-exported)
from autotune.analysis.notes import format_w, hidden_mode_note
from autotune.analysis.threads import blas_single_threaded
from autotune.errors import AnalysisError, ModelError
from autotune.models.fractional_tf import FractionalTF
from autotune.models.quasipolynomial import QuasiPolynomial



@dataclass(frozen=True)
class StabilityVerdict:
    """Closed-loop verdict. ``rhp_poles``: poles with Re s > 0 on the principal sheet."""

    stable: bool
    rhp_poles: int
    axis_poles: bool
    method: str
    notes: tuple[str, ...] = field(default=())
    #: order k of a factor s^k that C and G cancel at s = 0 (0: none); k > 0 is never internally stable
    hidden_origin_order: float = 0.0

    @property
    def summary(self) -> str:
        """What was found, in words that agree with ``stable`` (never "UNSTABLE" with no pole named).

        ``stable: 0 closed-loop pole(s) in Re s > 0``; ``UNSTABLE: k closed-loop pole(s) in Re s > 0``
        (plus what else was found); ``MARGINAL: closed-loop pole(s) on the imaginary axis, 0 in
        Re s > 0``; ``NOT STABLE: a closed-loop pole at infinity, 0 in Re s > 0``; with a mode cancelled
        between C and G, ``NOT INTERNALLY STABLE: C and G cancel s^k at s = 0 ...`` first.
        """
        if self.stable:
            return "stable: 0 closed-loop pole(s) in Re s > 0"
        if self.hidden_origin_order > 0:
            rest = StabilityVerdict(self.rhp_poles == 0 and not self.axis_poles
                                    and not any("pole at infinity" in n for n in self.notes),
                                    self.rhp_poles, self.axis_poles, self.method, self.notes).summary
            return (f"NOT INTERNALLY STABLE: C and G cancel s^{self.hidden_origin_order:g} at s = 0 (a hidden "
                    f"closed-loop pole at the origin); the reduced 1 + L: {rest}")
        extra = []
        if self.axis_poles:
            extra.append("closed-loop pole(s) on the imaginary axis")
        if any("pole at infinity" in n for n in self.notes):
            extra.append("a closed-loop pole at infinity")
        if self.rhp_poles > 0:
            return f"UNSTABLE: {self.rhp_poles} closed-loop pole(s) in Re s > 0" + "".join(f"; {e}" for e in extra)
        head = "MARGINAL" if self.axis_poles else "NOT STABLE"
        return f"{head}: {'; '.join(extra) or 'see the notes'}, 0 in Re s > 0"

    def as_dict(self) -> dict:
        return {"stable": self.stable, "rhp_poles": self.rhp_poles, "axis_poles": self.axis_poles,
                "method": self.method, "notes": list(self.notes), "summary": self.summary,
                "hidden_origin_order": self.hidden_origin_order}


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _low_term(q: QuasiPolynomial) -> tuple[float, float]:
    """(order, coefficient) of Q near s = 0 (delays -> 1)."""
    a = q.lowest_order
    c = sum(t.coef for t in q.terms if t.order == a)
    if c == 0.0:
        raise AnalysisError("the lowest-order terms of the characteristic function cancel at s = 0 with dead time")
    return a, c


def _high_term(q: QuasiPolynomial) -> tuple[float, float]:
    a = q.degree
    top = [t for t in q.terms if t.order == a]
    if any(t.delay_s > 0 for t in top):
        raise AnalysisError(
            "characteristic function is of neutral type (a delayed term has the highest order: "
            "a biproper loop with dead time); its stability is not decided by this test"
        )
    return a, sum(t.coef for t in top)


def _direction(order: float, coef: float) -> float:
    return math.atan2(0.0, coef) + order * math.pi / 2


def _angles_at_log(q: QuasiPolynomial, x: np.ndarray) -> np.ndarray:
    """``arg Q(j e^x)`` for a delay-free Q, scaled term by term so no w overflows."""
    x = np.asarray(x, dtype=float)
    if x.size * len(q.terms) <= az.SMALL_EVALUATION:
        terms = az.log_terms(q)
        return np.array([math.atan2(v.imag, v.real) for v, _ in (az.scaled_sum(terms, float(xi)) for xi in x)])
    c = np.array([t.coef for t in q.terms])
    a = np.array([t.order for t in q.terms])
    e = np.log(np.abs(c))[:, None] + a[:, None] * x[None, :]
    v = (np.sign(c)[:, None] * np.exp(e - e.max(axis=0)) * np.exp(1j * a * np.pi / 2)[:, None]).sum(axis=0)
    return np.angle(v)


def arg_increment(q: QuasiPolynomial, w_from: float = 0.0, w_to: float = math.inf) -> tuple[float, bool]:
    """Exact continuous change of ``arg Q(jw)`` from ``w_from`` to ``w_to`` (0 and inf are limits).

    Returns ``(delta_rad, root_on_axis)`` for a delay-free Q. Works in ``x = log w``, so
    axis crossings at astronomically high or low frequencies count too.
    """
    if needs_cells(q, what="stability"):  # high degree: certified local Taylor cells (autotune.analysis.local_taylor)
        x_from = math.log(w_from) if w_from > 0 else -math.inf
        x_to = math.log(w_to) if math.isfinite(w_to) else math.inf
        delta, on_axis, _ = arg_change_log(cell_coefs(q), x_from, x_to)
        return delta, on_axis
    (ac, ap), (bc, bp) = q.jw_parts()
    xa, xb = positive_log_roots(ac, ap), positive_log_roots(bc, bp)
    on_axis = False
    scale_c = np.log(np.abs([t.coef for t in q.terms]))
    orders = np.array([t.order for t in q.terms])
    if (xa.size + xb.size) * len(q.terms) <= az.SMALL_EVALUATION:  # plain Python: at each root of one part,
        terms = az.log_terms(q)                                     # the other part against the term magnitudes
        for xr, pick in ((xa, lambda z: z.imag), (xb, lambda z: z.real)):
            for xi in xr:
                v, total = az.scaled_sum(terms, float(xi))
                on_axis |= abs(pick(v)) <= AXIS_TOL * total
        xa_xb = ()
    else:
        xa_xb = ((xa, (bc, bp)), (xb, (ac, ap)))
    for xr, (oc, op) in xa_xb:
        if xr.size:  # |other part| relative to the sum of term magnitudes, scaled
            e_all = scale_c[:, None] + orders[:, None] * xr[None, :]
            m = e_all.max(axis=0)
            total = np.exp(e_all - m).sum(axis=0)
            oc_a = np.array(oc)
            nz = oc_a != 0
            if nz.any():
                e_o = np.log(np.abs(oc_a[nz]))[:, None] + np.array(op)[nz][:, None] * xr[None, :]
                val = np.abs((np.sign(oc_a[nz])[:, None] * np.exp(e_o - m)).sum(axis=0))
            else:
                val = np.zeros(xr.size)
            on_axis |= bool(np.any(val <= AXIS_TOL * total))
    x_from = math.log(w_from) if w_from > 0 else -math.inf
    x_to = math.log(w_to) if math.isfinite(w_to) else math.inf
    pts = np.unique(np.concatenate([xa, xb]))
    pts = pts[(pts > x_from) & (pts < x_to)]
    lo = x_from if w_from > 0 else (pts[0] - 1.5 if pts.size else (x_to - 1.5 if math.isfinite(x_to) else 0.0))
    hi = x_to if math.isfinite(x_to) else (pts[-1] + 1.5 if pts.size else lo + 1.5)
    knots = np.concatenate([[lo], pts, [hi]])
    samples = np.empty(2 * knots.size - 1)
    samples[0::2], samples[1::2] = knots, 0.5 * (knots[:-1] + knots[1:])
    ang = _angles_at_log(q, samples)
    start = _direction(*_low_term(q)) if w_from == 0 else ang[0]
    end = _direction(*_high_term(q)) if not math.isfinite(w_to) else ang[-1]
    chain = np.concatenate([[start], ang, [end]])
    return float(np.sum(_wrap(np.diff(chain)))), on_axis


def indented_arg_increment(q: QuasiPolynomial, w_axis) -> float:
    """``Delta arg Q(jw)`` over ``0+ -> inf`` for a delay-free Q with zeros ``j w_axis`` on the axis.

    The contour passes each such zero on a small semicircle into Re s > 0 (radius 1e-4 w,
    64 steps, far more than the turn of ``m pi`` a zero of multiplicity m gives), so the
    count that follows is of the zeros strictly inside Re s > 0.
    """
    total, w_prev = 0.0, 0.0
    theta = np.linspace(-np.pi / 2, np.pi / 2, 65)
    for w in sorted(float(v) for v in w_axis):
        r = 1e-4 * w
        if w - r <= w_prev:
            raise AnalysisError(f"zeros of the characteristic function on the axis at w = {w_prev:.6g} and "
                                f"{w:.6g} rad/s are too close to indent around")
        total += arg_increment(q, w_prev, w - r)[0]
        total += float(np.sum(_wrap(np.diff(np.angle(_scaled_value(q, 1j * w + r * np.exp(1j * theta)))))))
        w_prev = w + r
    return total + arg_increment(q, w_prev, math.inf)[0]


def _scaled_value(q: QuasiPolynomial, s: np.ndarray) -> np.ndarray:
    """``Q(s)`` (delay-free) divided by its largest term magnitude: its phase without overflow (|s| ~ 1e88)."""
    ls = np.log(np.asarray(s, dtype=complex))
    e = np.array([math.log(abs(t.coef)) + t.order * ls for t in q.terms])
    signs = np.array([math.copysign(1.0, t.coef) for t in q.terms])
    return (signs[:, None] * np.exp(e - e.real.max(axis=0))).sum(axis=0)


def _log_value(q: QuasiPolynomial, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(log|Q(j e^x)|, Q/|Q|)`` for a delay-free Q, scaled so no w overflows.

    High degree (:func:`needs_cells`): from certified local Taylor cells (the multiplied-out
    sum loses its digits near root clusters).
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    c = cell_coefs(q) if needs_cells(q, what="stability") else None
    if c is not None:
        val, _, m = value_at(c, x)
    else:
        coef = np.array([t.coef for t in q.terms])
        orders = np.array([t.order for t in q.terms])
        e = np.log(np.abs(coef))[:, None] + orders[:, None] * x[None, :]
        m = e.max(axis=0)
        val = (np.sign(coef)[:, None] * np.exp(e - m) * np.exp(1j * orders * np.pi / 2)[:, None]).sum(axis=0)
    with np.errstate(divide="ignore"):
        return m + np.log(np.abs(val)), val / np.where(val == 0, 1.0, np.abs(val))


def delayed_intervals(n0: QuasiPolynomial, d0: QuasiPolynomial) -> tuple[np.ndarray, np.ndarray]:
    """``(w_edges, high)``: the gain crossovers of ``N0/D0`` cut ``(0, inf)`` into intervals on which
    ``|N0/D0| - 1`` keeps one sign; ``high[i]`` says ``|L| > 1`` on ``(w_edges[i], w_edges[i+1])``.

    The crossovers are the exact roots of ``|N0(jw)|^2 = |D0(jw)|^2`` (delay-free); each interval is
    classified at one interior point (log-midpoint; half / twice the end one at 0 / inf).
    """
    from autotune.analysis.margins import gain_crossovers  # margins imports this module

    wg = np.asarray(gain_crossovers(n0, d0), dtype=float)
    edges = np.concatenate([[0.0], wg, [math.inf]])
    if wg.size == 0:
        xs = np.array([0.0])
    else:
        lg = np.log(wg)
        xs = np.concatenate([[lg[0] - math.log(2.0)], 0.5 * (lg[:-1] + lg[1:]), [lg[-1] + math.log(2.0)]])
    ln, _ = _log_value(n0, xs)
    ld, _ = _log_value(d0, xs)
    return edges, ln > ld


def _delayed_arg_increment(n: QuasiPolynomial, d: QuasiPolynomial) -> tuple[float, bool]:
    """``Delta arg Q(jw)`` over ``(0, inf)`` for ``Q = D + N`` with dead time in N.

    ``N = N0 e^{-s tau}`` (one delay): exact, no frequency grid. Between consecutive gain
    crossovers of ``L = N/D`` (:func:`delayed_intervals`) either ``|L| < 1``, where
    ``Q = D (1 + L)`` and ``Re(1 + L) > 0``, so ``Delta arg Q = Delta arg D + Delta Arg(1 + L)``;
    or ``|L| > 1``, where ``Q = N0 e^{-j w tau} (1 + 1/L)`` with ``Re(1 + 1/L) > 0``, so
    ``Delta arg Q = Delta arg N0 - tau Delta w + Delta Arg(1 + 1/L)``. The increments of the
    delay-free N0 and D0 are exact (:func:`arg_increment`), the principal arguments need the
    ends only: the work is two exact increments per gain crossover, whatever ``K tau``.
    A closed-loop pole on the axis is ``L = -1``, so ``|L| = 1``: at a gain crossover.
    Several delays in N: :func:`_delayed_arg_increment_grid`.
    """
    q = d + n
    _low_term(q)
    _high_term(q)
    if len(n.delays()) != 1:
        return _delayed_arg_increment_grid(n, d)
    n0, tau = n.without_delay(), n.delays()[0]
    edges, high = delayed_intervals(n0, d)

    def l_at(w: float) -> complex:  # L(jw) (|L| <= ~1 near a crossover, so no overflow)
        x = np.array([math.log(w)])
        (ln, un), (ld, ud) = _log_value(n0, x), _log_value(d, x)
        return complex(math.exp(min(ln[0] - ld[0], 700.0)) * un[0] / ud[0] * np.exp(-1j * w * tau))

    on_axis = False
    l_edge = {}
    for w in edges[1:-1]:
        l_edge[w] = l_at(float(w))
        on_axis |= abs(1.0 + l_edge[w]) <= AXIS_TOL * 2.0
    total = 0.0
    for a, b, hi in zip(edges[:-1], edges[1:], high):
        if hi:  # |L| > 1: arg N0 - w tau + Arg(1 + 1/L)
            total += arg_increment(n0, a, b)[0]
            if not math.isfinite(b):
                raise AnalysisError("|L| > 1 at high frequency with dead time: the loop is not strictly proper")
            total -= tau * (b - a)
            end_b = 1.0 + 1.0 / l_edge[b]
            end_a = 1.0 + (1.0 / l_edge[a] if a > 0 else _ratio_at_zero(d, n0))
        else:  # |L| < 1: arg D + Arg(1 + L)
            total += arg_increment(d, a, b)[0]
            end_b = 1.0 + (l_edge[b] if math.isfinite(b) else 0.0)
            end_a = 1.0 + (l_edge[a] if a > 0 else _ratio_at_zero(n0, d))
        total += math.atan2(end_b.imag, end_b.real) - math.atan2(end_a.imag, end_a.real)
    return float(total), on_axis


def _ratio_at_zero(p: QuasiPolynomial, q: QuasiPolynomial) -> complex:
    """``lim_{w->0+} P(jw)/Q(jw)`` where it is finite (P's lowest order >= Q's): ``L`` where ``|L| < 1``
    near 0 (P = N0, Q = D0), ``1/L`` where ``|L| > 1`` (P = D0, Q = N0)."""
    ap, aq = p.lowest_order, q.lowest_order
    if ap > aq:
        return 0.0
    cp = sum(t.coef for t in p.terms if t.order == ap)
    cq = sum(t.coef for t in q.terms if t.order == aq)
    return complex(cp / cq)


#: Grid points of the fallback (several delays): a finer need is an AnalysisError, not a guess.
MAX_DELAY_GRID = 400_000


def log_tail_start(d: QuasiPolynomial, n: QuasiPolynomial, gain: float, x0: float) -> float | None:
    """Smallest ``x = log w >= x0`` on a 0.5-step lattice from which the term bound gives
    ``sum |n_k| w^a_k < gain (|d_top| w^top - sum_rest |d_k| w^a_k)`` (so ``|N/D| < gain`` for good:
    the bound is monotone in w), worked in log w so no power overflows; None past w = 1e300.
    """
    top = d.terms[0]
    cd = np.array([abs(t.coef) for t in d.terms[1:]])
    ad = np.array([t.order for t in d.terms[1:]])
    cn = np.array([abs(t.coef) for t in n.terms])
    an = np.array([t.order for t in n.terms])
    xs = np.arange(x0, math.log(1e300) + 0.5, 0.5)
    rest_d = (cd[:, None] * np.exp((ad[:, None] - top.order) * xs[None, :])).sum(axis=0) if cd.size else 0.0
    up_n = (cn[:, None] * np.exp((an[:, None] - top.order) * xs[None, :])).sum(axis=0)
    ok = up_n < gain * (abs(top.coef) - rest_d)
    if not ok.any():
        return None
    return float(xs[int(np.argmax(ok))])


def _delayed_arg_increment_grid(n: QuasiPolynomial, d: QuasiPolynomial) -> tuple[float, bool]:
    """``Delta arg Q(jw)`` for ``Q = D + N`` whose N has terms with different delays: an adaptive grid."""
    q = d + n
    a_lo, c_lo = _low_term(q)
    _high_term(q)
    tau_max = max(t.delay_s for t in q.terms)
    # low end: the lowest-order term dominates, |Q/T_lo - 1| < 1/2
    w_lo = 1.0
    for _ in range(200):
        rest = sum(abs(t.coef) * w_lo ** (t.order - a_lo) for t in q.terms if t.order != a_lo)
        rest += sum(abs(t.coef) * t.delay_s * w_lo for t in q.terms if t.order == a_lo)
        if rest < 0.5 * abs(c_lo):
            break
        w_lo /= 2.0
    else:
        raise AnalysisError("could not bound the characteristic function near s = 0")
    # high end: |L| < 1/2 from w_x on, so 1 + L cannot wind; arg D is tracked exactly
    x_x = log_tail_start(d, n.without_delay(), 0.5, math.log(max(w_lo * 2, 1.0)))
    if x_x is None:
        raise AnalysisError("could not bound the loop gain at high frequency (is the loop strictly proper?)")
    w_x = math.exp(x_x)
    n_lin = (w_x - w_lo) * tau_max / (math.pi / 8)
    if n_lin > MAX_DELAY_GRID:  # checked before the work: a coarser grid would alias the delay's phase roll
        raise AnalysisError(f"dead time: tracking the phase of 1 + L up to {w_x:.3g} rad/s needs {n_lin:.3g} grid "
                            f"points (limit {MAX_DELAY_GRID}) with several delays in the loop")
    grid = np.unique(np.concatenate([
        np.geomspace(w_lo, w_x, max(int(30 * decades(w_lo, w_x)), 8)),
        np.linspace(w_lo, w_x, int(n_lin) + 2),
    ]))
    # high degree: Q(jw) = D(jw) (1 + L(jw)) with D from certified local Taylor cells, since D
    # multiplied out loses too many digits near its root clusters (a_lo, c_lo as before)
    high = needs_cells(d, n.without_delay(), what="stability")
    dc = cell_coefs(d) if high else None

    def track(w):  # the function whose phase the grid follows: Q, or 1 + L when D comes from cells
        if dc is None:
            return q.at_jw(w)
        v, _, logm = value_at(dc, np.log(w))
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            return 1.0 + n.at_jw(w) / (v * np.exp(logm))

    for _ in range(40):  # refine until every step turns by less than pi/3
        ang = np.angle(track(grid))
        big = np.nonzero(np.abs(_wrap(np.diff(ang))) > math.pi / 3)[0]
        if big.size == 0:
            break
        if grid.size + big.size > 2 * MAX_DELAY_GRID:
            raise AnalysisError(f"dead time: the phase of 1 + L needs more than {2 * MAX_DELAY_GRID} grid points")
        grid = np.sort(np.concatenate([grid, 0.5 * (grid[big] + grid[big + 1])]))
    else:
        raise AnalysisError("phase of the characteristic function could not be resolved on the imaginary axis")
    qv = track(grid)
    if dc is None:
        on_axis = bool(np.any(np.abs(qv) <= AXIS_TOL * az.term_magnitudes(q, grid)))
        mid = float(np.sum(_wrap(np.diff(np.angle(qv)))))
        start = _wrap(np.angle(qv[0]) - _direction(a_lo, c_lo))
    else:  # |1 + L| at rounding level of its two terms: a closed-loop pole on the axis
        on_axis = bool(np.any(np.abs(qv) <= AXIS_TOL * (1.0 + np.abs(qv - 1.0))))
        d_mid, _, _ = arg_change_log(dc, math.log(grid[0]), math.log(grid[-1]))
        mid = float(np.sum(_wrap(np.diff(np.angle(qv))))) + d_mid
        v0, _, _ = value_at(dc, np.log(grid[:1]))
        start = _wrap(np.angle(qv[0]) + np.angle(v0[0]) - _direction(a_lo, c_lo))
    d_tail, d_axis = arg_increment(d, w_x, math.inf)
    l_x = complex(n.at_jw(w_x) / d.at_jw(w_x))
    # arg Q = arg D + arg(1 + L); from w_x to inf: 1 + L -> 1 without winding
    tail = d_tail - math.atan2(l_x.imag, 1.0 + l_x.real)
    return float(start + mid + tail), on_axis




def rhp_zeros(q: QuasiPolynomial) -> tuple[int, bool, float]:
    """Zeros of Q in Re s > 0 (principal sheet), whether one lies on the axis, and the raw count."""
    if q.is_zero:
        raise ModelError("characteristic function is identically zero")
    a_lo = q.lowest_order
    a_hi, _ = _high_term(q)
    if q.has_delay:
        raise AnalysisError("rhp_zeros: use closed_loop_stability for loops with dead time")
    delta, on_axis = arg_increment(q)
    z = (-2.0 * delta + (a_hi - a_lo) * math.pi) / (2 * math.pi)
    return int(round(z)), on_axis or a_lo > 0, z


#: a coefficient of ``Q = D + N`` below this fraction of ``|D_k| + |N_k|`` (the same order) is the rounding of the
#: sum, not a value (a few hundred ulps of the parts)
CANCEL_TOL = 1e-13


def cancelled_to_rounding(q: QuasiPolynomial, d: QuasiPolynomial, n: QuasiPolynomial) -> QuasiPolynomial:
    """``q = d + n`` without the terms that cancelled to rounding (``|q_k| <= CANCEL_TOL (|d_k| + |n_k|)``);
    ``q`` itself when none did (or all did).

    The axis test of ``Q(jw)`` is relative to Q's own terms, so a rounding-level coefficient reads as a value:
    at the SBL boundary point Kp = -1 + 1.8e-11, Ki = -1.00001 of (s - 1e-5)/(s + 1), Q = 1.8e-11 s^2 + 2.2e-16 s
    + 1.00001e-5, whose s coefficient is the rounding of 1 + Ki - 1e-5 Kp (parts of size 1): its sign decided
    "stable" (the pair at 745 rad/s, 6e-6 rad/s to the left of the axis)."""
    size: dict = {}
    for t in d.terms + n.terms:
        size[(t.order, t.delay_s)] = size.get((t.order, t.delay_s), 0.0) + abs(t.coef)
    keep = [t for t in q.terms if not abs(t.coef) <= CANCEL_TOL * size.get((t.order, t.delay_s), 0.0)]
    if len(keep) == len(q.terms) or not keep:
        return q
    return QuasiPolynomial.from_terms((t.coef, t.order, t.delay_s) for t in keep)


@functools.lru_cache(maxsize=64)   # by content: the search's verdict and its band ask for one loop's Q alike
def characteristic(loop: FractionalTF) -> QuasiPolynomial:
    """``Q = s^h (D + N)`` for ``L = N/D``: the closed-loop poles (of all four maps S, CS, GS, T) are the
    zeros of Q; ``h = loop.hidden_origin_order`` puts back a factor ``s^h`` that C and G cancelled."""
    if loop.den.has_delay:
        raise ModelError("loop denominator carries a delay; give the open loop L = C G")
    q = loop.den + loop.num
    return q.shift(order=loop.hidden_origin_order) if loop.hidden_origin_order and not q.is_zero else q


@blas_single_threaded  # the cell method's (deg+1)^2 products: 2 spinning BLAS threads cost 40x on a busy machine
def closed_loop_stability(loop: FractionalTF) -> StabilityVerdict:
    """Verdict on the unity-negative-feedback closed loop of ``L`` (internal stability: see the module).

    Memoised on the loop (a tuner asks for the verdict, then margins ask again).

    >>> from autotune.models import fopi, loop, table1_plant
    >>> closed_loop_stability(loop(fopi(2.5732, 1.45204, 1.2), table1_plant())).stable
    True
    """
    return _closed_loop_stability(loop)


@functools.lru_cache(maxsize=256)
def _closed_loop_stability(loop: FractionalTF) -> StabilityVerdict:
    loop.require_proper("loop L")
    reduced = loop.reduced
    q = characteristic(reduced)  # the reduced 1 + L is counted; a cancelled s^h is said below
    if q.is_zero:
        raise ModelError("1 + L is identically zero")
    notes = []
    improper = q.degree < max(loop.num.degree, loop.den.degree) - 1e-12
    if improper:
        notes.append("1 + L loses its leading term (infinite-root boundary): a closed-loop pole at infinity")
    a_lo, _ = _low_term(q)
    a_hi, _ = _high_term(q)
    poles_w = axis_roots(loop.den)  # poles of L on the axis: Q = D + N is counted, not L
    if poles_w.size:
        notes.append(f"open-loop pole(s) on the imaginary axis at w = {format_w(poles_w)} rad/s: "
                     "1 + L is counted through Q = D + N, which has no zero there unless N vanishes too; "
                     "|L| -> inf there")
    if q.has_delay:  # (delay-free, a factor s^2 + w^2 of N and D stays in Q and is found on the axis below)
        from autotune.analysis.axis_factors import cancel_loop_axis_factors  # (it imports this module)

        counted, hidden_w = cancel_loop_axis_factors(loop)
        a_hi -= 2.0 * len(hidden_w)  # Q = (s^2 + w^2) ... Q': the reduced Q' is counted
        delta, on_axis = _delayed_arg_increment(counted.num, counted.den)
        if hidden_w:
            on_axis = True
            notes.append(f"open-loop pole and zero cancel on the imaginary axis at w = {format_w(hidden_w)} rad/s: "
                         "a closed-loop pole there for every gain (marginal; not counted in rhp_poles)")
        method = ("argument principle, exact between gain crossovers (dead time)" if len(loop.num.delays()) == 1
                  else "argument principle, adaptive grid (several dead times)")
    else:
        q_axis = axis_roots(q)
        clean = cancelled_to_rounding(q, reduced.den, reduced.num)
        marginal = None
        if clean is not q:  # a coefficient of D + N that is the rounding of its parts: decide on the others
            extra = axis_roots(clean)
            q_axis = np.unique(np.concatenate([q_axis, [w for w in extra
                                                        if not np.any(np.abs(q_axis - w) <= 1e-9 * w)]]))
            where = ([f"on the axis at w = {format_w(extra)} rad/s"] if extra.size else []) + (
                ["at infinity (the leading term)"] if clean.degree < q.degree else []) + (
                ["at s = 0 (the lowest term)"] if clean.lowest_order > q.lowest_order else [])
            if where:
                marginal = True
                notes.append(f"coefficient(s) of D + N cancelled to rounding of their parts (|Q_k| <= {CANCEL_TOL:g} "
                             "(|D_k| + |N_k|)): zero within rounding, and then a closed-loop pole is "
                             + " and ".join(where) + " (marginal)")
        if q_axis.size:  # closed-loop poles on the axis: indent around them, count the others
            delta, on_axis = indented_arg_increment(q, q_axis), True
            notes.append(f"closed-loop pole(s) on the imaginary axis at w = {format_w(q_axis)} rad/s "
                         "(marginal; not counted in rhp_poles)")
        else:
            delta, on_axis = arg_increment(q)
        on_axis = on_axis or bool(marginal)
        method = "argument principle, exact axis crossings"
    z = (-2.0 * delta + (a_hi - a_lo) * math.pi) / (2 * math.pi)
    if not math.isfinite(z) or abs(z - round(z)) > 0.05:
        raise AnalysisError(f"winding count {z:.3f} is not an integer; the closed loop is too close to marginal "
                            "to decide")
    if a_lo > 0:
        on_axis = True
        notes.append("Q(0) = 0: a closed-loop pole at the branch point s = 0")
    rhp = int(round(z))
    hidden = loop.hidden_origin_order
    if hidden > 0:
        notes.insert(0, hidden_mode_note(hidden))
    return StabilityVerdict(rhp == 0 and not on_axis and not improper and hidden == 0, rhp, on_axis, method,
                            tuple(notes), hidden)
