"""Numerical inverse Laplace transform for the reference time responses.

Fixed Talbot contour (Abate & Valko 2004): for each t, ``r = 2M/(5t)``,
``s(theta) = r theta (cot theta + j)``, ``theta in (-pi, pi)``, M nodes. The contour
wraps around the negative real axis, so the branch cut of ``s**a`` (principal
branch) lies inside it. A closed-loop pole that the contour does not enclose would
make the answer wrong; instead of hoping, every known pole p is subtracted as
``res / (s - p)`` before inversion and added back exactly as ``res * e^(p t)``; a pole at s = 0
of higher order (:func:`origin_part`) as ``c_n / s^n``, added back as ``c_n t^(n-1) / (n-1)!``.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from autotune.errors import AnalysisError

if TYPE_CHECKING:
    from autotune.models.quasipolynomial import QuasiPolynomial


class OnRays:
    """A transform ``F(s)`` (``flat``: values at an array of s) with a fast evaluation on the Talbot grid
    ``s = inv_t[:, None] * row[None, :]`` (``rays(inv_t, row)``, shape ``(len(inv_t), len(row))``; see
    :meth:`QuasiPolynomial.on_rays`). :func:`talbot` and :func:`invert_with_poles` use ``rays`` when F has it."""

    def __init__(self, flat: Callable[[np.ndarray], np.ndarray], rays: Callable[[np.ndarray, np.ndarray], np.ndarray]):
        self.flat, self.rays = flat, rays

    def __call__(self, s):
        return self.flat(s)


def talbot(F: Callable[[np.ndarray], np.ndarray], t_s, n_nodes: int = 32, chunk: int = 2048,
           avoid=None) -> np.ndarray:
    """``f(t) = L^-1[F](t)`` for ``t > 0`` by the fixed Talbot method (vectorized over t, in chunks
    of ``chunk`` times so the memory stays a few MB whatever the number of samples; an :class:`OnRays` F is
    evaluated on the grid's rays).

    ``avoid``: points (the poles :func:`invert_with_poles` subtracted) that no node may come near: where the
    contour of a t passes within NODE_CLEARANCE of one, that t takes the contour of a slightly larger or
    smaller time (:func:`_contour_times`). The subtracted form ``F - res/(s - p)`` cancels there: the contour
    of t = 12.8/p (M = 32) has its real node on a real pole p > 0, and the sample was NaN on the node, 170x off
    1e-10 beside it (the unstable loop 0.5/(s - 1), p = 0.5, t = 25.6 s)."""
    t = np.asarray(t_s, dtype=float)
    if np.any(t <= 0):
        raise AnalysisError("talbot: t must be > 0")
    out = np.empty(t.shape)
    flat_t, flat_out = t.ravel(), out.reshape(-1)
    for lo in range(0, flat_t.size, chunk):
        tc = flat_t[lo:lo + chunk]
        x = tc if avoid is None else _contour_times(tc, np.asarray(avoid, dtype=complex), n_nodes)
        inv, row_s, row_w = talbot_rays(x, n_nodes)
        w = inv[:, None] * row_w[None, :]
        if x is not tc:   # the contour of time x at time t: the weights' e^(t s) is e^(row (t/x)), not e^row
            w = w * np.exp((tc * inv - 1.0)[:, None] * row_s[None, :])
        if isinstance(F, OnRays):
            vals = F.rays(inv, row_s)
        else:
            s = inv[:, None] * row_s[None, :]
            vals = F(s.ravel()).reshape(s.shape)
        flat_out[lo:lo + chunk] = np.real(np.sum(w * vals, axis=1))
    return out


#: a node of the contour of t is too close to a subtracted pole p within this fraction of |p| (measured on
#: 0.5/(s - 1): 170x off at 1e-10, 1.7 % at 1e-8, ~1e-12 from 1e-6 on)
NODE_CLEARANCE = 1e-4
#: the relative shifts of the contour's time tried, in order, for a t whose own contour is too close
CONTOUR_SHIFTS = (1e-2, -1e-2, 2e-2, -2e-2)


def _contour_times(t: np.ndarray, poles: np.ndarray, n_nodes: int) -> np.ndarray:
    """The time whose contour each t takes: t itself, unless a node ``row_k / t`` lies within NODE_CLEARANCE of a
    pole p: then ``t (1 + eta)`` for the first eta of CONTOUR_SHIFTS that is clear (``t`` itself returned when
    every t is clear). Node k meets p at ``t = z = row_k / p`` when z is real and positive: ``|row_k / x - p| <=
    c |p|`` is ``|z - x| <= c x``."""
    p = poles[np.abs(poles) > 0]
    if p.size == 0:
        return t
    row, _ = _talbot_row(int(n_nodes))
    z = (row[None, :] / p[:, None]).ravel()
    z = z[(z.real > 0) & (np.abs(z.imag) <= 2.0 * NODE_CLEARANCE * z.real)]
    if z.size == 0:
        return t

    def near(x):
        return np.any(np.abs(z[None, :] - x[:, None]) <= NODE_CLEARANCE * x[:, None], axis=1)

    bad = near(t)
    if not bad.any():
        return t
    x = t.copy()
    for eta in CONTOUR_SHIFTS:
        idx = np.nonzero(bad)[0]
        if idx.size == 0:
            break
        trial = t[idx] * (1.0 + eta)
        ok = ~near(trial)
        x[idx[ok]] = trial[ok]
        bad[idx[ok]] = False
    if bad.any():   # poles at relative spacings of the shifts themselves: no contour found clear
        raise AnalysisError(f"no Talbot contour near t = {float(t[np.argmax(bad)]):.6g} s keeps its nodes clear of "
                            "the closed-loop poles")
    return x


def talbot_rays(x_s: np.ndarray, n_nodes: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(1/x, x s_k, x w_k)``: the fixed Talbot rule's nodes as rays, ``s = (1/x)[:, None] * row[None, :]`` (for
    :meth:`QuasiPolynomial.on_rays`), and the weights' row: the contour's radius is ``r = 2M/(5x)``, so ``x s_k``
    and ``x w_k`` do not depend on x (:func:`_talbot_row`, per M)."""
    row_s, row_w = _talbot_row(int(n_nodes))
    return 1.0 / np.asarray(x_s, dtype=float), row_s, row_w


@functools.lru_cache(maxsize=8)
def _talbot_row(M: int) -> tuple[np.ndarray, np.ndarray]:
    """``x s_k`` and ``x w_k`` of the fixed Talbot rule with M nodes (read-only)."""
    k = np.arange(1, M)
    theta = k * math.pi / M
    cot = np.cos(theta) / np.sin(theta)
    sigma = theta + (theta * cot - 1.0) * cot
    r = 2.0 * M / 5.0                      # r x
    s = np.empty(M, dtype=complex)
    w = np.empty(M, dtype=complex)
    s[0] = r
    w[0] = 0.5 * math.exp(r)
    s[1:] = r * theta * (cot + 1j)
    w[1:] = np.exp(s[1:]) * (1.0 + 1j * sigma)
    w *= r / M
    s.setflags(write=False)
    w.setflags(write=False)
    return s, w


def talbot_encloses(p: np.ndarray, x_max_s: float, n_nodes: int, margin: float = 0.7) -> bool:
    """Whether every point p lies inside the Talbot contour of every ``x <= x_max_s`` (the contour
    ``r theta (cot theta + j)``, ``r = 2M/(5x)``, shrinks as x grows), with p scaled by ``1/margin``."""
    p = np.asarray(p, dtype=complex).ravel()
    if p.size == 0:
        return True
    u = p / margin * (5.0 * x_max_s / (2.0 * n_nodes))
    theta = np.abs(u.imag)
    if np.any(theta >= math.pi):
        return False
    with np.errstate(divide="ignore", invalid="ignore"):
        edge = np.where(theta > 0, theta / np.tan(theta), 1.0)
    return bool(np.all(u.real < edge))


def invert_with_poles(F, t_s, poles, residues, n_nodes: int = 32, step_value: float | None = None) -> np.ndarray:
    """Inverse transform of F with its known simple poles (and a step ``c/s``) taken out exactly.

    ``F_rem(s) = F(s) - sum res/(s - p) - c/s`` is inverted by Talbot and
    ``sum res e^(p t) + c`` added back. ``f(0)`` is the initial value ``lim sF(s)`` = 0
    for strictly proper responses (given by the caller through t = 0 being skipped).
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(poles, dtype=complex)
    res = np.asarray(residues, dtype=complex)
    c = 0.0 if step_value is None else float(step_value)

    def rem(s):
        out = F(s)
        if p.size:
            out = out - (res[None, :] / (s[:, None] - p[None, :])).sum(axis=1)
        if c:
            out = out - c / s
        return out

    if isinstance(F, OnRays):
        def rem_rays(inv, row):
            s = inv[:, None] * row[None, :]
            out = F.rays(inv, row)
            if p.size:
                poles = np.zeros(s.shape, dtype=complex)
                for pk, rk in zip(p, res):
                    poles += rk / (s - pk)
                out = out - poles
            if c:
                out = out - c / s
            return out

        rem = OnRays(rem, rem_rays)

    out = np.zeros(t.shape)
    pos = t > 0
    if np.any(pos):
        tp = t[pos]
        modal = np.real((res[None, :] * np.exp(np.outer(tp, p))).sum(axis=1)) if p.size else 0.0
        out[pos] = talbot(rem, tp, n_nodes, avoid=p) + modal + c
    return out


def de_hoog(F: Callable[[np.ndarray], np.ndarray], t_s, period_scale: float = 2.0, n_terms: int = 30,
            tol: float = 1e-12) -> np.ndarray:
    """``f(t)`` for ``t > 0`` by de Hoog, Knight & Stokes (1982): the Bromwich line
    ``Re s = gamma`` sampled at ``gamma + j k pi / T`` (k = 0..2M), accelerated by the
    quotient-difference continued fraction. Valid with dead time (``|e^{-s tau}| <= 1`` on
    the line, unlike on a Talbot contour). Times are processed by octaves ``[a, 2a]``
    with ``T = period_scale * 2a`` and ``gamma = -ln(tol)/(2T)`` (all singularities of F must
    lie in Re s < 0 up to a step pole at 0); measured ~2e-11 on the seed loop.
    """
    t = np.asarray(t_s, dtype=float)
    if np.any(t <= 0):
        raise AnalysisError("de_hoog: t must be > 0")
    out = np.empty(t.shape)
    edge = float(t.min())
    while edge <= t.max():
        m = (t >= edge) & (t < 2 * edge) if 2 * edge <= t.max() else (t >= edge)
        if np.any(m):
            T = period_scale * 2 * edge
            out[m] = _de_hoog_window(F, t[m], T, -math.log(tol) / (2 * T), n_terms)
        edge *= 2
    return out


def _de_hoog_window(F, t: np.ndarray, T: float, gamma: float, M: int) -> np.ndarray:
    a = np.asarray(F(gamma + 1j * math.pi * np.arange(2 * M + 1) / T), dtype=complex)
    a[0] = a[0] / 2
    if not np.all(np.isfinite(a)) or np.any(a == 0):
        raise AnalysisError("de_hoog: the transform is zero or not finite on the Bromwich line")
    e = np.zeros((2 * M + 1, M + 1), dtype=complex)
    q = np.zeros((2 * M, M + 1), dtype=complex)
    q[:, 1] = a[1:] / a[:-1]
    for r in range(1, M + 1):  # rhombus rules of the quotient-difference table
        mr = 2 * (M - r) + 1
        e[:mr, r] = q[1:mr + 1, r] - q[:mr, r] + e[1:mr + 1, r - 1]
        if r < M:
            mq = 2 * (M - r)
            q[:mq, r + 1] = q[1:mq + 1, r] * e[1:mq + 1, r] / e[:mq, r]
    d = np.empty(2 * M + 1, dtype=complex)
    d[0] = a[0]
    d[1::2] = -q[0, 1:M + 1]
    d[2::2] = -e[0, 1:M + 1]
    z = np.exp(1j * math.pi * t / T)
    A0, A1 = np.zeros_like(z), np.full_like(z, d[0])
    B0, B1 = np.ones_like(z), np.ones_like(z)
    for i in range(1, 2 * M):
        A0, A1 = A1, A1 + d[i] * A0 * z
        B0, B1 = B1, B1 + d[i] * B0 * z
    brem = (1 + (d[2 * M - 1] - d[2 * M]) * z) / 2   # the improved remainder
    rem = -brem * (1 - np.sqrt(1 + d[2 * M] * z / brem**2))
    return np.exp(gamma * t) / T * np.real((A1 + rem * A0) / (B1 + rem * B0))


#: at most this many exponents in the expansion of ``num / Q`` at s = 0 (the pole there is taken out
#: exactly); counted before the coefficients are computed
MAX_ORIGIN_TERMS = 4000


def origin_part(num: QuasiPolynomial, q: QuasiPolynomial, pw: float) -> list[float]:
    """``[c_1, ..., c_n]`` (n = floor(pw)): the coefficients of ``s^-m`` in ``num / (s^pw Q)`` at s = 0
    (delay-free, ``Q(0) != 0``), from the generalized power series of ``num / Q``: the coefficient of
    ``s^(pw - m)``. ``pw = 1``: the step ``num(0)/Q(0)``. The series' exponents are the sums of num's
    orders and Q's positive orders below ``pw - 1``; more than ``MAX_ORIGIN_TERMS`` is refused."""
    n_max = int(math.floor(pw + 1e-12))
    q0 = sum(t.coef for t in q.terms if t.order == 0.0)
    if pw == 1.0:
        return [sum(t.coef for t in num.terms if t.order == 0.0) / q0]
    top = pw - 1.0 + 1e-9
    steps = sorted({t.order for t in q.terms if t.order > 0.0})
    key = lambda x: round(x, 9)   # noqa: E731 - exponents equal to 1e-9 are one exponent
    exps = {0.0: 0.0}
    frontier = [0.0]
    while frontier:
        nxt = []
        for e in frontier:
            for b in steps:
                x = e + b
                if x <= top and key(x) not in exps:
                    exps[key(x)] = x
                    nxt.append(x)
                    if len(exps) > MAX_ORIGIN_TERMS:
                        raise AnalysisError(
                            f"the step response's pole at s = 0 (order {pw:g}, a pole of C or G at s = 0 cancelled "
                            f"in L) needs more than {MAX_ORIGIN_TERMS} terms of Q's expansion there (orders down "
                            f"to {steps[0]:g}); use method='stepping'")
        frontier = nxt
    inv = {}   # the series of 1/Q: S_0 = 1/q0, S_x = -(1/q0) sum_b q_b S_(x - b)
    qb = [(t.order, t.coef) for t in q.terms if t.order > 0.0]
    for x in sorted(exps.values()):
        if x == 0.0:
            inv[0.0] = 1.0 / q0
            continue
        inv[key(x)] = -sum(c * inv.get(key(x - b), 0.0) for b, c in qb if x - b > -1e-9) / q0
    out = []
    for m in range(1, n_max + 1):
        x = pw - m
        out.append(sum(t.coef * inv.get(key(x - t.order), 0.0) for t in num.terms if x - t.order > -1e-9))
    return out
