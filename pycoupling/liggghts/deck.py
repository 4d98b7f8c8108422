"""Scene + bed -> LIGGGHTS input deck and data file (one pure function).

``build_deck`` fills the deck templates of the top-level ``liggghts_inputs/``
(``pycoupling/liggghts/templates`` links there; package data, read through
importlib.resources so that an installed copy finds them; placeholders ``@{name}``, so that LIGGGHTS' own ``${name}`` stays
untouched) and returns the texts; nothing is written and nothing is run.  Geometry: scene x (flow,
periodic) = LIGGGHTS x; scene y (up) = LIGGGHTS z with gravity along -z and a
shrink-wrapped top ('fm'); the slab normal is LIGGGHTS y, all centres at
y = 0, held there by ``fix planeforce 0 1 0``, with fixed walls at
+-(0.5 d_max + 0.25 d) that no grain reaches.  Bed grains with ``fixed`` are
atom type 2 and frozen; mobile grains are type 1.  Numbers are written with
``repr`` so that the deck is exact and its golden file stable.

3D scenes (box.dimensions = 3) get the same deck without the planeforce: the
scene's span z is LIGGGHTS y, periodic over [0, D) ('p p fm'), the grains'
z the atoms' y; the flux is divided by L D instead of L (per d of span, as
the quasi-2D slab's per slab of one d), and the dumps hold all three
components (``FRAMES``).
"""
from __future__ import annotations

import math
import string
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from ..bed import Bed, bed_surface_height
from ..scene import Scene, SceneError
from .library import load
from .units import Contact, Units, calibrate_contact, scene_units

TEMPLATE_DIR = "templates"  # inside the package pycoupling.liggghts

DECK_FILE = "in.liggghts"
DATA_FILE = "bed.data"
#: a run continued from a saved state reads it under this name in its folder, and a
#: run that saves its state writes it under the other (pycoupling.liggghts.engine)
RESUME_FILE = "resume.restart"
FINAL_RESTART_FILE = "final.restart"
SERIES_FILE = "flux.txt"
DUMP_DIR = "dumps"  # LIGGGHTS' own dumps; pycoupling.snapshots converts them
SNAPSHOT_PATTERN = DUMP_DIR + "/grains.*.txt"
VTK_PATTERN = DUMP_DIR + "/grains_*.vtk"

#: largest dt / (shortest head-on contact duration) accepted (LIGGGHTS_NOTES:
#: t_c/7 ran with warnings, t_c/4 lost hundreds of grains).
MAX_TIMESTEP_RATIO = 1.0 / 8.0
#: LIGGGHTS' smallest Young's modulus in SI units without 'soft_particles yes'
#: (src/global_properties.cpp); below it the deck says 'soft_particles yes'.
SOFT_PARTICLES_PA = 5e6
#: LIGGGHTS' largest Young's modulus in SI units without 'hard_particles yes'
#: (src/global_properties.cpp: "youngsModulus <= 1e9 required"); short contacts
#: (liggghts.t_contact below about 0.004 t0 for d = 1 mm) need it.
HARD_PARTICLES_PA = 1e9
#: impact speed, in units of contact_velocity, at which the shortest Hertz
#: contact is estimated for the time step check (durations ~ v^(-1/5)).
CHECK_SPEED_FACTOR = 10.0


class _Template(string.Template):
    delimiter = "@"


def template(name: str) -> _Template:
    """A deck template of liggghts_inputs/ by file name (placeholders @{name})."""
    path = resources.files("pycoupling.liggghts").joinpath(TEMPLATE_DIR).joinpath(name)
    return _Template(path.read_text())


def _num(x: float) -> str:
    return repr(float(x))


#: the scene's frame in the deck, by dimension: its comment line, LIGGGHTS'
#: boundaries (x, y, z) and the block that holds (2D) or frees (3D) the span
FRAMES = {2: ("Scene x (flow) = LIGGGHTS x, scene y (up) = LIGGGHTS z, slab normal = LIGGGHTS y.",
              "p f fm", "plane_2d.in", "dump_snapshots.in"),
          3: ("Scene x (flow) = LIGGGHTS x, scene y (up) = LIGGGHTS z, scene z (span, "
              "periodic) = LIGGGHTS y.", "p p fm", "span_3d.in", "dump_snapshots_3d.in")}


