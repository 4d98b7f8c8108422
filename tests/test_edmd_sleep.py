"""Sleeping grains of the event-driven engine, on small exact cases: when a
grain is held and what its barrier is, when a hit wakes it, and the cascade
through the grains it held (pycoupling.edmd.core, module docstring)."""
import math

import numpy as np
import pytest

from pycoupling.bed import Bed
from pycoupling.edmd import core as c
from pycoupling.edmd.engine import Simulation
from pycoupling.scene import load_scene

L = 10.0


def _pocket_scene(*sets):
    return load_scene("saltation-log", ["box.width=10", "grains.mass_model=disk",
                                        "grains.size_distribution=monodisperse",
                                        "fluid.profile=none", *sets])


def _pocket(theta, extra=()):
    """A grain resting on two fixed grains whose contact normals make +-theta
    with the vertical (unit diameters), and any extra grains (x, y, fixed)."""
    s = math.sin(theta)
    x = [5.0 - s, 5.0 + s, 5.0]
    y = [0.0, 0.0, math.cos(theta)]
    fixed = [True, True, False]
    for ex, ey, ef in extra:
        x.append(ex)
        y.append(ey)
        fixed.append(ef)
    return Bed(np.array(x), np.array(y), np.ones(len(x)), np.array(fixed), L)


@pytest.mark.parametrize("theta_deg", [20.0, 35.0, 50.0])
def test_a_grain_in_a_pocket_sleeps_and_its_barrier_is_the_climb_over_a_support(theta_deg):
    """Under gravity alone the barrier over either support is the height the
    grain must climb to its top: sigma g (1 - cos theta) per unit mass."""
    theta = math.radians(theta_deg)
    sim = Simulation(_pocket_scene(), _pocket(theta))  # at rest: the initial sleep
    assert sim.asleep[2]
    # the bed's opened contacts (engine.BED_LIFT) raise the grain by 1e-3 cos(theta)
    expected = 1.0 * (1.0 - math.cos(theta)) - 1e-3 * math.cos(theta)
    assert c.pocket(sim.st, 2, 0.0, False) == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("offset_deg", [-2.0, 2.0])
def test_a_load_outside_the_cone_of_the_supports_is_not_held(offset_deg):
    """The drag tilts the load by atan(a_x / g): a grain is held while the
    load's direction lies inside the cone of its two contact normals, here
    +-30 degrees, and not beyond (the drag taken at rest, at the height of the
    grain's centre above the bed surface y_s = 0)."""
    theta = math.radians(30.0)
    tilt = theta + math.radians(offset_deg)
    u_star = math.tan(tilt) * 0.4 / math.log(math.cos(theta) / (1.0 / 30.0))
    scene = _pocket_scene("fluid.profile=log", f"fluid.u_star={u_star}")
    sim = Simulation(scene, _pocket(theta), velocities=(np.zeros(3), np.zeros(3)),
                     y_surface=0.0)
    held = c.pocket(sim.st, 2, 0.0, False) >= 0.0
    assert held == (offset_deg < 0)


def _hit_from_above(speed_factor, *sets, y_surface=None):
    """A sleeping grain in a 30-degree pocket, hit head-on from straight above
    by an equal grain that falls onto it.  As a free grain, a head-on hit of
    smooth equal disks would give it (1 + r)/2 of the impact speed; the drop
    height is set so that this is speed_factor times sleep_velocity.  Returns
    the simulation and the time of the hit."""
    theta = math.radians(30.0)
    scene = _pocket_scene("grains.friction=0", *sets)
    r = scene.grains.restitution
    v_hit = speed_factor * scene.edmd.sleep_velocity * 2.0 / (1.0 + r)
    drop = 0.5 * v_hit ** 2
    bed = _pocket(theta, extra=[(5.0, math.cos(theta) + 1.0 + drop, False)])
    sim = Simulation(scene, bed, log_events=10, velocities=(np.zeros(4), np.zeros(4)),
                     y_surface=y_surface)
    c.fall_asleep(sim.st, 2, 0.0)
    return sim, v_hit  # g = 1: the hit comes at t = v_hit


@pytest.mark.parametrize("factor, wakes", [(0.95, False), (1.05, True)])
def test_a_hit_wakes_a_grain_when_it_would_give_it_the_sleep_velocity(factor, wakes):
    sim, t_hit = _hit_from_above(factor)
    assert sim.asleep[2] and not sim.asleep[3]
    sim.run_until(t_hit * (1 + 1e-9))
    first = sim.event_log[0]
    assert {int(first[1]), int(first[2])} == {2, 3}  # the hit (a woken grain then meets
    assert first[0] == pytest.approx(t_hit, rel=1e-9)  # its supports at once)
    assert sim.events["wake"] == (1 if wakes else 0)
    assert sim.asleep[2] != wakes


