"""The 3D kernels of the event-driven engine: Walton's rule for spheres against
its conservation laws and defining relations, its reduction to the 2D rule,
and the 3D contact times against brute-force scans."""
import math

import numpy as np
import pytest

from pycoupling.edmd.kernels import collide, free_pair_time, static_pair_time
from pycoupling.edmd.kernels3d import collide3d, free_pair_time_3d, static_pair_time_3d

# Exact algebra: round-off of some dozens of operations on O(1) numbers, so
# 1e-12 absolute is a generous bound (as in test_edmd_collision.py).
EPS = 1e-12


def _unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _random_pair(rng, fixed_j=False, q=0.4):
    ai, aj = rng.uniform(0.4, 0.6, 2)
    mi, mj = (2 * ai) ** 3, (2 * aj) ** 3
    n = _unit(rng)  # from j to i
    vi, vj = rng.normal(size=3), rng.normal(size=3)
    wi, wj = rng.normal(size=3), rng.normal(size=3)
    if fixed_j:
        vj[:] = 0.0
        wj[:] = 0.0
    gn = (vi - vj) @ n
    if gn > 0:  # make the pair approach
        vi -= 2 * gn * n
    return ai, aj, mi, mj, n, vi, vj, wi, wj


def _collide(ai, aj, inv_mi, inv_mj, n, vi, vj, wi, wj, q, r, mu, beta0):
    out = collide3d(*vi, *wi, ai, inv_mi, *vj, *wj, aj, inv_mj, *n, q, r, mu, beta0)
    return (np.array(out[0:3]), np.array(out[3:6]), np.array(out[6:9]), np.array(out[9:12]),
            out[12], out[13])


def _slip(vi, vj, wi, wj, ai, aj, n):
    """Contact-point velocity of i relative to j, computed from the surface
    velocities v + w x (c - r) at c = r_i - a_i n = r_j + a_j n."""
    g = (vi + np.cross(wi, -ai * n)) - (vj + np.cross(wj, aj * n))
    gn = g @ n
    return gn, g - gn * n


def _angular_momentum(mi, mj, Ii, Ij, ai, aj, n, vi, vj, wi, wj):
    """About the contact point: r_i - c = a_i n, r_j - c = -a_j n."""
    return (mi * np.cross(ai * n, vi) + mj * np.cross(-aj * n, vj) + Ii * wi + Ij * wj)


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("q", [0.4, 0.5])
def test_pair_conserves_momenta_and_sets_relative_velocity(seed, q):
    rng = np.random.default_rng(seed)
    ai, aj, mi, mj, n, vi, vj, wi, wj = _random_pair(rng)
    r, mu, beta0 = rng.uniform(0.5, 1.0), rng.uniform(0.0, 1.0), rng.uniform(-1, 1)
    vi2, wi2, vj2, wj2, Pn, beta = _collide(ai, aj, 1 / mi, 1 / mj, n, vi, vj, wi, wj,
                                            q, r, mu, beta0)
    np.testing.assert_allclose(mi * vi2 + mj * vj2, mi * vi + mj * vj, rtol=0, atol=EPS)
    Ii, Ij = q * mi * ai ** 2, q * mj * aj ** 2
    np.testing.assert_allclose(
        _angular_momentum(mi, mj, Ii, Ij, ai, aj, n, vi2, vj2, wi2, wj2),
        _angular_momentum(mi, mj, Ii, Ij, ai, aj, n, vi, vj, wi, wj), rtol=0, atol=EPS)
    gn, gt = _slip(vi, vj, wi, wj, ai, aj, n)
    gn2, gt2 = _slip(vi2, vj2, wi2, wj2, ai, aj, n)
    assert gn2 == pytest.approx(-r * gn, abs=EPS)
    np.testing.assert_allclose(gt2, -beta * gt, rtol=0, atol=EPS)
    m_eff = 1 / (1 / mi + 1 / mj)
    assert Pn == pytest.approx(-m_eff * (1 + r) * gn, abs=EPS)
    # the spins along n are untouched (the impulse has no torque about n)
    assert wi2 @ n == pytest.approx(wi @ n, abs=EPS)
    assert wj2 @ n == pytest.approx(wj @ n, abs=EPS)
    e = lambda vi, vj, wi, wj: 0.5 * (mi * vi @ vi + mj * vj @ vj + Ii * wi @ wi + Ij * wj @ wj)
    assert e(vi2, vj2, wi2, wj2) <= e(vi, vj, wi, wj) + EPS


