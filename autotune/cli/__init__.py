"""The ``autotune`` command: ``analyze``, ``simulate``, ``sbl``, ``relay``, ``tune``, ``solvers``, ``demo``,
``batch`` (a study across plant perturbations), ``report`` (its tables and report again from a run directory) and
``compare-solvers`` (every solver on a benchmark suite, and the report).

The contract (every subcommand):

- **exit 0**: the answer on stdout. Warnings raised while computing it (numpy, scipy,
  autotune's own :class:`~autotune.errors.AccuracyWarning`) are collected and shown as
  one line each on stderr, ``autotune: warning: <Category>: <message>`` (distinct ones,
  at most ``autotune.io.cli_args.MAX_WARNINGS``); nothing else reaches stderr.
- **exit 2**: bad input. ONE line on stderr, ``autotune: error: ...``, naming the option
  (argparse types reject NaN, inf and out-of-range numbers with the option's name), the
  problem file and key path, or the output file. Raised as
  :class:`~autotune.errors.AutotuneError` (and ``OSError`` for files).
- **exit 3**: an internal error (a bug: any other exception, including RecursionError,
  FloatingPointError and MemoryError). ONE line,
  ``autotune: error: internal error in <command>: <Type>: <message> (please report)``;
  set ``AUTOTUNE_DEBUG=1`` for the traceback. A plain ``ValueError`` from numpy/scipy is
  such an internal error, not an input error: input checks raise typed errors.

- **exit 130 / 143**: interrupted by Ctrl-C (SIGINT) / SIGTERM (``kill PID``, a cluster scheduler's end of the
  allocation): both end the same way, a batch or comparison keeping every finished job and saying how to resume.

Never a traceback on stderr without ``AUTOTUNE_DEBUG``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings

from autotune.cli.batch import add_parsers as add_batch_parsers
from autotune.cli.compare import add_parsers as add_compare_parsers
from autotune.cli.commands import cmd_analyze, cmd_relay, cmd_sbl, cmd_simulate, cmd_tune
from autotune.cli.demo import cmd_demo
from autotune.errors import AnalysisError, AutotuneError
from autotune.io.cli_args import MIN_ORDER, ORDER, filter_time, gain, integer, in_range, nonnegative, one_line, positive, real, solver_name, warning_lines

EXIT_OK, EXIT_INPUT, EXIT_INTERNAL = 0, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        self.exit(EXIT_INPUT, f"autotune: error: {' '.join(str(message).split())}\n")

    def _get_values(self, action, arg_strings):
        # argparse drops a lone "--" value (``--lam=--``) and hands the option an empty list, bypassing its type
        if action.option_strings and action.nargs is None and list(arg_strings) == ["--"]:
            self.error(f"argument {'/'.join(action.option_strings)}: expected one value, got '--'")
        return super()._get_values(action, arg_strings)


def cmd_solvers(args) -> int:
    from autotune.io.jsonout import dumps
    from autotune.solvers import list_solvers

    rows = list_solvers()
    if args.json:
        print(dumps(rows))
        return 0
    for r in rows:
        kind = "exact" if r["exact_formulation"] else "surrogate"
        print(f"{r['name']:<32} {'installed' if r['installed'] else 'NOT installed':<14} {kind:<9} "
              f"{', '.join(r['capabilities'] + (['stochastic'] if r['stochastic'] else []))}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="autotune", description="Exact analysis and tuning of FO-PI^lam, PI and (FO-)PID controllers")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    a = sub.add_parser("analyze", help="margins (all crossings), Ms, stability of one controller")
    a.add_argument("problem", help="problem file (TOML)")
    a.add_argument("--kp", type=gain, required=True)
    a.add_argument("--ki", type=gain, required=True)
    a.add_argument("--lam", type=ORDER, default=None, help=f"integral order in [{MIN_ORDER:g}, 2] (default 1)")
    a.add_argument("--kd", type=gain, default=0.0)
    a.add_argument("--tf-s", dest="tf_s", type=filter_time, default=0.0,
                   help="derivative filter time constant: Kd s^mu / (tf_s s + 1) (s; default 0, the ideal derivative)")
    a.add_argument("--mu", type=ORDER, default=1.0, help=f"derivative order in [{MIN_ORDER:g}, 2] (default 1)")
    a.add_argument("--json", action="store_true", help="one strict JSON object on stdout")
    a.add_argument("--bode", metavar="FILE.png")
    a.add_argument("--nyquist", metavar="FILE.png")
    a.add_argument("--wplane", metavar="FILE.png", help="Matignon w-plane root plot")
    a.add_argument("--horizon", type=positive, default=20.0, help="horizon of the time-domain metrics (s)")
    a.add_argument("--dt", type=positive, default=1e-3, help="time step of the metrics' responses (s)")
    a.add_argument("--no-metrics", action="store_true", help="margins and stability only")
    a.set_defaults(func=cmd_analyze)

    m = sub.add_parser("simulate", help="closed-loop step response to CSV (t_s, r, y, u, e)")
    m.add_argument("problem")
    m.add_argument("--kp", type=gain, required=True)
    m.add_argument("--ki", type=gain, required=True)
    m.add_argument("--lam", type=ORDER, default=None, help=f"integral order in [{MIN_ORDER:g}, 2] (default 1)")
    m.add_argument("--kd", type=gain, default=0.0)
    m.add_argument("--tf-s", dest="tf_s", type=filter_time, default=0.0,
                   help="derivative filter time constant: Kd s^mu / (tf_s s + 1) (s; default 0, the ideal derivative)")
    m.add_argument("--mu", type=ORDER, default=1.0)
    m.add_argument("--input", choices=["setpoint", "load", "output"], default="setpoint")
    m.add_argument("--t-final", type=positive, default=20.0, help="s")
    m.add_argument("--dt", type=positive, default=1e-3, help="s")
    m.add_argument("--method", choices=["auto", "reference", "stepping", "oustaloup"], default="auto",
                   help="auto: stepping for integer-order plants; reference for fractional ones unless it cannot "
                        "take the loop or fails its self-check (then stepping, with a note); oustaloup: an "
                        "explicitly flagged approximation (N=5, 1e-3..1e3 rad/s)")
    m.add_argument("--u-min", type=real, default=None, help="actuator lower limit (controller output)")
    m.add_argument("--u-max", type=real, default=None, help="actuator upper limit")
    m.add_argument("--anti-windup", choices=["back-calculation", "clamping", "none"], default="back-calculation")
    m.add_argument("--out", required=True, metavar="FILE.csv")
    m.add_argument("--plot", metavar="FILE.png")
    m.set_defaults(func=cmd_simulate)

    s = sub.add_parser("sbl", help="stability boundary locus and labelled regions for one lam")
    s.add_argument("problem")
    s.add_argument("--lam", type=in_range(MIN_ORDER, 2.0, open_hi=True), required=True, help=f"in [{MIN_ORDER:g}, 2)")
    s.add_argument("--gm-db", type=in_range(0.0, 120.0), default=None,
                   help="GM spec in dB, [0, 120] (default: the problem's gm_db constraint)")
    s.add_argument("--pm-deg", type=in_range(0.0, 180.0, open_hi=True), default=None,
                   help="PM spec in deg, [0, 180) (default: the problem's pm_deg constraint)")
    s.add_argument("--kp-range", type=real, nargs=2, metavar=("LO", "HI"))
    s.add_argument("--ki-range", type=real, nargs=2, metavar=("LO", "HI"))
    s.add_argument("--resolution", type=integer(2), default=300, help="raster size for the cells (pixels per side)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--plot", metavar="FILE.png")
    s.set_defaults(func=cmd_sbl)

    r = sub.add_parser("relay", help="relay-feedback experiment: limit cycle, Ku, Pu and PI tuning rules")
    r.add_argument("problem")
    r.add_argument("--high", type=real, default=None, help="relay output when y falls below --switch-on")
    r.add_argument("--low", type=real, default=None, help="relay output when y rises above --switch-off")
    r.add_argument("--switch-on", dest="switch_on", type=real, default=None)
    r.add_argument("--switch-off", dest="switch_off", type=real, default=None)
    r.add_argument("--t-final", dest="t_final_s", type=positive, default=None, help="s")
    r.add_argument("--sample-time", dest="sample_time_s", type=positive, default=None, help="sampled relay (s)")
    r.add_argument("--bias", type=real, default=None)
    r.add_argument("--noise-std", dest="noise_std", type=nonnegative, default=None, help="needs --sample-time")
    r.add_argument("--json", action="store_true")
    r.add_argument("--plot", metavar="FILE.png")
    r.set_defaults(func=cmd_relay)

    t = sub.add_parser("tune", help="minimise the problem's objective under its constraints, certified")
    t.add_argument("problem")
    t.add_argument("--family", choices=["fopi", "pi", "pid", "fopid"], default=None,
                   help="default: the problem's (pid, fopid: derivative filter tf = (Kd/Kp)^(1/mu)/10 unless the "
                        "problem file says filter_n or tf_s)")
    t.add_argument("--solver", type=solver_name, default="nlopt:LN_COBYLA", help="see `autotune solvers`")
    t.add_argument("--seed", type=integer(0, 2**63 - 1), default=0)
    t.add_argument("--starts", type=integer(1, 1000), default=1, help="local runs from the best sampled start points")
    t.add_argument("--polish", type=solver_name, default=None, metavar="LOCAL",
                   help="a local solver run from the answer, e.g. nlopt:LN_COBYLA")
    t.add_argument("--verify", type=integer(0, 100_000), default=256, metavar="N",
                   help="a [plant_set]: certify the design on N further Latin-hypercube plants of its box plus its "
                        "2^k corners (k <= 6); 0: not beyond the set")
    t.add_argument("--refine", action="store_true",
                   help="a [plant_set]: add the verification's worst violator to the set and re-tune, until none")
    t.add_argument("--jobs", type=integer(1, 1024), default=1,
                   help="a [plant_set]: worker processes evaluating its members and verification plants (default 1)")
    t.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="a [plant_set]: evaluate the members on an existing Dask scheduler, tcp://HOST:PORT")
    t.add_argument("--json", action="store_true")
    t.add_argument("--plot", metavar="FILE.png", help="the optimum in its (Kp, Ki) region and its step response")
    t.set_defaults(func=cmd_tune)

    v = sub.add_parser("solvers", help="solver adapters: names, installed or not, capabilities")
    v.add_argument("--json", action="store_true")
    v.set_defaults(func=cmd_solvers)

    d = sub.add_parser("demo", help="analyze the seed's two designs and draw the stability regions")
    d.add_argument("--out", default="results/demo", help="folder for the figures")
    d.set_defaults(func=cmd_demo)

    add_batch_parsers(sub)
    add_compare_parsers(sub)
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is (as SIGINT raises KeyboardInterrupt), so it ends a run the same way."""


