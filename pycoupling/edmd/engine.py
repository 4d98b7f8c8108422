"""The event-driven hard-disk engine: Python orchestration of the numba core.

``Simulation`` holds the state of one scene (pycoupling.edmd.core) and
advances it; ``run`` is the engine entry point used by pycoupling.runner.

Order of a run: build the state from the bed (velocities drawn for a gas),
predict every grain's first event, then repeat until run.duration: process
events up to the next global time (a drag update every edmd.dt_drag, an
output every run.output_interval, a snapshot every run.snapshot_interval);
at a drag time update the velocities and test for sleep; at an output time
measure, check for overlaps and lost grains, and re-measure the bed surface
if asked.
"""
from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from ..bed import Bed, bed_surface_height
from ..errors import (EngineError, InelasticCollapseError, LostGrainsError, OverlapError,
                      RefusedError, StallError, StateError, WallClockError)
from ..fluid import drag_law_code
from ..fluid_column import (N_EXT, column_for, end_interval, output_columns,
                            summary as fluid_summary, window_arrays, window_stress)
from ..scene import Scene, SceneError
from ..snapshots import Snapshot, write_snapshot
from . import core as c
from .kernels import INF
from .queue import heap_build

GRID_MARGIN = 40.0  # d of cells above the initial bed; higher grains share the open top row
# A deposited bed has exact contacts at rest: hard grains falling from there collide
# at vanishing speeds, ever faster (a degenerate collapse, even with the TC model).
# All heights are stretched by this factor about the lowest grain, which opens every
# supporting contact by about 1e-3 d and never closes a gap (all |dy| grow).
BED_LIFT = 1e-3
EVENT_CHUNK = 1 << 21  # events between two looks at the wall clock
#: the dimensions this engine runs in (pycoupling.runner)
DIMENSIONS = (2, 3)
#: the State fields of the fluid feedback, and the Python-side arrays of its window
FEEDBACK_ARRAYS = ("fb_tab", "fb_cells", "fb_ext")
FEEDBACK_PARAMS = ("feedback", "fb_n", "fb_dh")
CONTACT_PARAMS = ("frictional", "mu_s", "contact_steps", "defer_release")
CONTACT_ARRAYS = ("fr_partner", "fr_impulse", "stalled", "loose", "cone_a", "cone_f", "cone_i",
                  "cone_g")


def contact_arrays(scene, n: int) -> dict:
    """The frictional contacts' records (core.record_contact; dummies when
    smooth), the stalled grains' flags (core.process_collision), the flags
    of grains to release (core.wake) and the friction test's scratch
    (core.friction_held; dummies when smooth)."""
    frictional = scene.edmd.contacts == "frictional"
    shape = (n, c.FRICTION_SLOTS) if frictional else (1, 1)
    cols = c.FRICTION_EDGES * c.SUPPORT_SLOTS if frictional else 1
    cone_f, cone_i, cone_g = c.cone_work(6, cols)
    return {"fr_partner": np.full(shape, -1, np.int64), "fr_impulse": np.zeros(shape),
            "stalled": np.zeros(n, np.int64), "loose": np.zeros(n, np.int64),
            "cone_a": np.zeros((6, cols)),
            "cone_f": cone_f, "cone_i": cone_i, "cone_g": cone_g}


def contact_params(scene) -> dict:
    """The lasting contacts' numbers (edmd.contacts, edmd.static_friction,
    edmd.contact_steps, edmd.release)."""
    e = scene.edmd
    mu_s = e.static_friction if e.static_friction is not None else scene.grains.friction
    return {"frictional": e.contacts == "frictional",
            "mu_s": float(mu_s) if e.contacts == "frictional" else 0.0,
            "contact_steps": int(e.contact_steps),
            "defer_release": e.release == "contact_update"}