def test_sticking_and_sliding_branches():
    """Sticking: beta = beta0 when friction can supply the impulse; sliding:
    the tangential impulse is exactly mu times the normal one (Coulomb)."""
    q, r, mu, beta0 = 0.4, 0.8, 0.5, 0.35
    n = np.array([0.0, 1.0, 0.0])
    zero = np.zeros(3)
    # small slip, along a direction with x and z parts: sticks
    vi = np.array([0.01, -1.0, 0.02])
    *_, beta = _collide(0.5, 0.5, 1.0, 1.0, n, vi, zero, zero, zero, q, r, mu, beta0)
    assert beta == beta0
    # large slip: slides, beta < beta0 and |P_t| = mu P_n
    vi = np.array([2.0, -1.0, -2.5])
    vi2, _, _, _, Pn, beta = _collide(0.5, 0.5, 1.0, 1.0, n, vi, zero, zero, zero,
                                      q, r, mu, beta0)
    assert beta < beta0
    P = (vi2 - vi) * 1.0  # m_i = 1
    Pt = P - (P @ n) * n
    assert P @ n == pytest.approx(Pn, rel=1e-12)
    assert np.linalg.norm(Pt) == pytest.approx(mu * Pn, rel=1e-12)
    # the friction opposes the slip (here the slip is v_i's tangential part)
    slip = vi - (vi @ n) * n
    assert Pt @ slip < 0 and np.linalg.norm(np.cross(Pt, slip)) < 1e-12


@pytest.mark.parametrize("seed", range(20))
def test_against_fixed_grain(seed):
    """A static grain (inverse mass 0) keeps its velocity and spin exactly; the
    mobile grain's angular momentum about the contact point is conserved,
    g_n' = -r g_n, g_t' = -beta g_t and energy never rises."""
    rng = np.random.default_rng(100 + seed)
    ai, aj, mi, mj, n, vi, vj, wi, wj = _random_pair(rng, fixed_j=True)
    q, r, mu, beta0 = 0.4, 0.8, 0.5, 0.35
    vi2, wi2, vj2, wj2, Pn, beta = _collide(ai, aj, 1 / mi, 0.0, n, vi, vj, wi, wj,
                                            q, r, mu, beta0)
    assert np.all(vj2 == 0.0) and np.all(wj2 == 0.0)
    assert Pn == pytest.approx(-mi * (1 + r) * ((vi - vj) @ n), abs=EPS)
    Ii = q * mi * ai ** 2
    ang = lambda v, w: mi * np.cross(ai * n, v) + Ii * w
    np.testing.assert_allclose(ang(vi2, wi2), ang(vi, wi), rtol=0, atol=EPS)
    gn, gt = _slip(vi, vj, wi, wj, ai, aj, n)
    gn2, gt2 = _slip(vi2, vj2, wi2, wj2, ai, aj, n)
    assert gn2 == pytest.approx(-r * gn, abs=EPS)
    np.testing.assert_allclose(gt2, -beta * gt, rtol=0, atol=EPS)
    assert (0.5 * (mi * vi2 @ vi2 + Ii * wi2 @ wi2)
            <= 0.5 * (mi * vi @ vi + Ii * wi @ wi) + EPS)


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("fixed_j", [False, True])
def test_reduces_to_the_2d_rule_in_the_plane(seed, fixed_j):
    """Motion in the x-y plane with spins along z: the 3D rule gives the 2D
    kernel's velocities, spins, P_n and beta to round-off (a few ulp), and
    leaves z velocities and x, y spins exactly zero."""
    rng = np.random.default_rng(200 + seed)
    ai, aj = rng.uniform(0.4, 0.6, 2)
    inv_mi, inv_mj = 1 / (2 * ai) ** 2, (0.0 if fixed_j else 1 / (2 * aj) ** 2)
    phi = rng.uniform(0, 2 * math.pi)
    n = np.array([math.cos(phi), math.sin(phi), 0.0])
    vi = np.array([*rng.normal(size=2), 0.0])
    vj = np.zeros(3) if fixed_j else np.array([*rng.normal(size=2), 0.0])
    wi = np.array([0.0, 0.0, rng.normal()])
    wj = np.zeros(3) if fixed_j else np.array([0.0, 0.0, rng.normal()])
    gn = (vi - vj) @ n
    if gn > 0:
        vi -= 2 * gn * n
    # both branches: mu = 0.05 slides for most draws, mu = 5 sticks
    for mu in (0.05, 5.0):
        q, r, beta0 = 0.5, 0.8, 0.35
        out2 = collide(vi[0], vi[1], wi[2], ai, inv_mi, vj[0], vj[1], wj[2], aj, inv_mj,
                       n[0], n[1], q, r, mu, beta0)
        vi3, wi3, vj3, wj3, Pn, beta = _collide(ai, aj, inv_mi, inv_mj, n, vi, vj, wi, wj,
                                                q, r, mu, beta0)
        as3 = (vi3[0], vi3[1], wi3[2], vj3[0], vj3[1], wj3[2], Pn, beta)
        # a few dozen ulp of O(1) numbers (a small spin is a difference of O(1) ones)
        np.testing.assert_allclose(as3, out2, rtol=1e-14, atol=1e-14)
        assert vi3[2] == 0.0 and vj3[2] == 0.0
        assert np.all(wi3[:2] == 0.0) and np.all(wj3[:2] == 0.0)


