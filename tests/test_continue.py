"""Continuing a finished run (`pycoupling run ... --continue DIR`): the event-driven
engine continued is one long run to the last bit, through the command line;
LIGGGHTS continued from its restart file is one long run to the integrator's
accuracy at the restart; and every bad continue is refused with exit status 2,
one line naming the folder and what is wrong, and the folder left as it was."""
from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pycoupling.cli import main
from pycoupling.snapshots import read_snapshots

SETS = ["box.width=10", "bed.n_grains=40", "fluid.u_star=0.5", "run.output_interval=0.25",
        "grains.mass_model=sphere", "run.snapshot_interval=0.5", "edmd.elastic_speed=0.005"]
needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None,
                                    reason="the liggghts binary is not installed")


def cli(*args, sets=SETS) -> int:
    argv = ["run", "saltation-log", "--quiet"]
    for s in sets:  # first: a later --set of args wins
        argv += ["--set", s]
    return main(argv + list(args))


def folder_digest(folder: Path) -> dict:
    """Every file under the folder with its sha256: what 'left as it was' means."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_edmd_continued_twice_is_one_long_run_event_for_event(tmp_path):
    """2 + 1 + 1 t0 through the command line equal one 4 t0 run: the time series
    to the last bit (but the wall clock), the event counts, the snapshots, and
    the summary recomputed over the whole run."""
    one, part = tmp_path / "one", tmp_path / "part"
    assert cli("--out", str(one), "--set", "run.duration=4") == 0
    assert cli("--out", str(part), "--bed", str(one / "bed.csv"), "--set", "run.duration=2") == 0
    for _ in range(2):
        assert cli("--continue", str(part), "--set", "run.duration=1") == 0
    a, b = (pd.read_csv(f / "timeseries.csv") for f in (one, part))
    cols = [c for c in a.columns if c != "wall_s"]
    pd.testing.assert_frame_equal(b[cols], a[cols], check_exact=True)
    assert np.all(np.diff(b["wall_s"]) >= 0)  # the wall clock runs on across the parts
    sa, sb = (json.loads((f / "summary.json").read_text()) for f in (one, part))
    assert sb["events"] == sa["events"] and sb["sim_time"] == sa["sim_time"] == 4.0
    assert (sb["mean_flux"], sb["mean_flux_err"]) == (sa["mean_flux"], sa["mean_flux_err"])
    assert sb["analysis"] == sa["analysis"]  # saturation and bed exhaustion of the whole run
    assert sb["scene"] == sa["scene"]  # the scene of the whole run: run.duration = 4
    assert [s["t_end"] for s in sb["segments"]] == [2.0, 3.0, 4.0]
    assert sb["wall_time_s"] == pytest.approx(sum(s["wall_time_s"] for s in sb["segments"]))
    snaps_a, snaps_b = read_snapshots(one), read_snapshots(part)
    assert [s.t for s in snaps_b] == [s.t for s in snaps_a] == list(np.arange(0, 4.01, 0.5))
    for x, y in zip(snaps_a, snaps_b):
        np.testing.assert_array_equal(x.x, y.x)
        np.testing.assert_array_equal(x.vx, y.vx)
    assert json.loads((part / "state.json").read_text())["sim_time"] == 4.0
    assert not (part / "continuation").exists()


@pytest.mark.liggghts
@needs_liggghts
def test_liggghts_continued_from_its_restart_is_one_long_run(tmp_path):
    """The restart restores grains, velocities, spins, groups, the contact history
    and the step count.  It is not exact to the bit: velocity Verlet evaluates the
    velocity-dependent forces with half-step velocities, and the restart's first
    evaluation uses the saved full-step ones.  Measured on this bed: one output
    (100 steps) after the restart, flux and kinetic energy differ from one long
    run's by 3.8e-5 and 2.4e-6 relative; with the contact history dropped at the
    restart (tangential no_history) by 1.8e-3 and 2.7e-4.  Bounds 5e-4 and 3e-5
    sit between (the series' six digits round by at most 1e-5)."""
    sets = [s for s in SETS if not s.startswith("run.output_interval")] + \
        ["run.output_interval=0.05"]
    one, part = tmp_path / "one", tmp_path / "part"
    assert cli("--engine", "liggghts", "--out", str(one), "--set", "run.duration=3",
               sets=sets) == 0
    assert cli("--engine", "liggghts", "--out", str(part), "--bed", str(one / "bed.csv"),
               "--set", "run.duration=2", sets=sets) == 0
    assert cli("--engine", "liggghts", "--continue", str(part), "--set", "run.duration=1",
               sets=sets) == 0
    a, b = (pd.read_csv(f / "timeseries.csv") for f in (one, part))
    assert list(b["step"]) == list(a["step"])  # one row per output, none repeated
    before = a["t"] <= 2.0 + 1e-9
    pd.testing.assert_frame_equal(b[before], a[before], check_exact=True)
    first = np.flatnonzero(~before)[0]
    for column, bound in (("flux", 5e-4), ("kinetic_energy", 3e-5)):
        assert b[column][first] == pytest.approx(a[column][first], rel=bound), column
    s = json.loads((part / "summary.json").read_text())
    assert s["sim_time"] == pytest.approx(3.0) and s["events"]["steps"] == a["step"].iloc[-1]
    assert [x.t for x in read_snapshots(part)] == pytest.approx(list(np.arange(0, 3.01, 0.5)))
    assert (part / "segment-02" / "screen.txt").exists()  # the continuation's own output


def _failed_run(tmp_path) -> Path:
    out = tmp_path / "failed"
    assert cli("--out", str(out), "--set", "run.duration=50", "--set",
               "run.wall_time_limit=0.001") == 1
    return out


def _corrupt(folder: Path) -> None:
    path = folder / "state.npz"
    path.write_bytes(path.read_bytes()[:-1] + b"x")


@pytest.mark.parametrize("case,args,expected", [
    ("not a run", ["--set", "run.duration=1"], ["holds no finished run"]),
    ("failed run", ["--set", "run.duration=1"], ["its run failed"]),
    ("other engine", ["--engine", "liggghts", "--set", "run.duration=1"],
     ["engine 'edmd', not 'liggghts'"]),
    ("other scene", ["--set", "run.duration=1", "--set", "fluid.u_star=0.6"],
     ["another scene", "fluid.u_star = 0.5 there, 0.6 here"]),
    ("corrupted state", ["--set", "run.duration=1"], ["state.npz is corrupted"]),
    ("missing state", ["--set", "run.duration=1"], ["saved state", "is missing"]),
    ("with --out", ["--out", "elsewhere", "--set", "run.duration=1"], ["--out cannot be given"]),
])
def test_bad_continues_are_refused_and_leave_the_folder_as_it_was(tmp_path, capsys, case, args,
                                                                   expected):
    run = tmp_path / "run"
    assert cli("--out", str(run), "--set", "run.duration=1") == 0
    target = run
    if case == "not a run":
        target = tmp_path / "empty"
        target.mkdir()
        (target / "notes.txt").write_text("not a run\n")
    elif case == "failed run":
        target = _failed_run(tmp_path)
    elif case == "corrupted state":
        _corrupt(run)
    elif case == "missing state":
        (run / "state.npz").unlink()
    before = folder_digest(target)
    capsys.readouterr()
    assert cli("--continue", str(target), *args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(target) in err[0] and "cannot continue" in err[0] or \
        case == "with --out", err
    for piece in expected:
        assert piece in err[0], err[0]
    assert folder_digest(target) == before


def test_a_failed_continuation_keeps_the_run_and_says_why(tmp_path, capsys):
    run = tmp_path / "run"
    assert cli("--out", str(run), "--set", "run.duration=1") == 0
    series = (run / "timeseries.csv").read_bytes()
    state = (run / "state.npz").read_bytes()
    capsys.readouterr()
    assert cli("--continue", str(run), "--set", "run.duration=50", "--set",
               "run.wall_time_limit=1e-4") == 1
    err = capsys.readouterr().err
    assert "wall-clock limit" in err and str(run / "continuation.failed") in err
    assert (run / "timeseries.csv").read_bytes() == series
    assert (run / "state.npz").read_bytes() == state
    s = json.loads((run / "summary.json").read_text())
    assert s["status"] == "ok" and s["sim_time"] == 1.0
    assert s["continuation_failures"][0]["error_type"] == "WallClockError"
    # the run goes on from where it was
    assert cli("--continue", str(run), "--set", "run.duration=1") == 0
    assert json.loads((run / "summary.json").read_text())["sim_time"] == 2.0
    assert (run / "continuation.failed").exists()  # its files stay, as the summary says


def test_snapshots_join_without_repeating_the_saved_time(tmp_path):
    """A continuation's first snapshot repeats the saved time up to the engine
    clock's round-off (LIGGGHTS: 120.00000000000001 after 120.00000000000001):
    it is not appended again, and snapshots left after the saved time by a merge
    that failed half-way are replaced, so the joined times increase."""
    from pycoupling.snapshots import Snapshot, append_series, read_times, write_snapshot

    def snap(t):
        one = np.ones(1)
        return Snapshot(t, one, one, one, one, one, one, np.zeros(1, bool), None)

    first, stage = tmp_path / "run" / "snapshots", tmp_path / "stage"
    t_saved = 120.00000000000001
    for i, t in enumerate([118.0, t_saved, 122.0]):  # 122: a failed merge's leftover
        write_snapshot(first, i, snap(t))
    for i, t in enumerate([t_saved + 1e-14, 122.0, 124.0]):
        write_snapshot(stage, i, snap(t))
    moved = append_series(stage, first, 120.0, 1e-9 * 120.0)
    times = [t for _, t, _ in read_times(first)]
    assert moved == 2 and times == [118.0, t_saved, 122.0, 124.0]
    assert sorted(p.name for p in first.glob("*.vtu")) == [f"grains_00000{i}.vtu" for i in range(4)]
    assert [s.t for s in read_snapshots(tmp_path / "run")] == times


def test_a_merge_that_fails_leaves_the_run_as_it_was(tmp_path, capsys, monkeypatch):
    """The whole run's analysis fails after the continuation ran: the run's series,
    state and snapshots stay as they were (the snapshots joined are taken back),
    the failure is in its summary, and the run continues later."""
    import pycoupling.results as results

    run = tmp_path / "run"
    assert cli("--out", str(run), "--set", "run.duration=1") == 0
    before = {k: v for k, v in folder_digest(run).items() if k != "summary.json"}
    real = results.run_analysis

    def broken(folder, series=None):
        raise ValueError("snapshot times must increase")

    monkeypatch.setattr(results, "run_analysis", broken)
    capsys.readouterr()
    with pytest.raises(ValueError):
        cli("--continue", str(run), "--set", "run.duration=1")
    after = {k: v for k, v in folder_digest(run).items()
             if k != "summary.json" and not k.startswith("continuation.failed")}
    assert after == before
    s = json.loads((run / "summary.json").read_text())
    assert s["sim_time"] == 1.0 and s["continuation_failures"][0]["error_type"] == "ValueError"
    monkeypatch.setattr(results, "run_analysis", real)
    assert cli("--continue", str(run), "--set", "run.duration=1") == 0
    assert [s.t for s in read_snapshots(run)] == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])


def test_a_run_without_snapshots_stays_without_them_when_continued(tmp_path):
    """No snapshots asked for: the continued run gets no empty series (an empty
    grains.pvd that ParaView would open, and that has_snapshots would count)."""
    run = tmp_path / "run"
    sets = [s for s in SETS if not s.startswith("run.snapshot_interval")]
    assert cli("--out", str(run), "--set", "run.duration=1", sets=sets) == 0
    assert cli("--continue", str(run), "--set", "run.duration=1", sets=sets) == 0
    assert json.loads((run / "summary.json").read_text())["sim_time"] == pytest.approx(2.0)
    assert not (run / "snapshots").exists()
