"""Small dense matrices of the exact time responses: the matrix exponential, diagonal balancing and the
controllable canonical realisation of a rational transfer function, in numpy.

They stand in for ``scipy.linalg.expm``, ``scipy.linalg.matrix_balance`` and ``scipy.signal.tf2ss``, whose
imports cost a fresh process ~0.3 s (linalg) and ~1 s (signal): the tune path and the relay test start in
every batch worker and CLI call. The algorithms are theirs: Higham's scaling and squaring with the [13/13]
Pade approximant (SIAM J. Matrix Anal. Appl. 26, 2005), LAPACK xGEBAL's scaling by powers of 2, the
companion form of ``tf2ss``. The tests cross-check them with scipy.
"""

from __future__ import annotations

import numpy as np

from autotune.errors import AnalysisError

_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0, 129060195264000.0,
           10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0)
#: the 1-norm up to which the [13/13] approximant gives double precision (Higham 2005)
_THETA13 = 5.371920351148152
#: sweeps of :func:`balance` at most (xGEBAL converges in a few; each sweep only ever improves the balance)
MAX_BALANCE_SWEEPS = 100


def _mm(x, y):
    return np.einsum("...ij,...jk->...ik", x, y)


def expm(ms: np.ndarray) -> np.ndarray:
    """``e^M`` of a square matrix or of a stack of them (shape (..., n, n)), each scaled by its own power of 2 to
    1-norm <= THETA13, the [13/13] Pade approximant there, squared back (at most 1022 squarings: the norm is
    finite); einsum, not small-matrix BLAS calls (they stall under thread contention). A zero row of M gives
    exactly the unit row (an input held constant: ``[[A, B], [0, 0]]``)."""
    ms = np.asarray(ms, dtype=float)
    if ms.ndim < 2 or ms.shape[-1] != ms.shape[-2]:
        raise ValueError(f"expm takes square matrices, got shape {ms.shape}")
    if not np.all(np.isfinite(ms)):
        raise AnalysisError("the matrix exponential of a matrix with NaN or infinite entries")
    if ms.shape[-1] == 0:
        return np.zeros(ms.shape)
    single = ms.ndim == 2
    ms = ms.reshape((-1,) + ms.shape[-2:])
    n = ms.shape[-1]
    norm = np.abs(ms).sum(axis=-2).max(axis=-1)
    sq = np.ceil(np.log2(np.maximum(norm, 1e-300) / _THETA13)).clip(0).astype(int)
    a = ms / (2.0 ** sq)[:, None, None]
    a2 = _mm(a, a)
    a4 = _mm(a2, a2)
    a6 = _mm(a4, a2)
    b, eye = _PADE13, np.eye(n)
    u = _mm(a, _mm(a6, b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * eye)
    v = _mm(a6, b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * eye
    r = np.linalg.solve(v - u, v + u)
    r = np.where(~np.any(ms, axis=-1)[..., None], eye, r)   # a zero row of M is the unit row of e^M, exactly
    for i in range(int(sq.max(initial=0))):
        r = np.where((sq > i)[:, None, None], _mm(r, r), r)
    return r[0] if single else r


def balance(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(B, d)``: ``B = D^-1 A D`` with ``D = diag(d)``, d powers of 2 chosen so that each row and column of B
    have comparable 2-norms (LAPACK xGEBAL's scaling, no permutation; eigenvalues are unchanged and the scaling is
    exact). Stops after MAX_BALANCE_SWEEPS sweeps if it has not converged (the balance so far is kept)."""
    a = np.array(a, dtype=float)
    n = a.shape[0]
    d = np.ones(n)
    radix, factor = 2.0, 0.95
    sfmin = np.finfo(float).tiny / np.finfo(float).eps
    sfmax = 1.0 / sfmin
    for _ in range(MAX_BALANCE_SWEEPS):
        changed = False
        for i in range(n):
            c, r = float(np.linalg.norm(a[:, i])), float(np.linalg.norm(a[i, :]))
            ca, ra = float(np.max(np.abs(a[:, i]))), float(np.max(np.abs(a[i, :])))
            if c == 0.0 or r == 0.0:
                continue
            g, f, s = r / radix, 1.0, c + r
            while c < g and max(f, c, ca) < sfmax / radix and min(r, g, ra) > sfmin * radix:
                f, c, ca, r, g, ra = f * radix, c * radix, ca * radix, r / radix, g / radix, ra / radix
            g = c / radix
            while g >= r and max(r, ra) < sfmax / radix and min(f, c, g, ca) > sfmin * radix:
                f, c, g, ca, r, ra = f / radix, c / radix, g / radix, ca / radix, r * radix, ra * radix
            if c + r >= factor * s:
                continue
            if (f < 1.0 and d[i] < 1.0 and f * d[i] <= sfmin) or (f > 1.0 and d[i] > 1.0 and d[i] >= sfmax / f):
                continue
            d[i] *= f
            a[i, :] /= f
            a[:, i] *= f
            changed = True
        if not changed:
            break
    return a, d


def controllable_form(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of ``num(s)/den(s)`` (coefficients highest power first, ``len(num) <= len(den)``, den[0]
    != 0) in controllable canonical form, as ``scipy.signal.tf2ss``: A's first row ``-den[1:]/den[0]``, B the
    first unit vector, D the direct feedthrough."""
    num, den = np.atleast_1d(np.asarray(num, dtype=float)), np.atleast_1d(np.asarray(den, dtype=float))
    if num.size > den.size or den[0] == 0:
        raise ValueError("controllable_form: an improper transfer function or a zero leading denominator")
    num = np.concatenate([np.zeros(den.size - num.size), num]) / den[0]
    den = den / den[0]
    n = den.size - 1
    d = np.array([[num[0]]])
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), d
    a = np.zeros((n, n))
    a[0, :] = -den[1:]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = (num[1:] - num[0] * den[1:]).reshape(1, n)
    return a, b, c, d


__all__ = ["expm", "balance", "controllable_form", "MAX_BALANCE_SWEEPS"]
