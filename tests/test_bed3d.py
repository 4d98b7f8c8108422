"""3D beds (box.dimensions = 3): deposited and random beds of the scenes, their
files, the checks a bed file passes, the bed surface of spheres, and the cost
estimates that refuse a scene before it runs."""
import math

import numpy as np
import pytest
from test_deposit3d import check_held_bed

from pycoupling.bed import (BED_HEADER, Bed, bed_surface_height, build_bed, check_bed,
                            deposition_seconds, overlaps, read_bed, write_bed)
from pycoupling.cli import main
from pycoupling.scene import ResourceError, SceneError, load_scene, memory_estimate


def scene3d(**over):
    base = {"box.dimensions": 3, "box.width": 8.0, "box.depth": 6.0, "bed.n_grains": 250}
    base.update(over)
    return load_scene("saltation-log", base)


def test_a_deposited_3d_bed_of_a_scene_has_no_overlaps_and_every_grain_is_held():
    scene = scene3d()
    bed = build_bed(scene)
    assert bed.dimensions == 3 and bed.depth == 6.0 and bed.width == 8.0
    assert bed.fixed.sum() == 8 * 6 and bed.n_mobile == 250
    # brute force over every image (tests/test_deposit3d.py): no overlap beyond
    # 1e-9 d, each grain held by three earlier ones, inside the periodic box
    check_held_bed(bed.x, bed.y, bed.z, bed.diameter, bed.fixed, 8.0, 6.0)
    assert overlaps(bed) == []
    check_bed(bed, scene)
    # the draws of the 2D bed: the diameters first, from the same seed
    flat = build_bed(load_scene("saltation-log", {"box.width": 8.0, "bed.n_grains": 250}))
    np.testing.assert_array_equal(bed.diameter[~bed.fixed], flat.diameter[~flat.fixed])
    again = build_bed(scene)
    np.testing.assert_array_equal(bed.y, again.y)
    assert not np.array_equal(bed.y, build_bed(scene3d(**{"bed.seed": 2})).y)


def test_a_3d_gas_fills_its_periodic_cube_without_overlaps():
    scene = load_scene("hard-disk-gas", {"box.dimensions": 3, "bed.n_grains": 600})
    bed = build_bed(scene)
    L = scene.width
    assert bed.dimensions == 3 and bed.depth == L and scene.height == L
    # monodisperse: the volume fraction is 0.3 to round-off
    assert bed.n * math.pi / 6 / L ** 3 == pytest.approx(0.3, rel=1e-12)
    for v in (bed.x, bed.y, bed.z):
        assert np.all((v >= 0) & (v < L))
    # all pairs, nearest image in x, y and z
    r = np.column_stack([bed.x, bed.y, bed.z])
    dr = r[:, None, :] - r[None, :, :]
    dr -= L * np.round(dr / L)
    dist = np.sqrt((dr ** 2).sum(-1)) + 2 * np.eye(bed.n)
    assert dist.min() >= 1.0 - 1e-9
    assert dist.min() < 1.05  # contacts through the boundaries were possible, and close
    check_bed(bed, scene)


def test_overlaps_of_a_gas_see_the_periodic_height():
    bed = Bed(np.array([1.0, 1.2]), np.array([0.1, 5.4]), np.ones(2), np.zeros(2, bool), 5.5,
              np.array([2.0, 2.0]), 5.5)
    assert overlaps(bed) == []  # y open: 5.3 d apart
    (i, j, ov), = overlaps(bed, height=5.5)  # y periodic: 0.2 d apart in y, 0.2 in x
    assert (i, j) == (0, 1) and ov == pytest.approx(1 - math.hypot(0.2, 0.2), abs=1e-12)


