"""Stability boundary locus (SBL) of ``C = Kp + Ki / s**lam`` around a plant G, in the (Kp, Ki) plane.

At ``s = jw`` write ``-1 / G_t(jw) = X(w) + j Y(w)`` with the gain-phase margin tester
``G_t = A e^{-j phi} G`` (A = 1, phi = 0: plain stability). ``1 + C G_t = 0`` on the
imaginary axis gives the complex-root boundary

    Ki(w) = -Y w**lam / sin(lam pi/2),    Kp(w) = X + Y cot(lam pi/2),

the real-root boundary (a root at s = 0, phi = 0; with ``G ~ g0 s^a`` near 0: ``Ki = 0``
for a < lam, ``Ki = -1/(A g0)`` for a = lam, none for a > lam, see :func:`real_root_ki`),
and the infinite-root boundary ``Kp = -a_n / (A b_n)`` for a biproper delay-free plant
(``1 + C A G -> 1 + Kp A b_n/a_n`` as s -> inf; a strictly proper plant has none). The curves cut the plane into cells; each cell is labelled by one
exact stability test (:func:`autotune.analysis.stability.closed_loop_stability`) at its
deepest interior point. ``contains`` is always the exact test, never the picture.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from autotune.analysis.frequency import analysis_band, decades
from autotune.analysis.local_taylor import integer_coefs
from autotune.analysis.raster_cells import deepest_pixels, distance_to_barrier, label_cells
from autotune.analysis.sbl_distance import boundary_distance
from autotune.analysis.sbl_raster import framed_polyline, raster_steps, rasterize
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.threads import blas_single_threaded
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID, loop
from autotune.models.fractional_tf import FractionalTF


#: Size limits, each checked before the allocation or the work it bounds.
MIN_RESOLUTION = 2  # pixels per side of the cell raster
MAX_RESOLUTION = 3000  # 9e6 pixels, about 500 MB at the peak of labelling
RASTER_BYTES_PER_PIXEL = 56  # measured peak of stability_region (masks, labels, distance map): ~50
MAX_PER_DECADE = 10_000  # boundary-curve samples per decade of w
MAX_CURVE_SAMPLES = 2_000_000  # boundary-curve samples in all (16 MB per array)
MAX_RASTER_STEPS = 50_000_000  # pixels visited drawing the curves into the raster (a few seconds)
MAX_CELLS = 2000  # cells of one window, each labelled by an exact stability test
#: the plant's response on the boundary-curve samples is kept per (plant, per_decade), by content, for grids
#: of at most this many samples (16 bytes each), at most SAMPLE_CACHE_ENTRIES of them (least recently used dropped)
MAX_CACHED_SAMPLES = 1 << 16
SAMPLE_CACHE_ENTRIES = 16


@dataclass(frozen=True)
class BoundaryCurve:
    """One boundary: ``kind`` is "complex-root", "real-root" or "infinite-root"."""

    kind: str
    kp: np.ndarray
    ki: np.ndarray
    w_rad_s: np.ndarray | None = None

    def __post_init__(self):
        for a in (self.kp, self.ki, self.w_rad_s):
            if a is not None:
                a.setflags(write=False)


@dataclass(frozen=True)
class Tester:
    """Gain-phase margin tester ``A e^{-j phi}``; A = 1, phi = 0 is the plain stability boundary."""

    gain_abs: float = 1.0
    phase_deg: float = 0.0

    @classmethod
    def gain_margin(cls, gm_db: float) -> "Tester":
        return cls(10 ** (gm_db / 20.0), 0.0)

    @classmethod
    def phase_margin(cls, pm_deg: float) -> "Tester":
        return cls(1.0, pm_deg)

    @property
    def factor(self) -> complex:
        return self.gain_abs * complex(math.cos(math.radians(self.phase_deg)), -math.sin(math.radians(self.phase_deg)))


def _validate_lam(lam: float) -> float:
    lam = float(lam)
    if not (0.0 < lam < 2.0):
        raise ModelError(f"lam must be in (0, 2) for the stability boundary locus, got {lam}")
    return lam


def complex_root_boundary(plant: FractionalTF, lam: float, w_rad_s, tester: Tester = Tester()):
    """``(Kp(w), Ki(w))`` of the complex-root boundary at frequencies ``w_rad_s`` (rad/s)."""
    lam = _validate_lam(lam)
    w = np.asarray(w_rad_s, dtype=float)
    with np.errstate(all="ignore"):
        return _boundary_from_response(plant.freqresp(w), w, lam, tester)


def _boundary_from_response(g_jw: np.ndarray, w: np.ndarray, lam: float, tester: Tester):
    """:func:`complex_root_boundary` from the plant's response ``G(jw)`` at ``w`` (lam validated)."""
    with np.errstate(all="ignore"):   # |1/G| beyond the float range at extreme w: inf samples, no warning
        m = -1.0 / (tester.factor * g_jw)
        x, y = m.real, m.imag
        s = math.sin(lam * math.pi / 2)
        ki = -y * w**lam / s
        kp = x + y * (math.cos(lam * math.pi / 2) / s)
    return kp, ki


