"""The command line: --version, python -m pycoupling, and every bad value or
bad path answered before anything runs with exit status 2 and one line that
names what is wrong."""
from __future__ import annotations

import subprocess
import sys

import pytest

from pycoupling import __version__
from pycoupling.cli import main

TINY_SWEEP = """
engines = ["edmd"]
[set]
"box.width" = 10.0
"bed.n_grains" = 20
"run.duration" = 0.5
[profile.log]
scene = "saltation-log"
u_star = [0.3]
"""


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"pycoupling {__version__}"


def test_python_dash_m_pycoupling_lists_the_scenes(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pycoupling", "scenes"], capture_output=True,
                          text=True, cwd=tmp_path, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "saltation-log" in proc.stdout.split()


def _bad_inputs(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder\n")
    not_a_bed = tmp_path / "bed.csv"
    not_a_bed.write_text("# width=10.0\nx,y,diameter,fixed\n1,2,three,0\n")
    (tmp_path / "dir.toml").mkdir()
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY_SWEEP)
    run = ["run", "saltation-log", "--quiet"]
    return [
        (run + ["--set", "box.width=1e12"], ["box.width = 1e+12", "memory"]),
        (run + ["--out", str(a_file / "run")], ["a_file", "is a file"]),
        (run + ["--out", str(a_file)], ["a_file", "it is a file"]),
        (run + ["--bed", str(tmp_path / "missing.csv")], ["--bed", "missing.csv"]),
        (run + ["--bed", str(not_a_bed), "--set", "box.width=10"],
         ["bed.csv", "line 3, column diameter: 'three' is not allowed: a number"]),
        (["run", "no-such-scene"], ["no-such-scene", "neither a TOML file nor a shipped scene"]),
        (["run", str(tmp_path / "dir.toml")], ["dir.toml", "cannot be read"]),
        (run + ["--engine", "liggghts", "--np", "0"], ["liggghts.ranks = 0", "[1, 256]"]),
        (run + ["--set", "fluid.u_star=-1"], ["fluid.u_star = -1", ">= 0"]),
        (run + ["--set", "fluid.ustar=1"], ["fluid.'ustar'"]),
        (["sweep", str(tmp_path / "missing.toml")], ["missing.toml", "neither a TOML file"]),
        (["sweep", str(sweep), "--workers", "0", "--out", str(tmp_path / "s")], ["--workers 0"]),
        (["sweep", str(sweep), "--out", str(a_file / "s")], ["sweep folder", "is a file"]),
        (["report", str(tmp_path)], ["not a sweep folder", "plan.json"]),
        (["bench", "--out", str(a_file / "bench.json")], ["a_file", "is a file"]),
    ]


@pytest.mark.parametrize("case", range(15))
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch, case):
    monkeypatch.chdir(tmp_path)  # default run folders would land here
    argv, pieces = _bad_inputs(tmp_path)[case]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("pycoupling: bad ") or err.startswith("pycoupling: scene too large")
    for piece in pieces:
        assert piece in err, (piece, err)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing was written


def test_a_bed_that_would_take_hours_is_refused_at_once(tmp_path):
    """The issue's hang: 1e7 grains in a 20 d box.  A subprocess with a timeout,
    so that a hang fails the test instead of stalling the suite."""
    proc = subprocess.run([sys.executable, "-m", "pycoupling", "run", "saltation-log", "--quiet",
                           "--set", "bed.n_grains=10000000", "--set", "box.width=20",
                           "--out", str(tmp_path / "run")], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    # about 2.6 days of deposition; a machine with less than 9.4 GiB refuses its memory first
    assert "bed.n_grains = 10000000" in proc.stderr and not (tmp_path / "run").exists()
    assert ("would take about" in proc.stderr and "run.wall_time_limit" in proc.stderr) \
        or "of memory" in proc.stderr


BED_RUN = ["--set", "box.width=10", "--set", "bed.n_grains=40", "--set", "fluid.u_star=0.5",
           "--set", "run.duration=2", "--set", "run.output_interval=0.25", "--quiet"]


def test_a_run_s_last_snapshot_becomes_a_bed_that_runs(tmp_path, capsys):
    """`pycoupling bed RUN --out FILE`: the grains at the run's last snapshot,
    exactly (positions and diameters, fixed grains kept), as a bed that a
    second run starts from; a run without snapshots is refused with exit 2."""
    import numpy as np

    from pycoupling.bed import read_bed
    from pycoupling.snapshots import read_snapshots

    first = tmp_path / "first"
    assert main(["run", "saltation-log", "--out", str(first), *BED_RUN,
                 "--set", "run.snapshot_interval=1"]) == 0
    assert main(["bed", str(first), "--out", str(tmp_path / "relaxed.csv")]) == 0
    last = read_snapshots(first)[-1]
    assert last.t == pytest.approx(2.0)
    bed = read_bed(tmp_path / "relaxed.csv")
    np.testing.assert_array_equal(bed.x, np.mod(last.x, 10.0))
    np.testing.assert_array_equal(bed.y, last.y)
    np.testing.assert_array_equal(bed.diameter, last.diameter)
    np.testing.assert_array_equal(bed.fixed, last.fixed)
    start = read_bed(first / "bed.csv")
    assert np.any(bed.y != start.y)  # the grains moved: this is not the starting bed
    assert main(["run", "saltation-log", "--out", str(tmp_path / "second"), *BED_RUN,
                 "--bed", str(tmp_path / "relaxed.csv")]) == 0
    capsys.readouterr()
    bare = tmp_path / "bare"
    assert main(["run", "saltation-log", "--out", str(bare), *BED_RUN]) == 0
    capsys.readouterr()
    assert main(["bed", str(bare), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "no snapshots" in err and str(bare) in err and len(err.strip().splitlines()) == 1
    assert main(["bed", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.csv")]) == 2
    assert not (tmp_path / "x.csv").exists()
