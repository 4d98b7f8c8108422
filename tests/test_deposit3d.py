"""3D sequential deposition: exact pockets, no overlaps, every grain held by
the grains placed before it, periodicity in x and z, the bottom layer's
condition, and the overlap finder.  Checks here are brute force (all pairs,
every periodic image), independent of the module's cell grid."""
import math

import numpy as np
import pytest
from scipy.optimize import nnls

from pycoupling.bed import sample_diameters
from pycoupling.bed.deposit3d import (DepositionError, bottom_layer, deposit_bed, deposit_spheres,
                                      overlaps)
from pycoupling.scene import SceneError, load_scene

# Positions come from a few dozen operations on O(1) numbers per arc (and a
# few dozen arcs per grain): round-off is 1e-14 or so; 1e-9 d is the bed
# files' tolerance (pycoupling.bed.check_bed) and is far above it.
TOL = 1e-9


def _gaps(x, y, z, d, width, depth, i):
    """Gaps between grain i and every grain j < i at every periodic image
    shift (sx, sz) in {-1, 0, 1}^2: arrays (j, shift, unit normal from j's
    image to i, gap)."""
    js, shifts, normals, gaps = [], [], [], []
    for sx in (-1, 0, 1):
        for sz in (-1, 0, 1):
            r = np.column_stack([x[i] - (x[:i] + sx * width), y[i] - y[:i],
                                 z[i] - (z[:i] + sz * depth)])
            dist = np.linalg.norm(r, axis=1)
            js.append(np.arange(i))
            shifts.append(np.tile([sx, sz], (i, 1)))
            normals.append(r / dist[:, None])
            gaps.append(dist - 0.5 * (d[i] + d[:i]))
    return (np.concatenate(js), np.concatenate(shifts), np.concatenate(normals),
            np.concatenate(gaps))


def _contacts(x, y, z, d, width, depth, i):
    """(j, shift, normal) of the grains j < i that touch grain i (gap <= TOL)."""
    j, shift, normal, gap = _gaps(x, y, z, d, width, depth, i)
    touch = gap <= TOL
    return j[touch], shift[touch], normal[touch]


def check_held_bed(x, y, z, d, fixed, width, depth):
    """No overlaps beyond TOL; every mobile grain held by earlier grains (the
    vertical in the cone of its contact normals); x, z inside the box.
    Returns how many mobile grains are held through an image across x and
    across z."""
    assert np.all((x >= 0) & (x < width)) and np.all((z >= 0) & (z < depth))
    across = [0, 0]
    for i in range(1, len(x)):
        gap = _gaps(x, y, z, d, width, depth, i)[3]
        assert gap.min() >= -TOL, f"grain {i} overlaps by {-gap.min():.3g} d"
        if fixed[i]:
            continue
        j, shift, normal = _contacts(x, y, z, d, width, depth, i)
        assert len(j) >= 3, f"grain {i} touches {len(j)} earlier grains"
        lam, residual = nnls(normal.T, np.array([0.0, 1.0, 0.0]))
        # e_y = sum lambda_k n_k with lambda_k >= 0, to round-off
        assert residual <= TOL, f"grain {i} is not held: residual {residual:.3g}"
        across[0] += bool(np.any(shift[:, 0] != 0))
        across[1] += bool(np.any(shift[:, 1] != 0))
    return across


def _tetrahedral_pocket(heights=(0.0, 0.0, 0.0)):
    """Three fixed spheres of diameter 1, centres on a circle of radius 1/sqrt(3)
    about (5, 5) in x-z (touching when level), at the given heights."""
    th = np.radians([90.0, 210.0, 330.0])
    rc = 1.0 / math.sqrt(3.0)
    return 5.0 + rc * np.cos(th), np.array(heights, float), 5.0 + rc * np.sin(th), np.ones(3)


def _trilaterate(cx, cy, cz, R):
    """The upper point at distance R from the three centres (closed form)."""
    c = np.column_stack([cx, cy, cz])
    ex = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
    i = ex @ (c[2] - c[0])
    ey = c[2] - c[0] - i * ex
    ey /= np.linalg.norm(ey)
    ez = np.cross(ex, ey)
    dd = np.linalg.norm(c[1] - c[0])
    j = ey @ (c[2] - c[0])
    px = dd / 2.0
    py = (i * i + j * j) / (2.0 * j) - i / j * px
    pz = math.sqrt(R * R - px * px - py * py)
    p1, p2 = c[0] + px * ex + py * ey + pz * ez, c[0] + px * ex + py * ey - pz * ez
    return p1 if p1[1] > p2[1] else p2


