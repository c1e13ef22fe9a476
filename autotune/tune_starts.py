"""Starting points where the designs are: the labelled stable cells of the stability boundary locus.

The seed's own method. At a few values of lam, the SBL curves of ``C = Kp + Ki/s^lam`` are
drawn into a raster of the design box in symmetric-log coordinates (gains span decades: a
stable set that is 1e-6 of the box in linear measure, e.g. 1/(s+1)^8 under Ms <= 1.4, is a
large part of the symlog raster). Each cell the curves cut out is labelled by one exact
stability test at its deepest pixel (largest cells first, at most ``MAX_CELL_TESTS`` per lam).
Inside the stable cells, the problem's frequency-domain specs are applied pixel by pixel on
one frequency grid of the plant: Ms (``min |1 + L| >= 1/Ms``), the gain margin both ways and
the phase margin (the GM/PM tester conditions of :func:`autotune.analysis.sbl._point_test`,
at the grid's crossings), and the necessary condition ``Kp <= bound`` of a peak-|u| limit on
a strictly proper plant (``u(0+) = Kp`` for a unit setpoint step). These grid checks only
choose where to start; every start is then evaluated by the search and every answer by the
certificate, exactly.

Per lam the candidates are the feasible pixel with the lowest grid ISE (when the objective is a
weighted sum of ISE terms) and the deepest feasible pixel (the one farthest from every
boundary in raster units); without a feasible pixel, the stable pixel closest to meeting the
specs. Bounded work: ``RESOLUTION``^2 pixels, ``MAX_SEGMENT_STEPS`` pixels drawn,
``MAX_CELL_TESTS`` exact tests and ``N_W`` frequencies per lam, all fixed before the work; the grid
checks run in real arithmetic on blocks of ``PIXEL_CHUNK`` pixels (squared moduli, the phase only at
the crossings), on the pixels that meet the Kp limit. The result is kept by content of its inputs
(at most ``MAX_CACHED`` results): a batch re-tunes one plant with several strategies.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from autotune.analysis.frequency import analysis_band, decades
from autotune.analysis.raster_cells import deepest_pixels, distance_to_barrier, label_cells
from autotune.analysis.sbl import BoundaryCurve, boundary_curves, complex_root_boundary
from autotune.analysis.sbl_raster import clip_segments
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.threads import blas_single_threaded
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID, loop
from autotune.problem import Problem

#: lam values tried for an FO-PI (those inside the problem's lam bounds; else an even spread of them)
FO_LAMS = (0.6, 0.8, 1.0, 1.2, 1.4)
RESOLUTION = 160
MAX_CELL_TESTS = 20
MAX_SEGMENT_STEPS = 4_000_000
N_W = 560
GRID_STRIDE = 3  # the grid checks run on every 3rd pixel each way: at most (RESOLUTION / 3)^2 = 2809 pixels
PIXEL_CHUNK = 128  # pixels per vectorised block (N_W values per array: the block stays in cache)
#: the SBL scan that backs a "no stabilising design in the box" verdict: vertical lines, events, exact tests
SCAN_LINES = 120
SCAN_MAX_EVENTS = 400
SCAN_MAX_TESTS = 1500


@dataclass(frozen=True)
class Start:
    """A candidate start: the controller, why it was chosen, and its grid estimates."""

    controller: FOPID
    why: str
    grid_objective: float = math.nan
    grid_ms: float = math.nan


def _symlog(lo: float, hi: float):
    """Forward/inverse maps of [lo, hi] onto [0, 1], logarithmic in |x| above 1e-5 of the largest |bound|
    (a lag-dominated plant's designs have Ki ~ 1e-4 of a [0, 100] box)."""
    s = 1e-5 * max(abs(lo), abs(hi), 1e-300)

    def t(x):
        x = np.asarray(x, dtype=float)
        return np.sign(x) * np.log10(1.0 + np.abs(x) / s)

    t0, t1 = float(t(lo)), float(t(hi))

    def fwd(x):
        return (t(x) - t0) / (t1 - t0)

    def inv(u):
        v = t0 + np.asarray(u, dtype=float) * (t1 - t0)
        return np.clip(np.sign(v) * s * (10.0 ** np.abs(v) - 1.0), lo, hi)

    return fwd, inv


def _draw(barrier: np.ndarray, u: np.ndarray, v: np.ndarray, budget: list) -> None:
    """Mark the pixels of a polyline (pixel coordinates), each segment clipped to the raster first
    (Liang-Barsky, :func:`autotune.analysis.sbl_raster.clip_segments`) and sampled at half-pixel steps, vectorised."""
    n_rows, n_cols = barrier.shape
    ok = np.isfinite(u) & np.isfinite(v)
    seg = ok[:-1] & ok[1:]
    u0, v0 = np.where(ok, u, 0.0), np.where(ok, v, 0.0)
    t0, t1 = clip_segments(u0, v0, n_rows, n_cols)
    seg &= t1 >= t0
    ua, va = u0[:-1][seg], v0[:-1][seg]
    du, dv = np.diff(u0)[seg], np.diff(v0)[seg]
    t0, t1 = t0[seg], t1[seg]
    counts = np.ceil(np.maximum(np.abs(du), np.abs(dv)) * (t1 - t0) * 2).astype(np.int64) + 2
    total = int(counts.sum())
    if total > budget[0]:
        raise AnalysisError(f"drawing the boundary curves needs {total} pixel steps; the limit left is {budget[0]}")
    budget[0] -= total
    if total == 0:
        return
    idx = np.repeat(np.arange(counts.size), counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    t = t0[idx] + (np.arange(total) - start) / np.maximum(counts[idx] - 1, 1) * (t1[idx] - t0[idx])
    uu = np.rint(ua[idx] + t * du[idx]).astype(np.int64)
    vv = np.rint(va[idx] + t * dv[idx]).astype(np.int64)
    keep = (uu >= 0) & (uu < n_cols) & (vv >= 0) & (vv < n_rows)
    barrier[vv[keep], uu[keep]] = True


def _specs(problem: Problem) -> dict:
    """The frequency-domain limits the raster can apply, and the necessary Kp limit of a peak-|u| bound."""
    out = {"ms": math.inf, "gm_db": 0.0, "pm_deg": 0.0, "kp_max": math.inf}
    for k in problem.constraints:
        if k.metric == "ms" and k.op == "<=":
            out["ms"] = min(out["ms"], k.bound)
        elif k.metric == "gm_db" and k.op == ">=" and k.bound > 0:
            out["gm_db"] = max(out["gm_db"], k.bound)
        elif k.metric == "pm_deg" and k.op == ">=" and k.bound > 0:
            out["pm_deg"] = max(out["pm_deg"], k.bound)
        elif k.metric == "u_peak_setpoint" and k.op == "<=" and problem.plant.is_strictly_proper:
            out["kp_max"] = min(out["kp_max"], k.bound)
    return out


def _lams(problem: Problem) -> list[float]:
    d = problem.design
    if "lam" not in d.names:
        return [float(dict(d.fixed).get("lam", 1.0))]
    lo, hi = d.bound_of("lam")
    inside = [v for v in FO_LAMS if lo <= v <= hi]
    if not hi > lo:
        return [float(lo)]
    return inside or [float(v) for v in np.linspace(lo, hi, 5)[1:-1]]


def _grid_checks(kp, ki, lam, w, g_jw, spec, ise_terms):
    """Per pixel: meets the grid specs, min |1 + L|, grid objective (nan when the objective is no ISE sum).

    ``L = Kp G + Ki (jw)^-lam G`` in real arithmetic: its real and imaginary parts are each one
    (pixels x 2) @ (2 x frequencies) product, the tests use ``|1 + L|^2`` and ``|L|^2`` (no square
    roots), the phase is computed only at the samples where ``|L| - 1`` changes sign, the ISE's
    trapezoid rule is one matrix-vector product with ``1 / |1 + L|^2``."""
    b_jw = (1j * w) ** (-lam) * g_jw
    re_, im_ = np.vstack([g_jw.real, b_jw.real]), np.vstack([g_jw.imag, b_jw.imag])
    finite = bool(np.all(np.isfinite(re_)) and np.all(np.isfinite(im_)))
    gains = np.column_stack([kp, ki])
    ok, d2min, obj = np.ones(kp.size, bool), np.empty(kp.size), np.full(kp.size, math.nan)
    ms2 = 1.0 / spec["ms"] ** 2 if math.isfinite(spec["ms"]) else -math.inf
    gm2 = 10 ** (spec["gm_db"] / 10.0)  # the gain-margin factor A, squared
    lw = np.log(w)
    trap = 0.5 * (np.append(lw[1:], lw[-1]) - np.insert(lw[:-1], 0, lw[0]))  # trapezoid weights in ln w
    # the ISE integrand in d ln w: |E|^2 w = num / (w |1 + L|^2), num = 1 (setpoint) or |G|^2 (load)
    nums = [(np.ones(w.size) if which == "setpoint" else np.abs(g_jw) ** 2) / w for which, _ in ise_terms]
    weights = sum(weight * num * trap for (_, weight), num in zip(ise_terms, nums)) if ise_terms else None
    for a in range(0, kp.size, PIXEL_CHUNK):
        b = min(a + PIXEL_CHUNK, kp.size)
        with np.errstate(all="ignore"):
            lr = gains[a:b] @ re_
            li = gains[a:b] @ im_
            li2 = li * li
            d2 = lr + 1.0
            d2 *= d2
            d2 += li2  # |1 + L|^2
            m = d2.min(axis=1) if finite else np.fmin.reduce(d2, axis=1)  # a non-finite sample is left out
        m[np.isnan(m)] = math.inf
        d2min[a:b] = m
        good = np.isfinite(m) & (m >= ms2)
        if spec["pm_deg"] > 0 or spec["gm_db"] > 0:
            with np.errstate(all="ignore"):
                m2 = lr * lr
                m2 += li2  # |L|^2
        if spec["pm_deg"] > 0:  # no gain crossover with a phase margin in [0, pm)
            above = m2 > 1.0  # rows, columns of the crossings (np.nonzero of 2-D: ~10x slower)
            r, c = np.divmod(np.flatnonzero(above[:, :-1] != above[:, 1:]), w.size - 1)
            pm = np.remainder(np.degrees(np.arctan2(li[r, c], lr[r, c])), 360.0) - 180.0
            good[r[(pm >= 0) & (pm < spec["pm_deg"])]] = False
        if spec["gm_db"] > 0:  # no phase crossover with 1/A < |L| < A (a gain in [1/A, A] keeps it stable)
            up = li > 0
            r, c = np.divmod(np.flatnonzero(up[:, :-1] != up[:, 1:]), w.size - 1)
            mc = m2[r, c]
            good[r[(lr[r, c] < 0) & (mc > 1.0 / gm2) & (mc < gm2)]] = False
        ok[a:b] = good
        if ise_terms:
            with np.errstate(all="ignore"):
                inv = 1.0 / d2
                total = inv @ weights
                for (_, weight), num in zip(ise_terms, nums):
                    y0, y1 = num[0] * inv[:, 0], num[1] * inv[:, 1]
                    # tails: high |E|^2 ~ c / w^2 and low |E|^2 w ~ c w^p, p = 2 lam - 1 (> 0 for a finite ISE)
                    # the low tail's exponent from the first two samples (the asymptote 2 lam - 1 is reached
                    # only where Ki |G(0)| w^-lam dominates 1 + Kp G(0), far below the band for small Ki)
                    slope = np.log(y1 / y0) / (lw[1] - lw[0])
                    low = np.where(slope > 0.05, y0 / np.maximum(slope, 0.05), np.inf) if lam > 0.5 else np.inf
                    total += weight * (num[-1] * inv[:, -1] + low)
            obj[a:b] = total / math.pi
    return ok, np.sqrt(d2min), obj


#: samples of a delayed plant's complex-root curve (32 per delay period, up to where it leaves the box for good)
MAX_DELAY_SAMPLES = 400_000


def _complex_root_samples(plant, lam, box) -> tuple[np.ndarray, np.ndarray]:
    """The complex-root curve sampled finely enough to be drawn by chords inside the box.

    Log-spaced at 400 per decade over the plant's band; with dead time tau, also every pi/(16 tau) rad/s
    up to where the curve cannot be in the box any more: a point (Kp, Ki) of the box has
    ``|X + jY| <= max|Kp| + max|Ki| (|sin| + |cos|)(lam pi/2) / w^lam``, so frequencies where
    ``|1/G(jw)|`` exceeds that bound (for good, on the log samples) are left out; coarser chords there
    would cut across the box between far-apart points of an unresolved spiral."""
    (k0, k1), (i0, i1) = box
    n0, d0, delay = plant.split_delay()
    lo, hi = analysis_band(n0, d0, extra=[1.0])
    lo, hi = min(lo, 1e-4), max(hi, 1e4)
    w = np.geomspace(lo, hi, int(400 * decades(lo, hi)))
    if delay > 0:
        with np.errstate(all="ignore"):
            inv = 1.0 / np.abs(plant.freqresp(w))
        a = lam * math.pi / 2
        bound = max(abs(k0), abs(k1)) + max(abs(i0), abs(i1)) * (abs(math.sin(a)) + abs(math.cos(a))) / w**lam
        inside = np.nonzero(~(inv > bound))[0]
        w_max = float(w[inside[-1]]) * 1.5 if inside.size else float(w[0])
        dw = math.pi / (16 * delay)
        count = min(int(w_max / dw) + 2, MAX_DELAY_SAMPLES)
        w = np.union1d(w[w <= w_max], np.linspace(w[0], w_max, count))
    kp, ki = complex_root_boundary(plant, lam, w)
    ok = np.isfinite(kp) & np.isfinite(ki)
    return kp[ok], ki[ok]


def _stable_mask(plant, lam, maps, box, n, tests_left):
    """The raster of the box (rows ki, cols kp) with the SBL's stable cells marked, and the tests used."""
    (k0, k1), (i0, i1) = box
    curves = [c for c in boundary_curves(plant, lam) if c.kind != "complex-root"]
    kp_c, ki_c = _complex_root_samples(plant, lam, box)
    curves.append(BoundaryCurve("complex-root", kp_c, ki_c))
    barrier = np.zeros((n, n), dtype=bool)
    budget = [MAX_SEGMENT_STEPS]
    (fk, inv_k), (fi, inv_i) = maps
    for c in curves:  # the symlog map takes any finite gain: no clipping of coordinates (it bends segments)
        kp, ki = np.asarray(c.kp, float), np.asarray(c.ki, float)
        if c.kind == "real-root":  # a horizontal line: its two ends, exactly
            kp = np.array([k0 - (k1 - k0), k1 + (k1 - k0)])
        if c.kind == "infinite-root":
            ki = np.array([i0 - (i1 - i0), i1 + (i1 - i0)])
        _draw(barrier, fk(kp) * (n - 1), fi(ki) * (n - 1), budget)
    labels, count = label_cells(~barrier)
    if count == 0:
        return np.zeros((n, n), bool), 0
    depth = distance_to_barrier(np.pad(~barrier, 1))[1:-1, 1:-1]
    area = np.bincount(labels.ravel(), minlength=count + 1)[1:]
    top = deepest_pixels(depth, labels, count)
    stable = np.zeros(count + 1, bool)
    tests = 0
    axis = np.linspace(0.0, 1.0, n)
    for idx in np.argsort(-area)[:tests_left]:
        r, col = top[idx]
        kp_t, ki_t = float(inv_k(axis[col])), float(inv_i(axis[r]))
        tests += 1
        try:
            stable[idx + 1] = closed_loop_stability(loop(FOPID(kp_t, ki_t, lam), plant)).stable
        except (ArithmeticError, ModelError):
            continue
    return stable[labels], tests


#: zooms of the raster into the stable pixels closest to the specs when none meets them (a thin feasible set)
ZOOM_LEVELS = 2


def _lam_starts(plant, lam, box, w, g_jw, spec, ise_terms, per_lam):
    """("starts", [Start...]) from the raster of ``box`` at this lam; ("closest", Start, zoom box) when no pixel
    meets the specs; ("none", note) without a stable cell."""
    (k0, k1), (i0, i1) = box
    fk, ik_ = _symlog(k0, k1), _symlog(i0, i1)
    axis = np.linspace(0.0, 1.0, RESOLUTION)
    kp_axis, ki_axis = fk[1](axis), ik_[1](axis)
    try:
        mask, tests = _stable_mask(plant, lam, (fk, ik_), box, RESOLUTION, MAX_CELL_TESTS)
    except (AnalysisError, ModelError) as exc:
        return "none", f"lam = {lam:g}: no SBL raster ({exc})"
    if not mask.any():
        return "none", f"lam = {lam:g}: no stable cell among the {tests} largest tested"
    # the grid checks on every GRID_STRIDE-th pixel each way (a stable set thinner than that: all its pixels)
    sub = mask[::GRID_STRIDE, ::GRID_STRIDE]
    stride = GRID_STRIDE if sub.any() else 1
    sub = sub if sub.any() else mask
    rows_s, cols_s = np.nonzero(sub)
    rows, cols = rows_s * stride, cols_s * stride
    kp, ki = kp_axis[cols], ki_axis[rows]
    # the necessary Kp limit first: the grid checks run on the pixels that meet it (on all when none does,
    # for the stable pixel closest to the specs)
    within = kp <= spec["kp_max"]
    run = within if within.any() else np.ones(kp.size, bool)
    ok, dmin, obj = np.zeros(kp.size, bool), np.full(kp.size, math.nan), np.full(kp.size, math.nan)
    ok[run], dmin[run], obj[run] = _grid_checks(kp[run], ki[run], lam, w, g_jw, spec, ise_terms if lam > 0.5 else [])
    ok &= within
    if not ok.any():
        near = np.where(kp <= spec["kp_max"], dmin, -np.inf)
        j = int(np.argmax(near))
        close = near >= 0.8 * near[j]
        pad = 3 * stride
        r0, r1 = max(int(rows[close].min()) - pad, 0), min(int(rows[close].max()) + pad, RESOLUTION - 1)
        c0, c1 = max(int(cols[close].min()) - pad, 0), min(int(cols[close].max()) + pad, RESOLUTION - 1)
        zoom = ((float(kp_axis[c0]), float(kp_axis[c1])), (float(ki_axis[r0]), float(ki_axis[r1])))
        start = Start(FOPID(float(kp[j]), float(ki[j]), lam), f"lam = {lam:g}: stable SBL cell, closest to the specs",
                      math.nan, 1.0 / dmin[j])
        if not (zoom[0][1] > zoom[0][0] and zoom[1][1] > zoom[1][0]):
            return "none", f"lam = {lam:g}: no pixel meets the specs"
        return "closest", start, zoom
    feas = np.zeros_like(sub)
    feas[rows_s[ok], cols_s[ok]] = True
    depth = distance_to_barrier(np.pad(feas, 1))[1:-1, 1:-1]
    picks = []
    finite = ok & np.isfinite(obj)
    if finite.any():
        j = int(np.argmin(np.where(finite, obj, np.inf)))
        picks.append((j, "lowest grid objective"))
    j = int(np.argmax(np.where(ok, depth[rows_s, cols_s], -1.0)))
    picks.append((j, "deepest point"))
    return "starts", [Start(FOPID(float(kp[j]), float(ki[j]), lam), f"lam = {lam:g}: {why} of the feasible part "
                            "of the stable SBL cells", float(obj[j]), 1.0 / dmin[j]) for j, why in picks[:per_lam]]


#: design_starts results kept, by content of (plant, design box, lam values, specs, objective terms, per_lam);
#: a batch tunes one plant with several strategies (least recently used dropped)
MAX_CACHED = 32
_CACHE: OrderedDict = OrderedDict()
_CACHE_LOCK = threading.Lock()


@blas_single_threaded
def design_starts(problem: Problem, per_lam: int = 2) -> tuple[list[Start], list[str]]:
    """Candidate starts from the SBL's labelled stable cells (best guesses first), and notes on what was done.

    Empty when the design space has no two free gains, or no stable cell was found in the raster. The
    result depends only on the plant, the kp/ki box, the lam values, the raster's specs and the ISE terms:
    it is kept by that content (at most ``MAX_CACHED`` results) and shared by later calls (Starts are frozen)."""
    d = problem.design
    (k0, k1), (i0, i1) = d.bound_of("kp"), d.bound_of("ki")
    if not (k1 > k0 and i1 > i0):
        return [], ["SBL starts need kp and ki free"]
    spec = _specs(problem)
    parts = problem.objective_parts()
    ise_terms = (tuple((m.split("_")[1], float(w)) for m, w in parts)
                 if parts and all(m in ("ise_setpoint", "ise_load") for m, _ in parts) else ())
    key = (problem.plant, (float(k0), float(k1)), (float(i0), float(i1)), tuple(_lams(problem)),
           tuple(sorted(spec.items())), ise_terms, int(per_lam))
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return list(hit[0]), list(hit[1])
    out, notes = _design_starts(problem.plant, ((k0, k1), (i0, i1)), _lams(problem), spec, list(ise_terms), per_lam)
    with _CACHE_LOCK:
        _CACHE[key] = (tuple(out), tuple(notes))
        while len(_CACHE) > MAX_CACHED:
            _CACHE.popitem(last=False)
    return list(out), list(notes)


def _design_starts(plant, box, lams, spec, ise_terms, per_lam) -> tuple[list[Start], list[str]]:
    """:func:`design_starts` on its content: the raster of ``box`` at each lam, zoomed where no pixel meets the specs."""
    n0, d0, _ = plant.split_delay()
    w_lo, w_hi = analysis_band(n0, d0, extra=[1.0])
    w_lo, w_hi = max(w_lo, 1e-5), min(w_hi, 1e6)
    # the band (Ms, margins) and 3 decades below it (the ISE's slow low tail)
    w = np.concatenate([np.geomspace(w_lo * 1e-3, w_lo, N_W // 12, endpoint=False), np.geomspace(w_lo, w_hi, N_W)])
    with np.errstate(all="ignore"):
        g_jw = plant.freqresp(w)
    out: list[Start] = []
    notes: list[str] = []
    fallback: list[Start] = []
    for lam in lams:
        zoom = box
        for level in range(ZOOM_LEVELS + 1):
            got = _lam_starts(plant, lam, zoom, w, g_jw, spec, ise_terms, per_lam)
            if got[0] == "none":
                notes.append(got[1])
                break
            if got[0] == "starts":
                out += got[1]
                break
            if level == ZOOM_LEVELS:  # still no pixel meets the specs: the stable pixel closest to them
                fallback.append(got[1])
                break
            zoom = got[2]  # zoom into the stable pixels closest to the specs
    # best grid objective first, then the rest; the fallbacks (no pixel met the specs) last
    out.sort(key=lambda s: (not math.isfinite(s.grid_objective), s.grid_objective if math.isfinite(s.grid_objective)
                            else 0.0))
    return out + fallback, notes


def _lam_values(problem: Problem) -> list[float]:
    d = problem.design
    if "lam" in d.names:
        lo, hi = d.bound_of("lam")
        return sorted({float(v) for v in np.linspace(lo, hi, 5)})
    return [float(dict(d.fixed).get("lam", 1.0))]


def _scan_lines(curves, k0: float, k1: float, i0: float, i1: float) -> np.ndarray:
    """Kp values of the vertical scan lines: uniform over [k0, k1], plus the midpoints between consecutive
    "events" (the box edges, the curves' ends, their Kp extrema, vertical lines, and where a curve meets
    Ki = 0 or the box's Ki edges), so that a thin cell between two events is still crossed. (Crossings of
    two complex-root branches are not events: a cell cornered only by those can be missed if it is
    thinner than the uniform spacing.)"""
    if not k1 > k0:  # kp fixed: its one line
        return np.array([k0])
    events = [k0, k1]
    for c in curves:
        kp = np.asarray(c.kp, dtype=float)
        kp = kp[np.isfinite(kp)]
        if c.kind == "real-root" or kp.size == 0:
            continue
        if c.kind == "infinite-root":
            events.append(float(kp[0]))
            continue
        d = np.diff(kp)
        turn = np.nonzero(d[:-1] * d[1:] < 0)[0] + 1
        events += [float(kp[0]), float(kp[-1])] + [float(v) for v in kp[turn]]
        ki = np.asarray(c.ki, dtype=float)
        ok = np.isfinite(c.kp) & np.isfinite(ki)
        kpf, kif = np.asarray(c.kp, dtype=float)[ok], ki[ok]
        for level in (0.0, i0, i1):  # where the curve meets Ki = 0 (the real-root line) or the box's edges
            h = kif - level
            j = np.nonzero(h[:-1] * h[1:] < 0)[0]
            t = h[j] / (h[j] - h[j + 1])
            events += [float(v) for v in kpf[j] + t * (kpf[j + 1] - kpf[j])]
    # events closer than 1e-6 of the box width are one (round-off wiggles of a curve make false turns)
    q = np.unique(np.round((np.clip(np.array(events), k0, k1) - k0) / (k1 - k0) * 1e6))
    ev = k0 + q * 1e-6 * (k1 - k0)
    if ev.size > SCAN_MAX_EVENTS:  # still many turns (a delay's spiral): an even subset, bounded
        ev = ev[np.linspace(0, ev.size - 1, SCAN_MAX_EVENTS).astype(int)]
    return np.unique(np.concatenate([np.linspace(k0, k1, SCAN_LINES), 0.5 * (ev[:-1] + ev[1:])]))


def _stable_point_scan(plant, lam: float, box) -> tuple[FOPID | None, int]:
    """A stable (Kp, Ki) of the box at this lam, from the stability boundary locus, or None; and the tests run.

    Every cell of the (Kp, Ki) plane is bounded by the SBL curves (complex-root, Ki = 0, infinite-root),
    so on a vertical line Kp = x the stability verdict is constant between consecutive curve crossings:
    one exact test (``closed_loop_stability``) at the middle of each such interval inside the box labels
    every cell the line crosses. A bounded amount of work: ``SCAN_LINES`` + events lines, at most
    ``SCAN_MAX_TESTS`` tests."""
    (k0, k1), (i0, i1) = box
    curves = boundary_curves(plant, lam)
    segs = []
    for c in curves:
        if c.kind == "complex-root":
            kp, ki = np.asarray(c.kp, float), np.asarray(c.ki, float)
            ok = np.isfinite(kp[:-1]) & np.isfinite(kp[1:]) & np.isfinite(ki[:-1]) & np.isfinite(ki[1:])
            segs.append((kp[:-1][ok], kp[1:][ok], ki[:-1][ok], ki[1:][ok]))
    # real-root lines Ki = const: Ki = 0, or shifted when the plant's zeros at 0 cancel s^lam (sbl.real_root_ki)
    real_ki = [float(c.ki[0]) for c in curves if c.kind == "real-root" and len(c.ki) and i0 < float(c.ki[0]) < i1]
    tests = 0
    for x in _scan_lines(curves, k0, k1, i0, i1):
        ys = [i0, i1] + real_ki
        for a, b, ya, yb in segs:
            hit = (a - x) * (b - x) <= 0
            hit &= a != b
            t = (x - a[hit]) / (b[hit] - a[hit])
            y = ya[hit] + t * (yb[hit] - ya[hit])
            ys += [float(v) for v in y[(y > i0) & (y < i1)]]
        ys = np.unique(ys)
        for y in 0.5 * (ys[:-1] + ys[1:]):
            if tests >= SCAN_MAX_TESTS:
                return None, tests
            tests += 1
            try:
                if closed_loop_stability(loop(FOPID(float(x), float(y), lam), plant)).stable:
                    return FOPID(float(x), float(y), lam), tests
            except ArithmeticError:
                continue
    return None, tests


def _stable_cell(problem: Problem) -> tuple[FOPID | None, str, bool]:
    """A stable design of the box from the stability boundary locus, or None with what was scanned and
    whether the scan was complete (independent of the search: :func:`_stable_point_scan` at a few lam)."""
    d = problem.design
    (k0, k1), (i0, i1) = d.bound_of("kp"), d.bound_of("ki")
    if not i1 > i0:
        return None, "the stability boundary locus was not scanned (ki is fixed)", False
    lams = _lam_values(problem)
    total = 0
    for lam in lams:
        try:
            found, tests = _stable_point_scan(problem.plant, lam, ((k0, k1), (i0, i1)))
        except (AnalysisError, ModelError) as exc:
            return None, f"the stability boundary locus at lam = {lam:g} could not be scanned ({exc})", False
        total += tests
        if found is not None:
            return found, "", True
        if tests >= SCAN_MAX_TESTS:
            return None, f"the stability boundary locus scan stopped at its limit of {SCAN_MAX_TESTS} tests", False
    lines = f"{SCAN_LINES}+ scan lines of kp [{k0:g}, {k1:g}]" if k1 > k0 else f"the line kp = {k0:g}"
    return None, (f"no cell of the stability boundary locus crossed by {lines} x ki [{i0:g}, {i1:g}] is stable at "
                  f"lam = {', '.join(f'{v:g}' for v in lams)} ({total} exact tests)"), True


def warm_unit_point(problem: Problem, names, warm) -> np.ndarray:
    """The unit-box point of a warm start: a FOPID (or anything with its attributes, e.g. a TuningResult's
    controller) or a mapping {parameter: value}; parameters it does not give start at the box centre.
    ValueError naming ``warm_start`` for anything else or a non-finite value; values outside the box are clipped."""
    c = getattr(warm, "controller", warm)
    out = []
    for name in names:
        lo, hi = problem.design.bound_of(name)
        v = c.get(name) if isinstance(c, dict) else getattr(c, name, None)
        if isinstance(c, dict) and set(c) - {"kp", "ki", "lam", "kd", "mu"}:
            raise ValueError(f"warm_start: unknown parameter(s) {sorted(set(c) - {'kp', 'ki', 'lam', 'kd', 'mu'})}")
        if v is None and not isinstance(c, (dict, FOPID)):
            raise ValueError(f"warm_start must be a FOPID, a TuningResult or a mapping of parameters, got {warm!r}")
        if v is None:
            out.append(0.5)
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            raise ValueError(f"warm_start: {name} must be a finite number, got {v!r}")
        out.append((float(v) - lo) / (hi - lo))
    return np.clip(np.array(out, dtype=float), 0.0, 1.0)


def _violation(g: np.ndarray) -> float:
    g = np.asarray(g, dtype=float)
    return float(np.sum(np.maximum(g, 0.0))) + (1e3 if g.size and g[0] > 0 else 0.0)  # unstable: last


def local_starts(plain, k: int, warm_u: np.ndarray | None, fallback,
                 seed: int = 0) -> tuple[list[np.ndarray], list[str]]:
    """Start points for a local solver: the warm start when the search finds it feasible, else the SBL
    starts (``plain.extras["starts"]``) evaluated in their grid order until ``k`` feasible ones are found,
    ranked feasible first by objective; ``fallback()`` (the box sample) only when the geometry gives none.
    When a start with a lower objective was infeasible (a constraint the raster cannot see), the best
    feasible start is first moved towards it by bisection. ``seed`` > 0: ``fallback(seed - 1)`` instead."""
    notes: list[str] = []
    if seed:  # another seed: another method's start (the box sample, with its own seed)
        return fallback(seed - 1), [f"seed {seed}: starts from Latin-hypercube box samples (their seed {seed - 1})"]
    scored = []
    if warm_u is not None:
        g = plain.g(warm_u)
        scored.append((_violation(g), plain.f(warm_u), warm_u))
        if scored[0][0] <= WARM_VIOLATION and k <= 1:  # the neighbour's optimum: on or just past a constraint
            return [warm_u], ["warm start: the given design is stable and meets every constraint at search fidelity "
                              f"to within {WARM_VIOLATION:g} (scaled)"]
    geo = plain.extras.get("starts")
    cands = geo() if callable(geo) else []
    for u in cands:
        scored.append((_violation(plain.g(u)), plain.f(u), u))
        if sum(1 for v, _, _ in scored if v <= 1e-9) >= k:
            break
    if not cands and warm_u is None:
        info = plain.extras.get("starts_info", {})
        notes.append("no start from the stability boundary locus (" + "; ".join(info.get("notes", [])[:2])
                     + "): box samples used")
        return fallback(0), notes
    scored.sort(key=lambda t: (t[0] > 1e-9, t[0] if t[0] > 1e-9 else t[1]))
    if scored and scored[0][0] <= 1e-9:  # towards a lower objective the specs the raster could not apply cut off
        better = [t for t in scored if t[0] > 1e-9 and t[0] < 1e3 and t[1] < scored[0][1]]
        if better:
            u = _bisect(plain, scored[0][2], min(better, key=lambda t: t[1])[2])
            scored.insert(0, (0.0, plain.f(u), u))
            notes.append(f"start moved towards the lowest-objective SBL start by {BISECTIONS} bisections (the "
                         "constraints the raster cannot apply, e.g. time-domain ones, cut it off)")
    return [t[2] for t in scored], notes


#: a warm start is used alone when its summed scaled violation is at most this (a neighbour's optimum sits on a
#: constraint: a neighbouring plant puts it just past it)
WARM_VIOLATION = 0.05

#: bisection steps from a feasible start towards an infeasible one with a lower objective
BISECTIONS = 5


def _bisect(plain, ok: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """The last feasible point of ``BISECTIONS`` bisections of the segment from feasible ``ok`` to ``bad``."""
    for _ in range(BISECTIONS):
        mid = 0.5 * (ok + bad)
        if _violation(plain.g(mid)) <= 1e-9:
            ok = mid
        else:
            bad = mid
    return ok


__all__ = ["Start", "design_starts", "local_starts", "warm_unit_point"]