def _terminate(signum, frame):
    raise Terminated(f"signal {signum}")


def main(argv=None) -> int:
    """Run one subcommand under the contract of the module docstring; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:   # not the main thread (an embedding application): its own handlers stay
        previous = None
    try:
        return _run(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run(args) -> int:
    debug = bool(os.environ.get("AUTOTUNE_DEBUG"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = args.func(args)
        except AutotuneError as exc:
            where = ""
            if isinstance(exc, AnalysisError) and getattr(args, "problem", None):
                where = f"{args.problem}: "  # an analysis that cannot answer for this problem's loop: name the file
            print(f"autotune: error: {where}{one_line(exc)}", file=sys.stderr)
            return EXIT_INPUT
        except BrokenPipeError:  # the reader of stdout has gone (`autotune ... | head`): it has what it wanted
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at interpreter exit
            return 0
        except OSError as exc:  # output files (input files are read by load_problem, which names them)
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            print(f"autotune: error: {where}{exc.strerror or one_line(exc)}", file=sys.stderr)
            return EXIT_INPUT
        except KeyboardInterrupt as exc:
            term = isinstance(exc, Terminated) or isinstance(exc.__context__, Terminated)
            print(f"autotune: error: {'terminated (SIGTERM)' if term else 'interrupted'}", file=sys.stderr)
            return 143 if term else 130
        except (Exception, RecursionError, MemoryError) as exc:  # noqa: BLE001 - a bug: one line, never a traceback
            if debug:
                raise
            msg = "out of memory" if isinstance(exc, MemoryError) else one_line(exc)
            print(f"autotune: error: internal error in {args.command}: {type(exc).__name__}: {msg[:300]} "
                  "(please report)", file=sys.stderr)
            return EXIT_INTERNAL
    for line in warning_lines(caught):
        print(line, file=sys.stderr)
    return code
