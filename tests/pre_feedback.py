"""The code before the fluid feedback existed (commit 584bf05), run on this
machine, for the tests that say a run without feedback is the same to the bit.

Why on this machine: an edmd run is deterministic on one machine, but not
across them.  Runs pinned on one machine (tests/data/edmd_pinned_runs.json)
differed on another with the same package versions and the same code (the
old code gave there what today's does; docs/development.md).  So the old
code is taken from git (``git archive``, nothing in the repository changes)
into a temporary folder and run there in a subprocess.  Where git or the
commit is missing (a shallow clone), the pinned results stand in: they hold
on the machines they were made on, and fail elsewhere.
"""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMIT = "584bf05"
PINNED = Path(__file__).parent / "data" / "edmd_pinned_runs.json"


def old_package(dest: Path) -> Path | None:
    """The package `pycoupling` of COMMIT, extracted under dest (None without
    git or without the commit)."""
    try:
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", COMMIT, "pycoupling"],
                             capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    safe = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(dest, **safe)
    return dest


def run_old(dest: Path, code: str) -> str:
    """Runs python `code` with the old package first on the path; its stdout."""
    env = dict(os.environ, PYTHONPATH=str(dest))
    p = subprocess.run([sys.executable, "-c", code], cwd=dest, env=env,
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    return p.stdout


#: the final state's arrays and the time series' columns that the hashes cover
STATE = ("x", "y", "z", "vx", "vy", "vz", "w", "wx", "wy", "t", "asleep", "count")
SERIES = ("t", "flux", "kinetic_energy", "rotational_energy", "collisions", "pair_collisions",
          "static_collisions", "asleep", "virial", "bed_surface")


def run_hashes(scene: str, sets: list[str], workdir: Path) -> dict:
    """An edmd run of `scene` with `sets` by whichever `pycoupling` is first on
    the path: its event counts, the sha256 of its final state (STATE) and of
    its time series (SERIES), and its series' and summary's keys."""
    import hashlib

    import numpy as np

    from pycoupling.bed import build_bed
    from pycoupling.edmd.engine import run
    from pycoupling.scene import load_scene

    s = load_scene(scene, sets)
    frame, extra = run(s, build_bed(s), workdir, state=workdir / "state.npz")
    with np.load(workdir / "state.npz") as data:
        h = hashlib.sha256()
        for k in STATE:
            h.update(np.ascontiguousarray(data[k]).tobytes())
    hs = hashlib.sha256()
    for k in SERIES:
        hs.update(np.ascontiguousarray(frame[k].to_numpy(np.float64)).tobytes())
    return {"events": extra["events"], "state_sha256": h.hexdigest(),
            "series_sha256": hs.hexdigest(), "columns": list(frame.columns),
            "summary_keys": list(extra)}


def old_run_hashes(dest: Path | None, case: str, workdir: Path) -> dict:
    """``run_hashes`` of the pinned case's run by the old code on this machine
    (the pinned events and hashes where it cannot be had)."""
    pinned = json.loads(PINNED.read_text())[case]
    if dest is None:
        return pinned
    code = (f"import json, sys\nsys.path.insert(1, {str(Path(__file__).parent)!r})\n"
            "from pathlib import Path\nfrom pre_feedback import run_hashes\n"
            f"print(json.dumps(run_hashes({pinned['scene']!r}, {pinned['set']!r}, "
            f"Path({str(workdir)!r}))))")
    return json.loads(run_old(dest, code).strip().splitlines()[-1])


def old_run_folder(dest: Path | None, out: Path, sets: list[str], duration: float) -> Path:
    """A run folder of `pycoupling run saltation-log --engine edmd` made by the
    old code on this machine (tests/data/pre_feedback_run where it cannot be)."""
    if dest is None:
        import shutil
        shutil.copytree(Path(__file__).parent / "data" / "pre_feedback_run", out)
        return out
    argv = ["run", "saltation-log", "--engine", "edmd", "--quiet", "--out", str(out)]
    argv += [a for s in sets + [f"run.duration={duration}"] for a in ("--set", s)]
    run_old(dest, f"import sys\nfrom pycoupling.cli import main\nsys.exit(main({argv!r}))")
    return out
