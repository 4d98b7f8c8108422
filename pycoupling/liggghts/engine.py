"""The LIGGGHTS engine: scene + bed -> deck -> the Debian binary -> our files.

``run(scene, bed, out, progress)`` does, in this order:
1. build the deck (pycoupling.liggghts.deck.build_deck; SceneError for what
   LIGGGHTS cannot run);
2. check before starting (RefusedError): the time step against the shortest
   expected contact duration, the box against the grain sizes and the ranks;
3. write in.liggghts and bed.data into the run folder (a continued run: the
   saved state, copied in as resume.restart, instead of bed.data);
4. run the binary under the watchdog (pycoupling.liggghts.launch), screen
   output in screen.txt, LIGGGHTS' log in log.liggghts; or, with fluid
   feedback (liggghts.interface), the same deck through LIGGGHTS' shared
   library in a child process under the same watchdog
   (pycoupling.liggghts.coupled), which gives the grains the drag of the
   fluid column between chunks and writes the fluid's series and state;
5. read flux.txt (fix ave/time) back into scene units, and convert the
   dumps to our VTK snapshots when run.snapshot_interval > 0: units of d and
   t0, scene x along the flow and y up (LIGGGHTS' z), the frame of the
   event-driven engine's snapshots, with a .pvd time series beside them
   (pycoupling.snapshots).  The engine version in the summary is the one the
   binary printed on its screen output.  With feedback the fluid's columns
   join the series and its summary is edmd's (``_fluid_results``); the saved
   state is then one file that bundles the restart file and the fluid state
   (``bundle_state``).

A 3D scene (box.dimensions = 3) runs the same way: its deck has the span as
LIGGGHTS y (pycoupling.liggghts.deck), its initial velocities are
(v_x, v_y, v_z), and its snapshots are 3D (``snapshot_from_dump``).

Time series columns (MODEL.md units): t (t0); flux = (1/L) sum (m_i/m) v_x,i
(in 3D divided by L D: per d of span) over mobile grains, m the sphere of
the mean diameter; kinetic_energy and
rotational_energy of mobile grains (m g d); collisions = the number of
contacts at the output time (compute contact/atom summed over all grains,
halved), not the number of new contacts in the interval; step (LIGGGHTS
step).  Values are instantaneous at the output times, with the six
significant digits of fix ave/time.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from ..bed import Bed
from .. import fluid_column as fc
from ..errors import EngineError, RefusedError, StateError
from ..fluid import fluid_velocity
from ..scene import Scene
from ..snapshots import SNAPSHOT_DIR, Snapshot, write_snapshot
from .deck import (DECK_FILE, DUMP_DIR, FINAL_RESTART_FILE, MAX_TIMESTEP_RATIO, RESUME_FILE,
                   SERIES_FILE, Deck, build_deck, check_scene, chunk_steps, interface,  # noqa: F401
                   shortest_contact_s)
from .coupled import FLUID_SERIES_FILE, FLUID_STATE_FILE, PLAN_FILE, write_plan
from .launch import LOG_FILE, SCREEN_FILE, Command, LibraryCommand, chunk_filter, watch_run
from .parse import parse_loop_time, parse_version, read_dump, read_series

#: a continued run with fluid feedback reads the saved fluid state under this name
RESUME_FLUID_FILE = "resume_fluid.npz"
#: the scenes' box.dimensions this engine runs (pycoupling.runner.check_dimensions,
#: which also calls check_scene: what the deck cannot run, refused before anything runs)
DIMENSIONS = (2, 3)
#: a mobile grain faster than this many sqrt(g d), plus twice the fastest
#: fluid, is taken as a numerical blow-up (kinetic-energy check of the watchdog)
BLOWUP_SPEED = 20.0


def preflight(scene: Scene, bed: Bed, deck: Deck, out: Path) -> None:
    """Refuse a run that cannot work, before it starts (RefusedError); the
    time-step check only with liggghts.timestep_check (the default)."""
    shortest = shortest_contact_s(scene, bed, deck.contact)
    if scene.liggghts.timestep_check and deck.dt_s > MAX_TIMESTEP_RATIO * shortest:
        raise RefusedError(
            f"time step too large: dt = {deck.dt_s:.3g} s is {deck.dt_s / shortest:.3g} of the "
            f"shortest expected contact ({shortest:.3g} s: the smallest grains at "
            f"{10:g} x contact_velocity); allowed is at most {MAX_TIMESTEP_RATIO:.3g}: "
            "lower liggghts.timestep_fraction or raise liggghts.t_contact", out)
    if bed.n_mobile == 0:
        raise RefusedError("the bed has no mobile grains", out)
    d_max = float(np.max(bed.diameter))
    cutoff = d_max + scene.liggghts.skin
    per_rank = bed.width / scene.liggghts.ranks
    if per_rank < 2.0 * cutoff:
        raise RefusedError(
            f"box too small: {bed.width:g} d over {scene.liggghts.ranks} ranks leaves "
            f"{per_rank:.3g} d per rank; needed are at least 2 (largest diameter + skin) = "
            f"{2 * cutoff:.3g} d: use fewer ranks or a wider box", out)


def blowup_limit(scene: Scene, bed: Bed, velocities: np.ndarray | None = None) -> float:
    """Kinetic energy per mobile grain (m g d) above which a run has blown up."""
    fl = scene.fluid
    u_max = 0.0
    if fl.profile != "none":
        u_max = float(fluid_velocity(np.array([fl.delta, 1e4]), fl).max())
    v0 = 0.0 if velocities is None else float(np.abs(np.asarray(velocities)).max(initial=0.0))
    v = BLOWUP_SPEED + 2.0 * u_max + 2.0 * v0
    return 0.5 * float(np.max(bed.diameter)) ** 3 * v * v


def run(scene: Scene, bed: Bed, out: Path, progress: bool = False,
        resume: Path | None = None, state: Path | None = None,
        velocities: np.ndarray | None = None,
        surface: float | None = None) -> tuple[pd.DataFrame, dict]:
    """Run `scene` from `bed` in folder `out`; see the module docstring.

    resume: continue from the LIGGGHTS restart file saved by an earlier run of
    the same scene from the same bed (``state``), for run.duration more; the
    series then holds the rows from the saved time on (its first row is the
    saved state's), sim_time and the step count run from t = 0.  state: save
    the final state there (a restart file).
    velocities: optional initial (v_x, v_y) of every grain in sqrt(g d);
    surface: optional bed surface y_s in d instead of the bed's measured one
    (both for tests).  Returns the time series and the summary entries.
    """
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    deck = build_deck(scene, bed, velocities, surface, resume=resume is not None,
                      save_state=state is not None)
    preflight(scene, bed, deck, out)
    for name, text in deck.files.items():
        (out / name).write_text(text)
    (out / FINAL_RESTART_FILE).unlink(missing_ok=True)
    library = interface(scene) == "library"
    feedback = scene.fluid.feedback != "none"
    for old in (FLUID_SERIES_FILE, FLUID_STATE_FILE, RESUME_FLUID_FILE):
        (out / old).unlink(missing_ok=True)
    if resume is not None:
        if feedback:
            unbundle_state(resume, out / RESUME_FILE, out / RESUME_FLUID_FILE)
        else:
            shutil.copyfile(resume, out / RESUME_FILE)
    for old in (out / DUMP_DIR).glob("grains*"):  # a previous run's dumps
        old.unlink()
    if deck.snapshot_steps:
        (out / DUMP_DIR).mkdir(exist_ok=True)
    if library:
        write_plan(out, {"scene": scene.to_dict(), "library": scene.liggghts.library,
                         "deck": DECK_FILE, "log": LOG_FILE, "chunk": chunk_steps(scene, deck),
                         "steps": deck.steps, "output_steps": deck.output_steps,
                         "dt_s": deck.dt_s, "width": bed.width, "surface": deck.surface,
                         "resume_fluid": RESUME_FLUID_FILE if resume is not None and feedback
                         else None})
        command = LibraryCommand()
    else:
        command = Command.from_scene(scene)
    ke_limit = blowup_limit(scene, bed, velocities)
    bar = None
    on_row = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=deck.steps, unit="step", desc=f"liggghts {scene.name}")

        def on_row(row: dict) -> None:
            bar.update(int(row["Step"]) - bar.n)
    try:
        outcome = watch_run(command, DECK_FILE, out, scene.run.wall_time_limit,
                            n_atoms=deck.n_atoms, n_mobile=deck.n_mobile,
                            ke_limit_j=ke_limit * deck.units.energy_j, on_row=on_row,
                            keep=chunk_filter(deck.thermo_steps) if library else None)
    finally:
        if bar is not None:
            bar.close()
    series = _series(out, deck)
    loop = library_loop(outcome.screen) if library else parse_loop_time(outcome.screen)
    if loop is None or loop["steps"] != deck.steps:
        raise EngineError("LIGGGHTS ended without finishing its run (no matching "
                          f"{'driver' if library else 'Loop time'} line)", out,
                          outcome.screen.strip().splitlines()[-1]
                          if outcome.screen.strip() else None)
    fluid_extra = {}
    if feedback:
        series, fluid_extra = _fluid_results(scene, bed, out, series)
    n_snap = _snapshots(out, deck) if deck.snapshot_steps else 0
    if state is not None:
        if not (out / FINAL_RESTART_FILE).exists():
            raise EngineError(f"LIGGGHTS wrote no {FINAL_RESTART_FILE} (write_restart)", out)
        if feedback:
            bundle_state(out / FINAL_RESTART_FILE, out / FLUID_STATE_FILE, state)
            (out / FINAL_RESTART_FILE).unlink()
        else:
            os.replace(out / FINAL_RESTART_FILE, state)
    if resume is not None:
        (out / RESUME_FILE).unlink(missing_ok=True)
        (out / RESUME_FLUID_FILE).unlink(missing_ok=True)
    wall = time.perf_counter() - start
    loop_s = loop["loop_time_s"]
    steps = deck.steps
    total_steps = int(series["step"].iloc[-1])  # from t = 0, a continued run's earlier parts too
    extra = {
        "engine_version": parse_version(outcome.screen),
        "command": command.argv(DECK_FILE), "ranks": scene.liggghts.ranks,
        "sim_time": total_steps * deck.dt_s / deck.units.time_s,
        "events": {"steps": total_steps, "atoms": deck.n_atoms},
        "events_per_second": steps / loop_s if loop_s > 0 else math.inf,
        "particle_steps_per_second": steps * deck.n_atoms / loop_s if loop_s > 0 else math.inf,
        "particle_steps_note": "all atoms, frozen bottom grains included, per second of "
                               "LIGGGHTS 'Loop time'",
        "loop_time_s": loop_s, "engine_wall_time_s": wall, "overhead_s": wall - loop_s,
        "overhead_fraction": (wall - loop_s) / wall if wall > 0 else 0.0,
        "kinetic_energy_limit": ke_limit, "snapshots": n_snap,
        "files": {"deck": DECK_FILE, "data": "bed.data", "screen": SCREEN_FILE,
                  "log": LOG_FILE, "series": SERIES_FILE},
        "collisions_column": "number of contacts at the output time (not new contacts)",
        "interface": "library" if library else "binary",
    }
    if library:
        extra["library"] = scene.liggghts.library
        extra["fluid_code_wall_s"] = loop["fluid_code_s"]
        extra["chunk_steps"] = chunk_steps(scene, deck)
        extra["files"]["plan"] = PLAN_FILE
    extra.update(fluid_extra)
    extra.update(deck.meta)
    return series, extra


def bundle_state(restart: Path, fluid: Path, state: Path) -> None:
    """The saved state of a run with fluid feedback, in one file (the runner
    records one state file per run): an .npz of the restart file's bytes and
    the fluid state's arrays (pycoupling.liggghts.coupled), written atomically."""
    state = Path(state)
    with np.load(fluid) as data:
        arrays = {k: data[k] for k in data.files}
    raw = np.frombuffer(Path(restart).read_bytes(), np.uint8)
    tmp = state.with_name(f".{state.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.savez(f, restart=raw, **{f"fluid_{k}": v for k, v in arrays.items()})
    os.replace(tmp, state)


def unbundle_state(state: Path, restart: Path, fluid: Path) -> None:
    """``bundle_state`` undone: the restart file and the fluid state's file."""
    try:
        with np.load(state) as data:
            Path(restart).write_bytes(data["restart"].tobytes())
            arrays = {k[len("fluid_"):]: data[k] for k in data.files if k.startswith("fluid_")}
    except (OSError, ValueError, KeyError) as exc:
        raise StateError(f"{state}: not a saved LIGGGHTS state with fluid feedback "
                         f"({type(exc).__name__}: {exc})") from None
    with open(fluid, "wb") as f:
        np.savez(f, **arrays)


def library_loop(screen: str) -> dict | None:
    """The steps, the summed loop time and the fluid code's time from the
    driver's last line (pycoupling.liggghts.coupled.DONE_LINE), or None."""
    pattern = re.compile(r"pycoupling: ran (\d+) steps in (\d+) chunks, "
                         r"loop time (\S+) s, fluid code (\S+) s")
    found = None
    for line in screen.splitlines():
        m = pattern.match(line.strip())
        if m:
            found = {"steps": int(m.group(1)), "chunks": int(m.group(2)),
                     "loop_time_s": float(m.group(3)), "fluid_code_s": float(m.group(4))}
    return found


def _fluid_results(scene: Scene, bed: Bed, out: Path, series: pd.DataFrame
                   ) -> tuple[pd.DataFrame, dict]:
    """The series with the fluid's columns (the driver's fluid.txt, a row per
    output step) and the summary's fluid_feedback (fluid_column.summary of
    the final fluid state), as edmd's."""
    path = out / FLUID_SERIES_FILE
    if not path.exists() or not (out / FLUID_STATE_FILE).exists():
        raise EngineError(f"the coupled run wrote no {FLUID_SERIES_FILE} or {FLUID_STATE_FILE}",
                          out)
    fluid = pd.read_csv(path, sep=" ")
    if len(fluid) != len(series) or not np.allclose(fluid["t"], series["t"], atol=1e-9):
        raise EngineError(f"{FLUID_SERIES_FILE} has {len(fluid)} rows at other times than the "
                          f"{len(series)} of {SERIES_FILE}", out)
    series = series.copy()
    for name in fluid.columns[1:]:
        series[name] = fluid[name].to_numpy()
    col = fc.column_for(scene, bed.width)
    with np.load(out / FLUID_STATE_FILE) as data:
        a = SimpleNamespace(**{k: data[k].copy() for k in fc.WINDOW_ARRAYS})
        surface = float(data["bed_surface"])
    stress = fc.window_stress(col, a, scene.fluid.dt_fluid)
    return series, {"fluid_feedback": fc.summary(scene, col, a, stress, scene.fluid.dt_fluid,
                                                 surface),
                    "bed_surface_height": surface}


def engine_version(out: Path) -> str | None:
    """The LIGGGHTS version that the run in folder `out` printed on its screen
    output (screen.txt), or None before it started."""
    try:
        return parse_version((Path(out) / SCREEN_FILE).read_text(errors="replace"))
    except OSError:
        return None


def _series(out: Path, deck: Deck) -> pd.DataFrame:
    path = out / SERIES_FILE
    if not path.exists():
        raise EngineError(f"LIGGGHTS wrote no {SERIES_FILE}", out)
    raw = read_series(path)
    expected = deck.steps // deck.output_steps + 1
    if len(raw) != expected:
        raise EngineError(f"{SERIES_FILE} has {len(raw)} rows, expected {expected}", out)
    frame = pd.DataFrame({
        "t": raw["step"].to_numpy() * deck.dt_s / deck.units.time_s,
        "flux": raw["flux"].to_numpy(float),
        "kinetic_energy": raw["kinetic_energy"].to_numpy(float),
        "rotational_energy": raw["rotational_energy"].to_numpy(float),
        "collisions": raw["contacts"].to_numpy(float),
        "step": raw["step"].to_numpy(int),
    })
    return frame


def snapshot_from_dump(frame: pd.DataFrame, t: float, deck: Deck) -> Snapshot:
    """A LIGGGHTS dump (SI, x-z plane) as our 2D snapshot (units of d, t0).
    The 2D spin is about z_2D = x_L cross z_L = -y_L, so omega = -omegay.

    A 3D dump (an omegax column) becomes a 3D snapshot in the scene's frame:
    (x, y, z) = (x_L, z_L, y_L), the same for velocities.  That swap P of two
    axes is a reflection (det P = -1), and an angular velocity is a
    pseudovector, P (a x b) = -(P a) x (P b), so the spin is
    omega = -(omegax_L, omegaz_L, omegay_L); its z part is the 2D rule's."""
    u = deck.units
    frame = frame.sort_values("id")
    if "omegax" in frame:
        length, speed, rate = u.length_m, u.velocity_m_s, u.time_s
        col = {k: frame[k].to_numpy() for k in frame.columns}
        spin = -np.column_stack([col["omegax"], col["omegaz"], col["omegay"]]) * rate
        return Snapshot(t, col["x"] / length, col["z"] / length, col["vx"] / speed,
                        col["vz"] / speed, spin, 2.0 * col["radius"] / length,
                        col["type"] == 2, z=col["y"] / length, vz=col["vy"] / speed)
    return Snapshot(t, frame["x"].to_numpy() / u.length_m, frame["z"].to_numpy() / u.length_m,
                    frame["vx"].to_numpy() / u.velocity_m_s, frame["vz"].to_numpy() / u.velocity_m_s,
                    -frame["omegay"].to_numpy() * u.time_s,
                    2.0 * frame["radius"].to_numpy() / u.length_m,
                    frame["type"].to_numpy() == 2)


def _snapshots(out: Path, deck: Deck) -> int:
    dumps = []
    for path in (out / DUMP_DIR).glob("grains.*.txt"):
        step, frame = read_dump(path)
        dumps.append((step, frame))
    dumps.sort(key=lambda item: item[0])
    folder = out / SNAPSHOT_DIR
    for index, (step, frame) in enumerate(dumps):  # index 0 starts the series afresh
        write_snapshot(folder, index, snapshot_from_dump(frame, step * deck.dt_s / deck.units.time_s,
                                                         deck))
    return len(dumps)
