"""Relay tuning rules with derivative action (issue 11): ZN and Tyreus-Luyben PID from (Ku, Pu), the FOTD model
through the static gain and the ultimate point, and that model's AMIGO PID/PI and F-MIGO FO-PI rules."""

import math

import pytest

from autotune.analysis.margins import margins
from autotune.analysis.relay import RelaySettings, relay_test
from autotune.analysis.tuning_rules import PID_RULE_NAMES, derivative_rules, fotd_from_ultimate, fotd_rules
from autotune.errors import ModelError
from autotune.io.problem_file import load_problem
from autotune.models.controllers import FOPID, loop
from autotune.models.parse import parse_tf

FOTD_PLANTS = [(1.0, 1.0, 1.0), (2.0, 0.2, 3.0), (0.5, 1.0, 0.1), (1.0, 0.1, 10.0)]


def test_ultimate_cycle_pid_rules_by_hand():
    """Ku = 2, Pu = 4: ZN Kc = 1.2, Ti = 2, Td = 0.5; TL Kc = 2/2.2, Ti = 8.8, Td = 4/6.3; filters Td/10."""
    rules, notes = derivative_rules(2.0, 4.0)
    zn, tl = rules["ziegler_nichols_pid"], rules["tyreus_luyben_pid"]
    assert (zn.kp, zn.ki, zn.kd, zn.tf_s) == pytest.approx((1.2, 0.6, 0.6, 0.05), rel=1e-15)
    kc = 2.0 / 2.2
    assert (tl.kp, tl.ki, tl.kd, tl.tf_s) == pytest.approx((kc, kc / 8.8, kc * 4 / 6.3, 0.4 / 6.3), rel=1e-15)
    assert zn.family == tl.family == "pid"
    assert set(rules) == {"ziegler_nichols_pid", "tyreus_luyben_pid"} and "static gain" in notes[0]


@pytest.mark.parametrize("k, l, t", FOTD_PLANTS)
def test_fotd_fit_recovers_an_fotd_plant_from_its_exact_ultimate_point(k, l, t):
    """Ku = the exact GM of G itself, Pu = 2 pi / w_pc: the fit returns (K, L, T) of K e^{-L s}/(T s + 1)."""
    g = parse_tf(f"{k} exp(-{l} s)/({t} s + 1)")
    m = margins(loop(FOPID(1.0, 0.0, 1.0), g))
    fit = fotd_from_ultimate(k, m.gm_abs, 2 * math.pi / m.wpc_rad_s)
    assert fit == pytest.approx((k, l, t), rel=1e-10)


@pytest.mark.parametrize("k, l, t", FOTD_PLANTS)
def test_amigo_pid_meets_its_robustness_target_on_fotd_plants(k, l, t):
    """The AMIGO PID rule was fitted for Ms ~ 1.4 (Astrom & Hagglund 2004): measured 1.436-1.447 over tau = L/(L+T)
    = 0.01 .. 0.91 here; a wrong constant moves it far out of [1.40, 1.50]."""
    g = parse_tf(f"{k} exp(-{l} s)/({t} s + 1)")
    ms = margins(loop(fotd_rules(k, l, t)["amigo_pid"], g)).ms
    assert 1.40 <= ms <= 1.50, ms


def test_fotd_rules_by_hand():
    """K = L = T = 1: AMIGO PI Kc = 0.15 + 0.1 = 0.25, Ti = 0.35 + 13/20 = 1; F-MIGO tau = 0.5: lam = 1,
    Kp = 0.2978/0.50307, Ki = Kp (0.25 - 1.701 + 2.405)/0.8578; AMIGO PID Kc = 0.65, Ti = 1.2/1.1, Td = 0.5/1.3."""
    r = fotd_rules(1.0, 1.0, 1.0)
    assert (r["amigo_pi_fotd"].kp, r["amigo_pi_fotd"].ki) == pytest.approx((0.25, 0.25), rel=1e-15)
    kp = 0.2978 / 0.50307
    assert (r["f_migo"].kp, r["f_migo"].ki, r["f_migo"].lam) == pytest.approx((kp, kp * 0.954 / 0.8578, 1.0), rel=1e-14)
    kc, ti, td = 0.65, 1.2 / 1.1, 0.5 / 1.3
    a = r["amigo_pid"]
    assert (a.kp, a.ki, a.kd, a.tf_s) == pytest.approx((kc, kc / ti, kc * td, td / 10), rel=1e-14)
    assert [fotd_rules(1.0, lf, 1.0 - lf)["f_migo"].lam for lf in (0.05, 0.2, 0.5, 0.7)] == [0.7, 0.9, 1.0, 1.1]
    with pytest.raises(ModelError, match="L > 0"):
        fotd_rules(1.0, 0.0, 1.0)


def test_relay_experiment_carries_the_derivative_rules():
    """The seed's relay: PID rules from (Ku, Pu), the FOTD ones through its static gain; in the JSON too."""
    p = load_problem("problems/dc_motor_table1.toml")
    r = relay_test(p.plant, RelaySettings(**dict(p.relay)))
    assert r.converged and set(r.derivative_rules) == set(PID_RULE_NAMES)
    d = r.as_dict()["derivative_rules"]
    assert set(d["ziegler_nichols_pid"]) == {"kp", "ki", "lam", "kd", "mu", "tf_s"}
    assert d["ziegler_nichols_pid"]["kp"] == pytest.approx(0.6 * r.ku, rel=1e-15)
    assert any(n.startswith("FOTD fit through K and the ultimate point") for n in r.notes)


def test_no_fotd_model_below_the_ultimate_gain():
    """K Ku <= 1 (the plant's static gain below the ultimate point's): no FOTD model, said so."""
    assert fotd_from_ultimate(0.5, 1.5, 2.0) is None
    rules, notes = derivative_rules(1.5, 2.0, static_gain=0.5)
    assert set(rules) == {"ziegler_nichols_pid", "tyreus_luyben_pid"} and "no FOTD model" in notes[0]


def test_rules_take_numpy_numbers_and_name_a_bad_argument():
    """The rules read numbers as every model does (``errors.finite_real``): numpy integers and floats are numbers
    (the rules' own check refused np.int64 before), a bool, NaN or a string is an error naming the argument."""
    import numpy as np

    assert fotd_rules(np.int64(1), np.float32(1.0), 1)["amigo_pi_fotd"].kp == pytest.approx(0.25, rel=1e-7)
    assert derivative_rules(np.int64(2), np.float64(4.0))[0]["ziegler_nichols_pid"].kp == pytest.approx(1.2, rel=1e-15)
    for bad, name in ((True, "K"), (float("nan"), "K"), ("1", "K")):
        with pytest.raises(ModelError, match=rf"FOTD rules: {name} must be a finite real number"):
            fotd_rules(bad, 1.0, 1.0)
    with pytest.raises(ModelError, match=r"tuning rules: pu_s must be a finite real number, got inf"):
        derivative_rules(2.0, float("inf"))
