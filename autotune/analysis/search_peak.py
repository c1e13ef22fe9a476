"""The search's peak |u| over a window proved to hold it: ``|u(t) - u_inf| <= M / sqrt(t)`` past the window.

A search evaluation needs ``sup |u|`` of the setpoint (or load) step over the problem's horizon. The stepping
run over the whole horizon (20 s at 5 ms: 4001 samples, FFT products) cost ~3.5 ms, though near the seed's
optimum the peak sits in the first 0.1 s and u is back near its final value within a second. Here the same
stepping scheme runs on a window ``[0, T]`` only (the same grid, kernels and samples: a causal scheme), ``T``
chosen from a tail bound that holds for every later t (:func:`tail_decay`), so the value is the whole
horizon's wherever the bound proves the tail lower, and the whole horizon is simulated where it cannot.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from autotune.analysis.frequency import analysis_band
from autotune.analysis.stability import characteristic
from autotune.analysis.metrics import (_refined_peak, _split_panels, metric_step_s, peak_parts, refine_panels,
                                       search_peak_abs)
from autotune.analysis.power_tails import tail_slopes
from autotune.errors import AnalysisError
from autotune.models.controllers import FOPID, loop
from autotune.models.fractional_tf import FractionalTF

#: the tail bound's ``M`` comes from a quadrature split to this relative accuracy, then raised by TAIL_MARGIN
TAIL_REL_TOL = 1e-4
TAIL_MARGIN = 1.05
#: the power-law tails beyond the band where the integrand's log-log slope is constant to this (then counted twice)
TAIL_SLOPE_TOL = 1e-2
_GL8 = np.polynomial.legendre.leggauss(8)
#: the first window of :func:`search_peak_u` has at least this many steps; each further one at least doubles
MIN_WINDOW_STEPS = 16


def search_peak_u(plant: FractionalTF, controller: FOPID, which: str, horizon_s: float, dt_s: float) -> float:
    """:func:`peak_window`'s peak."""
    return peak_window(plant, controller, which, horizon_s, dt_s)[0]


@functools.lru_cache(maxsize=8)   # the search's value and its gradient ask alike, one after the other (by content)
def peak_window(plant: FractionalTF, controller: FOPID, which: str, horizon_s: float,
                dt_s: float) -> tuple[float, int, float, int, bool]:
    """``(peak, n, h, i, late)``: the search's ``sup |u|`` over ``(0, horizon_s]`` (the value of
    :func:`search_peak_abs` on the stepping response of step ``h`` = :func:`metric_step_s`), simulating only a window
    ``[0, T = n h]`` proved to hold the peak (``n h`` the horizon where none is); ``i`` the step of the largest sample
    of |u| there, ``late`` whether the peak is the coarse samples' past the fine window, above the fine window's by
    more than 1e-6.

    Past ``T`` the tail bound of :func:`tail_decay` holds: ``|u(t) - u_inf| <= M / sqrt(t)`` (and, for an
    integer-order PI loop, the exponential bound of its modes, :mod:`autotune.analysis.modal_tail`). The window grows
    (at least doubling; from the bound at the lower bound ``|u(0+)|`` of the peak, or MIN_WINDOW_STEPS; 4x while
    |u| still rises at the window's end) until that bound at ``T`` is below the window's peak, which is then the
    answer (nothing later is higher). Where no bound is available (``M`` infinite: lam <= 1/2, a jump of u after
    t = 0, no final value; and no modes) or the window would reach the horizon, the whole horizon is simulated.
    The samples of a window are those of the whole horizon's run (a causal scheme on the same grid and kernels), so
    the value is the same as from ``simulate`` over the horizon. For a stable loop (the caller has checked: the
    bounds assume it).
    """
    from autotune.analysis.simulate import simulate
    from autotune.analysis.stepping import plant_kernels, stepping_linear

    h = metric_step_s(plant, controller, horizon_s, dt_s)
    n_all = int(round(horizon_s / h))
    tail = _Tail(plant, controller, which, n_all * h) if controller.kd == 0.0 else None
    n = n_all
    if tail is not None and tail.available:
        d0 = float(plant_kernels(plant, h, n_all)[1][0])   # the plant's direct feedthrough, kappa0_0
        kp = controller.kp
        u0 = abs(kp / (1.0 + d0 * kp)) * (1.0 if which == "setpoint" else abs(d0) if which == "load" else 1.0)
        n = _window_steps(u0, tail, h, n_all) or MIN_WINDOW_STEPS
    fine_runs: dict = {}   # the peak's fine runs over the first steps, shared by the windows
    while n < n_all:
        t = np.arange(n + 1) * h
        with np.errstate(over="ignore", invalid="ignore"):
            _, u, _, _ = stepping_linear(plant, controller, which, t, kernel_samples=n_all)
        if not np.all(np.isfinite(u)):
            break   # the whole run says what happens (an unstable loop: cut, with a note)
        early, late = peak_parts(plant, controller, which, t, u, fine_runs)
        peak = max(early, late)
        if tail.at(n * h) <= peak:
            return peak, n, h, int(np.argmax(np.abs(u))), late > (1.0 + 1e-6) * early
        if int(np.argmax(np.abs(u))) == n:   # |u| still rising at the window's end: its peak is later
            n = 4 * n
        else:
            n = max(_window_steps(peak, tail, h, n_all) or 4 * n, 2 * n)   # None: u not yet past u_inf
    resp = simulate(plant, controller, which, horizon_s, h, "stepping", stable=True)   # the caller has checked
    return search_peak_abs(plant, controller, resp), n_all, h, int(np.argmax(np.abs(resp.u))), False


