"""The search's ISE of a step: Parseval on the plant's frequency response cached on a decade grid.

The certificate's ISE (:func:`autotune.analysis.metrics.ise_parseval`) builds the loop's quasi-polynomials,
scales them and integrates the error spectrum term by term. Inside a search the plant is the same at every
evaluation and only the controller moves, so here the plant's ``G(jw)`` is taken once per plant (by content)
at the 12-point Gauss-Legendre nodes of every decade of w and of its two halves, and the integrand is formed
from it and ``C(jw) = Kp + Ki (jw)^-lam`` directly:

    |E(jw)|^2 w = |N(jw) / (1 + C G)|^2 / w,   N = 1 (setpoint, output), G (load)

(E = N/(s (1 + C G)), the signals of :func:`autotune.analysis.timeresp._signals`). The band (the plant's,
the controller's and the loop's characteristic function's breaks: :func:`loop_band`), the power-law
tails and the splitting of a decade whose halves disagree with it are those of ``ise_parseval(fast=True)``;
the same value to the search's tolerance (cross-checked against the certificate's quadrature in the tests).
Where this form cannot be used (derivative action, a plant response outside 1e+-150 on the band, a band
beyond the grid) the value is ``ise_parseval(fast=True)``'s.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from autotune.analysis.metrics import ise_parseval
from autotune.analysis.power_tails import tail_slopes
from autotune.analysis.search_peak import _DECADES, _LN10, decades_integral, loop_band, plant_edges, plant_probe
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF

_GL12 = np.polynomial.legendre.leggauss(12)
#: a decade is split where its halves disagree with it by more than this, relative to the whole integral
SEARCH_ISE_REL_TOL = 1e-11
#: the cached plant response is used only while it stays within these magnitudes on the decades integrated
_G_RANGE = (1e-150, 1e150)


def search_ise(plant: FractionalTF, controller: FOPID, which: str = "setpoint") -> float:
    """ISE over 0..inf of the error of a unit step ``which`` (setpoint, load, output): see the module."""
    band = ise_band(plant, controller, which)
    if band is None:
        return ise_parseval(plant, controller, which, fast=True)
    i0, i1, k_lo, k_hi = band
    if k_lo <= 1e-9 or k_hi >= -1e-9:
        return math.inf
    spectrum, g = _integrand(plant, controller, which)
    w, gg = (v[:, i0:i1] for v in _plant_nodes(plant))
    x_a = (_DECADES[0] + i0) * _LN10
    body = decades_integral(g, spectrum(w, gg), x_a, _GL12, SEARCH_ISE_REL_TOL)
    if not math.isfinite(body):
        return ise_parseval(plant, controller, which, fast=True)
    w_e, gg_e, _ = plant_edges(plant)   # g at the decade edges x_a, x_b
    g_a, g_b = spectrum(w_e[[i0, i1]], gg_e[[i0, i1]])
    return (body + float(g_a / k_lo - g_b / k_hi)) / math.pi


@functools.lru_cache(maxsize=8)   # the search's ISE and its gradient ask alike, one after the other (by content)
def ise_band(plant: FractionalTF, controller: FOPID, which: str) -> tuple[int, int, float, float] | None:
    """``(i0, i1, k_lo, k_hi)``: the decades ``i0 .. i1 - 1`` of _DECADES integrated on the cached grid and the
    power-law slopes of the tails beyond them (a finite ISE needs ``k_lo > 0 > k_hi``); None where the cached-grid
    form does not apply (derivative action, dead time in G's denominator, a band beyond the grid, a plant response
    outside _G_RANGE there)."""
    if controller.kd != 0.0 or plant.den.has_delay or which not in ("setpoint", "load", "output"):
        return None
    lo, hi = loop_band(plant, controller)
    if not (1e-250 < lo and hi < 1e250):
        return None
    spectrum, g = _integrand(plant, controller, which)
    (x_lo, k_lo), (x_hi, k_hi) = tail_slopes(g, math.log(lo), math.log(hi), which,
                                             probe=lambda x: spectrum(*plant_probe(plant, x)[:2]))
    if not (k_lo > 1e-9 and k_hi < -1e-9):
        return 0, 0, k_lo, k_hi   # an infinite ISE: no decades to integrate
    i0, i1 = math.floor(x_lo / _LN10) - _DECADES[0], math.ceil(x_hi / _LN10) - _DECADES[0]
    if not 0 <= i0 < i1 <= _DECADES.size:
        return None
    mag = np.abs(_plant_nodes(plant)[1][:, i0:i1])
    if not (np.all(np.isfinite(mag)) and mag.min() >= _G_RANGE[0] and mag.max() <= _G_RANGE[1]):
        return None
    return i0, i1, k_lo, k_hi


def _integrand(plant: FractionalTF, controller: FOPID, which: str):
    """``(spectrum(w, G(jw)), g(x))``: ``|N/(1 + C G)|^2 / w`` from the plant's response, and at ``w = e^x``."""
    kp, ki, lam = controller.kp, controller.ki, controller.lam
    rot = ki * complex(math.cos(lam * math.pi / 2), -math.sin(lam * math.pi / 2))
    load = which == "load"

    def spectrum(w, gg):
        with np.errstate(all="ignore"):
            loop = (kp + rot * w ** (-lam)) * gg
            top = gg if load else 1.0
            return np.abs(top / (1.0 + loop)) ** 2 / w

    def g(x):   # (memoised by the points: a search refines the same decade, the loop's resonance, each time)
        return spectrum(*plant_probe(plant, np.asarray(x, dtype=float))[:2])

    return spectrum, g


@functools.lru_cache(maxsize=32)   # by content: FractionalTF is hashable by value
def _plant_nodes(plant: FractionalTF):
    """``(w, G(jw))``, each of shape (3, decades, 12), at the 12-point Gauss-Legendre nodes (in log w) of every
    decade of _DECADES ([0]) and of its lower ([1]) and upper ([2]) halves."""
    a = _DECADES * _LN10
    half = 0.5 * _LN10
    nodes = np.array([(lo + span * (_GL12[0] + 1.0) / 2.0) for lo, span in
                      ((a[:, None], _LN10), (a[:, None], half), (a[:, None] + half, half))])
    w = np.exp(nodes)
    with np.errstate(all="ignore"):
        gg = plant.num.at_jw(w.ravel()) / plant.den.at_jw(w.ravel())
    return w, gg.reshape(w.shape)


__all__ = ["search_ise", "ise_band", "SEARCH_ISE_REL_TOL"]
