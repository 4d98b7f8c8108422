"""bed.relax: a bed relaxed by the scene's own flow on the event-driven engine
before the run (pycoupling.runner.relax_bed), the same for both engines."""
import hashlib
import shutil

import numpy as np
import pytest

from pycoupling.bed import bed_surface_height, build_bed, overlaps, read_bed, write_bed
from pycoupling.edmd.engine import BED_LIFT
from pycoupling.errors import EngineError, InelasticCollapseError
from pycoupling.results import final_bed, read_summary, record_failure
from pycoupling.runner import SETTLE_TIME, relaxation_scenes, run_scene
from pycoupling.scene import SceneError, load_scene

needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None,
                                    reason="the liggghts binary is not installed")

SMALL = {"box.width": 10.0, "bed.n_grains": 40, "fluid.u_star": 0.5, "run.duration": 1.0,
         "run.output_interval": 0.25, "grains.mass_model": "sphere", "bed.relax": 2.0}


def scene(**over):
    return load_scene("saltation-log").replace(**{**SMALL, **over})


def sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_relaxed_bed_is_where_edmd_runs_of_the_flow_and_the_settling_leave_it(tmp_path):
    """The run's bed.csv is, exactly, the grains at the end of two plain edmd runs
    from the deposition bed: bed.relax t0 of the scene's flow, then SETTLE_TIME t0
    with u* = 0 (each from the last one's end, at rest: pycoupling bed's rule),
    whatever the run's own [edmd] settings; the grains have settled, and the fluid
    is anchored at that bed's surface, which the flow has moved."""
    s = scene(**{"edmd.dt_drag": 0.02})  # a run setting that the relaxation ignores
    summary = run_scene(s, "edmd", tmp_path / "run")
    flow, settle = relaxation_scenes(s)
    assert flow.fluid.u_star == 0.5 and settle.fluid.u_star == 0.0
    write_bed(build_bed(s), tmp_path / "deposited.csv")
    run_scene(flow, "edmd", tmp_path / "flow", bed_file=tmp_path / "deposited.csv")
    flowed, t = final_bed(tmp_path / "flow")
    assert t == pytest.approx(2.0)
    write_bed(flowed, tmp_path / "flowed.csv")
    run_scene(settle, "edmd", tmp_path / "settle", bed_file=tmp_path / "flowed.csv")
    expected, t = final_bed(tmp_path / "settle")
    assert t == pytest.approx(SETTLE_TIME)
    bed = read_bed(tmp_path / "run" / "bed.csv")
    for a, b in ((bed.x, expected.x), (bed.y, expected.y), (bed.diameter, expected.diameter),
                 (bed.fixed, expected.fixed)):
        np.testing.assert_array_equal(a, b)
    deposited = read_bed(tmp_path / "deposited.csv")
    assert np.any(bed.y != deposited.y)  # the flow moved the grains
    # the fixed grains stay, but for the stretch that opens the deposited contacts
    # (each of the two runs stretches once)
    lifted = deposited.y.min() + (deposited.y - deposited.y.min()) * (1.0 + BED_LIFT) ** 2
    np.testing.assert_array_equal(bed.x[bed.fixed], deposited.x[deposited.fixed])
    np.testing.assert_allclose(bed.y[bed.fixed], lifted[deposited.fixed], rtol=1e-14)
    assert not overlaps(bed, 1e-9)
    record = summary["bed_relax"]
    assert record["duration"] == pytest.approx(2.0) and record["reused"] is False
    assert record["settled_speed"] == 0.0  # settled: every grain asleep, at rest exactly
    assert record["surface_after"] == bed_surface_height(bed.y, bed.diameter, bed.width)
    assert record["surface_after"] != record["surface_before"]
    assert summary["bed_surface_height"] == pytest.approx(record["surface_after"], abs=1e-12)


@needs_liggghts
def test_both_engines_start_from_one_relaxation_in_a_shared_cache(tmp_path):
    """A cross-code pair with a common cache relaxes the bed once: the second run
    reuses it, and both runs' beds are the same file; LIGGGHTS anchors its fluid at
    the relaxed surface too."""
    cache = tmp_path / "beds"
    e = run_scene(scene(), "edmd", tmp_path / "edmd", bed_cache=cache)
    lg = run_scene(scene(**{"liggghts.t_contact": 0.02}), "liggghts", tmp_path / "lig",
                   bed_cache=cache)
    assert e["bed_relax"]["reused"] is False and lg["bed_relax"]["reused"] is True
    assert e["bed_relax"]["folder"] == lg["bed_relax"]["folder"]
    assert len(list(cache.glob("relax-*/"))) == 1
    assert sha(tmp_path / "edmd" / "bed.csv") == sha(tmp_path / "lig" / "bed.csv")
    assert lg["bed_surface"] == pytest.approx(e["bed_relax"]["surface_after"], abs=1e-9)