def peak_gradient(plant: FractionalTF, controller: FOPID, which: str, horizon_s: float, dt_s: float,
                  moved: list[tuple[FOPID, float]]) -> np.ndarray | None:
    """Forward differences ``(peak(c_i) - peak(c)) / h_i`` of :func:`search_peak_u` for the designs ``c_i`` moved by
    ``h_i`` from ``controller`` (one parameter each): :func:`search_peak_abs`'s refined peak of each moved run, on
    the base design's grid (its step h) up to a few steps past the base's largest sample, where the peak moves by
    ~h_i (the derivative of the peak the value has: where a later local peak is as high within ~h_i, the value has
    a kink and this is its one-sided slope on the first). No new tail bound: that serves the value's proof, not its
    derivative. None when a moved run is not finite."""
    from autotune.analysis.metrics import PEAK_WINDOW_STEPS
    from autotune.analysis.stepping import stepping_linear

    base, n, h, i_top, late = peak_window(plant, controller, which, horizon_s, dt_s)
    n_all = int(round(horizon_s / h))
    m = min(max(i_top, PEAK_WINDOW_STEPS) + 3, n)
    t = np.arange(m + 1) * h
    out = np.empty(len(moved))
    for i, (c, step) in enumerate(moved):
        with np.errstate(over="ignore", invalid="ignore"):
            _, u, _, _ = stepping_linear(plant, c, which, t, kernel_samples=n_all)
        if not np.all(np.isfinite(u)):
            return None
        if late:   # the peak is the coarse samples' there too (a move of ~h_i cannot lift the fine window's 1e-6)
            out[i] = (peak_parts(plant, c, which, t, u, coarse_only=True)[1] - base) / step
        else:
            out[i] = (_refined_peak(plant, c, which, t, u) - base) / step
    return out if np.all(np.isfinite(out)) else None


#: a further tail bound is computed once the ones at hand would need a window longer than this fraction of the
#: horizon
FURTHER_BOUND_AFTER = 0.25


class _Tail:
    """``|u(t) - u_inf| <= min(M / sqrt(t), B(t))`` for every t > 0, whichever of the two is stated:
    :func:`tail_decay`'s M, and the modal bound B of an integer-order PI loop
    (:func:`autotune.analysis.modal_tail.modal_tail`, first for lam = 1: far tighter past the transient, and
    cheaper). Each is computed when needed: the first that is stated, the next once a window from those at hand
    would be longer than FURTHER_BOUND_AFTER of the horizon."""

    def __init__(self, plant, controller, which, horizon_s: float):
        self.horizon_s, self._args = horizon_s, (plant, controller, which)
        self._u_inf = _final_u(plant, controller, which)   # signed; None: no tail bound (u grows, G(0) = 0)
        self.big_m, self._modal = math.inf, None
        self._todo = ["modal", "power"] if controller.lam == 1.0 else ["power"]
        while self._todo and not self.available:
            self._next()

    @property
    def available(self) -> bool:
        return self._u_inf is not None and (math.isfinite(self.big_m) or self._modal is not None)

    @property
    def u_inf(self) -> float:
        return abs(self._u_inf)

    def _next(self) -> None:
        if self._u_inf is None:
            self._todo = []
            return
        kind = self._todo.pop(0)
        if kind == "power":
            decay = tail_decay(*self._args)
            self.big_m = decay[1] if decay is not None else math.inf
        else:
            from autotune.analysis.modal_tail import modal_tail

            b = modal_tail(*self._args)
            if b is not None and abs(b.u_inf - self._u_inf) <= 1e-9 * max(1.0, abs(self._u_inf)):
                self._modal = b   # else the modes do not end where the loop does: not this loop's bound

    def at(self, t: float) -> float:
        b = self.big_m / math.sqrt(t)
        return self.u_inf + (min(b, self._modal.at(t)) if self._modal is not None else b)

    def time_below(self, gap: float) -> float:
        """A time past which ``|u(t) - u_inf| < gap`` (gap > 0)."""
        while True:
            t = (self.big_m / gap) ** 2
            if self._modal is not None:
                t = min(t, self._modal.time_below(gap, self.horizon_s))
            if not (t > FURTHER_BOUND_AFTER * self.horizon_s and self._todo):
                return t
            self._next()


