"""The scheduler of the event-driven engine (numba): cells, predictions,
event processing, the drag's velocity updates, sleeping grains.

State lives in a few arrays, owned by pycoupling.edmd.engine.Simulation:
  F[i, col]  floats: position, velocity, spin at the grain's own time T,
             radius, inverse mass, TC and sleep bookkeeping (columns below)
  S[i, col]  ints: fixed / asleep flags, collision counter, cell, links
  event arrays EVT (time), EVK (kind), EVP (partner or direction), EVC
             (the partner's collision counter when the event was predicted:
             a different counter now means the event is stale)
  heap, hpos: the queue (pycoupling.edmd.queue)
  head:      first grain of each cell (doubly linked lists through S)
  P, IP:     float and int parameters; CNT: counters and status; ACC:
             accumulators (collision virial); LOG: the event log (tests)

Times: one global clock in double precision and a local time per grain
(Lubachevsky's lazy update): a grain's state is moved forward only when it
takes part in an event.  Over 1e6 t0 the clock's resolution is 1e-10 t0,
well below t_c = 1e-4 t0, so no re-zeroing of the clock is needed.

Static grains (fixed, or asleep) never move and have no events of their
own; mobile grains predict their contacts with them.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from ..fluid import profile_value, relax_velocity
from .kernels import INF, collide, fall_time, free_pair_time, rise_time, static_pair_time
from .queue import heap_update

# float columns
X, Y, VX, VY, W, T, A, INVM, M, TLAST, SLOW, TSTATIC = range(12)
NF = 12
# int columns
FIXED, ASLEEP, COUNT, CX, CY, NEXT, PREV, SHORT = range(8)
NS = 8
# event kinds
EV_NONE, EV_COLL, EV_CELL, EV_LID = 0, 1, 2, 3
# float parameters
(P_L, P_H, P_G, P_R, P_MU, P_BETA0, P_Q, P_TC, P_YMIN, P_CSX, P_CSY, P_COLLAPSE,
 P_VSLEEP, P_TSLEEP, P_LID, P_USTAR, P_KAPPA, P_H0, P_DELTA, P_TAU, P_YS,
 P_OVERLAP_TOL) = range(22)
NP = 22
# int parameters
IP_NCX, IP_NCY, IP_PERIODIC_Y, IP_LID, IP_SLEEP, IP_LOG, IP_PROFILE, IP_DRAG_LAW = range(8)
NIP = 8
# counters
(C_PAIR, C_STATIC, C_CELL, C_LIDHIT, C_STALE, C_WAKE, C_SLEEP, C_DRAG, C_STATUS,
 C_BAD_I, C_BAD_J, C_LOGN, C_TC) = range(13)
NC = 13
# status codes
ST_OK, ST_COLLAPSE, ST_OVERLAP, ST_STALL = 0, 1, 2, 3
# accumulators
ACC_VIRIAL = 0
# contacts of a sleeping grain count as supports up to this gap (d): above the
# 1e-3 d that the engine opens in a deposited bed (engine.BED_LIFT)
HELD_GAP = 5e-3
# collisions of one grain in a row, each within collapse_interval of the last,
# after which an elastic (TC) sequence counts as a stalled clock
STALL_COLLISIONS = 2000


@numba.njit(cache=True, inline="always")
def is_static(S, i):
    return S[i, FIXED] != 0 or S[i, ASLEEP] != 0


@numba.njit(cache=True, inline="always")
def wrap(d, L):
    return d - L * math.floor(d / L + 0.5)


@numba.njit(cache=True, inline="always")
def pos_at(F, S, i, t, g):
    """(x, y, vx, vy) of grain i at time t, without moving it."""
    if is_static(S, i):
        return F[i, X], F[i, Y], 0.0, 0.0
    dt = t - F[i, T]
    return (F[i, X] + F[i, VX] * dt, F[i, Y] + F[i, VY] * dt - 0.5 * g * dt * dt,
            F[i, VX], F[i, VY] - g * dt)


@numba.njit(cache=True, inline="always")
def advance(F, S, i, t, g):
    if is_static(S, i):
        return
    dt = t - F[i, T]
    if dt != 0.0:
        F[i, X] += F[i, VX] * dt
        F[i, Y] += F[i, VY] * dt - 0.5 * g * dt * dt
        F[i, VY] -= g * dt
    F[i, T] = t


@numba.njit(cache=True, inline="always")
def last_time_above(y, vy, g, level):
    """Last time >= 0 at which y + vy t - g t^2/2 >= level (g > 0); -1 if never."""
    disc = vy * vy - 2.0 * g * (level - y)
    if disc < 0.0:
        return -1.0
    return (vy + math.sqrt(disc)) / g


# -- cells ---------------------------------------------------------------------
@numba.njit(cache=True)
def cell_insert(S, head, ncx, i, cx, cy):
    c = cy * ncx + cx
    S[i, CX] = cx
    S[i, CY] = cy
    S[i, PREV] = -1
    S[i, NEXT] = head[c]
    if head[c] >= 0:
        S[head[c], PREV] = i
    head[c] = i


@numba.njit(cache=True)
def cell_remove(S, head, ncx, i):
    c = S[i, CY] * ncx + S[i, CX]
    p, n = S[i, PREV], S[i, NEXT]
    if p >= 0:
        S[p, NEXT] = n
    else:
        head[c] = n
    if n >= 0:
        S[n, PREV] = p


@numba.njit(cache=True, inline="always")
def neighbour_cell(IP, cx, cy, n):
    """The n-th (0 to 8) of the 3 x 3 cells around cell (cx, cy), or -1 for
    one beyond a non-periodic edge."""
    ncx, ncy = IP[IP_NCX], IP[IP_NCY]
    yy = cy + n // 3 - 1
    if IP[IP_PERIODIC_Y]:
        yy %= ncy
    elif yy < 0 or yy >= ncy:
        return -1
    return yy * ncx + (cx + n % 3 - 1) % ncx


@numba.njit(cache=True)
def cell_of(x, y, P, IP):
    ncx, ncy = IP[IP_NCX], IP[IP_NCY]
    cx = int(math.floor(x / P[P_CSX]))
    cx = min(max(cx, 0), ncx - 1)
    cy = int(math.floor((y - P[P_YMIN]) / P[P_CSY]))
    if IP[IP_PERIODIC_Y]:
        cy = cy % ncy
    else:
        cy = min(max(cy, 0), ncy - 1)
    return cx, cy


@numba.njit(cache=True)
def cell_time(F, S, P, IP, i, now):
    """Time from `now` until grain i leaves its cell, and the direction
    (0: -x, 1: +x, 2: -y, 3: +y).  The bottom and top rows of a bed's grid
    are open downwards and upwards."""
    g = P[P_G]
    x, y, vx, vy = pos_at(F, S, i, now, g)
    cx, cy = S[i, CX], S[i, CY]
    best = INF
    d = -1
    if vx > 0.0:
        t = ((cx + 1) * P[P_CSX] - x) / vx
        best, d = max(t, 0.0), 1
    elif vx < 0.0:
        t = (cx * P[P_CSX] - x) / vx
        best, d = max(t, 0.0), 0
    ncy = IP[IP_NCY]
    periodic = IP[IP_PERIODIC_Y] != 0
    lo = P[P_YMIN] + cy * P[P_CSY]
    hi = lo + P[P_CSY]
    if periodic or cy < ncy - 1:
        t = rise_time(min(y, hi), vy, g, hi)
        if t < best:
            best, d = t, 3
    if periodic or cy > 0:
        t = fall_time(max(y, lo), vy, g, lo)
        if t < best:
            best, d = t, 2
    return best, d


# -- predictions -------------------------------------------------------------------
@numba.njit(cache=True)
def set_event(EVT, EVK, EVP, EVC, heap, hpos, i, t, kind, partner, count):
    EVT[i] = t
    EVK[i] = kind
    EVP[i] = partner
    EVC[i] = count
    heap_update(EVT, heap, hpos, i)


@numba.njit(cache=True)
def static_time(F, S, P, IP, i, k, now, horizon):
    """Contact time of mobile i with static k, searched up to `horizon`."""
    g = P[P_G]
    xi, yi, vxi, vyi = pos_at(F, S, i, now, g)
    rx = wrap(xi - F[k, X], P[P_L])
    ry = yi - F[k, Y]
    if IP[IP_PERIODIC_Y]:
        ry = wrap(ry, P[P_H])
    sigma = F[i, A] + F[k, A]
    if g > 0.0:
        h = last_time_above(yi, vyi, g, F[k, Y] - sigma)
        if h < 0.0:
            return INF
        horizon = min(horizon, h)
    # out of reach within the horizon: the gap exceeds the distance flown
    gap = math.sqrt(rx * rx + ry * ry) - sigma
    if gap > horizon * (math.sqrt(vxi * vxi + vyi * vyi) + 0.5 * g * horizon):
        return INF
    return static_pair_time(rx, ry, vxi, vyi, g, sigma, horizon)


@numba.njit(cache=True)
def mobile_time(F, S, P, IP, i, k, now):
    g = P[P_G]
    xi, yi, vxi, vyi = pos_at(F, S, i, now, g)
    xk, yk, vxk, vyk = pos_at(F, S, k, now, g)
    rx = wrap(xi - xk, P[P_L])
    ry = yi - yk
    if IP[IP_PERIODIC_Y]:
        ry = wrap(ry, P[P_H])
    return free_pair_time(rx, ry, vxi - vxk, vyi - vyk, F[i, A] + F[k, A])


@numba.njit(cache=True)
def predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, i, now, notify):
    """Find grain i's earliest event from `now` and queue it.

    A mobile grain holds its own earliest contact, so a neighbour need not be
    told: whichever of the two pops first processes the pair, and the other's
    stale event is re-predicted.  A static grain holds no events: with notify
    (it has just fallen asleep) each mobile neighbour k gets the contact with
    i when it comes before k's own queued event."""
    cx, cy = S[i, CX], S[i, CY]
    if is_static(S, i):
        if notify:
            for n in range(9):
                c = neighbour_cell(IP, cx, cy, n)
                if c < 0:
                    continue
                k = head[c]
                while k >= 0:
                    if k != i and not is_static(S, k):
                        tk = static_time(F, S, P, IP, k, i, now, EVT[k] - now)
                        if now + tk < EVT[k]:
                            set_event(EVT, EVK, EVP, EVC, heap, hpos, k, now + tk, EV_COLL,
                                      i, S[i, COUNT])
                    k = S[k, NEXT]
        set_event(EVT, EVK, EVP, EVC, heap, hpos, i, INF, EV_NONE, -1, 0)
        return
    best, d = cell_time(F, S, P, IP, i, now)
    kind = EV_CELL
    partner = d
    if IP[IP_LID]:
        x, y, vx, vy = pos_at(F, S, i, now, P[P_G])
        level = P[P_LID] - F[i, A]
        if y < level:
            t = rise_time(y, vy, P[P_G], level)
        else:
            t = 0.0 if vy > 0.0 else INF
        if t < best:
            best, kind, partner = t, EV_LID, -1
    # mobile neighbours first (a cheap quadratic each), then the static ones with
    # the horizon shrunk to the best time so far (a quartic each, mostly skipped)
    any_static = False
    for static_pass in range(2):
        if static_pass == 1 and not any_static:
            break
        for n in range(9):
            c = neighbour_cell(IP, cx, cy, n)
            if c < 0:
                continue
            k = head[c]
            while k >= 0:
                if k != i:
                    if is_static(S, k):
                        any_static = True
                        if static_pass == 1:
                            t = static_time(F, S, P, IP, i, k, now, best)
                            if t < best:
                                best, kind, partner = t, EV_COLL, k
                    elif static_pass == 0:
                        t = mobile_time(F, S, P, IP, i, k, now)
                        if t < best:
                            best, kind, partner = t, EV_COLL, k
                k = S[k, NEXT]
    count = S[partner, COUNT] if kind == EV_COLL else 0
    set_event(EVT, EVK, EVP, EVC, heap, hpos, i, now + best, kind, partner, count)


