"""Run one scene on one engine into one run folder (pycoupling.results).

Order of ``run_scene``: check the engine name and that it runs the scene's
box.dimensions, and refuse, before anything is written, a scene that would
need more memory than the machine has or whose bed would take too long to
deposit (ResourceError), or a bed file (given, or bed.file) with a value not
allowed (pycoupling.bed.read_bed) or that does not fit the scene
(pycoupling.bed.check_bed: its dimensions too), or one given with bed.relax > 0
(a given bed is used as it is); make the folder and clear
a previous run's results from it; build the initial bed (unless given); with
bed.relax > 0, relax it on edmd (``relax_bed``: the scene's flow, then settling,
once per scene and bed, in the bed cache; a failed relaxation fails the run);
write the bed as bed.csv; run the engine; write timeseries.csv, then
summary.json last, with the provenance (pycoupling.provenance and the
engine's version).  A summary with status 'ok' therefore means the run is
complete.  The
event-driven engine runs the scene with ``edmd.match`` applied
(pycoupling.matching: a match fitted for other settings is refused before
anything is written); the summary's ``match`` records what it used (None
without a match, and always for LIGGGHTS, which ignores the [edmd] table).  A failed run
writes a summary with status 'failed', its reason and its error_type (the
class name of the EngineError subclass, pycoupling.errors), and raises.
A bed scene's run saves the engine's final state (pycoupling.results.STATE_FILES,
with state.json) before its summary, and its summary holds the run's
saturation and bed-exhaustion analysis (pycoupling.results.run_analysis).

Order of ``continue_run`` (``pycoupling run SCENE --continue DIR``): check that
DIR holds a finished run of the same scene (but for run.duration and
run.wall_time_limit) on the same engine with an intact state
(pycoupling.results.continuation_base; a StateError, before anything is
written); run the engine for run.duration more from that state in
DIR/continuation/; then merge (pycoupling.results.finish_continuation): the
time series appended, the state replaced, and the summary recomputed over the
whole run (mean flux, analysis, timings), with one entry per part in
``segments``.  A continuation that fails leaves the run as it was, its failure
listed in the summary's ``continuation_failures``, and raises.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import time
import traceback
from contextlib import contextmanager
from importlib import import_module
from pathlib import Path

import numpy as np

from . import __version__
from .bed import (Bed, bed_surface_height, build_bed, check_bed, check_deposition_time,
                  read_bed, write_bed)
from .errors import EngineError, StateError, WallClockError
from .matching import apply_match, match_record
from .provenance import provenance
from .results import (BED_FILE, FAILED_CONTINUATION_DIR, continuation_base,
                      discard_continuation, final_bed, finish_continuation, flux_summary,
                      make_folder, merge_series, read_summary, record_continuation_failure,
                      record_failure, record_state, read_timeseries, run_analysis, run_state,
                      start_continuation, start_run, state_file, write_summary,
                      write_timeseries)
from .scene import Scene, SceneError, check_resources, scene_from_dict
from .snapshots import read_snapshots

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


def check_dimensions(scene: Scene, engine: str) -> None:
    """Refuse a scene that the engine does not run: its box.dimensions (each
    engine module lists the dimensions it runs in DIMENSIONS, 2 only without
    it), and what the module's check_scene refuses (the LIGGGHTS deck's
    limits, such as fluid feedback; edmd's fluid updates off its drag
    updates), before anything is written."""
    if engine not in ENGINES:
        return  # _engine refuses it, naming the engines
    module = import_module(f".{engine}.engine", __package__)
    dimensions = getattr(module, "DIMENSIONS", (2,))
    if scene.dimensions not in dimensions:
        raise SceneError(f"box.dimensions = {scene.dimensions} is not allowed with the {engine} "
                         f"engine: {' or '.join(map(str, dimensions))} (it does not run "
                         f"{scene.dimensions}D scenes)")
    check_scene = getattr(module, "check_scene", None)
    if check_scene is not None:
        check_scene(scene)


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
              bed_file: str | Path | None = None, bed_cache: str | Path | None = None) -> dict:
    """Run `scene` on `engine` ('edmd' or 'liggghts') in folder `out`.

    bed_file: start from this bed instead of building one (cross-code runs
    share one bed); it must fit the scene (pycoupling.bed.check_bed).
    bed_cache: where relaxed beds (bed.relax > 0) are kept and shared by the
    runs that need the same one (a sweep's beds/ folder); default `out`.
    Returns the summary dict that is also written.
    """
    check_dimensions(scene, engine)
    run = _engine(engine)
    check_resources(scene)
    match = match_record(scene) if engine == "edmd" else None  # refused here, if at all
    bed = None
    if bed_file is not None:
        if scene.bed.relax > 0:
            raise SceneError(f"bed.relax = {scene.bed.relax:g} with a bed file given "
                             f"({bed_file}): a given bed is the run's bed as it is; set "
                             "bed.relax = 0 to start from it (a relaxed run's bed.csv is "
                             "relaxed already), or bed.method = 'file' with bed.file to "
                             "relax it")
        bed = read_bed(bed_file)
        check_bed(bed, scene, bed_file)
    elif scene.bed.method == "file":
        bed = build_bed(scene)  # read and checked, as a given bed, before anything is written
    else:
        check_deposition_time(scene)
    out = make_folder(out)
    start_run(out)
    if bed is None:
        bed = build_bed(scene, progress=progress)
    summary = {"scene": scene.to_dict(), "engine": engine, "seed": scene.run.seed,
               "bed_seed": scene.bed.seed, "n_grains": bed.n_mobile,
               "n_fixed": int(bed.n - bed.n_mobile), "match": match, "status": "running",
               "started_at": time.time()}
    summary.update(dimensions=scene.dimensions, grain_model=scene.grain_model)
    if scene.bed.relax > 0:
        start = time.perf_counter()
        try:
            bed, summary["bed_relax"] = relax_bed(scene, bed, Path(bed_cache or out), progress)
        except EngineError as exc:
            reason = f"the bed's relaxation (bed.relax = {scene.bed.relax:g}) failed: {exc}"
            record_failure(out, summary, reason, type(exc).__name__,
                           wall_time_s=time.perf_counter() - start)
            raise type(exc)(reason, out) from None
    write_bed(bed, out / BED_FILE)
    start = time.perf_counter()
    state = None if scene.is_gas else state_file(out, engine)
    try:
        series, extra = run(scene, bed, out, progress, state=state)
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
        # measured on the series as written, as a continuation recomputes it
        series = read_timeseries(out)
        record_state(out, engine, float(series["t"].iloc[-1]), scene)
        summary.update(flux_summary(series))
        summary["analysis"] = run_analysis(out, series)
    summary["status"] = "ok"
    write_summary(out, summary)
    return summary


# After the flow, the grains settle with the fluid at rest for this long (t0): a
# grain falls from 20 d in 6.3 t0, and the drag (tau = 1 t0) and the collisions
# take out what is left.  Measured (40 d box, 7.5 layers, after 40 t0 of log
# u* = 0.6 and parabolic 2.5): every grain asleep by 18 t0, kinetic energy 0.37
# and 0.07 at 10 t0.  The record's settled_speed says how well it went.
SETTLE_TIME = 20.0


def relaxation_scenes(scene: Scene) -> tuple[Scene, Scene]:
    """The two event-driven runs that relax `scene`'s bed (bed.relax): the
    scene's flow for bed.relax t0, then SETTLE_TIME t0 with u* = 0.  The same
    physics and bed, at edmd's default settings and with a fixed run table,
    so that every run of the same physics and bed, on either engine and at
    any engine setting, starts from the same relaxed grains."""
    data = scene.to_dict()
    data["bed"]["relax"] = 0.0
    data["edmd"], data["liggghts"] = {}, {}

    def run(t: float) -> dict:
        return {"duration": t, "output_interval": min(0.25, t), "snapshot_interval": t,
                "seed": scene.run.seed, "wall_time_limit": scene.run.wall_time_limit}

    flow = scene_from_dict({**data, "run": run(float(scene.bed.relax))})
    settle = scene_from_dict({**data, "run": run(SETTLE_TIME),
                              "fluid": {**data["fluid"], "u_star": 0.0}})
    return flow, settle


def relaxation_key(scene: Scene) -> str:
    """What a relaxation of `scene`'s bed depends on but the bed itself: its two
    runs (relaxation_scenes) but for the wall-clock limit, which does not
    change the relaxed bed."""
    ident = [s.identity_dict() for s in relaxation_scenes(scene)]
    for part in ident:
        del part["run"]["wall_time_limit"]
    return json.dumps(ident, sort_keys=True, separators=(",", ":"))


def _bed_digest(bed: Bed) -> str:
    digest = hashlib.sha256()
    for a in (bed.x, bed.y, bed.diameter, bed.fixed, bed.z):
        if a is not None:
            digest.update(np.ascontiguousarray(a).tobytes())
    return digest.hexdigest()[:12]


@contextmanager
def _locked(path: Path):
    """An exclusive lock on `path` (created): one process relaxes a bed, the
    others that need it wait and then read it."""
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _run_once(scene: Scene, bed: Bed, folder: Path, progress: bool) -> bool:
    """Run `scene` on edmd from `bed` in `folder` unless it is done there; False
    if it was.  A run that failed is not retried (engine failures are
    deterministic): its EngineError is raised again, naming its folder; one
    stopped by the wall-clock limit is run again."""
    state = run_state(folder)
    failed = (read_summary(folder) or {}) if state == "failed" else {}
    if failed and failed.get("error_type") != WallClockError.__name__:
        raise EngineError(f"it failed before: {failed.get('reason')}; remove the folder "
                          "to try again", folder)
    if state == "done":
        return False
    initial = write_bed(bed, folder.parent / f"{folder.name}.initial.csv")
    try:
        run_scene(scene, "edmd", folder, progress, bed_file=initial)
    finally:
        initial.unlink()
    return True


def _last_max_speed(folder: Path) -> float:
    """The largest grain speed (sqrt(g d)) at a run's last snapshot."""
    snap = read_snapshots(folder)[-1]
    v2 = snap.vx ** 2 + snap.vy ** 2 + (0.0 if snap.vz is None else snap.vz ** 2)
    return float(np.sqrt(v2.max()))


def relax_bed(scene: Scene, bed: Bed, cache: Path, progress: bool = False) -> tuple[Bed, dict]:
    """`bed` relaxed by the flow of `scene` for bed.relax t0 on the event-driven
    engine and settled (relaxation_scenes), in the run folders flow/ and
    settle/ of cache/relax-<digest of those scenes and the bed>, and a record
    of it for the run's summary.  The relaxed bed is the settled grains, at
    rest (pycoupling.results.final_bed); a finished relaxation is reused, so
    the runs of a cross-code pair share one (_run_once: failures)."""
    flow, settle = relaxation_scenes(scene)
    text = relaxation_key(scene) + "\n" + _bed_digest(bed)
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    folder = make_folder(make_folder(cache, "bed cache") / f"relax-{digest}", "bed cache")
    with _locked(folder / "lock"):
        ran = _run_once(flow, bed, folder / "flow", progress)
        flowed, t = final_bed(folder / "flow")
        ran |= _run_once(settle, flowed, folder / "settle", progress)
        relaxed, _ = final_bed(folder / "settle")
    done = [read_summary(folder / f) or {} for f in ("flow", "settle")]
    y0 = bed_surface_height(bed.y, bed.diameter, bed.width, depth=bed.depth)
    y1 = bed_surface_height(relaxed.y, relaxed.diameter, relaxed.width, depth=relaxed.depth)
    return relaxed, {"duration": t, "settle_time": SETTLE_TIME, "folder": str(folder),
                     "reused": not ran, "wall_time_s": sum(d.get("wall_time_s") or 0.0
                                                           for d in done),
                     "surface_before": y0, "surface_after": y1,
                     "mean_flux": done[0].get("mean_flux"),
                     "settled_speed": _last_max_speed(folder / "settle")}


def _segment(summary: dict, t_end: float) -> dict:
    """The part of a run that a summary describes, as an entry of ``segments``."""
    return {"duration": (summary.get("scene") or {}).get("run", {}).get("duration"),
            "t_end": t_end, "wall_time_s": summary.get("wall_time_s"),
            "started_at": summary.get("started_at"), "finished_at": summary.get("finished_at")}


def continue_run(scene: Scene, engine: str, folder: str | Path, progress: bool = False) -> dict:
    """Extend the finished run in `folder` by scene.run.duration from its saved
    state (module notes); returns the summary of the whole run."""
    run = _engine(engine)
    folder = Path(folder)
    base = continuation_base(folder, scene, engine)
    bed = read_bed(base.bed_file)
    stage = start_continuation(folder)
    started_at = time.time()
    start = time.perf_counter()
    try:
        series, extra = run(scene, bed, stage, progress, resume=base.state_file,
                            state=state_file(stage, engine))
    except StateError:
        discard_continuation(folder)
        raise
    except EngineError as exc:
        record_continuation_failure(base, str(exc), type(exc).__name__,
                                    wall_time_s=time.perf_counter() - start)
        discard_continuation(folder, keep=True)
        raise type(exc)(exc.reason, folder / FAILED_CONTINUATION_DIR,
                        exc.first_error_line) from None
    except Exception as exc:  # an engine bug: recorded, the run kept, then it surfaces
        record_continuation_failure(base, f"{type(exc).__name__}: {exc}", type(exc).__name__,
                                    traceback.format_exc(), time.perf_counter() - start)
        discard_continuation(folder, keep=True)
        raise
    wall = time.perf_counter() - start
    merged = merge_series(base.series, series)
    t_end = float(merged["t"].iloc[-1])
    segments = list(base.summary.get("segments") or [_segment(base.summary, base.sim_time)])
    segments.append({"duration": scene.run.duration, "t_end": t_end, "wall_time_s": wall,
                     "started_at": started_at, "finished_at": time.time()})
    summary = {**base.summary, **extra}
    summary["scene"] = scene.replace(**{"run.duration": t_end}).to_dict()
    summary["segments"] = segments
    summary["wall_time_s"] = sum(float(s["wall_time_s"] or 0.0) for s in segments)
    summary["finished_at"] = segments[-1]["finished_at"]
    summary["provenance"] = _provenance(engine, stage)
    try:
        finish_continuation(base, engine, merged, summary, scene)
    except Exception as exc:  # the merge failed before writing beyond the snapshots,
        # which it put back: recorded as a failed continuation, the run kept as it was
        record_continuation_failure(base, f"{type(exc).__name__}: {exc}", type(exc).__name__,
                                    traceback.format_exc(), wall)
        discard_continuation(folder, keep=True)
        raise
    return summary
