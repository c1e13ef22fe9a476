"""Fractional-order transfer functions with dead time, exact.

``G(s) = N(s) / D(s)`` where N and D are quasi-polynomials: sums of
``c s**a exp(-s tau)`` with real orders ``a >= 0``. The common case is a
fractional rational function times a pure delay, ``N0(s)/D0(s) exp(-s delay_s)``;
unity feedback of a delayed loop stays exact because delays live in the terms.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from autotune.errors import ImproperLoopError, ModelError
from autotune.models.quasipolynomial import QuasiPolynomial, Term


@dataclass(frozen=True, slots=True)
class FractionalTF:
    """``num(s) / den(s)``, frozen and hashable. Build with :meth:`from_terms`.

    ``hidden_origin_order``: the order k of a factor ``s^k`` that a product of two systems cancelled
    between them (:meth:`series`: a pole of C at s = 0 against a zero of G there, or the reverse).
    The transfer function is the reduced one, but the interconnection keeps that mode: the
    closed loop of ``L = C G`` is then not internally stable (``C/(1 + L)`` or ``G/(1 + L)`` keeps
    the factor ``s^-k``: the control signal or the output grows), which
    :func:`autotune.analysis.stability.closed_loop_stability` reports. A factor ``s^k`` common to
    one system's own numerator and denominator (``Kp s^lam / s^lam`` with Ki = 0) is cancelled and
    not counted: it is no mode of that system.
    """

    num: QuasiPolynomial
    den: QuasiPolynomial
    hidden_origin_order: float = 0.0
    #: the hash, computed on first use (as QuasiPolynomial's)
    _hash: int | None = field(default=None, init=False, repr=False, compare=False)

    def __hash__(self) -> int:
        h = self._hash
        if h is None:
            h = hash((self.num, self.den, self.hidden_origin_order))
            object.__setattr__(self, "_hash", h)
        return h

    def __post_init__(self):
        if self.den.is_zero:
            raise ModelError("denominator is zero or empty")
        # cancel a common factor s**k exactly (Kp s^lam / s^lam is Kp, not a pole-zero pair at 0). A zero
        # numerator cancels nothing: the denominator of 0 * G is G's, and 1 + 0 * G = 0 has G's poles
        # (C = 0 on 1/(s (s + 1)) leaves the pole at s = 0 in the loop)
        k = 0.0 if self.num.is_zero else min(self.num.lowest_order, self.den.lowest_order)
        if k > 0:
            object.__setattr__(self, "num", self.num.shift(order=-k))
            object.__setattr__(self, "den", self.den.shift(order=-k))
        h = float(self.hidden_origin_order)
        if not (h >= 0.0 and np.isfinite(h)):
            raise ModelError(f"hidden_origin_order must be finite and >= 0, got {self.hidden_origin_order!r}")
        object.__setattr__(self, "hidden_origin_order", round(h, 12) + 0.0)

    @property
    def reduced(self) -> "FractionalTF":
        """The same transfer function without the record of a cancelled mode at s = 0."""
        return FractionalTF(self.num, self.den) if self.hidden_origin_order else self

    # ----- construction ----------------------------------------------------------
    @classmethod
    def from_terms(cls, num: Iterable, den: Iterable, delay_s: float = 0.0) -> "FractionalTF":
        """From ``(coefficient, order)`` pairs; ``delay_s`` is a dead time on the numerator.

        >>> G = FractionalTF.from_terms([(1.01, 0)], [(0.0021025, 2), (1.367, 1), (1, 0)])
        >>> round(float(abs(G.freqresp(1.0))), 6)
        0.596757
        """
        num_qp = QuasiPolynomial.from_terms(num, where="num")
        den_qp = QuasiPolynomial.from_terms(den, where="den")
        if den_qp.is_zero:
            raise ModelError("den: denominator is zero or empty")
        if num_qp.is_zero:  # the zero system (e.g. C = Kp + Ki/s^lam with Kp = Ki = 0) has no dynamics
            den_qp = QuasiPolynomial.constant(1.0)
        if den_qp.has_delay:
            raise ModelError("den: put dead time in delay_s, not in denominator terms")
        try:
            delay = float(delay_s)
        except (TypeError, ValueError):
            raise ModelError(f"delay_s must be a real number, got {delay_s!r}") from None
        if not np.isfinite(delay) or delay < 0:
            raise ModelError(f"delay_s must be finite and >= 0, got {delay_s}")
        return cls(num_qp.shift(delay_s=delay), den_qp)

    @classmethod
    def gain(cls, k: float) -> "FractionalTF":
        return cls.from_terms([(k, 0)], [(1, 0)])

    @classmethod
    def from_control(cls, sys, delay_s: float = 0.0) -> "FractionalTF":
        """From a SISO continuous-time python-control ``TransferFunction``."""
        try:
            import control
        except ImportError as exc:  # pragma: no cover - control is a core dependency
            raise ModelError("python-control is not installed") from exc
        if not isinstance(sys, control.TransferFunction):
            try:
                sys = control.tf(sys)
            except Exception as exc:
                raise ModelError(f"cannot convert {type(sys).__name__} to a transfer function: {exc}") from None
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ModelError("only SISO transfer functions are supported")
        if not sys.isctime():
            raise ModelError("only continuous-time transfer functions are supported")
        num = np.atleast_1d(np.asarray(sys.num[0][0], dtype=float))
        den = np.atleast_1d(np.asarray(sys.den[0][0], dtype=float))
        return cls.from_terms(
            [(c, len(num) - 1 - i) for i, c in enumerate(num)],
            [(c, len(den) - 1 - i) for i, c in enumerate(den)],
            delay_s=delay_s,
        )

    @classmethod
    def parse(cls, text: str) -> "FractionalTF":
        """From a string such as ``"1/(0.8 s^2.2 + 0.5 s^0.9 + 1)"``; see :mod:`autotune.models.parse`."""
        from autotune.models.parse import parse_tf

        return parse_tf(text)

    # ----- structure -------------------------------------------------------------
    @property
    def delay_s(self) -> float:
        """The pure dead time when ``G = N0/D0 exp(-s T)``; raises otherwise."""
        return self.split_delay()[2]

    def split_delay(self) -> tuple[QuasiPolynomial, QuasiPolynomial, float]:
        """``(N0, D0, T)`` with delay-free N0, D0 and ``G = N0/D0 exp(-s T)``."""
        if self.den.has_delay:
            raise ModelError("this system has delays in its denominator (a closed loop with dead time); it is not N0/D0 exp(-sT)")
        delays = self.num.delays()
        if len(delays) > 1:
            raise ModelError("numerator terms carry different delays; not of the form N0/D0 exp(-sT)")
        delay = delays[0] if delays else 0.0
        return self.num.without_delay(), self.den, delay

    @property
    def is_integer_order(self) -> bool:
        return self.num.is_integer_order and self.den.is_integer_order

    @property
    def relative_degree(self) -> float:
        """``deg den - deg num`` (``+inf`` for the zero system)."""
        return self.den.degree - self.num.degree

    @property
    def is_proper(self) -> bool:
        return self.relative_degree >= -1e-12

    @property
    def is_strictly_proper(self) -> bool:
        return self.relative_degree > 1e-12

    def require_proper(self, what: str = "system") -> None:
        if not self.is_proper:
            raise ImproperLoopError(
                f"{what} is improper: numerator order {self.num.degree:g} exceeds denominator order {self.den.degree:g}"
            )

    def dc_gain(self) -> float:
        """``lim_{s->0} G(s)`` (``+-inf`` for an integrator, 0 for a differentiator)."""
        n0, d0 = self.num.lowest_order, self.den.lowest_order
        if self.num.is_zero:
            return 0.0
        cn = sum(t.coef for t in self.num.terms if t.order == n0)
        cd = sum(t.coef for t in self.den.terms if t.order == d0)
        if n0 > d0:
            return 0.0
        if n0 < d0:
            return float(np.sign(cn / cd) * np.inf)
        return cn / cd

    # ----- evaluation ------------------------------------------------------------
    def __call__(self, s) -> np.ndarray:
        """Evaluate at complex ``s``, principal branch."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.num(s) / self.den(s)

    def freqresp(self, w_rad_s) -> np.ndarray:
        """Complex response ``G(j w)`` at angular frequencies ``w_rad_s`` (rad/s), exact."""
        w = np.asarray(w_rad_s, dtype=float)
        if np.any(~np.isfinite(w)) or np.any(w < 0):
            raise ModelError("w_rad_s must be finite and >= 0")
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.num.at_jw(w) / self.den.at_jw(w)

    # ----- interconnection ---------------------------------------------------------
    def series(self, other: "FractionalTF") -> "FractionalTF":
        """``self * other``; a factor ``s^k`` the two cancel between them is kept as ``hidden_origin_order``."""
        num, den = self.num * other.num, self.den * other.den
        k = 0.0 if num.is_zero else max(min(num.lowest_order, den.lowest_order), 0.0)
        return FractionalTF(num, den, self.hidden_origin_order + other.hidden_origin_order + k)

    def parallel(self, other: "FractionalTF") -> "FractionalTF":
        return FractionalTF(self.num * other.den + other.num * self.den, self.den * other.den,
                            self.hidden_origin_order + other.hidden_origin_order)

    def feedback(self, other: "FractionalTF | None" = None, sign: int = -1) -> "FractionalTF":
        """Closed loop ``G / (1 - sign * G H)``; unity negative feedback by default.

        Exact with dead time: ``N e^{-sT} / (D + N e^{-sT})``.
        """
        if sign not in (-1, 1):
            raise ModelError("sign must be -1 (negative feedback) or +1")
        h = other if other is not None else FractionalTF.gain(1.0)
        loop = self.series(h)
        loop.require_proper("loop G*H")
        den = self.den * h.den - (self.num * h.num).scale(float(sign))
        if den.is_zero:
            raise ModelError("closed loop is degenerate: 1 + G H is identically zero")
        return FractionalTF(self.num * h.den, den, self.hidden_origin_order + h.hidden_origin_order)

    def __mul__(self, other):
        other = _as_tf(other)
        return self.series(other)

    __rmul__ = __mul__

    def __add__(self, other):
        return self.parallel(_as_tf(other))

    __radd__ = __add__

    def __neg__(self):
        return FractionalTF(-self.num, self.den, self.hidden_origin_order)

    def __sub__(self, other):
        return self.parallel(-_as_tf(other))

    def __rsub__(self, other):
        return _as_tf(other).parallel(-self)

    def __rtruediv__(self, other):
        return _as_tf(other).__truediv__(self)

    def __truediv__(self, other):
        other = _as_tf(other)
        if other.num.is_zero:
            raise ModelError("division by the zero system")
        if other.num.has_delay:
            raise ModelError("division by a delayed system would need a time advance")
        return FractionalTF(self.num * other.den, self.den * other.num,
                            self.hidden_origin_order + other.hidden_origin_order)

    def __str__(self) -> str:
        return f"({self.num}) / ({self.den})"


def _as_tf(x) -> FractionalTF:
    if isinstance(x, FractionalTF):
        return x
    if isinstance(x, (int, float, np.floating, np.integer)):
        return FractionalTF.gain(float(x))
    raise ModelError(f"cannot combine a FractionalTF with {type(x).__name__}")


__all__ = ["FractionalTF", "Term", "QuasiPolynomial"]