@dataclass(frozen=True)
class Deck:
    """The texts of a run and the numbers they were made from.

    files: name -> text (in.liggghts, bed.data), to be written into the run
    folder; steps, output_steps, snapshot_steps (0: none), thermo_steps are
    step counts; dt_s the time step; surface the bed surface y_s in d;
    meta: everything for summary.json.
    """
    files: dict[str, str]
    steps: int
    dt_s: float
    output_steps: int
    snapshot_steps: int
    thermo_steps: int
    surface: float
    n_atoms: int
    n_mobile: int
    units: Units
    contact: Contact
    meta: dict = field(default_factory=dict)


def check_scene(scene: Scene) -> None:
    """Scenes the LIGGGHTS engine cannot run, refused with a SceneError."""
    if scene.is_gas or scene.box.periodic_y:
        raise SceneError("bed.method = 'random' (a periodic gas) is not allowed with the "
                         "liggghts engine: it runs beds under gravity only")
    if scene.box.lid is not None:
        raise SceneError(f"box.lid = {scene.box.lid!r} is not allowed with the liggghts engine: "
                         "none (the top is shrink-wrapped)")
    lg, fl = scene.liggghts, scene.fluid
    if fl.feedback != "none":
        if lg.interface == "binary":
            raise SceneError(f"liggghts.interface = 'binary' is not allowed with fluid.feedback = "
                             f"{fl.feedback!r}: 'library' or 'auto' (Python gives the drag "
                             "between chunks of the run, through LIGGGHTS' shared library)")
        if scene.mass_exponent != 3:
            raise SceneError(f"grains.mass_model = {scene.grains.mass_model!r} is not allowed with "
                             f"fluid.feedback = {fl.feedback!r} on the liggghts engine: 'sphere' "
                             "(LIGGGHTS' grains are spheres, and the fluid's density ratio is "
                             "the spheres')")
        drag_steps_check(scene)
    elif fl.bed_surface != "fixed":
        raise SceneError(f"fluid.bed_surface = {fl.bed_surface!r} is not allowed with the "
                         "liggghts engine without fluid feedback: 'fixed' (re-measuring y_s "
                         "needs a solid-fraction profile inside the drag variable)")
    if interface(scene) == "library" and lg.ranks > 1:
        why = (f"fluid.feedback = {fl.feedback!r}" if fl.feedback != "none"
               else "liggghts.interface = 'library'")
        raise SceneError(f"liggghts.ranks = {lg.ranks} is not allowed with {why}: 1 (the shared "
                         "library runs in one process, lammps_open_no_mpi)")
    if interface(scene) == "library":
        load(lg.library)  # MissingEngineError: which file was tried, what to install


def interface(scene: Scene) -> str:
    """'library' or 'binary': how a run of `scene` runs LIGGGHTS
    (liggghts.interface; 'auto' is the library with fluid feedback)."""
    lg = scene.liggghts
    if lg.interface == "auto":
        return "library" if scene.fluid.feedback != "none" else "binary"
    return lg.interface


def drag_steps_check(scene: Scene) -> None:
    """With feedback: fluid.dt_fluid and run.output_interval must be whole
    multiples of liggghts.dt_drag (the fluid is updated, and the series
    written, right after a drag update)."""
    dt = scene.liggghts.dt_drag
    for key, value in (("fluid.dt_fluid", scene.fluid.dt_fluid),
                       ("run.output_interval", scene.run.output_interval)):
        n = round(value / dt)
        if n < 1 or abs(value - n * dt) > 1e-9 * value:
            raise SceneError(f"{key} = {value!r} is not allowed with fluid feedback on the "
                             f"liggghts engine: a whole multiple of liggghts.dt_drag = {dt!r} t0")


def step_counts(scene: Scene, t_contact_s: float, units: Units) -> tuple[float, int, int, int]:
    """(dt_s, steps, output_steps, snapshot_steps): the largest dt <=
    timestep_fraction * t_contact that divides the output interval; with
    fluid feedback, the largest that divides liggghts.dt_drag (which divides
    the output interval: ``drag_steps_check``)."""
    target = scene.liggghts.timestep_fraction * t_contact_s
    out_s = scene.run.output_interval * units.time_s
    if scene.fluid.feedback != "none":
        drag_s = scene.liggghts.dt_drag * units.time_s
        per_drag = max(1, math.ceil(drag_s / target - 1e-9))
        dt = drag_s / per_drag
        output_steps = per_drag * round(scene.run.output_interval / scene.liggghts.dt_drag)
    else:
        output_steps = max(1, math.ceil(out_s / target - 1e-9))
        dt = out_s / output_steps
    steps = int(round(scene.run.duration * units.time_s / dt))
    steps = max(output_steps, output_steps * round(steps / output_steps))
    snap = 0
    if scene.run.snapshot_interval > 0:
        snap = max(1, int(round(scene.run.snapshot_interval * units.time_s / dt)))
    return dt, steps, output_steps, snap