def test_without_a_shared_cache_two_runs_relax_to_the_same_bed(tmp_path):
    """The relaxation is deterministic: two runs that relax alone get the very same bed."""
    run_scene(scene(), "edmd", tmp_path / "a")
    run_scene(scene(**{"run.duration": 0.5}), "edmd", tmp_path / "b")
    assert sha(tmp_path / "a" / "bed.csv") == sha(tmp_path / "b" / "bed.csv")


def test_a_failed_relaxation_fails_the_run_and_is_not_retried(tmp_path):
    """A relaxation that failed for a reason of the engine is recorded in the run's
    summary and raised again, naming its folder, without running it again; one
    stopped by the wall clock is run again."""
    cache = tmp_path / "beds"
    long = {"bed.relax": 20.0}  # about 0.1 s of relaxation, over the 2 ms allowed first
    with pytest.raises(EngineError, match="bed.relax"):
        run_scene(scene(**long, **{"run.wall_time_limit": 0.002}), "edmd", tmp_path / "a",
                  bed_cache=cache)
    failed = read_summary(tmp_path / "a")
    assert failed["status"] == "failed" and "relaxation" in failed["reason"]
    (relax,) = cache.glob("relax-*/")
    folder = relax / "flow"
    assert read_summary(folder)["error_type"] == "WallClockError"
    ok = run_scene(scene(**long), "edmd", tmp_path / "b", bed_cache=cache)  # the clock: retried
    assert ok["bed_relax"]["folder"] == str(relax) and ok["bed_relax"]["reused"] is False
    record_failure(folder, read_summary(folder), "collapse", InelasticCollapseError.__name__)
    with pytest.raises(EngineError, match="failed before: collapse") as err:
        run_scene(scene(**long), "edmd", tmp_path / "c", bed_cache=cache)
    assert str(folder) in str(err.value)
    assert read_summary(folder)["reason"] == "collapse"  # not run again


def test_bed_relax_is_checked_and_older_run_names_are_kept():
    """bed.relax: a number in [0, 1e4], 0 in a gas; at 0 it is left out of the
    scene's hash, so run folders made before the key existed keep their names."""
    with pytest.raises(SceneError, match=r"bed\.relax.*-1.*\[0, 1e4\]"):
        scene(**{"bed.relax": -1.0})
    with pytest.raises(SceneError, match=r"bed\.relax.*gas"):
        load_scene("hard-disk-gas").replace(**{"bed.relax": 1.0})
    plain = scene(**{"bed.relax": 0.0})
    assert '"relax"' not in plain.canonical_json()
    assert '"relax":2.0' in scene().canonical_json()
    assert plain.digest() != scene().digest()


def test_a_sweep_keeps_its_relaxed_beds_beside_its_runs(tmp_path):
    """A sweep's run in OUT/runs/NAME relaxes its bed into OUT/beds/, where the
    other runs of the same physics and bed find it."""
    from pycoupling.sweep import execute_run

    for name in ("a", "b"):
        assert execute_run(scene(), "edmd", str(tmp_path / "runs" / name))["status"] == "ok"
    (folder,) = (tmp_path / "beds").glob("relax-*/")
    assert read_summary(tmp_path / "runs" / "b")["bed_relax"] == {
        **read_summary(tmp_path / "runs" / "a")["bed_relax"], "reused": True}
    assert read_summary(tmp_path / "runs" / "b")["bed_relax"]["folder"] == str(folder)


def test_a_relaxed_run_continues_from_its_own_state_without_relaxing_again(tmp_path):
    """--continue of a relaxed run goes on from its saved state: no new relaxation,
    its bed.csv (the relaxed bed) unchanged."""
    from pycoupling.runner import continue_run

    run_scene(scene(), "edmd", tmp_path / "run")
    bed = sha(tmp_path / "run" / "bed.csv")
    (relax,) = (tmp_path / "run").glob("relax-*/")
    stamp = (relax / "settle" / "summary.json").stat().st_mtime_ns
    summary = continue_run(scene(), "edmd", tmp_path / "run")
    assert summary["sim_time"] == pytest.approx(2.0)
    assert sha(tmp_path / "run" / "bed.csv") == bed
    assert list((tmp_path / "run").glob("relax-*/")) == [relax]
    assert (relax / "settle" / "summary.json").stat().st_mtime_ns == stamp


def test_a_bed_file_given_to_a_relaxing_scene_is_refused_before_anything_runs(tmp_path):
    """--bed gives the run's bed as it is: with bed.relax > 0 that is refused, naming
    the key and the way out, before the run folder is made."""
    write_bed(build_bed(scene()), tmp_path / "bed.csv")
    with pytest.raises(SceneError, match=r"bed\.relax = 2 with a bed file given.*bed\.relax = 0"):
        run_scene(scene(), "edmd", tmp_path / "run", bed_file=tmp_path / "bed.csv")
    assert not (tmp_path / "run").exists()
