"""The heap scene: the angle of repose (analysis.heap) against synthetic heaps of
known angle, the column bed (bed.method = 'column'), the scene, a tiny heap on
edmd that settles, and the heap study (pycoupling.heap) on the real LIGGGHTS
(marked liggghts)."""
from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from analysis.heap import heap_angle, replica_mean, surface_profile
from pycoupling.bed import build_bed, overlaps
from pycoupling.bed.column import COLUMN_CLEARANCE
from pycoupling.cli import main
from pycoupling.scene import SceneError, load_scene


def synthetic(left_deg, right_deg, height=15.0, width=100.0, peak=50.5, noise=0.0,
              rng=None, base=0.7):
    """One disk of diameter 1 per bin of 1 d, its top on the heap's surface:
    the line H - s tan(angle) on either side of the peak (x periodic), plus
    Gaussian noise of that standard deviation; no grain where the heap is
    below the base."""
    x = np.arange(int(width)) + 0.5
    s = (x - peak + 0.5 * width) % width - 0.5 * width  # signed, periodic
    h = height - np.abs(s) * np.where(s < 0, math.tan(math.radians(left_deg)),
                                      math.tan(math.radians(right_deg)))
    if noise:
        h = h + rng.normal(0.0, noise, len(h))
    keep = h > 0
    return x[keep], base + h[keep] - 0.5, np.ones(keep.sum())


@pytest.mark.parametrize("left, right", [(25.0, 25.0), (18.0, 31.0), (8.0, 12.0)])
def test_the_angle_of_a_heap_of_known_angle(left, right):
    x, y, d = synthetic(left, right, height=12.0 if left < 10 else 15.0, width=200.0,
                        peak=100.5)
    r = heap_angle(x, y, d, 200.0, base=0.7)
    assert r.left.angle == pytest.approx(left, abs=1e-9)
    assert r.right.angle == pytest.approx(right, abs=1e-9)
    assert r.angle == pytest.approx(0.5 * (left + right), abs=1e-9)
    assert r.error < 1e-6  # a straight surface: no residuals
    assert r.peak == pytest.approx(100.5)
    assert r.flank_difference == pytest.approx(right - left, abs=1e-9)


def test_a_heap_across_the_periodic_boundary():
    x, y, d = synthetic(22.0, 22.0, width=100.0, peak=2.5)
    r = heap_angle(x, y, d, 100.0, base=0.7)
    assert r.angle == pytest.approx(22.0, abs=1e-9)
    assert r.peak == pytest.approx(2.5)


def test_the_band_leaves_out_the_top_and_the_toe():
    """A heap whose top is rounded and whose toe runs out flat: the fit over the
    default band 0.2-0.8 H sees the straight flank only."""
    x, y, d = synthetic(25.0, 25.0, height=15.0, width=100.0, peak=50.5)
    h = y + 0.5 - 0.7
    h = np.where(h > 13.0, 13.0 + 0.3 * (h - 13.0), h)  # rounded top
    h = np.where(h < 2.0, 2.0 - 0.2 * (2.0 - h), h)      # a flat toe
    r = heap_angle(x, 0.7 + h - 0.5, d, 100.0, base=0.7)
    # the band is taken from the peak's height, now lower: its bins are on the flank
    assert r.left.angle == pytest.approx(25.0, abs=1e-6)
    assert r.right.angle == pytest.approx(25.0, abs=1e-6)


def test_the_error_bar_covers_the_true_angle():
    """Noisy surfaces (0.3 d per bin, independent): the fit's error bar holds the
    true angle as often as a standard error should."""
    rng = np.random.default_rng(5)
    within1 = within2 = 0
    trials = 200
    for _ in range(trials):
        x, y, d = synthetic(24.0, 24.0, height=15.0, noise=0.3, rng=rng)
        r = heap_angle(x, y, d, 100.0, base=0.7)
        for flank in (r.left, r.right):
            z = abs(flank.angle - 24.0) / flank.error
            within1 += z < 1
            within2 += z < 2
    assert 0.58 < within1 / (2 * trials) < 0.78
    assert within2 / (2 * trials) > 0.9


