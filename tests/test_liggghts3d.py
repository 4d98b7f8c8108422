"""LIGGGHTS in 3D (box.dimensions = 3): the deck against its golden file, its
frame (the scene's span z is LIGGGHTS y, periodic), 3D snapshots in the
scene's frame, and the real binary (marked liggghts): a 3D bed at rest stays
at rest, a grain held at a height reaches u_f(h), a kicked grain rolls forward."""
from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pycoupling.bed import Bed, read_bed
from pycoupling.fluid import fluid_velocity
from pycoupling.liggghts import engine
from pycoupling.liggghts.deck import build_deck
from pycoupling.liggghts.engine import snapshot_from_dump
from pycoupling.runner import run_scene
from pycoupling.scene import SceneError, load_scene
from pycoupling.snapshots import PVD_FILE, Snapshot, read_snapshots, write_snapshot

DATA = Path(__file__).parent / "data"
GOLDEN = Path(__file__).parent / "golden"
binary = pytest.mark.skipif(shutil.which("liggghts") is None,
                            reason="the liggghts binary is not installed")


def small(**over):
    """saltation-log-3d in a 6 x 5 d box (the bed of tests/data/bed3d.csv)."""
    base = {"box.width": 6.0, "box.depth": 5.0, "bed.n_grains": 40}
    base.update(over)
    return load_scene("saltation-log-3d", base)


def test_3d_deck_matches_golden():
    """Regenerate with PYCOUPLING_UPDATE_GOLDEN=1 after a deliberate change."""
    text = build_deck(small(), read_bed(DATA / "bed3d.csv")).files["in.liggghts"]
    golden = GOLDEN / "saltation-3d.in.liggghts"
    if os.environ.get("PYCOUPLING_UPDATE_GOLDEN"):
        golden.write_text(text)
    assert text == golden.read_text()


def test_3d_deck_frees_the_span_and_maps_the_frame():
    bed = read_bed(DATA / "bed3d.csv")
    deck = build_deck(small(), bed)
    text = deck.files["in.liggghts"]
    flat = build_deck(load_scene("saltation-log", {"box.width": 6.0, "bed.n_grains": 10}),
                      Bed(np.array([3.0]), np.array([1.0]), np.ones(1), np.zeros(1, bool), 6.0))
    assert "all planeforce" not in text and "all planeforce" in flat.files["in.liggghts"]
    assert "boundary        p p fm" in text
    assert "boundary        p f fm" in flat.files["in.liggghts"]
    # the same drag and gravity as the slab: height along LIGGGHTS z
    assert "variable        h atom (z-" in text and "vector 0.0 0.0 -1.0" in text
    # the flux per d of span: sum m v_x / (m0 L D sqrt(g d)), L = 6, D = 5
    u = deck.units
    assert f"variable        flux equal c_mvx/{u.mass_kg * 6.0 * 5.0 * u.velocity_m_s!r}" in text
    assert "L D" in deck.meta["flux_per"]
    data = deck.files["bed.data"].splitlines()
    assert f"0.0 {5.0 * u.length_m!r} ylo yhi" in data
    atoms = np.array([[float(v) for v in line.split()]
                      for line in data[data.index("Atoms") + 2:]])
    np.testing.assert_array_equal(atoms[:, 1] == 2, bed.fixed)
    np.testing.assert_allclose(atoms[:, 4:7] / u.length_m,
                               np.column_stack([bed.x, bed.z, bed.y]), rtol=1e-14)
    # y_s from the plane's solid fraction of the 3D bed
    from pycoupling.bed import bed_surface_height
    assert deck.surface == bed_surface_height(bed.y, bed.diameter, 6.0, depth=5.0)


def test_3d_deck_velocities_go_to_the_liggghts_axes():
    bed = Bed(np.array([1.0, 3.0]), np.array([2.0, 2.0]), np.ones(2), np.array([True, False]),
              6.0, np.array([1.0, 4.0]), 5.0)
    deck = build_deck(small(), bed, velocities=np.array([[9.0, 9.0, 9.0], [1.0, 2.0, 3.0]]),
                      surface=0.5)
    data = deck.files["bed.data"].splitlines()
    rows = [line.split() for line in data[data.index("Velocities") + 2:]]
    v0 = deck.units.velocity_m_s
    assert [float(r) for r in rows[0][1:]] == [0.0] * 6  # fixed grains stay at rest
    # scene (v_x, v_y up, v_z span) = LIGGGHTS (vx, vz, vy)
    np.testing.assert_allclose([float(r) for r in rows[1][1:4]], np.array([1.0, 3.0, 2.0]) * v0)


def test_a_bed_of_the_other_dimension_is_refused():
    bed = read_bed(DATA / "bed3d.csv")
    with pytest.raises(SceneError, match="box.dimensions = 2 is not allowed with a 3D bed"):
        build_deck(load_scene("saltation-log", {"box.width": 6.0}), bed)