def _window_steps(peak: float, tail: _Tail, h: float, n_all: int) -> int | None:
    """Steps of a window past whose end the tail bound is below ``peak`` (``n_all``, the whole grid, when it never
    is within it; None when ``peak <= |u_inf|``: no window is)."""
    gap = peak - tail.u_inf
    if not gap > 0:
        return None
    t_need = tail.time_below(gap)
    if not t_need < n_all * h:
        return n_all
    return min(max(int(math.ceil(t_need / h * (1 + 1e-9))) + 1, MIN_WINDOW_STEPS), n_all)


def tail_decay(plant: FractionalTF, controller: FOPID, which: str) -> tuple[float, float] | None:
    """``(u_inf, M)`` with ``|u(t) - u_inf| <= M / sqrt(t)`` for every ``t > 0`` (a unit step ``which`` into a
    stable loop, u the controller's output), or None when this cannot be stated (see below).

    With ``W`` the transfer function from the step to u (``C/(1 + CG)`` for the setpoint, ``-CG/(1 + CG)``
    for the load, ``-C/(1 + CG)`` for the output) and ``x = u - u_inf``: ``x(t) = -int_t^inf x'``, so by
    Cauchy-Schwarz ``|x(t)| <= (int_t^inf s^2 x'(s)^2 ds)^(1/2) t^(-1/2)``, and ``t x'(t)`` (t > 0) is the
    inverse transform of ``-W'(s)`` (``x'`` is the impulse response of ``W - W(inf)``), so by Parseval
    ``M^2 = int_0^inf t^2 x'^2 dt = (1/pi) int_0^inf |W'(jw)|^2 dw``. That is finite when ``|W'|^2 w`` decays
    at both ends of the band: not for lam <= 1/2 (``W' ~ s^(lam - 1)`` at s -> 0) nor where u jumps after
    t = 0 (a biproper path with a dead time: ``|W'|`` does not decay). The integral: composite 8-point
    Gauss-Legendre on decade panels of log w split to TAIL_REL_TOL, power-law tails beyond the band (as
    :func:`ise_parseval`, the slope constant to TAIL_SLOPE_TOL, each tail counted twice), ``M`` then raised
    by TAIL_MARGIN: a numerical bound, not interval arithmetic. None also when ``u_inf`` is not a finite
    number (u grows or the plant blocks s = 0)."""
    u_inf = _final_u(plant, controller, which)
    if u_inf is None:
        return None
    def g(x):   # |dW/dw|^2 w at w = e^x (|dW/dw| = |W'(jw)|)
        w = np.exp(np.asarray(x, dtype=float))
        return _dw_squared(controller, which, w, *_plant_jw(plant, w))

    # where to start looking for the power laws: three decades beyond the plant's and the controller's breaks
    # (the slopes are then checked constant, as for the ISE)
    lo, hi = loop_band(plant, controller)
    if not (1e-250 < lo and hi < 1e250):
        return None
    try:
        (x_lo, k_lo), (x_hi, k_hi) = tail_slopes(g, math.log(lo), math.log(hi), which, TAIL_SLOPE_TOL,
                                                 lambda x: _dw_squared(controller, which, *plant_probe(plant, x)))
    except AnalysisError:
        return None
    if not (k_lo > 1e-6 and k_hi < -1e-6):
        return None
    i0, i1 = math.floor(x_lo / _LN10) - _DECADES[0], math.ceil(x_hi / _LN10) - _DECADES[0]
    if 0 <= i0 < i1 <= _DECADES.size:   # whole decades of the plant's cached grid
        x_lo = (_DECADES[0] + i0) * _LN10
        w, gg, g_w = (v[:, i0:i1] for v in _plant_decades(plant))
        body = decades_integral(g, _dw_squared(controller, which, w, gg, g_w), x_lo, _GL8, TAIL_REL_TOL)
        w, gg, g_w = (v[[i0, i1]] for v in plant_edges(plant))   # g at the decade edges x_lo, x_hi
        g_lo, g_hi = _dw_squared(controller, which, w, gg, g_w)
    else:
        body = _split_panels(g, x_lo, x_hi, TAIL_REL_TOL, per_decade=1, rule=_GL8)
        g_lo, g_hi = g(np.array([x_lo, x_hi]))
    tails = 2.0 * float(g_lo / k_lo - g_hi / k_hi)   # counted twice: the fitted power law may be off
    m2 = (body + tails) / math.pi
    if not (math.isfinite(m2) and m2 >= 0):
        return None
    return u_inf, TAIL_MARGIN * math.sqrt(m2)


