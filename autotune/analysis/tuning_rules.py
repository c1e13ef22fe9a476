"""Tuning rules from a relay experiment's ultimate point (Ku, Pu) and the plant's static gain K: the classic PI and
PID rules, the first-order-plus-dead-time (FOTD) fit they imply, and the rules of that model (AMIGO PI and PID,
F-MIGO FO-PI). Every rule names the source of its constants; every controller is an exact :class:`FOPID`.

The PID rules give an ideal derivative ``Kc Td s``; it is filtered here by ``tf = Td / N``, N = 10 (the usual
filter of an industrial PID; stated with the rule), so that u(0+) of a setpoint step is finite.
"""

from __future__ import annotations

import math

from autotune.errors import ModelError, finite_real
from autotune.models.controllers import FOPID

#: Names of the PI tuning rules of :func:`tuning_rules`, in order. ``amigo_frequency``
#: needs the plant's static gain and is left out without it.
RULE_NAMES = ("ziegler_nichols", "tyreus_luyben", "amigo_frequency")
#: the PID and FO-PI rules of :func:`derivative_rules` (the FOTD ones need the static gain and K Ku > 1)
PID_RULE_NAMES = ("ziegler_nichols_pid", "tyreus_luyben_pid", "amigo_pid", "amigo_pi_fotd", "f_migo")
#: the derivative filter of a rule's PID: tf = Td / PID_FILTER_N
PID_FILTER_N = 10.0


def _ultimate(ku: float, pu_s: float) -> tuple[float, float]:
    ku_, pu = finite_real(ku, "tuning rules: ku"), finite_real(pu_s, "tuning rules: pu_s")
    if not (ku_ > 0 and pu > 0):
        raise ModelError(f"tuning rules: need ku > 0 and pu_s > 0, got ku = {ku}, pu_s = {pu_s}")
    return ku_, pu


def tuning_rules(ku: float, pu_s: float, static_gain: float | None = None) -> dict[str, FOPID]:
    """PI controllers ``Kc (1 + 1/(Ti s))`` = ``FOPID(Kc, Kc/Ti, 1)`` from (Ku, Pu).

    - ``ziegler_nichols``: Kc = 0.45 Ku, Ti = Pu/1.2 (Ziegler & Nichols, "Optimum
      settings for automatic controllers", Trans. ASME 64, 1942; the seed's rule).
    - ``tyreus_luyben``: Kc = Ku/3.2, Ti = 2.2 Pu (Tyreus & Luyben, "Tuning PI
      controllers for integrator/dead time processes", Ind. Eng. Chem. Res. 31, 1992).
    - ``amigo_frequency``: Kc = 0.16 Ku, Ti = Pu/(1 + 4.5 kappa), kappa = 1/(K Ku) with
      K the plant's static gain (Astrom & Hagglund, "Revisiting the Ziegler-Nichols
      tuning rules for PI control, part II: the frequency response method", Asian J.
      Control 6(4), 2004; *Advanced PID Control*, ISA 2006, ch. 7; robust, Ms ~ 1.4).
      Only with ``static_gain`` > 0 given (``inf`` for an integrating plant: kappa = 0).

    Ku and Pu are taken as given: a relay Ku is a describing-function estimate.
    """
    ku_, pu = _ultimate(ku, pu_s)
    rules = {"ziegler_nichols": (0.45 * ku_, pu / 1.2), "tyreus_luyben": (ku_ / 3.2, 2.2 * pu)}
    if static_gain is not None:
        k = float(static_gain)
        if not k > 0:
            raise ModelError(f"tuning rules: amigo_frequency needs static_gain > 0, got {static_gain}")
        kappa = 0.0 if math.isinf(k) else 1.0 / (k * ku_)
        rules["amigo_frequency"] = (0.16 * ku_, pu / (1.0 + 4.5 * kappa))
    return {name: FOPID(kc, kc / ti, 1.0) for name, (kc, ti) in rules.items()}


def fotd_from_ultimate(static_gain: float, ku: float, pu_s: float) -> tuple[float, float, float] | None:
    """``(K, L, T)`` of the FOTD model ``K e^(-L s)/(T s + 1)`` through the static gain and the ultimate point:
    ``|G(j wu)| = 1/Ku`` gives ``T = sqrt((K Ku)^2 - 1)/wu``, the phase -pi gives ``L = (pi - atan(T wu))/wu``
    (the two-point fit of Astrom & Hagglund, *PID Controllers: Theory, Design, and Tuning*, ISA 1995, sec. 2.7).
    None when no such model exists (K Ku <= 1: the static gain does not exceed the ultimate point's, e.g. an
    integrating or a non-monotone plant)."""
    ku_, pu = _ultimate(ku, pu_s)
    k = finite_real(static_gain, "FOTD fit: static_gain")
    if not (k > 0 and k * ku_ > 1.0):
        return None
    wu = 2.0 * math.pi / pu
    t = math.sqrt((k * ku_) ** 2 - 1.0) / wu
    return k, (math.pi - math.atan(t * wu)) / wu, t


