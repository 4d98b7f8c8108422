"""Binary impacts of two mean grains in either engine (``pycoupling collide``).

Each impact shoots grain i at grain j, both of the mean diameter d (j mobile,
or fixed), whatever the scene's size distribution, without fluid or gravity,
with no spin before, and measures the normal and
tangential restitution e_n and beta (definitions in analysis.impacts).
Geometry, in scene units: at first contact n = (1, 0) points from j to i
and t = (0, 1); the relative velocity before is
    g = |g| (-cos psi, sin psi),   tan psi = |g_t| / |g_n|,
shared equally by the two grains (centre-of-mass frame) or carried by i
alone against a fixed grain.  `speed` is |g|.

- edmd: one two-grain ``pycoupling.edmd.engine.Simulation`` per impact, run
  through its event loop until after the one collision; contact_time and
  max_overlap are 0 (hard grains).  edmd.match applies (pycoupling.matching).
- liggghts: all impacts in one LIGGGHTS run (``build_impact_deck``: pairs
  spaced along x further apart than any grain travels during the run; each
  pair closes its gap half a step after step CONTACT_STEP), dumped every step
  at full precision; contact start and
  end are the zero crossings of the overlap, interpolated linearly between
  steps.  An impact whose contact has not ended by the end of the run has
  contact_ended = False and no e_n, beta (NaN).  The run lasts RUN_MARGIN times
  the longest expected contact (pycoupling.liggghts.units).

``collide`` checks all input first (ImpactInputError, SceneError), then runs
the engine and writes its files (see its docstring).  The matched
parameters (``--fit``): ``fit_forward`` (Walton's rule closest to LIGGGHTS)
and ``fit_reverse`` (LIGGGHTS' settings closest to Walton's rule), written
by ``match_text`` in the format that pycoupling.matching reads.
"""
from __future__ import annotations

import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from analysis.impacts import contact_velocities, impact_chart, restitution_coefficients
from .bed import Bed
from .errors import EngineError, InputError
from .results import write_atomic, write_json
from .scene import Scene

if TYPE_CHECKING:
    from .liggghts.units import Contact, Units

ENGINES = ("edmd", "liggghts")
TARGETS = ("grain", "fixed")
DEFAULT_SPEEDS = (0.1, 1.0, 10.0)
#: denser where Walton's rule turns from sticking to sliding (tan psi about 2 to 3)
DEFAULT_TAN_PSI = (0.0, 0.1, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75,
                   3.0, 3.5, 4.0, 5.0, 6.0, 8.0, 10.0, 12.5, 15.0, 17.5, 20.0)
#: LIGGGHTS runs last this many times the longest expected contact
RUN_MARGIN = 3.0
#: the step after which every LIGGGHTS pair touches (half a step later)
CONTACT_STEP = 2
#: relative travel, in d, of an event-driven pair before it touches
EDMD_APPROACH = 0.25
#: box width (d) of the two-grain event-driven runs
EDMD_BOX = 10.0
CSV_FILE = "collisions.csv"
CHART_FILE = "collisions.png"
SUMMARY_FILE = "summary.json"
LIGGGHTS_DIR = "liggghts"
#: the columns that the chart needs from a --compare table
CHART_COLUMNS = ("engine", "target", "speed", "tan_psi", "e_n", "beta", "contact_ended")
DUMP_FILE = "impacts.dump"
COLUMNS = ["engine", "target", "speed", "tan_psi", "psi_deg", "g_n", "g_t", "g_n_after",
           "g_t_after", "e_n", "beta", "e_n_exit", "contact_time", "max_overlap",
           "contact_ended", "normal_rotation", "spin_after", "q"]


class ImpactInputError(InputError):
    """An impact parameter (engine, speed, angle, option) is not allowed."""


