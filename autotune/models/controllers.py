"""The controllers autotune tunes: ``C(s) = Kp + Ki / s**lam + Kd s**mu`` (FO-PID).

FO-PI is ``Kd = 0``; the integer PI is ``lam = 1, Kd = 0``. Ki *divides* s**lam.
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass

from autotune.errors import ModelError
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
    """Fractional-order PID ``Kp + Ki / s**lam + Kd s**mu``.

    Orders ``lam`` and ``mu`` are real, in ``[0, 2]``; gains are finite reals.
    """

    kp: float
    ki: float
    lam: float = 1.0
    kd: float = 0.0
    mu: float = 1.0

    def __post_init__(self):
        for name in ("kp", "ki", "lam", "kd", "mu"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ModelError(f"controller {name} must be a finite real number, got {v!r}")
            object.__setattr__(self, name, float(v))
            if name in ("kp", "ki", "kd") and abs(float(v)) > MAX_GAIN:
                raise ModelError(f"controller {name} = {float(v):g}: |{name}| must be <= {MAX_GAIN:g} (products of the "
                                 "loop's coefficients, squared by the exact analysis, would overflow)")
        if not 0.0 <= self.lam <= 2.0:
            raise ModelError(f"controller lam must be in [0, 2], got {self.lam}")
        if not 0.0 <= self.mu <= 2.0:
            raise ModelError(f"controller mu must be in [0, 2], got {self.mu}")

    @property
    def family(self) -> str:
        if self.kd != 0.0:
            return "fopid"
        return "pi" if self.lam == 1.0 else "fopi"

    def tf(self) -> FractionalTF:
        """``(Kd s^(lam+mu) + Kp s^lam + Ki) / s^lam`` as an exact FractionalTF."""
        num = [(self.kp, self.lam), (self.ki, 0.0)]
        if self.kd:
            num.append((self.kd, self.lam + self.mu))
        return FractionalTF.from_terms(num, [(1.0, self.lam)])

    def as_dict(self) -> dict[str, float]:
        return {"kp": self.kp, "ki": self.ki, "lam": self.lam, "kd": self.kd, "mu": self.mu}

    def __str__(self) -> str:
        s = f"{self.kp:.6g} + {self.ki:.6g}/s^{self.lam:g}"
        if self.kd:
            s += f" + {self.kd:.6g} s^{self.mu:g}"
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
