"""The stability boundary locus, cross-checked against the independent stability test and margins."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.margins import margins
from autotune.analysis.sbl import MarginSpec, Tester as GainPhaseTester, boundary_curves, complex_root_boundary, stability_region
from autotune.analysis.stability import closed_loop_stability
from autotune.errors import AnalysisError
from autotune.models import FOPID, FractionalTF, fopi, loop, table1_plant

PLANTS = {
    "table1": table1_plant(),
    "fo": FractionalTF.parse("1/(0.8 s^2.2 + 0.5 s^0.9 + 1)"),
    "delay": FractionalTF.parse("exp(-0.2 s)/(s + 1)"),
}


@pytest.mark.parametrize("name", sorted(PLANTS))
@pytest.mark.parametrize("lam", [0.3, 0.8, 1.0, 1.2, 1.7])
def test_boundary_points_are_marginally_stable(name, lam):
    """On the complex-root boundary 1 + C(jw) G(jw) = 0 to 1e-8 (a closed-loop root at jw)."""
    g = PLANTS[name]
    w = np.geomspace(0.05, 20.0, 25)
    kp, ki = complex_root_boundary(g, lam, w)
    for wk, p, i in zip(w, kp, ki):
        c = FOPID(float(p), float(i), lam)
        l_jw = complex(loop(c, g).freqresp(wk))
        scale = 1.0 + abs(l_jw)
        assert abs(1.0 + l_jw) <= 1e-8 * scale, (name, lam, wk)


@pytest.mark.parametrize("name", sorted(PLANTS))
@pytest.mark.parametrize("lam", [0.5, 1.0, 1.3])
def test_crossing_the_boundary_moves_two_poles(name, lam):
    """Independent check: the winding count changes by 2 across the complex-root curve."""
    g = PLANTS[name]
    w = np.geomspace(0.2, 5.0, 9)
    kp, ki = complex_root_boundary(g, lam, w)
    dk, di = complex_root_boundary(g, lam, w * (1 + 1e-6))
    changed = 0
    for p, i, p2, i2 in zip(kp, ki, dk, di):
        t = np.array([p2 - p, i2 - i])
        n = np.array([-t[1], t[0]]) / np.hypot(*t)
        delta = 1e-4 * (1 + math.hypot(p, i))
        a = closed_loop_stability(loop(FOPID(p + delta * n[0], i + delta * n[1], lam), g)).rhp_poles
        b = closed_loop_stability(loop(FOPID(p - delta * n[0], i - delta * n[1], lam), g)).rhp_poles
        assert abs(a - b) in (0, 2)
        changed += abs(a - b) == 2
    assert changed >= len(w) - 1  # transversal crossings everywhere but possibly at one tangency


def test_real_root_boundary_moves_one_pole():
    g = table1_plant()
    for kp in (0.5, 3.0, 10.0):
        above = closed_loop_stability(loop(FOPID(kp, 1e-3, 1.2), g)).rhp_poles
        below = closed_loop_stability(loop(FOPID(kp, -1e-3, 1.2), g)).rhp_poles
        assert above == 0 and below == 1


def test_seed_region_and_distance():
    g = table1_plant()
    reg = stability_region(g, 1.2, (-2, 20), (-1, 20), resolution=200)
    assert reg.contains(2.5732, 1.45204)
    assert not reg.contains(-3.0, 1.0) and not reg.contains(5.0, -0.5)
    # the seed point is closest to the real-root boundary Ki = 0
    assert reg.distance(2.5732, 1.45204) == pytest.approx(1.45204, rel=1e-12)
    # a point left of the curve: distance equals a brute-force minimum over a dense curve
    p = (-0.5, 8.0)
    w = np.geomspace(1e-3, 1e3, 400_000)
    kp, ki = complex_root_boundary(g, 1.2, w)
    brute = min(np.min(np.hypot(kp - p[0], ki - p[1])), abs(p[1]))
    assert -reg.distance(*p) == pytest.approx(brute, rel=1e-6)
    # the curve starts at (-1/G(0), 0)
    kp0, ki0 = complex_root_boundary(g, 1.2, [1e-12])
    assert kp0[0] == pytest.approx(-1 / g.dc_gain(), rel=1e-9) and abs(ki0[0]) < 1e-9
    # each cell's label matches an exact test at a random interior pixel of that cell
    rng = np.random.default_rng(3)
    kp_axis, ki_axis = np.linspace(-2, 20, 200), np.linspace(-1, 20, 200)
    for cell in reg.cells:
        if cell.area_fraction < 0.01:
            continue
        rows, cols = np.nonzero(reg.labels == cell.index)
        for k in rng.choice(rows.size, 5):
            assert reg.contains(kp_axis[cols[k]], ki_axis[rows[k]]) == cell.inside


@pytest.mark.parametrize("lam", [0.4, 1.0, 1.2, 1.6])
def test_gm_and_pm_tester_boundaries_agree_with_margins(lam):
    """A point on the GM tester curve has a phase crossover with |L| = 1/A; on the PM curve, a PM of phi."""
    g = table1_plant()
    a_db, phi = 4.5, 20.0
    for w in (0.5, 2.0, 8.0):
        kp, ki = complex_root_boundary(g, lam, [w], GainPhaseTester.gain_margin(a_db))
        m = margins(loop(FOPID(float(kp[0]), float(ki[0]), lam), g))
        hits = [gm for wp, gm in zip(m.phase_crossovers_rad_s, m.gm_abs_all) if abs(wp / w - 1) < 1e-9]
        assert hits and 20 * math.log10(hits[0]) == pytest.approx(a_db, abs=1e-9)
        kp, ki = complex_root_boundary(g, lam, [w], GainPhaseTester.phase_margin(phi))
        m = margins(loop(FOPID(float(kp[0]), float(ki[0]), lam), g))
        hits = [pm for wc, pm in zip(m.gain_crossovers_rad_s, m.pm_deg_all) if abs(wc / w - 1) < 1e-9]
        assert hits and hits[0] == pytest.approx(phi, abs=1e-9)


@pytest.mark.parametrize("lam", [0.2, 0.6, 1.0, 1.4, 1.8])
def test_every_lam_admits_designs_meeting_the_seed_specs(lam):
    """numerics.md: every lam in (0, 2) admits GM >= 4.5 dB and PM >= 20 deg (not only 1.15..1.25)."""
    reg = stability_region(table1_plant(), lam, (-2, 20), (-1, 20), spec=MarginSpec(4.5, 20.0), resolution=120)
    inside = [c for c in reg.cells if c.inside]
    assert inside
    kp, ki = max(inside, key=lambda c: c.area_fraction).test_point
    m = margins(loop(fopi(kp, ki, lam), table1_plant()))
    assert closed_loop_stability(loop(fopi(kp, ki, lam), table1_plant())).stable
    # GM both ways: any gain in [1/A, A] keeps the loop stable (|gm_db| >= 4.5 on a stable loop)
    assert m.gm_increase_db >= 4.5 and m.gm_decrease_db <= -4.5 and abs(m.gm_db) >= 4.5
    assert m.pm_deg >= 20.0


def test_boundary_kinds():
    curves = boundary_curves(table1_plant(), 1.2)
    assert [c.kind for c in curves] == ["complex-root", "real-root"]
    biproper = FractionalTF.parse("(0.5 s + 1)/(s + 1)")
    kinds = {c.kind: c for c in boundary_curves(biproper, 0.8)}
    assert set(kinds) == {"complex-root", "real-root", "infinite-root"}
    assert kinds["infinite-root"].kp[0] == pytest.approx(-2.0)  # Kp = -a_n/b_n
    # across Kp = -2 the closed loop loses a pole at infinity: stable on one side only near it
    right = closed_loop_stability(loop(FOPID(-1.9, 0.5, 0.8), biproper))
    left = closed_loop_stability(loop(FOPID(-2.1, 0.5, 0.8), biproper))
    assert right.rhp_poles != left.rhp_poles or right.stable != left.stable


def test_bad_window_and_lam():
    from autotune.errors import ModelError

    with pytest.raises(ModelError, match="lam"):
        boundary_curves(table1_plant(), 2.0)
    with pytest.raises(ModelError, match="window"):
        stability_region(table1_plant(), 1.0, (5, 1), (0, 1))


# ----- bounded work (issue 7, class 1) ------------------------------------------------------

@pytest.mark.parametrize("bad", [0, -3, 1, 2.5, math.nan, math.inf, "300", None, True])
def test_resolution_is_validated(bad):
    from autotune.errors import ModelError

    with pytest.raises(ModelError, match=r"resolution must be an integer in \[2, 3000\]"):
        stability_region(table1_plant(), 1.2, (-2, 20), (-1, 20), resolution=bad)


def test_huge_raster_is_refused_before_allocating():
    """resolution 100000 asked numpy for a 10^10-pixel raster; now a ModelError with its size and
    the limit, raised under a 200 MB memory limit (so nothing large was allocated first)."""
    from autotune.errors import ModelError
    from tests.test_bad_input import run_limited

    def run():
        with pytest.raises(ModelError) as exc:
            stability_region(table1_plant(), 1.2, (-2, 20), (-1, 20), resolution=100_000)
        msg = str(exc.value)
        assert "resolution 100000: a 100000 x 100000 raster (1e+10 pixels) needs about 560 GB" in msg, msg
        assert "the limit is 3000 x 3000" in msg, msg

    status, detail = run_limited(run, 60.0, 200)
    assert status == "ok", detail
    stability_region(table1_plant(), 1.2, (-2, 20), (-1, 20), resolution=2)  # the smallest raster works


def test_curve_samples_and_drawing_and_cells_are_capped(monkeypatch):
    from autotune.analysis import sbl
    from autotune.errors import AnalysisError, ModelError

    g = table1_plant()
    for bad in (1, 10**9, 0.5):
        with pytest.raises(ModelError, match=r"per_decade must be an integer in \[2, 10000\]"):
            boundary_curves(g, 1.2, per_decade=bad)
    monkeypatch.setattr(sbl, "MAX_CURVE_SAMPLES", 1000)
    with pytest.raises(ModelError, match=r"per_decade 200: the boundary curve over \d+ decades of w needs \d+ samples; "
                                         r"the limit is 1000"):
        boundary_curves(g, 1.2)
    monkeypatch.undo()
    monkeypatch.setattr(sbl, "MAX_RASTER_STEPS", 100)
    with pytest.raises(AnalysisError, match=r"drawing the boundary curves at resolution 300 visits \d+ pixels; the limit is 100"):
        stability_region(g, 1.2, (-2, 20), (-1, 20))
    monkeypatch.undo()
    monkeypatch.setattr(sbl, "MAX_CELLS", 2)
    with pytest.raises(AnalysisError, match=r"cut the window into 3 cells at resolution 120; the limit is 2"):
        stability_region(g, 1.2, (-2, 20), (-1, 20), resolution=120)


def test_raster_steps_count_what_rasterize_draws():
    """The pre-drawing count equals the pixels the drawing loop visits (so the cap bounds the real work)."""
    from autotune.analysis import sbl_raster

    rng = np.random.default_rng(7)
    for n in (10, 77, 300):
        u, v = rng.uniform(-0.5 * n, 1.5 * n, 50), rng.uniform(-0.5 * n, 1.5 * n, 50)
        t0, t1 = sbl_raster.clip_segments(u, v, n, n)
        visited = 0
        for j in np.nonzero(t1 >= t0)[0]:
            length = max(abs(u[j + 1] - u[j]), abs(v[j + 1] - v[j])) * (t1[j] - t0[j])
            visited += int(math.ceil(length * 2)) + 2
        assert sbl_raster.raster_steps(u, v, n) == visited > 0


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_cells_labelled_in_one_pass_equal_a_mask_per_cell(name):
    """Each cell's test point is its first deepest pixel and its area its pixel share, as a
    full-raster mask per cell (the former O(cells x pixels) loop) computes them."""
    from scipy import ndimage

    reg = stability_region(PLANTS[name], 0.8, (-2, 20), (-1, 20), resolution=150)
    barrier = reg.labels == -1
    depth = ndimage.distance_transform_edt(np.pad(~barrier, 1))[1:-1, 1:-1]
    kp_axis, ki_axis = np.linspace(-2, 20, 150), np.linspace(-1, 20, 150)
    assert len(reg.cells) == reg.labels.max() + 1
    for cell in reg.cells:
        mask = reg.labels == cell.index
        r, c = np.unravel_index(np.where(mask, depth, -1).argmax(), mask.shape)
        assert cell.test_point == (float(kp_axis[c]), float(ki_axis[r]))
        assert cell.area_fraction == pytest.approx(mask.mean(), rel=1e-12)


@pytest.mark.parametrize("name", sorted(PLANTS))
@pytest.mark.parametrize("lam", [0.5, 1.0, 1.5])
def test_real_root_boundary_is_ki_zero_when_g0_is_finite(name, lam):
    """G(0) finite and non-zero (a = 0 < lam): the s = 0 boundary stays Ki = 0, and the exact
    verdict changes across it on a stabilising Kp (origin zeros/poles: tests/test_sbl_origin.py)."""
    g = PLANTS[name]
    real = [c for c in boundary_curves(g, lam) if c.kind == "real-root"]
    assert len(real) == 1 and real[0].ki[0] == 0.0
    kp = 0.05
    below = closed_loop_stability(loop(FOPID(kp, -1e-4, lam), g)).stable
    above = closed_loop_stability(loop(FOPID(kp, 1e-4, lam), g)).stable
    assert below != above


@settings(max_examples=30, deadline=None)
@given(b=st.floats(0.02, 0.5), c=st.floats(0.1, 2.0), a=st.floats(1.0, 5.0), lam=st.floats(0.3, 0.9))
def test_boundary_points_near_the_corner_are_not_called_stable(b, c, a, lam):
    """The SBL's complex-root points of (b s + c)/(s + a) at small w (Kp ~ -a/c, Ki ~ 1e-6): Q = s^lam D +
    (Kp s^lam + Ki) N cancels its s^lam terms to ~1e-5 of their size, so Q is ill-conditioned and its axis
    zeros come from the certified cells, which called a zero 1e-11 off the axis (rounding's side) a pole inside
    or outside: such boundary points were "stable" by turns (the long profile's (0.1 s + 0.5)/(s + 3) at
    lam = 0.5). Each of the first 60 points has a closed-loop pole on the axis, or is too close to decide."""
    plant = FractionalTF.from_terms([(b, 1), (c, 0)], [(1.0, 1), (a, 0)])
    cr = [x for x in boundary_curves(plant, lam) if x.kind == "complex-root"][0]
    for kp, ki, w in list(zip(cr.kp, cr.ki, cr.w_rad_s))[:60]:
        g = complex(plant.freqresp(w))
        assert abs(1 + (kp + ki / (1j * w) ** lam) * g) <= 1e-9 * (1 + abs(kp * g) + abs(ki * g / (1j * w) ** lam))
        try:
            v = closed_loop_stability(loop(FOPID(float(kp), float(ki), lam), plant))
        except AnalysisError:
            continue
        assert not v.stable, (kp, ki, w, v)


@settings(max_examples=25, deadline=None)
@given(wp=st.floats(0.5, 4.0), a=st.floats(0.5, 3.0), lam=st.sampled_from([1.0, 0.8, 1.2]),
       half=st.floats(0.02, 0.3), seed=st.integers(0, 2**16))
def test_cells_around_the_fast_pass_of_an_axis_pole_have_their_labels(wp, a, lam, half, seed):
    """G = 1/((s^2 + wp^2)(s + a)): at w = wp the curve -1/G(jw) passes through (0, 0) so fast that its samples
    beside wp lie far outside a small window around the origin. Clipping those far ends coordinate by coordinate
    turned the chord across the window (the long profile's s/((s - 1)(s^2 + 9)(s^2 + 4 s + 5)): the boundary drawn
    0.1 off, a 3-pole cell absorbing 1-pole points); segments are now clipped along themselves. Deep pixels
    (>= 3 from a boundary) have their cell's closed-loop count."""
    from scipy import ndimage

    plant = FractionalTF.from_terms([(1.0, 0)], [(1.0, 3), (a, 2), (wp**2, 1), (a * wp**2, 0)])
    n = 60
    region = stability_region(plant, lam, (-half, 3 * half), (-half, 3 * half), resolution=n)
    depth = ndimage.distance_transform_edt(np.pad(region.labels >= 0, 1))[1:-1, 1:-1]
    deep = np.argwhere(depth >= 3)
    rng = np.random.default_rng(seed)
    axis = np.linspace(-half, 3 * half, n)
    for r, c in deep[rng.choice(len(deep), size=min(12, len(deep)), replace=False)]:
        cell = region.cells[region.labels[r, c]]
        v = closed_loop_stability(loop(FOPID(float(axis[c]), float(axis[r]), lam), plant))
        assert v.rhp_poles == cell.rhp_poles, ((axis[c], axis[r]), cell, v)


@settings(max_examples=60, deadline=None)
@given(a=st.floats(1e-7, 1e-3), b=st.floats(0.5, 4.0), w=st.floats(30.0, 3e4))
def test_boundary_points_where_d_plus_n_cancels_are_not_called_stable(a, b, w):
    """(s - a)/(s + b) under PI at a boundary point of high w: Kp ~ -1 there, so the s^2 and s coefficients of
    Q = s D + (Kp s + Ki) N cancel to the rounding of terms of size 1, and the verdict read that rounding's sign
    as exact ("stable" by turns; the long profile's (s - 1e-5)/(s + 1) at 740 rad/s). The point is on the axis
    (or too close to decide), never stable."""
    plant = FractionalTF.from_terms([(1.0, 1), (-a, 0)], [(1.0, 1), (b, 0)])
    kp, ki = complex_root_boundary(plant, 1.0, np.array([w]))
    kp, ki = float(kp[0]), float(ki[0])
    g = complex(plant.freqresp(w))
    assert abs(1 + (kp + ki / (1j * w)) * g) <= 1e-9 * (1 + abs(kp * g) + abs(ki * g / w))
    try:
        v = closed_loop_stability(loop(FOPID(kp, ki, 1.0), plant))
    except AnalysisError:
        return
    assert not v.stable, (kp, ki, w, v)
