"""Scenes: every parameter of a run, read from TOML into frozen dataclasses.

Units are those of MODEL.md: lengths in the mean grain diameter d, times in
t0 = sqrt(d/g), velocities in sqrt(g d), masses in the mass of a mean grain.

A scene file has one table per dataclass below (``[grains]``, ``[box]``,
``[bottom]``, ``[bed]``, ``[fluid]``, ``[run]``, ``[edmd]``, ``[liggghts]``).
Every value is checked when the scene is built; a bad one raises
``SceneError`` naming the dotted key, the value and the allowed range, before
anything runs.  ``load_scene`` accepts a path or the name of a shipped scene
and ``--set``-style overrides (``"fluid.u_star=0.2"``).

``check_resources`` refuses, before anything runs, a valid scene that would
need more memory than this machine has (``ResourceError``, with the estimate);
pycoupling.bed.check_deposition_time refuses one whose bed would take too long
to deposit.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import InputError


class SceneError(InputError):
    """A scene parameter is missing, unknown or out of its allowed range."""
    label = "bad scene"


class ResourceError(SceneError):
    """A valid scene that this machine cannot run: it would need more memory
    than the machine has, or its bed would take too long to build."""
    label = "scene too large"


def _check(cond: bool, key: str, value: Any, allowed: str) -> None:
    if not cond:
        raise SceneError(f"{key} = {value!r} is not allowed: {allowed}")


def _choice(key: str, value: Any, options: tuple[str, ...]) -> None:
    _check(value in options, key, value, "one of " + ", ".join(repr(o) for o in options))


def _positive(key: str, value: float) -> None:
    _check(_is_number(value) and value > 0 and math.isfinite(value), key, value,
           "a finite number > 0")


def _non_negative(key: str, value: float) -> None:
    _check(_is_number(value) and value >= 0 and math.isfinite(value), key, value,
           "a finite number >= 0")


def _in_unit(key: str, value: float) -> None:
    _check(_is_number(value) and 0.0 <= value <= 1.0, key, value, "a number in [0, 1]")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_multiple(value: float, step: float) -> bool:
    """value = n step for a whole n >= 1, to 1e-9 relative."""
    if not (_is_number(value) and _is_number(step)) or step <= 0 or not math.isfinite(value):
        return False
    n = round(value / step)
    return n >= 1 and abs(value - n * step) <= 1e-9 * value


@dataclass(frozen=True)
class Grains:
    """Mobile grains: sizes, contact coefficients and mass model.

    size_distribution: 'monodisperse'; 'polydisperse' (uniform in d (1 +- width));
    'bidisperse' (small grains of diameter 1 - large_fraction-weighted shift so
    that the number-mean diameter is 1, large/small diameter ratio size_ratio).
    mass_model: 'disk' (m ~ d^2, q = 1/2) or 'sphere' (m ~ d^3, q = 2/5), the
    latter to solve the same dynamics as a monolayer of spheres.
    """
    size_distribution: str = "polydisperse"
    width: float = 0.1
    size_ratio: float = 1.5
    large_fraction: float = 0.5
    restitution: float = 0.8
    friction: float = 0.5
    beta0: float = 0.35
    mass_model: str = "disk"

    def validate(self) -> None:
        _choice("grains.size_distribution", self.size_distribution,
                ("monodisperse", "polydisperse", "bidisperse"))
        _check(_is_number(self.width) and 0.0 <= self.width < 0.5, "grains.width",
               self.width, "a number in [0, 0.5)")
        _check(_is_number(self.size_ratio) and 1.0 <= self.size_ratio <= 3.0,
               "grains.size_ratio", self.size_ratio, "a number in [1, 3]")
        _in_unit("grains.large_fraction", self.large_fraction)
        _in_unit("grains.restitution", self.restitution)
        _non_negative("grains.friction", self.friction)
        _check(_is_number(self.beta0) and -1.0 <= self.beta0 <= 1.0, "grains.beta0",
               self.beta0, "a number in [-1, 1]")
        _choice("grains.mass_model", self.mass_model, ("disk", "sphere"))

    @property
    def inertia_factor(self) -> float:
        """q in I = q m a^2: 1/2 for a disk, 2/5 for a sphere."""
        return 0.5 if self.mass_model == "disk" else 0.4

    @property
    def mass_exponent(self) -> int:
        """m_i = d_i ** mass_exponent in units of the mean grain's mass."""
        return 2 if self.mass_model == "disk" else 3

    @property
    def smallest_diameter(self) -> float:
        if self.size_distribution == "polydisperse":
            return 1.0 - self.width
        if self.size_distribution == "bidisperse":
            return bidisperse_diameters(self.size_ratio, self.large_fraction)[0]
        return 1.0

    @property
    def largest_diameter(self) -> float:
        if self.size_distribution == "polydisperse":
            return 1.0 + self.width
        if self.size_distribution == "bidisperse":
            return bidisperse_diameters(self.size_ratio, self.large_fraction)[1]
        return 1.0


def bidisperse_diameters(size_ratio: float, large_fraction: float) -> tuple[float, float]:
    """Small and large diameters whose number-weighted mean is 1 (the unit d)."""
    small = 1.0 / (1.0 - large_fraction + large_fraction * size_ratio)
    return small, small * size_ratio


