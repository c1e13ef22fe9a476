"""The exponential weighting of the linear stepping for unstable loops: its rate found from the resolved part of
the weighted solution (not the rounding floor it decays into), and balanced against kernels that grow faster
than the loop (an open-loop unstable plant)."""
import math

import numpy as np
import pytest

from autotune.analysis.unstable_weighting import decay_rate, growth_rate
from autotune.models import FractionalTF


def test_decay_rate_is_measured_above_the_rounding_floor():
    t = np.arange(0, 400001) * 2e-3
    x = np.maximum(np.exp(-0.45 * t), 1e-16 * (1.0 + 0.5 * np.sin(t)))   # decays into an ~eps floor by t = 82 s
    assert decay_rate(x, t, 2e-3) == pytest.approx(0.45, rel=1e-3)
    y = np.exp(-0.001 * t)                                              # never reaches the floor: second half
    assert decay_rate(y, t, 2e-3) == pytest.approx(0.001, rel=1e-9)
    assert decay_rate(np.exp(0.3 * t[:1000]), t[:1000], 2e-3) == 0.0   # growing to the end: nothing to remove


def test_growth_rate_of_kernels():
    t = np.arange(0, 1001) * 1e-2
    assert growth_rate(np.exp(0.7 * t), t, 1e-2) == pytest.approx(0.7, rel=1e-12)
    assert growth_rate(np.exp(-t), t, 1e-2) == 0.0
    assert growth_rate(np.where(t < 6.0, 0.0, 1.0), t, 1e-2) == 0.0      # a dead time past half the grid


def test_overflowing_delay_loop_agrees_with_a_shorter_run():
    """The weighted solution decayed into its rounding floor, where the old refit saw no decay, so sigma stayed
    ~1.36 (the loop grows at ~1.26) and the stepping refused the run (rounding bound 3.5e2)."""
    from autotune.analysis.simulate import simulate
    from autotune.models import pi

    g = FractionalTF.parse("exp(-1 s)/(s+1)")
    long = simulate(g, pi(10.0, 5.0), "setpoint", 800.0, 2e-3)
    short = simulate(g, pi(10.0, 5.0), "setpoint", 100.0, 2e-3)
    m = len(short.y)
    envelope = np.maximum(np.maximum.accumulate(np.abs(short.y)), 1.0)
    assert long.t_s[-1] < 800.0 and np.max(np.abs(long.y)) > 1e290
    assert np.max(np.abs(long.y[:m] - short.y) / envelope) < 1e-11


def test_open_loop_unstable_early_samples_are_not_swamped():
    """Kernels growing like e^t, the loop like e^{t/4}: weighted at the loop's rate the kernels' products erred
    by 1.2e-9 at the first sample (46 times the scheme's own error there); weighted halfway the first samples
    carry the discretisation error only, the same as on a short grid that needs no weighting."""
    from autotune.analysis.simulate import simulate
    from autotune.models import pi

    g = FractionalTF.parse("1/(s-1)")
    long = simulate(g, pi(0.5, 0.2), "setpoint", 18.0, 1e-3, "stepping")
    short = simulate(g, pi(0.5, 0.2), "setpoint", 0.2, 1e-3, "stepping")
    # over 0.2 s the growth is not visible: the exact test's note says the loop is unstable; over 18 s it shows
    assert [n.split(" (")[0] for n in short.notes] == ["the closed loop is not stable"]
    assert long.notes[0].startswith("the response grows without bound")
    assert np.max(np.abs(long.y[:201] - short.y)) < 1e-12
    assert math.isfinite(long.y[-1]) and np.max(np.abs(long.y)) > 80.0
