"""Relay-feedback experiment: exact limit cycles checked against independent computations.

Golden values come from ../shared/design/numerics.md ("Relay test": a = 0.2, Pu = 2.29 s
continuous, 2.4 s with a 0.1 s sampled relay, no finite limit cycle with an ideal relay)
and from hand analysis (FOPDT limit cycle, ZN / Tyreus-Luyben arithmetic). The seed
orbit is recomputed here as the fixed point of the period map of a hand-built
realisation (scipy expm + fsolve), not with the code under test.
"""

import json
import math

import control
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq, fsolve

from autotune.analysis import relay as relay_mod
from autotune.analysis.relay import RULE_NAMES, RelayResult, RelaySettings, relay_test, tuning_rules
from autotune.errors import AnalysisError, ModelError
from autotune.io.jsonout import dumps
from autotune.models import FOPID, FractionalTF, table1_plant

SEED = RelaySettings(high=1.0, low=0.0, switch_on=0.3, switch_off=0.7)


@pytest.fixture(scope="module")
def seed_run() -> RelayResult:
    return relay_test(table1_plant(), SEED)


def _seed_coefficients():
    g = table1_plant()
    k = g.num.terms[0].coef
    den = {int(t.order): t.coef for t in g.den.terms}
    return k, den[2], den[1], den[0]


def _seed_periodic_orbit():
    """Periodic orbit of the relay loop on the seed plant, independently of autotune.

    State [y, y', u] with y'' = (K u - a0 y - a1 y') / a2. Unknowns: y' at the switch-on
    instant (y = 0.3), the high-phase duration t1 (until y = 0.7) and the low-phase
    duration t2 (back to the same state). Returns (t1, t2, y_min, y_max).
    """
    k, a2, a1, a0 = _seed_coefficients()
    m = np.array([[0.0, 1.0, 0.0], [-a0 / a2, -a1 / a2, k / a2], [0.0, 0.0, 0.0]])

    def flow(x, u, t):
        return (expm(m * t) @ np.array([x[0], x[1], u]))[:2]

    def equations(p):
        v_on, t1, t2 = p
        x_off = flow([0.3, v_on], 1.0, t1)
        x_back = flow(x_off, 0.0, t2)
        return [x_off[0] - 0.7, x_back[0] - 0.3, x_back[1] - v_on]

    v_on, t1, t2 = fsolve(equations, [-0.3 / a1, 1.13, 1.16], xtol=1e-14)
    assert np.max(np.abs(equations([v_on, t1, t2]))) < 1e-12
    x_off = flow([0.3, v_on], 1.0, t1)
    # extremes: y' = 0 shortly after each switch (the stiff mode carries y past the level)
    t_min = brentq(lambda t: flow([0.3, v_on], 1.0, t)[1], 1e-9, 0.05, xtol=1e-16)
    t_max = brentq(lambda t: flow(x_off, 0.0, t)[1], 1e-9, 0.05, xtol=1e-16)
    return t1, t2, flow([0.3, v_on], 1.0, t_min)[0], flow(x_off, 0.0, t_max)[0]


# ----- the seed experiment --------------------------------------------------------------
def test_seed_relay_period_and_amplitude_match_the_periodic_orbit(seed_run):
    r = seed_run
    assert r.converged, r.reason
    t1, t2, y_min, y_max = _seed_periodic_orbit()
    assert r.pu_s == pytest.approx(2.29, abs=0.01)  # numerics.md
    assert r.pu_s == pytest.approx(t1 + t2, abs=1e-9)
    assert r.a == pytest.approx((y_max - y_min) / 2, abs=1e-10)
    # y overshoots both levels by ~3e-5 (the -1333 rad/s mode): a = 0.2 only to 1e-4, not 1e-6
    assert 0.7 < y_max < 0.7 + 1e-4 and 0.3 - 1e-4 < y_min < 0.3
    assert 0 < r.a - 0.2 < 1e-4
    assert r.wu_rad_s == pytest.approx(2 * math.pi / r.pu_s, rel=1e-15)
    assert r.ku == pytest.approx(4 * 0.5 / (math.pi * r.a), rel=1e-15)
    assert r.ku == pytest.approx(3.18, abs=5e-3)  # seed eq. (21) with a = 0.2, h = 0.5
    # hysteresis-corrected Ku divides by sqrt(a^2 - eps^2) of that tiny excess
    assert r.ku_corrected == pytest.approx(4 * 0.5 / (math.pi * math.sqrt(r.a**2 - 0.2**2)), rel=1e-9)
    joined = " ".join(r.notes)
    assert "set by the relay, not by the plant" in joined and "not a property of this plant" in joined
    assert "never reaches -180 deg" in joined