@pytest.mark.parametrize("drop", [(5.0, 5.0), (5.15, 5.02), (4.9, 4.88), (5.03, 5.2)])
def test_a_grain_rolls_into_the_tetrahedral_pocket(drop):
    """Dropped anywhere near the middle of three touching spheres of its size,
    a grain lands on one, rolls onto a second and along their circle into the
    pocket: the apex of the regular tetrahedron, height sqrt(2/3), exactly."""
    fx, fy, fz, fd = _tetrahedral_pocket()
    x, y, z = deposit_spheres(fx, fy, fz, fd, [1.0], [drop[0]], [drop[1]], [0.0], 10.0, 10.0)
    np.testing.assert_allclose([x[0], y[0], z[0]], [5.0, math.sqrt(2.0 / 3.0), 5.0],
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("drop", [(5.0, 5.0), (5.2, 4.9), (4.85, 5.1)])
def test_a_tilted_pocket_holds_the_grain_at_the_trilateration_point(drop):
    """Supports at unequal heights: the grain ends touching all three, at the
    point the closed-form trilateration gives."""
    fx, fy, fz, fd = _tetrahedral_pocket((0.0, 0.1, 0.25))
    x, y, z = deposit_spheres(fx, fy, fz, fd, [0.9], [drop[0]], [drop[1]], [0.0], 10.0, 10.0)
    expected = _trilaterate(fx, fy, fz, 0.95)
    np.testing.assert_allclose([x[0], y[0], z[0]], expected, rtol=0, atol=1e-12)
    normals = (expected - np.column_stack([fx, fy, fz])).T / 0.95
    lam, residual = nnls(normals, np.array([0.0, 1.0, 0.0]))
    assert residual < 1e-12 and np.all(lam > 0.1)  # held firmly: not a marginal case


@pytest.mark.parametrize("azimuth", [0.5 * math.pi, 1.5 * math.pi])
def test_a_grain_landing_on_top_of_a_sphere_takes_its_azimuth(azimuth):
    """Downhill is undefined at a sphere's top: the grain leaves it along the
    azimuth it was given.  Dropped on top of a high sphere beside the pocket,
    towards +z it rolls past the sphere's equator (z = 4.4 + 0.65), falls into
    the pocket and rests at its centre; towards -z it falls past everything."""
    fx, fy, fz, fd = _tetrahedral_pocket()
    fx, fy, fz, fd = (np.append(fx, 5.0), np.append(fy, 3.0), np.append(fz, 4.4),
                      np.append(fd, 1.0))
    args = (fx, fy, fz, fd, [0.3], [5.0], [4.4], [azimuth], 10.0, 10.0)
    if azimuth < math.pi:
        x, y, z = deposit_spheres(*args)
        # touching the three pocket spheres (contact distance 0.65, centres 1/sqrt(3) off axis)
        np.testing.assert_allclose([x[0], y[0], z[0]], [5.0, math.sqrt(0.65 ** 2 - 1 / 3), 5.0],
                                   rtol=0, atol=1e-12)
    else:
        with pytest.raises(DepositionError, match="fell through"):
            deposit_spheres(*args)


def test_a_grain_that_misses_every_fixed_sphere_is_an_error():
    fx, fy, fz, fd = _tetrahedral_pocket()
    with pytest.raises(DepositionError, match="grain 0 fell through"):
        deposit_spheres(fx, fy, fz, fd, [1.0], [1.0], [1.0], [0.0], 10.0, 10.0)


def _bed(distribution, n, width, depth, seed=1, bottom_diameter=1.0, roughness=0.5):
    scene = load_scene("saltation-log", [f"grains.size_distribution={distribution}"])
    rng = np.random.default_rng(seed)
    d = sample_diameters(scene, n, rng)
    return deposit_bed(d, width, depth, bottom_diameter, roughness, rng)


@pytest.mark.parametrize("distribution", ["polydisperse", "monodisperse", "bidisperse"])
def test_beds_have_no_overlaps_and_every_grain_is_held(distribution):
    x, y, z, d, fixed = _bed(distribution, 1200, 10.0, 9.0)
    assert fixed.sum() == 10 * 9 and len(x) == 10 * 9 + 1200
    across = check_held_bed(x, y, z, d, fixed, 10.0, 9.0)
    # the periodic boundaries are exercised: grains held through images in x and in z
    assert across[0] > 20 and across[1] > 20
    # several layers: a bed, not a monolayer
    assert np.percentile(y[~fixed], 90) > 5.0


def test_a_span_thinner_than_two_grains_uses_every_image():
    """Span 1.5 d: a grain can touch a grain and its periodic image at once."""
    x, y, z, d, fixed = _bed("polydisperse", 300, 8.0, 1.5, seed=3, bottom_diameter=0.75,
                             roughness=0.3)
    check_held_bed(x, y, z, d, fixed, 8.0, 1.5)
    images = 0
    for i in np.nonzero(~fixed)[0]:
        js = _contacts(x, y, z, d, 8.0, 1.5, i)[0]
        images += len(js) != len(set(js.tolist()))
    assert images > 5  # the thin span's point: grains held by two images of one grain


def test_the_bed_is_a_function_of_the_seed():
    a = _bed("polydisperse", 200, 8.0, 8.0, seed=5)
    b = _bed("polydisperse", 200, 8.0, 8.0, seed=5)
    c = _bed("polydisperse", 200, 8.0, 8.0, seed=6)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a[1], c[1])


