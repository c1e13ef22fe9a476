"""What a design achieves against a problem: every metric the problem names, its constraints
and objective, as one frozen record.

Two fidelities: ``"search"`` (inside optimizers: fast ISE quadrature, stepping at h = 1 ms)
and ``"certify"`` (the independent check: adaptive Parseval, the reference time response).
Constraint values follow one convention: ``g <= 0`` is met. GM constraints mean the gain
margin both ways (``min(gm_increase_db, -gm_decrease_db)``), as the SBL testers do.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np


from autotune.analysis.derivative_action import u_unbounded_at_start
from autotune.analysis.margins import Margins, margins
from autotune.analysis.search_ise import search_ise
from autotune.analysis.metrics import ise_parseval, metric_step_s, peak_abs, response_metrics, response_peak
from autotune.analysis.nyquist_count import nyquist_verdict
from autotune.analysis.sbl import Tester, boundary_curves
from autotune.analysis.sbl_distance import boundary_distance
from autotune.analysis.search_peak import search_peak_u
from autotune.analysis.simulate import simulate
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.threads import blas_single_threaded
from autotune.analysis.timeresp import check_reference
from autotune.errors import AnalysisError, AutotuneError, ModelError
from autotune.models.controllers import FOPID, loop
from autotune.problem import LOOP_METRICS, Problem

_SEARCH_DT_S = 5e-3
_CERTIFY_DT_S = 2e-3
#: the signal each time-domain metric needs (the certificate computes only those, by the reference method)
_SIGNAL_OF = {"iae": "e", "ise": "e", "itae": "e", "itse": "e", "u_peak": "u", "u_tv": "u"}


@dataclass(frozen=True)
class Evaluation:
    """One design against one problem; ``values`` by metric name, ``g`` per constraint."""

    controller: FOPID
    stable: bool
    rhp_poles: int
    margins: Margins | None
    values: dict
    objective: float
    g: tuple[float, ...]
    fidelity: str
    notes: tuple[str, ...] = field(default=())
    #: why the design is not feasible (empty when it is): instability, a non-finite objective, a NaN
    #: metric, a violated constraint
    reasons: tuple[str, ...] = field(default=())

    @property
    def max_violation(self) -> float:
        """The largest constraint violation (``inf`` for a NaN constraint value)."""
        return max((math.inf if v != v else max(v, 0.0) for v in self.g), default=0.0)

    @property
    def feasible(self) -> bool:
        """Stable, every constraint met, the objective a finite number (never NaN or +-inf)."""
        return self.stable and math.isfinite(self.objective) and self.max_violation <= 1e-9


def _gm_both_ways(m: Margins) -> float:
    return min(m.gm_increase_db, -m.gm_decrease_db)


def _signals_needed(names, which: str) -> tuple[str, ...]:
    """The signals (y, e, u) the time-domain metrics among ``names`` need for the ``which`` step."""
    shape = ("overshoot_pct", "rise_time_s", "settling_time_s")
    out = set()
    for n in names:
        if n in shape and which == "setpoint":
            out.add("y")
        elif n.endswith("_" + which) and not n.startswith("ise_"):  # ISE comes from Parseval
            out.add(_SIGNAL_OF[n.rsplit("_", 1)[0]])
    return tuple(sorted(out))


def metric_value(name: str, problem: Problem, c: FOPID, m: Margins, cache: dict, fidelity: str,
                 names: tuple[str, ...] = ()) -> float:
    """The value of one named metric (see ``autotune.problem.METRICS``); ``names``: all the metrics
    being evaluated, so a certificate simulates only the signals they need."""
    g = problem.plant
    if name == "gm_db":
        return _gm_both_ways(m)
    if name == "pm_deg":
        return m.pm_deg
    if name == "ms":
        return m.ms
    if name == "delay_margin_s":
        return m.delay_margin_s
    if name == "hf_gain":
        return c.high_frequency_gain()
    if name in ("ise_setpoint", "ise_load"):
        which = name.split("_")[1]
        return search_ise(g, c, which) if fidelity == "search" else ise_parseval(g, c, which)
    which = "load" if name.endswith("_load") else "setpoint"
    if name in ("u_peak_" + which, "u_tv_" + which) and u_unbounded_at_start(g, c, which):
        return math.inf   # the step reaches an improper derivative: u has an impulse or a t^-a singularity at 0+
    if fidelity == "search" and name == "u_peak_" + which:  # over a window proved to hold the peak
        return search_peak_u(g, c, which, problem.horizon_s, _SEARCH_DT_S)
    if fidelity != "search" and name == "u_peak_" + which:  # the certified sup of |u|, without a dense grid
        from autotune.analysis.refpeak import certified_peak

        peak = certified_peak(g, c, which, problem.horizon_s)
        if peak is not None:
            return peak
    if which not in cache:
        if fidelity == "search":
            resp = simulate(g, c, which, problem.horizon_s, metric_step_s(g, c, problem.horizon_s, _SEARCH_DT_S),
                            "stepping", stable=True)  # the step refined where the loop's fastest mode needs it
            cache[which] = response_metrics(resp)
        else:  # the reference method (inverse Laplace), only for the signals the metrics need
            from autotune.analysis.timeresp import reference_response

            wanted = _signals_needed(names or (name,), which)
            try:
                resp = reference_response(g, c, which, problem.horizon_s,
                                          certify_step_s(g, c, problem.horizon_s),
                                          signals=wanted or ("y", "e", "u"))
                check_reference(resp)
                cache[which] = peak_resampled(g, c, problem.horizon_s, resp, response_metrics(resp))
            except AnalysisError:  # a Kd term the reference mode cannot take, or a failed self-check: fine stepping
                resp = simulate(g, c, which, problem.horizon_s,
                                metric_step_s(g, c, problem.horizon_s, _CERTIFY_DT_S / 10), "stepping", stable=True)
                cache[which] = response_metrics(resp)
    rm = cache[which]
    if name in ("overshoot_pct", "rise_time_s", "settling_time_s"):
        return getattr(rm, name)
    return getattr(rm, name.rsplit("_", 1)[0])


def certify_step_s(g, c: FOPID, horizon_s: float) -> float:
    """The certificate's reference grid step: :func:`metric_step_s`'s, shortened so that the dead time is a whole
    number of steps. u and e have kinks at its multiples, where the peak of |u| can sit (u = Kp + Ki t until y
    moves at t = tau): between samples it was missed by ~Ki dt/4, 2.0004 certified as <= 2 on 2.05 e^-0.3125s /
    (s + 3.17) under a FO-PI (found by the tune property in CI)."""
    dt = metric_step_s(g, c, horizon_s, _CERTIFY_DT_S)
    try:
        tau = g.delay_s
    except AutotuneError:  # several dead times: no one grid holds every kink
        return dt
    return tau / math.ceil(tau / dt - 1e-9) if tau > dt else dt


#: the certificate re-samples the reference this much finer around its sampled overshoot and |u| peaks
PEAK_RESAMPLING = 16
_PEAK_SAMPLES_MAX = 8_000


def peak_resampled(g, c: FOPID, horizon_s: float, resp, rm):
    """The certificate's overshoot and peak |u| from the reference re-sampled PEAK_RESAMPLING times finer (at most
    _PEAK_SAMPLES_MAX samples) where the peak can be: between samples the peak of a fast loop is higher (3.0114 %
    against 3 % sampled at 2 ms on 10/(s + 4) e^-0.01s under a FO-PI, the long profile's case; the sampled
    maximum's error falls as dt^2, 256x here; the parabola through the finest peak's neighbours takes it further,
    but never across a kink of the dead time: on the grid (:func:`certify_step_s`), a peak there is the sample,
    exact).

    Where the peak can be (a delay-free loop, whose reference is pointwise: :func:`_peak_windows`): around every
    sample that, raised by the largest second difference beside it (8x what a smooth signal can gain between
    samples, dt^2 |x''| / 8), reaches the sampled peak; a loop with dead time (its reference is built on a grid from
    t = 0), or windows past _PEAK_SAMPLES_MAX samples: the whole of [0, just past the sampled peak] (the peak at
    the latest sample: still rising at the horizon, nothing to refine)."""
    from autotune.analysis.timeresp import reference_at, reference_response

    t = resp.t_s
    if t.size < 3:
        return rm
    dt = float(t[1] - t[0])
    peaks = {}  # signal -> (its sampled peak, the end of the finer window, the candidate windows)
    for name, x, wanted in (("y", resp.y, resp.input == "setpoint" and rm.overshoot_pct > 0),
                            ("u", resp.u, bool(np.isfinite(resp.u).all()))):
        if not wanted:
            continue
        ax = np.clip(x, 0.0, None) if name == "y" else np.abs(x)
        i = int(np.nanargmax(ax))
        if i == t.size - 1:  # still rising at the horizon: no peak between samples to find
            continue
        peaks[name] = (float(ax[i]), min(float(t[min(i + 2, t.size - 1)]), horizon_s),
                       _peak_windows(ax, _PEAK_SAMPLES_MAX // PEAK_RESAMPLING))
    if not peaks:
        return rm
    m = PEAK_RESAMPLING
    windowed = all(ws is not None for _, _, ws in peaks.values()) and not loop(c, g).num.has_delay
    if windowed:   # the count checked before any sample is made (a flat signal is a candidate everywhere)
        spans = _merged(sorted((a * m, b * m) for _, _, ws in peaks.values() for a, b in ws))   # fine-sample ranges
        windowed = sum(b - a + 1 for a, b in spans) <= _PEAK_SAMPLES_MAX
    if windowed:
        idx = np.concatenate([np.arange(a, b + 1) for a, b in spans])
        fine = reference_at(g, c, resp.input, idx * (dt / m), signals=tuple(peaks))
    else:   # one finer inversion from t = 0 for both signals
        t_end = max(e for _, e, _ in peaks.values())
        fine = reference_response(g, c, resp.input, t_end, max(dt / m, t_end / _PEAK_SAMPLES_MAX), signals=tuple(peaks))
    check_reference(fine)
    out = {}
    for name, (sampled, _, ws) in peaks.items():
        fx = getattr(fine, name)
        fx = np.clip(fx, 0.0, None) if name == "y" else fx
        if windowed:   # each window on its own (a parabola never spans two), x[0] at sample a m of the fine grid
            peak = max(peak_abs(fx[(idx >= a * m) & (idx <= b * m)], dt / m, fine.kink_period_s, first=a * m)
                       for a, b in ws)
        else:
            peak = response_peak(fine, fx)  # refined, kinks not crossed
        out[name] = max(peak, sampled) if name == "y" else peak
    if "y" in out:
        rm = dataclasses.replace(rm, overshoot_pct=max(0.0, 100.0 * (out["y"] - 1.0)))
    if "u" in out:
        rm = dataclasses.replace(rm, u_peak=out["u"])
    return rm


def _peak_windows(ax: np.ndarray, max_samples: int | None = None) -> list[tuple[int, int]] | None:
    """Sample ranges ``(a, b)`` (merged, ascending) around every sample j with ``ax[j] + bump_j >= max(ax)``,
    ``bump_j`` the largest |second difference| at j - 1, j, j + 1: one sample either side of it. A smooth signal
    exceeds its samples between them by at most ``dt^2 max|x''| / 8 ~ |second difference| / 8``; the grid resolves
    the loop's fastest mode (:func:`certify_step_s`), so the second differences measure x''. None when the ranges
    hold more than ``max_samples`` samples (counted before they are listed)."""
    n = ax.size
    d2 = np.pad(np.abs(ax[:-2] - 2.0 * ax[1:-1] + ax[2:]), 2)   # at samples -1 .. n (0 where not defined)
    bump = np.maximum(np.maximum(d2[:-2], d2[1:-1]), d2[2:])
    cand = np.nonzero(ax + bump >= np.nanmax(ax))[0]
    if cand.size == 0:
        return []
    first = np.concatenate([[True], np.diff(cand) > 2])   # j - 1 beyond the previous range's end j' + 1: a new one
    last = np.append(first[1:], True)
    a, b = np.maximum(cand[first] - 1, 0), np.minimum(cand[last] + 1, n - 1)
    if max_samples is not None and int(np.sum(b - a + 1)) > max_samples:
        return None
    return list(zip(a.tolist(), b.tolist()))


def _merged(ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Ascending inclusive integer ranges with the overlapping ones merged."""
    out: list[tuple[int, int]] = []
    for a, b in ranges:
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


