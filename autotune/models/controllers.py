"""The controllers autotune tunes: ``C(s) = Kp + Ki / s**lam + Kd s**mu / (tf s + 1)`` (FO-PID).

FO-PI is ``Kd = 0``; the integer PI is ``lam = 1, Kd = 0``; the integer PID ``lam = mu = 1``, its derivative
filtered by the time constant ``tf_s`` (0: the ideal derivative). Ki *divides* s**lam.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from autotune.errors import ModelError, finite_real
from autotune.models.fractional_tf import FractionalTF


#: Largest |Kp|, |Ki|, |Kd|: the exact analysis squares products of loop coefficients (1e100^2 * 1e100 fits
#: in double precision, 1e308 does not).
MAX_GAIN = 1e100
#: Smallest nonzero |Kp|, |Ki|, |Kd| accepted from the user (CLI options, problem-file bounds): smaller
#: ones underflow parts of the exact analysis (a 1e-320 Kp overflowed a break-frequency ratio). FOPID
#: itself accepts them (its frequency response is exact); the analyses answer or raise AnalysisError.
MIN_GAIN = 1e-100


@dataclass(frozen=True, slots=True)
class FOPID:
    """Fractional-order PID ``Kp + Ki / s**lam + Kd s**mu / (tf_s s + 1)``.

    Orders ``lam`` and ``mu`` are real, in ``[0, 2]``; gains are finite reals; the derivative filter's time
    constant ``tf_s`` (seconds) is >= 0, 0 for the ideal derivative; without derivative action (Kd = 0) the
    design has ``tf_s = 0`` and ``mu = 1`` whatever was given (one design, one value).
    """

    kp: float
    ki: float
    lam: float = 1.0
    kd: float = 0.0
    mu: float = 1.0
    tf_s: float = 0.0

    def __post_init__(self):
        for name in ("kp", "ki", "lam", "kd", "mu", "tf_s"):
            v = finite_real(getattr(self, name), f"controller {name}")
            object.__setattr__(self, name, v)
            if name in ("kp", "ki", "kd") and abs(float(v)) > MAX_GAIN:
                raise ModelError(f"controller {name} = {float(v):g}: |{name}| must be <= {MAX_GAIN:g} (products of the "
                                 "loop's coefficients, squared by the exact analysis, would overflow)")
        if not 0.0 <= self.lam <= 2.0:
            raise ModelError(f"controller lam must be in [0, 2], got {self.lam}")
        if not 0.0 <= self.mu <= 2.0:
            raise ModelError(f"controller mu must be in [0, 2], got {self.mu}")
        if self.tf_s < 0.0 or 0.0 < self.tf_s < MIN_GAIN or self.tf_s > MAX_GAIN:
            raise ModelError(f"controller tf_s (the derivative filter's time constant) must be 0 (no filter) or in "
                             f"[{MIN_GAIN:g}, {MAX_GAIN:g}] s, got {self.tf_s}")
        if self.kd == 0.0:   # no derivative action: no filter, mu = 1 (one design, one value)
            object.__setattr__(self, "tf_s", 0.0)
            object.__setattr__(self, "mu", 1.0)

    @property
    def family(self) -> str:
        if self.kd != 0.0:
            return "pid" if self.lam == 1.0 and self.mu == 1.0 else "fopid"
        return "pi" if self.lam == 1.0 else "fopi"

    def derivative(self) -> FractionalTF:
        """The derivative action ``Kd s^mu / (tf_s s + 1)`` alone."""
        den = [(self.tf_s, 1.0), (1.0, 0.0)] if self.tf_s else [(1.0, 0.0)]
        return FractionalTF.from_terms([(self.kd, self.mu)], den)

    def tf(self) -> FractionalTF:
        """``(Kd s^(lam+mu) + (Kp s^lam + Ki)(tf s + 1)) / (s^lam (tf s + 1))`` as an exact FractionalTF."""
        num = [(self.kp, self.lam), (self.ki, 0.0)]
        den = [(1.0, self.lam)]
        if self.kd and self.tf_s:
            num += [(self.kp * self.tf_s, self.lam + 1.0), (self.ki * self.tf_s, 1.0)]
            den.append((self.tf_s, self.lam + 1.0))
        if self.kd:
            num.append((self.kd, self.lam + self.mu))
        return FractionalTF.from_terms(num, den)

    def high_frequency_gain(self) -> float:
        """The noise gain: ``sup_w |Kp + Kd (jw)^mu / (tf jw + 1)|``, the controller without its integral action
        (with lam = 0 its Ki is a proportional term and counts), what measurement noise sees at high frequency.
        Kp without derivative action; Kp + Kd/tf for a filtered integer PID (the limit); inf for an improper
        derivative (ideal with mu > 0, filtered with mu > 1). A filtered derivative with mu < 1 rises to a peak
        and falls back to Kp only like w^(mu - 1): the peak counts, not the limit (at mu = 0.999997 the limit Kp
        was 0.92 while |C| stays ~10 over every frequency a loop meets). Found on a log grid (60 points per
        decade over 14 decades around the filter's corner) and refined by golden sections (50 steps): bounded."""
        base = self.kp + (self.ki if self.lam == 0.0 else 0.0)
        if not self.kd:
            return abs(base)
        if self.mu > 0.0 and not (self.tf_s and self.mu <= 1.0):
            return math.inf
        if self.mu == 0.0 and not self.tf_s:
            return abs(base + self.kd)
        if self.mu == 1.0:   # monotone to the limit for same-sign gains; the grid below covers the others
            limit = abs(base + self.kd / self.tf_s)
        else:
            limit = abs(base)
        import numpy as np

        def mag(x):
            w = np.exp(x)
            with np.errstate(all="ignore"):
                return np.abs(base + self.kd * (1j * w) ** self.mu / (self.tf_s * 1j * w + 1.0))

        x0 = -math.log(self.tf_s)
        x = np.linspace(x0 - 7 * math.log(10), x0 + 7 * math.log(10), 841)
        m = mag(x)
        i = int(np.argmax(m))
        lo, hi = x[max(i - 1, 0)], x[min(i + 1, x.size - 1)]
        g = (math.sqrt(5.0) - 1.0) / 2.0
        for _ in range(50):
            a, b = hi - g * (hi - lo), lo + g * (hi - lo)
            if mag(a) >= mag(b):
                hi = b
            else:
                lo = a
        return float(max(limit, float(m[i]), float(mag(0.5 * (lo + hi)))))

    def as_dict(self) -> dict[str, float]:
        return {"kp": self.kp, "ki": self.ki, "lam": self.lam, "kd": self.kd, "mu": self.mu, "tf_s": self.tf_s}

    def __str__(self) -> str:
        s = f"{self.kp:.6g} + {self.ki:.6g}/s^{self.lam:g}"
        if self.kd:
            s += f" + {self.kd:.6g} s^{self.mu:g}"
            if self.tf_s:
                s += f"/({self.tf_s:.6g} s + 1)"
        return s


def fopi(kp: float, ki: float, lam: float) -> FOPID:
    """FO-PI^lam ``Kp + Ki / s**lam``."""
    return FOPID(kp, ki, lam)


def pi(kp: float, ki: float) -> FOPID:
    """Integer PI ``Kp + Ki / s``."""
    return FOPID(kp, ki, 1.0)


@functools.lru_cache(maxsize=256)   # an evaluation builds its design's loop once for every metric (by content)
def loop(controller: FOPID, plant: FractionalTF) -> FractionalTF:
    """Open loop ``L = C G`` (unity negative feedback around it)."""
    return controller.tf().series(plant)
