"""2D sequential deposition (MODEL.md): the rough bottom row and the grains
deposited onto it.

Each grain falls at a random x until it touches the pile, then rolls down over
the grain it touches, keeping contact, until it rests on two grains that hold
it (its centre between theirs) or it rolls past the side of its support and
falls again.  The deposition runs in chunks of grains, with a progress bar
when asked; a bed whose deposition would outlast the run's whole wall-clock
budget is refused before it starts (pycoupling.bed.cost).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from ..scene import Scene, SceneError


#: grains deposited per call of the compiled kernel (the progress bar's step)
DEPOSITION_CHUNK = 2000


def bottom_row(scene: Scene, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed grains of diameter bottom.diameter, evenly spaced at least one
    diameter apart (no overlap), centres at random heights in [0, roughness]."""
    L, db = scene.width, scene.bottom.diameter
    count = int(math.floor(L / db))
    spacing = L / count
    gap = math.sqrt(spacing ** 2 + scene.bottom.roughness ** 2) - db
    if gap >= scene.grains.smallest_diameter:
        raise SceneError(f"bottom.roughness = {scene.bottom.roughness}: gaps of {gap:.3f} d "
                         "between bottom grains would let the smallest grain through")
    x = (np.arange(count) + 0.5) * spacing
    y = rng.uniform(0.0, scene.bottom.roughness, count)
    return x, y, np.full(count, db)


@numba.njit(cache=True)
def _pdx(dx, L):
    return dx - L * np.floor(dx / L + 0.5)


def deposit(bx, by, bd, d, drop_x, side, L, progress: bool = False):
    """Geometric sequential deposition of grains of diameters d onto the fixed
    grains (bx, by, bd); see the module docstring.  Grain i falls at drop_x[i]
    and, when it lands on top of a grain, rolls to the side side[i] (+-1).
    Returns the resting centres (x, y).  The compiled kernel deposits
    DEPOSITION_CHUNK grains per call, in order, so that a progress bar can
    follow; the result does not depend on the chunk size.

    Placed grains live in columns of width >= the largest contact distance so
    that each step looks at three columns only.
    """
    from tqdm import tqdm

    nb = len(bx)
    n = len(d)
    total = nb + n
    px = np.empty(total)
    py = np.empty(total)
    pr = np.empty(total)
    px[:nb] = bx
    py[:nb] = by
    pr[:nb] = 0.5 * bd
    rmax = max(np.max(bd), np.max(d))
    ncol = max(1, int(L / rmax))
    colw = L / ncol
    cols, ccount = _column_table(px, nb, ncol, colw)
    ox = np.empty(n)
    oy = np.empty(n)
    with tqdm(total=n, unit="grain", desc="depositing the bed", disable=not progress,
              leave=False) as bar:
        for i0 in range(0, n, DEPOSITION_CHUNK):
            i1 = min(n, i0 + DEPOSITION_CHUNK)
            cols = _deposit_grains(px, py, pr, cols, ccount, ncol, colw, nb, d, drop_x, side, L,
                                   i0, i1, ox, oy)
            bar.update(i1 - i0)
    return ox, oy