@blas_single_threaded
def evaluate(problem: Problem, c: FOPID, fidelity: str = "certify") -> Evaluation:
    """Stability, margins, the objective and every constraint of ``c`` on the problem's plant
    (one BLAS thread inside: see :mod:`autotune.analysis.threads`)."""
    L = loop(c, problem.plant)
    v = nyquist_verdict(L) if fidelity == "search" else None   # (the roots it isolates are the margins')
    if v is None:
        v = closed_loop_stability(L)
    values: dict = {}
    notes: list[str] = []
    if not v.stable:
        g = tuple(math.inf for _ in problem.constraints)
        why = f"closed loop {v.summary}"  # says what was found (a hidden mode at s = 0, axis poles, ...)
        return Evaluation(c, False, v.rhp_poles, None, values, math.inf, g, fidelity, ("closed loop unstable",), (why,))
    parts = problem.objective_parts()
    names = [m for m, _ in parts] + [k.metric for k in problem.constraints]
    m = margins(L, sensitivity=fidelity == "certify" or "ms" in names, stable=True)
    cache: dict = {}
    for name in dict.fromkeys(names):
        try:
            values[name] = float(metric_value(name, problem, c, m, cache, fidelity, tuple(names)))
        except (AnalysisError, AutotuneError) as exc:
            values[name] = math.nan
            notes.append(f"{name}: {exc}")
    obj = _weighted_sum(parts, values)
    g = tuple(k.violation(values[k.metric]) for k in problem.constraints)
    return Evaluation(c, True, 0, m, values, obj, g, fidelity, tuple(notes), _reasons(problem, values, obj, g))


