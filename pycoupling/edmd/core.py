"""The scheduler of the event-driven engine (numba): cells, predictions,
event processing, the drag's velocity updates, sleeping grains.

All state lives in one ``State`` (a numba StructRef with named fields, built
by pycoupling.edmd.engine.Simulation), with the scene's numbers.  Per grain:
position, velocity and spin at the grain's own time ``t``, radius, mass, the
TC bookkeeping, the cell links; per grain too its one queued event
(``ev_*``, in the heap of pycoupling.edmd.queue).  An event names a partner and the partner's
``count`` when it was predicted: a different count now means the event is
stale.

Dimensions.  One code path for disks (2D) and spheres (3D): the field
``dims`` is a tuple of 2 or 3 numbers, so ``is3d`` is a constant of each
compiled version (numba compiles one per tuple length, and LLVM drops the
branches of the other dimension).  In 2D the z arrays are zeros and every z
term adds exact zeros, so that 2D runs are bit for bit those of a 2D-only
engine; the kernels are the 2D ones (pycoupling.edmd.kernels) in 2D and the
3D ones (pycoupling.edmd.kernels3d) in 3D.  z is horizontal and periodic
(span D), gravity along -y, the drag along x.

Times: one global clock in double precision and a local time per grain
(Lubachevsky's lazy update): a grain's state is moved forward only when it
takes part in an event.  Over 1e6 t0 the clock's resolution is 1e-10 t0,
well below t_c = 1e-4 t0, so no re-zeroing of the clock is needed.

Static grains (fixed, or asleep) never move and have no events of their
own; mobile grains predict their contacts with them.  Only the awake mobile
grains are visited at a drag update (``awake``, a list kept as grains fall
asleep and wake), so the cost of a resting bed is its memory, not its time.

Sleeping (edmd.sleep).  A grain is *held* when its load (gravity plus the
drag it would feel at rest, ``load_at``) lies in the cone of the contact
normals of its supports: static grains (or grains falling asleep with it)
within CONTACT_GAP.  Its *barrier* is the energy per unit mass it needs to
climb out of that pocket over either of the two supports that bracket the
load (``pocket``); a grain caged by its static neighbours, which leave it no
free direction, has an infinite barrier.  At a drag update an awake grain
falls asleep when it is held and either slow (speed and rim speed below
sleep_velocity: slow grains holding each other fall asleep together) or
trapped (kinetic energy below sleep_margin times its barrier).  A sleeping
grain is an infinite mass and feels no drag.  It wakes when a hit would give
it, as a free grain, a speed or rim speed of sleep_velocity (so that every
hit that matters is one between free grains, as without sleeping), unless it
lies deeper than wake_depth below the bed surface (there the bed is rigid, as
its fixed bottom is), or when a neighbour that held it wakes (``wake``: a
cascade through the grains that lose their hold).  In 3D the barrier is not
computed (the escape leads over the saddle between two supports): grains
fall asleep only when held and slow.

Static friction (edmd.contacts = 'frictional'; 'smooth', the seed's model, is
the above and the default).  Two changes, both in the lasting contacts:
- *At rest.*  A grain whose supports' normals do not hold its load is held
  when contact forces inside their Coulomb cones (|F_t| <= mu_s F_n, mu_s =
  edmd.static_friction) with no net torque on it balance the load
  (``friction_held``: non-negative least squares over the cones' edges, exact
  in 2D, an inscribed 8-edge cone in 3D).  With no rolling resistance a grain
  on two supports gains from friction only in a wedge that locks
  (mu_s tan(alpha) > 1 for normals +-alpha apart from their bisector); a grain
  with more contacts gains more.
- *In motion.*  The chatter of a lasting contact is elastic and smooth (the TC
  model and edmd.elastic_speed), so a grain slid along its supports without
  friction.  Now the normal impulses of each pair's elastic collisions are
  summed between drag updates (``record_contact``: that is N dt), and at the
  update the pair gets a tangential impulse against its slip at the contact
  point, at most mu_s N dt and at most what stops the slip (``contact_friction``):
  Coulomb's law in impulses every edmd.dt_drag, so that a grain on a tilted
  support rolls, or slips past its friction angle, as the law says
  (tests/test_edmd_friction.py).  Friction drains a chatter's energy, so a
  chatter can stall the clock where the smooth one would not: a grain whose
  elastic collisions come 16 in a row within collapse_interval falls asleep
  when it is slow or its partner is static, and at the next drag update it
  wakes again unless it is held (``stalled``).
- *The contacts' own step* (edmd.contact_steps = n).  The update of the
  lasting contacts (the impulses above, the stalled grains' hold and the sleep
  test: ``contact_update``) comes at every drag update and, for n > 1, at the
  n - 1 times between two of them, every dt_drag / n, without the drag's work.
  How long a woken grain chatters before it can rest again, and how finely
  Coulomb's law acts, follow that step: in 3D the flux of frictional edmd
  depends on it (docs/results.md, 'The lasting contacts' own step').
- *The release* (edmd.release = 'contact_update'; 'at_once' is the cascade
  above).  The sleeping grains on a grain that wakes are not tested at once:
  ``wake`` flags them (``loose``), and at the next contact update, after the
  sleep test, each one wakes unless it is held then.  A support that is
  asleep again by then still holds them, so a grain woken by a weak hit no
  longer wakes the ones above it (docs/results.md, 'Releasing at the contact
  update').
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba.core import types
from numba.experimental import structref

from ..fluid import profile_value, relax_velocity
from ..fluid_column import column_velocity, deposit, drag_at_rest
from .kernels import INF, collide, escape_energy, fall_time, free_pair_time, rise_time, \
    static_pair_time
from .kernels3d import collide3d, free_pair_time_3d, static_pair_time_3d
from .queue import heap_update

# event kinds
EV_NONE, EV_COLL, EV_CELL, EV_LID = 0, 1, 2, 3
# counters (State.cnt)
(C_PAIR, C_STATIC, C_CELL, C_LIDHIT, C_STALE, C_WAKE, C_SLEEP, C_DRAG, C_STATUS,
 C_BAD_I, C_BAD_J, C_LOGN, C_TC, C_SOFT, C_NAWAKE) = range(15)
NC = 15
# status codes
ST_OK, ST_COLLAPSE, ST_OVERLAP, ST_STALL = 0, 1, 2, 3
# State.asleep: awake, asleep, being woken (counts as static for the
# predictions, but holds nobody)
AWAKE, ASLEEP, WAKING = 0, 1, 2
# A support counts for a sleeping grain up to this gap (d): above the 1e-3 d
# that the engine opens in a deposited bed (engine.BED_LIFT)
CONTACT_GAP = 2e-3
# collisions of one grain in a row, each within collapse_interval of the last,
# after which an elastic (TC) sequence counts as a stalled clock
STALL_COLLISIONS = 2000


# The state, one numba structure (a StructRef, passed by reference) with named
# fields: per-grain arrays, the queue, scratch lists, counters and the scene's
# numbers.  Python keeps its own references to the same arrays (engine.py).
GRAIN_FLOATS = (
    "x", "y", "z",         # position at the grain's own time t (z: 3D only)
    "vx", "vy", "vz",      # velocity at t
    "w",                   # spin (its z component in 3D)
    "wx", "wy",            # the spin's x and y components (3D only)
    "t",                   # the grain's own time
    "a", "m", "inv_m",     # radius, mass, inverse mass (0 for a static grain)
    "t_last",              # time of its last collision (TC model)
    "energy",              # scratch: kinetic energy per unit mass (sleep test)
    "ev_t",                # time of its queued event
)
GRAIN_INTS = (
    "fixed", "asleep",     # asleep: AWAKE, ASLEEP or WAKING
    "count",               # changes of the grain's motion (events' validity)
    "short",               # collisions in a row within collapse_interval
    "cx", "cy", "cz", "nxt", "prv",  # cell and its doubly linked list
    "mark",                # scratch flag of the sleep test
    "awake_pos",           # its place in `awake`, or -1
    "ev_kind", "ev_partner", "ev_count",  # its queued event: kind, partner, the
                                          # partner's count when predicted
    "heap", "hpos",        # the queue (pycoupling.edmd.queue)
    "stack",               # scratch list
)
OTHER_ARRAYS = (
    "awake",               # the awake mobile grains (the first cnt[C_NAWAKE])
    "work",                # scratch list, 2 n
    "head",                # first grain of each cell
    "cnt",                 # counters (C_*)
    "acc",                 # [collision virial]
    "log",                 # the first events (time, i, j, kind), for tests
    "nrm",                 # scratch: contact normals of the 3D sleep test
    "fl",                  # [y_s of the fluid profile (re-measured with
                           #  fluid.bed_surface = 'measured'), the bed surface as
                           #  it is now (re-measured at every output: wake_depth)]
    "fb_tab",              # fluid feedback: the profile's table (2, K+1) of
                           #  pycoupling.fluid_column.solve (a dummy without feedback)
    "fb_cells", "fb_ext",  # the drag impulses binned by height since the last
                           #  fluid update (fluid_column.deposit): (2, K) and extras
    "fr_partner", "fr_impulse",  # frictional contacts: per grain, the partners of its
                                 #  lasting collisions since the last drag update and
                                 #  their normal impulses, (n, FRICTION_SLOTS) (dummies
                                 #  (1, 1) with smooth contacts)
    "stalled",             # frictional contacts: per grain, 1 if it fell asleep in a
                           #  stalled chatter since the last drag update (its hold is
                           #  checked there)
    "loose",               # edmd.release = 'contact_update': per grain, 1 if a
                           #  support of it woke since the last contact update (it
                           #  is released there unless held)
    "cone_a", "cone_f", "cone_i", "cone_g",  # scratch of friction_held: the cones'
                           #  columns and cone_residual's work (cone_work)
)
PARAMS = (
    "dims",                # (0.0, 0.0) in 2D, (0.0, 0.0, 0.0) in 3D: see is3d
    "L", "H", "D", "g",    # box width, box height (periodic y) or 0, span (3D), gravity
    "r", "mu", "beta0", "q",  # restitution, friction, max tangential restitution,
                              # inertia factor I = q m a^2
    "tc",                  # TC model: elastic within tc of a grain's last collision
    "elastic_speed",       # elastic (and smooth) below this normal impact speed
    "collapse",            # collapse_interval
    "v_sleep", "sleep_margin", "wake_depth",
    "ymin", "csx", "csy", "csz", "ncx", "ncy", "ncz",  # the cell grid (ncz = 1 in 2D)
    "periodic_y", "has_lid", "lid", "sleep", "logging",
    "profile", "drag_law", "u_star", "kappa", "h0", "delta", "tau",  # the fluid
    "feedback", "fb_n", "fb_dh",  # fluid feedback on; the grid's cells and spacing
    "overlap_tol",
    "frictional", "mu_s",  # edmd.contacts = 'frictional'; its Coulomb coefficient
    "contact_steps",       # edmd.contact_steps: the lasting contacts' updates per drag
                           #  update (advance_to)
    "defer_release",       # edmd.release = 'contact_update' (wake, contact_update)
)
FIELDS = GRAIN_FLOATS + GRAIN_INTS + OTHER_ARRAYS + PARAMS


@structref.register
class StateType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class State(structref.StructRefProxy):
    """The event-driven engine's state (fields: FIELDS, in that order)."""


