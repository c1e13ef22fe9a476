"""The few special functions the tune path needs, on scalars, from the math module: the reciprocal gamma
function and generalised binomial coefficients (``scipy.special`` costs ~0.2 s of a fresh process to import,
for values math gives to rounding)."""

from __future__ import annotations

import math


def rgamma(x: float) -> float:
    """``1 / Gamma(x)``: 0 at the poles of Gamma (0, -1, -2, ...), as ``scipy.special.rgamma``."""
    x = float(x)
    if x <= 0 and x == math.floor(x):
        return 0.0
    if x > 171.7:   # Gamma overflows; 1/Gamma underflows to 0
        return 0.0
    if abs(x) < 1e-300:   # Gamma(x) ~ 1/x overflows: 1/Gamma(x) = x (1 + 0.5772 x + ...) = x in double
        return x
    return 1.0 / math.gamma(x)


def binom(a: float, k: int) -> float:
    """The generalised binomial coefficient ``a (a - 1) ... (a - k + 1) / k!`` for a real ``a`` and an integer
    ``k >= 0`` (the product: exact to a few roundings for the small k of the stepping's series)."""
    if k < 0:
        return 0.0
    out = 1.0
    for i in range(k):
        out *= (a - i) / (i + 1)
    return out


def even_binoms(a: float, n: int) -> list[float]:
    """``[binom(a, 0), binom(a, 2), ..., binom(a, 2 n)]``: the running product of :func:`binom` read at its even
    steps (the same operations in the same order: the same bits, one pass instead of n)."""
    out, acc = [1.0], 1.0
    for i in range(2 * n):
        acc *= (a - i) / (i + 1)
        if i % 2:
            out.append(acc)
    return out


__all__ = ["rgamma", "binom", "even_binoms"]
