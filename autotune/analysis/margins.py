"""Exact gain, phase, sensitivity and delay margins of a loop ``L(s)``, all crossings.

Gain crossovers solve ``|N0(jw)|^2 - |D0(jw)|^2 = 0`` and (delay-free) phase
crossovers solve ``Im(N0(jw) conj D0(jw)) = 0`` with ``Re L < 0``; both are
generalized polynomials in w whose positive roots are all isolated and refined
to machine precision (:mod:`autotune.analysis.expsum`), over the whole axis,
not a plotting band. With dead time, phase crossovers are listed with bounded work and a
proof that none is missed (:mod:`autotune.analysis.delay_margins`: at most 10^4, the rest counted
and the two that hold the gain margins listed), up to the frequency beyond which ``|L| < 1e-2``
for good (said in ``notes``); Ms is gridded only where ``| |L| - 1 |`` is below the best
``|1 + L|`` found (elsewhere ``|1 + L| >= | |L| - 1 |`` cannot be smaller).

Open-loop poles on the imaginary axis (a factor ``s^2 + w0^2`` of D0): L does not exist
at ``w0`` (``|L| -> inf``); the phase-crossover equation vanishes there and the phase
jumps, but no finite gain puts a closed-loop pole there (``Q = D0 + k N0`` is ``N0 != 0``
times k), so such roots are excluded from the crossovers (the Nyquist closure at
infinity corresponds to ``k -> 0``) and said in ``notes``. Likewise zeros of N0 on the
axis (L passes through 0: ``k -> inf``). With axis poles the set of gains ``k > 0`` for
which ``k L`` is stable (:func:`stable_gain_ranges`) is said in ``notes`` too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
from autotune.analysis.lazy_scipy import minimize_scalar   # scipy.optimize on first use

from autotune.analysis.expsum import LOG_W_MAX, positive_log_roots
from autotune.analysis.few_terms import response_at_few
from autotune.analysis.gain_polish import polished_gain_crossings
from autotune.analysis.frequency import analysis_band, cross_parts, log_grid, ratio_stationary_points
from autotune.analysis.frequency import vanishes_within_rounding
from autotune.analysis.frequency import cell_note, needs_cells
from autotune.analysis.local_taylor import cell_coefs, cell_phase_crossovers, gain_crossings_log
from autotune.analysis.delay_margins import MAX_DELAY_GRID, _off_axis_singularities, phase_crossovers_delayed
from autotune.analysis.delay_margins import refine_sign_changes
from autotune.analysis.gain_ranges import format_ranges, gain_ranges, stable_or_undecided
from autotune.analysis.axis_factors import cancel_common_axis_factors, deflate_axis_roots
from autotune.analysis.notes import format_w
from autotune.analysis.axis_zeros import AXIS_TOL, axis_roots, relative_abs_at_log
from autotune.analysis.threads import blas_single_threaded
from autotune.errors import AnalysisError, ModelError
from autotune.models.fractional_tf import FractionalTF
from autotune.models.quasipolynomial import QuasiPolynomial, Term

#: the stable-gain-range test of an unstable loop runs one exact test per interval between crossing gains:
#: at most this many (an unstable loop with more crossings keeps python-control's GM, the crossing nearest 1)
MAX_RANGE_TESTS = 8


@dataclass(frozen=True)
class Margins:
    """Stability margins of a loop; frequencies in rad/s, ``None`` where there is none.

    ``gm_abs``/``gm_db`` is the phase crossover whose gain margin is closest to 1
    (``|log gm|`` smallest) and ``pm_deg`` the gain crossover with the smallest
    ``|pm|``, as python-control selects them; every crossing is listed. On a
    conditionally stable loop ``gm_db`` can be negative (a gain *decrease* margin);
    ``gm_increase_db`` and ``gm_decrease_db`` give both sides of the stable gain range. GM is
    ``inf`` with no phase crossover, PM ``inf`` with no gain crossover; GM is ``NaN`` (``wpc_rad_s``
    None, said in ``notes``) when ``k L`` is unstable for every gain ``k > 0`` (:func:`stable_gain_ranges`
    is empty: no gain change reaches stability, so neither inf nor a crossing's gain is a margin; e.g.
    ``1/(s (s - 1))``, or C and G cancelling ``s^k`` at s = 0), and also when L(jw) is real on the whole axis
    and negative on a band (L a function of s^2 after cancellation, e.g. ``k/s^2``: the phase is -180 deg on
    whole bands, no isolated crossover; said in ``notes``). ``gm_abs_all`` still lists every crossing. ``ms`` is
    ``max |S(jw)|`` over ``0 < w <= inf`` (``wms_rad_s = inf`` when it is the limit
    at infinity). ``delay_margin_s`` is the smallest extra dead time that puts a
    gain crossover on -1 (meaningful for a stable loop).

    Poles of L on the imaginary axis (``|L| -> inf``) and zeros there (``L = 0``) are not
    crossings of any finite gain: they are left out of the crossovers and named in
    ``notes``, with the gains ``k > 0`` that keep ``k L`` stable (:func:`stable_gain_ranges`).
    """

    gm_abs: float
    gm_db: float
    wpc_rad_s: float | None
    pm_deg: float
    wgc_rad_s: float | None
    ms: float
    wms_rad_s: float | None
    delay_margin_s: float
    gain_crossovers_rad_s: tuple[float, ...]
    pm_deg_all: tuple[float, ...]
    phase_crossovers_rad_s: tuple[float, ...]
    gm_abs_all: tuple[float, ...]
    method: str = "exact"
    notes: tuple[str, ...] = field(default=())

    @property
    def gm_increase_db(self) -> float:
        """Gain increase that first reaches a phase crossover (dB, >= 0; inf if none)."""
        up = [g for g in self.gm_abs_all if g > 1]
        return 20 * math.log10(min(up)) if up else math.inf

    @property
    def gm_decrease_db(self) -> float:
        """Gain decrease that first reaches a phase crossover (dB, <= 0; -inf if none).

        A conditionally stable loop has one; its ``gm_db`` (closest to 0 dB) may be this one.
        """
        down = [g for g in self.gm_abs_all if 0 < g < 1]
        return 20 * math.log10(max(down)) if down else -math.inf

    def as_dict(self) -> dict:
        return {
            "gm_db": self.gm_db,
            "gm_abs": self.gm_abs,
            "pm_deg": self.pm_deg,
            "wgc_rad_s": self.wgc_rad_s,
            "wpc_rad_s": self.wpc_rad_s,
            "ms": self.ms,
            "wms_rad_s": self.wms_rad_s,
            "delay_margin_s": self.delay_margin_s,
            "gain_crossovers_rad_s": list(self.gain_crossovers_rad_s),
            "pm_deg_all": list(self.pm_deg_all),
            "phase_crossovers_rad_s": list(self.phase_crossovers_rad_s),
            "gm_abs_all": list(self.gm_abs_all),
            "gm_increase_db": self.gm_increase_db,
            "gm_decrease_db": self.gm_decrease_db,
            "method": self.method,
            "notes": list(self.notes),
        }


def _representable(x: np.ndarray, what: str, notes: list[str]) -> np.ndarray:
    """``w = e^x`` for the roots a float can hold; a note for the others."""
    ok = np.abs(x) < LOG_W_MAX
    if not ok.all():
        far = x[~ok]
        notes.append(f"{far.size} {what} at w = 10^{', 10^'.join(f'{v / math.log(10):.4g}' for v in far)} rad/s, "
                     "beyond the float range, not listed")
    return np.exp(x[ok])


def gain_crossovers(n0: QuasiPolynomial, d0: QuasiPolynomial, notes: list[str] | None = None) -> np.ndarray:
    """All w > 0 with ``|N0(jw)| = |D0(jw)|`` (delay-free parts)."""
    if n0.is_zero:
        return np.empty(0)
    if needs_cells(n0, d0, what="gain crossovers"):  # high degree: |D0(jw)|^2 multiplied out is ill-conditioned
        if notes is not None:
            notes.append(cell_note(n0, d0))
        return _representable(polished_gain_crossings(gain_crossings_log(cell_coefs(n0), cell_coefs(d0)), n0, d0),
                              "gain crossover(s)", notes if notes is not None else [])
    # divide both by the geometric mean of their largest coefficients: |N0|^2 and |D0|^2 are built
    # from squared coefficients, which underflow for a tiny gain (1e-200) and lose every crossover
    c = math.sqrt(max(abs(t.coef) for t in n0.terms)) * math.sqrt(max(abs(t.coef) for t in d0.terms))
    # (the terms as cross_parts reads them: already merged and sorted, so no from_terms pass; an underflow adds 0)
    ns, ds = (SimpleNamespace(terms=tuple(Term(t.coef / c, t.order, t.delay_s) for t in x.terms)) for x in (n0, d0))
    (an, pn), _ = cross_parts(ns, ns)
    (ad, pd), _ = cross_parts(ds, ds)
    x = polished_gain_crossings(positive_log_roots(an + [-c for c in ad], pn + pd), n0, d0)
    return _representable(x, "gain crossover(s)", notes if notes is not None else [])


def axis_singularities(n0: QuasiPolynomial, d0: QuasiPolynomial, notes: list[str] | None = None):
    """``(poles_w, zeros_w)``: w > 0 where D0(jw) = 0 (|L| -> inf) or N0(jw) = 0 (L = 0), with notes."""
    poles, zeros = axis_roots(d0), axis_roots(n0) if not n0.is_zero else np.empty(0)
    if notes is not None:
        if poles.size:
            notes.append(f"open-loop pole(s) on the imaginary axis at w = {format_w(poles)} rad/s: "
                         "excluded from the crossovers; |L| -> inf there")
        if zeros.size:
            notes.append(f"open-loop zero(s) on the imaginary axis at w = {format_w(zeros)} rad/s: "
                         "L passes through 0 there (no finite gain puts a closed-loop pole there); not phase crossovers")
    return poles, zeros


#: how margins say L(jw) is real at every frequency (no isolated phase crossovers)
REAL_AXIS_NOTE = "L(jw) is real at every frequency (no isolated phase crossovers; none is listed)"


def phase_crossovers_delay_free(n0: QuasiPolynomial, d0: QuasiPolynomial, notes: list[str] | None = None) -> np.ndarray:
    """All w > 0 where ``N0/D0`` is real and <= 0 (not at poles or zeros of L on the axis).

    Factors ``s^2 + w^2`` of N0 or D0 are divided out first: ``Im(N0 conj D0)`` is the real
    factor ``prod (w_i^2 - w^2)`` times ``Im(M conj P)``, and the roots of the latter stay
    well conditioned next to the pole (where the former has a double root when the pole's
    residue is real); the factor's sign goes into the sign of ``Re L``.
    """
    if needs_cells(n0, d0, what="phase crossovers"):  # high degree: certified local Taylor cells
        w, far = cell_phase_crossovers(n0, d0, LOG_W_MAX)
        x = np.concatenate([np.log(w), far])
        at_axis = np.concatenate([axis_roots(d0), axis_roots(n0) if not n0.is_zero else []])
        if at_axis.size and x.size:  # the cells see Im(N conj D) = 0 at a pole (or zero) of L on the axis too:
            # not a crossover (a GM of 8e-17 at the pole of (s^2 + 1)(s^2 - 1.008 s - 0.505), the long profile's)
            x = x[np.min(np.abs(x[:, None] - np.log(at_axis)[None, :]), axis=1) > 1e-9]
        return _representable(x, "phase crossover(s)", notes if notes is not None else [])
    m0, w_zero = deflate_axis_roots(n0) if not n0.is_zero else (n0, [])
    p0, w_pole = deflate_axis_roots(d0)
    w_fac = np.array(w_zero + w_pole)
    (a, pa), (b, pb) = cross_parts(m0, p0)
    n_terms = len(m0.terms) + len(p0.terms)
    if vanishes_within_rounding(b, pb, n_terms):  # L(jw) real for every w (L a function of s^2 after
        # cancellation, e.g. k/s^2): Im L's computed coefficients are rounding residue, its roots no crossovers
        lo, hi = analysis_band(n0, d0)
        w = log_grid(lo, hi, 20)
        with np.errstate(all="ignore"):
            lw = np.real(m0.at_jw(w) / p0.at_jw(w)) * np.prod([wf * wf - w * w for wf in w_fac], axis=0)
        constant = not w_fac.size and bool(np.all(np.abs(lw - lw[0]) <= 1e-12 * abs(lw[0])))
        if notes is not None:
            notes.append(REAL_AXIS_NOTE + (": L is constant" if constant else
                                           ": the phase is -180 deg on whole bands, where the gains -1/L(jw) put a "
                                           "closed-loop pole on the axis; gain margin not defined (NaN)"
                                           if np.any(lw < 0) else ": the phase is 0 on the whole axis"))
        return np.empty(0)
    if vanishes_within_rounding(a, pa, n_terms):  # L(jw) imaginary for every w: real only where L = 0 or inf
        return np.empty(0)
    x = positive_log_roots(b, pb)
    x = x[_off_axis_singularities(x, m0, p0)]  # Im(M conj P) = 0 where M or P is 0 (axis roots left in them)
    if w_fac.size and x.size:  # a root at a divided-out pole or zero: L is infinite or 0 there, not a crossover
        x = x[np.min(np.abs(x[:, None] - np.log(w_fac)[None, :]), axis=1) > 1e-9]
    if x.size == 0:
        return np.exp(x)
    # the sign of Re(N0 conj D0) from its generalized polynomial, scaled (no overflow at 1e300)
    ca, ea = np.array(a), np.array(pa)
    nz = ca != 0
    if nz.any():
        e = np.log(np.abs(ca[nz]))[:, None] + ea[nz][:, None] * x[None, :]
        re = (np.sign(ca[nz])[:, None] * np.exp(e - e.max(axis=0))).sum(axis=0)
    else:  # Re(N0 conj D0) is identically 0 (L imaginary on the axis)
        re = np.ones(x.size)
    for w in w_fac:  # the sign of each divided-out real factor w_i^2 - w^2
        re = re * np.sign(2 * math.log(w) - 2 * x)
    neg = x[re <= 0]
    return _representable(neg, "phase crossover(s)", notes if notes is not None else [])


def _limits_abs_one_plus_l(loop: FractionalTF) -> list[tuple[float, float]]:
    """``(|1 + L|, w)`` at the ends of the axis: w -> inf (strictly proper: 1) and w -> 0."""
    out = []
    if loop.is_strictly_proper:
        out.append((1.0, math.inf))
    elif not loop.num.has_delay:
        lead_n = sum(t.coef for t in loop.num.terms if t.order == loop.num.degree)
        lead_d = sum(t.coef for t in loop.den.terms if t.order == loop.den.degree)
        out.append((abs(1.0 + lead_n / lead_d), math.inf))
    dc = loop.dc_gain()
    if math.isfinite(dc):
        out.append((abs(1.0 + dc), 0.0))
    return out


def _near_pole_minima(loop: FractionalTF, poles_w) -> list[tuple[float, float]]:
    """``(|1 + L|, w)`` at the local minima of ``|1 + L(jw)|`` beside each axis pole of L.

    Beside a pole at w0 a closed-loop pole of a small gain sits close to the axis: ``|S|``
    peaks at a distance from w0 that shrinks with the gain, where the stationary-point
    equation has two nearly equal roots (the pole's and the peak's) and loses its accuracy.
    Here ``|1 + L|`` is evaluated directly on a grid in log-distance from w0 (1e-12 .. 1e-1
    relative, 40 per decade, each side) and its grid minimum refined by bounded Brent.
    """
    out = []
    rel = np.logspace(-12, -1, 441)
    for w0 in np.asarray(poles_w, dtype=float):
        for side in (-1.0, 1.0):
            w = w0 * (1.0 + side * rel)
            with np.errstate(all="ignore"):
                dist = np.abs(1.0 + loop.freqresp(w))
            if not np.isfinite(dist).any():
                continue
            i = int(np.nanargmin(np.where(np.isfinite(dist), dist, np.nan)))
            lo, hi = sorted((w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]))
            f = lambda x: float(np.abs(1.0 + loop.freqresp(x)))
            r = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-15 * w0, "maxiter": 200})
            cands = [(float(dist[i]), float(w[i]))] + ([(float(r.fun), float(r.x))] if np.isfinite(r.fun) else [])
            out.append(min(cands))
    return out


def _sensitivity_peak_delay_free(loop: FractionalTF, n0, d0) -> tuple[float, float | None]:
    """Smallest ``|1 + L(jw)| = |Q/D|`` over ``0 <= w <= inf``, from its exact stationary points."""
    q = d0 + n0
    w = ratio_stationary_points(q, d0)
    cands = _limits_abs_one_plus_l(loop)
    if w.size:
        with np.errstate(all="ignore"):
            vals = np.abs(q.at_jw(w) / d0.at_jw(w))
        cands += [(float(v), float(x)) for v, x in zip(vals, w) if np.isfinite(v)]
    best = min(cands, default=(math.inf, None))
    if best[1] is not None and 0 < best[1] < math.inf and relative_abs_at_log(q, math.log(best[1]))[0] <= AXIS_TOL:
        best = (0.0, best[1])  # a closed-loop pole on the axis: |S| is infinite there, not 1e15
    return best


def _sensitivity_peak_delayed(loop: FractionalTF, grid: np.ndarray) -> tuple[float, float | None]:
    """Smallest ``|1 + L(jw)|``: grid minima refined on ``d|1+L|^2/dw = 0`` (dead time)."""
    n, d = loop.num, loop.den
    with np.errstate(all="ignore"):
        dist = np.abs(1.0 + loop.freqresp(grid))

    def slope(w):   # d|1 + L|^2/dw / 2, vectorised
        (nv, ndw), (dv, ddw) = n.at_jw_and_dw(w), d.at_jw_and_dw(w)
        with np.errstate(all="ignore"):  # a high-degree D overflows its square far above the band
            dl = (ndw * dv - nv * ddw) / dv**2
            return np.real(np.conj(1.0 + nv / dv) * dl)

    cands = _limits_abs_one_plus_l(loop)
    finite = np.isfinite(dist)
    inner = np.arange(1, len(grid) - 1)
    is_min = finite[:-2] & finite[1:-1] & finite[2:] & (dist[1:-1] <= dist[:-2]) & (dist[1:-1] <= dist[2:])
    idx = inner[is_min]
    if idx.size > 64:  # bounded work: a delay ripples |1 + L| into thousands of minima; refine the 64 deepest
        idx = np.sort(idx[np.argsort(dist[idx])[:64]])
    # deepest first; a minimum whose bracket cannot hold a value below the best refined one is skipped:
    # |d|1 + L|/dw| <= |L'(w)|, so on [a, b] |1 + L| >= dist[i] - h |L'|max, with |L'|max taken as twice
    # |L'(w_i)| (|L'| = |L0' - j tau L0| has no delay ripple: it varies slowly across a bracket)
    idx = idx[np.argsort(dist[idx], kind="stable")]
    with np.errstate(all="ignore"):
        wi = grid[idx]
        (nv, ndw), (dv, ddw) = n.at_jw_and_dw(wi), d.at_jw_and_dw(wi)
        dl_abs = np.abs((ndw * dv - nv * ddw) / dv**2)
    h = np.maximum(grid[idx] - grid[idx - 1], grid[idx + 1] - grid[idx]) if idx.size else np.empty(0)
    lower = np.where(np.isfinite(dl_abs), dist[idx] - 2.0 * h * dl_abs, -np.inf)
    # every minimum whose bracket may hold a value below the best known (the limits and the grid's own minima,
    # which its refined values do not exceed) is refined, all brackets at once (on the slope's sign change)
    def refine(k):
        a, b, w = grid[k - 1], grid[k + 1], grid[k].astype(float)
        change = (slope(a) < 0) & (slope(b) > 0)
        if change.any():
            w[change] = refine_sign_changes(slope, a[change], b[change], np.ones(int(change.sum()), dtype=bool))
        with np.errstate(all="ignore"):
            vals = np.abs(1.0 + loop.freqresp(w))
        return [(float(v), float(x)) for v, x in zip(vals, w)]

    if idx.size:   # the deepest first, then the others that may still go below it, together
        cands += refine(idx[:1])
        rest = idx[1:][~(lower[1:] > min(cands)[0])]
        if rest.size:
            cands += refine(rest)
    return min(cands, default=(math.inf, None))


def _sensitivity_peak_band(loop: FractionalTF, n0, d0, delay_s: float, wgc, wpc, notes: list[str]):
    """Smallest ``|1 + L(jw)|`` with dead time, gridded only where it can be.

    ``|1 + L| >= ||L| - 1|``: once a value ``b`` is found (at the phase crossovers, where
    ``|1 + L| = 1 - |L|``, a grid of two delay periods each side of every gain crossover and a log grid),
    no smaller one lies where ``|L| <= 1 - b`` or ``|L| >= 1 + b``. The band between is cut out exactly
    by the roots of ``|N0| = (1 -+ b) |D0|`` (delay-free gain crossovers) and gridded at 32 points per
    delay period, at most MAX_DELAY_GRID points (past that Ms is a lower bound, said in ``notes``),
    then refined on ``d|1 + L|^2/dw = 0``.
    """
    tau = delay_s
    period = 2 * math.pi / tau
    extra = np.concatenate([wgc, wpc])
    lo, hi = analysis_band(n0, d0, extra=extra[extra > 0])
    pts = [log_grid(lo, hi, 200), extra[extra > 0]]
    pts += [np.linspace(max(w - 2 * period, w * 1e-3), w + 2 * period, 257) for w in wgc]
    grid = np.unique(np.concatenate(pts))
    best = min([_sensitivity_peak_delayed(loop, grid)] + _limits_abs_one_plus_l(loop))
    b = best[0]
    if not 0 < b < 1:
        return best
    edges = [gain_crossovers(n0.scale(1.0 / c), d0) for c in (1.0 - b, 1.0 + b)]
    e = np.unique(np.concatenate(edges))
    if e.size == 0:
        return best
    le = np.log(e)
    mids = np.exp(np.concatenate([[le[0] - math.log(1e3)], 0.5 * (le[:-1] + le[1:])]))
    with np.errstate(over="ignore", invalid="ignore"):
        lm = np.abs(loop.freqresp(mids))
    starts = np.concatenate([[min(lo, e[0] * 1e-3)], e[:-1]])
    band = [(a, z) for a, z, v in zip(starts, e, lm) if 1.0 - b < v < 1.0 + b]
    dw = (math.pi / 16) / tau
    need = sum((z - a) / dw for a, z in band)
    parts, used = [], 0.0
    for a, z in band:
        n = min((z - a) / dw, MAX_DELAY_GRID - used)
        if n <= 0:
            break
        z_used = a + n * dw
        parts += [np.linspace(a, z_used, int(n) + 2), log_grid(a, z_used, 200)]
        used += n
    if parts:
        best = min(best, _sensitivity_peak_delayed(loop, np.unique(np.concatenate(parts))))
    if need > MAX_DELAY_GRID:
        notes.append(f"dead time: Ms is a lower bound: the band where | |L| - 1 | < {b:.3g} needs {need:.3g} grid "
                     f"points (work limit {MAX_DELAY_GRID}); {used:.3g} of them, from its low end, were searched")
    else:
        notes.append(f"dead time: Ms from a grid resolving the delay's phase roll where | |L| - 1 | < {b:.3g} "
                     f"(elsewhere |S| <= {1 / b:.6g} by |1 + L| >= | |L| - 1 |), refined on d|S|/dw = 0")
    return best


@blas_single_threaded  # the cell method's (deg+1)^2 products: 2 spinning BLAS threads cost 40x on a busy machine
def _loop_at(loop: FractionalTF, n0, d0, delay_s: float, w, notes: list[str] | None = None,
             what: str = "crossovers") -> np.ndarray:
    """``L(jw)``; high degree (:func:`needs_cells`): from the certified cells' values of N0 and D0 (the
    multiplied-out sums lose up to 4 digits of |L| near a root cluster and overflow above it)."""
    w = np.asarray(w, dtype=float)
    if not (w > 0).all() or not needs_cells(n0, d0, what="margins"):
        return response_at_few(loop, w)
    from autotune.analysis.structured import value_at

    vn, bn, ln = value_at(cell_coefs(n0), np.log(w))
    vd, bd, ld = value_at(cell_coefs(d0), np.log(w))
    rel = float(np.max(bn / np.abs(vn) + bd / np.abs(vd)))
    if notes is not None and rel > 1e-10:
        notes.append(f"high degree: |L| and arg L at the {what} are known to {rel:.1g} relative (certified bound of "
                     "the cell values; the multiplied-out polynomial's root cluster leaves no more digits in extended "
                     "precision)")
    with np.errstate(over="ignore", under="ignore"):
        return np.exp(ln - ld) * (vn / vd) * np.exp(-1j * w * delay_s)


def margins(loop: FractionalTF, sensitivity: bool = True, stable: bool | None = None) -> Margins:
    """All crossings and the margins of the open loop ``L = C G`` (unity negative feedback). ``stable``: the closed
    loop's verdict where the caller has it (None: asked of :func:`closed_loop_stability` where the margins need it).

    >>> from autotune.models import fopi, loop, table1_plant
    >>> m = margins(loop(fopi(2.5732, 1.45204, 1.2), table1_plant()))
    >>> round(m.pm_deg, 3), m.gm_db
    (95.827, inf)
    """
    return _margins(loop, sensitivity, stable)[0]


def _margins(loop: FractionalTF, sensitivity: bool, stable: bool | None = None) -> tuple[Margins, float | None]:
    """:func:`margins` and, with dead time, the loop gain down to which phase crossovers were searched."""
    loop.require_proper("loop L")
    if loop.num.is_zero:  # L = 0: k L = 0 for every k, stable or not as D is
        if stable_or_undecided(loop):
            return Margins(math.inf, math.inf, None, math.inf, None, 1.0, math.inf, math.inf, (), (), (), ()), None
        return Margins(math.nan, math.nan, None, math.inf, None, 1.0, math.inf, math.inf, (), (), (), (),
                       notes=("L = 0 and its denominator has closed-loop poles in Re s >= 0: unstable for every "
                              "gain; gain margin: none (NaN)",)), None
    n0_full, d0_full, delay_s = loop.split_delay()
    notes: list[str] = []
    # a factor s^2 + w^2 of both N0 and D0: L has neither a pole nor a zero there (its values beside w are the
    # reduced loop's), so the crossovers are the reduced loop's; it is a closed-loop mode on the axis for every gain
    n0, d0, hidden = cancel_common_axis_factors(n0_full, d0_full)
    if hidden:
        notes.append(f"open-loop pole and zero cancel on the imaginary axis at w = {format_w(hidden)} rad/s: a "
                     "closed-loop pole there for every gain (not internally stable); the crossovers and margins are "
                     "the reduced loop's")
    full, loop = loop, (FractionalTF(n0.shift(delay_s=delay_s), d0, loop.hidden_origin_order) if hidden else loop)
    poles_w, _ = axis_singularities(n0, d0, notes)

    wgc = gain_crossovers(n0, d0, notes)
    tail = None
    if delay_s > 0:
        band_lo, _ = analysis_band(n0, d0, extra=wgc)
        wpc, w_stop, tail = phase_crossovers_delayed(loop, n0, d0, delay_s, band_lo, poles_w, wgc, notes)
        method = "exact crossovers; delay phase crossovers bracketed on a grid and refined"
    else:
        wpc = phase_crossovers_delay_free(n0, d0, notes)
        method = "exact"

    dc = loop.dc_gain()
    # L(jw) real and negative on a band (not constant): a continuum of critical gains, no one margin
    real_axis = any(n.startswith(REAL_AXIS_NOTE) and n.endswith("gain margin not defined (NaN)") for n in notes)
    if math.isfinite(dc) and dc < 0 and not real_axis:  # the Nyquist curve starts on the negative real axis
        wpc = np.concatenate([[0.0], wpc])
    with np.errstate(over="ignore", invalid="ignore"):
        lgc = _loop_at(loop, n0, d0, delay_s, wgc, notes, "gain crossovers") if wgc.size else np.empty(0, complex)
    pm_all = np.remainder(np.angle(lgc, deg=True), 360.0) - 180.0
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        gm_all = (1.0 / np.abs(_loop_at(loop, n0, d0, delay_s, wpc, notes, "phase crossovers")) if wpc.size
                  else np.empty(0))
    gm_all = np.where(np.isnan(gm_all), np.inf, gm_all)  # |L| underflows beyond ~1e150 rad/s: GM is inf

    if gm_all.size and not np.isinf(gm_all).all():
        with np.errstate(divide="ignore"):
            k = int(np.argmin(np.abs(np.log(gm_all))))
        gm, w_pc = float(gm_all[k]), float(wpc[k])
    else:
        gm, w_pc = math.inf, None
    if pm_all.size:
        k = int(np.argmin(np.abs(pm_all)))
        pm, w_gc = float(pm_all[k]), float(wgc[k])
        dm = float(np.min(np.remainder(np.deg2rad(pm_all), 2 * np.pi) / wgc))
    else:
        pm, w_gc, dm = math.inf, None, math.inf

    if not sensitivity:  # the caller needs no Ms (e.g. an optimizer without an Ms constraint)
        smin, wms = math.nan, None
    elif hidden:  # S = D0/(D0 + N0 e^-sT) has the hidden mode as a pole on the axis
        smin, wms = 0.0, float(hidden[0])
    elif delay_s > 0:
        smin, wms = min([_sensitivity_peak_band(loop, n0, d0, delay_s, wgc, wpc, notes)]
                        + _near_pole_minima(loop, poles_w))
    else:
        q = d0 + n0  # (1 + L identically 0: the old path says Ms = inf)
        q_axis = axis_roots(q) if not q.is_zero else np.empty(0)  # a closed-loop pole on the axis: |S| unbounded
        if q_axis.size:
            smin, wms = 0.0, float(q_axis[0])
            notes.append(f"closed-loop pole(s) on the imaginary axis at w = {format_w(q_axis)} rad/s: Ms = inf")
        elif needs_cells(n0, d0, what="Ms"):  # high degree: the stationary-point polynomial is ill-conditioned
            extra = np.concatenate([wgc, wpc])
            lo, hi = analysis_band(n0, d0, extra=extra[extra > 0])
            grid = np.unique(np.concatenate([log_grid(lo, hi, 400), extra[extra > 0]]))
            with np.errstate(over="ignore", invalid="ignore"):  # |D(jw)|^2 overflows far above the band
                smin, wms = min([_sensitivity_peak_delayed(loop, grid)] + _near_pole_minima(loop, poles_w))
            notes.append("high degree: Ms from a 400-per-decade grid refined on d|S|/dw = 0 (not certified)")
        else:
            smin, wms = min([_sensitivity_peak_delay_free(loop, n0, d0)] + _near_pole_minima(loop, poles_w))
    ms = math.nan if math.isnan(smin) else (1.0 / smin if smin > 0 else math.inf)
    ranges = None
    if poles_w.size:  # what a GM means here: the gains k > 0 that keep k L stable
        ranges = gain_ranges(full, gm_all, tail)
        notes.append("gains k > 0 with k L closed-loop stable: " + format_ranges(ranges, tail))
    elif full.hidden_origin_order > 0 or (np.isfinite(gm_all).sum() < MAX_RANGE_TESTS
                                          and not (stable_or_undecided(full) if stable is None else stable)):
        try:  # an unstable loop: is any gain k > 0 stable? (one exact test per interval between crossing gains)
            ranges = gain_ranges(full, gm_all, tail)
        except (AnalysisError, ModelError) as exc:
            notes.append(f"the loop is not closed-loop stable; the gains k > 0 with k L stable are not decided ({exc})")
        else:
            why = (f" (C and G cancel s^{full.hidden_origin_order:g} at s = 0: a mode no gain moves)"
                   if full.hidden_origin_order > 0 else "")
            notes.append("the loop is not closed-loop stable; gains k > 0 with k L stable: "
                         + format_ranges(ranges, tail) + why)
    if real_axis:
        gm, w_pc = math.nan, None   # -180 deg on whole bands: a continuum of critical gains, no one margin
    if hidden or (ranges == [] and tail is None):  # no gain stabilises: a gain margin would be a claim
        gm, w_pc = math.nan, None
        notes.append("gain margin: none (NaN): k L is unstable for every gain k > 0, so no gain change reaches "
                     "stability and no margin to instability exists")
    gm_db = math.nan if gm != gm else (
        20.0 * math.log10(gm) if gm not in (0.0, math.inf) else (math.inf if gm == math.inf else -math.inf))
    return Margins(
        gm_abs=gm, gm_db=gm_db, wpc_rad_s=w_pc, pm_deg=pm, wgc_rad_s=w_gc, ms=ms, wms_rad_s=wms,
        delay_margin_s=dm,
        gain_crossovers_rad_s=tuple(float(w) for w in wgc), pm_deg_all=tuple(float(p) for p in pm_all),
        phase_crossovers_rad_s=tuple(float(w) for w in wpc), gm_abs_all=tuple(float(g) for g in gm_all),
        method=method, notes=tuple(notes),
    ), tail


@blas_single_threaded  # the cell method's (deg+1)^2 products: 2 spinning BLAS threads cost 40x on a busy machine
def stable_gain_ranges(loop: FractionalTF) -> list[tuple[float, float]]:
    """The gains ``k > 0`` for which ``k L`` is closed-loop stable, as open intervals ``(lo, hi)``.

    This is what a gain margin means; on a loop stable at k = 1 the interval holding 1 is
    ``(10^(gm_decrease_db/20), 10^(gm_increase_db/20))``. With dead time the intervals stop at
    the largest gain the phase-crossover search covers (an upper end there is a search limit).

    >>> from autotune.models import FractionalTF
    >>> [(lo, round(hi, 9)) for lo, hi in stable_gain_ranges(FractionalTF.parse("1/((s+1)^3)"))]
    [(0.0, 8.0)]
    """
    m, tail = _margins(loop, sensitivity=False)
    return gain_ranges(loop, m.gm_abs_all, tail)