def test_a_3d_bed_file_round_trips_exactly(tmp_path):
    bed = build_bed(scene3d(**{"bed.n_grains": 60}))
    path = write_bed(bed, tmp_path / "bed.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == "# width=8.0 depth=6.0" and lines[1] == "x,y,z,diameter,fixed"
    back = read_bed(path)
    assert back.dimensions == 3 and back.width == bed.width and back.depth == bed.depth
    for name in ("x", "y", "z", "diameter", "fixed"):
        np.testing.assert_array_equal(getattr(back, name), getattr(bed, name))
    # 2D files keep their format
    flat = build_bed(load_scene("saltation-log", {"box.width": 8.0, "bed.n_grains": 20}))
    text = write_bed(flat, tmp_path / "flat.csv").read_text().splitlines()
    assert text[0] == "# width=8.0" and text[1] == BED_HEADER
    assert read_bed(tmp_path / "flat.csv").dimensions == 2


def test_bed_files_of_the_other_dimension_are_refused_naming_the_file(tmp_path, capsys):
    flat = write_bed(build_bed(load_scene("saltation-log", {"box.width": 8.0,
                                                           "bed.n_grains": 20})),
                     tmp_path / "flat.csv")
    deep = write_bed(build_bed(scene3d(**{"bed.n_grains": 20})), tmp_path / "deep.csv")
    with pytest.raises(SceneError, match=r"'.*flat.csv' is a 2D bed \(no z column\)"):
        build_bed(scene3d(**{"bed.method": "file", "bed.file": str(flat)}))
    with pytest.raises(SceneError, match=r"'.*deep.csv' is a 3D bed"):
        build_bed(load_scene("saltation-log", {"box.width": 8.0, "bed.method": "file",
                                               "bed.file": str(deep)}))
    # on the command line: exit 2, one line naming the file, nothing written
    for scene, bed, what in ((["--set", "box.dimensions=3", "--set", "box.depth=6"], flat, "2D"),
                             ([], deep, "3D")):
        out = tmp_path / f"run{what}"
        code = main(["run", "saltation-log", "--engine", "liggghts", "--out", str(out), "--bed",
                     str(bed), "--set", "box.width=8", *scene])
        err = capsys.readouterr().err
        assert code == 2 and str(bed) in err and f"is a {what} bed" in err
        assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_a_3d_bed_file_must_fit_the_span(tmp_path):
    bed = build_bed(scene3d(**{"bed.n_grains": 20}))
    with pytest.raises(SceneError, match="depth = 6.0 does not match box.depth = 7.0"):
        check_bed(bed, scene3d(**{"box.depth": 7.0}), "b.csv")
    big = Bed(bed.x, bed.y, bed.diameter * 1.5, bed.fixed, bed.width, bed.z, bed.depth)
    with pytest.raises(SceneError, match="box.depth = 6 is not allowed with bed file 'b.csv'"):
        check_bed(big, scene3d(), "b.csv")
    out = Bed(bed.x, bed.y, bed.diameter, bed.fixed, bed.width, bed.z + 6.0, bed.depth)
    with pytest.raises(SceneError, match=r"column z: 6.5 is not allowed: .* in \[0, 6.0\)"):
        check_bed(out, scene3d())
    (tmp_path / "bad.csv").write_text("# width=8.0\nx,y,z,diameter,fixed\n1,1,1,1,0\n")
    with pytest.raises(SceneError, match="no 'depth' in its first line"):
        read_bed(tmp_path / "bad.csv")


def test_bed_surface_of_a_cubic_lattice_of_spheres():
    """Unit spheres on a simple cubic lattice, 8 layers of 10 x 6: at a distance
    u from a layer's centre the plane's solid fraction is pi (1/4 - u^2); its
    median over whole layers is pi (1/4 - 1/16) = 3 pi / 16 (|u| <= 1/4 half the
    time), half of it is reached at u = sqrt(1/4 - 3/32) = 0.3953 above the top
    layer's centre.  The tolerance is the profile's resolution, 0.02 d.  The
    2D rule (chords over L) on the same heights gives another value."""
    x, y, z = np.meshgrid(np.arange(10) + 0.5, np.arange(8) + 0.5, np.arange(6) + 0.5)
    y = y.ravel()
    d = np.ones(len(y))
    expected = 7.5 + math.sqrt(0.25 - 3.0 / 32.0)
    assert bed_surface_height(y, d, 10.0, depth=6.0) == pytest.approx(expected, abs=0.021)
    # the 2D rule on one slab of the lattice: sqrt(1/4 - 3/64) = 0.4507 above the top
    one = (z.ravel() == 0.5)
    assert bed_surface_height(y[one], d[one], 10.0) == pytest.approx(7.5 + 0.4507, abs=0.021)


def test_bed_surface_of_a_deposited_3d_bed_lies_in_its_top_layer():
    bed = build_bed(scene3d())
    y_s = bed_surface_height(bed.y, bed.diameter, bed.width, depth=bed.depth)
    mobile = bed.y[~bed.fixed]
    # 250 spheres of mean volume pi/6 at solid fraction 0.58 over 8 x 6 d fill
    # 4.7 d above the bottom layer (top near 0.5 d): y_s near 5, below the top grains
    assert 4.5 < y_s < 6.0 and y_s < mobile.max()
    assert np.mean(mobile > y_s) < 0.15


def test_memory_and_deposition_time_of_3d_scenes_are_refused_up_front():
    small = scene3d()
    est = memory_estimate(small)
    assert est["grains"] == 250 + 8 * 6  # the bottom layer
    # cells of 1.1 x 1.1 d (the largest grain and a margin): 8/1.21 x 6/1.21
    # columns, up to 40 d above a bed of
    # 250 pi/6 (1 + w^2) / (8 x 6 x 0.58) + 1 = 5.73 d  (E[d^3] = 1 + w^2 for w = 0.1)
    height = 250 * math.pi / 6 * 1.01 / (48 * 0.58) + 1.0
    assert est["cells"] == pytest.approx((8 / 1.21) * (6 / 1.21) * (height + 40) / 1.21,
                                          rel=1e-9)
    from pycoupling.scene import check_resources
    check_resources(small, memory=10 * est["bytes"])
    with pytest.raises(ResourceError, match=r"box.width = 8 d and box.depth = 6 d .* more than"):
        check_resources(small, memory=int(est["bytes"] / 2))
    # a 1e6 x 1e6 d floor: 1e12 bottom spheres
    wide = scene3d(**{"box.width": 1e6, "box.depth": 1e6})
    assert memory_estimate(wide)["grains"] == pytest.approx(1e12, rel=1e-9)
    with pytest.raises(ResourceError, match="PiB of memory"):
        check_resources(wide, memory=64 * 2 ** 30)
    # 1e7 grains in a 20 x 20 d column: (1e7 + 400)^2 / 324 pairs at 0.7 us, 2.5 days
    tall = scene3d(**{"box.width": 20.0, "box.depth": 20.0, "bed.n_grains": 10_000_000})
    n = 10_000_400
    assert deposition_seconds(tall) == pytest.approx(3e-5 * n + 7e-7 * n * n / 324, rel=1e-12)
    with pytest.raises(ResourceError, match=r"box.width = 20 d and box.depth = 20 d: .* 2.5 days"):
        build_bed(tall)  # refused before depositing a single grain
    assert deposition_seconds(small) < 0.1
    assert deposition_seconds(load_scene("hard-disk-gas", {"box.dimensions": 3})) == 0.0


@pytest.mark.parametrize("over, key", [
    ({"box.depth": 0.9}, "box.depth = 0.9"),           # a span thinner than a grain
    ({"box.depth": 4.0}, "box.depth = 4.0"),           # thinner than 4 grains (the cells)
    ({"box.periodic_y": True}, "box.periodic_y = True"),
    ({"box.depth": None}, "box.depth = None")])
def test_bad_3d_saltation_scenes_are_refused(over, key, tmp_path, capsys):
    with pytest.raises(SceneError, match=key.replace("(", r"\(")):
        load_scene("saltation-log-3d", over)
    value = "none" if over[next(iter(over))] is None else str(over[next(iter(over))]).lower()
    code = main(["run", "saltation-log-3d", "--out", str(tmp_path / "r"), "--set",
                 f"{next(iter(over))}={value}"])
    assert code == 2 and next(iter(over)) in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_an_engine_that_does_not_run_3d_refuses_a_3d_scene_before_anything_runs(
        tmp_path, monkeypatch):
    """Each engine module lists the dimensions it runs (DIMENSIONS); without
    the list, 2D only."""
    from pycoupling.liggghts import engine as liggghts_engine
    from pycoupling.runner import run_scene

    monkeypatch.setattr(liggghts_engine, "DIMENSIONS", (2,))
    with pytest.raises(SceneError, match="box.dimensions = 3 is not allowed with the liggghts"):
        run_scene(scene3d(), "liggghts", tmp_path / "r")
    monkeypatch.delattr(liggghts_engine, "DIMENSIONS")
    with pytest.raises(SceneError, match="engine: 2 \\(it does not run 3D scenes\\)"):
        run_scene(scene3d(), "liggghts", tmp_path / "r")
    assert not (tmp_path / "r").exists()