def check_scene(scene: Scene) -> None:
    """Scenes this engine cannot run, refused before anything is written
    (pycoupling.runner.check_dimensions): with fluid feedback, fluid updates
    that do not fall on drag updates."""
    fl = scene.fluid
    if fl.feedback != "none":
        dt = scene.edmd.dt_drag
        n = round(fl.dt_fluid / dt)
        if n < 1 or abs(fl.dt_fluid - n * dt) > 1e-9 * fl.dt_fluid:
            raise SceneError(f"fluid.dt_fluid = {fl.dt_fluid!r} is not allowed with the edmd "
                             f"engine: a whole multiple of edmd.dt_drag = {dt!r} t0 (the fluid "
                             "is updated after a drag update)")


class Simulation:
    """The state of one scene in the event-driven engine.

    log_events: keep the first log_events collision events (time, i, j,
    kind) in ``event_log`` (tests compare them with the naive reference).
    velocities: (vx, vy) to start from; without them a gas gets a Maxwell
    distribution and a bed starts at rest, its contacts opened by BED_LIFT
    and (edmd.sleep) every grain that its supports hold asleep.
    y_surface: the bed surface height, instead of measuring it from the bed.
    """

    def __init__(self, scene: Scene, bed: Bed, log_events: int = 0,
                 velocities: tuple[np.ndarray, np.ndarray] | None = None,
                 y_surface: float | None = None):
        self.scene = scene
        n = bed.n
        g = scene.grains
        a = 0.5 * bed.diameter
        mass = bed.diameter ** scene.mass_exponent
        x = np.mod(bed.x, bed.width)
        at_rest = velocities is None and not scene.is_gas
        if at_rest:
            y = bed.y.min() + (bed.y - bed.y.min()) * (1.0 + BED_LIFT)
        else:
            y = np.array(bed.y, float)
        three = scene.is_3d
        if three != (bed.z is not None):
            raise RefusedError(f"a {bed.dimensions}D bed for a {scene.dimensions}D scene")
        z = np.mod(bed.z, scene.depth) if three else np.zeros(n)
        mobile = ~bed.fixed
        vz = np.zeros(n)
        if velocities is not None:
            vx, vy = (np.array(v, float) for v in velocities[:2])
            if three:
                vz = np.array(velocities[2], float)
        elif scene.is_gas and scene.edmd.temperature > 0:
            vx, vy, vz = _maxwell(mass, mobile, scene.edmd.temperature, scene.run.seed,
                                  scene.dimensions)
        else:
            vx, vy = np.zeros(n), np.zeros(n)
        vx[bed.fixed] = 0.0
        vy[bed.fixed] = 0.0
        vz[bed.fixed] = 0.0
        self.mobile = mobile
        self.width = bed.width
        if y_surface is None:
            y_surface = 0.0 if scene.is_gas else bed_surface_height(
                bed.y, bed.diameter, bed.width, depth=scene.depth if three else None)
        self.y_surface = y_surface

        L = bed.width
        # cells hold every contact of the sleep test (core.CONTACT_GAP) in 3 x 3 cells
        cell = (2.0 * float(a.max()) + c.CONTACT_GAP) * (1.0 + 1e-9)
        ncx = int(L // cell)
        if ncx < 3:
            raise RefusedError(f"box.width = {L} is too narrow for the cell list: "
                              f"at least 3 cells of {cell:.3g} d (the largest diameter) are needed")
        periodic = scene.box.periodic_y
        H = scene.height
        if periodic:
            ymin = 0.0
            ncy = int(H // cell)
            if ncy < 3:
                raise RefusedError(f"box height {H} is too small: at least 3 cells of {cell:.3g} d")
            csy = H / ncy
            y = np.mod(y, H)
        else:
            ymin = float(bed.y.min() - a.max())
            top = float(bed.y.max()) + GRID_MARGIN
            if scene.box.lid is not None:
                top = min(top, scene.box.lid)
            ncy = max(1, int((top - ymin) // cell))
            csy = (top - ymin) / ncy
        D = scene.depth
        ncz, csz = 1, 1.0
        if three:
            ncz = int(D // cell)
            if ncz < 3:
                raise RefusedError(f"box.depth = {D} is too thin for the cell list: "
                                   f"at least 3 cells of {cell:.3g} d are needed")
            csz = D / ncz
        e, fl = scene.edmd, scene.fluid
        params = dict(
            dims=(0.0,) * scene.dimensions, D=float(D), csz=float(csz), ncz=ncz,
            L=float(L), H=float(H) if math.isfinite(H) else 0.0, g=float(scene.box.gravity),
            r=float(g.restitution), mu=float(g.friction), beta0=float(g.beta0),
            q=float(scene.inertia_factor), tc=float(e.tc), elastic_speed=float(e.elastic_speed),
            collapse=float(e.collapse_interval), v_sleep=float(e.sleep_velocity),
            sleep_margin=float(e.sleep_margin), wake_depth=float(e.wake_depth), ymin=ymin, csx=L / ncx, csy=float(csy),
            ncx=ncx, ncy=ncy, periodic_y=bool(periodic),
            has_lid=bool(scene.box.lid is not None and not periodic),
            lid=float(scene.box.lid) if scene.box.lid is not None else 0.0,
            sleep=bool(e.sleep), logging=log_events > 0, profile=fl.profile_code,
            drag_law=drag_law_code(fl), u_star=float(fl.u_star), kappa=float(fl.kappa),
            h0=float(fl.h0), delta=float(fl.delta), tau=float(fl.tau), overlap_tol=1e-8,
            **contact_params(scene))
        fb = self._feedback_setup(scene, bed.width)
        params.update(fb.pop("params"))
        arrays = {name: np.zeros(n) for name in c.GRAIN_FLOATS}
        arrays.update({name: np.zeros(n, np.int64) for name in c.GRAIN_INTS})
        arrays.update(x=x, y=y, z=z, vx=vx, vy=vy, vz=vz, a=a, m=mass, inv_m=np.where(bed.fixed, 0.0, 1.0 / mass),
                      t_last=np.full(n, -1e300), ev_t=np.full(n, INF),
                      fixed=bed.fixed.astype(np.int64), nxt=np.full(n, -1, np.int64),
                      prv=np.full(n, -1, np.int64), awake_pos=np.full(n, -1, np.int64),
                      ev_partner=np.full(n, -1, np.int64), heap=np.arange(n, dtype=np.int64),
                      hpos=np.arange(n, dtype=np.int64), awake=np.zeros(n, np.int64),
                      work=np.zeros(2 * n, np.int64),
                      head=np.full(ncx * ncy * ncz, -1, np.int64),
                      nrm=np.zeros((c.SUPPORT_SLOTS, 3)),
                      cnt=np.zeros(c.NC, np.int64), acc=np.zeros(1),
                      log=np.zeros((max(log_events, 1), 4)),
                      fl=np.array([float(y_surface), float(y_surface)]), **fb,
                      **contact_arrays(scene, n))
        self._assemble(arrays, params, time=0.0, k_drag=1)
        heap_build(self.arr.ev_t, self.arr.heap, self.arr.hpos)
        c.start(self.st)
        if e.sleep and at_rest and scene.box.gravity > 0:
            c.initial_sleep(self.st)

    @staticmethod
    def _feedback_setup(scene: Scene, width: float) -> dict:
        """The arrays and numbers of the fluid feedback (dummies without it): the
        fluid state of fluid_column.window_arrays, whose table and sums are
        also the State's."""
        if scene.fluid.feedback == "none":
            return {"params": {"feedback": False, "fb_n": 0, "fb_dh": 1.0},
                    "fb_tab": np.zeros((2, 1)), "fb_cells": np.zeros((2, 1)),
                    "fb_ext": np.zeros(N_EXT)}
        col = column_for(scene, width)
        return {"params": {"feedback": True, "fb_n": col.n_cells, "fb_dh": col.dh},
                **window_arrays(col, scene.fluid.window, scene.fluid.dt_fluid)}

    def _assemble(self, arrays: dict, params: dict, time: float, k_drag: int) -> None:
        # the numba structure and Python share these arrays
        self.arr = SimpleNamespace(**arrays)
        self.params = params
        self.st = c.State(*[arrays[f] if f in arrays else params[f] for f in c.FIELDS])
        self.time = time
        self.k_drag = k_drag  # the next drag update is at k_drag * edmd.dt_drag
        self.feedback = bool(params["feedback"])
        if self.feedback:
            fl = self.scene.fluid
            self.column = column_for(self.scene, self.width)
            self.fluid_steps = int(round(fl.dt_fluid / self.scene.edmd.dt_drag))
            self.window_stress = self._window()

    # -- the state on disk --------------------------------------------------------
    def save(self, path: Path) -> None:
        """The whole state (grains, queue, cells, counters, clock) in one .npz
        file, written atomically: ``load`` continues from it exactly, event
        for event."""
        meta = {"scene_digest": self.scene.continuation_digest(), "time": self.time, "k_drag": self.k_drag,
                "width": self.width, "y_surface": self.y_surface, "params": self.params}
        path = Path(path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), mobile=self.mobile, **vars(self.arr))
        os.replace(tmp, path)

    @classmethod
    def load(cls, scene: Scene, path: Path) -> "Simulation":
        """A simulation continued from ``save``'s file; the scene must be the one
        saved, but for run.duration and run.wall_time_limit
        (``Scene.continuation_digest``), else StateError names the file and what
        is wrong."""
        path = Path(path)
        try:
            with np.load(path) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {k: data[k].copy() for k in data.files if k not in ("meta", "mobile")}
                mobile = data["mobile"].copy()
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
            raise StateError(f"{path}: not a readable edmd state ({type(exc).__name__}: {exc})")
        missing = [f for f in c.FIELDS if f not in arrays and f not in meta.get("params", {})
                   and f not in FEEDBACK_ARRAYS + FEEDBACK_PARAMS + CONTACT_PARAMS
                   + CONTACT_ARRAYS]
        if scene.fluid.feedback != "none":
            missing += [f for f in FEEDBACK_ARRAYS + ("fb_ring", "fb_ring_ext", "fb_info")
                        if f not in arrays]
        if missing:
            raise StateError(f"{path}: the edmd state lacks {', '.join(missing[:5])}")
        if meta.get("scene_digest") != scene.continuation_digest():
            raise StateError(f"{path}: saved by another scene (digest {meta.get('scene_digest')}, "
                             f"this one {scene.continuation_digest()})")
        sim = cls.__new__(cls)
        sim.scene = scene
        sim.mobile = mobile
        sim.width = meta["width"]
        sim.y_surface = meta["y_surface"]
        params = dict(meta["params"], dims=tuple(meta["params"]["dims"]))  # JSON made it a list
        # saved before edmd.contacts existed: smooth, which the digest check vouches for
        for key, value in contact_params(scene).items():
            params.setdefault(key, value)
        for key, value in contact_arrays(scene, len(mobile)).items():
            arrays.setdefault(key, value)
        if "feedback" not in params and scene.fluid.feedback == "none":
            # saved before the fluid feedback existed: its fields are the dummies
            fb = cls._feedback_setup(scene, sim.width)
            params.update(fb.pop("params"))
            arrays.update(fb)
        sim._assemble(arrays, params, time=meta["time"], k_drag=meta["k_drag"])
        return sim

    # -- advancing ------------------------------------------------------------
    def run_until(self, t_stop: float, max_events: int = 2 ** 62) -> int:
        """Process events up to time t_stop; raise on collapse or overlap."""
        n = c.run_until(self.st, t_stop, max_events)
        status = self.arr.cnt[c.C_STATUS]
        if status != c.ST_OK:
            self._raise(status)
        if n < max_events:
            self.time = t_stop
        return n

    def advance(self, t_stop: float, max_events: int = 2 ** 62) -> int:
        """Process events, drag updates (every edmd.dt_drag, with the sleep
        test) up to time t_stop, or max_events events; raise on collapse or
        overlap.  Returns the number of events processed."""
        e = self.scene.edmd
        drag_on = self.scene.fluid.profile != "none"
        dt = e.dt_drag if (drag_on or e.sleep) else 0.0
        n, self.time, self.k_drag = c.advance_to(self.st, self.time, t_stop, dt, self.k_drag,
                                                 drag_on, max_events)
        status = self.arr.cnt[c.C_STATUS]
        if status != c.ST_OK:
            self._raise(status)
        return n

    def drag_and_sleep(self, dt: float, apply_drag: bool) -> None:
        c.drag_and_sleep(self.st, self.time, dt, apply_drag)

    # -- the fluid feedback ----------------------------------------------------------
    @property
    def fluid_interval(self) -> float:
        """Delta t_f as the engine counts it: fluid_steps drag intervals."""
        return self.fluid_steps * self.scene.edmd.dt_drag

    def fluid_time(self, n: int) -> float:
        """The time of the n-th fluid update: (n fluid_steps) dt_drag, the very
        number of the drag update it follows (core.advance_to)."""
        return (n * self.fluid_steps) * self.scene.edmd.dt_drag

    def _window(self):
        """tau_g over the intervals in the window (fluid_column.window_stress)."""
        return window_stress(self.column, self.arr, self.fluid_interval)

    def fluid_update(self) -> None:
        """At a fluid update (right after a drag update): the window moves on and
        the profile is solved anew from it (fluid_column.end_interval), anchored
        at the bed surface re-measured now."""
        self.window_stress = end_interval(self.column, self.arr, self.fluid_interval)
        self.remeasure_bed_surface(True)

    def feedback_columns(self) -> dict:
        """The time series columns of the feedback at an output
        (fluid_column.output_columns)."""
        return output_columns(self.column, self.arr, self.window_stress)

    def feedback_summary(self) -> dict:
        """The fluid at the end of the run (fluid_column.summary)."""
        return fluid_summary(self.scene, self.column, self.arr, self.window_stress,
                             self.fluid_interval, float(self.arr.fl[0]))

    def _raise(self, status: int) -> None:
        i, j = int(self.arr.cnt[c.C_BAD_I]), int(self.arr.cnt[c.C_BAD_J])
        t = float(self.arr.ev_t[i]) if math.isfinite(self.arr.ev_t[i]) else self.time
        if status == c.ST_COLLAPSE:
            raise InelasticCollapseError(
                f"inelastic collapse at t = {t:.6g} t0: grains {i} and {j} collided inelastically "
                f"less than edmd.collapse_interval = {self.scene.edmd.collapse_interval:g} t0 "
                f"after a previous collision; switch on the TC model (edmd.tc > "
                f"collapse_interval, e.g. 1e-4)")
        if status == c.ST_STALL:
            raise StallError(
                f"the clock stalled at t = {t:.6g} t0: grain {i} had {c.STALL_COLLISIONS} "
                f"collisions in a row, each within edmd.collapse_interval = "
                f"{self.scene.edmd.collapse_interval:g} t0 of the last (last partner {j}); "
                f"a larger edmd.tc or sleeping grains (edmd.sleep) may help")
        raise OverlapError(f"grains {i} and {j} overlap at t = {t:.6g} t0 "
                           "(a numerical failure of the event-driven engine)")

    # -- measuring --------------------------------------------------------------
    def state(self) -> tuple[np.ndarray, ...]:
        """(x, y, z, vx, vy, vz) of every grain at the current time (z and vz
        zeros in 2D)."""
        return c.state_at(self.st, self.time)

    @property
    def spin(self) -> np.ndarray:
        """omega_z of every grain (constant between collisions)."""
        return self.arr.w.copy()

    @property
    def spin_vector(self) -> np.ndarray:
        """(omega_x, omega_y, omega_z) of every grain, (n, 3); x and y zeros in 2D."""
        return np.column_stack([self.arr.wx, self.arr.wy, self.arr.w])

    @property
    def area(self) -> float:
        """The bed's horizontal extent the flux is taken per: L in 2D (per d of
        slab), L times the span in 3D."""
        return self.width * (self.scene.depth if self.scene.is_3d else 1.0)

    @property
    def asleep(self) -> np.ndarray:
        return self.arr.asleep != c.AWAKE

    def measure(self) -> dict:
        x, y, z, vx, vy, vz = self.state()
        st, mob = self.arr, self.mobile
        m = st.m
        q = self.scene.inertia_factor
        w2 = st.w ** 2 + st.wx ** 2 + st.wy ** 2
        return {"t": self.time,
                "flux": float(np.sum(m[mob] * vx[mob]) / self.area),
                "kinetic_energy": float(0.5 * np.sum(m[mob] * (vx[mob] ** 2 + vy[mob] ** 2
                                                               + vz[mob] ** 2))),
                "rotational_energy": float(0.5 * np.sum(q * m[mob] * st.a[mob] ** 2 * w2[mob])),
                "pair_collisions": int(st.cnt[c.C_PAIR]),
                "static_collisions": int(st.cnt[c.C_STATIC]),
                "asleep": int(np.count_nonzero(self.asleep)),
                "virial": float(st.acc[0]),
                "bed_surface": float(st.fl[0])} | (self.feedback_columns() if self.feedback
                                                   else {})

    def check(self) -> None:
        """Overlaps beyond 1e-6 d and grains lost below the bottom are errors."""
        count, i, j, worst = c.find_overlaps(self.st, 1e-6, self.time)
        if count:
            raise OverlapError(f"{count} pairs of grains overlap at t = {self.time:.6g} t0, "
                               f"the worst ({i}, {j}) by {worst:.3g} d")
        if not self.scene.box.periodic_y and np.any(~self.mobile):
            y = self.state()[1]
            low = float(self.arr.y[~self.mobile].min()) - 2.0
            lost = np.nonzero(self.mobile & (y < low))[0]
            if len(lost):
                raise LostGrainsError(f"{len(lost)} grains fell through the bottom by t = "
                                  f"{self.time:.6g} t0 (grain {lost[0]} at y = {y[lost[0]]:.3g})")

    def remeasure_bed_surface(self, fluid: bool) -> None:
        """The bed surface as it is now: for edmd.wake_depth, and with fluid
        for the fluid profile's y_s too."""
        y = self.state()[1]
        depth = self.scene.depth if self.scene.is_3d else None
        self.arr.fl[1] = bed_surface_height(y, 2 * self.arr.a, self.width, depth=depth)
        if fluid:
            self.arr.fl[0] = self.arr.fl[1]

    def snapshot(self) -> Snapshot:
        x, y, z, vx, vy, vz = self.state()
        if self.scene.is_3d:
            return Snapshot(self.time, x, y, vx, vy, self.spin_vector, 2 * self.arr.a,
                            ~self.mobile, self.asleep, z=z, vz=vz)
        return Snapshot(self.time, x, y, vx, vy, self.spin, 2 * self.arr.a,
                        ~self.mobile, self.asleep)

    @property
    def event_log(self) -> np.ndarray:
        return self.arr.log[: self.arr.cnt[c.C_LOGN]].copy()

    @property
    def events(self) -> dict:
        C = self.arr.cnt
        return {"pair": int(C[c.C_PAIR]), "fixed": int(C[c.C_STATIC]), "cell": int(C[c.C_CELL]),
                "lid": int(C[c.C_LIDHIT]), "stale": int(C[c.C_STALE]),
                "tc_elastic": int(C[c.C_TC]), "speed_elastic": int(C[c.C_SOFT]),
                "wake": int(C[c.C_WAKE]), "sleep": int(C[c.C_SLEEP]),
                "drag_updates": int(C[c.C_DRAG])}


def _maxwell(mass, mobile, kT, seed, dims=2):
    """Velocities (vx, vy, vz) of a gas at temperature kT with zero total
    momentum, exactly E = (dims/2) N kT; vz zeros in 2D."""
    rng = np.random.default_rng(seed)
    n = len(mass)
    v = rng.normal(size=(n, dims)) * np.sqrt(kT / mass)[:, None]
    v[~mobile] = 0.0
    m = mass[mobile]
    v[mobile] -= (m[:, None] * v[mobile]).sum(0) / m.sum()
    e = 0.5 * np.sum(m[:, None] * v[mobile] ** 2)
    v[mobile] *= math.sqrt(0.5 * dims * kT * np.count_nonzero(mobile) / e)
    vz = v[:, 2].copy() if dims == 3 else np.zeros(n)
    return v[:, 0].copy(), v[:, 1].copy(), vz


def run(scene: Scene, bed: Bed, out: Path, progress: bool = False, resume: Path | None = None,
        state: Path | None = None) -> tuple[pd.DataFrame, dict]:
    """Run a scene from its bed for run.duration; returns the time series and
    summary fields.  resume: continue instead from the state saved in that file
    (``Simulation.save``), from its time t1 to t1 + run.duration, event for event
    as one longer run would go; the series then holds the rows after t1 only
    (wall_s from 0 at t1).  state: save the final state there."""
    from tqdm import tqdm

    run_ = scene.run
    if resume is not None:
        sim = Simulation.load(scene, resume)
        rows = []
    else:
        sim = Simulation(scene, bed)
        sim.check()
        rows = [sim.measure() | {"wall_s": 0.0}]
    t_start = sim.time
    events_start = sim.events
    duration = t_start + run_.duration
    k_fluid = 0
    if sim.feedback:  # the next fluid update: the first after t_start (a continued
        # run may start between two)
        k_fluid = max(0, int(math.floor(t_start / sim.fluid_interval)) - 1)
        while sim.fluid_time(k_fluid) <= t_start:
            k_fluid += 1
    # output and snapshot times are multiples of their intervals from t = 0
    k_out = int(math.floor(t_start / run_.output_interval + 0.5)) + 1
    snap_on = run_.snapshot_interval > 0
    k_snap = 0
    if snap_on:
        k_snap = int(math.floor(t_start / run_.snapshot_interval + 0.5)) + 1
        if resume is None:
            write_snapshot(out / "snapshots", 0, sim.snapshot())
    start = time.perf_counter()
    fluid_wall = 0.0  # in the fluid updates (the binning at drag updates is in the kernel)
    bar = tqdm(total=run_.duration, unit="t0", disable=not progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} t0 [{elapsed}<{remaining}]")

    def wall_clock_check(why: str = "") -> None:
        if time.perf_counter() - start > run_.wall_time_limit:
            raise WallClockError(f"wall-clock limit run.wall_time_limit = "
                                 f"{run_.wall_time_limit:g} s reached at t = {sim.time:.4g} t0"
                                 + why, out)

    while sim.time < duration:
        times = [duration, k_out * run_.output_interval]
        if snap_on:
            times.append(k_snap * run_.snapshot_interval)
        if sim.feedback:
            times.append(sim.fluid_time(k_fluid))
        t_next = min(times)
        try:
            # in chunks of events, so that the wall-clock limit holds even when the
            # simulated clock crawls
            while sim.advance(t_next, max_events=EVENT_CHUNK) == EVENT_CHUNK:
                wall_clock_check(" (simulated time crawls)")
        except EngineError as exc:
            raise type(exc)(exc.reason, out) from None
        if sim.feedback and t_next == sim.fluid_time(k_fluid):
            tick = time.perf_counter()
            sim.fluid_update()
            fluid_wall += time.perf_counter() - tick
            k_fluid += 1
        if snap_on and t_next == k_snap * run_.snapshot_interval:
            write_snapshot(out / "snapshots", k_snap, sim.snapshot())
            k_snap += 1
        if t_next == k_out * run_.output_interval or t_next == duration:
            if t_next == k_out * run_.output_interval:
                k_out += 1
            try:
                sim.check()
            except EngineError as exc:
                raise type(exc)(exc.reason, out) from None
            if not scene.is_gas and not sim.feedback and (
                    math.isfinite(scene.edmd.wake_depth) or scene.fluid.bed_surface == "measured"):
                # (with feedback the surface is re-measured at every fluid update)
                sim.remeasure_bed_surface(scene.fluid.bed_surface == "measured")
            rows.append(sim.measure() | {"wall_s": time.perf_counter() - start})
            bar.update(sim.time - t_start - bar.n)
            wall_clock_check()
    bar.close()
    wall = time.perf_counter() - start
    if state is not None:
        sim.save(state)
    frame = pd.DataFrame(rows).drop_duplicates("t", keep="last")
    collisions = (frame["pair_collisions"] + frame["static_collisions"]).to_numpy()
    frame.insert(4, "collisions",
                 np.diff(collisions, prepend=events_start["pair"] + events_start["fixed"]))
    events = sim.events  # since t = 0; the rates are this call's
    done = {k: events[k] - events_start[k] for k in events}
    extra = {"sim_time": sim.time, "events": events,
             "events_per_second": (done["pair"] + done["fixed"]) / wall,
             "all_events_per_second": sum(done.values()) / wall,
             "engine_wall_time_s": wall, "bed_surface_height": sim.y_surface}
    if scene.is_gas:
        extra.update(_gas_summary(scene, sim, frame))
    if sim.feedback:
        extra["fluid_feedback"] = sim.feedback_summary()
        extra["fluid_code_wall_s"] = fluid_wall
    return frame, extra


def _gas_summary(scene: Scene, sim: Simulation, frame: pd.DataFrame) -> dict:
    """Equation of state from the collision virial over the second half:
    P V = N k T + (1 / (D dt)) sum_collisions sigma P_n, in D = 2 or 3
    dimensions (V the area in 2D), with k T = 2 E / (D N)."""
    from analysis.stats import blocking_error

    dims = scene.dimensions
    n = int(np.count_nonzero(sim.mobile))
    half = frame[frame["t"] >= 0.5 * frame["t"].iloc[-1]]
    kT_series = 2.0 * half["kinetic_energy"].to_numpy() / (dims * n)
    dt = np.diff(half["t"].to_numpy())
    dvir = np.diff(half["virial"].to_numpy())
    kT_mid = 0.5 * (kT_series[1:] + kT_series[:-1])
    z = 1.0 + dvir / (dims * dt * n * kT_mid)
    z_mean, z_err, _ = blocking_error(z)
    pairs = sim.arr.cnt[c.C_PAIR]
    a = sim.arr.a[sim.mobile]
    if dims == 3:
        fraction = {"volume_fraction": float(np.sum(4.0 / 3.0 * np.pi * a ** 3)
                                             / (sim.width * scene.height * scene.depth))}
    else:
        fraction = {"area_fraction": float(np.sum(np.pi * a ** 2) / (sim.width * scene.height))}
    return {**fraction, "kinetic_temperature": float(np.mean(kT_series)),
            "kinetic_temperature_definition":
                f"k T = 2 E_translational / ({dims} N) ({dims} degrees of freedom)",
            "compressibility_Z": z_mean, "compressibility_Z_err": z_err,
            "collisions_per_grain_per_time": float(2.0 * pairs / (n * sim.time))}
