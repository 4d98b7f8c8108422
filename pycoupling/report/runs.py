"""The runs of a sweep as the report sees them: one row per planned run
(plan.json) with its state and what its summary says (``collect``), and the
saturation and bed-exhaustion analysis of each finished run, with the
reason it is left out of its point if it is (``saturation_table``)."""
from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.saturation import N_EFF_MIN, continuation_plan, detect_saturation

from ..results import BED_FILE, read_summary, read_timeseries, run_analysis, run_state
from ..sweepplan import PLAN_FILE, SweepPlan, read_plan


#: the numeric fields of a run's analysis (pycoupling.results.run_analysis)
ANALYSIS_NUMBERS = ("Q_s", "Q_s_err", "t_sat", "n_eff", "g", "tau_int", "drift", "drift_err",
                    "relaxation_time", "extra_time", "extra_time_rough", "bottom_moving",
                    "moving_layers", "rest_layers")


def _sha(path: Path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    except OSError:
        return ""


COLUMNS = ["folder", "engine", "profile", "fluid_profile", "u_star", "hash", "pair_key",
           "point_key", "bed_seed", "state", "reason", "error_type", "wall_time_s", "bed_sha",
           "duration", "planned_duration", "segments", "study", "role", "expected_failure",
           "continuable", "mass_model"]


def collect(out: Path, plan: SweepPlan | None = None) -> pd.DataFrame:
    """One row per planned run (plan.json, read from OUT unless given): its
    planned fields (folder, engine, profile label, fluid profile, u_star, hash,
    pair_key, point_key, bed_seed, study, role, expected_failure, continuable),
    its state, reason and error_type, wall time (all its parts), the hash of
    its bed file, its length (``duration``: the summary's sim_time for a
    finished run, continuations included; ``planned_duration``: plan.json's),
    its number of parts (``segments``) and its grains' mass model."""
    out = Path(out)
    plan = read_plan(out) if plan is None else plan
    rows = []
    for _, r in plan.runs.iterrows():
        folder = out / "runs" / r["folder"]
        state = run_state(folder)
        summary = (read_summary(folder) if state != "missing" else None) or {}
        duration = float(summary["sim_time"]) if state == "done" and "sim_time" in summary \
            else float(r["duration"])
        rows.append({**{k: r[k] for k in COLUMNS if k in r}, "u_star": float(r["u_star"]),
                     "state": state, "reason": str(summary.get("reason") or ""),
                     "error_type": str(summary.get("error_type") or ""),
                     "wall_time_s": summary.get("wall_time_s") or math.nan,
                     "bed_sha": _sha(folder / BED_FILE), "duration": duration,
                     "planned_duration": float(r["duration"]),
                     "segments": len(summary.get("segments") or [1]) if state == "done" else 0,
                     "mass_model": _mass_model(summary)})
    return pd.DataFrame(rows, columns=COLUMNS)


def _mass_model(summary: dict) -> str:
    """The grains' mass model a run used: 'sphere' in 3D whatever
    grains.mass_model says (Scene.mass_exponent), else the scene's; '' without
    a summary."""
    scene = summary.get("scene") or {}
    if (scene.get("box") or {}).get("dimensions") == 3:
        return "sphere"
    return (scene.get("grains") or {}).get("mass_model", "")


SATURATION_COLUMNS = ("Q_s", "Q_s_err", "t_sat", "saturated", "extra_time", "reasons", "n_eff",
                      "tau_int", "bed_exhausted", "exhaustion_reason", "exhaustion_summary",
                      "rest_layers", "bottom_moving")


def exclusion(row) -> str:
    """Why a run is left out of its flux-law point ('' when it counts): the bed
    exhausted (its reason), not saturated, or not finished."""
    if row.get("state") != "done":
        return "run failed" if row.get("state") == "failed" else "not run"
    if row.get("bed_exhausted") is True:
        return str(row.get("exhaustion_reason") or "bed exhausted")
    return "" if bool(row.get("saturated")) else "not saturated"


def min_samples(out: Path) -> float:
    """The independent samples a run's plateau needs in the sweep folder `out`:
    its [continuation] min_samples (plan.json), else analysis.saturation's default."""
    if not (Path(out) / PLAN_FILE).exists():
        return N_EFF_MIN
    return float(read_plan(out).continuation.get("min_samples", N_EFF_MIN))


def saturation_table(out: Path, table: pd.DataFrame, max_duration: float | None = None
                     ) -> pd.DataFrame:
    """`table` (``collect``'s rows) with each finished run's analysis: the one its
    summary holds (pycoupling.results.run_analysis, recomputed where a summary
    has none), ``exclude`` (``exclusion``), and with max_duration (the sweep's
    continuation cap) what the continuation rule says of it
    (analysis.saturation.continuation_plan: continuation, continue_by; a
    continuation that failed at the run's present length says so).  Where the
    sweep's min_samples is not the default, every analysis is redone by it."""
    least = min_samples(out)
    rows = []
    for _, r in table.iterrows():
        row = r.to_dict()
        if r["state"] == "done":
            folder = Path(out) / "runs" / r["folder"]
            try:
                summary = read_summary(folder) or {}
                failures = [f for f in summary.get("continuation_failures", [])
                            if abs(float(f.get("at", math.nan)) - r["duration"]) <= 1e-9]
                if failures:  # the sweep does not try it again at this length
                    row["continuation_failed"] = str(failures[-1].get("reason", ""))[:200]
                analysis = dict(summary.get("analysis") or {}) if least == N_EFF_MIN else {}
                analysis = analysis or run_analysis(folder, min_samples=least)
                analysis.pop("duration", None)  # the series' span: the run's length is kept
                row.update(analysis)
            except Exception as exc:  # noqa: BLE001 - a broken run must not stop the report
                row.update({"saturated": False, "reasons": f"analysis failed: {exc}"})
        rows.append(row)
    frame = pd.DataFrame(rows, columns=None if rows else table.columns)  # no runs: no rows
    for col in SATURATION_COLUMNS:
        if col not in frame.columns:
            frame[col] = np.nan
    # summary.json writes an infinite value as "inf" (JSON has none): numbers again
    for col in ANALYSIS_NUMBERS:
        if col in frame.columns:
            frame[col] = pd.to_numeric(frame[col], errors="coerce")
    frame["saturated"] = frame["saturated"].fillna(False).astype(bool)
    frame["bed_exhausted"] = frame["bed_exhausted"].astype(object)
    frame["exclude"] = [exclusion(row) for row in frame.to_dict("records")]
    frame["continuation"] = ""
    frame["continue_by"] = 0.0
    done = frame["state"] == "done"
    if max_duration is not None and done.any():
        sub = frame[done].assign(bed_exhausted=frame.loc[done, "bed_exhausted"]
                                 .map(lambda v: v is True),
                                 extra_time=frame.loc[done, "extra_time"].fillna(0.0))
        planned = continuation_plan(sub, max_duration, keys=("point_key",))
        frame.loc[done, "continuation"] = planned["continuation"]
        frame.loc[done, "continue_by"] = planned["continue_by"]
    if "continuation_failed" in frame.columns:
        failed = frame["continuation_failed"].fillna("") != ""
        frame.loc[failed, "continuation"] = "continuation failed: " + \
            frame.loc[failed, "continuation_failed"]
    return frame


def at_planned_length(out: Path, frame: pd.DataFrame) -> pd.DataFrame:
    """`frame` (``saturation_table``'s rows) with the saturation analysis of
    every continued run redone over its first ``planned_duration`` t0: what
    the run gave before the sweep continued it (a continued run repeats its
    first part exactly).  For studies that compare runs of one length when the
    sweep continues only some of them (the flux-law runs that a study
    shares); the bed-exhaustion fields are left as the whole run's."""
    frame = frame.copy()
    least = min_samples(out)
    longer = (frame["state"] == "done") & (frame["duration"] > frame["planned_duration"] + 1e-9)
    for i in frame.index[longer]:
        planned = float(frame.at[i, "planned_duration"])
        try:
            series = read_timeseries(Path(out) / "runs" / frame.at[i, "folder"])
            part = series[series["t"] <= planned * (1 + 1e-9)]
            sat = detect_saturation(part["t"].to_numpy(float), part["flux"].to_numpy(float),
                                    n_eff_min=least)
            row = sat.as_row()
        except Exception as exc:  # noqa: BLE001 - a broken run must not stop the report
            row = {"Q_s": math.nan, "Q_s_err": math.nan, "saturated": False,
                   "reasons": f"analysis over the planned {planned:g} t0 failed: {exc}"}
        row.pop("duration", None)
        for key, value in row.items():
            if key in frame.columns:
                frame.at[i, key] = value
        frame.at[i, "duration"] = planned
    return frame
