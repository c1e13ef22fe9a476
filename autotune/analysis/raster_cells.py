"""The cells of a raster and their depth: connected components (4-connected, like ``scipy.ndimage.label``),
the exact Euclidean distance of each pixel to the nearest barrier pixel, and each cell's deepest pixel.

The tuner's SBL starts (:mod:`autotune.tune_starts`, a 160 x 160 raster per lam) and the SBL command's cells
need these on every tune. ``scipy.ndimage`` gives them, but importing it costs ~0.3 s of a fresh process (it
brings scipy.special, scipy.linalg and scipy's array-API layer), half of a whole seed tune. Here they
are in numpy, in bounded work: labelling is O(pixels) (runs of each row joined to the overlapping runs of the
row below, a union-find over those joins); the distance is the separable exact transform, a column pass in
closed form and then one vectorised row pass per horizontal offset (at most ``side``), on the rows where a
pixel can still get nearer, stopping when none can (1-2 ms at 162 x 162 measured, up to twice ndimage's time).
Rasters above NUMPY_MAX_PIXELS (the SBL command at high resolution, where those passes would cost more than
the import) go to ``scipy.ndimage``. Both agree exactly (integer squared distances; labels numbered by each
cell's first pixel in row-major order); the tests cross-check them.
"""

from __future__ import annotations

import numpy as np

#: rasters up to this many pixels are done here (up to ~400 x 400); larger ones by scipy.ndimage
NUMPY_MAX_PIXELS = 160_000
#: offsets of the distance's row pass between checks of which rows can still improve
ROW_PASS_BLOCK = 4


def label_cells(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """``(labels, count)``: the 4-connected components of the True pixels of a 2-D boolean ``mask``, numbered
    1..count by their first pixel in row-major order (0 on False pixels): ``scipy.ndimage.label``'s answer."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"label_cells takes a 2-D mask, got shape {mask.shape}")
    if mask.size > NUMPY_MAX_PIXELS:
        from scipy import ndimage

        labels, count = ndimage.label(mask)
        return labels, int(count)
    n_rows, n_cols = mask.shape
    labels = np.zeros(mask.shape, dtype=np.int32)
    if not mask.any():
        return labels, 0
    edge = np.diff(np.pad(mask, ((0, 0), (1, 1))).astype(np.int8), axis=1)
    rs, cs = np.nonzero(edge == 1)        # run starts (row, first column), row-major: runs in raster order
    _, ce = np.nonzero(edge == -1)        # run ends (one past the last column), same order
    runs = rs.size
    # joins: run b of row r + 1 overlaps run a of row r when a's columns [cs, ce) meet b's
    key_start, key_end = rs * (n_cols + 1) + cs, rs * (n_cols + 1) + ce   # increasing in raster order
    below = rs > 0
    b_idx = np.nonzero(below)[0]
    row_above = (rs[b_idx] - 1) * (n_cols + 1)
    first = np.searchsorted(key_end, row_above + cs[b_idx], side="right")   # first run above ending past b's start
    last = np.searchsorted(key_start, row_above + ce[b_idx], side="left")   # runs above starting before b's end
    count_j = np.maximum(last - first, 0)
    a_idx = np.repeat(first, count_j) + (np.arange(count_j.sum()) - np.repeat(np.cumsum(count_j) - count_j, count_j))
    b_all = np.repeat(b_idx, count_j)
    parent = list(range(runs))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]   # path halving
            i = parent[i]
        return i

    for a, b in zip(a_idx.tolist(), b_all.tolist()):
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)   # the root is the cell's first run
    roots = np.fromiter((root(i) for i in range(runs)), dtype=np.int64, count=runs)
    is_root = roots == np.arange(runs)
    number = np.cumsum(is_root)            # cells numbered by their first run, i.e. first pixel in raster order
    run_label = number[roots]
    labels.ravel()[np.flatnonzero(mask)] = np.repeat(run_label, ce - cs)
    return labels, int(is_root.sum())


def distance_to_barrier(mask: np.ndarray) -> np.ndarray:
    """The Euclidean distance (in pixels) of each True pixel of a 2-D ``mask`` to the nearest False pixel (0 on
    False pixels): ``scipy.ndimage.distance_transform_edt(mask)``. The mask needs a False pixel (callers pad the
    raster with a frame of them)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"distance_to_barrier takes a 2-D mask, got shape {mask.shape}")
    if mask.all():
        raise ValueError("distance_to_barrier needs a False pixel to measure to (pad the raster)")
    if mask.size > NUMPY_MAX_PIXELS:
        from scipy import ndimage

        return ndimage.distance_transform_edt(mask)
    n_rows, n_cols = mask.shape
    big = n_rows + n_cols + 1
    idx = np.arange(n_rows, dtype=np.int32)[:, None]
    # the column pass: the vertical distance to the nearest False pixel of the column (big where none)
    above = np.maximum.accumulate(np.where(mask, -big, idx), axis=0)
    below = np.minimum.accumulate(np.where(mask, 2 * big, idx)[::-1], axis=0)[::-1]
    g = np.minimum(np.minimum(idx - above, below - idx), big).astype(np.int32)
    g2 = g * g
    # the row pass: d^2(i, j) = min_k (j - k)^2 + g(i, k)^2 over the offsets d = |j - k|, ROW_PASS_BLOCK at a
    # time, on the rows where some pixel's d^2 still exceeds d^2 (no later offset can improve the others)
    d2 = g2.copy()
    rows = np.arange(n_rows)
    row_max = d2.max(axis=1)
    d = 1
    while d < n_cols:
        rows = rows[row_max[rows] > d * d]
        if rows.size == 0:
            break
        sub, g2_rows = d2[rows], g2[rows]
        for k in range(d, min(d + ROW_PASS_BLOCK, n_cols)):
            np.minimum(sub[:, :-k], k * k + g2_rows[:, k:], out=sub[:, :-k])   # the False pixel k to the right
            np.minimum(sub[:, k:], k * k + g2_rows[:, :-k], out=sub[:, k:])   # and k to the left
        d2[rows] = sub
        row_max[rows] = sub.max(axis=1)
        d += ROW_PASS_BLOCK
    return np.sqrt(d2.astype(float))


def deepest_pixels(depth: np.ndarray, labels: np.ndarray, count: int) -> list[tuple[int, int]]:
    """(row, col) of each cell's deepest pixel (cells 1..count of ``labels``), the first in row-major order on
    ties (``scipy.ndimage.maximum_position``'s choice): one pass, not one per cell."""
    if count == 0:
        return []
    flat = labels.ravel()
    dflat = np.asarray(depth, dtype=float).ravel()
    top = np.full(count + 1, -np.inf)
    np.maximum.at(top, flat, dflat)
    at_top = np.nonzero((flat > 0) & (dflat == top[flat]))[0]
    _, first = np.unique(flat[at_top], return_index=True)
    rows, cols = np.unravel_index(at_top[first], labels.shape)
    return list(zip(rows.tolist(), cols.tolist()))


__all__ = ["label_cells", "distance_to_barrier", "deepest_pixels", "NUMPY_MAX_PIXELS"]