@dataclass(frozen=True)
class Impact:
    """target: 'grain' or 'fixed'; speed: |g| before, in sqrt(g d);
    tan_psi: |g_t| / |g_n| before (psi in [0, 90) degrees)."""
    target: str
    speed: float
    tan_psi: float

    @property
    def psi(self) -> float:
        return math.atan(self.tan_psi)

    @property
    def g_n(self) -> float:
        return -self.speed * math.cos(self.psi)

    @property
    def g_t(self) -> float:
        return self.speed * math.sin(self.psi)

    def velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """(v_i, v_j) before, in the scene's (x, y): n = (1, 0), t = (0, 1)."""
        g = np.array([self.g_n, self.g_t])
        if self.target == "fixed":
            return g, np.zeros(2)
        return 0.5 * g, -0.5 * g  # two mean grains of equal mass: centre-of-mass frame


def impact_series(speeds=DEFAULT_SPEEDS, tan_psi=DEFAULT_TAN_PSI,
                  targets=TARGETS) -> list[Impact]:
    """Every (target, speed, tan psi) combination, checked: speeds finite
    and > 0, psi in [0, 90) degrees (tan psi finite and >= 0)."""
    speeds, tan_psi, targets = list(speeds), list(tan_psi), list(targets)
    if not speeds or not tan_psi or not targets:
        raise ImpactInputError("speeds, tan psi and targets must each have at least one value")
    for s in speeds:
        if not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0):
            raise ImpactInputError(f"impact speed = {s!r} is not allowed: a finite number > 0 "
                                   "(in sqrt(g d))")
    for tp in tan_psi:
        if not (isinstance(tp, (int, float)) and math.isfinite(tp) and tp >= 0):
            deg = math.degrees(math.atan(tp)) if isinstance(tp, (int, float)) and \
                not math.isnan(tp) else tp
            raise ImpactInputError(f"tan psi = {tp!r} (psi = {deg} degrees) is not allowed: "
                                   "psi must lie in [0, 90) degrees, i.e. tan psi a finite "
                                   "number >= 0")
    for t in targets:
        if t not in TARGETS:
            raise ImpactInputError(f"target = {t!r} is not allowed: one of "
                                   + ", ".join(TARGETS))
    return [Impact(t, float(s), float(tp)) for t in targets for s in speeds for tp in tan_psi]


def _row(engine: str, imp: Impact, dv: np.ndarray, w_i: float, w_j: float, q: float,
         contact_time: float, max_overlap: float, ended: bool, rotation: float) -> dict:
    """One impact's table row.  e_n and beta are on the impact normal n = (1, 0)
    (what Walton's rule maps); e_n_exit is -g_n'/g_n with g_n' on the line of
    centres at the end of the contact, turned by `rotation` from n (soft
    grains slide past each other by about g_t t_contact while in contact)."""
    g_n2, g_t2 = contact_velocities(dv[0], dv[1], w_i, w_j, 0.5, 0.5, 1.0, 0.0)
    exit_n = dv[0] * math.cos(rotation) + dv[1] * math.sin(rotation) if ended else math.nan
    if not ended:
        g_n2 = g_t2 = w_i = math.nan
    e_n, beta = restitution_coefficients(imp.g_n, imp.g_t, g_n2, g_t2, imp.tan_psi)
    return {"engine": engine, "target": imp.target, "speed": imp.speed, "tan_psi": imp.tan_psi,
            "psi_deg": math.degrees(imp.psi), "g_n": imp.g_n, "g_t": imp.g_t,
            "g_n_after": float(g_n2), "g_t_after": float(g_t2), "e_n": float(e_n),
            "beta": float(beta), "e_n_exit": float(-exit_n / imp.g_n),
            "contact_time": contact_time, "max_overlap": max_overlap,
            "contact_ended": bool(ended), "normal_rotation": rotation, "spin_after": float(w_i),
            "q": q}


# -- event-driven engine -------------------------------------------------------------
def edmd_impact_scene(scene: Scene) -> Scene:
    """The scene's grains (and edmd.match) in a box without fluid, gravity,
    lid or sleeping grains, and without the elastic floor: an impact measures
    the collision rule itself, which the floor (a shortcut of bed runs) would
    replace at grazing angles (normal speed below edmd.elastic_speed)."""
    from .matching import apply_match
    scene = apply_match(scene)
    return scene.replace(**{"fluid.profile": "none", "box.gravity": 0.0, "box.lid": None,
                            "box.periodic_y": False, "box.width": EDMD_BOX,
                            "bed.method": "deposition", "edmd.sleep": False,
                            "edmd.elastic_speed": 0.0})


