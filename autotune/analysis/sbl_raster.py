"""Drawing boundary curves into the (Kp, Ki) raster and finding each cell's deepest pixel (the SBL's cells)."""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.lazy_scipy import ndimage   # loaded on first use, not at import


def clip_segments(u: np.ndarray, v: np.ndarray, n_rows: int, n_cols: int) -> tuple[np.ndarray, np.ndarray]:
    """Liang-Barsky clip of every segment of a polyline to [-1, n] x [-1, n]: parameters (t0, t1)."""
    ua, ub, va, vb = u[:-1], u[1:], v[:-1], v[1:]
    du, dv = ub - ua, vb - va
    t0, t1 = np.zeros_like(du), np.ones_like(du)
    with np.errstate(divide="ignore", invalid="ignore"):
        for p_, q_ in ((-du, ua + 1), (du, n_cols - ua), (-dv, va + 1), (dv, n_rows - va)):
            r = q_ / p_
            t0 = np.where(p_ < 0, np.maximum(t0, r), t0)
            t1 = np.where(p_ > 0, np.minimum(t1, r), t1)
            t1 = np.where((p_ == 0) & (q_ < 0), -1.0, t1)
    return t0, t1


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


def deepest_pixels(depth: np.ndarray, labels: np.ndarray, count: int) -> list[tuple[int, int]]:
    """(row, col) of each cell's deepest pixel, the first in row-major order on ties: one pass, not one per cell."""
    if count == 0:
        return []
    top = np.zeros(count + 1)
    top[1:] = ndimage.maximum(depth, labels, np.arange(1, count + 1))
    flat = labels.ravel()
    at_top = np.nonzero((flat > 0) & (depth.ravel() == top[flat]))[0]
    _, first = np.unique(flat[at_top], return_index=True)
    rows, cols = np.unravel_index(at_top[first], labels.shape)
    return list(zip(rows.tolist(), cols.tolist()))


def raster_steps(u: np.ndarray, v: np.ndarray, n: int) -> int:
    """Pixels :func:`rasterize` visits for this polyline (segments clipped to the raster), without drawing."""
    t0, t1 = clip_segments(u, v, n, n)
    du, dv = np.diff(u), np.diff(v)
    hit = (t1 >= t0) & np.isfinite(du) & np.isfinite(dv)   # a NaN separates pieces
    length = np.maximum(np.abs(du), np.abs(dv))[hit] * (t1 - t0)[hit]
    return int(np.sum(np.ceil(length * 2) + 2))
