"""Session-14 classes (time responses and the inputs around them): simulate's auto mode on fractional-order
plants, unstable loops whose growth does not show within the horizon, a Talbot node on a closed-loop pole, and
the small crashes fixed beside them (a zero plant in the relay test, an improper plant in the stepping set-up, a
suite file without its source). Right answers: closed forms, the exact stability test, the library's own errors."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from autotune.analysis.relay import RelaySettings, relay_test
from autotune.analysis.stepping import _state_space
from autotune.analysis.timeresp import reference_response
from autotune.compare.suite import SuiteFileError, load_suite
from autotune.errors import AnalysisError, ModelError
from autotune.models import FOPID, FractionalTF

from tests.bad_input_cases import Case, cli_case, problem_file, raises_case, value_case

_PODLUBNY = "1/(0.8*s^2.2 + 0.5*s^0.9 + 1)"


def _cli_simulate(id: str, lam: str, **expect) -> Case:
    def run():
        p = problem_file("trust", _PODLUBNY, family="fopi", lam=(0.1, 1.9))
        cli_case(id, ["simulate", p, "--kp", "1", "--ki", "0.5", "--lam", lam, "--t-final", "5", "--dt", "0.01",
                      "--out", str(Path(p).parent / "s.csv")], exit=0, **expect).run()
    return Case(id, run)


def _real_pole_on_the_real_node():
    # 1/(s - 1) under C = 0.5: the closed-loop pole 0.5 sits on the real node of the contour of t = 12.8/0.5
    g = FractionalTF.from_terms(((1.0, 0.0),), ((1.0, 1.0), (-1.0, 0.0)))
    r = reference_response(g, FOPID(0.5, 0.0, 1.0), "setpoint", 25.6, 0.1, signals=("y",))
    return r.y, 0.5 * np.expm1(0.5 * r.t_s) / 0.5


def _suite_without_source() -> None:
    d = Path(tempfile.mkdtemp(prefix="trust-suite-"))
    (d / "s.toml").write_text('schema = "autotune.suite/1"\nname = "s"\ntitle = "t"\nfamilies = ["pi"]\n'
                              '[controller]\nkp = [0, 1]\nki = [0, 1]\n[[specification]]\nid = "a"\n'
                              'objective = { metric = "ise_setpoint" }\n[[plant]]\nid = "p"\ngroup = "g"\n'
                              'expr = "1/(s+1)"\n')
    load_suite(d / "s.toml")


def _reference_at(expr: str, times):
    from autotune.analysis.timeresp import reference_at

    return reference_at(FractionalTF.parse(expr), FOPID(2.0, 1.0, 0.8), "setpoint", times)


CASES = [
    _cli_simulate("trust-cli-auto-incommensurate-orders-take-the-stepping", "0.8123457",
                  stdout=r"note: auto: the stepping, not the reference inversion \(orders .* need a polynomial of "
                         r"degree"),
    _cli_simulate("trust-cli-unstable-loop-that-does-not-look-it-warns", "0.8",
                  stderr=r"autotune: warning: the closed loop is not stable \(UNSTABLE: 2 closed-loop pole\(s\)"),
    value_case("trust-talbot-node-on-a-real-pole-is-exact", _real_pole_on_the_real_node,
               lambda got: np.all(np.isfinite(got[0]))
               and np.max(np.abs(got[0] - got[1]) / np.maximum(1.0, np.abs(got[1]))) <= 1e-9),
    value_case("trust-relay-on-a-zero-plant-sees-no-oscillation",
               lambda: relay_test(FractionalTF.from_terms([(0.0, 0.0)], [(1.0, 1.0), (1.0, 0.0)]), RelaySettings()),
               lambda res: not res.converged and "no oscillation" in res.reason),
    raises_case("trust-stepping-state-space-improper-plant",
                lambda: _state_space(FractionalTF.from_terms([(1.0, 2.0), (1.0, 0.0)], [(1.0, 1.0), (1.0, 0.0)])),
                ModelError, r"needs a proper plant"),
    raises_case("trust-suite-without-source-says-what-it-is", _suite_without_source, SuiteFileError,
                r"source: missing \(where the plants come from"),
    # reference_at (session 15: the certificate's peak windows): the times it takes, and the loops
    *[raises_case(f"trust-reference-at-{what}", lambda times=times: _reference_at("1/(s + 1)", times), AnalysisError,
                  r"reference_at: the times must be an ascending array")
      for what, times in (("descending", [0.2, 0.1]), ("nan", [0.1, float("nan")]), ("negative", [-0.1, 0.1]),
                          ("one-time", [0.1]), ("matrix", [[0.1, 0.2]]))],
    raises_case("trust-reference-at-dead-time", lambda: _reference_at("exp(-0.5 s)/(s + 1)", [0.1, 0.2]),
                AnalysisError, r"reference_at: a loop with dead time"),
    value_case("trust-reference-at-a-window-is-the-grid's", lambda: (
        _reference_at("1/(s + 1)", np.arange(100, 117) * 1e-3),
        reference_response(FractionalTF.parse("1/(s + 1)"), FOPID(2.0, 1.0, 0.8), "setpoint", 0.116, 1e-3)),
        lambda got: np.max(np.abs(got[0].y - got[1].y[100:])) <= 1e-12),
]
