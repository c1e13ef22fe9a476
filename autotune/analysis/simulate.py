"""One entry point for closed-loop step responses, by method name."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from autotune.analysis.derivative_action import KICK_NOTE
from autotune.analysis.saturation import stepping_saturated
from autotune.analysis.stepping import stated_order, stepping_linear
from autotune.analysis.timeresp import (GROWTH_NOTE, INPUTS, STEP_LIMIT, UNSTABLE_NOTE, TimeResponse, _check_grid,
                                        check_reference, fastest_mode_rad_s, grid_note, reference_response,
                                        step_resolves)
from autotune.errors import AnalysisError, ModelError
from autotune.models.controllers import FOPID, loop
from autotune.models.fractional_tf import FractionalTF

METHODS = ("auto", "reference", "stepping", "oustaloup")


def simulate(plant: FractionalTF, controller: FOPID, which: str = "setpoint", t_final_s: float = 20.0,
             dt_s: float = 1e-3, method: str = "auto", saturation: tuple[float, float] | None = None,
             anti_windup: str = "back-calculation", tracking_time_s: float | None = None,
             signals: dict | None = None, stable: bool | None = None) -> TimeResponse:
    """Unit step response of the loop. ``auto``: the stepping for integer-order plants; for fractional-order
    plants the reference inversion, unless it cannot take the loop (incommensurate orders beyond its degree limit,
    a root cluster, ...) or its self-check fails (:func:`check_reference`): then the stepping, with a note why.

    ``saturation = (u_min, u_max)`` limits the controller output (stepping mode only).
    ``signals``: arbitrary inputs as samples on the grid, ``{"r": ..., "d": ..., "dout": ...}``
    (stepping mode; ``which`` is then only a label).
    ``stable``: the caller's verdict on the closed loop when it has one (the tuner's evaluations: only stable
    designs get here). None: the exact test runs, and a linear loop that is not stable says so (UNSTABLE_NOTE,
    metrics then refuse the response) also where its growth is not visible within the horizon (slowly growing
    modes, an oscillation on the axis).
    """
    verdict = _Verdict(plant, controller, stable)
    resp = _simulate(plant, controller, which, t_final_s, dt_s, method, saturation, anti_windup, tracking_time_s,
                     signals, verdict)
    if stable is None and saturation is None and not any(n.startswith(GROWTH_NOTE) for n in resp.notes):
        summary = verdict.unstable_summary()
        if summary is not None:
            note = f"{UNSTABLE_NOTE} ({summary}): the samples are its response over the horizon only; it does not settle"
            resp = dataclasses.replace(resp, notes=(note,) + tuple(resp.notes))
        elif verdict.undecided is not None:
            resp = dataclasses.replace(resp, notes=tuple(resp.notes) + (
                f"closed-loop stability not decided ({verdict.undecided}): the samples alone say how it behaves",))
    return resp


class _Verdict:
    """The closed loop's stability, tested once when first asked (None when the caller gave it)."""

    def __init__(self, plant: FractionalTF, controller: FOPID, known: bool | None):
        self.plant, self.controller, self.known, self._summary = plant, controller, known, None
        self.undecided: str | None = None   # why the exact test could not decide, when it could not

    def unstable(self) -> bool:
        return self.unstable_summary() is not None

    def unstable_summary(self) -> str | None:
        """The exact test's summary when the loop is not stable; None when it is (or the test cannot decide)."""
        if self.known is None:
            from autotune.analysis.stability import closed_loop_stability

            try:
                v = closed_loop_stability(loop(self.controller, self.plant))
            except AnalysisError as exc:   # undecided: the samples stand on their own (with a note)
                self.known, self.undecided = True, str(exc)
            else:
                self.known, self._summary = v.stable, v.summary
        return None if self.known else (self._summary or "not stable")


