"""The Python interface: what the command line does, as functions for a script or
a notebook (exported by ``import pycoupling``).

    scene = pycoupling.load_scene("saltation-log", {"fluid.u_star": 0.5})
    a = pycoupling.run(scene, "edmd", "runs/a")              # -> Run
    b = pycoupling.run(scene, "liggghts", "runs/b", bed=a.bed)
    a.timeseries.plot(x="t", y="flux")
    sweep = pycoupling.run_sweep("default", "sweeps/default")  # -> Sweep

Units are the scene's: lengths in grain diameters d, times in t0 = sqrt(d/g).
Bad input raises pycoupling.errors.InputError (or a subclass) with the
command line's one-line message, before anything is written; a failed run
raises an EngineError subclass after writing its summary (status 'failed'),
which ``read_run`` reads.  The command line (pycoupling.cli) is a layer over
these functions.

The sweep and report functions are ``run_sweep`` and ``write_report``, not
``sweep`` and ``report``: those names are the package's modules
pycoupling.sweep and pycoupling.report, which an import of them would bind
over a function of the same name.

This module imports only the standard library at import time (pycoupling's
``__init__`` must stay cheap); the engines load when a function needs them.
"""
from __future__ import annotations

import os
import shlex
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import PathError

if TYPE_CHECKING:
    import pandas as pd

    from .scene import Scene


# -- scenes ----------------------------------------------------------------------
def shipped_scenes() -> list[str]:
    """The names of the shipped scenes (``pycoupling scenes``), sorted."""
    from .scene import shipped_scenes as names
    return names()


def shipped_sweeps() -> list[str]:
    """The names of the shipped sweep files, sorted."""
    from .sweepfile import shipped_sweeps as names
    return names()


def _value(text: str) -> Any:
    """A string override read as ``--set`` reads its value: a TOML value
    ('0.5', 'true', '"x"', 'inf'), else the string itself (a bare word)."""
    from .scene import parse_override
    if "\n" in text:
        return text
    return parse_override(f"v={text}")[1]


