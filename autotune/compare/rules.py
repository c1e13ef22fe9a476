"""Tuned controllers against tuning rules on a suite's plants: how much does optimisation, and the fractional
order, buy, and where.

Per plant, under one specification (e.g. min ISE s.t. Ms <= 1.4), each rule's controller is certified against the
same problem as the tuned ones (:func:`autotune.evaluation.evaluate` at certificate fidelity: exact Ms, the
certified ISE):

- ``amigo_pi``: the AMIGO PI rule (Astrom & Hagglund, J. Process Control 14, 2004) on the FOTD model
  ``K e^{-Ls}/(Ts + 1)`` fitted through the plant's static gain and its exact ultimate point
  (:func:`autotune.analysis.tuning_rules.fotd_from_ultimate`; the paper fits the step response instead);
- ``relay_zn_pi``: Ziegler-Nichols PI from a relay experiment on the plant (a symmetric relay +-1, hysteresis 1 % of
  the expected amplitude, 40 ultimate periods long, at most RELAY_MAX_S; describing-function Ku, Pu);
- ``f_migo``: the F-MIGO FO-PI rule (Chen, Bhaskaran & Xue 2008) on the same FOTD model.

A rule without a model (an integrating plant has no static gain: P6; K Ku <= 1; a relay test that does not
settle) is reported as not applicable, with the reason.
"""

from __future__ import annotations

import math

RULES = ("amigo_pi", "relay_zn_pi", "f_migo")
#: the relay experiment's length at most (the relay's stepping takes at most 3e5 steps of 1 ms): a plant too slow
#: to settle within it is reported as such
RELAY_MAX_S = 280.0


def rule_controllers(plant) -> dict[str, tuple]:
    """``{rule: (FOPID or None, why)}`` for the plant (a FractionalTF)."""
    from autotune.analysis.margins import margins
    from autotune.analysis.relay import RelaySettings, relay_test
    from autotune.analysis.tuning_rules import fotd_from_ultimate, fotd_rules
    from autotune.errors import AutotuneError
    from autotune.models.controllers import FOPID, loop

    out: dict[str, tuple] = {}
    why = ""
    fit = None
    try:
        k = plant.dc_gain()
        m = margins(loop(FOPID(1.0, 0.0, 1.0), plant), sensitivity=False)
        if not (math.isfinite(k) and k > 0):
            why = f"no FOTD model: static gain {k:g} (an integrating or non-positive-gain plant)"
        elif m.wpc_rad_s is None or not math.isfinite(m.gm_abs):
            why = "no FOTD model: the plant has no phase crossover (no ultimate point)"
        else:
            fit = fotd_from_ultimate(k, m.gm_abs, 2.0 * math.pi / m.wpc_rad_s)
            if fit is None:
                why = "no FOTD model: K Ku <= 1 (the static gain does not exceed the ultimate point's)"
    except (AutotuneError, ArithmeticError) as exc:
        why = f"no FOTD model: {exc}"
    rules = fotd_rules(*fit) if fit is not None else {}
    out["amigo_pi"] = (rules.get("amigo_pi_fotd"), why)
    out["f_migo"] = (rules.get("f_migo"), why or ("" if "f_migo" in rules else "F-MIGO needs T > 0"))
    try:
        # sized from the exact ultimate point: 40 periods long, hysteresis 1 % of the expected amplitude 4/(pi Ku)
        ultimate = m.wpc_rad_s is not None and math.isfinite(m.gm_abs) and m.gm_abs > 0
        pu = 2.0 * math.pi / m.wpc_rad_s if ultimate else 10.0
        eps = 0.01 * 4.0 / (math.pi * m.gm_abs) if ultimate else 0.01
        t_final = min(max(30.0, 40.0 * pu), RELAY_MAX_S)
        r = relay_test(plant, RelaySettings(high=1.0, low=-1.0, switch_on=-eps, switch_off=eps,
                                            t_final_s=t_final, output_step_s=t_final / 2e4))
        zn = r.pi_rules.get("ziegler_nichols") if r.converged else None
        out["relay_zn_pi"] = (zn, "" if zn is not None else f"relay test did not settle: {r.reason}")
    except (AutotuneError, ArithmeticError) as exc:
        out["relay_zn_pi"] = (None, f"relay test failed: {exc}")
    return out


def rule_rows(problem) -> list[dict]:
    """Each rule's certified objective, Ms and feasibility under ``problem`` (its plant and specification)."""
    from autotune.errors import AutotuneError
    from autotune.evaluation import evaluate

    rows = []
    for name, (c, why) in rule_controllers(problem.plant).items():
        row = {"rule": name, "controller": None if c is None else c.as_dict(), "objective": None, "ms": None,
               "feasible": False, "why": why}
        if c is not None:
            try:
                ev = evaluate(problem, c, "certify")
                row.update(objective=_num(ev.objective) if ev.stable else None, ms=_num(ev.values.get("ms")),
                           feasible=bool(ev.feasible), why="; ".join(ev.reasons))
            except (AutotuneError, ArithmeticError) as exc:
                row["why"] = f"certificate failed: {exc}"
        rows.append(row)
    return rows


def _num(v):
    return None if v is None or not math.isfinite(float(v)) else float(v)


def rules_job(problem) -> list[dict]:
    """Worker side: :func:`rule_rows` (an exception is the job's ``error`` outcome)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return rule_rows(problem)