@dataclass(frozen=True)
class Box:
    """Domain: periodic in x with width L; y up with gravity -gravity * g.

    width None means 100 d for a deposited bed and, for a random gas, the side
    of the square box that gives bed.area_fraction.  periodic_y makes y periodic
    too (gas scenes; then the box is square).  lid is the height of a
    reflecting lid, or None for none.  dimensions 3 adds a span z, periodic,
    of depth d (for a gas, None: the cube's side).
    """
    width: float | None = None
    periodic_y: bool = False
    lid: float | None = None
    gravity: float = 1.0
    dimensions: int = 2
    depth: float | None = None

    def validate(self) -> None:
        if self.width is not None:
            _positive("box.width", self.width)
        _check(isinstance(self.periodic_y, bool), "box.periodic_y", self.periodic_y,
               "true or false")
        if self.lid is not None:
            _positive("box.lid", self.lid)
        _non_negative("box.gravity", self.gravity)
        _check(self.dimensions in (2, 3) and not isinstance(self.dimensions, bool),
               "box.dimensions", self.dimensions, "2 or 3")
        if self.depth is not None:
            _positive("box.depth", self.depth)


@dataclass(frozen=True)
class Bottom:
    """The fixed rough row: grains of diameter `diameter`, centres at random
    heights in [0, roughness], spaced so that no mobile grain falls through."""
    enabled: bool = True
    diameter: float = 1.0
    roughness: float = 0.5

    def validate(self) -> None:
        _check(isinstance(self.enabled, bool), "bottom.enabled", self.enabled, "true or false")
        _positive("bottom.diameter", self.diameter)
        _check(_is_number(self.roughness) and 0.0 <= self.roughness <= 0.5 * self.diameter,
               "bottom.roughness", self.roughness, "a number in [0, bottom.diameter / 2]")


@dataclass(frozen=True)
class Bed:
    """The initial grains.

    method 'deposition': sequential geometric deposition (MODEL.md);
    'random': non-overlapping random placement at area_fraction (gas scenes;
    in 3D at volume_fraction, default 0.3);
    'file': read from `file` (a bed CSV written by pycoupling.bed);
    'column': a granular column on the rough bottom, to collapse into a heap
    (the heap scenes): n_grains grains deposited as a bed of its own in a
    periodic box column_width d wide, then set down, centred in x (3D: over
    the whole span), just above the bottom (pycoupling.bed.column).

    relax: t0 of the scene's own flow on the event-driven engine (at its
    default settings, whatever the [edmd] table says) before the run; the
    grains where that leaves them, at rest, are the run's bed on either
    engine, and the fluid is anchored at that bed's surface.  0 (default): the
    bed as built.  Why: a deposition bed compacts under the flow, edmd's the
    most (no static friction), and its surface sinks under a fluid anchored at
    the initial surface; a relaxed bed separates that from the flux (docs/results.md,
    'Bed preparation').  pycoupling.runner.relax_bed.
    """
    n_grains: int = 1000
    method: str = "deposition"
    seed: int = 1
    area_fraction: float = 0.3
    volume_fraction: float | None = None
    file: str | None = None
    relax: float = 0.0
    column_width: float = 10.0

    def validate(self) -> None:
        _check(isinstance(self.n_grains, int) and not isinstance(self.n_grains, bool)
               and 1 <= self.n_grains <= 10_000_000, "bed.n_grains", self.n_grains,
               "an integer in [1, 1e7]")
        _choice("bed.method", self.method, ("deposition", "random", "file", "column"))
        _check(isinstance(self.seed, int) and self.seed >= 0, "bed.seed", self.seed,
               "an integer >= 0")
        _check(_is_number(self.area_fraction) and 0.0 < self.area_fraction <= 0.6,
               "bed.area_fraction", self.area_fraction,
               "a number in (0, 0.6] (random placement jams above)")
        if self.volume_fraction is not None:
            _check(_is_number(self.volume_fraction) and 0.0 < self.volume_fraction <= 0.45,
                   "bed.volume_fraction", self.volume_fraction,
                   "a number in (0, 0.45] (random placement jams above)")
        if self.method == "file":
            _check(isinstance(self.file, str) and self.file != "", "bed.file", self.file,
                   "a path to a bed CSV when bed.method = 'file'")
        _check(_is_number(self.relax) and 0.0 <= self.relax <= 1e4, "bed.relax", self.relax,
               "a number of t0 in [0, 1e4] (0: no relaxation)")
        _positive("bed.column_width", self.column_width)