# -- sleeping -------------------------------------------------------------------
@numba.njit(cache=True)
def wake(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, j, now):
    """Wake grain j: it becomes mobile, at rest, at time `now`."""
    S[j, ASLEEP] = 0
    F[j, INVM] = 1.0 / F[j, M]
    F[j, T] = now
    F[j, VX] = 0.0
    F[j, VY] = 0.0
    F[j, W] = 0.0
    F[j, SLOW] = now
    S[j, COUNT] += 1
    CNT[C_WAKE] += 1
    predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, j, now, True)


@numba.njit(cache=True)
def is_held(F, S, P, IP, head, j, now):
    """Whether the sleeping grain j is still held by its supports: grains in
    contact (gap below HELD_GAP) that are static or slow (speed below
    sleep_velocity), whose contact normals have the upward direction inside
    their cone, so that frictionless contacts could carry j's weight."""
    g = P[P_G]
    vs2 = P[P_VSLEEP] * P[P_VSLEEP]
    cx, cy = S[j, CX], S[j, CY]
    # the up direction lies in the cone of two normals, one on each side of it,
    # when the steepest of the right-hand ones and of the left-hand ones span <= pi
    right = -math.pi  # largest normal angle in (-pi/2, pi/2]
    left = 2.0 * math.pi  # smallest normal angle in [pi/2, 3 pi/2)
    has_right = False
    has_left = False
    for n in range(9):
        c = neighbour_cell(IP, cx, cy, n)
        if c < 0:
            continue
        k = head[c]
        while k >= 0:
            if k != j:
                xk, yk, vxk, vyk = pos_at(F, S, k, now, g)
                rx = wrap(F[j, X] - xk, P[P_L])
                ry = F[j, Y] - yk
                dist = math.sqrt(rx * rx + ry * ry)
                if dist < F[j, A] + F[k, A] + HELD_GAP and vxk * vxk + vyk * vyk <= vs2:
                    ang = math.atan2(ry, rx)
                    if ang < -0.5 * math.pi:
                        ang += 2.0 * math.pi
                    if ang <= 0.5 * math.pi:
                        has_right = True
                        right = max(right, ang)
                    if ang >= 0.5 * math.pi:
                        has_left = True
                        left = min(left, ang)
            k = S[k, NEXT]
    return has_right and has_left and left - right <= math.pi


