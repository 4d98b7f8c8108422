"""A naive, obviously correct event-driven reference: all pairs, no cells,
no queue, every grain moved to every event.  The fast engine must produce
the same sequence of collisions.  It uses the same physics kernels, which
are tested on their own (test_edmd_collision.py, test_edmd_trajectories.py).
"""
from __future__ import annotations

import math

import numpy as np

from pycoupling.edmd.kernels import collide, free_pair_time, static_pair_time


def _wrap(d, L):
    return d - L * math.floor(d / L + 0.5)


def reference_events(x, y, vx, vy, w, a, mass, fixed, L, g, r, mu, beta0, q, tc, n_events,
                     lid=None):
    x, y, vx, vy, w = (np.array(v, float) for v in (x, y, vx, vy, w))
    n = len(x)
    inv_m = np.where(fixed, 0.0, 1.0 / mass)
    t = 0.0
    t_last = np.full(n, -1e300)
    events = []
    for _ in range(n_events):
        best, bi, bj = math.inf, -1, -1
        for i in range(n):
            if fixed[i]:
                continue
            if lid is not None:
                level = lid - a[i]
                disc = vy[i] ** 2 - 2 * g * (level - y[i])
                if vy[i] > 0 and disc >= 0:
                    tl = 2 * (level - y[i]) / (vy[i] + math.sqrt(disc))
                    if tl < best:
                        best, bi, bj = tl, i, -1
            for j in range(n):
                if j == i:
                    continue
                rx = _wrap(x[i] - x[j], L)
                ry = y[i] - y[j]
                s = a[i] + a[j]
                if fixed[j]:
                    # beyond this time the grain is below the fixed one's reach for good
                    disc = vy[i] ** 2 - 2 * g * (y[j] - s - y[i])
                    if g > 0 and disc < 0:
                        continue
                    horizon = (vy[i] + math.sqrt(disc)) / g if g > 0 else math.inf
                    tij = static_pair_time(rx, ry, vx[i], vy[i], g, s, horizon)
                elif j > i:
                    tij = free_pair_time(rx, ry, vx[i] - vx[j], vy[i] - vy[j], s)
                else:
                    continue
                if tij < best:
                    best, bi, bj = tij, i, j
        if not math.isfinite(best):
            break
        mob = ~fixed
        x[mob] += vx[mob] * best
        y[mob] += vy[mob] * best - 0.5 * g * best ** 2
        vy[mob] -= g * best
        x %= L
        t += best
        i, j = bi, bj
        if j < 0:
            vy[i] = -r * abs(vy[i])
            events.append((t, i, -1))
            continue
        rx = _wrap(x[i] - x[j], L)
        ry = y[i] - y[j]
        d = math.hypot(rx, ry)
        rr, mm, bb = r, mu, beta0
        if tc > 0 and (t - t_last[i] < tc or (not fixed[j] and t - t_last[j] < tc)):
            rr, mm, bb = 1.0, 0.0, -1.0
        out = collide(vx[i], vy[i], w[i], a[i], inv_m[i], vx[j], vy[j], w[j], a[j], inv_m[j],
                      rx / d, ry / d, q, rr, mm, bb)
        vx[i], vy[i], w[i] = out[0], out[1], out[2]
        t_last[i] = t
        if not fixed[j]:
            vx[j], vy[j], w[j] = out[3], out[4], out[5]
            t_last[j] = t
        events.append((t, min(i, j), max(i, j)))
    return events