@dataclass(frozen=True)
class Fluid:
    """The imposed fluid u_f(h) = u_star f(h), h = y - y_s (MODEL.md).

    profile: 'log' (f = ln(h/h0)/kappa for h > h0), 'parabolic'
    (f = h (2 - h/delta) for h <= delta, f(delta) above) or 'none'.
    drag_law: 'linear' F = m (u_f - v_x)/tau or 'quadratic'
    F = m (u_f - v_x)|u_f - v_x| / tau (velocities in sqrt(g d)).
    bed_surface: 'fixed' (from the initial bed) or 'measured' (re-measured at
    every output interval; with feedback at every fluid update).

    feedback: 'none' (the imposed fluid) or 'momentum': the grains slow the
    fluid, a 1D momentum balance tau_f(h) = tau(h) - tau_g(h) closed by the
    mixing length (log) or the film's viscosity (parabolic)
    (pycoupling.fluid_column; docs/model.md, 'Fluid feedback').  Its keys:
    density_ratio s = rho_p/rho_f (> 1; 2.65: sediment in water);
    dt_fluid: the profile is solved anew every dt_fluid t0, from the grains'
    stress averaged over the last `window` t0 (a multiple of dt_fluid); both
    measured against Q_s on replicas, halved and doubled, with no change
    resolved (docs/results.md, 'Fluid feedback: the fluid's time settings');
    the window is also the quasi-steady closure's only damping, and the 2D
    film scene takes 8 t0 (docs/model.md, 'Fluid feedback');
    grid_spacing: the largest spacing of the height grid (d); grid_top: its
    top (d; for the parabolic profile at most delta).  With feedback the
    fluid follows the bed: bed_surface must be 'measured'.
    """
    profile: str = "log"
    u_star: float = 0.2
    kappa: float = 0.4
    h0: float = 1.0 / 30.0
    delta: float = 20.0
    drag_law: str = "linear"
    tau: float = 1.0
    bed_surface: str = "fixed"
    feedback: str = "none"
    density_ratio: float = 2.65
    dt_fluid: float = 0.1
    window: float = 2.0
    grid_spacing: float = 0.05
    grid_top: float = 40.0

    def validate(self) -> None:
        _choice("fluid.profile", self.profile, ("log", "parabolic", "none"))
        _non_negative("fluid.u_star", self.u_star)
        _positive("fluid.kappa", self.kappa)
        _positive("fluid.h0", self.h0)
        _positive("fluid.delta", self.delta)
        _choice("fluid.drag_law", self.drag_law, ("linear", "quadratic"))
        _positive("fluid.tau", self.tau)
        _choice("fluid.bed_surface", self.bed_surface, ("fixed", "measured"))
        _choice("fluid.feedback", self.feedback, ("none", "momentum"))
        _check(_is_number(self.density_ratio) and 1.0 < self.density_ratio <= 1e6,
               "fluid.density_ratio", self.density_ratio,
               "a number in (1, 1e6] (rho_p/rho_f: grains heavier than the fluid)")
        _check(_is_number(self.dt_fluid) and 0.0 < self.dt_fluid <= 1e3, "fluid.dt_fluid",
               self.dt_fluid, "a number of t0 in (0, 1e3]")
        _check(_is_number(self.window) and math.isfinite(self.window)
               and self.window >= self.dt_fluid * (1 - 1e-9)
               and _is_multiple(self.window, self.dt_fluid), "fluid.window", self.window,
               f"a whole multiple of fluid.dt_fluid = {self.dt_fluid!r} t0, at least one")
        _check(_is_number(self.grid_top) and 1.0 <= self.grid_top <= 1e4, "fluid.grid_top",
               self.grid_top, "a height in [1, 1e4] d")
        _check(_is_number(self.grid_spacing) and 1e-4 <= self.grid_spacing <= 1.0
               and self.grid_top / self.grid_spacing <= 1e6, "fluid.grid_spacing",
               self.grid_spacing, "a spacing in [1e-4, 1] d, at most 1e6 cells up to "
               "fluid.grid_top")
        if self.feedback != "none":
            _check(self.profile != "none", "fluid.profile", self.profile,
                   "'log' or 'parabolic' with fluid.feedback = "
                   f"{self.feedback!r} (no fluid, no feedback)")
            _check(self.bed_surface == "measured", "fluid.bed_surface", self.bed_surface,
                   f"'measured' with fluid.feedback = {self.feedback!r} (the fluid with "
                   "feedback follows the bed: y_s is re-measured at every fluid update)")
            _check(self.profile != "parabolic" or self.drag_law == "linear", "fluid.drag_law",
                   self.drag_law, "'linear' with fluid.feedback and fluid.profile = "
                   "'parabolic' (the film's viscosity is the Stokes one of the drag time, "
                   "mu = rho_p d^2 / (18 tau); a quadratic drag has none)")

    @property
    def profile_code(self) -> int:
        return {"none": 0, "log": 1, "parabolic": 2}[self.profile]


@dataclass(frozen=True)
class Run:
    """Run control: simulated duration and output intervals in t0, the seed of
    the run's own randomness (velocities of a gas), snapshots every
    snapshot_interval t0 (0: none)."""
    duration: float = 100.0
    output_interval: float = 0.5
    snapshot_interval: float = 0.0
    seed: int = 1
    wall_time_limit: float = 3600.0

    def validate(self) -> None:
        _positive("run.duration", self.duration)
        _check(_is_number(self.output_interval) and 0 < self.output_interval <= self.duration,
               "run.output_interval", self.output_interval, "a number in (0, run.duration]")
        _non_negative("run.snapshot_interval", self.snapshot_interval)
        _check(isinstance(self.seed, int) and self.seed >= 0, "run.seed", self.seed,
               "an integer >= 0")
        _positive("run.wall_time_limit", self.wall_time_limit)


