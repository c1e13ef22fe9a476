"""The certified peak |u| (autotune.analysis.refpeak, issue 8) on random loops against the dense reference.

For stable delay-free loops (integer and fractional, PI and FO-PI, setpoint and load steps): the reported
peak is never below any exact sample of the reference response (a 2 ms grid over the horizon and a 1 us grid
around its largest sample; the inversion's own accuracy, its self-check or 1e-11, allowed), it is within
1e-9 (relative to max(1, peak); or the inversion's self-check where larger) of the value it says it attained, and that value is the reference response's own value at
the time it names (to 1e-9: the two differ by up to ~1e-10 where a slow pole has a large residue; mpmath's
partial fractions side with refpeak on the example that showed it). Where the method declines (None), the
reason is one of its stated fallbacks.
"""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from autotune.analysis import refpeak
from autotune.analysis.invlap import invert_with_poles, origin_part
from autotune.analysis.poles import closed_loop_poles
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.timeresp import _signals, reference_response
from autotune.errors import AutotuneError

from tests.properties import n_examples, tally, tally_excluded, tally_filtered
from tests.strategies import LoopCase, loop_cases
from tests.test_certificate_trust import DEN

KINDS = ("rational", "high_degree", "fo_commensurate", "fo_noncommensurate", "integrator")
CLUSTER = LoopCase(kind="high_degree", num=((10.0, 0.0),), den=DEN, delay_s=0.0, kp=8.375, ki=6.559004467801107,
                   lam=1.0)
HORIZON_S = 10.0


def _u_at(plant, c, which, t):
    """u at the times t (Talbot with the simple poles taken out); None on a root cluster, whose simple-pole
    residues are not its modes (a double pole cancelled in the plant, (s + 4)^2 / (s + 4)^2: off by 2.4e-6 late,
    where the contour no longer encloses it; the dense reference treats clusters, so it alone judges there)."""
    c_tf = c.tf()
    loop = c_tf.series(plant)
    q = loop.den + loop.num
    num = _signals(c_tf, plant, which).u
    poles = closed_loop_poles(q)
    if poles.clustered:
        return None
    res = num(poles.s) / (poles.s * poles.dq)
    return invert_with_poles(lambda s: num(s) / (s * q(s)), np.asarray(t, float), poles.s, res, 32,
                             step_value=origin_part(num, q, 1.0)[0])


@settings(max_examples=n_examples(200, long=10_000, dev=5), deadline=None)
@example(CLUSTER, "setpoint")   # long profile (32496a3): a 20-fold root cluster, "certified" 1.16e248 (true ~74)
@example(LoopCase("rational", num=((22.0673406908459, 2.0), (176.53872552676717, 1.0), (353.07745105353433, 0.0)),
                  den=((1.0, 2.0), (8.0, 1.0), (16.0, 0.0)), delay_s=0.0, kp=0.05, ki=0.3333333333333333, lam=1.0),
         "setpoint")   # long profile (9b72fca): _u_at's simple residues on the cancelled (s + 4)^2, off by 7e-6
@example(LoopCase("integrator", num=((1.0, 2.0), (1.8930906967163175, 1.0), (0.8930906967163175, 0.0)),
                  den=((1.0, 3.0), (1.8930906967163175, 2.0), (0.8930906967163175, 1.0)), delay_s=0.0,
                  kp=5.052734375, ki=3.71484375, lam=1.0),
         "setpoint")   # long profile (6f4ccf3): a closed-loop pole 0.3 % from a cancelled one: err 3e-8 in the bound
@given(loop_cases(kinds=KINDS, kp_range=(0.05, 10.0), ki_range=(0.01, 10.0)), st.sampled_from(["setpoint", "load"]))
def test_certified_peak_is_an_upper_bound_within_1e9_of_an_attained_value(case, which):
    tally()
    plant, c = case.plant, case.controller
    try:
        if not closed_loop_stability(case.loop).stable:
            tally_filtered()
            return
        pk = refpeak.reference_peak(plant, c, which, HORIZON_S)
        dense = reference_response(plant, c, which, HORIZON_S, 2e-3, signals=("u",))
    except AutotuneError:
        tally_filtered()   # no reference response for this loop (e.g. an internally unstable cancellation)
        return
    if pk is None:
        tally_excluded(f"refpeak fallback {refpeak.LAST_FALLBACK[0]}")
        return
    i = int(np.argmax(np.abs(dense.u)))
    lo, hi = max(dense.t_s[i] - 2.2e-3, 1e-9), min(dense.t_s[i] + 2.2e-3, HORIZON_S)
    fine = _u_at(plant, c, which, np.linspace(lo, hi, 4401))
    sample_max = max(float(np.max(np.abs(dense.u))), float(np.max(np.abs(fine))) if fine is not None else 0.0)
    scale = max(1.0, sample_max)
    # the reference's own accuracy: its self-check, at least 1e-11 (a slow pole near 0 with a large residue
    # costs Talbot ~1e-10 relative; refpeak takes real poles of rational loops out exactly)
    acc = max(1e-11 * scale, 2.0 * float(dense.error_estimate or 0.0))
    assert pk.value >= sample_max - acc, (case, which, pk, sample_max, acc)
    # within 1e-9 of the value it attained, or within the inversion's own self-check where that is larger
    # (high-degree loops: Talbot's 32- and 24-node rules differ by ~1e-8 near the horizon; refpeak adds it)
    assert pk.attained <= pk.value <= pk.attained + max(1e-9 * scale, 2.0 * acc), (case, which, pk, acc)
    if pk.t_s > 0 and fine is not None:
        again = abs(float(_u_at(plant, c, which, np.array([pk.t_s]))[0]))
        assert abs(again - pk.attained) <= max(1e-9 * scale, acc), (case, which, pk, again)
