"""The gradient of a search evaluation's metrics in the design's parameters, for gradient-based solvers.

By forward differences a gradient costs one whole search evaluation per parameter (stability, margins, ISE, peak
|u|, the distance to the stability boundary). Here each metric takes its cheapest sound route
(:mod:`autotune.analysis.design_gradient`): ISE, the margins and Ms from the loop's frequency response at the
base design, peak |u| by differences on the base design's own grid and window, no stability test (the moved
designs are the base's neighbours at 1e-5 of the box; the solver's next point is evaluated in full). Problems
and metrics outside these forms give None: the caller differences the whole evaluation, as before.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.design_gradient import PARAMS, ise_gradient, margin_gradients
from autotune.evaluation import _SEARCH_DT_S, Evaluation
from autotune.problem import Problem


def metric_gradients(problem: Problem, ev: Evaluation, params: tuple[str, ...],
                     steps: tuple[float, ...]) -> dict | None:
    """``{metric: d value / d p}`` (arrays over ``params``) for every metric of the problem's objective and
    constraints at the search evaluation ``ev`` (stable, no value NaN; an infinite one has the gradient 0), or None
    where one of them has no route here (a plant set, derivative action, a metric without a gradient form).
    ``steps``: each parameter's forward-difference step where a metric is differenced (peak |u|)."""
    c = ev.controller
    if problem.plant_set is not None or c.kd != 0.0 or not set(params) <= set(PARAMS) or not ev.stable:
        return None
    names = list(dict.fromkeys([m for m, _ in problem.objective_parts()] + [k.metric for k in problem.constraints]))
    if any(ev.values.get(n, math.nan) != ev.values.get(n, math.nan) for n in names):
        return None   # a NaN: not computable here
    g = problem.plant
    out: dict = {}
    margin = None
    for name in names:
        if math.isinf(ev.values[name]):   # an infinite margin or peak stays so nearby (its constraint value is clipped)
            grad = np.zeros(len(params))
        elif name in ("gm_db", "pm_deg", "ms"):
            if margin is None:
                margin = margin_gradients(g, c, ev.margins, params)
            grad = margin.get(name)
        elif name in ("ise_setpoint", "ise_load"):
            grad = ise_gradient(g, c, name.split("_")[1], params)
        elif name in ("u_peak_setpoint", "u_peak_load"):
            from autotune.analysis.search_peak import peak_gradient

            moved = [(problem.design.replaced(c, **{p: getattr(c, p) + h}), h) for p, h in zip(params, steps)]
            grad = peak_gradient(g, c, name.split("_")[2], problem.horizon_s, _SEARCH_DT_S, moved)
        else:
            grad = None
        if grad is None:
            return None
        out[name] = np.asarray(grad, dtype=float)
    return out


__all__ = ["metric_gradients"]