@dataclass(frozen=True)
class Edmd:
    """Event-driven engine settings.

    tc: the TC model's duration (Luding & McNamara 1998): a collision within tc
    of either grain's previous one is elastic; 0 switches the model off.
    elastic_speed: collisions whose normal impact speed is below this are
    elastic and smooth, as the TC model makes them (0 switches it off).  The
    default 0.005 sqrt(g d), with sleeping on, gave the flux of the run without
    sleeping and without the floor within its replicas' scatter (paired log
    ratio +0.10 +- 0.08 over 12 bed pairs at log u* = 0.45, 0.6 and parabolic
    2.5; docs/results.md, 'Sleeping and the elastic floor') at half the cost of the floor at 0.
    dt_drag: interval of the drag's velocity updates.
    sleep: put grains at rest to sleep (pycoupling.edmd.core; off, only a grain
    wedged in a stalled chatter of elastic collisions sleeps): a grain held by
    its static supports against its load (gravity and the drag at rest) falls
    asleep when it is slow (speed and rim speed below sleep_velocity) or when
    its kinetic energy is below sleep_margin times the energy it needs to
    climb out of its pocket; it wakes when a hit would give it, as a free
    grain, the speed sleep_velocity, unless it lies more than wake_depth below
    the bed surface as it is (re-measured at every output): there the bed is
    rigid, as its fixed bottom is (inf: it responds to every hit).
    temperature: initial kinetic temperature of a gas (k T / m, in g d).
    collapse_interval: inelastic collapse is declared at a dissipative
    collision less than collapse_interval t0 after the grain's previous one
    (below about 1e-7 t0 the gaps of a bounce, v^2 / 2g, approach the
    round-off of positions of order 100 d; with the TC model on and
    tc > collapse_interval such collisions are elastic and never flagged).
    match: 'none' (Walton's rule with the [grains] coefficients) or the name of
    a shipped collision match, e.g. 'liggghts' (r, mu, beta0 fitted to
    LIGGGHTS' binary impacts; pycoupling.matching, pycoupling/matches/).
    contacts: the lasting contacts' model, which decides when a grain at rest
    is held (pycoupling.edmd.core, 'Static friction').  'smooth' (default,
    the seed's): its supports must hold its load along their normals alone.
    'frictional': also with Coulomb static friction, coefficient
    static_friction, and no net torque on the grain (no rolling resistance,
    as in LIGGGHTS' decks); needs edmd.sleep.
    static_friction: Coulomb's coefficient of the lasting contacts (None: the
    scene's grains.friction, LIGGGHTS' coefficientFriction, also with
    edmd.match, which only replaces the collision rule's coefficients).
    contact_steps: how many times per drag update the lasting contacts are
    updated, every dt_drag / contact_steps (pycoupling.edmd.core,
    contact_update): the Coulomb impulses of frictional contacts' chatter
    (each at most mu_s times the normal impulse since the last update), and
    the sleep test.  Their accuracy follows this step, not the drag's; 1
    (default) updates them at the drag updates, as before the setting.
    release: when the sleeping grains on a grain that wakes lose its hold.
    'at_once' (default, as before the setting): as it wakes, although it is
    still at rest under them (a cascade through every grain whose supports
    stop holding it).  'contact_update': at the next update of the lasting
    contacts, after its sleep test, if they are not held then (a support
    that is asleep again by then holds them still); needs edmd.sleep.
    """
    tc: float = 1e-4
    elastic_speed: float = 0.005
    dt_drag: float = 0.01
    sleep: bool = True
    sleep_velocity: float = 0.02
    sleep_margin: float = 0.5
    wake_depth: float = math.inf
    temperature: float = 1.0
    collapse_interval: float = 1e-7
    match: str = "none"
    contacts: str = "smooth"
    static_friction: float | None = None
    contact_steps: int = 1
    release: str = "at_once"

    def validate(self) -> None:
        _non_negative("edmd.tc", self.tc)
        _check(_is_number(self.dt_drag) and 1e-6 <= self.dt_drag <= 1.0, "edmd.dt_drag",
               self.dt_drag, "a number in [1e-6, 1] t0")
        _check(isinstance(self.sleep, bool), "edmd.sleep", self.sleep, "true or false")
        _positive("edmd.sleep_velocity", self.sleep_velocity)
        _check(_is_number(self.elastic_speed) and 0.0 <= self.elastic_speed <= 0.1,
               "edmd.elastic_speed", self.elastic_speed, "a number in [0, 0.1] sqrt(g d)")
        _check(_is_number(self.wake_depth) and self.wake_depth > 0.0, "edmd.wake_depth",
               self.wake_depth, "a depth > 0 in d below the bed surface, or inf")
        _check(_is_number(self.sleep_margin) and 0.0 <= self.sleep_margin <= 1.0,
               "edmd.sleep_margin", self.sleep_margin,
               "a number in [0, 1] (a fraction of the escape energy)")
        _non_negative("edmd.temperature", self.temperature)
        _check(_is_number(self.collapse_interval) and 0 < self.collapse_interval < 1e-3,
               "edmd.collapse_interval", self.collapse_interval, "a number in (0, 1e-3) t0")
        _choice("edmd.match", self.match, ("none", "liggghts"))
        _choice("edmd.contacts", self.contacts, ("smooth", "frictional"))
        _check(self.contacts == "smooth" or self.sleep, "edmd.contacts", self.contacts,
               "'smooth' when edmd.sleep = false (static friction holds grains at rest, "
               "which is what sleeping grains are)")
        _check(self.static_friction is None or (_is_number(self.static_friction)
                                                and 0.0 <= self.static_friction <= 10.0),
               "edmd.static_friction", self.static_friction,
               "a number in [0, 10], or unset (grains.friction)")
        _check(isinstance(self.contact_steps, int) and not isinstance(self.contact_steps, bool)
               and 1 <= self.contact_steps <= 1000, "edmd.contact_steps", self.contact_steps,
               "an integer in [1, 1000]")
        _check(self.contact_steps == 1 or self.sleep, "edmd.contact_steps", self.contact_steps,
               "1 when edmd.sleep = false (with no sleeping and smooth contacts there is "
               "nothing to update)")
        _choice("edmd.release", self.release, ("at_once", "contact_update"))
        _check(self.release == "at_once" or self.sleep, "edmd.release", self.release,
               "'at_once' when edmd.sleep = false (only sleeping grains are released)")