def origin_asymptote(plant: FractionalTF) -> tuple[float, float]:
    """``(a, g0)`` with ``G(s) ~ g0 s**a`` as s -> 0 (a > 0: zeros at the origin, a < 0: poles there).

    A delay factor tends to 1 at s = 0, so delayed terms of the lowest order add their
    coefficients; if they cancel, the behaviour at 0 is not this leading term and an
    AnalysisError says so (never a silently wrong boundary)."""
    num, den = plant.num, plant.den
    if num.is_zero:
        raise ModelError("plant: the numerator is zero, there is no loop to analyse")
    n0, d0 = num.lowest_order, den.lowest_order
    cn = sum(t.coef for t in num.terms if t.order == n0)
    cd = sum(t.coef for t in den.terms if t.order == d0)
    if cn == 0.0 or cd == 0.0:
        raise AnalysisError(f"plant: the delayed terms of order {n0 if cn == 0.0 else d0:g} cancel at s = 0; "
                            "its behaviour near s = 0 (the real-root boundary) is not resolved")
    return float(n0 - d0), float(cn / cd)


def real_root_ki(plant: FractionalTF, lam: float, tester: Tester = Tester()) -> float | None:
    """The real-root (s = 0) boundary ``Ki = value`` for ``Kp + Ki/s^lam`` and tester ``A``, or None.

    With ``G ~ g0 s^a`` near 0, ``1 + C A G = 1 + Kp A G + Ki A g0 s^(a - lam) (1 + o(1))``:
    a < lam: the Ki term dominates, a closed-loop root passes through s = 0 as Ki changes
    sign, the boundary is ``Ki = 0`` (a = 0: G(0) finite; a < 0: poles at the origin);
    a = lam: the controller's s^lam cancels the plant's zero, ``1 + CG -> 1 + Ki A g0``,
    the boundary is ``Ki = -1 / (A g0)``; a > lam: ``1 + CG -> 1`` for all gains, no
    root reaches 0 and there is no real-root boundary. A phase tester (phi != 0) has none:
    ``1 + Ki A e^{-j phi} g0`` has no real zero. Orders within 1e-12 count as equal."""
    lam = _validate_lam(lam)
    if tester.phase_deg != 0.0:
        return None
    a, g0 = origin_asymptote(plant)
    if abs(a - lam) <= 1e-12:
        return -1.0 / (tester.gain_abs * g0)
    return 0.0 if a < lam else None


