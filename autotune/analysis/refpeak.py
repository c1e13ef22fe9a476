"""The certified peak of a reference step response, ``sup |x(t)|`` over ``0 < t <= t_final_s``, without a
dense grid: exact samples where they are needed and a bound everywhere between them.

Representation (delay-free loop, signal ``x = num / (s Q)``, closed-loop poles p with residues r): with
``F_rem`` the transform minus the step ``c/s``, the poles ``r/(s - p)`` and ``c_inf/(s + sigma)`` (the rest of
``x(0+)``, so that F_rem decays faster than 1/s), F_rem is analytic off the branch cut of ``s^alpha``, and the
Bromwich line folds onto the two rays ``s = x e^(+-j THETA)`` (THETA = 3 pi/4, left of every subtracted pole
that matters, and smooth where a pole sits next to the cut on either sheet):

    x(t) = c + sum_p r e^(p t) + c_inf e^(-sigma t)
           + (1/pi) Im int_0^inf F_rem(x e^(j THETA)) e^(x e^(j THETA) t) e^(j THETA) dx

(``F_rem = 0`` for integer orders). Since ``|e^(s t)| = e^(-C x t)``, ``C = -cos THETA``, on ``[a, b]``:

- second order: ``|x| <= max(|x(a)|, |x(b)|) + (b - a)^2 / 8 * sup |x''|``, ``sup |x''| <= sum |r| |p|^2
  e^(max(Re p a, Re p b)) + |c_inf| sigma^2 + (1/pi) int x^2 e^(-C x a) |F_rem| dx``;
- first order (next to t = 0, where x'' is unbounded for fractional orders): ``|x| <= min(|x(a)|, |x(b)|) +
  (sum |r| |p| e^(...) + |c_inf| sigma) (b - a) + (1/(C pi)) int (e^(-C x a) - e^(-C x b)) |F_rem| dx``.

What the bound rests on, stated plainly: the integrals of |F_rem| are composite 8-point Gauss-Legendre on
panels of log x (each panel checked against its 4-point rule and split until they agree to 1 %), with
power-law tails beyond the grid fitted from two points a decade apart, and counted twice (a factor-2 margin
on the quadrature of a positive integrand) -- a numerical bound, not interval arithmetic. The samples are the
same Talbot inversion as :func:`autotune.analysis.timeresp.reference_response` (accuracy ~1e-11, which is
added from a 32- against 24-node check at the largest samples). Samples start on a log + uniform grid; the
largest is refined (zoom), a geometric cluster is put around it, and every interval whose bound exceeds the
best sample by more than ``REL_TOL`` is bisected (next to 0: a point 1000x closer), a bounded number of
times. The ray representation is cross-checked against Talbot on a third of the starting samples (a missed
pole right of the rays would show). Where a step cannot be done (dead time, a pole at s = 0 beyond the step,
repeated poles, lam below ~0.2 where the ray grid would be too wide, a budget exhausted),
:func:`reference_peak` returns None and the caller uses the dense reference response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autotune.analysis.frequency import decades
from autotune.analysis.invlap import OnRays, invert_with_poles
from autotune.analysis.poles import closed_loop_poles, clustered, dq_ds, rounding_radius, w_polynomial
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF
from autotune.models.quasipolynomial import QuasiPolynomial

#: the bound may exceed the best sample by at most this, relative to max(1, peak)
REL_TOL = 2e-11
#: the samples' own error (the modal sum's rounding, or Talbot M = 32 against M = 24) may be at most this, relative
#: to max(1, peak): beyond, the method declines (near-coincident poles with large residues that cancel)
SAMPLE_ERR_TOL = 1e-9
#: at most this many exact samples (Talbot inversions) and this many bisection rounds
MAX_SAMPLES = 2000
MAX_ROUNDS = 60
#: the cut representation must agree with Talbot to this, relative to max(1, max |x|)
CHECK_TOL = 1e-7
#: the rays s = x e^(+-j THETA) that replace the cut's two lips (smooth: a pole next to the cut, on either
#: sheet, is |p| sin(pi - THETA) away); C_DECAY = -cos(THETA)
THETA = 0.75 * math.pi
PANELS_PER_DECADE = 2
#: the ray integrals start at most this low in x (a wider grid is slower than the dense reference)
X_LO_FLOOR = 1e-64
C_DECAY = -math.cos(THETA)
#: the starting samples: log-spaced from 1e-9 of the horizon, and uniform
N_LOG, N_LIN = 41, 40
#: zoom rounds locating the largest sample's maximum; the ratio of the cluster of samples around it
ZOOM_ROUNDS = 14
ZOOM_POINTS = 16
CLUSTER_RATIO = 1.6
_GL8 = np.polynomial.legendre.leggauss(8)
_GL4 = np.polynomial.legendre.leggauss(4)


@dataclass(frozen=True)
class Peak:
    """``value``: a proved upper bound of ``sup |x|`` over (0, t_final_s], at most ``REL_TOL`` above
    ``attained`` (the largest exact sample, at ``t_s``); ``samples``: exact inversions used."""

    value: float
    attained: float
    t_s: float
    samples: int
    method: str


#: why the last call returned None, for diagnostics and tests
LAST_FALLBACK: list = [None]


def _fail(why):
    LAST_FALLBACK[0] = why
    return None


def _on_cut(qp: QuasiPolynomial, x: np.ndarray) -> np.ndarray:
    """``qp(x e^(j pi))`` (upper lip of the negative real axis), integer orders with exact signs."""
    out = np.zeros(x.shape, dtype=complex)
    for t in qp.terms:
        a = t.order
        if a == 0.0:
            out += t.coef
            continue
        k = round(a)
        ph = (-1.0 if k % 2 else 1.0) if abs(a - k) < 1e-15 else complex(math.cos(math.pi * a), math.sin(math.pi * a))
        with np.errstate(over="ignore"):
            out += t.coef * ph * np.power(x, a)
    return out


#: orders are rounded to denominators up to this for the pole search (Newton then polishes on the exact Q):
#: 0.8003 as 4/5, not as 75/94 with a degree-260 companion matrix; a pole this misses shows in the
#: cross-check against Talbot (the caller then falls back to the dense reference)
POLE_MAX_DEN = 20


def _coarse_poles(q: QuasiPolynomial) -> np.ndarray | None:
    """Zeros of a delay-free Q on the principal sheet from the orders rounded to 1/m (m <= POLE_MAX_DEN),
    Newton-polished on the exact Q; None when a polish fails (the caller uses closed_loop_poles)."""
    from autotune.analysis.poles import _rational_m

    m, _ = _rational_m(q.orders, POLE_MAX_DEN)
    try:
        coefs = w_polynomial(q, m, 600)
    except AnalysisError:
        return None
    nz = np.nonzero(coefs)[0]
    coefs = coefs[: nz[-1] + 1]
    w = np.roots(coefs) if coefs.size > 1 else np.empty(0, complex)
    w = w[np.abs(np.angle(w)) < math.pi / m * (1 - 1e-12)]
    out: list[complex] = []
    for z in (w ** m).astype(complex):
        for _ in range(60):
            qz, dz = complex(q(np.array([z]))[0]), complex(dq_ds(q, np.array([z]))[0])
            if dz == 0:
                return None
            z -= qz / dz
            if abs(qz / dz) <= 1e-15 * max(abs(z), 1e-300):
                break
        scale = sum(abs(t.coef) * abs(z) ** t.order for t in q.terms)
        if not (abs(complex(q(np.array([z]))[0])) <= 1e-11 * scale and abs(math.atan2(z.imag, z.real)) < math.pi):
            return None
        if not any(abs(z - o) <= 1e-9 * max(abs(z), 1.0) for o in out):
            out.append(z)
    return np.array(out, dtype=complex)


def _negative_real_zeros(q: QuasiPolynomial, known: np.ndarray) -> np.ndarray:
    """The zeros of an integer-order Q on the negative real axis, Newton-polished on Q, not in ``known``."""
    roots = np.roots(w_polynomial(q, 1, 600))
    out = []
    for z in roots[(np.abs(roots.imag) <= 1e-9 * np.abs(roots)) & (roots.real < 0)].real:
        for _ in range(8):
            qz = float(np.real(q(np.array([complex(z)]))[0]))
            dz = float(np.real(dq_ds(q, np.array([complex(z)]))[0]))
            if dz == 0:
                break
            z -= qz / dz
        if not any(abs(z - o) <= 1e-9 * abs(z) for o in list(known) + out):
            out.append(z)
    return np.array(out, dtype=complex)


def _sorted_unique(x: np.ndarray) -> np.ndarray:
    """``np.unique`` without its first-call import of numpy.ma (~70 ms in a fresh process)."""
    x = np.sort(x)
    return x[np.concatenate([[True], np.diff(x) > 0])] if x.size else x


def _panels(lo: float, hi: float, per_decade: int = 4):
    edges = np.geomspace(lo, hi, max(int(math.ceil(per_decade * decades(lo, hi))), 1) + 1)
    return np.log(edges[:-1]), np.log(edges[1:])


def _gl_nodes(a, b, rule):
    xs, ws = rule
    y = 0.5 * (b - a)[:, None] * xs[None, :] + 0.5 * (a + b)[:, None]
    return y, 0.5 * (b - a)[:, None] * ws[None, :]


def reference_peak(plant: FractionalTF, controller: FOPID, which: str = "setpoint", t_final_s: float = 20.0,
                   signal: str = "u", rel_tol: float = REL_TOL) -> Peak | None:
    """The certified ``sup |signal|`` of the step response ``which`` over (0, t_final_s]; None when this
    method does not apply (the caller then samples the dense reference response)."""
    from autotune.analysis.timeresp import INPUTS, _at0, _evaluator, _initial_value, _signals

    if isinstance(t_final_s, bool) or not isinstance(t_final_s, (int, float, np.floating, np.integer)) \
            or not math.isfinite(t_final_s) or t_final_s <= 0:
        raise ModelError(f"t_final_s must be a finite number > 0, got {t_final_s!r}")
    if which not in INPUTS:
        raise ModelError(f"input must be one of {INPUTS}, got {which!r}")
    if signal not in ("y", "e", "u"):
        raise ModelError(f"signal must be 'y', 'e' or 'u', got {signal!r}")
    if not (isinstance(rel_tol, (int, float)) and 1e-15 <= rel_tol <= 1e-3):
        raise ModelError(f"rel_tol must be a number in [1e-15, 1e-3], got {rel_tol!r}")
    c_tf = controller.tf()
    loop = c_tf.series(plant)
    loop.require_proper("loop L")
    if loop.num.has_delay or loop.den.has_delay:
        return _fail("dead time")
    q = loop.den + loop.num
    sig = _signals(c_tf, plant, which)
    num, pw = getattr(sig, signal), sig.power(signal)
    q0 = _at0(q)
    if pw != 1.0 or q0 == 0.0 or num.is_zero:
        return _fail("a pole at s = 0 beyond the step (or Q(0) = 0, or a zero signal)")
    p = _coarse_poles(q)
    if p is None:
        try:
            p = closed_loop_poles(q).s
        except AnalysisError:
            return _fail("no pole search")
    integer = all(float(t.order).is_integer() for t in num.terms + q.terms)
    if integer:   # a rational Q: its real negative zeros are poles too (the sheet's edge excludes them)
        p = np.concatenate([p, _negative_real_zeros(q, p)])
    with np.errstate(all="ignore"):
        dq = dq_ds(q, p)
        res = num(p) / (p * dq) if p.size else np.empty(0, complex)
    step = _at0(num) / q0
    if not np.all(np.isfinite(res)) or np.any(dq == 0):
        return _fail("a repeated or unresolved pole")
    if p.size and np.any(clustered(p, rounding_radius(q, p, dq))):   # a root cluster's residues are not determined
        return _fail("a root cluster (a multiple pole split by rounding): its residues are not determined")
    x0 = _initial_value(num, q)

    ev_nq = _evaluator(num, q)   # num and Q share log s and the powers

    def flat(s):
        a, b = ev_nq(np.asarray(s, dtype=complex))
        with np.errstate(all="ignore"):
            return a / (s * b)

    def rays(inv, row):   # the same on the Talbot grid s = inv row
        a, b = ev_nq.rays(inv, row)
        with np.errstate(all="ignore"):
            return a / (np.outer(inv, row) * b)

    F = OnRays(flat, rays)

    def talbot(t, n_nodes=32):
        return invert_with_poles(F, np.asarray(t, dtype=float), p, res, n_nodes, step_value=step)

    exact = talbot   # a rational loop switches to its exact sum of modes once Talbot has confirmed the poles

    T = float(t_final_s)
    # F_rem keeps c_inf / s at infinity (x(0+) beyond the step and the modes: the cut's total weight), which is
    # not integrable along a ray: it is taken out as c_inf / (s + sigma) (pole at -sigma, left of the rays),
    # added back as the mode c_inf e^(-sigma t)
    c_inf = 0.0 if integer else float(x0 - step - np.real(res.sum()))
    sigma = 1.0 / T
    # ---- F_rem on the rays s = x e^(+-j THETA), panels of log x, power-law tails ---------------
    t_min = 1e-9 * T
    x_lo, x_hi = 1e-6 / T, 80.0 / (C_DECAY * t_min)
    if integer:
        xk = np.zeros(0)
        tail_lo1 = tail_hi0 = 0.0
    else:
        ray = complex(math.cos(THETA), math.sin(THETA))

        def Fr(x):   # F_rem on the upper ray
            s = x.astype(complex) * ray
            with np.errstate(all="ignore"):
                v = F(s) - step / s - c_inf / (s + sigma)
                if p.size:
                    v = v - (res[None, :] / (s[:, None] - p[None, :])).sum(axis=1)
            return v

        # the low end: far enough down that the power-law tail left below x_lo is negligible (F_rem ~ s^(lam - 1)
        # for small lam is a sum of power laws whose ratio decays only like x^lam); at most to X_LO_FLOOR
        tiny = 1e-12 * max(1.0, abs(x0), abs(step))
        for _ in range(70):
            f2 = np.abs(Fr(np.array([x_lo, 10 * x_lo])))
            sl = math.log10(max(f2[1], 1e-300) / max(f2[0], 1e-300))
            if not np.all(np.isfinite(f2)) or sl <= -1.0 + 1e-6:
                return _fail("|F_rem| not integrable at an end of the rays")
            if f2[0] * x_lo / (sl + 1.0) <= tiny:
                break
            if x_lo < X_LO_FLOOR:   # lam below ~0.2: a grid this wide costs more than the dense path
                return _fail("lam too small: the ray grid would start below X_LO_FLOOR")
            x_lo *= 1e-4
        a, b = _panels(x_lo, x_hi, PANELS_PER_DECADE)
        for _ in range(6):   # split panels where the 8- and 4-point rules disagree
            y8, w8 = _gl_nodes(a, b, _GL8)
            y4, w4 = _gl_nodes(a, b, _GL4)
            k8 = np.abs(Fr(np.exp(y8).ravel())).reshape(y8.shape) * np.exp(y8)
            k4 = np.abs(Fr(np.exp(y4).ravel())).reshape(y4.shape) * np.exp(y4)
            i8, i4 = (k8 * w8).sum(axis=1), (k4 * w4).sum(axis=1)
            if not (np.all(np.isfinite(i8)) and np.all(np.isfinite(i4))):
                return _fail("F_rem not finite on the rays")
            bad = np.abs(i8 - i4) > 1e-2 * i8 + 1e-14 * float(i8.sum())
            if not bad.any():
                break
            m = 0.5 * (a + b)
            a = np.concatenate([a[~bad], a[bad], m[bad]])
            b = np.concatenate([b[~bad], m[bad], b[bad]])
        else:
            return _fail("F_rem unresolved on the rays")
        y8, w8 = _gl_nodes(a, b, _GL8)
        xk = np.exp(y8).ravel()
        fk = Fr(xk)
        wk = (w8 * np.exp(y8)).ravel()          # dx = x dy
        # power-law tails of |F_rem| beyond x_lo and x_hi, from two points a decade apart
        f_lo, f_hi = Fr(np.array([x_lo, 10 * x_lo])), Fr(np.array([x_hi / 10, x_hi]))
        k_lo, k_hi = np.abs(f_lo), np.abs(f_hi)
        if not (np.all(np.isfinite(k_lo)) and np.all(np.isfinite(k_hi))):
            return _fail("tails not finite")
        sl_lo = math.log10(max(k_lo[1], 1e-300) / max(k_lo[0], 1e-300))
        sl_hi = math.log10(max(k_hi[1], 1e-300) / max(k_hi[0], 1e-300))
        if sl_lo <= -1.0 + 1e-6 and k_lo[0] > 0 or sl_hi >= -1.0 - 1e-6 and k_hi[1] > 0:
            return _fail("|F_rem| not integrable at an end of the rays")
        lo_signed = f_lo[0] * x_lo / (sl_lo + 1.0) * ray / math.pi    # int_0^x_lo F_rem e^(j THETA) dx / pi
        tail_lo1 = k_lo[0] * x_lo ** 2 / (sl_lo + 2.0) / math.pi      # int_0^x_lo x |F_rem| / pi
        tail_hi0 = k_hi[1] * x_hi / (-sl_hi - 1.0) / math.pi         # int_x_hi^inf |F_rem| / pi
        ak = 2.0 * np.abs(fk) * wk / math.pi                         # |F_rem| dx / pi, counted twice
        xd = C_DECAY * xk                                              # |e^(s t)| = e^(-xd t)
    # ---- samples ------------------------------------------------------------------------------------
    t = _sorted_unique(np.concatenate([np.geomspace(t_min, T, N_LOG), np.linspace(0.0, T, N_LIN + 1)[1:]]))
    vals = exact(t)
    n_samples = t.size

    def cut_part(tt):   # (1/pi) Im int_0^inf F_rem(x e^(j THETA)) e^(x e^(j THETA) t) e^(j THETA) dx
        if integer or xk.size == 0:
            return np.zeros(tt.shape)
        return np.imag(np.exp(np.outer(tt, xk * ray)) @ (fk * wk * ray / math.pi) + lo_signed)

    def modal(tt):
        return step + (np.real(np.exp(np.outer(tt, p)) @ res) if p.size else 0.0) + c_inf * np.exp(-sigma * tt)

    scale = max(1.0, float(np.max(np.abs(vals))), abs(x0))
    if not np.all(np.isfinite(vals)):
        return _fail("samples not finite")
    chk = t[::3]
    if float(np.max(np.abs(modal(chk) + cut_part(chk) - vals[::3]))) > CHECK_TOL * scale:
        return _fail("the ray representation disagrees with Talbot (a missed pole?)")
    sep = min((abs(a - b) / max(abs(a), abs(b)) for i, a in enumerate(p) for b in p[i + 1:]), default=1.0)
    modes_exact = integer and sep >= 1e-3 and float(np.sum(np.abs(res))) <= 1e4 * scale
    if modes_exact:   # every pole taken out: x is the sum of its modes exactly (Talbot's remainder only adds the
        # rounding of F_rem times its weights, ~1e-10 where a slow pole has a large residue); not with nearly
        # repeated poles (huge residues that cancel: there Talbot's remainder corrects their rounding)
        def exact(tt, n_nodes=32):
            return modal(np.asarray(tt, dtype=float))

        vals = modal(t)
    ap, rp = np.abs(p), np.abs(res)
    stable = p.real <= 0.0
    w1, w2 = rp * ap, rp * ap ** 2

    def point_terms(tt):
        """Per sample: the modes' derivative weights (stable part at t, growing part at t) and the ray
        integrals int e^(-xd t) |F_rem| (x^0 and x^2), each for the interval bounds."""
        e = np.exp(np.outer(tt, p.real)) if p.size else np.zeros((tt.size, 0))
        out = [e[:, stable] @ w1[stable], e[:, ~stable] @ w1[~stable], e[:, stable] @ w2[stable],
               e[:, ~stable] @ w2[~stable]]
        if xk.size:
            ea = np.exp(-np.outer(tt, xd))
            out += [ea @ ak, ea @ (ak * xk ** 2)]
        else:
            out += [np.zeros(tt.size), np.zeros(tt.size)]
        return np.array(out)

    # every interval [a, b] between consecutive samples, t = 0 carrying the initial value x(0+)
    ts = np.concatenate([[0.0], t])
    xs = np.concatenate([[x0], vals])
    terms = point_terms(ts)

    def hi_tail_var(ta, h):
        """A bound on int_x_hi^inf (e^(-xd a) - e^(-xd b)) |F_rem| dx / pi: e^(-xd a) of the whole tail, or
        with e^(-xd a) - e^(-xd b) <= min(1, xd h) on the power law k (x / x_hi)^sl."""
        whole = np.exp(-ta * C_DECAY * x_hi) * tail_hi0
        if integer or xk.size == 0:
            return whole
        k, sl = float(k_hi[1]) / math.pi, sl_hi
        with np.errstate(all="ignore"):
            xs_ = 1.0 / (C_DECAY * np.maximum(h, 1e-300))
            r = xs_ / x_hi
            if abs(sl + 2.0) > 1e-9:
                near = C_DECAY * h * k * (xs_ ** 2 * r ** sl - x_hi ** 2) / (sl + 2.0)
            else:
                near = C_DECAY * h * k * x_hi ** 2 * np.log(r)
            far = k * xs_ * r ** sl / (-sl - 1.0)
            split = np.where(r > 1.0, near + far, tail_hi0)
        return np.minimum(whole, np.where(np.isfinite(split), split, np.inf))

    def hi_tail_2(ta):
        """int_x_hi^inf x^2 e^(-xd a) |F_rem| dx / pi on the power law k (x / x_hi)^sl, bounded by the whole
        gamma integral k x_hi^-sl Gamma(3 + sl) / (C a)^(3 + sl) (for samples closer to 0 than t_min)."""
        if integer or xk.size == 0:
            return np.zeros(ta.shape)
        e = 3.0 + sl_hi
        if e <= 0:
            return np.full(ta.shape, np.inf)
        with np.errstate(all="ignore"):
            v = np.exp(math.log(float(k_hi[1]) / math.pi) - sl_hi * math.log(x_hi) + math.lgamma(e)
                       - e * np.log(C_DECAY * ta))
        return np.where(ta > 0, v, np.inf)

    def bounds():
        ta, tb, xa, xb = ts[:-1], ts[1:], np.abs(xs[:-1]), np.abs(xs[1:])
        A, B = terms[:, :-1], terms[:, 1:]
        h = tb - ta
        m1, m2 = A[0] + B[1], A[2] + B[3]          # decaying modes at a, growing ones at b
        v1 = (m1 + abs(c_inf) * sigma) * h
        c2 = m2 + abs(c_inf) * sigma ** 2
        if xk.size:
            # |e^(s t) - e^(s b)| <= (e^(-xd t) - e^(-xd b)) / C_DECAY on the ray (|s| / |Re s| = 1 / C_DECAY)
            v1 = v1 + (A[4] - B[4] + 2.0 * (C_DECAY * h * tail_lo1 + hi_tail_var(ta, h))) / C_DECAY
            far = ta * C_DECAY * x_hi >= 2.0     # x^2 e^(-xd a) decreasing beyond x_hi
            c2 = c2 + A[5] + 2.0 * x_lo * tail_lo1 + np.minimum(np.where(
                far, 2.0 * x_hi ** 2 * np.exp(-ta * C_DECAY * x_hi) * tail_hi0, np.inf), 2.0 * hi_tail_2(ta))
        ub1 = np.minimum(xa, xb) + v1
        ub2 = np.where(ta > 0, np.maximum(xa, xb) + h * h / 8.0 * c2, np.inf)
        return np.minimum(ub1, ub2)

    def insert(tn):
        nonlocal ts, xs, terms, n_samples
        tn = _sorted_unique(tn[(tn > 0) & (tn <= T)])
        j = np.minimum(np.searchsorted(ts, tn), ts.size - 1)
        tn = tn[ts[j] != tn]   # not a sample already
        if tn.size == 0 or n_samples + tn.size > MAX_SAMPLES:
            return False
        vn = exact(tn)
        if not np.all(np.isfinite(vn)):
            return False
        n_samples += tn.size
        order = np.argsort(np.concatenate([ts, tn]), kind="stable")
        ts = np.concatenate([ts, tn])[order]
        xs = np.concatenate([xs, vn])[order]
        terms = np.concatenate([terms, point_terms(tn)], axis=1)[:, order]
        return True

    # locate the largest sample's maximum (zoom: 16 points in the bracket of its neighbours, 8.5x narrower
    # each round), then a cluster of samples around it, geometric from the spacing the second-order bound
    # needs there to the bracket: most intervals then meet the tolerance without bisection rounds
    for _ in range(ZOOM_ROUNDS):
        i = int(np.argmax(np.abs(xs)))
        lo, hi = ts[max(i - 1, 0)], ts[min(i + 1, ts.size - 1)]
        if i == 0 or hi - lo <= 1e-9 * T or not insert(np.linspace(lo, hi, ZOOM_POINTS + 2)[1:-1]):
            break
    i = int(np.argmax(np.abs(xs)))
    if 0 < i:
        tol = rel_tol * max(1.0, float(abs(xs[i])))
        c2 = float(terms[2, i] + terms[3, i] + terms[5, i]) + abs(c_inf) * sigma ** 2
        h0 = math.sqrt(8.0 * tol / max(c2, 1e-300)) / 2
        span = max(ts[i] - ts[max(i - 1, 0)], ts[min(i + 1, ts.size - 1)] - ts[i], 1e-3 * T)
        off = h0 * CLUSTER_RATIO ** np.arange(max(int(math.log(max(span / h0, 1.0)) / math.log(CLUSTER_RATIO)) + 1, 1))
        insert(np.concatenate([ts[i] + off, ts[i] - off]))
    for _ in range(MAX_ROUNDS):
        i = int(np.argmax(np.abs(xs)))
        best = float(abs(xs[i]))
        tol = rel_tol * max(1.0, best)
        ub = bounds()
        bad = np.nonzero(~(ub <= best + tol))[0]
        if bad.size == 0:
            # the samples' own accuracy: the Talbot rule against M = 24 at the largest samples (as the dense
            # path's self-check), twice their disagreement plus a 1e-12 floor, is added to the bound
            top = ts[np.argsort(-np.abs(xs))[:8]]
            top = top[top > 0]
            if modes_exact:   # the sum of modes in floating point
                err = 1e-14 * (abs(step) + float(np.sum(np.abs(res)))) + 1e-12 * scale
            else:
                err = 2.0 * float(np.max(np.abs(talbot(top) - talbot(top, 24)), initial=0.0)) + 1e-12 * scale
            if not err <= SAMPLE_ERR_TOL * max(1.0, best):
                return _fail("the samples' error estimate exceeds SAMPLE_ERR_TOL (near-coincident poles with large "
                             "residues)")
            return Peak(float(max(best, float(np.max(ub))) + err), best, float(ts[i]), n_samples + 2 * top.size,
                        "certified peak: exact samples, bounds from the modes and the branch cut")
        # new samples: the midpoints of the intervals that fail; next to t = 0 (where x may move like t^lam,
        # lam small) a point 1000x closer to 0 instead
        mids = 0.5 * (ts[bad] + ts[bad + 1])
        mids[bad == 0] = 1e-3 * ts[1]
        if not insert(mids):
            return _fail("sample budget or no new sample")
    return _fail("bisection rounds exhausted")


def certified_peak(plant: FractionalTF, controller: FOPID, which: str, t_final_s: float,
                   signal: str = "u") -> float | None:
    """:func:`reference_peak`'s value, or None where it does not apply or cannot be formed (the caller then
    takes the peak from the dense reference response)."""
    from autotune.errors import AutotuneError

    try:
        pk = reference_peak(plant, controller, which, t_final_s, signal)
    except (AutotuneError, ArithmeticError):
        return _fail("an analysis error")
    return None if pk is None else pk.value