@dataclass(frozen=True)
class Liggghts:
    """Soft-sphere engine settings (SI in the deck, converted from the scene).

    t_contact: target binary contact duration in t0 (smaller is harder);
    timestep_fraction: dt = timestep_fraction * t_contact.
    timestep_check: refuse a run whose dt exceeds 1/8 of the shortest expected
    contact before it starts (pycoupling.liggghts.engine.preflight); false
    lets LIGGGHTS run it, so that a stability map records LIGGGHTS' own
    outcome there.
    contact_velocity: the impact speed, in sqrt(g d), at which a head-on Hertz
    contact of two mean grains lasts t_contact (Hertz durations vary as
    speed^(-1/5)); for Hooke, LIGGGHTS' characteristic velocity.
    """
    contact_model: str = "hertz"
    t_contact: float = 0.01
    timestep_fraction: float = 0.05
    timestep_check: bool = True
    contact_velocity: float = 1.0
    diameter_m: float = 1e-3
    density: float = 2650.0
    poisson_ratio: float = 0.3
    skin: float = 0.5
    binary: str = "liggghts"
    mpi_launcher: str = "mpirun"
    ranks: int = 1
    vtk: bool = False
    interface: str = "auto"
    library: str = "libliggghts.so.3"
    dt_drag: float = 0.01

    def validate(self) -> None:
        _choice("liggghts.contact_model", self.contact_model, ("hertz", "hooke"))
        _check(_is_number(self.t_contact) and 1e-5 <= self.t_contact <= 0.5,
               "liggghts.t_contact", self.t_contact, "a number in [1e-5, 0.5] t0")
        _check(_is_number(self.timestep_fraction) and 0 < self.timestep_fraction <= 0.5,
               "liggghts.timestep_fraction", self.timestep_fraction, "a number in (0, 0.5]")
        _check(isinstance(self.timestep_check, bool), "liggghts.timestep_check",
               self.timestep_check, "true or false")
        _check(_is_number(self.contact_velocity) and 1e-3 <= self.contact_velocity <= 1e3,
               "liggghts.contact_velocity", self.contact_velocity,
               "a number in [1e-3, 1e3] sqrt(g d)")
        _positive("liggghts.diameter_m", self.diameter_m)
        _positive("liggghts.density", self.density)
        _check(_is_number(self.poisson_ratio) and 0 <= self.poisson_ratio < 0.5,
               "liggghts.poisson_ratio", self.poisson_ratio, "a number in [0, 0.5)")
        _check(_is_number(self.skin) and 0.05 <= self.skin <= 2.0, "liggghts.skin",
               self.skin, "a number in [0.05, 2] d")
        _check(isinstance(self.binary, str) and self.binary != "", "liggghts.binary",
               self.binary, "a command name or path")
        _check(isinstance(self.ranks, int) and 1 <= self.ranks <= 256, "liggghts.ranks",
               self.ranks, "an integer in [1, 256]")
        _check(isinstance(self.vtk, bool), "liggghts.vtk", self.vtk, "true or false")
        _choice("liggghts.interface", self.interface, ("auto", "binary", "library"))
        _check(isinstance(self.library, str) and self.library != "", "liggghts.library",
               self.library, "a shared library's file name or path")
        _check(_is_number(self.dt_drag) and 1e-6 <= self.dt_drag <= 1.0, "liggghts.dt_drag",
               self.dt_drag, "a number in [1e-6, 1] t0")


# Keys added after run folders existed, at the default that reproduces them.
IDENTITY_DEFAULTS = {("bed", "relax"): 0.0, ("fluid", "feedback"): "none",
                     ("fluid", "density_ratio"): 2.65, ("fluid", "dt_fluid"): 0.1,
                     ("fluid", "window"): 2.0, ("fluid", "grid_spacing"): 0.05,
                     ("fluid", "grid_top"): 40.0, ("liggghts", "interface"): "auto",
                     ("liggghts", "library"): "libliggghts.so.3",
                     ("liggghts", "dt_drag"): 0.01, ("bed", "column_width"): 10.0,
                     ("edmd", "contacts"): "smooth", ("edmd", "static_friction"): None,
                     ("edmd", "contact_steps"): 1, ("edmd", "release"): "at_once"}