def test_head_on_pair_exactly():
    """Equal spheres head-on along z, no spin: i bounces with -r times the
    approach speed split evenly; no tangential impulse."""
    q, r = 0.4, 0.8
    n = np.array([0.0, 0.0, 1.0])
    vi, vj = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])
    zero = np.zeros(3)
    vi2, wi2, vj2, wj2, Pn, beta = _collide(0.5, 0.5, 1.0, 1.0, n, vi, vj, zero, zero,
                                            q, r, 0.5, 0.35)
    np.testing.assert_allclose(vi2, [0.0, 0.0, r], atol=1e-15)
    np.testing.assert_allclose(vj2, [0.0, 0.0, -r], atol=1e-15)
    assert Pn == pytest.approx(0.5 * (1 + r) * 2.0, rel=1e-15)
    assert np.all(wi2 == 0.0) and np.all(wj2 == 0.0)


# -- contact times -----------------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
def test_free_pair_time_3d_is_the_first_touch(seed):
    """At the returned time |r + v t| = sigma; misses (closest approach above
    sigma, or separating) give INF; in the plane it is the 2D kernel exactly."""
    rng = np.random.default_rng(300 + seed)
    hits = 0
    for _ in range(200):
        r = rng.uniform(-3, 3, 3)
        v = rng.normal(size=3) - 0.5 * r  # biased towards the partner: more hits
        s = 1.0
        if r @ r <= s * s:
            continue
        t = free_pair_time_3d(*r, *v, s)
        # closest approach of the straight line, if it lies ahead
        t_min = -(r @ v) / (v @ v)
        d_min = np.linalg.norm(r + max(t_min, 0.0) * v)
        if d_min >= s:
            assert t == math.inf
        else:
            hits += 1
            assert 0.0 < t < t_min
            assert np.linalg.norm(r + t * v) == pytest.approx(s, abs=1e-12)
        assert free_pair_time_3d(r[0], r[1], 0.0, v[0], v[1], 0.0, s) == \
            free_pair_time(r[0], r[1], v[0], v[1], s)
    assert hits > 20  # the sample must exercise the contact branch