def test_3d_dump_becomes_a_snapshot_in_the_scene_frame():
    """(x, y, z) = (x_L, z_L, y_L); the spin, a pseudovector under that
    reflection, is -(omegax_L, omegaz_L, omegay_L) (pycoupling.liggghts.engine)."""
    deck = build_deck(small(), read_bed(DATA / "bed3d.csv"))
    u = deck.units
    frame = pd.DataFrame({"id": [2, 1], "type": [1, 2],
                          "x": [1e-3, 2e-3], "y": [3e-3, 4e-3], "z": [5e-3, 6e-3],
                          "vx": [1.0, 0.0], "vy": [2.0, 0.0], "vz": [3.0, 0.0],
                          "omegax": [10.0, 0.0], "omegay": [20.0, 0.0], "omegaz": [30.0, 0.0],
                          "radius": [0.5e-3, 0.5e-3]})
    snap = snapshot_from_dump(frame, 1.5, deck)
    assert snap.dimensions == 3 and snap.t == 1.5
    np.testing.assert_allclose(snap.x, [2.0, 1.0])  # sorted by id
    np.testing.assert_allclose(snap.y, [6.0, 5.0])
    np.testing.assert_allclose(snap.z, [4.0, 3.0])
    np.testing.assert_allclose([snap.vx[1], snap.vy[1], snap.vz[1]],
                               np.array([1.0, 3.0, 2.0]) / u.velocity_m_s)
    np.testing.assert_allclose(snap.omega[1], -np.array([10.0, 30.0, 20.0]) * u.time_s)
    assert list(snap.fixed) == [True, False]


def test_3d_snapshots_round_trip_and_2d_files_keep_their_form(tmp_path):
    rng = np.random.default_rng(0)
    n = 5
    three = Snapshot(0.5, *rng.uniform(0, 1, (4, n)), rng.normal(size=(n, 3)), np.ones(n),
                     np.zeros(n, bool), None, rng.uniform(0, 1, n), rng.normal(size=n))
    write_snapshot(tmp_path / "a" / "snapshots", 0, three)
    (back,) = read_snapshots(tmp_path / "a")
    assert back.dimensions == 3 and back.t == 0.5
    for name in ("x", "y", "z", "vx", "vy", "vz", "omega", "diameter", "fixed"):
        np.testing.assert_array_equal(getattr(back, name), getattr(three, name))
    assert "z the span" in (tmp_path / "a" / "snapshots" / PVD_FILE).read_text()
    flat = Snapshot(0.5, *rng.uniform(0, 1, (4, n)), rng.normal(size=n), np.ones(n),
                    np.zeros(n, bool))
    write_snapshot(tmp_path / "b" / "snapshots", 0, flat)
    (back,) = read_snapshots(tmp_path / "b")
    assert back.dimensions == 2 and back.omega.shape == (n,) and back.z is None
    assert "z the span" not in (tmp_path / "b" / "snapshots" / PVD_FILE).read_text()
    bad = Snapshot(0.5, *rng.uniform(0, 1, (4, n)), rng.normal(size=n), np.ones(n),
                   np.zeros(n, bool), None, np.zeros(n), np.zeros(n))
    with pytest.raises(ValueError, match="3-vector"):
        write_snapshot(tmp_path / "c", 0, bad)


# -- the real binary ---------------------------------------------------------------
def lattice_floor(width: int, depth: int):
    """Fixed unit spheres on a square lattice of spacing 1 d, centres at y = 0."""
    x, z = np.meshgrid(np.arange(width) + 0.5, np.arange(depth) + 0.5, indexing="ij")
    return x.ravel(), np.zeros(x.size), z.ravel()


@pytest.mark.liggghts
@binary
def test_a_3d_bed_without_fluid_stays_at_rest(tmp_path):
    """u* = 0: only the settling of the geometric bed under gravity moves grains.
    Measured on this bed (seed 1; 250 grains in 8 x 6 d): |Q| at most 1.4e-3
    (in the first t0), 3.7e-4 after 5 t0, the kinetic energy 1.7e-6 m g d after
    5 t0, no grain displaced by more than 0.024 d (seeds 2 and 3: 0.07 and
    0.14 d, one grain still rolling at 0.075 sqrt(g d) at 5 t0 in seed 3).
    Bounds: as in 2D, 5e-3 throughout, and 1e-3 after 5 t0, here one grain
    moving at 0.05 sqrt(g d) in the box (Q is per d of span: / (L D) = 48);
    1e-5 m g d per grain after 5 t0; displacements below 0.2 d."""
    scene = load_scene("saltation-log-3d", {"box.width": 8.0, "box.depth": 6.0,
                                            "bed.n_grains": 250, "fluid.u_star": 0.0,
                                            "run.duration": 6.0, "run.snapshot_interval": 6.0})
    summary = run_scene(scene, "liggghts", tmp_path)
    series = pd.read_csv(tmp_path / "timeseries.csv")
    assert summary["status"] == "ok" and summary["dimensions"] == 3
    assert list(series["t"]) == pytest.approx(np.arange(0, 6.01, 0.5))
    assert series["flux"].abs().max() < 5e-3
    assert series.loc[series["t"] >= 5.0, "flux"].abs().max() < 1e-3
    assert series.loc[series["t"] >= 5.0, "kinetic_energy"].max() < 1e-5 * summary["n_grains"]
    start, end = read_bed(tmp_path / "bed.csv"), read_snapshots(tmp_path)[-1]
    assert end.dimensions == 3
    dx = (end.x - start.x + 4.0) % 8.0 - 4.0
    dz = (end.z - start.z + 3.0) % 6.0 - 3.0
    assert np.max(np.sqrt(dx ** 2 + (end.y - start.y) ** 2 + dz ** 2)) < 0.2