def _weighted_sum(parts, values) -> float:
    """sum w_i value_i; NaN if any term is NaN or the terms are inf - inf (never an arbitrary stand-in)."""
    if not parts:
        return 0.0
    terms = [w * values.get(m, math.nan) for m, w in parts if w != 0]  # 0 * inf counts as 0
    if any(t != t for t in terms) or (math.inf in terms and -math.inf in terms):
        return math.nan
    return float(sum(terms))


def _reasons(problem: Problem, values: dict, obj: float, g) -> tuple[str, ...]:
    """Why a stable design is not feasible, in the problem's terms."""
    out = []
    if not math.isfinite(obj):
        what = ", ".join(f"{m} = {values.get(m, math.nan):g}" for m, _ in problem.objective_parts())
        out.append(f"objective is {obj:g} ({what}): a design needs a finite objective")
    for name, v in values.items():
        if v != v:
            out.append(f"{name} is NaN (not computable for this design)")
    for k, gi in zip(problem.constraints, g):
        if not gi <= 1e-9:
            out.append(f"{k} violated (value {values.get(k.metric, math.nan):g})")
    return tuple(out)


def stability_distance(problem: Problem, c: FOPID, stable: bool, curves_by_lam: dict | None = None) -> float:
    """Signed distance of (Kp, Ki) to the stability boundary of lam (+ inside the stable region).
    ``curves_by_lam``: a cache of the sampled curves by lam (a PI's one lam: computed once per tune).

    With derivative action the (Kp, Ki) plane is the PI part's on the plant ``G / (1 + Kd D G)``, ``D = s^mu /
    (tf s + 1)`` (the same characteristic equation); with dead time that plant has delays in its denominator,
    which the locus does not draw, and the plant's own locus stands in (a guide for the solver only: the
    verdict ``stable`` is the exact test's)."""
    if curves_by_lam is None:
        curves_by_lam = {}
    plant = problem.plant
    key: tuple = (c.lam,)
    if c.kd:
        try:
            plant = problem.plant.feedback(c.derivative())
        except ModelError:
            plant = problem.plant
        key = (c.lam, c.kd, c.mu, c.tf_s)
    curves = curves_by_lam.get(key)
    if curves is None:
        try:
            curves = boundary_curves(plant, c.lam, per_decade=40)
        except ModelError:   # a derivative's plant with delays in its denominator: the plant's own locus
            plant = problem.plant
            curves = boundary_curves(plant, c.lam, per_decade=40)
        if len(curves_by_lam) >= 8:
            curves_by_lam.clear()
        curves_by_lam[key] = (curves, plant)
    else:
        curves, plant = curves
    d = boundary_distance(curves, plant, c.lam, Tester(), c.kp, c.ki)
    return d if stable else -d


def stability_distance_gradient(problem: Problem, c: FOPID, curves_by_lam: dict) -> np.ndarray | None:
    """``d/d(Kp, Ki, lam)`` of :func:`stability_distance` at a stable design without derivative action, on the curves
    it cached in ``curves_by_lam`` (:func:`autotune.analysis.sbl_distance.boundary_distance_gradient`); None with
    derivative action, curves not cached, or on the boundary itself."""
    from autotune.analysis.sbl_distance import boundary_distance_gradient

    if c.kd or (c.lam,) not in curves_by_lam:
        return None
    curves, plant = curves_by_lam[(c.lam,)]
    return boundary_distance_gradient(curves, plant, c.lam, Tester(), c.kp, c.ki)


__all__ = ["Evaluation", "evaluate", "metric_value", "LOOP_METRICS", "peak_resampled", "stability_distance",
           "stability_distance_gradient"]
