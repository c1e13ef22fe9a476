"""Derivative action ``Kd s^mu / (tf s + 1)`` in the stepping mode.

The loop's output sees the derivative through the plant: ``y = G (u_PI + d) + M e + dout`` with
``M = Kd s^mu G / (tf s + 1)``. M is a block like the plant (integer-order: exact kernels from matrix
exponentials, with its dead time; fractional: from its inverse Laplace transform), proper whenever the plant's
roll-off covers the derivative (relative degree beta >= mu without a filter, >= mu - 1 with one). The
convolution equations of e keep their lower-triangular Toeplitz form, M's kernels added to the loop's: the
output y is as exact as the rest of the stepping (first-order hold of e), whatever mu, filter or dead time.

The controller output's derivative part ``w = Kd s^mu/(tf s + 1) e`` is computed from the samples of e
(:func:`derivative_output`):

- filtered, ``mu <= 1``: the exact first-order-hold kernels of the proper block ``s^mu/(tf s + 1)``
  (matrix exponentials for mu = 0, 1, its inverse Laplace transform otherwise); ``1 < mu <= 2`` as
  ``(s^a - s^a/(tf s + 1)) / tf`` with ``a = mu - 1``, the first part an ideal derivative of order a;
- ideal, ``0 < mu < 1``: the first-order-hold kernels of ``s^mu`` (its ramp response ``t^(1-mu)/Gamma(2-mu)``
  vanishes at 0, so they exist);
- ideal, ``1 <= mu <= 2``: the derivative of a piecewise-linear signal does not exist at its knots, so the
  samples are second differences of ``I^(2-mu)`` of ``e - e(0)`` (central; second order one-sided at the
  first and the last sample), plus the exact ``e(0) t^-mu / Gamma(1 - mu)`` of the jump (0 for mu = 1, 2: an impulse).

A jump of e at t = 0 (a setpoint or output step) under an improper controller (an ideal derivative with
mu > 0, a filtered one with mu > 1) gives u an impulse or a ``t^-a`` singularity at t = 0+: u(0) is reported
as +-inf (:func:`kick_sign`), the samples from t = h on are finite.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.special import rgamma
from autotune.errors import AnalysisError
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF


#: how a response says that u is unbounded at t = 0+ (its u[0] is +-inf)
KICK_NOTE = ("u is unbounded at t = 0+ (the step reaches an improper derivative: an impulse or a t^-a "
             "singularity; add a derivative filter tf_s): u(0) is reported as inf, the samples from t = dt on "
             "are finite")


def loop_derivative_block(plant: FractionalTF, controller: FOPID) -> FractionalTF:
    """``M = Kd s^mu G / (tf s + 1)``, checked proper (else AnalysisError naming the orders)."""
    c = controller
    m = c.derivative().series(plant)
    if not m.is_proper:
        beta = plant.relative_degree
        raise AnalysisError(
            f"the stepping mode needs the plant's roll-off to cover the derivative: Kd s^{c.mu:g}"
            + (f"/({c.tf_s:g} s + 1)" if c.tf_s else "") + f" on a plant of relative degree {beta:g} makes "
            f"Kd s^mu G improper (order {-m.relative_degree:g} above proper); "
            + ("use mu <= beta + 1" if c.tf_s else "add a derivative filter (tf_s > 0) or use mu <= beta")
            + ", or method='reference'")
    return m


def loop_derivative_kernels(plant: FractionalTF, controller: FOPID, h: float, n: int,
                            kernel_samples: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(k, kappa0 - k)`` of M on n + 1 samples (the plant's convention, :func:`stepping.plant_kernels`)."""
    from autotune.analysis.stepping import plant_kernels

    m = loop_derivative_block(plant, controller)
    if kernel_samples is not None and kernel_samples > n:
        k, kappa0 = (x[: n + 1] for x in plant_kernels(m, h, kernel_samples))
    else:
        k, kappa0 = plant_kernels(m, h, n)
    return k, kappa0 - k


