"""Stability boundary locus: boundary points are marginally stable, cell interiors keep their label.

- Every sampled point (Kp(w), Ki(w)) of the complex-root boundary makes ``1 + C(jw) G(jw) = 0``
  at its own w (relative to the size of the terms), and ``closed_loop_stability`` does not call
  the loop there stable (a pole on the axis, or too close to marginal to decide).
- Pixels deep inside a cell (>= 3 pixels from every drawn boundary) of ``stability_region`` have
  the cell's closed-loop RHP count, so interior points of stable cells are stable.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from autotune.analysis.sbl import boundary_curves, stability_region
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AnalysisError, AutotuneError, ModelError
from autotune.models import FOPID, loop
from hypothesis import Phase, example

from tests.properties import n_examples, tally, tally_filtered
from tests.strategies import LoopCase, loop_cases

KINDS = ("rational", "rational_delay", "fo_commensurate", "fo_noncommensurate", "unstable", "integrator")


@settings(max_examples=n_examples(200))
@given(loop_cases(kinds=KINDS), st.data())
def test_boundary_points_are_marginally_stable(case, data):
    tally()
    plant, lam = case.plant, case.lam
    try:
        curves = boundary_curves(plant, lam)
    except AutotuneError:
        tally_filtered()
        return
    cr = [c for c in curves if c.kind == "complex-root"][0]
    if cr.kp.size == 0:
        tally_filtered()
        return
    if np.ptp(cr.kp) <= 1e-9 * (1 + np.max(np.abs(cr.kp))) and np.ptp(cr.ki) <= 1e-9 * (1 + np.max(np.abs(cr.ki))):
        tally_filtered()  # the curve collapses to one point where 1 + L vanishes identically (G = s/(s+1): (-1, -1))
        return
    idx = data.draw(st.lists(st.integers(0, cr.kp.size - 1), min_size=1, max_size=4, unique=True))
    for i in idx:
        kp, ki, w = float(cr.kp[i]), float(cr.ki[i]), float(cr.w_rad_s[i])
        g = complex(plant.freqresp(w))
        jl = (1j * w) ** lam
        size = 1.0 + abs(kp * g) + abs(ki * g / jl)
        assert abs(1 + (kp + ki / jl) * g) <= 1e-9 * size, (case, kp, ki, w)
        if not (abs(kp) < 1e8 and abs(ki) < 1e8):
            continue
        if abs(ki) < 1e-8 * max(1.0, abs(kp)):  # the curve's end at the corner (-1/G(0), 0): the pole is within
            tally_filtered()                   # rounding of the branch point s = 0 (w ~ 4e-6 rad/s, Ki ~ 2e-10)
            continue
        try:
            v = closed_loop_stability(loop(FOPID(kp, ki, lam), plant))
        except (AnalysisError, ModelError):
            continue  # "too close to marginal to decide" or "1 + L is identically zero": honest on the boundary
        assert not v.stable, ("a boundary point is called stable", case, kp, ki, w, v)


@settings(max_examples=n_examples(200))
@given(loop_cases(kinds=KINDS), st.data())
def test_interior_points_of_cells_have_the_cells_label(case, data):
    tally()
    plant, lam = case.plant, case.lam
    kp0, ki0 = case.kp, case.ki
    n = 60
    try:
        region = stability_region(plant, lam, (-kp0, 3 * kp0), (-ki0, 3 * ki0), resolution=n)
    except AutotuneError:
        tally_filtered()
        return
    depth = ndimage.distance_transform_edt(np.pad(region.labels >= 0, 1))[1:-1, 1:-1]
    deep = np.argwhere(depth >= 3)
    if deep.size == 0:
        tally_filtered()
        return
    kp_axis = np.linspace(*region.kp_range, n)
    ki_axis = np.linspace(*region.ki_range, n)
    picks = data.draw(st.lists(st.integers(0, len(deep) - 1), min_size=1, max_size=4, unique=True))
    for p in picks:
        r, c = deep[p]
        cell = region.cells[region.labels[r, c]]
        kp, ki = float(kp_axis[c]), float(ki_axis[r])
        try:
            v = closed_loop_stability(loop(FOPID(kp, ki, lam), plant))
        except AutotuneError:
            tally_filtered()
            continue
        assert v.rhp_poles == cell.rhp_poles, (case, (kp, ki), cell, v)
        if cell.inside:
            assert v.stable, ("an interior point of a stable cell is unstable", case, (kp, ki), cell, v)


@settings(phases=[Phase.explicit])
@given(loop_cases(), st.data())
@example(LoopCase("rational", num=((1.0, 1.0),), den=((1.0, 2.0), (1.0, 1.0), (0.5, 0.0)), delay_s=0.0, kp=1.0,
                  ki=1.0, lam=1.0), st.data())
def test_zero_at_origin_sbl_regression(case, data):
    """G = s/(s^2 + s + 0.5), PI: stable iff Kp > -1 and Ki > -0.5; the region over [-1, 3]^2 had one cell."""
    region = stability_region(case.plant, 1.0, (-1.0, 3.0), (-1.0, 3.0), resolution=60)
    v = closed_loop_stability(loop(FOPID(1.0, -0.9, 1.0), case.plant))
    cell = region.cells[region.labels[2, 30]]  # Ki ~ -0.86
    assert v.rhp_poles == cell.rhp_poles, (cell, v)


def test_delay_curves_reach_the_window_regression():
    """23.7 e^-2s / (s + 1) in Kp (-10, 30), Ki (-1, 3) (the long profile's finding): the boundary passes through
    the window once per pi/2 rad/s up to w ~ 711 rad/s (Kp ~ 30), but the curves were sampled linearly only to
    1e3/tau = 500 rad/s, so cells merged across undrawn passes (433 RHP poles inside a cell labelled 423).
    Every deep pixel of every cell now has its cell's count (at most 40 checked, spread over the cells)."""
    plant = LoopCase("rational_delay", num=((23.71373705661655, 0.0),), den=((1.0, 1.0), (1.0, 0.0)),
                     delay_s=2.0, kp=10.0, ki=1.0, lam=1.0).plant
    for window in (((-10.0, 30.0), (-1.0, 3.0)), ((-0.2, 0.2), (-0.05, 0.2))):
        region = stability_region(plant, 1.0, *window, resolution=60)
        depth = ndimage.distance_transform_edt(np.pad(region.labels >= 0, 1))[1:-1, 1:-1]
        deep = np.argwhere(depth >= 3)
        kp_axis, ki_axis = np.linspace(*region.kp_range, 60), np.linspace(*region.ki_range, 60)
        for r, c in deep[np.unique(np.linspace(0, len(deep) - 1, 40).astype(int))] if len(deep) else []:
            cell = region.cells[region.labels[r, c]]
            v = closed_loop_stability(loop(FOPID(float(kp_axis[c]), float(ki_axis[r]), 1.0), plant))
            assert v.rhp_poles == cell.rhp_poles, (window, (kp_axis[c], ki_axis[r]), cell, v)



def test_boundary_point_decided_by_a_rounding_level_coefficient_regression():
    """The rerun's case (2822a2d): G = (s - 1e-5)/(s + 1), the complex-root boundary point at w = 740.5 rad/s (Kp =
    -1 + 1.8e-11, Ki = -1.00001). Q = 1.8e-11 s^2 + 2.2e-16 s + 1.00001e-5: the s coefficient is the rounding of
    1 + Ki - 1e-5 Kp (terms of size 1), but the verdict read its sign as exact and said stable. |Q(j740)| is
    8e-9 of Q's own term sizes (over AXIS_TOL) but 3e-19 of D's and N's, where the rounding happened. Now such a
    coefficient is zero within rounding (stability.cancelled_to_rounding) and the pair is on the axis."""
    plant = LoopCase("rational", num=((1.0, 1.0), (-1e-05, 0.0)), den=((1.0, 1.0), (1.0, 0.0)), delay_s=0.0,
                     kp=1.0, ki=1.0, lam=1.0).plant
    cr = [c for c in boundary_curves(plant, 1.0) if c.kind == "complex-root"][0]
    i = int(np.argmin(np.abs(cr.w_rad_s - 740.5066626488971)))
    try:
        v = closed_loop_stability(loop(FOPID(float(cr.kp[i]), float(cr.ki[i]), 1.0), plant))
    except (AnalysisError, ModelError):
        return  # "too close to marginal to decide" is honest here
    assert not v.stable, v


def test_small_lam_curve_end_closes_the_cells_regression():
    """0.25/(s^2 + 0.5 s^0.25 + 0.5) under Kp + Ki/s^0.125 (the rerun's case, 2822a2d): the complex-root curve
    tends to its w -> 0 end (-2, 0) only like w^0.375, so it stopped short of it at the lowest sample, and
    the gap joined the region of (-4.32, 0.22) (2 RHP poles) to the stable cell of (3.14, 1.51). The end point
    is drawn now: every deep pixel of every cell has its cell's count (every fifth checked)."""
    case = LoopCase("fo_noncommensurate", num=((0.25, 0.0),), den=((1.0, 2.0), (0.5, 0.25), (0.5, 0.0)),
                    delay_s=0.0, kp=5.0, ki=1.0, lam=0.125)
    region = stability_region(case.plant, case.lam, (-5.0, 15.0), (-1.0, 3.0), resolution=60)
    depth = ndimage.distance_transform_edt(np.pad(region.labels >= 0, 1))[1:-1, 1:-1]
    deep = np.argwhere(depth >= 3)
    kp_axis, ki_axis = np.linspace(*region.kp_range, 60), np.linspace(*region.ki_range, 60)
    assert len(deep) > 40
    for r, c in deep[::5]:  # every fifth deep pixel (the case's (-4.32, 0.22) among them)
        cell = region.cells[region.labels[r, c]]
        v = closed_loop_stability(loop(FOPID(float(kp_axis[c]), float(ki_axis[r]), case.lam), case.plant))
        assert v.rhp_poles == cell.rhp_poles, ((kp_axis[c], ki_axis[r]), cell, v)
