"""The distance from a design (Kp, Ki) to the stability boundary locus, and its gradient in (Kp, Ki, lam).

The search's stability constraint is the signed distance to the nearest boundary of the current lam's curves
(:func:`autotune.analysis.sbl.boundary_curves`). The nearest point is found on the sampled polyline, then on the
exact complex-root curve (Brent's method in log w); the gradient follows from where it is: ``(p - q) / d`` in
(Kp, Ki), and for lam the move of the nearest curve point at its frequency (a minimum over w: the envelope
theorem), ``-(p - q) / d . dq/dlam``, the real-root (Ki = const) and infinite-root (Kp = const) lines not moving
with lam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autotune.analysis.brent import brent_root
from autotune.analysis.few_terms import unit_terms, value_and_log_slope


@dataclass(frozen=True)
class Nearest:
    """The nearest boundary point ``(kp, ki)`` at ``distance``; ``x = ln w`` on a complex-root curve (None on a
    line of the real-root or infinite-root boundary)."""

    distance: float
    kp: float
    ki: float
    x: float | None


def boundary_distance(curves, plant, lam, tester, kp: float, ki: float) -> float:
    """Distance from (kp, ki) to the nearest of ``curves``, refined in w on complex-root curves.

    A complex-root curve is located on its polyline (the nearest chord), then the distance is minimised on
    the exact curve between the samples two before and three after that chord: where the slope of the squared
    distance in ``log w`` changes sign from - to + between two samples, its root (Brent's method, to 1e-15 in
    log w, on the exact derivative of the curve) is a local minimum; the answer is the smallest of those and
    of every sample's distance (chords cut corners)."""
    return boundary_nearest(curves, plant, lam, tester, kp, ki).distance