def _int_arg(name: str, value, lo: int, hi: int, why: str = "") -> int:
    """``value`` as an int in ``[lo, hi]`` (integral floats allowed), else a ModelError naming ``name``."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
    if ok and math.isfinite(value) and float(value).is_integer() and lo <= value <= hi:
        return int(value)
    if ok and math.isfinite(value) and float(value).is_integer() and value > hi and why:
        raise ModelError(why)
    raise ModelError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")


def _frequency_samples(plant: FractionalTF, per_decade: int = 200) -> np.ndarray:
    return _sample_grid(plant, per_decade)[0]


#: with dead time tau, linear samples over (0, w_end] at this many per rad/s times tau (20 per radian of delay phase)
DELAY_SAMPLES_PER_RAD = 20.0


def _sample_grid(plant: FractionalTF, per_decade, w_delay_to: float | None = None):
    """The samples and what the sample limit is checked on: ``(per_decade, lo, hi, count, w_end)``. With dead
    time the delay's phase roll is resolved linearly up to ``w_end = max(1e3 / tau, w_delay_to)``."""
    per_decade = _int_arg("per_decade", per_decade, 2, MAX_PER_DECADE)
    lo, hi = analysis_band(plant.num.without_delay(), plant.den, extra=[1.0])
    lo, hi = min(lo, 1e-4), max(hi, 1e4)
    n = int(per_decade * decades(lo, hi))
    delays = plant.num.delays()
    tau = delays[-1] if delays and delays[-1] > 0 else 0.0
    w_end = max(1e3 / tau, w_delay_to or 0.0) if tau else 0.0
    n_delay = int(math.ceil(DELAY_SAMPLES_PER_RAD * w_end * tau)) if tau else 0
    need = (per_decade, lo, hi, n + n_delay, w_end)
    _check_samples(*need)
    w = np.logspace(math.log10(lo), math.log10(hi), n)
    if n_delay:
        w = np.union1d(w, np.linspace(w[0], w_end, n_delay))
    return w, need


def _check_samples(per_decade: int, lo: float, hi: float, n: int, w_end: float = 0.0) -> None:
    if n > MAX_CURVE_SAMPLES:  # the band spans every break frequency: at most ~620 decades
        why = f" and the dead time's phase resolved up to w = {w_end:.4g} rad/s (where the window's gains reach)" \
            if w_end else ""
        raise ModelError(f"per_decade {per_decade}: the boundary curve over {decades(lo, hi):.0f} decades of w"
                         f"{why} needs {n} samples; the limit is {MAX_CURVE_SAMPLES} (narrow the window)")


def window_reach(plant: FractionalTF, lam: float, tester: Tester, kp_range, ki_range) -> float | None:
    """With dead time, a frequency above every w at which this tester's boundary can pass through the window
    (there ``|C(jw)| g |G(jw)| = 1`` with ``|C(jw)| <= K + I w^-lam``, K and I the window's largest gains): the
    delay's phase turns the curve through the window once per pi / tau of w, so it must be resolved that far.
    None without dead time, or when |G| does not decay (a neutral loop: passes at every frequency)."""
    n0, d0, tau = plant.split_delay()
    r = d0.degree - n0.degree
    if not tau or n0.is_zero or r <= 0:
        return None
    big_k = max(abs(float(x)) for x in kp_range)
    big_i = max(abs(float(x)) for x in ki_range)
    def top(q):  # |leading coefficient|: |G(jw)| ~ top(N0) / top(D0) w^-r far up
        return abs(sum(t.coef for t in q.terms if t.order == q.degree))

    cg = tester.gain_abs * top(n0) / top(d0)
    w_asym = max((cg * big_k) ** (1 / r), (cg * big_i) ** (1 / (r + lam)) if big_i else 0.0)
    lo, hi = analysis_band(n0, d0, extra=[1.0])
    w = np.geomspace(min(lo, 1e-4), max(hi, 1e4, 10 * w_asym), 2000)
    with np.errstate(all="ignore"):
        reach = tester.gain_abs * np.abs(plant.freqresp(w)) * (big_k + big_i * w ** -lam) >= 1.0
    return 1.25 * float(w[reach].max()) if reach.any() else None


_SAMPLES: OrderedDict = OrderedDict()
_SAMPLES_LOCK = threading.Lock()


