"""3D beds: a fixed rough bottom layer and sequential deposition of spheres.

Units of MODEL.md (lengths in d).  x is periodic with width L, z periodic with
span D, y up, gravity along -y.  A bed is five plain arrays
(x, y, z, diameter, fixed): the bottom grains first, then the mobile grains in
the order they were deposited.

The bottom (``bottom_layer``).  Fixed spheres of diameter d_b on a lattice of
n_x = floor(L/d_b) by n_z = floor(D/d_b) sites (spacings s_x = L/n_x and
s_z = D/n_z, both >= d_b, so that no two overlap), centres at random heights
in [0, roughness].  No mobile grain falls through if

    sqrt((s_x^2 + s_z^2)/4 + roughness^2) < (d_b + d_min)/2,

d_min being the smallest mobile diameter.  Why: to fall through, a grain's
centre must pass the slab 0 <= y <= roughness that holds the bottom centres.
Wherever it is in that slab, the nearest lattice site lies within half a cell
diagonal horizontally and within the roughness vertically, so the bottom grain
there is closer than sqrt((s_x^2 + s_z^2)/4 + roughness^2): if that is less
than the contact distance (d_b + d_min)/2 the two overlap, so no grain centre
can enter the slab.

Sequential deposition (``deposit_bed``; the 3D rule of Visscher and
Bolsterli, Nature 239, 504, 1972).  Each grain in turn falls vertically at a
random (x, z) until it touches the pile, then moves downhill keeping contact,
as a frictionless sphere moved quasi-statically by gravity, until three
grains hold it; when it rolls off (past a support's equator) it falls again.
At each position the set of contacts that carry it is the one the
Karush-Kuhn-Tucker conditions of the motion pick: the motion d is gravity
(-e_y) plus non-negative normal forces lambda_k n_k of the carrying contacts,
with d tangent to them (d.n_k = 0) and not moving into the others
(d.n_m >= 0); n_k is the unit vector from the support's centre to the grain's.
  - no carrying contact: it falls;
  - one (grain j): it rolls on j's sphere of contact (radius a + a_j) along the
    great circle in the vertical plane, until it touches another grain, or
    lambda_j = n_j.e_y reaches 0 at j's equator;
  - two (j and k): it rolls on the circle where the spheres of contact of j
    and k meet, downhill, until it touches a third grain or lambda_j or
    lambda_k reaches 0 (it then leaves that grain).  Two spheres alone never
    hold a grain: at the lowest point of their circle, both normals lean
    downwards across the line j-k, so balancing gravity would take a pull;
  - three with e_y = sum lambda_k n_k, lambda_k >= 0: held (the vertical
    through its centre passes through the triangle of its three contacts).
Every path is a circular arc; its first contact with another sphere is the
root of a sinusoid, so no time stepping is needed.  Placed grains are kept in
vertical columns of a grid in x and z at least one largest diameter wide, so
each step looks at the columns near the arc only, and periodic images are
visited explicitly (spans as thin as one grain work).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from ..scene import SceneError

MAX_STEPS = 10_000  # arcs and falls for one grain; a real descent takes a few dozen
FELL_THROUGH, NO_REST, TOO_MANY_CONTACTS = 1, 2, 3
FAILURES = {FELL_THROUGH: "fell through the fixed grains (nothing below it)",
            NO_REST: f"found no rest in {MAX_STEPS} steps",
            TOO_MANY_CONTACTS: "touched more grains at once than round-off explains"}


class DepositionError(RuntimeError):
    """Sequential deposition failed for one grain: ``grain`` (its index among
    the deposited grains) and ``reason``."""

    def __init__(self, grain: int, reason: str):
        self.grain = grain
        self.reason = reason
        super().__init__(f"deposition: grain {grain} {reason}")


def bottom_layer(width: float, depth: float, diameter: float, roughness: float,
                 smallest_diameter: float, rng: np.random.Generator):
    """The fixed rough bottom: (x, y, z, diameter) of its spheres, on the
    lattice of the module docstring, heights uniform in [0, roughness].

    Raises SceneError when the lattice does not fit the box or would let a
    grain of diameter smallest_diameter through (the condition above).
    """
    for name, value in (("box.width", width), ("box.depth", depth)):
        if not (math.isfinite(value) and value >= diameter):
            raise SceneError(f"{name} = {value} is not allowed: at least bottom.diameter "
                             f"({diameter:g} d) for the 3D bottom layer")
    nx, nz = int(math.floor(width / diameter)), int(math.floor(depth / diameter))
    sx, sz = width / nx, depth / nz
    reach = math.sqrt(0.25 * (sx * sx + sz * sz) + roughness * roughness)
    if reach >= 0.5 * (diameter + smallest_diameter):
        raise SceneError(
            f"bottom.roughness = {roughness}: with lattice spacings {sx:.4g} x {sz:.4g} d a "
            f"grain of diameter {smallest_diameter:g} d could pass the bottom layer "
            f"(needs sqrt((s_x^2 + s_z^2)/4 + roughness^2) = {reach:.4g} < "
            f"(bottom.diameter + smallest diameter)/2 = "
            f"{0.5 * (diameter + smallest_diameter):.4g})")
    ix, iz = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
    x = (ix.ravel() + 0.5) * sx
    z = (iz.ravel() + 0.5) * sz
    y = rng.uniform(0.0, roughness, nx * nz)
    return x, y, z, np.full(nx * nz, float(diameter))


def deposit_spheres(fixed_x, fixed_y, fixed_z, fixed_diameter, diameters, drop_x, drop_z,
                    azimuth, width: float, depth: float, traced: int = -1):
    """Sequential deposition (module docstring) of spheres of the given
    diameters, in that order, each dropped at (drop_x, drop_z), onto fixed
    spheres; azimuth (radians from x towards z) is the way a grain rolls off
    when it lands exactly on top of a sphere.

    Returns the deposited grains' (x, y, z), x in [0, width), z in [0, depth),
    and, if traced >= 0, the path of deposited grain `traced`: one row per
    step, columns PATH_COLUMNS (a fall, an arc on one or two carriers, the
    final hold on three; the carriers' indices count the fixed spheres first,
    with the centres of the images touched, in the grain's unwrapped frame).
    Raises DepositionError if a grain falls past every fixed sphere.
    """
    f = [np.ascontiguousarray(v, dtype=float) for v in (fixed_x, fixed_y, fixed_z, fixed_diameter)]
    m = [np.ascontiguousarray(v, dtype=float) for v in (diameters, drop_x, drop_z, azimuth)]
    if len(f[0]) == 0:
        raise ValueError("deposition needs at least one fixed sphere")
    for name, v, span in (("fixed_x", f[0], width), ("fixed_z", f[2], depth),
                          ("drop_x", m[1], width), ("drop_z", m[2], depth)):
        if np.any((v < 0.0) | (v >= span)):
            raise ValueError(f"{name} must lie in [0, {span:g}) (the periodic box)")
    x, y, z, failed, why, _, path = _deposit(f[0], f[1], f[2], 0.5 * f[3], 0.5 * m[0], m[1],
                                             m[2], m[3], float(width), float(depth), traced)
    if failed >= 0:
        raise DepositionError(int(failed), FAILURES[int(why)])
    if traced >= 0:
        return x, y, z, path[path[:, 0] >= 0]
    return x, y, z


def deposit_bed(diameters: np.ndarray, width: float, depth: float, bottom_diameter: float,
                roughness: float, rng: np.random.Generator):
    """A 3D bed: the bottom layer (``bottom_layer``) and the grains of the
    given diameters deposited onto it in that order (``deposit_spheres``).

    Order of the draws from rng: the bottom heights, then the drop x, the
    drop z and one azimuth per grain.  Returns (x, y, z, diameter, fixed),
    the bottom first.  Raises SceneError for a box that does not fit the
    grains or a bottom that would let them through.
    """
    d = np.asarray(diameters, float)
    if d.ndim != 1 or len(d) == 0 or not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise SceneError("diameters must be a non-empty list of positive numbers")
    largest = max(float(d.max()), float(bottom_diameter))
    for name, value in (("box.width", width), ("box.depth", depth)):
        if not (math.isfinite(value) and value > largest):
            raise SceneError(f"{name} = {value} is not allowed: greater than the largest "
                             f"grain ({largest:g} d)")
    bx, by, bz, bd = bottom_layer(width, depth, bottom_diameter, roughness, float(d.min()), rng)
    drop_x = rng.uniform(0.0, width, len(d))
    drop_z = rng.uniform(0.0, depth, len(d))
    azimuth = rng.uniform(0.0, 2.0 * math.pi, len(d))
    x, y, z = deposit_spheres(bx, by, bz, bd, d, drop_x, drop_z, azimuth, width, depth)
    nb = len(bx)
    return (np.concatenate([bx, x]), np.concatenate([by, y]), np.concatenate([bz, z]),
            np.concatenate([bd, d]), np.concatenate([np.ones(nb, bool), np.zeros(len(d), bool)]))


def overlaps(x, y, z, diameter, width: float, depth: float,
             tolerance: float = 1e-9, height: float = math.inf) -> list[tuple[int, int, float]]:
    """Pairs (i, j, overlap), i < j, whose spheres overlap by more than
    tolerance d, with x periodic (width) and z periodic (depth); y is periodic
    with period `height` when it is finite (a gas in a periodic cube), else not.

    Each pair is measured at its nearest image: if that one does not overlap,
    no farther one does.
    """
    x, y, z = (np.asarray(v, float) for v in (x, y, z))
    a = 0.5 * np.asarray(diameter, float)
    if len(x) < 2:
        return []
    periodic_y = math.isfinite(height)
    if periodic_y:
        y0 = np.mod(y, height) % height
        tall = height
    else:  # a box taller than twice the extent keeps images apart
        y0 = y - y.min()
        tall = 2.0 * (float(y0.max()) + 4.0 * float(a.max())) + 1.0
    # the second mod maps np.mod's round-off result `width` (for x = -1e-17) to 0
    pts = np.column_stack([np.mod(x, width) % width, y0, np.mod(z, depth) % depth])
    from scipy.spatial import cKDTree  # here: scipy costs most of the package's import time
    tree = cKDTree(pts, boxsize=[width, tall, depth])
    pairs = tree.query_pairs(2.0 * float(a.max()), output_type="ndarray")
    if len(pairs) == 0:
        return []
    i, j = pairs[:, 0], pairs[:, 1]
    dx = x[i] - x[j]
    dx -= width * np.round(dx / width)
    dy = y[i] - y[j]
    if periodic_y:
        dy -= height * np.round(dy / height)
    dz = z[i] - z[j]
    dz -= depth * np.round(dz / depth)
    dist = np.sqrt(dx * dx + dy * dy + dz * dz)
    ov = a[i] + a[j] - dist
    keep = np.nonzero(ov > tolerance)[0]
    order = keep[np.lexsort((j[keep], i[keep]))]
    return [(int(min(i[k], j[k])), int(max(i[k], j[k])), float(ov[k])) for k in order]


# -- the deposition kernel ----------------------------------------------------
# Contacts of the moving grain are kept as (index, image centre): the same grain
# can touch through two periodic images in a thin box.
PATH_COLUMNS = ("kind",  # 0 fall, 1 arc on one carrier, 2 arc on two, 3 held by three
                "x0", "y0", "z0", "x1", "y1", "z1",  # start and end of the step
                "c1", "c1x", "c1y", "c1z", "c2", "c2x", "c2y", "c2z", "c3", "c3x", "c3y", "c3z")
CAP = 8           # contacts held at once (three carry; more only by round-off)
EPS_KKT = 1e-12   # sign tolerance of forces and of d.n (round-off of unit vectors)
ANGLE_TOL = 1e-9  # an inactive contact re-touched within this arc is the one left


@numba.njit(cache=True)
def _wrap(x, L):
    x = x - L * math.floor(x / L)
    return 0.0 if x >= L else x


@numba.njit(cache=True)
def _fall(x, y, z, a, px, py, pz, pr, head, nxt, ncx, ncz, cwx, cwz, L, D, reach,
          cidx, cx, cz, ncon):
    """The highest grain image below (x, y, z) that a vertical fall meets,
    except the current contacts: (index, image x, image z, contact height)."""
    best = -1
    best_y = -math.inf
    best_x = 0.0
    best_z = 0.0
    ux0 = int(math.floor((x - reach) / cwx))
    ux1 = int(math.floor((x + reach) / cwx))
    uz0 = int(math.floor((z - reach) / cwz))
    uz1 = int(math.floor((z + reach) / cwz))
    for ux in range(ux0, ux1 + 1):
        cxl = ux % ncx
        sx = (ux // ncx) * L
        for uz in range(uz0, uz1 + 1):
            czl = uz % ncz
            sz = (uz // ncz) * D
            m = head[cxl * ncz + czl]
            while m >= 0:
                mx = px[m] + sx
                mz = pz[m] + sz
                R = a + pr[m]
                dx = mx - x
                dz = mz - z
                h2 = dx * dx + dz * dz
                if h2 < R * R:
                    yc = py[m] + math.sqrt(R * R - h2)
                    if yc <= y + 1e-12 and yc > best_y:
                        excluded = False
                        for k in range(ncon):
                            if cidx[k] == m and cx[k] == mx and cz[k] == mz:
                                excluded = True
                        if not excluded:
                            best, best_y, best_x, best_z = m, yc, mx, mz
                m = nxt[m]
    return best, best_x, best_z, best_y


@numba.njit(cache=True)
def _carrying(qx, qy, qz, cx, cy, cz, ncon, forbid):
    """The carrying contacts (module docstring) of a grain at q among its
    ncon contacts: (count, k1, k2, k3) with count 3 when held, 0 when it
    falls, -1 if round-off leaves no consistent set.

    Sets are tried from three down to none; the first that meets the
    conditions (to EPS_KKT) is the motion, which is unique.  One or two
    carriers need forces above EPS_KKT: a zero force carries nothing and the
    smaller set moves the same (two level spheres meeting the grain at their
    equators would otherwise hand it back and forth without moving it).  A
    forbidden contact (one whose force just reached zero) may not carry."""
    nxs = np.empty(ncon)
    nys = np.empty(ncon)
    nzs = np.empty(ncon)
    for k in range(ncon):
        ex, ey, ez = qx - cx[k], qy - cy[k], qz - cz[k]
        s = math.sqrt(ex * ex + ey * ey + ez * ez)
        nxs[k], nys[k], nzs[k] = ex / s, ey / s, ez / s
    # three: e_y = sum lambda n (Cramer's rule), all lambda >= 0
    for i in range(ncon):
        for j in range(i + 1, ncon):
            for k in range(j + 1, ncon):
                if forbid[i] or forbid[j] or forbid[k]:
                    continue
                # c_ab = n_a x n_b; lambda_i = (n_j x n_k)_y / det, cyclic
                jkx = nys[j] * nzs[k] - nzs[j] * nys[k]
                jky = nzs[j] * nxs[k] - nxs[j] * nzs[k]
                jkz = nxs[j] * nys[k] - nys[j] * nxs[k]
                det = nxs[i] * jkx + nys[i] * jky + nzs[i] * jkz
                if abs(det) < 1e-12:
                    continue
                kiy = nzs[k] * nxs[i] - nxs[k] * nzs[i]
                ijy = nzs[i] * nxs[j] - nxs[i] * nzs[j]
                li, lj, lk = jky / det, kiy / det, ijy / det
                if li >= -EPS_KKT and lj >= -EPS_KKT and lk >= -EPS_KKT:
                    return 3, i, j, k
    # two: lambda from the 2x2 Gram system, d tangent to both
    for i in range(ncon):
        for j in range(i + 1, ncon):
            if forbid[i] or forbid[j]:
                continue
            # a pair one above the other has a level circle: never carries
            ex, ey, ez = cx[j] - cx[i], cy[j] - cy[i], cz[j] - cz[i]
            if ex * ex + ez * ez < 1e-24 * (ex * ex + ey * ey + ez * ez):
                continue
            c = nxs[i] * nxs[j] + nys[i] * nys[j] + nzs[i] * nzs[j]
            if 1.0 - c * c < 1e-12:
                continue
            li = (nys[i] - c * nys[j]) / (1.0 - c * c)
            lj = (nys[j] - c * nys[i]) / (1.0 - c * c)
            if li <= EPS_KKT or lj <= EPS_KKT:
                continue  # a force of zero carries nothing: the smaller set moves the same
            dx = li * nxs[i] + lj * nxs[j]
            dy = -1.0 + li * nys[i] + lj * nys[j]
            dz = li * nzs[i] + lj * nzs[j]
            ok = True
            for m in range(ncon):
                if m != i and m != j and dx * nxs[m] + dy * nys[m] + dz * nzs[m] < -EPS_KKT:
                    ok = False
            if ok:
                return 2, i, j, -1
    # one: lambda = n.e_y
    for i in range(ncon):
        if forbid[i] or nys[i] <= EPS_KKT:
            continue
        li = nys[i]
        dx, dy, dz = li * nxs[i], -1.0 + li * nys[i], li * nzs[i]
        ok = True
        for m in range(ncon):
            if m != i and dx * nxs[m] + dy * nys[m] + dz * nzs[m] < -EPS_KKT:
                ok = False
        if ok:
            return 1, i, -1, -1
    # none: free fall, away from every contact
    for m in range(ncon):
        if -nys[m] < -EPS_KKT:
            return -1, -1, -1, -1
    return 0, -1, -1, -1


@numba.njit(cache=True)
def _first_touch(Cx, Cy, Cz, rho, ux, uy, uz, vx, vy, vz, phi0, phi_end, a,
                 px, py, pz, pr, head, nxt, ncx, ncz, cwx, cwz, L, D, reach,
                 cidx, cx, cy, cz, ncon, act1, act2):
    """On the arc C + rho (cos phi u + sin phi v), phi0 <= phi <= phi_end, the
    first grain image that the moving grain (radius a) touches.

    For a grain m at centre c (contact distance R), with w = C - c,
        f(phi) = |C + rho s(phi) - c|^2 - R^2 = F0 + 2 rho (A cos phi + B sin phi)
    with F0 = |w|^2 + rho^2 - R^2, A = u.w, B = v.w; f <= 0 (touching) for
    cos(phi - psi) <= kappa = -F0 / (2 rho M), M = |(A, B)|, psi = atan2(B, A),
    entered at phi = psi + acos(kappa) (mod 2 pi).  The carrying contacts are
    on the arc and skipped; the other current contacts are being left, so
    only a later re-entry counts.  Returns (phi, index, x, y, z) or index -1.
    """
    best_phi = phi_end
    best = -1
    bx = 0.0
    by = 0.0
    bz = 0.0
    ux0 = int(math.floor((Cx - reach) / cwx))
    ux1 = int(math.floor((Cx + reach) / cwx))
    uz0 = int(math.floor((Cz - reach) / cwz))
    uz1 = int(math.floor((Cz + reach) / cwz))
    two_pi = 2.0 * math.pi
    for ix in range(ux0, ux1 + 1):
        cxl = ix % ncx
        sx = (ix // ncx) * L
        for iz in range(uz0, uz1 + 1):
            czl = iz % ncz
            sz = (iz // ncz) * D
            m = head[cxl * ncz + czl]
            while m >= 0:
                mx = px[m] + sx
                my = py[m]
                mz = pz[m] + sz
                R = a + pr[m]
                wx, wy, wz = Cx - mx, Cy - my, Cz - mz
                w2 = wx * wx + wy * wy + wz * wz
                lim = rho + R
                if w2 < lim * lim:
                    slot = -1
                    for k in range(ncon):
                        if cidx[k] == m and cx[k] == mx and cz[k] == mz:
                            slot = k
                    if slot < 0 or (slot != act1 and slot != act2):
                        F0 = w2 + rho * rho - R * R
                        A = ux * wx + uy * wy + uz * wz
                        B = vx * wx + vy * wy + vz * wz
                        M = math.sqrt(A * A + B * B)
                        if M > 0.0:
                            kappa = -F0 / (2.0 * rho * M)
                            if -1.0 < kappa < 1.0:
                                psi = math.atan2(B, A)
                                ahead = (psi + math.acos(kappa) - phi0) % two_pi
                                if slot < 0:
                                    # a grain that overlaps (round-off) is touched now
                                    f0 = F0 + 2.0 * rho * (A * math.cos(phi0) + B * math.sin(phi0))
                                    if f0 <= 0.0:
                                        ahead = 0.0
                                elif ahead < ANGLE_TOL:
                                    ahead = two_pi  # the contact being left
                                phi = phi0 + ahead
                                if phi <= best_phi:
                                    best_phi, best = phi, m
                                    bx, by, bz = mx, my, mz
                m = nxt[m]
    return best_phi, best, bx, by, bz


@numba.njit(cache=True)
def _record(path, row, kind, x0, y0, z0, x1, y1, z1, cidx, cx, cy, cz, k1, k2, k3):
    """One step of the traced grain: PATH_COLUMNS."""
    if row >= len(path):
        return
    path[row, 0] = kind
    path[row, 1], path[row, 2], path[row, 3] = x0, y0, z0
    path[row, 4], path[row, 5], path[row, 6] = x1, y1, z1
    path[row, 7:] = -1.0
    col = 7
    for k in (k1, k2, k3):
        if k >= 0:
            path[row, col] = cidx[k]
            path[row, col + 1], path[row, col + 2], path[row, col + 3] = cx[k], cy[k], cz[k]
        col += 4


@numba.njit(cache=True)
def _deposit(bx, by, bz, br, radii, drop_x, drop_z, azimuth, L, D, traced):
    """Sequential deposition (module docstring).  Returns the mobile grains'
    (x, y, z); -1 or the index of the grain that failed, and why (a code of
    FAILURES); counts (steps, round-off fallbacks, falls, most steps for one
    grain); and the path of grain `traced` (rows of PATH_COLUMNS, unused rows
    of kind -1; none if traced < 0)."""
    nb = len(bx)
    n = len(radii)
    total = nb + n
    px = np.empty(total)
    py = np.empty(total)
    pz = np.empty(total)
    pr = np.empty(total)
    px[:nb] = bx
    py[:nb] = by
    pz[:nb] = bz
    pr[:nb] = br
    amax = max(np.max(br), np.max(radii))
    # columns at least one largest diameter wide
    ncx = max(1, int(L / (2.0 * amax)))
    ncz = max(1, int(D / (2.0 * amax)))
    cwx = L / ncx
    cwz = D / ncz
    head = -np.ones(ncx * ncz, np.int64)
    nxt = -np.ones(total, np.int64)
    for m in range(nb):
        cell = min(int(px[m] / cwx), ncx - 1) * ncz + min(int(pz[m] / cwz), ncz - 1)
        nxt[m] = head[cell]
        head[cell] = m
    ox = np.empty(n)
    oy = np.empty(n)
    oz = np.empty(n)
    cidx = np.empty(CAP, np.int64)
    cx = np.empty(CAP)
    cy = np.empty(CAP)
    cz = np.empty(CAP)
    forbid = np.zeros(CAP, np.bool_)
    # steps, round-off fallbacks, falls, most steps for one grain
    stats = np.zeros(4, np.int64)
    path = -np.ones((MAX_STEPS if traced >= 0 else 0, 19))
    row = 0
    for i in range(n):
        a = radii[i]
        reach = a + amax  # largest contact distance of this grain
        qx, qy, qz = drop_x[i], math.inf, drop_z[i]
        ncon = 0
        held = False
        for _step in range(MAX_STEPS):
            count, k1, k2, k3 = _carrying(qx, qy, qz, cx, cy, cz, ncon, forbid)
            stats[0] += 1
            for k in range(ncon):
                forbid[k] = False
            if count == 3:
                if i == traced:
                    _record(path, row, 3, qx, qy, qz, qx, qy, qz, cidx, cx, cy, cz, k1, k2, k3)
                held = True
                break
            if count < 0:
                stats[1] += 1
                # round-off left no consistent set: drop the lowest contact and retry
                low = 0
                for k in range(1, ncon):
                    if cy[k] < cy[low]:
                        low = k
                ncon -= 1
                cidx[low], cx[low], cy[low], cz[low] = cidx[ncon], cx[ncon], cy[ncon], cz[ncon]
                continue
            if count == 0:
                stats[2] += 1
                m, mx, mz, yc = _fall(qx, qy, qz, a, px, py, pz, pr, head, nxt, ncx, ncz,
                                      cwx, cwz, L, D, reach, cidx, cx, cz, ncon)
                if m < 0:
                    return ox, oy, oz, i, FELL_THROUGH, stats, path
                if ncon == CAP:
                    return ox, oy, oz, i, TOO_MANY_CONTACTS, stats, path
                if i == traced:
                    cidx[ncon], cx[ncon], cy[ncon], cz[ncon] = m, mx, py[m], mz  # for the record
                    _record(path, row, 0, qx, qy, qz, qx, yc, qz, cidx, cx, cy, cz, ncon, -1, -1)
                    row += 1
                qy = yc
                # contacts left behind separate; keep those still touching
                keep = 0
                for k in range(ncon):
                    ex, ey, ez = qx - cx[k], qy - cy[k], qz - cz[k]
                    R = a + pr[cidx[k]]
                    if ex * ex + ey * ey + ez * ez <= (R + 1e-9) ** 2:
                        cidx[keep], cx[keep], cy[keep], cz[keep] = cidx[k], cx[k], cy[k], cz[k]
                        keep += 1
                ncon = keep
                cidx[ncon], cx[ncon], cy[ncon], cz[ncon] = m, mx, py[m], mz
                ncon += 1
                continue
            # the arc of the carrying contact(s): centre C, radius rho, unit
            # vectors u (up in its plane) and v, phi from the top, downhill
            j = k1
            Rj = a + pr[cidx[j]]
            drop = -1
            if count == 1:
                Cx, Cy, Cz, rho = cx[j], cy[j], cz[j], Rj
                ux, uy, uz = 0.0, 1.0, 0.0
                hx, hz = qx - Cx, qz - Cz
                h = math.sqrt(hx * hx + hz * hz)
                if h > 1e-12 * Rj:
                    vx, vy, vz = hx / h, 0.0, hz / h
                else:
                    vx, vy, vz = math.cos(azimuth[i]), 0.0, math.sin(azimuth[i])
                phi0 = math.atan2(h, qy - Cy)
                phi_end = max(0.5 * math.pi, phi0)  # the equator: lambda_j = cos(phi) = 0
                drop = j
            else:
                k = k2
                Rk = a + pr[cidx[k]]
                ex, ey, ez = cx[k] - cx[j], cy[k] - cy[j], cz[k] - cz[j]
                Dst = math.sqrt(ex * ex + ey * ey + ez * ez)
                ex, ey, ez = ex / Dst, ey / Dst, ez / Dst
                hj = (Dst * Dst + Rj * Rj - Rk * Rk) / (2.0 * Dst)
                hk = Dst - hj
                rho = math.sqrt(max(Rj * Rj - hj * hj, 0.0))
                Cx, Cy, Cz = cx[j] + hj * ex, cy[j] + hj * ey, cz[j] + hj * ez
                # u: e_y without its part along e
                ux, uy, uz = -ey * ex, 1.0 - ey * ey, -ey * ez
                E = math.sqrt(ux * ux + uy * uy + uz * uz)
                ux, uy, uz = ux / E, uy / E, uz / E
                vx, vy, vz = ey * uz - ez * uy, ez * ux - ex * uz, ex * uy - ey * ux
                sx, sy, sz = qx - Cx, qy - Cy, qz - Cz
                su = sx * ux + sy * uy + sz * uz
                sv = sx * vx + sy * vy + sz * vz
                if sv < 0.0 or (sv == 0.0 and azimuth[i] < math.pi):
                    vx, vy, vz, sv = -vx, -vy, -vz, -sv
                phi0 = math.atan2(sv, su)
                # forces along the arc: lambda (1 - c^2) = P + Q cos(phi)
                c = (rho * rho - hj * hk) / (Rj * Rk)
                Pj = ey * (hj / Rj + c * hk / Rk)
                Qj = rho * E * (1.0 / Rj - c / Rk)
                Pk = -ey * (hk / Rk + c * hj / Rj)
                Qk = rho * E * (1.0 / Rk - c / Rj)
                phi_end = math.pi  # the lowest point (never reached: see docstring)
                for which in range(2):
                    P = Pj if which == 0 else Pk
                    Q = Qj if which == 0 else Qk
                    if Q > 0.0:  # lambda falls as phi grows
                        kap = -P / Q
                        if kap > -1.0:
                            phz = math.acos(min(kap, 1.0))
                            phz = max(phz, phi0)
                            if phz < phi_end:
                                phi_end = phz
                                drop = j if which == 0 else k
            phi, m, mx, my, mz = _first_touch(Cx, Cy, Cz, rho, ux, uy, uz, vx, vy, vz, phi0,
                                              phi_end, a, px, py, pz, pr, head, nxt, ncx, ncz,
                                              cwx, cwz, L, D, reach + rho, cidx, cx, cy, cz,
                                              ncon, k1, k2)
            cp, sp = math.cos(phi), math.sin(phi)
            if i == traced:
                _record(path, row, count, qx, qy, qz, Cx + rho * (cp * ux + sp * vx),
                        Cy + rho * (cp * uy + sp * vy), Cz + rho * (cp * uz + sp * vz),
                        cidx, cx, cy, cz, k1, k2, -1)
                row += 1
            qx = Cx + rho * (cp * ux + sp * vx)
            qy = Cy + rho * (cp * uy + sp * vy)
            qz = Cz + rho * (cp * uz + sp * vz)
            # contacts being left that have separated go; carriers stay
            keep = 0
            for k in range(ncon):
                ex, ey, ez = qx - cx[k], qy - cy[k], qz - cz[k]
                R = a + pr[cidx[k]]
                if k == k1 or k == k2 or ex * ex + ey * ey + ez * ez <= (R + 1e-9) ** 2:
                    cidx[keep], cx[keep], cy[keep], cz[keep] = cidx[k], cx[k], cy[k], cz[k]
                    forbid[keep] = (m < 0 and k == drop)
                    keep += 1
            ncon = keep
            if m >= 0:
                known = False
                for k in range(ncon):
                    if cidx[k] == m and cx[k] == mx and cz[k] == mz:
                        known = True
                if not known:
                    if ncon == CAP:
                        return ox, oy, oz, i, TOO_MANY_CONTACTS, stats, path
                    cidx[ncon], cx[ncon], cy[ncon], cz[ncon] = m, mx, my, mz
                    forbid[ncon] = False
                    ncon += 1
        stats[3] = max(stats[3], _step + 1)
        if not held:
            return ox, oy, oz, i, NO_REST, stats, path
        qx = _wrap(qx, L)
        qz = _wrap(qz, D)
        ox[i], oy[i], oz[i] = qx, qy, qz
        p = nb + i
        px[p], py[p], pz[p], pr[p] = qx, qy, qz, a
        cell = min(int(qx / cwx), ncx - 1) * ncz + min(int(qz / cwz), ncz - 1)
        nxt[p] = head[cell]
        head[cell] = p
    return ox, oy, oz, -1, 0, stats, path