@dataclass(frozen=True)
class Scene:
    name: str = "scene"
    grains: Grains = field(default_factory=Grains)
    box: Box = field(default_factory=Box)
    bottom: Bottom = field(default_factory=Bottom)
    bed: Bed = field(default_factory=Bed)
    fluid: Fluid = field(default_factory=Fluid)
    run: Run = field(default_factory=Run)
    edmd: Edmd = field(default_factory=Edmd)
    liggghts: Liggghts = field(default_factory=Liggghts)

    def __post_init__(self) -> None:
        for f in fields(self):
            part = getattr(self, f.name)
            if hasattr(part, "validate"):
                part.validate()
        self._validate_together()

    def _validate_together(self) -> None:
        if self.bed.method == "random":
            _check(self.bed.relax == 0, "bed.relax", self.bed.relax,
                   "0 when bed.method = 'random' (a gas has no bed to relax)")
            _check(self.box.periodic_y, "box.periodic_y", self.box.periodic_y,
                   "true when bed.method = 'random' (a gas fills a periodic square box)")
            _check(self.box.width is None, "box.width", self.box.width,
                   "unset when bed.method = 'random': the side follows from "
                   "bed.n_grains and bed.area_fraction")
        else:
            _check(not self.box.periodic_y, "box.periodic_y", self.box.periodic_y,
                   "false unless bed.method = 'random'")
        if self.fluid.feedback != "none":
            _check(self.bed.method != "random", "fluid.feedback", self.fluid.feedback,
                   "'none' when bed.method = 'random' (a gas has no bed for the fluid to "
                   "flow over)")
            _check(self.box.gravity > 0, "fluid.feedback", self.fluid.feedback,
                   "'none' when box.gravity = 0 (no bed forms without gravity)")
        self._validate_dimensions()
        if self.bed.method == "column":
            _check(self.bed.column_width <= self.width - 2 * self.grains.largest_diameter,
                   "bed.column_width", self.bed.column_width,
                   f"at most box.width - 2 largest grains ({self.width:g} - "
                   f"{2 * self.grains.largest_diameter:g} d): the column stands free")
        # the event-driven cell list needs three cells of a diameter and a contact gap
        _check(self.width >= self.grains.largest_diameter * 4, "box.width", self.width,
               f"at least four times the largest grain ({4 * self.grains.largest_diameter:g} d)")
        if self.box.lid is not None:
            _check(self.box.lid > 2 * self.grains.largest_diameter, "box.lid", self.box.lid,
                   "above two grain diameters")
        if self.bottom.enabled:
            _check(self.bottom.diameter >= self.grains.largest_diameter * 0.5,
                   "bottom.diameter", self.bottom.diameter,
                   "at least half the largest mobile grain")

    def _validate_dimensions(self) -> None:
        """The keys of a third dimension only in 3D, the 2D ones only in 2D."""
        if not self.is_3d:
            for key, value in (("box.depth", self.box.depth),
                               ("bed.volume_fraction", self.bed.volume_fraction)):
                _check(value is None, key, value, "unset unless box.dimensions = 3")
            return
        _check(self.bed.area_fraction == Bed.area_fraction, "bed.area_fraction",
               self.bed.area_fraction, "its default in 3D: a 3D gas is set by "
               "bed.volume_fraction")
        if self.is_gas:
            _check(self.box.depth is None, "box.depth", self.box.depth,
                   "unset when bed.method = 'random': a 3D gas fills a periodic cube")
            return
        _check(self.box.depth is not None, "box.depth", self.box.depth,
               "the span in z (d, periodic) when box.dimensions = 3")
        _check(self.box.depth >= self.grains.largest_diameter * 4, "box.depth", self.box.depth,
               f"at least four times the largest grain ({4 * self.grains.largest_diameter:g} d), "
               "as box.width (the cell list)")

    # -- derived quantities -------------------------------------------------
    @property
    def width(self) -> float:
        """Box width L in d."""
        if self.box.width is not None:
            return float(self.box.width)
        if self.bed.method == "random":
            if self.is_3d:
                return (self.bed.n_grains * mean_sphere_volume(self.grains)
                        / self.volume_fraction) ** (1.0 / 3.0)
            return math.sqrt(self.bed.n_grains * mean_disk_area(self.grains)
                             / self.bed.area_fraction)
        return 100.0

    @property
    def dimensions(self) -> int:
        return int(self.box.dimensions)

    @property
    def is_3d(self) -> bool:
        return self.box.dimensions == 3

    @property
    def depth(self) -> float:
        """The span in z in d (3D; for a gas the cube's side); 0 in 2D."""
        if not self.is_3d:
            return 0.0
        return float(self.box.depth) if self.box.depth is not None else self.width

    @property
    def volume_fraction(self) -> float:
        """A 3D gas's volume fraction (bed.volume_fraction, default 0.3)."""
        return 0.3 if self.bed.volume_fraction is None else float(self.bed.volume_fraction)

    @property
    def mass_exponent(self) -> int:
        """m_i = d_i ** mass_exponent: spheres in 3D, else by grains.mass_model."""
        return 3 if self.is_3d else self.grains.mass_exponent

    @property
    def inertia_factor(self) -> float:
        """q in I = q m a^2: 2/5 for spheres in 3D, else by grains.mass_model."""
        return 0.4 if self.is_3d else self.grains.inertia_factor

    @property
    def grain_model(self) -> str:
        """What the grains are, for the summary."""
        if self.is_3d:
            return "spheres (3D): m ~ d^3, I = 2/5 m a^2, whatever grains.mass_model says"
        if self.grains.mass_model == "sphere":
            return "disks with the mass and inertia of spheres: m ~ d^3, I = 2/5 m a^2"
        return "disks: m ~ d^2, I = 1/2 m a^2"

    @property
    def height(self) -> float:
        """Box height in d: the side for a periodic square, else the lid or inf."""
        if self.box.periodic_y:
            return self.width
        return float(self.box.lid) if self.box.lid is not None else math.inf

    @property
    def is_gas(self) -> bool:
        return self.bed.method == "random"

    # -- serialisation ------------------------------------------------------
    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def identity_dict(self) -> dict:
        """to_dict without the keys that are at a default which leaves the
        physics as it was before they existed (IDENTITY_DEFAULTS): the basis of
        every hash and digest, so that run folders made before such a key was
        added keep their names and can still be continued."""
        data = self.to_dict()
        for (table, key), default in IDENTITY_DEFAULTS.items():
            if data[table][key] == default:
                del data[table][key]
        return data

    def canonical_json(self) -> str:
        """Parameters as sorted JSON: the basis of a run's hash."""
        return json.dumps(self.identity_dict(), sort_keys=True, separators=(",", ":"))

    def digest(self, length: int = 12) -> str:
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()[:length]

    def continuation_digest(self, length: int = 12) -> str:
        """The digest of everything a continued run must share with the run it
        continues: the whole scene but run.duration and run.wall_time_limit."""
        data = self.identity_dict()
        data["run"] = {k: v for k, v in data["run"].items()
                       if k not in ("duration", "wall_time_limit")}
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:length]

    def replace(self, **dotted: Any) -> "Scene":
        """A copy with dotted keys replaced, e.g. replace(**{"fluid.u_star": 0.3})."""
        data = self.to_dict()
        for key, value in dotted.items():
            _set_dotted(data, key, value)
        return scene_from_dict(data)


