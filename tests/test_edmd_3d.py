"""The event-driven engine in 3D (rough spheres, periodic in x and z): against
the naive all-pairs reference, conservation of energy in an elastic bed, the
hard-sphere gas against its equation of state and its Enskog collision rate,
and sleeping in a pocket of three spheres.  The collision rule itself is
tested in test_kernels3d.py."""
import math

import numpy as np
import pytest

from pycoupling.bed import Bed
from pycoupling.bed.deposit3d import deposit_bed
from pycoupling.edmd import core as c
from pycoupling.edmd.engine import Simulation, run
from pycoupling.scene import load_scene

from edmd_reference import reference_events_3d


def _scene(*sets):
    base = ["fluid.profile=none", "edmd.sleep=false", "box.width=8", "box.dimensions=3",
            "box.depth=6"]
    return load_scene("saltation-log", base + list(sets))


def _bed3(x, y, z, d, fixed, width, depth):
    return Bed(np.array(x, float), np.array(y, float), np.array(d, float),
               np.array(fixed, bool), width, z=np.array(z, float), depth=depth)


N_EVENTS = 110


@pytest.mark.parametrize("gravity", [0.0, 1.0])
def test_3d_engine_matches_the_naive_reference(gravity):
    """20 spheres over a fixed square lattice, periodic in x and z, under a lid,
    with and without gravity: the engine (cells in 3D, queue, lazy local times) gives the
    reference's collisions, partners and times, for a few hundred events."""
    rng = np.random.default_rng(11)
    L, D = 8.0, 6.0
    fx, fz = np.meshgrid(np.arange(8) + 0.5, np.arange(6) + 0.5)
    fx, fz = fx.ravel(), fz.ravel()
    fy = rng.uniform(0, 0.4, len(fx))
    mob = []
    while len(mob) < 20:
        p = (rng.uniform(0, L), rng.uniform(1.8, 6.0), rng.uniform(0, D))
        if all(math.dist((0, p[1], 0), (0, q[1], 0)) > 1.15
               or min(abs(p[0] - q[0]), L - abs(p[0] - q[0])) > 1.15
               or min(abs(p[2] - q[2]), D - abs(p[2] - q[2])) > 1.15 for q in mob):
            mob.append(p)
    mx, my, mz = (np.array(col) for col in zip(*mob))
    nf = len(fx)
    d = np.concatenate([np.ones(nf), rng.uniform(0.9, 1.1, 20)])
    fixed = np.r_[np.ones(nf, bool), np.zeros(20, bool)]
    v = np.where(fixed[:, None], 0.0, rng.normal(size=(nf + 20, 3)))
    scene = _scene(f"box.gravity={gravity}", "edmd.tc=1e-4", "box.lid=8")
    bed = _bed3(np.r_[fx, mx], np.r_[fy, my], np.r_[fz, mz], d, fixed, L, D)
    sim = Simulation(scene, bed, log_events=N_EVENTS, velocities=(v[:, 0], v[:, 1], v[:, 2]))
    sim.run_until(math.inf, max_events=100000)
    log = sim.event_log
    assert len(log) == N_EVENTS
    g = scene.grains
    ref = reference_events_3d(bed.x, bed.y, bed.z, v, d / 2, d ** 3, fixed, L, D, gravity,
                              g.restitution, g.friction, g.beta0, 0.4, 1e-4, N_EVENTS, lid=8.0)
    assert sum(1 for _, i, j in ref if j >= 0 and (fixed[i] or fixed[j])) > 10  # the lattice took part
    for k, (t, i, j) in enumerate(ref):
        ei, ej = int(log[k, 1]), int(log[k, 2])
        pair = (ei, -1) if ej < 0 else (min(ei, ej), max(ei, ej))
        assert pair == (i, j), f"event {k}"
        # the codes round differently (lazy local times against synchronised ones);
        # chaos amplifies that tenfold every few collisions (1e-11 after 60 events,
        # 1e-7 after 100 without gravity, 1e-5 after 124); 1e-5 covers N_EVENTS
        assert log[k, 0] == pytest.approx(t, rel=1e-5), f"event {k}"


