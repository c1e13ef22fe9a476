"""Internal stability and gain margins no gain supports (prefix ``internal``; issue 7 items 1 and 2).

``L = C G`` cancels a common ``s^k`` (FractionalTF), so a PI on a plant with a zero at s = 0 used to
be "stable" while u ramps; ``C = 0`` on ``1/(s (s+1))`` lost the plant's pole at 0 the same way; a
loop unstable for every gain reported GM = inf. Right answers: the unreduced characteristic
polynomial ``Dc Dg + Nc Ng`` (worked out in each comment), Routh for ``D + k N``. 9 of the 13 cases
failed on the code before the fix (an export of commit 1ba085d); the other four (p-only, the zero
controller on a stable plant, the counted RHP cancellation, the stabilisable unstable loop's GM)
passed before and guard against over-reach.
"""

from __future__ import annotations

import math

from tests.bad_input_cases import Case, cli_case, problem_file, value_case


def _verdict(plant, kp, ki, lam=1.0, kd=0.0):
    from autotune.analysis.stability import closed_loop_stability
    from autotune.models import FOPID, FractionalTF, loop

    return closed_loop_stability(loop(FOPID(kp, ki, lam, kd, 1.0), FractionalTF.parse(plant)))


def _margins(plant, kp=1.0, ki=0.0, lam=1.0):
    from autotune.analysis.margins import margins
    from autotune.models import FOPID, FractionalTF, loop

    return margins(loop(FOPID(kp, ki, lam), FractionalTF.parse(plant)))


def _cli(id, args_fn, **kw) -> Case:
    def run():
        cli_case(id, args_fn(), **kw).run()
    return Case(id, run)


def _tune_status(expr, lam=None):
    from autotune.io.problem_file import load_problem_dict
    from autotune.solvers import Options
    from autotune.tune import tune
    from tests.bad_input_cases.tuning import _problem as problem_dict

    r = tune(load_problem_dict(problem_dict(expr=expr, family="fopi" if lam else "pi", lam=lam)), "nlopt:LN_COBYLA",
             options=Options(max_evals=120, max_time_s=15))
    return r.status.value, r.certificate.reasons


CASES = [
    # s/(s+1)^2, PI 1 + 1/s: Dc Dg + Nc Ng = s (s+1)^2 + (s+1) s = s (s+1)(s+2): a root at 0 (u ramps)
    value_case("internal-pi-origin-zero", lambda: _verdict("s/(s^2 + 2 s + 1)", 1.0, 1.0),
               lambda v: not v.stable and v.hidden_origin_order == 1.0 and "NOT INTERNALLY STABLE" in v.summary),
    # s^0.5/(s+1), PI: s (s+1) + (s+1) s^0.5 = s^0.5 (s+1)(s^0.5 + 1): the branch point 0 is a root
    value_case("internal-fo-plant-pi", lambda: _verdict("s^0.5/(s + 1)", 1.0, 1.0),
               lambda v: not v.stable and v.hidden_origin_order == 0.5),
    # FO-PI s^0.7 on s/(s^2+s+1): s^0.7 (s^2+s+1) + (s^0.7 + 1) s: cancels s^0.7
    value_case("internal-fopi-origin-zero", lambda: _verdict("s/(s^2 + s + 1)", 1.0, 1.0, lam=0.7),
               lambda v: not v.stable and v.hidden_origin_order == 0.7),
    # P only on the same plant: (s+1)^2 + s is stable, nothing cancels
    value_case("internal-p-only-is-stable", lambda: _verdict("s/(s^2 + 2 s + 1)", 1.0, 0.0), lambda v: v.stable),
    # C = s (Kd only) on 1/(s (s+1)): s (s+1) + s = s (s+2): G's pole at 0 cancels C's zero (y ramps under load)
    value_case("internal-derivative-on-integrator", lambda: _verdict("1/(s (s + 1))", 0.0, 0.0, kd=1.0),
               lambda v: not v.stable and v.hidden_origin_order == 1.0),
    # C = 0 on 1/(s (s+1)): the plant's pole at 0 is a closed-loop pole; on 1/(s+1) stable
    value_case("internal-zero-controller-integrating-plant", lambda: _verdict("1/(s (s + 1))", 0.0, 0.0),
               lambda v: not v.stable and v.axis_poles),
    value_case("internal-zero-controller-stable-plant", lambda: _verdict("1/(s + 1)", 0.0, 0.0), lambda v: v.stable),
    # RHP cancellation (s - 1) between C = (s-1)/s and G = 1/((s-1)(s+1)): stays in Q = (s-1)(s^2+s+1), counted
    value_case("internal-rhp-cancellation-counted", lambda: _verdict("1/((s - 1)(s + 1))", 1.0, -1.0),
               lambda v: not v.stable and v.rhp_poles == 1),
    # k/(s (s-1)): s^2 - s + k is unstable for every k (Routh): no gain margin, not inf
    value_case("internal-gm-none-every-gain-unstable", lambda: _margins("1/(s (s - 1))"),
               lambda m: math.isnan(m.gm_db) and m.wpc_rad_s is None and any("every gain" in n for n in m.notes)),
    # 20/(s+1)^3: unstable, stable for k in (0, 0.4): the GM stays the crossing's -7.96 dB
    value_case("internal-gm-unstable-but-stabilisable", lambda: _margins("20/((s + 1)^3)"),
               lambda m: abs(m.gm_db - 20 * math.log10(0.4)) < 1e-9),
    value_case("internal-gm-none-with-cancellation", lambda: _margins("s/(s^2 + 2 s + 1)", 1.0, 1.0),
               lambda m: math.isnan(m.gm_db) and any("cancel s^1" in n for n in m.notes)),
    # the CLI says it, and computes no metrics for it
    _cli("internal-cli-analyze", lambda: ["analyze", problem_file("internal", "s/(s^2 + 2*s + 1)", kp=(0, 2), ki=(0.5, 4.0)), "--kp", "1", "--ki", "1"], exit=0,
         stdout=r"stability NOT INTERNALLY STABLE: C and G cancel s\^1 at s = 0[\s\S]*metrics   none"),
    # the tuner: every Ki in [0.5, 4] cancels the zero: no stabilising design, and the certificate says why
    value_case("internal-tune-no-stabilising-design", lambda: _tune_status("s/(s^2 + 2 s + 1)"),
               lambda r: r[0] == "no_stabilising_design" and any("cancel s^1" in x for x in r[1]), timeout_s=90),
]
