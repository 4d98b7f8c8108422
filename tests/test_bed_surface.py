"""The bed surface y_s (pycoupling.bed.bed_surface_height): unchanged on beds
at rest, right on an exact lattice under a saltation cloud, and sensible in a
real sheet flow, where the rule before the fix put it above every grain."""
import math

import numpy as np
import pytest

from pycoupling.bed import bed_surface_height, build_bed
from pycoupling.cli import main
from pycoupling.scene import load_scene
from pycoupling.snapshots import read_snapshots


@pytest.mark.parametrize("n, width, sizes, seed, before", [
    (60, 20.0, "polydisperse", 1, 3.5235459143015864),
    (300, 40.0, "polydisperse", 2, 7.947852355011074),
    (300, 40.0, "bidisperse", 3, 8.220574206871957),
    (1000, 100.0, "monodisperse", 1, 10.422912297554)])
def test_deposited_beds_keep_their_surface(n, width, sizes, seed, before):
    """The initial bed's y_s is every run's default fluid origin: the fix must not
    move it.  `before`: the value of the original rule (commit d0417d5) on these
    beds; equal to the last bit (also checked on 90 beds of 40 to 3000 grains,
    three size distributions, five seeds, when the fix was made)."""
    bed = build_bed(load_scene("saltation-log", {"bed.n_grains": n, "box.width": width,
                                                  "bed.seed": seed,
                                                  "grains.size_distribution": sizes}))
    assert bed_surface_height(bed.y, bed.diameter, width) == before


def lattice(rows, width):
    """Unit disks on a square lattice: rows of `width` disks, centres at y = 0.5 + j."""
    x, y = np.meshgrid(np.arange(width) + 0.5, np.arange(rows) + 0.5)
    return x.ravel(), y.ravel()


def test_lattice_bed_under_a_saltation_cloud():
    """A square lattice of unit disks: at height u from a row's centre the solid
    fraction is 2 sqrt(1/4 - u^2); its median over whole rows is sqrt(3)/2, half of
    it is reached at u = sqrt(1/4 - 3/64) = 0.4507 above the top row's centre.
    y_s must be that to the profile's resolution (0.02 d), with or without 40
    grains saltating up to 80 d above the bed (the cloud puts the lower half of
    all occupied heights in the dilute region, where the original rule took its
    bulk value from, and then returned the cloud's top)."""
    rows, width = 8, 20
    x, y = lattice(rows, width)
    expected = rows - 0.5 + math.sqrt(0.25 - 3.0 / 64.0)
    d = np.ones(len(y))
    assert bed_surface_height(y, d, width) == pytest.approx(expected, abs=0.021)
    rng = np.random.default_rng(0)
    cloud = rng.uniform(rows + 3.0, rows + 80.0, 40)
    assert np.median(np.concatenate([y, cloud])) < rows  # most grains in the bed...
    assert (rows + 80.0) / 2 > rows  # ...but the lower half of the heights reaches the cloud
    y_s = bed_surface_height(np.concatenate([y, cloud]), np.ones(len(y) + 40), width)
    assert y_s == pytest.approx(expected, abs=0.021)


@pytest.fixture(scope="module")
def sheet_flow(tmp_path_factory):
    """A thin bed (60 grains, 3 layers, 20 d box) under a strong parabolic flow
    (u* = 3): the rule before the fix gave y_s = 13 to 24 d from t = 7 t0 on,
    above every grain of the bed (about 3 d deep).  About 4 s of wall time."""
    out = tmp_path_factory.mktemp("sheet") / "run"
    code = main(["run", "saltation-parabolic", "--engine", "edmd", "--out", str(out),
                 "--quiet", "--set", "bed.n_grains=60", "--set", "box.width=20",
                 "--set", "fluid.u_star=3", "--set", "run.duration=14",
                 "--set", "run.snapshot_interval=0.5"])
    assert code == 0
    return read_snapshots(out)


def test_surface_in_a_sheet_flow(sheet_flow):
    """At each snapshot, y_s lies above the fixed bottom and at most at the top of
    the highest grain that stays in place (displaced by less than d/2 until the
    next snapshot); the displaced grains' mean height above y_s after the first
    4 t0 is positive and a few d (measured 4.8 d over 20 t0 of this scene; the
    rule before the fix gave -10 to -18 d here, -42 d in the default sweep)."""
    width = 20.0
    heights = []
    for a, b in zip(sheet_flow[:-1], sheet_flow[1:]):
        mobile = ~a.fixed
        dx = b.x - a.x
        dx -= width * np.round(dx / width)
        moved = mobile & (np.hypot(dx, b.y - a.y) > 0.5)
        still = mobile & ~moved
        y_s = bed_surface_height(a.y, a.diameter, width)
        bottom = np.max(a.y[a.fixed] + 0.5 * a.diameter[a.fixed])
        assert bottom < y_s <= np.max(a.y[still] + 0.5 * a.diameter[still]), a.t
        if a.t >= 4.0 and moved.any():
            heights.append(np.mean(a.y[moved]) - y_s)
    assert len(heights) >= 15
    assert 0.5 < np.mean(heights) < 10.0
