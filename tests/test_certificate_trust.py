"""The certificate never takes an inverse Laplace transform it cannot trust (issue 7, class "silently wrong").

The loop: a 20-fold cluster of plant poles near s = -6.5 (``den`` below, a high-degree case of the long
profile of the certified-peak property, seed-sharded run on 32496a3) under a loop gain of ~1e-15, PI 8.375 +
6.559/s. The closed loop has a pole at ~ -1.2e-14 whose residue (~5e14) cancels the step's: over 10 s the error
stays ~1 and u = Kp e + Ki int e rises to ~74, while the 32-node reference samples said max |u| = 12,830 (their
24-node self-check disagreeing by 1.1e4), the certified peak said 1.16e248 (a modal sum over the cluster's
undetermined residues) and the certificate took 12,830 as certified. Now the certified peak declines and the
certificate refuses those samples for the fine stepping mode, which gets the closed form.
"""

from __future__ import annotations

import pytest

from autotune.analysis import refpeak
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.timeresp import check_reference, reference_response
from autotune.errors import AnalysisError
from autotune.evaluation import evaluate
from autotune.io.problem_file import load_problem_dict
from autotune.models.controllers import FOPID
from tests.strategies import LoopCase

DEN = ((1.0, 20.0), (130.88455440799805, 19.0), (8087.04980928653, 18.0), (313568.404715496, 17.0),
       (8554948.026383368, 16.0), (174526954.5817662, 15.0), (2761814942.6389294, 14.0),
       (34707154366.07638, 13.0), (351711550670.63544, 12.0), (2901978633594.566, 11.0),
       (19600576979827.504, 10.0), (108557834194437.19, 9.0), (492198899542233.25, 8.0),
       (1817269366747510.0, 7.0), (5412253179832501.0, 6.0), (1.2808640595770992e+16, 5.0),
       (2.3540070922670828e+16, 4.0), (3.241118006534284e+16, 3.0), (3.1493674341497716e+16, 2.0),
       (1.929132546530142e+16, 1.0), (5615785205570252.0, 0.0))
KP, KI = 8.375, 6.559004467801107
CASE = LoopCase(kind="high_degree", num=((10.0, 0.0),), den=DEN, delay_s=0.0, kp=KP, ki=KI, lam=1.0)


def test_the_loop_is_stable():
    assert closed_loop_stability(CASE.loop).stable


def test_certified_peak_declines_a_root_cluster():
    """Was Peak(value=1.16e248): the modal sum over residues a cluster leaves undetermined."""
    assert refpeak.reference_peak(CASE.plant, CASE.controller, "setpoint", 10.0) is None
    assert "root cluster" in refpeak.LAST_FALLBACK[0]


def _problem(metric):
    return load_problem_dict({
        "schema": "autotune.problem/1", "name": "cluster",
        "plant": {"num": [[10.0, 0.0]], "den": [list(t) for t in DEN]},
        "controller": {"family": "pi", "kp": [0.0, 20.0], "ki": [0.0, 20.0]},
        "evaluation": {"horizon_s": 10.0},
        "objective": {"metric": "ise_setpoint"},
        "constraints": [{"metric": metric, "op": "<=", "bound": 1e5}],
    })


def test_the_certificate_takes_the_stepping_mode_where_the_reference_self_check_fails():
    """Was feasible with u_peak_setpoint = 12,916 'certified'. Over 10 s y stays ~1e-13 (the slowest mode is
    1e-14 rad/s), so e = 1 - y and u = Kp e + Ki int e = Kp + Ki t to ~1e-12: the peak is Kp + 10 Ki =
    73.96504467801107 at t = 10 s. The reference fails its self-check, the certificate takes the fine stepping
    mode (as where the reference cannot take a loop) and gets the closed form."""
    exact = KP + 10.0 * KI
    ev = evaluate(_problem("u_peak_setpoint"), FOPID(KP, KI, 1.0), "certify")
    assert abs(ev.values["u_peak_setpoint"] - exact) <= 1e-9 * exact, ev.values
    assert ev.feasible
    with pytest.raises(AnalysisError, match="self-check disagrees by 1.1e"):
        check_reference(reference_response(CASE.plant, CASE.controller, "setpoint", 10.0, 2e-3, signals=("u",)))