def _plain_value(value: Any) -> Any:
    """A dict override's value as load_scene takes it: strings read as --set
    values, numpy scalars as Python numbers, paths as strings; others as given."""
    if isinstance(value, str):
        return _value(value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if type(value).__module__ == "numpy" and hasattr(value, "item"):
        return value.item()  # np.int64(300) -> 300, np.float64(0.5) -> 0.5
    return value


def load_scene(source: str | os.PathLike, overrides: Mapping[str, Any] | list[str] | None = None
               ) -> Scene:
    """A scene from a TOML file or a shipped scene name (``shipped_scenes()``),
    with overrides by dotted key, as ``pycoupling run SCENE --set KEY=VALUE``.

    overrides: a dict such as ``{"fluid.u_star": 0.5, "bed.n_grains": 300}``
    (values of any type: a string is read as a --set value is, so "0.5" is
    0.5 and "sphere" a word; numpy numbers and paths are converted), or a
    list of "key=value" strings, e.g. ``["fluid.u_star=0.5"]``.  Lengths in d,
    times in t0.  Returns a validated ``pycoupling.scene.Scene`` (frozen;
    ``scene.to_dict()`` shows every value).  Raises SceneError (an
    InputError) naming the key, the value and the allowed range.
    """
    from .scene import SceneError
    from .scene import load_scene as load

    if overrides is None or isinstance(overrides, Mapping):
        items = {}
        for key, value in (overrides or {}).items():
            if not isinstance(key, str):
                raise SceneError(f"--set {key!r}: expected a dotted key such as fluid.u_star")
            items[key] = _plain_value(value)
        return load(source, items)
    if isinstance(overrides, (str, bytes)):
        raise SceneError(f"overrides {overrides!r}: expected a dict or a list of key=value "
                         "strings, not one string")
    texts = list(overrides)
    for text in texts:
        if not isinstance(text, str):
            raise SceneError(f"--set {text!r}: expected key=value, e.g. fluid.u_star=0.3")
    return load(source, texts)


# -- one run ---------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Run:
    """A run folder as read back (``read_run``).

    folder: the run folder, as given.
    summary: summary.json as a dict: 'status' ('ok' or 'failed'), 'engine',
      'scene' (the whole scene, overrides applied), 'sim_time' (t0),
      'wall_time_s', 'mean_flux' and 'mean_flux_err' (mean-grain masses per t0
      per d of width, over the second half of the run; None and 'inf' for a
      run too short to measure, as JSON has no NaN or infinity), 'analysis',
      'provenance', and for a failed run 'reason' and 'error_type'.
    timeseries: timeseries.csv as a pandas DataFrame, one row per
      run.output_interval: t (t0), flux, kinetic_energy, rotational_energy,
      collisions, ...; None when the run wrote none (it failed).
    snapshots: the snapshot files snapshots/grains_NNNNNN.vtu in time order
      (empty without run.snapshot_interval); pvd: their ParaView series
      snapshots/grains.pvd, or None.
    bed: the initial bed bed.csv (the ``bed`` of another run starts from the
      same grains), or None.
    """
    folder: Path
    summary: dict = field(repr=False)
    timeseries: pd.DataFrame | None = field(repr=False)
    snapshots: tuple[Path, ...] = field(repr=False)
    pvd: Path | None
    bed: Path | None

    @property
    def status(self) -> str:
        """'ok' (the run is complete) or 'failed'."""
        return self.summary.get("status")

    @property
    def scene(self) -> Scene:
        """The run's scene, from its summary (a continued run's run.duration is
        the whole run's)."""
        from .scene import scene_from_dict
        return scene_from_dict(self.summary["scene"])


def read_run(folder: str | os.PathLike) -> Run:
    """The run in `folder` (written by ``run`` or ``pycoupling run``) as a Run:
    its summary, time series, snapshot paths and bed.  Raises PathError when
    the folder holds no summary.json (no run, or one still running or killed
    before its end)."""
    import pandas as pd

    from .results import BED_FILE, SUMMARY_FILE, TIMESERIES_FILE, read_summary
    from .snapshots import PVD_FILE, SNAPSHOT_DIR

    folder = Path(folder)
    summary = read_summary(folder)
    if summary is None:
        what = "it is not a folder" if not folder.is_dir() else f"no readable {SUMMARY_FILE}"
        raise PathError(f"run folder {str(folder)!r} holds no run: {what}")
    series = folder / TIMESERIES_FILE
    snaps = folder / SNAPSHOT_DIR
    return Run(folder=folder, summary=summary,
               timeseries=pd.read_csv(series) if series.is_file() else None,
               snapshots=tuple(sorted(snaps.glob("grains_*.vtu"))),
               pvd=snaps / PVD_FILE if (snaps / PVD_FILE).is_file() else None,
               bed=folder / BED_FILE if (folder / BED_FILE).is_file() else None)


def _check_engine(engine: Any) -> None:
    from .runner import ENGINES
    from .scene import SceneError
    if not isinstance(engine, str) or engine not in ENGINES:
        raise SceneError(f"engine = {engine!r} is not allowed: one of {', '.join(ENGINES)}")


def _scene(scene: Scene | str | os.PathLike, ranks: int | None) -> Scene:
    """A Scene as given, or loaded by name or path, with liggghts.ranks set."""
    from .scene import Scene
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    return scene if ranks is None else scene.replace(**{"liggghts.ranks": ranks})


def run(scene: Scene | str | os.PathLike, engine: str = "edmd",
        out: str | os.PathLike | None = None, *, bed: str | os.PathLike | None = None,
        ranks: int | None = None, progress: bool = False) -> Run:
    """Run `scene` on `engine` into the folder `out`, as ``pycoupling run``.

    scene: a Scene (``load_scene``), or a shipped scene name or TOML path.
    engine: 'edmd' (event-driven) or 'liggghts'.
    out: the run folder, made if missing; a run in it is replaced (default
      runs/NAME-ENGINE-HASH, relative to the working directory).
    bed: start from this bed CSV (e.g. another run's ``Run.bed``) instead of
      building one; it must fit the scene (box width in d, dimensions).
    ranks: LIGGGHTS MPI ranks (sets liggghts.ranks); None keeps the scene's.
    progress: show progress bars on stderr.
    Runs for scene.run.duration t0.  Returns the finished run (``read_run``).
    Raises InputError before anything is written (bad engine, bed, scene or
    folder), or an EngineError subclass when the run fails (its summary,
    status 'failed', is written: ``read_run(out)``).
    """
    from .runner import run_scene

    _check_engine(engine)
    scene = _scene(scene, ranks)
    if bed is not None and not Path(bed).is_file():
        raise PathError(f"--bed {bed}: no such bed file")
    out = Path(out) if out else Path("runs") / f"{scene.name}-{engine}-{scene.digest()}"
    run_scene(scene, engine, out, progress=progress, bed_file=bed)
    return read_run(out)


def continue_run(scene: Scene | str | os.PathLike, engine: str, folder: str | os.PathLike, *,
                 ranks: int | None = None, progress: bool = False) -> Run:
    """Extend the finished run in `folder` by scene.run.duration more t0 from
    its saved state, as ``pycoupling run SCENE --engine ENGINE --continue
    FOLDER``.

    scene: the run's scene but for run.duration (the time to add, t0) and
      run.wall_time_limit; a Scene, a shipped scene name or a TOML path.
    engine: the run's engine; ranks, progress: as for ``run``.
    Returns the whole run (``read_run``): its time series appended, its
    summary recomputed over the whole run, one entry per part in
    summary['segments'].  Raises StateError (an InputError) before anything
    runs when the folder holds no finished run of that scene and engine or
    its state is missing or corrupted; an EngineError subclass when the
    continuation fails, the run kept as it was.
    """
    from .runner import continue_run as continue_scene

    _check_engine(engine)
    folder = Path(folder)
    continue_scene(_scene(scene, ranks), engine, folder, progress=progress)
    return read_run(folder)


# -- sweeps ----------------------------------------------------------------------
@dataclass(frozen=True)
class Sweep:
    """What ``run_sweep`` did.  Run names are folder names under folder/runs/.

    folder: the sweep folder (absolute); report: its report.md.
    name: the sweep's name.  runs: every planned run.
    skipped: runs finished before this call; ran: runs run now; continued:
      one entry per continuation made now (a run continued twice is there twice).
    failed: failed runs and continuations that fail the sweep (the command
      line's exit status 1); outcomes: failed runs whose failure is a measured
      outcome of their study (accuracy, stability), not a failure of the sweep.
    """
    folder: Path
    report: Path
    name: str
    runs: tuple[str, ...] = field(repr=False)
    skipped: tuple[str, ...] = field(repr=False)
    ran: tuple[str, ...] = field(repr=False)
    continued: tuple[str, ...] = field(repr=False)
    failed: tuple[str, ...]
    outcomes: tuple[str, ...] = field(repr=False)


def run_sweep(sweep_file: str | os.PathLike, out: str | os.PathLike | None = None, *,
              workers: int | None = None, scheduler: str | None = None,
              retry_failed: bool = False, progress: bool = False) -> Sweep:
    """Run (or resume) a sweep and write its report, as ``pycoupling sweep``.

    sweep_file: a sweep TOML file or a shipped sweep name (``shipped_sweeps()``).
    out: the sweep folder (default sweeps/NAME); a rerun skips finished runs.
    workers: cores of the local dask cluster (default: all of this machine's);
    scheduler: the address of an existing dask scheduler instead.
    retry_failed: redo failed runs too (default: keep them, listed in the report).
    progress: show progress bars on stderr.
    plan.json records the equivalent command line.  Returns a Sweep; failed
    runs do not raise (they are in Sweep.failed and the report).  Raises
    SweepError or another InputError before anything runs.  In a script, call
    it under ``if __name__ == "__main__":``: the local cluster's workers are
    new processes, which import the script's main module.
    """
    from .report import write_report as write
    from .sweep import run_sweep as run_spec
    from .sweepfile import load_sweep

    spec = load_sweep(sweep_file)
    out = Path(out) if out else Path("sweeps") / spec.name
    command = shlex.join(["pycoupling", "sweep", str(sweep_file), "--out", str(out)]
                         + (["--scheduler", scheduler] if scheduler else [])
                         + (["--workers", str(workers)] if workers else [])
                         + (["--retry-failed"] if retry_failed else []))
    result = run_spec(spec, out, scheduler=scheduler, workers=workers,
                      retry_failed=retry_failed, progress=progress, command=command)
    report = write(result.out)
    return Sweep(folder=result.out, report=report, name=spec.name,
                 runs=tuple(r.folder_name for r in result.runs),
                 skipped=tuple(result.skipped), ran=tuple(result.ran),
                 continued=tuple(result.continued), failed=tuple(result.real_failures),
                 outcomes=tuple(n for n in result.failed + result.kept_failed
                                if n in result.outcomes))


def write_report(sweep_folder: str | os.PathLike) -> Path:
    """Write the report of a sweep folder again from its plan.json and run
    folders, as ``pycoupling report``: report.md with its tables (CSV) and
    figures (PNG) beside it.  Returns the path of report.md.  Raises
    PathError when the folder is not a sweep folder."""
    from .report import write_report as write
    return write(Path(sweep_folder))


def publish_report(sweep_folder: str | os.PathLike, docs: str | os.PathLike) -> Path:
    """Copy a sweep folder's report (written by ``write_report``) into a
    documentation folder, as ``pycoupling report FOLDER --publish DOCS``:
    DOCS/results/NAME.md, headed by the command, the date and the code's
    commit, with its figures in DOCS/figures/NAME/.  Returns the page's path.
    Raises PathError when either folder is missing or the report is."""
    from .report import publish_report as publish
    return publish(Path(sweep_folder), Path(docs))
