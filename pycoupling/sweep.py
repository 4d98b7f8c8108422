"""Sweeps: many runs of u* per profile and engine, on dask, resumable, then a report.

A sweep file (TOML; shipped ones in pycoupling/sweeps/, used by name):

    name = "default"
    engines = ["edmd", "liggghts"]

    [set]                        # overrides common to all runs (dotted keys)
    grains.mass_model = "sphere"
    run.duration = 60.0

    [profile.log]                # one table per profile: base scene and u* values
    scene = "saltation-log"      # a shipped scene name or a TOML path (relative
    u_star = [0.1, 0.2, 0.3]     # to the sweep file)
    set = { "bed.n_grains" = 300 }   # optional, this profile only

    [engine.liggghts]            # run settings of one engine only (optional)
    "liggghts.t_contact" = 0.01

    [study.grains]               # extra runs of a study (optional, any name):
    set = { "run.snapshot_interval" = 0.5 }         # overrides of all its runs
    runs = [{ profile = "log", u_star = 0.3 },      # each on every engine, from
            { profile = "log", u_star = 0.3,        # that profile's scene and set
              set = { "grains.size_distribution" = "bidisperse" } }]

A study run is planned after the flux-law runs, with the overrides common,
profile, engine, study set, run set, then fluid.u_star; its folder name starts
with the study's name, its params.json records ``study``, and its pair_key is
prefixed by the study's name so that it pairs only with the other engine's run
of the same study.  The report leaves study runs out of the flux laws and the
cross-code table; each study's own section reads them.  Keys of a study table
other than set and runs are left to that study's own code.  The studies
``[study.accuracy]`` (speed against accuracy) and ``[study.stability]``
(where methods fail) are expanded by pycoupling.studies into runs of the
same kind, per engine; failed runs of the stability study (and accuracy
points other than the references) are measured outcomes and do not make the
sweep's exit status 1.

Overrides apply in the order common, profile, engine, then fluid.u_star.  Runs
of the two engines whose scenes agree in everything the physics and the bed
depend on (the [grains], [box], [bottom], [bed] and [fluid] tables) form a
cross-code pair; the bed is built deterministically from those tables, so a
pair starts from the very same grains (the report checks the bed files' hashes).

Run folders: OUT/runs/<engine>-<profile>-u<u*>-<hash>/ with hash the first 12
hex digits of sha256(canonical scene JSON + newline + engine), and params.json
(engine, profile, u*, hash, scene) inside.  A run is *done* when its
summary.json has status 'ok' (the runner writes it last, atomically),
*failed* when it has status 'failed', otherwise *missing* (never started,
killed half-way, or broken); a missing run's folder is emptied (params.json
kept) and the run redone.  Failed runs are kept as they are and listed in the
report; ``--retry-failed`` redoes them.  The choice: engine failures here
(inelastic collapse, overlaps, lost grains) are deterministic for a given
scene, so retrying them by default would spend the budget on the same failure.

Order of ``run_sweep``: read and expand the sweep file, write OUT/sweep.toml
(a copy) and OUT/plan.csv, write every params.json, classify the runs, submit
the ones to do to dask (a LocalCluster of one-threaded worker processes, or
the scheduler given by address; workers must see OUT at the same path),
collect results as they complete with a progress bar, record failures that
never reached the runner (a worker that died, an engine that cannot be
imported), then write the report (analysis.report).  Killing the sweep at any
moment loses at most the runs in progress: every finished run's summary is
already on disk.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
import sys
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .results import read_json, write_atomic, write_json
from .scene import Scene, SceneError, load_scene

ENGINES = ("edmd", "liggghts")
PHYSICS_TABLES = ("grains", "box", "bottom", "bed", "fluid")


class SweepError(ValueError):
    """A sweep file is malformed; the message names the key."""


@dataclass(frozen=True)
class ProfileSpec:
    label: str
    scene: str
    u_star: tuple[float, ...]
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class StudyRunSpec:
    """One entry of a study's runs list, run on every engine."""
    study: str
    profile: str
    u_star: float
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SweepSpec:
    name: str
    engines: tuple[str, ...]
    profiles: tuple[ProfileSpec, ...]
    common: dict
    per_engine: dict
    source_text: str
    base_dir: Path
    study_runs: tuple[StudyRunSpec, ...] = ()
    studies: dict = field(default_factory=dict)  # raw [study.NAME] tables


