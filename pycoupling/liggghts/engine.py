"""The LIGGGHTS engine: scene + bed -> deck -> the Debian binary -> our files.

``run(scene, bed, out, progress)`` does, in this order:
1. build the deck (pycoupling.liggghts.deck.build_deck; SceneError for what
   LIGGGHTS cannot run);
2. check before starting (RefusedError): the time step against the shortest
   expected contact duration, the box against the grain sizes and the ranks;
3. write in.liggghts and bed.data into the run folder (a continued run: the
   saved state, copied in as resume.restart, instead of bed.data);
4. run the binary under the watchdog (pycoupling.liggghts.launch), screen
   output in screen.txt, LIGGGHTS' log in log.liggghts;
5. read flux.txt (fix ave/time) back into scene units, and convert the
   dumps to our VTK snapshots when run.snapshot_interval > 0: units of d and
   t0, scene x along the flow and y up (LIGGGHTS' z), the frame of the
   event-driven engine's snapshots, with a .pvd time series beside them
   (pycoupling.snapshots).  The engine version in the summary is the one the
   binary printed on its screen output.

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
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..bed import Bed
from ..errors import EngineError, RefusedError
from ..fluid import fluid_velocity
from ..scene import Scene
from ..snapshots import SNAPSHOT_DIR, Snapshot, write_snapshot
from .deck import (DECK_FILE, DUMP_DIR, FINAL_RESTART_FILE, MAX_TIMESTEP_RATIO, RESUME_FILE,
                   SERIES_FILE, Deck, build_deck, check_scene, shortest_contact_s)  # noqa: F401
from .launch import LOG_FILE, SCREEN_FILE, Command, watch_run
from .parse import parse_loop_time, parse_version, read_dump, read_series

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
    if resume is not None:
        shutil.copyfile(resume, out / RESUME_FILE)
    for old in (out / DUMP_DIR).glob("grains*"):  # a previous run's dumps
        old.unlink()
    if deck.snapshot_steps:
        (out / DUMP_DIR).mkdir(exist_ok=True)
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
                            ke_limit_j=ke_limit * deck.units.energy_j, on_row=on_row)
    finally:
        if bar is not None:
            bar.close()
    series = _series(out, deck)
    loop = parse_loop_time(outcome.screen)
    if loop is None or loop["steps"] != deck.steps:
        raise EngineError("LIGGGHTS ended without finishing its run (no matching 'Loop time' "
                          "line)", out, outcome.screen.strip().splitlines()[-1]
                          if outcome.screen.strip() else None)
    n_snap = _snapshots(out, deck) if deck.snapshot_steps else 0
    if state is not None:
        if not (out / FINAL_RESTART_FILE).exists():
            raise EngineError(f"LIGGGHTS wrote no {FINAL_RESTART_FILE} (write_restart)", out)
        os.replace(out / FINAL_RESTART_FILE, state)
    if resume is not None:
        (out / RESUME_FILE).unlink(missing_ok=True)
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
    }
    extra.update(deck.meta)
    return series, extra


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
