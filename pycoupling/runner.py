"""Run one scene on one engine into one run folder (pycoupling.results).

Order of ``run_scene``: check the engine name and refuse, before anything is
written, a scene that would need more memory than the machine has or whose
bed would take too long to deposit (ResourceError), or a given bed file that
does not fit the scene; make the folder and clear a previous run's results
from it; build the initial bed (unless given) and write it as bed.csv; run
the engine; write timeseries.csv, then summary.json last, with the
provenance (pycoupling.provenance and the engine's version).  A
summary with status 'ok' therefore means the run is complete.  The
event-driven engine runs the scene with ``edmd.match`` applied
(pycoupling.matching: a match fitted for other settings is refused before
anything is written); the summary's ``match`` records what it used (None
without a match, and always for LIGGGHTS, which ignores the [edmd] table).  A failed run
writes a summary with status 'failed', its reason and its error_type (the
class name of the EngineError subclass, pycoupling.errors), and raises.
"""
from __future__ import annotations

import time
import traceback
from pathlib import Path

from . import __version__
from .bed import build_bed, check_bed, check_deposition_time, read_bed, write_bed
from .errors import EngineError
from .matching import apply_match, match_record
from .provenance import provenance
from .results import (BED_FILE, flux_summary, make_folder, record_failure, start_run,
                      write_summary, write_timeseries)
from .scene import Scene, SceneError, check_resources

ENGINES = ("edmd", "liggghts")


def _engine(name: str):
    """The engine's run(scene, bed, out, ...); the event-driven one with the
    scene's edmd.match applied (pycoupling.matching), for every caller."""
    if name == "edmd":
        from .edmd.engine import run as edmd_run

        def run(scene: Scene, *args, **kwargs):
            return edmd_run(apply_match(scene), *args, **kwargs)
    elif name == "liggghts":
        from .liggghts.engine import run
    else:
        raise SceneError(f"engine = {name!r} is not allowed: one of {', '.join(ENGINES)}")
    return run


def _provenance(engine: str, out: Path) -> dict:
    """pycoupling.provenance with the engine's version: LIGGGHTS' as the run
    printed it, the event-driven engine's that of this package."""
    if engine == "liggghts":
        from .liggghts.engine import engine_version
        version = engine_version(out)
    else:
        version = f"edmd {__version__} (this package)"
    return {**provenance(), "engine": version}


def run_scene(scene: Scene, engine: str, out: str | Path, progress: bool = False,
              bed_file: str | Path | None = None) -> dict:
    """Run `scene` on `engine` ('edmd' or 'liggghts') in folder `out`.

    bed_file: start from this bed instead of building one (cross-code runs
    share one bed); it must fit the scene (pycoupling.bed.check_bed).
    Returns the summary dict that is also written.
    """
    run = _engine(engine)
    check_resources(scene)
    match = match_record(scene) if engine == "edmd" else None  # refused here, if at all
    bed = None
    if bed_file is not None:
        bed = read_bed(bed_file)
        check_bed(bed, scene)
    else:
        check_deposition_time(scene)
    out = make_folder(out)
    start_run(out)
    if bed is None:
        bed = build_bed(scene, progress=progress)
    write_bed(bed, out / BED_FILE)
    summary = {"scene": scene.to_dict(), "engine": engine, "seed": scene.run.seed,
               "bed_seed": scene.bed.seed, "n_grains": bed.n_mobile,
               "n_fixed": int(bed.n - bed.n_mobile), "match": match, "status": "running",
               "started_at": time.time()}
    start = time.perf_counter()
    try:
        series, extra = run(scene, bed, out, progress)
    except EngineError as exc:
        summary["provenance"] = _provenance(engine, out)
        record_failure(out, summary, str(exc), type(exc).__name__,
                       wall_time_s=time.perf_counter() - start)
        raise exc from None
    except Exception as exc:  # an engine bug: record it, then let it surface
        summary["provenance"] = _provenance(engine, out)
        record_failure(out, summary, f"{type(exc).__name__}: {exc}", type(exc).__name__,
                       traceback.format_exc(), time.perf_counter() - start)
        raise
    summary["wall_time_s"] = time.perf_counter() - start
    summary["finished_at"] = time.time()
    write_timeseries(out, series)
    summary.update(extra)
    summary["provenance"] = _provenance(engine, out)
    if not scene.is_gas:
        summary.update(flux_summary(series))
    summary["status"] = "ok"
    write_summary(out, summary)
    return summary
