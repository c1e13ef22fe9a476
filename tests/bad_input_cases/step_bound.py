"""Loops whose fastest closed-loop mode has no finite bound (|L(jw) - L(inf)| decays like w^-0.0005):
no time step resolves them. Before the fix, metric_step_s divided by the infinite bound (ZeroDivisionError)
and simulate told the user to use dt_s <= 0 s."""

from autotune.analysis.metrics import metric_step_s
from autotune.analysis.simulate import simulate
from autotune.errors import AnalysisError, ModelError
from autotune.models import FOPID, FractionalTF

from tests.bad_input_cases import raises_case

_SLOW = "(s^1.0005 + 1)/(s^1.001 + 1)"


def _plant():
    return FractionalTF.parse(_SLOW)


CASES = [
    raises_case("stepbound-metric-step-unbounded-mode", lambda: metric_step_s(_plant(), FOPID(1.0, 1.0, 1.0), 20.0, 1e-3),
                AnalysisError, r"no finite bound.*no time step resolves it"),
    raises_case("stepbound-simulate-unbounded-mode", lambda: simulate(_plant(), FOPID(1.0, 1.0, 1.0), "setpoint", 1.0,
                                                                       1e-3, "stepping"),
                ModelError, r"no dt_s \(--dt\) resolves this loop"),
]
