"""A naive, obviously correct event-driven reference: all pairs, no cells,
no queue, every grain moved to every event.  The fast engine must produce
the same sequence of collisions.  It uses the same physics kernels for
contact times and the collision rule, which are tested on their own
(test_edmd_collision.py, test_edmd_dynamics.py); the drag updates, the TC
model, the elastic floor and the sleep rules of pycoupling.edmd.core are
written out again here from their statement, over all pairs.
"""
from __future__ import annotations

import math

import numpy as np

from pycoupling.edmd.kernels import collide, free_pair_time, static_pair_time
from pycoupling.fluid import fluid_velocity, relax_velocity

CONTACT_GAP = 2e-3  # pycoupling.edmd.core.CONTACT_GAP, restated


def _wrap(d, L):
    return d - L * math.floor(d / L + 0.5)


def reference_events(x, y, vx, vy, w, a, mass, fixed, L, g, r, mu, beta0, q, tc, n_events,
                     lid=None, fluid=None, dt_drag=0.0, sleep=None, elastic_speed=0.0,
                     y_s=0.0):
    """The first n_events collisions (t, i, j) with i < j (j = -1 at the lid).

    fluid, dt_drag: a scene's Fluid and the interval of its drag updates
    (pycoupling.fluid.relax_velocity at the grain's height above y_s).
    sleep: None, or (sleep_velocity, sleep_margin): grains at rest in a bed
    fall asleep at t = 0 as the engine puts them (in index order, repeatedly);
    a hit wakes a sleeping grain when it would give it, as a free grain, the
    speed or rim speed sleep_velocity.
    """
    x, y, vx, vy, w = (np.array(v, float) for v in (x, y, vx, vy, w))
    fixed = np.asarray(fixed, bool)
    n = len(x)
    inv_m = np.where(fixed, 0.0, 1.0 / mass)
    asleep = np.zeros(n, bool)
    t_last = np.full(n, -1e300)
    if sleep is not None:
        v_sleep, margin = sleep
    t = 0.0
    k_drag = 1
    events = []

    def static(k):
        return fixed[k] or asleep[k]

    def load(yy):
        if fluid is None:
            return 0.0
        u = float(fluid_velocity(yy - y_s, fluid))
        return u / fluid.tau if fluid.drag_law == "linear" else u * abs(u) / fluid.tau

    def pocket(j, supports):
        """-1 when not held by the grains in `supports`, else the barrier."""
        ax = load(y[j])
        phi = math.atan2(g, -ax)
        left = right = None
        contact_angles = []
        for k in range(n):
            if k == j or not supports[k]:
                continue
            rx, ry = _wrap(x[j] - x[k], L), y[j] - y[k]
            if math.hypot(rx, ry) >= a[j] + a[k] + CONTACT_GAP:
                continue
            contact_angles.append(math.atan2(ry, rx))
            dphi = (math.atan2(ry, rx) - phi + math.pi) % (2 * math.pi) - math.pi
            if dphi == -math.pi:
                dphi = math.pi
            if dphi >= 0 and (left is None or dphi < left[0]):
                left = (dphi, k)
            if dphi <= 0 and (right is None or dphi > right[0]):
                right = (dphi, k)
        if left is None or right is None or left[0] - right[0] > math.pi:
            return -1.0
        # caged: the contact normals leave no free direction (no gap of pi)
        angles = sorted(angle for angle in contact_angles)
        gaps = np.diff(angles + [angles[0] + 2 * math.pi])
        if gaps.max() < math.pi:
            return math.inf
        best = math.inf
        for _, k in (left, right):
            rx, ry = _wrap(x[j] - x[k], L), y[j] - y[k]
            s = a[j] + a[k]
            axk = load(y[k] + s) if rx < 0 else ax
            # U = -a.r: the barrier to the support's top is a.r + s |a|
            best = min(best, axk * rx - g * ry + s * math.hypot(axk, g))
        return max(best, 0.0)

    def supports_static():
        return fixed | asleep

    def fall_asleep(i):
        asleep[i] = True
        vx[i] = vy[i] = w[i] = 0.0
        inv_m[i] = 0.0

    def wake(j):
        woken = {j}
        asleep[j] = False
        while True:
            sup = supports_static()
            more = [k for k in range(n) if asleep[k] and pocket(k, sup) < 0]
            if not more:
                break
            for k in more:
                asleep[k] = False
                woken.add(k)
        for k in woken:
            inv_m[k] = 1.0 / mass[k]
            vx[k] = vy[k] = w[k] = 0.0

    def sleep_test():
        mob = [i for i in range(n) if not static(i)]
        slow = {i for i in mob if vx[i] ** 2 + vy[i] ** 2 <= v_sleep ** 2
                and (a[i] * w[i]) ** 2 <= v_sleep ** 2}
        while True:
            sup = supports_static()
            sup[list(slow)] = True
            drop = {i for i in slow if pocket(i, sup) < 0}
            if not drop:
                break
            slow -= drop
        sup = supports_static()
        sup[list(slow)] = True
        for i in sorted(slow):
            fall_asleep(i)
        sup = supports_static()
        trapped = []
        for i in mob:
            if i in slow:
                continue
            e = 0.5 * (vx[i] ** 2 + vy[i] ** 2) + 0.5 * q * (a[i] * w[i]) ** 2
            b = pocket(i, sup)
            if b > 0 and e < margin * b:
                trapped.append(i)
        for i in trapped:
            fall_asleep(i)

    if sleep is not None and g > 0:
        changed = True
        while changed:
            changed = False
            for i in range(n):
                if not static(i):
                    if pocket(i, supports_static()) >= 0:
                        fall_asleep(i)
                        changed = True
    while len(events) < n_events:
        best, bi, bj = math.inf, -1, -1
        for i in range(n):
            if static(i):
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
                if static(j):
                    # beyond this time the grain is below the static one's reach for good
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
        t_drag = k_drag * dt_drag - t if dt_drag > 0 else math.inf
        step = min(best, t_drag)
        if not math.isfinite(step):
            break
        mob = ~(fixed | asleep)
        x[mob] += vx[mob] * step
        y[mob] += vy[mob] * step - 0.5 * g * step ** 2
        vy[mob] -= g * step
        x %= L
        t += step
        if t_drag <= best:
            t = k_drag * dt_drag
            k_drag += 1
            if fluid is not None and fluid.profile != "none":
                for i in np.nonzero(mob)[0]:
                    u = float(fluid_velocity(y[i] - y_s, fluid))
                    vx[i] = relax_velocity(vx[i], u, dt_drag, fluid.tau,
                                           0 if fluid.drag_law == "linear" else 1)
            if sleep is not None and g > 0:
                sleep_test()
            continue
        i, j = bi, bj
        if j < 0:
            vy[i] = -r * abs(vy[i])
            events.append((t, i, -1))
            continue
        rx = _wrap(x[i] - x[j], L)
        ry = y[i] - y[j]
        d = math.hypot(rx, ry)
        nx, ny = rx / d, ry / d
        gn = (vx[i] - vx[j]) * nx + (vy[i] - vy[j]) * ny
        rr, mm, bb = r, mu, beta0
        if tc > 0 and (t - t_last[i] < tc or (not static(j) and t - t_last[j] < tc)):
            rr, mm, bb = 1.0, 0.0, -1.0
        elif -gn < elastic_speed:
            rr, mm, bb = 1.0, 0.0, -1.0
        if sleep is not None and asleep[j]:
            out = collide(vx[i], vy[i], w[i], a[i], inv_m[i], 0.0, 0.0, 0.0, a[j],
                          1.0 / mass[j], nx, ny, q, rr, mm, bb)
            if out[3] ** 2 + out[4] ** 2 >= v_sleep ** 2 or (a[j] * out[5]) ** 2 >= v_sleep ** 2:
                wake(j)
        out = collide(vx[i], vy[i], w[i], a[i], inv_m[i], vx[j], vy[j], w[j], a[j],
                      0.0 if static(j) else inv_m[j], nx, ny, q, rr, mm, bb)
        vx[i], vy[i], w[i] = out[0], out[1], out[2]
        t_last[i] = t
        if not static(j):
            vx[j], vy[j], w[j] = out[3], out[4], out[5]
            t_last[j] = t
        events.append((t, min(i, j), max(i, j)))
    return events


