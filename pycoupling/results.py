"""The run folder: what a run leaves in it, the same for every engine, and its
state.  This module owns the folder's format; everything else reads and
writes a run folder through it.

DIR/summary.json    the scene, engine, seed, status, timings (wall_time_s of
                    the engine; started_at and finished_at in Unix seconds),
                    events, the measured means (``flux_summary``), the
                    provenance (pycoupling.provenance, with the engine's
                    version) and, for a failed run, its reason and error_type
                    (the class name of pycoupling.errors)
DIR/timeseries.csv  one row per output interval; columns at least
                    t, flux, kinetic_energy, rotational_energy, collisions
DIR/bed.csv         the initial grains (pycoupling.bed)
DIR/snapshots/      VTK files of the grains, their times and a ParaView .pvd
                    series, when asked for (pycoupling.snapshots)
DIR/params.json     the run's planned parameters, when a sweep made it
DIR/sweep.log       the sweep's attempts at this run
and the engine's own files (LIGGGHTS: in.liggghts, screen.txt, ...).

State (``run_state``): *done* when summary.json has status 'ok' and the time
series exists (the runner writes summary.json last, atomically), *failed* when
it has status 'failed', otherwise *missing* (never started, killed half-way,
or broken).

Units are MODEL.md's: t in t0, flux in mean-grain masses per t0 per d of
width, energies in m g d (m the mean grain's mass).  Files are written
atomically (a temporary file renamed into place), so a run killed half-way
never leaves a half-written summary.
"""
from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.stats import blocking_error

from .errors import PathError
from .snapshots import SNAPSHOT_DIR, Snapshot, read_snapshots

SUMMARY_FILE = "summary.json"
TIMESERIES_FILE = "timeseries.csv"
BED_FILE = "bed.csv"
PARAMS_FILE = "params.json"
LOG_FILE = "sweep.log"
TIMESERIES_COLUMNS = ["t", "flux", "kinetic_energy", "rotational_energy", "collisions"]
#: what a run writes whatever the engine: removed before a run starts again
RESULT_FILES = (SUMMARY_FILE, TIMESERIES_FILE, BED_FILE)


# -- files -------------------------------------------------------------------
def write_atomic(path: Path, text: str) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json(path: Path, data: dict) -> None:
    write_atomic(path, json.dumps(_plain(data), indent=2, sort_keys=True) + "\n")


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def make_folder(path: str | Path, what: str = "run folder") -> Path:
    """Create `path` (and its parents) as a writable folder, or raise PathError
    saying why not (a file in the way, no permission)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise PathError(f"{what} {str(path)!r} cannot be made: it is a file, not a folder") \
            from None
    except NotADirectoryError:
        parent = next((p for p in path.parents if p.exists()), path.parent)
        raise PathError(f"{what} {str(path)!r} cannot be made: {str(parent)!r} is a file, "
                        "not a folder") from None
    except OSError as exc:
        raise PathError(f"{what} {str(path)!r} cannot be made: {exc.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise PathError(f"{what} {str(path)!r} is not writable")
    return path


# -- one run's files -----------------------------------------------------------
def start_run(folder: Path) -> None:
    """Remove what a previous run left that could be mistaken for this run's
    results (summary, time series, bed, snapshots); other files stay."""
    folder = Path(folder)
    for name in RESULT_FILES:
        (folder / name).unlink(missing_ok=True)
    shutil.rmtree(folder / SNAPSHOT_DIR, ignore_errors=True)


def write_timeseries(folder: Path, frame: pd.DataFrame) -> None:
    missing = [c for c in TIMESERIES_COLUMNS if c not in frame.columns]
    if missing:
        raise ValueError(f"timeseries lacks the columns {missing}")
    write_atomic(Path(folder) / TIMESERIES_FILE, frame.to_csv(index=False, float_format="%.10g"))


def read_timeseries(folder: Path) -> pd.DataFrame:
    return pd.read_csv(Path(folder) / TIMESERIES_FILE)


def write_summary(folder: Path, summary: dict) -> None:
    write_json(Path(folder) / SUMMARY_FILE, summary)


def read_summary(folder: Path) -> dict | None:
    """The summary, or None when there is none or it cannot be read."""
    try:
        return read_json(Path(folder) / SUMMARY_FILE)
    except (OSError, ValueError):
        return None


def write_params(folder: Path, params: dict) -> None:
    write_json(Path(folder) / PARAMS_FILE, params)


def read_params(folder: Path) -> dict | None:
    try:
        return read_json(Path(folder) / PARAMS_FILE)
    except (OSError, ValueError):
        return None


def run_snapshots(folder: Path) -> list[Snapshot]:
    """The run's snapshots in time order (empty without any)."""
    return read_snapshots(folder)


def has_snapshots(folder: Path) -> bool:
    return (Path(folder) / SNAPSHOT_DIR / "times.csv").exists()


# -- state -----------------------------------------------------------------------
def run_state(folder: Path) -> str:
    """'done', 'failed' or 'missing' (see the module notes)."""
    summary = read_summary(folder)
    status = summary.get("status") if summary else None
    if status == "ok" and (Path(folder) / TIMESERIES_FILE).exists():
        return "done"
    if status == "failed":
        return "failed"
    return "missing"


def clear_run(folder: Path) -> None:
    """Empty a sweep's run folder of a killed or broken attempt, keeping
    params.json and sweep.log (the sweep owns these folders)."""
    for p in Path(folder).iterdir():
        if p.name in (PARAMS_FILE, LOG_FILE):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def record_failure(folder: Path, summary: dict, reason: str, error_type: str,
                   traceback_text: str = "", wall_time_s: float | None = None) -> dict:
    """Write a failed summary: `summary` (scene, engine, ...) with the reason,
    the error's class name and where there is one its traceback."""
    summary = {**summary, "status": "failed", "reason": reason, "error_type": error_type,
               "wall_time_s": wall_time_s}
    if traceback_text:
        summary["traceback"] = traceback_text
    write_summary(folder, summary)
    return summary


# -- measured means --------------------------------------------------------------
def second_half_mean(t: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Mean over the second half of the run and its blocking error bar."""
    t = np.asarray(t, float)
    sel = t >= 0.5 * t[-1] if len(t) else np.zeros(0, bool)
    if np.count_nonzero(sel) < 2:
        return math.nan, math.inf
    mean, err, _ = blocking_error(np.asarray(values, float)[sel])
    return mean, err


def flux_summary(series: pd.DataFrame) -> dict:
    mean, err = second_half_mean(series["t"].to_numpy(), series["flux"].to_numpy())
    return {"mean_flux": mean, "mean_flux_err": err}


def _plain(obj):
    """JSON-safe copies of numpy scalars, arrays, paths and non-finite floats."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_plain(v) for v in obj.tolist()]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(obj, Path):
        return str(obj)
    return obj
