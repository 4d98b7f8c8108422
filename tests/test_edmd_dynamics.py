"""Single grains in the event-driven engine against analytic results, and
the fast engine against the naive reference."""
import math

import numpy as np
import pytest

from pycoupling.bed import Bed
from pycoupling.edmd import core as c
from pycoupling.edmd.engine import Simulation
from pycoupling.edmd.kernels import static_pair_time
from pycoupling.errors import InelasticCollapseError
from pycoupling.fluid import fluid_velocity
from pycoupling.scene import load_scene

from edmd_reference import reference_events


def _scene(*sets):
    # no elastic floor: these tests follow bounces down to vanishing speeds
    base = ["fluid.profile=none", "edmd.sleep=false", "edmd.elastic_speed=0", "box.width=10",
            "grains.mass_model=disk"]
    return load_scene("saltation-log", base + list(sets))


def _bed(x, y, d, fixed, width=10.0):
    return Bed(np.array(x, float), np.array(y, float), np.array(d, float),
               np.array(fixed, bool), width)


def _drop(r, tc, height=2.0):
    scene = _scene(f"grains.restitution={r}", f"edmd.tc={tc}")
    bed = _bed([5.0, 5.0], [0.0, 1.0 + height], [1.0, 1.0], [True, False])
    return Simulation(scene, bed, log_events=5000, velocities=(np.zeros(2), np.zeros(2)))


def test_static_pair_time_matches_a_fine_scan():
    """The quartic solver finds the first contact that a brute-force scan of
    |r(t)| over a fine grid finds, to the grid's resolution."""
    rng = np.random.default_rng(3)
    found = 0
    for _ in range(300):
        rx, ry = rng.uniform(-3, 3, 2)
        vx, vy = rng.uniform(-2, 2, 2)
        s = 1.0
        if rx * rx + ry * ry <= s * s:
            continue
        T = 4.0
        t = static_pair_time(rx, ry, vx, vy, 1.0, s, T)
        grid = np.linspace(0.0, T, 400001)
        dist2 = (rx + vx * grid) ** 2 + (ry + vy * grid - 0.5 * grid ** 2) ** 2
        inside = np.nonzero(dist2 <= s * s)[0]
        if len(inside) == 0:
            assert t == math.inf
        else:
            found += 1
            assert t == pytest.approx(grid[inside[0]], abs=2 * T / 400000)
    assert found > 30  # the sample must exercise the contact branch


@pytest.mark.parametrize("r", [0.9, 0.7])
def test_bounce_heights_fall_by_r_squared(r):
    """A grain dropped onto a fixed grain below it: the flight times between
    bounces fall by r and so the bounce heights (g T^2 / 8) by r^2, to round-off."""
    sim = _drop(r, tc=0.0)
    sim.run_until(6.0)
    times = sim.event_log[:, 0]
    flights = np.diff(times)[:12]
    heights = flights ** 2 / 8.0
    np.testing.assert_allclose(heights[1:] / heights[:-1], r * r, rtol=1e-9)
    # the first impact speed is sqrt(2 g h) for a drop height h = 2
    assert times[0] == pytest.approx(math.sqrt(2 * 2.0), rel=1e-12)


def test_without_tc_the_bouncing_grain_collapses():
    """Without the TC model the bounces accumulate at t* = t1 + T1 / (1 - r):
    the run stops there with the collapse error that names the TC model."""
    sim = _drop(0.5, tc=0.0)
    with pytest.raises(InelasticCollapseError, match="TC model"):
        sim.run_until(10.0)


def test_with_tc_the_sequence_no_longer_collapses():
    """With the TC model, collisions closer than t_c are elastic: the flight
    time stops shrinking once it is below t_c, and the run goes on."""
    tc = 1e-3
    sim = _drop(0.5, tc=tc)
    sim.run_until(8.0, max_events=4000)  # the bounces accumulate at t* = 6
    flights = np.diff(sim.event_log[:, 0])
    late = flights[-100:]
    assert np.all(late < tc)
    # elastic from then on: the flight time is constant (energy conserved) to round-off
    np.testing.assert_allclose(late, late[0], rtol=1e-6)
    assert late[0] > 0.5 * tc * 0.5  # it stopped shrinking near t_c (within a factor r), not at zero