def chunk_steps(scene: Scene, deck: "Deck") -> int:
    """The steps of one chunk of a library run: liggghts.dt_drag with fluid
    feedback (Python gives the drag after each), else the output interval."""
    if scene.fluid.feedback != "none":
        return int(round(scene.liggghts.dt_drag * deck.units.time_s / deck.dt_s))
    return deck.output_steps


def modulus_flag(youngs_modulus: float) -> str:
    """The line that lets LIGGGHTS accept this Young's modulus (Pa), or ''.

    LIGGGHTS refuses Y < 5 MPa without 'soft_particles yes' and Y > 1 GPa
    without 'hard_particles yes' (both are sanity checks for real materials,
    not limits of the contact law); the scene's liggghts.t_contact is what
    sets Y, so very soft grains (the stability map) and very hard ones (the
    hard-limit study) are what the scene asked for."""
    if youngs_modulus < SOFT_PARTICLES_PA:
        return "soft_particles  yes\n"
    if youngs_modulus > HARD_PARTICLES_PA:
        return "hard_particles  yes\n"
    return ""


def shortest_contact_s(scene: Scene, bed: Bed, contact: Contact) -> float:
    """The shortest head-on contact expected: the smallest mobile pair at
    CHECK_SPEED_FACTOR times the reference speed (Hertz; Hooke is speed-free)."""
    d_min = float(np.min(bed.diameter[~bed.fixed])) if bed.n_mobile else 1.0
    speed = contact.characteristic_velocity_m_s * CHECK_SPEED_FACTOR
    return contact.duration_s(d_min, False, speed)


def timestep_ratio(scene: Scene, bed: Bed) -> float:
    """dt / (the shortest expected contact) of a run of `scene` from `bed`: the
    quantity that the time-step check (liggghts.timestep_check) holds below
    MAX_TIMESTEP_RATIO."""
    units = scene_units(scene)
    contact = calibrate_contact(scene, units)
    dt = step_counts(scene, contact.t_contact_s, units)[0]
    return dt / shortest_contact_s(scene, bed, contact)