def test_static_pair_time_3d_matches_a_fine_scan():
    """The reduced quartic finds the first contact that a brute-force scan of
    |r(t)| over a fine grid finds, to the grid's resolution (as the 2D test)."""
    rng = np.random.default_rng(4)
    found = 0
    T, n = 4.0, 400001
    grid = np.linspace(0.0, T, n)
    for _ in range(400):
        # closer in x and z than the 2D test's: a 3D path misses more often
        r = rng.uniform(-1.5, 1.5, 3) * np.array([1.0, 2.0, 1.0])
        v = rng.uniform(-2, 2, 3)
        s = 1.0
        if r @ r <= s * s:
            continue
        t = static_pair_time_3d(*r, *v, 1.0, s, T)
        dist2 = ((r[0] + v[0] * grid) ** 2 + (r[1] + v[1] * grid - 0.5 * grid ** 2) ** 2
                 + (r[2] + v[2] * grid) ** 2)
        inside = np.nonzero(dist2 <= s * s)[0]
        if len(inside) == 0:
            assert t == math.inf
        else:
            found += 1
            assert t == pytest.approx(grid[inside[0]], abs=2 * T / (n - 1))
    assert found > 30  # the sample must exercise the contact branch


def test_static_pair_time_3d_grazing_and_second_contacts():
    """Cases a scan over random starts rarely meets: a grain thrown up past a
    static one that touches it only on the way down, a miss by a hair in z,
    and the vertical fall (no horizontal velocity) onto a grain below."""
    # thrown straight up at horizontal offset 0.6 in z, starting below the
    # static grain's equator: the first touch is on the way up
    t = static_pair_time_3d(0.0, -2.0, 0.6, 0.0, 3.0, 0.0, 1.0, 1.0, 10.0)
    # vertical distance sqrt(1 - 0.36) = 0.8 when touching: -2 + 3t - t^2/2 = -0.8
    assert t == pytest.approx(3.0 - math.sqrt(9.0 - 2.4), rel=1e-12)
    # passing straight under the top at x = 0, t = 1.5 (y = 0 then), at a miss
    # distance b in z just above sigma: never touches; just below: touches
    assert static_pair_time_3d(-3.0, 0.375, 1.0 + 1e-9, 2.0, 0.5, 0.0, 1.0, 1.0, 10.0) == math.inf
    assert static_pair_time_3d(-3.0, 0.375, 1.0 - 1e-6, 2.0, 0.5, 0.0, 1.0, 1.0, 10.0) < math.inf
    # at rest above a grain at horizontal offset (0.3, 0.4): falls onto it
    t = static_pair_time_3d(0.3, 3.0, 0.4, 0.0, 0.0, 0.0, 1.0, 1.0, 10.0)
    y_touch = math.sqrt(1.0 - 0.25)
    assert t == pytest.approx(math.sqrt(2.0 * (3.0 - y_touch)), rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_static_pair_time_3d_is_invariant_under_rotations_about_y(seed):
    """Gravity singles out y only: turning r and v about y keeps the time, and
    in the x-y plane it is the 2D kernel's (to round-off: X = +-rx is computed
    as rx vx / |vx|)."""
    rng = np.random.default_rng(400 + seed)
    count = 0
    while count < 40:
        r = rng.uniform(-3, 3, 3)
        v = rng.uniform(-2, 2, 3)
        if r @ r <= 1.0:
            continue
        count += 1
        t = static_pair_time_3d(*r, *v, 1.0, 1.0, 4.0)
        a = rng.uniform(0, 2 * math.pi)
        c, s = math.cos(a), math.sin(a)
        rot = lambda u: np.array([c * u[0] + s * u[2], u[1], -s * u[0] + c * u[2]])
        t_rot = static_pair_time_3d(*rot(r), *rot(v), 1.0, 1.0, 4.0)
        if math.isinf(t):
            assert math.isinf(t_rot)
        else:
            assert t_rot == pytest.approx(t, rel=1e-9)
        t3 = static_pair_time_3d(r[0], r[1], 0.0, v[0], v[1], 0.0, 1.0, 1.0, 4.0)
        t2 = static_pair_time(r[0], r[1], v[0], v[1], 1.0, 1.0, 4.0)
        assert (math.isinf(t3) and math.isinf(t2)) or t3 == pytest.approx(t2, rel=1e-9)
