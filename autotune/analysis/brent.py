"""Brent's bracketed root finder in plain Python: the iteration of ``scipy.optimize.brentq``.

The same algorithm, step for step, as scipy's C ``brentq`` (Brent 1973, as in scipy's
``Zeros/brentq.c``): given the same function, bracket and tolerances it visits the same points and
returns the same root, to the bit (a test checks it). What it saves is the call overhead per
function evaluation (scipy wraps each call in a Python check for NaN), which dominates when the
function is a sum of a handful of exponentials evaluated a few times per root, as in the exact
crossover and axis-root searches (:mod:`autotune.analysis.expsum`).
"""

from __future__ import annotations

import math

#: ``scipy.optimize.brentq``'s smallest allowed rtol (4 machine epsilons)
MIN_RTOL = 4 * 2.0 ** -52


def brent_root(f, a: float, b: float, xtol: float = 2e-12, rtol: float = 8.881784197001252e-16,
               maxiter: int = 100) -> float:
    """A root of ``f`` in ``[a, b]`` (``f(a)``, ``f(b)`` of opposite signs) to ``xtol + rtol |x|``.

    Raises ValueError for a bracket without a sign change, a NaN value of ``f`` or bad tolerances,
    RuntimeError when ``maxiter`` iterations do not converge (scipy's ``brentq`` does the same).
    """
    if not xtol > 0:
        raise ValueError(f"xtol too small ({xtol:g} <= 0)")
    if not rtol >= MIN_RTOL:
        raise ValueError(f"rtol too small ({rtol:g} < {MIN_RTOL:g})")
    xpre, xcur = float(a), float(b)
    fpre, fcur = _value(f, xpre), _value(f, xcur)
    if fpre == 0:
        return xpre
    if fcur == 0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise ValueError("f(a) and f(b) must have different signs")
    xblk = fblk = spre = scur = 0.0
    for _ in range(maxiter):
        if fpre != 0 and fcur != 0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # extrapolate (inverse quadratic)
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):  # a good short step
                spre, scur = scur, stry
            else:
                spre = scur = sbis
        else:
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = _value(f, xcur)
    raise RuntimeError(f"Brent's method did not converge in {maxiter} iterations")


def _value(f, x: float) -> float:
    v = f(x)
    if v != v:
        raise ValueError(f"the function value is NaN at x = {x!r}")
    return v


__all__ = ["brent_root"]