def edmd_impacts(scene: Scene, impacts: list[Impact]) -> pd.DataFrame:
    """Each impact as a two-grain Simulation (module docstring)."""
    from .edmd.engine import Simulation

    run_scene = edmd_impact_scene(scene)
    q = run_scene.grains.inertia_factor
    centre = np.array([0.5 * EDMD_BOX, 5.0])
    n = np.array([1.0, 0.0])
    rows = []
    for imp in impacts:
        v_i, v_j = imp.velocities()
        t_hit = EDMD_APPROACH / imp.speed
        r_i = centre + n - v_i * t_hit
        r_j = centre - v_j * t_hit
        bed = Bed(np.array([r_i[0], r_j[0]]), np.array([r_i[1], r_j[1]]), np.ones(2),
                  np.array([False, imp.target == "fixed"]), EDMD_BOX)
        sim = Simulation(run_scene, bed, velocities=(np.array([v_i[0], v_j[0]]),
                                                     np.array([v_i[1], v_j[1]])))
        sim.run_until(2.0 * t_hit)
        events = sim.events
        if events["pair"] + events["fixed"] != 1:
            raise EngineError(f"the event-driven impact {imp} had {events['pair']} pair and "
                              f"{events['fixed']} fixed-grain collisions, expected one")
        _, _, _, vx, vy, _ = sim.state()
        w = sim.spin
        dv = np.array([vx[0] - vx[1], vy[0] - vy[1]])
        rows.append(_row("edmd", imp, dv, w[0], w[1], q, 0.0, 0.0, True, 0.0))
    return pd.DataFrame(rows, columns=COLUMNS)


# -- LIGGGHTS ----------------------------------------------------------------------------
def _num(x: float) -> str:
    return repr(float(x))


@dataclass(frozen=True)
class ImpactDeck:
    """The texts of the impacts' LIGGGHTS run and the numbers they came from:
    files (name -> text); dt_s; steps; spacing (d between pairs along x);
    t_contact_start (t0, when every pair closes its gap); ids (n_impacts, 2)
    of grains i and j; meta for summary.json."""
    files: dict[str, str]
    dt_s: float
    steps: int
    spacing: float
    t_contact_start: float
    ids: np.ndarray
    n_atoms: int
    units: "Units"
    contact: "Contact"
    meta: dict = field(default_factory=dict)


def check_liggghts_impacts(scene: Scene, impacts: list[Impact]) -> None:
    """Refuse impacts faster than the scene's time step resolves (the rule of
    pycoupling.liggghts.deck: dt <= MAX_TIMESTEP_RATIO times the shortest
    contact, here the fastest head-on pair)."""
    from .liggghts.deck import MAX_TIMESTEP_RATIO
    from .liggghts.units import calibrate_contact, scene_units

    units = scene_units(scene)
    contact = calibrate_contact(scene, units)
    dt = scene.liggghts.timestep_fraction * contact.t_contact_s
    fastest = max(abs(imp.g_n) for imp in impacts)
    shortest = contact.duration_s(1.0, False, fastest * units.velocity_m_s)
    if dt > MAX_TIMESTEP_RATIO * shortest:
        raise ImpactInputError(
            f"impact speed = {fastest:g} sqrt(g d) (normal) is too fast for the scene's time "
            f"step: dt = {dt:.3g} s is {dt / shortest:.3g} of its contact ({shortest:.3g} s), "
            f"allowed is at most {MAX_TIMESTEP_RATIO:.3g}; lower liggghts.timestep_fraction "
            "or the speeds")