def test_seed_period_close_to_the_first_order_estimate(seed_run):
    # slow pole only: y goes 0.3 -> 0.7 towards K and 0.7 -> 0.3 towards 0 with time constant T
    k, a2, a1, a0 = _seed_coefficients()
    p_slow = max(np.roots([a2, a1, a0]).real)
    tc = -1 / p_slow
    p1 = tc * math.log((k - 0.3) / (k - 0.7)) + tc * math.log(0.7 / 0.3)
    assert abs(seed_run.pu_s - p1) < 5e-3


def test_seed_dense_output_and_switching_record(seed_run):
    r = seed_run
    assert r.t_s.shape == r.y.shape == r.u.shape and r.t_s[0] == 0 and r.t_s[-1] == pytest.approx(30.0)
    for arr in (r.t_s, r.y, r.u):
        assert not arr.flags.writeable
    assert set(np.unique(r.u)) == {0.0, 1.0} and r.y[0] == 0.0
    last = r.t_s >= r.t_s[-1] - r.pu_s
    t1, t2, y_min, y_max = _seed_periodic_orbit()
    assert y_min - 1e-12 <= r.y[last].min() < 0.3 + 1e-3 and 0.7 - 1e-3 < r.y[last].max() <= y_max + 1e-12
    assert len(r.periods_s) >= 3 and len(r.peak_to_peak) == len(r.periods_s)
    assert r.n_switches == len(r.switch_times_s)


def test_seed_tuning_rules_from_the_measurement(seed_run):
    r = seed_run
    assert set(r.pi_rules) == set(RULE_NAMES)
    zn = r.pi_rules["ziegler_nichols"]
    assert zn.kp == pytest.approx(0.45 * r.ku, rel=1e-15) and zn.ki == pytest.approx(zn.kp * 1.2 / r.pu_s, rel=1e-15)
    assert zn.lam == 1.0


def test_sampled_relay_gives_the_seeds_2_4_s():
    g = table1_plant()
    ts = 0.1
    r = relay_test(g, RelaySettings(high=1.0, low=0.0, switch_on=0.3, switch_off=0.7, sample_time_s=ts))
    assert r.converged, r.reason
    assert abs(r.pu_s - 2.4) < 0.06  # numerics.md: 2.4 appears with a 0.1 s sampled relay
    # independent check: exact ZOH discretisation (python-control), relay applied at the samples
    k, a2, a1, a0 = _seed_coefficients()
    sysd = control.c2d(control.ss(control.tf([k], [a2, a1, a0])), ts, method="zoh")
    ad, bd, cd = (np.asarray(x) for x in (sysd.A, sysd.B, sysd.C))
    x, u, on, y_samples = np.zeros((2, 1)), 1.0, [], []
    for i in range(int(round(30.0 / ts))):
        y = float((cd @ x)[0, 0])
        y_samples.append(y)
        if u == 1.0 and y > 0.7:
            u = 0.0
        elif u == 0.0 and y < 0.3:
            u, on = 1.0, on + [i]
        x = ad @ x + bd * u
    periods = np.diff(on)
    assert list(periods[-3:]) == [24, 24, 24]
    assert r.pu_s == pytest.approx(24 * ts, abs=1e-9)
    on_exact = [t for t, s in zip(r.switch_times_s, _states(r)) if s == "high" and t > 0]
    assert np.allclose(on_exact, ts * np.array(on), atol=1e-9)
    # the sampled a is bigger than 0.2: y runs past the levels until the next sample
    last = np.array(y_samples[on[-2]:on[-1] + 1])
    a_samples = (last.max() - last.min()) / 2
    assert 0.2 < a_samples <= r.a < a_samples + 1e-4
    assert any("sampled relay" in n and "24 samples" in n for n in r.notes)


