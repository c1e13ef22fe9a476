"""A problem file's ``[plant_set]``: the plants one controller must serve, around the base ``[plant]``.

Either a perturbation of the base plant, with the keys of a study file's ``[perturbation]``
(:mod:`autotune.batch.study`; sampled by :mod:`autotune.models.perturbation`)::

    [plant_set]
    include_nominal = true          # member 0 is [plant] itself (the default)
    [plant_set.perturbation]
    sampling = "latin_hypercube"    # or monte_carlo, grid, corners
    cases = 16
    seed = 0
    corners = true                  # add the 2^k corners of the box (k <= 6)
    relative = { J = 0.2, b = 0.2, K = 0.2, R = 0.2, L = 0.2 }

or an explicit list of plant tables (``plants = [{ dc_motor = {...} }, { num = [...], den = [...] }]``).
``[objective] aggregate = "worst" | "mean" | "nominal"`` says how the members' objectives make one
(default worst). Every error names its key path. :func:`verification_plants` draws a further, independent
sample of the same box (the verification pass after tuning).
"""

from __future__ import annotations

import copy
import json

from autotune.errors import ModelError, ProblemFileError
from autotune.io.problem_file import _fail, _integer, _number, _table, _unknown, parse_plant
from autotune.models import perturbation as pert
from autotune.models.fractional_tf import FractionalTF
from autotune.problem import AGGREGATES, MAX_MEMBERS, PlantSet, UncertaintyBox

SAMPLINGS = ("latin_hypercube", "monte_carlo", "grid", "corners")
#: a verification pass draws at most this many further plants
MAX_VERIFY = 100_000


def nominal_value(plant: dict, name: str, key: str) -> float:
    """The base value of a perturbed parameter of the ``[plant]`` table ``plant``; errors (at ``key``) say why
    it cannot be perturbed. Study files (:mod:`autotune.batch.study`) check their parameters with it too."""
    path = pert.param_path(name)
    if path is None:
        _fail(key, f"unknown parameter {name!r}: perturb J, b, K, R, L of [plant.dc_motor], delay_s, or terms of "
                   "a num/den plant as \"num[i].coef\", \"den[i].order\"")
    if path[0] == "dc_motor" and "dc_motor" not in plant:
        _fail(key, f"{name} is a [plant.dc_motor] parameter; this problem's plant has no [plant.dc_motor] "
                   "(perturb num/den terms as \"den[1].coef\", \"den[0].order\" or delay_s)")
    if path[0] in ("num", "den"):
        terms = plant.get(path[0])
        if not isinstance(terms, list):
            _fail(key, f"{name} needs a plant given by num/den terms; this problem's plant has no {path[0]}")
        if path[1] >= len(terms):
            _fail(key, f"{name}: plant.{path[0]} has {len(terms)} terms (indices 0..{len(terms) - 1})")
    node = plant.get("delay_s", 0.0) if path == ("delay_s",) else plant
    try:
        for k in path if path != ("delay_s",) else ():
            node = node[k]
    except (KeyError, IndexError, TypeError):
        _fail(key, f"{name} is not in the problem's [plant]")
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        _fail(key, f"{name} is not a number in the problem file")
    if node == 0:
        _fail(key, f"{name} is 0 in the problem file: a relative perturbation of 0 is always 0")
    return float(node)


def half_widths(table, key: str) -> dict[str, float]:
    """The table of relative half-widths (parameter -> h in [0, 1)), in file order."""
    table = _table(table, key)
    if not table:
        _fail(key, "empty: name at least one parameter with its relative half-width")
    out = {}
    for name, h in table.items():
        v = _number(h, f"{key}.{name}")
        if not 0.0 <= v < 1.0:
            _fail(f"{key}.{name}", f"a relative half-width must lie in [0, 1) (1 or more reaches 0 or flips the "
                                   f"sign), got {v:g}")
        out[name] = v
    return out


def _label(params, row) -> str:
    return ", ".join(f"{n} x{m:.4g}" for n, m in zip(params, row))