def boundary_nearest(curves, plant, lam, tester, kp: float, ki: float) -> Nearest:
    """:func:`boundary_distance` with the point where it is reached (distance inf, no point: no curve)."""
    best = Nearest(math.inf, math.nan, math.nan, None)
    lam = float(lam)
    for c in curves:
        if c.kind == "real-root":
            d = abs(ki - float(c.ki[0]))
            if d < best.distance:
                best = Nearest(d, kp, float(c.ki[0]), None)
        elif c.kind == "infinite-root":
            d = abs(kp - c.kp[0])
            if d < best.distance:
                best = Nearest(d, float(c.kp[0]), ki, None)
        elif c.kp.size >= 2:
            pts = np.stack([c.kp, c.ki], axis=1)
            a, b = pts[:-1], pts[1:]
            with np.errstate(invalid="ignore", over="ignore"):   # samples at infinity: no nearest point there
                ab = b - a
                t = np.clip(np.einsum("ij,ij->i", np.array([kp, ki]) - a, ab)
                            / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
                proj = a + t[:, None] * ab
                dist = np.hypot(proj[:, 0] - kp, proj[:, 1] - ki)
                to_vertex = np.where(np.isfinite(c.kp) & np.isfinite(c.ki), np.hypot(c.kp - kp, c.ki - ki), np.inf)
            j = int(np.argmin(to_vertex))
            if to_vertex[j] < best.distance:
                best = Nearest(float(to_vertex[j]), float(c.kp[j]), float(c.ki[j]), float(np.log(c.w_rad_s[j])))
            if not np.isfinite(dist).any():
                continue
            i = int(np.argmin(np.where(np.isfinite(dist), dist, np.inf)))
            exact = _exact_local_minimum(plant, lam, tester, c, i, kp, ki)
            if exact.distance < best.distance:
                best = exact
    return best


def boundary_distance_gradient(curves, plant, lam, tester, kp: float, ki: float) -> np.ndarray | None:
    """``d distance / d (kp, ki, lam)`` at (kp, ki) (see the module), or None where it is not stated: on the
    boundary itself (distance 0) or with no boundary at all."""
    near = boundary_nearest(curves, plant, lam, tester, kp, ki)
    d = near.distance
    if not (math.isfinite(d) and d > 0):
        return None
    n_kp, n_ki = (kp - near.kp) / d, (ki - near.ki) / d
    d_lam = 0.0
    if near.x is not None:
        dq_kp, dq_ki = _curve_point_lam_slope(plant, float(lam), tester, near.x)
        d_lam = -(n_kp * dq_kp + n_ki * dq_ki)
    out = np.array([n_kp, n_ki, d_lam])
    return out if np.all(np.isfinite(out)) else None


def _exact_local_minimum(plant, lam: float, tester, c, i: int, kp: float, ki: float) -> Nearest:
    """The smallest local minimum of the distance to the exact complex-root curve between samples
    ``i - 2`` and ``i + 3`` (distance inf if none is bracketed there)."""
    point = _curve_point_fn(plant, lam, tester)
    xs = np.log(c.w_rad_s[max(i - 2, 0):min(i + 3, len(c.w_rad_s) - 1) + 1])

    def slope(x):  # d/dx of half the squared distance
        kpx, kix, dkp, dki = point(x)
        return (kpx - kp) * dkp + (kix - ki) * dki

    best = Nearest(math.inf, math.nan, math.nan, None)
    try:
        gs = [slope(float(x)) for x in xs]
    except (OverflowError, ZeroDivisionError, ValueError):
        return best
    for x0, x1, g0, g1 in zip(xs[:-1], xs[1:], gs[:-1], gs[1:]):
        if not (g0 < 0 <= g1 or g0 <= 0 < g1):
            continue
        try:
            x = brent_root(slope, float(x0), float(x1), xtol=1e-15, maxiter=200)
            kpx, kix, _, _ = point(x)
        except (OverflowError, ZeroDivisionError, ValueError, RuntimeError):
            continue  # a sample gap (non-finite response) or no convergence: the samples' distances stand
        d = math.hypot(kpx - kp, kix - ki)
        if d < best.distance:
            best = Nearest(d, kpx, kix, float(x))
    return best


def _curve_point_fn(plant, lam: float, tester):
    """``x -> (Kp, Ki, dKp/dx, dKi/dx)`` on the exact complex-root curve at ``w = e^x`` (scalar, plain Python).

    ``M = -1/(A G) = -D/(A N)``, ``w dM/dw = -(w D' N - D w N')/(A N^2)``; ``Kp = Re M + Im M cot(lam pi/2)``,
    ``Ki = -Im M w^lam / sin(lam pi/2)``."""
    num, den = unit_terms(plant.num), unit_terms(plant.den)
    f = tester.factor
    s = math.sin(lam * math.pi / 2)
    ct = math.cos(lam * math.pi / 2) / s

    def point(x):
        n, dn = value_and_log_slope(num, x)
        d, dd = value_and_log_slope(den, x)
        m = -d / (f * n)
        dm = -(dd * n - d * dn) / (f * n * n)
        wl = math.exp(lam * x)
        return (m.real + m.imag * ct, -m.imag * wl / s,
                dm.real + dm.imag * ct, -(dm.imag + lam * m.imag) * wl / s)

    return point


def _curve_point_lam_slope(plant, lam: float, tester, x: float) -> tuple[float, float]:
    """``(dKp/dlam, dKi/dlam)`` of the complex-root curve's point at ``w = e^x`` (M does not depend on lam)."""
    n, _ = value_and_log_slope(unit_terms(plant.num), x)
    d, _ = value_and_log_slope(unit_terms(plant.den), x)
    m = -d / (tester.factor * n)
    h = 0.5 * math.pi
    s, co = math.sin(lam * h), math.cos(lam * h)
    wl = math.exp(lam * x)
    return -m.imag * h / (s * s), -m.imag * wl * (x / s - co * h / (s * s))


__all__ = ["Nearest", "boundary_distance", "boundary_nearest", "boundary_distance_gradient"]
