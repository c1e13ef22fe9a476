"""Read ``problems/*.toml`` (schema ``autotune.problem/1``) into a :class:`~autotune.problem.Problem`.

Every error names the key path that caused it (``plant.den[1][0]: ...``).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from autotune.errors import ModelError, ProblemFileError
from autotune.models.controllers import MAX_GAIN, MIN_GAIN
from autotune.models.dc_motor import DCMotor
from autotune.models.fractional_tf import FractionalTF
from autotune.problem import (DEFAULT_BOUNDS, DEFAULT_FILTER_N, DERIVATIVE_FAMILIES, FAMILIES, PARAMETERS, Constraint,
                              DesignSpace, Problem, objective_term_error)

SCHEMA = "autotune.problem/1"
_TOP_KEYS = {"schema", "name", "description", "plant", "plant_set", "controller", "objective", "constraints", "relay",
             "evaluation"}
_DC_MOTOR_KEYS = {"J": "J_kg_m2", "b": "b_N_m_s", "K": "K_N_m_per_A", "R": "R_ohm", "L": "L_H"}


def _fail(path: str, msg: str):
    raise ProblemFileError(f"{path}: {msg}")


def _number(value, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(path, f"expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        _fail(path, f"expected a finite number, got {value!r}")
    return float(value)


def _integer(value, path: str) -> int:
    """A TOML integer (``1.5`` or ``1.0`` is an error, never truncated)."""
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(path, f"expected an integer, got {type(value).__name__} {value!r}")
    if value < 0:
        _fail(path, f"must be >= 0, got {value}")
    return value


def _table(value, path: str) -> dict:
    if not isinstance(value, dict):
        _fail(path, f"expected a table, got {type(value).__name__}")
    return value


def _unknown(table: dict, allowed: set[str], path: str):
    extra = sorted(set(table) - allowed)
    if extra:
        where = f"{path}." if path else ""
        _fail(f"{where}{extra[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _terms(value, path: str) -> list[tuple[float, float]]:
    if not isinstance(value, list) or not value:
        _fail(path, "expected a non-empty list of [coefficient, order] pairs")
    out = []
    for i, t in enumerate(value):
        if not isinstance(t, list) or len(t) != 2:
            _fail(f"{path}[{i}]", f"expected [coefficient, order], got {t!r}")
        c = _number(t[0], f"{path}[{i}][0]")
        a = _number(t[1], f"{path}[{i}][1]")
        if a < 0:
            _fail(f"{path}[{i}][1]", f"order must be >= 0, got {a:g}")
        out.append((c, a))
    return out


def parse_plant(table: dict, path: str = "plant") -> tuple[FractionalTF, str]:
    """The plant from ``num``/``den``, ``expr`` or ``[plant.dc_motor]`` (exactly one), plus ``delay_s``."""
    table = _table(table, path)
    _unknown(table, {"num", "den", "delay_s", "expr", "dc_motor", "description"}, path)
    delay = _number(table.get("delay_s", 0.0), f"{path}.delay_s")
    if delay < 0:
        _fail(f"{path}.delay_s", f"dead time must be >= 0, got {delay:g}")
    forms = [k for k in ("num", "expr", "dc_motor") if k in table]
    if "den" in table and "num" not in table:
        _fail(f"{path}.num", "missing (den is given)")
    if len(forms) != 1:
        _fail(path, "give exactly one of num/den, expr or [plant.dc_motor]" + (f" (found {', '.join(forms)})" if forms else ""))
    form = forms[0]
    try:
        if form == "num":
            if "den" not in table:
                _fail(f"{path}.den", "missing (num is given)")
            g = FractionalTF.from_terms(_terms(table["num"], f"{path}.num"), _terms(table["den"], f"{path}.den"), delay)
            src = f"num/den terms{', delay ' + format(delay, 'g') + ' s' if delay else ''}"
        elif form == "expr":
            expr = table["expr"]
            if not isinstance(expr, str):
                _fail(f"{path}.expr", f"expected a string, got {type(expr).__name__}")
            g = FractionalTF.parse(expr)
            if delay:
                g = g.series(FractionalTF.from_terms([(1.0, 0)], [(1.0, 0)], delay))
            src = f"expr {expr!r}"
        else:
            dm = _table(table["dc_motor"], f"{path}.dc_motor")
            _unknown(dm, set(_DC_MOTOR_KEYS), f"{path}.dc_motor")
            missing = [k for k in _DC_MOTOR_KEYS if k not in dm]
            if missing:
                _fail(f"{path}.dc_motor.{missing[0]}", "missing (J, b, K, R, L are all required)")
            kwargs = {_DC_MOTOR_KEYS[k]: _number(dm[k], f"{path}.dc_motor.{k}") for k in _DC_MOTOR_KEYS}
            g = DCMotor(**kwargs).tf()
            if delay:
                g = g.series(FractionalTF.from_terms([(1.0, 0)], [(1.0, 0)], delay))
            src = "DC motor from J, b, K, R, L"
        g.require_proper("plant")
        if g.num.is_zero:
            raise ModelError("the plant is zero (every numerator coefficient is 0): there is no loop to analyse")
    except ProblemFileError:
        raise
    except ModelError as exc:
        msg = str(exc)
        key = "den" if form == "num" and msg.startswith("den") else form
        _fail(f"{path}.{key}", msg)
    return g, src


def parse_design(table: dict, path: str = "controller") -> DesignSpace:
    table = _table(table, path)
    family = table.get("family", "fopi")
    if family not in FAMILIES:
        _fail(f"{path}.family", f"must be one of {', '.join(FAMILIES)}, got {family!r}")
    params = PARAMETERS[family]
    derivative = family in DERIVATIVE_FAMILIES
    extra = {"filter_n", "tf_s"} if derivative else set()
    for key in sorted(set(table) & {"kd", "mu", "filter_n", "tf_s"}) if not derivative else ():
        _fail(f"{path}.{key}", f"family {family!r} has no derivative action; use family "
                               f"{'pid' if family == 'pi' else 'fopid'} for Kd s^mu")
    _unknown(table, {"family", "lam", "mu", *params, *extra}, path)
    for name in ("lam", "mu"):
        if name not in params and name in table and table[name] != 1 and table[name] != [1, 1]:
            _fail(f"{path}.{name}", f"family {family!r} fixes {name} = 1; remove {name} or use family "
                                    f"{'fopid' if derivative else 'fopi'}")
    bounds = []
    for name in params:
        raw = table.get(name, list(DEFAULT_BOUNDS[name]))
        if not isinstance(raw, list) or len(raw) != 2:
            _fail(f"{path}.{name}", f"expected [low, high], got {raw!r}")
        lo, hi = _number(raw[0], f"{path}.{name}[0]"), _number(raw[1], f"{path}.{name}[1]")
        if lo > hi:
            _fail(f"{path}.{name}", f"low {lo:g} exceeds high {hi:g}")
        if name in ("kp", "ki", "kd") and max(abs(lo), abs(hi)) > MAX_GAIN:
            _fail(f"{path}.{name}", f"gains must lie in [-{MAX_GAIN:g}, {MAX_GAIN:g}], got [{lo:g}, {hi:g}]")
        if name in ("kp", "ki", "kd") and any(0 < abs(v) < MIN_GAIN for v in (lo, hi)):
            _fail(f"{path}.{name}", f"a nonzero gain bound must have magnitude >= {MIN_GAIN:g} (use 0), got [{lo:g}, {hi:g}]")
        if name in ("lam", "mu") and not (0.0 < lo and hi < 2.0):
            _fail(f"{path}.{name}", f"orders must lie in (0, 2), got [{lo:g}, {hi:g}]")
        bounds.append((name, lo, hi))
    fixed = tuple((n, 1.0) for n in ("lam", "mu") if n not in params and (n == "lam" or derivative))
    filt = ("n", DEFAULT_FILTER_N)
    if derivative:
        if "filter_n" in table and "tf_s" in table:
            _fail(f"{path}.tf_s", "give filter_n (tf = (Kd/Kp)^(1/mu) / N) or tf_s (a fixed time constant), not both")
        if "filter_n" in table:
            n = _number(table["filter_n"], f"{path}.filter_n")
            if not 0 < n <= 1e6:
                _fail(f"{path}.filter_n", f"must be in (0, 1e6], got {n:g}")
            filt = ("n", n)
        elif "tf_s" in table:
            tf = _number(table["tf_s"], f"{path}.tf_s")
            if tf < 0 or 0 < tf < MIN_GAIN or tf > MAX_GAIN:
                _fail(f"{path}.tf_s", f"must be 0 (the ideal derivative) or in [{MIN_GAIN:g}, {MAX_GAIN:g}] s, "
                                      f"got {tf:g}")
            filt = ("tf_s", tf)
    return DesignSpace(family, tuple(bounds), fixed, filt)


def parse_constraints(value, path: str = "constraints") -> tuple[Constraint, ...]:
    if not isinstance(value, list):
        _fail(path, "expected an array of tables [[constraints]]")
    out = []
    for i, c in enumerate(value):
        p = f"{path}[{i}]"
        c = _table(c, p)
        _unknown(c, {"metric", "op", "bound"}, p)
        for k in ("metric", "op", "bound"):
            if k not in c:
                _fail(f"{p}.{k}", "missing")
        try:
            out.append(Constraint(str(c["metric"]), str(c["op"]), _number(c["bound"], f"{p}.bound")))
        except ModelError as exc:
            key = "metric" if "metric" in str(exc) else "op"
            _fail(f"{p}.{key}", str(exc))
    return tuple(out)


def load_problem_dict(data: dict, source: str = "<dict>") -> Problem:
    """Validate a parsed TOML document and build the Problem."""
    _unknown(data, _TOP_KEYS, "")
    if data.get("schema") != SCHEMA:
        _fail("schema", f"expected {SCHEMA!r}, got {data.get('schema')!r}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        _fail("name", "expected a non-empty string")
    for key, table in (("description", data), ("plant.description", data.get("plant"))):
        if isinstance(table, dict) and not isinstance(table.get("description", ""), str):
            _fail(key, f"expected a string, got {type(table['description']).__name__}")
    if "plant" not in data:
        _fail("plant", "missing")
    plant, src = parse_plant(data["plant"])
    design = parse_design(data.get("controller", {}))
    objective, terms = None, ()
    if "objective" in data:
        from autotune.problem import METRICS

        obj = _table(data["objective"], "objective")
        _unknown(obj, {"metric", "terms", "aggregate"}, "objective")
        if ("metric" in obj) == ("terms" in obj):
            _fail("objective", "give either metric = \"...\" or terms = [[metric, weight], ...]")
        if "metric" in obj:
            objective = obj["metric"]
            if objective not in METRICS:
                _fail("objective.metric", f"unknown metric {objective!r}; known: {', '.join(METRICS)}")
        else:
            raw = obj["terms"]
            if not isinstance(raw, list) or not raw:
                _fail("objective.terms", "expected a non-empty list of [metric, weight] pairs")
            out = []
            for i, t in enumerate(raw):
                if not isinstance(t, list) or len(t) != 2 or not isinstance(t[0], str):
                    _fail(f"objective.terms[{i}]", f"expected [metric, weight], got {t!r}")
                if t[0] not in METRICS:
                    _fail(f"objective.terms[{i}][0]", f"unknown metric {t[0]!r}; known: {', '.join(METRICS)}")
                out.append((t[0], _number(t[1], f"objective.terms[{i}][1]")))
                why = objective_term_error(*out[-1])
                if why:
                    _fail(f"objective.terms[{i}][1]", why)
            terms = tuple(out)
            objective = " + ".join(f"{w:g}*{m}" for m, w in terms)
    constraints = parse_constraints(data.get("constraints", []))
    aggregate = data["objective"].get("aggregate") if isinstance(data.get("objective"), dict) else None
    if aggregate is not None and "plant_set" not in data:
        _fail("objective.aggregate", "only with a [plant_set] (it aggregates the objective over the set's members)")
    plant_set = None
    if "plant_set" in data:
        from autotune.io.plant_set_file import parse_plant_set

        plant_set = parse_plant_set(data["plant_set"], data["plant"], plant, aggregate)
    relay = ()
    if "relay" in data:
        r = _table(data["relay"], "relay")
        _unknown(r, {"high", "low", "switch_on", "switch_off", "noise_std", "bias", "t_final_s", "sample_time_s",
                     "seed"}, "relay")
        relay = tuple((k, _integer(v, f"relay.{k}") if k == "seed" else _number(v, f"relay.{k}")) for k, v in r.items())
    horizon = 20.0
    if "evaluation" in data:
        ev = _table(data["evaluation"], "evaluation")
        _unknown(ev, {"horizon_s"}, "evaluation")
        horizon = _number(ev.get("horizon_s", 20.0), "evaluation.horizon_s")
        if horizon <= 0:
            _fail("evaluation.horizon_s", f"must be > 0, got {horizon:g}")
    return Problem(name, plant, src, design, objective, constraints, relay, objective_terms=terms, horizon_s=horizon,
                   plant_set=plant_set)


def read_toml(path, what: str, error=ProblemFileError) -> dict:
    """The TOML document in ``path`` (UTF-8, a leading byte-order mark dropped); every failure to read or parse it
    is an ``error`` naming the file and ``what`` it should be (e.g. "problem file")."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise error(f"{p}: no such {what}") from None
    except IsADirectoryError:
        raise error(f"{p}: is a directory, not a {what}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{p}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
                    f"{what}s are UTF-8 TOML") from None
    except OSError as exc:
        raise error(f"{p}: cannot read ({exc.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{p}: not valid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses once per nesting level: bounded by the stack, then refused
        raise error(f"{p}: arrays or inline tables nested too deeply to be a {what}") from None


def load_problem(path) -> Problem:
    """Read a problem file; errors name the file and the key path."""
    p = Path(path)
    data = read_toml(p, "problem file")
    try:
        return load_problem_dict(data, str(p))
    except ProblemFileError as exc:
        raise ProblemFileError(f"{p}: {exc}") from None
