"""A plain install works outside the source tree: the wheel carries the
LIGGGHTS templates, the scenes and the sweeps, and an installed copy runs
LIGGGHTS from another folder.  (The wheel is installed with --no-deps into a
folder on PYTHONPATH, beside this environment's dependencies, so that the test
takes seconds; `make check-install` does the whole thing: `pip install .` into
a fresh virtual environment, then both engines from a temporary folder.)"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from pycoupling.bed import build_bed, write_bed
from pycoupling.scene import load_scene

REPO = Path(__file__).resolve().parents[1]
TINY = ["--set", "box.width=10", "--set", "bed.n_grains=40", "--set", "run.duration=1",
        "--set", "run.snapshot_interval=0.5"]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(site folder, bin folder) of this source tree's wheel, installed."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"  # a copy: building writes build/ and *.egg-info beside the sources
    for name in ("pycoupling", "analysis"):
        shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "pyproject.toml", src / "pyproject.toml")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w",
                    str(tmp / "dist"), str(src)], check=True, capture_output=True, timeout=300)
    (wheel,) = (tmp / "dist").glob("pycoupling-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("pycoupling/liggghts/templates/slab.in", "pycoupling/scenes/saltation-log.toml",
                 "pycoupling/sweeps/default.toml", "pycoupling/__main__.py",
                 "analysis/stats.py"):
        assert name in names, name
    assert not any(n.startswith(("tests/", "liggghts_inputs/")) for n in names)
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target",
                    str(tmp / "site"), str(wheel)], check=True, capture_output=True, timeout=300)
    return tmp / "site"


def _run(site: Path, cwd: Path, *argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_the_installed_copy_is_the_one_imported(installed, tmp_path):
    proc = _run(installed, tmp_path, "-c", "import pycoupling, analysis.stats; "
                "print(pycoupling.__file__); print(analysis.stats.__file__)")
    assert proc.returncode == 0, proc.stderr
    assert all(line.startswith(str(installed)) for line in proc.stdout.split())
    version = _run(installed, tmp_path, "-m", "pycoupling", "--version")
    assert version.returncode == 0 and version.stdout.startswith("pycoupling ")


@pytest.mark.liggghts
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="the liggghts binary is not installed")
def test_an_installed_copy_runs_liggghts_from_another_folder(installed, tmp_path):
    scene = load_scene("saltation-log", {"box.width": 10, "bed.n_grains": 40})
    bed = write_bed(build_bed(scene), tmp_path / "bed.csv")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = _run(installed, elsewhere, "-m", "pycoupling", "run", "saltation-log", "--engine",
                "liggghts", "--out", "run", "--bed", str(bed), "--quiet", *TINY)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((elsewhere / "run" / "summary.json").read_text())
    assert summary["status"] == "ok"
    assert summary["provenance"]["git_commit"] is None  # an installed copy: no checkout
    assert (elsewhere / "run" / "snapshots" / "grains.pvd").exists()