structref.define_proxy(State, StateType, list(FIELDS))


@numba.njit(cache=True, inline="always")
def is3d(st):
    return len(st.dims) == 3


@numba.njit(cache=True, inline="always")
def n_neighbour_cells(st):
    return 27 if is3d(st) else 9


@numba.njit(cache=True, inline="always")
def is_static(st, i):
    return st.fixed[i] != 0 or st.asleep[i] != AWAKE


@numba.njit(cache=True, inline="always")
def wrap(d, L):
    return d - L * math.floor(d / L + 0.5)


@numba.njit(cache=True, inline="always")
def pos_at(st, i, t):
    """(x, y, z, vx, vy, vz) of grain i at time t, without moving it."""
    if is_static(st, i):
        return st.x[i], st.y[i], st.z[i], 0.0, 0.0, 0.0
    g = st.g
    dt = t - st.t[i]
    z = st.z[i] + st.vz[i] * dt if is3d(st) else 0.0
    return (st.x[i] + st.vx[i] * dt, st.y[i] + st.vy[i] * dt - 0.5 * g * dt * dt, z,
            st.vx[i], st.vy[i] - g * dt, st.vz[i])


@numba.njit(cache=True, inline="always")
def advance(st, i, t):
    if is_static(st, i):
        return
    dt = t - st.t[i]
    if dt != 0.0:
        g = st.g
        st.x[i] += st.vx[i] * dt
        st.y[i] += st.vy[i] * dt - 0.5 * g * dt * dt
        st.vy[i] -= g * dt
        if is3d(st):
            st.z[i] += st.vz[i] * dt
    st.t[i] = t


@numba.njit(cache=True, inline="always")
def separation(st, xi, yi, zi, xj, yj, zj):
    """The periodic image of r_i - r_j (rz = 0 in 2D)."""
    rx = wrap(xi - xj, st.L)
    ry = yi - yj
    if st.periodic_y:
        ry = wrap(ry, st.H)
    rz = wrap(zi - zj, st.D) if is3d(st) else 0.0
    return rx, ry, rz


@numba.njit(cache=True, inline="always")
def distance(rx, ry, rz):
    return math.sqrt(rx * rx + ry * ry + rz * rz)


@numba.njit(cache=True, inline="always")
def rim_speed2(st, i):
    """|a w|^2 of grain i."""
    a2 = st.a[i] * st.a[i]
    w2 = st.w[i] * st.w[i]
    if is3d(st):
        w2 += st.wx[i] * st.wx[i] + st.wy[i] * st.wy[i]
    return a2 * w2


@numba.njit(cache=True, inline="always")
def last_time_above(y, vy, g, level):
    """Last time >= 0 at which y + vy t - g t^2/2 >= level (g > 0); -1 if never."""
    disc = vy * vy - 2.0 * g * (level - y)
    if disc < 0.0:
        return -1.0
    return (vy + math.sqrt(disc)) / g


# -- cells ---------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def cell_index(st, cx, cy, cz):
    return (cz * st.ncy + cy) * st.ncx + cx


@numba.njit(cache=True)
def cell_insert(st, i, cx, cy, cz):
    c = cell_index(st, cx, cy, cz)
    st.cx[i] = cx
    st.cy[i] = cy
    st.cz[i] = cz
    st.prv[i] = -1
    st.nxt[i] = st.head[c]
    if st.head[c] >= 0:
        st.prv[st.head[c]] = i
    st.head[c] = i


@numba.njit(cache=True)
def cell_remove(st, i):
    c = cell_index(st, st.cx[i], st.cy[i], st.cz[i])
    p, n = st.prv[i], st.nxt[i]
    if p >= 0:
        st.nxt[p] = n
    else:
        st.head[c] = n
    if n >= 0:
        st.prv[n] = p


