"""Plant sets in problem files (issue 10): bad [plant_set] tables and [objective] aggregates with the key path
they name, the member cap checked before any sampling, and valid edge sets with their right answers.

New with the robust tuning (there was no [plant_set] before: every case failed, "unknown key plant_set").
Right answers of the valid edge cases: a half-width of 0 leaves every member equal to the base plant; a
member of an explicit list is the plant its table gives (DCMotor.tf of its values).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from autotune.errors import ProblemFileError
from tests.bad_input_cases import Case, cli_case, raises_case, value_case

MOTOR = "[plant.dc_motor]\nJ = 0.03\nb = 0.019\nK = 0.1331\nR = 6.0\nL = 4.5e-3\n"
HEAD = 'schema = "autotune.problem/1"\nname = "set"\n' + MOTOR
OBJ = '[objective]\nmetric = "ise_setpoint"\n'
TERMS = 'schema = "autotune.problem/1"\n[plant]\nnum = [[1.0, 0]]\nden = [[0.5, 1.5], [1.0, 1.0], [0.2, 0.5], [1.0, 0]]\n'
LHS = '[plant_set.perturbation]\nsampling = "latin_hypercube"\ncases = 3\nrelative = { J = 0.2, R = 0.2 }\n'


def _load(text: str):
    from autotune.io.problem_file import load_problem_dict
    import tomllib

    return load_problem_dict(tomllib.loads(text), "set.toml")


def bad(id: str, body: str, match: str) -> Case:
    return raises_case(id, lambda: _load(HEAD + body), ProblemFileError, match)


def _file(text: str) -> str:
    d = Path(tempfile.mkdtemp(prefix="autotune-set-case-"))
    (d / "p.toml").write_text(text)
    return str(d / "p.toml")


def _all_nominal(p):
    assert len(p.plant_set) == 4, len(p.plant_set)
    assert all(g == p.plant for g in p.plant_set.members), p.plant_set.members
    return True


def _listed(p):
    from autotune.models.dc_motor import DCMotor

    want = DCMotor(0.036, 0.019, 0.1331, 6.0, 4.5e-3).tf()
    assert p.plant_set.members == (want,), p.plant_set.members  # include_nominal = false: the list alone
    assert p.plant_set.nominal is None and p.plant_set.box is None
    return True


CASES = [
    bad("set_aggregate_unknown", '[plant_set]\n' + LHS + '[objective]\nmetric = "ise_setpoint"\naggregate = "max"\n',
        r"objective\.aggregate: must be one of worst, mean, nominal, got 'max'"),
    bad("set_aggregate_without_set", '[objective]\nmetric = "ise_setpoint"\naggregate = "worst"\n',
        r"objective\.aggregate: only with a \[plant_set\]"),
    bad("set_empty_plants", OBJ + '[plant_set]\nplants = []\n', r"plant_set\.plants: expected a non-empty array"),
    bad("set_empty_table", OBJ + '[plant_set]\n', r"plant_set: give exactly one of \[plant_set\.perturbation\] or "
                                                  r"plants"),
    bad("set_both_forms", OBJ + '[plant_set]\nplants = [{ expr = "1/(s+1)" }]\n' + LHS,
        r"plant_set: give exactly one .* \(found perturbation, plants\)"),
    bad("set_unknown_key", OBJ + '[plant_set]\nmembers = 3\n' + LHS, r"plant_set\.members: unknown key"),
    bad("set_perturbation_param_unknown", OBJ + '[plant_set.perturbation]\ncases = 2\nrelative = { X = 0.2 }\n',
        r"plant_set\.perturbation\.relative\.X: unknown parameter 'X'"),
    bad("set_perturbation_key_unknown", OBJ + '[plant_set.perturbation]\ncases = 2\nwidth = 3\nrelative = { J = 0.2 }\n',
        r"plant_set\.perturbation\.width: unknown key"),
    bad("set_perturbation_half_width", OBJ + '[plant_set.perturbation]\ncases = 2\nrelative = { J = 1.0 }\n',
        r"plant_set\.perturbation\.relative\.J: a relative half-width must lie in \[0, 1\)"),
    bad("set_perturbation_no_cases", OBJ + '[plant_set.perturbation]\nrelative = { J = 0.1 }\n',
        r"plant_set\.perturbation\.cases: missing"),
    bad("set_perturbation_list", OBJ + '[plant_set.perturbation]\nsampling = "list"\nrelative = { J = 0.1 }\n',
        r"plant_set\.perturbation\.sampling: .*an explicit list of plants is plant_set\.plants"),
    bad("set_too_many_members", OBJ + '[plant_set.perturbation]\ncases = 1000\ncorners = true\n'
                                      'relative = { J = 0.1, b = 0.1, K = 0.1, R = 0.1, L = 0.1 }\n',
        r"plant_set\.perturbation: 1032 members; a plant set has at most 1024"),
    bad("set_grid_too_big", OBJ + '[plant_set.perturbation]\nsampling = "grid"\nlevels = 100000\n'
                                  'relative = { J = 0.1, b = 0.1 }\n', r"at most 1024"),
    bad("set_term_of_motor", OBJ + '[plant_set.perturbation]\ncases = 2\nrelative = { "den[0].coef" = 0.1 }\n',
        r"den\[0\]\.coef needs a plant given by num/den terms"),
    raises_case("set_corners_too_many", lambda: _load(TERMS + OBJ + '[plant_set.perturbation]\ncases = 2\ncorners = true\n'
                                                      'relative = { "num[0].coef" = 0.1, "den[0].coef" = 0.1, '
                                                      '"den[1].coef" = 0.1, "den[2].coef" = 0.1, "den[0].order" = 0.1, '
                                                      '"den[1].order" = 0.1, "den[3].coef" = 0.1 }\n'),
                ProblemFileError, r"plant_set\.perturbation\.corners: 7 parameters have 128 corners"),
    bad("set_nominal_aggregate_without_nominal",
        '[objective]\nmetric = "ise_setpoint"\naggregate = "nominal"\n[plant_set]\ninclude_nominal = false\n' + LHS,
        r"objective\.aggregate: 'nominal' needs the nominal plant in the set"),
    bad("set_plant_of_list_bad", OBJ + '[plant_set]\nplants = [{ num = [[1, 0]] }]\n',
        r"plant_set\.plants\[0\]\.den: missing"),
    bad("set_delay_zero", OBJ + '[plant_set.perturbation]\ncases = 2\nrelative = { delay_s = 0.1 }\n',
        r"relative\.delay_s: delay_s is 0 in the problem file"),
    value_case("set_half_width_zero_is_nominal",
               lambda: _load(HEAD + OBJ + '[plant_set.perturbation]\ncases = 3\nrelative = { J = 0.0, R = 0.0 }\n'),
               _all_nominal),
    value_case("set_explicit_list", lambda: _load(
        HEAD + OBJ + '[plant_set]\ninclude_nominal = false\n[[plant_set.plants]]\n'
                     'dc_motor = { J = 0.036, b = 0.019, K = 0.1331, R = 6.0, L = 4.5e-3 }\n'), _listed),
    cli_case("set_cli_refine_without_set", ["tune", str(Path(__file__).resolve().parents[2] / "problems" /
                                                        "dc_motor_table1.toml"), "--refine"],
             exit=2, stderr=r"--refine: the problem has no \[plant_set\]"),
    Case("set_cli_bad_aggregate", lambda: cli_case(
        "inner", ["tune", _file(HEAD + '[plant_set]\n' + LHS + '[objective]\nmetric = "ise_setpoint"\n'
                                                               'aggregate = "median"\n')],
        exit=2, stderr=r"objective\.aggregate: must be one of worst, mean, nominal").run()),
    cli_case("set_cli_jobs_without_set", ["tune", str(Path(__file__).resolve().parents[2] / "problems" /
                                                     "dc_motor_table1.toml"), "--jobs", "2"],
             exit=2, stderr=r"--jobs: the problem has no \[plant_set\]"),
    cli_case("set_cli_scheduler_without_set", ["tune", str(Path(__file__).resolve().parents[2] / "problems" /
                                                          "dc_motor_table1.toml"), "--scheduler", "tcp://127.0.0.1:1"],
             exit=2, stderr=r"--scheduler: the problem has no \[plant_set\]"),
    cli_case("set_cli_jobs_zero", ["tune", str(Path(__file__).resolve().parents[2] / "problems" / "dc_motor_robust.toml"),
                                   "--jobs", "0"], exit=2, stderr=r"--jobs"),
    Case("set_cli_scheduler_unreachable", lambda: cli_case(
        "inner", ["tune", _file(HEAD + '[plant_set]\n' + LHS + OBJ), "--verify", "0", "--scheduler",
                  "tcp://127.0.0.1:1"], exit=2,
        stderr=r"--scheduler tcp://127\.0\.0\.1:1: cannot connect to a Dask scheduler there").run(), timeout_s=60),
    Case("set_cli_verify_negative", lambda: cli_case(
        "inner", ["tune", _file(HEAD + '[plant_set]\n' + LHS + OBJ), "--verify", "-1"], exit=2,
        stderr=r"--verify").run()),
]
