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
DIR/state.npz or state.restart   the engine's final state (edmd: its whole
                    state, pycoupling.edmd; LIGGGHTS: a restart file), from
                    which the run can be continued (``STATE_FILES``)
DIR/state.json      that state's engine, file name, sha256, time and scene
                    digest (Scene.continuation_digest): a corrupted or swapped
                    state file is found before anything runs
DIR/segment-NN/     the engine's own files of continuation NN (2, 3, ...)
DIR/params.json     the run's planned parameters, when a sweep made it
DIR/sweep.log       the sweep's attempts at this run
and the engine's own files (LIGGGHTS: in.liggghts, screen.txt, ...).

summary.json of a bed scene also holds ``analysis``: the saturation analysis
of the whole flux series (analysis.saturation) and, from the snapshots after
the transient, the bed exhaustion verdict (analysis.exhaustion); see
``run_analysis``.

Continuing a finished run (``continuation_base``, ``start_continuation``,
``finish_continuation``): the continuation runs in DIR/continuation/; while
it runs, and if it fails or is refused, the run's own files are those it had.
When it has finished, its snapshots join the run's series, then the time
series (the run's rows, then the new ones), the state and state.json, and
summary.json last are replaced atomically, each in turn; a kill between those
renames (microseconds apart) leaves a run whose series and summary disagree
on the end time, which the next continue refuses.  A failed continuation
keeps the run as it was, adds the failure to the summary's
``continuation_failures`` and leaves its files in DIR/continuation.failed/.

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

import hashlib
import io
import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.exhaustion import bed_exhaustion
from analysis.saturation import N_EFF_MIN, detect_saturation
from analysis.stats import blocking_error

from .bed import Bed, band_fraction, bed_surface_height, overlaps, read_bed
from .errors import PathError, StateError
from .scene import IDENTITY_DEFAULTS, Scene
from .snapshots import (SNAPSHOT_DIR, Snapshot, append_series, drop_after, read_snapshot,
                        read_snapshots, read_times)

SUMMARY_FILE = "summary.json"
TIMESERIES_FILE = "timeseries.csv"
BED_FILE = "bed.csv"
PARAMS_FILE = "params.json"
LOG_FILE = "sweep.log"
TIMESERIES_COLUMNS = ["t", "flux", "kinetic_energy", "rotational_energy", "collisions"]
#: the engine's final state, saved with every run so that it can be continued
STATE_FILES = {"edmd": "state.npz", "liggghts": "state.restart"}
STATE_RECORD = "state.json"
CONTINUATION_DIR = "continuation"
FAILED_CONTINUATION_DIR = "continuation.failed"
SEGMENT_PREFIX = "segment-"
#: what a run writes whatever the engine: removed before a run starts again
RESULT_FILES = (SUMMARY_FILE, TIMESERIES_FILE, BED_FILE, STATE_RECORD, *STATE_FILES.values())
#: the end times of the series, the summary and the state agree to this (t0)
TIME_MATCH = 1e-9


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
    results (summary, time series, bed, state, snapshots, continuations);
    other files stay."""
    folder = Path(folder)
    for name in RESULT_FILES:
        (folder / name).unlink(missing_ok=True)
    for sub in [SNAPSHOT_DIR, CONTINUATION_DIR, FAILED_CONTINUATION_DIR,
                *(p.name for p in folder.glob(SEGMENT_PREFIX + "*"))]:
        shutil.rmtree(folder / sub, ignore_errors=True)


def timeseries_text(frame: pd.DataFrame) -> str:
    """timeseries.csv's text of a series."""
    missing = [c for c in TIMESERIES_COLUMNS if c not in frame.columns]
    if missing:
        raise ValueError(f"timeseries lacks the columns {missing}")
    return frame.to_csv(index=False, float_format="%.10g")


def write_timeseries(folder: Path, frame: pd.DataFrame) -> None:
    write_atomic(Path(folder) / TIMESERIES_FILE, timeseries_text(frame))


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
    return {"mean_flux": mean, "mean_flux_err": err, **feedback_summary(series)}


#: the time series columns of a run with fluid feedback (pycoupling.edmd.engine)
BED_STRESS_COLUMN = "bed_stress_ratio"
BALANCE_PREFIX = "balance_"


def feedback_summary(series: pd.DataFrame) -> dict:
    """Of a run with fluid feedback (its series has the column bed_stress_ratio,
    tau_f(bed)/tau): that ratio over the second half with its error bar, and
    the momentum balance residual (tau_f + tau_g - tau)/tau at the heights of
    the balance_<h>d columns, the same way; {} without feedback.  Rows
    without a value (NaN: no fluid interval ended before them) are left out."""
    if BED_STRESS_COLUMN not in series.columns:
        return {}
    t = series["t"].to_numpy(float)

    def half(column: str) -> tuple[float, float]:
        v = series[column].to_numpy(float)
        ok = np.isfinite(v)
        late = t >= 0.5 * t[-1] if len(t) else ok
        if np.count_nonzero(ok & late) < 2:
            return math.nan, math.inf
        mean, err, _ = blocking_error(v[ok & late])
        return mean, err

    ratio, ratio_err = half(BED_STRESS_COLUMN)
    columns = [c for c in series.columns if c.startswith(BALANCE_PREFIX) and c.endswith("d")]
    heights = [float(c[len(BALANCE_PREFIX):-1]) for c in columns]
    means = [half(c) for c in columns]
    return {"fluid_bed_stress_ratio": ratio, "fluid_bed_stress_ratio_err": ratio_err,
            "fluid_balance": {"heights": heights, "residual": [m for m, _ in means],
                              "residual_err": [e for _, e in means]}}


# -- the saved state and continuing a run --------------------------------------------
def state_file(folder: Path, engine: str) -> Path:
    """Where a run of `engine` in `folder` saves its final state."""
    if engine not in STATE_FILES:
        raise ValueError(f"engine = {engine!r}: one of {', '.join(STATE_FILES)}")
    return Path(folder) / STATE_FILES[engine]


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def record_state(folder: Path, engine: str, sim_time: float, scene: Scene,
                 state: Path | None = None) -> None:
    """Write state.json for the state file `state` (by default the folder's own):
    its engine, name, checksum, time and the scene's continuation digest."""
    state = state_file(folder, engine) if state is None else Path(state)
    write_json(Path(folder) / STATE_RECORD,
               {"engine": engine, "file": state_file(folder, engine).name,
                "sha256": _sha256(state), "sim_time": float(sim_time),
                "scene_digest": scene.continuation_digest()})


@dataclass(frozen=True)
class ContinuationBase:
    """A finished run that may be continued: its summary, time series, initial
    bed file and saved state file."""
    folder: Path
    summary: dict
    series: pd.DataFrame
    bed_file: Path
    state_file: Path

    @property
    def sim_time(self) -> float:
        return float(self.series["t"].iloc[-1])


def _differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two nested dicts."""
    keys = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            keys += _differences(va, vb, f"{prefix}{k}.")
        elif va != vb:
            keys.append(f"{prefix}{k} = {va!r} there, {vb!r} here")
    return keys


def continuation_base(folder: Path, scene: Scene, engine: str) -> ContinuationBase:
    """The finished run in `folder`, checked to be continued with `scene` on
    `engine`; StateError names the folder and what is wrong (nothing is
    written): not a finished run, a gas, another engine, another scene (any
    setting but run.duration and run.wall_time_limit), a missing or
    corrupted state, or files that disagree on the run's end time."""
    folder = Path(folder)
    where = f"cannot continue {str(folder)!r}"
    if not folder.is_dir():
        raise StateError(f"{where}: no such run folder")
    state = run_state(folder)
    if state != "done":
        summary = read_summary(folder)
        why = ("its run failed: " + str(summary.get("reason", ""))[:200]) if state == "failed" \
            else "it holds no finished run (no summary.json with status 'ok' and timeseries.csv)"
        raise StateError(f"{where}: {why}")
    summary = read_summary(folder)
    if summary.get("engine") != engine:
        raise StateError(f"{where}: it is a run of the engine {summary.get('engine')!r}, not "
                         f"{engine!r}")
    if scene.is_gas:
        raise StateError(f"{where}: a gas scene is measured in one run (its equation of state "
                         "over the second half): run it longer instead")
    mine = _plain(scene.to_dict())
    theirs = json.loads(json.dumps(summary.get("scene") or {}))
    for (table, key), default in IDENTITY_DEFAULTS.items():
        # a run made before the key existed ran at its default
        theirs.get(table, {}).setdefault(key, _plain(default))
    for data in (mine, theirs):
        data.get("run", {}).pop("duration", None)
        data.get("run", {}).pop("wall_time_limit", None)
    differ = _differences(theirs, mine)
    if differ:
        raise StateError(f"{where}: it is a run of another scene ({'; '.join(differ[:4])}); "
                         "only run.duration and run.wall_time_limit may change")
    record = None
    try:
        record = read_json(folder / STATE_RECORD)
    except (OSError, ValueError):
        pass
    path = state_file(folder, engine)
    if record is None or not path.exists():
        raise StateError(f"{where}: its saved state ({path.name} with {STATE_RECORD}) is missing")
    if record.get("scene_digest") != scene.continuation_digest():
        raise StateError(f"{where}: its state {path.name} was saved by another scene (digest "
                         f"{record.get('scene_digest')}, this one {scene.continuation_digest()})")
    if _sha256(path) != record.get("sha256"):
        raise StateError(f"{where}: its state {path.name} is corrupted (its sha256 is not the "
                         f"one {STATE_RECORD} recorded)")
    series = read_timeseries(folder)
    t_end = float(series["t"].iloc[-1]) if len(series) else math.nan
    times = {"timeseries.csv": t_end, "summary.json": float(summary.get("sim_time", math.nan)),
             STATE_RECORD: float(record.get("sim_time", math.nan))}
    if not all(abs(t - t_end) <= TIME_MATCH * max(1.0, abs(t_end)) for t in times.values()):
        raise StateError(f"{where}: its files disagree on the run's end time ("
                         + ", ".join(f"{k} {v:.10g}" for k, v in times.items()) + " t0)")
    return ContinuationBase(folder, summary, series, folder / BED_FILE, path)


def start_continuation(folder: Path) -> Path:
    """An empty DIR/continuation/ for a continuation to run in."""
    stage = Path(folder) / CONTINUATION_DIR
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir()
    return stage


def discard_continuation(folder: Path, keep: bool = False) -> None:
    """Remove DIR/continuation/, or keep it as DIR/continuation.failed/ (keep)."""
    folder = Path(folder)
    shutil.rmtree(folder / FAILED_CONTINUATION_DIR, ignore_errors=True)
    if keep and (folder / CONTINUATION_DIR).exists():
        os.replace(folder / CONTINUATION_DIR, folder / FAILED_CONTINUATION_DIR)
    else:
        shutil.rmtree(folder / CONTINUATION_DIR, ignore_errors=True)


def record_continuation_failure(base: ContinuationBase, reason: str, error_type: str,
                                traceback_text: str = "", wall_time_s: float | None = None
                                ) -> dict:
    """Add a failed continuation to the run's summary; the run stays finished
    (status 'ok', its files untouched)."""
    summary = dict(base.summary)
    failure = {"reason": reason, "error_type": error_type, "wall_time_s": wall_time_s,
               "at": float(base.sim_time), "folder": FAILED_CONTINUATION_DIR}
    if traceback_text:
        failure["traceback"] = traceback_text
    summary["continuation_failures"] = list(summary.get("continuation_failures", [])) + [failure]
    write_summary(base.folder, summary)
    return summary


def merge_series(first: pd.DataFrame, then: pd.DataFrame) -> pd.DataFrame:
    """A run's time series followed by its continuation's rows after its end
    (a continuation may repeat the saved time's row); a wall_s column of the
    continuation is shifted to run on from the first part's."""
    t_end = float(first["t"].iloc[-1])
    new = then[then["t"] > t_end + TIME_MATCH * max(1.0, abs(t_end))].copy()
    if "wall_s" in new.columns and "wall_s" in first.columns:
        new["wall_s"] = new["wall_s"] + float(first["wall_s"].iloc[-1])
    return pd.concat([first, new], ignore_index=True)


def finish_continuation(base: ContinuationBase, engine: str, series: pd.DataFrame,
                        summary: dict, scene: Scene) -> int:
    """Merge the finished continuation in DIR/continuation/ into the run (the
    order of the module notes): snapshots, the time series `series` (the
    whole run), the state saved in the continuation folder, state.json, then
    `summary` with the mean flux and the analysis (``run_analysis``) of the
    whole series as written; the continuation's own remaining files (deck, screen output)
    move to DIR/segment-NN/.  Returns NN."""
    folder = base.folder
    stage = folder / CONTINUATION_DIR
    limit = base.sim_time + TIME_MATCH * max(1.0, abs(base.sim_time))
    append_series(stage / SNAPSHOT_DIR, folder / SNAPSHOT_DIR, base.sim_time, limit - base.sim_time)
    try:  # everything that can fail before the first write beyond the snapshots
        text = timeseries_text(series)
        series = pd.read_csv(io.StringIO(text))  # the means of the series as written
        summary.update(flux_summary(series))
        summary["analysis"] = run_analysis(folder, series)
    except Exception:
        drop_after(folder / SNAPSHOT_DIR, limit)  # the run's snapshots as they were
        raise
    shutil.rmtree(stage / SNAPSHOT_DIR, ignore_errors=True)
    write_atomic(folder / TIMESERIES_FILE, text)
    staged_state = state_file(stage, engine)
    record_state(folder, engine, float(series["t"].iloc[-1]), scene, staged_state)
    os.replace(staged_state, state_file(folder, engine))
    write_summary(folder, summary)
    number = len(summary.get("segments", [])) or 2
    if any(stage.iterdir()):
        target = folder / f"{SEGMENT_PREFIX}{number:02d}"
        shutil.rmtree(target, ignore_errors=True)
        os.replace(stage, target)
    else:
        stage.rmdir()
    return number


# -- what a run measured ------------------------------------------------------------
def run_analysis(folder: Path, series: pd.DataFrame | None = None,
                 min_samples: float = N_EFF_MIN) -> dict:
    """The saturation analysis of a bed run's flux series (analysis.saturation:
    t_sat, Q_s, Q_s_err, saturated, extra_time, ...; a plateau needs
    min_samples independent samples) and its bed exhaustion
    (analysis.exhaustion, from the snapshots at t >= t_sat, the box width of
    its bed file): bed_exhausted is None, with the reason in
    exhaustion_summary, when fewer than two snapshots lie after the transient."""
    folder = Path(folder)
    series = read_timeseries(folder) if series is None else series
    sat = detect_saturation(series["t"].to_numpy(float), series["flux"].to_numpy(float),
                            n_eff_min=min_samples)
    row = sat.as_row()
    snaps = read_snapshots(folder, t_min=sat.t_sat) if has_snapshots(folder) else []
    if len(snaps) >= 2:
        width = read_bed(folder / BED_FILE).width
        row.update(bed_exhaustion(snaps, width, t_min=sat.t_sat).as_row())
    else:
        row.update({"bed_exhausted": None, "exhaustion_reason": "",
                    "exhaustion_summary": f"not measured: {len(snaps)} snapshots after t_sat = "
                                          f"{sat.t_sat:.4g} (run.snapshot_interval)"})
    return row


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


def final_bed(folder: Path) -> tuple[Bed, float]:
    """The grains of a finished bed run at its last snapshot, as a bed of the
    run's box (velocities and spins dropped: the grains start at rest), and
    that snapshot's time: to start both engines from a bed that one of them
    has relaxed (a 3D deposition bed compacts under the event-driven engine:
    docs/results.md, '3D runs').  StateError for a folder that is
    not a finished run, has no snapshots, or whose grains overlap there (a
    soft-sphere run's contacts do: a bed must not)."""
    folder = Path(folder)
    if run_state(folder) != "done" or not (folder / BED_FILE).exists():
        raise StateError(f"{folder}: not a finished bed run (no summary.json with status ok, "
                         f"{TIMESERIES_FILE} and {BED_FILE})")
    times = read_times(folder / SNAPSHOT_DIR)
    if not times:
        raise StateError(f"{folder}: the run has no snapshots; run it with "
                         "run.snapshot_interval > 0 (a snapshot at its end: run.duration)")
    _, t, name = times[-1]
    snap = read_snapshot(folder / SNAPSHOT_DIR / name, t)
    start = read_bed(folder / BED_FILE)
    three = snap.dimensions == 3
    bed = Bed(np.mod(snap.x, start.width), snap.y.copy(), snap.diameter.copy(),
              snap.fixed.copy(), start.width,
              np.mod(snap.z, start.depth) if three else None, start.depth if three else None)
    bad = overlaps(bed, 1e-9)
    if bad:
        i, j, o = bad[0]
        raise StateError(f"{folder}: at t = {t:.6g} t0 grains {i} and {j} overlap by {o:.3g} d "
                         f"({len(bad)} overlapping pairs; at most 1e-9 d in a bed): soft "
                         "contacts overlap, so take the bed from an edmd run")
    return bed, t


def bed_compaction(folder: Path) -> dict:
    """How the bed of the run in `folder` compacted: its surface y_s and the
    solid fraction 1-5 d below it (pycoupling.bed.band_fraction) at the start
    (bed.csv) and at the last snapshot, the surface's sink and the fraction's
    change.  StateError without a bed file or a snapshot."""
    folder = Path(folder)
    times = read_times(folder / SNAPSHOT_DIR)
    if not (folder / BED_FILE).exists() or not times:
        raise StateError(f"{folder}: no {BED_FILE} or no snapshots (run it with "
                         "run.snapshot_interval > 0)")
    start = read_bed(folder / BED_FILE)
    _, t, name = times[-1]
    end = read_snapshot(folder / SNAPSHOT_DIR / name, t)
    out = {"t": float(t)}
    for label, y, d in (("start", start.y, start.diameter), ("end", end.y, end.diameter)):
        y_s = bed_surface_height(y, d, start.width, depth=start.depth)
        out[f"surface_{label}"] = y_s
        out[f"phi_{label}"] = band_fraction(y, d, start.width, start.depth, y_s)
    out["sink"] = out["surface_start"] - out["surface_end"]
    out["phi_change"] = out["phi_end"] - out["phi_start"]
    return out
