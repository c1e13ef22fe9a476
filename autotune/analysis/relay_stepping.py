"""The relay experiment on any plant (fractional orders, dead time) by time stepping.

The plant's first-order-hold kernels (:func:`autotune.analysis.stepping.plant_kernels`)
and the online FFT convolution (:mod:`autotune.analysis.online`) give y at each step;
the relay decides on the sampled y. A switch found between two samples (y interpolated
linearly, crossing at ``t_(i-1) + theta h``) enters the plant's piecewise-linear input
as the sample ``(theta - 1/2) u_old + (3/2 - theta) u_new`` at t_i, which gives the
input over ``[t_(i-1), t_(i+1)]`` the area of the true switched signal; a sampled relay
switching exactly at t_i uses the mean of the two levels. The ``u`` returned is the
relay's own output.
"""

from __future__ import annotations

import math

import numpy as np

from autotune.analysis.online import run_online
from autotune.analysis.stepping import plant_kernels
from autotune.errors import AnalysisError
from autotune.models.fractional_tf import FractionalTF

#: Most time steps of one stepped relay run (measured: 3e5 steps of a fractional plant peak at ~1.2 GB).
MAX_STEPS = 300_000


def run_stepped(plant: FractionalTF, s, run_type, dt_s: float = 1e-3):
    """Relay loop ``u = relay(y)`` on a grid of step ``dt_s``; returns the relay module's run record."""
    dt = min(dt_s, s.output_step_s)
    n = int(math.floor(s.t_final_s / dt + 1e-9))
    if n > MAX_STEPS:  # checked before any allocation (~4 kB a step for a fractional plant)
        raise AnalysisError(f"relay by time stepping: t_final_s = {s.t_final_s:g} s at h = {dt:g} s is {n} steps, "
                            f"about {n * 4e3 / 2**30:.1f} GB; the limit is {MAX_STEPS} steps: shorten t_final_s (--t-final)")
    kg, kap = plant_kernels(plant, dt, n)
    out = {"high": s.high + s.bias, "low": s.low + s.bias}
    rng = np.random.default_rng(s.seed)
    every = None if s.sample_time_s is None else max(int(round(s.sample_time_s / dt)), 1)
    y = np.zeros(n + 1)
    u = np.zeros(n + 1)
    state = {"relay": s.initial_output, "switches": [], "stop": "t_final"}
    extra = np.zeros(n + 1)

    def step(i: int, hist: np.ndarray) -> np.ndarray:
        g0 = kap[0] if i == 0 else kg[0]
        u_old = out[state["relay"]]
        feed = u_old
        yi = hist[0] + extra[i] + g0 * u_old
        decide = every is None or i % every == 0
        if decide and state["stop"] == "t_final":
            y_meas = yi + (s.noise_std * rng.standard_normal() if s.noise_std else 0.0)
            r = state["relay"]
            if (r == "high" and y_meas > s.switch_off) or (r == "low" and y_meas < s.switch_on):
                level = s.switch_off if r == "high" else s.switch_on
                new = "low" if r == "high" else "high"
                u_new = out[new]
                theta, t_sw = 1.0, i * dt
                if every is None and i > 0 and y[i - 1] != yi:  # interpolate the crossing
                    theta = min(max((level - y[i - 1]) / (yi - y[i - 1]), 0.0), 1.0)
                    t_sw = (i - 1 + theta) * dt
                feed = (theta - 0.5) * u_old + (1.5 - theta) * u_new if i > 0 else u_new
                yi = hist[0] + extra[i] + g0 * feed
                state["relay"] = new
                state["switches"].append((t_sw, new))
                if len(state["switches"]) >= s.max_switches:
                    state["stop"] = "max_switches"
        y[i], u[i] = yi, out[state["relay"]]
        if i == 0:
            extra[1:] = (kap[1:] - kg[1:]) * feed
        return np.array([feed])

    run_online([kg], n + 1, step)
    # extremes of y between switches, refined by a parabola through the three samples
    extremes = []
    inner = np.nonzero(((y[1:-1] - y[:-2]) * (y[2:] - y[1:-1])) < 0)[0] + 1
    for i in inner:
        a, b, c = y[i - 1], y[i], y[i + 1]
        den = a - 2 * b + c
        x = 0.5 * (a - c) / den if den else 0.0
        extremes.append(((i + x) * dt, b - 0.25 * (a - c) * x))
    t_grid = np.arange(n + 1) * dt
    step_out = max(int(round(s.output_step_s / dt)), 1)
    arrays = [np.array(a[::step_out]) for a in (t_grid, y, u)]
    for a in arrays:
        a.setflags(write=False)
    method = (f"time stepping (FOH kernels from the exact plant response, h = {dt:g} s, online FFT "
              "convolution); relay switching resolved to the step")
    return run_type(arrays[0], arrays[1], arrays[2], state["switches"], extremes, state["stop"],
                    float(t_grid[-1]), method, False)
