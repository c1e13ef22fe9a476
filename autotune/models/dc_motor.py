"""Armature-voltage-controlled DC motor, voltage -> angular speed.

``G(s) = K / ((J s + b)(L s + R) + K^2)`` (K = Kt = Kb). With the seed's Table I
(J = 0.03 kg m^2, b = 0.019 N m s, K = 0.1331, R = 6 ohm, L = 4.5 mH) this is
``1.01051 / (0.00102494 s^2 + 1.36723 s + 1)``. The seed's eq. (9) prints the
s^2 coefficient as 0.0021025, a typo: J L / (b R + K^2) = 0.00102494.
"""

from __future__ import annotations

from dataclasses import dataclass

from autotune.errors import ModelError, finite_real
from autotune.models.fractional_tf import FractionalTF


@dataclass(frozen=True, slots=True)
class DCMotor:
    """Physical parameters in SI units."""

    J_kg_m2: float
    b_N_m_s: float
    K_N_m_per_A: float
    R_ohm: float
    L_H: float

    def __post_init__(self):
        for name in ("J_kg_m2", "b_N_m_s", "K_N_m_per_A", "R_ohm", "L_H"):
            v = finite_real(getattr(self, name), f"dc_motor.{name}")
            if v < 0 or (v == 0 and name in ("K_N_m_per_A",)):
                raise ModelError(f"dc_motor.{name} must be {'> 0' if name == 'K_N_m_per_A' else '>= 0'}, got {v}")
        if self.J_kg_m2 == 0 and self.L_H == 0 and self.b_N_m_s * self.R_ohm + self.K_N_m_per_A**2 == 0:
            raise ModelError("dc_motor: parameters give a zero denominator")

    def tf(self, normalize: bool = True) -> FractionalTF:
        """Voltage-to-speed transfer function; ``normalize`` scales the constant term to 1."""
        J, b, K, R, L = self.J_kg_m2, self.b_N_m_s, self.K_N_m_per_A, self.R_ohm, self.L_H
        a2, a1, a0 = J * L, J * R + b * L, b * R + K * K
        scale = a0 if normalize and a0 != 0 else 1.0
        return FractionalTF.from_terms([(K / scale, 0)], [(a2 / scale, 2), (a1 / scale, 1), (a0 / scale, 0)])


#: Table I of the seed paper.
TABLE_I = DCMotor(J_kg_m2=0.03, b_N_m_s=0.019, K_N_m_per_A=0.1331, R_ohm=6.0, L_H=4.5e-3)


def table1_plant() -> FractionalTF:
    """The plant derived from the seed's Table I (the default; eq. 9 has a typo)."""
    return TABLE_I.tf()


def eq9_plant() -> FractionalTF:
    """The seed's eq. (9) as printed: ``1.01 / (0.0021025 s^2 + 1.367 s + 1)``."""
    return FractionalTF.from_terms([(1.01, 0)], [(0.0021025, 2), (1.367, 1), (1.0, 0)])
