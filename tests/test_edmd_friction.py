"""Static friction in the event-driven engine's lasting contacts
(edmd.contacts = 'frictional', pycoupling.edmd.core, 'static friction'): when
a grain at rest is held, on exact cases.

The case with a closed form is a wedge: a disk (or a sphere) resting on two
fixed grains whose contact normals make +-alpha with the vertical, under a load
(gravity and the drag at rest) tilted by psi from the vertical.  Along the
normals alone it is held while psi <= alpha.  With Coulomb friction and no net
torque the two tangential forces are equal and opposite, T and -T, and add
2 T sin(alpha) along the vertical; with |T| <= mu N_min it follows that a load
outside the normals' cone is held exactly when mu tan(alpha) > 1 (the wedge
locks: the normal forces can grow without bound while friction balances
them).  So at alpha = 70 degrees the boundary is mu = cot(70 deg) = 0.364,
whatever the tilt."""
import math

import numpy as np
import pytest

from pycoupling.bed import Bed
from pycoupling.edmd import core as c
from pycoupling.edmd.engine import Simulation
from pycoupling.scene import SceneError, load_scene

L = 10.0
ALPHA = math.radians(70.0)
MU_EDGE = 1.0 / math.tan(ALPHA)  # 0.364
H0 = 1.0 / 30.0                  # the log profile's roughness height (fluid.h0)


def _scene(tilt_deg, *sets, three=False):
    """Monodisperse disks (or spheres) under a log wind whose drag at rest, at
    the wedged grain's centre (cos(alpha) above the supports' centres, with the
    bed surface y_s = 0 there), tilts its load by tilt_deg."""
    h = math.cos(ALPHA)
    u_star = math.tan(math.radians(tilt_deg)) * 0.4 / math.log(h / H0)  # tau = 1: a_x = u_f
    dims = ["box.dimensions=3", "box.depth=6"] if three else ["grains.mass_model=disk"]
    return load_scene("saltation-log", ["box.width=10", "grains.size_distribution=monodisperse",
                                        f"fluid.u_star={u_star}", *dims, *sets])


def _wedge(three=False, extra=()):
    """The wedged grain (index 2) on two fixed grains split along x."""
    s = math.sin(ALPHA)
    x = [5.0 - s, 5.0 + s, 5.0]
    y = [0.0, 0.0, math.cos(ALPHA)]
    fixed = [True, True, False]
    for ex, ey, ef in extra:
        x.append(ex)
        y.append(ey)
        fixed.append(ef)
    n = len(x)
    kw = {"z": np.full(n, 3.0), "depth": 6.0} if three else {}
    return Bed(np.array(x), np.array(y), np.ones(n), np.array(fixed), L, **kw)


def _at_rest(scene, bed):
    zeros = tuple(np.zeros(bed.n) for _ in range(3 if scene.is_3d else 2))
    return Simulation(scene, bed, velocities=zeros, y_surface=0.0)


def _held(tilt_deg, mu=None, three=False):
    sets = [] if mu is None else ["edmd.contacts=frictional", f"edmd.static_friction={mu}"]
    sim = _at_rest(_scene(tilt_deg, *sets, three=three), _wedge(three))
    return c.pocket(sim.st, 2, 0.0, False) >= 0.0


def test_non_negative_least_squares_gives_the_distance_to_the_cone():
    """The solver behind the test (Lawson & Hanson's NNLS): zero for a point
    inside the cone of the columns, else the distance to the cone, here the
    quadrant x, y >= 0 of R^2 and a ray of R^3."""
    quadrant = np.array([[1.0, 0.0], [0.0, 1.0]])
    work = c.cone_work(2, 2)
    assert c.cone_residual(quadrant, np.array([0.3, 0.7]), *work) == pytest.approx(0.0, abs=1e-15)
    assert c.cone_residual(quadrant, np.array([-2.0, 1.0]), *work) == pytest.approx(2.0, rel=1e-14)
    ray = np.array([[1.0], [1.0], [0.0]])
    # the point (0, 2, 1) is sqrt(2)^2 + 1 = 3 (squared) from the nearest point (1, 1, 0)
    assert c.cone_residual(ray, np.array([0.0, 2.0, 1.0]),
                           *c.cone_work(3, 1)) == pytest.approx(math.sqrt(3.0), rel=1e-14)