def perturbed_plant(plant_table: dict, params, nominal, row, key: str) -> FractionalTF:
    """The plant of the base table with each parameter scaled by its multiplier in ``row``."""
    data = copy.deepcopy(plant_table)
    if "delay_s" in params and "delay_s" not in data:
        data["delay_s"] = 0.0
    for name, v0, m in zip(params, nominal, row):
        pert.set_param(data, name, float(m) * v0)
    try:
        return parse_plant(data)[0]
    except ProblemFileError as exc:
        _fail(key, f"the perturbed plant ({_label(params, row)}) is invalid: {exc}")


def _sampled(table: dict, plant_table: dict, key: str):
    _unknown(table, {"sampling", "cases", "seed", "include_nominal", "relative", "levels", "corners"}, key)
    kind = table.get("sampling", "latin_hypercube")
    if kind not in SAMPLINGS:
        extra = " (an explicit list of plants is plant_set.plants)" if kind == "list" else ""
        _fail(f"{key}.sampling", f"must be one of {', '.join(SAMPLINGS)}, got {kind!r}{extra}")
    if "relative" not in table:
        _fail(f"{key}.relative", "missing (the relative half-widths, e.g. { J = 0.2, R = 0.2 })")
    half = half_widths(table["relative"], f"{key}.relative")
    params = tuple(half)
    nominal = tuple(nominal_value(plant_table, n, f"{key}.relative.{n}") for n in params)
    if "expr" in plant_table and any(n != "delay_s" for n in params):
        _fail(f"{key}.relative", "an expr plant cannot be perturbed term by term; give it as num/den terms")
    seed = _integer(table.get("seed", 0), f"{key}.seed")
    with_corners = table.get("corners", False)
    if not isinstance(with_corners, bool):
        _fail(f"{key}.corners", f"expected true or false, got {with_corners!r}")
    if with_corners and len(params) > pert.MAX_CORNER_PARAMS:
        _fail(f"{key}.corners", f"{len(params)} parameters have {2 ** len(params)} corners; corners are taken up to "
                                f"{pert.MAX_CORNER_PARAMS} parameters")
    n, levels = 0, 2
    if kind in ("latin_hypercube", "monte_carlo"):
        if "cases" not in table:
            _fail(f"{key}.cases", f"missing (sampling {kind!r} needs the number of members)")
        n = _integer(table["cases"], f"{key}.cases")
        if not 1 <= n <= MAX_MEMBERS:
            _fail(f"{key}.cases", f"must lie in [1, {MAX_MEMBERS}], got {n}")
    elif "cases" in table:
        _fail(f"{key}.cases", f"not used with sampling {kind!r} (its members follow from the parameters)")
    if "levels" in table and kind != "grid":
        _fail(f"{key}.levels", "only for sampling 'grid'")
    if kind == "grid":
        if "levels" not in table:
            _fail(f"{key}.levels", "missing (sampling 'grid' needs levels per parameter, >= 2)")
        levels = _integer(table["levels"], f"{key}.levels")
        if levels < 2:
            _fail(f"{key}.levels", f"must be >= 2, got {levels}")
    count = {"grid": levels ** len(params), "corners": 2 ** len(params)}.get(kind, n)
    count += 2 ** len(params) if with_corners else 0
    if count > MAX_MEMBERS:
        _fail(key, f"{count} members; a plant set has at most {MAX_MEMBERS}")
    import numpy as np

    rows = pert.sample(kind, list(half.values()), n, seed, levels)
    if with_corners:
        rows = np.vstack([rows, pert.corners(list(half.values()))])
    plants = tuple(perturbed_plant(plant_table, params, nominal, r, f"{key} member {j + 1}")
                   for j, r in enumerate(rows))
    labels = tuple(f"{j + 1} ({_label(params, r)})" for j, r in enumerate(rows))
    box = UncertaintyBox(params, tuple(half.values()),
                         json.dumps(plant_table, sort_keys=True, separators=(",", ":")), seed)
    return plants, labels, box


