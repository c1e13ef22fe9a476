"""Performance and data profiles (Dolan & More 2002; More & Wild 2009; OptiProfiler conventions).

Hand-computed small cases, the convergence test on hand-made histories, properties of the curves,
and bad input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from autotune.compare.profiles import (
    best_known,
    convergence_costs,
    data_profile,
    gaps,
    performance_profile,
    solve_cost,
    success_rate,
    time_costs,
)

INF = math.inf


# ---------------------------------------------------------------- hand-computed cases


def test_performance_profile_three_problems_by_hand():
    # ratios: solver 0 (1, 3, 1.5), solver 1 (2, 1, 1)
    costs = np.array([[10.0, 20.0], [30.0, 10.0], [6.0, 4.0]])
    alphas = np.array([1.0, 1.4, 1.5, 2.0, 2.9, 3.0, 4.0])
    g, mean, lower, upper = performance_profile(costs, grid=np.log2(alphas))
    want = np.array([[1, 2], [1, 2], [2, 2], [2, 3], [2, 3], [3, 3], [3, 3]]) / 3
    np.testing.assert_array_equal(mean, want)
    np.testing.assert_array_equal(lower, want)
    np.testing.assert_array_equal(upper, want)
    np.testing.assert_array_equal(g, np.log2(alphas))


def test_unsolved_problem_and_ties():
    # p3 is solved by nobody (ratio inf for both); p2 is a tie (ratio 1 for both)
    costs = np.array([[10.0, 20.0], [30.0, 10.0], [5.0, 5.0], [INF, INF]])
    alphas = np.array([1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 1e6])
    _, mean, _, _ = performance_profile(costs, grid=np.log2(alphas))
    want = np.array([[2, 2], [2, 2], [2, 3], [2, 3], [3, 3], [3, 3], [3, 3]]) / 4
    np.testing.assert_array_equal(mean, want)
    # default grid: from 0 to 1.1 log2(largest finite ratio = 3)
    g, mean, _, _ = performance_profile(costs)
    assert g.shape == (200,) and mean.shape == (200, 2)
    assert g[0] == 0.0 and g[-1] == pytest.approx(1.1 * math.log2(3.0), rel=1e-15)
    np.testing.assert_array_equal(mean[0], [0.5, 0.5])
    np.testing.assert_array_equal(mean[-1], [0.75, 0.75])


def test_all_ties_grid_reaches_one():
    g, mean, _, _ = performance_profile(np.array([[3.0, 3.0], [7.0, 7.0]]), n_points=5)
    np.testing.assert_array_equal(g, [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_array_equal(mean, np.ones((5, 2)))


def test_repeats_mean_and_band_by_hand():
    costs = np.empty((2, 2, 2))
    costs[:, :, 0] = [[1.0, 2.0], [4.0, 2.0]]  # ratios s0 (1, 2), s1 (2, 1)
    costs[:, :, 1] = [[1.0, INF], [INF, INF]]  # ratios s0 (1, inf), s1 (inf, inf)
    _, mean, lower, upper = performance_profile(costs, grid=np.array([0.0, 1.0]))
    np.testing.assert_array_equal(mean, [[0.5, 0.25], [0.75, 0.5]])
    np.testing.assert_array_equal(lower, [[0.5, 0.0], [0.5, 0.0]])
    np.testing.assert_array_equal(upper, [[0.5, 0.5], [1.0, 1.0]])


def test_data_profile_by_hand():
    # n_p + 1 = 2, 3, 4: scaled costs solver 0 (2, 1, inf), solver 1 (1, 3, 1.5)
    costs = np.array([[4.0, 2.0], [3.0, 9.0], [INF, 6.0]])
    n_vars = np.array([1, 2, 3])
    grid = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.9, 3.0])
    g, mean, lower, upper = data_profile(costs, n_vars, grid=grid)
    want = np.array([[0, 0], [0, 0], [1, 1], [1, 2], [2, 2], [2, 2], [2, 3]]) / 3
    np.testing.assert_array_equal(mean, want)
    np.testing.assert_array_equal(lower, want)
    np.testing.assert_array_equal(upper, want)
    g, mean, _, _ = data_profile(costs, n_vars, n_points=7)
    assert g[0] == 0.0 and g[-1] == pytest.approx(3.15, rel=1e-15)
    np.testing.assert_array_equal(mean[-1], [2 / 3, 1.0])
    g, _, _, _ = data_profile(costs, n_vars, max_budget=10.0, n_points=11)
    np.testing.assert_array_equal(g, np.arange(11.0))
    g, _, _, _ = data_profile(np.array([[1.0], [INF]]), np.array([3, 4]))
    assert g[-1] == 1.0  # largest scaled cost 0.25 * 1.05 < 1: at least 1


def test_time_profile():
    solved = np.array([[True, True], [True, False]])
    seconds = np.array([[2.0, 1.0], [0.5, 0.1]])
    costs = time_costs(solved, seconds)
    np.testing.assert_array_equal(costs, [[2.0, 1.0], [0.5, INF]])
    _, mean, _, _ = performance_profile(costs, grid=np.array([0.0, 1.0]))
    np.testing.assert_array_equal(mean, [[0.5, 0.5], [1.0, 0.5]])


# ---------------------------------------------------------------- the convergence test

HISTORY = [(1, INF), (3, 5.0), (7, 0.9), (12, 0.5), (20, 0.005), (30, 0.0)]


def test_solve_cost_hand_history():
    assert solve_cost(HISTORY, 0.0, 10.0, 1e-1) == 7  # threshold 1
    assert solve_cost(HISTORY, 0.0, 10.0, 1e-3) == 20  # threshold 0.01
    assert solve_cost(HISTORY, -1.0, 10.0, 1e-3) == INF  # threshold -0.989, never reached
    assert solve_cost([(1, INF), (4, 1.0)], 0.0, 10.0, 0.1) == 4  # equal to the threshold counts
    assert solve_cost([(1, INF), (2, INF)], 0.0, 10.0, 0.5) == INF
    assert solve_cost([], 0.0, 10.0, 0.5) == INF
    assert solve_cost(HISTORY, INF, 10.0, 0.5) == INF  # nobody reached a finite merit


def test_solve_cost_start_equals_best():
    # f_0 == f_L: the test is reaching f_L, up to rounding (0.1 + 0.2 != 0.3)
    assert solve_cost([(1, INF), (2, 0.1 + 0.2)], 0.3, 0.3, 1e-3) == 2
    assert solve_cost([(1, INF), (2, 0.3001)], 0.3, 0.3, 1e-3) == INF
    assert solve_cost([(5, 1e9 * (1 + 1e-13))], 1e9, 1e9, 0.1) == 5  # slack is relative to |f_L|


def test_convergence_costs_shape_and_values():
    h = [[[HISTORY, HISTORY[:4]], [[(2, 0.0)], [(9, 3.0)]]],
         [[[(1, 4.0)], [(6, 1.0)]], [[(1, 4.0)], []]]]
    c = convergence_costs(h, [0.0, 1.0], [10.0, 4.0], 0.1)
    assert c.shape == (2, 2, 2)
    np.testing.assert_array_equal(c, [[[7, 7], [2, INF]], [[INF, 6], [INF, INF]]])


# ---------------------------------------------------------------- properties

COST = st.one_of(st.just(INF), st.integers(1, 64).map(float))


@st.composite
def cost_arrays(draw, min_solvers=1):
    shape = (draw(st.integers(1, 6)), draw(st.integers(min_solvers, 4)), draw(st.integers(1, 3)))
    return draw(arrays(np.float64, shape, elements=COST))


def _all_curves(costs):
    n = np.arange(1, costs.shape[0] + 1)
    return [performance_profile(costs, n_points=50), data_profile(costs, n, n_points=50)]


@settings(max_examples=100)
@given(cost_arrays())
def test_curves_monotone_bounded_and_banded(costs):
    for g, mean, lower, upper in _all_curves(costs):
        assert np.all(np.diff(g) > 0)
        for curve in (mean, lower, upper):
            assert np.all(np.diff(curve, axis=0) >= 0)
            assert np.all((curve >= 0) & (curve <= 1))
        assert np.all(lower <= mean) and np.all(mean <= upper)


@settings(max_examples=100)
@given(cost_arrays(), st.data())
def test_permutations(costs, data):
    P, S = costs.shape[:2]
    rows = np.array(data.draw(st.permutations(range(P))))
    cols = np.array(data.draw(st.permutations(range(S))))
    for a, b in zip(_all_curves(costs), [performance_profile(costs[rows], n_points=50),
                                         data_profile(costs[rows], rows + 1, n_points=50)]):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    for a, b in zip(_all_curves(costs), _all_curves(costs[:, cols])):
        np.testing.assert_array_equal(a[0], b[0])
        for x, y in zip(a[1:], b[1:]):
            np.testing.assert_array_equal(x[:, cols], y)


@settings(max_examples=100)
@given(cost_arrays())
def test_last_point_is_fraction_solved(costs):
    P, _, R = costs.shape
    solved = np.isfinite(costs)
    for _, mean, lower, upper in _all_curves(costs):
        np.testing.assert_array_equal(mean[-1], solved.sum(axis=(0, 2)) / (P * R))
        np.testing.assert_array_equal(lower[-1], solved.sum(axis=0).min(axis=1) / P)
        np.testing.assert_array_equal(upper[-1], solved.sum(axis=0).max(axis=1) / P)


@settings(max_examples=100)
@given(cost_arrays(min_solvers=2))
def test_alone_fastest_has_rho_one_at_alpha_one(costs):
    others = costs[:, 1:, :].min(axis=1)
    costs[:, 0, :] = np.where(np.isfinite(others), others / 2, 7.0)
    g, mean, lower, upper = performance_profile(costs, n_points=20)
    assert g[0] == 0.0
    for curve in (mean, lower, upper):
        assert curve[0, 0] == 1.0
        assert np.all(curve[0, 1:] == 0.0)


FINAL = st.one_of(st.just(math.nan), st.just(INF), st.floats(-100, 100))


@settings(max_examples=100)
@given(arrays(np.float64, st.tuples(st.integers(1, 5), st.integers(1, 3), st.integers(1, 3)), elements=FINAL),
       st.floats(1e-9, 0.5), st.floats(1e-9, 0.5))
def test_success_rate_monotone_in_tau_and_matches_gaps(final, t1, t2):
    lo, hi = min(t1, t2), max(t1, t2)
    best = best_known(final)
    r_lo, r_hi = success_rate(final, best, lo), success_rate(final, best, hi)
    kept = np.isfinite(best)
    if not kept.any():
        assert np.all(np.isnan(r_lo)) and np.all(np.isnan(r_hi))
        return
    assert np.all(r_lo <= r_hi) and np.all((r_lo >= 0) & (r_hi <= 1))
    # every problem with a certified answer has at least one success (its best run)
    assert r_lo.sum() * kept.sum() * final.shape[2] >= kept.sum() - 1e-9
    gp = gaps(final, best)
    if not np.any(np.abs(gp[kept] - hi) <= 1e-9 * hi):  # away from the boundary, where rounding may differ
        np.testing.assert_array_equal(r_hi, (gp[kept] <= hi).mean(axis=(0, 2)))
    assert np.all(np.isinf(gp[~np.isfinite(final)]))


def test_best_known_success_and_gaps_by_hand():
    final = np.array([[[1.0, 2.0], [1.05, np.nan]], [[np.nan, INF], [np.nan, np.nan]], [[-2.0, 0.0], [-1.0, -2.2]]])
    best = best_known(final)
    np.testing.assert_array_equal(best, [1.0, np.nan, -2.2])
    np.testing.assert_array_equal(success_rate(final, best, 0.1), [2 / 4, 2 / 4])
    np.testing.assert_array_equal(success_rate(final, best, 0.01), [1 / 4, 1 / 4])
    g = gaps(final, best)
    np.testing.assert_allclose(g[0], [[0.0, 1.0], [0.05, INF]])
    assert np.all(np.isinf(g[1]))
    np.testing.assert_allclose(g[2], [[0.2 / 2.2, 2.2 / 2.2], [1.2 / 2.2, 0.0]])
    assert success_rate(final[1:2], best[1:2], 0.1).shape == (2,)
    assert np.all(np.isnan(success_rate(final[1:2], best[1:2], 0.1)))
    # -inf is no certified answer either: it fails, and its gap is inf
    minus = np.array([[[-INF, 1.0]]])
    assert np.isnan(best_known(np.array([[[-INF, np.nan]]]))[0])
    np.testing.assert_array_equal(success_rate(minus, np.array([1.0]), 0.1), [0.5])
    np.testing.assert_array_equal(gaps(minus, np.array([1.0])), [[[INF, 0.0]]])


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("tau", [0.0, 1.0, -0.1, 1.5, math.nan])
def test_tau_outside_open_unit_interval(tau):
    with pytest.raises(ValueError, match="tau"):
        solve_cost(HISTORY, 0.0, 10.0, tau)
    with pytest.raises(ValueError, match="tau"):
        convergence_costs([[[HISTORY]]], [0.0], [10.0], tau)
    with pytest.raises(ValueError, match="tau"):
        success_rate(np.ones((1, 1, 1)), np.ones(1), tau)


@pytest.mark.parametrize("costs", [np.ones(3), np.ones((2, 2, 2, 2)), np.array(5.0)])
def test_costs_wrong_ndim(costs):
    with pytest.raises(ValueError, match="costs"):
        performance_profile(costs)
    with pytest.raises(ValueError, match="costs"):
        data_profile(costs, np.ones(costs.shape[:1]) if costs.ndim else np.ones(1))


@pytest.mark.parametrize("bad", [-1.0, math.nan, -INF])
def test_negative_or_nan_costs(bad):
    costs = np.array([[1.0, 2.0], [bad, 3.0]])
    with pytest.raises(ValueError, match="costs"):
        performance_profile(costs)
    with pytest.raises(ValueError, match="costs"):
        data_profile(costs, np.array([1, 2]))


def test_other_bad_input():
    with pytest.raises(ValueError, match="costs"):
        performance_profile(np.array([[0.0, 1.0]]))  # a zero cost has no ratio
    with pytest.raises(ValueError, match="n_vars"):
        data_profile(np.ones((2, 2)), np.array([1, 2, 3]))
    with pytest.raises(ValueError, match="n_vars"):
        data_profile(np.ones((2, 2)), np.array([0, 2]))
    with pytest.raises(ValueError, match="max_budget"):
        data_profile(np.ones((2, 2)), np.array([1, 2]), max_budget=0.0)
    with pytest.raises(ValueError, match="n_points"):
        performance_profile(np.ones((2, 2)), n_points=1)
    with pytest.raises(ValueError, match=r"shape.*\(2, 2, 1\)"):
        convergence_costs([[[HISTORY], [HISTORY]], [[HISTORY]]], [0.0, 0.0], [1.0, 1.0], 0.1)
    with pytest.raises(ValueError, match="shape"):
        convergence_costs([[[HISTORY, HISTORY]], [[HISTORY]]], [0.0, 0.0], [1.0, 1.0], 0.1)
    with pytest.raises(ValueError, match="f_low"):
        convergence_costs([[[HISTORY]]], [0.0, 1.0], [10.0], 0.1)
    with pytest.raises(ValueError, match="f_start"):
        solve_cost(HISTORY, 1.0, 0.5, 0.1)  # start below the least merit reached
    with pytest.raises(ValueError, match="history"):
        solve_cost([(3, 1.0), (2, 0.5)], 0.0, 1.0, 0.1)
    with pytest.raises(ValueError, match="seconds"):
        time_costs(np.array([[True]]), np.array([[INF]]))
    with pytest.raises(ValueError, match="best"):
        success_rate(np.ones((2, 1, 1)), np.ones(3), 0.1)
    with pytest.raises(ValueError, match="final"):
        gaps(np.ones((2, 1)), np.ones(2))
