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
