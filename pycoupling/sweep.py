"""Sweeps: many runs of u* per profile and engine, planned from a sweep file
(pycoupling.sweepfile), run on dask, resumable.  The report is not made here:
it is built afterwards from plan.json and the run folders (pycoupling.report;
the command line calls it after ``run_sweep``).

A study run ([study.NAME] runs lists) is planned after the flux-law runs, with
the overrides common, profile, engine, study set, run set, then fluid.u_star;
its folder name starts with the study's name, its params.json records
``study``, and its pair_key is prefixed by the study's name so that it pairs
only with the other engine's run of the same study.  The report leaves study
runs out of the flux laws and the cross-code table; each study's own section
reads them.  The studies ``[study.accuracy]`` (speed against accuracy) and
``[study.stability]`` (where methods fail) are expanded by pycoupling.studies
into runs of the same kind, per engine; failed runs of the stability study
(and accuracy runs other than the references) are measured outcomes, marked
``expected_failure`` in plan.json, and do not make the sweep's exit status 1.

Overrides apply in the order common, profile, engine, then fluid.u_star.  Runs
of the two engines whose scenes agree in everything the physics and the bed
depend on form a cross-code pair; the bed is built deterministically from
those tables, so a pair starts from the very same grains (the report checks
the bed files' hashes).

Run folders: OUT/runs/<folder name of pycoupling.sweepfile.RunSpec>/ with
params.json (engine, profile, u*, hash, study, role, scene) inside; their
state is pycoupling.results.run_state.  A missing run's folder is emptied
(params.json kept) and the run redone.  Failed runs are kept as they are and
listed in the report; ``retry_failed`` redoes them.  The choice: engine
failures here (inelastic collapse, overlaps, lost grains) are deterministic for
a given scene, so retrying them by default would spend the budget on the same
failure.

Cores: every task declares the cores it uses as the dask resource ``cores``
(``cores_of``: liggghts.ranks for a LIGGGHTS run, 1 for the event-driven
engine), so that MPI ranks never oversubscribe a worker.  The local cluster
has max(1, cores // slot) worker processes of ``slot`` threads and ``slot``
cores each, slot being the most cores any run needs (1 for one-rank sweeps:
one-threaded processes).  An existing scheduler's workers must declare the
resource (``dask worker ADDRESS --nthreads N --resources cores=N``).

Order of ``run_sweep``: plan the runs (every scene validated, and refused if
it would not fit the machine's memory or deposit its bed in time), write
OUT/sweep.toml (a copy) and OUT/plan.json, write every params.json, classify
the runs, submit the ones to do to dask, collect results as they complete with
a progress bar, and record failures that never reached the runner (a worker
that died, an engine that cannot be imported); then, with a [continuation]
table, up to max_rounds rounds of continuations: the finished flux-law and
finite-size runs that their saturation check (the analysis in their
summary.json, pycoupling.results.run_analysis) finds too short are continued
from their saved state by what the check asks for, all replicas of a point
to the same length (analysis.saturation.continuation_plan), at most to
max_duration.  Killing the sweep at any moment loses at most the runs and
continuations in progress: every finished run's summary is already on disk,
and a rerun continues what is still too short.

Replicas: every flux-law point is run on the sweep file's ``replicas`` beds
(bed.seed), each a run of its own (pycoupling.sweepfile).
"""
from __future__ import annotations

import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from analysis.saturation import N_EFF_MIN, continuation_plan

from .bed import check_deposition_time
from .results import (clear_run, make_folder, read_summary, record_failure, run_analysis,
                      run_state, write_atomic, write_params)
from .runner import check_dimensions
from .scene import Scene, SceneError, check_resources, load_scene
from .studies import failure_is_outcome, is_continuable, study_points, study_runs
from .sweepfile import RunSpec, SweepError, SweepSpec, run_hash
from .sweepplan import write_plan

BEDS_DIR = "beds"  # OUT/beds/: the relaxed beds (bed.relax) that the runs share


