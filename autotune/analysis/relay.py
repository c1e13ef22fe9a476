"""Relay-feedback experiment (Astrom-Hagglund), simulated exactly, with PI tuning rules.

The loop is ``u = relay(y) + bias`` around the plant, no controller, from rest (``y = 0``,
plant input 0 before ``t = 0``). The relay goes to ``high`` when y falls below
``switch_on`` and to ``low`` when y rises above ``switch_off`` (hysteresis half-width
``eps = (switch_off - switch_on) / 2``; an ideal relay has ``eps = 0``).

Integer-order plants ``N0/D0 exp(-s delay_s)`` are simulated exactly, by events: between
input changes u is constant and ``z = [x; u]`` moves by the matrix exponential of
``[[A, B], [0, 0]]`` (modal when A is diagonalisable and well conditioned, else Pade
scaling and squaring; stiff-safe, e.g. the seed's -1333 rad/s pole). Switching instants
are roots of ``y(t) - level`` (Brent) bracketed by a scan geometric after each event,
uniform afterwards; dead time delays each switch by ``delay_s``; a sampled relay looks at
y only at multiples of ``sample_time_s``. Extremes of y are roots of ``dy/dt`` (or event
values): the amplitude is exact too, not read off the plotting grid.

Measured: the period ``pu_s`` between the last two switch-on instants and the amplitude
``a``, half the peak-to-peak of y over that period. The describing function turns them
into ``ku = 4 h / (pi a)``, ``h = (high - low) / 2``: an *estimate* of the ultimate gain,
and ``notes`` say what it is worth.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque, namedtuple
from dataclasses import dataclass, field

import numpy as np

from autotune.analysis.brent import brent_root as brentq   # scipy.optimize.brentq's iteration, to the bit
from autotune.analysis.matrices import balance, controllable_form, expm
from autotune.errors import AnalysisError, ModelError, finite_real
from autotune.analysis.tuning_rules import RULE_NAMES, derivative_rules, tuning_rules
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF


#: The scan near an event starts this fraction of the fastest plant time constant after it.
_FIRST_SCAN = 1e-6
#: Ratio of consecutive scan offsets near an event (geometric part).
_SCAN_RATIO = 1.5
#: Modal propagation when the eigenvector matrix has a condition number below this.
_MODAL_COND_MAX = 1e6


# ----- settings ---------------------------------------------------------------------
def _real(name: str, v, *, allow_none: bool = False, where: str = "relay settings") -> float | None:
    if v is None and allow_none:
        return None
    return finite_real(v, f"{where}: {name}")


@dataclass(frozen=True)
class RelaySettings:
    """Relay levels, switching points and experiment options (seed values by default).

    The relay output goes to ``high`` when the measured y falls below ``switch_on``
    and to ``low`` when it rises above ``switch_off``; ``bias`` is added to the output.
    ``noise_std``: Gaussian noise (generator ``seed``) added to y at each relay sample,
    so it needs ``sample_time_s`` (a continuous relay with white noise switches
    without bound). ``sample_time_s = None``: the relay watches y continuously.
    ``output_step_s``: step of the dense output grid (plots only; switching instants
    and extremes are exact). ``settle_rtol``: the limit cycle has settled when the
    last 3 periods and the last 3 peak-to-peak amplitudes agree to it. The simulation
    stops after ``max_switches`` relay switches (chattering guard).
    """

    high: float = 1.0
    low: float = 0.0
    switch_on: float = 0.3
    switch_off: float = 0.7
    bias: float = 0.0
    noise_std: float = 0.0
    seed: int | None = 0
    sample_time_s: float | None = None
    t_final_s: float = 30.0
    initial_output: str = "high"
    output_step_s: float = 1e-3
    settle_rtol: float = 1e-6
    max_switches: int = 2000

    def __post_init__(self):
        for name in ("high", "low", "switch_on", "switch_off", "bias", "noise_std", "t_final_s",
                     "output_step_s", "settle_rtol"):
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        object.__setattr__(self, "sample_time_s", _real("sample_time_s", self.sample_time_s, allow_none=True))
        ts, ms, seed = self.sample_time_s, self.max_switches, self.seed
        for ok, msg in (
            (self.high > self.low, f"high must be > low, got high = {self.high}, low = {self.low}"),
            (self.switch_on <= self.switch_off,
             f"switch_on must be <= switch_off, got switch_on = {self.switch_on}, switch_off = {self.switch_off}"),
            (self.t_final_s > 0, f"t_final_s must be > 0, got {self.t_final_s}"),
            (self.noise_std >= 0, f"noise_std must be >= 0, got {self.noise_std}"),
            (ts is None or ts > 0, f"sample_time_s must be > 0 or None, got {ts}"),
            (self.noise_std == 0 or ts is not None, "noise_std > 0 needs sample_time_s (noise is added to y at each "
             "relay sample; a continuous relay with white noise would switch without bound)"),
            (self.output_step_s > 0, f"output_step_s must be > 0, got {self.output_step_s}"),
            (self.output_step_s <= 0 or self.t_final_s / self.output_step_s <= 2e7,
             f"t_final_s / output_step_s = {self.t_final_s:g} / {self.output_step_s:g} = "
             f"{self.t_final_s / max(self.output_step_s, 1e-300):.3g} output points; the limit is 2e7 "
             "(checked before allocating): shorten t_final_s (--t-final) or coarsen output_step_s"),
            (self.settle_rtol > 0, f"settle_rtol must be > 0, got {self.settle_rtol}"),
            (self.initial_output in ("high", "low"), f"initial_output must be 'high' or 'low', got {self.initial_output!r}"),
            (not isinstance(ms, bool) and isinstance(ms, (int, np.integer)) and ms >= 8,
             f"max_switches must be an integer >= 8, got {ms!r}"),
            (seed is None or (not isinstance(seed, bool) and isinstance(seed, (int, np.integer))),
             f"seed must be an integer or None, got {seed!r}"),
        ):
            if not ok:
                raise ModelError(f"relay settings: {msg}")

    @property
    def h(self) -> float:  # relay half-height
        return (self.high - self.low) / 2

    @property
    def eps(self) -> float:  # hysteresis half-width
        return (self.switch_off - self.switch_on) / 2

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


# ----- result -----------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RelayResult:
    """What the relay experiment measured.

    ``a`` and ``pu_s`` come from the last full period (``nan`` without one);
    ``converged`` says whether the limit cycle settled, ``reason`` why or why not.
    ``ku = 4 h / (pi a)``; ``ku_corrected = 4 h / (pi sqrt(a^2 - eps^2))`` (``inf``
    when ``a <= eps`` to rounding); ``wu_rad_s = 2 pi / pu_s``. ``pi_rules`` (empty
    unless converged) maps a rule name to its PI, ``derivative_rules`` to a rule's PID (filtered by Td/10)
    or FO-PI (:mod:`autotune.analysis.tuning_rules`). ``t_s``, ``y``, ``u`` (the relay
    output, bias included, before any dead time) are read-only arrays on a uniform
    grid for plotting; ``switch_times_s`` are the exact switching instants,
    ``periods_s`` and ``peak_to_peak`` the per-period measurements.
    """

    a: float
    pu_s: float
    wu_rad_s: float
    ku: float
    ku_corrected: float
    converged: bool
    reason: str
    settings: RelaySettings
    n_switches: int
    t_s: np.ndarray
    y: np.ndarray
    u: np.ndarray
    notes: tuple[str, ...] = field(default=())
    pi_rules: dict = field(default_factory=dict)
    derivative_rules: dict = field(default_factory=dict)
    switch_times_s: tuple[float, ...] = field(default=())
    periods_s: tuple[float, ...] = field(default=())
    peak_to_peak: tuple[float, ...] = field(default=())
    method: str = "exact: matrix exponential between events, switching instants by Brent's method"

    def as_dict(self) -> dict:
        keys = ("a", "pu_s", "wu_rad_s", "ku", "ku_corrected", "converged", "reason", "n_switches", "method")
        return {k: getattr(self, k) for k in keys} | {
            "notes": list(self.notes),
            "pi_rules": {k: {"kp": c.kp, "ki": c.ki} for k, c in self.pi_rules.items()},
            "derivative_rules": {k: c.as_dict() for k, c in self.derivative_rules.items()},
        }


# ----- exact simulator for rational plants with dead time ---------------------------
class _ExactLoop:
    """Exact propagation of ``N0/D0`` under a piecewise-constant input; state ``z = [x; u]``.

    With distinct eigenvalues and a well-conditioned eigenvector matrix (the seed plant)
    x is modal and ``xi_i(tau) = e^{l_i tau} xi_i + expm1(l_i tau)/l_i b_i u``: the matrix
    exponential of ``[[A, B], [0, 0]]`` written out elementwise (no small-matrix BLAS
    calls, which stall under thread contention). Else :func:`expm` of it.
    """

    def __init__(self, plant: FractionalTF):
        n0, d0, self.delay_s = plant.split_delay()
        num, den = n0.polynomial_coefficients(), d0.polynomial_coefficients()
        if num.size > den.size:
            raise ModelError("relay test: the plant is improper (numerator degree above denominator degree)")
        n = den.size - 1
        if n > 0:
            a, b, c, d = controllable_form(num, den)
            a, scale = balance(a)
            b, c = b / scale[:, None], c * scale[None, :]
        else:
            a, b, c, d = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1] / den[-1]]])
        self.d = float(d[0, 0]) if np.size(d) else 0.0
        if self.d != 0.0 and self.delay_s == 0.0:
            raise AnalysisError("relay test: a biproper plant without dead time makes an algebraic loop with the "
                                "relay (y jumps with u); add dead time or use a strictly proper plant")
        self.n = n
        eig, vec = np.linalg.eig(a) if n else (np.zeros(0, complex), np.zeros((0, 0)))
        self.unstable = bool(np.any(eig.real > 1e-12 * max(1.0, float(np.abs(eig).max(initial=0.0)))))
        self.t_fast = 1.0 / float(np.max(np.abs(eig))) if n and np.max(np.abs(eig)) > 0 else math.inf
        im = np.abs(eig.imag)
        self.h_osc = 0.05 * 2 * math.pi / float(im.max()) if im.size and im.max() > 0 else math.inf
        gaps = np.where(np.eye(n, dtype=bool), np.inf, np.abs(eig[:, None] - eig[None, :]))
        scale = max(float(np.max(np.abs(eig))), 1e-300) if n else 1.0
        self.modal = n == 0 or ((n == 1 or float(gaps.min()) > 1e-8 * scale)
                                and np.linalg.cond(vec) < _MODAL_COND_MAX)
        if self.modal:
            self.lam = eig.astype(complex)
            self.bm = np.linalg.solve(vec, b[:, 0]).astype(complex) if n else np.zeros(0, complex)
            self.cm = (c[0] @ vec).astype(complex) if n else np.zeros(0, complex)
        else:
            m = np.zeros((n + 1, n + 1))
            m[:n, :n], m[:n, n] = a, b[:, 0]
            self.m = m
            self.cz = np.concatenate([c[0], [self.d]])
            self.cdz = np.concatenate([c[0], [0.0]]) @ m
        self.method = "modal" if self.modal else "expm"

    def zero_state(self) -> np.ndarray:
        return np.zeros(self.n + 1, dtype=complex if self.modal else float)

    # evaluation ---------------------------------------------------------------
    def prop(self, z0: np.ndarray, taus) -> np.ndarray:
        """States at offsets ``taus`` (columns)."""
        taus = np.asarray(taus, dtype=float)
        if not self.modal:
            return np.einsum("kij,j->ik", expm(self.m[None] * taus[:, None, None]), z0)
        lam = self.lam[:, None]
        lt = lam * taus[None, :]
        safe = np.where(lam == 0, 1.0, lam)
        phi = np.where(lam == 0, taus[None, :], np.expm1(lt) / safe)
        xi = np.exp(lt) * z0[:-1, None] + phi * (self.bm[:, None] * z0[-1])
        return np.vstack([xi, np.full((1, taus.size), z0[-1])])

    def out(self, zs: np.ndarray) -> np.ndarray:
        """y at the state columns ``zs``."""
        if self.modal:
            return np.real((self.cm[:, None] * zs[:-1]).sum(axis=0)) + self.d * np.real(zs[-1])
        return (self.cz[:, None] * zs).sum(axis=0)

    def dout(self, zs: np.ndarray) -> np.ndarray:
        """dy/dt at the state columns ``zs`` (between input changes)."""
        if self.modal:
            lam, b = self.lam[:, None], self.bm[:, None]
            return np.real((self.cm[:, None] * (lam * zs[:-1] + b * zs[-1])).sum(axis=0))
        return (self.cdz[:, None] * zs).sum(axis=0)

    def z_at(self, z0: np.ndarray, tau: float) -> np.ndarray:
        return self.prop(z0, [tau])[:, 0] if tau else z0.copy()

    def y_at(self, z0, tau) -> float:
        return float(self.out(self.z_at(z0, tau)[:, None])[0])

    def dy_at(self, z0, tau) -> float:
        return float(self.dout(self.z_at(z0, tau)[:, None])[0])

    def uniform(self, z0: np.ndarray, step: float, count: int) -> np.ndarray:
        """States at ``k step`` for k = 0..count-1."""
        return self.prop(z0, step * np.arange(count))

    def scan_offsets(self, span: float, step: float) -> np.ndarray:
        """Offsets 0 .. span: geometric from the fast time scale up to ``step``, then uniform."""
        geo = _FIRST_SCAN * self.t_fast * _SCAN_RATIO ** np.arange(100) if math.isfinite(self.t_fast) else []
        geo = geo[geo < min(step, span)] if len(geo) else np.zeros(0)
        uni = step * np.arange(1, int(math.floor(span / step)) + 1)
        return np.concatenate([[0.0], geo, uni[uni > (geo[-1] if geo.size else 0.0)], [span]])


def _spread(v) -> float:
    v = np.asarray(v, dtype=float)
    return float((v.max() - v.min()) / max(abs(v).max(), 1e-300))


def _segment(loop: _ExactLoop, z0, span: float, step: float, trig):
    """Scan one constant-input stretch of length ``span``.

    ``trig = (sign, level)``: stop at the first tau with ``sign * (y - level) > 0``.
    Returns ``(tau_end, hit, extremes)``, extremes as (tau, y) pairs (roots of dy/dt
    and both ends).
    """
    grid = loop.scan_offsets(span, step)
    parts, pos, chunk, first = [], 0, 64, None
    while pos < grid.size and first is None:  # in growing chunks, up to the first trigger
        tt = grid[pos:pos + chunk]
        zs = loop.prop(z0, tt)
        parts.append((tt, loop.out(zs), loop.dout(zs)))
        if trig is not None:
            above = np.flatnonzero(trig[0] * (parts[-1][1] - trig[1]) > 0)
            first = pos + int(above[0]) if above.size else None
        pos, chunk = pos + chunk, min(2 * chunk, 4096)
    taus, ys, dys = (np.concatenate(v) for v in zip(*parts))
    tau_end, hit = span, first is not None
    if hit and first == 0:
        tau_end = 0.0
    elif hit:
        def g(t):
            return trig[0] * (loop.y_at(z0, t) - trig[1])
        lo, hi = float(taus[first - 1]), float(taus[first])
        r = brentq(g, lo, hi, xtol=1e-15 * hi + 1e-300, rtol=4 * np.finfo(float).eps, maxiter=300)
        d = max(abs(r), 1e-300) * 4 * np.finfo(float).eps
        while g(r) < 0 and r < hi:  # land on the triggered side: y is at or past the level
            r, d = min(hi, r + d), 2 * d
        tau_end = r
    if hit:
        keep = taus < tau_end
        taus, ys, dys = taus[keep], ys[keep], dys[keep]
    ext = [(0.0, float(ys[0]) if ys.size else loop.y_at(z0, 0.0))]
    flips = np.flatnonzero(np.sign(dys[:-1]) * np.sign(dys[1:]) < 0)
    for i in flips:
        r = brentq(lambda t: loop.dy_at(z0, t), float(taus[i]), float(taus[i + 1]), xtol=1e-14, maxiter=200)
        ext.append((r, loop.y_at(z0, r)))
    if ys.size >= 2 and dys[-1] * loop.dy_at(z0, tau_end) < 0:
        r = brentq(lambda t: loop.dy_at(z0, t), float(taus[-1]), tau_end, xtol=1e-14, maxiter=200)
        ext.append((r, loop.y_at(z0, r)))
    ext.append((tau_end, loop.y_at(z0, tau_end)))
    return tau_end, hit, ext


def _simulate(loop: _ExactLoop, s: RelaySettings):
    """Event-driven exact run. Returns segments, switch list, extremes and the stop cause."""
    out = {"high": s.high + s.bias, "low": s.low + s.bias}
    step = min(s.output_step_s, loop.h_osc)
    relay = s.initial_output
    z = loop.zero_state()
    delayed = loop.delay_s > 0
    pending: deque = deque([(loop.delay_s, out[relay])] if delayed else [])
    z[-1] = 0.0 if delayed else out[relay]
    segments, switches, extremes = [], [], []
    rng = np.random.default_rng(s.seed)
    t, k_sample, stop = 0.0, 0, "t_final"
    ts = s.sample_time_s

    def flip(t_now):
        nonlocal relay
        relay = "low" if relay == "high" else "high"
        switches.append((t_now, relay))
        if delayed:
            pending.append((t_now + loop.delay_s, out[relay]))
        else:
            z[-1] = out[relay]

    while t < s.t_final_s:
        t_in = pending[0][0] if pending else math.inf
        t_smp = k_sample * ts if ts is not None else math.inf
        if ts is not None and t_smp <= t:  # relay sample now
            y_meas = loop.y_at(z, 0.0) + (s.noise_std * rng.standard_normal() if s.noise_std else 0.0)
            if (relay == "high" and y_meas > s.switch_off) or (relay == "low" and y_meas < s.switch_on):
                flip(t)
            k_sample += 1
            continue
        if t_in <= t:  # a delayed relay output reaches the plant now
            z[-1] = pending.popleft()[1]
            continue
        t_end = min(t_in, t_smp, s.t_final_s)
        trig = None if ts is not None else (1.0, s.switch_off) if relay == "high" else (-1.0, s.switch_on)
        tau, hit, ext = _segment(loop, z, t_end - t, step, trig)
        segments.append((t, t + tau, z.copy(), out[relay]))
        extremes += [(t + a, v) for a, v in ext]
        z = loop.z_at(z, tau)
        t = t + tau if hit else t_end
        if hit:
            flip(t)
            if len(switches) >= 2 and switches[-2][0] == t:
                stop = "zeno"
                break
            if len(switches) >= s.max_switches:
                stop = "max_switches"
                break
    return segments, switches, extremes, stop, t


def _dense(loop: _ExactLoop, segments, dt: float, t_stop: float):
    n = int(math.floor(t_stop / dt + 1e-9)) + 1
    t_grid = dt * np.arange(n)
    y, u = np.empty(n), np.empty(n)
    starts = np.array([sg[0] for sg in segments])
    seg_of = np.clip(np.searchsorted(starts, t_grid, side="right") - 1, 0, len(segments) - 1)
    for j in np.unique(seg_of):
        idx = np.flatnonzero(seg_of == j)
        t_a, _, z_a, u_seg = segments[j]
        z_first = loop.z_at(z_a, float(t_grid[idx[0]] - t_a))
        y[idx], u[idx] = loop.out(loop.uniform(z_first, dt, idx.size)), u_seg
    for arr in (t_grid, y, u):
        arr.setflags(write=False)
    return t_grid, y, u


#: settling tolerance of a time-stepped run (periods jitter at ~1e-6 with h = 1e-3)
STEPPED_RTOL = 1e-4

#: What a simulator hands back: dense output (t_s, y, u), switches as (t, new state) pairs,
#: extremes of y as (t, y) pairs, why and when it stopped ("t_final", "max_switches", "zeno").
_Run = namedtuple("_Run", "t_s y u switches extremes stop t_stop method unstable")


def _run_exact(loop: _ExactLoop, s: RelaySettings) -> _Run:
    segments, switches, extremes, stop, t_stop = _simulate(loop, s)
    t_grid, y, u = _dense(loop, segments, s.output_step_s, t_stop)
    method = f"exact ({loop.method} matrix exponential between events, switching instants by Brent's method)"
    return _Run(t_grid, y, u, switches, extremes, stop, t_stop, method, loop.unstable)


def _simulator_for(plant: FractionalTF):
    """The one place that picks a simulator, ``run(settings) -> _Run``: exact events for rational plants."""
    if not isinstance(plant, FractionalTF):
        raise ModelError(f"relay test: plant must be a FractionalTF, got {type(plant).__name__}")
    if not plant.is_integer_order:
        from autotune.analysis.relay_stepping import run_stepped

        return lambda s: run_stepped(plant, s, _Run)
    loop = _ExactLoop(plant)
    return lambda s: _run_exact(loop, s)


# ----- the experiment ---------------------------------------------------------------
def _ultimate_point(plant: FractionalTF):
    """(Ku, w180) of the plant from the exact margins; None without a phase crossover; "?" if unknown."""
    from autotune.analysis.margins import margins

    try:
        m = margins(plant)
    except (AnalysisError, ModelError):
        return "?"
    up = [(g, w) for g, w in zip(m.gm_abs_all, m.phase_crossovers_rad_s) if g > 0 and w > 0]
    return min(up) if up else None


def _verdict(s: RelaySettings, plant, switches, on, periods, p2p, stop, t_stop, crossing) -> tuple[bool, str]:
    """(converged, reason) from what the run recorded."""
    state = switches[-1][1] if switches else s.initial_output
    if stop == "zeno":
        return False, (f"ill-posed: the relay switched twice at t = {t_stop:.6g} s with no time between (y sits "
                       "exactly at an ideal relay's switching level, e.g. a plant at rest there): it would chatter "
                       "without bound; add hysteresis or a bias, or move the levels off y(0)")
    if stop == "max_switches":
        gaps = np.diff([t for t, _ in switches if t > 0])
        early, late = (float(gaps[min(3, gaps.size - 1)]), float(gaps[-1])) if gaps.size else (0.0, 0.0)
        if not late < 0.1 * early:
            return False, (f"stopped at max_switches = {s.max_switches} (t = {t_stop:.6g} s) before the limit "
                           "cycle settled; increase max_switches or lower t_final_s")
        pp = f" and the peak-to-peak amplitude to {p2p[-1]:.3g} (from {p2p[0]:.3g})" if p2p else ""
        why = ("; an ideal relay on a plant whose phase never reaches -180 deg has no finite limit cycle"
               if s.eps == 0 and crossing is None else "")
        return False, (f"no finite limit cycle: {len(switches)} switches by t = {t_stop:.6g} s (max_switches); "
                       f"the switching interval shrank from {early:.3g} s to {late:.3g} s{pp}: chattering, "
                       f"frequency without bound and amplitude -> 0{why}")
    if not switches or (len(switches) == 1 and switches[0][0] == 0.0):
        if state == "high":
            return False, (f"no oscillation: y never reached switch_off = {s.switch_off:g} within t_final_s (its "
                           f"steady state under the high output is {plant.dc_gain() * (s.high + s.bias):.6g})")
        return False, f"no oscillation: y never fell below switch_on = {s.switch_on:g} within t_final_s"
    if len(on) < 4:
        t_last = switches[-1][0]
        longest = max(np.diff([0.0] + [t for t, _ in switches]))
        tail = (f", after which y never reached {'switch_off' if state == 'high' else 'switch_on'}"
                if s.t_final_s - t_last > 4 * longest else "; increase t_final_s")
        return False, (f"only {len(on)} switch-on instant(s) before t_final_s (4 are needed for 3 periods); "
                       f"last switch at t = {t_last:.6g} s{tail}")
    sp, sa = _spread(periods[-3:]), _spread(p2p[-3:])
    if sp <= s.settle_rtol and sa <= s.settle_rtol:
        return True, f"limit cycle settled: last 3 periods agree to {sp:.1e} and amplitudes to {sa:.1e} (relative)"
    return False, (f"did not settle within t_final_s: the last 3 periods differ by {sp:.2g} and the last 3 "
                   f"peak-to-peak amplitudes by {sa:.2g} (relative; settle_rtol = {s.settle_rtol:g})")


def relay_test(plant: FractionalTF, settings: RelaySettings | None = None) -> RelayResult:
    """Run the relay experiment on ``plant`` and measure the limit cycle.

    >>> from autotune.models import table1_plant
    >>> r = relay_test(table1_plant())
    >>> r.converged, round(r.pu_s, 2), round(r.a, 3)
    (True, 2.29, 0.2)
    """
    s = settings if settings is not None else RelaySettings()
    if not isinstance(s, RelaySettings):
        raise ModelError(f"relay test: settings must be RelaySettings, got {type(s).__name__}")
    run = _simulator_for(plant)(s)
    switches, stop, t_stop, h, eps = run.switches, run.stop, run.t_stop, s.h, s.eps
    ext = np.array(sorted(run.extremes))
    on = [t for t, r in switches if r == "high" and t > 0]
    periods = np.diff(on)
    p2p = [float(np.ptp(ext[(ext[:, 0] >= t0) & (ext[:, 0] <= t1), 1])) for t0, t1 in zip(on[:-1], on[1:])]
    a = p2p[-1] / 2 if p2p else math.nan
    pu = float(periods[-1]) if periods.size else math.nan
    crossing = "?" if run.unstable else _ultimate_point(plant)  # Ku of an unstable plant is another story
    # a stepped run resolves switching to its step: judge its settling at STEPPED_RTOL
    judged = s if run.method.startswith("exact") else dataclasses.replace(s, settle_rtol=max(s.settle_rtol, STEPPED_RTOL))
    converged, reason = _verdict(judged, plant, switches, on, periods, p2p, stop, t_stop, crossing)
    notes: list[str] = []
    if crossing is None:
        notes.append("G(jw) never reaches -180 deg (no phase crossover): this plant has no finite ultimate gain, "
                     "and an ideal relay (switch_on == switch_off) gives no finite limit cycle")
    if not converged and p2p:
        notes.append("a and pu_s are those of the last full period, not of a settled limit cycle")
    ku = 4 * h / (math.pi * a) if a > 0 else math.nan
    ku_c = (math.nan if not a > 0 else math.inf if a <= eps * (1 + 1e-9)
            else 4 * h / (math.pi * math.sqrt(a * a - eps * eps)))
    if ku_c == math.inf:
        notes.append(f"a = {a:.9g} equals eps = {eps:g} to rounding: ku_corrected = 4h/(pi sqrt(a^2 - eps^2)) is inf")
    if eps > 0 and a > 0 and a - eps <= 0.05 * eps:
        notes.append(f"amplitude a = {a:.9g} equals the hysteresis half-width eps = {eps:g} (excess {a - eps:.3g}, "
                     "the overshoot of y past the switching levels): the limit cycle is set by the relay, not by the "
                     f"plant; Ku = 4h/(pi a) = {ku:.6g} is not a property of this plant")
        if math.isfinite(ku_c):
            notes.append(f"ku_corrected = {ku_c:.6g} divides by sqrt(a^2 - eps^2) of that small excess: it is "
                         "ill-conditioned (the excess comes from the plant's fast dynamics or the sampling), "
                         "not an ultimate gain")
    if isinstance(crossing, tuple) and converged:
        notes.append(f"exact ultimate point of the model: Ku = {crossing[0]:.6g}, wu = {crossing[1]:.6g} rad/s "
                     f"(Pu = {2 * math.pi / crossing[1]:.6g} s); the relay (describing-function) estimate is "
                     f"Ku = {ku:.6g}, Pu = {pu:.6g} s")
    if s.sample_time_s is not None:
        notes.append(f"sampled relay (every {s.sample_time_s:g} s): switches wait for the next sample, so y "
                     "overshoots the switching levels and the period is a whole number of samples"
                     + (f" ({pu / s.sample_time_s:.6g} samples)" if pu > 0 else ""))
    if s.noise_std > 0:
        notes.append(f"measurement noise std {s.noise_std:g} (seed {s.seed}): periods and amplitudes jitter")
    notes.append("Ku = 4h/(pi a) is the describing-function (first-harmonic) estimate")
    pi_rules: dict[str, FOPID] = {}
    d_rules: dict[str, FOPID] = {}
    if converged and math.isfinite(ku) and ku > 0:
        k0 = plant.dc_gain()
        pi_rules = tuning_rules(ku, pu, static_gain=k0 if k0 > 0 else None)
        if not k0 > 0:
            notes.append("amigo_frequency left out: it needs a positive static gain")
        d_rules, why = derivative_rules(ku, pu, static_gain=k0 if k0 > 0 else None)
        notes += why
    return RelayResult(
        a=a, pu_s=pu, wu_rad_s=2 * math.pi / pu if pu > 0 else math.nan, ku=ku, ku_corrected=ku_c,
        converged=converged, reason=reason, settings=s, n_switches=len(switches), t_s=run.t_s, y=run.y,
        u=run.u, notes=tuple(notes), pi_rules=pi_rules, derivative_rules=d_rules, switch_times_s=tuple(t for t, _ in switches),
        periods_s=tuple(float(p) for p in periods), peak_to_peak=tuple(p2p), method=run.method,
    )


__all__ = ["RelaySettings", "RelayResult", "relay_test", "tuning_rules", "RULE_NAMES"]
