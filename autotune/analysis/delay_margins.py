"""Phase crossovers of loops with dead time, ``L = N0/D0 e^{-s tau}``: bounded work, honest listing.

The phase of L is ``theta(w) = arg(N0/D0)(jw) - w tau``. From the frequency ``w_p`` on, proved by
term dominance (:func:`_log_deviation`), ``|d arg(N0/D0)/dw| <= tau/2``, so theta falls at a rate in
``[tau/2, 3 tau/2]``: two zeros of ``Im L`` are at least ``2 pi/(3 tau)`` apart, and a grid of cells
narrower than that sees each as one sign change (exact listing; the cells refined to adjacent floats,
all at once, by :func:`refine_sign_changes`). Below
``w_p`` the grid takes 32 points per delay period (checked against MAX_DELAY_GRID before the work).
At most MAX_DELAY_CROSSINGS are listed; the rest are counted exactly from the phase and, where
``|N0/D0|`` is proved decreasing (``w >= w_m``), the two beside the last gain crossover are listed:
they hold the gain margins. Everything is worked in log w where powers could overflow.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.expsum import LOG_W_MAX
from autotune.analysis.frequency import log_grid
from autotune.analysis.axis_zeros import AXIS_TOL, axis_roots, relative_abs_at_log
from autotune.analysis.stability import arg_increment, log_tail_start
from autotune.errors import AnalysisError
from autotune.models.fractional_tf import FractionalTF
from autotune.models.quasipolynomial import QuasiPolynomial

#: Delay loops: phase crossovers are listed while |L| may still exceed this (GM < 40 dB);
#: if none is found above it, the search goes on down to DELAY_TAIL_GAIN_MIN.
DELAY_TAIL_GAIN = 1e-2
DELAY_TAIL_GAIN_MIN = 1e-8
#: Delay loops: at most this many phase crossovers are listed (the rest are counted, and the two
#: beside the last gain crossover, which hold the gain margins, are listed too).
MAX_DELAY_CROSSINGS = 10_000
#: Grid points resolving the delay's phase roll (below the slow-phase frequency, and in the band
#: of |L| near 1 for Ms); a larger need is an AnalysisError (crossovers) or a stated bound (Ms).
MAX_DELAY_GRID = 2_000_000


def _off_axis_singularities(x: np.ndarray, n0: QuasiPolynomial, d0: QuasiPolynomial) -> np.ndarray:
    """Mask of the log-frequencies ``x`` where neither N0 nor D0 vanishes on the axis (relative AXIS_TOL)."""
    if x.size == 0:
        return np.ones(0, bool)
    ok = relative_abs_at_log(d0, x) > AXIS_TOL
    if not n0.is_zero:
        ok &= relative_abs_at_log(n0, x) > AXIS_TOL
    return ok


def _tail_frequency(n0: QuasiPolynomial, d0: QuasiPolynomial, gain: float) -> float:
    """A frequency beyond which ``|N0/D0| < gain`` for good (strictly proper loops), found in log w."""
    x = log_tail_start(d0, n0, gain, 0.0)
    if x is None:
        raise AnalysisError(f"dead time: |L| stays above {gain:g} up to 1e300 rad/s (the loop gain decays too "
                            "slowly for its phase crossovers to be listed)")
    return math.exp(x)


def _log_deviation(q: QuasiPolynomial, x: np.ndarray) -> np.ndarray:
    """``delta(x)`` with ``|d log Q(j e^x)/dx - deg Q| <= delta`` (inf where the top term does not dominate).

    ``Q = c z^a (1 + e)``, ``x Q'/Q = (a + f)/(1 + e)`` with ``|e| <= E``, ``|f| <= F`` from the
    other terms, so the deviation is at most ``(F + a E)/(1 - E)``; E and F decrease with x, so
    a bound met at x holds beyond it. It bounds both ``d log|Q|/dx`` and ``d arg Q/dx``.
    """
    top = q.terms[0]
    if len(q.terms) == 1:
        return np.zeros(np.shape(x))
    c = np.array([abs(t.coef) for t in q.terms[1:]]) / abs(top.coef)
    a = np.array([t.order for t in q.terms[1:]])
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # inf: the top term does not dominate
        r = c[:, None] * np.exp((a[:, None] - top.order) * np.asarray(x)[None, :])
        e, f = r.sum(axis=0), (a[:, None] * r).sum(axis=0)
        return np.where(e < 1.0, (f + top.order * e) / (1.0 - e), np.inf)


def _first_true(ok_at, n: int, stride: int = 32) -> int | None:
    """The first index ``k < n`` with ``ok_at([k])`` true, for a predicate that stays true once true: every
    ``stride``-th index first, then the indices of the one stride that turns true."""
    idx = np.unique(np.concatenate([np.arange(0, n, stride), [n - 1]]))
    ok = ok_at(idx)
    if not ok.any():
        return None
    i = int(np.argmax(ok))
    if i == 0:
        return 0
    fine = np.arange(idx[i - 1] + 1, idx[i] + 1)
    return int(fine[int(np.argmax(ok_at(fine)))])


def _slow_frequencies(n0: QuasiPolynomial, d0: QuasiPolynomial, delay_s: float, w_lo: float) -> tuple[float, float]:
    """``(w_p, w_m)``: from ``w_p`` on ``|d arg(N0/D0)/dw| <= tau/2`` (so the phase of L falls at a rate
    in ``[tau/2, 3 tau/2]``), from ``w_m`` on ``|N0/D0|`` strictly decreases (inf if not proved below 1e300).

    Both are the first points of a 0.05-step grid in log w where the bound holds; the deviation bound
    decreases with w (:func:`_log_deviation`) and ``tau w / 2`` grows, so each test stays true once true
    and :func:`_first_true` finds the first point from a ~1/32 of the grid."""
    xs = np.arange(min(math.log(w_lo), 0.0) - 1.0, LOG_W_MAX, 0.05)
    dev = lambda k: _log_deviation(n0, xs[k]) + _log_deviation(d0, xs[k])
    k_p = _first_true(lambda k: dev(k) <= 0.5 * delay_s * np.exp(xs[k]), xs.size)
    k_m = _first_true(lambda k: dev(k) < d0.degree - n0.degree, xs.size)
    w_p = math.exp(xs[k_p]) if k_p is not None else math.inf
    w_m = math.exp(xs[k_m]) if k_m is not None else math.inf
    return w_p, w_m


def _sign_change_cells(im_fn, grid: np.ndarray, poles_w: np.ndarray):
    """``(a, b, signbit(f(a)))`` of the cells of ``grid`` where ``f = im_fn`` (Im L, or Im of the sweep of
    :func:`im_sweep`) changes sign; cells across an axis pole ``poles_w`` are skipped."""
    with np.errstate(over="ignore", invalid="ignore"):
        im = im_fn(grid)
    across = np.zeros(grid.size - 1, bool)
    for wp in poles_w:
        across |= (grid[:-1] < wp) & (grid[1:] > wp)
    i = np.nonzero((np.signbit(im[:-1]) != np.signbit(im[1:])) & ~across & np.isfinite(im[:-1]) & np.isfinite(im[1:]))[0]
    return grid[i], grid[i + 1], np.signbit(im[i])


def refine_sign_changes(f, a: np.ndarray, b: np.ndarray, sa: np.ndarray) -> np.ndarray:
    """A sign change of the vectorised real ``f`` in each cell ``[a, b]`` (``signbit f(a) = sa``, the other at
    b), to the last bit; returns the midpoints of the final cells of adjacent floats (as 64 halvings would).

    Each round evaluates ``f``, in one call for all cells, at four points of each cell: its false-position
    estimate ``x``, ``x -+ e`` with ``e`` the change of the estimate since the last round (at least two ulps),
    and the midpoint; the cell becomes the sub-cell of the first sign change. The straddle closes the cell
    on both sides of the root once the estimate converges (superlinearly: ~5-15 rounds), the midpoint halves
    it at least each round (at most 64 rounds, bounded work). ``a`` and ``b`` are not changed.
    """
    a, b = np.array(a, dtype=float), np.array(b, dtype=float)
    if a.size == 0:
        return a
    with np.errstate(over="ignore", invalid="ignore"):
        fv = f(np.concatenate([a, b]))
    fa, fb = fv[:a.size], fv[a.size:]
    x_last = np.full(a.size, np.nan)
    for _ in range(64):
        live = np.nonzero(b > np.nextafter(a, np.inf))[0]
        if live.size == 0:
            break
        al, bl, fal, fbl = a[live], b[live], fa[live], fb[live]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            x = (al * fbl - bl * fal) / (fbl - fal)
        mid = 0.5 * (al + bl)
        x = np.where((x > al) & (x < bl), x, mid)
        e = np.where(np.isfinite(x_last[live]), np.abs(x - x_last[live]), 0.125 * (bl - al))
        e = np.maximum(e, 2 * np.spacing(x))
        pts = np.sort(np.stack([np.maximum(x - e, al), x, np.minimum(x + e, bl), mid], axis=1), axis=1)
        with np.errstate(over="ignore", invalid="ignore"):
            fp = f(pts)
        w = np.concatenate([al[:, None], pts, bl[:, None]], axis=1)
        v = np.concatenate([fal[:, None], fp, fbl[:, None]], axis=1)
        j = np.argmax(np.signbit(v[:, 1:]) != sa[live, None], axis=1)  # the first point past a with the other sign
        rows = np.arange(live.size)
        a[live], b[live], fa[live], fb[live] = w[rows, j], w[rows, j + 1], v[rows, j], v[rows, j + 1]
        x_last[live] = x
    return 0.5 * (a + b)


def im_sweep(loop: FractionalTF, n0: QuasiPolynomial, d0: QuasiPolynomial, tau: float, poles_w: np.ndarray):
    """``(f, poles_left)``: ``f(w)`` has the sign changes of ``Im L(jw)`` at its phase crossovers and only
    there, ``poles_left`` the axis poles across which ``f`` still changes sign without a zero.

    A factor ``s^2 + w0^2`` of N0 or D0 is the real number ``w0^2 - w^2`` on the axis: it flips the sign of
    ``Im L`` at w0 without a crossing (L = 0 or inf there), so a crossing beside it shares a grid cell with
    the flip and the two cancel (the crossing at 1.7394 rad/s of (-s^2 - 3.0625) e^{-1.546875 s}/(s^3 + 5.5 s^2
    + 6.5625 s + 2.25) under 1.25 + 2.5/s, 0.6 % below its axis zero, was missed). ``f`` is ``Im`` of
    ``M0/P0 e^{-s tau}``, the loop with those factors divided out (:func:`deflate_axis_roots`): the same
    zeros of Im off the axis roots, no flips, and the phase the delay grid's spacing argument is about.
    Axis roots that are no such factor (fractional-order coincidences) stay, and cells across their poles
    are skipped."""
    from autotune.analysis.axis_factors import deflate_axis_roots

    m0, w_zero = deflate_axis_roots(n0) if not n0.is_zero else (n0, [])
    p0, w_pole = deflate_axis_roots(d0)
    if not w_zero and not w_pole:
        return (lambda w: np.imag(loop.freqresp(w))), poles_w
    left = np.array([w for w in poles_w if not any(abs(w - v) <= 1e-9 * max(v, 1.0) for v in w_pole)], dtype=float)

    def f(w):
        w = np.asarray(w, dtype=float)
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            return np.imag(m0.at_jw(w) * np.exp(-1j * w * tau) / p0.at_jw(w))
    return f, left


def _crossings_kept(loop: FractionalTF, w: np.ndarray, n0, d0) -> np.ndarray:
    """The zeros ``w`` of ``Im L`` that are phase crossovers: ``Re L <= 0``, off the axis singularities."""
    if w.size == 0:
        return w
    with np.errstate(over="ignore", invalid="ignore"):
        keep = np.real(loop.freqresp(w)) <= 0
    keep &= _off_axis_singularities(np.log(w), n0, d0)
    return w[keep]


def _grid_crossings(loop: FractionalTF, sweep, grid: np.ndarray, n0, d0) -> np.ndarray:
    """Zeros of ``Im L`` with ``Re L <= 0`` at the sign changes of the sweep ``(f, poles_left)`` of
    :func:`im_sweep` on ``grid``, refined to the last bit (:func:`refine_sign_changes`)."""
    f, poles_left = sweep
    a, b, sa = _sign_change_cells(f, grid, poles_left)
    return _crossings_kept(loop, refine_sign_changes(f, a, b, sa), n0, d0)


def phase_crossovers_delayed(loop: FractionalTF, n0, d0, delay_s: float, w_lo: float,
                             poles_w=None, wgc=None, notes: list[str] | None = None) -> tuple[np.ndarray, float, float]:
    """Phase crossovers of a delayed loop up to a tail frequency; returns (w, w_stop, tail_gain).

    Below ``w_p`` (:func:`_slow_frequencies`) the grid takes 32 points per period of the delay;
    from ``w_p`` on the phase of L falls at a rate in ``[tau/2, 3 tau/2]``, so two zeros of ``Im L``
    are at least ``2 pi / (3 tau)`` apart and a grid of cells 0.9 times that wide sees each as one sign
    change (exact listing). At most MAX_DELAY_CROSSINGS are listed: the others lie beyond the last
    listed one ``w_cut``, are counted exactly from the phase (``Delta arg N0 - Delta arg D0 - tau Delta w``,
    the delay-free increments exact) and said in ``notes``; when ``w_cut >= w_m`` (|L| decreasing)
    their |L| is below ``|L(w_cut)|``, so the only ones that can hold a GM are the two beside the last
    gain crossover, which are found and listed; the tail gain returned is then ``|L(w_cut)|``.
    Past ``w_m`` not proved: an AnalysisError. ``Im L`` changes sign through an axis pole or zero of L
    without a crossing: the grid sweeps :func:`im_sweep` (their factors ``s^2 + w0^2`` divided out), and
    the cell across a pole that is no such factor is skipped.
    """
    if poles_w is None:
        poles_w = axis_roots(d0)
    poles_w = np.asarray(poles_w, dtype=float)
    if not loop.is_strictly_proper:
        raise AnalysisError("a delayed loop must be strictly proper for its phase crossovers to be finite in number")
    tau = delay_s
    w_p, w_m = _slow_frequencies(n0, d0, tau, w_lo)
    h_slow = 0.9 * (2 * math.pi / 3) / tau
    near_poles = np.concatenate([poles_w * (1 - 1e-9), poles_w * (1 + 1e-9)])
    sweep = im_sweep(loop, n0, d0, tau, poles_w)
    f, poles_left = sweep

    gain, w_start = DELAY_TAIL_GAIN, 0.0
    while True:
        w_stop = _tail_frequency(n0, d0, gain)
        cells = []  # (a, b, signbit Im L(a)) below w_p, then above it: refined together in one call
        lo_end = min(w_p, w_stop)
        if lo_end > w_start:  # the phase of N0/D0 may turn fast here: 32 points per delay period
            n_lin = (lo_end - w_start) / ((math.pi / 16) / tau)
            if n_lin > MAX_DELAY_GRID:  # checked before the work
                raise AnalysisError(f"dead time: resolving the phase crossovers below {lo_end:.6g} rad/s needs "
                                    f"{n_lin:.3g} grid points (work limit {MAX_DELAY_GRID})")
            # from w_start itself: the last round ended there, and a crossing between it and this round's first
            # log-grid point was in neither (33.46 rad/s of e^{-0.01 s}/(s + 3.375) under 0.0508 + 7.125/s, past
            # the first round's end 33.12 and before 33.95, was missed)
            grid = np.unique(np.concatenate([log_grid(w_lo, lo_end, 80), np.linspace(w_start, lo_end, int(n_lin) + 2),
                                             near_poles]))
            grid = grid[(grid >= w_start) & (grid > 0) & (grid <= lo_end)]
            cells.append(_sign_change_cells(f, grid, poles_left))
        truncated = False
        if w_stop > w_p:  # monotone phase: each zero of Im L one sign change of a cell narrower than their gap
            a = max(w_p, w_start)
            room = MAX_DELAY_CROSSINGS + 1  # the cap is on these: every crossing below w_p is listed
            b = min(w_stop, a + room * 4 * math.pi / tau + h_slow)  # theta falls >= 2 pi per 4 pi/tau: >= room
            grid = np.unique(np.concatenate([np.linspace(a, b, int(math.ceil((b - a) / h_slow)) + 2), near_poles]))
            cells.append(_sign_change_cells(f, grid[(grid >= a) & (grid <= b)], poles_left))
        ca, cb, csa = (np.concatenate(c) for c in zip(*cells)) if cells else (np.empty(0),) * 3
        w = refine_sign_changes(f, ca, cb, csa.astype(bool))
        n_low = cells[0][0].size if lo_end > w_start else 0
        low = _crossings_kept(loop, w[:n_low], n0, d0)
        mono = _crossings_kept(loop, w[n_low:], n0, d0)
        if w_stop > w_p:
            mono = mono[mono > low.max()] if low.size else mono
            truncated = b < w_stop or mono.size > MAX_DELAY_CROSSINGS
        roots = np.unique(np.concatenate([low, mono]))
        if truncated:
            listed = np.unique(np.concatenate([low, np.sort(mono)[:MAX_DELAY_CROSSINGS]]))
            return _truncated(loop, n0, d0, tau, listed, w_stop, w_p, w_m, h_slow, sweep, wgc, notes)
        if roots.size or gain <= DELAY_TAIL_GAIN_MIN:
            if notes is not None:
                notes.append(f"dead time: phase crossovers listed up to {w_stop:.6g} rad/s; beyond it |L| < {gain:g}")
            return roots, w_stop, gain
        gain, w_start = gain * 1e-2, w_stop


def _count_text(n: float) -> str:
    """An exact count as an integer while a float holds it exactly, else 6 digits."""
    return f"{n:.0f}" if n < 2.0**53 else f"about {n:.6g}"


def _truncated(loop, n0, d0, tau, listed, w_stop, w_p, w_m, h_slow, sweep, wgc, notes):
    """:func:`phase_crossovers_delayed` past MAX_DELAY_CROSSINGS: count the rest, list the two that matter."""
    w_cut = float(listed[-1])
    if w_cut < max(w_m, w_p):
        raise AnalysisError(f"dead time: more than {MAX_DELAY_CROSSINGS} phase crossovers (work limit) below "
                            f"{w_m:.6g} rad/s, from which |L| is proved to decrease; the gain margin cannot be "
                            "chosen among them")
    d_theta = arg_increment(n0, w_cut, w_stop)[0] - arg_increment(d0, w_cut, w_stop)[0] - tau * (w_stop - w_cut)
    more = math.floor(-d_theta / (2 * math.pi))  # theta falls; a crossing each time it passes pi mod 2 pi
    l_cut = float(np.abs(loop.freqresp(w_cut)))
    extra = np.empty(0)
    wgc = np.asarray(wgc if wgc is not None else [], dtype=float)
    if l_cut > 1 and wgc.size and wgc.max() > w_cut:  # the last gain crossover: the crossings beside it hold the GMs
        w_g = float(wgc.max())
        a, b = max(w_cut, w_g - 4 * math.pi / tau - h_slow), min(w_stop, w_g + 4 * math.pi / tau + h_slow)
        near = _grid_crossings(loop, sweep, np.linspace(a, b, int(math.ceil((b - a) / h_slow)) + 2), n0, d0)
        near = near[near > w_cut]
        below, above = near[near < w_g], near[near > w_g]
        extra = np.concatenate([below[-1:], above[:1]])
    if notes is not None:
        notes.append(f"dead time: phase crossovers listed up to {w_cut:.6g} rad/s (the first {listed.size}, a work limit"
                     + (f", and the {extra.size} beside the last gain crossover {float(wgc.max()):.6g} rad/s"
                        if extra.size else "")
                     + f"); {_count_text(max(more - extra.size, 0))} more up to {w_stop:.12g} rad/s are not listed: |L| "
                     f"decreases from {w_m:.6g} rad/s on, so they have |L| < {l_cut:.6g} and hold no gain margin "
                     "closer to 1 than the listed ones")
    return np.unique(np.concatenate([listed, extra])), w_stop, l_cut
