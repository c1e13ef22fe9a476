"""The SBL raster's cells in numpy (autotune.analysis.raster_cells) against scipy.ndimage, an independent
implementation: the same labels, the same exact Euclidean distances, and each cell's first deepest pixel."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import ndimage

from autotune.analysis import raster_cells
from autotune.analysis.raster_cells import deepest_pixels, distance_to_barrier, label_cells


@st.composite
def masks(draw):
    """Random rasters: speckle of any density, or long barrier lines (rows, columns, diagonals) with holes, the
    shapes the SBL curves draw."""
    rows, cols = draw(st.integers(1, 70)), draw(st.integers(1, 70))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if draw(st.booleans()):
        return rng.random((rows, cols)) < draw(st.floats(0.02, 0.98))
    m = np.ones((rows, cols), bool)
    for _ in range(draw(st.integers(0, 8))):
        kind = rng.integers(3)
        if kind == 0:
            m[rng.integers(rows), :] = False
        elif kind == 1:
            m[:, rng.integers(cols)] = False
        else:
            k = rng.integers(-rows, cols)
            r = np.arange(rows)
            c = r + k
            ok = (c >= 0) & (c < cols)
            m[r[ok], c[ok]] = False
    return m & (rng.random((rows, cols)) < draw(st.sampled_from([1.0, 0.999, 0.98])))


@settings(max_examples=400, deadline=None)
@given(masks())
def test_labels_and_distances_equal_ndimage(mask):
    labels, count = label_cells(mask)
    ref, ref_count = ndimage.label(mask)
    assert count == ref_count
    np.testing.assert_array_equal(labels, ref)
    padded = np.pad(mask, 1)
    np.testing.assert_array_equal(distance_to_barrier(padded), ndimage.distance_transform_edt(padded))


@settings(max_examples=200, deadline=None)
@given(masks())
def test_deepest_pixel_is_each_cells_first_maximum(mask):
    labels, count = label_cells(mask)
    depth = distance_to_barrier(np.pad(mask, 1))[1:-1, 1:-1]
    got = deepest_pixels(depth, labels, count)
    want = [tuple(int(i) for i in np.unravel_index(np.where(labels == k, depth, -1.0).argmax(), depth.shape))
            for k in range(1, count + 1)]
    assert got == want


def test_large_rasters_go_to_ndimage_and_agree_with_the_numpy_path(monkeypatch):
    """Above NUMPY_MAX_PIXELS the answer is ndimage's; the numpy path, forced there, gives the same."""
    rng = np.random.default_rng(7)
    mask = np.pad(rng.random((420, 430)) < 0.995, 1)
    mask[200, :] = False
    assert mask.size > raster_cells.NUMPY_MAX_PIXELS
    big_labels, big_count = label_cells(mask)
    big_depth = distance_to_barrier(mask)
    monkeypatch.setattr(raster_cells, "NUMPY_MAX_PIXELS", mask.size)
    labels, count = label_cells(mask)
    assert count == big_count
    np.testing.assert_array_equal(labels, big_labels)
    np.testing.assert_array_equal(distance_to_barrier(mask), big_depth)


def test_edge_cases_and_bad_input():
    assert label_cells(np.zeros((3, 4), bool))[1] == 0
    labels, count = label_cells(np.ones((3, 4), bool))
    assert count == 1 and (labels == 1).all()
    np.testing.assert_array_equal(distance_to_barrier(np.array([[True, False, True, True]])), [[1, 0, 1, 2]])
    with pytest.raises(ValueError, match="needs a False pixel"):
        distance_to_barrier(np.ones((2, 2), bool))
    with pytest.raises(ValueError, match="2-D"):
        label_cells(np.ones(5, bool))
    assert deepest_pixels(np.zeros((2, 2)), np.zeros((2, 2), int), 0) == []
