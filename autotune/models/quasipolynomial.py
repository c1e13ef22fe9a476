"""Quasi-polynomials: finite sums of ``c * s**a * exp(-s * tau)`` with real a >= 0.

They are the numerators and denominators of every system autotune handles:
fractional orders (any real a >= 0) and dead times (tau >= 0) in one exact form.
``s**a`` is the principal branch: ``(j w)**a = w**a * exp(j a pi / 2)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Iterable

import numpy as np

from autotune.errors import ModelError

# Orders (and delays) closer than this are the same order: 1.2 + 1.0 must merge with 2.2.
_ORDER_DIGITS = 12


@lru_cache(maxsize=4096)
def _unit_jpow(order: float) -> tuple[float, float]:
    """``j**order = cos(order pi/2) + j sin(order pi/2)``, exact for integer orders (memoised: the term
    products of one loop ask for the same few orders dozens of times)."""
    k = round(order)
    if abs(order - k) < 1e-12:  # order sums and differences of 0.9999 + 2 - 0.9999 are integers
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(k) % 4]
    return float(np.cos(order * np.pi / 2)), float(np.sin(order * np.pi / 2))


@dataclass(frozen=True, slots=True)
class Term:
    """One term ``coef * s**order * exp(-s * delay_s)``."""

    coef: float
    order: float
    delay_s: float = 0.0


def _check_term(coef, order, delay_s=0.0, *, where: str, index: int | None = None) -> Term:
    try:
        c, a, tau = float(coef), float(order), float(delay_s)
    except (TypeError, ValueError):
        raise ModelError(f"{_at(where, index)}: coefficient, order and delay must be real numbers, got {coef!r}, "
                         f"{order!r}, {delay_s!r}") from None
    if not math.isfinite(c):
        raise ModelError(f"{_at(where, index)}: coefficient must be finite, got {c}")
    if not math.isfinite(a) or a < 0:
        raise ModelError(f"{_at(where, index)}: order must be a finite real number >= 0, got {a}")
    if not math.isfinite(tau) or tau < 0:
        raise ModelError(f"{_at(where, index)}: delay_s must be finite and >= 0, got {tau}")
    return Term(c, round(a, _ORDER_DIGITS) + 0.0, round(tau, _ORDER_DIGITS) + 0.0)


def _at(where: str, index: int | None) -> str:
    """The key path of a term for an error message (formatted only when one is raised)."""
    return where if index is None else f"{where}[{index}]"


#: products of at most this many term pairs are multiplied out in plain Python (QuasiPolynomial._small_product)
_SMALL_PRODUCT = 64
#: at_jw broadcasts over (samples x terms) up to this many elements (16 bytes each); beyond, term by term
_BROADCAST_LIMIT = 1 << 18
_TERM_ARRAYS: dict = {}


def _term_arrays(terms: tuple) -> tuple:
    """``(coefs, orders, delays, e^{j a pi/2}, any delay)`` of a term tuple, cached by content (bounded)."""
    out = _TERM_ARRAYS.get(terms)
    if out is None:
        c = np.array([t.coef for t in terms], dtype=float)
        a = np.array([t.order for t in terms], dtype=float)
        tau = np.array([t.delay_s for t in terms], dtype=float)
        out = (c, a, tau, np.exp(1j * (a * np.pi / 2 - 0.0)), bool(np.any(tau)))
        if len(_TERM_ARRAYS) >= 4096:
            _TERM_ARRAYS.clear()
        _TERM_ARRAYS[terms] = out
    return out


#: QuasiPolynomial.__call__ groups terms by fractional order from this many points on (below, term by term) ...
_GROUPED_MIN_SIZE = 1024
#: ... when Horner's rule needs at most this many products a point (the integer parts of the orders)
_GROUPED_MAX_DEGREE = 400
_POWER_GROUPS: dict = {}


def _power_groups(terms: tuple):
    """``((fractional order, delay, coefficients of s^0..s^k), ...)`` of a term tuple (cached by content), or None
    when the integer parts of the orders need more than _GROUPED_MAX_DEGREE products (term by term then)."""
    if terms in _POWER_GROUPS:
        return _POWER_GROUPS[terms]
    by: dict[tuple[float, float], dict[int, float]] = {}
    for t in terms:
        k = math.floor(t.order)
        frac = round(t.order - k, _ORDER_DIGITS) + 0.0   # orders have 12 decimals: 2.2 - 2 and 1.2 - 1 are one 0.2
        if frac >= 1.0:
            k, frac = k + 1, 0.0
        deg = by.setdefault((frac, t.delay_s), {})
        deg[k] = deg.get(k, 0.0) + t.coef
    out = None
    if max(max(d) for d in by.values()) <= _GROUPED_MAX_DEGREE:
        out = tuple((frac, tau, np.array([d.get(i, 0.0) for i in range(max(d) + 1)], dtype=float))
                    for (frac, tau), d in sorted(by.items()))
    if len(_POWER_GROUPS) >= 4096:
        _POWER_GROUPS.clear()
    _POWER_GROUPS[terms] = out
    return out


def _grouped_call(groups, s: np.ndarray) -> np.ndarray:
    """``sum over groups of s^frac e^{-s tau} P(s)``, P by Horner's rule; ``s^frac = e^{frac log s}`` (principal
    branch, 0 at s = 0 for frac > 0), as the term-by-term evaluation."""
    out = np.zeros(s.shape, dtype=complex)
    log_s = None
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        for frac, tau, coefs in groups:
            acc = np.full(s.shape, coefs[-1], dtype=complex)
            for c in coefs[-2::-1]:
                acc *= s
                acc += c
            if frac:
                if log_s is None:
                    log_s = np.log(s)
                acc = acc * np.where(s == 0, 0.0, np.exp(frac * log_s))
            if tau:
                acc = acc * np.exp(-s * tau)
            out = out + acc
    return out


@dataclass(frozen=True, slots=True)
class QuasiPolynomial:
    """A sum of terms, merged by (order, delay) and sorted by descending order.

    Zero coefficients are dropped, so the zero quasi-polynomial has no terms.
    """

    terms: tuple[Term, ...]
    #: the hash, computed on first use (lru caches key on plants and loops: rehashing every term per lookup was
    #: ~4 % of a tune)
    _hash: int | None = field(default=None, init=False, repr=False, compare=False)
    #: (has_delay, is_integer_order, degree, lowest_order), computed on first use (asked thousands of times per
    #: tune, each a pass over the terms)
    _shape: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def __hash__(self) -> int:
        h = self._hash
        if h is None:
            h = hash(self.terms)
            object.__setattr__(self, "_hash", h)
        return h

    def _structure(self) -> tuple:
        sh = self._shape
        if sh is None:
            ts = self.terms
            sh = (any(t.delay_s > 0 for t in ts), all(float(t.order).is_integer() for t in ts),
                  max((t.order for t in ts), default=-np.inf), min((t.order for t in ts), default=np.inf))
            object.__setattr__(self, "_shape", sh)
        return sh

    @classmethod
    def from_terms(cls, terms: Iterable, where: str = "terms") -> "QuasiPolynomial":
        """Build from ``(coef, order)`` or ``(coef, order, delay_s)`` tuples or ``Term`` objects."""
        merged: dict[tuple[float, float], float] = {}
        for i, t in enumerate(terms):
            if isinstance(t, Term):
                t = (t.coef, t.order, t.delay_s)
            try:
                items = tuple(t)
            except TypeError:
                raise ModelError(f"{where}[{i}]: a term is (coefficient, order[, delay_s]), got {t!r}") from None
            if len(items) not in (2, 3):
                raise ModelError(f"{where}[{i}]: a term is (coefficient, order[, delay_s]), got {t!r}")
            term = _check_term(*items, where=where, index=i)
            key = (term.order, term.delay_s)
            merged[key] = merged.get(key, 0.0) + term.coef
        out = tuple(
            Term(c, a, tau)
            for (a, tau), c in sorted(merged.items(), key=lambda kv: (-kv[0][0], kv[0][1]))
            if c != 0.0
        )
        return cls(out)

    @classmethod
    def constant(cls, c: float) -> "QuasiPolynomial":
        return cls.from_terms([(c, 0.0)])

    # ----- structure -------------------------------------------------------------
    @property
    def is_zero(self) -> bool:
        return not self.terms

    @property
    def has_delay(self) -> bool:
        return self._structure()[0]

    @property
    def is_integer_order(self) -> bool:
        return self._structure()[1]

    @property
    def degree(self) -> float:
        """Highest order present (``-inf`` for the zero quasi-polynomial)."""
        return self._structure()[2]

    @property
    def lowest_order(self) -> float:
        return self._structure()[3]

    @property
    def orders(self) -> tuple[float, ...]:
        return tuple(sorted({t.order for t in self.terms}))

    def delays(self) -> tuple[float, ...]:
        return tuple(sorted({t.delay_s for t in self.terms}))

    # ----- arithmetic ------------------------------------------------------------
    def __add__(self, other: "QuasiPolynomial") -> "QuasiPolynomial":
        return QuasiPolynomial.from_terms(self.terms + other.terms)

    def __neg__(self) -> "QuasiPolynomial":
        return QuasiPolynomial(tuple(Term(-t.coef, t.order, t.delay_s) for t in self.terms))

    def __sub__(self, other: "QuasiPolynomial") -> "QuasiPolynomial":
        return self + (-other)

    def __mul__(self, other: "QuasiPolynomial") -> "QuasiPolynomial":
        """The product, multiplied out with arrays (a parsed product can pair up to 5e5 terms).

        Bit-identical to merging the term pairs one by one in ``from_terms``: the pairs are summed
        in the same (self-major) order, each (order, delay) rounded as ``_check_term`` does."""
        if self.is_zero or other.is_zero:
            return QuasiPolynomial(())
        if len(self.terms) * len(other.terms) <= _SMALL_PRODUCT:
            return self._small_product(other)
        a = np.array([(t.coef, t.order, t.delay_s) for t in self.terms])
        b = np.array([(t.coef, t.order, t.delay_s) for t in other.terms])
        with np.errstate(over="ignore", invalid="ignore"):
            coef = np.multiply.outer(a[:, 0], b[:, 0]).ravel()
        if not np.all(np.isfinite(coef)):
            i = int(np.flatnonzero(~np.isfinite(coef))[0])
            raise ModelError(f"product term {i}: coefficient must be finite, got {coef[i]} "
                             f"(the product of {a[i // len(b), 0]:g} and {b[i % len(b), 0]:g} overflows)")
        order = np.add.outer(a[:, 1], b[:, 1]).ravel()
        delay = np.add.outer(a[:, 2], b[:, 2]).ravel()
        perm = np.lexsort((delay, order))
        o, d = order[perm], delay[perm]
        first = np.r_[True, (o[1:] != o[:-1]) | (d[1:] != d[:-1])]   # the first pair of each raw (order, delay)
        starts = np.flatnonzero(first)
        group = np.empty(len(perm), dtype=np.intp)
        group[perm] = np.cumsum(first) - 1
        keys = [(round(float(o[i]), _ORDER_DIGITS) + 0.0, round(float(d[i]), _ORDER_DIGITS) + 0.0) for i in starts]
        slot: dict[tuple[float, float], int] = {}
        which = np.array([slot.setdefault(k, len(slot)) for k in keys], dtype=np.intp)
        sums = np.bincount(which[group], weights=coef, minlength=len(slot))
        out = sorted(((k, float(sums[j])) for k, j in slot.items()), key=lambda kv: (-kv[0][0], kv[0][1]))
        return QuasiPolynomial(tuple(Term(c, o, d) for (o, d), c in out if c != 0.0))

    def _small_product(self, other: "QuasiPolynomial") -> "QuasiPolynomial":
        """:meth:`__mul__` for a few term pairs, in plain Python (the array route costs ~0.1 ms of numpy calls
        there): the same pairs in the same (self-major) order, rounded and summed the same way."""
        merged: dict[tuple[float, float], float] = {}
        nb = len(other.terms)
        for i, a in enumerate(self.terms):
            for j, b in enumerate(other.terms):
                c = a.coef * b.coef
                if not (c - c == 0.0):  # inf or NaN
                    raise ModelError(f"product term {i * nb + j}: coefficient must be finite, got {c} "
                                     f"(the product of {a.coef:g} and {b.coef:g} overflows)")
                key = (round(a.order + b.order, _ORDER_DIGITS) + 0.0, round(a.delay_s + b.delay_s, _ORDER_DIGITS) + 0.0)
                merged[key] = merged.get(key, 0.0) + c
        out = sorted(merged.items(), key=lambda kv: (-kv[0][0], kv[0][1]))
        return QuasiPolynomial(tuple(Term(c, o, d) for (o, d), c in out if c != 0.0))

    def scale(self, k: float) -> "QuasiPolynomial":
        return QuasiPolynomial.from_terms((k * t.coef, t.order, t.delay_s) for t in self.terms)

    def shift(self, order: float = 0.0, delay_s: float = 0.0) -> "QuasiPolynomial":
        """Multiply by ``s**order * exp(-s delay_s)``."""
        if order == 0.0 and delay_s == 0.0:
            return self   # immutable: the same terms
        return QuasiPolynomial.from_terms((t.coef, t.order + order, t.delay_s + delay_s) for t in self.terms)

    def content_above_lowest(self) -> tuple:
        """``((coef, order - lowest order, delay), ...)``: equal for Q and ``s^k Q`` (a memo key for what a factor
        ``s^k`` does not change, found without building the shifted quasi-polynomial)."""
        a = self.lowest_order
        return tuple((t.coef, t.order - a, t.delay_s) for t in self.terms)

    def without_delay(self) -> "QuasiPolynomial":
        """The same terms with every delay set to zero (terms may merge)."""
        if not self.has_delay:
            return self   # immutable: nothing to drop
        return QuasiPolynomial.from_terms((t.coef, t.order) for t in self.terms)

    # ----- evaluation ------------------------------------------------------------
    def __call__(self, s) -> np.ndarray:
        """Evaluate at complex ``s`` (array-like), principal branch.

        Large arrays (an inverse Laplace transform's contour nodes times its sample times: 32 x 10,001 for a
        reference response) take :func:`_grouped_call`: one complex power per distinct fractional part of the
        orders instead of one per term, the integer parts by Horner's rule (same values to rounding)."""
        s = np.asarray(s, dtype=complex)
        out = np.zeros(s.shape, dtype=complex)
        if not self.terms:
            return out
        if s.size >= _GROUPED_MIN_SIZE:
            groups = _power_groups(self.terms)
            if groups is not None:
                return _grouped_call(groups, s)
        with np.errstate(divide="ignore", invalid="ignore"):
            log_s = np.log(s)
        for t in self.terms:
            if t.order == 0.0:
                v = np.full(s.shape, t.coef, dtype=complex)
            else:
                with np.errstate(over="ignore", invalid="ignore"):
                    v = t.coef * np.exp(t.order * log_s)
                v = np.where(s == 0, 0.0, v)
            if t.delay_s:
                v = v * np.exp(-s * t.delay_s)
            out = out + v
        return out

    def on_rays(self, inv_t, row) -> np.ndarray:
        """Values at ``s = inv_t[i] * row[k]`` (``inv_t > 0`` real, ``row`` complex), shape ``(len(inv_t), len(row))``.

        An inverse Laplace contour scaled by ``1/t`` (the fixed Talbot rule: ``s = row / t``) is such a grid: ``s^a =
        inv_t^a row^a`` exactly (``log s = log inv_t + log row``, the principal branch), so a delay-free term costs
        one outer product instead of a complex power at every node. Terms with a delay, or whose factors could
        overflow or underflow (``|a log inv_t|`` or ``|a log |row||`` past 700), take :meth:`__call__` on the grid."""
        inv_t = np.asarray(inv_t, dtype=float).ravel()
        row = np.asarray(row, dtype=complex).ravel()
        if not self.terms:
            return np.zeros((inv_t.size, row.size), dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore"):
            lt, lr = np.log(inv_t), np.log(row)
        reach = max(float(np.max(np.abs(lt), initial=0.0)), float(np.max(np.abs(lr.real), initial=0.0)))
        if self.has_delay or not (np.isfinite(reach) and self.degree * reach < 700.0):
            return self(np.outer(inv_t, row))
        out = np.zeros((inv_t.size, row.size), dtype=complex)
        with np.errstate(over="ignore", invalid="ignore"):   # a product past the float range: as __call__ says
            for t in self.terms:
                if t.order == 0.0:
                    out += t.coef
                else:
                    out += np.outer(t.coef * np.exp(t.order * lt), np.exp(t.order * lr))
        return out

    def at_jw(self, w_rad_s) -> np.ndarray:
        """Evaluate at ``s = j w`` with the exact phase ``a pi/2`` (no log of a complex number).

        All terms in one broadcast (the term arrays cached per quasi-polynomial, by content), added in the
        same order as the loop below (which large or non-finite inputs use); the values agree with the loop's
        to rounding (a power with a vector of exponents may round differently by an ulp)."""
        w = np.asarray(w_rad_s, dtype=float)
        if not self.terms:
            return np.zeros(w.shape, dtype=complex)
        if w.size * len(self.terms) <= _BROADCAST_LIMIT and np.isfinite(w).all():
            c, a, tau, unit, delayed = _term_arrays(self.terms)
            wk = w[..., None]
            with np.errstate(over="ignore", invalid="ignore"):
                mag = c * np.power(wk, a)
            rot = np.exp(1j * (a * np.pi / 2 - wk * tau)) if delayed else unit
            return np.add.accumulate(mag * rot, axis=-1)[..., -1]   # in term order, as the loop adds
        out = np.zeros(w.shape, dtype=complex)
        for t in self.terms:
            if t.order == 0.0:
                mag = np.full(w.shape, t.coef)
            else:
                with np.errstate(over="ignore"):
                    mag = t.coef * np.power(w, t.order)
            out = out + mag * np.exp(1j * (t.order * np.pi / 2 - w * t.delay_s))
        return out

    def at_jw_dw(self, w_rad_s) -> np.ndarray:
        """``d/dw`` of :meth:`at_jw`, exact: ``c e^{j(a pi/2 - w tau)} (a w^(a-1) - j tau w^a)``."""
        w = np.asarray(w_rad_s, dtype=float)
        out = np.zeros(w.shape, dtype=complex)
        for t in self.terms:
            rot = t.coef * np.exp(1j * (t.order * np.pi / 2 - w * t.delay_s))
            d = np.zeros(w.shape, dtype=complex)
            if t.order != 0.0:
                with np.errstate(divide="ignore", over="ignore"):
                    d = d + t.order * np.power(w, t.order - 1.0)
            if t.delay_s:
                d = d - 1j * t.delay_s * np.power(w, t.order)
            out = out + rot * d
        return out

    def at_jw_and_dw(self, w_rad_s) -> tuple[np.ndarray, np.ndarray]:
        """``(at_jw(w), at_jw_dw(w))`` in one broadcast: the powers ``w^a`` and rotations ``e^{j(a pi/2 - w tau)}``
        computed once for both (the refinements of Ms and of the slope of ``|1 + L|`` need the value and the
        derivative at the same points, a few points a call). Terms added in order, as the two methods add them;
        large or non-finite inputs take the two methods themselves."""
        w = np.asarray(w_rad_s, dtype=float)
        if not self.terms or not (w.size * len(self.terms) <= _BROADCAST_LIMIT and np.isfinite(w).all()):
            return self.at_jw(w), self.at_jw_dw(w)
        c, a, tau, unit, delayed = _term_arrays(self.terms)
        wk = w[..., None]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            pw = np.power(wk, a)
            rot = np.exp(1j * (a * np.pi / 2 - wk * tau)) if delayed else unit
            crot = c * rot
            slope = np.where(a != 0.0, a * np.power(wk, a - 1.0), 0.0) - np.where(tau != 0.0, 1j * tau * pw, 0.0)
            value = np.add.accumulate((c * pw) * rot, axis=-1)[..., -1]
            deriv = np.add.accumulate(crot * slope, axis=-1)[..., -1]
        return value, deriv

    def polynomial_coefficients(self, degree: int | None = None) -> np.ndarray:
        """The coefficients, highest power first, of a delay-free integer-order quasi-polynomial (a polynomial in
        s), padded with leading zeros to ``degree`` (its own by default; ``[0.]`` for the zero one)."""
        if self.has_delay or not self.is_integer_order:
            raise ValueError("polynomial_coefficients needs a delay-free integer-order quasi-polynomial")
        own = 0 if self.is_zero else int(round(self.degree))
        deg = own if degree is None else int(degree)
        if deg < own:
            raise ValueError(f"polynomial_coefficients: degree {deg} is below the polynomial's own, {own}")
        c = np.zeros(deg + 1)
        for t in self.terms:
            c[deg - int(round(t.order))] += t.coef
        return c

    def jw_parts(self) -> tuple[tuple[list[float], list[float]], tuple[list[float], list[float]]]:
        """``Q(jw) = A(w) + j B(w)`` for a delay-free Q: ``((a_coefs, powers), (b_coefs, powers))``.

        Integer orders use exact signs, so ``cos(pi/2)`` is 0, not 6e-17.
        """
        if self.has_delay:
            raise ValueError("jw_parts needs a delay-free quasi-polynomial")
        re_c, im_c, pw = [], [], []
        for t in self.terms:
            cr, ci = _unit_jpow(t.order)
            re_c.append(t.coef * cr)
            im_c.append(t.coef * ci)
            pw.append(t.order)
        return (re_c, pw), (im_c, list(pw))

    # ----- display ---------------------------------------------------------------
    def __str__(self) -> str:
        if not self.terms:
            return "0"
        parts = []
        for t in self.terms:
            c = f"{t.coef:.6g}"
            s = "" if t.order == 0 else (" s" if t.order == 1 else f" s^{t.order:g}")
            d = f" exp(-{t.delay_s:g} s)" if t.delay_s else ""
            parts.append(f"{c}{s}{d}")
        return " + ".join(parts).replace("+ -", "- ")