def decades_integral(g, vals: np.ndarray, x_a: float, rule, rel_tol: float) -> float:
    """The integral of g over whole decades of log w from ``x_a``, from ``vals`` (shape (3, decades, nodes)): g
    at the Gauss-Legendre ``rule``'s nodes of each decade ([0]) and of its lower ([1]) and upper ([2]) halves
    (a plant's cached grid). A decade whose halves disagree with it by more than ``rel_tol`` of the whole
    integral is refined from its halves (all such decades in one vectorised split per round)."""
    wts = rule[1]
    whole = 0.5 * _LN10 * (vals[0] @ wts)
    halves = 0.25 * _LN10 * ((vals[1] + vals[2]) @ wts)
    scale = float(np.sum(np.abs(halves)))
    bad = ~(np.abs(halves - whole) <= rel_tol * scale)
    body = float(np.sum(halves[~bad]))
    if bad.any():
        k = np.nonzero(bad)[0]
        lo_edge = x_a + k * _LN10
        a = np.concatenate([lo_edge, lo_edge + 0.5 * _LN10])
        parts = 0.25 * _LN10 * np.concatenate([vals[1][k] @ wts, vals[2][k] @ wts])
        body += refine_panels(g, a, a + 0.5 * _LN10, parts, rel_tol, rule, scale=scale)
    return body


def _dw_squared(controller: FOPID, which: str, w: np.ndarray, gg: np.ndarray, g_w: np.ndarray) -> np.ndarray:
    """``|dW/dw|^2 w`` from the plant's ``G(jw)`` and ``dG/dw`` at w (W: the step-to-u transfer function)."""
    kp, ki, lam = controller.kp, controller.ki, controller.lam
    with np.errstate(all="ignore"):
        rot = (ki * complex(math.cos(lam * math.pi / 2), -math.sin(lam * math.pi / 2))) * w ** (-lam)
        c, c_w = kp + rot, (-lam) * rot / w                           # C = Kp + Ki (jw)^-lam and dC/dw
        dw = (c_w * gg + c * g_w) if which == "load" else (c_w - c * c * g_w)
        return (dw.real ** 2 + dw.imag ** 2) / np.abs(1.0 + c * gg) ** 4 * w


