"""Closed-loop poles on the principal sheet: the zeros of ``Q(s) = D(s) + N(s)``, delay-free.

Orders are made commensurate (exactly, or by rationals with a denominator <= 100);
the polynomial in ``w = s**(1/m)`` is solved and its roots with ``|arg w| < pi/m``
(the principal sheet) are mapped to ``s = w**m`` and polished by Newton's method on
the exact Q. A pole is reported only if Newton converges on the exact Q.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from autotune.errors import AnalysisError
from autotune.models.quasipolynomial import QuasiPolynomial


@dataclass(frozen=True)
class Poles:
    """Principal-sheet zeros of Q with Q'(p); ``approximate_orders`` says if orders were rounded.

    ``radius``: per pole, how far rounding of Q may move it (rounding of Q over |Q'|; for a root
    cluster, a multiplied-out multiple root, this is much more than the pole's own precision).
    ``clustered``: some pole's radius exceeds 1e-6 of its modulus (its location, not its half-plane,
    is uncertain: every such disc lies off the imaginary axis, or the call would have raised).
    """

    s: np.ndarray
    dq: np.ndarray
    m: int
    approximate_orders: bool
    radius: np.ndarray | None = None
    clustered: bool = False


def _rational_m(orders, max_den: int = 100) -> tuple[int, bool]:
    m, approx = 1, False
    for a in orders:
        f = Fraction(a).limit_denominator(max_den)
        approx |= abs(float(f) - a) > 1e-12
        m = m * f.denominator // math.gcd(m, f.denominator)
    return m, approx


def dq_ds(q: QuasiPolynomial, s) -> np.ndarray:
    """``Q'(s)`` for delay-free Q, principal branch."""
    s = np.asarray(s, dtype=complex)
    out = np.zeros(s.shape, dtype=complex)
    at0 = s == 0
    for t in q.terms:
        if t.order == 0.0:
            continue
        e = t.order - 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            term = t.coef * t.order * np.exp(e * np.log(s))
        if np.any(at0):   # s^e at s = 0: 1, 0 or inf (exp(e log 0) was NaN for e = 0: the linear term's Q'(0))
            term[at0] = t.coef * t.order if e == 0.0 else 0.0 if e > 0 else math.copysign(math.inf, t.coef * t.order)
        out = out + term
    return out


#: a pole whose rounding disc (:func:`rounding_radius`) is wider than this fraction of its modulus belongs to a
#: root cluster (a multiplied-out multiple root): its location, and a residue there, are not determined
CLUSTER_RADIUS = 1e-6


def rounding_radius(q: QuasiPolynomial, z, dq, qz=0.0) -> np.ndarray:
    """How far rounding of Q may move a zero ``z`` of it: ``(4 n eps sum |c| |z|^a + |Q(z)|) / |Q'(z)|`` (n terms;
    ``dq`` = Q'(z), ``qz`` = Q(z) at the polished point). Vectorised over ``z``."""
    z = np.atleast_1d(np.asarray(z, dtype=complex))
    scale = sum(abs(t.coef) * np.abs(z) ** t.order for t in q.terms)
    with np.errstate(divide="ignore", over="ignore"):
        return (4 * len(q.terms) * 2.0**-53 * scale + np.abs(qz)) / np.maximum(np.abs(dq), 1e-300)


def clustered(z, radius) -> np.ndarray:
    """Which of the zeros ``z`` with rounding discs ``radius`` belong to a root cluster (CLUSTER_RADIUS)."""
    return np.asarray(radius) > CLUSTER_RADIUS * np.maximum(np.abs(z), 1e-300)


#: the largest relative residual ``|P(r)| / sum |c_k| |r|^k`` a computed root may leave (a backward-stable root finder
#: leaves ~degree x 1e-16 on a polynomial it can solve): beyond, the roots are not the polynomial's
ROOT_BACKWARD_TOL = 1e-8


def backward_error(coefs: np.ndarray, roots: np.ndarray) -> float:
    """The largest ``|P(r)| / sum_k |c_k| |r|^k`` over ``roots`` (coefficients highest power first), in logs: the
    powers of a root ~1e14 overflow. With coefficients spanning 1e100 (1e-100 w^47 + w^40 + ... + 1), the
    companion matrix's eigenvalues include w = 0 (residual 1, the constant term): a verdict "unstable" beside
    an argument-principle count of 0 from the same loop (Matignon's test then declines)."""
    c = np.asarray(coefs, dtype=float)
    k = np.arange(c.size - 1, -1, -1, dtype=float)           # the power of each coefficient
    keep = c != 0
    c, k = c[keep], k[keep]
    r = np.asarray(roots, dtype=complex)
    zero = r == 0
    worst = 1.0 if (zero.any() and k[-1] == 0) else 0.0      # P(0) = its constant term, the whole bound
    r = r[~zero]
    if r.size:
        lr = np.log(r)
        e = np.log(np.abs(c))[None, :] + k[None, :] * lr.real[:, None]
        top = e.max(axis=1, keepdims=True)
        terms = np.sign(c)[None, :] * np.exp(e - top + 1j * k[None, :] * lr.imag[:, None])
        bound = np.exp(e - top).sum(axis=1)
        worst = max(worst, float(np.max(np.abs(terms.sum(axis=1)) / bound)))
    return worst


def w_polynomial(q: QuasiPolynomial, m: int, max_degree: int) -> np.ndarray:
    """Coefficients (highest power first) of ``P(w) = Q(s)`` with ``w = s**(1/m)``, orders rounded to 1/m."""
    degree = int(round(q.degree * m))
    if degree > max_degree:
        raise AnalysisError(f"orders {q.orders} need a polynomial of degree {degree} > {max_degree} in s^(1/{m})")
    coefs = np.zeros(degree + 1)
    for t in q.terms:
        coefs[degree - int(round(t.order * m))] += t.coef
    return coefs


