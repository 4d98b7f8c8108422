"""Initial grains: the rough bottom, the deposited bed, a random gas, bed files.

A bed is a ``Bed`` of arrays (x, y, diameter, fixed) in units of d.  Both
engines start from the same bed: the event-driven engine directly, LIGGGHTS
through ``read_data`` of the same positions (pycoupling.liggghts).

Sequential deposition (MODEL.md): each grain falls at a random x until it
touches the pile, then rolls down over the grain it touches, keeping contact,
until it rests on two grains that hold it (its centre between theirs) or it
rolls past the side of its support and falls again.  The deposition runs in
chunks of grains, with a progress bar when asked; a bed whose deposition would
outlast the run's whole wall-clock budget is refused before it starts
(``check_deposition_time``, with the estimate).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from .scene import ResourceError, Scene, SceneError, bidisperse_diameters, grain_count

#: cost of the sequential deposition on one core, measured on this project's
#: 2-core machine (2026) from 20,000 to 100,000 grains in boxes 20 d to 20,000 d
#: wide: about 2.5 us per grain, plus 26-36 ns per pair of grains that share a
#: column (each falling grain scans the grains of its columns); rounded up
DEPOSITION_S_PER_GRAIN = 3e-6
DEPOSITION_S_PER_COLUMN_PAIR = 4e-8
#: grains deposited per call of the compiled kernel (the progress bar's step)
DEPOSITION_CHUNK = 2000


@dataclass(frozen=True)
class Bed:
    """Grains in units of d; a 3D bed has z (in [0, depth), periodic) too."""
    x: np.ndarray
    y: np.ndarray
    diameter: np.ndarray
    fixed: np.ndarray  # bool
    width: float
    z: np.ndarray | None = None
    depth: float | None = None

    @property
    def dimensions(self) -> int:
        return 2 if self.z is None else 3

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def n_mobile(self) -> int:
        return int(np.count_nonzero(~self.fixed))


def sample_diameters(scene: Scene, n: int, rng: np.random.Generator) -> np.ndarray:
    g = scene.grains
    if g.size_distribution == "monodisperse":
        return np.ones(n)
    if g.size_distribution == "polydisperse":
        return rng.uniform(1.0 - g.width, 1.0 + g.width, n)
    small, large = bidisperse_diameters(g.size_ratio, g.large_fraction)
    n_large = int(round(g.large_fraction * n))
    d = np.full(n, small)
    d[rng.choice(n, n_large, replace=False)] = large
    return d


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


def deposition_seconds(scene: Scene) -> float:
    """Estimated wall time of the scene's sequential deposition (0 for other
    bed methods): DEPOSITION_S_PER_GRAIN n + DEPOSITION_S_PER_COLUMN_PAIR
    n^2 / columns, with n the grains (bottom row included) and as many columns
    as the box holds grains side by side."""
    if scene.bed.method != "deposition":
        return 0.0
    n = grain_count(scene)
    d_max = max(scene.grains.largest_diameter, scene.bottom.diameter)
    columns = max(1, int(scene.width / d_max))
    return DEPOSITION_S_PER_GRAIN * n + DEPOSITION_S_PER_COLUMN_PAIR * n * n / columns


def check_deposition_time(scene: Scene) -> None:
    """Refuse a scene whose bed deposition alone would outlast the run's
    wall-clock budget, run.wall_time_limit, with the estimate."""
    estimate = deposition_seconds(scene)
    if estimate > scene.run.wall_time_limit:
        raise ResourceError(
            f"bed.n_grains = {scene.bed.n_grains} in box.width = {scene.width:g} d: depositing "
            f"the bed would take about {_duration(estimate)} (estimated), longer than "
            f"run.wall_time_limit = {scene.run.wall_time_limit:g} s: use a wider box or fewer "
            "grains")


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds / 86400:.3g} days"


def build_bed(scene: Scene, progress: bool = False) -> Bed:
    """The initial grains of a scene, by bed.method, seeded by bed.seed.
    progress: show a progress bar while grains are deposited."""
    check_deposition_time(scene)
    rng = np.random.default_rng(scene.bed.seed)
    if scene.bed.method == "file":
        bed = read_bed(scene.bed.file)
        check_bed(bed, scene)
        return bed
    d = sample_diameters(scene, scene.bed.n_grains, rng)
    if scene.bed.method == "random":
        L = scene.width
        x, y = _random_placement(d, L, L, rng.integers(2 ** 31))
        return Bed(x, y, d, np.zeros(len(d), bool), L)
    if not scene.bottom.enabled:
        raise SceneError("bottom.enabled = false is not allowed with bed.method = "
                         "'deposition': grains are deposited onto the fixed bottom row")
    bx, by, bd = bottom_row(scene, rng)
    drop_x = rng.uniform(0.0, scene.width, len(d))
    side = rng.choice(np.array([-1.0, 1.0]), len(d))
    x, y = deposit(bx, by, bd, d, drop_x, side, scene.width, progress)
    nb = len(bx)
    return Bed(np.concatenate([bx, x]), np.concatenate([by, y]), np.concatenate([bd, d]),
               np.concatenate([np.ones(nb, bool), np.zeros(len(d), bool)]), scene.width)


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


@numba.njit(cache=True)
def _random_placement(d, Lx, Ly, seed):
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


def overlaps(bed: Bed, tolerance: float = 1e-9, height: float = math.inf) -> list[tuple[int, int, float]]:
    """Pairs (i, j, overlap) that overlap by more than tolerance d."""
    out = []
    L = bed.width
    order = np.argsort(bed.x)
    xs = bed.x[order]
    dmax = float(np.max(bed.diameter))
    for a_idx in range(bed.n):
        i = order[a_idx]
        # neighbours in x within dmax, with periodic wrap
        lo = np.searchsorted(xs, xs[a_idx] - dmax - 1e-12)
        hi = np.searchsorted(xs, xs[a_idx] + dmax + 1e-12)
        cand = list(order[lo:hi])
        if xs[a_idx] - dmax < 0:
            cand += list(order[np.searchsorted(xs, xs[a_idx] - dmax + L):])
        if xs[a_idx] + dmax > L:
            cand += list(order[:np.searchsorted(xs, xs[a_idx] + dmax - L)])
        for j in cand:
            if j <= i:
                continue
            dx = bed.x[i] - bed.x[j]
            dx -= L * round(dx / L)
            dy = bed.y[i] - bed.y[j]
            if math.isfinite(height):
                dy -= height * round(dy / height)
            s = 0.5 * (bed.diameter[i] + bed.diameter[j])
            ov = s - math.hypot(dx, dy)
            if ov > tolerance:
                out.append((int(i), int(j), float(ov)))
    return out


def check_bed(bed: Bed, scene: Scene) -> None:
    """A bed given to a scene must fit it: sizes, box and no overlaps."""
    if np.any(bed.diameter <= 0):
        k = int(np.argmin(bed.diameter))
        raise SceneError(f"bed grain {k}: diameter = {bed.diameter[k]} is not allowed: > 0")
    if abs(bed.width - scene.width) > 1e-9:
        raise SceneError(f"bed width = {bed.width} does not match box.width = {scene.width}")
    if np.any((bed.x < 0) | (bed.x >= bed.width)):
        raise SceneError(f"bed grains lie outside [0, {bed.width}) in x")
    ov = overlaps(bed, 1e-9, scene.height if scene.box.periodic_y else math.inf)
    if ov:
        i, j, o = ov[0]
        raise SceneError(f"bed grains {i} and {j} overlap by {o:.3g} d "
                         f"({len(ov)} overlapping pairs): allowed is at most 1e-9 d")


BED_MARGIN = 2.0  # grains whose bottom lies within 2 mean diameters above h_1 are the bed


def bed_surface_height(y: np.ndarray, diameter: np.ndarray, width: float,
                       resolution: float = 0.02) -> float:
    """y_s: where the horizontally averaged solid fraction falls to half its
    bulk value (MODEL.md), in d.

    Order of the computation:

    1. Which grains are the bed.  The solid fraction, averaged over one mean
       diameter (which smooths out the layering), has a dense core: the heights
       where it reaches 3/4 of its maximum.  Going up from the lowest of them,
       the first height where it drops below half the core's median is a
       first estimate h_1 of the surface.  The bed is every grain whose bottom
       lies at most ``BED_MARGIN`` = 2 mean diameters above h_1; grains higher
       up are in transport (saltating or suspended).
    2. The original definition on the bed's grains: the bulk value is the
       median solid fraction over the second quarter of the bed's heights
       [bottom + H/4, bottom + H/2] (H from the lowest grain bottom to the
       highest grain top of the bed), and y_s is the highest height where
       the fraction is still at least half of it.

    Why two steps: the original rule alone took the bulk from the lower half of
    *all* occupied heights.  When grains saltate far above a bed, that band lies
    in the dilute cloud, the "bulk" fraction is nearly zero and y_s came out at
    the top of the highest grain (42 d above the moving grains' mean height in
    the default sweep's sheet flows).  Step 1 needs no such band: the core is
    found from the maximum.  On a bed at rest every grain lies within the
    margin (in deposited beds the highest resting centre is at most 1.73 d
    above y_s, analysis/grain_stats.py), so step 2 then sees all grains and
    gives exactly the original rule's value: the default fixed surface, taken
    from the initial bed, has not moved (tests/test_bed_surface.py).
    """
    y = np.asarray(y, float)
    a = 0.5 * np.asarray(diameter, float)
    d_mean = 2.0 * float(np.mean(a))
    bottom = float(np.min(y - a))
    top = float(np.max(y + a))
    heights = np.arange(bottom, top + resolution, resolution)
    phi = solid_fraction_profile(y, a, width, heights)
    window = max(1, int(round(d_mean / resolution)))
    smooth = np.convolve(phi, np.ones(window) / window, mode="same")
    dense = smooth >= 0.75 * float(smooth.max())
    first = int(np.argmax(dense))
    core = float(np.median(smooth[dense]))
    thin = np.nonzero(smooth[first:] < 0.5 * core)[0]
    h1 = float(heights[first + thin[0]]) if len(thin) else top
    bed = (y - a) <= h1 + BED_MARGIN * d_mean
    top = float(np.max(y[bed] + a[bed]))
    heights = np.arange(bottom, top + resolution, resolution)
    phi = solid_fraction_profile(y[bed], a[bed], width, heights)
    lower = (heights > bottom + 0.25 * (top - bottom)) & (heights < bottom + 0.5 * (top - bottom))
    bulk = float(np.median(phi[lower])) if np.any(lower) else float(np.max(phi))
    above = np.nonzero(phi >= 0.5 * bulk)[0]
    return float(heights[above[-1]]) if len(above) else bottom


@numba.njit(cache=True)
def solid_fraction_profile(y, a, width, heights):
    """Fraction of the line at each height covered by disks (chords / width)."""
    phi = np.zeros(len(heights))
    h0 = heights[0]
    dh = heights[1] - heights[0] if len(heights) > 1 else 1.0
    for i in range(len(y)):
        k0 = max(0, int(math.ceil((y[i] - a[i] - h0) / dh)))
        k1 = min(len(heights) - 1, int(math.floor((y[i] + a[i] - h0) / dh)))
        for k in range(k0, k1 + 1):
            u = heights[k] - y[i]
            c = a[i] * a[i] - u * u
            if c > 0:
                phi[k] += 2.0 * math.sqrt(c)
    return phi / width


# -- bed files ---------------------------------------------------------------
BED_HEADER = "x,y,diameter,fixed"


def write_bed(bed: Bed, path: str | Path) -> Path:
    """Write a bed CSV atomically; the width goes in a comment line."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(f"# width={bed.width!r}\n{BED_HEADER}\n")
        for x, y, d, fx in zip(bed.x, bed.y, bed.diameter, bed.fixed):
            f.write(f"{float(x)!r},{float(y)!r},{float(d)!r},{int(fx)}\n")
    os.replace(tmp, path)
    return path


def read_bed(path: str | Path) -> Bed:
    path = Path(path)
    try:
        with open(path) as f:
            first = f.readline().strip()
            header = f.readline().strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"bed.file = {str(path)!r} cannot be read: "
                         f"{getattr(exc, 'strerror', None) or exc}") from None
    if not first.startswith("# width=") or header != BED_HEADER:
        raise SceneError(f"bed.file = {str(path)!r} is not a bed file (expected '# width=...' "
                         f"and the header {BED_HEADER!r})")
    try:
        width = float(first.split("=", 1)[1])
        data = np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2)
    except ValueError as exc:
        raise SceneError(f"bed.file = {str(path)!r} is not a bed file: {exc}") from None
    if data.shape[1] != 4 or len(data) == 0:
        raise SceneError(f"bed.file = {str(path)!r} is not a bed file: expected rows of "
                         f"{BED_HEADER}")
    return Bed(data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy(), data[:, 3] > 0.5, width)
