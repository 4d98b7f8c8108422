"""Sweeps: plans and hashes, then tiny sweeps on the real engines end to end,
killed half-way and resumed, and with a failing run."""
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pycoupling.results import run_state
from pycoupling.sweep import plan
from pycoupling.sweepfile import SweepError, load_sweep, shipped_sweeps
from pycoupling.sweepplan import read_plan

TINY = """
name = "tiny"
engines = {engines}
[set]
box.width = 10.0
bed.n_grains = 40
run.duration = 2.0
run.output_interval = 0.05
grains.mass_model = "sphere"
[profile.log]
scene = "saltation-log"
u_star = [0.2, 0.3]
{extra}
"""


def _engines_missing() -> str:
    missing = []
    for mod in ("pycoupling.edmd.engine", "pycoupling.liggghts.engine"):
        try:
            __import__(mod)
        except Exception as exc:  # noqa: BLE001
            missing.append(f"{mod} does not import ({type(exc).__name__}: {exc})")
    if shutil.which("liggghts") is None:
        missing.append("the liggghts binary is not on the PATH")
    return "; ".join(missing)


needs_engines = pytest.mark.skipif(bool(_engines_missing()), reason=_engines_missing() or "ok")


def write_sweep(tmp_path, engines=("edmd", "liggghts"), extra="") -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(engines=json.dumps(list(engines)), extra=extra))
    return path


def sweep_cmd(sweep_file, out, *more):
    return [sys.executable, "-m", "pycoupling", "sweep", str(sweep_file), "--out", str(out),
            "--workers", "1", *more]


def starts(folder: Path) -> int:
    log = folder / "sweep.log"
    return log.read_text().count(" start ") if log.exists() else 0


# -- plans -----------------------------------------------------------------------
def test_plan_hashes_names_and_pairs(tmp_path):
    spec = load_sweep(write_sweep(tmp_path))
    runs = plan(spec)
    assert len(runs) == 4
    names = {r.folder_name for r in runs}
    assert "edmd-log-u0.2-b1-" + runs[0].hash in names
    # the hash covers the scene and the engine; the pair key only the physics and bed
    by_u = {}
    for r in runs:
        by_u.setdefault(r.u_star, []).append(r)
    for pair in by_u.values():
        assert pair[0].hash != pair[1].hash and pair[0].pair_key == pair[1].pair_key
    assert by_u[0.2][0].pair_key != by_u[0.3][0].pair_key
    assert all(r.scene.grains.mass_model == "sphere" and r.scene.box.width == 10.0 for r in runs)
    # stable: the same file gives the same hashes
    assert [r.hash for r in plan(load_sweep(write_sweep(tmp_path)))] == [r.hash for r in runs]


def test_replicas_are_beds_of_other_seeds_paired_across_engines(tmp_path):
    """replicas = 3: every (engine, profile, u*) on the beds of seeds 1, 2, 3 (the
    scene's own first); the replicas of a point share its point_key, each bed is a
    cross-code pair of its own; a list gives the seeds themselves."""
    runs = plan(load_sweep(_with(tmp_path, "replicas = 3\n")))
    assert len(runs) == 12
    point = [r for r in runs if r.engine == "edmd" and r.u_star == 0.2]
    assert [r.bed_seed for r in point] == [1, 2, 3]
    assert len({r.point_key for r in point}) == 1 and len({r.hash for r in point}) == 3
    assert len({r.point_key for r in runs}) == 4  # 2 engines x 2 u*
    pairs = pd.Series([r.pair_key for r in runs]).value_counts()
    assert len(pairs) == 6 and (pairs == 2).all()  # 2 u* x 3 beds, one run per engine
    assert "-b2-" in point[1].folder_name
    seeds = plan(load_sweep(_with(tmp_path, "replicas = [4, 9]\n")))
    assert sorted({r.bed_seed for r in seeds}) == [4, 9]
    for bad, key in (("replicas = 0\n", "replicas = 0"), ("replicas = [1, 1]\n", "repeats"),
                     ("replicas = [-1]\n", "replicas = [-1]"),
                     ("\n[continuation]\nmax_duration = -1.0\n", "continuation.max_duration"),
                     ("\n[continuation]\nmax_duration = 10.0\nrounds = 2\n", "continuation =")):
        with pytest.raises(SweepError, match=key.replace("[", r"\[")):
            load_sweep(_with(tmp_path, bad))