def _simulate(plant, controller, which, t_final_s, dt_s, method, saturation, anti_windup, tracking_time_s, signals,
              verdict) -> TimeResponse:
    if signals is not None:
        if method not in ("auto", "stepping"):
            raise ModelError("arbitrary input signals are simulated by method='stepping'")
        method, which = "stepping", "custom"
    elif which not in INPUTS:
        raise ModelError(f"input must be one of {INPUTS}, got {which!r}")
    if method not in METHODS:
        raise ModelError(f"method must be one of {METHODS}, got {method!r}")
    why_not_reference = None
    if method == "auto":
        n0, d0, _ = plant.split_delay()
        if not (n0.is_integer_order and d0.is_integer_order) and saturation is None:
            try:   # the reference when it can take the loop and its own self-check holds, else the stepping
                resp = reference_response(plant, controller, which, t_final_s, dt_s)
                check_reference(resp)
                return resp
            except AnalysisError as exc:
                why_not_reference = str(exc)
        method = "stepping"
    if method == "oustaloup":
        if saturation is not None:
            raise ModelError("the Oustaloup approximation is simulated linear; use method='stepping' for saturation")
        return oustaloup_response(plant, controller, which, t_final_s, dt_s)
    if method == "reference":
        if saturation is not None:
            raise ModelError("a saturated actuator is nonlinear: use method='stepping'")
        return reference_response(plant, controller, which, t_final_s, dt_s)
    why = () if why_not_reference is None else (
        f"auto: the stepping, not the reference inversion ({why_not_reference})",)
    try:
        return _stepping(plant, controller, which, t_final_s, dt_s, saturation, anti_windup, tracking_time_s, signals,
                         verdict, why)
    except (AnalysisError, ModelError) as exc:
        if why_not_reference is None:
            raise
        raise type(exc)(f"method 'auto': the reference inversion cannot take this loop ({why_not_reference}), "
                        f"and the stepping cannot either: {exc}") from None


def _stepping(plant, controller, which, t_final_s, dt_s, saturation, anti_windup, tracking_time_s, signals, verdict,
              notes=()) -> TimeResponse:
    t = _check_grid(t_final_s, dt_s)
    w_fast = check_step(plant, controller, float(t[1] - t[0]))
    label = f"stepping (FOH-exact blocks, h = {t[1] - t[0]:g} s, order {stated_order(plant, controller):.3g} in h)"
    notes = grid_note(t_final_s, dt_s) + tuple(notes)
    with np.errstate(over="ignore", invalid="ignore"):   # an unstable loop overflows: cut below, with a note
        if saturation is None:
            y, u, e, r = stepping_linear(plant, controller, which, t, signals)
        else:
            lo, hi = (float(v) for v in saturation)
            y, u, e, r = stepping_saturated(plant, controller, which, t, lo, hi, anti_windup, tracking_time_s,
                                            signals)
            label += f"; u in [{lo:g}, {hi:g}], anti-windup {anti_windup}"
    t, r, y, u, e, more = finite_prefix(t, r, y, u, e, verdict.unstable)
    delay = plant.split_delay()[2]
    return TimeResponse(t, r, y, u, e, which, label, None, None, notes + more, w_fast, delay if delay > 0 else None)


def check_step(plant: FractionalTF, controller: FOPID, dt_s: float) -> float:
    """``fastest_mode_rad_s`` of the loop, after checking that the step ``dt_s`` resolves it (else a
    typed error that names dt_s and the step that would do)."""
    w_fast = fastest_mode_rad_s(plant, controller)
    if not math.isfinite(w_fast):
        raise ModelError(
            "no dt_s (--dt) resolves this loop: |L(jw) - L(inf)| does not fall below 1/2 within the analysis "
            "band, so its fastest closed-loop mode has no finite bound")
    if not step_resolves(dt_s, w_fast):
        need = STEP_LIMIT / w_fast if w_fast > 0 else 0.0
        raise ModelError(
            f"dt_s = {dt_s:g} s (--dt) is too coarse for this loop: its fastest closed-loop mode is ~{w_fast:.3g} "
            f"rad/s (|L(jw)| >= 1/2 up to there) and dt_s * w must be <= {STEP_LIMIT:g}; use dt_s <= {need:.3g} s")
    return w_fast


