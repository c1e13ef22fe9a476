"""Closed-loop time responses of ``C(s)`` and ``G(s)`` in unity negative feedback.

Inputs: a unit setpoint step (``"setpoint"``), a unit load step at the plant input
(``"load"``), a unit step added at the plant output (``"output"``). Outputs y, e = r - y,
and the controller output u (the plant input is u + d for a load step).

Methods:
- ``"reference"``: numerical inverse Laplace (fixed Talbot) with every closed-loop pole
  subtracted exactly and its mode added back, ~1e-10; with dead time the method of steps in s
  (:mod:`autotune.analysis.delayed_response`).
- ``"stepping"``: :mod:`autotune.analysis.stepping` (second order, FFT history sums,
  exact on the stiff integer-order part, dead time in the loop, nonlinear elements).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from autotune.analysis.invlap import OnRays, invert_with_poles, origin_part, talbot_encloses
from autotune.analysis.poles import closed_loop_poles
from autotune.analysis.special import rgamma
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID
from autotune.models.controllers import loop as open_loop
from autotune.models.fractional_tf import FractionalTF
from autotune.models.quasipolynomial import QuasiPolynomial

INPUTS = ("setpoint", "load", "output")


@dataclass(frozen=True)
class TimeResponse:
    """Sampled closed-loop signals (read-only arrays); ``method`` and ``approximation`` say how."""

    t_s: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    e: np.ndarray
    input: str
    method: str
    approximation: str | None = None
    error_estimate: float | None = None
    notes: tuple[str, ...] = field(default=())
    #: a bound on the loop's fastest closed-loop mode (rad/s), when known: metrics check the step against it
    fastest_mode_rad_s: float | None = None
    #: the loop's dead time, when it has one: the signals' derivatives may jump at its multiples (kinks), where
    #: a peak is not refined by a parabola (:func:`autotune.analysis.metrics.peak_abs`)
    kink_period_s: float | None = None

    def __post_init__(self):
        for name in ("t_s", "r", "y", "u", "e"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def horizon_s(self) -> float:
        return float(self.t_s[-1])


#: the memory a time response may take: every step count is checked against it BEFORE allocating
MEMORY_LIMIT_BYTES = 2_000_000_000
#: measured peak memory per sample (stepping 290-320 B, saturated 250 B, reference ~300 B with the
#: Talbot rule evaluated in chunks), rounded up
BYTES_PER_STEP = 400


def check_steps(n_steps: int, what: str = "the time grid",
                fix: str = "choose a larger dt_s (--dt) or a shorter t_final_s (--t-final)") -> None:
    """Raise a typed error when ``n_steps`` samples would need more than ``MEMORY_LIMIT_BYTES``."""
    need = float(n_steps) * BYTES_PER_STEP
    if need > MEMORY_LIMIT_BYTES:
        raise ModelError(f"{what}: {n_steps:.4g} steps need {need / 1e9:.3g} GB; the limit is "
                         f"{MEMORY_LIMIT_BYTES / 1e9:g} GB ({MEMORY_LIMIT_BYTES // BYTES_PER_STEP:.3g} steps): {fix}")


def grid_steps(t_final_s: float, dt_s: float) -> tuple[int, bool]:
    """``(n, exact)``: the number of steps of ``dt_s`` to ``t_final_s`` (rounded up), and whether
    ``t_final_s`` is a multiple of ``dt_s`` (to 1e-9 relative). Validates both, and the cap."""
    for name, v in (("t_final_s", t_final_s), ("dt_s", dt_s)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v) or v <= 0:
            raise ModelError(f"{name} must be a finite number > 0, got {v!r}")
    k = float(t_final_s) / float(dt_s)
    check_steps(k)
    n = int(round(k))
    exact = n >= 1 and abs(k - n) <= 1e-9 * max(k, 1.0)
    if not exact:
        n = int(math.ceil(k))
    return n, exact


def _check_grid(t_final_s: float, dt_s: float) -> np.ndarray:
    """The uniform grid ``0, h, ..., t_final_s`` with ``h = dt_s``; when ``t_final_s`` is not a multiple
    of ``dt_s`` (or ``dt_s > t_final_s``) the step is reduced to ``t_final_s / ceil(t_final_s / dt_s)``
    so the grid ends exactly at ``t_final_s`` (:func:`grid_note` says so)."""
    n, exact = grid_steps(t_final_s, dt_s)
    if exact:
        return np.arange(n + 1) * float(dt_s)
    return np.arange(n + 1) * (float(t_final_s) / n)


def grid_note(t_final_s: float, dt_s: float) -> tuple[str, ...]:
    n, exact = grid_steps(t_final_s, dt_s)
    if exact:
        return ()
    return (f"t_final_s = {t_final_s:g} is not a multiple of dt_s = {dt_s:g}: the step was reduced to "
            f"{t_final_s / n:.6g} s ({n} steps) so the grid ends at t_final_s",)


@dataclass(frozen=True)
class _Signals:
    """Numerators of the step responses for one input: signal ``x`` is ``x / (s^pow_x Q(s))`` with
    ``Q = D + N`` of the loop ``L = N/D`` as built (a common factor ``s^k`` of ``C G``'s numerator and
    denominator cancelled). ``pow_x = 1`` (a step) unless the signal keeps part of that factor in
    its denominator (a pole of C or G at s = 0 cancelled by a zero of the other: the signal then
    grows like ``t^(pow_x - 1)``, e.g. u when the integral action cancels the plant's zero)."""

    y: QuasiPolynomial
    e: QuasiPolynomial
    u: QuasiPolynomial
    r_value: float
    pow_y: float = 1.0
    pow_e: float = 1.0
    pow_u: float = 1.0

    def power(self, name: str) -> float:
        return getattr(self, "pow_" + name)


def _signals(c_tf: FractionalTF, g: FractionalTF, which: str) -> _Signals:
    nc, dc, ng, dg = c_tf.num, c_tf.den, g.num, g.den
    if which == "setpoint":
        raw = (nc * ng, dc * dg, nc * dg, 1.0)
    elif which == "load":
        y = ng * dc
        raw = (y, -y, -(nc * ng), 0.0)
    elif which == "output":
        d = dc * dg
        raw = (d, -d, -(nc * dg), 0.0)
    else:
        raise ModelError(f"input must be one of {INPUTS}, got {which!r}")
    # the order k that FractionalTF cancels from L = (nc ng) / (dc dg): the signals share dc dg + nc ng
    # = s^k Q, so each numerator is divided by as much of s^k as it holds, the rest stays as s^-(pow - 1)
    full_n, full_d = nc * ng, dc * dg
    k = full_d.lowest_order if full_n.is_zero else min(full_n.lowest_order, full_d.lowest_order)
    k = max(float(k), 0.0)
    nums, pows = [], []
    for num in raw[:3]:
        j = 0.0 if num.is_zero or k == 0.0 else min(num.lowest_order, k)
        nums.append(num.shift(order=-j) if j > 0.0 else num)
        pw = 1.0 + k - j
        pows.append(float(round(pw)) if abs(pw - round(pw)) < 1e-12 else pw)
    return _Signals(*nums, raw[3], *pows)


def _at0(qp: QuasiPolynomial) -> float:
    return sum(t.coef for t in qp.terms if t.order == 0.0)


#: the step must resolve the loop's fastest closed-loop mode: ``dt_s * w_fast <= STEP_LIMIT`` with
#: ``w_fast`` from :func:`fastest_mode_rad_s`. Measured on ``K + K/s`` with ``1/(s+1)`` (exact
#: ``y = 1 - e^{-K t}``, ``w_fast = 2K``): the stepping mode errs 3e-4 of the step at dt K = 0.1
#: (dt w_fast = 0.2), 3.5e-2 at dt K = 1 and 67 % (a false overshoot) at dt K = 10.
STEP_LIMIT = 0.2


@functools.lru_cache(maxsize=512)   # metrics, simulate and the tuner ask for the same loop several times
def fastest_mode_rad_s(plant: FractionalTF, controller: FOPID) -> float:
    """A bound on the loop's fastest closed-loop mode (rad/s): the highest frequency where
    ``|L(jw) - L(inf)| >= 1/2`` (the feedback moves the poles only where the loop gain is not small;
    beyond, closed-loop poles sit on open-loop ones, which the stepping mode treats exactly). On a
    grid of 10 points per decade over :func:`analysis_band` (the next grid point is returned) and by
    the loop's own power law beyond it; 0 for a zero loop. About 0.2-1 ms (cached per loop)."""
    from autotune.analysis.frequency import analysis_band, decades, ratio_at_jw

    loop = open_loop(controller, plant)
    n, d = loop.num.without_delay(), loop.den.without_delay()
    if n.is_zero:
        return 0.0
    l_inf = _lead(n) / _lead(d) if abs(n.degree - d.degree) < 1e-12 else 0.0
    lo, hi = analysis_band(n, d, extra=[1.0])
    w = np.geomspace(lo, hi, max(int(10 * decades(lo, hi)), 2) + 1)
    with np.errstate(all="ignore"):
        mag = np.abs(ratio_at_jw(n, d, w) - l_inf)   # scaled where w^k overflows (a band past 1e+-154)
    above = np.nonzero(~(mag < 0.5))[0]           # NaN counts as not small
    if above.size == 0:
        return 0.0
    i = int(above[-1])
    if i < w.size - 1:
        return float(w[i + 1])
    slope = math.log(mag[-1] / mag[-2]) / math.log(w[-1] / w[-2]) if mag[-2] > 0 and np.isfinite(mag[-2:]).all() else 0.0
    if not slope < -1e-3:
        return math.inf
    return float(w[-1] * (2.0 * mag[-1]) ** (-1.0 / slope))


#: how a response that grows without bound says so (its first note); metrics refuse such a response
GROWTH_NOTE = "the response grows without bound"
#: how the response of a loop that is not closed-loop stable says so where its growth is not visible within the
#: horizon (:func:`autotune.analysis.simulate.simulate`); metrics refuse such a response too
UNSTABLE_NOTE = "the closed loop is not stable"


def step_resolves(dt_s: float, w_fast_rad_s: float) -> bool:
    return dt_s * w_fast_rad_s <= STEP_LIMIT * (1 + 1e-9)


def reference_response(
    plant: FractionalTF, controller: FOPID, which: str = "setpoint", t_final_s: float = 20.0,
    dt_s: float = 1e-3, n_nodes: int = 32, signals: tuple[str, ...] = ("y", "e", "u"),
) -> TimeResponse:
    """Step response by inverse Laplace, exact modes plus a Talbot remainder (delay-free loops).

    ``signals``: which of y, e, u to compute (the others are NaN), to save time. The samples are
    exact whatever ``dt_s``; the response carries :func:`fastest_mode_rad_s` so metrics computed
    from the samples can check that the grid resolves the transients.
    """
    import dataclasses

    resp = _reference(plant, controller, which, t_final_s, dt_s, n_nodes, signals)
    return dataclasses.replace(resp, notes=grid_note(t_final_s, dt_s) + resp.notes,
                               fastest_mode_rad_s=fastest_mode_rad_s(plant, controller))


#: a reference response's samples are taken (by the certificate, and by ``simulate``'s auto mode) only where its
#: self-check (the 32- against the 24-node inversion) agrees to this, relative to max(1, the largest sample)
REFERENCE_CHECK_TOL = 1e-6


def check_reference(resp) -> None:
    """Raise ``AnalysisError`` when the reference response's self-check disagrees by more than
    REFERENCE_CHECK_TOL of its scale: its samples are then no certificate (a 20-fold root cluster under a loop
    gain of 1e-15, whose closed-loop pole at -1e-14 has a residue of 5e14 cancelling the step's: max |u| 12,830
    by the samples against ~74 exact, self-check 1.1e4; the certificate took 12,830). The callers
    (:func:`autotune.evaluation.metric_value`, :func:`autotune.analysis.simulate.simulate` in auto mode) then take
    the stepping mode, as where the reference mode cannot take a loop."""
    est = float(resp.error_estimate or 0.0)
    with np.errstate(invalid="ignore"):
        scale = max([1.0] + [float(np.nanmax(np.abs(x))) for x in (resp.y, resp.u, resp.e) if np.isfinite(x).any()])
    if not est <= REFERENCE_CHECK_TOL * scale:
        raise AnalysisError(f"the reference response's self-check disagrees by {est:.2g} (more than "
                            f"{REFERENCE_CHECK_TOL:g} of its scale {scale:.3g}): its time-domain metrics are not "
                            "certified")


def reference_at(plant: FractionalTF, controller: FOPID, which: str, times_s: np.ndarray, n_nodes: int = 32,
                 signals: tuple[str, ...] = ("y", "e", "u")) -> TimeResponse:
    """:func:`reference_response`'s samples at the given times (ascending, >= 0; any spacing) of a delay-free loop:
    the inversion is pointwise, so a window far from t = 0 costs its own samples only. A loop with dead time
    raises ``AnalysisError`` (its reference is built step by step on a uniform grid from 0)."""
    t = np.asarray(times_s, dtype=float)
    if t.ndim != 1 or t.size < 2 or not (np.all(np.isfinite(t)) and t[0] >= 0 and np.all(np.diff(t) > 0)):
        raise AnalysisError("reference_at: the times must be an ascending array of at least 2 finite values >= 0")
    if open_loop(controller, plant).num.has_delay:
        raise AnalysisError("reference_at: a loop with dead time has its reference on a uniform grid from t = 0 only")
    return _reference_on(plant, controller, which, t, n_nodes, signals)


def _reference(plant, controller, which, t_final_s, dt_s, n_nodes, signals) -> TimeResponse:
    return _reference_on(plant, controller, which, _check_grid(t_final_s, dt_s), n_nodes, signals)


def _reference_on(plant, controller, which, t, n_nodes, signals) -> TimeResponse:
    c_tf = controller.tf()
    loop = c_tf.series(plant)
    loop.require_proper("loop L")
    q = loop.den + loop.num
    sig = _signals(c_tf, plant, which)
    if loop.num.has_delay:
        from autotune.analysis.delayed_response import reference_delayed  # it builds on this module's pieces
        return reference_delayed(loop, q, sig, which, t, signals)
    poles = closed_loop_poles(q)
    # a root cluster (a multiple pole split by rounding): its residues are not determined; only Talbot's remainder
    # corrects them, inside the contour (which shrinks as t grows): beyond, its modes must have decayed
    big = poles.radius > 1e-6 * np.abs(poles.s) if poles.clustered else np.zeros(poles.s.shape, bool)
    t_in = _cluster_enclosed_up_to(poles.s[big], float(t[-1]), max(n_nodes - 8, 8)) if big.any() else math.inf
    q0 = _at0(q)
    out, est = {name: np.full(t.shape, np.nan) for name in ("y", "e", "u")}, 0.0
    notes = []
    for name in signals:
        num, pw = getattr(sig, name), sig.power(name)
        if q0 == 0.0:
            raise AnalysisError("Q(0) = 0: a closed-loop pole at s = 0; no finite step response")
        # F = num / (s^pw Q): its pole at s = 0 (order floor(pw), more than a step when a pole of C or G at
        # s = 0 cancels in L) is taken out exactly, c_n / s^n -> c_n t^(n-1) / (n-1)!; fractional
        # singular terms s^-(pw - gamma) stay with Talbot (the contour wraps the cut)
        coefs = origin_part(num, q, pw)
        step, higher = coefs[0], coefs[1:]
        with np.errstate(all="ignore"):
            s_pw = poles.s if pw == 1.0 else np.exp(pw * np.log(poles.s))
            res = num(poles.s) / (s_pw * poles.dq) if poles.s.size else np.empty(0)
        if big.any() and t_in < float(t[-1]):
            left = float(np.sum(np.abs(res[big]) * np.exp(poles.s[big].real * t_in)))
            if not left <= 1e-10 * max(1.0, abs(coefs[0])):
                z = complex(poles.s[big][0])
                raise AnalysisError(
                    f"closed-loop poles near s = {z:.6g} form a root cluster (a multiple pole split by rounding by up "
                    f"to {float(np.max(poles.radius[big])):.2g}) whose modes (~{left:.2g}) outlast the inversion contour "
                    f"(t > {t_in:.3g} s): they are not determined in double precision (e.g. a factor that cancels in "
                    "L, or a high power of one factor)")

        def flat(s, num=num, pw=pw, higher=higher):
            with np.errstate(all="ignore"):
                v = num(s) / (s * q(s)) if pw == 1.0 else num(s) / (np.exp(pw * np.log(s)) * q(s))
            for n, c in enumerate(higher, start=2):
                v = v - c / s**n
            return v

        def rays(inv, row, num=num, pw=pw, higher=higher):   # the same on the Talbot grid s = inv row
            s = inv[:, None] * row[None, :]
            with np.errstate(all="ignore"):
                s_pw = s if pw == 1.0 else np.outer(inv ** pw, np.exp(pw * np.log(row)))
                v = num.on_rays(inv, row) / (s_pw * q.on_rays(inv, row))
            for n, c in enumerate(higher, start=2):
                v = v - c / s**n
            return v

        F = OnRays(flat, rays)

        def poly(x, higher=higher):
            return sum((c * x ** (n - 1) / math.factorial(n - 1) for n, c in enumerate(higher, start=2)),
                       np.zeros(np.shape(x)))

        # a cluster the contour encloses up to the horizon is left to Talbot whole: its simple-pole residues
        # (num/(s Q'), Q' ~ 0 at a multiple root) are not its modes, and subtracting them breaks the symmetry
        p_out, r_out = (poles.s[~big], res[~big]) if big.any() and t_in >= float(t[-1]) else (poles.s, res)
        vals = invert_with_poles(F, t, p_out, r_out, n_nodes, step_value=step) + poly(t)
        if t[0] == 0.0:
            vals[0] = _initial_value(num, q.shift(order=pw - 1.0) if pw != 1.0 else q)
        out[name] = vals
        # self-check on a subsample: a contour with fewer nodes (more nodes would amplify
        # rounding as e^(2M/5); with M = 32 the rounding floor is ~1e-11)
        sub = t[1:][:: max(len(t) // 50, 1)]
        other = invert_with_poles(F, sub, p_out, r_out, max(n_nodes - 8, 8), step_value=step) + poly(sub)
        est = max(est, float(np.max(np.abs(other - np.interp(sub, t, vals)))))
        if pw > 1.0:
            notes.append(_origin_growth_note(name, pw))
    if "u" in signals and np.isinf(out["u"][0]):
        from autotune.analysis.derivative_action import KICK_NOTE

        notes.append(KICK_NOTE)
    if poles.approximate_orders:
        notes.append("orders were rounded to find the poles; poles were polished on the exact Q")
    if est > 1e-8:
        notes.append(f"inverse Laplace self-check disagrees by {est:.2g}: treat with care")
    notes.sort(key=lambda n: not n.startswith(GROWTH_NOTE))   # the growth note first (metrics look for it)
    r = np.full(t.shape, sig.r_value)
    return TimeResponse(t, r, out["y"], out["u"], out["e"], which, "reference (Talbot, poles subtracted)",
                        None, est, tuple(notes))


def _cluster_enclosed_up_to(p: np.ndarray, t_max_s: float, n_nodes: int) -> float:
    """The largest t <= t_max_s (to 1 %) up to which the Talbot contour encloses every p (it shrinks as t grows)."""
    if talbot_encloses(p, t_max_s, n_nodes):
        return t_max_s
    lo, hi = 0.0, t_max_s
    for _ in range(60):   # bounded bisection
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if talbot_encloses(p, mid, n_nodes) else (lo, mid)
        if hi - lo <= 0.01 * hi:
            break
    return lo


def _origin_growth_note(name: str, pw: float) -> str:
    return (f"{GROWTH_NOTE}: {name} ~ t^{pw - 1:.6g} (a pole of C or G at s = 0 cancels a zero of the other "
            "in L = C G: the loop is internally unstable)")


def _evaluator(*qps: QuasiPolynomial):
    """Values of several delay-free quasi-polynomials at s, sharing ``log s`` and the powers."""
    orders = sorted({t.order for qp in qps for t in qp.terms if t.order != 0.0})

    def ev(s):
        with np.errstate(all="ignore"):
            log_s = np.log(s)
            pw = {a: np.exp(a * log_s) for a in orders}
        out = []
        for qp in qps:
            v = np.zeros(s.shape, dtype=complex)
            for t in qp.terms:
                v = v + (t.coef * pw[t.order] if t.order != 0.0 else t.coef)
            out.append(v)
        return out

    ev.rays = lambda inv, row: [qp.on_rays(inv, row) for qp in qps]   # the same on a Talbot grid s = inv row
    return ev


def _lead(qp: QuasiPolynomial) -> float:
    return sum(t.coef for t in qp.terms if t.order == qp.degree)


def _undelayed(qp: QuasiPolynomial) -> QuasiPolynomial:
    """The terms without dead time: what survives as s -> +inf."""
    return QuasiPolynomial(tuple(term for term in qp.terms if term.delay_s == 0.0))


def _initial_value(num: QuasiPolynomial, q: QuasiPolynomial) -> float:
    """``lim_{s->inf} s F(s) = lim num/Q``: 0 if num has lower degree; +-inf if higher (an improper signal, e.g.
    u under an ideal derivative: ``s F ~ c s^a`` is ``c t^-a / Gamma(1 - a)`` near 0+, or an impulse for an
    integer a; the sign is that of the first)."""
    if num.is_zero or num.degree < q.degree - 1e-12:
        return 0.0
    lead_n = sum(t.coef for t in num.terms if t.order == num.degree)
    lead_q = sum(t.coef for t in q.terms if t.order == q.degree)
    a = num.degree - q.degree
    if a > 1e-12:
        g = 1.0 if abs(a - round(a)) < 1e-12 else float(rgamma(1.0 - a))
        return math.copysign(math.inf, lead_n / lead_q * g)
    return lead_n / lead_q