def build_impact_deck(scene: Scene, impacts: list[Impact]) -> ImpactDeck:
    """The deck (liggghts_inputs/impact.in) and data file of all `impacts`;
    pure: nothing is written or run.  The contact block is the bed runs'
    (liggghts_inputs/contact_MODEL.in with the calibration of
    pycoupling.liggghts.units); dt = timestep_fraction * t_contact as there."""
    from .liggghts.deck import modulus_flag, template
    from .liggghts.units import calibrate_contact, scene_units

    units = scene_units(scene)
    contact = calibrate_contact(scene, units)
    dt = scene.liggghts.timestep_fraction * contact.t_contact_s
    t_start_s = (CONTACT_STEP + 0.5) * dt
    longest = max(contact.duration_s(1.0, imp.target == "fixed",
                                     max(abs(imp.g_n), 1e-9) * units.velocity_m_s)
                  for imp in impacts)
    steps = int(math.ceil((t_start_s + RUN_MARGIN * longest) / dt))
    t_run = steps * dt / units.time_s
    t_start = t_start_s / units.time_s
    v_max = max(imp.speed for imp in impacts)
    # no grain travels further than v_max t_run along x: pairs never meet
    spacing = float(math.ceil(3.0 + 2.0 * v_max * t_run))
    d = units.length_m
    half_y = 0.75  # d: walls the slab never reaches (as in the bed runs)
    atoms, velocities = [], []
    ids = np.zeros((len(impacts), 2), int)
    n = np.array([1.0, 0.0])
    for k, imp in enumerate(impacts):
        v_i, v_j = imp.velocities()
        centre = np.array([k * spacing, 0.0])
        r_i = centre + n - v_i * t_start
        r_j = centre - v_j * t_start
        i_id, j_id = 2 * k + 1, 2 * k + 2
        ids[k] = (i_id, j_id)
        atoms.append((i_id, 1, r_i))
        atoms.append((j_id, 2 if imp.target == "fixed" else 1, r_j))
        velocities.append((i_id, v_i))
        velocities.append((j_id, v_j))
    xs = np.array([a[2][0] for a in atoms])
    zs = np.array([a[2][1] for a in atoms])
    z_extent = 2.0 + v_max * t_run
    lines = ["LIGGGHTS data file of binary impacts written by pycoupling (SI units)", "",
             f"{len(atoms)} atoms", "2 atom types", "",
             f"{_num((xs.min() - 1.0) * d)} {_num((xs.max() + 1.0) * d)} xlo xhi",
             f"{_num(-half_y * d)} {_num(half_y * d)} ylo yhi",
             f"{_num((zs.min() - z_extent) * d)} {_num((zs.max() + z_extent) * d)} zlo zhi",
             "", "Atoms", ""]
    for atom_id, kind, r in atoms:
        lines.append(f"{atom_id} {kind} {_num(d)} {_num(units.density)} {_num(r[0] * d)} 0.0 "
                     f"{_num(r[1] * d)}")
    lines += ["", "Velocities", ""]
    for atom_id, v in velocities:
        vs = v * units.velocity_m_s
        lines.append(f"{atom_id} {_num(vs[0])} 0.0 {_num(vs[1])} 0.0 0.0 0.0")
    data = "\n".join(lines) + "\n"

    block = template(f"contact_{contact.model}.in").substitute(
        youngs_modulus=f"{contact.youngs_modulus:.10g}", poisson_ratio=_num(contact.poisson_ratio),
        restitution=_num(contact.restitution_input), friction=_num(contact.friction),
        characteristic_velocity=_num(contact.characteristic_velocity_m_s))
    block = modulus_flag(contact.youngs_modulus) + block
    deck = template("impact.in").substitute(
        scene_name=scene.name, d=_num(d), density=_num(units.density), t0=_num(units.time_s),
        v0=_num(units.velocity_m_s), n_impacts=len(impacts), spacing=f"{spacing:g}",
        contact_step=CONTACT_STEP, data_file="impacts.data", skin=_num(scene.liggghts.skin * d),
        contact_model=contact.model, contact_block=block.rstrip("\n"), dt=_num(dt),
        dump_steps=1, dump_file=DUMP_FILE, thermo_steps=max(1, steps // 10), steps=steps)
    meta = {"timestep_s": dt, "steps": steps, "t_contact_s": contact.t_contact_s,
            "timestep_over_t_contact": dt / contact.t_contact_s,
            "youngs_modulus_pa": contact.youngs_modulus,
            "restitution_input": contact.restitution_input, "friction": contact.friction,
            "poisson_ratio": contact.poisson_ratio, "contact_model": contact.model,
            "contact_velocity_m_s": contact.characteristic_velocity_m_s,
            "run_time_t0": t_run, "pair_spacing_d": spacing, "si_units": units.as_dict(),
            "q": 0.4, "grains": "spheres (q = 2/5), whatever grains.mass_model says"}
    return ImpactDeck({"in.impacts": deck, "impacts.data": data}, dt, steps, spacing, t_start,
                      ids, len(atoms), units, contact, meta)


def read_impact_dump(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A dump custom file of many steps with the same atoms, sorted by id:
    (steps, {column: array (n_steps, n_atoms)}).  Pure; columns as dumped."""
    text = Path(path).read_text()
    blocks = text.split("ITEM: TIMESTEP\n")[1:]
    if not blocks:
        raise ValueError(f"{path}: no 'ITEM: TIMESTEP' in the file: not a dump")
    steps, tables, names = [], [], None
    for block in blocks:
        lines = block.splitlines()
        steps.append(int(lines[0]))
        k = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
        names = lines[k].split()[2:]
        tables.append(np.loadtxt(io.StringIO("\n".join(lines[k + 1:])), ndmin=2))
    shapes = {t.shape for t in tables}
    if len(shapes) != 1:
        raise ValueError(f"{path}: the number of atoms changes between steps ({shapes})")
    stack = np.stack(tables)
    return np.array(steps), {name: stack[:, :, c] for c, name in enumerate(names)}


def _crossing(t: np.ndarray, overlap: np.ndarray, k: int) -> float:
    """Time where the overlap crosses zero between samples k-1 and k (linear)."""
    o0, o1 = overlap[k - 1], overlap[k]
    return float(t[k - 1] + (t[k] - t[k - 1]) * o0 / (o0 - o1))


def measure_liggghts_impacts(deck: ImpactDeck, impacts: list[Impact], steps: np.ndarray,
                             columns: dict[str, np.ndarray]) -> pd.DataFrame:
    """The impacts' table from the dumped steps (read_impact_dump); pure."""
    u = deck.units
    ids = np.rint(columns["id"][0]).astype(int)
    index = {atom_id: c for c, atom_id in enumerate(ids)}
    t = steps * deck.dt_s / u.time_s
    x = columns["x"] / u.length_m
    z = columns["z"] / u.length_m
    vx = columns["vx"] / u.velocity_m_s
    vz = columns["vz"] / u.velocity_m_s
    w = -columns["omegay"] * u.time_s  # the 2D spin about x cross y (scene) = -y (LIGGGHTS)
    rows = []
    for k, imp in enumerate(impacts):
        i, j = index[deck.ids[k, 0]], index[deck.ids[k, 1]]
        dx, dz = x[:, i] - x[:, j], z[:, i] - z[:, j]
        overlap = 1.0 - np.hypot(dx, dz)  # the two radii are 1/2
        touching = np.nonzero(overlap > 0)[0]
        if not len(touching) or touching[0] == 0:
            raise EngineError(f"LIGGGHTS impact {k} ({imp}) never touched or started "
                              "overlapping: the layout is wrong")
        start = touching[0]
        after = np.nonzero(overlap[start:] <= 0)[0]
        ended = len(after) > 0
        if ended:
            end = start + after[0]
            t0, t1 = _crossing(t, overlap, start), _crossing(t, overlap, end)
            duration = t1 - t0
            rotation = float(math.atan2(dz[end], dx[end]))
        else:
            duration, rotation = math.nan, math.nan
        dv = np.array([vx[-1, i] - vx[-1, j], vz[-1, i] - vz[-1, j]])
        rows.append(_row("liggghts", imp, dv, w[-1, i], w[-1, j], 0.4, duration,
                         float(overlap.max()), ended, rotation))
    return pd.DataFrame(rows, columns=COLUMNS)


def liggghts_impacts(scene: Scene, impacts: list[Impact], out: Path) -> tuple[pd.DataFrame, dict]:
    """Run all impacts in one LIGGGHTS run in folder `out`; (table, meta)."""
    from .liggghts.launch import Command, watch_run
    from .liggghts.parse import parse_loop_time

    check_liggghts_impacts(scene, impacts)
    deck = build_impact_deck(scene, impacts)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, text in deck.files.items():
        write_atomic(out / name, text)
    outcome = watch_run(Command.from_scene(scene), "in.impacts", out, scene.run.wall_time_limit,
                        n_atoms=deck.n_atoms)
    loop = parse_loop_time(outcome.screen)
    if loop is None or loop["steps"] != deck.steps:
        raise EngineError("LIGGGHTS ended without finishing the impacts' run (no matching "
                          "'Loop time' line)", out)
    steps, columns = read_impact_dump(out / DUMP_FILE)
    if len(steps) != deck.steps + 1:
        raise EngineError(f"{DUMP_FILE} has {len(steps)} steps, expected {deck.steps + 1}", out)
    frame = measure_liggghts_impacts(deck, impacts, steps, columns)
    return frame, deck.meta | {"loop_time_s": loop["loop_time_s"]}


# -- the command ------------------------------------------------------------------------
def walton_parameters(scene: Scene) -> dict:
    """Walton's rule as the scene sets it (r, mu, beta0, q of its mass model)."""
    g = scene.grains
    return {"r": g.restitution, "mu": g.friction, "beta0": g.beta0, "q": g.inertia_factor}


def run_impacts(scene: Scene, engine: str, impacts: list[Impact],
                out: Path) -> tuple[pd.DataFrame, dict]:
    """The impacts on one engine: (table, meta)."""
    if engine == "edmd":
        return edmd_impacts(scene, impacts), {}
    if engine == "liggghts":
        return liggghts_impacts(scene, impacts, Path(out) / LIGGGHTS_DIR)
    raise ImpactInputError(f"engine = {engine!r} is not allowed: one of {', '.join(ENGINES)}")


FITS = ("walton", "liggghts", "both")


def check_fit(engine: str, fit: str | None, impacts: list[Impact]) -> None:
    """The fits need LIGGGHTS' impacts, head-on and oblique, at TYPICAL_SPEED."""
    from analysis.impacts import TYPICAL_SPEED

    if fit is None:
        return
    if fit not in FITS:
        raise ImpactInputError(f"--fit {fit!r} is not allowed: one of {', '.join(FITS)}")
    if engine != "liggghts":
        raise ImpactInputError(f"--fit {fit} is not allowed with --engine {engine}: the fits "
                               "match the two engines from LIGGGHTS' impacts (--engine liggghts)")
    at_speed = [imp for imp in impacts if math.isclose(imp.speed, TYPICAL_SPEED)]
    if not any(imp.tan_psi == 0 for imp in at_speed) or \
            sum(imp.tan_psi > 0 for imp in at_speed) < 3:
        raise ImpactInputError(f"--fit needs impacts at speed {TYPICAL_SPEED:g} sqrt(g d), "
                               "head-on (tan psi = 0) and at three or more oblique angles")


def collide(scene: Scene, engine: str, out: str | Path, impacts: list[Impact],
            compare: pd.DataFrame | None = None, fit: str | None = None,
            command: str = "", log=print) -> dict:
    """Run the impacts on `engine` and write into `out`, in this order:
    collisions.csv; with `fit`, match.toml (the forward fit 'walton' from
    this run, the reverse fit 'liggghts' from runs in out/reverse/, or
    'both'; reverse.csv lists the reverse fit's runs); collisions.png (with
    the impacts of `compare`, another run's table, and the rules: the
    scene's, the match's, the fit's); summary.json last.  Every input is
    checked first (ImpactInputError, SceneError) before anything runs."""
    from .matching import apply_match, match_record

    if engine not in ENGINES:
        raise ImpactInputError(f"engine = {engine!r} is not allowed: one of {', '.join(ENGINES)}")
    check_fit(engine, fit, impacts)
    if compare is not None:
        missing = sorted(set(CHART_COLUMNS) - set(compare.columns))
        if missing:
            raise ImpactInputError(f"--compare table lacks the columns {', '.join(missing)}: "
                                   f"give the {CSV_FILE} of another collide run")
    if engine == "liggghts":
        check_liggghts_impacts(scene, impacts)
    else:
        apply_match(scene)  # a match that does not fit the scene fails before running
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    frame, meta = run_impacts(scene, engine, impacts, out)
    wall = time.perf_counter() - start
    write_atomic(out / CSV_FILE, frame.to_csv(index=False, float_format="%.12g"))
    rules = {"scene": walton_parameters(scene)}
    if engine == "liggghts":
        rules["scene"] = rules["scene"] | {"q": 0.4}
    match = match_record(scene) if engine == "edmd" else None
    if match is not None:
        rules["matched"] = {"r": match["restitution"], "mu": match["friction"],
                            "beta0": match["beta0"], "q": scene.grains.inertia_factor}
    forward = reverse = None
    if fit in ("walton", "both"):
        forward = fit_forward(frame)
        rules["fitted"] = {"r": forward.restitution, "mu": forward.friction,
                           "beta0": forward.beta0, "q": forward.q}
    if fit in ("liggghts", "both"):
        log("reverse fit: LIGGGHTS settings closest to Walton's rule with the scene's values")
        reverse, table, best_frame = fit_reverse(scene, out / "reverse", log=log)
        write_atomic(out / "reverse.csv", table.to_csv(index=False, float_format="%.8g"))
        write_atomic(out / "reverse" / CSV_FILE,
                     best_frame.to_csv(index=False, float_format="%.12g"))
        mapped = best_frame.assign(engine="liggghts, reverse-mapped")
        compare = mapped if compare is None else pd.concat([compare, mapped], ignore_index=True)
    if fit is not None:
        write_atomic(out / "match.toml", match_text(scene, command, forward, reverse))
    chart_frame = frame if compare is None else pd.concat([compare, frame], ignore_index=True)
    engines = ", ".join(sorted(chart_frame["engine"].unique()))
    impact_chart(chart_frame, out / CHART_FILE, rules,
                 f"Binary impacts, scene {scene.name}: {engines}")
    summary = {"command": command, "scene": scene.to_dict(), "engine": engine,
               "n_impacts": len(frame), "speeds": sorted(frame["speed"].unique().tolist()),
               "tan_psi": sorted(frame["tan_psi"].unique().tolist()),
               "targets": sorted(frame["target"].unique().tolist()),
               "walton_scene": rules["scene"], "match": match,
               "fit_walton": forward.as_dict() if forward is not None else None,
               "fit_liggghts": reverse,
               "contacts_not_ended": int((~frame["contact_ended"]).sum()),
               "wall_time_s": wall,
               "files": {"table": CSV_FILE, "chart": CHART_FILE}, "engine_meta": meta,
               "definitions": "e_n = -g_n'/g_n, beta = -g_t'/g_t (contact-point velocity "
                              "with spin) on the impact normal; e_n_exit on the line of "
                              "centres at the end of contact; tan psi = |g_t|/|g_n| before, "
                              "speed = |g| before (sqrt(g d)); contact_time in t0, "
                              "max_overlap in d, normal_rotation in rad"}
    write_json(out / SUMMARY_FILE, summary)
    return summary


# -- matched parameters ------------------------------------------------------------------
#: bounds of the reverse mapping's LIGGGHTS settings
REVERSE_FRICTION = (0.05, 2.0)
REVERSE_POISSON = (0.0, 0.49)


def fit_forward(frame: pd.DataFrame):
    """Walton's (r, mu, beta0) closest to LIGGGHTS' impacts (analysis.impacts.fit_walton
    at TYPICAL_SPEED, both targets, q = 2/5 of LIGGGHTS' spheres)."""
    from analysis.impacts import fit_walton
    return fit_walton(frame, 0.4)


def fit_reverse(scene: Scene, out: Path, rounds: int = 2,
                log=print) -> tuple[dict, pd.DataFrame]:
    """The LIGGGHTS settings closest to Walton's rule with the scene's
    (r, mu, beta0) and q = 2/5: coefficientRestitution such that head-on e_n
    = r, then coefficientFriction (grains.friction as LIGGGHTS sees it) and
    liggghts.poisson_ratio (which sets k_t / k_n = 2 (1 - nu) / (2 - nu), the
    sticking branch) minimising the RMS of beta minus Walton's rule at
    TYPICAL_SPEED, by `rounds` of bounded searches one setting at a time.
    Each evaluation is one LIGGGHTS run of the impacts at that speed in out/.
    Returns (best settings and misfit, table of every evaluation, the
    impacts' table of the best settings)."""
    from scipy.optimize import minimize_scalar

    from analysis.impacts import TYPICAL_SPEED, beta_misfit, head_on_restitution

    g = scene.grains
    impacts = impact_series([TYPICAL_SPEED], DEFAULT_TAN_PSI)
    evaluations: list[dict] = []

    last: list[pd.DataFrame] = []

    def run(restitution: float, friction: float, poisson: float) -> tuple[float, float]:
        trial = scene.replace(**{"grains.restitution": restitution, "grains.friction": friction,
                                 "liggghts.poisson_ratio": poisson})
        frame, _ = liggghts_impacts(trial, impacts, Path(out))
        misfit = beta_misfit(frame, g.restitution, g.friction, g.beta0, 0.4)
        e_n = head_on_restitution(frame)
        last[:] = [frame]
        evaluations.append({"restitution_setting": restitution, "friction": friction,
                            "poisson_ratio": poisson, "head_on_e_n": e_n, "rms_beta": misfit})
        log(f"  restitution {restitution:.5f} friction {friction:.4f} poisson {poisson:.4f}: "
            f"head-on e_n {e_n:.5f}, rms beta - Walton {misfit:.4f}")
        return e_n, misfit

    # restitution: e_n is speed- and friction-independent for Hertz (units.py), so
    # two secant steps from the scene's r suffice
    e_set = g.restitution
    for _ in range(2):
        e_meas, _ = run(e_set, g.friction, scene.liggghts.poisson_ratio)
        e_set = float(min(1.0, max(0.05, e_set + (g.restitution - e_meas))))
    mu, nu = g.friction, scene.liggghts.poisson_ratio
    for _ in range(rounds):
        mu = float(minimize_scalar(lambda m: run(e_set, m, nu)[1], bounds=REVERSE_FRICTION,
                                   method="bounded", options={"xatol": 5e-3}).x)
        nu = float(minimize_scalar(lambda p: run(e_set, mu, p)[1], bounds=REVERSE_POISSON,
                                   method="bounded", options={"xatol": 5e-3}).x)
    e_final, misfit = run(e_set, mu, nu)
    table = pd.DataFrame(evaluations)
    best = {"restitution_setting": e_set, "friction": mu, "poisson_ratio": nu,
            "head_on_e_n": e_final, "rms_beta": misfit,
            "rms_beta_scene_settings": float(table["rms_beta"].iloc[0]),
            "evaluations": len(table),
            "target": {"r": g.restitution, "mu": g.friction, "beta0": g.beta0, "q": 0.4},
            "speed": TYPICAL_SPEED}
    return best, table, last[0]


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) else str(value)
    return json.dumps(str(value))


def match_text(scene: Scene, command: str, forward=None, reverse: dict | None = None) -> str:
    """The TOML of a match file (pycoupling.matching): the command, the
    [source] settings, [walton] (forward fit) and [reverse] when given."""
    from .matching import SOURCE_KEYS, scene_value

    lines = ["# Collision match made by pycoupling collide (pycoupling/matching.py reads it).",
             f"command = {_toml_value(command)}",
             "command_template = " + _toml_value(
                 "pycoupling collide SCENE --engine liggghts --fit both --out DIR "
                 "--set grains.mass_model=sphere [--set ...], then copy DIR/match.toml to "
                 "pycoupling/matches/NAME.toml"),
             "", "# the settings it was fitted for: edmd.match refuses scenes that differ",
             "[source]"]
    lines += [f'"{key}" = {_toml_value(scene_value(scene, key))}' for key in SOURCE_KEYS]
    if forward is not None:
        lines += ["", "# Walton's rule closest to LIGGGHTS' impacts (edmd.match uses these)",
                  "[walton]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in forward.as_dict().items()]
    if reverse is not None:
        lines += ["", "# LIGGGHTS settings closest to Walton's rule with the source's "
                      "(r, mu, beta0); for the record", "[reverse]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in reverse.items() if k != "target"]
        lines += ["", "[reverse.target]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in reverse["target"].items()]
    return "\n".join(lines) + "\n"