def reference_events_3d(x, y, z, v, a, mass, fixed, L, D, g, r, mu, beta0, q, tc, n_events,
                        lid=None):
    """The first n_events collisions (t, i, j), i < j (j = -1 at the lid), of
    spheres: the 3D kernels (pycoupling.edmd.kernels3d), periodic in x (width
    L) and z (span D), gravity g along -y, the TC model; no fluid, no
    sleeping.  v: (n, 3)."""
    from pycoupling.edmd.kernels3d import collide3d, free_pair_time_3d, static_pair_time_3d

    pos = np.column_stack([x, y, z]).astype(float)
    v = np.array(v, float)
    w = np.zeros((len(x), 3))
    fixed = np.asarray(fixed, bool)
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
                disc = v[i, 1] ** 2 - 2 * g * (level - pos[i, 1])
                if v[i, 1] > 0 and disc >= 0:
                    tl = 2 * (level - pos[i, 1]) / (v[i, 1] + math.sqrt(disc))
                    if tl < best:
                        best, bi, bj = tl, i, -1
            for j in range(n):
                if j == i or (not fixed[j] and j < i):
                    continue
                rx = _wrap(pos[i, 0] - pos[j, 0], L)
                ry = pos[i, 1] - pos[j, 1]
                rz = _wrap(pos[i, 2] - pos[j, 2], D)
                s = a[i] + a[j]
                if fixed[j]:
                    disc = v[i, 1] ** 2 - 2 * g * (pos[j, 1] - s - pos[i, 1])
                    if g > 0 and disc < 0:
                        continue
                    horizon = (v[i, 1] + math.sqrt(disc)) / g if g > 0 else math.inf
                    tij = static_pair_time_3d(rx, ry, rz, v[i, 0], v[i, 1], v[i, 2], g, s,
                                              horizon)
                else:
                    dv = v[i] - v[j]
                    tij = free_pair_time_3d(rx, ry, rz, dv[0], dv[1], dv[2], s)
                if tij < best:
                    best, bi, bj = tij, i, j
        if not math.isfinite(best):
            break
        mob = ~fixed
        pos[mob] += v[mob] * best
        pos[mob, 1] -= 0.5 * g * best ** 2
        v[mob, 1] -= g * best
        pos[:, 0] %= L
        pos[:, 2] %= D
        t += best
        i, j = bi, bj
        if j < 0:
            v[i, 1] = -r * abs(v[i, 1])
            events.append((t, i, -1))
            continue
        rx = _wrap(pos[i, 0] - pos[j, 0], L)
        ry = pos[i, 1] - pos[j, 1]
        rz = _wrap(pos[i, 2] - pos[j, 2], D)
        d = math.sqrt(rx * rx + ry * ry + rz * rz)
        rr, mm, bb = r, mu, beta0
        if tc > 0 and (t - t_last[i] < tc or (not fixed[j] and t - t_last[j] < tc)):
            rr, mm, bb = 1.0, 0.0, -1.0
        out = collide3d(*v[i], *w[i], a[i], inv_m[i], *v[j], *w[j], a[j], inv_m[j],
                        rx / d, ry / d, rz / d, q, rr, mm, bb)
        v[i], w[i] = out[0:3], out[3:6]
        t_last[i] = t
        if not fixed[j]:
            v[j], w[j] = out[6:9], out[9:12]
            t_last[j] = t
        events.append((t, min(i, j), max(i, j)))
    return events