def _pid(kc: float, ti: float, td: float) -> FOPID:
    return FOPID(kc, kc / ti, 1.0, kc * td, 1.0, td / PID_FILTER_N if td > 0 else 0.0)


def fotd_rules(k: float, l_s: float, t_s: float) -> dict[str, FOPID]:
    """The FOTD model's rules (L > 0, T >= 0):

    - ``amigo_pid``: Kc = (0.2 + 0.45 T/L)/K, Ti = (0.4 L + 0.8 T) L/(L + 0.1 T), Td = 0.5 L T/(0.3 L + T)
      (Astrom & Hagglund, "Revisiting the Ziegler-Nichols step response method for PID control", J. Process
      Control 14, 2004), filtered by Td/10;
    - ``amigo_pi_fotd``: Kc = 0.15/K + (0.35 - L T/(L + T)^2) T/(K L), Ti = 0.35 L + 13 L T^2/(T^2 + 12 L T + 7 L^2)
      (the same paper's PI rule);
    - ``f_migo``: the FO-PI of Chen, Bhaskaran & Xue, "Practical tuning rule development for fractional order
      proportional and integral controllers", ASME J. Comput. Nonlinear Dynam. 3(2), 2008, with tau = L/(L + T):
      lam = 1.1 (tau >= 0.6), 1.0 (0.4 <= tau < 0.6), 0.9 (0.1 <= tau < 0.4), 0.7 (tau < 0.1);
      Kp = 0.2978/(K (tau + 0.00307)), Ki = Kp (tau^2 - 3.402 tau + 2.405)/(0.8578 T) (the constants as FOMCON's
      ``fmigotune`` states them).
    """
    k, l_, t = (finite_real(v, f"FOTD rules: {n}") for n, v in (("K", k), ("L", l_s), ("T", t_s)))
    if not (k > 0 and l_ > 0 and t >= 0):
        raise ModelError(f"FOTD rules: need K > 0, L > 0, T >= 0, got K = {k}, L = {l_}, T = {t}")
    out = {"amigo_pid": _pid((0.2 + 0.45 * t / l_) / k, (0.4 * l_ + 0.8 * t) * l_ / (l_ + 0.1 * t),
                             0.5 * l_ * t / (0.3 * l_ + t))}
    kc = 0.15 / k + (0.35 - l_ * t / (l_ + t) ** 2) * t / (k * l_)
    ti = 0.35 * l_ + 13.0 * l_ * t * t / (t * t + 12.0 * l_ * t + 7.0 * l_ * l_)
    out["amigo_pi_fotd"] = FOPID(kc, kc / ti, 1.0)
    if t > 0:
        tau = l_ / (l_ + t)
        lam = 1.1 if tau >= 0.6 else 1.0 if tau >= 0.4 else 0.9 if tau >= 0.1 else 0.7
        kp = 0.2978 / (k * (tau + 0.00307))
        out["f_migo"] = FOPID(kp, kp * (tau * tau - 3.402 * tau + 2.405) / (0.8578 * t), lam)
    return out


def derivative_rules(ku: float, pu_s: float, static_gain: float | None = None) -> tuple[dict[str, FOPID], list[str]]:
    """The PID rules of (Ku, Pu), and the FOTD model's (:func:`fotd_rules`) where the static gain gives one;
    with notes on what was left out and why.

    - ``ziegler_nichols_pid``: Kc = 0.6 Ku, Ti = Pu/2, Td = Pu/8 (Ziegler & Nichols 1942);
    - ``tyreus_luyben_pid``: Kc = Ku/2.2, Ti = 2.2 Pu, Td = Pu/6.3 (Tyreus & Luyben 1992);
    both filtered by Td/10."""
    ku_, pu = _ultimate(ku, pu_s)
    out = {"ziegler_nichols_pid": _pid(0.6 * ku_, pu / 2.0, pu / 8.0),
           "tyreus_luyben_pid": _pid(ku_ / 2.2, 2.2 * pu, pu / 6.3)}
    notes = []
    if static_gain is None or not static_gain > 0 or math.isinf(static_gain):
        notes.append("amigo_pid, amigo_pi_fotd, f_migo left out: they need a finite positive static gain")
        return out, notes
    model = fotd_from_ultimate(static_gain, ku_, pu)
    if model is None:
        notes.append(f"amigo_pid, amigo_pi_fotd, f_migo left out: no FOTD model through K = {static_gain:.6g} and "
                     f"the ultimate point (K Ku = {static_gain * ku_:.6g} <= 1)")
        return out, notes
    out.update(fotd_rules(*model))
    k, l_, t = model
    notes.append(f"FOTD fit through K and the ultimate point: K = {k:.6g}, L = {l_:.6g} s, T = {t:.6g} s")
    return out, notes


__all__ = ["PID_FILTER_N", "PID_RULE_NAMES", "RULE_NAMES", "derivative_rules", "fotd_from_ultimate", "fotd_rules",
           "tuning_rules"]