def plan(spec: SweepSpec) -> list[RunSpec]:
    """Every run of the sweep, each scene validated before anything runs."""
    runs = []
    for prof in spec.profiles:
        for u in prof.u_star:
            for engine in spec.engines:
                overrides = {**spec.common, **prof.overrides,
                             **spec.per_engine.get(engine, {}), "fluid.u_star": u}
                try:
                    scene = load_scene(prof.scene, overrides)
                    replicas = [scene.replace(**{"bed.seed": seed})
                                for seed in spec.bed_seeds(scene.bed.seed)]
                except SceneError as exc:
                    raise SweepError(f"profile.{prof.label}, u* = {u:g}, {engine}: {exc}") from exc
                runs += [RunSpec(engine, prof.label, u, sc, run_hash(sc, engine))
                         for sc in replicas]
    profiles = {p.label: p for p in spec.profiles}
    for sr in spec.study_runs:
        prof = profiles[sr.profile]
        for engine in spec.engines:
            overrides = {**spec.common, **prof.overrides, **spec.per_engine.get(engine, {}),
                         **sr.overrides, "fluid.u_star": sr.u_star}
            try:
                scene = load_scene(prof.scene, overrides)
            except SceneError as exc:
                raise SweepError(f"study.{sr.study}, profile {sr.profile}, u* = {sr.u_star:g}, "
                                 f"{engine}: {exc}") from exc
            runs.append(RunSpec(engine, sr.profile, sr.u_star, scene, run_hash(scene, engine),
                                sr.study, "run"))
    # the accuracy and stability studies (pycoupling.studies), one run per distinct scene
    # (a study run whose scene is already planned is that run: plan.json names it by hash)
    planned = {r.hash for r in runs}
    runs += [r for r in study_runs(spec) if r.hash not in planned]
    seen = {}
    for r in runs:
        if r.hash in seen:
            raise SweepError(f"runs {seen[r.hash]} and {r.folder_name} have the same scene")
        seen[r.hash] = r.folder_name
        try:
            check_resources(r.scene)
            check_deposition_time(r.scene)
            check_dimensions(r.scene, r.engine)
        except SceneError as exc:
            raise SweepError(f"run {r.folder_name}: {exc}") from exc
    return runs


def cores_of(run: RunSpec) -> int:
    """The cores a run occupies: its MPI ranks for LIGGGHTS, one otherwise."""
    return run.scene.liggghts.ranks if run.engine == "liggghts" else 1


def plan_rows(spec: SweepSpec, runs: list[RunSpec]) -> tuple[list[dict], list[dict]]:
    """The runs and study points as plan.json records them (pycoupling.sweepplan)."""
    rows = [{"folder": r.folder_name, "hash": r.hash, "engine": r.engine,
             "profile": r.profile, "fluid_profile": r.scene.fluid.profile,
             "u_star": r.u_star, "duration": r.scene.run.duration, "study": r.study,
             "role": r.role, "pair_key": r.pair_key, "point_key": r.point_key,
             "bed_seed": r.bed_seed, "cores": cores_of(r),
             "expected_failure": failure_is_outcome(r.study, r.role),
             "continuable": is_continuable(r.study, r.role)} for r in runs]
    return rows, [p.row() for p in study_points(spec)]


# -- one run -----------------------------------------------------------------------
def _log(folder: Path, text: str) -> None:
    with open(folder / "sweep.log", "a") as f:
        f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} pid {os.getpid()} {text}\n")


def execute_run(scene: Scene, engine: str, folder: str) -> dict:
    """The dask task: run one scene in its folder; never raises.

    Returns {folder, status, reason, wall_time_s, mean_flux}.  A failure the
    runner did not record itself (an engine that cannot be imported, a bed
    that cannot be built) gets a failed summary written here, with the
    traceback.  The attempt is logged in the folder's sweep.log.
    """
    from .runner import run_scene

    out = Path(folder)  # OUT/runs/<run>/
    out.mkdir(parents=True, exist_ok=True)
    _log(out, f"start {engine}")
    start = time.perf_counter()
    try:
        summary = run_scene(scene, engine, out, bed_cache=out.parent.parent / BEDS_DIR)
        _log(out, f"ok in {time.perf_counter() - start:.2f} s")
        return {"folder": folder, "status": "ok", "reason": "",
                "wall_time_s": summary.get("wall_time_s"),
                "mean_flux": summary.get("mean_flux")}
    except BaseException as exc:  # noqa: BLE001 - a sweep records every failure
        reason = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc()
        _log(out, f"failed: {reason}\n{tb}")
        if run_state(out) != "failed":
            record_failure(out, _failure_base(scene, engine), reason, type(exc).__name__, tb,
                           time.perf_counter() - start)
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return {"folder": folder, "status": "failed", "reason": reason,
                "wall_time_s": time.perf_counter() - start, "mean_flux": None}


