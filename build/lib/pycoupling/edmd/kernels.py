"""Physics kernels of the event-driven engine: contact times and the rule.

Pure functions of numbers (numba), no bookkeeping.  Units of MODEL.md.

Between events a mobile grain flies freely under gravity g along -y:
    x(t) = x + vx t,   y(t) = y + vy t - g t^2 / 2,   vy(t) = vy - g t.
Two mobile grains feel the same gravity, so their relative motion is a
straight line and their contact time solves a quadratic.  A mobile grain
against a static one (fixed, or asleep) moves on a parabola relative to it:
|r(t)|^2 - sigma^2 is a quartic, solved by splitting time into pieces where
it is monotone (``static_pair_time``).
"""
from __future__ import annotations

import math

import numba
import numpy as np

INF = np.inf


@numba.njit(cache=True, inline="always")
def free_pair_time(dx, dy, dvx, dvy, sigma):
    """Time until |r + v t| = sigma for relative position r, velocity v.

    Infinite when the pair separates or misses.  A pair that already
    overlaps (by round-off) while approaching collides at once (t = 0).
    Uses the form c / (-b + sqrt(b^2 - v^2 c)), free of cancellation.
    """
    b = dx * dvx + dy * dvy
    if b >= 0.0:
        return INF
    c = dx * dx + dy * dy - sigma * sigma
    if c <= 0.0:
        return 0.0
    v2 = dvx * dvx + dvy * dvy
    disc = b * b - v2 * c
    if disc <= 0.0:
        return INF
    return c / (-b + math.sqrt(disc))


@numba.njit(cache=True, inline="always")
def _f(t, rx, ry, vx, vy, g, s2):
    px = rx + vx * t
    py = ry + vy * t - 0.5 * g * t * t
    return px * px + py * py - s2


@numba.njit(cache=True, inline="always")
def _fp(t, rx, ry, vx, vy, g):
    px = rx + vx * t
    py = ry + vy * t - 0.5 * g * t * t
    return 2.0 * (px * vx + py * (vy - g * t))


@numba.njit(cache=True, inline="always")
def _fpp(t, rx, ry, vx, vy, g):
    return 2.0 * (vx * vx + vy * vy - g * ry - 3.0 * g * vy * t + 1.5 * g * g * t * t)


@numba.njit(cache=True)
def _root_fp(a, b, rx, ry, vx, vy, g):
    """The root of f' in [a, b], where f' is monotone and changes sign:
    Newton steps on f' (with f'' known) kept inside the bracket, else bisection."""
    fa = _fp(a, rx, ry, vx, vy, g)
    t = 0.5 * (a + b)
    for _ in range(100):
        ft = _fp(t, rx, ry, vx, vy, g)
        if ft == 0.0:
            return t
        if (ft > 0.0) == (fa > 0.0):
            a, fa = t, ft
        else:
            b = t
        d = _fpp(t, rx, ry, vx, vy, g)
        tn = t - ft / d if d != 0.0 else 0.5 * (a + b)
        if not (a < tn < b):
            tn = 0.5 * (a + b)
        if abs(tn - t) <= 1e-15 * (1.0 + abs(t)) or b - a <= 4e-16 * (1.0 + abs(b)):
            return tn
        t = tn
    return t


@numba.njit(cache=True)
def _root_f(a, b, rx, ry, vx, vy, g, s2):
    """The downward root of f in [a, b] (f(a) > 0 >= f(b), f monotone there).

    Safeguarded Newton: Newton steps from the left end while they stay in the
    bracket, bisection otherwise.  Returns a time at which f >= 0 (the grains
    touch but do not overlap), within round-off of the root.
    """
    t = a
    for _ in range(100):
        ft = _f(t, rx, ry, vx, vy, g, s2)
        if ft <= 0.0:
            b = t
            t = 0.5 * (a + b)
            continue
        a = t
        d = _fp(t, rx, ry, vx, vy, g)
        tn = t - ft / d if d < 0.0 else 0.5 * (a + b)
        if not (a < tn < b):
            tn = 0.5 * (a + b)
        if tn - a <= 1e-15 * (1.0 + abs(a)):
            break
        t = tn
        if b - a <= 4e-16 * (1.0 + abs(b)):
            break
    return a


