"""Figures: stability regions (the seed's Fig. 4), Bode, Nyquist, the w-plane pole plot.

The only module that imports matplotlib (with the Agg backend: files, no screen).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from autotune.analysis.frequency import analysis_band, log_grid
from autotune.analysis.margins import Margins
from autotune.analysis.sbl import StabilityRegion
from autotune.analysis.stability import MatignonResult
from autotune.analysis.timeresp import TimeResponse
from autotune.models.fractional_tf import FractionalTF


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    _plt().close(fig)
    return path


def _shade_region(ax, reg: StabilityRegion) -> None:
    """Light: cells whose test point is stable; dark: cells inside the margin spec (if any)."""
    (k0, k1), (i0, i1) = reg.kp_range, reg.ki_range
    kp_axis = np.linspace(k0, k1, reg.labels.shape[1])
    ki_axis = np.linspace(i0, i1, reg.labels.shape[0])
    stable = np.array([c.rhp_poles == 0 for c in reg.cells] + [False])[reg.labels]
    ax.contourf(kp_axis, ki_axis, stable.astype(float), levels=[0.5, 1.5], colors=["tab:blue"], alpha=0.15)
    if reg.spec is not None:
        ax.contourf(kp_axis, ki_axis, reg.inside_mask().astype(float), levels=[0.5, 1.5],
                    colors=["tab:green"], alpha=0.35)


def _region_with_boundaries(ax, reg: StabilityRegion) -> None:
    """The shaded cells of a region, its stability boundaries (complex-root curves) and the Ki = 0 line."""
    _shade_region(ax, reg)
    for _, curves in reg.curves:
        for c in curves:
            if c.kind == "complex-root":
                ax.plot(c.kp, c.ki, "k-", lw=0.9)
    ax.axhline(0.0, color="k", lw=1.0)


def plot_regions(regions: Sequence[StabilityRegion], path, points=(), title: str | None = None) -> Path:
    """Stability regions in the (Kp, Ki) plane, one panel per lam (the seed's Fig. 4).

    Light shading: stable cells; dark shading: stable and meeting the margin specs (when the
    regions carry a spec). Solid: stability boundary; dashed: GM tester; dotted: PM tester.
    ``points``: ``(kp, ki, label)`` markers on every panel, or ``(kp, ki, label, lam)`` on
    the panel of that lam only, e.g. the seed's designs. Each cell's shade comes
    from one exact test at its interior point.
    """
    plt = _plt()
    n = len(regions)
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.6 * nrows), squeeze=False)
    for ax, reg in zip(axes.flat, regions):
        (k0, k1), (i0, i1) = reg.kp_range, reg.ki_range
        _shade_region(ax, reg)
        seen = set()
        for tester, curves in reg.curves:
            if tester.phase_deg:
                style, name = ":", f"PM tester ({tester.phase_deg:g} deg)"
            elif tester.gain_abs != 1.0:
                style, name = "--", "GM testers (A, 1/A)"
            else:
                style, name = "-", "stability"
            for c in curves:
                if c.kind == "complex-root":
                    ax.plot(c.kp, c.ki, style, color="k", lw=1.2 if style == "-" else 0.9,
                            label=None if name in seen else name)
                    seen.add(name)
        ax.axhline(0.0, color="k", lw=1.2)
        for kp, ki, label, *lam in points:
            if lam and lam[0] is not None and abs(lam[0] - reg.lam) > 1e-12:
                continue
            ax.plot([kp], [ki], "r*", ms=9)
            ax.annotate(label, (kp, ki), textcoords="offset points", xytext=(5, 4), fontsize=7, color="r")
        ax.set_xlim(k0, k1)
        ax.set_ylim(i0, i1)
        ax.set_title(f"lam = {reg.lam:g}", fontsize=10)
        ax.set_xlabel("Kp")
        ax.set_ylabel("Ki")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    if regions:
        axes.flat[0].legend(fontsize=7, loc="upper left")
    spec = regions[0].spec if regions else None
    sub = "light: stable"
    if spec:
        sub += (f"; dark: stable for any gain in [-{spec.gm_db_min:g}, +{spec.gm_db_min:g}] dB "
                f"and PM >= {spec.pm_deg_min:g} deg")
    fig.suptitle((title + "\n" if title else "") + sub, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _loop_grid(loop: FractionalTF, m: Margins | None) -> np.ndarray:
    n0, d0, _ = loop.split_delay()
    extra = [] if m is None else [w for w in (m.wgc_rad_s, m.wpc_rad_s) if w]
    lo, hi = analysis_band(n0, d0, extra=extra)
    return log_grid(max(lo, 1e-4), min(hi, 1e6), 200)


def plot_bode(loop: FractionalTF, path, margins: Margins | None = None, title: str = "") -> Path:
    """Bode plot of L(jw) (exact), with the gain and phase crossovers marked."""
    plt = _plt()
    w = _loop_grid(loop, margins)
    lv = loop.freqresp(w)
    mag_db = 20 * np.log10(np.abs(lv))
    phase = np.degrees(np.unwrap(np.angle(lv)))
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    a1.semilogx(w, mag_db)
    a1.axhline(0, color="k", lw=0.7)
    a1.set_ylabel("|L| (dB)")
    a2.semilogx(w, phase)
    for k in range(-5, 2):
        if phase.min() - 10 < -180 + 360 * k < phase.max() + 10:
            a2.axhline(-180 + 360 * k, color="k", lw=0.7)
    a2.set_ylabel("arg L (deg)")
    a2.set_xlabel("w (rad/s)")
    if margins is not None:
        for wc in margins.gain_crossovers_rad_s:
            a1.axvline(wc, color="g", ls="--", lw=0.8)
            a2.axvline(wc, color="g", ls="--", lw=0.8)
        for wp in margins.phase_crossovers_rad_s:
            if w[0] <= wp <= w[-1]:
                a1.axvline(wp, color="r", ls="--", lw=0.8)
        a1.set_title(f"{title}  GM = {margins.gm_db:.4g} dB, PM = {margins.pm_deg:.4g} deg, Ms = {margins.ms:.4g}", fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3, which="both")
    return _save(fig, path)


def plot_nyquist(loop: FractionalTF, path, margins: Margins | None = None, title: str = "") -> Path:
    """Nyquist curve of L(jw) for w > 0 and its mirror, with the -1 point and the unit circle."""
    plt = _plt()
    w = _loop_grid(loop, margins)
    lv = loop.freqresp(w)
    keep = np.abs(lv) < 1e3
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(lv.real[keep], lv.imag[keep], "b", lw=1.2, label="w > 0")
    ax.plot(lv.real[keep], -lv.imag[keep], "b--", lw=0.8, label="w < 0")
    ax.plot([-1], [0], "r+", ms=12, mew=2)
    t = np.linspace(0, 2 * math.pi, 200)
    ax.plot(np.cos(t), np.sin(t), "k:", lw=0.7)
    if margins is not None and math.isfinite(margins.ms):
        r = 1 / margins.ms
        ax.plot(-1 + r * np.cos(t), r * np.sin(t), "r:", lw=0.7, label=f"1/Ms = {r:.3g}")
    ax.set_aspect("equal")
    lim = 2.5
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_wplane(result: MatignonResult, path, title: str = "") -> Path:
    """Roots of Matignon's polynomial in the w = s^(1/m) plane, with the stability sector."""
    plt = _plt()
    roots = np.asarray(result.roots_w)
    fig, ax = plt.subplots(figsize=(6, 6))
    rmax = float(np.max(np.abs(roots))) * 1.15 if roots.size else 1.0
    for ang, style, label in ((result.threshold_rad, "r-", f"|arg w| = pi/(2m) = {result.threshold_rad:.4g}"),
                              (2 * result.threshold_rad, "k--", "|arg w| = pi/m (principal sheet)")):
        for sgn in (1, -1):
            ax.plot([0, rmax * math.cos(ang)], [0, sgn * rmax * math.sin(ang)], style, lw=1,
                    label=label if sgn == 1 else None)
    principal = np.abs(np.angle(roots)) < 2 * result.threshold_rad
    ax.plot(roots.real[~principal], roots.imag[~principal], "o", mfc="none", color="gray", label="other sheets")
    ax.plot(roots.real[principal], roots.imag[principal], "bx", ms=8, label="principal sheet")
    ax.set_aspect("equal")
    ax.set_xlabel("Re w")
    ax.set_ylabel("Im w")
    verdict = "stable" if result.stable else "unstable"
    ax.set_title(f"{title}\nm = {result.m}, min |arg w| = {result.min_abs_arg_rad:.5g} rad: {verdict}", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_response(resp: TimeResponse, path, title: str = "") -> Path:
    """y and r (top) and the controller output u (bottom) of a time response."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    a1.plot(resp.t_s, resp.r, "k--", lw=0.8, label="r")
    a1.plot(resp.t_s, resp.y, "b", lw=1.3, label="y")
    a1.set_ylabel("y")
    a1.legend(fontsize=8)
    a2.plot(resp.t_s, resp.u, "r", lw=1.2)
    _mark_kick(a2, resp)
    a2.set_ylabel("u (controller output)")
    a2.set_xlabel("t (s)")
    a1.set_title(f"{title}\n{resp.method}" + (f"; {resp.approximation}" if resp.approximation else ""), fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return _save(fig, path)


def _mark_kick(ax, resp: TimeResponse, color: str = "r") -> None:
    """An arrow at t = 0 where u is unbounded (an ideal derivative meets the step; u[0] = +-inf)."""
    if len(resp.u) > 1 and np.isinf(resp.u[0]):
        up = resp.u[0] > 0
        ax.annotate("u unbounded at t = 0+" if up else "u unbounded (-) at t = 0+", xy=(0.0, 1.0 if up else 0.0),
                    xycoords=("data", "axes fraction"), xytext=(0.3, 0.85 if up else 0.15), textcoords="axes fraction",
                    color=color, fontsize=8, arrowprops={"arrowstyle": "->", "color": color})


def plot_relay(result, path, title: str = "") -> Path:
    """The relay experiment: y with the switching levels (top), the relay output (bottom)."""
    plt = _plt()
    s = result.settings
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    a1.plot(result.t_s, result.y, "b", lw=1.2, label="y")
    for level, name in ((s.switch_on, "switch on (below)"), (s.switch_off, "switch off (above)")):
        a1.axhline(level, color="gray", ls="--", lw=0.8)
        a1.annotate(name, (result.t_s[-1], level), fontsize=7, ha="right", va="bottom", color="gray")
    a1.set_ylabel("y")
    a2.step(result.t_s, result.u, "r", lw=1.1, where="post")
    a2.set_ylabel("relay output u")
    a2.set_xlabel("t (s)")
    if result.converged:
        head = (f"limit cycle: a = {result.a:.6g}, Pu = {result.pu_s:.6g} s, "
                f"Ku = 4h/(pi a) = {result.ku:.4g}")
    else:
        head = "no limit cycle: " + result.reason[:90]
    a1.set_title(f"{title}\n{head}", fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return _save(fig, path)


def plot_tuning(region: StabilityRegion, resp: TimeResponse, kp: float, ki: float, path, title: str = "",
                u_limit: float | None = None) -> Path:
    """A tuned design at a glance: the (Kp, Ki) region of its lam with the optimum marked (left),
    its unit setpoint step, y and u (right)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    (k0, k1), (i0, i1) = region.kp_range, region.ki_range
    _region_with_boundaries(a1, region)
    a1.plot([kp], [ki], "r*", ms=12, label=f"optimum ({kp:.4g}, {ki:.4g})")
    a1.set_xlim(k0, k1)
    a1.set_ylim(i0, i1)
    a1.set_xlabel("Kp")
    a1.set_ylabel("Ki")
    a1.set_title(f"lam = {region.lam:.4g}: light stable, dark margins met", fontsize=9)
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.plot(resp.t_s, resp.y, "b", lw=1.2, label="y")
    a2.plot(resp.t_s, resp.u, "r", lw=1.0, label="u")
    if u_limit is not None:
        a2.axhline(u_limit, color="r", ls=":", lw=0.8, label="peak |u| limit")
    a2.axhline(1.0, color="k", ls="--", lw=0.7)
    a2.set_xlabel("t (s)")
    a2.set_title("unit setpoint step", fontsize=9)
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


# ----- batch studies (autotune.batch.report) ----------------------------------------
def _finite_or_edge(v: np.ndarray, edge: float) -> tuple[np.ndarray, np.ndarray]:
    """``v`` with +-inf put at ``edge`` (drawn as open markers), and the mask of those."""
    v = np.asarray(v, dtype=float)
    inf = np.isinf(v)
    return np.where(inf, edge, v), inf


def plot_distributions(groups: dict, path, ylabel: str, title: str = "", log: bool = False,
                       marked: dict | None = None, marked_label: str = "marked") -> Path:
    """One box (quartiles, whiskers at 1.5 IQR) with every value as a dot, per group (``name -> values``).
    NaN values are left out and +inf ones drawn as open triangles on the top edge; the x labels count them.
    ``marked``: ``name -> bool array`` aligned with the values; those are drawn as black crosses (e.g. designs
    that miss a constraint) and counted in the label as ``marked_label``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(groups) + 2), 4.2))
    finite_all = np.concatenate([np.asarray(v, float)[np.isfinite(np.asarray(v, float))] for v in groups.values()]
                                + [np.zeros(0)])
    top = float(finite_all.max()) * (1.5 if log else 1.1) if finite_all.size else 1.0
    labels = []
    rng = np.random.default_rng(0)  # jitter of the dots only
    for i, (name, vals) in enumerate(groups.items(), start=1):
        v = np.asarray(vals, dtype=float)
        mk = np.zeros(v.size, bool) if marked is None or name not in marked else np.asarray(marked[name], bool)
        keep = v == v
        v, mk = v[keep], mk[keep]
        fin = v[np.isfinite(v)]
        if fin.size:
            ax.boxplot([fin], positions=[i], widths=0.5, showfliers=False)
        x = i + rng.uniform(-0.15, 0.15, v.size)
        y, inf = _finite_or_edge(v, top)
        ax.plot(x[~inf & ~mk], y[~inf & ~mk], ".", ms=4, alpha=0.6)
        if (mk & ~inf).any():
            ax.plot(x[mk & ~inf], y[mk & ~inf], "x", color="k", ms=4, alpha=0.8)
        if inf.any():
            ax.plot(x[inf], y[inf], "^", mfc="none", color="r", ms=6)
        extra = ([f"{int(inf.sum())} inf"] if inf.any() else []) + ([f"{int(mk.sum())} {marked_label}"] if mk.any() else [])
        labels.append(f"{name}\n(n={v.size}" + "".join(", " + e for e in extra) + ")")
    ax.set_xticks(range(1, len(groups) + 1))
    ax.set_xticklabels(labels, fontsize=8)
    if log and finite_all.size and finite_all.min() > 0:
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return _save(fig, path)


def plot_margin_scatter(groups: dict, path, gm_min: float | None = None, pm_min: float | None = None,
                        title: str = "") -> Path:
    """Phase margin against gain margin per group (``name -> (gm_db, pm_deg)``); an infinite GM (no phase
    crossover) is an open marker on the right edge; dashed lines: the specs."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    gms = np.concatenate([np.asarray(g, float) for g, _ in groups.values()] + [np.zeros(0)])
    fin = gms[np.isfinite(gms)]
    edge = (float(fin.max()) * 1.1 + 1.0) if fin.size else 10.0
    for name, (gm, pm) in groups.items():
        x, inf = _finite_or_edge(gm, edge)
        pm = np.asarray(pm, dtype=float)
        line, = ax.plot(x[~inf], pm[~inf], "o", ms=4, alpha=0.7, label=name)
        if inf.any():
            ax.plot(x[inf], pm[inf], "o", mfc="none", color=line.get_color(), ms=6,
                    label=f"{name}: GM = inf ({int(inf.sum())})")
    if gm_min is not None:
        ax.axvline(gm_min, color="k", ls="--", lw=0.8)
    if pm_min is not None:
        ax.axhline(pm_min, color="k", ls="--", lw=0.8)
    ax.set_xlabel("gain margin both ways (dB); open markers at the right edge: inf")
    ax.set_ylabel("phase margin (deg)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_design_regions(regions: Sequence[StabilityRegion], marks: dict, path, title: str = "") -> Path:
    """Stability regions (one panel per lam) with designs marked by group: ``marks`` maps a panel's index
    to ``{name: (kp array, ki array)}`` (a marker per design, no labels)."""
    plt = _plt()
    n = len(regions)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 4.4), squeeze=False)
    for i, (ax, reg) in enumerate(zip(axes.flat, regions)):
        _region_with_boundaries(ax, reg)
        for (name, (kp, ki)), marker in zip(marks.get(i, {}).items(), "o^sDvP*X"):
            ax.plot(kp, ki, marker, ms=4, alpha=0.75, label=f"{name} ({len(kp)})")
        ax.set_xlim(*reg.kp_range)
        ax.set_ylim(*reg.ki_range)
        ax.set_xlabel("Kp")
        ax.set_ylabel("Ki")
        ax.set_title(f"nominal plant, lam = {reg.lam:.4g}", fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(alpha=0.3)
    fig.suptitle((title + "\n" if title else "") + "light: stable; dark: margin specs met", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_step_family(responses: Sequence[tuple[str, TimeResponse]], path, title: str = "",
                     u_limit: float | None = None) -> Path:
    """Unit setpoint step responses of several designs on one plant: y (top), u (bottom)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6))
    for label, resp in responses:
        line, = a1.plot(resp.t_s, resp.y, lw=1.2, label=label)
        a2.plot(resp.t_s, resp.u, lw=1.0, color=line.get_color())
        _mark_kick(a2, resp, line.get_color())
    if responses:
        a1.plot(responses[0][1].t_s, responses[0][1].r, "k--", lw=0.7, label="r")
    if u_limit is not None:
        a2.axhline(u_limit, color="r", ls=":", lw=0.8, label="peak |u| limit")
        a2.legend(fontsize=7)
    a1.set_ylabel("y")
    a2.set_ylabel("u (controller output)")
    a2.set_xlabel("t (s)")
    a1.legend(fontsize=7)
    a1.set_title(title, fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_profiles(panels: Sequence[Sequence[dict]], names: Sequence[str], path, ylabel: str = "") -> Path:
    """A grid of step-function profiles (rows x columns of ``panels``), each panel a dict with ``x`` (grid),
    ``mean``, ``lower``, ``upper`` (arrays (len(x), len(names))), ``title`` and ``xlabel``; the band between lower
    and upper is drawn where they differ (several runs of a stochastic solver). Performance and data profiles
    (:mod:`autotune.compare.profiles`)."""
    plt = _plt()
    rows, cols = len(panels), max(len(r) for r in panels)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.6 * rows), squeeze=False)
    for r, row in enumerate(panels):
        for c, p in enumerate(row):
            ax = axes[r][c]
            for j, name in enumerate(names):   # ten colours, then the same ones dashed, dotted ...
                line, = ax.step(p["x"], p["mean"][:, j], where="post", label=name, lw=1.2,
                                color=plt.cm.tab10(j % 10), linestyle=("-", "--", ":", "-.")[(j // 10) % 4])
                if np.any(p["lower"][:, j] != p["upper"][:, j]):
                    ax.fill_between(p["x"], p["lower"][:, j], p["upper"][:, j], step="post", alpha=0.15,
                                    color=line.get_color())
            ax.set_title(p.get("title", ""), fontsize=9)
            ax.set_xlabel(p.get("xlabel", ""), fontsize=8)
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
        axes[r][0].set_ylabel(ylabel, fontsize=8)
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return _save(fig, path)
