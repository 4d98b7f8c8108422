"""Scenes: shipped scenes load, overrides apply, and every bad value is
rejected before anything runs, naming the key, the value and the range."""
import numpy as np
import pytest

from pycoupling.bed import Bed, build_bed, check_bed, overlaps, write_bed
from pycoupling.cli import main
from pycoupling.scene import SceneError, load_scene, parse_override, shipped_scenes


def test_shipped_scenes_load():
    assert {"saltation-log", "saltation-parabolic", "hard-disk-gas", "cooling-gas"} <= set(shipped_scenes())
    gas = load_scene("hard-disk-gas")
    assert gas.box.gravity == 0 and gas.box.periodic_y and gas.bed.area_fraction == 0.3
    assert gas.grains.restitution == 1.0
    cool = load_scene("cooling-gas")
    assert cool.grains.restitution < 1 and cool.grains.friction == 0


def test_overrides_and_hash():
    s = load_scene("saltation-log", ["fluid.u_star=0.3", "fluid.profile=parabolic"])
    assert s.fluid.u_star == 0.3 and s.fluid.profile == "parabolic"
    assert parse_override("edmd.sleep=false") == ("edmd.sleep", False)
    assert s.digest() != load_scene("saltation-log").digest()
    assert s.digest() == load_scene("saltation-log", ["fluid.u_star=0.3",
                                                      "fluid.profile=parabolic"]).digest()


@pytest.mark.parametrize("override, key, allowed", [
    ("grains.restitution=1.2", "grains.restitution", "[0, 1]"),
    ("grains.restitution=-0.1", "grains.restitution", "[0, 1]"),
    ("grains.width=-0.1", "grains.width", "[0, 0.5)"),
    ("bottom.diameter=-1", "bottom.diameter", "> 0"),
    ("box.width=1.5", "box.width", "at least four times"),
    ("fluid.profile=cubic", "fluid.profile", "one of"),
    ("fluid.tau=0", "fluid.tau", "> 0"),
    ("edmd.dt_drag=5", "edmd.dt_drag", "[1e-6, 1]"),
    ("bed.n_grains=0", "bed.n_grains", "[1, 1e7]"),
    ("run.output_interval=1000", "run.output_interval", "(0, run.duration]"),
])
def test_bad_values_are_named(override, key, allowed):
    with pytest.raises(SceneError) as err:
        load_scene("saltation-log", [override])
    text = str(err.value)
    assert key in text and override.split("=")[1] in text and allowed in text


def test_unknown_keys_are_rejected():
    with pytest.raises(SceneError, match="unknown scene key fluid.'ustar'"):
        load_scene("saltation-log", ["fluid.ustar=0.3"])
    with pytest.raises(SceneError, match="--set fluids.u_star: expected table.key"):
        load_scene("saltation-log", ["fluids.u_star=0.3"])


def test_unknown_key_in_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[grains]\nrestitution = 0.8\ncolour = "red"\n')
    with pytest.raises(SceneError, match="grains.'colour'"):
        load_scene(f)


def test_overlapping_bed_file_is_rejected(tmp_path):
    scene = load_scene("saltation-log", ["box.width=10", "bed.n_grains=20"])
    bed = build_bed(scene)
    assert overlaps(bed) == []
    bad = Bed(bed.x.copy(), bed.y.copy(), bed.diameter, bed.fixed, bed.width)
    bad.x[-1], bad.y[-1] = bad.x[-2] + 0.3, bad.y[-2]
    path = write_bed(bad, tmp_path / "bad.csv")
    with pytest.raises(SceneError, match="overlap by"):
        build_bed(load_scene("saltation-log", ["box.width=10", "bed.method=file",
                                               f"bed.file='{path}'"]))
    neg = Bed(bed.x, bed.y, -bed.diameter, bed.fixed, bed.width)
    with pytest.raises(SceneError, match="^bed grain 0, column diameter: -"):
        check_bed(neg, scene)