#: a sample above this is treated as an overflow (the next products would leave the float range)
_OVERFLOW = 1e300


def finite_prefix(t, r, y, u, e, unstable=None):
    """Cut the signals before the first sample that is not finite (or beyond ``_OVERFLOW``), with a note;
    a response whose last quarter exceeds 10 times its first (and the inputs) says that it grows when
    ``unstable()`` (the exact stability test, run only then) confirms it."""
    bad = ~(np.isfinite(y) & np.isfinite(u) & np.isfinite(e))
    bad |= (np.abs(y) > _OVERFLOW) | (np.abs(u) > _OVERFLOW) | (np.abs(e) > _OVERFLOW)
    notes = ()
    if len(u) and np.isinf(u[0]) and np.isfinite(y[0]) and np.isfinite(e[0]):   # a derivative kick, not growth
        bad[0] = False
        notes = (KICK_NOTE,)
    if bad.any():
        k = int(np.argmax(bad))
        if k < 2:
            raise ModelError("the response is not finite from its first samples on; nothing to report")
        notes = (f"{GROWTH_NOTE} (an unstable loop) and overflows the float range after "
                 f"t = {t[k - 1]:.6g} s: truncated there",) + notes
        t, r, y, u, e = t[:k], r[:k], y[:k], u[:k], e[:k]
    elif unstable is not None:
        q = max(len(t) // 4, 1)
        early = max(float(np.max(np.abs(y[:q]))), float(np.max(np.abs(u[1:q + 1]))), 1.0)   # u[0]: a kick's inf
        late = max(float(np.max(np.abs(y[-q:]))), float(np.max(np.abs(u[-q:]))))
        if late > 10 * early and unstable():   # the stability test only when the samples look like growth
            notes = (f"{GROWTH_NOTE} (an unstable loop): |y|, |u| reach {late:.3g} at "
                     f"t = {t[-1]:.6g} s",) + notes
    return t, r, y, u, e, notes


def oustaloup_response(plant: FractionalTF, controller: FOPID, which: str, t_final_s: float, dt_s: float,
                       w_lo_rad_s: float = 1e-3, w_hi_rad_s: float = 1e3, n: int = 5,
                       pade_order: int = 10) -> TimeResponse:
    """An explicitly approximate response: every s^a replaced by Oustaloup sections, simulated
    with python-control. For comparison and export checks only; never the default."""
    import control
    import numpy as np

    from autotune.models.oustaloup import approximate_controller, approximate_tf

    t = _check_grid(t_final_s, dt_s)
    check_step(plant, controller, float(t[1] - t[0]))
    c = approximate_controller(controller, w_lo_rad_s, w_hi_rad_s, n)
    _, _, delay = plant.split_delay()
    g = approximate_tf(plant, w_lo_rad_s, w_hi_rad_s, n, pade_order=pade_order if delay else None)
    C, G = c.system, g.system
    if which == "setpoint":
        sys_y, sys_u = control.feedback(C * G), control.feedback(C, G)
        r, inp = np.ones_like(t), np.ones_like(t)
    elif which == "load":
        sys_y, sys_u = control.feedback(G, C), -control.feedback(C * G)
        r, inp = np.zeros_like(t), np.ones_like(t)
    else:
        sys_y, sys_u = control.feedback(control.ss([], [], [], 1.0), C * G), -control.feedback(C, G)
        r, inp = np.zeros_like(t), np.ones_like(t)
    y = control.forced_response(sys_y, t, inp).outputs
    u = control.forced_response(sys_u, t, inp).outputs
    note = f"APPROXIMATE: controller {c.note}; plant {g.note}"
    return TimeResponse(t, r, y, u, r - y, which, "python-control on an Oustaloup realisation", note,
                        notes=grid_note(t_final_s, dt_s))
