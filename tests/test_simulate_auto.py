"""``simulate(method="auto")`` on fractional-order plants: the reference inversion where it holds, else the
stepping, with a note why; never the samples of a reference whose own self-check fails (it took them, with only a
"treat with care" note, until the fix)."""

import numpy as np
import pytest

from autotune.analysis.simulate import simulate
from autotune.analysis.timeresp import check_reference, reference_response
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF
from tests.test_certificate_trust import DEN, KI, KP

#: the loop of the tune property's long-profile seed 1022 (tests/properties/test_prop_tune.py), its plant made
#: fractional by a term 1e-3 s^0.68766: orders rounded to find the poles, closed-loop roots hugging the branch cut
#: near the plant's zero at s = -1e-5; the reference's self-check says 5.8e4 and its e sits at 0.349 where the
#: stepping's decays to 0.0059
SEED_1022_FO = FractionalTF.from_terms(
    ((5.747903869619745, 3.0), (5.7479038696197454e-05, 2.0), (49.95751780942935, 1.0), (0.0004995751780942935, 0.0)),
    ((1.0, 4.0), (14.03940681402741, 3.0), (72.47288176832893, 2.0), (161.8915270733157, 1.0),
     (130.52203609775427, 0.0), (1e-3, 0.68766)))
C_1022 = FOPID(20.0, 20.0, 1.68766)
#: the 20-fold root cluster of tests/test_certificate_trust.py made fractional by a term 1e-20 s^0.5: the reference
#: cannot determine the clustered poles, nor can the stepping (it needs the plant's poles)
CLUSTER_FO = FractionalTF.from_terms(((10.0, 0.0),), DEN + ((1e-20, 0.5),))
PODLUBNY = FractionalTF.from_terms(((1.0, 0.0),), ((0.8, 2.2), (0.5, 0.9), (1.0, 0.0)))


def test_a_failed_self_check_takes_the_stepping_and_says_why():
    ref = reference_response(SEED_1022_FO, C_1022, "setpoint", 20.0, 5e-4)
    with pytest.raises(AnalysisError, match="self-check disagrees"):
        check_reference(ref)   # the class of input: the reference's samples are wrong
    resp = simulate(SEED_1022_FO, C_1022, "setpoint", 20.0, 5e-4)   # returned ref's samples before the fix
    assert resp.method.startswith("stepping")
    assert any(n.startswith("auto: the stepping, not the reference") and "self-check" in n for n in resp.notes)
    half = simulate(SEED_1022_FO, C_1022, "setpoint", 20.0, 2.5e-4, method="stepping")
    assert np.max(np.abs(resp.e - half.e[::2])) <= 2e-3   # the stepping converges (order 1.69 in h) ...
    assert abs(resp.e[-1] - half.e[-1]) <= 1e-6 and abs(resp.e[-1]) < 0.01
    assert abs(ref.e[-1] - resp.e[-1]) > 0.3   # ... where the reference's tail is wrong by 0.34


def test_when_neither_method_can_take_the_loop_the_error_names_both():
    c = FOPID(KP, KI, 1.0)
    with pytest.raises(AnalysisError, match="not determined"):
        reference_response(CLUSTER_FO, c, "setpoint", 10.0, 2e-3)
    with pytest.raises(AnalysisError) as info:
        simulate(CLUSTER_FO, c, "setpoint", 10.0, 2e-3)
    msg = str(info.value)
    assert "reference inversion cannot take this loop" in msg and "stepping cannot either" in msg


def test_a_coarse_step_after_a_failed_reference_names_both_and_the_step_that_would_do():
    with pytest.raises(ModelError) as info:
        simulate(SEED_1022_FO, C_1022, "setpoint", 20.0, 2e-2)
    msg = str(info.value)
    assert "reference inversion cannot take this loop" in msg and "too coarse" in msg and "dt_s <=" in msg


def test_incommensurate_orders_beyond_the_reference_degree_limit_go_to_the_stepping():
    g = FractionalTF.from_terms(((1.0, 0.0),), ((1.0, 1.3), (1.0, 0.0)))
    c = FOPID(1.0, 1.0, 0.68766)   # s^(1/q) with q = 50,000: past the reference's degree limit
    with pytest.raises(AnalysisError, match="degree"):
        reference_response(g, c, "setpoint", 5.0, 1e-3)
    resp = simulate(g, c, "setpoint", 5.0, 1e-3)
    assert resp.method.startswith("stepping") and any("degree" in n for n in resp.notes)
    step = simulate(g, c, "setpoint", 5.0, 1e-3, method="stepping")
    assert np.array_equal(resp.y, step.y) and np.array_equal(resp.u, step.u)


def test_the_reference_is_taken_where_its_self_check_holds():
    c = FOPID(1.0, 0.5, 0.8)
    resp = simulate(PODLUBNY, c, "setpoint", 20.0, 1e-2)
    assert resp.method.startswith("reference")
    check_reference(resp)
    fine = simulate(PODLUBNY, c, "setpoint", 20.0, 1e-3, method="stepping")
    assert np.max(np.abs(resp.y - np.interp(resp.t_s, fine.t_s, fine.y))) <= 1e-3


def test_auto_with_saturation_on_a_fractional_plant_is_the_stepping():
    c = FOPID(1.0, 0.5, 0.8)
    resp = simulate(PODLUBNY, c, "setpoint", 10.0, 1e-2, saturation=(-0.8, 0.8))
    assert resp.method.startswith("stepping") and np.max(resp.u) <= 0.8 + 1e-12
    with pytest.raises(ModelError, match="nonlinear"):
        simulate(PODLUBNY, c, "setpoint", 10.0, 1e-2, method="reference", saturation=(-0.8, 0.8))