def test_the_bottom_condition_keeps_the_smallest_grains_out_of_the_bottom_slab():
    """At the limit of the condition (roughness d_b/2, spacing d_b, smallest
    grain just above 2 sqrt(1/2 + 1/4) - 1 = 0.732 d_b) no grain centre enters
    the slab 0 <= y <= roughness that holds the bottom centres, as the
    condition's argument says."""
    rng = np.random.default_rng(7)
    d = np.full(2000, 0.74)
    x, y, z, dd, fixed = deposit_bed(d, 12.0, 12.0, 1.0, 0.5, rng)
    assert np.all(y[~fixed] > 0.5)
    check_held_bed(x[:600], y[:600], z[:600], dd[:600], fixed[:600], 12.0, 12.0)


def test_the_bottom_layer_is_a_lattice_and_its_condition_is_enforced():
    rng = np.random.default_rng(0)
    x, y, z, d = bottom_layer(10.5, 7.0, 1.0, 0.5, 0.9, rng)
    assert len(x) == 10 * 7 and np.all(d == 1.0)
    assert np.all((y >= 0) & (y <= 0.5))
    np.testing.assert_allclose(np.unique(np.round(x, 9)), (np.arange(10) + 0.5) * 1.05)
    np.testing.assert_allclose(np.unique(np.round(z, 9)), np.arange(7) + 0.5)
    assert overlaps(x, y, z, d, 10.5, 7.0) == []
    # sqrt(0.5 + 0.25) = 0.866 >= (1 + 0.7)/2: a grain of 0.7 d could pass
    with pytest.raises(SceneError, match="bottom.roughness = 0.5"):
        bottom_layer(10.0, 10.0, 1.0, 0.5, 0.7, rng)
    bottom_layer(10.0, 10.0, 1.0, 0.3, 0.7, rng)  # 0.768 < 0.85: allowed
    with pytest.raises(SceneError, match="box.depth = 0.5"):
        bottom_layer(10.0, 0.5, 1.0, 0.3, 0.9, rng)


def test_bad_boxes_are_rejected_before_anything_runs():
    rng = np.random.default_rng(0)
    with pytest.raises(SceneError, match="box.depth = 1.05 is not allowed"):
        deposit_bed(np.full(10, 1.1), 10.0, 1.05, 1.0, 0.3, rng)
    with pytest.raises(SceneError, match="box.width = 1.0 is not allowed"):
        deposit_bed(np.full(10, 1.0), 1.0, 10.0, 1.0, 0.3, rng)
    with pytest.raises(SceneError, match="diameters"):
        deposit_bed(np.array([1.0, -1.0]), 10.0, 10.0, 1.0, 0.3, rng)


def test_overlaps_finds_pairs_across_both_periodic_boundaries():
    # across x: centres 0.99 apart through the boundary; across z: 0.995; a pair
    # overlapping by 5e-10 (within the tolerance) and a pair apart
    x = np.array([0.2, 9.21, 5.0, 5.0, 2.0, 3.0 - 5e-10, 7.0, 8.2])
    y = np.array([1.0, 1.0, 1.0, 1.0, 4.0, 4.0, 6.0, 6.0])
    z = np.array([3.0, 3.0, 0.1, 7.105, 2.0, 2.0, 2.0, 2.0])
    d = np.ones(8)
    ov = overlaps(x, y, z, d, 10.0, 8.0)
    assert [(i, j) for i, j, _ in ov] == [(0, 1), (2, 3)]
    assert ov[0][2] == pytest.approx(0.01, abs=1e-12)
    assert ov[1][2] == pytest.approx(0.005, abs=1e-12)