@pytest.mark.parametrize("profile", ["log", "parabolic"])
@pytest.mark.parametrize("law", ["linear", "quadratic"])
def test_held_grain_reaches_fluid_velocity(profile, law):
    """Without gravity a grain stays at its height h; under the drag its
    velocity follows the exact solution at fixed u_f(h) (the updates are exact
    over each interval, so their composition is exact) and reaches u_f(h)."""
    h = 3.0
    scene = _scene(f"fluid.profile={profile}", f"fluid.drag_law={law}", "fluid.u_star=0.3",
                   "box.gravity=0")
    sim = Simulation(scene, _bed([5.0], [h], [1.0], [False]), velocities=(np.zeros(1), np.zeros(1)),
                     y_surface=0.0)
    u = fluid_velocity(h, scene.fluid)
    dt = 0.01
    for k in range(1, 2001):
        sim.run_until(k * dt)
        sim.drag_and_sleep(dt, True)
    t = 2000 * dt
    vx = sim.measure()["flux"] * 10.0  # one grain of unit mass in a box of width 10
    if law == "linear":
        expected = u * (1 - math.exp(-t / scene.fluid.tau))
    else:
        expected = u - u / (1 + u * t / scene.fluid.tau)
    assert vx == pytest.approx(expected, rel=1e-10)
    assert sim.arr.y[0] == h
    if law == "linear":
        assert vx == pytest.approx(u, rel=1e-8)  # exp(-20) of the initial slip left
    else:
        assert abs(u - vx) <= scene.fluid.tau / t  # the slip decays as tau / t


def _integrate_flight(scene, y0, vy0, t_end):
    """An independent integration of m dv/dt = drag + gravity (RK4, fine step)."""
    def rhs(s):
        x, y, vx, vy = s
        u = fluid_velocity(y, scene.fluid)
        return np.array([vx, vy, (u - vx) / scene.fluid.tau, -1.0])
    s = np.array([0.0, y0, 0.0, vy0])
    n = 20000
    h = t_end / n
    for _ in range(n):
        k1 = rhs(s)
        k2 = rhs(s + 0.5 * h * k1)
        k3 = rhs(s + 0.5 * h * k2)
        k4 = rhs(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def test_free_flight_under_gravity_and_drag_converges_to_the_integration():
    """The drag applied as velocity updates every dt_drag is a first-order
    splitting: the horizontal distance flown differs from a fine integration of
    the equation of motion by O(dt_drag), and halving dt_drag halves the error."""
    scene = _scene("fluid.profile=log", "fluid.u_star=0.3")
    y0, vy0, t_end = 1.0, 3.0, 5.0
    ref = _integrate_flight(scene, y0, vy0, t_end)
    errors = []
    for dt in (4e-3, 2e-3, 1e-3):
        sim = Simulation(scene, _bed([0.5], [y0], [1.0], [False], width=1000.0),
                         velocities=(np.zeros(1), np.full(1, vy0)), y_surface=0.0)
        for k in range(1, int(round(t_end / dt)) + 1):
            sim.run_until(k * dt)
            sim.drag_and_sleep(dt, True)
        x, y, _, vx, vy, _ = sim.state()
        assert y[0] == pytest.approx(ref[1], rel=1e-9)  # gravity is exact
        errors.append(abs(x[0] - 0.5 - ref[0]))
    assert errors[-1] / ref[0] < 5e-3
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 2.0, rtol=0.15)  # first order


N_EVENTS = 220


@pytest.mark.parametrize("gravity", [0.0, 1.0])
def test_fast_engine_matches_naive_reference(gravity):
    """About 20 disks over a fixed row in a periodic box: the engine with cells
    and queue gives the same collisions (partners and times) as the all-pairs
    reference, for a few hundred events."""
    rng = np.random.default_rng(7)
    L = 8.0
    fx = np.arange(8) + 0.5
    fy = rng.uniform(0, 0.5, 8)
    mx, my = [], []
    while len(mx) < 20:
        x, y = rng.uniform(0, L), rng.uniform(1.6, 7.0)
        if all(math.hypot((x - a + L / 2) % L - L / 2, y - b) > 1.15 for a, b in zip(mx, my)):
            mx.append(x)
            my.append(y)
    d = np.concatenate([np.ones(8), rng.uniform(0.9, 1.1, 20)])
    x = np.concatenate([fx, mx])
    y = np.concatenate([fy, my])
    fixed = np.r_[np.ones(8, bool), np.zeros(20, bool)]
    vx = np.where(fixed, 0.0, rng.normal(size=28))
    vy = np.where(fixed, 0.0, rng.normal(size=28))
    scene = _scene(f"box.gravity={gravity}", "box.width=8", "box.lid=9", "edmd.tc=1e-4")
    sim = Simulation(scene, _bed(x, y, d, fixed, width=L), log_events=N_EVENTS, velocities=(vx, vy))
    sim.run_until(math.inf, max_events=100000)
    log = sim.event_log
    n = len(log)
    assert n == N_EVENTS
    g = scene.grains
    ref = reference_events(x, y, vx, vy, np.zeros(28), d / 2, d ** 2, fixed, L, gravity,
                           g.restitution, g.friction, g.beta0, g.inertia_factor, 1e-4, n, lid=9.0)
    for k, (t, i, j) in enumerate(ref):
        ei, ej = int(log[k, 1]), int(log[k, 2])
        pair = (ei, -1) if ej < 0 else (min(ei, ej), max(ei, ej))
        assert pair == (i, j), f"event {k}"
        # Hard disks are chaotic: the two codes round differently (lazy local
        # times against synchronised ones) and the difference grows by a factor
        # of order (free path / diameter) per collision, from 1e-16 to about 1e-9
        # after 150 events without gravity (1e-6 after 250); 1e-5 covers N_EVENTS.
        assert log[k, 0] == pytest.approx(t, rel=1e-5), f"event {k}"