@pytest.mark.parametrize("three", [False, True])
@pytest.mark.parametrize("mu, held", [(MU_EDGE - 0.01, False), (MU_EDGE + 0.01, True)])
def test_a_wedged_grain_is_held_by_friction_exactly_when_the_wedge_locks(three, mu, held):
    """At a tilt of 75 degrees, outside the normals' cone (+-70): held when
    mu tan(alpha) > 1 and not below (0.01 either side of the boundary: the
    test's own tolerance on the load is 1e-9).  In 3D the wedge is this one
    extruded along z: friction along z would exert a torque, so the problem is
    the 2D one, and one pair of the 3D cone's 8 edges is the in-plane tangent,
    exact."""
    assert not _held(75.0, three=three)  # smooth: outside the normals' cone
    assert _held(75.0, mu, three=three) == held


@pytest.mark.parametrize("three", [False, True])
def test_inside_the_normals_cone_friction_changes_nothing(three):
    """At a tilt of 65 degrees both models hold the grain, whatever mu (0 too),
    and with smooth contacts a tilt of 75 is not held even with mu given.  (In
    3D the smooth test looks for the load in the cone of three normals, and two
    supports in the load's plane are a case of measure zero that it leaves
    out; the friction test takes it.)"""
    assert _held(65.0, three=three) != three
    assert _held(65.0, 0.0, three=three)
    sim = _at_rest(_scene(75.0, "edmd.static_friction=1.0", three=three), _wedge(three))
    assert c.pocket(sim.st, 2, 0.0, False) == -1.0


def test_a_grain_on_one_support_rolls_off_whatever_the_friction():
    """No rolling resistance: a disk on a single support off its top has a
    tangential force with a torque that nothing balances, so no mu holds it."""
    bed = Bed(np.array([5.0, 5.3]), np.array([0.0, math.sqrt(1 - 0.09)]), np.ones(2),
              np.array([True, False]), L)
    sim = _at_rest(_scene(0.0, "edmd.contacts=frictional", "edmd.static_friction=5.0",
                          "fluid.profile=none"), bed)
    assert c.pocket(sim.st, 1, 0.0, False) == -1.0


@pytest.mark.parametrize("mu, held", [(MU_EDGE - 0.01, False), (MU_EDGE + 0.01, True)])
def test_a_held_grain_sleeps_with_no_events_and_one_that_is_not_moves_off(mu, held):
    """The wedge at a tilt of 75 degrees, run for 2 t0: held, the grain falls
    asleep at t = 0 and has no event (its count of changes of motion stays);
    not held, it is blown out of the wedge."""
    scene = _scene(75.0, "edmd.contacts=frictional", f"edmd.static_friction={mu}",
                   "fluid.bed_surface=fixed")
    bed = _wedge()
    sim = Simulation(scene, bed, y_surface=0.0)  # at rest: the initial sleep
    assert sim.asleep[2] == held
    count = int(sim.arr.count[2])
    x0, y0 = c.state_at(sim.st, 0.0)[:2]
    sim.advance(2.0)
    x, y = c.state_at(sim.st, sim.time)[:2]
    if held:
        assert sim.asleep[2] and int(sim.arr.count[2]) == count
        assert (x[2], y[2]) == (x0[2], y0[2])
    else:
        assert abs(x[2] - 5.0) > 0.5  # blown at least half a diameter downstream


def test_a_hit_sets_a_grain_held_by_friction_moving():
    """The locked wedge (mu above the boundary) is hit from straight above by a
    grain thrown down at 2 sqrt(g d) from 0.05 d above it (it drifts 0.002 d in
    the wind on its way): the hit would give it, as a free grain, far more than
    sleep_velocity, so it wakes, and with the wind's load outside its normals'
    cone it is blown out."""
    mu = MU_EDGE + 0.01
    scene = _scene(75.0, "edmd.contacts=frictional", f"edmd.static_friction={mu}",
                   "fluid.bed_surface=fixed")
    bed = _wedge(extra=[(5.0, math.cos(ALPHA) + 1.05, False)])
    sim = Simulation(scene, bed, velocities=(np.zeros(4), np.array([0.0, 0.0, 0.0, -2.0])),
                     y_surface=0.0)
    c.fall_asleep(sim.st, 2, 0.0)
    assert sim.asleep[2]
    sim.advance(3.0)
    assert sim.events["wake"] >= 1
    x = c.state_at(sim.st, sim.time)[0]
    assert abs(x[2] - 5.0) > 0.5