def _states(r):
    """Relay state after each switch (alternating, starting from the initial output)."""
    first = "low" if r.settings.initial_output == "high" else "high"
    other = {"high": "low", "low": "high"}
    out, s = [], first
    for _ in r.switch_times_s:
        out.append(s)
        s = other[s]
    return out


def test_ideal_relay_on_the_seed_plant_has_no_finite_limit_cycle():
    r = relay_test(table1_plant(), RelaySettings(switch_on=0.5, switch_off=0.5, max_switches=400))
    assert not r.converged
    assert "no finite limit cycle" in r.reason and "chattering" in r.reason
    p, pp = np.array(r.periods_s), np.array(r.peak_to_peak)
    assert p[-1] < 0.1 * p[1] and pp[-1] < 0.1 * pp[1]  # frequency grows, amplitude -> 0
    assert r.pi_rules == {}


def test_ideal_relay_started_on_its_level_is_ill_posed():
    g = FractionalTF.from_terms([(1, 0)], [(1, 2), (3, 1), (2, 0)])
    r = relay_test(g, RelaySettings(high=1, low=-1, switch_on=0, switch_off=0, t_final_s=5))
    assert not r.converged and r.reason.startswith("ill-posed")


# ----- dead time: the analytic FOPDT limit cycle ----------------------------------------
@pytest.mark.parametrize("tc,lag,d", [(1.0, 0.5, 1.0), (2.0, 0.3, 0.5)])
def test_fopdt_ideal_relay_limit_cycle_is_analytic(tc, lag, d):
    # G = e^{-L s}/(T s + 1), relay +-d switching at 0. At a switch y = 0 and rising; the
    # old input +d acts for L more seconds: y peaks at a = d (1 - e^{-L/T}); then y decays
    # towards -d and crosses 0 after T ln((a + d)/d). Half period L + T ln(2 - e^{-L/T})
    # (= T ln(2 e^{L/T} - 1)), so Pu = 2 T ln(2 e^{L/T} - 1).
    g = FractionalTF.from_terms([(1, 0)], [(tc, 1), (1, 0)], delay_s=lag)
    r = relay_test(g, RelaySettings(high=d, low=-d, switch_on=0, switch_off=0, t_final_s=20 * (lag + tc)))
    assert r.converged, r.reason
    assert r.pu_s == pytest.approx(2 * tc * math.log(2 * math.exp(lag / tc) - 1), abs=1e-9)
    assert r.a == pytest.approx(d * (1 - math.exp(-lag / tc)), abs=1e-10)
    assert r.ku_corrected == r.ku  # no hysteresis
    assert any("exact ultimate point of the model" in n for n in r.notes)


def test_third_order_describing_function_estimate_near_the_exact_ultimate_point():
    # 1/(s+1)^3: exact Ku = 8 at w = sqrt(3); the describing function is an approximation
    # (repeated poles: this also exercises the scipy expm propagation path)
    g = FractionalTF.from_terms([(1, 0)], [(1, 3), (3, 2), (3, 1), (1, 0)])
    r = relay_test(g, RelaySettings(high=1, low=-1, switch_on=-1e-3, switch_off=1e-3, t_final_s=40,
                                          settle_rtol=1e-5))
    assert r.converged, r.reason
    assert r.ku == pytest.approx(8, rel=0.05) and r.pu_s == pytest.approx(2 * math.pi / math.sqrt(3), rel=0.05)


