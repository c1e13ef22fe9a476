"""A box of relative parameter perturbations and its samples: multipliers ``1 + h (2u - 1)``.

The parameters of a plant table are ``[plant.dc_motor]``'s J, b, K, R, L, ``delay_s``, or the terms of a
``num``/``den`` plant as ``"num[i].coef"``, ``"den[i].order"``; :func:`param_path` says where one sits in the
table. Half-widths are relative: ``J = 0.2`` samples J in [0.8 J0, 1.2 J0]. Study files
(:mod:`autotune.batch.study`) and plant sets (:mod:`autotune.io.plant_set_file`) both sample with :func:`sample`.
"""

from __future__ import annotations

import itertools
import re

import numpy as np

DC_PARAMS = ("J", "b", "K", "R", "L")
TERM_PARAM = re.compile(r"^(num|den)\[(\d+)\]\.(coef|order)$")
#: the 2^k corners of a box are taken only up to this many parameters (64 corners)
MAX_CORNER_PARAMS = 6


def param_path(name: str) -> tuple | None:
    """Where a parameter sits in a plant table, or None for a name that is no parameter."""
    if name in DC_PARAMS:
        return ("dc_motor", name)
    if name == "delay_s":
        return ("delay_s",)
    m = TERM_PARAM.match(name)
    if not m:
        return None
    return (m.group(1), int(m.group(2)), 0 if m.group(3) == "coef" else 1)


def set_param(plant: dict, name: str, value: float) -> None:
    """Set a parameter of a plant table in place (the table is a deep copy the caller owns)."""
    path = param_path(name)
    node = plant
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


def latin_hypercube(half_widths, n: int, seed: int) -> np.ndarray:
    """``n`` Latin-hypercube multipliers (one row each, parameters in the order of ``half_widths``)."""
    from scipy.stats import qmc

    h = np.asarray(half_widths, dtype=float)
    u = qmc.LatinHypercube(len(h), rng=np.random.default_rng(seed)).random(n)
    return 1.0 + h * (2.0 * u - 1.0)


def monte_carlo(half_widths, n: int, seed: int) -> np.ndarray:
    h = np.asarray(half_widths, dtype=float)
    return 1.0 + h * (2.0 * np.random.default_rng(seed).random((n, len(h))) - 1.0)


def grid(half_widths, levels: int) -> np.ndarray:
    """The full grid of ``levels`` values per parameter (``levels ** k`` rows); levels = 2: the corners."""
    h = np.asarray(half_widths, dtype=float)
    axis = np.linspace(-1.0, 1.0, levels)
    return 1.0 + h * np.array(list(itertools.product(axis, repeat=len(h))), dtype=float).reshape(-1, len(h))


def corners(half_widths) -> np.ndarray:
    """The 2^k corners of the box (none beyond MAX_CORNER_PARAMS parameters: an empty array)."""
    k = len(half_widths)
    if k > MAX_CORNER_PARAMS:
        return np.zeros((0, k))
    return grid(half_widths, 2)


def sample(kind: str, half_widths, n: int = 0, seed: int = 0, levels: int = 2) -> np.ndarray:
    """Multipliers by sampling ``kind``: latin_hypercube, monte_carlo (n rows), grid (levels^k), corners."""
    if kind == "latin_hypercube":
        return latin_hypercube(half_widths, n, seed)
    if kind == "monte_carlo":
        return monte_carlo(half_widths, n, seed)
    if kind == "grid":
        return grid(half_widths, levels)
    if kind == "corners":
        return grid(half_widths, 2)
    raise ValueError(f"unknown sampling {kind!r}")


def independent_seed(seed: int) -> int:
    """A seed for a verification sample that shares no stream with the sample of ``seed``."""
    return int(np.random.SeedSequence([seed, 0x5EED]).generate_state(1)[0])
