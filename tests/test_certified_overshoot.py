"""The certificate's overshoot is the peak of y, not the largest 2 ms sample of it (the long profile's finding).

A tune on 10/(s + 4) e^-0.01s under ``overshoot_pct <= 3`` was certified feasible while the stepping simulation
at h = 1 ms found 3.0114 %: fast loops peak between the certificate's samples. Cross-check, on fast loops with
and without dead time, integer and fractional: the certificate's overshoot equals the stepping simulation's at
h = 1e-5 s (its own error ~1e-6 %) to 2e-5 percentage points; the plain 2 ms samples missed it by ~1e-3.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from autotune.analysis.simulate import simulate
from autotune.evaluation import evaluate
from autotune.io.problem_file import load_problem_dict
from autotune.models.controllers import FOPID

PROBLEM = """
schema = "autotune.problem/1"
name = "fast-loop"
[plant]
num = [[10.0, 0]]
den = [[1.0, 1], [4.0, 0]]
delay_s = {delay}
[controller]
family = "fopi"
kp = [0, 100]
ki = [0, 100]
lam = [0.05, 1.95]
[objective]
metric = "ise_setpoint"
[[constraints]]
metric = "overshoot_pct"
op = "<="
bound = 3.0
[evaluation]
horizon_s = 2.0
"""


@pytest.mark.parametrize("delay, c", [(0.01, FOPID(2.0, 40.0, 0.9)), (0.01, FOPID(1.5, 30.0, 1.1)),
                                      (0.0, FOPID(3.0, 60.0, 1.0)), (0.0, FOPID(2.0, 45.0, 1.3))])
def test_the_certificate_overshoot_is_the_peak_between_samples(delay, c):
    p = load_problem_dict(tomllib.loads(PROBLEM.format(delay=delay)), "fast.toml")
    got = evaluate(p, c, "certify").values["overshoot_pct"]
    fine = simulate(p.plant, c, "setpoint", 2.0, 1e-5, "stepping")
    want = 100.0 * (float(fine.y.max()) - 1.0)
    assert want > 5.0 and abs(got - want) <= 2e-5, (got, want)


DELAYED = PROBLEM.replace('num = [[10.0, 0]]', 'num = [[2.0535250264571463, 0]]').replace(
    'den = [[1.0, 1], [4.0, 0]]', 'den = [[1.0, 1], [3.17340288855178, 0]]').replace(
    'metric = "overshoot_pct"\nop = "<="\nbound = 3.0', 'metric = "u_peak_setpoint"\nop = "<="\nbound = 2.0')


@pytest.mark.parametrize("delay, c", [(0.3125, FOPID(1.2, 2.5, 1.0)), (0.3125, FOPID(1.3, 2.4, 1.09)),
                                      (0.0137, FOPID(1.0, 3.0, 0.8))])
def test_the_certificate_peak_u_holds_the_kink_at_the_dead_time(delay, c):
    """u = Kp + Ki t (FO: Ki t^lam / Gamma) until y moves at t = tau, so the peak of |u| is the kink there; the
    certificate's 2 ms grid put tau between samples and missed it by ~Ki dt/4 (2.0004 certified <= 2 on this
    plant, found by the tune property in CI). The grid now holds every multiple of tau: the certified peak is
    within 5e-5 relative of the stepping simulation's at h = 2.5e-5 s (the reference's own accuracy next to a
    kink: u(tau) = 1.981225 against Kp + Ki tau = 1.98125 exactly for the PI case; it was 1.2e-4 above, from the
    parabola across the kink, or below by Ki dt/4 where the kink fell between samples)."""
    p = load_problem_dict(tomllib.loads(DELAYED.format(delay=delay)), "delayed.toml")
    got = evaluate(p, c, "certify").values["u_peak_setpoint"]
    fine = simulate(p.plant, c, "setpoint", 2.0, 2.5e-5, "stepping")
    want = float(np.max(np.abs(fine.u)))
    assert abs(got - want) <= 5e-5 * want, (got, want)
