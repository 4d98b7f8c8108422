"""Run one scene on one engine into one folder.

Order: make the folder, build (or read) the initial bed and write it as
bed.csv, run the engine, write timeseries.csv, then summary.json last; a
summary with status 'ok' therefore means the run is complete.  A failed run
writes a summary with status 'failed' and its reason, and raises EngineError.
"""
from __future__ import annotations

import time
import traceback
from pathlib import Path

from .bed import build_bed, read_bed, write_bed
from .errors import EngineError
from .results import flux_summary, write_json, write_timeseries
from .scene import Scene

ENGINES = ("edmd", "liggghts")


def _engine(name: str):
    if name == "edmd":
        from .edmd.engine import run
    elif name == "liggghts":
        from .liggghts.engine import run
    else:
        raise ValueError(f"engine = {name!r} is not allowed: one of {', '.join(ENGINES)}")
    return run


def run_scene(scene: Scene, engine: str, out: str | Path, progress: bool = False,
              bed_file: str | Path | None = None) -> dict:
    """Run `scene` on `engine` ('edmd' or 'liggghts') in folder `out`.

    bed_file: start from this bed instead of building one (cross-code runs
    share one bed).  Returns the summary dict that is also written.
    """
    run = _engine(engine)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bed = read_bed(bed_file) if bed_file is not None else build_bed(scene)
    write_bed(bed, out / "bed.csv")
    summary = {"scene": scene.to_dict(), "engine": engine, "seed": scene.run.seed,
               "bed_seed": scene.bed.seed, "n_grains": bed.n_mobile,
               "n_fixed": int(bed.n - bed.n_mobile), "status": "running"}
    start = time.perf_counter()
    try:
        series, extra = run(scene, bed, out, progress)
    except EngineError as exc:
        summary.update(status="failed", reason=str(exc), error_type=type(exc).__name__,
                       wall_time_s=time.perf_counter() - start)
        write_json(out / "summary.json", summary)
        raise
    except Exception as exc:  # an engine bug: record it, then let it surface
        summary.update(status="failed", reason=f"{type(exc).__name__}: {exc}",
                       error_type=type(exc).__name__, traceback=traceback.format_exc(),
                       wall_time_s=time.perf_counter() - start)
        write_json(out / "summary.json", summary)
        raise
    summary["wall_time_s"] = time.perf_counter() - start
    write_timeseries(out / "timeseries.csv", series)
    summary.update(extra)
    if not scene.is_gas:
        summary.update(flux_summary(series))
    summary["status"] = "ok"
    write_json(out / "summary.json", summary)
    return summary