def test_frictional_contacts_need_sleeping_grains():
    with pytest.raises(SceneError, match="edmd.contacts"):
        load_scene("saltation-log", ["edmd.contacts=frictional", "edmd.sleep=false"])
    with pytest.raises(SceneError, match="edmd.static_friction"):
        load_scene("saltation-log", ["edmd.contacts=frictional", "edmd.static_friction=-1"])


def _energy(sim, scene):
    """Kinetic (translation and spin) plus potential energy of the mobile grains."""
    x, y, z, vx, vy, vz = c.state_at(sim.st, sim.time)
    a, m, q = sim.arr.a, sim.arr.m, scene.inertia_factor
    spin2 = sim.arr.w ** 2 + sim.arr.wx ** 2 + sim.arr.wy ** 2
    e = (0.5 * m * (vx ** 2 + vy ** 2 + vz ** 2) + 0.5 * q * m * a ** 2 * spin2
         + m * scene.box.gravity * y)
    return float(np.sum(e[sim.mobile]))


@pytest.mark.parametrize("release", ["at_once", "contact_update"])
@pytest.mark.parametrize("dimensions", [2, 3])
def test_a_collapsing_column_never_gains_energy_nor_overlaps(dimensions, release):
    """The heap scene's column (80 grains, frictional contacts) collapsing for
    10 t0: at every 0.25 t0 its energy is at most the last one's (collisions
    dissipate or conserve it, a grain falling asleep loses its kinetic energy,
    a woken one starts at rest), up to round-off of 1e-12 relative; and no pair
    overlaps by more than 1e-8 d at the end.  Grains fall asleep on the way.
    The same when grains on a woken one are released at the contact update."""
    from pycoupling.bed import build_bed
    over = {"bed.n_grains": 80, "bed.column_width": 6.0, "box.width": 30.0,
            "edmd.contacts": "frictional", "edmd.release": release}
    if dimensions == 3:
        over.update({"box.dimensions": 3, "box.depth": 5.0, "bed.n_grains": 160})
    scene = load_scene("heap", over)
    bed = build_bed(scene)
    sim = Simulation(scene, bed)
    last = _energy(sim, scene)
    for k in range(1, 41):
        sim.advance(0.25 * k)
        now = _energy(sim, scene)
        assert now <= last + 1e-12 * abs(last)
        last = now
    assert c.find_overlaps(sim.st, 1e-8, sim.time)[0] == 0
    assert sim.events["sleep"] > 0


def test_frictional_contacts_with_no_friction_run_as_smooth_ones():
    """mu_s = 0: the friction test holds no grain that the normals do not, so
    a collapsing column's events are the smooth model's, to the bit (in 2D,
    where the smooth test has no case of measure zero left out)."""
    from pycoupling.bed import build_bed
    over = {"bed.n_grains": 80, "bed.column_width": 6.0, "box.width": 30.0}
    runs = []
    for sets in ({}, {"edmd.contacts": "frictional", "edmd.static_friction": 0.0}):
        scene = load_scene("heap", {**over, **sets})
        sim = Simulation(scene, build_bed(scene))
        sim.advance(5.0)
        runs.append((c.state_at(sim.st, sim.time), dict(sim.events)))
    (s0, e0), (s1, e1) = runs
    assert e0 == e1
    for a, b in zip(s0, s1):
        assert np.array_equal(a, b)