@dataclass(frozen=True)
class RunSpec:
    """One run of the plan: its scene, engine and folder name."""
    engine: str
    profile: str
    u_star: float
    scene: Scene
    hash: str
    study: str = ""  # "" for the flux-law runs

    @property
    def folder_name(self) -> str:
        prefix = f"{self.study}-" if self.study else ""
        return f"{prefix}{self.engine}-{self.profile}-u{self.u_star:.4g}-{self.hash}"

    @property
    def pair_key(self) -> str:
        """Equal for runs whose physics and bed agree (a cross-code pair),
        within one study."""
        digest = physics_digest(self.scene)
        return f"{self.study}-{digest}" if self.study else digest

    def params(self) -> dict:
        return {"engine": self.engine, "profile": self.profile, "u_star": self.u_star,
                "hash": self.hash, "pair_key": self.pair_key, "study": self.study,
                "scene": self.scene.to_dict()}


def run_hash(scene: Scene, engine: str, length: int = 12) -> str:
    return hashlib.sha256((scene.canonical_json() + "\n" + engine).encode()).hexdigest()[:length]


def physics_digest(scene: Scene, length: int = 12) -> str:
    data = scene.to_dict()
    part = {k: data[k] for k in PHYSICS_TABLES}
    text = json.dumps(part, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


# -- the sweep file ------------------------------------------------------------
def _flatten(table: Any, key: str, prefix: str = "") -> dict:
    """{"grains": {"mass_model": "sphere"}} and {"grains.mass_model": ...} alike."""
    if not isinstance(table, dict):
        raise SweepError(f"{key} must be a table of scene overrides, got {table!r}")
    flat = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(_flatten(v, key, name + "."))
        else:
            flat[name] = v
    return flat


def shipped_sweeps() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("pycoupling.sweeps").iterdir()
                  if p.name.endswith(".toml"))


def load_sweep(source: str | Path) -> SweepSpec:
    """A sweep from a TOML path or a shipped sweep name (see the module notes)."""
    path = Path(source)
    if path.suffix == ".toml" and path.exists():
        text, base = path.read_text(), path.resolve().parent
    elif str(source) in shipped_sweeps():
        text = resources.files("pycoupling.sweeps").joinpath(f"{source}.toml").read_text()
        base = Path.cwd()
    else:
        raise SweepError(f"sweep {str(source)!r} is neither a TOML file nor a shipped sweep "
                         f"({', '.join(shipped_sweeps())})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep {source}: {exc}") from exc
    known = {"name", "engines", "set", "profile", "engine", "study"}
    unknown = set(data) - known
    if unknown:
        raise SweepError(f"unknown sweep keys {sorted(unknown)}: allowed are {sorted(known)}")
    engines = data.get("engines", list(ENGINES))
    if not isinstance(engines, list) or not engines or any(e not in ENGINES for e in engines):
        raise SweepError(f"engines = {engines!r}: a non-empty list of {', '.join(ENGINES)}")
    profiles = []
    for label, table in (data.get("profile") or {}).items():
        if not isinstance(table, dict) or "scene" not in table or "u_star" not in table:
            raise SweepError(f"profile.{label} needs scene = ... and u_star = [...]")
        extra = set(table) - {"scene", "u_star", "set"}
        if extra:
            raise SweepError(f"profile.{label}: unknown keys {sorted(extra)} "
                             "(allowed: scene, u_star, set)")
        u = table["u_star"]
        if (not isinstance(u, list) or not u
                or any(not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0
                       for v in u)):
            raise SweepError(f"profile.{label}.u_star = {u!r}: a non-empty list of numbers >= 0")
        if len(set(u)) != len(u):
            raise SweepError(f"profile.{label}.u_star = {u!r} repeats a value")
        scene = str(table["scene"])
        if scene.endswith(".toml") and not Path(scene).is_absolute():
            scene = str(base / scene)
        profiles.append(ProfileSpec(label, scene, tuple(float(v) for v in u),
                                    _flatten(table.get("set", {}), f"profile.{label}.set")))
    if not profiles:
        raise SweepError("a sweep needs at least one [profile.NAME] table")
    per_engine = {}
    for eng, table in (data.get("engine") or {}).items():
        if eng not in ENGINES:
            raise SweepError(f"engine.{eng}: not an engine ({', '.join(ENGINES)})")
        per_engine[eng] = _flatten(table, f"engine.{eng}")
    studies = data.get("study") or {}
    if not isinstance(studies, dict):
        raise SweepError(f"study must be tables [study.NAME], got {studies!r}")
    study_runs = _study_runs(studies, {p.label for p in profiles})
    name = data.get("name", path.stem)
    return SweepSpec(str(name), tuple(engines), tuple(profiles),
                     _flatten(data.get("set", {}), "set"), per_engine, text, base,
                     study_runs, studies)