def _apply(k: np.ndarray, kappa0: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A block's first-order-hold output ``kappa0_n x_0 + sum_{j >= 1} k_(n-j) x_j`` at every sample."""
    from autotune.analysis.stepping import _conv

    n = len(x)
    out = _conv(k, x, n) if n > 256 else np.convolve(k[:n], x)[:n]
    return out + (kappa0[:n] - k[:n]) * x[0]


def _fractional_power_kernels(a: float, h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(k, kappa0)`` of ``s^a`` for ``-2 < a < 1`` (a < 0: the fractional integral; 0 < a < 1: the
    derivative, whose ramp response vanishes at 0); kappa0[0] of a derivative is its unbounded step response."""
    from autotune.analysis.stepping import fractional_integral_kernels

    return fractional_integral_kernels(-a, h, n)


def _filtered_power_kernels(a: float, tf: float, h: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(k, kappa0)`` of ``s^a / (tf s + 1)``, 0 <= a <= 1: the proper block's exact kernels (matrix
    exponentials for a = 0, 1; its inverse Laplace transform otherwise)."""
    from autotune.analysis.stepping import plant_kernels

    return plant_kernels(FractionalTF.from_terms([(1.0, a)], [(tf, 1.0), (1.0, 0.0)]), h, n)


def derivative_kernels(controller: FOPID, h: float, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """``(k, kappa0)`` of ``s^mu / (tf s + 1)`` (without Kd) where its first-order-hold kernels exist: filtered
    with mu < 2 (``(s^a - s^a/(tf s + 1)) / tf``, a = mu - 1, above mu = 1), ideal with mu < 1; else None (an
    ideal derivative of order >= 1 of a piecewise-linear signal does not exist at its knots). kappa0[0] is
    not used where the step response is unbounded (:func:`kick_sign`)."""
    c = controller
    if not c.tf_s:
        if c.mu >= 1.0:
            return None
        return _fractional_power_kernels(c.mu, h, n) if c.mu else (np.eye(1, n + 1)[0], np.eye(1, n + 1)[0])
    if c.mu <= 1.0:
        return _filtered_power_kernels(c.mu, c.tf_s, h, n)
    a = c.mu - 1.0
    if a >= 1.0:
        return None
    ki, ci = _fractional_power_kernels(a, h, n)
    kf, cf = _filtered_power_kernels(a, c.tf_s, h, n)
    return (ki - kf) / c.tf_s, (ci - cf) / c.tf_s


def improper_derivative(controller: FOPID) -> bool:
    """Whether ``Kd s^mu/(tf s + 1)`` grows without bound at high frequency (ideal with mu > 0, filtered with
    mu > 1): a jump of e then makes u unbounded at the jump."""
    c = controller
    return bool(c.kd) and c.mu > 0.0 and not (c.tf_s and c.mu <= 1.0)


def kick_sign(controller: FOPID, e0: float) -> float:
    """The sign of u's singularity at t = 0+ (+1 or -1), or 0 when u(0+) is finite: the error jumps
    (``e0 != 0``) into an improper derivative (:func:`improper_derivative`)."""
    c = controller
    if e0 == 0.0 or not improper_derivative(c):
        return 0.0
    a = c.mu - 1.0 if c.tf_s else c.mu    # the order of the ideal derivative that meets the jump
    lead = c.kd * e0 / (c.tf_s if c.tf_s else 1.0)
    if a == 1.0 or a == 2.0 or a == 0.0:  # an impulse (or its derivative): positive area first
        return math.copysign(1.0, lead)
    return math.copysign(1.0, lead * rgamma(1.0 - a))   # lead t^-a / Gamma(1 - a) as t -> 0+


def u_unbounded_at_start(plant: FractionalTF, controller: FOPID, which: str) -> bool:
    """Whether a unit step ``which`` makes u unbounded at t = 0+: the derivative is improper (ideal with mu > 0,
    filtered with mu > 1) and e jumps (a setpoint or output step: e(0+) = 1/(1 + L(inf)); a load step only
    through a biproper plant)."""
    if not improper_derivative(controller):
        return False
    return which != "load" or abs(plant.relative_degree) < 1e-12


def _ideal(mu: float, x: np.ndarray, h: float) -> np.ndarray:
    """``s^mu x`` of samples x (x[0] the value at 0+, zero before) for 1 <= mu <= 2, by second differences
    (see the module notes); the sample at t = 0 is left finite here (the caller marks a kick)."""
    n = len(x) - 1
    x0 = float(x[0])
    rest = x - x0
    if mu < 2.0:
        k, kappa0 = _fractional_power_kernels(mu - 2.0, h, n)   # I^(2 - mu), exact for the piecewise-linear rest
        j = _apply(k, kappa0, rest)
    else:
        j = rest
    out = np.empty(n + 1)
    padded = np.concatenate([[0.0], j])          # J = 0 for t <= 0 (rest(0) = 0)
    out[: n] = (padded[2:] - 2.0 * padded[1:-1] + padded[:-2]) / (h * h)
    if n >= 3:   # the first and the last sample: the second-order one-sided second differences
        out[0] = (2.0 * j[0] - 5.0 * j[1] + 4.0 * j[2] - j[3]) / (h * h)
        out[n] = (2.0 * j[n] - 5.0 * j[n - 1] + 4.0 * j[n - 2] - j[n - 3]) / (h * h)
    else:
        out[n] = out[n - 1] if n else 0.0
    if x0 and mu < 2.0:
        t = np.arange(1, n + 1) * h
        out[1:] += x0 * t ** (-mu) * rgamma(1.0 - mu)
    return out


def derivative_output(controller: FOPID, e: np.ndarray, h: float) -> np.ndarray:
    """``w = Kd s^mu / (tf s + 1) e`` at the samples of e (the module notes say how); ``w[0] = +-inf`` when
    :func:`kick_sign` says u is unbounded at t = 0+."""
    c = controller
    e = np.asarray(e, dtype=float)
    kern = derivative_kernels(c, h, len(e) - 1)
    if kern is not None:
        w = _apply(*kern, e)
    elif not c.tf_s:
        w = _ideal(c.mu, e, h)
    else:   # mu = 2 filtered: (s e - s/(tf s + 1) e) / tf
        w = (_ideal(1.0, e, h) - _apply(*_filtered_power_kernels(1.0, c.tf_s, h, len(e) - 1), e)) / c.tf_s
    w = c.kd * w
    sign = kick_sign(c, float(e[0]))
    if sign:
        w[0] = math.copysign(math.inf, sign)
    return w


__all__ = ["KICK_NOTE", "derivative_kernels", "derivative_output", "improper_derivative", "kick_sign",
           "loop_derivative_block",
           "loop_derivative_kernels", "u_unbounded_at_start"]