def _with(tmp_path, lines: str) -> Path:
    """The tiny sweep with top-level lines added before its tables, or a table
    (lines starting with a newline) after them."""
    path = write_sweep(tmp_path)
    text = path.read_text()
    path.write_text(text + lines if lines.startswith("\n") else lines + text)
    return path


def test_engine_settings_do_not_break_pairs(tmp_path):
    extra = '[engine.liggghts]\n"liggghts.t_contact" = 0.02\n'
    runs = plan(load_sweep(write_sweep(tmp_path, extra=extra)))
    lig = [r for r in runs if r.engine == "liggghts"]
    assert all(r.scene.liggghts.t_contact == 0.02 for r in lig)
    assert len({r.pair_key for r in runs}) == 2


def test_bad_sweep_files_name_the_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('engines = ["edmd"]\n[profile.log]\nscene = "saltation-log"\nu_star = [0.1, 0.1]\n')
    with pytest.raises(SweepError, match="repeats"):
        load_sweep(p)
    p.write_text('engines = ["edmd"]\n[profile.log]\nscene = "saltation-log"\nu_star = [0.1]\n'
                 '[set]\n"grains.friction" = -1\n')
    with pytest.raises(SweepError, match="grains.friction"):
        plan(load_sweep(p))


@pytest.mark.parametrize("name", ["default", "seed", "large", "size", "depth-relaxed", "quick",
                                  "feedback", "feedback-depth", "friction"])
def test_shipped_sweeps_plan(name):
    assert name in shipped_sweeps()
    spec = load_sweep(name)
    runs = plan(spec)
    profiles = {r.scene.fluid.profile for r in runs}
    assert profiles == {"log", "parabolic"}
    assert {r.engine for r in runs} == {"edmd", "liggghts"}
    # every u* on both engines, as cross-code pairs (the accuracy and stability
    # studies vary one engine's own settings: no pairs)
    keys = pd.Series([r.pair_key for r in runs
                      if r.study not in ("accuracy", "stability", "matched", "hard_limit")]
                      ).value_counts()
    assert (keys == 2).all()


@pytest.mark.parametrize("name, dims", [("friction", 2), ("friction-3d", 3)])
def test_the_friction_sweeps_run_both_contact_models_on_the_hard_limits_beds(name, dims):
    """Every bed of [study.hard_limit] has LIGGGHTS at three t_contact and edmd
    with smooth lasting contacts (its own and the matched collision rule) and
    frictional ones (2D: with either rule; 3D: at the drag updates, with
    edmd.contact_steps = 10, and with it and edmd.release = 'contact_update'), with a
    snapshot at the end (for the compaction)."""
    runs = plan(load_sweep(name))  # the hard limit's first t_contact and edmd's own
    assert {r.scene.dimensions for r in runs} == {dims}  # rule are the flux-law runs
    by_bed = {}
    for r in runs:
        key = (r.profile, r.scene.bed.seed)
        e = r.scene.edmd
        what = (r.engine, r.scene.liggghts.t_contact if r.engine == "liggghts" else
                (e.contacts, e.match, e.contact_steps, e.release))
        by_bed.setdefault(key, set()).add(what)
        assert r.scene.run.snapshot_interval == r.scene.run.duration
    for key, what in by_bed.items():
        if dims == 2:
            frictional = {("frictional", "none", 1, "at_once"),
                          ("frictional", "liggghts", 1, "at_once")}
        else:
            frictional = {("frictional", "none", 1, "at_once"),
                          ("frictional", "none", 10, "at_once"),
                          ("frictional", "none", 10, "contact_update")}
        assert {w[1] for w in what if w[0] == "edmd"} == {
            ("smooth", "none", 1, "at_once"), ("smooth", "liggghts", 1, "at_once")} | frictional
        assert {w[1] for w in what if w[0] == "liggghts"} >= {0.01, 0.005, 0.0025}


