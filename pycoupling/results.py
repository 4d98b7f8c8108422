"""What a run leaves in its folder, the same for every engine.

DIR/summary.json  the scene, engine, seed, status, timings, events, and the
                  measured means (see ``summarise``)
DIR/timeseries.csv  one row per output interval; columns at least
                  t, flux, kinetic_energy, rotational_energy, collisions
DIR/bed.csv       the initial grains (pycoupling.bed)
DIR/snapshots/    VTK files of the grains, when asked for

Units are MODEL.md's: t in t0, flux in mean-grain masses per t0 per d of
width, energies in m g d (m the mean grain's mass).  Files are written
atomically (a temporary file renamed into place), so a run killed half-way
never leaves a half-written summary.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.stats import blocking_error

TIMESERIES_COLUMNS = ["t", "flux", "kinetic_energy", "rotational_energy", "collisions"]


def write_atomic(path: Path, text: str) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json(path: Path, data: dict) -> None:
    write_atomic(path, json.dumps(_plain(data), indent=2, sort_keys=True) + "\n")


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def write_timeseries(path: Path, frame: pd.DataFrame) -> None:
    missing = [c for c in TIMESERIES_COLUMNS if c not in frame.columns]
    if missing:
        raise ValueError(f"timeseries lacks the columns {missing}")
    write_atomic(path, frame.to_csv(index=False, float_format="%.10g"))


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