def _coulomb_angle(psi0, T, mode, q, mu, n=4000):
    """The angle from the vertical at time T of a grain's centre (g = 1, the line
    of centres of length 1) that starts at rest on a fixed grain at psi0:
    rolling without slip, psi'' = sin(psi) / (1 + q); slipping with Coulomb's
    kinetic friction, psi'' = sin(psi) - mu (cos(psi) - psi'^2) (the normal
    force per unit mass is cos(psi) - psi'^2); smooth, psi'' = sin(psi).  RK4."""
    def acc(p, w):
        if mode == "roll":
            return math.sin(p) / (1.0 + q)
        if mode == "smooth":
            return math.sin(p)
        return math.sin(p) - mu * (math.cos(p) - w * w)
    psi, om, dt = psi0, 0.0, T / n
    for _ in range(n):
        k1p, k1w = om, acc(psi, om)
        k2p, k2w = om + 0.5 * dt * k1w, acc(psi + 0.5 * dt * k1p, om + 0.5 * dt * k1w)
        k3p, k3w = om + 0.5 * dt * k2w, acc(psi + 0.5 * dt * k2p, om + 0.5 * dt * k2w)
        k4p, k4w = om + dt * k3w, acc(psi + dt * k3p, om + dt * k3w)
        psi += dt / 6.0 * (k1p + 2 * k2p + 2 * k3p + k4p)
        om += dt / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w)
    return psi


@pytest.mark.parametrize("contacts", ["smooth", "frictional"])
@pytest.mark.parametrize("psi_deg", [30.0, 70.0])
def test_a_grain_on_a_tilted_support_moves_as_coulombs_law_says(psi_deg, contacts):
    """A sphere-mass disk (q = 2/5) at rest on one fixed grain, its line of
    centres psi from the vertical, 1e-6 d off contact, so that its chatter is
    of elastic, smooth collisions (impact speeds below edmd.elastic_speed).
    Coulomb's law with mu = 0.5: it rolls where mu >= q tan(psi) / (1 + q)
    (30 degrees: 0.16) and slips past that friction angle (70 degrees: 0.78).
    After 0.6 t0 its angle is the law's: frictional contacts roll at 30 and
    slip at 70 degrees, smooth ones slide without friction.  Tolerance: 2% of
    the angle swept; the friction acts in impulses every edmd.dt_drag = 0.01,
    which errs by about dt_drag / T = 1.7% of it (measured: 0.7% and 0.2%)."""
    psi0, T, q = math.radians(psi_deg), 0.6, 0.4
    scene = load_scene("saltation-log", ["box.width=10", "grains.size_distribution=monodisperse",
                                         "grains.mass_model=sphere", "fluid.profile=none",
                                         f"edmd.contacts={contacts}"])
    r = 1.0 + 1e-6
    bed = Bed(np.array([5.0, 5.0 + r * math.sin(psi0)]), np.array([0.0, r * math.cos(psi0)]),
              np.ones(2), np.array([True, False]), L)
    sim = Simulation(scene, bed, velocities=(np.zeros(2), np.zeros(2)))
    sim.advance(T)
    x, y = c.state_at(sim.st, sim.time)[:2]
    psi = math.atan2(x[1] - 5.0, y[1])
    mode = "smooth" if contacts == "smooth" else ("roll" if psi_deg < 45 else "slip")
    law = _coulomb_angle(psi0, T, mode, q, scene.grains.friction)
    assert psi - psi0 == pytest.approx(law - psi0, rel=0.02)
    assert sim.events["speed_elastic"] > 50 and not sim.asleep[1]  # a chatter, awake


def _tilted(psi_deg, *sets, stops=(0.6,)):
    """The tilted support's sphere-mass disk (frictional contacts, no fluid)
    after advancing to each of `stops` in turn: its angle."""
    psi0 = math.radians(psi_deg)
    scene = load_scene("saltation-log", ["box.width=10", "grains.size_distribution=monodisperse",
                                         "grains.mass_model=sphere", "fluid.profile=none",
                                         "edmd.contacts=frictional", *sets])
    r = 1.0 + 1e-6
    bed = Bed(np.array([5.0, 5.0 + r * math.sin(psi0)]), np.array([0.0, r * math.cos(psi0)]),
              np.ones(2), np.array([True, False]), L)
    sim = Simulation(scene, bed, velocities=(np.zeros(2), np.zeros(2)))
    for t in stops:
        sim.advance(t)
    x, y = c.state_at(sim.st, sim.time)[:2]
    return math.atan2(x[1] - 5.0, y[1]), sim


