"""The certificate's overshoot is the peak of y, not the largest 2 ms sample of it (the long profile's finding).

A tune on 10/(s + 4) e^-0.01s under ``overshoot_pct <= 3`` was certified feasible while the stepping simulation
at h = 1 ms found 3.0114 %: fast loops peak between the certificate's samples. Cross-check, on fast loops with
and without dead time, integer and fractional: the certificate's overshoot equals the stepping simulation's at
h = 1e-5 s (its own error ~1e-6 %) to 2e-5 percentage points; the plain 2 ms samples missed it by ~1e-3.
"""

from __future__ import annotations

import tomllib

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
