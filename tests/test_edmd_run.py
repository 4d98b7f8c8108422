"""A saltation run end to end through the command line: the files it
leaves, their columns and the summary's fields, and the VTK snapshots."""
import json

import meshio
import numpy as np
import pandas as pd
import pytest

from pycoupling.cli import main
from pycoupling.snapshots import read_snapshots


def test_saltation_run_writes_summary_timeseries_and_snapshots(tmp_path):
    out = tmp_path / "run"
    code = main(["run", "saltation-log", "--engine", "edmd", "--out", str(out), "--quiet",
                 "--set", "box.width=20", "--set", "bed.n_grains=80", "--set", "run.duration=4",
                 "--set", "run.snapshot_interval=2", "--set", "fluid.u_star=0.3"])
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("scene", "engine", "seed", "status", "wall_time_s", "sim_time", "events",
                "events_per_second", "n_grains", "mean_flux", "mean_flux_err"):
        assert key in s, key
    assert s["status"] == "ok" and s["engine"] == "edmd" and s["n_grains"] == 80
    assert s["sim_time"] == pytest.approx(4.0)
    assert s["scene"]["fluid"]["u_star"] == 0.3
    ts = pd.read_csv(out / "timeseries.csv")
    assert {"t", "flux", "kinetic_energy", "collisions"} <= set(ts.columns)
    assert ts["t"].iloc[-1] == pytest.approx(4.0)
    assert ts["flux"].iloc[0] == 0.0 and ts["flux"].iloc[-1] > 0.0  # the wind moves grains
    assert int(ts["collisions"].sum()) == s["events"]["pair"] + s["events"]["fixed"]
    snaps = read_snapshots(out)
    assert [round(sn.t, 9) for sn in snaps] == [0.0, 2.0, 4.0]
    mesh = meshio.read(sorted((out / "snapshots").glob("*.vtu"))[-1])
    assert len(mesh.points) == s["n_grains"] + s["n_fixed"]
    assert {"diameter", "velocity", "spin", "fixed", "asleep"} <= set(mesh.point_data)
    # a sleeping grain is at rest, exactly
    for sn in snaps:
        assert np.all(sn.vx[sn.asleep] == 0.0) and np.all(sn.vy[sn.asleep] == 0.0)
    assert any(sn.asleep.any() for sn in snaps)  # the deep bed starts asleep
    # the flux of the snapshot agrees with the time series at the same time
    last = snaps[-1]
    mob = ~last.fixed
    flux = np.sum(last.diameter[mob] ** 2 * last.vx[mob]) / 20.0
    assert flux == pytest.approx(ts["flux"].iloc[-1], rel=1e-9)


def test_wall_clock_limit_stops_the_run_and_records_why(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "saltation-log", "--out", str(out), "--quiet", "--set", "box.width=20",
                 "--set", "bed.n_grains=80", "--set", "run.duration=50",
                 "--set", "run.wall_time_limit=0.001"])
    assert code == 1
    assert "wall-clock limit" in capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and "wall-clock limit" in s["reason"] and str(out) in s["reason"]
    assert not (out / "timeseries.csv").exists()


def test_a_continued_run_is_one_long_run_event_for_event(tmp_path):
    """edmd saves its whole state at the end of a run; continuing from it goes on
    exactly as one run of the combined length would (the same time series to
    the last bit, the same event counts), and a wrong or broken state file is
    refused with the file named."""
    from pycoupling.bed import build_bed
    from pycoupling.edmd.engine import Simulation, run
    from pycoupling.errors import StateError
    from pycoupling.scene import load_scene
    sets = ["box.width=20", "bed.n_grains=80", "fluid.u_star=0.5", "run.output_interval=0.25",
            "edmd.elastic_speed=0.005"]
    long_scene = load_scene("saltation-log", sets + ["run.duration=4"])
    half = load_scene("saltation-log", sets + ["run.duration=2"])
    bed = build_bed(long_scene)
    one, one_extra = run(long_scene, bed, tmp_path / "one")
    quarter = load_scene("saltation-log", sets + ["run.duration=1"])
    first, _ = run(half, bed, tmp_path / "a", state=tmp_path / "state.npz")
    second, _ = run(quarter, bed, tmp_path / "b", resume=tmp_path / "state.npz",
                    state=tmp_path / "state.npz")  # another duration: the same run goes on
    third, second_extra = run(quarter, bed, tmp_path / "c", resume=tmp_path / "state.npz")
    both = pd.concat([first, second, third], ignore_index=True)
    cols = [c for c in one.columns if c != "wall_s"]
    pd.testing.assert_frame_equal(both[cols], one[cols], check_exact=True)
    assert second_extra["events"] == one_extra["events"]
    other = load_scene("saltation-log", sets + ["run.duration=2", "fluid.u_star=0.6"])
    with pytest.raises(StateError, match="another scene"):
        Simulation.load(other, tmp_path / "state.npz")
    (tmp_path / "broken.npz").write_bytes(b"not a state")
    with pytest.raises(StateError, match="broken.npz"):
        Simulation.load(half, tmp_path / "broken.npz")
