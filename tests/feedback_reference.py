"""The drag impulses of one edmd drag update, recomputed in Python from the
grains' velocities before and after it (tests of the fluid feedback in 2D and
3D compare the engine's binned grain stress with these)."""
from __future__ import annotations

import math

import numpy as np

from pycoupling.edmd import core as c
from pycoupling.fluid_column import deposit_all, velocity


def drag_update_reference(sim, col, dt: float, tau: float, cells, ext) -> int:
    """Do the next drag update of `sim` (at its time, over dt) and bin into
    cells, ext what it gave: m dv_x of every awake grain (for a grain that fell
    asleep at it, whose velocity the sleep test then zeroed, the exact
    relaxation of its velocity), and m u_f/tau dt of every grain held static
    above the bed.  Returns how many grains fell asleep at it; asserts that
    the static grains' velocities did not change."""
    x, y, z, vx, vy, vz = sim.state()
    static = (sim.arr.fixed != 0) | (sim.arr.asleep != c.AWAKE)
    h = y - sim.arr.fl[0]
    u = velocity(col, sim.arr.fb_tab, h)
    sim.drag_and_sleep(dt, True)
    vx_after = sim.state()[3]
    new = ((sim.arr.fixed != 0) | (sim.arr.asleep != c.AWAKE)) & ~static
    J = sim.arr.m * (vx_after - vx)
    J[new] = sim.arr.m[new] * (u[new] + (vx[new] - u[new]) * math.exp(-dt / tau) - vx[new])
    assert np.all(J[static] == 0)
    deposit_all(h[~static], J[~static], col.dh, col.n_cells, cells, ext, False)
    rest = static & (h > 0) & (u != 0)
    deposit_all(h[rest], sim.arr.m[rest] * (u[rest] / tau) * dt, col.dh, col.n_cells,
                cells, ext, True)
    return int(np.count_nonzero(new))
