"""The step bound (autotune.analysis.step_bound) against the grid it stands in for (timeresp.fastest_mode_rad_s)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autotune.analysis.metrics import metric_step_s
from autotune.analysis.stability import closed_loop_stability
from autotune.analysis.step_bound import _plant_sup_above, resolves_without_grid
from autotune.analysis.timeresp import STEP_LIMIT, fastest_mode_rad_s, step_resolves
from autotune.io.problem_file import load_problem
from autotune.models import FOPID, FractionalTF
from tests.strategies import LOOP_KINDS, loop_cases


@settings(max_examples=500)
@given(loop_cases(kinds=LOOP_KINDS, kp_range=(-5.0, 30.0), ki_range=(-3.0, 30.0)),
       st.sampled_from([1e-3, 2e-3, 5e-3, 1e-2, 5e-2, 0.2]))
def test_where_the_bound_says_the_step_resolves_the_grid_says_so_too(case, dt):
    if resolves_without_grid(case.plant, case.controller, dt, STEP_LIMIT):
        assert step_resolves(dt, fastest_mode_rad_s(case.plant, case.controller)), case


def test_the_bound_settles_the_seed_search_and_gives_the_grids_step():
    problem = load_problem("problems/dc_motor_table1.toml")
    g = problem.plant
    rng = np.random.default_rng(5)
    settled = 0
    for _ in range(40):
        c = FOPID(kp=3.06 * math.exp(rng.normal(0, 0.5)), ki=6.57 * math.exp(rng.normal(0, 0.5)),
                  lam=float(rng.uniform(0.5, 1.5)))
        bound = resolves_without_grid(g, c, 5e-3, STEP_LIMIT)
        grid = step_resolves(5e-3, fastest_mode_rad_s(g, c))
        assert not bound or grid
        settled += bound
        assert metric_step_s(g, c, 20.0, 5e-3) == 20.0 / 4000 if grid else metric_step_s(g, c, 20.0, 5e-3) < 5e-3
    assert settled >= 36   # the search's common case (Kp up to ~8 on this plant) is settled without the grid


def test_a_loop_too_fast_for_the_step_is_left_to_the_grid():
    # 1/(s + 1) under 200 + 50/s: w_fast ~ 400 rad/s, beyond what a 5 ms step resolves (0.2 / 5e-3 = 40)
    g, c = FractionalTF.parse("1/(s + 1)"), FOPID(kp=200.0, ki=50.0, lam=1.0)
    assert not resolves_without_grid(g, c, 5e-3, STEP_LIMIT)
    assert metric_step_s(g, c, 20.0, 5e-3) < 5e-3 * 0.2


def test_the_plants_supremum_is_its_resonance_above_w():
    # a lightly damped pair at 100 rad/s (zeta = 0.01): |G| peaks at 1/(2 zeta sqrt(1 - zeta^2)) there, far above
    # |G(jW)| for W = 30; the supremum is that peak, raised by the bound's margin
    g = FractionalTF.parse("1e4/(s^2 + 2 s + 1e4)")
    zeta = 0.01
    assert _plant_sup_above(g, 30.0) == pytest.approx(1 / (2 * zeta * math.sqrt(1 - zeta**2)) * (1 + 1e-6), rel=1e-12)
    w = np.geomspace(30.0, 1e4, 20_001)   # and above a fine grid's largest sample
    assert _plant_sup_above(g, 30.0) > float(np.max(np.abs(g.freqresp(w))))
    assert _plant_sup_above(g, 200.0) == pytest.approx(abs(g.freqresp(200.0)), rel=1e-5)   # past the peak: W's own
    assert _plant_sup_above(FractionalTF.parse("1/(s^2 + 100)"), 5.0) is None   # a pole on the axis above W
    assert _plant_sup_above(FractionalTF.parse("(s + 1)/(s + 2)"), 5.0) is None  # biproper: |G| -> 1 at infinity


def test_the_bound_needs_the_loop_stable_nowhere():
    # the bound is about |L(jw)| alone: an unstable loop gets the same step as the grid would give it
    g, c = FractionalTF.parse("1/((s - 1)(s + 3))"), FOPID(kp=0.5, ki=0.1, lam=1.0)
    assert not closed_loop_stability(loop := c.tf().series(g)).stable and loop is not None
    assert resolves_without_grid(g, c, 5e-3, STEP_LIMIT) and step_resolves(5e-3, fastest_mode_rad_s(g, c))