def test_a_woken_grain_wakes_the_grains_it_held():
    """A column: a grain in a pocket with a second grain sleeping on top of it
    (held by it and a fixed grain).  When the lower grain wakes, the upper one
    loses a support and wakes with it; the fixed grains stay as they are."""
    theta = math.radians(30.0)
    s = math.sin(theta)
    # a fixed grain beside the middle one, and a grain resting on both
    bed = _pocket(theta, extra=[(5.0 + 2 * s, math.cos(theta), True),
                                (5.0 + s, 2 * math.cos(theta), False)])
    sim = Simulation(_pocket_scene(), bed)
    assert sim.asleep[2] and sim.asleep[4]
    c.wake(sim.st, 2, 0.0)
    assert not sim.asleep[2] and not sim.asleep[4]
    assert sim.events["wake"] == 2


@pytest.mark.parametrize("spun", [False, True])
def test_with_release_at_the_contact_update_the_held_grains_wait_for_it(spun, tmp_path):
    """The column above with edmd.release = 'contact_update': when the lower
    grain wakes, the upper one stays asleep, flagged, until the contact update
    (the drag update at 0.01 t0).  There, after the sleep test, it is released
    if it is not held: the woken grain, still at rest in its pocket, is asleep
    again and holds it; spun (rim speed 1 sqrt(g d), not slow, and with
    edmd.sleep_margin = 0 never trapped, though the sleeping grain above cages
    it; 0.01 t0 is too short to fall through its 1e-3 d gap onto its supports)
    it is awake still, and the upper grain wakes there.  A state saved while
    the flag waits keeps it."""
    theta = math.radians(30.0)
    s = math.sin(theta)
    bed = _pocket(theta, extra=[(5.0 + 2 * s, math.cos(theta), True),
                                (5.0 + s, 2 * math.cos(theta), False)])
    scene = _pocket_scene("edmd.release=contact_update", "edmd.sleep_margin=0")
    sim = Simulation(scene, bed)
    assert sim.asleep[2] and sim.asleep[4]
    c.wake(sim.st, 2, 0.0)
    if spun:
        sim.arr.w[2] = 2.0  # a = 0.5
    assert not sim.asleep[2] and sim.asleep[4] and sim.arr.loose[4] == 1
    sim.advance(0.0099)
    assert sim.asleep[4] and sim.events["wake"] == 1
    sim.save(tmp_path / "state.npz")
    sim = Simulation.load(scene, tmp_path / "state.npz")
    assert sim.arr.loose[4] == 1
    sim.advance(0.01)
    assert sim.asleep[2] != spun and sim.asleep[4] != spun
    assert sim.events["wake"] == (2 if spun else 1)
    assert sim.arr.loose[4] == 0


def test_a_grain_caged_by_static_neighbours_has_an_infinite_barrier():
    """In a 30-degree pocket, with a fixed grain resting on top of it: the
    three contact normals leave no free direction, so no hit can free it while
    they stay; without the top grain the pocket is open upwards."""
    theta = math.radians(30.0)
    top = (5.0, math.cos(theta) + 1.0, True)
    sim = Simulation(_pocket_scene(), _pocket(theta, extra=[top]),
                     velocities=(np.zeros(4), np.zeros(4)))
    assert c.pocket(sim.st, 2, 0.0, False) == math.inf
    open_ = Simulation(_pocket_scene(), _pocket(theta), velocities=(np.zeros(3), np.zeros(3)))
    assert c.pocket(open_.st, 2, 0.0, False) == pytest.approx(1.0 - math.cos(theta), rel=1e-12)


@pytest.mark.parametrize("surface, wakes", [(1.5, True), (4.0, False)])
def test_below_the_wake_depth_a_hit_leaves_the_bed_rigid(surface, wakes):
    """edmd.wake_depth = 2: the hit of the previous test (1.05 sleep_velocity)
    wakes the grain (centre at 0.87 d) when the bed surface is at 1.5 d, and
    not when it is at 4 d, 3.1 d above it."""
    sim, t_hit = _hit_from_above(1.05, "edmd.wake_depth=2", y_surface=surface)
    sim.run_until(t_hit * (1 + 1e-9))
    assert sim.events["wake"] == (1 if wakes else 0)
