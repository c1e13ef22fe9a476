"""Issue 7, class 7 (messages): the CLI contract, typed option values, bounded parsing, honest metrics.

Every case failed on the code before the fix (commit 3f262ee, checked by running this module
against an export of that tree: 60 of 63 failed) unless its comment says "passed before"; the
old behaviour is noted next to each group or case. Right answers are closed forms:
``G = k/(s+1)`` with ``C = 1 + 1/s`` gives ``L = k/s``: gain crossover at ``w = k`` with PM 90 deg,
setpoint error ``E = 1/(s+k)`` (ISE ``1/(2k)``) and load error ``-k/((s+1)(s+k))``
(ISE ``k^2/(1-k)^2 (1/(2k) + 1/2 - 2/(1+k))``).
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

from autotune.errors import ParseError
from tests.bad_input_cases import EQ9, TABLE1, Case, cli_case, raises_case, run_cli, value_case

HEAD = 'schema = "autotune.problem/1"\n'
FIRST_ORDER = HEAD + '[plant]\nnum = [[1, 0]]\nden = [[1, 1], [1, 0]]\n'
DELAYED = HEAD + '[plant]\nexpr = "2 exp(-0.5 s)/((s+1)(0.1s+1))"\n'
FO = HEAD + '[plant]\nexpr = "1/(0.8 s^2.2 + 0.5 s^0.9 + 1)"\n'
PI_ARGS = ["--kp", "1", "--ki", "1"]


def file_case(id: str, text: str | bytes, args, *, name: str = "p.toml", **kw) -> Case:
    """``cli_case`` on a problem file written at run time; ``{file}`` in ``args`` is its path."""
    def run():
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / name
            path.write_bytes(text if isinstance(text, bytes) else text.encode())
            cli_case(id, [str(a).format(file=path, dir=tmp) for a in args], **kw).run()

    return Case(id, run, **{k: v for k, v in kw.items() if k in ("timeout_s", "memory_mb")})


def _plant(k: float):
    from autotune.models.fractional_tf import FractionalTF

    return FractionalTF.from_terms([(k, 0)], [(1, 1), (1, 0)])


def _ise(k: float, which: str) -> float:
    from autotune.analysis.metrics import ise_parseval
    from autotune.models import pi

    return ise_parseval(_plant(k), pi(1, 1), which)


def _ise_load_exact(k: float) -> float:
    return k * k / (1 - k) ** 2 * (1 / (2 * k) + 0.5 - 2 / (1 + k))


def _close(a: float, b: float, rtol: float) -> bool:
    return abs(a - b) <= rtol * abs(b)


def _margins(k: float):
    from autotune.analysis.loop_analysis import analyze_loop
    from autotune.models import pi

    return analyze_loop(_plant(k), pi(1, 1)).margins


def _pm90_at(k: float):
    def check(m) -> bool:
        return m.wgc_rad_s is not None and _close(m.wgc_rad_s, k, 1e-9) and abs(m.pm_deg - 90.0) < 1e-9
    return check


def _no_warnings(fn):
    def run():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            value = fn()
        assert not caught, [f"{w.category.__name__}: {w.message}" for w in caught]
        return value
    return run


def _delayed_load_ise():
    from autotune.analysis.metrics import ise_parseval
    from autotune.models import pi
    from autotune.models.parse import parse_tf

    g = parse_tf("2 exp(-0.5 s)/((s+1)(0.1s+1))")
    return ise_parseval(g, pi(1, 0.5), "load"), ise_parseval(g, pi(1, 0.5), "load", fast=True)


def _parse(text: str):
    from autotune.models.parse import parse_tf

    return lambda: parse_tf(text)


def _internal_error_case(id: str, exc: BaseException) -> Case:
    """A bug deep inside (simulated) is ONE line, exit 3, never a traceback."""
    def run():
        import autotune.analysis.loop_analysis as la

        def boom(*a, **k):
            raise exc

        la.analyze_loop = boom  # the case runs in a forked child: nothing leaks out
        r = run_cli(["analyze", TABLE1, *PI_ARGS])
        lines = r.stderr.strip().splitlines()
        assert r.code == 3, (r.code, r.stderr)
        assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
        assert lines[0].startswith(f"autotune: error: internal error in analyze: {type(exc).__name__}"), lines[0]
        assert lines[0].endswith("(please report)"), lines[0]

    return Case(id, run)



CASES = [
    # ---- zero and tiny plant gains (before: "math domain error", log of an underflowed integrand) ----
    file_case("msg-zero-plant-is-a-model-error", HEAD + '[plant]\nnum = [[0, 0]]\nden = [[1, 1], [1, 0]]\n',
              ["analyze", "{file}", *PI_ARGS], exit=2, stderr=r"p\.toml: plant\.num: the plant is zero"),
    file_case("msg-zero-plant-expr", HEAD + '[plant]\nexpr = "0/(s+1)"\n', ["analyze", "{file}", *PI_ARGS],
              exit=2, stderr=r"plant\.expr: the plant is zero"),
    value_case("msg-ise-zero-error-is-zero", lambda: _zero_load_ise(), lambda v: v == 0.0),
    value_case("msg-ise-tiny-gain-1e-150-exact",
               lambda: (_ise(1e-150, "setpoint"), _ise(1e-150, "load")),
               lambda v: _close(v[0], 0.5e150, 1e-12) and _close(v[1], _ise_load_exact(1e-150), 1e-12)),
    value_case("msg-ise-tiny-gain-1e-20-exact", lambda: (_ise(1e-20, "setpoint"), _ise(1e-20, "load")),
               lambda v: _close(v[0], 0.5e20, 1e-12) and _close(v[1], _ise_load_exact(1e-20), 1e-12)),  # passed before
    raises_case("msg-ise-gain-1e-300-analysis-error", lambda: _ise(1e-300, "load"), ArithmeticError,
                r"ISE \(load\) by Parseval: .*double precision"),
    raises_case("msg-ise-gain-1e-320-not-inf", lambda: _ise(1e-320, "load"), ArithmeticError,
                r"ISE \(load\) by Parseval"),  # before: inf (the true value is 5e-321)
    value_case("msg-margins-tiny-gain-1e-200", lambda: _margins(1e-200), _pm90_at(1e-200)),  # before: PM inf
    value_case("msg-margins-tiny-gain-1e-150", lambda: _margins(1e-150), _pm90_at(1e-150)),  # passed before
    file_case("msg-tiny-plant-1e-300-margins-stand", HEAD + '[plant]\nnum = [[1e-300, 0]]\nden = [[1, 1], [1, 0]]\n',
              ["analyze", "{file}", *PI_ARGS], exit=0, stdout=r"beyond the float range",
              stderr=r"^autotune: warning: RuntimeWarning: metrics not computed: ISE \(setpoint\)"),
    file_case("msg-tiny-plant-1e-320-names-the-file", HEAD + '[plant]\nnum = [[1e-320, 0]]\nden = [[1, 1], [1, 0]]\n',
              ["analyze", "{file}", *PI_ARGS], exit=2, stderr=r"p\.toml: root isolation"),
    # ---- the parser's work is bounded before it is done (before: RecursionError traceback, hangs) ----
    file_case("msg-deep-nesting-in-expr", HEAD + '[plant]\nexpr = "' + "(" * 5000 + "1/(s+1)" + ")" * 5000 + '"\n',
              ["analyze", "{file}", *PI_ARGS], exit=2, stderr=r"plant\.expr: .*nested deeper than 100 levels"),
    raises_case("msg-parse-depth-limit", _parse("(" * 5000 + "s" + ")" * 5000), ParseError, r"deeper than 100"),
    value_case("msg-parse-depth-100-is-fine", _parse("(" * 100 + "s+1" + ")" * 100),
               lambda g: g.num.degree == 1 and g.den.degree == 0),  # passed before
    raises_case("msg-parse-huge-power", _parse("(s+1)^1e300"), ParseError, r"power 1e\+300 exceeds the limit 200",
                timeout_s=10),
    raises_case("msg-parse-term-explosion", _parse("(s^0.1+s^0.1234567+s^0.1765432+s^0.1913579+s^0.2312345)^60"), ParseError,
                r"terms \(at most 1000", timeout_s=20, memory_mb=500),
    raises_case("msg-parse-expansion-underflow", _parse("1/(0.01 s + 1)^200"), ParseError,
                r"multiplying out underflows double precision"),  # before: a degree-176 plant, silently
    raises_case("msg-parse-product-underflow", _parse("1e-200*1e-200/(s+1)"), ParseError,
                r"underflows"),  # before: the zero plant
    raises_case("msg-parse-too-long", _parse("1+" * 10000 + "1"), ParseError, r"longer than 20000 characters"),
    value_case("msg-parse-error-is-short", lambda: _message(_parse("1+" * 4000 + "x")),
               lambda m: "cannot read" in m and len(m) < 300 and "\n" not in m),
    value_case("msg-parse-exp-minus-s", lambda: _parse("exp(-s)/(s+1)")().split_delay()[2], lambda d: d == 1.0),
    # ---- problem files name themselves and their keys ----
    file_case("msg-non-utf8-file-named", b'schema = "autotune.problem/1"\n# \xff\xfe\n[plant]\nexpr = "1/(s+1)"\n',
              ["analyze", "{file}", *PI_ARGS], exit=2, stderr=r"p\.toml: not UTF-8 text \(byte 0xff at offset 32\)"),
    file_case("msg-toml-nested-too-deeply", HEAD + "[plant]\nnum = " + "[" * 5000 + "]" * 5000 + "\n",
              ["analyze", "{file}", *PI_ARGS], exit=2, stderr=r"p\.toml: arrays or inline tables nested too deeply"),
    file_case("msg-utf8-bom-is-accepted", "\ufeff" + FIRST_ORDER, ["analyze", "{file}", *PI_ARGS, "--no-metrics"], exit=0,
              stdout=r"PM\s+90 deg at 1\.0* rad/s"),  # L = 1/s: PM 90 deg at 1 rad/s; before: "Invalid statement"
    file_case("msg-directory-is-not-a-problem", "", ["analyze", "{dir}", *PI_ARGS], exit=2,
              stderr=r"is a directory, not a problem file"),
    file_case("msg-relay-seed-fractional", FIRST_ORDER + "[relay]\nseed = 1.5\n", ["relay", "{file}"], exit=2,
              stderr=r"relay\.seed: expected an integer, got float 1\.5"),  # before: truncated to 1, exit 0
    file_case("msg-relay-seed-negative", FIRST_ORDER + "[relay]\nseed = -4\n", ["relay", "{file}"], exit=2,
              stderr=r"relay\.seed: must be >= 0"),
    file_case("msg-description-not-a-string", HEAD + "description = 5\n" + FIRST_ORDER[len(HEAD):],
              ["analyze", "{file}", *PI_ARGS], exit=2, stderr=r"description: expected a string, got int"),
    file_case("msg-tune-without-objective", FIRST_ORDER, ["tune", "{file}"], exit=2,
              stderr=r"no \[objective\] to minimise"),
    # ---- every numeric option is typed: NaN, inf, out of range name the option (before: accepted or unnamed) ----
    cli_case("msg-kp-nan", ["analyze", TABLE1, "--kp", "nan", "--ki", "1"], exit=2,
             stderr=r"argument --kp: expected a finite number"),
    cli_case("msg-ki-inf", ["analyze", TABLE1, "--kp", "1", "--ki=-inf"], exit=2,
             stderr=r"argument --ki: expected a finite number"),
    cli_case("msg-kd-huge", ["analyze", EQ9, *PI_ARGS, "--kd", "1e308"], exit=2,
             stderr=r"argument --kd: must be 0 or have 1e-100 <= \|value\| <= 1e\+100"),  # before: LinAlgError from infs
    # the derivative filter's time constant (issue 11): a negative or non-finite tf_s names the option (passed before)
    cli_case("msg-tf-s-negative", ["analyze", TABLE1, *PI_ARGS, "--kd", "0.1", "--tf-s=-1"], exit=2,
             stderr=r"argument --tf-s: must be >= 0 \(0: the ideal derivative\)"),
    cli_case("msg-simulate-tf-s-nan", ["simulate", TABLE1, *PI_ARGS, "--kd", "0.1", "--tf-s", "nan", "--out", "/dev/null"],
             exit=2, stderr=r"argument --tf-s: expected a finite number"),
    file_case("msg-kp-subnormal", DELAYED, ["analyze", "{file}", "--kp", "1e-320", "--ki", "2"], exit=2,
              stderr=r"argument --kp: must be 0 or have 1e-100"),  # before: OverflowError traceback
    file_case("msg-design-bound-subnormal", FIRST_ORDER + "[controller]\nki = [1e-320, 1]\n", ["tune", "{file}"], exit=2,
              stderr=r"controller\.ki: a nonzero gain bound must have magnitude >= 1e-100"),
    raises_case("msg-fopid-gain-overflow", lambda: _fopid(1e200, 1.0), ValueError, r"controller kp = 1e\+200: \|kp\| must be"),
    file_case("msg-design-bound-huge", FIRST_ORDER + "[controller]\nkp = [0, 1e300]\n", ["tune", "{file}"], exit=2,
              stderr=r"controller\.kp: gains must lie in \[-1e\+100, 1e\+100\]"),
    cli_case("msg-lam-5", ["analyze", TABLE1, *PI_ARGS, "--lam", "5"], exit=2, stderr=r"argument --lam: must be in"),
    cli_case("msg-lam-double-dash", ["analyze", TABLE1, *PI_ARGS, "--lam=--"], exit=2,
             stderr=r"argument --lam: expected one value"),  # before: TypeError traceback
    cli_case("msg-horizon-0", ["analyze", TABLE1, *PI_ARGS, "--horizon", "0"], exit=2,
             stderr=r"argument --horizon: must be > 0"),
    cli_case("msg-analyze-dt-negative", ["analyze", TABLE1, *PI_ARGS, "--dt", "-1"], exit=2,
             stderr=r"argument --dt: must be > 0"),
    cli_case("msg-simulate-t-final-negative", ["simulate", TABLE1, *PI_ARGS, "--t-final", "-1", "--out", "/dev/null"],
             exit=2, stderr=r"argument --t-final: must be > 0"),
    cli_case("msg-simulate-u-max-nan", ["simulate", TABLE1, *PI_ARGS, "--u-max", "nan", "--out", "/dev/null"],
             exit=2, stderr=r"argument --u-max: expected a finite number"),
    cli_case("msg-sbl-resolution-0", ["sbl", TABLE1, "--lam", "1", "--resolution", "0"], exit=2,
             stderr=r"argument --resolution: must be an integer >= 2"),  # before: exit 0, a silent 0-pixel raster
    cli_case("msg-sbl-resolution-negative", ["sbl", TABLE1, "--lam", "1", "--resolution", "-5"], exit=2,
             stderr=r"argument --resolution"),  # before: "negative dimensions are not allowed"
    cli_case("msg-sbl-resolution-fractional", ["sbl", TABLE1, "--lam", "1", "--resolution", "40.5"], exit=2,
             stderr=r"argument --resolution: expected an integer"),  # before: "invalid int value"
    cli_case("msg-sbl-lam-subnormal", ["sbl", TABLE1, "--lam", "1e-320", "--resolution", "40"], exit=2,
             stderr=r"argument --lam: must be in \[1e-06, 2\)"),  # before: exit 0, raw overflow warning
    cli_case("msg-sbl-gm-db-huge", ["sbl", TABLE1, "--lam", "1", "--gm-db", "1e6", "--resolution", "40"], exit=2,
             stderr=r"argument --gm-db: must be in \[0, 120\]"),  # before: OverflowError traceback
    cli_case("msg-sbl-pm-deg-nan", ["sbl", TABLE1, "--lam", "1", "--pm-deg", "nan", "--resolution", "40"], exit=2,
             stderr=r"argument --pm-deg: expected a finite number"),
    cli_case("msg-sbl-kp-range-reversed", ["sbl", TABLE1, "--lam", "1", "--kp-range", "5", "1", "--ki-range", "0", "1",
                                           "--resolution", "40"], exit=2, stderr=r"--kp-range: LO must be < HI"),
    cli_case("msg-relay-noise-negative", ["relay", TABLE1, "--noise-std", "-1"], exit=2,
             stderr=r"argument --noise-std: must be >= 0"),
    cli_case("msg-relay-sample-time-0", ["relay", TABLE1, "--sample-time", "0"], exit=2,
             stderr=r"argument --sample-time: must be > 0"),
    cli_case("msg-relay-output-points-name-t-final", ["relay", TABLE1, "--t-final", "1e5"], exit=2,
             stderr=r"1e\+08 output points; the limit is 2e7.*shorten t_final_s \(--t-final\)"),  # before: blamed output_step_s
    file_case("msg-relay-steps-capped", FO, ["relay", "{file}", "--t-final", "1000"], exit=2,
              stderr=r"1000000 steps.*the limit is 300000 steps", memory_mb=1500),  # before: MemoryError / 4 GB
    cli_case("msg-tune-starts-negative", ["tune", EQ9, "--starts", "-3"], exit=2,
             stderr=r"argument --starts: must be an integer in \[1, 1000\]"),  # before: exit 0, ignored
    cli_case("msg-tune-starts-0", ["tune", EQ9, "--starts", "0"], exit=2, stderr=r"argument --starts"),
    cli_case("msg-tune-seed-negative", ["tune", EQ9, "--seed", "-1"], exit=2, stderr=r"argument --seed"),
    cli_case("msg-tune-unknown-solver", ["tune", EQ9, "--solver", "nlopt:FOO"], exit=2,
             stderr=r"argument --solver: unknown solver 'nlopt:FOO'"),
    cli_case("msg-tune-unknown-polish", ["tune", EQ9, "--polish", "bogus"], exit=2,
             stderr=r"argument --polish: unknown solver"),  # before: ran the whole tune, then failed
    # ---- warnings on successful runs: one line each, never raw (before: a 4-line IntegrationWarning) ----
    file_case("msg-delayed-analyze-warnings-are-one-line", DELAYED, ["analyze", "{file}", "--kp", "1", "--ki", "0.5"],
              exit=0, stdout=r"ISE\s+setpoint 0\.886406", stderr=r"\A(autotune: warning: [^\n]*\n)*\Z"),
    # (stderr: nothing but one-line notes; the Gauss-Legendre ISE certifies this loop without the AccuracyWarning
    # that used to be the one line here)
    value_case("msg-delayed-load-ise-certified", _no_warnings(_delayed_load_ise),
               lambda v: _close(v[0], v[1], 1e-12)),  # before: IntegrationWarning (round-off) on every call
    # ---- internal errors: one line, exit 3 (before: a numpy ValueError looked like bad input; others a traceback) ----
    _internal_error_case("msg-internal-valueerror-exit-3", ValueError("operands could not be broadcast")),
    _internal_error_case("msg-internal-recursion-exit-3", RecursionError("maximum recursion depth exceeded")),
    _internal_error_case("msg-internal-fpe-exit-3", FloatingPointError("overflow encountered in multiply")),
]


def _fopid(kp: float, ki: float):
    from autotune.models import FOPID

    return FOPID(kp, ki)


def _zero_load_ise() -> float:
    from autotune.analysis.metrics import ise_parseval
    from autotune.models import pi
    from autotune.models.fractional_tf import FractionalTF

    return ise_parseval(FractionalTF.from_terms([(0.0, 0)], [(1, 1), (1, 0)]), pi(1, 1), "load")


def _message(fn) -> str:
    try:
        fn()
    except ParseError as exc:
        return str(exc)
    raise AssertionError("no ParseError")

