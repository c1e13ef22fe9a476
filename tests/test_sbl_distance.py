"""Distance to the stability boundary: the exact local minimum on the curve, from cached plant samples."""

from __future__ import annotations

import numpy as np
import pytest

from autotune.analysis import sbl
from autotune.analysis.sbl import Tester as GainPhaseTester, boundary_curves, boundary_distance, complex_root_boundary
from autotune.models import table1_plant
from autotune.models.fractional_tf import FractionalTF


def _nearest_chord(c, kp, ki):
    pts = np.stack([c.kp, c.ki], axis=1)
    a, ab = pts[:-1], pts[1:] - pts[:-1]
    t = np.clip(np.einsum("ij,ij->i", np.array([kp, ki]) - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    proj = a + t[:, None] * ab
    return int(np.argmin(np.hypot(proj[:, 0] - kp, proj[:, 1] - ki)))


@pytest.mark.parametrize("text, lam, kp, ki, tester", [
    ("table1", 0.9, 2.2, 1.4, GainPhaseTester()),
    ("table1", 1.2, -0.5, 3.0, GainPhaseTester.gain_margin(4.5)),
    ("1/((s+1)^3)", 0.6, 5.0, 1.7, GainPhaseTester()),
    ("1/(0.8 s^2.2 + 0.5 s^0.9 + 1)", 1.1, 3.0, 2.0, GainPhaseTester.phase_margin(20)),
    ("exp(-s)/(1+0.1 s)", 1.693, 4.888, -0.94, GainPhaseTester.gain_margin(4.5)),  # the spiral a bounded minimiser missed
])
def test_distance_is_the_minimum_over_the_exact_curve_near_the_nearest_chord(text, lam, kp, ki, tester):
    g = table1_plant() if text == "table1" else FractionalTF.parse(text)
    curves = boundary_curves(g, lam, tester, per_decade=40)
    d = boundary_distance(curves, g, lam, tester, kp, ki)
    c = curves[0]
    i = _nearest_chord(c, kp, ki)
    w = np.geomspace(c.w_rad_s[max(i - 2, 0)], c.w_rad_s[min(i + 3, c.w_rad_s.size - 1)], 100_001)
    for _ in range(2):  # a grid, then a grid between the neighbours of its minimum
        a, b = complex_root_boundary(g, lam, w, tester)
        dist = np.hypot(a - kp, b - ki)
        j = int(np.nanargmin(dist))
        fine = float(dist[j])
        w = np.geomspace(w[max(j - 1, 0)], w[min(j + 1, w.size - 1)], 100_001)
    others = [abs(ki - float(x.ki[0])) if x.kind == "real-root" else abs(kp - float(x.kp[0])) for x in curves[1:]]
    vertex = float(np.min(np.hypot(c.kp - kp, c.ki - ki)))
    want = min([fine, vertex] + others)
    assert d <= want * (1 + 1e-12)  # never above a point of the exact curve in the bracket
    assert d >= want * (1 - 1e-9)  # the two grids leave at most this much above the true minimum


def test_plant_samples_are_cached_read_only_and_the_limit_still_holds(monkeypatch):
    from autotune.errors import ModelError

    g = table1_plant()
    w1, g1 = sbl._plant_samples(g, 40)
    w2, g2 = sbl._plant_samples(table1_plant(), 40)  # the same plant by content: the same arrays
    assert w1 is w2 and g1 is g2
    assert not w1.flags.writeable and not g1.flags.writeable
    np.testing.assert_array_equal(g1, g.freqresp(w1))
    kp, ki = complex_root_boundary(g, 0.9, w1)
    c = boundary_curves(g, 0.9, per_decade=40)[0]
    np.testing.assert_array_equal(c.kp, kp)
    np.testing.assert_array_equal(c.ki, ki)
    monkeypatch.setattr(sbl, "MAX_CURVE_SAMPLES", 100)
    with pytest.raises(ModelError, match="the limit is 100"):
        boundary_curves(g, 0.9, per_decade=40)  # a cached grid is checked too