def test_a_3d_heap_is_the_mean_over_the_span():
    x2, y2, d2 = synthetic(20.0, 26.0, width=60.0, peak=30.5)
    z = np.arange(6) + 0.5
    x = np.repeat(x2, len(z))
    y = np.repeat(y2, len(z))
    zz = np.tile(z, len(x2))
    r = heap_angle(x, y, np.ones(len(x)), 60.0, base=0.7, z=zz, depth=6.0)
    assert (r.left.angle, r.right.angle) == (pytest.approx(20.0, abs=1e-9),
                                             pytest.approx(26.0, abs=1e-9))
    # one cell of the span lower by 1 d lowers that bin's mean by 1/6 d
    y[::len(z)] -= 1.0
    _, h = surface_profile(x, y, np.ones(len(x)), 60.0, 0.7, z=zz, depth=6.0)
    _, h2 = surface_profile(x2, y2, np.ones(len(x2)), 60.0, 0.7)
    assert np.allclose(h[h2 > 1], h2[h2 > 1] - 1.0 / 6.0)  # (an empty cell counts 0)


def test_no_heap_is_refused():
    x = np.arange(100) + 0.5
    with pytest.raises(ValueError, match="slope region"):
        heap_angle(x, np.full(100, 1.2), np.ones(100), 100.0, base=0.7)  # a flat layer
    with pytest.raises(ValueError, match="no heap"):
        heap_angle(x, np.full(100, -1.0), np.ones(100), 100.0, base=0.7)


def test_replica_mean():
    assert replica_mean([10.0, 12.0, 14.0]) == pytest.approx((12.0, 2.0 / math.sqrt(3)))
    assert math.isnan(replica_mean([3.0])[1])
    # with the replicas' own errors: the larger of the scatter and what they say
    assert replica_mean([10.0, 12.0, 14.0], [3.0, 3.0, 3.0])[1] == pytest.approx(math.sqrt(3.0))
    assert replica_mean([10.0, 12.0, 14.0], [0.1, 0.1, 0.1])[1] == pytest.approx(2 / math.sqrt(3))
    assert replica_mean([3.0], [0.5]) == (3.0, 0.5)


# -- the column bed and the scene ------------------------------------------------------
def test_the_heap_scene_loads():
    scene = load_scene("heap")
    assert scene.bed.method == "column" and scene.fluid.profile == "none"
    assert scene.box.gravity > 0 and scene.bottom.enabled
    salt = load_scene("saltation-log")
    g, h = salt.grains, scene.grains
    assert (h.restitution, h.friction, h.beta0, h.size_distribution, h.width) == \
        (g.restitution, g.friction, g.beta0, g.size_distribution, g.width)
    # the new key is left out of the hash of every scene at its default
    assert "column_width" not in salt.identity_dict()["bed"]


@pytest.mark.parametrize("dimensions", [2, 3])
def test_the_column_stands_on_the_bottom_without_overlap(dimensions):
    over = {"bed.n_grains": 120, "bed.column_width": 8.0, "box.width": 40.0}
    if dimensions == 3:
        over.update({"box.dimensions": 3, "box.depth": 5.0})
    scene = load_scene("heap", over)
    bed = build_bed(scene)
    m = ~bed.fixed
    assert bed.n_mobile == 120 and bed.n - bed.n_mobile == (40 * 5 if dimensions == 3 else 40)
    assert not overlaps(bed)  # contacts exact to round-off, as in a deposition bed
    a = 0.5 * bed.diameter
    assert np.min(bed.y[m] - a[m]) == pytest.approx(
        np.max(bed.y[~m] + a[~m]) + COLUMN_CLEARANCE)
    assert 16.0 - 1e-9 <= np.min(bed.x[m]) and np.max(bed.x[m]) < 24.0
    # dense: the column's solid fraction as a deposition bed's (from its underside to its
    # highest top, so a little less: the top of a deposit is rough)
    height = np.max(bed.y[m] + a[m]) - np.min(bed.y[m] - a[m])
    if dimensions == 2:
        assert 0.7 < np.sum(math.pi * a[m] ** 2) / (8.0 * height) < 0.9
    else:
        assert 0.35 < np.sum(4 / 3 * math.pi * a[m] ** 3) / (8.0 * 5.0 * height) < 0.65
    again = build_bed(scene)
    assert np.array_equal(again.x, bed.x) and np.array_equal(again.y, bed.y)
    other = build_bed(scene.replace(**{"bed.seed": 2}))
    assert not np.array_equal(other.x, bed.x)


