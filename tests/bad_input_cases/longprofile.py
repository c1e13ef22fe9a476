"""Defects the long hypothesis profile found (see tests/test_long_profile_regressions.py for the class tests).

- ``longprof-cluster-*``: a multiplied-out multiple closed-loop pole far from the axis (its half-plane is
  certain) raised "not determined in double precision" from the reference step response and the CLI;
  answers derived independently: T = (s+1)/(2s+1) after cancellation, y = 1 - e^(-t/2)/2.
- ``longprof-real-loop-*``: L = 0.005/s^2 after cancellation (L(jw) real for every w) listed a rounding
  "phase crossover" at 0.8165 rad/s; now none, GM NaN, PM 0 at w = sqrt(0.005) (closed form).
- ``longprof-parse-*``: sums of long powers multiplied out without a total bound (20 copies took 5.5 s;
  500 fit in MAX_LENGTH): now refused by the term-product budget.
All fail on the code before the fix except three guards: ``longprof-cluster-stable`` (the argument-principle
verdict was right), ``longprof-real-loop-static-minus-one`` (L = -1 keeps GM = 1) and
``longprof-parse-single-long-power`` (a legitimate long power still parses).
"""

from __future__ import annotations

import math

import numpy as np

from tests.bad_input_cases import raises_case, value_case


def _cluster_loop():
    from tests.strategies import LoopCase

    cube = ((1.0, 3.0), (6.0, 2.0), (12.0, 1.0), (8.0, 0.0))
    return LoopCase("rational", num=cube, den=cube, delay_s=0.0, kp=1.0, ki=1.0, lam=1.0)


def _cluster_step():
    from autotune.analysis.timeresp import reference_response

    c = _cluster_loop()
    r = reference_response(c.plant, c.controller, "setpoint", 5.0, 1e-2, signals=("y",))
    return float(np.max(np.abs(r.y[1:] - (1 - 0.5 * np.exp(-r.t_s[1:] / 2)))))


def _cluster_poles():
    from autotune.analysis.poles import closed_loop_poles

    L = _cluster_loop().loop
    p = closed_loop_poles(L.den + L.num)
    return p.clustered and bool(np.all(np.abs(p.s + 2) <= p.radius)) and bool(np.all(p.s.real + p.radius < 0))


def _real_loop():
    from tests.strategies import LoopCase

    return LoopCase("integrator", num=((0.1, 2.0), (0.2, 1.0), (0.1015625, 0.0)),
                    den=((1.0, 4.0), (3.0, 3.0), (3.015625, 2.0), (1.015625, 1.0)), delay_s=0.0,
                    kp=0.05, ki=0.05, lam=1.0).loop


def _margins(loop):
    from autotune.analysis.margins import margins

    return margins(loop)


def _real_ok(m):
    w = math.sqrt(0.005)
    return (m.phase_crossovers_rad_s == () and math.isnan(m.gm_abs) and len(m.gain_crossovers_rad_s) == 1
            and abs(m.gain_crossovers_rad_s[0] - w) <= 1e-12 * w and abs(m.pm_deg) <= 1e-9
            and any(n.startswith("L(jw) is real at every frequency") for n in m.notes))


def _minus_one():
    from autotune.models import FractionalTF

    return FractionalTF.from_terms([(-1.0, 1), (-0.3, 0)], [(1.0, 1), (0.3, 0)])


def _parse(expr):
    from autotune.models.parse import parse_tf

    return lambda: parse_tf(expr)


def _timed_parse_refusal():
    import time

    from autotune.errors import ParseError
    from autotune.models.parse import parse_tf

    t0 = time.process_time()
    try:
        parse_tf("+".join(["(1+s+s^2+s^3+s^4+s^5)^166"] * 60))
    except ParseError as exc:
        return time.process_time() - t0, str(exc)
    return time.process_time() - t0, "parsed"


CASES = [
    value_case("longprof-cluster-step-closed-form", _cluster_step, lambda e: e <= 1e-7),
    value_case("longprof-cluster-poles-in-their-discs", _cluster_poles, bool),
    value_case("longprof-cluster-stable", lambda: __import__("autotune.analysis.stability", fromlist=["x"])
               .closed_loop_stability(_cluster_loop().loop), lambda v: v.stable and v.rhp_poles == 0),
    value_case("longprof-real-loop-no-phase-crossover", lambda: _margins(_real_loop()), _real_ok),
    value_case("longprof-real-loop-static-minus-one", lambda: _margins(_minus_one()),
               lambda m: m.gm_abs == 1.0 and m.ms == math.inf),
    raises_case("longprof-parse-sum-of-long-powers", _parse("+".join(["(1+s+s^2+s^3+s^4+s^5)^166"] * 60)),
                __import__("autotune.errors", fromlist=["ParseError"]).ParseError,
                r"needs at least \d+ term products to multiply out; the limit is 1000000", timeout_s=5.0),
    # refused by the term-product budget in ~0.65 s of CPU (1.1 s with the other core busy: CPU time inflates
    # under contention too); the parser before the budget ran past 5 s
    value_case("longprof-parse-refused-quickly", _timed_parse_refusal,
               lambda r: r[0] < 2.5 and "term products" in r[1], timeout_s=10.0),
    value_case("longprof-parse-single-long-power", _parse("(1+s+s^2+s^3+s^4+s^5)^166"),
               lambda g: len(g.num.terms) == 831 and g.num.degree == 830),
]