def test_modal_and_expm_propagation_agree(monkeypatch):
    g = table1_plant()
    modal = relay_mod._ExactLoop(g)
    monkeypatch.setattr(relay_mod, "_MODAL_COND_MAX", 0.0)
    direct = relay_mod._ExactLoop(g)
    assert modal.method == "modal" and direct.method == "expm"
    taus = np.array([0.0, 1e-6, 3e-4, 0.01, 0.5, 2.0, 60.0])

    def step_response(lp):
        z = lp.zero_state()
        z[-1] = 1.0
        zs = lp.prop(z, taus)
        return lp.out(zs), lp.dout(zs)

    (y_m, dy_m), (y_e, dy_e) = step_response(modal), step_response(direct)
    assert np.allclose(y_m, y_e, rtol=1e-12, atol=1e-14)
    assert np.allclose(dy_m, dy_e, rtol=1e-10, atol=1e-12)
    assert y_e[-1] == pytest.approx(g.dc_gain(), rel=1e-4)


def test_pade_expm_matches_scipy():
    from autotune.analysis import matrices

    rng = np.random.default_rng(3)
    mats = [relay_mod._ExactLoop(FractionalTF.from_terms([(1, 0)], [(1, 3), (3, 2), (3, 1), (1, 0)])).m,
            np.array([[-1333.96, -975.7, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), rng.standard_normal((4, 4))]
    taus = np.array([0.0, 1e-9, 1e-3, 0.37, 2.0, 10.0])
    for m in mats:
        mine = matrices.expm(m[None] * taus[:, None, None])   # the stack the relay's loop propagates by
        for e, t in zip(mine, taus):
            ref = expm(m * t)
            assert np.abs(e - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())


# ----- other outcomes -------------------------------------------------------------------
def test_no_oscillation_when_y_cannot_reach_switch_off():
    r = relay_test(table1_plant(), RelaySettings(high=0.5, t_final_s=10))
    assert not r.converged and r.reason.startswith("no oscillation: y never reached switch_off")
    assert math.isnan(r.a) and math.isnan(r.ku) and r.pi_rules == {}


def test_too_short_experiment_says_so():
    r = relay_test(table1_plant(), RelaySettings(t_final_s=5))
    assert not r.converged and "4 are needed" in r.reason


def test_noisy_sampled_relay_is_reproducible_and_does_not_settle_to_1e_6():
    st = RelaySettings(sample_time_s=0.1, noise_std=0.02, seed=7)
    r1, r2 = relay_test(table1_plant(), st), relay_test(table1_plant(), st)
    assert r1.switch_times_s == r2.switch_times_s
    assert not r1.converged and r1.reason.startswith("did not settle")
    assert any("noise" in n for n in r1.notes)


def test_unsupported_plants():
    # a fractional-order plant is supported through time stepping (tests/test_relay_stepping.py)
    fo = relay_test(FractionalTF.from_terms([(1, 0)], [(1, 1.5), (1, 0)]))
    assert fo.method.startswith("time stepping")
    with pytest.raises(AnalysisError, match="algebraic loop"):
        relay_test(FractionalTF.from_terms([(1, 1), (2, 0)], [(1, 1), (1, 0)]))
    with pytest.raises(ModelError, match="improper"):
        relay_test(FractionalTF.from_terms([(1, 2)], [(1, 1), (1, 0)]))


def test_as_dict_is_json_able(seed_run):
    d = seed_run.as_dict()
    for key in ("a", "pu_s", "ku", "ku_corrected", "converged", "reason", "notes", "pi_rules"):
        assert key in d
    assert d["pi_rules"]["ziegler_nichols"] == {"kp": seed_run.pi_rules["ziegler_nichols"].kp,
                                                "ki": seed_run.pi_rules["ziegler_nichols"].ki}
    assert json.loads(dumps(d))["converged"] is True
    bad = relay_test(table1_plant(), RelaySettings(high=0.5, t_final_s=2)).as_dict()
    assert json.loads(dumps(bad))["a"] is None


# ----- tuning rules -----------------------------------------------------------------------
def test_ziegler_nichols_on_the_seed_numbers():
    ku = 4 * 0.5 / (math.pi * 0.2)  # a = 0.2, h = 0.5
    assert ku == pytest.approx(3.1831, abs=1e-4)
    zn = tuning_rules(ku, 2.4)["ziegler_nichols"]
    assert zn.kp == pytest.approx(1.4324, abs=1e-4) and zn.ki == pytest.approx(0.7162, abs=1e-4)
    assert isinstance(zn, FOPID) and zn.lam == 1.0 and zn.kd == 0.0
    # the seed rounds Ku to 3.18 first: Kc = 0.45 * 3.18 = 1.431, Ki = 1.431 / 2 = 0.7155 -> 0.72
    seed = tuning_rules(3.18, 2.4)["ziegler_nichols"]
    assert seed.kp == pytest.approx(1.431, abs=1e-12) and round(seed.ki, 2) == 0.72
    assert abs(zn.kp - 1.431) < 1.5e-3 and abs(zn.ki - 0.72) < 5e-3


def test_tyreus_luyben_and_amigo_arithmetic():
    rules = tuning_rules(3.2, 2.0)
    assert set(rules) == {"ziegler_nichols", "tyreus_luyben"}  # amigo needs the static gain
    tl = rules["tyreus_luyben"]
    assert tl.kp == pytest.approx(1.0, rel=1e-15) and tl.ki == pytest.approx(1.0 / 4.4, rel=1e-15)
    am = tuning_rules(3.2, 2.0, static_gain=1 / 1.6)["amigo_frequency"]  # kappa = 1/(K Ku) = 0.5
    assert am.kp == pytest.approx(0.512, rel=1e-15) and am.ki == pytest.approx(0.512 / (2.0 / 3.25), rel=1e-15)
    integ = tuning_rules(3.2, 2.0, static_gain=math.inf)["amigo_frequency"]  # kappa = 0: Ti = Pu
    assert integ.ki == pytest.approx(0.512 / 2.0, rel=1e-15)
    assert tuple(RULE_NAMES) == ("ziegler_nichols", "tyreus_luyben", "amigo_frequency")


@pytest.mark.parametrize("args", [(0.0, 1.0), (1.0, -1.0), (math.nan, 1.0), (1.0, math.inf)])
def test_tuning_rules_reject_bad_inputs(args):
    with pytest.raises(ModelError):
        tuning_rules(*args)
    with pytest.raises(ModelError, match="static_gain"):
        tuning_rules(1.0, 1.0, static_gain=-2.0)


# ----- validation -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(high=0.0, low=0.0), "high"),
        (dict(high=-1.0, low=0.0), "high"),
        (dict(switch_on=0.8, switch_off=0.7), "switch_on"),
        (dict(switch_off=math.nan), "switch_off"),
        (dict(high=math.inf), "high"),
        (dict(bias="x"), "bias"),
        (dict(noise_std=-1.0), "noise_std"),
        (dict(noise_std=0.1), "noise_std"),  # noise needs a sampled relay
        (dict(sample_time_s=0.0), "sample_time_s"),
        (dict(t_final_s=0.0), "t_final_s"),
        (dict(t_final_s=math.nan), "t_final_s"),
        (dict(initial_output="up"), "initial_output"),
        (dict(max_switches=2), "max_switches"),
        (dict(seed=1.5), "seed"),
        (dict(output_step_s=0.0), "output_step_s"),
    ],
)
def test_settings_validation_names_the_field(kwargs, field):
    with pytest.raises(ModelError, match=field):
        RelaySettings(**kwargs)


def test_settings_defaults_are_the_seed():
    s = RelaySettings()
    assert (s.high, s.low, s.switch_on, s.switch_off) == (1.0, 0.0, 0.3, 0.7)
    assert s.h == 0.5 and s.eps == pytest.approx(0.2)
    assert s.as_dict()["switch_on"] == 0.3
    with pytest.raises(ModelError, match="settings"):
        relay_test(table1_plant(), settings={"high": 1})


def test_a_zero_plant_is_an_honest_no_oscillation():
    """0/(s + 1) (stored as 0/1): the coefficient helper raised OverflowError (the degree of the zero polynomial is
    -inf); the relay's output never moves y, so the experiment reports that it saw no oscillation."""
    from autotune.models.fractional_tf import FractionalTF

    res = relay_test(FractionalTF.from_terms([(0.0, 0.0)], [(1.0, 1.0), (1.0, 0.0)]), RelaySettings())
    assert not res.converged and "no oscillation" in res.reason
