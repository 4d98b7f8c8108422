"""plan.json: a sweep's runs as the sweep planned them.  The sweep
(pycoupling.sweep) writes it once per call, before any run starts; everything
above the sweep (the report) reads it instead of planning again.

OUT/plan.json:

    {"format": 2, "name": "default", "command": "pycoupling sweep default ...",
     "sweep_file": "sweep.toml",                 # the copy of the sweep file
     "continuation": {"max_duration": 480.0, "max_rounds": 3} or null,
     "runs": [{"folder", "hash", "engine", "profile", "fluid_profile", "u_star",
               "duration", "study", "role", "pair_key", "point_key", "bed_seed",
               "cores", "expected_failure", "continuable"}, ...],
     "points": [{"study", "engine", "role", "label", "settings", "hash",
                 "reference_hash", "x_key", "x", "y_key", "y"}, ...]}

runs: one per run folder OUT/runs/<folder>; study "" for the flux-law runs;
role as in pycoupling.sweepfile.RunSpec; duration: the planned length (a
continued run is longer: its summary's sim_time); point_key: equal for the
replicas of one point (beds of other seeds, bed_seed); cores: what the run
occupies (its dask resource); expected_failure: a failure of this run is a
measured outcome of its study, not a failure of the sweep
(pycoupling.studies.failure_is_outcome); continuable: the sweep continues
this run while its saturation check finds it too short, up to
continuation.max_duration (pycoupling.studies.is_continuable).  points: the points of the accuracy
and stability studies (pycoupling.studies.StudyPoint.row), each naming its
run and its reference run by hash (a study run whose scene the sweep had
planned already is that earlier run).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .errors import PathError
from .results import write_json

PLAN_FILE = "plan.json"
FORMAT = 2
RUN_COLUMNS = ("folder", "hash", "engine", "profile", "fluid_profile", "u_star", "duration",
               "study", "role", "pair_key", "point_key", "bed_seed", "cores",
               "expected_failure", "continuable")
POINT_COLUMNS = ("study", "engine", "role", "label", "settings", "hash", "reference_hash",
                 "x_key", "x", "y_key", "y")


@dataclass(frozen=True)
class SweepPlan:
    """A plan read back: the sweep's name, the command that ran it, the runs
    and study points as tables (columns RUN_COLUMNS, POINT_COLUMNS), and the
    continuation settings ({} when the sweep continues nothing)."""
    name: str
    command: str
    runs: pd.DataFrame
    points: pd.DataFrame
    continuation: dict = field(default_factory=dict)

    def folder_of(self, run_hash: str) -> str | None:
        """The folder name of the run with this hash."""
        sel = self.runs[self.runs["hash"] == run_hash]
        return str(sel["folder"].iloc[0]) if len(sel) else None


def write_plan(out: Path, name: str, command: str, runs: list[dict],
               points: list[dict], continuation: dict | None = None) -> Path:
    """Write OUT/plan.json atomically; rows must carry the columns above."""
    for kind, rows, columns in (("run", runs, RUN_COLUMNS), ("point", points, POINT_COLUMNS)):
        for row in rows:
            missing = set(columns) - set(row)
            if missing:
                raise ValueError(f"plan {kind} {row.get('folder', row)!r} lacks {sorted(missing)}")
    path = Path(out) / PLAN_FILE
    write_json(path, {"format": FORMAT, "name": name, "command": command,
                      "sweep_file": "sweep.toml", "continuation": continuation,
                      "runs": runs, "points": points})
    return path


def read_plan(out: Path) -> SweepPlan:
    """The plan of the sweep folder `out` (PathError when there is none)."""
    path = Path(out) / PLAN_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise PathError(f"{str(out)!r} is not a sweep folder: it has no {PLAN_FILE}") from None
    except (OSError, ValueError) as exc:
        raise PathError(f"{str(path)!r} cannot be read: {exc}") from None
    if data.get("format") != FORMAT:
        raise PathError(f"{str(path)!r} has format {data.get('format')!r}, this version "
                        f"reads {FORMAT}: run the sweep again to rewrite it")
    runs = pd.DataFrame(data["runs"], columns=list(RUN_COLUMNS))
    runs["study"] = runs["study"].fillna("")
    runs["expected_failure"] = runs["expected_failure"].astype(bool)
    runs["continuable"] = runs["continuable"].astype(bool)
    points = pd.DataFrame(data["points"], columns=list(POINT_COLUMNS))
    return SweepPlan(str(data.get("name", "")), str(data.get("command", "")), runs, points,
                     dict(data.get("continuation") or {}))