def build_deck(scene: Scene, bed: Bed, velocities: np.ndarray | None = None,
               surface: float | None = None, resume: bool = False,
               save_state: bool = False) -> Deck:
    """The deck and data file of `scene` starting from `bed`.

    velocities: optional (n, 2) initial (v_x, v_y) in sqrt(g d) (tests);
    surface: y_s in d, by default bed_surface_height of the bed (for a
    continued run: of its initial bed, as in the run it continues).
    resume: start from the restart file RESUME_FILE instead of the data file
    (``read_restart``: grains, velocities, spins, groups, contact history and
    the step count; everything else, the material properties included, is
    declared again as in the first run, LIGGGHTS_NOTES.md), running
    run.duration more; there is then no data file.  save_state: end with
    ``write_restart FINAL_RESTART_FILE``.
    Grains are always spheres (m ~ d^3, q = 2/5): compare with event-driven
    runs of grains.mass_model = 'sphere'.  A 3D scene takes a 3D bed, and
    velocities (n, 3) (v_x, v_y, v_z); its y_s is measured over the plane L x D.
    Order: refuse what LIGGGHTS cannot run, convert units, calibrate the
    contact, count steps, then fill the templates.
    """
    check_scene(scene)
    if resume and velocities is not None:
        raise ValueError("a continued run starts from its saved velocities: velocities must "
                         "be None with resume")
    units = scene_units(scene)
    contact = calibrate_contact(scene, units)
    dt, steps, output_steps, snapshot_steps = step_counts(scene, contact.t_contact_s, units)
    d = units.length_m
    if bed.dimensions != scene.dimensions:
        raise SceneError(f"box.dimensions = {scene.dimensions} is not allowed with a "
                         f"{bed.dimensions}D bed: the bed's dimensions")
    if surface is None:
        surface = bed_surface_height(bed.y, bed.diameter, bed.width, depth=bed.depth)
    L = bed.width
    # the flux per d of span: a quasi-2D slab is one d; a 3D box spans D
    span = bed.depth if bed.dimensions == 3 else 1.0
    frame, boundary, plane_template, dump_template = FRAMES[bed.dimensions]
    d_max = float(np.max(bed.diameter))
    half_y = 0.5 * d_max + 0.25
    z_lo = float(np.min(bed.y - 0.5 * bed.diameter)) - 0.25
    z_hi = float(np.max(bed.y + 0.5 * bed.diameter)) + 2.0

    fl = scene.fluid
    gravity = ""
    if scene.box.gravity > 0:
        gravity = template("gravity.in").substitute(gravity=_num(scene.box.gravity * units.gravity))
    drag = ""
    if fl.feedback != "none":
        drag = ("# drag: given by pycoupling between chunks of liggghts.dt_drag, from the fluid "
                "with feedback\n# (pycoupling.liggghts.coupled, pycoupling.fluid_column)")
    elif fl.profile != "none" and fl.u_star > 0:
        tau_s = fl.tau * units.time_s
        if fl.drag_law == "linear":
            force = f"mass*(v_uf-vx)/{_num(tau_s)}"
        else:
            force = f"mass*(v_uf-vx)*abs(v_uf-vx)/{_num(tau_s * units.velocity_m_s)}"
        drag = template(f"drag_{fl.profile}.in").substitute(
            surface=_num(surface * d), d=_num(d), h0=_num(fl.h0), kappa=_num(fl.kappa),
            delta=_num(fl.delta), u_star=_num(fl.u_star * units.velocity_m_s), drag_force=force)
    dumps = ""
    if snapshot_steps:
        dumps = template(dump_template).substitute(
            snapshot_steps=snapshot_steps, snapshot_pattern=SNAPSHOT_PATTERN)
        if scene.liggghts.vtk:
            dumps += template("dump_vtk.in").substitute(snapshot_steps=snapshot_steps,
                                                         vtk_pattern=VTK_PATTERN)
    contact_block = template(f"contact_{contact.model}.in").substitute(
        youngs_modulus=f"{contact.youngs_modulus:.10g}",  # 10 digits: above the ODE solver's noise
        poisson_ratio=_num(contact.poisson_ratio),
        restitution=_num(contact.restitution_input), friction=_num(contact.friction),
        characteristic_velocity=_num(contact.characteristic_velocity_m_s))
    contact_block = modulus_flag(contact.youngs_modulus) + contact_block
    thermo_steps = output_steps
    deck = template("slab.in").substitute(
        scene_name=scene.name, d=_num(d), density=_num(units.density),
        t0=_num(units.time_s), v0=_num(units.velocity_m_s), m0=_num(units.mass_kg),
        start_block=f"read_restart    {RESUME_FILE}" if resume else
        f"read_data       {DATA_FILE}", skin=_num(scene.liggghts.skin * d),
        contact_model=contact.model,
        contact_block=contact_block.rstrip("\n"), dt=_num(dt), gravity_block=gravity.rstrip("\n"),
        drag_block=drag.rstrip("\n"),
        frame=frame, boundary=boundary, plane_block=template(plane_template).template.rstrip("\n"),
        flux_scale=_num(units.mass_kg * L * span * units.velocity_m_s),
        energy_scale=_num(units.energy_j), output_steps=output_steps, series_file=SERIES_FILE,
        dump_block=dumps, thermo_steps=thermo_steps, steps=steps,
        restart_block=f"write_restart   {FINAL_RESTART_FILE}\n" if save_state else "")

    files = {DECK_FILE: deck}
    if not resume:
        files[DATA_FILE] = _data_file(bed, units, (z_lo * d, z_hi * d), half_y * d, velocities)
    n_mobile = bed.n_mobile
    meta = {"timestep_s": dt, "steps": steps, "output_steps": output_steps,
            "snapshot_steps": snapshot_steps, "t_contact_s": contact.t_contact_s,
            "timestep_over_t_contact": dt / contact.t_contact_s,
            "timestep_over_shortest_contact": dt / shortest_contact_s(scene, bed, contact),
            "timestep_check": {"enforced": scene.liggghts.timestep_check,
                               "limit": MAX_TIMESTEP_RATIO},
            "youngs_modulus_pa": contact.youngs_modulus, "stiffness": contact.stiffness,
            "stiffness_units": "N/m^1.5 (Hertz: (4/3) Y* sqrt(R*))" if contact.model == "hertz"
            else "N/m (Hooke k_n)",
            "restitution_input": contact.restitution_input, "contact_model": contact.model,
            "contact_velocity_m_s": contact.characteristic_velocity_m_s,
            "bed_surface": surface, "si_units": units.as_dict(),
            "flux_per": "d of span: (1/(L D)) sum (m_i/m) v_x,i" if bed.dimensions == 3
            else "slab (one d of span): (1/L) sum (m_i/m) v_x,i",
            "mass_model_used": "sphere (m ~ d^3, q = 2/5) whatever grains.mass_model says",
            "not_mapped": {"grains.beta0": scene.grains.beta0, "edmd": "all ignored",
                           "note": "LIGGGHTS has no tangential restitution parameter: "
                                   "tangential spring with Coulomb limit (tangential history)"}}
    return Deck(files, steps, dt, output_steps, snapshot_steps,
                thermo_steps, surface, bed.n, n_mobile, units, contact, meta)


