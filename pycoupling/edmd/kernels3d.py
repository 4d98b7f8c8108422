"""Physics kernels of the event-driven engine in 3D: rough spheres.

Pure functions of numbers (numba), no bookkeeping; the 3D forms of
``pycoupling.edmd.kernels``.  Units of MODEL.md: lengths in d, times in
t0 = sqrt(d/g), velocities in sqrt(g d), spins in 1/t0, masses in the mass of
a mean grain.  Gravity g acts along -y; x and z are horizontal.

Contact times.  Two mobile grains feel the same gravity: their relative motion
is a straight line and the contact time solves the same quadratic as in 2D
(``free_pair_time_3d``).  A mobile grain falling past a static one moves on a
parabola relative to it, in a vertical plane: its horizontal motion is a
straight line that passes the static grain at the constant horizontal miss
distance b, so |r(t)|^2 - sigma^2 is the 2D quartic with sigma^2 replaced by
sigma^2 - b^2 (``static_pair_time_3d``), solved by the 2D solver.

The rough collision rule (``collide3d``) is Walton's for spheres (Walton 1993,
in "Particulate two-phase flow", ed. Roco, ch. 25; measured on spheres by
Foerster, Louge, Chang and Allia, Phys. Fluids 6, 1108, 1994) with spin vectors;
in the x-y plane with spins along z it is the rule of MODEL.md, to round-off.

Functions that need no 3D form: ``rise_time`` and ``fall_time`` (they involve y
only) and ``escape_energy`` (the load (a_x, -g, 0) has no z part, so the barrier
a.r + sigma |a| reads the same) in ``pycoupling.edmd.kernels``.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .kernels import static_pair_time

INF = np.inf


@numba.njit(cache=True, inline="always")
def free_pair_time_3d(dx, dy, dz, dvx, dvy, dvz, sigma):
    """Time until |r + v t| = sigma for relative position r, velocity v (3D).

    The smallest root of |v|^2 t^2 + 2 (r.v) t + |r|^2 - sigma^2 = 0, in the
    cancellation-free form c / (-b + sqrt(b^2 - v^2 c)) with b = r.v,
    c = |r|^2 - sigma^2.  Infinite when the pair separates (b >= 0) or misses;
    a pair that already overlaps (by round-off) while approaching collides at
    once (t = 0).  With dz = dvz = 0 it is ``kernels.free_pair_time`` bit for
    bit (adding 0 * 0 is exact).
    """
    b = dx * dvx + dy * dvy + dz * dvz
    if b >= 0.0:
        return INF
    c = dx * dx + dy * dy + dz * dz - sigma * sigma
    if c <= 0.0:
        return 0.0
    v2 = dvx * dvx + dvy * dvy + dvz * dvz
    disc = b * b - v2 * c
    if disc <= 0.0:
        return INF
    return c / (-b + math.sqrt(disc))


@numba.njit(cache=True)
def static_pair_time_3d(rx, ry, rz, vx, vy, vz, g, sigma, horizon):
    """First time in [0, horizon] at which a mobile grain at r = (rx, ry, rz)
    relative to a static grain, with velocity v, falling with g along -y,
    touches it (contact distance sigma): the first downward zero of
    f(t) = |r + v t - g t^2/2 e_y|^2 - sigma^2.  INF if none.

    Reduction to 2D (exact): write the horizontal part r_h = (rx, rz),
    v_h = (vx, vz) in the frame of v_h, e = v_h/|v_h|:
        |r_h + v_h t|^2 = (X + V t)^2 + b^2,
        X = r_h.e,  V = |v_h|,  b = |r_h x e| = |rx vz - rz vx| / |v_h|,
    b being the horizontal miss distance, constant in time.  So
        f(t) = (X + V t)^2 + (ry + vy t - g t^2/2)^2 - (sigma^2 - b^2),
    the 2D function of ``kernels.static_pair_time`` for the relative position
    (X, ry), velocity (V, vy) and contact distance sqrt(sigma^2 - b^2): the same
    quartic, split at the same zeros of f'' and f'.  If b >= sigma the grains
    never touch.  If v_h = 0, X = |r_h| and b = 0.  b is taken from the cross
    product, not from |r_h|^2 - X^2, which would cancel for near head-on paths.
    """
    vh2 = vx * vx + vz * vz
    if vh2 == 0.0:
        X = math.sqrt(rx * rx + rz * rz)
        return static_pair_time(X, ry, 0.0, vy, g, sigma, horizon)
    vh = math.sqrt(vh2)
    X = (rx * vx + rz * vz) / vh
    cross = rx * vz - rz * vx
    s2 = sigma * sigma - cross * cross / vh2
    if s2 <= 0.0:
        return INF
    return static_pair_time(X, ry, vh, vy, g, math.sqrt(s2), horizon)


@numba.njit(cache=True)
def collide3d(vxi, vyi, vzi, wxi, wyi, wzi, ai, inv_mi,
              vxj, vyj, vzj, wxj, wyj, wzj, aj, inv_mj,
              nx, ny, nz, q, r, mu, beta0):
    """Walton's rough collision rule for spheres i and j, with spin vectors.

    Conventions (the 2D rule of MODEL.md is the case n, v in the x-y plane and
    w along z, where t = z x n and w x n = w_z t):
      n = (nx, ny, nz), unit vector from j's centre to i's; the contact point is
        c = r_i - a_i n = r_j + a_j n.
      g = v_i - v_j - (a_i w_i + a_j w_j) x n, the velocity of i's surface
        relative to j's at c (i's surface point moves with v_i + w_i x (-a_i n),
        j's with v_j + w_j x (a_j n)).
      g_n = g.n (< 0 when approaching), g_t = g - g_n n (a vector).
      beta = min(beta0, -1 + mu (1 + r)(1 + 1/q) |g_n| / |g_t|)  (beta0 if g_t = 0)
      P = P_n n + P_t,  P_n = -m_eff (1 + r) g_n,  P_t = -m_eff q/(1+q) (1 + beta) g_t,
        m_eff = 1/(1/m_i + 1/m_j); P is the impulse on i at c, -P the one on j.
      v_i += P/m_i,  v_j -= P/m_j,
      w_i -= (n x P)/(q m_i a_i),  w_j -= (n x P)/(q m_j a_j)
        (torques (c - r_i) x P = -a_i n x P on i and (c - r_j) x (-P) = -a_j n x P
        on j; I = q m a^2).
    Then g' = g + P/m_eff + P_t/(q m_eff), so g_n' = -r g_n and g_t' = -beta g_t;
    beta is cut where |P_t| = mu P_n (Coulomb sliding).  Momentum, angular
    momentum about c and the spin along n are conserved; energy never rises
    (for beta0 <= 1).  No rolling or twisting friction.
    A static grain has inv_m = 0 (an infinite mass) and keeps v and w.

    Returns (vxi, vyi, vzi, wxi, wyi, wzi, vxj, vyj, vzj, wxj, wyj, wzj, P_n, beta).
    """
    sx = ai * wxi + aj * wxj
    sy = ai * wyi + aj * wyj
    sz = ai * wzi + aj * wzj
    # g = v_i - v_j - s x n
    gx = vxi - vxj - (sy * nz - sz * ny)
    gy = vyi - vyj - (sz * nx - sx * nz)
    gz = vzi - vzj - (sx * ny - sy * nx)
    gn = gx * nx + gy * ny + gz * nz
    gtx = gx - gn * nx
    gty = gy - gn * ny
    gtz = gz - gn * nz
    gt = math.sqrt(gtx * gtx + gty * gty + gtz * gtz)
    m_eff = 1.0 / (inv_mi + inv_mj)
    if gt != 0.0:
        beta = min(beta0, -1.0 + mu * (1.0 + r) * (1.0 + 1.0 / q) * abs(gn) / gt)
    else:
        beta = beta0
    Pn = -m_eff * (1.0 + r) * gn
    kt = -m_eff * q / (1.0 + q) * (1.0 + beta)
    Ptx, Pty, Ptz = kt * gtx, kt * gty, kt * gtz
    Px = Pn * nx + Ptx
    Py = Pn * ny + Pty
    Pz = Pn * nz + Ptz
    vxi += Px * inv_mi
    vyi += Py * inv_mi
    vzi += Pz * inv_mi
    vxj -= Px * inv_mj
    vyj -= Py * inv_mj
    vzj -= Pz * inv_mj
    # n x P = n x P_t: the normal part has no torque
    cx = ny * Ptz - nz * Pty
    cy = nz * Ptx - nx * Ptz
    cz = nx * Pty - ny * Ptx
    # inv_m / (q a) = a / I: the spin change per unit of n x P
    fi = inv_mi / (q * ai)
    fj = inv_mj / (q * aj)
    wxi -= cx * fi
    wyi -= cy * fi
    wzi -= cz * fi
    wxj -= cx * fj
    wyj -= cy * fj
    wzj -= cz * fj
    return vxi, vyi, vzi, wxi, wyi, wzi, vxj, vyj, vzj, wxj, wyj, wzj, Pn, beta
