"""The argument-principle count and Matignon's test must agree on thousands of random FO loops."""

import math

import numpy as np
import pytest

from autotune.analysis.stability import characteristic, closed_loop_stability, matignon, rhp_zeros
from autotune.models import FractionalTF
from tests.strategies import commensurate_fo_loop

N_LOOPS = 2400


def test_winding_agrees_with_matignon_on_random_fo_loops():
    rng = np.random.default_rng(7)
    agreed = stable = skipped = 0
    for i in range(N_LOOPS):
        m = int(rng.choice([1, 2, 3, 4, 5, 10]))
        L = commensurate_fo_loop(rng, m)
        q = characteristic(L)
        r = matignon(q)
        # skip loops within 1e-6 rad of Matignon's boundary: both verdicts are ill-conditioned there
        roots = np.asarray(r.roots_w)
        if roots.size and np.min(np.abs(np.abs(np.angle(roots)) - r.threshold_rad)) < 1e-6:
            skipped += 1
            continue
        v = closed_loop_stability(L)
        assert v.rhp_poles == r.rhp_poles, (i, L, v, r.rhp_poles)
        assert v.stable == r.stable, (i, L, v, r.stable)
        agreed += 1
        stable += v.stable
    assert agreed >= 2000 and skipped < 0.02 * N_LOOPS
    assert 0.2 * agreed < stable < 0.8 * agreed  # both verdicts exercised


@pytest.mark.parametrize(
    "text,rhp",
    [
        ("s + 1", 0), ("s - 1", 1), ("s^2 - s + 1", 2), ("(s - 1)(s - 2)(s + 3)", 2),
        ("s^1.5 + 1", 0), ("s^1.5 - 0.5", 1), ("s^0.5 + 1", 0), ("s^0.5 - 1", 1),
        ("s^2.5 + s^1.5 + 2 s + 3", None),  # no hand count: compared with Matignon
    ],
)
def test_rhp_zero_count_known_polynomials(text, rhp):
    q = FractionalTF.parse(text).num
    z, on_axis, raw = rhp_zeros(q)
    if rhp is None:
        assert z == matignon(q).rhp_poles
    else:
        assert z == rhp and not on_axis
    assert abs(raw - round(raw)) < 1e-9


def test_axis_root_is_flagged():
    for text in ("s^2 + 1", "s^3 + s^2 + s + 1"):
        z, on_axis, _ = rhp_zeros(FractionalTF.parse(text).num)
        assert on_axis and z == 0


def test_delay_loop_critical_gain():
    """k e^{-0.5 s}/(s+1): critical gain where atan(w) + 0.5 w = pi, k = sqrt(1 + w^2)."""
    from scipy.optimize import brentq

    w = brentq(lambda w: math.atan(w) + 0.5 * w - math.pi, 1, 10)
    k_crit = math.sqrt(1 + w * w)
    G = FractionalTF.parse("exp(-0.5 s)/(s + 1)")
    below = closed_loop_stability(G.series(FractionalTF.gain(k_crit * (1 - 1e-6))))
    above = closed_loop_stability(G.series(FractionalTF.gain(k_crit * (1 + 1e-6))))
    assert below.stable and below.rhp_poles == 0
    assert not above.stable and above.rhp_poles == 2


def test_matignon_backward_error_measures_the_residual():
    """backward_error is |P(r)| / sum |c_k| |r|^k: ~1e-16 at the roots of a well-scaled polynomial, the relative
    residual of a point that is not a root (computed in logs: a root 1e14 to the 47th power overflows a float)."""
    from autotune.analysis.poles import backward_error

    c = np.poly([1.0, -2.0, 3.0 + 1j, 3.0 - 1j]).real
    assert backward_error(c, np.roots(c)) < 1e-14
    # w = 2 on w^2 - 1: |4 - 1| / (4 + 1)
    assert backward_error(np.array([1.0, 0.0, -1.0]), np.array([2.0])) == pytest.approx(3.0 / 5.0, rel=1e-14)
    assert backward_error(np.array([1.0, 0.0, -1.0]), np.array([0.0])) == 1.0
    big = np.zeros(48)
    big[[0, 47]] = 1.0                       # w^47 + 1: roots on the unit circle, powers of 1e14 not needed
    assert backward_error(big, np.array([1e14])) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("den", [
    "1e-100 s^1.35 + s + 1e-100 s^0.65 + 1",     # np.roots gave w = 0 (residual 1): "unstable" beside a count of 0
    "1e-120 s^2.5 + s^1.5 + 1e-90 s^0.5 + 1",
    "1e-80 s^3 + s^2 + 1e-80 s + 1",
])
def test_matignon_declines_where_its_roots_are_not_the_polynomials(den):
    """Characteristic polynomials in w whose coefficients span ~1e100: Matignon's verdict either agrees with the
    argument principle or Matignon declines (AnalysisError, the count stands alone); never the contradiction
    "stable: 0 closed-loop poles" beside "Matignon: unstable" that `autotune analyze` printed."""
    from autotune.analysis.matignon import matignon as matignon_test
    from autotune.errors import AnalysisError
    from autotune.models import FOPID
    from autotune.models.parse import parse_tf
    from autotune.models.controllers import loop

    L = loop(FOPID(kp=1.0, ki=1.0, lam=1.0), parse_tf(f"1 / ({den})"))
    v = closed_loop_stability(L)
    try:
        r = matignon_test(characteristic(L))
    except AnalysisError as exc:
        assert "backward error" in str(exc) or "not determined" in str(exc)
        return
    assert r.stable == v.stable and r.rhp_poles == v.rhp_poles, (den, r.rhp_poles, v)


def test_pole_finder_names_roots_that_are_not_the_polynomials():
    """The same wide-coefficient loop in the pole finder (the reference response's modes): an AnalysisError that
    says why (np.roots' backward error), not only "Newton polish near 0+0j did not converge"."""
    from autotune.analysis.poles import closed_loop_poles
    from autotune.errors import AnalysisError
    from autotune.models import FOPID
    from autotune.models.controllers import loop
    from autotune.models.parse import parse_tf

    L = loop(FOPID(kp=1.0, ki=1.0, lam=1.0), parse_tf("1 / (1e-100 s^1.35 + s + 1e-100 s^0.65 + 1)"))
    with pytest.raises(AnalysisError, match="backward error"):
        closed_loop_poles(characteristic(L))