def mean_sphere_volume(grains: Grains) -> float:
    """Mean of pi d^3 / 6 over the size distribution (d in units of the mean)."""
    if grains.size_distribution == "polydisperse":
        w = grains.width  # E[d^3] for d uniform in [1 - w, 1 + w]
        mean_d3 = ((1 + w) ** 4 - (1 - w) ** 4) / (8 * w) if w > 0 else 1.0
    elif grains.size_distribution == "bidisperse":
        small, large = bidisperse_diameters(grains.size_ratio, grains.large_fraction)
        mean_d3 = (1 - grains.large_fraction) * small ** 3 + grains.large_fraction * large ** 3
    else:
        mean_d3 = 1.0
    return math.pi / 6.0 * mean_d3


def mean_disk_area(grains: Grains) -> float:
    """Mean of pi d^2 / 4 over the size distribution (d in units of the mean)."""
    if grains.size_distribution == "polydisperse":
        mean_d2 = 1.0 + grains.width ** 2 / 3.0
    elif grains.size_distribution == "bidisperse":
        small, large = bidisperse_diameters(grains.size_ratio, grains.large_fraction)
        mean_d2 = (1 - grains.large_fraction) * small ** 2 + grains.large_fraction * large ** 2
    else:
        mean_d2 = 1.0
    return math.pi / 4.0 * mean_d2


_CLASSES = {"grains": Grains, "box": Box, "bottom": Bottom, "bed": Bed, "fluid": Fluid,
            "run": Run, "edmd": Edmd, "liggghts": Liggghts}


def scene_from_dict(data: dict) -> Scene:
    """Build a Scene from nested dicts; unknown keys are errors."""
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key == "name":
            _check(isinstance(value, str), "name", value, "a string")
            kwargs["name"] = value
            continue
        if key not in _CLASSES:
            raise SceneError(f"unknown scene table {key!r}: allowed are name, "
                             + ", ".join(_CLASSES))
        _check(isinstance(value, dict), key, value, "a table")
        cls = _CLASSES[key]
        known = {f.name: f for f in fields(cls)}
        for sub in value:
            if sub not in known:
                raise SceneError(f"unknown scene key {key}.{sub!r}: allowed in [{key}] are "
                                 + ", ".join(known))
        part = {k: _coerce(f"{key}.{k}", v, known[k]) for k, v in value.items()}
        kwargs[key] = cls(**part)
    return Scene(**kwargs)


def _coerce(key: str, value: Any, f: dataclasses.Field) -> Any:
    """Ints where a float is expected become floats; the string 'none' is None."""
    if isinstance(value, str) and value.lower() == "none" and "None" in str(f.type):
        return None
    if "float" in str(f.type) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if "float" in str(f.type) and isinstance(value, str) and value.lower() in ("inf", "+inf"):
        return math.inf  # as summary.json writes an infinite value (JSON has none)
    return value


def _set_dotted(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    target = data
    for p in parts[:-1]:
        if p not in target or not isinstance(target[p], dict):
            raise SceneError(f"unknown scene key {key!r}")
        target = target[p]
    if parts[-1] not in target:
        raise SceneError(f"unknown scene key {key!r}")
    target[parts[-1]] = value


def parse_override(text: str) -> tuple[str, Any]:
    """'fluid.u_star=0.3' -> ('fluid.u_star', 0.3); the value is read as TOML."""
    if "=" not in text:
        raise SceneError(f"--set {text!r}: expected key=value, e.g. fluid.u_star=0.3")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word such as parabolic
    return key, value


def shipped_scenes() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("pycoupling.scenes").iterdir()
                  if p.name.endswith(".toml"))


