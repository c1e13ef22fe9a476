"""An exponential tail bound of the controller output of an integer-order PI loop, from its modes.

For a delay-free integer-order plant ``G = N/D`` under ``C = Kp + Ki/s`` the step-to-u transfer function is
rational, ``W = P/Q`` with ``Q = s D + (Kp s + Ki) N`` (the closed loop's characteristic polynomial) and ``P =
(Kp s + Ki) D`` (setpoint), ``-(Kp s + Ki) N`` (load), ``-(Kp s + Ki) D`` (output). With simple closed-loop poles
p_k, ``u(t) = W(0) + sum_k r_k e^(p_k t)`` (t > 0), ``r_k = P(p_k) / (p_k Q'(p_k))``, so

    |u(t) - u_inf| <= sum_k |r_k| e^(Re p_k t)

for every t > 0, decreasing in t. Where the loop rings slowly the power-law bound of
:func:`autotune.analysis.search_peak.tail_decay` (``M / sqrt(t)``) proves the peak only after the horizon (a PI
on the seed's motor whose slow pair sits at -0.52 +- 2.4j: M / sqrt(t) below the gap after 12 s, this one after
~1 s), so the search simulated the whole horizon. The poles are np.roots' (exact to rounding for separated
roots); the bound is raised by MODAL_MARGIN, and not stated (None) for clustered poles, whose residues rounding
does not determine.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF

#: the modal bound is raised by this factor (the poles and residues are computed in double precision)
MODAL_MARGIN = 1.5
#: poles closer than this (relative to the largest) count as a cluster: no bound
CLUSTER_REL = 1e-6
#: the window's end is read off this many log-spaced times (the first past which the bound is below the gap)
_GRID = 256


class ModalTail:
    """``B(t) = MODAL_MARGIN sum_k |r_k| e^(Re p_k t) >= |u(t) - u_inf|`` (t > 0)."""

    def __init__(self, u_inf: float, weights: np.ndarray, rates: np.ndarray):
        self.u_inf, self.weights, self.rates = u_inf, weights, rates

    def at(self, t: float) -> float:
        return float(np.sum(self.weights * np.exp(self.rates * t)))

    def time_below(self, gap: float, horizon_s: float) -> float:
        """A time past which ``B < gap`` (inf when not within ``horizon_s``)."""
        if self.at(horizon_s) > gap:
            return math.inf
        t = np.geomspace(horizon_s * 1e-6, horizon_s, _GRID)
        b = np.exp(np.outer(t, self.rates)) @ self.weights
        return float(t[int(np.argmax(b <= gap))])   # B decreases: the first grid time below is past the crossing


def modal_tail(plant: FractionalTF, controller: FOPID, which: str) -> ModalTail | None:
    """The bound of the module for an integer-order, delay-free plant under a PI (lam = 1, Ki != 0, no Kd), or
    None (another loop, a pole not in Re s < 0, clustered poles, or the modes' u_inf not W(0))."""
    if (controller.lam != 1.0 or controller.kd != 0.0 or controller.ki == 0.0 or which not in
            ("setpoint", "load", "output") or plant.num.has_delay or plant.den.has_delay
            or not (plant.num.is_integer_order and plant.den.is_integer_order)):
        return None
    n, d = plant.num.polynomial_coefficients(), plant.den.polynomial_coefficients()   # highest power first
    a = np.array([controller.kp, controller.ki])
    sd, an = np.append(d, 0.0), np.convolve(a, n)        # s D and (Kp s + Ki) N
    size = max(sd.size, an.size)
    q = np.pad(sd, (size - sd.size, 0)) + np.pad(an, (size - an.size, 0))
    p = np.convolve(a, n if which == "load" else d) * (1.0 if which == "setpoint" else -1.0)
    with np.errstate(all="ignore"):
        poles = np.roots(q)
        if poles.size == 0 or not np.all(np.isfinite(poles)) or not np.all(poles.real < 0):
            return None
        scale = float(np.max(np.abs(poles)))
        gaps = np.abs(poles[:, None] - poles[None, :]) + np.diag(np.full(poles.size, np.inf))
        if float(np.min(gaps)) < CLUSTER_REL * scale:
            return None
        dq = q[:-1] * np.arange(q.size - 1, 0, -1)          # Q'
        res = np.polyval(p, poles) / (poles * np.polyval(dq, poles))
        u_inf = float(p[-1] / q[-1])                       # W(0) = P(0) / Q(0)
    if not (np.all(np.isfinite(res)) and math.isfinite(u_inf)):
        return None
    return ModalTail(u_inf, MODAL_MARGIN * np.abs(res), poles.real.copy())


__all__ = ["ModalTail", "modal_tail", "MODAL_MARGIN"]