def _plant_jw(plant: FractionalTF, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``G(jw)`` and ``dG/dw``."""
    (num, num_dw), (den, den_dw) = plant.num.at_jw_and_dw(w), plant.den.at_jw_and_dw(w)
    with np.errstate(all="ignore"):
        gg = num / den
        return gg, (num_dw - gg * den_dw) / den


_PROBES: dict = {}
#: plant responses kept by :func:`plant_probe` (a band's tail candidates, a refined decade's 48 nodes: ~1 KB each)
MAX_PROBES = 64


def plant_probe(plant: FractionalTF, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(w, G(jw), dG/dw)`` at ``w = e^x``: :func:`_plant_jw`, memoised by the points (bounded): the search's ISE
    and tail bound probe one design's band ends at the same points, and a search refines the same decade of the
    ISE's band (the loop's resonance) at nearly every evaluation, at the same nodes. ``G`` is bit for bit
    ``num.at_jw / den.at_jw``, as the ISE's integrand forms it (the broadcast of
    :meth:`QuasiPolynomial.at_jw_and_dw` is at_jw's)."""
    key = (plant, x.tobytes())
    out = _PROBES.get(key)
    if out is None:
        w = np.exp(x)
        out = (w, *_plant_jw(plant, w))
        if len(_PROBES) >= MAX_PROBES:
            _PROBES.clear()
        _PROBES[key] = out
    return out


@functools.lru_cache(maxsize=256)   # the search's ISE and peak-|u| bound of one design ask alike (by content)
def loop_band(plant: FractionalTF, controller: FOPID) -> tuple[float, float]:
    """Three decades beyond every break of the plant, of the controller (``(Ki/Kp)^(1/lam)``) and of the
    characteristic function ``Q = D + N`` of the loop, and 1 rad/s: the band whose ends the power-law tails of
    a closed-loop integrand start beyond. Q's own breaks matter: under a tiny loop gain with integral action
    (0.1/D(s), D of degree 10 with D(0) = 4.59e8, under 0.0625 + 0.0625/s) the error spectrum turns at |C G| = 1,
    ~1.4e-11 rad/s, eight decades below every break of the plant and the controller; a tail fitted above it
    took the slope -1 there for the power law (the ISE called infinite instead of 3.7e10)."""
    kp, ki, lam = controller.kp, controller.ki, controller.lam
    c_break = (abs(ki) / abs(kp)) ** (1.0 / lam) if (kp and ki and lam > 0) else math.nan
    lo, hi = _plant_band(plant, (c_break,))
    L = loop(controller, plant)
    q = characteristic(L) if not L.hidden_origin_order else L.den + L.num   # (the former memoised: the same Q)
    q_lo, q_hi = analysis_band(q.without_delay(), extra=[1.0])
    return min(lo, q_lo), max(hi, q_hi)


def _plant_band(plant: FractionalTF, extra: tuple) -> tuple[float, float]:
    """:func:`analysis_band` of the plant's delay-free numerator and denominator with ``extra`` and 1 rad/s."""
    lo, hi = _plant_breaks(plant)
    pts = [v for v in extra if math.isfinite(v) and v > 0]
    return min([lo] + [v * 1e-3 for v in pts]), max([hi] + [v * 1e3 for v in pts])


@functools.lru_cache(maxsize=32)   # by content
def _plant_breaks(plant: FractionalTF) -> tuple[float, float]:
    return analysis_band(plant.num.without_delay(), plant.den.without_delay(), extra=[1.0])


_LN10 = math.log(10.0)
#: the decades of w (rad/s) where :func:`tail_decay` takes G once per plant (8-point nodes of each decade and
#: of its two halves)
_DECADES = np.arange(-60, 61)


@functools.lru_cache(maxsize=32)   # by content: FractionalTF is hashable by value
def _plant_decades(plant: FractionalTF):
    """``(w, G(jw), dG/dw)``, each of shape (3, decades, 8), at the 8-point Gauss-Legendre nodes (in log w) of
    every decade of _DECADES ([0]) and of its lower ([1]) and upper ([2]) halves."""
    a = _DECADES * _LN10
    half = 0.5 * _LN10
    nodes = np.array([(lo + span * (_GL8[0] + 1.0) / 2.0) for lo, span in
                      ((a[:, None], _LN10), (a[:, None], half), (a[:, None] + half, half))])
    w = np.exp(nodes)
    gg, g_w = _plant_jw(plant, w.ravel())
    return w, gg.reshape(w.shape), g_w.reshape(w.shape)


@functools.lru_cache(maxsize=32)   # by content
def plant_edges(plant: FractionalTF):
    """``(w, G(jw), dG/dw)`` at the edges ``10^k`` of the decades of _DECADES (one more at the top): where the
    search's integrals on the cached grids take their power-law tails."""
    w = np.exp(np.arange(_DECADES[0], _DECADES[-1] + 2) * _LN10)
    return (w,) + _plant_jw(plant, w)


def _final_u(plant: FractionalTF, controller: FOPID, which: str) -> float | None:
    """``lim u(t)``, t -> inf (= W(0)) of a stable loop for a unit step ``which``; None when not finite or
    not stated here."""
    g0 = plant.dc_gain()
    kp, ki = controller.kp, controller.ki
    integral = ki != 0.0 and controller.lam > 0
    if which == "load":
        if g0 == 0.0:
            return None
        if integral or math.isinf(g0):
            return -1.0
        return -kp * g0 / (1.0 + kp * g0) if 1.0 + kp * g0 != 0 else None
    sign = 1.0 if which == "setpoint" else -1.0
    if math.isinf(g0):
        return 0.0
    if integral:
        return sign / g0 if g0 != 0.0 else None
    return sign * kp / (1.0 + kp * g0) if 1.0 + kp * g0 != 0 else None


__all__ = ["search_peak_u", "peak_window", "peak_gradient", "tail_decay", "loop_band", "decades_integral",
           "plant_edges", "TAIL_MARGIN", "MIN_WINDOW_STEPS"]