def load_scene(source: str | Path, overrides: list[str] | dict | None = None) -> Scene:
    """A scene from a TOML path or a shipped name, with dotted-key overrides."""
    path = Path(source)
    if path.suffix == ".toml" and path.exists():
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(f"scene file {str(source)!r} cannot be read: "
                             f"{getattr(exc, 'strerror', None) or exc}") from None
    elif str(source) in shipped_scenes():
        text = resources.files("pycoupling.scenes").joinpath(f"{source}.toml").read_text()
    else:
        raise SceneError(f"scene {str(source)!r} is neither a TOML file nor a shipped scene "
                         f"({', '.join(shipped_scenes())})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"scene {source}: {exc}") from exc
    data.setdefault("name", path.stem)
    items = overrides.items() if isinstance(overrides, dict) else \
        [parse_override(o) for o in (overrides or [])]
    for key, value in items:
        parts = key.split(".")
        if len(parts) != 2 or parts[0] not in _CLASSES:
            raise SceneError(f"--set {key}: expected table.key with table one of "
                             + ", ".join(_CLASSES))
        data.setdefault(parts[0], {})[parts[1]] = value
    return scene_from_dict(data)


# -- what a scene costs ------------------------------------------------------------
#: memory per grain, every engine's arrays included: measured about 300 B for the
#: event-driven state with its bed (tracemalloc, 20,000 grains) and 490 B per
#: atom for LIGGGHTS (its "Memory usage per processor" between 2,000 and 20,000
#: atoms), plus our own copies (the deck and bed files); rounded up
BYTES_PER_GRAIN = 1000
#: memory per cell of the event-driven cell list (an int64 head) or of LIGGGHTS'
#: neighbour bins, rounded up; a random gas's placement grid holds 16 int64 per cell
BYTES_PER_CELL = 16
BYTES_PER_PLACEMENT_CELL = 128
#: cells the event-driven engine keeps above the initial bed
#: (pycoupling.edmd.engine.GRID_MARGIN), and a deposited bed's solid fraction:
#: 0.8 for disks, 0.58 for spheres (random sequential deposition, Visscher and
#: Bolsterli 1972; tests/test_deposit3d.py)
GRID_MARGIN = 40.0
BED_SOLID_FRACTION = 0.8
BED_SOLID_FRACTION_3D = 0.58


def grain_count(scene: Scene) -> int:
    """Mobile grains plus the fixed bottom row (3D: layer) of a deposited bed."""
    n = scene.bed.n_grains
    if scene.bed.method in ("deposition", "column") and scene.bottom.enabled:
        if scene.is_3d:
            n += int(scene.width // scene.bottom.diameter) * int(scene.depth
                                                                 // scene.bottom.diameter)
        else:
            n += int(scene.width // scene.bottom.diameter)
    return n


def memory_estimate(scene: Scene) -> dict:
    """Bytes a run of `scene` needs, at most over both engines: grains and cells
    (BYTES_PER_GRAIN, BYTES_PER_CELL).  Returns grains, cells and bytes.  In 3D
    the cells fill the span too: the bed's height from the sphere volume at
    BED_SOLID_FRACTION_3D, and a gas's cube."""
    cell = max(scene.grains.largest_diameter, scene.bottom.diameter) * 1.1
    grains = grain_count(scene)
    span = scene.depth / cell if scene.is_3d else 1.0  # cells across the span
    if scene.is_gas:
        cells = (scene.width / cell) ** 2 * span
        per_cell = BYTES_PER_CELL + BYTES_PER_PLACEMENT_CELL
    else:
        if scene.is_3d:
            height = scene.bed.n_grains * mean_sphere_volume(scene.grains) / (
                scene.width * scene.depth * BED_SOLID_FRACTION_3D)
        else:
            height = scene.bed.n_grains * mean_disk_area(scene.grains) / (
                scene.width * BED_SOLID_FRACTION)
        height += scene.bottom.diameter
        if scene.box.lid is not None:
            height = min(height, scene.box.lid)
        cells = (scene.width / cell) * ((height + GRID_MARGIN) / cell) * span
        per_cell = BYTES_PER_CELL
    return {"grains": grains, "cells": cells,
            "bytes": BYTES_PER_GRAIN * grains + per_cell * cells}


def machine_memory() -> int | None:
    """This machine's physical memory in bytes, or None when unknown."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024.0
    return f"{n:.3g} PiB"


def check_resources(scene: Scene, memory: int | None = None) -> None:
    """Refuse a scene whose run would need more memory than this machine has
    (`memory` bytes, by default machine_memory()), with the estimate."""
    memory = machine_memory() if memory is None else memory
    need = memory_estimate(scene)
    if memory is not None and need["bytes"] > memory:
        box = f"box.width = {scene.width:g} d"
        if scene.is_3d:
            box += f" and box.depth = {scene.depth:g} d"
        raise ResourceError(
            f"{box} with bed.n_grains = {scene.bed.n_grains}: a run "
            f"would need about {format_bytes(need['bytes'])} of memory ({need['grains']:.3g} "
            f"grains, {need['cells']:.3g} cells), more than this machine's "
            f"{format_bytes(memory)}: use a narrower box or fewer grains")