def test_a_signal_whose_self_check_holds_is_taken_as_it_is():
    """y of the same loop inverts fine (self-check ~2e-11: y stays ~0 over 10 s): overshoot 0."""
    check_reference(reference_response(CASE.plant, CASE.controller, "setpoint", 10.0, 2e-3, signals=("y",)))
    ev = evaluate(_problem("overshoot_pct"), FOPID(KP, KI, 1.0), "certify")
    assert ev.values["overshoot_pct"] == 0.0 and ev.feasible, (ev.values, ev.notes)



def _pi_plant_for(q_roots, kp):
    """The plant 1/d for which PI kp + ki/s has closed-loop poles ``q_roots``: s d(s) + kp s + ki = prod (s - r)."""
    import numpy as np

    from autotune.models.fractional_tf import FractionalTF

    q = np.real(np.poly(q_roots))   # s^n + ... + q[-1]
    ki = float(q[-1])
    d = q[:-1].copy()               # (Q - ki) / s
    d[-1] -= kp
    n = len(d) - 1
    return FractionalTF.from_terms([(1.0, 0.0)], [(float(a), float(n - i)) for i, a in enumerate(d) if a]), ki


@pytest.mark.parametrize("q_roots", [[-2.0, -2.0, -2.0], [-1 + 2j, -1 - 2j, -1 + 2j, -1 - 2j, -3.0],
                                     [-0.7, -0.7, -4.0], [-1.0] * 6])
def test_the_certified_peak_declines_every_multiple_closed_loop_pole(q_roots):
    """The class: a closed loop with a multiple pole (PI 2 + ki/s on a plant built for it; the PI zero -ki/2
    cancels none of them). Its simple-pole residues num/(s Q') are not the modes (t e^{pt} terms), so the
    certified peak declines, naming the cause (the 20-fold cluster above is this class at its extreme; a split
    real double root can also leave both pole searches, and the cross-check against Talbot then catches it)."""
    plant, ki = _pi_plant_for(q_roots, 2.0)
    c = FOPID(2.0, ki, 1.0)
    assert closed_loop_stability(c.tf().series(plant)).stable
    assert refpeak.reference_peak(plant, c, "setpoint", 10.0) is None
    assert any(w in refpeak.LAST_FALLBACK[0] for w in ("root cluster", "repeated", "no pole search", "missed pole")), \
        refpeak.LAST_FALLBACK


def _expanded(roots, order=1.0):
    """Q = prod (s^order - r) as a QuasiPolynomial (real coefficients: roots closed under conjugation)."""
    import numpy as np

    from autotune.models.quasipolynomial import QuasiPolynomial

    c = np.real(np.poly(roots))
    n = len(c) - 1
    return QuasiPolynomial.from_terms([(float(a), order * (n - i)) for i, a in enumerate(c) if a != 0.0])


@pytest.mark.parametrize("roots, order", [
    ([-1 + 2j, -1 - 2j, -3.0], 1.0), ([-4 + 1j, -4 - 1j, -0.5 + 3j, -0.5 - 3j], 1.0),
    ([0.5 + 1j, 0.5 - 1j], 0.5), ([-1 + 1j, -1 - 1j, -2.0], 0.8)])
def test_the_pole_finder_keeps_every_simple_pole(roots, order):
    """Simple zeros: every root on the principal sheet is kept (s = r^(1/order) for |arg r| < pi order; the
    negative real axis, where integer-order roots also lie, is added by the caller)."""
    import numpy as np

    p = refpeak._coarse_poles(_expanded(roots, order))
    want = [complex(r) ** (1 / order) for r in roots if abs(np.angle(complex(r))) < np.pi * order * (1 - 1e-12)]
    assert p is not None and len(p) == len(want) > 0
    for w in want:
        assert np.min(np.abs(p - w)) <= 1e-9 * abs(w)