# -- event processing ---------------------------------------------------------------
@numba.njit(cache=True)
def log_event(LOG, CNT, t, i, j, kind):
    n = CNT[C_LOGN]
    if n < LOG.shape[0]:
        LOG[n, 0] = t
        LOG[n, 1] = i
        LOG[n, 2] = j
        LOG[n, 3] = kind
        CNT[C_LOGN] = n + 1


@numba.njit(cache=True)
def process_collision(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, ACC, LOG,
                      i, j, now):
    g = P[P_G]
    advance(F, S, i, now, g)
    advance(F, S, j, now, g)
    rx = wrap(F[i, X] - F[j, X], P[P_L])
    ry = F[i, Y] - F[j, Y]
    if IP[IP_PERIODIC_Y]:
        ry = wrap(ry, P[P_H])
    dist = math.sqrt(rx * rx + ry * ry)
    sigma = F[i, A] + F[j, A]
    if dist < sigma - P[P_OVERLAP_TOL]:
        CNT[C_STATUS] = ST_OVERLAP
        CNT[C_BAD_I] = i
        CNT[C_BAD_J] = j
        return
    nx, ny = rx / dist, ry / dist
    gn = (F[i, VX] - F[j, VX]) * nx + (F[i, VY] - F[j, VY]) * ny
    if S[j, ASLEEP] != 0 and -gn > P[P_VSLEEP]:
        wake(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, j, now)
    static_j = is_static(S, j)
    r, mu, beta0 = P[P_R], P[P_MU], P[P_BETA0]
    tc = P[P_TC]
    dti = now - F[i, TLAST]
    dtj = INF if static_j else now - F[j, TLAST]
    if tc > 0.0 and (dti < tc or dtj < tc):
        # TC model (Luding & McNamara 1998): elastic and smooth
        r, mu, beta0 = 1.0, 0.0, -1.0
        CNT[C_TC] += 1
    # inelastic collapse: a dissipative collision within collapse_interval of the
    # grain's previous one; the bounce gaps (v^2/2g) there near round-off already
    bad = r < 1.0 and (dti < P[P_COLLAPSE] or dtj < P[P_COLLAPSE])
    inv_mj = 0.0 if static_j else F[j, INVM]
    vxi, vyi, wi, vxj, vyj, wj, Pn, beta = collide(
        F[i, VX], F[i, VY], F[i, W], F[i, A], F[i, INVM],
        F[j, VX], F[j, VY], F[j, W], F[j, A], inv_mj, nx, ny, P[P_Q], r, mu, beta0)
    F[i, VX], F[i, VY], F[i, W] = vxi, vyi, wi
    ACC[ACC_VIRIAL] += dist * Pn
    F[i, TLAST] = now
    S[i, COUNT] += 1
    S[i, SHORT] = S[i, SHORT] + 1 if dti < P[P_COLLAPSE] else 0
    vs = P[P_VSLEEP]
    if vxi * vxi + vyi * vyi > vs * vs:
        F[i, SLOW] = now
    if static_j:
        F[i, TSTATIC] = now
        CNT[C_STATIC] += 1
    else:
        F[j, VX], F[j, VY], F[j, W] = vxj, vyj, wj
        F[j, TLAST] = now
        S[j, COUNT] += 1
        S[j, SHORT] = S[j, SHORT] + 1 if dtj < P[P_COLLAPSE] else 0
        if vxj * vxj + vyj * vyj > vs * vs:
            F[j, SLOW] = now
        CNT[C_PAIR] += 1
    if IP[IP_LOG]:
        log_event(LOG, CNT, now, i, j, EV_COLL)
    if not bad and S[i, SHORT] >= 16:
        # elastic (TC) collisions of a grain at one instant, over and over: a grain
        # wedged at rest between static grains (asleep, exactly), or a chain of
        # touching grains passing an impulse on (Newton's cradle, finite); past
        # STALL_COLLISIONS in a row the clock has stalled, which is a collapse too
        if IP[IP_SLEEP] != 0 and static_j and vxi * vxi + vyi * vyi <= vs * vs:
            S[i, ASLEEP] = 1
            F[i, VX] = 0.0
            F[i, VY] = 0.0
            F[i, W] = 0.0
            F[i, INVM] = 0.0
            S[i, COUNT] += 1
            S[i, SHORT] = 0
            CNT[C_SLEEP] += 1
            predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, i, now, True)
            return
        if S[i, SHORT] >= STALL_COLLISIONS:
            CNT[C_STATUS] = ST_STALL
            CNT[C_BAD_I] = i
            CNT[C_BAD_J] = j
            return
    if bad:
        CNT[C_STATUS] = ST_COLLAPSE
        CNT[C_BAD_I] = i
        CNT[C_BAD_J] = j
        return
    predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, i, now, True)
    if not static_j:
        predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, j, now, True)