@numba.njit(cache=True)
def _column_table(px, nb, ncol, colw):
    """Columns of the first nb grains: (cols, ccount), cols[c, :ccount[c]] the
    grains of column c (the table's width grows by doubling)."""
    cap = 64
    cols = -np.ones((ncol, cap), np.int64)
    ccount = np.zeros(ncol, np.int64)
    for k in range(nb):
        c = int(px[k] / colw) % ncol
        if ccount[c] == cap:
            cap *= 2
            new = -np.ones((ncol, cap), np.int64)
            new[:, :cap // 2] = cols
            cols = new
        cols[c, ccount[c]] = k
        ccount[c] += 1
    return cols, ccount


@numba.njit(cache=True)
def _deposit_grains(px, py, pr, cols, ccount, ncol, colw, nb, d, drop_x, side, L, i0, i1,
                    ox, oy):
    """Deposit grains i0 <= i < i1 (grains below i0 are in place), writing
    ox, oy and the placed arrays; returns the column table (grown if needed)."""
    cap = cols.shape[1]
    placed = nb + i0
    for i in range(i0, i1):
        a = 0.5 * d[i]
        x = drop_x[i]
        y = 1e300
        for _it in range(10000):
            # fall vertically from (x, y) onto the highest grain below
            best = -1
            besty = -1e300
            c0 = int(x / colw) % ncol
            for dc in range(-1, 2):
                c = (c0 + dc) % ncol
                for m in range(ccount[c]):
                    k = cols[c, m]
                    R = a + pr[k]
                    dx = _pdx(x - px[k], L)
                    if abs(dx) < R:
                        yc = py[k] + math.sqrt(R * R - dx * dx)
                        if yc <= y + 1e-12 and yc > besty:
                            besty = yc
                            best = k
            if best < 0:
                raise RuntimeError("deposition: a grain fell through the bottom")
            y = besty
            j = best
            # roll around j, downhill, until a second contact or past j's side
            fell = False
            prev = -1
            for _roll in range(1000):
                dxj = _pdx(x - px[j], L)
                dyj = y - py[j]
                R1 = a + pr[j]
                theta = math.atan2(dyj, dxj)
                if abs(dxj) < 1e-12:
                    direction = side[i]
                else:
                    direction = 1.0 if dxj > 0 else -1.0
                # rolling right goes towards theta = 0, left towards pi
                theta_end = 0.0 if direction > 0 else math.pi
                best_k = -1
                best_dtheta = 1e300
                best_th = 0.0
                c0 = int(x / colw) % ncol
                for dc in range(-2, 3):
                    c = (c0 + dc) % ncol
                    for m in range(ccount[c]):
                        k = cols[c, m]
                        if k == j:
                            continue
                        R2 = a + pr[k]
                        ex = _pdx(px[k] - px[j], L)
                        ey = py[k] - py[j]
                        D = math.sqrt(ex * ex + ey * ey)
                        if D >= R1 + R2 or D <= abs(R1 - R2) or D == 0.0:
                            continue
                        # angle at j between the line j->k and the intersection points
                        cosb = (R1 * R1 + D * D - R2 * R2) / (2.0 * R1 * D)
                        cosb = min(1.0, max(-1.0, cosb))
                        beta = math.acos(cosb)
                        phi = math.atan2(ey, ex)
                        for s in (-1.0, 1.0):
                            th = phi + s * beta
                            # travel from theta towards theta_end (signed)
                            dth = (theta - th) if direction > 0 else (th - theta)
                            dth = (dth + math.pi) % (2.0 * math.pi) - math.pi
                            span = (theta - theta_end) if direction > 0 else (theta_end - theta)
                            # the support just left touches at dth = 0: not a new contact
                            lo = 1e-9 if k == prev else -1e-9
                            if lo <= dth <= span + 1e-12 and dth < best_dtheta:
                                best_dtheta = dth
                                best_k = k
                                best_th = th
                if best_k < 0:
                    # rolled off the side of j: fall from its equator
                    x = px[j] + direction * R1
                    x = x - L * math.floor(x / L)
                    y = py[j]
                    fell = True
                    break
                x = px[j] + R1 * math.cos(best_th)
                x = x - L * math.floor(x / L)
                y = py[j] + R1 * math.sin(best_th)
                k = best_k
                xk = _pdx(px[k] - x, L)
                xj = _pdx(px[j] - x, L)
                if xk * xj < 0.0:
                    break  # supported from both sides: at rest
                prev = j
                j = k  # both supports on one side: roll on over the new one
            if not fell:
                break
        ox[i] = x
        oy[i] = y
        px[placed] = x
        py[placed] = y
        pr[placed] = a
        c = int(x / colw) % ncol
        if ccount[c] == cap:
            cap *= 2
            new = -np.ones((ncol, cap), np.int64)
            new[:, :cap // 2] = cols
            cols = new
        cols[c, ccount[c]] = placed
        ccount[c] += 1
        placed += 1
    return cols
