"""A proof, without the grid, that a time step resolves the loop's fastest closed-loop mode.

:func:`autotune.analysis.timeresp.fastest_mode_rad_s` returns the grid point after the last one (10 per decade over
the loop's analysis band, which reaches 1e3 rad/s at least) where ``|L(jw) - L(inf)| >= 1/2``, and a step ``dt``
resolves the loop when ``dt w_fast <= STEP_LIMIT``. For a strictly proper loop ``L = C G`` with ``C = Kp + Ki s^-lam``
and every ``w >= W``: ``|L(jw)| <= (|Kp| + |Ki| W^-lam) sup_{v >= W} |G(jv)|``. When that is below 1/2, no grid point
at or above W counts, so ``w_fast`` is less than one grid ratio above W; with ``W = STEP_LIMIT / (dt GRID_RATIO)``
(and ``W <= 1e3``, inside the band) the step resolves the loop: the same answer as the grid's, where the bound holds,
for the cost of a few multiplications (the plant's supremum is found once per plant and W, exactly: the larger of
``|G(jW)|`` and ``|G|`` at the stationary points of ``|G(jw)|^2`` above W). The search asks this at every evaluation;
the grid is built only where the bound does not settle it.
"""

from __future__ import annotations

import functools

import numpy as np

from autotune.analysis.axis_zeros import axis_roots
from autotune.analysis.frequency import needs_cells, ratio_at_jw, ratio_stationary_points
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID
from autotune.models.fractional_tf import FractionalTF

#: above fastest_mode_rad_s's grid ratio: 10^(dec / int(10 dec)) <= 10^(1 / (10 - 1/6)) = 1.264 for a band of
#: dec >= 6 decades (its lower end at most 1e-3 rad/s, its upper at least 1e3)
GRID_RATIO = 1.3
#: the bound must be below 1/2 by this fraction (the grid's values carry their own rounding)
MARGIN = 1e-6


def resolves_without_grid(plant: FractionalTF, controller: FOPID, dt_s: float, step_limit: float) -> bool:
    """True when the bound above proves ``dt_s w_fast <= step_limit`` (False: not proved; ask the grid)."""
    if controller.kd != 0.0 or not (controller.kp or controller.ki):
        return False
    w = step_limit / (dt_s * GRID_RATIO)
    if not (0.0 < w <= 1e3):
        return False
    sup = _plant_sup_above(plant, w)
    if sup is None:
        return False
    c_max = abs(controller.kp) + (abs(controller.ki) * w ** (-controller.lam) if controller.ki else 0.0)
    return c_max * sup < 0.5 * (1.0 - MARGIN)


@functools.lru_cache(maxsize=64)   # by content: one plant, the one W of a search's step
def _plant_sup_above(plant: FractionalTF, w: float) -> float | None:
    """``sup_{v >= w} |G(jv)|`` of a strictly proper plant (dead time does not change |G|), or None where it is not
    found exactly (a pole on the axis, a degree that needs the cell method, a root isolation past its limits)."""
    n0, d0, _ = plant.split_delay()
    if n0.is_zero or not (d0.degree - n0.degree > 1e-12):
        return None
    try:
        if needs_cells(n0, d0, what="step bound") or np.any(axis_roots(d0) >= w * (1 - 1e-9)):
            return None
        ws = ratio_stationary_points(n0, d0)
    except (AnalysisError, ModelError):
        return None
    pts = np.concatenate([[w], ws[ws > w]])
    with np.errstate(all="ignore"):
        mag = np.abs(ratio_at_jw(n0, d0, pts))
    if not np.all(np.isfinite(mag)):
        return None
    return float(mag.max()) * (1.0 + MARGIN)


__all__ = ["resolves_without_grid", "GRID_RATIO"]