@pytest.mark.parametrize("psi_deg", [30.0, 70.0])
def test_contact_steps_act_where_a_finer_drag_step_would(psi_deg):
    """edmd.contact_steps = 10 updates the lasting contacts (Coulomb's
    impulses, the sleep test) at the times of drag updates 0.001 apart: with
    no fluid the drag updates do nothing else, so the grain moves as
    with edmd.dt_drag = 0.001, up to the round-off of the step times (measured
    2e-12 rad; tolerance 1e-9), while the impulses every 0.01 t0 leave it 3e-4
    rad (30 degrees, rolling) and 3e-4 rad (70, slipping) away.  Stopping on
    the way (mid-interval too) changes nothing, to the last bit."""
    fine, sim = _tilted(psi_deg, "edmd.dt_drag=0.001")
    steps, sim_steps = _tilted(psi_deg, "edmd.contact_steps=10")
    coarse, _ = _tilted(psi_deg)
    assert abs(steps - fine) < 1e-9
    assert abs(coarse - fine) > 1e-4
    assert sim_steps.events["drag_updates"] == 60 and sim.events["drag_updates"] == 600
    assert _tilted(psi_deg, "edmd.contact_steps=10", stops=(0.1234, 0.3, 0.6))[0] == steps


def test_contact_steps_are_checked():
    with pytest.raises(SceneError, match="edmd.contact_steps"):
        load_scene("saltation-log", ["edmd.sleep=false", "edmd.contact_steps=10"])
    with pytest.raises(SceneError, match="edmd.contact_steps"):
        load_scene("saltation-log", ["edmd.contacts=frictional", "edmd.contact_steps=0"])
    with pytest.raises(SceneError, match="edmd.release"):
        load_scene("saltation-log", ["edmd.release=later"])
    with pytest.raises(SceneError, match="edmd.release"):
        load_scene("saltation-log", ["edmd.sleep=false", "edmd.release=contact_update"])


def _slot(*sets):
    """A grain moving at 0.1 sqrt(g d) along the line between two fixed grains
    that touch it on either side (centres 1 d from it, at its height): with
    elastic collisions it bounces from one to the other at no time."""
    scene = load_scene("saltation-log", ["box.width=10", "grains.size_distribution=monodisperse",
                                         "grains.mass_model=disk", "fluid.profile=none", *sets])
    bed = Bed(np.array([4.0, 6.0, 5.0]), np.array([0.5, 0.5, 0.5]), np.ones(3),
              np.array([True, True, False]), L)
    return Simulation(scene, bed, velocities=(np.array([0.0, 0.0, 0.1]), np.zeros(3)))


def test_a_stalled_chatter_sleeps_where_the_smooth_one_stalls_the_clock():
    """The slot: smooth contacts stall the clock (the seed's model puts only a
    slow grain to sleep there); frictional ones put the grain to sleep at once,
    and it stays asleep at the drag updates that follow, since it is held (two
    opposite normals: the smooth test's boundary case, which it counts as held;
    and a wedge of 90 degrees, which locks for any mu > 0)."""
    smooth = _slot()
    with pytest.raises(Exception, match="stalled"):
        smooth.advance(0.05)
    held = _slot("edmd.contacts=frictional")
    held.advance(0.05)
    assert held.asleep[2] and held.events["sleep"] == 1 and held.events["wake"] == 0


@pytest.mark.parametrize("stalled", [True, False])
def test_a_grain_put_to_sleep_by_a_stall_wakes_at_the_next_drag_update_unless_held(stalled):
    """A grain asleep on a single support off its top (no mu holds it): at the
    next drag update it wakes when a stalled chatter put it to sleep (its flag
    set), and stays asleep otherwise (the sleep test's own grains are held when
    they fall asleep, and only hits and lost supports wake them).  Woken at rest
    in exact contact, its chatter stalls again at once and it falls asleep
    again: such a grain stays where it is, checked at every drag update, until
    its supports change (the seed's rule keeps it asleep for good)."""
    bed = Bed(np.array([5.0, 5.3]), np.array([0.0, math.sqrt(1 - 0.09)]), np.ones(2),
              np.array([True, False]), L)
    scene = load_scene("saltation-log", ["box.width=10", "grains.size_distribution=monodisperse",
                                         "grains.mass_model=disk", "fluid.profile=none",
                                         "edmd.contacts=frictional"])
    sim = _at_rest(scene, bed)
    c.fall_asleep(sim.st, 1, 0.0)
    sim.arr.stalled[1] = 1 if stalled else 0
    sim.advance(0.015)
    assert sim.events["wake"] == (1 if stalled else 0)
    assert sim.asleep[1]