@pytest.mark.liggghts
@binary
@pytest.mark.parametrize("profile,u_star,law", [("log", 0.3, "linear"),
                                                ("parabolic", 0.05, "quadratic")])
def test_a_grain_held_at_a_height_reaches_the_fluid_velocity_in_3d(tmp_path, profile, u_star,
                                                                   law):
    """Gravity off: free grains keep their heights and spans.  As in 2D, after
    12 tau the linear drag leaves exp(-12) = 6e-6 of the initial lag, the
    quadratic one u / (1 + 12 u) (the exact solution).  The series' flux is the
    grains' sum (m_i/m) v_x,i over L D, to its six digits."""
    scene = load_scene("saltation-log-3d", {
        "box.width": 10.0, "box.depth": 6.0, "bed.n_grains": 10, "fluid.profile": profile,
        "fluid.u_star": u_star, "fluid.drag_law": law, "box.gravity": 0.0,
        "run.duration": 12.0, "run.output_interval": 1.0, "run.snapshot_interval": 12.0})
    fx, fy, fz = lattice_floor(10, 6)
    heights = np.array([1.1, 2.4, 3.7, 5.0, 6.3, 8.0, 15.0, 25.0])
    spans = np.linspace(0.3, 5.6, len(heights))
    x = np.concatenate([fx, np.linspace(0.5, 9.0, len(heights))])
    y = np.concatenate([fy, heights])
    z = np.concatenate([fz, spans])
    d = np.ones(len(x))
    bed = Bed(x, y, d, np.arange(len(x)) < len(fx), 10.0, z, 6.0)
    surface = 0.5
    series, _ = engine.run(scene, bed, tmp_path, surface=surface)
    snap = read_snapshots(tmp_path)[-1]
    assert snap.t == pytest.approx(12.0) and snap.dimensions == 3
    mobile = ~snap.fixed
    expected = fluid_velocity(snap.y[mobile] - surface, scene.fluid)
    assert np.all(expected > 0)
    np.testing.assert_allclose(snap.y[mobile], heights, atol=1e-9)
    np.testing.assert_allclose(snap.z[mobile], spans, atol=1e-9)
    assert np.abs(snap.vy[mobile]).max() < 1e-12 and np.abs(snap.vz[mobile]).max() < 1e-12
    if law == "linear":  # 6e-6 from the finite relaxation time
        np.testing.assert_allclose(snap.vx[mobile], expected, rtol=2e-5)
    else:  # the time step's error is ~1e-5
        exact = expected - expected / (1.0 + expected * 12.0)
        np.testing.assert_allclose(snap.vx[mobile], exact, rtol=1e-4)
    flux = float(np.sum(snap.diameter[mobile] ** 3 * snap.vx[mobile])) / (10.0 * 6.0)
    assert series["flux"].iloc[-1] == pytest.approx(flux, rel=1e-5)


@pytest.mark.liggghts
@binary
def test_a_grain_kicked_forward_rolls_forward_in_3d(tmp_path):
    """A grain in the pocket of four fixed spheres, kicked along +x, climbs out
    rolling forward: clockwise seen from +z (y up), so omega_z < 0, as in 2D;
    the pocket is symmetric in z, so it neither turns about x nor drifts in z."""
    scene = load_scene("saltation-log-3d", {
        "box.width": 8.0, "box.depth": 6.0, "bed.n_grains": 10,
        "grains.size_distribution": "monodisperse", "fluid.profile": "none",
        "run.duration": 0.4, "run.output_interval": 0.1, "run.snapshot_interval": 0.1})
    fx, fy, fz = lattice_floor(8, 6)
    bed = Bed(np.append(fx, 4.0), np.append(fy, math.sqrt(0.5)), np.ones(len(fx) + 1),
              np.arange(len(fx) + 1) < len(fx), 8.0, np.append(fz, 3.0), 6.0)
    v = np.zeros((bed.n, 3))
    v[-1, 0] = 1.0
    engine.run(scene, bed, tmp_path, velocities=v)
    snaps = read_snapshots(tmp_path)
    assert [s.t for s in snaps] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    last = snaps[-1]
    assert last.vx[-1] > 0 and last.omega[-1, 2] < -0.5
    assert abs(last.omega[-1, 0]) < 1e-6 * abs(last.omega[-1, 2])
    assert abs(last.vz[-1]) < 1e-9 and abs(last.z[-1] - 3.0) < 1e-9
    assert np.all(last.omega[:-1] == 0) and np.all(last.vx[:-1] == 0)
