"""Hard-disk gases in the event-driven engine: conservation, the equation of
state (Henderson 1975) and the Enskog collision frequency."""
import math

import numpy as np
import pytest

from pycoupling.bed import build_bed
from pycoupling.edmd.engine import Simulation
from pycoupling.runner import run_scene
from pycoupling.scene import load_scene


def test_elastic_gas_conserves_energy_without_overlaps():
    """1e5 elastic collisions: the kinetic energy stays at its start value to
    1e-10 relative (round-off of the rule, ~1e-16 per collision, adds up to
    ~1e-11 at worst) and no pair overlaps by more than 1e-6 d at any output."""
    scene = load_scene("hard-disk-gas")
    sim = Simulation(scene, build_bed(scene))
    e0 = sim.measure()["kinetic_energy"]
    t = 0.0
    while sim.events["pair"] < 100_000:
        t += 2.0
        sim.run_until(t)
        sim.check()  # raises on an overlap
    e1 = sim.measure()["kinetic_energy"]
    assert abs(e1 - e0) / e0 < 1e-10
    assert sim.measure()["flux"] == pytest.approx(0.0, abs=1e-12)  # momentum stays zero


def test_equation_of_state_and_collision_frequency(tmp_path):
    """At area fraction 0.3: Z = P A / (N k T) against Henderson's
    Z = (1 + phi^2/8) / (1 - phi)^2 = 2.0638 (accurate to about 0.1% there), and
    the collision rate per grain against Enskog's 2 n sigma g(sigma) sqrt(pi kT/m)
    with Henderson's g(sigma) = (1 - 7 phi / 16) / (1 - phi)^2."""
    scene = load_scene("hard-disk-gas", ["run.duration=30"])
    s = run_scene(scene, "edmd", tmp_path)
    phi = s["area_fraction"]
    assert phi == pytest.approx(0.3, rel=1e-12)
    z_henderson = (1 + phi ** 2 / 8) / (1 - phi) ** 2
    # statistical error (blocking) plus Henderson's own 0.1% and an O(1/N) finite-size term
    assert abs(s["compressibility_Z"] - z_henderson) < 3 * s["compressibility_Z_err"] + 0.005
    n = s["n_grains"] / scene.width ** 2
    g_contact = (1 - 7 * phi / 16) / (1 - phi) ** 2
    enskog = 2 * n * 1.0 * g_contact * math.sqrt(math.pi * s["kinetic_temperature"])
    # 1.3e5 collisions give ~0.3% counting noise; Enskog with Henderson's g is good to ~1%
    assert s["collisions_per_grain_per_time"] == pytest.approx(enskog, rel=0.03)


@pytest.mark.slow
def test_cooling_gas_follows_haff_law_form():
    """A homogeneously cooling gas of smooth inelastic disks: T(t) = T0 / (1 + t/t_H)^2,
    so 1/sqrt(T) grows linearly in t while the gas stays homogeneous (weak
    dissipation, r = 0.98, early times)."""
    scene = load_scene("cooling-gas", ["grains.restitution=0.98"])
    sim = Simulation(scene, build_bed(scene))
    times, temps = [], []
    for k in range(1, 41):
        sim.run_until(0.5 * k)
        times.append(sim.time)
        temps.append(sim.measure()["kinetic_energy"] / scene.bed.n_grains)
    y = 1 / np.sqrt(temps)
    coef = np.polyfit(times, y, 1)
    resid = y - np.polyval(coef, times)
    assert coef[0] > 0
    # linear to 1% of the change in 1/sqrt(T); counting noise is ~0.3% per point
    assert np.max(np.abs(resid)) < 0.01 * (y[-1] - y[0])