def execute_relaxation(scene: Scene, beds: str) -> dict:
    """The dask task that relaxes a scene's bed (bed.relax) into the sweep's
    beds/ folder before the runs that share it (pycoupling.runner.relax_bed);
    never raises.  A failure is the runs' to record: each of them fails with
    the relaxation's reason."""
    from .bed import build_bed
    from .runner import relax_bed

    start = time.perf_counter()
    try:
        relax_bed(scene, build_bed(scene), Path(beds))
        return {"status": "ok", "reason": "", "wall_time_s": time.perf_counter() - start}
    except BaseException as exc:  # noqa: BLE001 - the runs record it
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return {"status": "failed", "reason": f"{type(exc).__name__}: {exc}",
                "wall_time_s": time.perf_counter() - start}


def _failure_base(scene: Scene, engine: str) -> dict:
    return {"scene": scene.to_dict(), "engine": engine, "recorded_by": "sweep"}


def execute_continuation(scene: Scene, engine: str, folder: str) -> dict:
    """The dask task of a continuation: extend the finished run in `folder` by
    scene.run.duration (pycoupling.runner.continue_run); never raises.  A
    failed continuation leaves the run as it was, its failure recorded in its
    summary (continuation_failures).  Returns {folder, status, reason,
    wall_time_s, mean_flux}."""
    from .runner import continue_run

    out = Path(folder)
    _log(out, f"continue {engine} by {scene.run.duration:g} t0")
    start = time.perf_counter()
    try:
        summary = continue_run(scene, engine, out)
        _log(out, f"continued to {summary['sim_time']:g} t0 in "
                  f"{time.perf_counter() - start:.2f} s")
        return {"folder": folder, "status": "ok", "reason": "",
                "wall_time_s": time.perf_counter() - start,
                "mean_flux": summary.get("mean_flux")}
    except BaseException as exc:  # noqa: BLE001 - a sweep records every failure
        reason = f"{type(exc).__name__}: {exc}"
        _log(out, f"continuation failed: {reason}\n{traceback.format_exc()}")
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return {"folder": folder, "status": "failed", "reason": reason,
                "wall_time_s": time.perf_counter() - start, "mean_flux": None}


def continuations(spec: SweepSpec, runs: list[RunSpec], runs_dir: Path
                  ) -> list[tuple[RunSpec, float]]:
    """The finished continuable runs that their saturation check (the analysis
    in their summaries, or redone with the sweep's [continuation] min_samples
    where it is not the default) finds too short, each with how long to continue it:
    analysis.saturation.continuation_plan over the replicas of each point,
    capped at [continuation] max_duration, in whole output intervals.  A run
    whose continuation failed at its present length is not tried again."""
    if spec.continuation is None:
        return []
    rows = []
    for k, r in enumerate(runs):
        folder = runs_dir / r.folder_name
        if not is_continuable(r.study, r.role) or run_state(folder) != "done":
            continue
        summary = read_summary(folder) or {}
        analysis = summary.get("analysis") or {}
        if spec.continuation.min_samples != N_EFF_MIN:  # the run judged by the sweep's rule
            analysis = run_analysis(folder, min_samples=spec.continuation.min_samples)
        t_end = float(summary.get("sim_time", math.nan))
        failed_here = any(abs(float(f.get("at", math.nan)) - t_end) <= 1e-9
                          for f in summary.get("continuation_failures", []))
        rows.append({"index": k, "point_key": r.point_key, "duration": t_end,
                     "saturated": bool(analysis.get("saturated", True)),
                     "extra_time": float(analysis.get("extra_time") or 0.0),
                     "bed_exhausted": bool(analysis.get("bed_exhausted") or False),
                     "failed_here": failed_here})
    todo = []
    for _, group in pd.DataFrame(rows).groupby("point_key", sort=False) if rows else []:
        step = runs[int(group["index"].iloc[0])].scene.run.output_interval
        planned = continuation_plan(group, spec.continuation.max_duration, keys=("point_key",),
                                    round_to=step)
        for _, p in planned.iterrows():
            if p["continue_by"] > 0 and not p["failed_here"]:
                todo.append((runs[int(p["index"])], float(p["continue_by"])))
    return todo


