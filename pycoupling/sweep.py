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
that died, an engine that cannot be imported).  Killing the sweep at any
moment loses at most the runs in progress: every finished run's summary is
already on disk.
"""
from __future__ import annotations

import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from .bed import check_deposition_time
from .results import (clear_run, make_folder, record_failure, run_state, write_atomic,
                      write_params)
from .runner import check_dimensions
from .scene import Scene, SceneError, check_resources, load_scene
from .studies import failure_is_outcome, study_points, study_runs
from .sweepfile import RunSpec, SweepError, SweepSpec, run_hash
from .sweepplan import write_plan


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
                except SceneError as exc:
                    raise SweepError(f"profile.{prof.label}, u* = {u:g}, {engine}: {exc}") from exc
                runs.append(RunSpec(engine, prof.label, u, scene, run_hash(scene, engine)))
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
             "role": r.role, "pair_key": r.pair_key, "cores": cores_of(r),
             "expected_failure": failure_is_outcome(r.study, r.role)} for r in runs]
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

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    _log(out, f"start {engine}")
    start = time.perf_counter()
    try:
        summary = run_scene(scene, engine, out)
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


def _failure_base(scene: Scene, engine: str) -> dict:
    return {"scene": scene.to_dict(), "engine": engine, "recorded_by": "sweep"}


# -- the sweep -------------------------------------------------------------------
@dataclass
class SweepResult:
    """Folder names of the planned runs by what this call did with them;
    outcomes: the failed runs whose failure is a measured outcome."""
    out: Path
    runs: list[RunSpec]
    skipped: list[str] = field(default_factory=list)
    ran: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    kept_failed: list[str] = field(default_factory=list)
    outcomes: set[str] = field(default_factory=set)

    @property
    def real_failures(self) -> list[str]:
        """Failed runs (now or kept) that are failures of the sweep."""
        return [n for n in self.failed + self.kept_failed if n not in self.outcomes]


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
    write_plan(out, spec.name, command, run_rows, point_rows)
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
    if todo:
        _execute(todo, runs_dir, result, scheduler, workers, progress,
                 initial=len(runs) - len(todo))
    return result


def _execute(todo: list[RunSpec], runs_dir: Path, result: SweepResult, scheduler, workers,
             progress: bool, initial: int) -> None:
    from distributed import as_completed
    from tqdm import tqdm

    client, cluster = _client(scheduler, workers, max(cores_of(r) for r in todo))
    bar = tqdm(total=initial + len(todo), initial=initial, unit="run", desc="runs",
               disable=not progress, file=sys.stderr)
    try:
        futures = {}
        for r in todo:
            folder = str(runs_dir / r.folder_name)
            fut = client.submit(execute_run, r.scene, r.engine, folder, key=f"run-{r.hash}",
                                pure=False, resources={"cores": cores_of(r)})
            futures[fut] = r
        n_failed = 0
        for fut in as_completed(futures):
            r = futures[fut]
            folder = runs_dir / r.folder_name
            try:
                outcome = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                reason = f"{type(exc).__name__}: {exc}"
                record_failure(folder, _failure_base(r.scene, r.engine), reason,
                               type(exc).__name__, traceback.format_exc())
                outcome = {"status": "failed", "reason": reason}
            result.ran.append(r.folder_name)
            if outcome["status"] != "ok":
                result.failed.append(r.folder_name)
                n_failed += 1
                bar.write(f"failed: {r.folder_name}: {outcome['reason'][:200]}")
            bar.set_postfix(failed=n_failed)
            bar.update(1)
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
