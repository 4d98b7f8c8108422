"""Bed exhaustion (analysis/exhaustion.py): exact small cases on made-up
snapshots, then a real event-driven run made to exhaust (a 2-layer bed under a
strong parabolic flow) is flagged and a deep bed is not."""
from types import SimpleNamespace

import numpy as np
import pytest

from analysis.exhaustion import bed_exhaustion
from pycoupling.cli import main
from pycoupling.snapshots import read_snapshots


def snap(t, x, y, d, fixed):
    return SimpleNamespace(t=t, x=np.asarray(x, float), y=np.asarray(y, float),
                           diameter=np.asarray(d, float), fixed=np.asarray(fixed, bool))


def layered_bed(layers, width, moving_layers, steps=4, bottom_moves=False):
    """A fixed row of unit disks at y = 0 (its top at 0.5) and `layers` rows
    above it at y = j - 0.1 (the lowest, at 0.9, sits in the bottom's pockets);
    the top `moving_layers` rows advance by 2 d per snapshot (wrapping around
    the box), the others stay; with bottom_moves the lowest row advances too."""
    xs = np.arange(width) + 0.5
    snaps = []
    for k in range(steps):
        x, y, fixed = [xs], [np.zeros(width)], [np.ones(width, bool)]
        for j in range(1, layers + 1):
            moving = j > layers - moving_layers or (bottom_moves and j == 1)
            x.append((xs + (2.0 * k if moving else 0.0)) % width)
            y.append(np.full(width, j - 0.1))
            fixed.append(np.zeros(width, bool))
        n = width * (layers + 1)
        snaps.append(snap(float(k), np.concatenate(x), np.concatenate(y), np.ones(n),
                          np.concatenate(fixed)))
    return snaps


def test_layers_at_rest_and_moving_are_counted_exactly():
    r = bed_exhaustion(layered_bed(6, 20, 2), 20.0)
    assert r.rest_layers == 4.0 and r.moving_layers == 2.0 and r.bottom_moving == 0.0
    assert not r.exhausted and r.reason == "" and "4.00 grain layers at rest" in r.summary
    assert r.n_pairs == 3 and r.interval == 1.0 and r.bottom_grains == 20.0
    # the bottom layer: centres less than d/2 above the fixed row's top (0.5)
    r = bed_exhaustion(layered_bed(6, 20, 5), 20.0)
    assert r.rest_layers == 1.0 and r.exhausted
    assert r.reason.startswith("bed exhausted: only 1.00 grain layers at rest")
    r = bed_exhaustion(layered_bed(6, 20, 1, bottom_moves=True), 20.0)
    assert r.rest_layers == 4.0 and r.bottom_moving == 1.0 and r.exhausted
    assert "100.0 % of the bottom layer's grains moved" in r.reason
    # a thin bed at rest is not exhausted: nothing moves
    r = bed_exhaustion(layered_bed(1, 20, 0), 20.0)
    assert r.rest_layers == 1.0 and r.moving_layers == 0.0 and not r.exhausted


def test_periodic_wrap_and_small_jiggle_are_not_motion():
    width = 10.0
    fixed = snap(0.0, [0.5], [0.0], [1.0], [True])
    a = snap(0.0, [0.5, 9.9, 5.0], [0.0, 1.0, 2.0], [1.0, 1.0, 1.0], [True, False, False])
    b = snap(0.5, [0.5, 0.1, 5.3], [0.0, 1.0, 2.1], [1.0, 1.0, 1.0], [True, False, False])
    r = bed_exhaustion([a, b], width)  # 9.9 -> 0.1 is 0.2 d across the boundary
    assert r.moving_layers == 0.0 and r.rest_layers == pytest.approx(0.2)
    with pytest.raises(ValueError, match="two snapshots at t >= t_min = 1"):
        bed_exhaustion([a, b], width, t_min=1.0)
    with pytest.raises(ValueError, match="are not those of"):
        bed_exhaustion([a, fixed], width)
    free = snap(0.0, [1.0], [1.0], [1.0], [False])
    with pytest.raises(ValueError, match="give bottom_height"):
        bed_exhaustion([free, snap(1.0, [1.0], [1.0], [1.0], [False])], width)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two event-driven runs with snapshots every 0.5 t0 (about 6 s of wall
    time in all): 40 grains (2 layers) in a 20 d box at parabolic u* = 4, a bed
    dug down to its bottom (measured 1.65 layers at rest; its flux, 11, is that
    of the bed's depth: 300 grains give 17 at u* = 3 already), and 120 grains
    (6 layers) at u* = 2 (5.9 layers at rest, no bottom grain moved)."""
    out = {}
    for name, grains, u_star, duration in (("thin", 40, 4, 12), ("deep", 120, 2, 10)):
        folder = tmp_path_factory.mktemp(name) / "run"
        code = main(["run", "saltation-parabolic", "--engine", "edmd", "--out", str(folder),
                     "--quiet", "--set", f"bed.n_grains={grains}", "--set", "box.width=20",
                     "--set", f"fluid.u_star={u_star}", "--set", f"run.duration={duration}",
                     "--set", "run.snapshot_interval=0.5"])
        assert code == 0
        out[name] = read_snapshots(folder)
    return out


def test_exhausted_bed_is_flagged_on_a_real_run(runs):
    r = bed_exhaustion(runs["thin"], 20.0, t_min=4.0)
    assert r.exhausted, r.summary
    assert r.reason.startswith("bed exhausted: only") and r.rest_layers < 2.0
    assert r.moving_layers > 0.1 and r.n_pairs == 16


def test_deep_bed_is_not_flagged(runs):
    r = bed_exhaustion(runs["deep"], 20.0, t_min=4.0)
    assert not r.exhausted and r.reason == "", r.reason
    assert r.rest_layers > 4.0 and r.bottom_moving < 0.01
    row = r.as_row()
    assert row["bed_exhausted"] is False and row["exhaustion_reason"] == ""