def _plant_samples(plant: FractionalTF, per_decade, w_delay_to: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(w, G(jw))`` on :func:`_frequency_samples`, kept per (plant, per_decade) by content (read-only arrays):
    a tuner asks for the curves at every lam it tries, and only the lam-dependent part of the curve changes.
    The sample limit is checked on every call, cached or not."""
    key = (plant, per_decade, w_delay_to)
    with _SAMPLES_LOCK:
        hit = _SAMPLES.get(key)
        if hit is not None:
            _SAMPLES.move_to_end(key)
    if hit is not None:
        w, g_jw, need = hit
        _check_samples(*need)
        return w, g_jw
    w, need = _sample_grid(plant, per_decade, w_delay_to)
    with np.errstate(all="ignore"):
        g_jw = plant.freqresp(w)
    if w.size > MAX_CACHED_SAMPLES:
        return w, g_jw
    w.setflags(write=False)
    g_jw.setflags(write=False)
    with _SAMPLES_LOCK:
        _SAMPLES[key] = (w, g_jw, need)
        while len(_SAMPLES) > SAMPLE_CACHE_ENTRIES:
            _SAMPLES.popitem(last=False)
    return w, g_jw


def boundary_curves(plant: FractionalTF, lam: float, tester: Tester = Tester(),
                    per_decade: int = 200, w_delay_to: float | None = None) -> tuple[BoundaryCurve, ...]:
    """All boundaries of the (Kp, Ki) plane for this plant, lam and tester (curve sampled
    ``per_decade`` points per decade of w; distances refine on the exact curve anyway; with dead time
    linearly up to ``w_delay_to`` at least, :func:`window_reach`)."""
    lam = _validate_lam(lam)
    plant.require_proper("plant")
    w, g_jw = _plant_samples(plant, per_decade, w_delay_to)
    kp, ki = _boundary_from_response(g_jw, w, lam, tester)
    ok = np.isfinite(kp) & np.isfinite(ki)
    curves = [BoundaryCurve("complex-root", kp[ok], ki[ok], w[ok])]
    ki_zero = real_root_ki(plant, lam, tester)
    if ki_zero is not None:
        curves.append(BoundaryCurve("real-root", np.array([-np.inf, np.inf]), np.array([ki_zero, ki_zero])))
    n0, d0, delay = plant.split_delay()
    if abs(n0.degree - d0.degree) < 1e-12 and delay == 0:
        a_n = sum(t.coef for t in d0.terms if t.order == d0.degree)
        b_n = sum(t.coef for t in n0.terms if t.order == n0.degree)
        if tester.phase_deg == 0.0:
            kp_inf = -a_n / (tester.gain_abs * b_n)
            curves.append(BoundaryCurve("infinite-root", np.array([kp_inf, kp_inf]), np.array([-np.inf, np.inf])))
    return tuple(curves)


@dataclass(frozen=True)
class Cell:
    """A connected cell of the (Kp, Ki) window, labelled by one exact test at ``test_point``.

    ``rhp_poles`` is the closed-loop count there; ``inside`` is stability, and for a
    region with margin specs, stability and both specs met.
    """

    index: int
    inside: bool
    rhp_poles: int
    test_point: tuple[float, float]
    area_fraction: float


@dataclass(frozen=True)
class MarginSpec:
    """Closed-loop stability, a gain margin of ``gm_db_min`` both ways and a phase margin ``pm_deg_min``.

    GM: the loop stays stable for every gain multiplier in ``[1/A, A]``
    (``gm_increase_db >= A_db`` and ``gm_decrease_db <= -A_db``), testers ``A`` and ``1/A``.
    PM: no gain crossover has a phase margin in ``[0, phi)``, tester ``e^{-j phi}``.
    """

    gm_db_min: float = 0.0
    pm_deg_min: float = 0.0

    def testers(self) -> tuple[Tester, ...]:
        out = []
        if self.gm_db_min:
            out.append(Tester.gain_margin(self.gm_db_min))
            out.append(Tester.gain_margin(-self.gm_db_min))
        if self.pm_deg_min:
            out.append(Tester.phase_margin(self.pm_deg_min))
        return tuple(out)


@dataclass(frozen=True)
class StabilityRegion:
    """The (Kp, Ki) cells for one plant and lam, with exact membership.

    ``curves`` maps each tester (plain stability first, then the GM and PM testers of
    ``spec``) to its boundaries. ``labels`` is a raster over ``kp_range x ki_range``
    (rows: ki, columns: kp): each pixel the index of its cell, -1 on a boundary.
    """

    plant: FractionalTF
    lam: float
    spec: MarginSpec | None
    curves: tuple[tuple[Tester, tuple[BoundaryCurve, ...]], ...]
    kp_range: tuple[float, float]
    ki_range: tuple[float, float]
    labels: np.ndarray = field(repr=False)
    cells: tuple[Cell, ...]
    notes: tuple[str, ...] = ()

    def test(self, kp: float, ki: float) -> tuple[bool, int]:
        """Exact verdict at one point: (inside, closed-loop RHP poles)."""
        return _point_test(self.plant, self.lam, self.spec, kp, ki)

    def contains(self, kp: float, ki: float) -> bool:
        return self.test(kp, ki)[0]

    def inside_mask(self) -> np.ndarray:
        inside = np.array([c.inside for c in self.cells] + [False])
        return inside[self.labels]  # -1 (boundary) picks the trailing False

    def distance(self, kp: float, ki: float) -> float:
        """Signed Euclidean distance in the (Kp, Ki) plane to the nearest boundary (+ inside)."""
        d = min(boundary_distance(c, self.plant, self.lam, t, kp, ki) for t, c in self.curves)
        return d if self.contains(kp, ki) else -d


def _point_test(plant, lam, spec, kp, ki) -> tuple[bool, int]:
    """Exact verdict at one point, in the gain-phase margin tester's sense.

    Inside: L stable; ``A L`` and ``L / A`` stable (any gain in ``[1/A, A]`` keeps it
    stable); and no gain crossover has a phase margin in ``[0, phi)`` (a phase lag up to
    phi keeps it stable). These are the conditions the tester boundaries delimit. On a
    stable loop the GM condition is ``|gm_db| >= A_db``: python-control's ``gm_db``
    (closest to 0 dB) is negative when the nearest crossing is a gain decrease.
    """
    from autotune.analysis.margins import margins

    L = loop(FOPID(float(kp), float(ki), lam), plant)
    v = closed_loop_stability(L)
    if spec is None or not v.stable:
        return v.stable, v.rhp_poles
    if spec.gm_db_min:
        a = 10 ** (spec.gm_db_min / 20)
        for k in (a, 1 / a):
            if not closed_loop_stability(L.series(FractionalTF.gain(k))).stable:
                return False, v.rhp_poles
    if spec.pm_deg_min:
        pm = np.asarray(margins(L).pm_deg_all)
        if np.any((pm >= 0) & (pm < spec.pm_deg_min)):
            return False, v.rhp_poles
    return True, v.rhp_poles


def _to_frame(p: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The point where the ray ``p + t d`` (t > 0) leaves the box [lo, hi] (p inside it)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (hi - p) / d, np.where(d < 0, (lo - p) / d, np.inf))
    return p + float(np.min(t)) * d


def _axis_zero_frequencies(plant: FractionalTF) -> np.ndarray:
    """Frequencies w > 0 where an integer-order numerator of G vanishes on the imaginary axis."""
    coef = integer_coefs(plant.split_delay()[0])   # ascending; None unless integer orders
    if coef is None or coef.size < 2:
        return np.empty(0)
    z = np.roots(coef[::-1])
    on_axis = (np.abs(z.real) <= 1e-9 * np.abs(z)) & (np.abs(z.imag) > 0)
    return np.unique(np.abs(z.imag[on_axis]))


def _split_at_poles(plant, c: BoundaryCurve, kp_range, ki_range) -> tuple[np.ndarray, np.ndarray]:
    """A complex-root curve ``-1/(A G(jw))`` passes through infinity where G vanishes on the axis (a plant zero
    s = +-j w_z): the chord between the samples on either side of w_z crosses the window along a false line and
    leaves a gap where the true curve runs out to infinity (two cells merged into one label). There the polyline
    is cut, and each side runs on along its last direction to the frame 10 window widths away."""
    kp, ki, w = c.kp, c.ki, c.w_rad_s
    wz = _axis_zero_frequencies(plant)
    if kp.size < 4 or w is None or len(w) != kp.size or wz.size == 0:
        return kp, ki
    (k0, k1), (i0, i1) = kp_range, ki_range
    center = np.array([0.5 * (k0 + k1), 0.5 * (i0 + i1)])
    half = 10.5 * np.array([k1 - k0, i1 - i0])
    lo, hi = center - half, center + half
    cuts = sorted({int(j) for j in np.searchsorted(w, wz) if 2 <= j <= len(w) - 2})  # w[j-1] < w_z <= w[j]
    xs, ys, start = [], [], 0
    for j in cuts:
        xs.append(kp[start:j]); ys.append(ki[start:j])
        ends = []
        for p0, p1 in ((np.array([kp[j - 1], ki[j - 1]]), np.array([kp[j - 2], ki[j - 2]])),
                       (np.array([kp[j], ki[j]]), np.array([kp[j + 1], ki[j + 1]]))):
            d = p0 - p1
            inside = bool(np.all(p0 > lo) and np.all(p0 < hi) and np.any(d != 0))
            ends.append(_to_frame(p0, d, lo, hi) if inside else p0)
        xs.append(np.array([ends[0][0], np.nan, ends[1][0]])); ys.append(np.array([ends[0][1], np.nan, ends[1][1]]))
        start = j
    xs.append(kp[start:]); ys.append(ki[start:])
    return np.concatenate(xs), np.concatenate(ys)


def _with_origin_end(plant: FractionalTF, lam: float, tester: Tester, c: BoundaryCurve, kp, ki):
    """The drawn complex-root curve with its w -> 0 end point first, when G(0) is finite and nonzero: there the
    curve tends to ``(Re m + Im m cot(lam pi/2), 0)``, m = -1/(T G(0)), slowly for a small lam (0.25/(s^2 + 0.5
    s^0.25 + 0.5), lam = 0.125: a gap left there at 1e-4 rad/s let a stable cell absorb an unstable one)."""
    try:
        a, g0 = origin_asymptote(plant)
    except (AnalysisError, ModelError):
        return kp, ki
    if a != 0.0 or not 0.0 < lam < 2.0 or c.w_rad_s[0] <= 0.0:
        return kp, ki
    kp0, ki0 = _boundary_from_response(np.array([complex(g0)]), np.array([0.0]), lam, tester)
    if not (np.isfinite(kp0[0]) and np.isfinite(ki0[0])):
        return kp, ki
    return np.concatenate([kp0, kp]), np.concatenate([ki0, ki])


def _resolution(resolution) -> int:
    """The raster side, checked against MIN/MAX_RESOLUTION before anything is allocated."""
    n = resolution
    big = None
    if not isinstance(n, bool) and isinstance(n, (int, float, np.integer, np.floating)) and math.isfinite(n) and n > MAX_RESOLUTION:
        gb = float(n) ** 2 * RASTER_BYTES_PER_PIXEL / 1e9
        size = f"{gb:.3g} GB" if gb >= 1 else f"{gb * 1e3:.3g} MB"
        big = (f"resolution {n:g}: a {n:g} x {n:g} raster ({float(n) ** 2:.4g} pixels) needs about {size} at "
               f"{RASTER_BYTES_PER_PIXEL} bytes per pixel; the limit is {MAX_RESOLUTION} x {MAX_RESOLUTION} "
               f"({MAX_RESOLUTION ** 2:.4g} pixels)")
    return _int_arg("resolution", n, MIN_RESOLUTION, MAX_RESOLUTION, big or "")


@blas_single_threaded  # the cell method's (deg+1)^2 products: 2 spinning BLAS threads cost 40x on a busy machine
def stability_region(
    plant: FractionalTF,
    lam: float,
    kp_range: tuple[float, float],
    ki_range: tuple[float, float],
    spec: MarginSpec | None = None,
    resolution: int = 300,
) -> StabilityRegion:
    """Boundaries, cells and labels of the (Kp, Ki) window for ``Kp + Ki/s^lam``.

    With ``spec`` the GM and PM tester boundaries are added and a cell is inside when its
    test point is stable and meets both margins (exact margins, all crossings).
    ``resolution`` (pixels per side) must be an integer in [MIN_RESOLUTION, MAX_RESOLUTION];
    the curve drawing and the number of cells (one exact test each) are capped as well.
    """
    lam = _validate_lam(lam)
    try:
        k0, k1 = (float(x) for x in kp_range)
        i0, i1 = (float(x) for x in ki_range)
    except (TypeError, ValueError):
        raise ModelError(f"window must be two (low, high) pairs, got kp {kp_range!r}, ki {ki_range!r}") from None
    if not (k1 > k0 and i1 > i0) or not all(map(math.isfinite, (k0, k1, i0, i1))):
        raise ModelError(f"window must be finite and increasing, got kp {kp_range}, ki {ki_range}")
    n = _resolution(resolution)
    testers = (Tester(),) + (spec.testers() if spec else ())
    curves = tuple((t, boundary_curves(plant, lam, t, w_delay_to=window_reach(plant, lam, t, (k0, k1), (i0, i1))))
                   for t in testers)
    polylines = []
    steps = 0
    for tester_, cs in curves:
        for c in cs:
            pieces = _split_at_poles(plant, c, (k0, k1), (i0, i1)) if c.kind == "complex-root" else (None, None)
            kp, ki = framed_polyline(c.kp if pieces[0] is None else pieces[0], c.ki if pieces[1] is None else pieces[1],
                                     (k0, k1), (i0, i1))
            if c.kind == "complex-root" and c.w_rad_s.size:
                kp, ki = _with_origin_end(plant, lam, tester_, c, kp, ki)
            u, v = (kp - k0) / (k1 - k0) * (n - 1), (ki - i0) / (i1 - i0) * (n - 1)
            polylines.append((u, v))
            steps += raster_steps(u, v, n)
    if steps > MAX_RASTER_STEPS:  # before drawing
        raise AnalysisError(f"drawing the boundary curves at resolution {n} visits {steps} pixels; the limit is "
                            f"{MAX_RASTER_STEPS} (lower resolution)")
    barrier = np.zeros((n, n), dtype=bool)
    for u, v in polylines:
        rasterize(barrier, u, v)
    labels, count = label_cells(~barrier)
    if count > MAX_CELLS:  # each cell costs an exact stability test
        raise AnalysisError(f"the boundaries cut the window into {count} cells at resolution {n}; the limit is "
                            f"{MAX_CELLS} (each is labelled by an exact test): narrow the window or lower resolution")
    depth = distance_to_barrier(np.pad(~barrier, 1))[1:-1, 1:-1]
    kp_axis, ki_axis = np.linspace(k0, k1, n), np.linspace(i0, i1, n)
    deepest = deepest_pixels(depth, labels, count)
    area = np.bincount(labels.ravel(), minlength=count + 1)[1:] / labels.size
    labels = labels - 1  # barrier pixels become -1, cells 0..count-1
    cells = []
    for idx, (r, c) in enumerate(deepest):
        kp, ki = float(kp_axis[c]), float(ki_axis[r])
        inside, rhp = _point_test(plant, lam, spec, kp, ki)
        cells.append(Cell(idx, inside, rhp, (kp, ki), float(area[idx])))
    labels.setflags(write=False)
    notes = ()
    if lam > 0 and not plant.num.is_zero and plant.num.lowest_order > 0:  # cells are internal stability
        a = min(plant.num.lowest_order, lam)
        notes = (f"G has a zero s^{plant.num.lowest_order:g} at s = 0: for every Ki != 0, C = Kp + Ki/s^{lam:g} and G "
                 f"cancel s^{a:g} there, a mode that stays in the loop (the control signal grows), so no cell off "
                 "Ki = 0 is internally stable; the curves and rhp_poles are those of the reduced 1 + L",)
    return StabilityRegion(plant, lam, spec, curves, (k0, k1), (i0, i1), labels, tuple(cells), notes)
