"""The imposed fluid: profiles u_f(h) and the drag's velocity update.

MODEL.md: u_f(h) = u* f(h) with h = y - y_s the height above the bed surface,
zero for h <= 0;
  log:        f(h) = ln(h / h0) / kappa   for h > h0, else 0
  parabolic:  f(h) = h (2 - h / delta)    for 0 < h <= delta, f(delta) = delta above
The drag acts along x only:
  linear:     dv/dt = (u_f - v) / tau
  quadratic:  dv/dt = (u_f - v) |u_f - v| / tau        (velocities in sqrt(g d))
Both have exact solutions at fixed height, used as the update over an
interval dt (the event-driven engine applies the drag as such updates).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .scene import Fluid

PROFILE_NONE, PROFILE_LOG, PROFILE_PARABOLIC = 0, 1, 2
DRAG_LINEAR, DRAG_QUADRATIC = 0, 1


@numba.njit(cache=True, inline="always")
def profile_value(h: float, profile: int, kappa: float, h0: float, delta: float) -> float:
    """f(h), dimensionless; u_f = u* f(h)."""
    if profile == PROFILE_LOG:
        if h <= h0:
            return 0.0
        return math.log(h / h0) / kappa
    if profile == PROFILE_PARABOLIC:
        if h <= 0.0:
            return 0.0
        if h >= delta:
            return delta
        return h * (2.0 - h / delta)
    return 0.0


@numba.njit(cache=True, inline="always")
def relax_velocity(v: float, u: float, dt: float, tau: float, law: int) -> float:
    """Velocity after dt under dv/dt = drag(u - v), exact at fixed u.

    linear:    v(dt) = u + (v - u) exp(-dt/tau)
    quadratic: with w = u - v, dw/dt = -w|w|/tau  ->  w(dt) = w / (1 + |w| dt / tau)
    """
    if law == DRAG_LINEAR:
        return u + (v - u) * math.exp(-dt / tau)
    w = u - v
    return u - w / (1.0 + abs(w) * dt / tau)


def fluid_velocity(h, fluid: Fluid):
    """u_f(h) for an array (or a number) of heights above the bed surface."""
    h = np.asarray(h, float)
    out = np.zeros_like(h)
    flat_h, flat_out = h.reshape(-1), out.reshape(-1)
    for k in range(flat_h.size):
        flat_out[k] = fluid.u_star * profile_value(float(flat_h[k]), fluid.profile_code,
                                                  fluid.kappa, fluid.h0, fluid.delta)
    return out if out.ndim else float(out)


def drag_law_code(fluid: Fluid) -> int:
    return DRAG_LINEAR if fluid.drag_law == "linear" else DRAG_QUADRATIC
