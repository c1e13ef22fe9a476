"""The stepping loop with a saturated actuator, anti-windup and derivative action, sample by sample.

Every block keeps its exact first-order-hold kernels (:mod:`autotune.analysis.stepping`); the history sums
come from :func:`autotune.analysis.online.run_online` (divide and conquer with FFTs), and the implicit equation
of each step, piecewise linear and monotone in u, is solved exactly.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.stepping import fractional_integral_kernels, input_signals, plant_kernels
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF

ANTI_WINDUP = ("none", "back-calculation", "clamping")


def _derivative(controller: FOPID, h: float, n: int):
    """The derivative block's kernels ``(k, kappa0)`` (zeros without Kd), or a typed error where the sample-by-sample
    loop cannot carry it."""
    from autotune.analysis.derivative_action import derivative_kernels

    if controller.kd == 0.0:
        return np.zeros(n + 1), np.zeros(n + 1)
    kern = derivative_kernels(controller, h, n)
    if kern is None:
        raise AnalysisError(
            f"a saturated loop steps sample by sample, and the ideal derivative s^{controller.mu:g} of order >= 1 has "
            "no causal first-order-hold form: add a derivative filter (tf_s > 0, mu < 2)")
    return kern


def stepping_saturated(plant: FractionalTF, controller: FOPID, which: str, t_s: np.ndarray,
                       u_min: float, u_max: float, anti_windup: str = "back-calculation",
                       tracking_time_s: float | None = None, signals: dict | None = None):
    """Samples (y, u, e, r) with the controller output limited to ``[u_min, u_max]``.

    ``v = Kp e + Ki I^lam(z) + Kd s^mu/(tf s + 1) e`` is the unsaturated output and ``u = sat(v)``. Anti-windup:
    ``"back-calculation"`` integrates ``z = e + (u - v)/(Ki Tt)`` (tracking time Tt,
    default ``Kp/Ki``, which is Ti for the integer PI); ``"clamping"`` integrates ``z = 0``
    while saturated with the error pushing further into the limit; ``"none"`` integrates e.
    The implicit equation of each step is piecewise linear and monotone: solved exactly.
    The derivative needs first-order-hold kernels (:func:`autotune.analysis.derivative_action.derivative_kernels`)
    and a finite start: a step into an improper derivative (u unbounded at t = 0+) is refused.
    """
    from autotune.analysis.derivative_action import kick_sign
    from autotune.analysis.online import run_online

    if not (math.isfinite(u_min) and math.isfinite(u_max) and u_min < u_max):
        raise ModelError(f"saturation limits must be finite with u_min < u_max, got [{u_min}, {u_max}]")
    if anti_windup not in ANTI_WINDUP:
        raise ModelError(f"anti_windup must be one of {ANTI_WINDUP}, got {anti_windup!r}")
    n = len(t_s) - 1
    h = float(t_s[1] - t_s[0])
    kg, kap_g = plant_kernels(plant, h, n)
    kp, ki, kd, lam = controller.kp, controller.ki, controller.kd, controller.lam
    if ki != 0.0:
        kc, kap_c = fractional_integral_kernels(lam, h, n)
    else:
        kc, kap_c = np.zeros(n + 1), np.zeros(n + 1)
    kdd, kap_d = _derivative(controller, h, n)
    if kd:   # y = G (u - w + d) + M e: the linear loop's form (M = Kd s^mu G/(tf s + 1)) while u is not limited
        from autotune.analysis.derivative_action import loop_derivative_block

        km, kap_m = plant_kernels(loop_derivative_block(plant, controller), h, n)
    else:
        km, kap_m = np.zeros(n + 1), np.zeros(n + 1)
    tt = tracking_time_s if tracking_time_s is not None else (kp / ki if ki and kp else 1.0)
    kaw = 1.0 / (ki * tt) if (anti_windup == "back-calculation" and ki) else 0.0
    r, d, dout = input_signals(which, n, signals)
    y = np.zeros(n + 1)
    u = np.zeros(n + 1)
    e = np.zeros(n + 1)
    blocks = [(kg, kap_g), (kc, kap_c), (kdd, kap_d), (km, kap_m)][: 4 if kd else 2]  # no derivative: G and I^lam only
    extra = np.zeros((len(blocks), n + 1))   # half-hat corrections of the histories, known after step 0
    first = [kap_g[0], kap_c[0], kap_d[0], kap_m[0]]
    later = [kg[0], kc[0], kdd[0], km[0]]

    def step(i: int, hist: np.ndarray) -> np.ndarray:
        g0, c0, d0, m0 = first if i == 0 else later
        hist = hist + extra[:, i]
        hd, hm = (hist[2], hist[3]) if kd else (0.0, 0.0)
        known_y = hist[0] + hm + g0 * d[i]          # y = known_y + g0 (u - w) + m0 e
        big_e = r[i] - dout[i] - known_y
        ch, dh = hist[1], kd * hd                   # w = dh + kd d0 e
        # not limited: u - w = Kp e + Ki (ch + c0 e)
        ei = (big_e - g0 * ki * ch) / (1.0 + m0 + g0 * (kp + ki * c0))
        v = kp * ei + ki * (ch + c0 * ei) + dh + kd * d0 * ei
        if u_min <= v <= u_max:
            ui, zi = v, ei
        else:
            ui = u_max if v > u_max else u_min
            ei = (big_e - g0 * (ui - dh)) / (1.0 + m0 - g0 * kd * d0)
            p = kp + kd * d0                    # the proportional and derivative parts of v at this sample
            if anti_windup == "clamping":
                zi = 0.0 if (ei > 0) == (ui == u_max) else ei
                vv = p * ei + dh + ki * (ch + c0 * zi)
            else:  # back-calculation (kaw = 0: no anti-windup)
                vv = (p * ei + dh + ki * ch + ki * c0 * (ei + kaw * ui)) / (1.0 + ki * c0 * kaw)
                zi = ei + kaw * (ui - vv)
        if i == 0 and kick_sign(controller, ei):
            raise AnalysisError(
                f"the step reaches the improper derivative Kd s^{controller.mu:g}" + (
                    f"/({controller.tf_s:g} s + 1)" if controller.tf_s else "") + " at t = 0: u is unbounded at "
                "t = 0+ and a saturated loop has no first sample; add a derivative filter (tf_s > 0) with mu <= 1")
        plant_in = ui - (dh + kd * d0 * ei) + d[i]
        y[i] = known_y + g0 * (ui - (dh + kd * d0 * ei)) + m0 * ei
        u[i], e[i] = ui, ei
        x = np.array([plant_in, zi, ei, ei][: len(blocks)])
        if i == 0:
            for row, (k, kap) in enumerate(blocks):
                extra[row, 1:] = (kap[1:] - k[1:]) * x[row]
        return x

    run_online([k for k, _ in blocks], n + 1, step)
    y = y + dout
    return y, u, e, r


__all__ = ["ANTI_WINDUP", "stepping_saturated"]