def test_overlaps_agrees_with_all_pairs_on_a_random_gas():
    rng = np.random.default_rng(2)
    n, L, D = 400, 8.0, 6.0
    x, y, z = rng.uniform(0, L, n), rng.uniform(0, 5, n), rng.uniform(0, D, n)
    d = rng.uniform(0.9, 1.1, n)
    brute = set()
    for i in range(n):
        for j in range(i + 1, n):
            dx = (x[i] - x[j] + L / 2) % L - L / 2
            dz = (z[i] - z[j] + D / 2) % D - D / 2
            if 0.5 * (d[i] + d[j]) - math.sqrt(dx * dx + (y[i] - y[j]) ** 2 + dz * dz) > TOL:
                brute.add((i, j))
    found = {(i, j) for i, j, _ in overlaps(x, y, z, d, L, D)}
    assert found == brute and len(brute) > 100


def test_bulk_solid_fraction_of_equal_spheres_is_the_sequential_deposition_value():
    """Equal spheres deposited this way pack at a solid fraction of about 0.58
    (Visscher and Bolsterli, Nature 239, 504, 1972, and the later uses of
    their rule), well below random close packing (0.64): the bulk of our bed,
    3 to 13 d above the bottom (clear of the bottom's layering and of the
    rough top near 28 d), must give it.  The tolerance 0.01 is the spread of
    the values reported for this rule, not our scatter (1e-3 between seeds)."""
    L = 20.0
    x, y, z, d, fixed = deposit_bed(np.ones(12000), L, L, 1.0, 0.5, np.random.default_rng(0))
    a, yc = 0.5 * d[~fixed], y[~fixed]

    def volume_below(h):  # exact volume of each sphere below height h (spherical caps)
        t = np.clip(h - (yc - a), 0.0, 2.0 * a)
        return float(np.sum(math.pi * t * t * (3.0 * a - t) / 3.0))

    phi = (volume_below(13.0) - volume_below(3.0)) / (L * L * 10.0)
    assert phi == pytest.approx(0.58, abs=0.01)


# -- the path of a grain, step by step ---------------------------------------

def _all_images(x, y, z, width, depth):
    """Centres of every grain at the nine image shifts: (index, centres)."""
    idx, pts = [], []
    for sx in (-1, 0, 1):
        for sz in (-1, 0, 1):
            idx.append(np.arange(len(x)))
            pts.append(np.column_stack([x + sx * width, y, z + sz * depth]))
    return np.concatenate(idx), np.concatenate(pts)


def _forces(p, centres):
    """Normal forces of carriers at p that make the motion tangent to them:
    gravity -e_y plus sum lambda_k n_k orthogonal to every n_k."""
    n = (p - centres) / np.linalg.norm(p - centres, axis=1)[:, None]
    return np.linalg.solve(n @ n.T, n[:, 1])


def _slerp(c, p0, p1, t):
    """Points of the shorter circular arc about c from p0 to p1 (|p0-c| = |p1-c|)."""
    s0, s1 = p0 - c, p1 - c
    r = np.linalg.norm(s0)
    om = math.acos(np.clip(s0 @ s1 / (r * np.linalg.norm(s1)), -1.0, 1.0))
    if om < 1e-12:
        return np.tile(p0, (len(t), 1))
    w0 = np.sin((1 - t) * om) / math.sin(om)
    w1 = np.sin(t * om) / math.sin(om)
    return c + w0[:, None] * s0 + w1[:, None] * s1


