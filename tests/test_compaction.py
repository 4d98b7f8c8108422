"""The bed's compaction measure (pycoupling.bed.band_fraction,
pycoupling.results.bed_compaction): the band's solid fraction against lattices
whose fraction is exact, and a run folder's record."""
import math

import numpy as np
import pytest

from pycoupling.bed import band_fraction
from pycoupling.errors import StateError
from pycoupling.results import bed_compaction
from pycoupling.runner import run_scene
from pycoupling.scene import load_scene


def test_the_band_fraction_of_square_and_cubic_lattices():
    """Unit disks on a square lattice of spacing 1 cover pi/4 of the plane, unit
    spheres on a cubic one pi/6 of space; a band of 4 d (4 periods) below a
    surface at the lattice's top averages the height profile over whole periods.
    Tolerance 1e-3: the heights are 0.01 d apart, and the chords' square-root
    ends are where the sampled mean errs most."""
    cols, rows = 20, 12
    x, y = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
    d = np.ones(x.size)
    assert band_fraction(y.ravel(), d, float(cols), None, 11.0) == pytest.approx(
        math.pi / 4, abs=1e-3)
    x3, y3, z3 = np.meshgrid(np.arange(6) + 0.5, np.arange(rows) + 0.5, np.arange(5) + 0.5)
    assert band_fraction(y3.ravel(), np.ones(x3.size), 6.0, 5.0, 11.0) == pytest.approx(
        math.pi / 6, abs=1e-3)


def test_a_run_records_its_bed_at_the_start_and_at_its_last_snapshot(tmp_path):
    """A short edmd run with a snapshot at its end: the start is the run's
    bed.csv, the end its last snapshot, and the sink their surfaces' difference."""
    scene = load_scene("saltation-log", ["bed.n_grains=120", "box.width=20",
                                         "run.duration=2", "run.snapshot_interval=2",
                                         "fluid.u_star=0.5"])
    run_scene(scene, "edmd", tmp_path / "run")
    rec = bed_compaction(tmp_path / "run")
    assert rec["t"] == pytest.approx(2.0)
    assert rec["sink"] == pytest.approx(rec["surface_start"] - rec["surface_end"])
    # a deposition bed of disks: between the square (0.785) and the hexagonal (0.907) packing
    assert 0.75 < rec["phi_start"] < 0.91 and 0.75 < rec["phi_end"] < 0.91
    with pytest.raises(StateError, match="no snapshots"):
        quiet = load_scene("saltation-log", ["bed.n_grains=120", "box.width=20",
                                             "run.duration=1", "fluid.u_star=0.5"])
        run_scene(quiet, "edmd", tmp_path / "quiet")
        bed_compaction(tmp_path / "quiet")