def _data_file(bed: Bed, units: Units, z_bounds: tuple[float, float], half_y: float,
               velocities: np.ndarray | None) -> str:
    """read_data text: atoms 'id type diameter density x y z' in SI (a 3D bed:
    _data_file_3d)."""
    if bed.dimensions == 3:
        return _data_file_3d(bed, units, z_bounds, velocities)
    d = units.length_m
    lines = ["LIGGGHTS data file written by pycoupling (SI units)", "",
             f"{bed.n} atoms", "2 atom types", "",
             f"0.0 {_num(bed.width * d)} xlo xhi",
             f"{_num(-half_y)} {_num(half_y)} ylo yhi",
             f"{_num(z_bounds[0])} {_num(z_bounds[1])} zlo zhi", "", "Atoms", ""]
    for i in range(bed.n):
        kind = 2 if bed.fixed[i] else 1
        lines.append(f"{i + 1} {kind} {_num(bed.diameter[i] * d)} {_num(units.density)} "
                     f"{_num(bed.x[i] * d)} 0.0 {_num(bed.y[i] * d)}")
    if velocities is not None:
        v = np.asarray(velocities, float) * units.velocity_m_s
        lines += ["", "Velocities", ""]
        for i in range(bed.n):
            vx, vz = (0.0, 0.0) if bed.fixed[i] else (v[i, 0], v[i, 1])
            lines.append(f"{i + 1} {_num(vx)} 0.0 {_num(vz)} 0.0 0.0 0.0")
    return "\n".join(lines) + "\n"


def _data_file_3d(bed: Bed, units: Units, z_bounds: tuple[float, float],
                  velocities: np.ndarray | None) -> str:
    """read_data text of a 3D bed: atoms 'id type diameter density x y z' in SI,
    LIGGGHTS y the scene's z over the periodic [0, D), LIGGGHTS z the scene's y."""
    d = units.length_m
    lines = ["LIGGGHTS data file written by pycoupling (SI units, 3D)", "",
             f"{bed.n} atoms", "2 atom types", "",
             f"0.0 {_num(bed.width * d)} xlo xhi",
             f"0.0 {_num(bed.depth * d)} ylo yhi",
             f"{_num(z_bounds[0])} {_num(z_bounds[1])} zlo zhi", "", "Atoms", ""]
    for i in range(bed.n):
        kind = 2 if bed.fixed[i] else 1
        lines.append(f"{i + 1} {kind} {_num(bed.diameter[i] * d)} {_num(units.density)} "
                     f"{_num(bed.x[i] * d)} {_num(bed.z[i] * d)} {_num(bed.y[i] * d)}")
    if velocities is not None:
        v = np.asarray(velocities, float) * units.velocity_m_s
        lines += ["", "Velocities", ""]
        for i in range(bed.n):
            vx, vy, vz = (0.0, 0.0, 0.0) if bed.fixed[i] else v[i]
            lines.append(f"{i + 1} {_num(vx)} {_num(vz)} {_num(vy)} 0.0 0.0 0.0")
    return "\n".join(lines) + "\n"