# -- tiny sweeps on the real engines -------------------------------------------
@needs_engines
@pytest.mark.liggghts
def test_tiny_sweep_killed_and_resumed(tmp_path):
    sweep_file = write_sweep(tmp_path)
    out = tmp_path / "out"
    proc = subprocess.Popen(sweep_cmd(sweep_file, out), start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 240
    done = []
    try:
        while time.time() < deadline and proc.poll() is None:
            folders = sorted((out / "runs").glob("*")) if (out / "runs").exists() else []
            done = [f for f in folders if run_state(f) == "done"]
            if done:
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its dask workers, at once
        proc.wait()
    assert done, "no run finished before the deadline: " + proc.stdout.read().decode()[-2000:]
    assert len(done) < 4, "the sweep finished before it could be killed: make its runs longer"
    assert not (out / "report.md").exists()
    before = {f.name: ((f / "summary.json").read_bytes(), (f / "summary.json").stat().st_mtime_ns)
              for f in done}

    result = subprocess.run(sweep_cmd(sweep_file, out), capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"{len(before)} already done" in result.stdout
    folders = sorted((out / "runs").glob("*"))
    assert len(folders) == 4 and all(run_state(f) == "done" for f in folders)
    for f in folders:
        if f.name in before:  # finished before the kill: untouched, run once
            assert ((f / "summary.json").read_bytes(),
                    (f / "summary.json").stat().st_mtime_ns) == before[f.name]
            assert starts(f) == 1
        else:  # at most the one in progress at the kill was started before
            assert 1 <= starts(f) <= 2
    assert sum(starts(f) == 2 for f in folders) <= 1
    params = json.loads((folders[0] / "params.json").read_text())
    assert folders[0].name.endswith(params["hash"])

    report = (out / "report.md").read_text()
    for piece in ("## Saturation", "## Flux laws", "## Cross-code validation", "## Commands",
                  "figures/flux_log.png", "figures/crosscode.png"):
        assert piece in report
    for table in ("saturation.csv", "fluxlaws.csv", "crosscode.csv"):
        assert (out / table).exists()
    pairs = pd.read_csv(out / "crosscode.csv")
    assert len(pairs) == 2 and pairs["same_bed"].all()
    for png in ("flux_log.png", "timeseries_log.png", "crosscode.png"):
        assert (out / "figures" / png).stat().st_size > 1000

    # a third call runs nothing and only rewrites the report
    again = subprocess.run(sweep_cmd(sweep_file, out), capture_output=True, text=True,
                           timeout=120)
    assert "4 already done, 0 run now" in again.stdout
    assert all(starts(f) <= 2 for f in folders)


def test_local_cluster_shape_gives_every_run_its_cores():
    from pycoupling.sweep import local_cluster_shape

    assert local_cluster_shape(2, 1) == (2, 1)  # one-rank runs: one-threaded processes
    assert local_cluster_shape(2, 2) == (1, 2)  # two ranks: one worker holding both cores
    assert local_cluster_shape(5, 2) == (2, 2)
    with pytest.raises(SweepError, match="needs 2 cores"):
        local_cluster_shape(1, 2)


@needs_engines
@pytest.mark.liggghts
def test_failing_run_is_recorded_and_does_not_stop_the_sweep(tmp_path):
    # a second profile whose LIGGGHTS binary does not exist: its runs fail in
    # the real engine's launcher, the others must finish.  Two MPI ranks a run
    # on two cores: the runs declare 2 cores each (dask resources), so they
    # run one at a time.
    extra = ('[profile.broken]\nscene = "saltation-log"\nu_star = [0.25]\n'
             'set = { "liggghts.binary" = "/nonexistent/liggghts" }\n'
             '[engine.liggghts]\n"liggghts.ranks" = 2\n')
    sweep_file = write_sweep(tmp_path, engines=("liggghts",), extra=extra)
    out = tmp_path / "out"
    one_core = subprocess.run(sweep_cmd(sweep_file, out), capture_output=True, text=True,
                              timeout=300)
    assert one_core.returncode == 2 and "needs 2 cores" in one_core.stderr
    assert not out.exists()  # refused before anything was written
    cmd = sweep_cmd(sweep_file, out)
    cmd[cmd.index("--workers") + 1] = "2"
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 1, result.stdout + result.stderr  # 1: some runs failed
    assert set(read_plan(out).runs["cores"]) == {2}
    spans = []
    for f in (out / "runs").glob("*"):
        s = json.loads((f / "summary.json").read_text())
        if s["status"] == "ok":
            assert s["ranks"] == 2
            spans.append((s["started_at"], s["finished_at"]))
    (a0, a1), (b0, b1) = sorted(spans)
    assert a1 <= b0, "two 2-rank runs overlapped on a 2-core cluster"
    folders = {f.name.split("-")[1] + f.name.split("-")[2]: f for f in (out / "runs").glob("*")}
    bad = folders["brokenu0.25"]
    assert run_state(bad) == "failed"
    summary = json.loads((bad / "summary.json").read_text())
    assert summary["reason"] and "failed" in (bad / "sweep.log").read_text()
    assert run_state(folders["logu0.2"]) == "done" and run_state(folders["logu0.3"]) == "done"
    report = (out / "report.md").read_text()
    assert "1 failed" in report and bad.name in report

    # kept on a rerun, redone with --retry-failed
    subprocess.run(cmd, capture_output=True, timeout=300)
    assert starts(bad) == 1
    subprocess.run(cmd + ["--retry-failed"], capture_output=True, timeout=300)
    assert starts(bad) == 2 and run_state(bad) == "failed"
    assert starts(folders["logu0.2"]) == 1


THIN = """
name = "thin"
engines = ["edmd"]
replicas = 2
[continuation]
max_duration = 4.0
max_rounds = 2
[set]
box.width = 10.0
run.duration = 2.0
run.output_interval = 0.05
run.snapshot_interval = 0.25
grains.mass_model = "sphere"
fluid.u_star = 0.6
[profile.deep]
scene = "saltation-log"
u_star = [0.6]
set = { "bed.n_grains" = 40 }
[profile.thin]
scene = "saltation-log"
u_star = [0.6]
set = { "bed.n_grains" = 15 }
"""


@needs_engines
def test_a_sweep_continues_short_runs_and_leaves_exhausted_beds_out(tmp_path):
    """Two points at log u* = 0.6 on 10 d boxes: 4 grain layers, and 1.5 (a bed the
    flow digs through).  Runs of 2 t0 are far too short: the deep point's replicas
    are continued to the cap (4 t0) from their saved state, in one round; the thin
    bed is flagged exhausted in the saturation table (from the snapshots after the
    transient, every 0.25 t0), not continued, and left out of its point with the
    reason."""
    path = tmp_path / "thin.toml"
    path.write_text(THIN)
    out = tmp_path / "out"
    proc = subprocess.run(sweep_cmd(path, out), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    sat = pd.read_csv(out / "saturation.csv")
    deep, thin = sat[sat["profile"] == "deep"], sat[sat["profile"] == "thin"]
    assert len(deep) == len(thin) == 2
    assert (deep["duration"] == 4.0).all() and (deep["segments"] == 2).all()
    assert not deep["bed_exhausted"].astype(bool).any()
    assert thin["bed_exhausted"].astype(bool).all() and (thin["duration"] == 2.0).all()
    assert thin["exclude"].str.startswith("bed exhausted: only").all()
    for folder in deep["folder"]:
        log = (out / "runs" / folder / "sweep.log").read_text()
        assert log.count("continue edmd by 2 t0") == 1
    points = pd.read_csv(out / "points.csv").set_index("profile")
    assert points.loc["thin", "excluded"].startswith("bed exhausted")
    assert points.loc["deep", "n_runs"] == 2
    report = (out / "report.md").read_text()
    assert "2 flux-law runs were continued" in report and "bed exhausted: only" in report
    # a rerun finds nothing to do: the deep runs are at the cap, the thin ones exhausted
    again = subprocess.run(sweep_cmd(path, out), capture_output=True, text=True, timeout=300)
    assert "4 already done, 0 run now" in again.stdout and "0 continued" in again.stdout


def test_the_finite_size_study_expands_into_replicated_runs(tmp_path):
    extra = ('[study.size]\nu_star = { log = 0.3 }\nwidths = [10.0, 20.0, 40.0]\n'
             'layers = [2.0, 8.0]\nreplicas = 2\nset = { "run.duration" = 3.0 }\n')
    spec = load_sweep(write_sweep(tmp_path, engines=("edmd",), extra=extra))
    from pycoupling.studies import study_points
    pts = [p for p in study_points(spec) if p.study == "size"]
    # widths at the flux runs' 4 grains per d (40 grains in 10 d), depths at 10 d
    width = [p for p in pts if p.role == "width"]
    assert sorted({(p.run.scene.box.width, p.run.scene.bed.n_grains) for p in width}) == \
        [(10.0, 40), (20.0, 80), (40.0, 160)]
    depth = [p for p in pts if p.role == "depth"]
    assert sorted({(p.x, p.run.scene.bed.n_grains) for p in depth}) == [(2.0, 20), (8.0, 80)]
    assert len(width) == 6 and len(depth) == 4  # every point on 2 beds
    largest = {p.run.scene.bed.seed: p.run.hash for p in width if p.x == 40.0}
    assert all(p.reference_hash == largest[p.run.scene.bed.seed] for p in width)
    runs = plan(spec)
    size_runs = [r for r in runs if r.study == "size"]
    assert len(size_runs) == 10 and all(r.scene.run.duration == 3.0 for r in size_runs)
    from pycoupling.studies import is_continuable
    assert all(is_continuable(r.study, r.role) for r in size_runs)
    with pytest.raises(SweepError, match="study.size.widths"):
        plan(load_sweep(write_sweep(tmp_path, extra=extra.replace("[10.0, 20.0, 40.0]",
                                                                  "[]"))))


def test_an_infinite_error_bar_read_back_from_summaries_is_a_number(tmp_path):
    """summary.json holds an infinite Q_s_err as "inf" (a run too short for an
    error bar, as in the install check's 2 t0 sweep): the saturation table reads
    it back as a number, and the cross-code table is built from it."""
    import json as json_
    from pycoupling.report.runs import saturation_table
    from pycoupling.report.sweep_report import cross_code

    rows = []
    for engine in ("edmd", "liggghts"):
        folder = tmp_path / "runs" / engine
        folder.mkdir(parents=True)
        (folder / "summary.json").write_text(json_.dumps(
            {"status": "ok", "analysis": {"Q_s": 0.5, "Q_s_err": "inf", "saturated": False,
                                          "t_sat": 0.0, "extra_time": 1.0}}))
        rows.append({"folder": engine, "engine": engine, "profile": "log", "u_star": 0.4,
                     "state": "done", "duration": 2.0, "pair_key": "p", "point_key": "q",
                     "bed_sha": "b"})
    sat = saturation_table(tmp_path, pd.DataFrame(rows))
    assert sat["Q_s_err"].dtype == float and np.isinf(sat["Q_s_err"]).all()
    pairs = cross_code(sat)
    assert len(pairs) == 1 and pairs["agree"].isna().all()  # an infinite error: undecided


@needs_engines
def test_a_sweep_relaxes_each_bed_once_before_its_runs(tmp_path):
    """With bed.relax, a sweep relaxes every bed its runs need once, in OUT/beds/,
    before the runs (which all find theirs done), and the pairs keep one bed."""
    path = tmp_path / "relaxed.toml"
    path.write_text(TINY.format(engines=json.dumps(["edmd", "liggghts"]), extra="")
                    .replace("[set]\n", "[set]\nbed.relax = 2.0\n"))
    out = tmp_path / "out"
    result = subprocess.run(sweep_cmd(path, out), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert len(list((out / "beds").glob("relax-*/"))) == 2  # one per u*: the flow differs
    summaries = [json.loads((f / "summary.json").read_text()) for f in (out / "runs").glob("*")]
    assert len(summaries) == 4
    assert all(s["bed_relax"]["reused"] for s in summaries)
    pairs = pd.read_csv(out / "crosscode.csv")
    assert len(pairs) == 2 and pairs["same_bed"].all()
    assert "Beds relaxed before the runs (`bed.relax`: 2 t0" in (out / "report.md").read_text()


def test_a_point_without_pairs_is_not_warned_of_different_beds(tmp_path):
    """Where the runs that count lie on different beds (no pair), the cross-code
    table cannot compare bed files: same_bed is unknown, and the text does not warn
    that a pair started from different beds."""
    import json as json_
    from pycoupling.report.runs import saturation_table
    from pycoupling.report.sweep_report import _cross_code_text, cross_code

    rows = []
    for engine, counted_bed in (("edmd", 1), ("liggghts", 2)):
        for bed in (1, 2):
            folder = tmp_path / "runs" / f"{engine}{bed}"
            folder.mkdir(parents=True)
            (folder / "summary.json").write_text(json_.dumps(
                {"status": "ok", "analysis": {"Q_s": 0.5, "Q_s_err": 0.01, "t_sat": 0.0,
                                              "saturated": bed == counted_bed,
                                              "extra_time": 0.0}}))
            rows.append({"folder": f"{engine}{bed}", "engine": engine, "profile": "log",
                         "u_star": 0.4, "state": "done", "duration": 2.0,
                         "pair_key": f"p{bed}", "point_key": engine, "bed_sha": f"b{bed}"})
    sat = saturation_table(tmp_path, pd.DataFrame(rows))
    pairs = cross_code(sat)
    assert len(pairs) == 1 and pairs["counted"].all() and pairs["n_pairs"].iloc[0] == 0
    assert pairs["same_bed"].iloc[0] is None
    assert "Warning" not in _cross_code_text(pairs, None, {})


# -- the sweep's own saturation rule ([continuation] min_samples) ---------------------
def _correlated_run(folder: Path, seed: int = 2) -> None:
    """A finished run whose flux is stationary AR(1) noise about 1 with a correlation
    time of 12 t0 over 400 t0 (output every 0.25 t0): about 17 independent samples
    (n / (2 tau)), 10 to 20 after the Chodera cut, as the default sweep's film runs; its
    summary holds the default analysis, as a run writes it."""
    from pycoupling.results import run_analysis
    rng = np.random.default_rng(seed)
    n, rho = 1600, math.exp(-0.25 / 12.0)
    x = np.empty(n)
    x[0] = 0.0
    for k in range(1, n):
        x[k] = rho * x[k - 1] + math.sqrt(1 - rho * rho) * rng.normal()
    folder.mkdir(parents=True)
    pd.DataFrame({"t": 0.25 * np.arange(n), "flux": 1.0 + 0.1 * x}).to_csv(
        folder / "timeseries.csv", index=False)
    (folder / "summary.json").write_text(json.dumps({"status": "ok", "sim_time": 0.25 * (n - 1)}))
    summary = {"status": "ok", "sim_time": 0.25 * (n - 1), "analysis": run_analysis(folder)}
    (folder / "summary.json").write_text(json.dumps(summary))


def test_min_samples_is_checked_before_anything_runs(tmp_path):
    spec = load_sweep(write_sweep(tmp_path, extra="[continuation]\nmax_duration = 4.0\n"))
    assert spec.continuation.min_samples == 20.0  # analysis.saturation's own default
    spec = load_sweep(write_sweep(tmp_path, extra="[continuation]\nmax_duration = 4.0\n"
                                                  "min_samples = 12\n"))
    assert spec.continuation.min_samples == 12.0
    for bad in ("5", "true", '"ten"'):  # below 10 a plateau underestimates its own g
        with pytest.raises(SweepError, match=r"continuation.min_samples = .*\[10, 1000\]"):
            load_sweep(write_sweep(tmp_path, extra="[continuation]\nmax_duration = 4.0\n"
                                                      f"min_samples = {bad}\n"))


@pytest.mark.parametrize("least, saturated", [(20.0, False), (10.0, True)])
def test_a_sweep_judges_its_runs_by_its_min_samples(tmp_path, least, saturated):
    """The same run of 10 to 20 independent samples is too short for the default
    rule and saturated for a sweep asking 10, in both places that judge it: the
    sweep's continuations and the report's saturation table (from plan.json)."""
    from pycoupling.report.runs import saturation_table
    from pycoupling.sweep import continuations
    from pycoupling.sweepplan import write_plan
    extra = f"[continuation]\nmax_duration = 800.0\nmin_samples = {least}\n"
    spec = load_sweep(write_sweep(tmp_path, engines=("edmd",), extra=extra))
    runs = plan(spec)[:1]
    out = tmp_path / "out"
    _correlated_run(out / "runs" / runs[0].folder_name)
    default = json.loads((out / "runs" / runs[0].folder_name / "summary.json").read_text())
    assert 10.0 <= default["analysis"]["n_eff"] < 20.0 and not default["analysis"]["saturated"]
    todo = continuations(spec, runs, out / "runs")
    assert (len(todo) == 0) == saturated
    write_plan(out, spec.name, "test", [], [], {"max_duration": 800.0, "min_samples": least})
    row = {"folder": runs[0].folder_name, "engine": "edmd", "profile": "log", "u_star": 0.2,
           "state": "done", "duration": 399.75, "pair_key": "p", "point_key": "q", "bed_sha": "b"}
    sat = saturation_table(out, pd.DataFrame([row]), 800.0)
    assert bool(sat["saturated"].iloc[0]) == saturated
    assert (sat["continuation"].iloc[0] == "saturated") == saturated
