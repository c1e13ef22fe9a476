"""Gradients of the search's frequency-domain metrics in the PI^lam parameters, from the loop's own response.

A gradient-based solver (SLSQP) asks for the gradient of every metric at each iterate; by forward differences
that is one whole search evaluation per parameter, three of every four evaluations of an FO-PI tune. Here the
frequency-domain metrics take their gradients from the same frequency responses, for ``C = Kp + Ki s^-lam``
(no derivative action), in the parameters ``params`` (a subset of ``("kp", "ki", "lam")``, in that order):

- ``dC/dKp = 1``, ``dC/dKi = s^-lam``, ``dC/dlam = -Ki ln(s) s^-lam`` at ``s = jw``;
- ISE (Parseval): ``d|N S|^2 = -2 |N S|^2 Re(S G dC)`` (``S = 1/(1 + C G)``), on the search quadrature's band and
  cached plant grid (:func:`autotune.analysis.search_ise.ise_band`): the 12-point Gauss-Legendre halves of every
  decade, and the power-law tails' edge values with their slopes held;
- a margin at a crossing ``w_x`` (``|L| = 1`` for PM, ``arg L = -180 deg`` for GM): the crossing moves with the
  parameters, ``dw_x = -Re(a)/Re(b)`` (resp. ``Im``), ``a = dC/C``, ``b = d ln L/dw`` (:func:`log_slope`: its
  imaginary part from the pairs of terms, not a quotient that rounds it away), and the margin's total derivative
  is ``Im(a) + Im(b) dw_x`` (phase) or ``-(Re(a) + Re(b) dw_x)`` (log gain);
- Ms at its peak frequency (the envelope theorem): ``dMs = -Ms Re(S G dC)``.

These are the derivatives of the exact metrics; the search's values agree with those to ~1e-9 (their own
tolerances), so a solver sees the gradient of what it evaluates to that accuracy (tests cross-check them against
central differences of the search's values). Where a form does not apply the function returns None and the
caller differences the metric instead.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.margins import Margins
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF

PARAMS = ("kp", "ki", "lam")
_DB = 20.0 / math.log(10.0)


def controller_partials(c: FOPID, params: tuple[str, ...], w: np.ndarray) -> np.ndarray:
    """``dC/dp (jw)`` for each p of ``params``: shape ``(len(params),) + w.shape``."""
    with np.errstate(all="ignore"):
        s_lam = np.exp(-c.lam * (np.log(w) + 0.5j * math.pi))   # (jw)^-lam, principal branch
        rows = {"kp": np.ones(np.shape(w), complex), "ki": s_lam,
                "lam": -c.ki * (np.log(w) + 0.5j * math.pi) * s_lam}
    return np.stack([rows[p] for p in params])


def log_slope(terms, w: float) -> complex:
    """``d ln P(jw) / dw`` of ``P(jw) = sum_k c_k (jw)^a_k e^(-jw tau_k)`` (terms ``(c, a, tau)``) at one ``w > 0``,
    from the pairs of terms: ``P' conj(P) = sum_kl (A_k' + j A_k theta_k') A_l e^(j(theta_k - theta_l))`` with
    ``A_k = c_k w^a_k``, ``theta_k = a_k pi/2 - w tau_k``, each pair's sine and cosine exact. The complex quotient
    ``P'/P`` of the sums keeps only ~16 digits of its larger (real) part: at a phase crossover far out its
    imaginary part, the phase's slope, can be 50 orders smaller (3.4e-105 against 3.2e-54 at 6e53 rad/s on the
    seed's motor under 5.4 + 2.76/s^0.94), all rounding; here each term of it is a product of its own."""
    c = np.array([t[0] for t in terms], dtype=float)
    a = np.array([t[1] for t in terms], dtype=float)
    tau = np.array([t[2] for t in terms], dtype=float)
    with np.errstate(all="ignore"):
        log_amp = np.log(np.abs(c)) + a * math.log(w)
        amp = np.sign(c) * np.exp(log_amp - np.max(log_amp))   # P scaled: its log-derivative is the same
        theta = a * (0.5 * math.pi) - w * tau
        d = theta[:, None] - theta[None, :]
        pair = amp[:, None] * amp[None, :]
        re = np.sum(pair * ((a[:, None] / w) * np.cos(d) + tau[:, None] * np.sin(d)))
        im = np.sum(pair * ((a[:, None] / w) * np.sin(d) - tau[:, None] * np.cos(d)))
        mag2 = float(np.sum(amp * np.cos(theta)) ** 2 + np.sum(amp * np.sin(theta)) ** 2)
    return complex(re / mag2, im / mag2)


