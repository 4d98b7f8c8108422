"""The LIGGGHTS deck, units, contact calibration and parsers: no binary needed."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from pycoupling.bed import Bed, read_bed
from pycoupling.liggghts import deck as deckmod
from pycoupling.liggghts.deck import build_deck
from pycoupling.liggghts.engine import preflight, snapshot_from_dump
from pycoupling.liggghts.launch import Command
from pycoupling.liggghts.parse import (first_error_line, parse_loop_time, parse_thermo,
                                       parse_version, read_dump, read_series)
from pycoupling.liggghts.units import (calibrate_contact, hertz_input_restitution,
                                       hertz_reduced_contact, scene_units)
from pycoupling.errors import EngineError
from pycoupling.scene import Scene, SceneError, load_scene

DATA = Path(__file__).parent / "data"
GOLDEN = Path(__file__).parent / "golden"


@pytest.mark.parametrize("name,overrides", [
    ("default", {}),
    # Y = 2.05 GPa: above LIGGGHTS' 1 GPa limit, so the deck says 'hard_particles yes'
    ("hard", {"liggghts.t_contact": 0.002})])
def test_scene_deck_matches_golden(name, overrides):
    """Regenerate with PYCOUPLING_UPDATE_GOLDEN=1 after a deliberate change."""
    deck = build_deck(Scene().replace(**overrides), read_bed(DATA / "default_bed.csv"))
    text = deck.files["in.liggghts"]
    golden = GOLDEN / f"{name}.in.liggghts"
    if os.environ.get("PYCOUPLING_UPDATE_GOLDEN"):
        golden.write_text(text)
    assert text == golden.read_text()


def test_deck_numbers_follow_the_scene():
    bed = read_bed(DATA / "default_bed.csv")
    deck = build_deck(Scene(), bed)
    u = deck.units
    assert u.time_s == pytest.approx(math.sqrt(1e-3 / 9.81))
    assert u.mass_kg == pytest.approx(2650 * math.pi / 6 * 1e-9)
    # dt = t_contact / 20 divides the output interval exactly
    assert deck.dt_s == pytest.approx(0.05 * 0.01 * u.time_s)
    assert deck.output_steps * deck.dt_s == pytest.approx(0.5 * u.time_s, rel=1e-12)
    assert deck.steps == 200 * deck.output_steps
    data = deck.files["bed.data"].splitlines()
    assert f"{bed.n} atoms" in data
    atoms = [line.split() for line in data[data.index("Atoms") + 2:]]
    assert len(atoms) == bed.n
    types = np.array([int(a[1]) for a in atoms])
    np.testing.assert_array_equal(types == 2, bed.fixed)
    np.testing.assert_allclose([float(a[2]) for a in atoms], bed.diameter * 1e-3)
    np.testing.assert_allclose([float(a[6]) for a in atoms], bed.y * 1e-3)
    assert all(a[5] == "0.0" for a in atoms)  # every centre on the slab plane


@pytest.mark.parametrize("profile,law", [("log", "linear"), ("log", "quadratic"),
                                         ("parabolic", "linear"), ("parabolic", "quadratic")])
def test_drag_block_for_both_profiles_and_laws(profile, law):
    scene = load_scene("saltation-log", {"fluid.profile": profile, "fluid.drag_law": law,
                                         "box.width": 10, "bed.n_grains": 40})
    bed = Bed(np.array([5.0]), np.array([1.0]), np.ones(1), np.zeros(1, bool), 10.0)
    text = build_deck(scene, bed, surface=0.5).files["in.liggghts"]
    assert "fix             drag mobile addforce v_fx 0.0 0.0" in text
    if profile == "log":  # the guarded logarithm: ln(1) where h <= h0
        assert "ln(v_above*v_h/" in text and "+(1-v_above))" in text
    assert ("abs(v_uf-vx)" in text) == (law == "quadratic")
    assert text.index("fix             drag") < text.index("fix             freeze")
    assert text.index("fix             gravity") < text.index("fix             freeze")


def test_no_drag_block_without_fluid():
    scene = load_scene("saltation-log", {"fluid.u_star": 0.0, "box.width": 10})
    bed = Bed(np.array([5.0]), np.array([1.0]), np.ones(1), np.zeros(1, bool), 10.0)
    assert "addforce" not in build_deck(scene, bed).files["in.liggghts"]


def test_hertz_reduced_contact_matches_the_undamped_solution():
    # x'' = -x^1.5: x_max = (5/4)^(2/5), duration 2 x_max int_0^1 dx/sqrt(1 - x^2.5)
    integral = math.sqrt(math.pi) * math.gamma(1.4) / math.gamma(0.9)
    e, s = hertz_reduced_contact(0.0)
    assert e == pytest.approx(1.0, abs=1e-8)
    assert s == pytest.approx(2 * 1.25 ** 0.4 * integral, rel=1e-7)
    # the classic 2.868 (m*^2 / (R* E*^2 v))^(1/5) with T = (3 m*/(4 E* sqrt(R* v)))^(2/5)
    assert s * 0.75 ** 0.4 == pytest.approx(2.868, abs=1e-3)


@pytest.mark.parametrize("r", [0.1, 0.5, 0.8, 0.95])
def test_hertz_restitution_calibration(r):
    e_in, s = hertz_input_restitution(r)
    from pycoupling.liggghts.units import beta_of_restitution
    assert hertz_reduced_contact(beta_of_restitution(e_in))[0] == pytest.approx(r, abs=1e-6)
    assert s > hertz_reduced_contact(0.0)[1]  # damping lengthens the contact


@pytest.mark.parametrize("model", ["hertz", "hooke"])
def test_harder_contact_for_shorter_duration(model):
    soft = load_scene("saltation-log", {"liggghts.contact_model": model,
                                        "liggghts.t_contact": 0.02})
    hard = load_scene("saltation-log", {"liggghts.contact_model": model,
                                        "liggghts.t_contact": 0.01})
    ratio = calibrate_contact(hard).youngs_modulus / calibrate_contact(soft).youngs_modulus
    # Hertz: t ~ Y^(-2/5), so Y ~ t^(-5/2); Hooke: t ~ k^(-1/2), k ~ Y^(4/5): Y ~ t^(-5/2) too
    assert ratio == pytest.approx(2 ** 2.5, rel=1e-6)


def test_restitution_zero_is_refused():
    scene = load_scene("saltation-log", {"grains.restitution": 0.0})
    with pytest.raises(SceneError, match="grains.restitution"):
        calibrate_contact(scene)


@pytest.mark.parametrize("over,key", [({"box.lid": 20.0}, "box.lid"),
                                      ({"fluid.bed_surface": "measured"}, "fluid.bed_surface")])
def test_unsupported_scenes_are_refused(over, key):
    scene = load_scene("saltation-log", {"box.width": 10, **over})
    bed = Bed(np.array([5.0]), np.array([1.0]), np.ones(1), np.zeros(1, bool), 10.0)
    with pytest.raises(SceneError, match=key):
        build_deck(scene, bed)


def test_gas_scene_is_refused():
    scene = load_scene("hard-disk-gas")
    bed = Bed(np.array([5.0]), np.array([1.0]), np.ones(1), np.zeros(1, bool), scene.width)
    with pytest.raises(SceneError, match="random"):
        build_deck(scene, bed)


def test_preflight_refuses_large_time_step_and_narrow_box(tmp_path):
    bed = read_bed(DATA / "default_bed.csv")
    scene = Scene(**{})
    preflight(scene, bed, build_deck(scene, bed), tmp_path)  # the default passes
    big = scene.replace(**{"liggghts.timestep_fraction": 0.2})
    with pytest.raises(EngineError, match="time step too large") as info:
        preflight(big, bed, build_deck(big, bed), tmp_path)
    assert str(tmp_path) in str(info.value)
    narrow = load_scene("saltation-log", {"box.width": 5, "liggghts.ranks": 2})
    small = Bed(np.array([2.0]), np.array([1.0]), np.ones(1), np.zeros(1, bool), 5.0)
    with pytest.raises(EngineError, match="box too small"):
        preflight(narrow, small, build_deck(narrow, small), tmp_path)


def test_command_comes_from_the_scene():
    one = Command.from_scene(load_scene("saltation-log"))
    assert one.argv("in.x")[-4:] == ["-in", "in.x", "-log", "log.liggghts"]
    assert "mpirun" not in " ".join(one.argv("in.x"))
    two = Command.from_scene(load_scene("saltation-log", {"liggghts.ranks": 2,
                                                          "liggghts.mpi_launcher":
                                                          "mpirun --oversubscribe"}))
    argv = two.argv("in.x")
    assert argv[:4] == ["mpirun", "--oversubscribe", "-np", "2"]


# -- parsers on small committed logs --------------------------------------------
def test_parse_thermo_and_loop_time():
    text = (DATA / "liggghts_screen_ok.txt").read_text()
    thermo = parse_thermo(text)
    assert list(thermo.columns) == ["Step", "Atoms", "ke", "flux"]
    assert list(thermo["Step"]) == [0, 1000, 2000, 3000, 4000]
    assert thermo["flux"].iloc[1] == pytest.approx(0.0638321777947148, rel=1e-14)
    loop = parse_loop_time(text)
    assert loop == {"loop_time_s": pytest.approx(0.0369579), "procs": 1, "steps": 4000,
                    "atoms": 50}
    assert first_error_line(text) is None


def test_parse_version_from_the_screen_output():
    text = (DATA / "liggghts_screen_ok.txt").read_text()
    assert parse_version(text) == ("LIGGGHTS-PUBLIC 3.8.0, compiled 2022-01-26-19:42:32 by "
                                   "buildd, git commit unknown")
    other = text.replace("3.8.0", "3.9.1")  # read from the output, not assumed
    assert parse_version(other).startswith("LIGGGHTS-PUBLIC 3.9.1,")
    assert parse_version("Reading data file ...\n") is None


def test_templates_are_package_data():
    """Read through importlib.resources from the package, not from the source tree."""
    from importlib import resources

    names = {p.name for p in resources.files("pycoupling.liggghts").joinpath(
        deckmod.TEMPLATE_DIR).iterdir()}
    assert {"slab.in", "gravity.in", "drag_log.in", "drag_parabolic.in", "contact_hertz.in",
            "contact_hooke.in", "dump_snapshots.in", "dump_vtk.in"} <= names


def test_parse_thermo_skips_warning_lines():
    text = (DATA / "liggghts_screen_warning.txt").read_text()
    assert list(parse_thermo(text)["Step"]) == [0, 1000, 2000, 3000, 4000]
    assert first_error_line(text) is None


def test_first_error_line_of_a_broken_deck_and_of_lost_grains():
    bad = (DATA / "liggghts_screen_error.txt").read_text()
    assert first_error_line(bad).startswith("ERROR: Unknown command: not_a_command")
    assert parse_loop_time(bad) is None
    lost = (DATA / "liggghts_screen_lost.txt").read_text()
    assert "Lost atoms" in first_error_line(lost)


def test_read_series():
    series = read_series(DATA / "liggghts_flux.txt")
    assert list(series.columns) == ["step", "flux", "kinetic_energy", "rotational_energy",
                                    "contacts"]
    assert list(series["step"]) == [0, 1000, 2000, 3000, 4000]
    assert series["flux"].iloc[2] == pytest.approx(0.128369)


def test_read_dump_and_convert_to_snapshot():
    step, frame = read_dump(DATA / "liggghts_dump.txt")
    assert step == 4000 and len(frame) == 50
    scene = load_scene("saltation-log", {"box.width": 10, "bed.n_grains": 40})
    bed = Bed(np.array([5.0]), np.array([1.0]), np.ones(1), np.zeros(1, bool), 10.0)
    deck = build_deck(scene, bed)
    snap = snapshot_from_dump(frame, 2.0, deck)
    assert np.count_nonzero(snap.fixed) == 10
    assert np.all((snap.diameter > 0.89) & (snap.diameter < 1.11))
    assert np.all((snap.x >= 0) & (snap.x <= 10))
    # spin about the slab normal: omega_2D = -omega_y (z_2D = x cross z = -y in LIGGGHTS)
    np.testing.assert_allclose(snap.omega, -frame.sort_values("id")["omegay"] * deck.units.time_s)
