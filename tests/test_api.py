"""The Python interface (pycoupling.api, exported by ``import pycoupling``): a
scene loaded with overrides, run on both engines into folders and read back,
continued, a sweep and its report; bad input raises the command line's errors,
with its messages, before anything is written; and ``import pycoupling`` stays
cheap."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import pycoupling
from pycoupling.cli import main
from pycoupling.errors import InputError, PathError, StateError
from pycoupling.scene import SceneError
from pycoupling.sweepfile import SweepError
from test_cli import TINY_SWEEP  # the command line tests' one-run sweep

needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None,
                                    reason="the liggghts binary is not installed")
# a 10 d box of 40 grains: a second or two per t0 on edmd (as tests/test_continue.py)
TINY = {"box.width": 10.0, "bed.n_grains": 40, "fluid.u_star": 0.5, "run.duration": 2.0,
        "run.output_interval": 0.25, "grains.mass_model": "sphere",
        "run.snapshot_interval": 1.0}


def tree(folder) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_import_pycoupling_imports_neither_numba_nor_the_engines():
    """The package's import, its names and --version stay cheap: no numpy,
    numba or engine module until a function runs."""
    code = ("import sys, pycoupling; from pycoupling import run, read_run, Run, run_sweep; "
            "from pycoupling.cli import main\n"
            "try:\n    main(['--version'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numba', 'numpy', 'pandas', 'pycoupling.edmd', "
            "'pycoupling.liggghts', 'pycoupling.runner') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "[]"


def test_the_public_names_outlive_imports_of_the_package_s_modules():
    """Importing pycoupling.sweep, .report or .scenes binds those names on the
    package: the functions have other names, and each name in __all__ stays."""
    import pycoupling.report  # noqa: F401
    import pycoupling.scenes  # noqa: F401
    import pycoupling.sweep  # noqa: F401

    for name in pycoupling.__all__:
        assert name in dir(pycoupling) and getattr(pycoupling, name) is not None
    for name in ("load_scene", "run", "continue_run", "read_run", "run_sweep", "write_report",
                 "shipped_scenes", "shipped_sweeps"):
        assert callable(getattr(pycoupling, name)) and name in pycoupling.__all__
    assert pycoupling.InputError is InputError
    assert "saltation-log" in pycoupling.shipped_scenes()
    assert "default" in pycoupling.shipped_sweeps()
    with pytest.raises(AttributeError, match="no_such_name"):
        pycoupling.no_such_name  # noqa: B018


def test_overrides_as_a_dict_are_read_as_set_values_are():
    """A dict of any values gives the scene a list of --set strings gives: strings
    read as TOML values (else words), numpy numbers and ints converted."""
    as_list = pycoupling.load_scene("saltation-log", [
        "fluid.u_star=0.5", "bed.n_grains=40", "grains.mass_model=sphere", "box.width=10",
        "fluid.profile=parabolic", "run.wall_time_limit=600"])
    as_dict = pycoupling.load_scene("saltation-log", {
        "fluid.u_star": "0.5", "bed.n_grains": np.int64(40), "grains.mass_model": "sphere",
        "box.width": 10, "fluid.profile": "parabolic", "run.wall_time_limit": np.float64(600)})
    assert as_dict == as_list
    assert as_dict.fluid.u_star == 0.5 and as_dict.bed.n_grains == 40
    assert type(as_dict.bed.n_grains) is int and as_dict.box.width == 10.0
    assert pycoupling.load_scene("saltation-log") == pycoupling.load_scene("saltation-log", {})


@pytest.mark.parametrize("overrides,pieces", [
    ({"fluid.ustar": 1}, ["unknown scene key fluid.'ustar'"]),
    ({"fluid.u_star": -1}, ["fluid.u_star = -1", ">= 0"]),
    ({"fluid.u_star": "fast"}, ["fluid.u_star = 'fast'"]),
    ({"u_star": 1}, ["--set u_star: expected table.key"]),
    ({3: 1}, ["--set 3"]),
    (["fluid.u_star"], ["--set 'fluid.u_star': expected key=value"]),
    ([("fluid.u_star", 0.5)], ["expected key=value"]),
    ("fluid.u_star=0.5", ["not one string"]),
])
def test_bad_overrides_raise_scene_errors(overrides, pieces):
    with pytest.raises(SceneError) as exc:
        pycoupling.load_scene("saltation-log", overrides)
    for piece in pieces:
        assert piece in str(exc.value)


def test_a_run_read_back_and_continued_on_edmd(tmp_path):
    """run -> Run: the summary (the scene with its overrides), the time series as
    a DataFrame to the end time, the snapshots and the bed; read_run reads the
    same; continue_run extends the series and recomputes the summary."""
    scene = pycoupling.load_scene("saltation-log", TINY)
    run = pycoupling.run(scene, "edmd", tmp_path / "a")
    assert isinstance(run, pycoupling.Run) and run.folder == tmp_path / "a"
    assert run.status == "ok" and run.summary["engine"] == "edmd"
    for key in ("status", "mean_flux", "mean_flux_err", "sim_time", "wall_time_s", "analysis",
                "provenance", "scene"):
        assert key in run.summary, key
    assert run.summary["scene"]["fluid"]["u_star"] == 0.5
    assert run.summary["scene"]["bed"]["n_grains"] == 40 and run.scene == scene
    series = run.timeseries
    assert isinstance(series, pd.DataFrame) and {"t", "flux"} <= set(series.columns)
    assert series["t"].iloc[-1] == pytest.approx(2.0) and len(series) == 9
    assert [p.name for p in run.snapshots] == [f"grains_{k:06d}.vtu" for k in range(3)]
    assert run.pvd.name == "grains.pvd" and run.bed == tmp_path / "a" / "bed.csv"
    assert "summary" not in repr(run) and str(tmp_path / "a") in repr(run)

    again = pycoupling.read_run(str(tmp_path / "a"))
    assert again.summary == run.summary == json.loads((tmp_path / "a" / "summary.json")
                                                      .read_text())
    pd.testing.assert_frame_equal(again.timeseries, series)

    longer = pycoupling.continue_run(scene.replace(**{"run.duration": 1.0}), "edmd",
                                     tmp_path / "a")
    assert longer.status == "ok" and longer.summary["sim_time"] == pytest.approx(3.0)
    assert longer.timeseries["t"].iloc[-1] == pytest.approx(3.0) and len(longer.timeseries) == 13
    pd.testing.assert_frame_equal(longer.timeseries.iloc[:len(series)], series)
    assert [s["t_end"] for s in longer.summary["segments"]] == [2.0, 3.0]
    assert longer.scene.run.duration == 3.0 and len(longer.snapshots) == 4
    assert pycoupling.read_run(tmp_path / "a").summary == longer.summary


def _bad_calls(tmp_path):
    run = pycoupling.run
    tiny = pycoupling.load_scene("saltation-log", TINY)
    return [
        (lambda: run(tiny, "lammps", tmp_path / "r"), SceneError,
         "engine = 'lammps' is not allowed: one of edmd, liggghts"),
        (lambda: pycoupling.continue_run(tiny, "lammps", tmp_path), SceneError,
         "engine = 'lammps' is not allowed"),
        (lambda: run("saltation-log", "edmd", tmp_path / "r", bed=tmp_path / "missing.csv"),
         PathError, "--bed"),
        (lambda: run(pycoupling.load_scene("saltation-log", {"box.width": 1e12}), "edmd",
                     tmp_path / "r"), SceneError, "memory"),
        (lambda: run(tiny, "liggghts", tmp_path / "r", ranks=0), SceneError,
         "liggghts.ranks = 0"),
        (lambda: run("no-such-scene", "edmd", tmp_path / "r"), SceneError,
         "neither a TOML file nor a shipped scene"),
        (lambda: pycoupling.continue_run(tiny, "edmd", tmp_path / "r"), StateError,
         "no such run folder"),
        (lambda: pycoupling.read_run(tmp_path), PathError, "holds no run"),
        (lambda: pycoupling.run_sweep(tmp_path / "missing.toml", tmp_path / "s"), SweepError,
         "neither a TOML file nor a shipped sweep"),
        (lambda: pycoupling.run_sweep("default", tmp_path / "s", workers=0), SweepError,
         "--workers 0"),
        (lambda: pycoupling.write_report(tmp_path), PathError, "not a sweep folder"),
    ]


@pytest.mark.parametrize("case", range(11))
def test_bad_input_raises_an_input_error_before_anything_is_written(tmp_path, monkeypatch,
                                                                    case):
    monkeypatch.chdir(tmp_path)
    call, error, piece = _bad_calls(tmp_path)[case]
    before = tree(tmp_path)
    with pytest.raises(error) as exc:
        call()
    assert isinstance(exc.value, InputError) and piece in str(exc.value)
    assert "\n" not in str(exc.value)
    assert tree(tmp_path) == before


@pytest.mark.parametrize("api,argv", [
    (lambda p: pycoupling.run("saltation-log", "edmd", p / "r", bed=p / "missing.csv"),
     lambda p: ["run", "saltation-log", "--out", str(p / "r"), "--bed", str(p / "missing.csv")]),
    (lambda p: pycoupling.load_scene("saltation-log", {"fluid.u_star": -1}),
     lambda p: ["run", "saltation-log", "--set", "fluid.u_star=-1"]),
    (lambda p: pycoupling.continue_run("saltation-log", "edmd", p),
     lambda p: ["run", "saltation-log", "--continue", str(p)]),
])
def test_the_errors_say_what_the_command_line_says(tmp_path, capsys, api, argv):
    with pytest.raises(InputError) as exc:
        api(tmp_path)
    assert main(argv(tmp_path)) == 2
    assert capsys.readouterr().err == f"pycoupling: {exc.value.label}: {exc.value}\n"


def test_a_sweep_through_the_api_writes_its_report(tmp_path):
    """run_sweep runs a sweep file and writes its report, records the equivalent
    command line in plan.json, and a second call skips the finished run;
    write_report writes it again."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_SWEEP)
    out = tmp_path / "s"
    sweep = pycoupling.run_sweep(path, out, workers=1)
    assert isinstance(sweep, pycoupling.Sweep) and sweep.name == "tiny"
    assert sweep.folder == out.resolve() and sweep.report == out.resolve() / "report.md"
    assert sweep.report.is_file() and "## Saturation" in sweep.report.read_text()
    assert len(sweep.runs) == 1 and sweep.ran == sweep.runs and sweep.failed == ()
    assert sweep.skipped == () and sweep.outcomes == ()
    plan = json.loads((out / "plan.json").read_text())
    assert plan["command"] == f"pycoupling sweep {path} --out {out} --workers 1"
    run = pycoupling.read_run(out / "runs" / sweep.runs[0])
    assert run.status == "ok" and run.timeseries["t"].iloc[-1] == pytest.approx(0.5)

    again = pycoupling.run_sweep(path, out, workers=1)
    assert again.skipped == sweep.runs and again.ran == ()
    assert pycoupling.write_report(out) == sweep.report


@pytest.mark.liggghts
@needs_liggghts
def test_liggghts_through_the_api_starts_from_the_edmd_run_s_bed(tmp_path):
    scene = pycoupling.load_scene("saltation-log", {**TINY, "run.duration": 1.0})
    a = pycoupling.run(scene, "edmd", tmp_path / "a")
    b = pycoupling.run(scene, "liggghts", tmp_path / "b", bed=a.bed, ranks=1)
    assert b.status == "ok" and b.summary["engine"] == "liggghts"
    assert b.summary["scene"]["liggghts"]["ranks"] == 1
    assert b.bed.read_bytes() == a.bed.read_bytes()  # the very same grains
    assert b.timeseries["t"].iloc[-1] == pytest.approx(1.0)
    assert b.summary["provenance"]["engine"].startswith("LIGGGHTS")
    assert len(b.snapshots) == len(a.snapshots) == 2