def test_elastic_3d_bed_under_gravity_conserves_energy():
    """Elastic smooth spheres over a deposited 3D bed with random velocities:
    kinetic plus potential energy is conserved to round-off over 1e5
    collisions (1e-9 relative; about 1e-14 per collision)."""
    scene = _scene("grains.restitution=1.0", "grains.friction=0.0", "edmd.tc=0",
                   "box.width=8", "box.depth=6")
    rng = np.random.default_rng(2)
    x, y, z, d, fixed = deposit_bed(rng.uniform(0.9, 1.1, 60), 8.0, 6.0, 1.0, 0.5, rng)
    # opened contacts, as the engine opens a bed at rest (engine.BED_LIFT)
    bed = _bed3(x, y.min() + (y - y.min()) * 1.001, z, d, fixed, 8.0, 6.0)
    v = np.where(fixed[:, None], 0.0, rng.normal(size=(len(x), 3)))
    sim = Simulation(scene, bed, velocities=(v[:, 0], v[:, 1], v[:, 2]))
    mob = ~fixed
    m = d ** 3

    def energy():
        x, y, z, vx, vy, vz = sim.state()
        return float(np.sum(m[mob] * (0.5 * (vx[mob] ** 2 + vy[mob] ** 2 + vz[mob] ** 2)
                                      + y[mob])))
    e0 = energy()
    t = 0.0
    while sim.events["pair"] + sim.events["fixed"] < 100_000:
        t += 2.0
        sim.run_until(t)
        sim.check()
    assert sim.events["fixed"] > 5_000
    assert abs(energy() - e0) / e0 < 1e-9


def _lattice_gas(n_side, phi):
    """Equal spheres on a simple cubic lattice at volume fraction phi, in a
    periodic cube (it melts at once at phi = 0.3, far below freezing)."""
    n = n_side ** 3
    side = (n * math.pi / 6 / phi) ** (1 / 3)
    spacing = side / n_side
    ix, iy, iz = np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij")
    pos = (np.column_stack([ix.ravel(), iy.ravel(), iz.ravel()]) + 0.5) * spacing
    scene = load_scene("hard-disk-gas", [f"bed.n_grains={n}", "box.dimensions=3",
                                         f"bed.volume_fraction={phi}",
                                         "grains.size_distribution=monodisperse",
                                         "run.duration=30", "run.output_interval=0.5"])
    assert scene.width == pytest.approx(side, rel=1e-12)
    bed = Bed(pos[:, 0], pos[:, 1], np.ones(n), np.zeros(n, bool), side, z=pos[:, 2],
              depth=side)
    return scene, bed


def test_hard_sphere_gas_equation_of_state_and_collision_rate(tmp_path):
    """2,197 elastic spheres at volume fraction 0.3: Z = P V / (N k T) against
    Carnahan-Starling's (1 + phi + phi^2 - phi^3)/(1 - phi)^3 = 3.974 (within
    about 0.1% of simulations there), and the collision rate per sphere against
    Enskog's 4 sqrt(pi) n sigma^2 chi sqrt(k T / m), chi = (1 - phi/2)/(1 - phi)^3."""
    scene, bed = _lattice_gas(13, 0.3)
    frame, s = run(scene, bed, tmp_path)
    phi = s["volume_fraction"]
    assert phi == pytest.approx(0.3, rel=1e-12)
    z_cs = (1 + phi + phi ** 2 - phi ** 3) / (1 - phi) ** 3
    # statistical error (blocking), Carnahan-Starling's 0.1% and the lattice's
    # melting in the first half of 30 t0 (the mean is over the second half)
    assert abs(s["compressibility_Z"] - z_cs) < 3 * s["compressibility_Z_err"] + 0.02
    n = s["n_grains"] if "n_grains" in s else bed.n
    number_density = bed.n / scene.width ** 3
    chi = (1 - phi / 2) / (1 - phi) ** 3
    enskog = 4 * math.sqrt(math.pi) * number_density * chi * math.sqrt(s["kinetic_temperature"])
    # about 3e5 collisions: counting noise 0.2%; Enskog with the CS contact value
    # is good to about 2% at phi = 0.3 (velocity correlations)
    assert s["collisions_per_grain_per_time"] == pytest.approx(enskog, rel=0.04)
    assert n == bed.n