def test_a_column_wider_than_the_box_is_refused():
    with pytest.raises(SceneError, match="bed.column_width"):
        load_scene("heap", {"box.width": 20.0, "bed.column_width": 19.0})
    with pytest.raises(SceneError, match="bed.column_width"):
        load_scene("heap", {"bed.column_width": 0.0})


TINY = ["bed.n_grains=40", "bed.column_width=6", "box.width=30", "run.duration=40",
        "run.snapshot_interval=5"]


def test_a_tiny_heap_settles_on_edmd(tmp_path):
    from pycoupling.heap import measure_heap
    from pycoupling.runner import run_scene

    scene = load_scene("heap", TINY)
    run_scene(scene, "edmd", tmp_path / "edmd")
    m = measure_heap(tmp_path / "edmd", scene)
    assert m["settled"] and m["ke_per_grain_end"] < 1e-4
    assert m["drift_deg"] == 0.0  # every grain asleep: nothing moves
    assert 3.0 < m["angle_deg"] < 45.0 and m["height"] > 2.0


def test_a_finished_run_of_another_scene_is_not_reused(tmp_path):
    """The study reuses the runs in its folder only when they are its own."""
    from pycoupling.errors import InputError
    from pycoupling.heap import _run

    scene = load_scene("heap", TINY + ["run.duration=2", "run.snapshot_interval=1"])
    first = _run(scene, "edmd", tmp_path / "edmd", None, False)
    assert _run(scene, "edmd", tmp_path / "edmd", None, False) == first  # reused
    with pytest.raises(InputError, match="another scene"):
        _run(scene.replace(**{"edmd.sleep_velocity": 0.01}), "edmd", tmp_path / "edmd", None,
             False)


def test_bad_heap_options_are_refused(tmp_path, capsys):
    assert main(["heap", "--out", str(tmp_path), "--seeds", "one"]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert main(["heap", "--out", str(tmp_path), "--t-contact", "short"]) == 2
    assert main(["heap", "--out", str(tmp_path), "--edmd", "frictional"]) == 2
    assert "--edmd" in capsys.readouterr().err


@pytest.mark.liggghts
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="the liggghts binary is not installed")
def test_the_heap_study_on_both_engines(tmp_path):
    """One bed, three soft contacts from the edmd run's bed, their hard limit."""
    from pycoupling.bed import read_bed
    from pycoupling.heap import heap_study

    small = TINY + ["bed.n_grains=100", "bed.column_width=8", "box.width=50"]
    result = heap_study(tmp_path, "heap", [1], [0.02, 0.01, 0.005], small, check=False,
                        variants={"slow": ["edmd.sleep_velocity=0.01"]})
    edmd_bed = read_bed(tmp_path / "seed-1" / "edmd" / "bed.csv")
    for t in ("0.02", "0.01", "0.005"):
        bed = read_bed(tmp_path / "seed-1" / f"liggghts-{t}" / "bed.csv")
        assert np.array_equal(bed.x, edmd_bed.x) and np.array_equal(bed.y, edmd_bed.y)
    bed1 = result["beds"][0]
    assert isinstance(bed1["all_settled"], bool)  # 40 t0 do not settle 100 grains, nor need to
    assert bed1["edmd_matched"] is not None
    assert set(bed1["variants"]) == {"edmd slow"}
    assert read_bed(tmp_path / "seed-1" / "edmd-slow" / "bed.csv").x.tolist() == edmd_bed.x.tolist()
    assert set(bed1["liggghts"]) == {"0.02", "0.01", "0.005"}
    hl = bed1["hard_limit"]
    assert math.isfinite(hl["Q_s_hard"]) and hl["degree"] == 1
    text = (tmp_path / "heap.md").read_text()
    assert text.count("\n|") >= 3 and "edmd slow" in text


def test_a_column_too_long_to_deposit_is_refused():
    from pycoupling.bed import check_deposition_time
    from pycoupling.scene import ResourceError

    check_deposition_time(load_scene("heap"))  # 300 grains: well inside the budget
    with pytest.raises(ResourceError, match="depositing"):
        check_deposition_time(load_scene("heap", {"bed.n_grains": 2_000_000,
                                                  "run.wall_time_limit": 60.0}))