# -- the sweep -------------------------------------------------------------------
@dataclass
class SweepResult:
    """Folder names of the planned runs by what this call did with them;
    outcomes: the failed runs whose failure is a measured outcome; continued:
    one entry per continuation made (a run continued twice is there twice),
    continue_failed: the continuations that failed."""
    out: Path
    runs: list[RunSpec]
    skipped: list[str] = field(default_factory=list)
    ran: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    kept_failed: list[str] = field(default_factory=list)
    outcomes: set[str] = field(default_factory=set)
    continued: list[str] = field(default_factory=list)
    continue_failed: list[str] = field(default_factory=list)

    @property
    def real_failures(self) -> list[str]:
        """Failed runs (now or kept) and continuations that are failures of the sweep."""
        return [n for n in self.failed + self.kept_failed + self.continue_failed
                if n not in self.outcomes]


def local_cluster_shape(cores: int, slot: int) -> tuple[int, int]:
    """(worker processes, threads and cores per worker) for `cores` cores
    when the largest run needs `slot` of them (module notes)."""
    if slot > cores:
        raise SweepError(f"a run needs {slot} cores (liggghts.ranks = {slot}) but the local "
                         f"cluster has {cores}: raise --workers or lower liggghts.ranks")
    return max(1, cores // slot), slot


def _client(scheduler: str | None, workers: int | None, slot: int):
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot reach the dask scheduler "
                             f"({type(exc).__name__}: {exc})") from None
        have = [w.get("resources", {}).get("cores", 0)
                for w in client.scheduler_info().get("workers", {}).values()]
        if not any(c >= slot for c in have):
            client.close()
            raise SweepError(f"--scheduler {scheduler}: no worker declares the resource "
                             f"cores >= {slot} (workers' cores: {have or 'no workers'}); start "
                             f"workers with 'dask worker {scheduler} --nthreads {slot} "
                             f"--resources cores={slot}'")
        return client, None
    n_workers, per_worker = local_cluster_shape(workers or os.cpu_count() or 1, slot)
    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=per_worker, processes=True,
                           resources={"cores": per_worker}, dashboard_address=None,
                           silence_logs=40)
    return Client(cluster), cluster


def run_sweep(spec: SweepSpec, out: str | Path, scheduler: str | None = None,
              workers: int | None = None, retry_failed: bool = False,
              progress: bool = True, command: str = "") -> SweepResult:
    """Run (or resume) a sweep into `out`; the order is in the module notes."""
    if workers is not None and workers < 1:
        raise SweepError(f"--workers {workers}: the local cluster needs at least 1 core")
    runs = plan(spec)
    if scheduler is None:  # a run that could never get its cores: refused before writing
        local_cluster_shape(workers or os.cpu_count() or 1, max(cores_of(r) for r in runs))
    out = make_folder(out, "sweep folder").resolve()
    runs_dir = make_folder(out / "runs", "sweep folder")
    write_atomic(out / "sweep.toml", spec.source_text)
    run_rows, point_rows = plan_rows(spec, runs)
    write_plan(out, spec.name, command, run_rows, point_rows,
               None if spec.continuation is None else
               {"max_duration": spec.continuation.max_duration,
                "max_rounds": spec.continuation.max_rounds,
                "min_samples": spec.continuation.min_samples})
    result = SweepResult(out, runs, outcomes={row["folder"] for row in run_rows
                                              if row["expected_failure"]})
    todo = []
    for r in runs:
        folder = runs_dir / r.folder_name
        folder.mkdir(exist_ok=True)
        write_params(folder, r.params())
        state = run_state(folder)
        if state == "done":
            result.skipped.append(r.folder_name)
        elif state == "failed" and not retry_failed:
            result.kept_failed.append(r.folder_name)
        else:
            clear_run(folder)
            todo.append(r)
    slot = max(cores_of(r) for r in runs)
    session = _Session(scheduler, workers, slot)
    try:
        if todo:
            _relax(session, todo, out / BEDS_DIR, progress)
            _execute(session, todo, runs_dir, result, progress, initial=len(runs) - len(todo))
        rounds = spec.continuation.max_rounds if spec.continuation is not None else 0
        for k in range(rounds):
            more = continuations(spec, runs, runs_dir)
            if not more:
                break
            _execute(session, [r for r, _ in more], runs_dir, result, progress, initial=0,
                     continue_by={r.hash: by for r, by in more}, label=f"continuations {k + 1}")
    finally:
        session.close()
    return result