def parse_plant_set(table, plant_table: dict, base: FractionalTF, aggregate) -> PlantSet:
    """The ``[plant_set]`` table (``plant_table``: the base ``[plant]`` table, ``base``: its plant)."""
    table = _table(table, "plant_set")
    _unknown(table, {"perturbation", "plants", "include_nominal", "description"}, "plant_set")
    if aggregate is None:
        aggregate = "worst"
    if aggregate not in AGGREGATES:
        _fail("objective.aggregate", f"must be one of {', '.join(AGGREGATES)}, got {aggregate!r}")
    forms = [k for k in ("perturbation", "plants") if k in table]
    if len(forms) != 1:
        _fail("plant_set", "give exactly one of [plant_set.perturbation] or plants = [...]"
                           + (f" (found {', '.join(forms)})" if forms else ""))
    nominal = table.get("include_nominal")
    if "perturbation" in table:
        p = _table(table["perturbation"], "plant_set.perturbation")
        inner = p.get("include_nominal")
        if nominal is not None and inner is not None and nominal != inner:
            _fail("plant_set.perturbation.include_nominal", "contradicts plant_set.include_nominal")
        nominal = inner if nominal is None else nominal
        plants, labels, box = _sampled(p, plant_table, "plant_set.perturbation")
    else:
        raw = table["plants"]
        if not isinstance(raw, list) or not raw:
            _fail("plant_set.plants", "expected a non-empty array of plant tables (as [plant]: num/den, expr or "
                                      "dc_motor)")
        if len(raw) > MAX_MEMBERS:
            _fail("plant_set.plants", f"{len(raw)} plants; a plant set has at most {MAX_MEMBERS}")
        plants = tuple(parse_plant(t, f"plant_set.plants[{i}]")[0] for i, t in enumerate(raw))
        labels = tuple(f"{i + 1} (plants[{i}])" for i in range(len(raw)))
        box = None
    nominal = True if nominal is None else nominal
    if not isinstance(nominal, bool):
        _fail("plant_set.include_nominal", f"expected true or false, got {nominal!r}")
    if nominal:
        plants, labels = (base,) + plants, ("0 (nominal)",) + labels
    if len(plants) > MAX_MEMBERS:
        _fail("plant_set", f"{len(plants)} members; a plant set has at most {MAX_MEMBERS}")
    if aggregate == "nominal" and not nominal:
        _fail("objective.aggregate", "'nominal' needs the nominal plant in the set (plant_set.include_nominal = "
                                     "true)")
    try:
        return PlantSet(plants, labels, aggregate, 0 if nominal else None, box)
    except ModelError as exc:
        _fail("plant_set", str(exc))


def verification_plants(plant_set: PlantSet, n: int = 256, with_corners: bool = True):
    """A further sample of the set's uncertainty box, independent of the set's own: ``n`` Latin-hypercube
    plants (another seed) plus, when asked and k <= 6 parameters, the 2^k corners. Returns (plants, labels);
    empty for a set given as an explicit list (it has no box)."""
    if plant_set.box is None:
        return (), ()
    if not 0 <= n <= MAX_VERIFY:
        raise ProblemFileError(f"--verify: must lie in [0, {MAX_VERIFY}], got {n}")
    import numpy as np

    box = plant_set.box
    table = json.loads(box.plant_table)
    nominal = tuple(nominal_value(table, name, "plant_set.perturbation.relative") for name in box.params)
    rows = pert.latin_hypercube(box.half_widths, n, pert.independent_seed(box.seed)) if n else \
        np.zeros((0, len(box.params)))
    labels = [f"v{j + 1} ({_label(box.params, r)})" for j, r in enumerate(rows)]
    if with_corners:
        cs = pert.corners(box.half_widths)
        rows = np.vstack([rows, cs])
        labels += [f"corner{j + 1} ({_label(box.params, r)})" for j, r in enumerate(cs)]
    plants = tuple(perturbed_plant(table, box.params, nominal, r, f"verification plant {lab}")
                   for r, lab in zip(rows, labels))
    return plants, tuple(labels)