def closed_loop_poles(q: QuasiPolynomial, max_degree: int = 600, locate: bool = False) -> Poles:
    """All zeros of a delay-free Q on the principal sheet (|arg s| < pi).

    A pole whose rounding disc (``Poles.radius``) is wider than 1e-6 of its modulus (a root cluster of a
    multiplied-out multiple root) is still returned, with ``clustered`` set, if the disc stays off the
    imaginary axis (its half-plane, all a stability verdict needs, is certain); an AnalysisError if the
    disc reaches the axis, or if ``locate`` (the caller needs the locations themselves, e.g. for residues
    summed outside a contour)."""
    if q.has_delay:
        raise AnalysisError("closed-loop poles with dead time are infinitely many; not computed here")
    m, approx = _rational_m(q.orders)
    coefs = w_polynomial(q, m, max_degree)
    nz = np.nonzero(coefs)[0]
    coefs = coefs[: nz[-1] + 1]  # roots at w = 0 are not poles on the sheet (Q(0) = 0 is flagged elsewhere)
    w = np.roots(coefs) if coefs.size > 1 else np.empty(0, complex)
    s_all = w**m   # m = 1: every root, the sheet's edge included (for cluster centroids)
    w = w[np.abs(np.angle(w)) < math.pi / m * (1 - 1e-12)]
    s = w**m
    if m > 1:
        s_all = s   # other sheets' roots are not zeros of Q
    out_s, out_dq, out_r = [], [], []
    for p in s:
        z = complex(p)
        for _ in range(50):
            qz = complex(q(np.array([z]))[0])
            dz = complex(dq_ds(q, np.array([z]))[0])
            if dz == 0:
                break
            step = qz / dz
            z -= step
            if abs(step) <= 1e-15 * max(abs(z), 1e-300):
                break
        scale = sum(abs(t.coef) * abs(z) ** t.order for t in q.terms)
        qz = complex(q(np.array([z]))[0])
        if abs(qz) <= 1e-11 * scale and abs(math.atan2(z.imag, z.real)) < math.pi:
            # |Q(z)| at rounding level only says z is a root of a nearby polynomial; how far the
            # true root may be is that rounding over |Q'(z)|. A multiplied-out high-degree Q (a
            # root cluster) moves its roots by more than the root itself: not a pole we know.
            radius = float(rounding_radius(q, z, dq_ds(q, np.array([z])), qz)[0])
            if clustered(z, radius):
                # a cluster (split multiple root): the linearised radius can miss the true root (and Newton
                # drifts inside a cluster); the cluster's centroid is well determined, so the disc is widened
                # to reach it (plus the linear radius)
                near = s_all[np.abs(s_all - p) <= 4 * max(radius, abs(z - p))]
                if near.size > 1:
                    radius += abs(z - complex(near.mean()))
            # the half-plane is undetermined only if the disc reaches the axis (|Re z| <= radius); a
            # location is needed to 1e-6 only when the caller asks for it
            if not approx and clustered(z, radius) and (locate or abs(z.real) <= radius):
                what = ("its half-plane is undetermined: the disc reaches the imaginary axis" if abs(z.real) <= radius
                        else "the location is needed here")
                raise AnalysisError(
                    f"closed-loop pole near s = {z:.6g} is not determined in double precision (rounding of the "
                    f"degree-{q.degree:g} characteristic polynomial moves it by up to {radius:.2g}; {what}): the "
                    "multiplied-out polynomial is too ill-conditioned (e.g. a high power of one factor)")
            same = [k for k, o in enumerate(out_s) if abs(z - o) <= 1e-9 * max(abs(z), 1.0)]
            if not same:
                out_s.append(z)
                out_dq.append(complex(dq_ds(q, np.array([z]))[0]))
                out_r.append(radius)
            elif not approx:
                # two roots of the polynomial polished to one point: a multiple root (Q' ~ 0 there), whose
                # simple-pole residue num/(s Q') is wrong. It is kept as a cluster (its disc widened past 1e-6
                # |s|): callers leave it to a contour that encloses it, or refuse (the split double root of
                # (s + 4)^2 (1.213 s + 5.497), disc 2.6e-6 under the threshold, gave a reference 6.6e-5 off)
                k = same[0]
                out_r[k] = max(out_r[k], 1e-5 * max(abs(out_s[k]), 1e-300))
                if locate or abs(out_s[k].real) <= out_r[k]:
                    raise AnalysisError(
                        f"closed-loop pole near s = {out_s[k]:.6g} is a multiple root of the characteristic "
                        "polynomial (two of its roots polish to one point): " + (
                            "its half-plane is undetermined" if abs(out_s[k].real) <= out_r[k] else
                            "the modal sum here needs simple poles"))
        elif not approx:
            err = backward_error(coefs, w)
            why = (f": np.roots' roots of the degree-{coefs.size - 1} polynomial in s^(1/{m}) are not its roots in double "
                   f"precision (backward error {err:.2g}; its coefficients span too many magnitudes)"
                   if not err <= ROOT_BACKWARD_TOL else "")
            raise AnalysisError(f"Newton polish of a closed-loop pole near {p:.6g} did not converge{why}")
    s_arr, r_arr = np.array(out_s, dtype=complex), np.array(out_r, dtype=float)
    return Poles(s_arr, np.array(out_dq, dtype=complex), m, approx, r_arr,
                 bool(not approx and np.any(clustered(s_arr, r_arr))))
