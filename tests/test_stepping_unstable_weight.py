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


def test_the_quick_check_never_passes_a_run_the_full_checks_would_weight():
    # stepping_linear skips grows and the rounding bound where five sums of squares prove them quiet: on runs of
    # stable and unstable loops, open-loop stable and not, short and long, the quick check passes only runs that
    # both full checks pass too, and it passes the stable loops' runs
    from autotune.analysis import stepping as S
    from autotune.analysis.stepping import plant_kernels, fractional_integral_kernels, input_signals
    from autotune.analysis.unstable_weighting import grows
    from autotune.models import FOPID

    rng = np.random.default_rng(4)
    passed = stable_passed = stable_runs = refused = 0
    for i in range(300):
        g = FractionalTF.parse(str(rng.choice(["1/(s+1)", "1/((s+1)(0.1 s+1))", "1/(s-0.5)", "2/(s^2+0.2 s+1)",
                                               "1/((s-1)(s+3))", "exp(-0.3 s)/(s+1)", "1/(s-6)", "1/(s^2-4 s+5)", "3/(s-8)", "1/(s-3)"])))
        c = FOPID(kp=float(rng.uniform(-6.0, 8.0)), ki=float(rng.uniform(0.05, 8.0)), lam=float(rng.uniform(0.3, 1.7)))
        h, n = float(rng.choice([1e-3, 5e-3, 2e-2, 5e-2])), int(rng.integers(16, 250))
        kg, cg = plant_kernels(g, h, n)
        cg = cg - kg
        kc, cc = fractional_integral_kernels(c.lam, h, n)
        cc = cc - kc
        r, d, dout = input_signals("setpoint", n)
        with np.errstate(all="ignore"):
            y, u, e = S._solve_linear(kg, cg, kc, cc, c.kp, c.ki, r, d, dout, None)
        quick = S._plainly_fine(kg, kc, c.kp, c.ki, y, u, e, 1.0, None)
        full = not (grows(y, u, r, d, dout, 1.0)
                    or S._rounding(kg, kc, c.kp, c.ki, y, u, e, r, d, dout, 0.0, h, None, 1.0) > S.ROUNDING_LIMIT)
        assert full or not quick, (str(g), c, h, n)
        passed += quick
        refused += not full
        if np.all(np.isfinite(y)) and np.max(np.abs(y)) < 10:
            stable_runs += 1
            stable_passed += quick
    assert passed > 50 and stable_passed >= 0.95 * stable_runs and refused > 30   # (both checks exercised)
