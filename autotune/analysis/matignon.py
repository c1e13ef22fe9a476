"""Matignon's theorem: the stability cross-check for commensurate, delay-free characteristic functions.

With ``w = s**(1/m)`` the quasi-polynomial Q becomes a polynomial P(w); the closed loop is stable iff
every root has ``|arg w| > pi/(2m)``. Used as an independent check of the argument-principle count
(:mod:`autotune.analysis.stability`), where the orders are commensurate with a small denominator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from autotune.analysis.frequency import needs_cells
from autotune.errors import AnalysisError, ModelError
from autotune.models.quasipolynomial import QuasiPolynomial


@dataclass(frozen=True)
class MatignonResult:
    """Matignon's test on ``P(w) = Q(s)``, ``w = s**(1/m)``; stable iff all ``|arg w| > pi/(2m)``."""

    m: int
    coefficients: tuple[float, ...]  # highest power of w first
    roots_w: tuple[complex, ...]
    min_abs_arg_rad: float
    threshold_rad: float
    rhp_poles: int
    stable: bool
    poles_s: tuple[complex, ...]  # the roots on the principal sheet, |arg w| < pi/m, mapped to s

    @property
    def base_order(self) -> float:
        return 1.0 / self.m


def commensurate_m(orders, max_denominator: int = 100) -> int | None:
    """Smallest m with every order * m an integer (orders as exact as 1e-9), or None."""
    m = 1
    for a in orders:
        f = Fraction(a).limit_denominator(max_denominator)
        if abs(float(f) - a) > 1e-9:
            return None
        m = m * f.denominator // math.gcd(m, f.denominator)
        if m > max_denominator:
            return None
    return m


def matignon(q: QuasiPolynomial, max_denominator: int = 100, max_degree: int = 400) -> MatignonResult:
    """Matignon's stability test for a delay-free, commensurate Q (raises if not applicable)."""
    if q.is_zero:  # (1 + L = 0 identically: C = -1 on G = 1; was an OverflowError from the degree -inf)
        raise ModelError("Matignon's test: the characteristic function is identically zero")
    if q.has_delay:
        raise AnalysisError("Matignon's test does not apply with dead time")
    if needs_cells(q, what="Matignon's test"):  # np.roots of a multiplied-out root cluster: not determined
        raise AnalysisError(f"Matignon's test: the roots of the multiplied-out degree-{q.degree:g} polynomial are not "
                            "determined in double precision (the argument-principle count stands alone)")
    m = commensurate_m(q.orders, max_denominator)
    if m is None:
        raise AnalysisError(f"orders {q.orders} are not commensurate with a denominator <= {max_denominator}")
    from autotune.analysis.poles import ROOT_BACKWARD_TOL, backward_error, w_polynomial

    coefs = w_polynomial(q, m, max_degree)
    # roots at w = 0 (Q(0) = 0, a trailing zero coefficient) are the branch point s = 0, not a pole in
    # Re s > 0 (np.roots gives them as exact zeros with arg 0): left out of the roots, and ``stable`` is False
    nz = np.nonzero(coefs)[0]
    roots = np.roots(coefs[: nz[-1] + 1]) if nz.size else np.empty(0, complex)
    err = backward_error(coefs[: nz[-1] + 1], roots) if roots.size else 0.0
    if not err <= ROOT_BACKWARD_TOL:
        raise AnalysisError(f"Matignon's test: np.roots' roots of the degree-{roots.size} polynomial in w = s^(1/{m}) "
                            f"are not its roots in double precision (backward error {err:.2g}: its coefficients span "
                            "too many magnitudes); the argument-principle count stands alone")
    args = np.abs(np.angle(roots)) if roots.size else np.empty(0)
    threshold = math.pi / (2 * m)
    principal = roots[args < math.pi / m]
    poles_s = principal ** m
    rhp = int(np.sum(args < threshold))
    return MatignonResult(
        m=m, coefficients=tuple(float(c) for c in coefs), roots_w=tuple(complex(r) for r in roots),
        min_abs_arg_rad=float(args.min()) if args.size else math.inf, threshold_rad=threshold,
        rhp_poles=rhp, stable=rhp == 0 and (q.lowest_order == 0), poles_s=tuple(complex(p) for p in poles_s),
    )
