"""First-order-hold kernels of a fractional-order plant (with dead time), from its exact
impulse, step and ramp responses by inverse Laplace.

With the hat function of width 2h centred on a sample, the kernel is
``k_m = int_{-h}^{h} g(m h - tau - s) (1 - |s|/h) ds`` (g the impulse response, tau the dead
time). Far from the start of the response (``m h - tau > M h``) g is smooth and the
hat-weighted rule ``h/12 (g_{m-1} + 10 g_m + g_{m+1})`` (exact for cubics, error O(h^5))
needs g on the grid only. Near the start, where g may be singular (``t^(beta-1)``), the
exact second differences of the ramp response are used instead (their cancellation is
mild there: a relative error eps of R costs ~eps m^2 of k_m, m <= NEAR_START).

Every inversion needs R, S, g with a *relative* error near eps at small t. Subtracting the
open-loop poles of G (``sum res e^(p t)``, each term O(res)) leaves an absolute error ~1e-12
against R(t) ~ t^(beta+1) -> 0; the second differences divide it by h, so the kernels erred by
~1e-12/h each and the stepping's error had a floor rising like 1/h (order 1.80, then 1.06, on
1/(s^(4/3) + s^(1/3) + 1)). Wherever the Talbot contour of t encloses every pole of G (all
t up to a threshold: the contour grows like 1/t), F is inverted as it is; only later times
subtract the poles, where R is no longer small against the modal terms.
"""

from __future__ import annotations


import numpy as np

from autotune.analysis.invlap import OnRays, invert_with_poles, talbot, talbot_encloses
from autotune.analysis.poles import closed_loop_poles
from autotune.errors import AnalysisError
from autotune.models.fractional_tf import FractionalTF

#: cells within this many steps of the response's start use ramp-response differences
NEAR_START = 32


#: Talbot nodes of every inversion
N_NODES = 32

#: plain Talbot only where the poles lie within this fraction of the contour (scaled by ``1/margin``).
#: Measured against the pole-subtracted inversion on the last half of the plain range: at 0.7 (the
#: reference's margin) g errs by up to 6e-8 and R by 4e-9 relative (a pole near the contour slows
#: the trapezoid rule); at 0.35, 3e-10 and 2e-12. The cancellation it avoids is gone by |p| t ~ 1.
PLAIN_MARGIN = 0.35


def _enclosed_up_to(p: np.ndarray, t_max_s: float) -> float:
    """The largest t (within 1 % by bisection on log t, at most 60 halvings) up to which the
    Talbot contour of t encloses every pole p with the margin PLAIN_MARGIN (the contour shrinks
    like 1/t): 0 if none."""
    if talbot_encloses(p, t_max_s, N_NODES, PLAIN_MARGIN):
        return t_max_s
    lo, hi = t_max_s, t_max_s
    for _ in range(60):
        lo /= 2.0
        if talbot_encloses(p, lo, N_NODES, PLAIN_MARGIN):
            break
    else:
        return 0.0
    while hi / lo > 1.01:
        mid = (lo * hi) ** 0.5
        lo, hi = (mid, hi) if talbot_encloses(p, mid, N_NODES, PLAIN_MARGIN) else (lo, mid)
    return lo


def _lead(qp):
    return sum(t.coef for t in qp.terms if t.order == qp.degree)


def fo_plant_kernels(plant: FractionalTF, h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(k, kappa0)`` of any proper delay-free-denominator plant ``N0/D0 e^(-s tau)``."""
    n0, d0, tau = plant.split_delay()
    g_inf = 0.0
    if abs(n0.degree - d0.degree) < 1e-12:   # biproper: G = G_inf + strictly proper rest
        g_inf = _lead(n0) / _lead(d0)
        n0 = n0 - d0.scale(g_inf)
    try:   # bounded: a polynomial of degree <= 600 in s^(1/m)
        poles = closed_loop_poles(d0, locate=True)   # modal sums outside the contour need the locations
    except AnalysisError as exc:
        raise AnalysisError(f"the stepping mode needs the poles of the plant's denominator and cannot find them "
                            f"({exc}); use method='reference'") from None
    p = poles.s
    res_g = n0(p) / poles.dq if p.size else np.empty(0)

    def response(power: int, t: np.ndarray) -> np.ndarray:
        """L^-1[G_rest / s^power](t) for t >= 0 (0 at t <= 0)."""
        out = np.zeros(t.shape)
        pos = t > 0
        if not np.any(pos) or n0.is_zero:
            return out
        with np.errstate(all="ignore"):
            res = res_g / p**power if p.size else res_g

            def flat(s):
                return n0(s) / (d0(s) * s**power)

            def rays(inv, row):   # the same on the Talbot grid s = inv row (s^power = inv^power row^power)
                with np.errstate(all="ignore"):
                    return n0.on_rays(inv, row) / (d0.on_rays(inv, row) * np.outer(inv ** power, row ** power))

            F = OnRays(flat, rays)

        # the pole at s = 0 of 1/s^power stays inside the contour (Talbot encloses it). Where the
        # contour of t encloses every pole of G too (small t: it shrinks like 1/t), F is inverted
        # as it is: the modal sum would be O(res e^(p t)) against a response ~ t^(beta+power-1),
        # an absolute error ~1e-12 that the second differences of R turn into 1e-12/h per kernel
        tp = t[pos]
        inside = _enclosed_up_to(p, float(tp.max())) if p.size else tp.max()
        plain = tp <= inside
        vals = np.empty(tp.shape)
        if np.any(plain):
            vals[plain] = talbot(F, tp[plain], N_NODES)
        if not np.all(plain):
            vals[~plain] = invert_with_poles(F, tp[~plain], p, res, N_NODES)
        out[pos] = vals
        return out

    m = np.arange(n + 2)
    t_grid = m * h - tau
    far = t_grid - h > NEAR_START * h          # cell [(m-1)h - tau, (m+1)h - tau] far from start
    g = np.zeros(n + 2)
    need = np.zeros(n + 2, dtype=bool)
    idx = np.nonzero(far[: n + 1])[0]
    need[np.clip(np.concatenate([idx - 1, idx, idx + 1]), 0, n + 1)] = True
    g[need] = response(0, t_grid[need])
    k = np.zeros(n + 1)
    kappa0 = np.zeros(n + 1)
    near = np.nonzero(~far[: n + 1])[0]
    if near.size:
        tn = t_grid[near]
        R = {off: response(2, tn + off * h) for off in (-1, 0, 1)}
        S = response(1, tn)
        k[near] = (R[1] - 2 * R[0] + R[-1]) / h
        kappa0[near] = S - (R[0] - R[-1]) / h
    k[idx] = h / 12.0 * (g[idx - 1] + 10.0 * g[idx] + g[idx + 1])
    # half hat on [0, h]: int_0^h g(t_m - s)(1 - s/h) ds = h (5/12 g_m + 1/8 g_{m-1} - 1/24 g_{m+1})
    kappa0[idx] = h * (5.0 / 12.0 * g[idx] + 0.125 * g[idx - 1] - g[idx + 1] / 24.0)
    if g_inf:
        shift = int(round(tau / h))
        if abs(shift * h - tau) > 1e-9 * max(h, tau):
            raise AnalysisError("a biproper plant with a dead time that is not a multiple of dt_s: choose dt_s")
        k[shift] += g_inf
        kappa0[shift] += g_inf
    return k, kappa0
