"""Drawing boundary curves into the (Kp, Ki) raster (the SBL's cells: :mod:`autotune.analysis.raster_cells`)."""

from __future__ import annotations

import math

import numpy as np


def clip_to_box(u: np.ndarray, v: np.ndarray, lo: tuple[float, float], hi: tuple[float, float]):
    """Liang-Barsky clip of every segment of a polyline to the box [lo, hi]: parameters ``(t0, t1)`` of the part
    inside (none when ``t1 < t0``; NaN for a segment that touches a NaN)."""
    ua, ub, va, vb = u[:-1], u[1:], v[:-1], v[1:]
    du, dv = ub - ua, vb - va
    t0, t1 = np.zeros_like(du), np.ones_like(du)
    with np.errstate(divide="ignore", invalid="ignore"):
        for p_, q_ in ((-du, ua - lo[0]), (du, hi[0] - ua), (-dv, va - lo[1]), (dv, hi[1] - va)):
            r = q_ / p_
            t0 = np.where(p_ < 0, np.maximum(t0, r), t0)
            t1 = np.where(p_ > 0, np.minimum(t1, r), t1)
            t1 = np.where((p_ == 0) & (q_ < 0), -1.0, t1)
    return t0, t1


def clip_segments(u: np.ndarray, v: np.ndarray, n_rows: int, n_cols: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`clip_to_box` of a polyline in pixel coordinates to [-1, n] x [-1, n]."""
    return clip_to_box(u, v, (-1.0, -1.0), (float(n_cols), float(n_rows)))


def clipped_polyline(u: np.ndarray, v: np.ndarray, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The polyline's segments clipped to the box [lo, hi] (each one's part inside, NaN between pieces that a
    clip separated): every drawn segment lies on the original one. Clipping the coordinates one by one
    instead moves a far end across, and with it the segment's crossing of the window (a chord from
    (1.39, 5.59) to (-0.23, -0.90) with Ki clipped to 2.69 met Ki = 0 at Kp = 0.18 instead of 0.00)."""
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    if u.size < 2:
        return u, v
    t0, t1 = clip_to_box(u, v, lo, hi)
    du, dv = np.diff(u), np.diff(v)
    whole = (t0 == 0) & (t1 == 1)
    if whole.all():
        return u, v
    ok = t1 >= t0
    j = np.nonzero(ok)[0]
    su = np.stack([u[j] + t0[j] * du[j], u[j] + t1[j] * du[j], np.full(j.size, np.nan)], axis=1).ravel()
    sv = np.stack([v[j] + t0[j] * dv[j], v[j] + t1[j] * dv[j], np.full(j.size, np.nan)], axis=1).ravel()
    return su, sv


def framed_polyline(kp, ki, kp_range, ki_range) -> tuple[np.ndarray, np.ndarray]:
    """A boundary curve's segments clipped to a frame 10 window widths around the window
    (:func:`clipped_polyline`: each drawn piece on its segment; NaN separates pieces); an infinite end is put
    on the frame's edge (a line off to infinity)."""
    (k0, k1), (i0, i1) = kp_range, ki_range
    lo, hi = (k0 - 10 * (k1 - k0), i0 - 10 * (i1 - i0)), (k1 + 10 * (k1 - k0), i1 + 10 * (i1 - i0))
    kp, ki = (np.asarray(x, dtype=float) for x in (kp, ki))
    kp, ki = (np.where(np.isinf(x), np.clip(x, lo[k], hi[k]), np.clip(x, -1e300, 1e300)) for k, x in enumerate((kp, ki)))
    return clipped_polyline(kp, ki, lo, hi)  # (clipped at 1e300: differences stay finite)


def rasterize(barrier: np.ndarray, u: np.ndarray, v: np.ndarray) -> None:
    """Mark the pixels a polyline (pixel coordinates) passes, each segment clipped to the raster."""
    n_rows, n_cols = barrier.shape
    ua, va = u[:-1], v[:-1]
    du, dv = np.diff(u), np.diff(v)
    t0, t1 = clip_segments(u, v, n_rows, n_cols)
    for j in np.nonzero((t1 >= t0) & np.isfinite(du) & np.isfinite(dv))[0]:   # a NaN separates pieces
        length = max(abs(du[j]), abs(dv[j])) * (t1[j] - t0[j])
        t = np.linspace(t0[j], t1[j], int(math.ceil(length * 2)) + 2)
        uu = np.rint(ua[j] + t * du[j]).astype(int)
        vv = np.rint(va[j] + t * dv[j]).astype(int)
        ok = (uu >= 0) & (uu < n_cols) & (vv >= 0) & (vv < n_rows)
        barrier[vv[ok], uu[ok]] = True


def raster_steps(u: np.ndarray, v: np.ndarray, n: int) -> int:
    """Pixels :func:`rasterize` visits for this polyline (segments clipped to the raster), without drawing."""
    t0, t1 = clip_segments(u, v, n, n)
    du, dv = np.diff(u), np.diff(v)
    hit = (t1 >= t0) & np.isfinite(du) & np.isfinite(dv)   # a NaN separates pieces
    length = np.maximum(np.abs(du), np.abs(dv))[hit] * (t1 - t0)[hit]
    return int(np.sum(np.ceil(length * 2) + 2))