def test_a_sphere_on_three_supports_sleeps_and_on_two_does_not():
    """A sphere resting in the pocket of three fixed spheres (a tetrahedron:
    the vertical inside the cone of the three contact normals) is held and
    falls asleep at t = 0; resting on two of them, it is not held (the cone of
    two normals is a plane sector that misses the vertical)."""
    s3 = math.sqrt(3.0)
    base = [(4.0, 3.0), (5.0, 3.0), (4.5, 3.0 + s3 / 2)]
    cx, cz = 4.5, 3.0 + s3 / 6
    top = (cx, math.sqrt(2.0 / 3.0), cz)  # the apex of a regular tetrahedron of side 1
    scene = _scene("edmd.sleep=true", "box.gravity=1")
    three = _bed3([b[0] for b in base] + [top[0]], [0, 0, 0, top[1]],
                  [b[1] for b in base] + [top[2]], np.ones(4), [True] * 3 + [False], 8.0, 6.0)
    sim = Simulation(scene, three)  # at rest: the initial sleep
    assert sim.asleep[3]
    assert c.pocket(sim.st, 3, 0.0, False) == 0.0  # held; in 3D no barrier is computed
    # on two supports: the apex above the middle of their contact line
    mx, mz = 4.5, 3.0
    two = _bed3([4.0, 5.0, mx], [0, 0, math.sqrt(0.75)], [3.0, 3.0, mz], np.ones(3),
                [True, True, False], 8.0, 6.0)
    sim2 = Simulation(scene, two, velocities=(np.zeros(3), np.zeros(3), np.zeros(3)))
    assert c.pocket(sim2.st, 2, 0.0, False) == -1.0


def test_flux_in_3d_is_per_unit_width_and_span():
    """One sphere moving at v_x = 1 in a box L x D: Q = m v / (L D)."""
    scene = _scene("box.gravity=0", "box.width=8", "box.depth=6")
    bed = _bed3([4.0], [3.0], [3.0], [1.0], [False], 8.0, 6.0)
    sim = Simulation(scene, bed, velocities=(np.ones(1), np.zeros(1), np.zeros(1)),
                     y_surface=0.0)
    assert sim.measure()["flux"] == pytest.approx(1.0 / (8.0 * 6.0), rel=1e-12)


def test_3d_run_writes_3d_snapshots_that_read_back(tmp_path):
    """A 3D run's VTK snapshots hold z, v_z and the spin vector of the engine's
    grains at the snapshot times, in the .pvd series, sleeping flags included."""
    from pycoupling.bed import build_bed
    from pycoupling.snapshots import read_snapshots

    scene = load_scene("saltation-log-3d", ["box.width=6", "box.depth=6", "bed.n_grains=60",
                                            "run.duration=0.5", "run.output_interval=0.25",
                                            "run.snapshot_interval=0.25"])
    bed = build_bed(scene)
    run(scene, bed, tmp_path)
    snaps = read_snapshots(tmp_path)
    assert [s.t for s in snaps] == pytest.approx([0.0, 0.25, 0.5])
    first = snaps[0]
    assert first.dimensions == 3 and first.omega.shape == (len(bed.x), 3)
    # the first snapshot is the bed as built (heights opened by the engine's 1e-3 lift)
    assert np.array_equal(first.x, bed.x) and np.array_equal(first.z, bed.z)
    assert np.all(first.z >= 0.0) and np.all(first.z < 6.0)
    assert first.asleep is not None and first.asleep[~first.fixed].any()
    # sleeping and fixed grains are exactly at rest
    last = snaps[-1]
    rest = last.asleep | last.fixed
    assert np.all(last.vx[rest] == 0) and np.all(last.vz[rest] == 0)
    assert np.all(last.omega[rest] == 0)
    assert "grains.pvd" in {p.name for p in (tmp_path / "snapshots").iterdir()}
