"""Reference responses of loops with dead time: the method of steps in s.

Split from :mod:`autotune.analysis.timeresp` (which calls :func:`reference_delayed` for a loop
whose numerator carries the delay); see :func:`reference_delayed` for the method and its error
estimate.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.invlap import OnRays, de_hoog, talbot, talbot_encloses, talbot_rays
from autotune.analysis.poles import closed_loop_poles, dq_ds
from autotune.analysis.timeresp import (TimeResponse, _evaluator, _initial_value, _lead, _origin_growth_note,
                                        _Signals, _undelayed)
from autotune.errors import AnalysisError
from autotune.models.fractional_tf import FractionalTF
from autotune.models.quasipolynomial import QuasiPolynomial

#: a kink ``(t - j tau)^beta`` left inside the de Hoog rest must be at least this smooth (measured
#: on e^{-s}/(s+1)^(beta+1) over 0..6 s: de Hoog errs 2e-4 at beta = 1, 1e-7 at 2, 5e-11 at 4, 3e-13 at 5)
SMOOTH_KINK = 5.0
#: the other candidate split (fewer explicit terms, so less polynomial growth for the rest to cancel
#: when the loop integrates); of the two, the split with the smaller self-check is kept
SMOOTH_KINK_LOW = 3.0
#: at most this many method-of-steps terms (each one inversion over the grid)
MAX_STEP_TERMS = 64
#: Talbot rows evaluated at once (a few MB per array)
_CHUNK = 2048
#: de Hoog rules: the answer, and the independent check (a different period and depth)
_DH_MAIN, _DH_CHECK = (1.0, 50), (1.5, 50)
#: the relative accuracy both rules reach at best (measured ~1e-12 of the largest piece), added to
#: the estimate: two rules can agree more closely than either is right
_REL_FLOOR = 1e-12



def reference_delayed(loop: FractionalTF, q: QuasiPolynomial, sig: _Signals, which: str, t: np.ndarray,
                       signals) -> TimeResponse:
    """Dead time tau in the loop ``L = N0 e^{-s tau} / D``: the method of steps in s. With
    ``z = e^{-s tau}``, ``num = A0 + A1 z``, ``R = A1 D - A0 N0``, ``P = R/(s D^2)``, ``W = -N0/D``:

        num/(s Q) = A0/(s D) + sum_{j=1..J} z^j P W^(j-1) + z^(J+1) P W^J D/Q.

    Term j is delay-free and starts at ``t = j tau`` like ``(t - j tau)^beta_j``, ``beta_j =
    beta_1 + (j - 1) rho`` (rho: relative degree of L; small for fractional-order plants, so their
    kinks stay rough for many multiples of tau). Every term up to the first whose successors are all
    smooth (``beta >= SMOOTH_KINK``, or ``SMOOTH_KINK_LOW``: the split with the smaller self-check),
    or up to the horizon, is inverted on its own (Talbot; open-loop poles the contour does not
    enclose are subtracted exactly); the smooth rest, if the horizon reaches it,
    by de Hoog on the Bromwich line (this needs a stable loop). When the horizon ends first the sum
    is finite and exact: no closed-loop inversion at all (an unstable loop is fine).
    ``error_estimate``: each piece against a second rule (Talbot with M = 24, de Hoog with another
    period), twice their disagreement summed over the pieces, plus 1e-12 of the largest
    piece (the rules' floor). Checked against closed forms next to every kink.
    """
    from autotune.analysis.stability import closed_loop_stability

    delays = loop.num.delays()
    if len(delays) != 1 or loop.den.has_delay:
        raise AnalysisError("the reference mode handles one dead time in the loop")
    tau = delays[0]
    n0, d = loop.num.shift(delay_s=-tau), loop.den
    rho = d.degree - n0.degree
    horizon = float(t[-1])
    dt = float(t[1] - t[0]) if t.size > 1 else horizon
    tol_x = 1e-9 * dt                       # a sample this close to a kink is on it
    n_kinks = int(math.floor((horizon + tol_x) / tau))     # kinks j tau (j >= 1) within the horizon
    open_loop = closed_loop_poles(d).s if len(d.terms) > 1 else np.empty(0, complex)
    ol_stable = bool(np.all(open_loop.real <= 0.0))
    out = {name: np.full(t.shape, np.nan) for name in ("y", "e", "u")}
    est, n_terms_used, rest_used, subtracted = 0.0, 0, False, False
    n0_1, d_1, q_1 = n0, d, q
    growth = []
    for name in signals:
        num, pw = getattr(sig, name), sig.power(name)
        # num / (s^pw Q) = num / (s Q') with Q' = s^(pw - 1) Q = D' + N0' z (D', N0' shifted alike): the
        # method of steps below is unchanged (L = N0'/D'), each term carries the pole at s = 0
        n0, d, q = (n0_1, d_1, q_1) if pw == 1.0 else (x.shift(order=pw - 1.0) for x in (n0_1, d_1, q_1))
        if pw > 1.0 and abs(sum(term.coef for term in num.terms if term.order == 0.0)) > \
                1e-12 * sum(abs(term.coef) for term in num.terms if term.order == 0.0):
            growth.append(_origin_growth_note(name, pw))
        a0 = _undelayed(num)
        a1 = QuasiPolynomial(tuple(term for term in num.terms if term.delay_s > 0)).shift(delay_s=-tau)
        if any(term.delay_s > 0 for term in a1.terms):
            raise AnalysisError("the reference mode handles one dead time in the loop")
        r_qp = a1 * d - a0 * n0
        vals = np.zeros(t.shape)
        absum = np.zeros(t.shape)
        sig_est = 0.0
        if not a0.is_zero:
            ev0 = _evaluator(a0, d)

            def F0(s, ev0=ev0):
                a, dd = ev0(s)
                return a / (s * dd)

            f, sig_est, sub = _invert_term(F0, t, tol_x, _initial_value(a0, d), open_loop, 1, d)
            vals += f
            absum += np.abs(f)
            subtracted |= sub
        if r_qp.is_zero:
            out[name] = vals
            est = max(est, sig_est + _REL_FLOOR * float(np.max(absum)))
            continue
        beta1 = 2.0 * d.degree - r_qp.degree
        # candidate splits: the rest's kinks at least SMOOTH_KINK smooth, or only SMOOTH_KINK_LOW (fewer
        # terms: less polynomial growth to cancel when the loop has an integral action); the one whose
        # self-check is smaller is kept
        cands = sorted({min(_terms_for(beta1, rho, s_k, n_kinks), n_kinks) for s_k in (SMOOTH_KINK_LOW, SMOOTH_KINK)})
        if cands[-1] > MAX_STEP_TERMS:
            raise AnalysisError(
                f"the method of steps needs {cands[-1]} terms for dead time {tau:g} s over {horizon:g} s (the loop's "
                f"relative degree is {rho:g}); at most {MAX_STEP_TERMS}: use method='stepping'")
        evr = _evaluator(r_qp, n0, d)
        lead = _lead(r_qp) / _lead(d) ** 2
        best = None
        parts, part_est = [], []
        shift = int(round(tau / dt))
        aligned = (cands[-1] > 1 and abs(shift * dt - tau) <= tol_x and t.size > shift + 1
                   and talbot_encloses(open_loop, horizon - tau, 24))
        if aligned:  # t - j tau lies on the grid for every j: one evaluation of R, N0, D serves every term
            x = t[1:t.size - shift]
            sub = _check_rows(x.size)
            main = _talbot_power_terms(evr, x, cands[-1], 32)
            check = _talbot_power_terms(evr, x[sub], cands[-1], 24)
        for j in range(1, cands[-1] + 1):
            beta = beta1 + (j - 1) * rho
            jump = lead * (-_lead(n0) / _lead(d)) ** (j - 1) if abs(beta) < 1e-12 else 0.0
            if aligned:
                f = np.zeros(t.shape)
                if j * shift < t.size:
                    f[j * shift] = jump
                    f[j * shift + 1:] = main[j - 1, : t.size - j * shift - 1]
                inside = sub < t.size - j * shift - 1
                ej = 2.0 * float(np.max(np.abs(main[j - 1, sub[inside]] - check[j - 1, inside]), initial=0.0))
                parts.append(f)
                part_est.append(ej)
                continue

            def fj(rr, nn, dd, s, j=j):
                return rr / (s * dd * dd) * (-nn / dd) ** (j - 1)

            Fj = OnRays(lambda s, fj=fj: fj(*evr(s), s),
                        lambda inv, row, fj=fj: fj(*evr.rays(inv, row), inv[:, None] * row[None, :]))

            f, ej, sub_used = _invert_term(Fj, t - j * tau, tol_x, jump, open_loop, j + 1, d)
            parts.append(f)
            part_est.append(ej)
            subtracted |= sub_used
        for n_terms in cands:
            v = vals + sum(parts[:n_terms], np.zeros(t.shape))
            ab = absum + sum((np.abs(p) for p in parts[:n_terms]), np.zeros(t.shape))
            e_c = sig_est + sum(part_est[:n_terms])
            x_rest = t - (n_terms + 1) * tau
            late = x_rest > tol_x
            if np.any(late):
                if not closed_loop_stability(loop.reduced).stable:  # the origin part (a mode C and G cancel at 0) is exact
                    raise AnalysisError("the reference mode with dead time needs a stable closed loop beyond "
                                        f"t = {(n_terms + 1) * tau:g} s (the Bromwich line must lie right of every "
                                        "pole); use method='stepping'")
                if not ol_stable:
                    raise AnalysisError("the reference mode with dead time needs the open-loop poles in Re s <= 0 "
                                        f"beyond t = {(n_terms + 1) * tau:g} s; use method='stepping'")

                def Frest(s, J=n_terms):
                    rr, nn, dd = evr(s)
                    return rr / (s * dd * dd) * (-nn / dd) ** J * dd / q(s)

                f = de_hoog(Frest, x_rest[late], *_DH_MAIN)
                chk = de_hoog(Frest, x_rest[late], *_DH_CHECK)
                v[late] += f
                ab[late] += np.abs(f)
                e_c += 2.0 * float(np.max(np.abs(f - chk)))
            e_c += _REL_FLOOR * float(np.max(ab))
            if best is None or e_c < best[0]:
                best = (e_c, v, n_terms, bool(np.any(late)))
        sig_est, out[name], n_terms, rest = best
        est = max(est, sig_est)
        n_terms_used = max(n_terms_used, n_terms)
        rest_used |= rest
    if not all(np.all(np.isfinite(out[name])) for name in signals):
        raise AnalysisError("the reference inversion with dead time overflowed; use method='stepping'")
    r = np.full(t.shape, sig.r_value)
    notes = growth + [f"dead time: method of steps, {n_terms_used} delayed term(s) inverted delay-free"
             + ("; the smooth rest by de Hoog" if rest_used else "; the sum is finite on this horizon (exact)")]
    if subtracted:
        notes.append("open-loop poles outside the Talbot contour were subtracted exactly")
    if est > 1e-8:
        notes.append(f"inverse Laplace self-check disagrees by {est:.2g}: treat with care")
    return TimeResponse(t, r, out["y"], out["u"], out["e"], which,
                        "reference (method of steps: delay-free inversions, dead time exact)", None, est, tuple(notes),
                        kink_period_s=tau)


def _terms_for(beta1: float, rho: float, smooth: float, n_kinks: int) -> int:
    """The fewest explicit terms J whose rest has kinks ``beta_j = beta1 + (j - 1) rho >= smooth``
    (j >= J + 2); a biproper loop (rho = 0) never smooths out: every kink in the horizon."""
    if rho <= 1e-12:
        return n_kinks
    return max(int(math.ceil((smooth - beta1) / rho - 1.0 - 1e-9)), 0)


def _invert_term(F, x: np.ndarray, tol_x: float, jump: float, open_loop: np.ndarray, order: int,
                 d: QuasiPolynomial) -> tuple[np.ndarray, float, bool]:
    """``f(x)`` of a delay-free transform F (0 for x < 0, its right limit ``jump`` at x = 0) on the
    samples x, an estimate of its error (twice the largest disagreement of Talbot M = 32 with M = 24
    on a subsample), and whether poles were subtracted. Open-loop poles (zeros of d, poles of F of
    order <= ``order``) that the M = 24 contour does not enclose (oscillatory or unstable modes,
    long times) are taken out exactly: their principal parts from contour integrals on small circles
    (64-point trapezoid, error ~ 0.4^64), added back as ``c_k x^(k-1) e^(p x)/(k-1)!``."""
    out = np.zeros(x.shape)
    out[np.abs(x) <= tol_x] = jump
    pos = x > tol_x
    if not np.any(pos):
        return out, 0.0, False
    xp = x[pos]
    x_max = float(xp.max())
    outside = [p for p in open_loop if not talbot_encloses(np.array([p]), x_max, 24)]
    parts = []
    for p in outside:
        others = [abs(p - o) for o in open_loop if o != p]
        cut = abs(p.imag) if p.real < 0 else abs(p)
        radius = 0.4 * min(others + [cut, abs(p)])
        scale = sum(abs(term.coef) * abs(p) ** term.order for term in d.terms)
        if abs(complex(dq_ds(d, np.array([p]))[0])) * radius < 1e-6 * scale:
            raise AnalysisError(f"a repeated open-loop pole near {p:.4g} outside the inversion contour: the reference "
                                "mode with dead time cannot take this loop; use method='stepping'")
        phi = 2 * math.pi * np.arange(64) / 64
        z = radius * np.exp(1j * phi)
        fv = F(p + z)
        parts.append((p, np.array([np.mean(fv * z**k) for k in range(1, order + 1)])))

    def minus_parts(v, s):
        for p, c in parts:
            for k, ck in enumerate(c, start=1):
                v = v - ck / (s - p) ** k
        return v

    rem = OnRays(lambda s: minus_parts(F(s), s),
                 lambda inv, row: minus_parts(F.rays(inv, row), inv[:, None] * row[None, :])) if isinstance(F, OnRays) \
        else (lambda s: minus_parts(F(s), s))

    vals = np.empty(xp.shape)
    avoid = np.array([p for p, _ in parts], dtype=complex)   # no node on a subtracted pole (invlap.talbot)
    for lo in range(0, xp.size, _CHUNK):
        vals[lo:lo + _CHUNK] = _talbot_rows(rem, xp[lo:lo + _CHUNK], 32, avoid)
    sub = _check_rows(xp.size)   # the check rule on a subsample
    err = float(np.max(np.abs(vals[sub] - _talbot_rows(rem, xp[sub], 24, avoid))))
    if parts:
        modal = np.zeros(xp.shape, dtype=complex)
        for p, c in parts:
            ep = np.exp(p * xp)
            for k, ck in enumerate(c, start=1):
                modal += ck * xp ** (k - 1) / math.factorial(k - 1) * ep
        vals += modal.real
    out[pos] = vals
    return out, 2.0 * err, bool(parts)


def _check_rows(n: int) -> np.ndarray:
    """The subsample of n samples on which a second rule checks the first: every octave's start and
    64 evenly spaced samples."""
    return np.unique(np.concatenate([np.linspace(0, n - 1, 64).astype(int),
                                     np.minimum(2 ** np.arange(int(math.log2(max(n, 1))) + 1) - 1, n - 1)]))


def _talbot_power_terms(evr, x: np.ndarray, n_terms: int, n_nodes: int) -> np.ndarray:
    """``f_j(x)`` (rows j = 1..n_terms) of ``P W^(j-1)``, ``P = R/(s D^2)``, ``W = -N0/D``, by Talbot at
    every x > 0: R, N0 and D are evaluated once per node and the powers of W accumulated."""
    out = np.empty((n_terms, x.size))
    for lo in range(0, x.size, _CHUNK):
        xs = x[lo:lo + _CHUNK]
        inv, row_s, row_w = talbot_rays(xs, n_nodes)
        s, w = inv[:, None] * row_s[None, :], inv[:, None] * row_w[None, :]
        with np.errstate(all="ignore"):
            rr, nn, dd = evr.rays(inv, row_s)
            acc = w * (rr / (s * dd * dd))
            ww = -nn / dd
            for j in range(n_terms):
                out[j, lo:lo + xs.size] = np.real(acc.sum(axis=1))
                acc = acc * ww
    return out


def _talbot_rows(F, x: np.ndarray, n_nodes: int, avoid=None) -> np.ndarray:
    with np.errstate(all="ignore"):
        return talbot(F, x, n_nodes, avoid=avoid)