def test_bad_input_on_the_command_line_stops_before_running(tmp_path, capsys):
    code = main(["run", "saltation-log", "--out", str(tmp_path / "r"), "--set",
                 "grains.restitution=2"])
    assert code == 2
    assert "grains.restitution = 2" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_deposited_bed_rests_on_supports():
    """2,000 deposited grains: nothing overlaps, and every grain is held by the
    grains placed before it: the upward direction lies in the cone of its
    contact normals, so frictionless contacts can balance its weight."""
    scene = load_scene("saltation-log", ["bed.n_grains=2000"])
    bed = build_bed(scene)
    assert overlaps(bed, 1e-9) == []
    L = bed.width
    order = np.arange(bed.n)
    for i in np.nonzero(~bed.fixed)[0]:
        dx = (bed.x[i] - bed.x + L / 2) % L - L / 2
        dy = bed.y[i] - bed.y
        gap = np.hypot(dx, dy) - 0.5 * (bed.diameter + bed.diameter[i])
        touching = np.nonzero((np.abs(gap) < 1e-9) & (order < i))[0]
        angle = np.arctan2(dy[touching], dx[touching])  # normals, support to grain
        angle = np.where(angle < -np.pi / 2, angle + 2 * np.pi, angle)
        right, left = angle[angle <= np.pi / 2], angle[angle >= np.pi / 2]
        assert len(right) and len(left) and left.max() - right.min() <= np.pi + 1e-12, i


# -- scenes too large for the machine, refused up front ---------------------------
def test_memory_estimate_and_refusal():
    from pycoupling.scene import (BYTES_PER_GRAIN, ResourceError, check_resources,
                                  memory_estimate)

    small = load_scene("saltation-log", {"box.width": 40.0, "bed.n_grains": 300})
    est = memory_estimate(small)
    # 300 grains and 40 bottom grains (40 d / 1 d); cells of 1.1 x 1.1 d up to 40 d
    # above a bed of 300 * (pi/4)(1 + 0.01/3) / (40 * 0.8) + 1 = 8.4 d
    assert est["grains"] == 340
    assert est["cells"] == pytest.approx((40 / 1.21) * (8.39 + 40) / 1.21, rel=1e-2)
    assert est["bytes"] == pytest.approx(BYTES_PER_GRAIN * 340 + 16 * est["cells"])
    check_resources(small, memory=10 * est["bytes"])
    with pytest.raises(ResourceError, match=r"box.width = 40 d .* more than this machine's"):
        check_resources(small, memory=int(est["bytes"] / 2))
    # the 1e12 d box: 1e12 bottom grains alone are a petabyte
    huge = load_scene("saltation-log", {"box.width": 1e12})
    assert memory_estimate(huge)["grains"] == pytest.approx(1e12, rel=1e-9)
    with pytest.raises(ResourceError, match="PiB of memory"):
        check_resources(huge, memory=64 * 2 ** 30)


def test_slow_deposition_is_refused_with_the_estimate():
    from pycoupling.bed import check_deposition_time, deposition_seconds
    from pycoupling.scene import ResourceError

    tall = load_scene("saltation-log", {"bed.n_grains": 10_000_000, "box.width": 20.0})
    # n^2 / columns = (1e7)^2 / 18 columns at 40 ns: about 2.2e5 s
    assert deposition_seconds(tall) == pytest.approx(4e-8 * 1e14 / 18, rel=0.01)
    with pytest.raises(ResourceError, match=r"about 2.57 days .* run.wall_time_limit = 3600 s"):
        check_deposition_time(tall)
    with pytest.raises(ResourceError):
        build_bed(tall)  # refused before depositing a single grain
    normal = load_scene("saltation-log")
    assert deposition_seconds(normal) < 0.1
    check_deposition_time(normal)
    assert deposition_seconds(load_scene("hard-disk-gas")) == 0.0


def test_deposition_in_chunks_is_the_same_bed_and_shows_progress(monkeypatch, capsys):
    import pycoupling.bed.deposit2d as deposit2d

    scene = load_scene("saltation-log", {"box.width": 20.0, "bed.n_grains": 500})
    whole = build_bed(scene)
    monkeypatch.setattr(deposit2d, "DEPOSITION_CHUNK", 7)
    chunked = build_bed(scene, progress=True)
    assert np.array_equal(whole.x, chunked.x) and np.array_equal(whole.y, chunked.y)
    assert "depositing the bed" in capsys.readouterr().err


def test_sweep_refuses_a_scene_too_large_before_anything_runs(tmp_path):
    from pycoupling.sweep import plan, run_sweep
    from pycoupling.sweepfile import SweepError, load_sweep

    path = tmp_path / "big.toml"
    path.write_text('engines = ["edmd"]\n[set]\n"box.width" = 1e12\n'
                    '[profile.log]\nscene = "saltation-log"\nu_star = [0.3]\n')
    with pytest.raises(SweepError, match="run edmd-log-u0.3-.*memory"):
        plan(load_sweep(path))
    with pytest.raises(SweepError):
        run_sweep(load_sweep(path), tmp_path / "out")
    assert not (tmp_path / "out").exists()
