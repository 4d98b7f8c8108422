"""A random gas: grains placed at random without overlap in a periodic box,
a square in 2D (bed.area_fraction) or a cube in 3D (bed.volume_fraction)."""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def random_placement(d, Lx, Ly, seed):
    """Random sequential placement without overlap in a periodic box."""
    np.random.seed(seed)
    n = len(d)
    x = np.empty(n)
    y = np.empty(n)
    dmax = np.max(d)
    ncx = max(1, int(Lx / dmax))
    ncy = max(1, int(Ly / dmax))
    cap = 16
    cells = -np.ones((ncx, ncy, cap), np.int64)
    count = np.zeros((ncx, ncy), np.int64)
    for i in range(n):
        for _attempt in range(1000000):
            xi = np.random.random() * Lx
            yi = np.random.random() * Ly
            cx = int(xi / Lx * ncx) % ncx
            cy = int(yi / Ly * ncy) % ncy
            ok = True
            for ddx in range(-1, 2):
                for ddy in range(-1, 2):
                    c1 = (cx + ddx) % ncx
                    c2 = (cy + ddy) % ncy
                    for m in range(count[c1, c2]):
                        k = cells[c1, c2, m]
                        dx = xi - x[k]
                        dx -= Lx * np.floor(dx / Lx + 0.5)
                        dy = yi - y[k]
                        dy -= Ly * np.floor(dy / Ly + 0.5)
                        s = 0.5 * (d[i] + d[k])
                        if dx * dx + dy * dy < s * s * (1.0 + 1e-9):
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                break
        else:
            raise RuntimeError("random placement: no room left; lower bed.area_fraction")
        if count[cx, cy] == cap:
            raise RuntimeError("random placement: a cell overflowed")
        x[i] = xi
        y[i] = yi
        cells[cx, cy, count[cx, cy]] = i
        count[cx, cy] += 1
    return x, y


@numba.njit(cache=True)
def random_placement_3d(d, L, seed):
    """Random sequential placement without overlap in a periodic cube of side L
    (x, y and z periodic): each grain is tried at uniform random centres until
    it overlaps no grain placed before it.  Cells of at least the largest
    diameter, so that contacts lie in the 27 neighbouring cells."""
    np.random.seed(seed)
    n = len(d)
    x = np.empty(n)
    y = np.empty(n)
    z = np.empty(n)
    nc = max(1, int(L / np.max(d)))
    cap = 16
    cells = -np.ones((nc, nc, nc, cap), np.int64)
    count = np.zeros((nc, nc, nc), np.int64)
    for i in range(n):
        for _attempt in range(1000000):
            xi = np.random.random() * L
            yi = np.random.random() * L
            zi = np.random.random() * L
            cx = int(xi / L * nc) % nc
            cy = int(yi / L * nc) % nc
            cz = int(zi / L * nc) % nc
            ok = True
            for ddx in range(-1, 2):
                for ddy in range(-1, 2):
                    for ddz in range(-1, 2):
                        c1 = (cx + ddx) % nc
                        c2 = (cy + ddy) % nc
                        c3 = (cz + ddz) % nc
                        for m in range(count[c1, c2, c3]):
                            k = cells[c1, c2, c3, m]
                            dx = xi - x[k]
                            dx -= L * np.floor(dx / L + 0.5)
                            dy = yi - y[k]
                            dy -= L * np.floor(dy / L + 0.5)
                            dz = zi - z[k]
                            dz -= L * np.floor(dz / L + 0.5)
                            s = 0.5 * (d[i] + d[k])
                            if dx * dx + dy * dy + dz * dz < s * s * (1.0 + 1e-9):
                                ok = False
                                break
                        if not ok:
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                break
        else:
            raise RuntimeError("random placement: no room left; lower bed.volume_fraction")
        if count[cx, cy, cz] == cap:
            raise RuntimeError("random placement: a cell overflowed")
        x[i] = xi
        y[i] = yi
        z[i] = zi
        cells[cx, cy, cz, count[cx, cy, cz]] = i
        count[cx, cy, cz] += 1
    return x, y, z