def _study_runs(studies: dict, labels: set[str]) -> tuple[StudyRunSpec, ...]:
    """The runs lists of the [study.NAME] tables (see the module notes)."""
    out = []
    for name, table in studies.items():
        if not isinstance(table, dict):
            raise SweepError(f"study.{name} must be a table")
        common = _flatten(table.get("set", {}), f"study.{name}.set")
        entries = table.get("runs", [])
        if not isinstance(entries, list):
            raise SweepError(f"study.{name}.runs must be a list of tables")
        for k, entry in enumerate(entries):
            key = f"study.{name}.runs[{k}]"
            if not isinstance(entry, dict) or set(entry) - {"profile", "u_star", "set"}:
                raise SweepError(f"{key} = {entry!r}: a table of profile, u_star and set")
            if entry.get("profile") not in labels:
                raise SweepError(f"{key}.profile = {entry.get('profile')!r}: one of "
                                 f"{', '.join(sorted(labels))}")
            u = entry.get("u_star")
            if not isinstance(u, (int, float)) or isinstance(u, bool) or u < 0:
                raise SweepError(f"{key}.u_star = {u!r}: a number >= 0")
            out.append(StudyRunSpec(name, entry["profile"], float(u),
                                    {**common, **_flatten(entry.get("set", {}), key + ".set")}))
    return tuple(out)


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
                                sr.study))
    # the accuracy and stability studies (pycoupling.studies), one run per distinct scene
    # (a study run whose scene is already planned is that run: reports find it by hash)
    from .studies import study_runs
    planned = {r.hash for r in runs}
    runs += [r for r in study_runs(spec) if r.hash not in planned]
    seen = {}
    for r in runs:
        if r.hash in seen:
            raise SweepError(f"runs {seen[r.hash]} and {r.folder_name} have the same scene")
        seen[r.hash] = r.folder_name
    return runs


# -- run folders ---------------------------------------------------------------
def run_state(folder: Path) -> str:
    """'done', 'failed' or 'missing' (see the module notes)."""
    try:
        summary = read_json(folder / "summary.json")
    except (OSError, ValueError):
        return "missing"
    status = summary.get("status")
    if status == "ok" and (folder / "timeseries.csv").exists():
        return "done"
    if status == "failed":
        return "failed"
    return "missing"


def _clear(folder: Path) -> None:
    """Empty a run folder of a killed or broken attempt, keeping params.json."""
    for p in folder.iterdir():
        if p.name in ("params.json", "sweep.log"):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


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
            record_failure(out, scene, engine, reason, tb, time.perf_counter() - start)
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return {"folder": folder, "status": "failed", "reason": reason,
                "wall_time_s": time.perf_counter() - start, "mean_flux": None}


def record_failure(folder: Path, scene: Scene, engine: str, reason: str, tb: str = "",
                   wall_time_s: float | None = None) -> None:
    write_json(Path(folder) / "summary.json",
               {"scene": scene.to_dict(), "engine": engine, "status": "failed",
                "reason": reason, "traceback": tb, "wall_time_s": wall_time_s,
                "recorded_by": "sweep"})


# -- the sweep -------------------------------------------------------------------
@dataclass
class SweepResult:
    out: Path
    runs: list[RunSpec]
    skipped: list[str] = field(default_factory=list)
    ran: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    kept_failed: list[str] = field(default_factory=list)
    report: Path | None = None


def write_plan(out: Path, runs: list[RunSpec]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["folder", "engine", "profile", "u_star", "hash", "pair_key"])
    for r in runs:
        w.writerow([r.folder_name, r.engine, r.profile, repr(r.u_star), r.hash, r.pair_key])
    write_atomic(out / "plan.csv", buf.getvalue())