@numba.njit(cache=True)
def process_cell(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, i, d, now):
    advance(F, S, i, now, P[P_G])
    ncx, ncy = IP[IP_NCX], IP[IP_NCY]
    cx, cy = S[i, CX], S[i, CY]
    cell_remove(S, head, ncx, i)
    if d == 1:
        cx += 1
        if cx == ncx:
            cx = 0
            F[i, X] -= P[P_L]
    elif d == 0:
        cx -= 1
        if cx < 0:
            cx = ncx - 1
            F[i, X] += P[P_L]
    elif d == 3:
        cy += 1
        if cy == ncy:
            cy = 0
            F[i, Y] -= P[P_H]
    else:
        cy -= 1
        if cy < 0:
            cy = ncy - 1
            F[i, Y] += P[P_H]
    cell_insert(S, head, ncx, i, cx, cy)
    CNT[C_CELL] += 1
    predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, i, now, True)


@numba.njit(cache=True)
def run_until(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, ACC, LOG, t_stop,
              max_events):
    """Process events in time order up to t_stop (or max_events of them).
    Returns the number processed; CNT[C_STATUS] says if it stopped on an error."""
    n = 0
    while n < max_events:
        i = heap[0]
        now = EVT[i]
        if now > t_stop:
            break
        n += 1
        kind = EVK[i]
        if kind == EV_COLL:
            j = EVP[i]
            if S[j, COUNT] != EVC[i]:
                CNT[C_STALE] += 1
                predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, i, now, False)
                continue
            process_collision(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, ACC,
                              LOG, i, j, now)
            if CNT[C_STATUS] != ST_OK:
                break
        elif kind == EV_CELL:
            process_cell(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, i, EVP[i],
                         now)
        elif kind == EV_LID:
            advance(F, S, i, now, P[P_G])
            F[i, VY] = -P[P_R] * abs(F[i, VY])
            S[i, COUNT] += 1
            CNT[C_LIDHIT] += 1
            if IP[IP_LOG]:
                log_event(LOG, CNT, now, i, -1, EV_LID)
            predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, i, now, True)
        else:
            EVT[i] = INF
            heap_update(EVT, heap, hpos, i)
    return n


