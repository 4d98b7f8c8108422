"""The rough collision rule of MODEL.md against its conservation laws and
its defining relations g_n' = -r g_n, g_t' = -beta g_t."""
import math

import numpy as np
import pytest

from pycoupling.edmd.kernels import collide

# Everything here is exact algebra: round-off of a few dozen operations on O(1)
# numbers, so 1e-12 absolute is a generous bound.
EPS = 1e-12


def _random_pair(rng, fixed_j=False):
    ai, aj = rng.uniform(0.4, 0.6, 2)
    mi, mj = (2 * ai) ** 2, (2 * aj) ** 2
    phi = rng.uniform(0, 2 * math.pi)
    n = np.array([math.cos(phi), math.sin(phi)])  # from j to i
    vi, vj = rng.normal(size=2), rng.normal(size=2)
    if fixed_j:
        vj[:] = 0.0
    wi, wj = rng.normal(size=2)
    if fixed_j:
        wj = 0.0
    # make the pair approach: g.n < 0
    gn = (vi - vj) @ n
    if gn > 0:
        vi -= 2 * gn * n
    return ai, aj, mi, mj, n, vi, vj, wi, wj


def _slips(vi, vj, wi, wj, ai, aj, n):
    t = np.array([-n[1], n[0]])
    g = vi - vj
    return g @ n, g @ t - (ai * wi + aj * wj)


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("q", [0.5, 0.4])
def test_pair_conserves_momenta_and_sets_relative_velocity(seed, q):
    rng = np.random.default_rng(seed)
    ai, aj, mi, mj, n, vi, vj, wi, wj = _random_pair(rng)
    r, mu, beta0 = rng.uniform(0.5, 1.0), rng.uniform(0.0, 1.0), rng.uniform(-1, 1)
    out = collide(vi[0], vi[1], wi, ai, 1 / mi, vj[0], vj[1], wj, aj, 1 / mj, n[0], n[1],
                  q, r, mu, beta0)
    vi2, vj2 = np.array(out[0:2]), np.array(out[3:5])
    wi2, wj2, beta = out[2], out[5], out[7]
    # linear momentum
    np.testing.assert_allclose(mi * vi + mj * vj, mi * vi2 + mj * vj2, atol=EPS)
    # angular momentum about the contact point c (c = r_j + a_j n, r_i = c + a_i n)
    Ii, Ij = q * mi * ai ** 2, q * mj * aj ** 2

    def ang(vi, vj, wi, wj):
        ri, rj = ai * n, -aj * n  # relative to the contact point
        return (mi * (ri[0] * vi[1] - ri[1] * vi[0]) + mj * (rj[0] * vj[1] - rj[1] * vj[0])
                + Ii * wi + Ij * wj)
    assert ang(vi2, vj2, wi2, wj2) == pytest.approx(ang(vi, vj, wi, wj), abs=EPS)
    gn, gt = _slips(vi, vj, wi, wj, ai, aj, n)
    gn2, gt2 = _slips(vi2, vj2, wi2, wj2, ai, aj, n)
    assert gn2 == pytest.approx(-r * gn, abs=EPS)
    assert gt2 == pytest.approx(-beta * gt, abs=EPS)
    # energy never rises
    e = lambda vi, vj, wi, wj: 0.5 * (mi * vi @ vi + mj * vj @ vj + Ii * wi ** 2 + Ij * wj ** 2)
    assert e(vi2, vj2, wi2, wj2) <= e(vi, vj, wi, wj) + EPS


def test_sticking_and_sliding_branches():
    """Sticking: beta = beta0 when friction can supply the impulse; sliding:
    the tangential impulse is exactly mu times the normal one (Coulomb)."""
    q, r, mu, beta0 = 0.5, 0.8, 0.5, 0.35
    n = (0.0, 1.0)
    # small slip relative to the normal speed: sticks
    out = collide(0.01, -1.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.5, 1.0, *n, q, r, mu, beta0)
    assert out[7] == beta0
    # large slip: slides, beta < beta0 and |P_t| = mu P_n
    vi = np.array([3.0, -1.0])
    out = collide(vi[0], vi[1], 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.5, 1.0, *n, q, r, mu, beta0)
    beta, Pn = out[7], out[6]
    assert beta < beta0
    Pt = (out[0] - vi[0]) * 1.0  # impulse along x = -t direction for n = y: |P_t| = m dv_x
    assert abs(Pt) == pytest.approx(mu * Pn, rel=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_against_fixed_grain(seed):
    """A fixed grain is an infinite mass: it does not move; the mobile grain's
    angular momentum about the contact point is conserved (the impulse acts
    there), g_n' = -r g_n, g_t' = -beta g_t and energy never rises."""
    rng = np.random.default_rng(100 + seed)
    ai, aj, mi, mj, n, vi, vj, wi, wj = _random_pair(rng, fixed_j=True)
    q, r, mu, beta0 = 0.5, 0.8, 0.5, 0.35
    out = collide(vi[0], vi[1], wi, ai, 1 / mi, 0.0, 0.0, 0.0, aj, 0.0, n[0], n[1], q, r, mu,
                  beta0)
    assert out[3:6] == (0.0, 0.0, 0.0)
    vi2, wi2, beta = np.array(out[0:2]), out[2], out[7]
    Ii = q * mi * ai ** 2
    ang = lambda v, w: mi * ai * (n[0] * v[1] - n[1] * v[0]) + Ii * w
    assert ang(vi2, wi2) == pytest.approx(ang(vi, wi), abs=EPS)
    gn, gt = _slips(vi, vj, wi, 0.0, ai, aj, n)
    gn2, gt2 = _slips(vi2, vj, wi2, 0.0, ai, aj, n)
    assert gn2 == pytest.approx(-r * gn, abs=EPS)
    assert gt2 == pytest.approx(-beta * gt, abs=EPS)
    assert 0.5 * (mi * vi2 @ vi2 + Ii * wi2 ** 2) <= 0.5 * (mi * vi @ vi + Ii * wi ** 2) + EPS
