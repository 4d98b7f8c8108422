"""The run folder (pycoupling.results, snapshots, runner): provenance in every
summary, the error's type recorded, a ParaView series in the scene's units for
both engines, and a rerun into the same folder that leaves nothing stale."""
from __future__ import annotations

import json
import shutil
import subprocess
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from pycoupling import __version__
from pycoupling.bed import build_bed, read_bed, write_bed
from pycoupling.provenance import provenance
from pycoupling.errors import WallClockError
from pycoupling.results import run_state
from pycoupling.runner import run_scene
from pycoupling.scene import load_scene
from pycoupling.snapshots import PVD_FILE, Snapshot, read_snapshots, write_snapshot

REPO = Path(__file__).resolve().parents[1]
needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None,
                                    reason="the liggghts binary is not installed")
TINY = {"box.width": 10.0, "bed.n_grains": 40, "run.duration": 1.0, "fluid.u_star": 0.4,
        "grains.mass_model": "sphere", "run.snapshot_interval": 0.5}


def pvd_entries(folder: Path) -> list[tuple[float, str]]:
    root = ET.parse(folder / "snapshots" / PVD_FILE).getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


def test_pvd_lists_every_snapshot_at_its_time(tmp_path):
    def snap(t):
        return Snapshot(t, np.array([1.0, 2.0]), np.array([0.5, 1.5]), np.zeros(2), np.zeros(2),
                        np.zeros(2), np.ones(2), np.array([True, False]))

    for k, t in enumerate([0.0, 0.5, 1.25]):
        write_snapshot(tmp_path / "snapshots", k, snap(t))
    assert pvd_entries(tmp_path) == [(0.0, "grains_000000.vtu"), (0.5, "grains_000001.vtu"),
                                     (1.25, "grains_000002.vtu")]
    assert [s.t for s in read_snapshots(tmp_path)] == [0.0, 0.5, 1.25]
    write_snapshot(tmp_path / "snapshots", 0, snap(3.0))  # index 0: a new series
    assert pvd_entries(tmp_path) == [(3.0, "grains_000000.vtu")]


@pytest.mark.parametrize("engine", ["edmd", pytest.param("liggghts", marks=[
    pytest.mark.liggghts, needs_liggghts])])
def test_summary_provenance_and_snapshots_in_the_scene_frame(engine, tmp_path):
    provenance.cache_clear()  # once per process: here, at this test's commit
    scene = load_scene("saltation-log", TINY)
    bed = build_bed(scene)
    write_bed(bed, tmp_path / "bed.csv")
    out = tmp_path / "run"
    summary = run_scene(scene, engine, out, bed_file=tmp_path / "bed.csv")
    prov = json.loads((out / "summary.json").read_text())["provenance"]
    assert prov == summary["provenance"]
    assert prov["pycoupling"] == __version__
    for name in ("numpy", "numba", "pandas", "scipy"):
        assert prov[name] == metadata.version(name)
    assert prov["python"].count(".") == 2
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                          text=True)
    if head.returncode == 0:  # a checkout: its commit; an installed copy has none
        assert prov["git_commit"] == head.stdout.strip() and isinstance(prov["git_dirty"], bool)
    if engine == "liggghts":  # as the binary printed it, not a string of ours
        screen = (out / "screen.txt").read_text()
        line = next(ln for ln in screen.splitlines() if ln.startswith("LIGGGHTS (Version "))
        assert prov["engine"] in line and prov["engine"].startswith("LIGGGHTS-PUBLIC ")
        assert summary["engine_version"] == prov["engine"]
    else:
        assert prov["engine"].startswith(f"edmd {__version__}")

    # snapshots: a ParaView series in t0, grains in d on the x-y plane, y up, as
    # the bed file (edmd opens the bed's contacts by BED_LIFT = 1e-3 of its height)
    assert pvd_entries(out) == [(0.0, "grains_000000.vtu"), (0.5, "grains_000001.vtu"),
                                (1.0, "grains_000002.vtu")]
    first = read_snapshots(out)[0]
    start = read_bed(out / "bed.csv")
    np.testing.assert_allclose(first.x, start.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(first.y, start.y, rtol=0, atol=1e-3 * start.y.max())
    np.testing.assert_allclose(first.diameter, start.diameter, rtol=1e-12)
    assert np.array_equal(first.fixed, start.fixed)
    assert first.asleep is not None and (engine == "edmd" or not first.asleep.any())

    # run again into the same folder: nothing of the first run is left over
    shorter = load_scene("saltation-log", {**TINY, "run.duration": 0.5})
    run_scene(shorter, engine, out, bed_file=tmp_path / "bed.csv")
    assert [s.t for s in read_snapshots(out)] == [0.0, 0.5]
    assert len(list((out / "snapshots").glob("*.vtu"))) == 2


def test_a_failed_run_records_its_error_type_and_provenance(tmp_path):
    scene = load_scene("saltation-log", {"box.width": 20, "bed.n_grains": 80,
                                         "run.duration": 50, "run.wall_time_limit": 0.001})
    with pytest.raises(WallClockError):
        run_scene(scene, "edmd", tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert run_state(tmp_path) == "failed"
    assert summary["error_type"] == "WallClockError"
    assert summary["provenance"]["pycoupling"] == __version__