@numba.njit(cache=True)
def static_pair_time(rx, ry, vx, vy, g, sigma, horizon):
    """First time in [0, horizon] at which a mobile grain at r (relative to
    a static grain) with velocity v, falling with g, touches it: the first
    downward zero of f(t) = |r(t)|^2 - sigma^2.  INF if none.

    f'' is a quadratic in t; its zeros split time into pieces where f' is
    monotone, each holding at most one zero of f', and those zeros split it
    into pieces where f is monotone, each holding at most one zero of f.
    """
    if g == 0.0:
        return free_pair_time(rx, ry, vx, vy, sigma)
    s2 = sigma * sigma
    f0 = rx * rx + ry * ry - s2
    fp0 = 2.0 * (rx * vx + ry * vy)
    if f0 <= 0.0 and fp0 < 0.0:
        return 0.0
    if not horizon > 0.0:
        return INF
    T = horizon
    # zeros of f'' (a quadratic): up to two breakpoints b1 <= b2 inside (0, T)
    b1, b2 = T, T
    disc = 9.0 * vy * vy - 6.0 * (vx * vx + vy * vy - g * ry)
    if disc > 0.0:
        s = math.sqrt(disc) / (3.0 * g)
        lo, hi = vy / g - s, vy / g + s
        if 0.0 < lo < T:
            b1 = lo
            if hi < T:
                b2 = hi
        elif 0.0 < hi < T:
            b1 = hi
    # on each piece f' is monotone and has at most one zero; the zeros of f'
    # split [0, T] into segments where f is monotone (the zeros of f'' do not:
    # splitting there too would let round-off decide on tiny segments)
    seg = 0.0
    a = 0.0
    for piece in range(3):
        b = b1 if piece == 0 else (b2 if piece == 1 else T)
        if b <= a:
            continue
        fpa = _fp(a, rx, ry, vx, vy, g)
        fpb = _fp(b, rx, ry, vx, vy, g)
        if (fpa > 0.0 and fpb < 0.0) or (fpa < 0.0 and fpb > 0.0):
            m = _root_fp(a, b, rx, ry, vx, vy, g)
            t = _downward_zero(seg, m, rx, ry, vx, vy, g, s2)
            if t >= 0.0:
                return t
            seg = m
        a = b
    t = _downward_zero(seg, T, rx, ry, vx, vy, g, s2)
    return t if t >= 0.0 else INF


@numba.njit(cache=True)
def _downward_zero(lo, hi, rx, ry, vx, vy, g, s2):
    """On a segment where f is monotone: the time the grains touch while
    approaching, or -1."""
    if hi <= lo:
        return -1.0
    flo = _f(lo, rx, ry, vx, vy, g, s2)
    fhi = _f(hi, rx, ry, vx, vy, g, s2)
    if fhi < flo:  # f decreasing: the grains approach
        if flo <= 0.0:
            # touching (within round-off) and turning towards each other without
            # having separated: a contact now, not a pass through
            return lo
        if fhi <= 0.0:
            return _root_f(lo, hi, rx, ry, vx, vy, g, s2)
    return -1.0


@numba.njit(cache=True, inline="always")
def rise_time(y, vy, g, level):
    """First t > 0 with y + vy t - g t^2/2 = level, for level > y (upwards)."""
    dy = level - y
    if g == 0.0:
        return dy / vy if vy > 0.0 else INF
    disc = vy * vy - 2.0 * g * dy
    if vy <= 0.0 or disc < 0.0:
        return INF
    return 2.0 * dy / (vy + math.sqrt(disc))


@numba.njit(cache=True, inline="always")
def fall_time(y, vy, g, level):
    """First t > 0 with y + vy t - g t^2/2 = level, for level < y (downwards)."""
    dy = y - level  # > 0
    if g == 0.0:
        return dy / (-vy) if vy < 0.0 else INF
    return 2.0 * dy / (-vy + math.sqrt(vy * vy + 2.0 * g * dy)) if vy <= 0.0 else \
        (vy + math.sqrt(vy * vy + 2.0 * g * dy)) / g


@numba.njit(cache=True)
def collide(vxi, vyi, wi, ai, inv_mi, vxj, vyj, wj, aj, inv_mj, nx, ny, q, r, mu, beta0):
    """The rough collision rule of MODEL.md (Walton; Foerster et al. 1994).

    n = (nx, ny) is the unit vector from j to i, t = z x n = (-ny, nx).
    g_n = (v_i - v_j).n < 0 for approaching grains,
    g_t = (v_i - v_j).t - (a_i w_i + a_j w_j)  (contact-point slip velocity),
    beta = min(beta0, -1 + mu (1 + r)(1 + 1/q) |g_n| / |g_t|),
    P_n = -m_eff (1 + r) g_n,  P_t = -m_eff q/(1+q) (1 + beta) g_t,
    v_i += P/m_i, v_j -= P/m_j, w_i -= P_t/(q m_i a_i), w_j -= P_t/(q m_j a_j).
    A static grain has inv_m = 0 (an infinite mass).  Returns the new
    (vxi, vyi, wi, vxj, vyj, wj, P_n, beta).
    """
    tx, ty = -ny, nx
    gx, gy = vxi - vxj, vyi - vyj
    gn = gx * nx + gy * ny
    gt = gx * tx + gy * ty - (ai * wi + aj * wj)
    m_eff = 1.0 / (inv_mi + inv_mj)
    if gt != 0.0:
        beta = min(beta0, -1.0 + mu * (1.0 + r) * (1.0 + 1.0 / q) * abs(gn) / abs(gt))
    else:
        beta = beta0
    Pn = -m_eff * (1.0 + r) * gn
    Pt = -m_eff * q / (1.0 + q) * (1.0 + beta) * gt
    Px = Pn * nx + Pt * tx
    Py = Pn * ny + Pt * ty
    vxi += Px * inv_mi
    vyi += Py * inv_mi
    vxj -= Px * inv_mj
    vyj -= Py * inv_mj
    # inv_m / (q a) is the spin change per unit tangential impulse
    wi -= Pt * inv_mi / (q * ai)
    wj -= Pt * inv_mj / (q * aj)
    return vxi, vyi, wi, vxj, vyj, wj, Pn, beta