def _client(scheduler: str | None, workers: int | None):
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    return Client(cluster), cluster


def run_sweep(spec: SweepSpec, out: str | Path, scheduler: str | None = None,
              workers: int | None = None, retry_failed: bool = False,
              progress: bool = True, report: bool = True,
              command: str | None = None) -> SweepResult:
    """Run (or resume) a sweep into `out`; the order is in the module notes."""
    out = Path(out).resolve()
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    runs = plan(spec)
    write_atomic(out / "sweep.toml", spec.source_text)
    write_plan(out, runs)
    result = SweepResult(out, runs)
    todo = []
    for r in runs:
        folder = runs_dir / r.folder_name
        folder.mkdir(exist_ok=True)
        write_json(folder / "params.json", r.params())
        state = run_state(folder)
        if state == "done":
            result.skipped.append(r.folder_name)
        elif state == "failed" and not retry_failed:
            result.kept_failed.append(r.folder_name)
        else:
            _clear(folder)
            todo.append(r)
    if todo:
        _execute(todo, runs_dir, result, scheduler, workers, progress,
                 initial=len(runs) - len(todo))
    if report:
        from analysis.report import write_report
        result.report = write_report(out, runs, spec=spec, command=command)
    return result


def _execute(todo: list[RunSpec], runs_dir: Path, result: SweepResult, scheduler, workers,
             progress: bool, initial: int) -> None:
    from distributed import as_completed
    from tqdm import tqdm

    client, cluster = _client(scheduler, workers)
    bar = tqdm(total=initial + len(todo), initial=initial, unit="run", desc="runs",
               disable=not progress, file=sys.stderr)
    try:
        futures = {}
        for r in todo:
            folder = str(runs_dir / r.folder_name)
            fut = client.submit(execute_run, r.scene, r.engine, folder, key=f"run-{r.hash}",
                                pure=False)
            futures[fut] = r
        n_failed = 0
        for fut in as_completed(futures):
            r = futures[fut]
            folder = runs_dir / r.folder_name
            try:
                outcome = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                reason = f"{type(exc).__name__}: {exc}"
                record_failure(folder, r.scene, r.engine, reason, traceback.format_exc())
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


def main(args) -> int:
    """`pycoupling sweep FILE --out OUT [--scheduler ADDR] [--workers N] [--retry-failed]`.

    Exit status 0 when every run of the plan has finished, 1 when some runs
    failed (runs of the stability study and accuracy points excepted: their
    failures are measured outcomes, pycoupling.studies.expected_failures) (the report is written either way), 2 for a bad sweep file.
    """
    try:
        spec = load_sweep(args.sweep_file)
    except SweepError as exc:
        print(f"pycoupling: bad sweep: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if getattr(args, "out", None) else Path("sweeps") / spec.name
    command = f"python -m pycoupling.cli sweep {args.sweep_file} --out {out}"
    if getattr(args, "scheduler", None):
        command += f" --scheduler {args.scheduler}"
    if getattr(args, "workers", None):
        command += f" --workers {args.workers}"
    if getattr(args, "retry_failed", False):
        command += " --retry-failed"
    try:
        result = run_sweep(spec, out, scheduler=getattr(args, "scheduler", None),
                           workers=getattr(args, "workers", None),
                           retry_failed=getattr(args, "retry_failed", False),
                           progress=sys.stderr.isatty() or bool(os.environ.get("PYCOUPLING_PROGRESS")),
                           command=command)
    except SweepError as exc:
        print(f"pycoupling: bad sweep: {exc}", file=sys.stderr)
        return 2
    failed = result.failed + result.kept_failed
    # a failed run of the stability study is a measured outcome (its report section)
    from .studies import expected_failures
    expected = expected_failures(spec)
    outcomes = [n for n in failed if n in expected]
    failed = [n for n in failed if n not in expected]
    print(f"sweep {spec.name}: {len(result.runs)} runs, {len(result.skipped)} already done, "
          f"{len(result.ran)} run now, {len(failed)} failed -> {result.report or out}"
          + (f" ({len(outcomes)} runs of the accuracy and stability studies failed as "
             "measured outcomes)"
             if outcomes else ""))
    for name in failed:
        print(f"  failed: {name}")
    return 1 if failed else 0
