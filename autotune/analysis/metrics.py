"""Performance metrics of closed-loop step responses, named as problem files use them.

- ``ise_setpoint``, ``ise_load``: ISE over 0..inf, exact by Parseval,
  ``ISE = (1/pi) int_0^inf |E(jw)|^2 dw`` (``inf`` when the error decays too slowly,
  e.g. FO-PI with lam <= 1/2 for a setpoint step).
- From a sampled response over a stated horizon (``horizon_s``): IAE, ITAE, ITSE, ISE,
  overshoot, rise time (10-90 %), settling time (2 % band), peak |u| and total variation of u.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from autotune.analysis.lazy_scipy import integration_warning, quad   # scipy.integrate on first use

from autotune.analysis.frequency import analysis_band
from autotune.analysis.power_tails import tail_slope
from autotune.analysis.step_bound import resolves_without_grid
from autotune.errors import AccuracyWarning, AnalysisError
from autotune.analysis.timeresp import (GROWTH_NOTE, STEP_LIMIT, UNSTABLE_NOTE, TimeResponse, _signals, check_steps,
                                        fastest_mode_rad_s, step_resolves)
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF
from autotune.models.quasipolynomial import QuasiPolynomial


_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)
#: the search's ISE starts from this many 12-point panels per decade of w (split where they disagree)
ISE_PANELS_PER_DECADE = 1


def ise_parseval(plant: FractionalTF, controller: FOPID, which: str = "setpoint", fast: bool = False) -> float:
    """ISE over 0..inf of the error for a unit step ``which``, by Parseval (exact to ~1e-12).

    Integrates ``|E(j e^x)|^2 e^x`` over ``x = log w`` between the frequencies where the
    integrand follows its power laws, adding the power-law tails analytically. ``fast``:
    composite 12-point Gauss-Legendre on panels of log w, split where halves and whole
    disagree (vectorized, ~1e-11 relative, a few ms), for use inside optimizers.
    """
    c_tf = controller.tf()
    loop = c_tf.series(plant)
    sig = _signals(c_tf, plant, which)
    num, q = sig.e, loop.den + loop.num
    if num.is_zero:  # the error is identically zero (e.g. the load response of a zero plant)
        return 0.0
    # scale numerator and denominator to unit largest coefficient: a tiny plant gain (1e-300) must not
    # underflow the integrand; the exact factor is put back at the end (it may round to 0: ISE < 1e-308)
    c_num, c_q = max(abs(t.coef) for t in num.terms), max(abs(t.coef) for t in q.terms)
    factor = (c_num / c_q) ** 2
    num, q = (QuasiPolynomial.from_terms((t.coef / c, t.order, t.delay_s) for t in x.terms) for x, c in
              ((num, c_num), (q, c_q)))

    def g_exact(x):
        w = np.exp(x)
        with np.errstate(all="ignore"):
            e = num.at_jw(w) / (1j * w * q.at_jw(w))
            return np.abs(e) ** 2 * w

    # the search's integrand shares the powers w^a of num and Q (the same values to rounding); the certificate
    # keeps the term-by-term evaluation
    g = (_shared_power_integrand(num, q) or g_exact) if fast else g_exact

    lo, hi = analysis_band(num.without_delay(), q.without_delay(), extra=[1.0])
    tiny = min(abs(t.coef) for x in (num, q) for t in x.terms)  # after scaling: largest |coefficient| is 1
    if tiny < 1e-250:  # a corner frequency the band finder cannot see (e.g. a 1e-320 gain): never a wrong inf
        raise AnalysisError(f"ISE ({which}) by Parseval: the error's coefficients span more than 250 decades "
                            f"(smallest relative {tiny:.3g}), beyond what double precision can integrate")
    if not (1e-250 < lo and hi < 1e250):  # exp(+-10) beyond and the squares must stay representable
        raise AnalysisError(f"ISE ({which}) by Parseval: the loop has a corner frequency near "
                            f"{lo if lo <= 1e-250 else hi:.3g} rad/s, outside the range double precision can integrate")
    # power-law slopes of the integrand at both ends (log-log), from two points a decade apart
    x_lo, k_lo = tail_slope(g, math.log(lo), -1.0, which)
    x_hi, k_hi = tail_slope(g, math.log(hi), +1.0, which)
    if k_lo <= 1e-9 or k_hi >= -1e-9:
        return math.inf
    tails = g(x_lo) / k_lo - g(x_hi) / k_hi
    if fast:
        return factor * (_split_panels(g, x_lo, x_hi, 1e-11, per_decade=ISE_PANELS_PER_DECADE) + tails) / math.pi
    # the certificate: adaptive 20-point Gauss-Legendre (nodes independent of the search's 12-point rule) to
    # CERTIFY_REL_TOL; quad (below) only where that does not converge within its panel budget
    total, err, ok = _adaptive_gl(g, x_lo, x_hi, CERTIFY_REL_TOL, _GL20, MAX_CERTIFY_PANELS)
    if ok and math.isfinite(total) and err <= 1e-10 * abs(total):
        return factor * (total + tails) / math.pi
    pts = np.unique(np.log(np.concatenate([[lo * 1e-3, hi * 1e3], np.geomspace(lo, hi, 12)])))
    pts = np.clip(pts, x_lo, x_hi)
    # absolute target from a cheap estimate: a panel where the integrand is negligible need not
    # reach 1e-13 of itself (that is what made quad warn about round-off on delayed loops)
    rough = abs(ise_parseval(plant, controller, which, fast=True)) / max(factor, 1e-300) * math.pi
    total, err, flagged = 0.0, 0.0, False
    for a, b in zip(np.concatenate([[x_lo], pts]), np.concatenate([pts, [x_hi]])):
        if b > a:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", integration_warning())
                out = quad(g, a, b, epsabs=1e-14 * rough, epsrel=1e-13, limit=400, full_output=1)
            total += out[0]
            err += out[1]
            flagged |= len(out) > 3  # quad's message: its error estimate is not trustworthy
    value = (total + tails) / math.pi
    if not math.isfinite(value):
        raise AnalysisError(f"ISE ({which}) by Parseval: the quadrature gave {value} (the error spectrum "
                            "over/underflows in double precision)")
    if flagged or err > 1e-10 * abs(total):
        warnings.warn(f"ise_{which} by Parseval is certified to {err / max(abs(total), 1e-300):.1g} relative "
                      f"(quadrature error estimate {err / math.pi:.2g}), not the 1e-12 target", AccuracyWarning,
                      stacklevel=2)
    return factor * value


def _shared_power_integrand(num: QuasiPolynomial, q: QuasiPolynomial):
    """``x -> |num(j w) / (j w q(j w))|^2 w`` at ``w = e^x`` with each distinct power ``w^a`` computed once
    for both (delay-free num and q; None otherwise): two real matrix-vector products per part."""
    if num.has_delay or q.has_delay:
        return None
    orders = np.array(sorted({t.order for t in num.terms} | {t.order for t in q.terms}))
    col = {a: i for i, a in enumerate(orders.tolist())}

    def parts(qp):
        idx = np.array([col[t.order] for t in qp.terms], dtype=np.intp)
        unit = np.exp(1j * (np.array([t.order for t in qp.terms]) * np.pi / 2 - 0.0))
        c = np.array([t.coef for t in qp.terms]) * unit
        return idx, np.ascontiguousarray(c.real), np.ascontiguousarray(c.imag)

    (i_n, re_n, im_n), (i_q, re_q, im_q) = parts(num), parts(q)

    def g(x):
        w = np.exp(np.asarray(x, dtype=float))
        with np.errstate(all="ignore"):
            pw = np.power(w[..., None], orders)
            pn, pq = pw[..., i_n], pw[..., i_q]   # only the powers each one has (no inf * 0 from absent terms)
            vn = (pn @ re_n) + 1j * (pn @ im_n)
            vq = (pq @ re_q) + 1j * (pq @ im_q)
            e = vn / (1j * w * vq)
            return np.abs(e) ** 2 * w

    return g


def _split_panels(g, x_lo: float, x_hi: float, rel_tol: float, rounds: int = 50, per_decade: float = 4,
                  rule=None) -> float:
    """The integral of g over [x_lo, x_hi]: Gauss-Legendre panels (12 points unless ``rule``; ``per_decade`` to
    start), each split while its halves disagree with it by more than ``rel_tol`` of the running total (at
    most ``rounds`` times, :func:`refine_panels`' budget of panels)."""
    edges = np.linspace(x_lo, x_hi, max(int(per_decade * (x_hi - x_lo) / math.log(10)), 8) + 1)
    a, b = edges[:-1], edges[1:]
    return refine_panels(g, a, b, _gl_panels(g, a, b, rule), rel_tol, rule, rounds)


#: the panels :func:`refine_panels` evaluates at most (its splits stop there; ~240,000 integrand values): a
#: resonance of damping 2.5e-4 needs ~2 panels a round for ~12 rounds; ten rounds at most (the limit until
#: 2026-12-25) left 1e-5 of the ISE out on -31.6 (s^2 + 1) / (s (s + 1)) under 5 + 6/s (closed-loop poles
#: -0.00025 +- 1.0029j, found by the ISE property) and 38 % at gain 300, while a noisy integrand could double its
#: panels ten times
REFINE_MAX_PANELS = 20_000


def refine_panels(g, a: np.ndarray, b: np.ndarray, whole: np.ndarray, rel_tol: float, rule=None, rounds: int = 50,
                  scale: float = 0.0) -> float:
    """The integral of g over the panels [a_i, b_i] whose Gauss-Legendre values are ``whole``: each split while
    its halves disagree with it by more than ``rel_tol`` of ``scale`` plus the running total (at most ``rounds``
    times and REFINE_MAX_PANELS panels in all; a NaN panel is split to the last round, then counted)."""
    total, last, used = 0.0, None, 0
    for _ in range(rounds):  # split the panels whose halves disagree with the whole
        if last is not None and used + 2 * a.size > REFINE_MAX_PANELS:
            break
        mid = 0.5 * (a + b)
        left, right = _gl_panels(g, a, mid, rule), _gl_panels(g, mid, b, rule)
        used += 2 * a.size
        halves = left + right
        tol = rel_tol * max(scale + abs(total) + float(np.sum(np.abs(halves))), 1e-300)
        bad = ~(np.abs(halves - whole) <= tol)
        total += float(np.sum(halves[~bad]))
        if not bad.any():
            return total
        last = halves[bad]
        a, b = np.concatenate([a[bad], mid[bad]]), np.concatenate([mid[bad], b[bad]])
        whole = np.concatenate([left[bad], right[bad]])
    return total + float(np.sum(last))


def _gl_panels(g, a: np.ndarray, b: np.ndarray, rule=None) -> np.ndarray:
    """Gauss-Legendre integral of g on each panel [a_i, b_i] (one vectorized call; 12 points unless ``rule``)."""
    gx, gw = (_GL_X, _GL_W) if rule is None else rule
    nodes = 0.5 * (b - a)[:, None] * gx[None, :] + 0.5 * (a + b)[:, None]
    return np.sum(0.5 * (b - a)[:, None] * gw[None, :] * g(nodes.ravel()).reshape(nodes.shape), axis=1)


#: the certificate's ISE quadrature: each panel's halves agree with it to this, relative to the total
CERTIFY_REL_TOL = 1e-13
#: at most this many panels are evaluated (checked before each round); beyond, scipy's quad decides
MAX_CERTIFY_PANELS = 20000
_GL20 = np.polynomial.legendre.leggauss(20)


def _adaptive_gl(g, x_lo: float, x_hi: float, rel_tol: float, rule, max_panels: int) -> tuple[float, float, bool]:
    """``(integral, error estimate, converged)`` of g over [x_lo, x_hi]: quarter-decade panels, each split
    while its two halves disagree with it by more than ``rel_tol`` of the running total; the estimate is the
    sum of the accepted panels' disagreements. Bounded: at most ``max_panels`` panel evaluations."""
    edges = np.linspace(x_lo, x_hi, max(int(4 * (x_hi - x_lo) / math.log(10)), 8) + 1)
    a, b = edges[:-1], edges[1:]
    whole = _gl_panels(g, a, b, rule)
    total, err, used = 0.0, 0.0, a.size
    while used + 2 * a.size <= max_panels:
        mid = 0.5 * (a + b)
        left, right = _gl_panels(g, a, mid, rule), _gl_panels(g, mid, b, rule)
        used += 2 * a.size
        halves = left + right
        diff = np.abs(halves - whole)
        if not np.all(np.isfinite(diff)):
            return math.nan, math.inf, False
        bad = diff > rel_tol * max(abs(total) + float(np.sum(np.abs(halves))), 1e-300)
        total += float(np.sum(halves[~bad]))
        err += float(np.sum(diff[~bad]))
        if not bad.any():
            return total, err, True
        a, b = np.concatenate([a[bad], mid[bad]]), np.concatenate([mid[bad], b[bad]])
        whole = np.concatenate([left[bad], right[bad]])
    return total, math.inf, False


@dataclass(frozen=True)
class ResponseMetrics:
    """Metrics of one sampled step response over ``horizon_s`` (time weights in seconds)."""

    input: str
    horizon_s: float
    iae: float
    ise: float
    itae: float
    itse: float
    overshoot_pct: float
    rise_time_s: float
    settling_time_s: float
    u_peak: float
    u_tv: float
    method: str

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _trapz(y, t):
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def response_metrics(resp: TimeResponse) -> ResponseMetrics:
    """Integral and shape metrics of a step response, over its own horizon.

    Refuses (``AnalysisError``) a response whose step does not resolve the loop's fastest mode
    (``resp.fastest_mode_rad_s``, see :data:`STEP_LIMIT`: sampled metrics would be wrong, e.g. a
    false 66 % overshoot) and one that grows without bound (an unstable loop has no step metrics).
    """
    t, e, y, u = resp.t_s, resp.e, resp.y, resp.u
    if any(note.startswith(GROWTH_NOTE) for note in resp.notes):
        raise AnalysisError("the response grows without bound (an unstable loop): no step-response metrics")
    if any(note.startswith(UNSTABLE_NOTE) for note in resp.notes):
        raise AnalysisError("the closed loop is not stable: no step-response metrics")
    w_fast = resp.fastest_mode_rad_s
    if w_fast is not None and t.size > 1 and not step_resolves(float(t[1] - t[0]), w_fast):
        raise AnalysisError(
            f"the response's step {t[1] - t[0]:g} s does not resolve the loop's fastest closed-loop mode "
            f"(~{w_fast:.3g} rad/s; dt * w must be <= {STEP_LIMIT:g}): its sampled metrics would be wrong; "
            "loop_metrics refines the step")
    final = 1.0 if resp.input == "setpoint" else 0.0
    iae, ise = _trapz(np.abs(e), t), _trapz(e * e, t)
    itae, itse = _trapz(t * np.abs(e), t), _trapz(t * e * e, t)
    if resp.input == "setpoint":
        overshoot = max(0.0, 100.0 * (float(y.max()) - final) / final)
        above10 = np.nonzero(y >= 0.1)[0]
        above90 = np.nonzero(y >= 0.9)[0]
        rise = float(t[above90[0]] - t[above10[0]]) if above10.size and above90.size else math.inf
        band = 0.02
    else:
        overshoot = math.nan
        rise = math.nan
        band = 0.02 * max(float(np.abs(y).max()), 1e-300)
    outside = np.nonzero(np.abs(y - final) > (band if resp.input != "setpoint" else 0.02 * final))[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = math.inf  # not settled within the horizon
    else:
        settling = float(t[outside[-1] + 1])
    return ResponseMetrics(
        resp.input, resp.horizon_s, iae, ise, itae, itse, overshoot, rise, settling,
        response_peak(resp, u), float(np.sum(np.abs(np.diff(u)))), resp.method,
    )


def peak_abs(x: np.ndarray, dt_s: float | None = None, kink_period_s: float | None = None, first: int = 0) -> float:
    """``max |x|`` of a signal sampled at step ``dt_s`` (``x[0]`` at t = ``first * dt_s``): the largest sample,
    refined by the parabola through it and its neighbours where the signal is smooth (so a coarse grid does not
    miss the peak by O(h)).

    A loop with dead time has kinks (a derivative jumps) at the multiples of it (``kink_period_s``), and its
    peak |u| often sits on one (u = Kp + Ki t^lam until y moves at t = tau). A parabola across a kink is not the
    signal: on 1/(s + 4) e^{-0.01 s} under 10.68 + 20/s^0.909 it put 11.0013 for the exact u(tau) = 10.99778 at
    1 ms. So no parabola spans a kink: on a sample, that sample (or a one-sided parabola whose vertex lies
    beside it); between two samples, the higher of the two sides' parabolas extrapolated to it (each O(dt^3)
    off where the side is smooth; a side that is not, e.g. Ki t^lam next to t = 0, errs low), never below the
    largest sample.

    t = 0 is such a point for every signal (u jumps to Kp e(0+), and a FO-PI's Ki t^lam has an unbounded slope
    there): a parabola through the sample at t = 0 put 5.00799 for the exact 4.99905 (at 1.347 ms) of
    5.62/(s + 4) under 4.89 + 20/s^0.651 at 1 ms. A kink on a neighbour sample leaves the parabola of the other
    side, its vertex between the largest sample and the next (else the largest sample)."""
    a = np.abs(np.asarray(x, dtype=float))
    i = int(np.argmax(a))
    n = len(a)
    kinks = [-float(first)] if first == 0 else []     # t = 0, in sample units
    ratio = None
    if kink_period_s is not None and dt_s is not None and kink_period_s > 0 and n > 2:
        ratio = kink_period_s / dt_s                   # kinks at k * ratio - first in units of samples, k >= 1
        k = max(round((i + first) / ratio), 1)
        kinks += [j * ratio - first for j in (k - 1, k, k + 1) if j >= 1]
    near = [p for p in kinks if abs(p - i) < 1.0 - 1e-6]
    if near and ratio is not None:
        return float(_at_kink(a, i, near[0], ratio))
    left, right = (any(abs(p - (i + d)) <= 1e-6 for p in kinks) for d in (-1, 1))
    if 0 < i < n - 1 and not (left or right):
        return float(_parabola_peak(a, i - 1) or a[i])
    if left != right:        # a kink on the sample before (after): the parabola of the side away from it
        return _beside(a, i, left=not left, right=not right)
    return float(a[i])


def _beside(a: np.ndarray, i: int, left: bool, right: bool) -> float:
    """The largest sample i, or the vertex of the parabola on its left (samples i-2..i, vertex in [i-1, i]) or its
    right (i..i+2, vertex in [i, i+1]) where that side is smooth (no kink inside), whichever is higher."""
    sides = (([_parabola_peak(a, i - 2, (i - 1, i))] if left else [])
             + ([_parabola_peak(a, i, (i, i + 1))] if right else []))
    return float(max([a[i]] + [v for v in sides if v is not None]))


def _parabola_peak(a: np.ndarray, j: int, within: tuple[float, float] | None = None) -> float | None:
    """The vertex value of the parabola through samples j, j+1, j+2 when it is a maximum (and, given
    ``within = (lo, hi)`` in sample units, only when the vertex lies there)."""
    if j < 0 or j + 2 >= len(a):
        return None
    lo, mid, hi = a[j], a[j + 1], a[j + 2]
    den = lo - 2 * mid + hi
    if not den < 0:
        return None
    offset = 0.5 * (lo - hi) / den                    # the vertex at j + 1 + offset
    if within is not None and not within[0] <= j + 1 + offset <= within[1]:
        return None
    return float(mid - 0.125 * (hi - lo) ** 2 / den)


def _at_kink(a: np.ndarray, i: int, p: float, ratio: float) -> float:
    """The peak near the largest sample i when a kink lies at p (sample units, |p - i| < 1; the kinks
    ``ratio`` samples apart), from each side's samples up to the next kink."""
    n = len(a)
    if abs(p - i) <= 1e-6:                            # on the sample: it, or a smooth side's own vertex beside it
        return _beside(a, i, left=True, right=True)
    lo = int(math.floor(p))                           # between samples lo and lo + 1
    left = a[max(lo - 2, int(math.ceil(p - ratio - 1e-9)), 0):lo + 1][::-1]   # back to the kink before (or t = 0)
    right = a[lo + 1:min(lo + 4, int(math.floor(p + ratio + 1e-9)) + 1, n)]  # on to the next
    ends = [_extrapolated(side, d) for side, d in ((left, p - lo), (right, lo + 1 - p)) if len(side) >= 2]
    return max([a[i]] + ends)


def _extrapolated(side: np.ndarray, d: float) -> float:
    """The polynomial through the samples ``side`` (nearest first, at 0, -1, -2) at ``d`` (0 < d < 1) beyond the
    nearest: a line through two, a parabola through three (error O(dt^3) on a smooth side)."""
    if len(side) >= 3:
        f0, f1, f2 = side[:3]
        return float(f0 + d * (f0 - f1) + 0.5 * d * (d + 1.0) * (f0 - 2.0 * f1 + f2))
    return float(side[0] + d * (side[0] - side[1]))


def response_peak(resp: TimeResponse, x: np.ndarray) -> float:
    """:func:`peak_abs` of one signal of ``resp`` (its step and its kinks)."""
    t = resp.t_s
    return peak_abs(x, float(t[1] - t[0]) if t.size > 1 else None, resp.kink_period_s)


#: the search's peak |u| refines the first ``PEAK_WINDOW_STEPS`` steps of its grid by ``PEAK_REFINE`` (a
#: fine stepping run over that window): high-gain designs peak there, within a step or less of t = 0
PEAK_WINDOW_STEPS = 4
PEAK_REFINE = 16


def search_peak_abs(plant: FractionalTF, controller: FOPID, resp: TimeResponse) -> float:
    """An estimate of ``sup |u|`` from a stepping response ``resp`` that errs high, not low (for ``<=`` limits).

    The stepping mode is least accurate, and its samples coarsest relative to the signal, in its first
    steps: ``u`` starts at ``Kp e(0+)`` and moves like ``Ki t^lam`` while the fast modes settle, so on
    high-gain designs the peak sits inside the first step and the samples miss it by up to 1.5 %. Here:

    - on ``[0, h_f]`` (``h_f = h / PEAK_REFINE``) the bound ``|u(t)| <= (|Kp| + |Ki| t^lam / Gamma(1 + lam))
      max |e|`` (``u = Kp e + Ki I^lam e`` and ``|I^lam e| <= I^lam |e|``), with ``max |e|`` from the fine
      samples at both ends plus their difference;
    - on ``[h_f, W h]`` (``W = PEAK_WINDOW_STEPS``, two more when the coarse peak is the W-th sample)
      the fine run's peak plus its error estimate (the fine-coarse discrepancy over the window divided by
      ``PEAK_REFINE - 1``: the scheme is at least first order there);
    - beyond, the coarse samples (parabola-refined, as :func:`peak_abs`); the error there is that of a
      second-order scheme on a smooth signal (~1e-5 relative on the seed problem), below the search's
      back-off.
    """
    if resp.input == "custom":
        return response_peak(resp, resp.u)
    return _refined_peak(plant, controller, resp.input, resp.t_s, resp.u)


def _refined_peak(plant: FractionalTF, controller: FOPID, which: str, t: np.ndarray, u: np.ndarray,
                  fine_runs: dict | None = None) -> float:
    """:func:`search_peak_abs` of the stepping samples ``u`` on the uniform grid ``t``. ``fine_runs``: the fine runs
    already made for this loop and step, by window length (the windows of one search share them: a run depends
    on its own grid only)."""
    return max(peak_parts(plant, controller, which, t, u, fine_runs))


def peak_parts(plant: FractionalTF, controller: FOPID, which: str, t: np.ndarray, u: np.ndarray,
               fine_runs: dict | None = None, coarse_only: bool = False) -> tuple[float | None, float]:
    """``(early, late)``: :func:`_refined_peak`'s first two parts (the bound on the first fine step and the fine
    window's peak) and its third (the coarse samples' peak past the fine window, 0 where there are none); the peak
    is the larger. ``coarse_only``: ``(None, late)``, without the fine run."""
    from autotune.analysis.stepping import stepping_linear

    n = len(u) - 1
    if n < 2:
        return peak_abs(u), 0.0
    h = float(t[1] - t[0])
    tau = plant.split_delay()[2] or None
    i_top = int(np.argmax(np.abs(u)))
    w = min(max(PEAK_WINDOW_STEPS, i_top + 2 if i_top <= PEAK_WINDOW_STEPS else 0), n)
    late = float(peak_abs(u[w:], h, tau, first=w)) if n > w else 0.0
    if coarse_only:
        return None, late
    m = PEAK_REFINE
    tf = np.arange(w * m + 1) * (h / m)   # finer than resp's grid, which resolves the loop's fastest mode
    run = None if fine_runs is None else fine_runs.get(w)
    if run is None:
        with np.errstate(over="ignore", invalid="ignore"):
            run = stepping_linear(plant, controller, which, tf)
        if fine_runs is not None:
            fine_runs[w] = run
    _, uf, ef, _ = run
    if not (np.all(np.isfinite(uf)) and np.all(np.isfinite(ef))):
        return peak_abs(u, h, tau), 0.0   # a response that overflows has no peak to refine (an unstable loop)
    common = min(len(uf[::m]), w + 1)
    disc = float(np.max(np.abs(uf[::m][:common] - u[:common])))
    allowance = disc / (m - 1)
    e_max = max(abs(float(ef[0])), abs(float(ef[1]))) + abs(float(ef[1] - ef[0]))
    kp, ki, lam = abs(controller.kp), abs(controller.ki), controller.lam
    first = (kp + (ki * float(tf[1]) ** lam / math.gamma(1.0 + lam) if ki else 0.0)) * e_max
    if controller.kd:   # the PI bound lacks the derivative's part at t = 0 (Kd e(0+)/tf for a filtered integer one)
        first = max(first + abs(float(uf[0]) - controller.kp * float(ef[0])), abs(float(uf[0])))
    window = peak_abs(uf[1:], h / m, tau, first=1) + allowance
    return float(max(first, window)), late


@dataclass(frozen=True)
class LoopMetrics:
    """The named metrics of a design: ISE exact over 0..inf, the rest over ``horizon_s``."""

    ise_setpoint: float
    ise_load: float
    setpoint: ResponseMetrics
    load: ResponseMetrics

    def named(self) -> dict[str, float]:
        """Values by the names problem files use (see ``autotune.problem.METRICS``)."""
        s, l = self.setpoint, self.load
        return {
            "ise_setpoint": self.ise_setpoint, "ise_load": self.ise_load,
            "iae_setpoint": s.iae, "iae_load": l.iae, "itae_setpoint": s.itae, "itae_load": l.itae,
            "itse_setpoint": s.itse, "itse_load": l.itse,
            "u_peak_setpoint": s.u_peak, "u_peak_load": l.u_peak,
            "u_tv_setpoint": s.u_tv, "u_tv_load": l.u_tv,
            "overshoot_pct": s.overshoot_pct, "rise_time_s": s.rise_time_s, "settling_time_s": s.settling_time_s,
        }

    def as_dict(self) -> dict:
        out = self.named()
        out["horizon_s"] = self.setpoint.horizon_s
        out["ise_horizon_s"] = math.inf
        out["method"] = self.setpoint.method
        return out


#: loop_metrics refines the step to resolve the loop's fastest mode, up to this many steps per response
#: (~10 s and ~0.8 GB for the stepping mode)
MAX_METRIC_STEPS = 2_000_000
#: the same for fractional-order plants, whose responses (reference mode) and stepping kernels need an
#: inverse Laplace transform per sample (~0.1 ms each): ~20 s
MAX_METRIC_STEPS_FO = 200_000


def metric_step_s(plant: FractionalTF, controller: FOPID, horizon_s: float, dt_s: float) -> float:
    """The step for sampled metrics over ``horizon_s``: ``dt_s``, or finer where the loop's fastest
    closed-loop mode needs it (``dt * w_fast <= STEP_LIMIT``), always a divisor of ``horizon_s``.
    Raises ``AnalysisError`` when that takes more than ``MAX_METRIC_STEPS`` steps (``MAX_METRIC_STEPS_FO``
    for fractional-order plants), checked before any work."""
    for name, v in (("horizon_s", horizon_s), ("dt_s", dt_s)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise AnalysisError(f"{name} must be a finite number > 0, got {v!r}")
    check_steps(horizon_s / dt_s, f"the time-domain metrics over horizon_s = {horizon_s:g} s with dt {dt_s:g} s",
                "shorten the horizon ([evaluation] horizon_s, --horizon)")
    if resolves_without_grid(plant, controller, dt_s, STEP_LIMIT):   # the grid's answer, proved by a bound
        h = dt_s
    else:
        w_fast = fastest_mode_rad_s(plant, controller)
        if not math.isfinite(w_fast):
            raise AnalysisError(
                "the loop's fastest closed-loop mode has no finite bound (|L(jw) - L(inf)| does not fall below 1/2 "
                "within the analysis band): no time step resolves it")
        h = dt_s if step_resolves(dt_s, w_fast) else STEP_LIMIT / w_fast
    n = math.ceil(horizon_s / h * (1 - 1e-12))
    cap = MAX_METRIC_STEPS if plant.is_integer_order else MAX_METRIC_STEPS_FO
    if n > cap:
        raise AnalysisError(
            f"the loop's fastest closed-loop mode (~{fastest_mode_rad_s(plant, controller):.3g} rad/s) needs "
            f"{n:.3g} steps of {h:.3g} s over the metrics' horizon {horizon_s:g} s; the limit is {cap:.3g} steps: "
            "shorten the horizon")
    return horizon_s / n


def loop_metrics(plant: FractionalTF, controller: FOPID, horizon_s: float = 20.0, dt_s: float = 1e-3,
                 method: str = "auto") -> LoopMetrics:
    """ISE by Parseval and the response metrics of the setpoint and load steps, on a grid of step
    :func:`metric_step_s` (``dt_s`` unless the loop is too fast for it)."""
    from autotune.analysis.simulate import simulate

    h = metric_step_s(plant, controller, horizon_s, dt_s)
    sp = simulate(plant, controller, "setpoint", horizon_s, h, method)
    ld = simulate(plant, controller, "load", horizon_s, h, method)
    return LoopMetrics(ise_parseval(plant, controller, "setpoint"), ise_parseval(plant, controller, "load"),
                       response_metrics(sp), response_metrics(ld))