@numba.njit(cache=True)
def drag_and_sleep(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, now, dt,
                   apply_drag):
    """At time `now`: the drag's velocity update over the past interval dt
    for every mobile grain, exact for the linear law at fixed height
    (pycoupling.fluid.relax_velocity), and the sleep test.

    Sleep criterion (edmd.sleep): a mobile grain falls asleep when its speed
    and its rim speed |a w| have stayed below sleep_velocity for sleep_time,
    and it touched a static grain (fixed or asleep) within that time (so a
    grain slowing at the top of a hop never sleeps).  A
    sleeping grain is static (an infinite mass) and feels no drag; it wakes
    when hit with a normal speed above sleep_velocity, or, checked here, when
    it is no longer held (``is_held``): a support moved away.
    """
    n = F.shape[0]
    g = P[P_G]
    changed = np.empty(n, np.int64)
    nchanged = 0
    vs = P[P_VSLEEP]
    tsleep = P[P_TSLEEP]
    sleep_on = IP[IP_SLEEP] != 0
    for i in range(n):
        if S[i, ASLEEP] != 0:
            if not is_held(F, S, P, IP, head, i, now):
                wake(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, CNT, i, now)
            continue
        if S[i, FIXED] != 0:
            continue
        dtl = now - F[i, T]
        vy = F[i, VY] - g * dtl
        vx = F[i, VX]
        moved = False
        if apply_drag:
            y = F[i, Y] + F[i, VY] * dtl - 0.5 * g * dtl * dtl
            u = P[P_USTAR] * profile_value(y - P[P_YS], IP[IP_PROFILE], P[P_KAPPA], P[P_H0],
                                           P[P_DELTA])
            vnew = relax_velocity(vx, u, dt, P[P_TAU], IP[IP_DRAG_LAW])
            if vnew != vx:
                advance(F, S, i, now, g)
                F[i, VX] = vnew
                vx = vnew
                moved = True
        if sleep_on:
            a = F[i, A]
            if vx * vx + vy * vy > vs * vs or abs(a * F[i, W]) > vs:
                F[i, SLOW] = now
            elif now - F[i, SLOW] >= tsleep and F[i, TSTATIC] > F[i, SLOW]:
                advance(F, S, i, now, g)
                S[i, ASLEEP] = 1
                F[i, VX] = 0.0
                F[i, VY] = 0.0
                F[i, W] = 0.0
                F[i, INVM] = 0.0
                CNT[C_SLEEP] += 1
                moved = True
        if moved:
            S[i, COUNT] += 1
            changed[nchanged] = i
            nchanged += 1
    CNT[C_DRAG] += 1
    for m in range(nchanged):
        predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, changed[m], now, True)