class _Session:
    """The dask client of one sweep call, started when first needed."""

    def __init__(self, scheduler, workers, slot: int):
        self.scheduler, self.workers, self.slot = scheduler, workers, slot
        self.client = self.cluster = None

    def get(self):
        if self.client is None:
            self.client, self.cluster = _client(self.scheduler, self.workers, self.slot)
        return self.client

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _relax(session: _Session, todo: list[RunSpec], beds: Path, progress: bool) -> None:
    """Relax every bed that the runs in `todo` need (bed.relax > 0), each once and
    all side by side, before the runs: a run that found its bed being relaxed by
    another would wait for it on a worker of its own."""
    from distributed import as_completed
    from tqdm import tqdm

    from .runner import relaxation_key

    needed = {}  # a built bed follows from the scene: the key without it suffices
    for r in todo:
        if r.scene.bed.relax > 0:
            needed.setdefault(relaxation_key(r.scene), r.scene)
    if not needed:
        return
    client = session.get()
    futures = [client.submit(execute_relaxation, scene, str(beds), key=f"relax-{k}",
                             pure=False, resources={"cores": 1})
               for k, scene in enumerate(needed.values())]
    with tqdm(total=len(futures), unit="bed", desc="bed relaxations", disable=not progress,
              file=sys.stderr) as bar:
        for fut in as_completed(futures):
            try:
                outcome = fut.result()
            except Exception as exc:  # the worker died: its runs will relax it again
                outcome = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
            if outcome["status"] != "ok":
                bar.write(f"bed relaxation failed: {outcome['reason'][:200]}")
            bar.update(1)


def _execute(session: _Session, todo: list[RunSpec], runs_dir: Path, result: SweepResult,
             progress: bool, initial: int, continue_by: dict | None = None,
             label: str = "runs") -> None:
    """Run `todo` on dask and record the outcomes; with continue_by (run hash ->
    t0), continue those finished runs by that much instead."""
    from distributed import as_completed
    from tqdm import tqdm

    client = session.get()
    bar = tqdm(total=initial + len(todo), initial=initial, unit="run", desc=label,
               disable=not progress, file=sys.stderr)
    try:
        futures = {}
        for r in todo:
            folder = str(runs_dir / r.folder_name)
            if continue_by is None:
                fut = client.submit(execute_run, r.scene, r.engine, folder,
                                    key=f"run-{r.hash}", pure=False,
                                    resources={"cores": cores_of(r)})
            else:
                scene = r.scene.replace(**{"run.duration": continue_by[r.hash]})
                fut = client.submit(execute_continuation, scene, r.engine, folder,
                                    key=f"continue-{r.hash}-{time.time_ns()}", pure=False,
                                    resources={"cores": cores_of(r)})
            futures[fut] = r
        n_failed = 0
        for fut in as_completed(futures):
            r = futures[fut]
            folder = runs_dir / r.folder_name
            try:
                outcome = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                reason = f"{type(exc).__name__}: {exc}"
                if continue_by is None:
                    record_failure(folder, _failure_base(r.scene, r.engine), reason,
                                   type(exc).__name__, traceback.format_exc())
                outcome = {"status": "failed", "reason": reason}
            if continue_by is None:
                result.ran.append(r.folder_name)
                failed = result.failed
            else:
                result.continued.append(r.folder_name)
                failed = result.continue_failed
            if outcome["status"] != "ok":
                failed.append(r.folder_name)
                n_failed += 1
                bar.write(f"failed: {r.folder_name}: {outcome['reason'][:200]}")
            bar.set_postfix(failed=n_failed)
            bar.update(1)
    finally:
        bar.close()
