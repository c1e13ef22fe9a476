"""Exponential weighting of the stepping scheme on unstable loops (:func:`autotune.analysis.stepping.stepping_linear`).

An unstable loop's response grows like e^{rate t}; the FFT products of the stepping scheme err by ~1e-16 of the
largest (latest) sample everywhere, which swamps the early samples. Every sequence weighted by e^{-sigma t}
(convolutions commute with it) keeps the weighted solution O(1); sigma is fitted from the solution itself
(bounded passes), and moved halfway to the plant kernels' rate when an open-loop unstable plant's kernels
outgrow the loop. The caller's rounding bound has the last word.
"""

from __future__ import annotations

import math

import numpy as np


def input_scale(r, d, dout) -> float:
    """The inputs' scale: their largest magnitude (1e-300 for none)."""
    return max(float(np.max(np.abs(r))), float(np.max(np.abs(d))), float(np.max(np.abs(dout))), 1e-300)


def grows(y, u, r, d, dout, scale: float | None = None) -> bool:
    """Not finite, or the last quarter above 1e6 times the inputs' scale (:func:`input_scale`, unless given): the
    loop is unstable."""
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
        return True
    q = max(len(y) // 4, 1)
    if scale is None:
        scale = input_scale(r, d, dout)
    return max(float(np.max(np.abs(y[-q:]))), float(np.max(np.abs(u[-q:])))) > 1e6 * scale


def weighted_solve(solve, kg, cg, kc, cc, kp, ki, r, d, dout, h):
    """Solve (``solve``: the linear stepping solver, with a weight argument) with the weight ``e^{-sigma t}``, sigma found from the solution itself (at most 6 passes):
    from the largest finite prefix, then raised until the weighted solution stays below 1e3 of the inputs
    and lowered while it decays (measured above its rounding floor: sigma should match the growth rate); then,
    if the plant's kernels grow faster than the loop, moved halfway to their rate (one more pass)."""
    n = len(r) - 1
    t = np.arange(n + 1) * h
    scale = input_scale(r, d, dout)
    m = n
    while True:   # a finite prefix (the scheme is causal: a prefix solves the first samples)
        yp, up, _ = solve(kg[:m + 1], cg[:m + 1], kc[:m + 1], cc[:m + 1], kp, ki, r[:m + 1], d[:m + 1],
                                  dout[:m + 1], None)
        if (np.all(np.isfinite(yp)) and np.all(np.isfinite(up))) or m <= 8:
            break
        m //= 8
    peak = max(float(np.max(np.abs(yp))), float(np.max(np.abs(up))), scale) if np.all(np.isfinite(yp)) else 1e300
    sigma = max(math.log(peak / scale), 0.0) / max(t[m], h) + 1.0 / max(t[-1], h)
    for _ in range(6):
        with np.errstate(under="ignore"):
            weight = np.exp(-sigma * t)
        yw, uw, ew = solve(kg, cg, kc, cc, kp, ki, r, d, dout, weight)
        top = max(float(np.max(np.abs(yw))), float(np.max(np.abs(uw)))) if np.all(np.isfinite(yw)) else math.inf
        if not top <= 1e3 * scale:    # still growing: raise sigma
            sigma += (math.log(top / scale) if math.isfinite(top) else 700.0) / max(t[-1], h)
            continue
        # decaying too fast (sigma above the growth rate loses e^{(sigma - rate) T} to rounding): refit the
        # rate from the weighted envelope where it is resolved. A weighted solution that decays into the
        # rounding floor (~eps of its peak) is flat there, so the rate is measured from its peak down to
        # 1e-8 of it (or over the second half when it never gets there)
        drop = decay_rate(np.maximum(np.abs(yw), np.abs(uw)), t, h)
        if drop * t[-1] > 2.0:
            sigma = max(sigma - drop, 0.0)
            continue
        break
    rate = sigma   # the loop's growth rate, to ~2 / T
    kernel_rate = growth_rate(np.abs(kg), t, h)
    if kernel_rate > rate + 4.0 / max(t[-1], h):
        # kernels growing faster than the loop (an open-loop unstable plant): with sigma = rate they still grow
        # by e^{(a - rate) T} and their products' rounding swamps the early samples; with sigma = a the
        # weighted solution decays by as much and the late samples are lost. Halfway both lose only
        # e^{(a - rate) T / 2} (the _rounding bound checks the result)
        sigma = 0.5 * (rate + kernel_rate)
        with np.errstate(under="ignore"):
            weight = np.exp(-sigma * t)
        yw, uw, ew = solve(kg, cg, kc, cc, kp, ki, r, d, dout, weight)
    with np.errstate(over="ignore", invalid="ignore"):
        grow = np.exp(sigma * t)
        return yw * grow, uw * grow, ew * grow, sigma


def decay_rate(x: np.ndarray, t: np.ndarray, h: float) -> float:
    """The decay rate of ``x``'s envelope (max over [t, T]) from its peak to where it falls to 1e-8 of the peak
    (the part above the rounding floor), or over the second half if it never falls that far; 0 if it grows."""
    env = np.maximum.accumulate(x[::-1])[::-1]          # non-increasing
    p = int(np.argmax(x))
    top = float(x[p])
    if not top > 0.0:
        return 0.0
    below = np.nonzero(env[p:] < 1e-8 * top)[0]
    if below.size:
        j = p + int(below[0])
        return math.log(top / env[j]) / max(t[j] - t[p], h)
    half = len(x) // 2
    if env[half] > 0 and env[-1] > 0:
        return math.log(env[half] / env[-1]) / max(t[-1] - t[half], h)
    return 0.0


def growth_rate(x: np.ndarray, t: np.ndarray, h: float) -> float:
    """The growth rate of ``x``'s running maximum over the second half of the grid (<= 0: not growing)."""
    env = np.maximum.accumulate(x)
    half = len(x) // 2
    if not (env[half] > 0 and half < len(x) - 1):
        return 0.0
    return math.log(env[-1] / env[half]) / max(t[-1] - t[half], h)