def test_elastic_bed_under_gravity_conserves_energy():
    """Elastic smooth grains over the fixed bottom, with gravity and no fluid:
    kinetic plus potential energy is conserved (exact free flight, energy-
    conserving collisions, fixed grains as infinite masses) to round-off over
    1e5 collisions, which exercises the quartic contact solver against fixed
    grains; 1e-9 relative allows ~1e-14 per collision."""
    scene = _scene("grains.restitution=1.0", "grains.friction=0.0", "edmd.tc=0",
                   "box.width=20", "bed.n_grains=60")
    from pycoupling.bed import build_bed
    bed = build_bed(scene)
    rng = np.random.default_rng(5)
    vx = np.where(bed.fixed, 0.0, rng.normal(size=bed.n))
    vy = np.where(bed.fixed, 0.0, rng.normal(size=bed.n))
    sim = Simulation(scene, bed, velocities=(vx, vy))
    mob = ~bed.fixed
    m = bed.diameter ** 2

    def energy():
        x, y, _, vx, vy, _ = sim.state()
        return float(np.sum(m[mob] * (0.5 * (vx[mob] ** 2 + vy[mob] ** 2) + y[mob])))
    e0 = energy()
    t = 0.0
    while sim.events["pair"] + sim.events["fixed"] < 100_000:
        t += 5.0
        sim.run_until(t)
        sim.check()
    assert sim.events["fixed"] > 10_000  # the bottom row took part
    assert abs(energy() - e0) / e0 < 1e-9


N_BED_EVENTS = 200


@pytest.mark.parametrize("elastic_speed", [0.0, 0.01])
def test_fast_engine_matches_naive_reference_over_a_bed_with_drag_and_sleep(elastic_speed):
    """A small deposited bed under a strong log profile, with the drag's
    updates, sleeping grains (held, slow or trapped), wake-ups by hits and
    their cascades: the engine with cells, queue, lazy local times and an
    awake list gives the same collisions as the all-pairs reference that
    restates those rules, for a few hundred events."""
    from pycoupling.bed import build_bed
    scene = load_scene("saltation-log", ["box.width=8", "bed.n_grains=30", "fluid.u_star=0.5",
                                         "grains.mass_model=sphere", "edmd.tc=1e-4",
                                         f"edmd.elastic_speed={elastic_speed}"])
    bed = build_bed(scene)
    sim = Simulation(scene, bed, log_events=N_BED_EVENTS)
    x0, y0, _, _, _, _ = sim.state()
    asleep0 = sim.asleep.copy()
    dt = scene.edmd.dt_drag
    k = 1
    while len(sim.event_log) < N_BED_EVENTS and k < 100_000:
        sim.run_until(k * dt)
        sim.drag_and_sleep(dt, True)
        k += 1
    log = sim.event_log
    assert len(log) == N_BED_EVENTS
    assert sim.events["wake"] > 0 and sim.events["sleep"] > asleep0.sum()  # both exercised
    g = scene.grains
    ref = reference_events(x0, y0, np.zeros(bed.n), np.zeros(bed.n), np.zeros(bed.n),
                           bed.diameter / 2, bed.diameter ** 3, bed.fixed, 8.0, 1.0,
                           g.restitution, g.friction, g.beta0, g.inertia_factor, 1e-4,
                           N_BED_EVENTS, fluid=scene.fluid, dt_drag=dt,
                           sleep=(scene.edmd.sleep_velocity, scene.edmd.sleep_margin),
                           elastic_speed=elastic_speed, y_s=sim.y_surface)
    for k, (t, i, j) in enumerate(ref):
        ei, ej = int(log[k, 1]), int(log[k, 2])
        assert (min(ei, ej), max(ei, ej)) == (i, j), f"event {k}"
        # the two codes round differently, and chatter (two grains colliding every
        # 1e-4 t0 in a wedge, under the TC model) amplifies the difference tenfold
        # every ten collisions: 1e-12 after 100 events, 2e-9 after 190, 1e-7 after
        # 210, when the partners part soon after; 1e-6 covers N_BED_EVENTS
        assert log[k, 0] == pytest.approx(t, rel=1e-6), f"event {k}"