def _loop_log_slope(plant: FractionalTF, c: FOPID, w: float) -> complex:
    """``d ln L(jw) / dw`` of ``L = C G`` (:func:`log_slope` of C, of G's numerator and of its denominator)."""
    own = lambda qp: [(t.coef, t.order, t.delay_s) for t in qp.terms]   # noqa: E731
    ctrl = [(c.kp, 0.0, 0.0), (c.ki, -c.lam, 0.0)] if c.ki else [(c.kp, 0.0, 0.0)]
    return log_slope(ctrl, w) + log_slope(own(plant.num), w) - log_slope(own(plant.den), w)


#: a decade's gradient is split further where its halves disagree with it by more than this, relative to the
#: gradient (the disagreement measures the whole decade's 12-point error; the halves' own is far smaller, ~2^-24
#: of it on a smooth integrand: the gradients agree with central differences of the value to ~1e-9)
ISE_GRADIENT_REL_TOL = 1e-5


def ise_gradient(plant: FractionalTF, c: FOPID, which: str, params: tuple[str, ...]) -> np.ndarray | None:
    """The gradient of :func:`autotune.analysis.search_ise.search_ise` (see the module), or None where that value
    does not come from the cached-grid form (derivative action, dead time in G's denominator, a band beyond the
    grid, an infinite ISE). The body: each decade from its 12-point halves, split further where they disagree with
    the whole decade by more than ISE_GRADIENT_REL_TOL (under the value's panel budget,
    :data:`autotune.analysis.metrics.REFINE_MAX_PANELS`); the tails
    ``g_e / k`` beyond the band with the slope's own derivative (``dk = d/dx (dg / g)``, constant on a power law)."""
    from autotune.analysis.search_ise import _GL12, _plant_nodes, ise_band
    from autotune.analysis.search_peak import _DECADES, _LN10, plant_edges

    if c.kd != 0.0 or plant.den.has_delay or which not in ("setpoint", "load", "output"):
        return None
    band = ise_band(plant, c, which)
    if band is None or not (band[2] > 1e-9 and band[3] < -1e-9):
        return None
    i0, i1, k_lo, k_hi = band
    n_p = len(params)

    def deriv(w, gg):   # d/dp of |N/(1 + C G)|^2 / w, shape (params,) + w.shape
        with np.errstate(all="ignore"):
            sens = 1.0 / (1.0 + (c.kp + c.ki * np.exp(-c.lam * (np.log(w) + 0.5j * math.pi))) * gg)
            spec = (np.abs(gg) ** 2 if which == "load" else 1.0) * np.abs(sens) ** 2 / w
            return spec, -2.0 * spec * np.real(sens * gg * controller_partials(c, params, w))

    def at_x(x):
        w = np.exp(np.asarray(x, dtype=float))
        with np.errstate(all="ignore"):
            return deriv(w, plant.num.at_jw(w) / plant.den.at_jw(w))

    w_n, g_n = (v[:, i0:i1] for v in _plant_nodes(plant))    # (3, decades, 12): whole decades, their halves
    d = deriv(w_n, g_n)[1]
    if not np.all(np.isfinite(d)):
        return None
    wts = _GL12[1]
    whole = 0.5 * _LN10 * (d[:, 0] @ wts)                        # (params, decades)
    halves = 0.25 * _LN10 * ((d[:, 1] + d[:, 2]) @ wts)
    scale = np.sum(np.abs(halves), axis=1, keepdims=True)
    bad = np.any(~(np.abs(halves - whole) <= ISE_GRADIENT_REL_TOL * scale), axis=0)
    body = halves[:, ~bad].sum(axis=1)
    if bad.any():   # those decades' halves split further, all parameters at once (as the value's quadrature)
        k = np.nonzero(bad)[0]
        lo = (_DECADES[0] + i0 + k) * _LN10
        a = np.concatenate([lo, lo + 0.5 * _LN10])
        parts = 0.25 * _LN10 * np.concatenate([d[:, 1][:, k] @ wts, d[:, 2][:, k] @ wts], axis=1)
        body = body + _refined(lambda x: at_x(x)[1], a, a + 0.5 * _LN10, parts, scale[:, 0])
    w_e, g_e, _ = plant_edges(plant)
    tails = np.zeros(n_p)
    for i, k_tail, out in ((i0, k_lo, -1.0), (i1, k_hi, 1.0)):   # the tail runs outwards from the edge
        x_e = (_DECADES[0] + i) * _LN10
        spec_e, d_e = deriv(w_e[[i]], g_e[[i]])
        spec_o, d_o = at_x(np.array([x_e + out * 0.5 * _LN10]))
        dk = (d_o[:, 0] / spec_o[0] - d_e[:, 0] / spec_e[0]) / (out * 0.5 * _LN10)
        tails += -out * (d_e[:, 0] / k_tail - spec_e[0] * dk / k_tail ** 2)
    out = (body + tails) / math.pi
    return out if np.all(np.isfinite(out)) else None