@numba.njit(cache=True, inline="always")
def neighbour_cell(st, i, n):
    """The n-th (0 to 8 in 2D, 0 to 26 in 3D) of the cells around grain i's,
    or -1 for one beyond a non-periodic edge."""
    ncx, ncy = st.ncx, st.ncy
    zz = 0
    m = n
    if is3d(st):
        zz = (st.cz[i] + n // 9 - 1) % st.ncz
        m = n % 9
    yy = st.cy[i] + m // 3 - 1
    if st.periodic_y:
        yy %= ncy
    elif yy < 0 or yy >= ncy:
        return -1
    return (zz * ncy + yy) * ncx + (st.cx[i] + m % 3 - 1) % ncx


@numba.njit(cache=True)
def cell_of(st, x, y, z):
    cx = int(math.floor(x / st.csx))
    cx = min(max(cx, 0), st.ncx - 1)
    cy = int(math.floor((y - st.ymin) / st.csy))
    if st.periodic_y:
        cy = cy % st.ncy
    else:
        cy = min(max(cy, 0), st.ncy - 1)
    cz = 0
    if is3d(st):
        cz = min(max(int(math.floor(z / st.csz)), 0), st.ncz - 1)
    return cx, cy, cz


@numba.njit(cache=True, inline="always")
def cell_time(st, i, x, y, z, vx, vy, vz):
    """Time until grain i, at (x, y, z) with velocity (vx, vy, vz) now, leaves
    its cell, and the direction (0: -x, 1: +x, 2: -y, 3: +y, 4: -z, 5: +z).  The
    bottom and top rows of a bed's grid are open downwards and upwards."""
    g = st.g
    cx, cy = st.cx[i], st.cy[i]
    best = INF
    d = -1
    if vx > 0.0:
        t = ((cx + 1) * st.csx - x) / vx
        best, d = max(t, 0.0), 1
    elif vx < 0.0:
        t = (cx * st.csx - x) / vx
        best, d = max(t, 0.0), 0
    lo = st.ymin + cy * st.csy
    hi = lo + st.csy
    if st.periodic_y or cy < st.ncy - 1:
        t = rise_time(min(y, hi), vy, g, hi)
        if t < best:
            best, d = t, 3
    if st.periodic_y or cy > 0:
        t = fall_time(max(y, lo), vy, g, lo)
        if t < best:
            best, d = t, 2
    if is3d(st):
        cz = st.cz[i]
        if vz > 0.0:
            t = max(((cz + 1) * st.csz - z) / vz, 0.0)
            if t < best:
                best, d = t, 5
        elif vz < 0.0:
            t = max((cz * st.csz - z) / vz, 0.0)
            if t < best:
                best, d = t, 4
    return best, d


# -- predictions -------------------------------------------------------------------
@numba.njit(cache=True)
def set_event(st, i, t, kind, partner, count):
    st.ev_t[i] = t
    st.ev_kind[i] = kind
    st.ev_partner[i] = partner
    st.ev_count[i] = count
    heap_update(st.ev_t, st.heap, st.hpos, i)


@numba.njit(cache=True, inline="always")
def static_time_at(st, xi, yi, zi, vxi, vyi, vzi, ai, k, horizon):
    """Contact time of a mobile grain (position, velocity now and radius ai)
    with static k, searched up to `horizon`."""
    g = st.g
    rx, ry, rz = separation(st, xi, yi, zi, st.x[k], st.y[k], st.z[k])
    sigma = ai + st.a[k]
    if g > 0.0:
        h = last_time_above(yi, vyi, g, st.y[k] - sigma)
        if h < 0.0:
            return INF
        horizon = min(horizon, h)
    # out of reach within the horizon: the gap exceeds the distance flown
    gap = distance(rx, ry, rz) - sigma
    if gap > horizon * (distance(vxi, vyi, vzi) + 0.5 * g * horizon):
        return INF
    if is3d(st):
        return static_pair_time_3d(rx, ry, rz, vxi, vyi, vzi, g, sigma, horizon)
    return static_pair_time(rx, ry, vxi, vyi, g, sigma, horizon)


@numba.njit(cache=True)
def static_time(st, i, k, now, horizon):
    """Contact time of mobile i with static k, searched up to `horizon`."""
    xi, yi, zi, vxi, vyi, vzi = pos_at(st, i, now)
    return static_time_at(st, xi, yi, zi, vxi, vyi, vzi, st.a[i], k, horizon)


@numba.njit(cache=True, inline="always")
def mobile_time_at(st, xi, yi, zi, vxi, vyi, vzi, ai, k, now):
    """Contact time of a mobile grain (position, velocity now and radius ai)
    with mobile k."""
    xk, yk, zk, vxk, vyk, vzk = pos_at(st, k, now)
    rx, ry, rz = separation(st, xi, yi, zi, xk, yk, zk)
    if is3d(st):
        return free_pair_time_3d(rx, ry, rz, vxi - vxk, vyi - vyk, vzi - vzk, ai + st.a[k])
    return free_pair_time(rx, ry, vxi - vxk, vyi - vyk, ai + st.a[k])


@numba.njit(cache=True)
def notify_static(st, i, now):
    """Grain i has just become static: each mobile neighbour k gets the
    contact with i when it comes before k's own queued event."""
    for n in range(n_neighbour_cells(st)):
        c = neighbour_cell(st, i, n)
        if c < 0:
            continue
        k = st.head[c]
        while k >= 0:
            if k != i and not is_static(st, k):
                tk = static_time(st, k, i, now, st.ev_t[k] - now)
                if now + tk < st.ev_t[k]:
                    set_event(st, k, now + tk, EV_COLL, i, st.count[i])
            k = st.nxt[k]


@numba.njit(cache=True)
def predict(st, i, now):
    """Find grain i's earliest event from `now` and queue it.

    A mobile grain holds its own earliest contact, so a neighbour need not be
    told: whichever of the two pops first processes the pair, and the other's
    stale event is re-predicted.  A static grain holds no events (see
    ``notify_static``)."""
    if is_static(st, i):
        set_event(st, i, INF, EV_NONE, -1, 0)
        return
    # grain i's position and velocity now, worked out once for all that follows
    xi, yi, zi, vxi, vyi, vzi = pos_at(st, i, now)
    ai = st.a[i]
    best, d = cell_time(st, i, xi, yi, zi, vxi, vyi, vzi)
    kind = EV_CELL
    partner = d
    if st.has_lid:
        level = st.lid - ai
        if yi < level:
            t = rise_time(yi, vyi, st.g, level)
        else:
            t = 0.0 if vyi > 0.0 else INF
        if t < best:
            best, kind, partner = t, EV_LID, -1
    # mobile neighbours first (a cheap quadratic each), then the static ones with
    # the horizon shrunk to the best time so far (a quartic each, mostly skipped)
    # The cells are those of neighbour_cell, in its order (ties keep the first
    # found), with the wrapped indices worked out once: this is the hottest loop.
    ncx, ncy = st.ncx, st.ncy
    cx, cy = st.cx[i], st.cy[i]
    x_left = cx - 1 if cx > 0 else ncx - 1  # at least 3 cells along x and z
    x_right = cx + 1 if cx < ncx - 1 else 0
    nz = 3 if is3d(st) else 1
    any_static = False
    for static_pass in range(2):
        if static_pass == 1 and not any_static:
            break
        for dz in range(nz):
            zz = 0
            if is3d(st):
                zz = st.cz[i] + dz - 1
                if zz < 0:
                    zz += st.ncz
                elif zz >= st.ncz:
                    zz -= st.ncz
            for dy in range(3):
                yy = cy + dy - 1
                if st.periodic_y:
                    if yy < 0:
                        yy += ncy
                    elif yy >= ncy:
                        yy -= ncy
                elif yy < 0 or yy >= ncy:
                    continue
                row = (zz * ncy + yy) * ncx
                for dx in range(3):
                    k = st.head[row + (x_left if dx == 0 else (cx if dx == 1 else x_right))]
                    while k >= 0:
                        if k != i:
                            if is_static(st, k):
                                any_static = True
                                if static_pass == 1:
                                    t = static_time_at(st, xi, yi, zi, vxi, vyi, vzi, ai,
                                                       k, best)
                                    if t < best:
                                        best, kind, partner = t, EV_COLL, k
                            elif static_pass == 0:
                                t = mobile_time_at(st, xi, yi, zi, vxi, vyi, vzi, ai, k, now)
                                if t < best:
                                    best, kind, partner = t, EV_COLL, k
                        k = st.nxt[k]
    count = st.count[partner] if kind == EV_COLL else 0
    set_event(st, i, now + best, kind, partner, count)


# -- sleeping -------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def fluid_u(st, h):
    """u_f at height h above the fluid's bed surface: the imposed profile, or
    with feedback the fluid column's table (pycoupling.fluid_column)."""
    if st.feedback:
        return column_velocity(h, st.profile, st.u_star, st.kappa, st.h0, st.delta, st.fb_dh,
                               st.fb_n, st.fb_tab)
    return st.u_star * profile_value(h, st.profile, st.kappa, st.h0, st.delta)


@numba.njit(cache=True, inline="always")
def load_at(st, y):
    """Horizontal acceleration of the drag on a grain at rest at height y."""
    u = fluid_u(st, y - st.fl[0])
    if st.drag_law == 0:
        return u / st.tau
    return u * abs(u) / st.tau


@numba.njit(cache=True, inline="always")
def kinetic_per_mass(st, i, vx, vy, vz):
    """Translational plus rotational kinetic energy of grain i per unit mass."""
    return 0.5 * (vx * vx + vy * vy + vz * vz) + 0.5 * st.q * rim_speed2(st, i)


@numba.njit(cache=True, inline="always")
def is_support(st, k, with_marked):
    return st.fixed[k] != 0 or st.asleep[k] == ASLEEP or (with_marked and st.mark[k] != 0)


@numba.njit(cache=True)
def pocket(st, j, now, with_marked, with_friction=True):
    """Whether grain j is held, and its barrier: -1 when its supports (static
    grains, and the marked ones with_marked, within CONTACT_GAP) do not have
    its load in the cone of their normals (and, with_friction, friction does
    not hold it: friction_hold, which gives no barrier); INF when they cage it (their
    normals leave no direction free: no gap of pi between them, so that it
    cannot move while they stay); otherwise the energy per unit mass it
    needs to climb out over either support that brackets the load (>= 0).

    The drag is taken at rest, where it is strongest (a moving grain feels
    less, so the energy E - a.r can only fall): at the support's top for the
    support downstream, at the grain's own height for the one upstream, which
    errs on the side of a lower barrier (u_f grows with height)."""
    if is3d(st):
        return held_3d(st, j, now, with_marked)
    g = st.g
    xj, yj, zj, _, _, _ = pos_at(st, j, now)
    ax = load_at(st, yj)
    phi = math.atan2(g, -ax)  # the direction the supports must push
    best_l, best_r = 10.0, -10.0  # the contacts nearest the load on either side
    far_l, far_r = -10.0, 10.0    # and farthest from it
    kl, kr = -1, -1
    for n in range(n_neighbour_cells(st)):
        c = neighbour_cell(st, j, n)
        if c < 0:
            continue
        k = st.head[c]
        while k >= 0:
            if k != j and is_support(st, k, with_marked):
                xk, yk, zk, _, _, _ = pos_at(st, k, now)
                rx, ry, rz = separation(st, xj, yj, zj, xk, yk, zk)
                if distance(rx, ry, rz) < st.a[j] + st.a[k] + CONTACT_GAP:
                    dphi = math.atan2(ry, rx) - phi
                    if dphi > math.pi:
                        dphi -= 2.0 * math.pi
                    elif dphi <= -math.pi:
                        dphi += 2.0 * math.pi
                    if 0.0 <= dphi < best_l:
                        best_l, kl = dphi, k
                    if best_r < dphi <= 0.0:
                        best_r, kr = dphi, k
                    if dphi >= 0.0:
                        far_l = max(far_l, dphi)
                    if dphi <= 0.0:
                        far_r = min(far_r, dphi)
            k = st.nxt[k]
    if kl < 0 or kr < 0 or best_l - best_r > math.pi:
        if not with_friction:
            return -1.0
        return friction_hold(st, j, now, with_marked, -ax, g)
    if best_l - best_r < math.pi and far_r + 2.0 * math.pi - far_l < math.pi:
        return INF
    barrier = INF
    for side in range(2):
        k = kl if side == 0 else kr
        xk, yk, zk, _, _, _ = pos_at(st, k, now)
        rx, ry, rz = separation(st, xj, yj, zj, xk, yk, zk)
        sigma = st.a[j] + st.a[k]
        axk = load_at(st, yk + sigma) if rx < 0.0 else ax
        barrier = min(barrier, escape_energy(rx, ry, sigma, axk, g))
    return max(barrier, 0.0)


@numba.njit(cache=True)
def held_3d(st, j, now, with_marked):
    """pocket in 3D: 0 when grain j's load lies in the cone of the contact
    normals of its supports, else -1.  By Caratheodory's theorem a direction in
    the cone of the normals is in the cone of three of them (or fewer, a case
    of measure zero): each triple's coefficients come from Cramer's rule."""
    g = st.g
    xj, yj, zj, _, _, _ = pos_at(st, j, now)
    ax = load_at(st, yj)
    norm = math.sqrt(ax * ax + g * g)
    dx, dy = -ax / norm, g / norm  # the direction the supports must push (dz = 0)
    nrm = st.nrm
    m = support_normals(st, j, now, with_marked)
    eps = -1e-12
    for a in range(m):
        for b in range(a + 1, m):
            for e in range(b + 1, m):
                # d = l_a n_a + l_b n_b + l_e n_e; Cramer's rule with triple
                # products: det = a.(b x e), l_a = d.(b x e), l_b = a.(d x e),
                # l_e = a.(b x d), all over det (d has no z component)
                ax_, ay, az = nrm[a, 0], nrm[a, 1], nrm[a, 2]
                bx, by, bz = nrm[b, 0], nrm[b, 1], nrm[b, 2]
                ex, ey, ez = nrm[e, 0], nrm[e, 1], nrm[e, 2]
                cx, cy, cz = by * ez - bz * ey, bz * ex - bx * ez, bx * ey - by * ex
                det = ax_ * cx + ay * cy + az * cz
                if abs(det) < 1e-12:
                    continue
                la = (dx * cx + dy * cy) / det
                lb = (ax_ * dy * ez - ay * dx * ez + az * (dx * ey - dy * ex)) / det
                le = (-ax_ * bz * dy + ay * bz * dx + az * (bx * dy - by * dx)) / det
                if la >= eps and lb >= eps and le >= eps:
                    return 0.0
    if st.frictional:
        return 0.0 if friction_held(st, m, dx, dy) else -1.0
    return -1.0


@numba.njit(cache=True)
def support_normals(st, j, now, with_marked):
    """The unit normals (from the support towards j) of grain j's supports
    within CONTACT_GAP, in st.nrm (cell order); their number."""
    xj, yj, zj, _, _, _ = pos_at(st, j, now)
    nrm = st.nrm
    m = 0
    for n in range(n_neighbour_cells(st)):
        c = neighbour_cell(st, j, n)
        if c < 0:
            continue
        k = st.head[c]
        while k >= 0:
            if k != j and is_support(st, k, with_marked) and m < nrm.shape[0]:
                xk, yk, zk, _, _, _ = pos_at(st, k, now)
                rx, ry, rz = separation(st, xj, yj, zj, xk, yk, zk)
                dist = distance(rx, ry, rz)
                if dist < st.a[j] + st.a[k] + CONTACT_GAP:
                    nrm[m, 0], nrm[m, 1], nrm[m, 2] = rx / dist, ry / dist, rz / dist
                    m += 1
            k = st.nxt[k]
    return m


# -- static friction (edmd.contacts = 'frictional') ------------------------------------
# edges of the polyhedral cone that stands for each contact's circular friction cone
# in 3D, inscribed: its friction coefficient lies between mu_s cos(pi/8) = 0.92 mu_s
# and mu_s, so the test errs on the side of a grain that slides (in 2D the cone's two
# edges are exact)
FRICTION_EDGES = 8
# supports whose normals the sleep test takes (st.nrm's rows)
SUPPORT_SLOTS = 32
# partners of lasting collisions recorded per grain between two drag updates
FRICTION_SLOTS = 6
# a load counts as held when the best forces leave this much of it (unit) unbalanced
HOLD_RESIDUAL = 1e-9
# the edges' directions about the normal, cos and sin of 2 pi p / FRICTION_EDGES
EDGE_ANGLES = np.array([[math.cos(2.0 * math.pi * p / FRICTION_EDGES),
                         math.sin(2.0 * math.pi * p / FRICTION_EDGES)]
                        for p in range(FRICTION_EDGES)])


def cone_work(rows, cols):
    """Scratch for cone_residual with A of shape (rows, cols): floats (x, z,
    the residual, and a row for the caller's b), ints (the passive and banned
    flags and the passive columns' list) and the normal equations' matrix."""
    n = max(rows, cols)
    # the passive set can reach rows + 1 columns, where they are found dependent
    return np.zeros((4, n)), np.zeros((3, n), np.int64), np.zeros((rows + 1, rows + 2))


@numba.njit(cache=True)
def friction_hold(st, j, now, with_marked, dx, dy):
    """pocket's answer for a grain whose supports' normals alone do not hold
    it: 0 (held, no barrier) when friction does (friction_held, the load along
    -(dx, dy)), else -1; always -1 with smooth contacts."""
    if not st.frictional:
        return -1.0
    m = support_normals(st, j, now, with_marked)
    norm = math.sqrt(dx * dx + dy * dy)
    return 0.0 if friction_held(st, m, dx / norm, dy / norm) else -1.0


@numba.njit(cache=True)
def friction_held(st, m, dx, dy):
    """Whether the m contacts with normals st.nrm[:m] can push the grain along
    the unit vector (dx, dy, 0) with forces inside their Coulomb cones
    (|F_t| <= mu_s F_n, F_n >= 0) and no net torque about its centre.

    Each contact's force is a non-negative sum of its cone's edges n + mu_s t
    (2 in 2D, FRICTION_EDGES in 3D); the torque of an edge about the centre is
    -a n x e (its point of action is -a n), so the condition is that (d, 0) lies
    in the cone of the columns (e, n x e) in R^6 (in 2D its z force and x, y
    torques are zeros).  Decided by non-negative least squares: held when the
    residual is below HOLD_RESIDUAL."""
    if m == 0:
        return False
    three = is3d(st)
    nedge = FRICTION_EDGES if three else 2
    mu = st.mu_s
    ncol = m * nedge
    A = st.cone_a[:, :ncol]
    for k in range(m):
        nx, ny, nz = st.nrm[k, 0], st.nrm[k, 1], st.nrm[k, 2]
        # a unit tangent u and w = n x u (in 2D u is n turned by 90 degrees)
        if three and abs(nx) > 0.5:
            ux, uy, uz = -nz, 0.0, nx
        elif three:
            ux, uy, uz = 0.0, nz, -ny
        else:
            ux, uy, uz = -ny, nx, 0.0
        un = math.sqrt(ux * ux + uy * uy + uz * uz)
        ux, uy, uz = ux / un, uy / un, uz / un
        wx, wy, wz = ny * uz - nz * uy, nz * ux - nx * uz, nx * uy - ny * ux
        for p in range(nedge):
            if three:
                cu, cw = EDGE_ANGLES[p, 0], EDGE_ANGLES[p, 1]
            else:
                cu, cw = (1.0, 0.0) if p == 0 else (-1.0, 0.0)
            ex = nx + mu * (cu * ux + cw * wx)
            ey = ny + mu * (cu * uy + cw * wy)
            ez = nz + mu * (cu * uz + cw * wz)
            col = k * nedge + p
            A[0, col], A[1, col], A[2, col] = ex, ey, ez
            A[3, col] = ny * ez - nz * ey
            A[4, col] = nz * ex - nx * ez
            A[5, col] = nx * ey - ny * ex
    b = st.cone_f[3, :6]
    b[:] = 0.0
    b[0], b[1] = dx, dy
    return cone_residual(A, b, st.cone_f, st.cone_i, st.cone_g) <= HOLD_RESIDUAL


@numba.njit(cache=True)
def clear_contacts(st, i):
    for s in range(st.fr_partner.shape[1]):
        st.fr_partner[i, s] = -1
        st.fr_impulse[i, s] = 0.0


@numba.njit(cache=True)
def record_contact(st, i, k, Pn):
    """Add the normal impulse Pn of a lasting collision of i with k to i's
    record of k (a free slot if k has none; when all FRICTION_SLOTS are taken,
    to the slot of least impulse, which then stands for k)."""
    low = 0
    for s in range(st.fr_partner.shape[1]):
        if st.fr_partner[i, s] == k:
            st.fr_impulse[i, s] += Pn
            return
        if st.fr_partner[i, s] < 0 or st.fr_impulse[i, s] < st.fr_impulse[i, low]:
            low = s
            if st.fr_partner[i, s] < 0:
                break
    st.fr_partner[i, low] = k
    st.fr_impulse[i, low] = Pn


@numba.njit(cache=True)
def contact_friction(st, now):
    """Coulomb friction in the lasting contacts, at a drag update: for every
    awake grain and each partner of its lasting (elastic and smooth)
    collisions since the last update, a tangential impulse at the contact
    point against the slip there, as large as stops the slip (the contact
    rolls) but at most mu_s times the normal impulse those collisions passed
    since the last update: the interval's N dt.  Grains no longer in contact
    (beyond CONTACT_GAP) are skipped.  A pair of awake grains is taken once,
    from the lower index.  The normal velocities are untouched and the
    tangential slip only shrinks, so the kinetic energy never rises."""
    changed = st.work  # each grain once (marked; the sleep test's flags are clear here)
    nchanged = 0
    q = st.q
    for m in range(st.cnt[C_NAWAKE]):
        i = st.awake[m]
        moved = False
        for s in range(st.fr_partner.shape[1]):
            k = st.fr_partner[i, s]
            P = st.fr_impulse[i, s]
            st.fr_partner[i, s] = -1
            st.fr_impulse[i, s] = 0.0
            if k < 0 or P <= 0.0 or (k < i and st.asleep[k] == AWAKE and st.fixed[k] == 0):
                continue
            xi, yi, zi, vxi, vyi, vzi = pos_at(st, i, now)
            xk, yk, zk, vxk, vyk, vzk = pos_at(st, k, now)
            rx, ry, rz = separation(st, xi, yi, zi, xk, yk, zk)
            dist = distance(rx, ry, rz)
            if dist >= st.a[i] + st.a[k] + CONTACT_GAP:
                continue
            nx, ny, nz = rx / dist, ry / dist, rz / dist
            ai, ak = st.a[i], st.a[k]
            # slip at the contact: v_i - v_k - (a_i w_i + a_k w_k) x n (the
            # contact point lies at -a_i n from i and at a_k n from k)
            sx = ai * st.wx[i] + ak * st.wx[k]
            sy = ai * st.wy[i] + ak * st.wy[k]
            sz = ai * st.w[i] + ak * st.w[k]
            vx = vxi - vxk - (sy * nz - sz * ny)
            vy = vyi - vyk - (sz * nx - sx * nz)
            vz = vzi - vzk - (sx * ny - sy * nx)
            vn = vx * nx + vy * ny + vz * nz
            vx, vy, vz = vx - vn * nx, vy - vn * ny, vz - vn * nz
            slip = math.sqrt(vx * vx + vy * vy + vz * vz)
            if slip == 0.0:
                continue
            tx, ty, tz = vx / slip, vy / slip, vz / slip
            inv_k = st.inv_m[k]
            j = min(slip / ((1.0 + 1.0 / q) * (st.inv_m[i] + inv_k)), st.mu_s * P)
            if j <= 0.0:
                continue
            advance(st, i, now)
            # -j t on i at -a_i n, +j t on k at a_k n: both turn by j a (n x t) / I
            cx, cy, cz = ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx
            fi = j * st.inv_m[i] / (q * ai)
            st.vx[i] -= j * st.inv_m[i] * tx
            st.vy[i] -= j * st.inv_m[i] * ty
            st.w[i] += fi * cz
            if is3d(st):
                st.vz[i] -= j * st.inv_m[i] * tz
                st.wx[i] += fi * cx
                st.wy[i] += fi * cy
            moved = True
            if inv_k > 0.0:
                advance(st, k, now)
                fk = j * inv_k / (q * ak)
                st.vx[k] += j * inv_k * tx
                st.vy[k] += j * inv_k * ty
                st.w[k] += fk * cz
                if is3d(st):
                    st.vz[k] += j * inv_k * tz
                    st.wx[k] += fk * cx
                    st.wy[k] += fk * cy
                st.count[k] += 1
                if st.mark[k] == 0:
                    st.mark[k] = 1
                    changed[nchanged] = k
                    nchanged += 1
        if moved:
            st.count[i] += 1
            if st.mark[i] == 0:
                st.mark[i] = 1
                changed[nchanged] = i
                nchanged += 1
    for m in range(nchanged):
        st.mark[changed[m]] = 0
        predict(st, changed[m], now)


@numba.njit(cache=True)
def _solve_passive(A, b, idx, npass, z, G):
    """z[idx[:npass]] = the least-squares solution of A[:, idx[:npass]] z = b
    (normal equations, Gaussian elimination with partial pivoting; the systems
    have at most 6 independent columns; G: scratch of at least npass rows and
    npass + 1 columns); False when those columns are dependent."""
    rows = A.shape[0]
    scale = 0.0
    for p in range(npass):
        for q in range(npass):
            acc = 0.0
            for r in range(rows):
                acc += A[r, idx[p]] * A[r, idx[q]]
            G[p, q] = acc
        acc = 0.0
        for r in range(rows):
            acc += A[r, idx[p]] * b[r]
        G[p, npass] = acc
        scale = max(scale, G[p, p])
    for col in range(npass):
        piv = col
        for r in range(col + 1, npass):
            if abs(G[r, col]) > abs(G[piv, col]):
                piv = r
        if abs(G[piv, col]) <= 1e-12 * scale:
            return False
        if piv != col:
            for q in range(npass + 1):
                G[col, q], G[piv, q] = G[piv, q], G[col, q]
        for r in range(col + 1, npass):
            f = G[r, col] / G[col, col]
            for q in range(col, npass + 1):
                G[r, q] -= f * G[col, q]
    for col in range(npass - 1, -1, -1):
        acc = G[col, npass]
        for q in range(col + 1, npass):
            acc -= G[col, q] * z[idx[q]]
        z[idx[col]] = acc / G[col, col]
    return True


@numba.njit(cache=True)
def cone_residual(A, b, fw, iw, G):
    """min |A x - b| over x >= 0: Lawson & Hanson's active-set method for
    non-negative least squares (Solving Least Squares Problems, 1974, ch. 23),
    for the friction test's small systems; fw, iw, G: its scratch (cone_work,
    the hot loops allocate nothing)."""
    rows, n = A.shape
    x = fw[0, :n]
    z = fw[1, :n]
    res = fw[2, :rows]
    passive = iw[0, :n]
    banned = iw[1, :n]  # columns dependent on the passive ones
    idx = iw[2, :n]
    for k in range(n):
        x[k] = 0.0
        z[k] = 0.0
        passive[k] = 0
        banned[k] = 0
    for r in range(rows):
        res[r] = b[r]
    for _ in range(3 * n + 10):
        # the gradient w = A^T (b - A x); the most promising column outside P
        best, t = 1e-12, -1
        for k in range(n):
            if passive[k] != 0 or banned[k] != 0:
                continue
            w = 0.0
            for r in range(rows):
                w += A[r, k] * res[r]
            if w > best:
                best, t = w, k
        if t < 0:
            break
        passive[t] = 1
        while True:
            npass = 0
            for k in range(n):
                z[k] = 0.0
                if passive[k] != 0:
                    idx[npass] = k
                    npass += 1
            if not _solve_passive(A, b, idx, npass, z, G):
                passive[t] = 0
                banned[t] = 1
                break
            alpha = 2.0
            for p in range(npass):
                k = idx[p]
                if z[k] <= 0.0:
                    step = x[k] - z[k]
                    alpha = min(alpha, x[k] / step if step > 0.0 else 0.0)
            if alpha >= 1.0:
                for k in range(n):
                    x[k] = z[k]
                    banned[k] = 0  # a new passive set: dependences change
                break
            for p in range(npass):
                k = idx[p]
                x[k] += alpha * (z[k] - x[k])
                if x[k] <= 1e-15:
                    x[k] = 0.0
                    passive[k] = 0
        for r in range(rows):
            acc = b[r]
            for k in range(n):
                acc -= A[r, k] * x[k]
            res[r] = acc
    acc = 0.0
    for r in range(rows):
        acc += res[r] * res[r]
    return math.sqrt(acc)


@numba.njit(cache=True)
def awake_add(st, i):
    n = st.cnt[C_NAWAKE]
    st.awake[n] = i
    st.awake_pos[i] = n
    st.cnt[C_NAWAKE] = n + 1


@numba.njit(cache=True)
def awake_remove(st, i):
    n = st.cnt[C_NAWAKE] - 1
    k = st.awake_pos[i]
    last = st.awake[n]
    st.awake[k] = last
    st.awake_pos[last] = k
    st.awake_pos[i] = -1
    st.cnt[C_NAWAKE] = n


@numba.njit(cache=True)
def fall_asleep(st, i, now):
    """Grain i (mobile) becomes static where it is at `now`; mobile neighbours
    learn of it."""
    advance(st, i, now)
    st.asleep[i] = ASLEEP
    st.vx[i] = 0.0
    st.vy[i] = 0.0
    st.vz[i] = 0.0
    st.w[i] = 0.0
    st.wx[i] = 0.0
    st.wy[i] = 0.0
    st.inv_m[i] = 0.0
    st.short[i] = 0
    st.count[i] += 1
    st.cnt[C_SLEEP] += 1
    if st.frictional:
        clear_contacts(st, i)
    awake_remove(st, i)
    predict(st, i, now)
    notify_static(st, i, now)


@numba.njit(cache=True, inline="always")
def touching(st, m, k):
    rx, ry, rz = separation(st, st.x[m], st.y[m], st.z[m], st.x[k], st.y[k], st.z[k])
    return distance(rx, ry, rz) < st.a[m] + st.a[k] + CONTACT_GAP


@numba.njit(cache=True)
def wake(st, j, now):
    """Wake the sleeping grain j at `now` (it becomes mobile, at rest), and
    with it every sleeping grain that its supports stop holding; with
    defer_release (edmd.release = 'contact_update') those grains are only
    flagged (loose), and contact_update releases the ones not held then."""
    stack = st.stack
    stack[0] = j
    ns = 1
    st.asleep[j] = WAKING
    while ns > 0:
        ns -= 1
        k = stack[ns]
        st.asleep[k] = AWAKE
        st.inv_m[k] = 1.0 / st.m[k]
        st.t[k] = now
        st.vx[k] = 0.0
        st.vy[k] = 0.0
        st.vz[k] = 0.0
        st.w[k] = 0.0
        st.wx[k] = 0.0
        st.wy[k] = 0.0
        st.count[k] += 1
        st.cnt[C_WAKE] += 1
        if st.frictional:
            clear_contacts(st, k)
        awake_add(st, k)
        predict(st, k, now)
        for n in range(n_neighbour_cells(st)):
            c = neighbour_cell(st, k, n)
            if c < 0:
                continue
            m = st.head[c]
            while m >= 0:
                if st.defer_release:
                    if st.asleep[m] == ASLEEP and touching(st, m, k):
                        st.loose[m] = 1
                elif st.asleep[m] == ASLEEP and touching(st, m, k) and \
                        pocket(st, m, now, False) < 0.0:
                    st.asleep[m] = WAKING
                    stack[ns] = m
                    ns += 1
                m = st.nxt[m]


@numba.njit(cache=True)
def sleep_test(st, now):
    """After a drag update: the awake grains that are held fall asleep, the
    slow ones together (slow grains holding each other), then the trapped.
    Only a barrier > 0 can trap a grain, and only the normals' pocket in 2D
    has one (friction_hold and held_3d give 0 at most), so the trapped are
    sought in 2D alone and without friction's test."""
    vs2 = st.v_sleep * st.v_sleep
    cands = st.work
    ncand = 0
    trapped = st.stack
    ntrap = 0
    for m in range(st.cnt[C_NAWAKE]):
        i = st.awake[m]
        x, y, z, vx, vy, vz = pos_at(st, i, now)
        if vx * vx + vy * vy + vz * vz <= vs2 and rim_speed2(st, i) <= vs2:
            st.mark[i] = 1
            cands[ncand] = i
            ncand += 1
        elif not is3d(st):
            st.energy[i] = kinetic_per_mass(st, i, vx, vy, vz)
            trapped[ntrap] = i
            ntrap += 1
    # the largest set of slow grains held by the static ones and each other:
    # drop the unheld until none is left; after the first pass only the
    # grains beside a dropped one (mark 2) can have lost their hold (a grain
    # held by some supports is held by more), so only they are tested again
    first = True
    again = True
    while again:
        again = False
        for m in range(ncand):
            i = cands[m]
            if st.mark[i] == 0 or (st.mark[i] == 1 and not first):
                continue
            st.mark[i] = 1
            if pocket(st, i, now, True) < 0.0:
                st.mark[i] = 0
                again = True
                for n in range(n_neighbour_cells(st)):
                    c = neighbour_cell(st, i, n)
                    if c < 0:
                        continue
                    k = st.head[c]
                    while k >= 0:
                        if st.mark[k] == 1:
                            st.mark[k] = 2
                        k = st.nxt[k]
        first = False
    for m in range(ncand):
        i = cands[m]
        if st.mark[i] != 0:
            st.mark[i] = 0
            fall_asleep(st, i, now)
    # the trapped ones against the supports as they are now, then all at once
    nsleep = 0
    for m in range(ntrap):
        i = trapped[m]
        b = pocket(st, i, now, False, False)
        if b > 0.0 and st.energy[i] < st.sleep_margin * b:
            trapped[nsleep] = i
            nsleep += 1
    for m in range(nsleep):
        fall_asleep(st, trapped[m], now)


@numba.njit(cache=True)
def initial_sleep(st):
    """At t = 0, every grain that is held falls asleep: in index order (a
    deposited bed's own order, each grain after its supports), repeated until
    nothing changes."""
    changed = True
    while changed:
        changed = False
        for i in range(len(st.x)):
            if is_static(st, i):
                continue
            if pocket(st, i, 0.0, False) >= 0.0:
                fall_asleep(st, i, 0.0)
                changed = True


# -- event processing ---------------------------------------------------------------
@numba.njit(cache=True)
def log_event(st, t, i, j, kind):
    n = st.cnt[C_LOGN]
    if n < st.log.shape[0]:
        st.log[n, 0] = t
        st.log[n, 1] = i
        st.log[n, 2] = j
        st.log[n, 3] = kind
        st.cnt[C_LOGN] = n + 1


@numba.njit(cache=True, inline="always")
def outcome(st, i, j, inv_mj, nx, ny, nz, r, mu, beta0):
    """The rough collision rule on i and j (kernels.collide in 2D, collide3d in
    3D): (vxi, vyi, vzi, wxi, wyi, wi, vxj, vyj, vzj, wxj, wyj, wj, P_n); the
    z velocity and the x, y spins are 0 in 2D."""
    if is3d(st):
        return collide3d(st.vx[i], st.vy[i], st.vz[i], st.wx[i], st.wy[i], st.w[i], st.a[i],
                         st.inv_m[i], st.vx[j], st.vy[j], st.vz[j], st.wx[j], st.wy[j], st.w[j],
                         st.a[j], inv_mj, nx, ny, nz, st.q, r, mu, beta0)[:13]
    vxi, vyi, wi, vxj, vyj, wj, Pn, _ = collide(
        st.vx[i], st.vy[i], st.w[i], st.a[i], st.inv_m[i],
        st.vx[j], st.vy[j], st.w[j], st.a[j], inv_mj, nx, ny, st.q, r, mu, beta0)
    return vxi, vyi, 0.0, 0.0, 0.0, wi, vxj, vyj, 0.0, 0.0, 0.0, wj, Pn


@numba.njit(cache=True)
def process_collision(st, i, j, now):
    advance(st, i, now)
    advance(st, j, now)
    rx, ry, rz = separation(st, st.x[i], st.y[i], st.z[i], st.x[j], st.y[j], st.z[j])
    dist = distance(rx, ry, rz)
    sigma = st.a[i] + st.a[j]
    if dist < sigma - st.overlap_tol:
        st.cnt[C_STATUS] = ST_OVERLAP
        st.cnt[C_BAD_I] = i
        st.cnt[C_BAD_J] = j
        return
    nx, ny, nz = rx / dist, ry / dist, rz / dist
    gn = (st.vx[i] - st.vx[j]) * nx + (st.vy[i] - st.vy[j]) * ny + (st.vz[i] - st.vz[j]) * nz
    r, mu, beta0 = st.r, st.mu, st.beta0
    dti = now - st.t_last[i]
    dtj = INF if is_static(st, j) else now - st.t_last[j]
    lasting = False  # a collision of a lasting contact's chatter
    if st.tc > 0.0 and (dti < st.tc or dtj < st.tc):
        # TC model (Luding & McNamara 1998): elastic and smooth
        r, mu, beta0 = 1.0, 0.0, -1.0
        st.cnt[C_TC] += 1
        lasting = True
    elif -gn < st.elastic_speed:
        # the same, for impacts too gentle to matter (edmd.elastic_speed)
        r, mu, beta0 = 1.0, 0.0, -1.0
        st.cnt[C_SOFT] += 1
        lasting = True
    if st.asleep[j] == ASLEEP:
        # would the hit give j, as a free grain, the speed or rim speed sleep_velocity?
        # (asleep, j is at rest: its velocity and spin are zeros)
        out = outcome(st, i, j, 1.0 / st.m[j], nx, ny, nz, r, mu, beta0)
        vs2 = st.v_sleep * st.v_sleep
        speed2 = out[6] * out[6] + out[7] * out[7] + out[8] * out[8]
        rim2 = st.a[j] * st.a[j] * (out[9] * out[9] + out[10] * out[10] + out[11] * out[11])
        if (speed2 >= vs2 or rim2 >= vs2) and st.y[j] > st.fl[1] - st.wake_depth:
            wake(st, j, now)
    static_j = is_static(st, j)
    # inelastic collapse: a dissipative collision within collapse_interval of the
    # grain's previous one; the bounce gaps (v^2/2g) there near round-off already
    bad = r < 1.0 and (dti < st.collapse or dtj < st.collapse)
    inv_mj = 0.0 if static_j else st.inv_m[j]
    vxi, vyi, vzi, wxi, wyi, wi, vxj, vyj, vzj, wxj, wyj, wj, Pn = outcome(
        st, i, j, inv_mj, nx, ny, nz, r, mu, beta0)
    st.vx[i], st.vy[i], st.w[i] = vxi, vyi, wi
    if is3d(st):
        st.vz[i], st.wx[i], st.wy[i] = vzi, wxi, wyi
    st.acc[0] += dist * Pn
    st.t_last[i] = now
    st.count[i] += 1
    st.short[i] = st.short[i] + 1 if dti < st.collapse else 0
    if static_j:
        st.cnt[C_STATIC] += 1
    else:
        st.vx[j], st.vy[j], st.w[j] = vxj, vyj, wj
        if is3d(st):
            st.vz[j], st.wx[j], st.wy[j] = vzj, wxj, wyj
        st.t_last[j] = now
        st.count[j] += 1
        st.short[j] = st.short[j] + 1 if dtj < st.collapse else 0
        st.cnt[C_PAIR] += 1
    if st.logging:
        log_event(st, now, i, j, EV_COLL)
    if lasting and st.frictional:
        record_contact(st, i, j, Pn)
        if not static_j:
            record_contact(st, j, i, Pn)
    if not bad and st.short[i] >= 16:
        # elastic (TC) collisions of a grain at one instant, over and over: a grain
        # wedged at rest between static grains (asleep, exactly: even with
        # edmd.sleep off, since the clock would stall; hits wake it as any
        # sleeping grain), or a chain of touching grains passing an impulse on
        # (Newton's cradle, finite); past STALL_COLLISIONS in a row the clock has
        # stalled, which is a collapse too
        vs = st.v_sleep
        slow = vxi * vxi + vyi * vyi + vzi * vzi <= vs * vs
        # with frictional contacts also a slow grain with a mobile partner (friction
        # drains the chatter's energy, so that slow grains in lasting contact chatter
        # ever faster) and a fast one between static grains (in a slot between two
        # of them it bounces from one to the other at no time, which a model of
        # lasting contacts must not do); its hold is checked at the next drag update
        if st.g > 0.0 and ((static_j and slow) or (st.frictional and (static_j or slow))):
            fall_asleep(st, i, now)
            if st.frictional:
                st.stalled[i] = 1
            return
        if st.short[i] >= STALL_COLLISIONS:
            st.cnt[C_STATUS] = ST_STALL
            st.cnt[C_BAD_I] = i
            st.cnt[C_BAD_J] = j
            return
    if bad:
        st.cnt[C_STATUS] = ST_COLLAPSE
        st.cnt[C_BAD_I] = i
        st.cnt[C_BAD_J] = j
        return
    predict(st, i, now)
    if not static_j:
        predict(st, j, now)


@numba.njit(cache=True)
def process_cell(st, i, d, now):
    advance(st, i, now)
    cx, cy, cz = st.cx[i], st.cy[i], st.cz[i]
    cell_remove(st, i)
    if d == 1:
        cx += 1
        if cx == st.ncx:
            cx = 0
            st.x[i] -= st.L
    elif d == 0:
        cx -= 1
        if cx < 0:
            cx = st.ncx - 1
            st.x[i] += st.L
    elif d == 3:
        cy += 1
        if cy == st.ncy:
            cy = 0
            st.y[i] -= st.H
    elif d == 2:
        cy -= 1
        if cy < 0:
            cy = st.ncy - 1
            st.y[i] += st.H
    elif d == 5:
        cz += 1
        if cz == st.ncz:
            cz = 0
            st.z[i] -= st.D
    else:
        cz -= 1
        if cz < 0:
            cz = st.ncz - 1
            st.z[i] += st.D
    cell_insert(st, i, cx, cy, cz)
    st.cnt[C_CELL] += 1
    predict(st, i, now)


@numba.njit(cache=True)
def run_until(st, t_stop, max_events):
    """Process events in time order up to t_stop (or max_events of them).
    Returns the number processed; cnt[C_STATUS] says if it stopped on an error."""
    n = 0
    while n < max_events:
        i = st.heap[0]
        now = st.ev_t[i]
        if now > t_stop:
            break
        n += 1
        kind = st.ev_kind[i]
        if kind == EV_COLL:
            j = st.ev_partner[i]
            if st.count[j] != st.ev_count[i]:
                st.cnt[C_STALE] += 1
                predict(st, i, now)
                continue
            process_collision(st, i, j, now)
            if st.cnt[C_STATUS] != ST_OK:
                break
        elif kind == EV_CELL:
            process_cell(st, i, st.ev_partner[i], now)
        elif kind == EV_LID:
            advance(st, i, now)
            st.vy[i] = -st.r * abs(st.vy[i])
            st.count[i] += 1
            st.cnt[C_LIDHIT] += 1
            if st.logging:
                log_event(st, now, i, -1, EV_LID)
            predict(st, i, now)
        else:
            set_event(st, i, INF, EV_NONE, -1, 0)
    return n


@numba.njit(cache=True)
def drag_and_sleep(st, now, dt, apply_drag):
    """At time `now`: the drag's velocity update over the past interval dt
    for every awake grain, exact for the linear law at fixed height
    (pycoupling.fluid.relax_velocity), then (edmd.sleep) the sleep test.
    With feedback the impulses m dv_x go into the fluid column's sums
    (fb_cells, fb_ext) at the grains' heights, and so does the drag at rest
    over dt of every grain held static (asleep or fixed) above the bed."""
    changed = st.work
    nchanged = 0
    if apply_drag:
        for m in range(st.cnt[C_NAWAKE]):
            i = st.awake[m]
            x, y, z, vx, vy, vz = pos_at(st, i, now)
            h = y - st.fl[0]
            u = fluid_u(st, h)
            vnew = relax_velocity(vx, u, dt, st.tau, st.drag_law)
            if st.feedback:
                deposit(h, st.m[i] * (vnew - vx), st.fb_dh, st.fb_n, st.fb_cells, st.fb_ext,
                        False)
            if vnew != vx:
                advance(st, i, now)
                st.vx[i] = vnew
                st.count[i] += 1
                changed[nchanged] = i
                nchanged += 1
        for m in range(nchanged):
            predict(st, changed[m], now)
        if st.feedback:
            for i in range(len(st.x)):
                if st.fixed[i] == 0 and st.asleep[i] == AWAKE:
                    continue
                h = st.y[i] - st.fl[0]
                if h <= 0.0:
                    continue
                u = fluid_u(st, h)
                if u != 0.0:
                    deposit(h, st.m[i] * drag_at_rest(u, st.tau, st.drag_law) * dt, st.fb_dh,
                            st.fb_n, st.fb_cells, st.fb_ext, True)
    st.cnt[C_DRAG] += 1
    contact_update(st, now)


@numba.njit(cache=True)
def contact_update(st, now):
    """The lasting contacts' update, at a drag update and (edmd.contact_steps)
    between them: with frictional contacts Coulomb's impulses of the chatter
    since the last update, and the hold of the grains put to sleep by a
    stalled chatter; then (edmd.sleep) the sleep test; then (defer_release)
    the release of the grains whose supports woke since the last update,
    unless they are held now (those they release wait for the next one)."""
    if st.frictional:
        contact_friction(st, now)
        for i in range(len(st.x)):
            # a grain put to sleep by a stalled chatter wakes unless it is held
            if st.stalled[i] != 0:
                st.stalled[i] = 0
                if st.asleep[i] == ASLEEP and pocket(st, i, now, False) < 0.0:
                    wake(st, i, now)
    if st.sleep and st.g > 0.0:
        sleep_test(st, now)
    if st.defer_release:
        loose = st.work
        nloose = 0
        for i in range(len(st.x)):
            if st.loose[i] != 0:
                st.loose[i] = 0
                loose[nloose] = i
                nloose += 1
        for m in range(nloose):
            i = loose[m]
            if st.asleep[i] == ASLEEP and pocket(st, i, now, False) < 0.0:
                wake(st, i, now)


@numba.njit(cache=True, inline="always")
def contact_time(k, n, dt_drag):
    """The k-th contact update's time with n updates per drag interval: on a
    drag update (k a multiple of n) exactly that update's time (k / n) dt_drag."""
    return (k // n) * dt_drag + (k % n) * (dt_drag / n)


@numba.njit(cache=True)
def advance_to(st, now, t_stop, dt_drag, k_drag, apply_drag, max_events):
    """From `now` to t_stop: events in time order, with the drag update and
    the sleep test at every drag time k dt_drag (k from k_drag on) up to and
    including t_stop, and with edmd.contact_steps n > 1 the lasting contacts'
    update alone (contact_update) at the n - 1 times between two drag
    updates, every dt_drag / n.  Returns (events processed, the time reached,
    the next k_drag); it stops early after max_events or on an error
    (cnt[C_STATUS])."""
    n = 0
    nc = st.contact_steps
    k_c = (k_drag - 1) * nc + 1  # the next contact update (a drag update when k_c % nc == 0)
    substeps = nc > 1 and dt_drag > 0.0
    if substeps:
        while contact_time(k_c, nc, dt_drag) <= now and k_c % nc != 0:
            k_c += 1
    while True:
        t_next = t_stop
        at_drag = False
        at_contacts = False
        if dt_drag > 0.0 and k_drag * dt_drag <= t_stop:
            t_next = k_drag * dt_drag
            at_drag = True
        if substeps and k_c % nc != 0:
            # strictly between two drag updates, so before any drag update due here
            t_c = contact_time(k_c, nc, dt_drag)
            if t_c <= t_next:
                t_next = t_c
                at_drag = False
                at_contacts = True
        n += run_until(st, t_next, max_events - n)
        if n >= max_events or st.cnt[C_STATUS] != ST_OK:
            return n, now, k_drag
        now = t_next
        if at_drag:
            drag_and_sleep(st, now, dt_drag, apply_drag)
            k_drag += 1
            k_c = (k_drag - 1) * nc + 1
        elif at_contacts:
            contact_update(st, now)
            k_c += 1
        if now >= t_stop and not (dt_drag > 0.0 and k_drag * dt_drag <= t_stop):
            return n, now, k_drag


@numba.njit(cache=True)
def find_overlaps(st, tol, now):
    """Number of pairs overlapping by more than tol at time `now`, and the worst."""
    count = 0
    fi, fj = -1, -1
    worst = 0.0
    for i in range(len(st.x)):
        xi, yi, zi, _, _, _ = pos_at(st, i, now)
        for n in range(n_neighbour_cells(st)):
            c = neighbour_cell(st, i, n)
            if c < 0:
                continue
            k = st.head[c]
            while k >= 0:
                if k > i:
                    xk, yk, zk, _, _, _ = pos_at(st, k, now)
                    rx, ry, rz = separation(st, xi, yi, zi, xk, yk, zk)
                    ov = st.a[i] + st.a[k] - distance(rx, ry, rz)
                    if ov > tol:
                        count += 1
                        if ov > worst:
                            worst, fi, fj = ov, i, k
                k = st.nxt[k]
    return count, fi, fj, worst


@numba.njit(cache=True)
def state_at(st, t):
    """(x, y, z, vx, vy, vz) of every grain at time t (z, vz zeros in 2D)."""
    n = len(st.x)
    x = np.empty(n)
    y = np.empty(n)
    z = np.empty(n)
    vx = np.empty(n)
    vy = np.empty(n)
    vz = np.empty(n)
    for i in range(n):
        x[i], y[i], z[i], vx[i], vy[i], vz[i] = pos_at(st, i, t)
    return x, y, z, vx, vy, vz


@numba.njit(cache=True)
def start(st):
    """Cells, the awake list and every mobile grain's first event."""
    for i in range(len(st.x)):
        cx, cy, cz = cell_of(st, st.x[i], st.y[i], st.z[i])
        cell_insert(st, i, cx, cy, cz)
        st.awake_pos[i] = -1
        if st.fixed[i] == 0 and st.asleep[i] == AWAKE:
            awake_add(st, i)
    for i in range(len(st.x)):
        if not is_static(st, i):
            predict(st, i, 0.0)
