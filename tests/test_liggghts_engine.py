"""The LIGGGHTS engine against the real binary (marked liggghts; tiny systems)."""
from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from pycoupling.bed import Bed, bed_surface_height
from pycoupling.errors import (BlowUpError, EngineError, LostGrainsError, RefusedError,
                               WallClockError)
from pycoupling.fluid import fluid_velocity
from pycoupling.liggghts import engine
from pycoupling.liggghts.launch import Command, watch_run
from pycoupling.runner import run_scene
from pycoupling.scene import load_scene
from pycoupling.snapshots import read_snapshots

pytestmark = [pytest.mark.liggghts,
              pytest.mark.skipif(shutil.which("liggghts") is None,
                                 reason="the liggghts binary is not installed")]


def _scene(name="saltation-log", **over):
    base = {"box.width": 10, "bed.n_grains": 40, "run.duration": 2}
    base.update(over)
    return load_scene(name, base)


def _floor(width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.arange(0.5, width, 1.0)
    return x, np.zeros_like(x), np.ones_like(x)


@pytest.mark.parametrize("profile,u_star,law", [("log", 0.3, "linear"),
                                                ("parabolic", 0.05, "linear"),
                                                ("log", 0.3, "quadratic"),
                                                ("parabolic", 0.05, "quadratic")])
def test_grain_at_fixed_height_reaches_fluid_velocity(tmp_path, profile, u_star, law):
    # gravity off: free grains keep their heights; heights 1.3 d apart never touch.
    # After 12 tau the linear drag leaves exp(-12) = 6e-6 of the initial lag; the
    # quadratic one leaves u/(1 + 12 u), compared with the exact solution.
    scene = _scene(**{"fluid.profile": profile, "fluid.u_star": u_star, "fluid.drag_law": law,
                      "box.gravity": 0.0, "run.duration": 12.0,
                      "run.output_interval": 1.0, "run.snapshot_interval": 12.0})
    fx, fy, fd = _floor(10.0)
    heights = np.array([1.1, 2.4, 3.7, 5.0, 6.3, 8.0, 15.0, 25.0])
    x = np.concatenate([fx, np.linspace(0.5, 9.0, len(heights))])
    y = np.concatenate([fy, heights])
    d = np.concatenate([fd, np.ones(len(heights))])
    bed = Bed(x, y, d, np.arange(len(x)) < len(fx), 10.0)
    surface = 0.5  # the top of the floor row: every free grain is above it
    engine.run(scene, bed, tmp_path, surface=surface)
    snap = read_snapshots(tmp_path)[-1]
    assert snap.t == pytest.approx(12.0)
    mobile = ~snap.fixed
    expected = fluid_velocity(snap.y[mobile] - surface, scene.fluid)
    assert np.all(expected > 0)
    np.testing.assert_allclose(snap.y[mobile], heights, atol=1e-9)
    if law == "linear":  # 6e-6 from the finite relaxation time
        np.testing.assert_allclose(snap.vx[mobile], expected, rtol=2e-5)
    else:  # exact w(t) = w0 / (1 + w0 t / tau) from rest; the time step's error is ~1e-5
        exact = expected - expected / (1.0 + expected * 12.0)
        np.testing.assert_allclose(snap.vx[mobile], exact, rtol=1e-4)


@pytest.mark.parametrize("model,r,speed", [("hertz", 0.8, 1.0), ("hertz", 0.5, 3.0),
                                           ("hertz", 0.95, 0.3), ("hertz", 1.0, 1.0),
                                           ("hooke", 0.8, 1.0)])
def test_binary_collision_restitution(tmp_path, model, r, speed):
    # measured at dt = t_contact/20: 0.806 for 0.8 and 0.508 for 0.5 at 3 sqrt(g d)
    # (dt = t_contact/100 gives 0.8008 and 0.5014: the error is the time step's)
    scene = _scene(**{"grains.size_distribution": "monodisperse", "grains.restitution": r,
                      "liggghts.contact_model": model, "box.gravity": 0.0,
                      "fluid.profile": "none", "run.duration": 1.0 / speed,
                      "run.output_interval": 0.5 / speed, "run.snapshot_interval": 1.0 / speed})
    bed = Bed(np.array([3.0, 4.5]), np.array([5.0, 5.0]), np.ones(2), np.zeros(2, bool), 10.0)
    v = np.array([[speed, 0.0], [0.0, 0.0]])
    series, extra = engine.run(scene, bed, tmp_path, velocities=v)
    snap = read_snapshots(tmp_path)[-1]
    restitution = (snap.vx[1] - snap.vx[0]) / speed
    assert restitution == pytest.approx(r, rel=0.02)  # the 2 %
    # momentum is conserved to round-off; no spin in a head-on collision
    assert snap.vx.sum() == pytest.approx(speed, rel=1e-9)
    assert np.abs(snap.omega).max() < 1e-9
    # the series' energy (m g d, six digits) is that of the dumped velocities
    assert series["kinetic_energy"].iloc[-1] == pytest.approx(0.5 * np.sum(snap.vx ** 2),
                                                              rel=1e-5)


def test_settled_bed_without_fluid_stays_at_rest(tmp_path):
    # u* = 0: only the settling of the geometric bed under gravity moves grains,
    # a decaying sloshing (measured: |Q| <= 3.2e-3 before t = 2, <= 5e-4 after t = 5).
    # Bounds: 5e-3 throughout, 1e-3 after 5 t0 (1e-3 is a hundredth of one grain
    # hopping at sqrt(g d) across L = 10 d).
    scene = _scene(**{"fluid.u_star": 0.0, "run.duration": 6.0})
    summary = run_scene(scene, "liggghts", tmp_path)
    series = pd.read_csv(tmp_path / "timeseries.csv")
    assert summary["status"] == "ok"
    assert list(series["t"]) == pytest.approx(np.arange(0, 6.01, 0.5))
    assert series["flux"].abs().max() < 5e-3
    assert series.loc[series["t"] >= 5.0, "flux"].abs().max() < 1e-3
    assert series.loc[series["t"] >= 5.0, "kinetic_energy"].max() < 1e-5 * summary["n_grains"]
    for key in ("sim_time", "events", "events_per_second", "particle_steps_per_second",
                "loop_time_s", "overhead_s", "timestep_s", "t_contact_s", "stiffness",
                "si_units"):
        assert key in summary
    for name in ("in.liggghts", "bed.data", "screen.txt", "log.liggghts", "flux.txt"):
        assert (tmp_path / name).exists()


def test_spin_sign_of_a_grain_kicked_forward(tmp_path):
    # a grain in a pocket of the frozen floor, kicked along +x, climbs out rolling
    # forward: clockwise in the x-y plane (y up), so omega < 0 in our convention
    scene = _scene(**{"grains.size_distribution": "monodisperse", "fluid.profile": "none",
                      "run.duration": 0.4, "run.output_interval": 0.1,
                      "run.snapshot_interval": 0.1})
    fx, fy, fd = _floor(10.0)
    bed = Bed(np.append(fx, 5.0), np.append(fy, np.sqrt(0.75)), np.append(fd, 1.0),
              np.arange(len(fx) + 1) < len(fx), 10.0)
    v = np.zeros((bed.n, 2))
    v[-1, 0] = 1.0
    engine.run(scene, bed, tmp_path, velocities=v)
    snaps = read_snapshots(tmp_path)
    assert [s.t for s in snaps] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert snaps[-1].vx[-1] > 0 and snaps[-1].omega[-1] < -0.5
    assert np.all(snaps[-1].omega[:-1] == 0) and np.all(snaps[-1].vx[:-1] == 0)
    assert snaps[-1].diameter == pytest.approx(np.ones(bed.n))


def load_bed(scene):
    from pycoupling.bed import build_bed
    return build_bed(scene)


@pytest.mark.parametrize("ranks", [1, 2])
def test_broken_deck_is_an_engine_error(tmp_path, ranks):
    (tmp_path / "in.bad").write_text("units si\natom_style granular\nnot_a_command 1 2\n")
    with pytest.raises(EngineError) as info:
        watch_run(Command(ranks=ranks), "in.bad", tmp_path, wall_time_limit=30)
    assert type(info.value) is EngineError  # none of the specific kinds
    assert "ERROR" in info.value.first_error_line
    assert str(tmp_path) in str(info.value)


def test_too_large_time_step_is_refused_before_running(tmp_path):
    scene = _scene(**{"liggghts.timestep_fraction": 0.3})
    with pytest.raises(RefusedError, match="time step too large"):
        engine.run(scene, load_bed(scene), tmp_path)
    assert not (tmp_path / "screen.txt").exists()


def test_lost_grains_are_an_engine_error(tmp_path):
    # a mobile grain with nothing below it falls out through the bottom face
    scene = _scene(**{"run.duration": 3.0})
    bed = Bed(np.array([2.0, 6.0]), np.array([0.25, 0.5]), np.ones(2),
              np.array([True, False]), 10.0)
    with pytest.raises(LostGrainsError, match="grains were lost") as info:
        engine.run(scene, bed, tmp_path)
    assert "Lost atoms" in info.value.first_error_line


def test_kinetic_energy_blowup_stops_the_run(tmp_path):
    scene = _scene()
    deck = engine.build_deck(scene, load_bed(scene))
    for name, text in deck.files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(BlowUpError, match="kinetic energy blew up"):
        watch_run(Command(), "in.liggghts", tmp_path, 30, deck.n_atoms, deck.n_mobile,
                  ke_limit_j=1e-30)


def test_wall_clock_limit_stops_the_run(tmp_path):
    scene = _scene(**{"run.duration": 500.0, "run.wall_time_limit": 1.0})
    with pytest.raises(WallClockError, match="wall-clock limit"):
        engine.run(scene, load_bed(scene), tmp_path)


def test_two_ranks_run(tmp_path):
    scene = _scene(**{"box.width": 20, "liggghts.ranks": 2})
    series, extra = engine.run(scene, load_bed(scene), tmp_path)
    assert extra["ranks"] == 2 and len(series) == 5
