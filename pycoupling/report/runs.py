"""The runs of a sweep as the report sees them: one row per planned run
(plan.json) with its state and what its summary says (``collect``), and the
saturation analysis of each finished run's Q(t) (``saturation_table``)."""
from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.saturation import detect_saturation

from ..results import BED_FILE, read_summary, read_timeseries, run_state
from ..sweepplan import SweepPlan, read_plan


def _sha(path: Path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    except OSError:
        return ""


COLUMNS = ["folder", "engine", "profile", "fluid_profile", "u_star", "hash", "pair_key",
           "state", "reason", "error_type", "wall_time_s", "bed_sha", "duration", "study",
           "role", "expected_failure"]


def collect(out: Path, plan: SweepPlan | None = None) -> pd.DataFrame:
    """One row per planned run (plan.json, read from OUT unless given): its
    planned fields (folder, engine, profile label, fluid profile, u_star, hash,
    pair_key, duration, study, role, expected_failure), its state, reason and
    error_type, wall time and the hash of its bed file."""
    out = Path(out)
    plan = read_plan(out) if plan is None else plan
    rows = []
    for _, r in plan.runs.iterrows():
        folder = out / "runs" / r["folder"]
        state = run_state(folder)
        summary = read_summary(folder) if state != "missing" else None
        rows.append({**{k: r[k] for k in COLUMNS if k in r}, "u_star": float(r["u_star"]),
                     "state": state, "reason": str((summary or {}).get("reason") or ""),
                     "error_type": str((summary or {}).get("error_type") or ""),
                     "wall_time_s": (summary or {}).get("wall_time_s") or math.nan,
                     "bed_sha": _sha(folder / BED_FILE)})
    return pd.DataFrame(rows, columns=COLUMNS)


def saturation_table(out: Path, table: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for _, r in table.iterrows():
        row = r.to_dict()
        if r["state"] == "done":
            try:
                ts = read_timeseries(Path(out) / "runs" / r["folder"])
                row.update(detect_saturation(ts["t"].to_numpy(), ts["flux"].to_numpy()).as_row())
            except Exception as exc:  # a broken series must not stop the report
                row.update({"saturated": False, "reasons": f"analysis failed: {exc}"})
        rows.append(row)
    frame = pd.DataFrame(rows, columns=None if rows else table.columns)  # no runs: no rows
    for col in ("Q_s", "Q_s_err", "t_sat", "saturated", "extra_time", "reasons", "n_eff",
                "tau_int"):
        if col not in frame.columns:
            frame[col] = np.nan
    frame["saturated"] = frame["saturated"].fillna(False).astype(bool)
    return frame