def _refined(g, a: np.ndarray, b: np.ndarray, whole: np.ndarray, scale: np.ndarray, rounds: int = 50) -> np.ndarray:
    """The integrals (one per row of g's values) over the panels [a_i, b_i] whose 12-point values are ``whole``
    (shape (rows, panels)): each panel split while its halves disagree with it by more than ISE_GRADIENT_REL_TOL of
    ``scale`` in any row, at most ``rounds`` times and REFINE_MAX_PANELS panels (then its halves are counted)."""
    from autotune.analysis.metrics import REFINE_MAX_PANELS
    from autotune.analysis.search_ise import _GL12

    gx, gw = _GL12
    total, last, used = np.zeros(whole.shape[0]), None, 0
    for _ in range(rounds):
        if last is not None and used + 2 * a.size > REFINE_MAX_PANELS:
            break
        used += 2 * a.size
        mid = 0.5 * (a + b)
        left, right = (0.5 * (hi - lo_) * (g(0.5 * (hi - lo_)[:, None] * gx + 0.5 * (lo_ + hi)[:, None]) @ gw)
                       for lo_, hi in ((a, mid), (mid, b)))
        halves = left + right
        bad = np.any(~(np.abs(halves - whole) <= ISE_GRADIENT_REL_TOL * scale[:, None]), axis=0)
        total += halves[:, ~bad].sum(axis=1)
        if not bad.any():
            return total
        last = halves[:, bad].sum(axis=1)
        a, b = np.concatenate([a[bad], mid[bad]]), np.concatenate([mid[bad], b[bad]])
        whole = np.concatenate([left[:, bad], right[:, bad]], axis=1)
    return total + last


def margin_gradients(plant: FractionalTF, c: FOPID, m: Margins, params: tuple[str, ...]) -> dict:
    """Gradients of ``gm_db`` (the gain margin both ways: ``min(gm_increase_db, -gm_decrease_db)``), ``pm_deg``
    and ``ms`` of :class:`Margins` ``m`` of the loop ``C G``: a dict by metric name, each an array over
    ``params``; a metric is left out where its gradient is not stated here (no crossing of its own, a tie between
    two crossings, a crossing where the loop's gain or phase does not move with w). An infinite margin (no
    crossing) has the gradient 0: it stays infinite nearby."""
    out: dict = {}
    zero = np.zeros(len(params))
    if c.kd != 0.0:
        return out

    def parts(w):
        with np.errstate(all="ignore"):
            cc = c.kp + c.ki * np.exp(-c.lam * (math.log(w) + 0.5j * math.pi))
            gg = complex(plant.num.at_jw(np.array([w]))[0] / plant.den.at_jw(np.array([w]))[0])
            a = controller_partials(c, params, np.array([w]))[:, 0] / cc
        return a, _loop_log_slope(plant, c, w), cc, gg

    # the gain margin both ways: the active side's crossing
    up = [(g, w) for g, w in zip(m.gm_abs_all, m.phase_crossovers_rad_s) if g > 1]
    down = [(g, w) for g, w in zip(m.gm_abs_all, m.phase_crossovers_rad_s) if 0 < g < 1]
    inc, dec = m.gm_increase_db, -m.gm_decrease_db
    if math.isinf(inc) and math.isinf(dec):
        out["gm_db"] = zero
    elif inc != dec:
        g_abs, w = min(up) if inc < dec else max(down)
        if [x for x, _ in (up if inc < dec else down)].count(g_abs) == 1:
            a, b, _, _ = parts(w)
            if b.imag != 0 and np.all(np.isfinite(a)) and math.isfinite(b.imag):
                dw = -a.imag / b.imag
                d_log_gain = a.real + b.real * dw     # d ln|L| at the moving crossover
                out["gm_db"] = (-_DB if inc < dec else _DB) * d_log_gain
    if m.wgc_rad_s is None or math.isinf(m.pm_deg):
        if math.isinf(m.pm_deg):
            out["pm_deg"] = zero
    elif list(m.gain_crossovers_rad_s).count(m.wgc_rad_s) == 1 and \
            sum(1 for p in m.pm_deg_all if abs(p) == abs(m.pm_deg)) == 1:
        a, b, _, _ = parts(m.wgc_rad_s)
        if b.real != 0 and np.all(np.isfinite(a)) and math.isfinite(b.real):
            dw = -a.real / b.real
            out["pm_deg"] = math.degrees(1.0) * (a.imag + b.imag * dw)
    if m.wms_rad_s is not None and math.isfinite(m.ms) and math.isfinite(m.wms_rad_s):   # (the limit at w = inf: no)
        a, _, cc, gg = parts(m.wms_rad_s)
        with np.errstate(all="ignore"):
            out["ms"] = -m.ms * np.real(cc * gg / (1.0 + cc * gg) * a)
    return {k: np.asarray(v, dtype=float) for k, v in out.items() if np.all(np.isfinite(v))}


__all__ = ["PARAMS", "controller_partials", "ise_gradient", "log_slope", "margin_gradients"]