def _check_path(path, x, y, z, a_all, a, width, depth):
    """Every step of one grain's path obeys the rule of the module docstring:
    falls are vertical; arcs keep their carriers touching, go downhill, pass
    through no grain, keep the carriers' forces non-negative and end where a
    new grain is touched or a force reaches zero; the end is held by three.
    x, y, z, a_all: the grains placed before it (fixed ones first)."""
    idx, pts = _all_images(x, y, z, width, depth)
    R_all = a + a_all[idx]

    def gaps(p, exclude=()):
        g = np.linalg.norm(pts - p, axis=1) - R_all
        for c in exclude:
            g[np.all(np.isclose(pts, c, rtol=0, atol=1e-12), axis=1)] = np.inf
        return g

    assert path[-1, 0] == 3, "the path ends held by three"
    for k, row in enumerate(path):
        kind = int(row[0])
        p0, p1 = row[1:4], row[4:7]
        slots = [c for c in range(3) if row[7 + 4 * c] >= 0]
        carriers = [row[8 + 4 * c: 11 + 4 * c] for c in slots]
        if k > 0:
            np.testing.assert_array_equal(p0, path[k - 1, 4:7])  # steps join up
            assert p1[1] <= p0[1] + 1e-12, "a step never goes up"
        for c, centre in zip(slots, carriers):  # carriers touch at both ends (a fall: its end)
            R = a + a_all[int(row[7 + 4 * c])]
            assert abs(np.linalg.norm(p1 - centre) - R) < TOL
            if kind != 0:
                assert abs(np.linalg.norm(p0 - centre) - R) < TOL
        if kind == 0:
            assert p0[0] == p1[0] and p0[2] == p1[2]
            top = p0[1] if math.isfinite(p0[1]) else p1[1] + 10.0
            # closest approach of every grain to the vertical segment from top to p1
            h2 = (pts[:, 0] - p1[0]) ** 2 + (pts[:, 2] - p1[2]) ** 2
            dy = np.clip(pts[:, 1], p1[1], top) - pts[:, 1]
            assert np.min(np.sqrt(h2 + dy * dy) - R_all) >= -TOL, "a fall passes through a grain"
            continue
        if kind == 3:
            lam, residual = nnls(((p1 - np.array(carriers)).T / np.linalg.norm(
                p1 - np.array(carriers), axis=1)), np.array([0.0, 1.0, 0.0]))
            assert residual <= TOL
            continue
        C = np.array(carriers)
        if kind == 1:
            centre = C[0]
            # in the vertical plane through the carrier: horizontal offsets parallel
            h0, h1 = (p0 - centre)[[0, 2]], (p1 - centre)[[0, 2]]
            assert abs(h0[0] * h1[1] - h0[1] * h1[0]) < TOL
        else:
            e = (C[1] - C[0]) / np.linalg.norm(C[1] - C[0])
            centre = C[0] + ((p0 - C[0]) @ e) * e  # the circle's centre on the line
            assert abs((p1 - C[0]) @ e - (p0 - C[0]) @ e) < TOL
        t = np.linspace(0.0, 1.0, 41)
        arc = _slerp(centre, p0, p1, t)
        assert np.all(np.diff(arc[:, 1]) <= 1e-12), "an arc goes downhill all the way"
        for q in arc[1:]:
            assert gaps(q, exclude=C).min() >= -TOL, "an arc passes through a grain"
            assert np.all(_forces(q, C) >= -TOL), "a carrier would have to pull"
        touched = gaps(p1, exclude=C).min() <= TOL
        released = np.min(np.abs(_forces(p1, C))) <= TOL
        assert touched or released, "an arc stops only at a new contact or a zero force"


@pytest.mark.parametrize("width,depth,bottom_diameter,traced", [
    (6.0, 6.0, 1.0, list(range(0, 400, 7))),
    (6.0, 1.5, 0.75, list(range(0, 150, 5))),   # a thin span: images carry
])
def test_every_step_of_the_path_obeys_the_rule(width, depth, bottom_diameter, traced):
    """Grains traced one by one through a deposit on the default bottom: each
    step, checked against an independent statement of the rule."""
    rng = np.random.default_rng(11)
    n = max(traced) + 1
    d = rng.uniform(0.9, 1.1, n)
    bx, by, bz, bd = bottom_layer(width, depth, bottom_diameter, 0.3, 0.9, rng)
    drop = (rng.uniform(0, width, n), rng.uniform(0, depth, n), rng.uniform(0, 2 * math.pi, n))
    x, y, z = deposit_spheres(bx, by, bz, bd, d, *drop, width, depth)
    kinds = set()
    for i in traced:
        *_, path = deposit_spheres(bx, by, bz, bd, d[:i + 1], drop[0][:i + 1], drop[1][:i + 1],
                                   drop[2][:i + 1], width, depth, traced=i)
        # the path ends where the grain was placed (the path is in the grain's unwrapped frame)
        end = path[-1, 4:7]
        np.testing.assert_allclose([end[0] % width, end[1], end[2] % depth], [x[i], y[i], z[i]],
                                   rtol=0, atol=1e-12)
        _check_path(path, np.concatenate([bx, x[:i]]), np.concatenate([by, y[:i]]),
                    np.concatenate([bz, z[:i]]), 0.5 * np.concatenate([bd, d[:i]]),
                    0.5 * d[i], width, depth)
        kinds |= set(path[:, 0].astype(int).tolist())
    assert kinds == {0, 1, 2, 3}  # falls, arcs on one and on two carriers, holds