@numba.njit(cache=True)
def synchronise(F, S, now, g):
    """Move every mobile grain to time `now` (for output and measurements)."""
    for i in range(F.shape[0]):
        advance(F, S, i, now, g)


@numba.njit(cache=True)
def find_overlaps(F, S, P, IP, head, tol, now):
    """Number of pairs overlapping by more than tol at time `now`, and the worst."""
    periodic = IP[IP_PERIODIC_Y] != 0
    count = 0
    fi, fj = -1, -1
    worst = 0.0
    for i in range(F.shape[0]):
        cx, cy = S[i, CX], S[i, CY]
        for n in range(9):
            c = neighbour_cell(IP, cx, cy, n)
            if c < 0:
                continue
            k = head[c]
            while k >= 0:
                if k > i:
                    xi, yi, _, _ = pos_at(F, S, i, now, P[P_G])
                    xk, yk, _, _ = pos_at(F, S, k, now, P[P_G])
                    rx = wrap(xi - xk, P[P_L])
                    ry = yi - yk
                    if periodic:
                        ry = wrap(ry, P[P_H])
                    ov = F[i, A] + F[k, A] - math.sqrt(rx * rx + ry * ry)
                    if ov > tol:
                        count += 1
                        if ov > worst:
                            worst, fi, fj = ov, i, k
                k = S[k, NEXT]
    return count, fi, fj, worst
